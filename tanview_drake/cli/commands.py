"""The `tanview` sub-commands: each checks its arguments, runs its experiment (experiments/),
draws the experiment's figures (viz/) and saves them through experiments/outputs, and prints its
key numbers. Meshcat (live view and replay) is made here and handed to the experiments as hooks.

Heavy modules (Drake, matplotlib) are imported inside the commands so that `tanview --help` and
bad input answer at once."""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..experiments import outputs, public
from ..experiments.sweep import MAX_TRIALS
from ..sim.scenario import Scenario, ScenarioError
from .errors import UsageError

if TYPE_CHECKING:
    from pydrake.geometry import Meshcat

    from ..sim.kinematic_camera import KinematicCamera
    from ..viz.meshcat import Recorder


# ---------------------------------------------------------------------------------------------
# Shared by the commands
def scenario_from(args: argparse.Namespace, adjust: Callable[[Scenario], None] | None = None) -> Scenario:
    """The --scenario file (or the packaged default) with --seed and --residual applied, and
    `adjust` (a command's own options, e.g. explore's --point), checked (values, and what can be
    known before simulating) before anything is built."""
    from ..sim.scenario import load_scenario
    from ..sim.scenario_checks import check_scenario
    from ..sim.station import check_renderer

    s = load_scenario(args.scenario)
    if getattr(args, "seed", None) is not None:
        s.seed = int(args.seed)
    if getattr(args, "residual", None):
        s.controller.residual = args.residual
    if getattr(args, "renderer", None):
        s.camera.renderer = args.renderer
    if adjust is not None:
        adjust(s)
    check_renderer(s)
    note_first_smoothing(s)
    return warn_scenario(check_scenario(s))


def note_first_smoothing(s: Scenario) -> None:
    """One line before a large mesh's first smoothing, which the checks start (52 s in silence
    for a 48 MB STL)."""
    from ..sim.objects import first_smoothing_note

    note = first_smoothing_note(s)
    if note:
        print(f"tanview: note: {note}", file=sys.stderr, flush=True)


def warn_scenario(s: Scenario) -> Scenario:
    """Print, one line each on stderr, what the checked scenario can run but should not be trusted
    for (sim.scenario_checks.scenario_warnings, against the reorient verdict's target)."""
    from ..sim.scenario_checks import scenario_warnings

    for line in scenario_warnings(s, public.REORIENT_TARGETS["tangent_plane_error_deg"]):
        print(f"tanview: warning: {line}", file=sys.stderr)
    return s


def start_frame_checked(s: Scenario, camera: KinematicCamera | None = None) -> KinematicCamera:
    """Refuse (exit 2, one line) a scenario whose rendered start frame does not give Step 1 four
    whole lights (sim.scenario_checks.check_start_frame), before --out is touched; returns the
    camera that rendered it (for the commands that render the start frame again)."""
    from ..sim.kinematic_camera import KinematicCamera
    from ..sim.scenario_checks import check_start_frame

    cam = KinematicCamera(s) if camera is None else camera
    check_start_frame(s, cam.render(s.initial_q()))
    return cam


def meshcat_from(args: argparse.Namespace) -> Meshcat | None:
    """A live Meshcat server if --meshcat was given (its URL printed), else None. The commands
    start it before --out is touched: a host or port it cannot listen on is bad input, and once
    --force had cleared --out the traceback also cost the earlier run's files."""
    if not getattr(args, "meshcat", False):
        return None
    from ..viz.meshcat import start_meshcat

    try:
        meshcat = start_meshcat(args.meshcat_host, args.meshcat_port)
    except RuntimeError as exc:
        port = "Drake's first free port from 7000" if args.meshcat_port is None else f"port {args.meshcat_port}"
        raise UsageError(
            f"--meshcat cannot listen on host {args.meshcat_host!r}, {port} ({str(exc).rstrip('.')}): "
            "the host must be an interface of this machine ('localhost', its address, or '*' for every one) "
            "and the port free"
        ) from None
    print(f"Meshcat: {meshcat.web_url()}", flush=True)
    return meshcat


@contextlib.contextmanager
def progress_bar(total: float, label: str) -> Iterator[Callable[..., None]]:
    """A tqdm bar on stderr, silent when stderr is not a terminal; yields `update(done, note="")`
    that sets the absolute progress (`done` of `total`)."""
    from tqdm import tqdm

    with tqdm(
        total=total,
        desc=label,
        disable=None,
        leave=True,
        dynamic_ncols=True,
        bar_format="{desc} |{bar:30}| {percentage:5.1f}% {elapsed} {postfix}",
    ) as bar:

        def update(done: float, note: str = "") -> None:
            if note:
                bar.set_postfix_str(note, refresh=False)
            bar.update(min(float(done), total) - bar.n)

        yield update


@contextlib.contextmanager
def quiet_drake_info() -> Iterator[None]:
    """Drake's INFO lines off (e.g. "Meshcat listening for connections at ..." when a Meshcat is
    made only to record a replay nobody connects to); warnings and errors still show. pydrake
    routes its C++ log to Python's `drake` logger and follows that logger's level."""
    log = logging.getLogger("drake")
    old = log.level
    log.setLevel(logging.WARNING)
    try:
        yield
    finally:
        log.setLevel(old)


def recorder_for(s: Scenario, meshcat: Meshcat | None, replay: bool) -> Recorder | None:
    """A viz.meshcat.Recorder when there is a live view or a replay to keep, else None; a Meshcat
    made for the replay alone is made quietly."""
    if not replay and meshcat is None:
        return None
    from ..viz.meshcat import Recorder

    with quiet_drake_info() if meshcat is None else contextlib.nullcontext():
        return Recorder(meshcat, record=replay, scenario=s)


# Argument types: bad values say, in the user's terms, which option wants what (argparse turns an
# ArgumentTypeError into "argument --x: MESSAGE"; _Parser.error in main.py drops that prefix).
def whole_number(
    option: str, minimum: int, maximum: int | None = None, odd: bool = False, why: str = ""
) -> Callable[[str], int]:
    """An argparse `type`: a whole number in [minimum, maximum] (odd if `odd`)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or v < minimum or (maximum is not None and v > maximum) or (odd and v % 2 == 0):
            want = f"{'an odd' if odd else 'a'} whole number >= {minimum}"
            want += f" and <= {maximum}" if maximum is not None else ""
            raise argparse.ArgumentTypeError(f"{option} must be {want}{why}, got {text}")
        return v

    return parse


def real_number(
    option: str,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
) -> Callable[[str], float]:
    """An argparse `type`: a finite number in the interval [low, high] (ends open as asked)."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        ok = math.isfinite(v) and (v > low if low_open else v >= low) and (v < high if high_open else v <= high)
        if not ok:
            number = f"number of {unit}" if unit else "number"
            if math.isinf(low) and math.isinf(high):
                want = f"a finite {number}"
            elif math.isinf(high):
                want = f"a finite {number} {'>' if low_open else '>='} {low:g}"
            else:
                lo = "-inf" if math.isinf(low) else f"{low:g}"
                want = f"a {number} in {'(' if low_open else '['}{lo}, {high:g}{')' if high_open else ']'}"
            raise argparse.ArgumentTypeError(f"{option} must be {want}, got {text}")
        return v

    return parse


def directory(option: str) -> Callable[[str], str]:
    """An argparse `type`: a directory path, not empty (an empty --out would write into the
    working directory, wherever that is)."""

    def parse(text: str) -> str:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"{option} must name a directory, got {text!r}")
        return text

    return parse


def _numbers(text: str, n: int, option: str) -> list[float]:
    parts = [v.strip() for v in str(text).split(",")]
    try:
        vals = [float(v) for v in parts]
    except ValueError:
        vals = []
    if len(vals) != n or not all(np.isfinite(vals)):
        raise UsageError(f"{option} takes {n} comma-separated numbers, got {text!r}")
    return vals


FORCE_HELP = (
    "if --out holds another run's files, delete them first (only the files tanview writes: "
    + ", ".join(outputs.RUN_FILES)
    + "; nothing else is touched); without --force such a "
    "directory is refused"
)


def add_common(p: argparse.ArgumentParser, out_default: str) -> None:
    p.add_argument(
        "--scenario",
        default=None,
        metavar="F",
        help="scenario YAML whose keys override the packaged default (default: the packaged default; "
        "`tanview scenario --describe` lists the keys)",
    )
    p.add_argument(
        "--out",
        default=out_default,
        type=directory("--out"),
        metavar="D",
        help=f"output directory, created if missing (default: {out_default}); the resolved scenario "
        "is written there as scenario.yaml",
    )
    p.add_argument("--force", action="store_true", help=FORCE_HELP)
    p.add_argument(
        "--renderer",
        choices=("vtk", "gl"),
        default=None,
        help="the camera's render engine: 'vtk' (RenderEngineVtk, needs nothing) or 'gl' (RenderEngineGl, "
        "faster, needs an X display: `make xvfb`, then `xvfb-run -a tanview ...`) (default: the scenario's "
        "camera.renderer, vtk)",
    )


def add_meshcat(p: argparse.ArgumentParser) -> None:
    p.add_argument("--meshcat", action="store_true", help="show the run live in Meshcat (its URL is printed)")
    p.add_argument(
        "--meshcat-host",
        default="localhost",
        metavar="HOST",
        help="interface Meshcat listens on (default: localhost; '*' opens it to every interface)",
    )
    p.add_argument(
        "--meshcat-port",
        type=whole_number("--meshcat-port", 1, 65535),
        default=None,
        metavar="PORT",
        help="TCP port of the live Meshcat (default: Drake's choice, the first free from 7000)",
    )


def workers_option() -> Callable[[str], int]:
    """The argparse `type` of --workers: 1 to experiments.workers.max_workers(), saying why."""
    from ..experiments.workers import max_workers, max_workers_reason

    return whole_number("--workers", 1, max_workers(), why=f" ({max_workers_reason()})")


def add_workers(p: argparse.ArgumentParser, help: str) -> argparse.Action:
    """--workers K, bounded by the machine's cores (experiments.workers)."""
    from ..experiments.workers import MAX_WORKERS_PER_CORE, cpu_cores

    bound = (
        f"; at most {MAX_WORKERS_PER_CORE} per core ({MAX_WORKERS_PER_CORE * cpu_cores()} here): each is a CPU-bound "
        "process, so more than the cores only take turns (a note says so), and no more start than there are tasks"
    )
    return p.add_argument("--workers", type=workers_option(), default=1, metavar="K", help=help + bound)


def note_workers(workers: int, tasks: int | None = None) -> None:
    """One line on stderr when not every worker can be busy (more than the cores or the tasks)."""
    from ..experiments.workers import workers_note

    note = workers_note(workers, tasks)
    if note:
        print(f"tanview: note: {note}", file=sys.stderr)


def add_seed(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--seed",
        type=whole_number("--seed", 0),
        default=None,
        metavar="N",
        help="seed of the image noise and of the random draws (default: the scenario's `seed`)",
    )


def add_residual(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--residual",
        choices=("signed", "paper"),
        default=None,
        help="what the controller drives to zero: 'signed' (s_i, regular root) or 'paper' "
        "(Theorem 1's C_i) (default: the scenario's controller.residual)",
    )


def check_writable(path: str | Path, option: str = "--out") -> None:
    """Refuse (UsageError) an output directory that cannot be written: the directory, or its
    nearest existing parent, must take a file. Permission bits do not tell (root passes them, and
    /sys/kernel refused the first file with a traceback): a temporary file is made there and
    removed at once."""
    import tempfile

    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    if not p.is_dir():
        return  # "exists and is not a directory" is said where the directory is prepared
    try:
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot write in {p}: {exc.strerror or exc}") from None


def begin_run(args: argparse.Namespace, s: Scenario, seed: int | None = None) -> tuple[Path, dict]:
    """The run's output directory (refused if it holds another run's files, cleared with --force,
    or cannot be written) with scenario.yaml written in it, and the provenance block for its JSON."""
    check_writable(args.out)
    from ..experiments import accuracy, sweep

    # An accuracy run or a sweep still appending to its runs file: --force would delete it from
    # under it.
    sweep.check_unlocked(Path(args.out) / accuracy.RUNS_NAME)
    sweep.check_unlocked(Path(args.out) / sweep.RESULTS_NAME)
    if getattr(args, "resume", False):
        if getattr(args, "force", False):
            raise UsageError("--resume keeps the runs in --out and --force deletes them: pass one of them")
        check_resumable(Path(args.out), s)
        out = outputs.prepare_dir(args.out)  # the earlier run's files are what it resumes
    else:
        try:
            out = outputs.prepare_run_dir(args.out, force=getattr(args, "force", False))
        except outputs.OutputError as exc:
            runs = Path(args.out) / "accuracy_runs.jsonl"
            if hasattr(args, "resume") and runs.is_file():
                # An interrupted accuracy run left its runs file: --resume continues it.
                raise outputs.OutputError(f"{exc}, or --resume to continue its runs ({runs.name})") from None
            raise
    started = time.time()
    outputs.write_scenario(out, s)
    return out, outputs.provenance(getattr(args, "argv", None), s.seed if seed is None else seed, started)


def check_resumable(out: Path, s: Scenario) -> None:
    """--resume continues the run in `out` before anything there is rewritten: its runs file must be
    one (experiments.sweep.resume_keys) and its scenario.yaml, if any, the scenario resolved now."""
    from ..experiments import accuracy, sweep
    from ..sim.scenario import load_scenario

    if out.exists() and not out.is_dir():
        raise UsageError(f"output path exists and is not a directory: {out}")
    sweep.resume_keys(out / accuracy.RUNS_NAME)
    earlier = out / "scenario.yaml"
    if earlier.is_file() and load_scenario(earlier) != s:
        raise UsageError(
            f"--resume: {earlier} is another scenario than the one given now (--scenario, --seed, --residual): "
            "resume with the same, or pass another --out"
        )


def _provenance(s: Scenario, seed: int | None = None) -> dict:
    """Provenance of a run started from Python (no command line)."""
    return outputs.provenance(None, s.seed if seed is None else seed, time.time())


# ---------------------------------------------------------------------------------------------
# Experiment + figures + files, callable without argparse (examples, tests). Each writes
# scenario.yaml and its JSON with `provenance` (given by the CLI; made here when called from Python)
# and `verdict`, and returns the public JSON with the printable "table".
def render_and_report(s: Scenario, out_dir: str | Path, provenance: dict | None = None) -> dict:
    """`tanview render`: the initial image with the tracked lights (render.png), the per-light
    error table and render.json."""
    from ..experiments import render

    out = outputs.prepare_dir(out_dir)
    outputs.write_scenario(out, s)
    report = render.render_tracked(s, out)
    data = public.render_json(report, render.match_to_truth(report["uv"], report["truth"]))
    data["verdict"] = public.render_verdict(data)
    data["provenance"] = provenance or _provenance(s)
    outputs.write_json(out / "render.json", data)
    data["table"] = report["table"] + "\n" + public.verdict_table(data["verdict"])
    return data


def reorient_and_report(
    s: Scenario,
    out_dir: str | Path,
    meshcat: Meshcat | None = None,
    replay: bool = True,
    provenance: dict | None = None,
) -> dict:
    """`tanview reorient`: run Steps 1-8, write summary.json, initial.png, final.png, the report
    figure (report.png) and, with `replay`, the Meshcat replay (replay.html); `meshcat` watches the
    run live (then paced at real time). Returns the summary with a printable "table"."""
    from ..experiments import reorient
    from ..viz import plots

    out = outputs.prepare_dir(out_dir)
    outputs.write_scenario(out, s)
    recorder = recorder_for(s, meshcat, replay)
    with progress_bar(1.0, "reorient") as update:
        r = reorient.reorient(
            s,
            diagram_hook=None if recorder is None else recorder.hook,
            before_run=None if recorder is None else recorder.start,
            after_run=None if recorder is None else (lambda d, ctx: recorder.finish()),
            realtime_rate=1.0 if meshcat is not None else None,
            on_progress=update,
        )
    files = {"scenario_file": "scenario.yaml"}
    if r.get("_image0") is not None:
        outputs.write_png(out / "initial.png", r["_image0"])
        files["initial_image"] = "initial.png"
    if r.get("_image_final") is not None:
        outputs.write_png(out / "final.png", r["_image_final"])
        files["final_image"] = "final.png"
    outputs.save_figure(out / "report.png", plots.run_report(r))
    files["report"] = "report.png"
    if recorder is not None and replay:
        outputs.write_bytes(out / "replay.html", recorder.static_html().encode())
        files["replay"] = "replay.html"
    summary = public.reorient_json(r)
    summary.update(files)
    summary["verdict"] = public.reorient_verdict(summary)
    summary["provenance"] = provenance or _provenance(s)
    outputs.write_json(out / "summary.json", summary)
    summary["table"] = public.reorient_table(summary, out)
    return summary


def fig4_and_figures(
    s: Scenario,
    out_dir: str | Path,
    n: int = 41,
    span_deg: float = 20.0,
    meshcat: Meshcat | None = None,
    provenance: dict | None = None,
) -> dict:
    """`tanview fig4`: the grids and the run (experiments.fig4.run_fig4, which writes the data),
    then Figure 4(a),(b) (fig4_ab.png), the valleys (fig4_valleys.png) and (c)-(f) (fig4_cf.png);
    fig4.json gets the verdict and the provenance. Returns the key numbers."""
    from ..experiments import fig4
    from ..viz import fig4_figures

    out = outputs.prepare_dir(out_dir)
    outputs.write_scenario(out, s)
    with progress_bar(2 * n * n, "fig4") as update:
        res = fig4.run_fig4(
            s, out, n=n, span_deg=span_deg, meshcat=meshcat, on_progress=lambda done, total: update(done)
        )
    outputs.save_figure(out / "fig4_ab.png", fig4_figures.figure_surfaces(res.row_aligned))
    outputs.save_figure(out / "fig4_valleys.png", fig4_figures.figure_valleys(res.row_aligned))
    outputs.save_figure(out / "fig4_cf.png", fig4_figures.figure_run(res.run_grid, res.run))
    key = dict(res.key)
    if "strategy_run" in key and not public.measures_rod(res.run):
        key["strategy_run"] = dict(key["strategy_run"], rod_angle_deg=None)
    key["verdict"] = public.fig4_verdict(key)
    key["provenance"] = provenance or _provenance(s)
    outputs.write_json(out / "fig4.json", key)
    return key


def accuracy_and_figure(
    s: Scenario,
    out_dir: str | Path,
    runs: int,
    workers: int,
    camera: str,
    noise_px: float,
    seed: int,
    meshcat: Meshcat | None = None,
    provenance: dict | None = None,
    resume: bool = False,
    box: str = "full",
) -> dict:
    """`tanview accuracy`: the runs (accuracy_runs.jsonl as they finish; accuracy.json, rewritten
    in its public form with the verdict and provenance), then Figure 4(j) for run 0 (fig4j.png).
    `resume`: keep the runs already in accuracy_runs.jsonl. Returns the result."""
    from ..experiments import accuracy, fig4
    from ..viz import fig4_figures

    out = outputs.prepare_dir(out_dir)
    outputs.write_scenario(out, s)
    with progress_bar(runs, f"accuracy ({camera})") as update:
        done = []

        def on_result(rec: dict) -> None:
            done.append(rec)
            update(len(done), f"run {rec['run']}: {rec['joint_error_deg']:.3f} deg")

        res = accuracy.accuracy_experiment(
            s,
            out,
            n_runs=runs,
            workers=workers,
            camera=camera,
            noise_px=noise_px,
            seed=seed,
            on_result=on_result,
            meshcat=meshcat,
            resume=resume,
            box=box,
        )
    data = public.accuracy_json(res)
    data["verdict"] = public.accuracy_verdict(res, s.image_noise_std)
    data["provenance"] = provenance or _provenance(s, seed)
    outputs.write_json(out / "accuracy.json", data)
    try:
        g = fig4.goal_grid(s, res["goal_joints_deg"])
        outputs.save_figure(out / "fig4j.png", fig4_figures.figure_4j(g, res))
    except Exception as exc:  # the figure is a view of the data; the data is already written
        print(f"tanview: warning: Figure 4(j) not drawn: {exc}")
    data["table"] = public.verdict_table(data["verdict"])
    return data


def explore_and_figures(
    s: Scenario,
    out_dir: str | Path,
    range_deg: float = 60.0,
    comparison_deg: float = 10.0,
    sample_every: int = 3,
    meshcat: Meshcat | None = None,
    camera: KinematicCamera | None = None,
    replay: bool = True,
    provenance: dict | None = None,
) -> dict:
    """`tanview explore`: re-orientation, the tangential motion and the comparison, their analysis,
    explore.json (with the verdict and provenance), the figures and (with `replay`) replay.html.
    Returns what was written to explore.json, with the printable "table"."""
    from ..experiments import explore

    out = outputs.prepare_dir(out_dir)
    outputs.write_scenario(out, s)
    recorder = recorder_for(s, meshcat, replay)
    with progress_bar(1.0, "explore") as update:
        res = explore.run_explore(
            s,
            range_deg=range_deg,
            comparison_deg=comparison_deg,
            sample_every=sample_every,
            on_progress=update,
            camera=camera,
            diagram_hook=None if recorder is None else recorder.hook,
            before_run=None if recorder is None else recorder.start,
            after_run=None if recorder is None else (lambda d, ctx: recorder.finish()),
            realtime_rate=1.0 if meshcat is not None else None,
        )
    if recorder is not None and replay:
        res["_replay_html"] = recorder.static_html()
    data = explore.write_outputs(res, out)
    if data.get("samples"):
        from ..viz import explore_figures

        for name, file, draw in (
            ("stationarity", "explore.png", explore_figures.figure_stationarity),
            ("curvature", "curvature.png", explore_figures.figure_curvature),
        ):
            outputs.save_figure(out / file, draw(data))
            data["figures"][name] = file
    data = public.explore_json(data)
    data["scenario_file"] = "scenario.yaml"
    data["verdict"] = public.explore_verdict(data, comparison_deg)
    data["provenance"] = provenance or _provenance(s)
    outputs.write_json(out / "explore.json", data)
    data["table"] = public.verdict_table(data["verdict"])
    return data


# ---------------------------------------------------------------------------------------------
# argparse handlers: check everything that can be known before a run, then prepare --out.
def cmd_render(args: argparse.Namespace) -> int:
    s = scenario_from(args)
    out, prov = begin_run(args, s)
    report = render_and_report(s, out, provenance=prov)
    print(report["table"])
    from ..sim.scenario_checks import MIN_VISIBLE_LIGHTS

    if report["lights_tracked"] < MIN_VISIBLE_LIGHTS:
        # render shows a start the other commands refuse; it said "0/4 tracked" and not why.
        try:
            start_frame_checked(s)
        except ScenarioError as exc:
            note = f"tanview: note: reorient, explore, fig4 and rendered accuracy refuse this start: {exc}"
            print(note, file=sys.stderr)
    return 0


def cmd_reorient(args: argparse.Namespace) -> int:
    s = scenario_from(args)
    start_frame_checked(s)
    meshcat = meshcat_from(args)
    out, prov = begin_run(args, s)
    summary = reorient_and_report(s, out, meshcat=meshcat, replay=not args.no_replay, provenance=prov)
    print(summary["table"])
    print_step3_warnings(summary.get("tangent_fit"))
    return 0 if summary["converged"] else 1


def print_step3_warnings(tangent_fit: dict | None) -> None:
    """Step 3's warnings on its tangent (its record's `warning`: summary.json's `tangent_fit`,
    explore.json's `contour_point`: a curvature change along the arc, an outline blended with the
    arm, a tangent less certain than the target), one line each on stderr."""
    warning = (tangent_fit or {}).get("warning") or ""
    for line in filter(None, warning.split("; ")):
        print(f"tanview: warning: {line}", file=sys.stderr)


def cmd_fig4(args: argparse.Namespace) -> int:
    s = scenario_from(args)
    start_frame_checked(s)
    meshcat = meshcat_from(args)
    out, prov = begin_run(args, s)
    key = fig4_and_figures(s, out, n=args.grid, span_deg=args.span, meshcat=meshcat, provenance=prov)
    print(
        f"|C| at the initial pose {key['norm_at_initial_pose']:.3e}, over the grid max "
        f"{key['norm_at_initial_over_max']:.3e}; grid minimum at joints 5, 6 = "
        + ", ".join(f"{q:.2f}" for q in key["min_at_joints_deg"])
        + " deg"
    )
    print(public.verdict_table(key["verdict"]))
    print(f"outputs in {out}")
    return 0


def cmd_accuracy(args: argparse.Namespace) -> int:
    s = scenario_from(args)
    if args.camera == "rendered":
        # The runs start elsewhere, but how the lights render (intensity, noise) is the scenario's.
        start_frame_checked(s)
    seed = s.seed if args.seed is None else args.seed
    meshcat = meshcat_from(args)
    out, prov = begin_run(args, s, seed=seed)
    if args.workers > 1:
        note_workers(args.workers, args.runs)
    try:
        res = accuracy_and_figure(
            s,
            out,
            args.runs,
            args.workers,
            args.camera,
            args.noise_px,
            seed,
            meshcat=meshcat,
            provenance=prov,
            resume=args.resume,
            box=args.box,
        )
    except KeyboardInterrupt:
        from ..experiments import accuracy, sweep

        done = len(sweep.read_results(out / accuracy.RUNS_NAME))
        print(
            f"tanview: {done} runs recorded in {out / accuracy.RUNS_NAME}; continue with --resume (the same options)",
            file=sys.stderr,
        )
        raise
    summ = res["summary"]
    print(
        f"{summ['runs']} runs ({args.camera}, residual {res['residual']}): joint error median "
        f"{summ['median_joint_error_deg']:.3f} deg, max {summ['max_joint_error_deg']:.3f} deg; tangent-plane error "
        f"median {summ['median_tangent_plane_error_deg']:.3f} deg; median {summ['median_control_updates']:g} "
        f"updates; {summ['wall_time_s']:.1f} s"
    )
    for f in summ.get("failed_runs", []):
        print(f"run {f['run']} failed: {public.short_reason(f['reason'])}")
    print(res["table"])
    print(f"outputs in {out}")
    return 0 if summ["converged_fraction"] == 1.0 else 1


def explore_scenario(args: argparse.Namespace) -> Scenario:
    """The scenario with --point / --tangent-angle / --line applied (they override contour_point),
    checked once, after them: a scenario file's own point, which they replace, is not judged."""

    def adjust(s: Scenario) -> None:
        cp = s.contour_point
        w, h = s.camera.width, s.camera.height
        for option, text in (("--point", args.point), ("--line", args.line)):
            if text is None:
                continue
            vals = _numbers(text, 2 if option == "--point" else 3, option)
            if not (0 <= vals[0] <= w - 1 and 0 <= vals[1] <= h - 1):
                raise UsageError(
                    f"{option} {vals[0]:g},{vals[1]:g} is outside the {w}x{h} image "
                    f"(x in [0, {w - 1}], y in [0, {h - 1}] pixels)"
                )
            if option == "--line" and not -180.0 <= vals[2] <= 180.0:
                raise UsageError(f"--line's angle must be a number of degrees in [-180, 180], got {vals[2]:g}")
            if option == "--point":
                cp.mode, cp.point_px = "image_point", vals
            else:
                cp.mode, cp.point_px, cp.tangent_angle_deg = "image_line", vals[:2], vals[2]
        if args.tangent_angle is not None:
            cp.mode, cp.tangent_angle_deg = "tangent_angle", float(args.tangent_angle)

    return scenario_from(args, adjust)


def cmd_explore(args: argparse.Namespace) -> int:
    from ..experiments import explore
    from ..sim.kinematic_camera import KinematicCamera
    from ..vision import contour_point

    s = explore_scenario(args)
    # Check the initial image before anything runs: four whole lights, a point Step 3 can use.
    cam = start_frame_checked(s, KinematicCamera(s))
    try:
        explore.check_contour_point(s, camera=cam)
    except contour_point.ContourError as exc:
        raise UsageError(f"contour point: {exc}") from None
    meshcat = meshcat_from(args)
    out, prov = begin_run(args, s)
    data = explore_and_figures(
        s,
        out,
        args.range,
        args.comparison,
        args.sample_every,
        meshcat,
        cam,
        replay=not args.no_replay,
        provenance=prov,
    )
    print_step3_warnings(data.get("contour_point"))
    if not data.get("converged"):
        print(f"re-orientation failed: {public.short_reason(data.get('reason'))}")
        print(f"outputs in {out}")
        return 1
    summ = data.get("summary", {})
    pk = summ.get("curvature_peak_turntable_deg") or {}
    peak = [(pk.get(k) or {}).get("model_peak_over_full_turn_deg") for k in ("measured", "predicted")]
    if all(v is not None for v in peak):
        print(
            f"largest apparent curvature over a full turn at turntable {peak[0]:.1f} deg (measured fit), "
            f"{peak[1]:.1f} deg (predicted)"
        )
    if summ.get("range_clipped"):
        print("the turntable range was clipped by joint 4's limits")
    print(data["table"])
    print(f"outputs in {out}")
    return 0


# ---------------------------------------------------------------------------------------------
# What `tanview CMD --help` says above the options: what the command does, what it writes and
# how long it takes (a researcher's first question before a 2-minute run), and its exit codes.
EXIT_CODES = (
    "Exit 0 done, 1 the strategy failed (the outputs say why), 2 bad input (one line, nothing written), 130 Ctrl-C."
)
DESCRIPTIONS = {
    "render": "Render the camera's image at the scenario's start pose (initial_joints_deg), track the lights "
    "in it (Step 1) and compare them with their true projections. A few seconds. Writes render.json, "
    "render.png and scenario.yaml in --out. " + EXIT_CODES,
    "reorient": "Run the paper's Object Re-Orientation Strategy (Steps 1-8) in the rendered camera: "
    "Step 2's joint-4 sweep, Step 3's contour tangent at p, the Broyden servo of joints 5 and 6 to C = 0, "
    "Step 8's view restoration. About 25 s of simulated time, 1-2 min on one core. Writes summary.json "
    "(the figures, a verdict against the README's targets), initial.png, final.png, report.png, replay.html "
    "and scenario.yaml in --out. " + EXIT_CODES,
    "fig4": "Figure 4(a)-(f): C1 and C2 over a grid of joints 5 and 6 about the start pose (projected "
    "lights, no rendering), then one rendered re-orientation over them. Minutes. Writes fig4.json, "
    "fig4_*.npz, fig4_*.png and scenario.yaml in --out. " + EXIT_CODES,
    "accuracy": "Figure 4(g)-(j): --runs re-orientations from random starts about the goal (joints 5, 6 within "
    "+-45 deg), each error measured against ground truth. Rendered: 1-2 min a run on one core; "
    "projected: seconds. Writes accuracy.json, accuracy_runs.jsonl (one record a run as it finishes; "
    "--resume continues after Ctrl-C), fig4j.png and scenario.yaml in --out. " + EXIT_CODES,
    "explore": "Re-orient (Steps 1-8), then turn the turntable (joint 4) about T_p(S) and compare with a "
    "turn of joint 5: how stationary the rim stays and how the contour curvature changes. A few minutes. "
    "Writes explore.json, explore.png, curvature.png, replay.html and scenario.yaml in --out. " + EXIT_CODES,
}


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register render, reorient, fig4, accuracy and explore with their options."""
    p = sub.add_parser(
        "render",
        help="render the initial image (the scenario's initial pose) with the tracked "
        "lights and their error against the true projections",
        description=DESCRIPTIONS["render"],
    )
    add_common(p, "out/render")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser(
        "reorient", help="run the Object Re-Orientation Strategy (Steps 1-8)", description=DESCRIPTIONS["reorient"]
    )
    add_common(p, "out/reorient")
    add_seed(p)
    add_residual(p)
    p.add_argument("--no-replay", action="store_true", help="do not write replay.html (default: write it)")
    add_meshcat(p)
    p.set_defaults(func=cmd_reorient)

    p = sub.add_parser(
        "fig4",
        help="Figure 4(a)-(f): C1, C2 over joints 5 and 6, and one run over them",
        description=DESCRIPTIONS["fig4"],
    )
    add_common(p, "out/fig4")
    p.add_argument(
        "--grid",
        type=whole_number("--grid", 3, 201, odd=True, why=" (the initial pose is the centre)"),
        default=41,
        metavar="N",
        help="grid points per joint, odd (default: 41)",
    )
    p.add_argument(
        "--span",
        type=real_number("--span", 0.0, 60.0, low_open=True, unit="degrees"),
        default=20.0,
        metavar="DEG",
        help="grid half-width on joints 5 and 6, in degrees, in (0, 60] (default: 20)",
    )
    add_meshcat(p)
    p.set_defaults(func=cmd_fig4)

    p = sub.add_parser(
        "accuracy",
        help="re-orientation accuracy from random starts (Figure 4(g)-(j))",
        description=DESCRIPTIONS["accuracy"],
    )
    add_common(p, "out/accuracy")
    p.add_argument(
        "--runs",
        type=whole_number("--runs", 1, MAX_TRIALS),
        default=20,
        metavar="N",
        help="number of runs from random starts (default: 20)",
    )
    add_workers(p, "worker processes; results do not depend on it (default: 1)")
    add_residual(p)
    p.add_argument(
        "--camera",
        choices=("rendered", "projected"),
        default="rendered",
        help="'rendered': tracked lights in rendered images; 'projected': the true projections plus "
        "--noise-px of noise, no rendering (default: rendered)",
    )
    p.add_argument(
        "--noise-px",
        type=real_number("--noise-px", 0.0, unit="pixels"),
        default=0.05,
        metavar="PX",
        help="pixel noise (standard deviation) of --camera projected, in pixels, >= 0 "
        "(default: 0.05, the rendered tracker's measured error)",
    )
    p.add_argument(
        "--box",
        choices=("visible", "full"),
        default="full",
        help="where the starts are drawn (joints 5, 6 within +-45 deg of the goal): 'full' is the paper's "
        "whole box, refusing only poses beyond the joint limits; 'visible' redraws those that would hide "
        "a light during Step 2's sweep, as before the tracker handled occlusion (default: full)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the runs already recorded in --out (accuracy_runs.jsonl) for the same scenario and "
        "options, and run the rest, as `tanview sweep --resume` (default: start afresh)",
    )
    add_seed(p)
    add_meshcat(p)
    p.set_defaults(func=cmd_accuracy)

    p = sub.add_parser(
        "explore",
        help="re-orientation, then tangential viewpoint control by the turntable "
        "(joint 4) and a comparison on joint 5: rim stationarity and contour curvature",
        description=DESCRIPTIONS["explore"],
    )
    add_common(p, "out/explore")
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--point",
        metavar="X,Y",
        default=None,
        help="p: the contour point nearest this image location (pixels, inside the image; snapped to "
        "the silhouette) (default: the scenario's contour_point)",
    )
    g.add_argument(
        "--tangent-angle",
        metavar="DEG",
        type=real_number("--tangent-angle", -180.0, 180.0, unit="degrees"),
        default=None,
        help="p: the smooth contour point whose tangent has this angle (degrees, 0 = image row, "
        "+ down-right) (default: the scenario's contour_point)",
    )
    g.add_argument(
        "--line",
        metavar="X,Y,DEG",
        default=None,
        help="the plane whose image is the line through (X, Y) (pixels) at DEG (degrees); no contour "
        "needed (default: the scenario's contour_point)",
    )
    p.add_argument(
        "--range",
        type=real_number("--range", 0.0, 180.0, low_open=True, unit="degrees"),
        default=60.0,
        metavar="DEG",
        help="turntable (joint 4) range either side of its restored value, in degrees, "
        "in (0, 180] (default: 60; clipped by the joint limits)",
    )
    p.add_argument(
        "--comparison",
        type=real_number("--comparison", 0.0, 45.0, unit="degrees"),
        default=10.0,
        metavar="DEG",
        help="joint 5 range either side for the comparison, in degrees, in [0, 45] (default: 10; 0 = no comparison)",
    )
    p.add_argument("--no-replay", action="store_true", help="do not write replay.html (default: write it)")
    p.add_argument(
        "--sample-every",
        type=whole_number("--sample-every", 1),
        default=3,
        metavar="N",
        help="analyse every N-th camera frame (default: 3)",
    )
    add_meshcat(p)
    p.set_defaults(func=cmd_explore)
