"""`tanview`: the command line. Exit codes: 0 success, 1 the strategy failed, 2 bad input,
130 interrupted (Ctrl-C). Bad input prints one line naming the problem, never a traceback, and
writes nothing. Every run writes, beside its results, the resolved scenario (scenario.yaml) and a
`provenance` and a `verdict` block in its JSON (docs/outputs.md)."""

import argparse
import contextlib
import errno
import re
import sys

from ..experiments.outputs import OutputError
from ..sim.scenario import ScenarioError
from . import commands, scenario_command, sweep_command
from .errors import UsageError


def user_message(message: str) -> str:
    """argparse's message in the user's terms: "argument --runs: --runs must be ..." loses its
    prefix, and "invalid choice: 'x' (choose from 'a', 'b')" names the option and its values."""
    m = re.match(r"argument ([^:]+): (.*)$", message, re.S)
    if not m:
        return message
    option, text = m.group(1).split("/")[-1], m.group(2)
    if text.startswith(option):
        return text
    choice = re.match(r"invalid choice: (.*) \(choose from (.*)\)$", text)
    if choice:
        return f"{option} must be one of {choice.group(2).replace(chr(39), '')}, got {choice.group(1)}"
    return f"{option}: {text}"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        raise UsageError(user_message(message))


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="tanview",
        description=__doc__,
        epilog="Start with `tanview reorient` (the packaged default scenario, 1-2 min) and its --out; "
        "`tanview scenario --describe` lists every key a scenario file may set, with units and defaults; "
        "`tanview CMD --help` says what CMD does, writes and takes.",
    )
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    commands.add_commands(sub)
    scenario_command.add_command(sub)
    sweep_command.add_command(sub)
    return parser


def interrupted_note(args: argparse.Namespace | None) -> str:
    """What an interrupted single run left in --out, and how to start it again: without it, the
    next run into the same --out was refused for "another run's files (scenario.yaml)" with no word
    that they were the interrupted run's. accuracy and sweep say how to --resume instead."""
    from pathlib import Path

    from ..experiments.outputs import RUN_FILES

    out = getattr(args, "out", None)
    if args is None or args.command in ("accuracy", "sweep", "scenario", None) or not out or not Path(out).is_dir():
        return ""
    left = sorted(p.name for p in Path(out).iterdir() if any(p.match(pattern) for pattern in RUN_FILES))
    if not left:
        return ""
    return f"; {out} holds the unfinished run's {', '.join(left)}: run again with --force to replace them"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = None
    try:
        args = parser.parse_args(argv)
        args.argv = list(sys.argv[1:] if argv is None else argv)  # for the outputs' provenance
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        return int(args.func(args))
    except (UsageError, ScenarioError, OutputError) as exc:
        print(f"tanview: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"tanview: interrupted{interrupted_note(args)}", file=sys.stderr)
        return 130
    except OSError as exc:
        # A write to stdout that failed (no file name: the result files' errors are OutputError):
        # `tanview scenario --describe > /dev/full`, a full disk under `make docs`, was a traceback.
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO) or exc.filename is not None:
            raise
        _drop_stdout()
        print(f"tanview: error: cannot write the standard output: {exc.strerror}", file=sys.stderr)
        return 2


def _drop_stdout() -> None:
    """stdout pointed at /dev/null, so that the interpreter's flush at exit adds no second error."""
    import os

    with contextlib.suppress(OSError, ValueError):
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


if __name__ == "__main__":
    sys.exit(main())
