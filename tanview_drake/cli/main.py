"""`tanview`: the command line. Exit codes: 0 success, 1 the strategy failed, 2 bad input.
Bad input prints one line naming the problem, never a traceback."""
import argparse
import sys

from ..experiments.outputs import OutputError
from ..sim.scenario import ScenarioError
from . import commands, scenario_command, sweep_command
from .errors import UsageError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="tanview", description=__doc__)
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    commands.add_commands(sub)
    scenario_command.add_command(sub)
    sweep_command.add_command(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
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
