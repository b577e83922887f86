"""`tanview sweep SPEC [--workers K | --scheduler ADDRESS] [--resume] [--out DIR]`: a parameter
sweep of the accuracy experiment (experiments/sweep.py) on a local process pool or a Dask
cluster; results appended to DIR/results.jsonl as trials finish, then summary.json, the summary
table and one figure per grid (sweep_<grid>.png). Exit 0 when every trial finished, 1 when some
failed, 2 on bad input (nothing written), 130 on Ctrl-C (results file intact; --resume continues)."""

import argparse
import sys
from pathlib import Path

from .commands import add_workers, check_writable, directory, note_workers

DESCRIPTION = """Run the accuracy experiment (one trial: a start drawn about the goal, the strategy driven back,
its error against ground truth) over every cell of the spec's grids, runs_per_cell times each. The
projected camera takes seconds a trial, the rendered 1-2 min; the shipped study (240 projected
trials) about 6 min on 2 cores. Each finished trial is appended to DIR/results.jsonl at once; at
the end DIR holds summary.json, the table printed here and sweep_<grid>.png. A cell that cannot
run (a resolution the camera refuses) is recorded as failed with the reason; the others run.
Exit 0 every trial finished, 1 some failed, 2 bad input (one line, nothing written), 130 Ctrl-C
(the results file intact: run again with --resume)."""
EPILOG = """spec format (full reference: tanview_drake/experiments/sweep.py):
  scenario_file: my.yaml        # base scenario, relative to the spec ("" = the packaged default)
  scenario: {controller: {max_updates: 30}}   # overrides of it (optional)
  experiment: {camera_mode: projected, noise_px: 0.05, perturbation_deg: 45.0}
  fixed_image_size: false       # true: camera.distance_m axes keep the object's image size
  runs_per_cell: 8
  seed: 0
  grids:
    - name: noise
      axes:
        - {field: noise_px, range: {start: 0.0, stop: 0.5, num: 6}}   # or {start, stop, step}
        - {field: residual, values: [signed, paper]}
an axis field is any dotted scalar scenario key (camera.distance_m, image_noise_std, ...; see
`tanview scenario --describe`) or residual, camera_mode (projected | rendered), noise_px (px),
perturbation_deg (deg)."""
INSTALL_HINT = "--scheduler needs Dask's distributed: pip install 'tanview_drake[cluster]'"


def add_command(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="parameter sweep of the accuracy experiment (local pool or Dask cluster)",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("spec", help="sweep spec YAML, or the name of a shipped study (noise_and_perspective)")
    where = p.add_mutually_exclusive_group()
    add_workers(where, "local worker processes (default 1)")
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="a Dask scheduler, e.g. tcp://HOST:8786 (needs tanview_drake[cluster])",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the sweep in DIR: skip the trials already in DIR/results.jsonl (refused if the spec "
        "differs from the one that started it)",
    )
    p.add_argument(
        "--out",
        default=None,
        type=directory("--out"),
        metavar="DIR",
        help="output directory (default out/sweep/<spec name>)",
    )
    p.set_defaults(func=cmd_sweep)


def _client(address: str):
    # SpecError, not cli.main's UsageError: under `python -m tanview_drake.cli.main` that module is
    # __main__, and a class imported from it again would not be the one main() catches.
    from ..experiments.sweep import SpecError

    try:
        from distributed import Client
    except ImportError:
        raise SpecError(INSTALL_HINT) from None
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise SpecError(f"cannot reach the Dask scheduler at {address}: {' '.join(str(exc).split())}") from None


def note_invalid_cells(trials: list) -> None:
    """One line on stderr for each cell that cannot run (at most three, then how many more): their
    trials are recorded as failed with the reason, and the sweep runs the others."""
    from ..experiments import sweep

    reasons = sweep.invalid_cells(trials)
    cells = len({t.cell for t in trials})
    for r in reasons[:3]:
        print(f"tanview: note: {r} (recorded as failed, not run)", file=sys.stderr)
    if len(reasons) > 3:
        print(f"tanview: note: and {len(reasons) - 3} more cells that cannot run", file=sys.stderr)
    if reasons:
        print(f"tanview: note: {cells - len(reasons)} of {cells} cells run", file=sys.stderr)


def cmd_sweep(args: argparse.Namespace) -> int:
    from ..experiments import accuracy, outputs, sweep

    spec = sweep.load_spec(args.spec)
    trials = sweep.expand(spec)
    out = Path(args.out) if args.out else Path("out/sweep") / sweep.find_spec(args.spec).stem
    sweep.check_out_dir(out, args.resume)
    check_writable(out)
    if args.resume:
        # Before a scheduler is reached or a worker started: a changed spec is bad input.
        sweep.check_same_spec(out, sweep.spec_record(spec))
        sweep.check_resume(out / sweep.RESULTS_NAME, trials)
    note_invalid_cells(trials)
    if args.scheduler is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise sweep.SpecError(INSTALL_HINT) from None
    client = _client(args.scheduler) if args.scheduler else None
    if client is None and args.workers > 1:
        note_workers(args.workers, len(trials))
    try:
        summary = sweep.run_sweep(
            trials,
            out,
            trial_fn=accuracy.run_trial,
            workers=args.workers,
            client=client,
            resume=args.resume,
            spec=spec,
            # As `tanview accuracy`'s pool: K workers on K cores, each numpy's BLAS on one thread.
            initializer=accuracy.single_threaded,
        )
    except KeyboardInterrupt:
        keys = {t.key for t in trials}
        done = sum(k in keys for k in sweep.read_results(out / sweep.RESULTS_NAME))
        print(
            f"tanview: {done} of {len(trials)} trials recorded in {out / sweep.RESULTS_NAME}; continue with --resume",
            file=sys.stderr,
        )
        raise
    finally:
        if client is not None:
            client.close()
    print(sweep.format_table(summary))
    try:
        from ..viz import sweep_figures

        for name, fig in sweep_figures.sweep_figures(summary).items():
            outputs.save_figure(out / f"sweep_{name}.png", fig)
    except Exception as exc:  # noqa: BLE001 (the figures are a view of the data; the data is already written)
        print(f"tanview: warning: sweep figures not drawn: {exc}", file=sys.stderr)
    print(f"outputs in {out}")
    return 0 if summary["failed"] == 0 and summary["missing"] == 0 else 1
