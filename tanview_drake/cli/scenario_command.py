"""`tanview scenario`: the scenario reference (`--describe`, generated from the dataclasses'
documentation) and the scenario a file resolves to (`--show [F]`: the packaged default merged
with F, as YAML that `--scenario` loads again). Bad input exits 2 with one line, as every command."""

import argparse

DESCRIPTION = """Without a run: --describe prints every scenario key with its meaning, unit, allowed
values and default (--markdown: as docs/scenario.md, which is made by
`tanview scenario --describe --markdown > docs/scenario.md`, or `make docs`); --show [F] checks
the scenario F resolves to (the packaged default merged with F; without F the packaged default)
and prints it as YAML, every key, loadable again with --scenario."""


def add_command(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register `scenario` on the CLI's subparsers; returns its parser."""
    p = subparsers.add_parser(
        "scenario",
        help="the scenario reference (--describe) or the resolved scenario (--show F)",
        description=DESCRIPTION,
    )
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--describe",
        action="store_true",
        help="print the reference of every scenario key: meaning, unit, allowed values, default",
    )
    what.add_argument(
        "--show",
        nargs="?",
        const="",
        default=None,
        metavar="F",
        help="print the scenario F resolves to as YAML (default: the packaged default scenario)",
    )
    p.add_argument("--markdown", action="store_true", help="with --describe: print Markdown (docs/scenario.md)")
    p.set_defaults(func=cmd_scenario, parser=p)
    return p


def cmd_scenario(args: argparse.Namespace) -> int:
    """Print the reference or the resolved scenario; exit 0. A bad scenario raises ScenarioError
    (the CLI prints its one line and exits 2)."""
    from ..sim.scenario import describe_scenario, dump_scenario, load_scenario
    from ..sim.scenario_checks import check_scenario

    if args.markdown and not args.describe:
        args.parser.error("--markdown goes with --describe")
    if args.describe:
        print(describe_scenario(markdown=args.markdown), end="")
        return 0
    from .commands import note_first_smoothing, warn_scenario

    s = load_scenario(args.show or None)
    note_first_smoothing(s)
    s = warn_scenario(check_scenario(s))
    if args.show:
        print(f"# The scenario {args.show} resolves to (the packaged default merged with it), every key.")
    else:
        print("# The packaged default scenario, every key.")
    print(dump_scenario(s), end="")
    return 0
