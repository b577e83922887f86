"""`tanview`: the command line. Exit codes: 0 success, 1 the strategy failed, 2 bad input.
Bad input prints one line naming the problem, never a traceback."""
import argparse
import sys

from ..experiments.outputs import OutputError
from ..sim.scenario import ScenarioError
from . import sweep_command


class UsageError(ValueError):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(message)


def _scenario(args):
    from ..sim.scenario import load_scenario, validate
    s = load_scenario(args.scenario)
    if getattr(args, "seed", None) is not None:
        s.seed = int(args.seed)
    if getattr(args, "residual", None):
        s.controller.residual = args.residual
    return validate(s)


def _meshcat(args):
    if not getattr(args, "meshcat", False):
        return None
    from ..viz import meshcat as visualization
    meshcat = visualization.start_meshcat(args.meshcat_host, args.meshcat_port)
    print(f"Meshcat: {meshcat.web_url()}", flush=True)
    return meshcat


# ----------------------------------------------------------------------------------------------
def cmd_render(args) -> int:
    from ..experiments import render
    s = _scenario(args)
    report = render.render_tracked(s, args.out)
    print(report["table"])
    return 0


def cmd_reorient(args) -> int:
    from ..experiments import reorient as report
    s = _scenario(args)
    summary = report.reorient_and_report(s, args.out, meshcat=_meshcat(args), replay=not args.no_replay)
    print(summary["table"])
    return 0 if summary["converged"] else 1


def _add_common(p, out_default):
    p.add_argument("--scenario", default=None, help="scenario YAML (default: the packaged default)")
    p.add_argument("--out", default=out_default, help="output directory")


def _add_meshcat(p):
    p.add_argument("--meshcat", action="store_true", help="show the run live in Meshcat")
    p.add_argument("--meshcat-host", default="localhost",
                   help="interface Meshcat listens on (default localhost; '*' opens it to every interface)")
    p.add_argument("--meshcat-port", type=int, default=None)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="tanview", description=__doc__)
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    p = sub.add_parser("render", help="render the nominal image with tracked lights")
    _add_common(p, "out/render")
    p.set_defaults(func=cmd_render)
    p = sub.add_parser("reorient", help="run the Object Re-Orientation Strategy (Steps 1-8)")
    _add_common(p, "out/reorient")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--residual", choices=("signed", "paper"), default=None)
    p.add_argument("--no-replay", action="store_true", help="do not write replay.html")
    _add_meshcat(p)
    p.set_defaults(func=cmd_reorient)
    from ..experiments import commands as experiments
    experiments.add_commands(sub, _add_common, _add_meshcat)
    sweep_command.add_command(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        return int(args.func(args))
    except (UsageError, ScenarioError, OutputError) as exc:
        print(f"tanview: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tanview: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
