"""The `tanview` sub-commands: each checks its arguments, runs its experiment (experiments/),
draws the experiment's figures (viz/) and saves them through experiments/outputs, and prints its
key numbers. Meshcat (live view and replay) is made here and handed to the experiments as hooks.

Heavy modules (Drake, matplotlib) are imported inside the commands so that `tanview --help` and
bad input answer at once."""
from __future__ import annotations

import argparse
import contextlib
import json
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from ..experiments import outputs
from ..sim.scenario import Scenario
from .errors import UsageError


# ---------------------------------------------------------------------------------------------
# Shared by the commands
def scenario_from(args: argparse.Namespace) -> Scenario:
    """The --scenario file (or the packaged default) with --seed and --residual applied, checked
    (values, and what can be known before simulating) before anything is built."""
    from ..sim.scenario import load_scenario
    from ..sim.scenario_checks import check_scenario
    s = load_scenario(args.scenario)
    if getattr(args, "seed", None) is not None:
        s.seed = int(args.seed)
    if getattr(args, "residual", None):
        s.controller.residual = args.residual
    return check_scenario(s)


def meshcat_from(args: argparse.Namespace):
    """A live Meshcat server if --meshcat was given (its URL printed), else None."""
    if not getattr(args, "meshcat", False):
        return None
    from ..viz.meshcat import start_meshcat
    meshcat = start_meshcat(args.meshcat_host, args.meshcat_port)
    print(f"Meshcat: {meshcat.web_url()}", flush=True)
    return meshcat


@contextlib.contextmanager
def progress_bar(total: float, label: str) -> Iterator[Callable[..., None]]:
    """A tqdm bar on stderr, silent when stderr is not a terminal; yields `update(done, note="")`
    that sets the absolute progress (`done` of `total`)."""
    from tqdm import tqdm
    with tqdm(total=total, desc=label, disable=None, leave=True, dynamic_ncols=True,
              bar_format="{desc} |{bar:30}| {percentage:5.1f}% {elapsed} {postfix}") as bar:
        def update(done: float, note: str = "") -> None:
            if note:
                bar.set_postfix_str(note, refresh=False)
            bar.update(min(float(done), total) - bar.n)
        yield update


def _positive_int(text: str) -> int:
    v = int(text)
    if v < 1:
        raise ValueError(text)
    return v


def _numbers(text: str, n: int, option: str) -> list[float]:
    parts = [v.strip() for v in str(text).split(",")]
    try:
        vals = [float(v) for v in parts]
    except ValueError:
        vals = []
    if len(vals) != n or not all(np.isfinite(vals)):
        raise UsageError(f"{option} takes {n} comma-separated numbers, got {text!r}")
    return vals


def add_common(p: argparse.ArgumentParser, out_default: str) -> None:
    p.add_argument("--scenario", default=None, help="scenario YAML (default: the packaged default)")
    p.add_argument("--out", default=out_default, help="output directory")


def add_meshcat(p: argparse.ArgumentParser) -> None:
    p.add_argument("--meshcat", action="store_true", help="show the run live in Meshcat")
    p.add_argument("--meshcat-host", default="localhost",
                   help="interface Meshcat listens on (default localhost; '*' opens it to every interface)")
    p.add_argument("--meshcat-port", type=int, default=None)


# ---------------------------------------------------------------------------------------------
# Experiment + figures + files, callable without argparse (examples, tests)
def render_and_report(s: Scenario, out_dir) -> dict:
    """`tanview render`: the initial image with the tracked lights, and the error table."""
    from ..experiments import render
    return render.render_tracked(s, out_dir)


def reorient_and_report(s: Scenario, out_dir, meshcat=None, replay: bool = True) -> dict:
    """`tanview reorient`: run Steps 1-8, write summary.json, initial.png, final.png, the report
    figure (report.png) and, with `replay`, the Meshcat replay (replay.html); `meshcat` watches the
    run live (then paced at real time). Returns the summary with a printable "table"."""
    from ..experiments import reorient
    from ..viz import plots
    out = outputs.prepare_dir(out_dir)
    recorder = None
    if replay or meshcat is not None:
        from ..viz.meshcat import Recorder
        recorder = Recorder(meshcat, record=replay, scenario=s)
    with progress_bar(1.0, "reorient") as update:
        r = reorient.reorient(s, diagram_hook=None if recorder is None else recorder.hook,
                              before_run=None if recorder is None else recorder.start,
                              after_run=None if recorder is None else (lambda d, ctx: recorder.finish()),
                              realtime_rate=1.0 if meshcat is not None else None, on_progress=update)
    outputs.save_figure(out / "report.png", plots.run_report(r))
    files = {"report": "report.png"}
    if recorder is not None and replay:
        outputs.write_bytes(out / "replay.html", recorder.static_html().encode())
        files["replay"] = "replay.html"
    summary = reorient.write_run(r, out, files)
    summary["table"] = reorient.table(summary, out)
    return summary


def fig4_and_figures(s: Scenario, out_dir, n: int = 41, span_deg: float = 20.0, meshcat=None) -> dict:
    """`tanview fig4`: the grids and the run (experiments.fig4.run_fig4, which writes the data),
    then Figure 4(a),(b) (fig4_ab.png), the valleys (fig4_valleys.png) and (c)-(f) (fig4_cf.png).
    Returns the key numbers."""
    from ..experiments import fig4
    from ..viz import fig4_figures
    with progress_bar(2 * n * n, "fig4") as update:
        res = fig4.run_fig4(s, out_dir, n=n, span_deg=span_deg, meshcat=meshcat,
                            on_progress=lambda done, total: update(done))
    out = Path(out_dir)
    outputs.save_figure(out / "fig4_ab.png", fig4_figures.figure_surfaces(res.row_aligned))
    outputs.save_figure(out / "fig4_valleys.png", fig4_figures.figure_valleys(res.row_aligned))
    outputs.save_figure(out / "fig4_cf.png", fig4_figures.figure_run(res.run_grid, res.run))
    return res.key


def accuracy_and_figure(s: Scenario, out_dir, runs: int, workers: int, camera: str, noise_px: float, seed: int,
                        meshcat=None) -> dict:
    """`tanview accuracy`: the runs (accuracy.json), then Figure 4(j) for run 0 (fig4j.png).
    Returns the result."""
    from ..experiments import accuracy, fig4
    from ..viz import fig4_figures
    with progress_bar(runs, f"accuracy ({camera})") as update:
        done = []

        def on_result(rec: dict) -> None:
            done.append(rec)
            update(len(done), f"run {rec['run']}: {rec['joint_error_deg']:.3f} deg")
        res = accuracy.accuracy_experiment(s, out_dir, n_runs=runs, workers=workers, camera=camera,
                                           noise_px=noise_px, seed=seed, on_result=on_result, meshcat=meshcat)
    try:
        g = fig4.goal_grid(s, res["goal_joints_deg"])
        outputs.save_figure(Path(out_dir) / "fig4j.png", fig4_figures.figure_4j(g, res))
    except Exception as exc:  # the figure is a view of the data; the data is already written
        print(f"tanview: warning: Figure 4(j) not drawn: {exc}")
    return res


def explore_and_figures(s: Scenario, out_dir, range_deg: float = 60.0, comparison_deg: float = 10.0,
                        sample_every: int = 3, meshcat=None, camera=None, replay: bool = True) -> dict:
    """`tanview explore`: re-orientation, the tangential motion and the comparison, their analysis,
    explore.json, the figures and (with `replay`) replay.html. Returns what write_outputs wrote."""
    from ..experiments import explore
    out = outputs.prepare_dir(out_dir)
    recorder = None
    if replay or meshcat is not None:
        from ..viz.meshcat import Recorder
        recorder = Recorder(meshcat, record=replay, scenario=s)
    with progress_bar(1.0, "explore") as update:
        res = explore.run_explore(s, range_deg=range_deg, comparison_deg=comparison_deg, sample_every=sample_every,
                                  on_progress=update, camera=camera,
                                  diagram_hook=None if recorder is None else recorder.hook,
                                  before_run=None if recorder is None else recorder.start,
                                  after_run=None if recorder is None else (lambda d, ctx: recorder.finish()),
                                  realtime_rate=1.0 if meshcat is not None else None)
    if recorder is not None and replay:
        res["_replay_html"] = recorder.static_html()
    data = explore.write_outputs(res, out)
    if data.get("samples"):
        from ..viz import explore_figures
        for name, file, draw in (("stationarity", "explore.png", explore_figures.figure_stationarity),
                                 ("curvature", "curvature.png", explore_figures.figure_curvature)):
            outputs.save_figure(out / file, draw(data))
            data["figures"][name] = file
        outputs.write_json(out / "explore.json", data)
    return data


# ---------------------------------------------------------------------------------------------
# argparse handlers
def cmd_render(args: argparse.Namespace) -> int:
    report = render_and_report(scenario_from(args), args.out)
    print(report["table"])
    return 0


def cmd_reorient(args: argparse.Namespace) -> int:
    s = scenario_from(args)
    summary = reorient_and_report(s, args.out, meshcat=meshcat_from(args), replay=not args.no_replay)
    print(summary["table"])
    return 0 if summary["converged"] else 1


def cmd_fig4(args: argparse.Namespace) -> int:
    if args.grid < 3 or args.grid % 2 == 0:
        raise UsageError("--grid must be an odd number >= 3 (the initial pose is the centre)")
    if not 0 < args.span <= 60:
        raise UsageError("--span must be in (0, 60] degrees")
    s = scenario_from(args)
    key = fig4_and_figures(s, args.out, n=args.grid, span_deg=args.span, meshcat=meshcat_from(args))
    print(json.dumps({k: key[k] for k in ("norm_at_initial_pose", "norm_at_initial_over_max", "min_at_joints_deg",
                                          "initial_joints_deg")}, indent=1))
    print(f"outputs in {args.out}")
    return 0


def cmd_accuracy(args: argparse.Namespace) -> int:
    if args.noise_px < 0:
        raise UsageError("--noise-px must be >= 0")
    s = scenario_from(args)
    res = accuracy_and_figure(s, args.out, args.runs, args.workers, args.camera, args.noise_px,
                              s.seed if args.seed is None else args.seed, meshcat=meshcat_from(args))
    print(json.dumps(res["summary"], indent=1))
    print(f"outputs in {args.out}")
    return 0 if res["summary"]["converged_fraction"] == 1.0 else 1


def explore_scenario(args: argparse.Namespace) -> Scenario:
    """The scenario with --point / --tangent-angle / --line applied (they override contour_point)."""
    from ..sim.scenario_checks import check_scenario
    if not 0 < args.range <= 180:
        raise UsageError("--range must be in (0, 180] degrees")
    if not 0 <= args.comparison <= 45:
        raise UsageError("--comparison must be in [0, 45] degrees")
    s = scenario_from(args)
    cp = s.contour_point
    if args.point is not None:
        cp.mode, cp.point_px = "image_point", _numbers(args.point, 2, "--point")
    elif args.tangent_angle is not None:
        if not np.isfinite(args.tangent_angle):
            raise UsageError("--tangent-angle must be a finite angle in degrees")
        cp.mode, cp.tangent_angle_deg = "tangent_angle", float(args.tangent_angle)
    elif args.line is not None:
        x, y, a = _numbers(args.line, 3, "--line")
        cp.mode, cp.point_px, cp.tangent_angle_deg = "image_line", [x, y], a
    return check_scenario(s)


def cmd_explore(args: argparse.Namespace) -> int:
    from ..experiments import explore
    from ..sim.kinematic_camera import KinematicCamera
    from ..vision import contour_point
    s = explore_scenario(args)
    # Check the initial image before anything runs: the point must be usable by Step 3.
    cam = KinematicCamera(s)
    try:
        explore.check_contour_point(s, camera=cam)
    except contour_point.ContourError as exc:
        raise UsageError(f"contour point: {exc}") from None
    data = explore_and_figures(s, args.out, args.range, args.comparison, args.sample_every, meshcat_from(args),
                               cam, replay=not args.no_replay)
    summ = data.get("summary", {})
    if not data.get("converged"):
        print(f"re-orientation failed: {data.get('reason', '')}")
        print(f"outputs in {args.out}")
        return 1
    keys = ("max_rim_angle_deg", "max_abs_silhouette_distance_px", "triangulation_rms_px",
            "comparison_max_rim_angle_deg", "range_clipped")
    shown = {k: summ.get(k) for k in keys}
    ce = summ.get("curvature_error", {})
    shown["curvature_error_median_max"] = [ce.get("median_abs_rel"), ce.get("max_abs_rel")]
    pk = summ.get("curvature_peak_turntable_deg", {})
    shown["curvature_peak_in_range_deg_measured_predicted"] = [(pk.get("measured") or {}).get("model_max_deg"),
                                                               (pk.get("predicted") or {}).get("model_max_deg")]
    shown["curvature_peak_full_turn_deg_measured_predicted"] = [
        (pk.get("measured") or {}).get("model_peak_over_full_turn_deg"),
        (pk.get("predicted") or {}).get("model_peak_over_full_turn_deg")]
    print(json.dumps(outputs._jsonable(shown), indent=1))
    print(f"outputs in {args.out}")
    return 0


# ---------------------------------------------------------------------------------------------
def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register render, reorient, fig4, accuracy and explore with their options."""
    p = sub.add_parser("render", help="render the nominal image with tracked lights")
    add_common(p, "out/render")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("reorient", help="run the Object Re-Orientation Strategy (Steps 1-8)")
    add_common(p, "out/reorient")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--residual", choices=("signed", "paper"), default=None)
    p.add_argument("--no-replay", action="store_true", help="do not write replay.html")
    add_meshcat(p)
    p.set_defaults(func=cmd_reorient)

    p = sub.add_parser("fig4", help="Figure 4(a)-(f): C1, C2 over joints 5 and 6, and one run over them")
    add_common(p, "out/fig4")
    p.add_argument("--grid", type=_positive_int, default=41, help="grid points per joint (default 41)")
    p.add_argument("--span", type=float, default=20.0, help="grid half-width in degrees (default 20)")
    add_meshcat(p)
    p.set_defaults(func=cmd_fig4)

    p = sub.add_parser("accuracy", help="re-orientation accuracy from random starts (Figure 4(g)-(j))")
    add_common(p, "out/accuracy")
    p.add_argument("--runs", type=_positive_int, default=20)
    p.add_argument("--workers", type=_positive_int, default=1)
    p.add_argument("--residual", choices=("paper", "signed"), default=None)
    p.add_argument("--camera", choices=("rendered", "projected"), default="rendered")
    p.add_argument("--noise-px", type=float, default=0.05,
                   help="pixel noise of --camera projected (default: the rendered tracker's measured error)")
    p.add_argument("--seed", type=int, default=None)
    add_meshcat(p)
    p.set_defaults(func=cmd_accuracy)

    p = sub.add_parser("explore", help="re-orientation, then tangential viewpoint control by the turntable "
                                       "(joint 4) and a comparison on joint 5: rim stationarity and contour curvature")
    add_common(p, "out/explore")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--point", metavar="X,Y", default=None,
                   help="p: the contour point nearest this image location (pixels; snapped to the silhouette)")
    g.add_argument("--tangent-angle", metavar="DEG", type=float, default=None,
                   help="p: the smooth contour point whose tangent has this angle (deg, 0 = image row, + down-right)")
    g.add_argument("--line", metavar="X,Y,DEG", default=None,
                   help="the plane whose image is the line through (X, Y) at DEG (no contour needed)")
    p.add_argument("--range", type=float, default=60.0, metavar="DEG",
                   help="turntable (joint 4) range either side of its restored value "
                        "(default 60; clipped by the limits)")
    p.add_argument("--comparison", type=float, default=10.0, metavar="DEG",
                   help="joint 5 range either side for the comparison (default 10; 0 = none)")
    p.add_argument("--no-replay", action="store_true", help="do not write replay.html")
    p.add_argument("--sample-every", type=_positive_int, default=3, metavar="N",
                   help="analyse every N-th camera frame (default 3)")
    add_meshcat(p)
    p.set_defaults(func=cmd_explore)
