"""The benchmarks' option types: a bad value is one line naming the option and exit 2, before
anything is measured. Without them `--runs 0` ran and ended in a ZeroDivisionError, `--range -5`
ran a whole exploration and ended in a TypeError, and `--size abc` in a ValueError."""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Callable


class OneLineParser(argparse.ArgumentParser):
    """argparse's "usage: ...\\nPROG: error: argument --runs: MSG" as one line, "PROG: error: MSG"."""

    def error(self, message: str):
        m = re.match(r"argument ([^:]+): (.*)$", message, re.S)
        if m and m.group(2).startswith(m.group(1).split("/")[-1]):
            message = m.group(2)
        self.exit(2, f"{self.prog.removesuffix('.py')}: error: {message}\n")


def whole(option: str, lo: int = 1) -> Callable[[str], int]:
    """The `type` of an option taking a whole number >= lo."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < lo:
            raise argparse.ArgumentTypeError(f"{option} must be a whole number >= {lo}, got {text}")
        return value

    return parse


def number(
    option: str, lo: float, hi: float = math.inf, lo_open: bool = False, unit: str = ""
) -> Callable[[str], float]:
    """The `type` of an option taking a finite number in [lo, hi] ((lo, hi] with lo_open)."""
    if math.isfinite(hi):
        want = f"in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
    else:
        want = f"> {lo:g}" if lo_open else f">= {lo:g}"
    unit = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi):
            raise argparse.ArgumentTypeError(f"{option} must be a finite number{unit} {want}, got {text}")
        return value

    return parse


def workers_error(workers: int) -> str | None:
    """Why --workers K is refused (K processes at once, one scenario or run each), or None: at
    least 1 and at most `tanview`'s own bound (experiments.workers.max_workers). Unbounded, 99
    workers started 99 rendering processes on 2 cores, where tanview refuses beyond 8."""
    from tanview_drake.experiments.workers import max_workers, max_workers_reason

    if 1 <= workers <= max_workers():
        return None
    return f"--workers must be a whole number in [1, {max_workers()}], got {workers} ({max_workers_reason()})"


def image_size(text: str) -> tuple[int, int]:
    """The `type` of --size: WxH (the camera's own bounds are the scenario's to judge)."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"--size must be WIDTHxHEIGHT in pixels, e.g. 320x240, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def checked_camera(prog: str, data: str):
    """The packaged default with the YAML overrides `data` (the options' camera), checked as the
    CLI checks a scenario; a camera it refuses ends the benchmark with its one line, exit 2."""
    from tanview_drake.sim.scenario import ScenarioError, load_scenario
    from tanview_drake.sim.scenario_checks import check_scenario

    try:
        return check_scenario(load_scenario(data=data))
    except ScenarioError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
