"""A sweep's throughput on the local process pool, 1 worker against 2 (issue 11: >= 1.7x on 2
cores), and with `--study` the shipped study's wall time (target <= 15 min on 2 cores).

The same small projected-camera sweep (the shipped study's base scenario, `--cells` cells of its
noise axis, `--runs` runs each) runs with 1 worker and with 2, alternating `--rounds` times, each
in a fresh output directory; throughput is trials per wall second of the whole `run_sweep` (the
workers' start-up included: a researcher's sweep pays it too). The results of both are compared
record by record (a trial is a pure function of its scenario and seed: they must be equal).

Usage: .venv/bin/python benchmarks/bench_sweep.py [--runs 6] [--cells 2] [--rounds 2] [--study]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tanview_drake.experiments import accuracy, sweep  # noqa: E402

STUDY = "noise_and_perspective"


def small_spec(runs: int, cells: int) -> sweep.SweepSpec:
    """The shipped study with one grid: the first `cells` values of its noise axis (the signed
    residual), `runs` runs each."""
    import dataclasses

    spec = sweep.load_spec(STUDY)
    grid = next(g for g in spec.grids if any(a.field == "noise_px" for a in g.axes))
    axis = next(a for a in grid.axes if a.field == "noise_px")
    values = sweep.axis_values(axis)[:cells]
    return dataclasses.replace(
        spec, runs_per_cell=runs, grids=[sweep.Grid(name="noise", axes=[sweep.Axis(field="noise_px", values=values)])]
    )


def timed_sweep(spec: sweep.SweepSpec, workers: int) -> tuple[float, dict]:
    """(trials per wall second of the whole sweep on `workers` local workers, each trial's result)."""
    trials = sweep.expand(spec)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        sweep.run_sweep(
            trials,
            out,
            trial_fn=accuracy.run_trial,
            workers=workers,
            progress=False,
            initializer=accuracy.single_threaded,
        )
        wall = time.perf_counter() - t0
        records = sweep.read_results(Path(out) / sweep.RESULTS_NAME)
    return len(trials) / wall, {k: r.get("result") for k, r in records.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=6, help="runs per cell (default 6)")
    ap.add_argument("--cells", type=int, default=2, help="cells of the study's noise axis (default 2)")
    ap.add_argument("--rounds", type=int, default=2, help="alternating rounds of 1 and 2 workers (default 2)")
    ap.add_argument("--study", action="store_true", help="also time the whole shipped study on 2 workers")
    args = ap.parse_args(argv)
    if min(args.runs, args.cells, args.rounds) < 1:
        print("bench_sweep: error: --runs, --cells and --rounds must be >= 1", file=sys.stderr)
        return 2
    spec = small_spec(args.runs, args.cells)
    rate: dict[int, list[float]] = {1: [], 2: []}
    results: dict[int, dict] = {}
    for k in range(args.rounds):
        for w in (1, 2):
            r, results[w] = timed_sweep(spec, w)
            rate[w].append(r)
        print(f"round {k + 1}: trials/s 1 worker {rate[1][-1]:.3f}, 2 workers {rate[2][-1]:.3f}", flush=True)
    ratio = np.asarray(rate[2]) / np.asarray(rate[1])
    n = args.runs * args.cells
    print(
        f"sweep of {n} projected trials: 2 workers / 1 worker throughput {np.median(ratio):.2f}x "
        f"(rounds {', '.join(f'{x:.2f}' for x in ratio)}; target >= 1.7x); "
        f"results of the two equal record by record: {results[1] == results[2]}",
        flush=True,
    )
    if args.study:
        full = sweep.load_spec(STUDY)
        n = len(sweep.expand(full))
        r, _ = timed_sweep(full, 2)
        print(f"the shipped study ({n} trials, 2 workers): {n / r / 60:.1f} min wall (target <= 15 min)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
