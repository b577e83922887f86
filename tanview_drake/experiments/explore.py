"""Tangential viewpoint control and what it shows (paper §1–2, Figure 1): the experiment.

After re-orientation (Steps 1–8) T_p(S) projects to an image row, so rotating joint 4 (the
"turntable") moves the viewpoint on T_p(S) and p stays on the visible rim. `run_explore` runs
Steps 1–8, then the supervisor's `tangential` phase (joint 4: q4r -> q4r - range -> q4r + range
-> q4r) and `comparison` phase (the same on joint 5, which is not normal to T_p(S)); the
measurements are `evaluation.explore` (rim stationarity from ground truth and from the image
through p's affine coordinates, the contour curvature at p against its prediction), `summarize`
reduces them to the numbers of the README, `write_outputs` writes explore.json. The figures are
`viz.explore_figures` (drawn from what `write_outputs` returns).

`check_contour_point` refuses, before anything runs, a contour point Step 3 cannot use.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from ..evaluation import explore as evaluation
from ..systems.phases import Phase
from ..vision import contour_point as tangent

if TYPE_CHECKING:
    from numpy.typing import ArrayLike
    from pydrake.systems.framework import Context, DiagramBuilder

    from ..core.affine import AffineFrame
    from ..sim.diagram import ReorientationDiagram
    from ..sim.kinematic_camera import KinematicCamera
    from ..sim.scenario import Scenario

# ---------------------------------------------------------------------------------------------
# Input check (before any simulation)
# ---------------------------------------------------------------------------------------------


def check_contour_point(
    s: Scenario, image: np.ndarray | None = None, camera: KinematicCamera | None = None
) -> tangent.TangentMeasurement:
    """Measure the contour point in the initial image as Step 3 will, and refuse (ContourError,
    one line) a point the strategy cannot use: no silhouette, a contour that is not smooth there,
    an --point farther from the silhouette than sim.scenario_checks.max_snap_px (the same rule as
    before a run, here on the rendered contour), a line point outside the image."""
    from ..sim.diagram import tangent_spec
    from ..sim.scenario import ScenarioError
    from ..sim.scenario_checks import check_point_near_contour

    if image is None:
        if camera is None:
            from ..sim.kinematic_camera import KinematicCamera

            camera = KinematicCamera(s)
        image = camera.render(s.initial_q())
    spec = tangent_spec(s)
    cp = s.contour_point
    if cp.mode in ("image_point", "image_line"):
        x, y = (float(v) for v in cp.point_px)
        if not (0 <= x <= s.camera.width - 1 and 0 <= y <= s.camera.height - 1):
            raise tangent.ContourError(f"point ({x:g}, {y:g}) is outside the {s.camera.width}x{s.camera.height} image")
    if cp.mode == "image_point":
        _, c = tangent.object_silhouette(image, spec)
        try:
            check_point_near_contour(s, c, where="in the initial image")
        except ScenarioError as exc:
            raise tangent.ContourError(str(exc)) from None
    # tangent.measure refuses points where the contour is not smooth, on its short window and on
    # the long conic arc that gives the tangent (near a corner such as the neck it is off by degrees).
    m = tangent.measure(image, spec)
    return m


# ---------------------------------------------------------------------------------------------
# The experiment
# ---------------------------------------------------------------------------------------------

TARGETS = {
    "max_rim_angle_deg": 0.5,
    "max_abs_silhouette_distance_px": 1.0,
    "curvature_rel_error": 0.10,
    "comparison_min_max_rim_angle_deg": 5.0,
}


@dataclasses.dataclass
class ExploreParams:
    view_angle_deg: float = 40.0  # |turntable angle| of the outer views for A_p (capped at 2/3 range)
    view_tolerance_deg: float = 4.0
    first_gate_px: float = 12.0  # p's image after Step 8 vs. the initial one mapped by it (480 rows)
    track_gate_px: float = 6.0  # per sample (480 rows)
    occluder_margin_px: float = 3.0  # a light or the rod this close to the fitted arc: excluded
    border_margin_px: float = 3.0
    max_conic_residual_px: float = 0.3  # at 480 rows


def _phase_code(name: str) -> int:
    """The code a run's `phase` log holds for a phase name ("tangential", ...)."""
    return Phase.from_key(name).code


def _log_hook(s: Scenario):
    """A diagram hook that also logs the tracker's lights (identities for the re-tracking)."""
    from pydrake.systems.primitives import VectorLogSink

    def hook(builder: DiagramBuilder, d: ReorientationDiagram):
        for name in ("light_uv", "light_valid"):
            port = d.tracker.GetOutputPort(name)
            sink = builder.AddSystem(VectorLogSink(port.size(), 1.0 / s.camera.fps))
            sink.set_name(f"log_{name}")
            builder.Connect(port, sink.get_input_port())
            d.logs[name] = sink

    return hook


def run_explore(
    s: Scenario,
    range_deg: float = 60.0,
    comparison_deg: float = 10.0,
    sample_every: int = 3,
    on_progress: Callable[[float, str], None] | None = None,
    camera: KinematicCamera | None = None,
    params: ExploreParams | None = None,
    diagram_hook: Callable[[DiagramBuilder, ReorientationDiagram], None] | None = None,
    before_run: Callable[[ReorientationDiagram], None] | None = None,
    after_run: Callable[[ReorientationDiagram, Context], None] | None = None,
    realtime_rate: float | None = None,
) -> dict:
    """Re-orientation, then the tangential motion and the comparison, then the measurements.
    `on_progress(fraction, note)`; `camera` a sim.kinematic_camera.KinematicCamera to reuse;
    `diagram_hook`, `before_run(d)`, `after_run(d, context)` attach a viewer or recorder (made by
    the caller, e.g. viz.meshcat.Recorder). Returns a dict (JSON-ready apart from keys starting with "_")."""
    from ..core import motion
    from ..evaluation.reorientation import evaluate_run
    from ..sim.diagram import TANGENTIAL_SPEED, run_reorientation

    p = params or ExploreParams()
    wall0 = time.perf_counter()
    prog = on_progress or (lambda f, n: None)
    # Steps 1-8 take about 28 s of simulated time; each sweep q -> q-r -> q+r -> q is 4 r of travel
    # in quintic blends whose peak speed is the tangential speed.
    expected_sim = 28.5 + motion.blend_time(4 * np.deg2rad(range_deg + comparison_deg), TANGENTIAL_SPEED)
    hooks = [_log_hook(s)] + ([diagram_hook] if diagram_hook is not None else [])

    def hook(builder: DiagramBuilder, d: ReorientationDiagram):
        for h in hooks:
            h(builder, d)

    run = run_reorientation(
        s,
        meshcat=None,
        tangential_range_deg=range_deg,
        comparison_range_deg=comparison_deg,
        comparison_joint=4,
        keep_images=False,
        diagram_hook=hook,
        on_progress=lambda t, ph: prog(min(0.8, 0.8 * t / expected_sim), f"t={t:.0f}s {ph}"),
        before_run=before_run,
        after_run=after_run,
        realtime_rate=realtime_rate,
    )
    evaluate_run(s, run)
    frame = None
    if run["converged"]:
        d = run["_diagram"]
        frame = d.estimator.GetOutputPort("affine_frame").Eval(d.estimator.GetMyContextFromRoot(run["_context"])).frame
    out = analyse(s, run, run["_logs"], frame, range_deg, comparison_deg, sample_every, prog, camera, p)
    out["_run"] = run
    out["wall_time_s"] = float(time.perf_counter() - wall0)
    prog(1.0, "done")
    return out


def analyse(
    s: Scenario,
    run: dict,
    logs: dict,
    frame: AffineFrame,
    range_deg: float,
    comparison_deg: float,
    sample_every: int = 3,
    on_progress: Callable[[float, str], None] | None = None,
    camera: KinematicCamera | None = None,
    params: ExploreParams | None = None,
) -> dict:
    """The measurements of `run_explore` on a finished run (`evaluation.explore.analyse`) and
    their `summarize`; `camera` a sim.kinematic_camera.KinematicCamera to reuse."""
    from ..sim.kinematic_camera import KinematicCamera

    out = evaluation.analyse(
        s,
        run,
        logs,
        frame,
        camera or KinematicCamera(s),
        range_deg,
        comparison_deg,
        params or ExploreParams(),
        _phase_code,
        sample_every,
        on_progress,
    )
    if "samples" in out:
        out["summary"] = summarize(out)
    return out


# ---------------------------------------------------------------------------------------------
# Summary
# ---------------------------------------------------------------------------------------------


def _peak_angle(theta_deg: np.ndarray, kappa: np.ndarray) -> dict:
    """Turntable angle of the largest curvature: the sample maximum, and the maximum of the
    model 1/κ = A + B cos 2θ + C sin 2θ (exact for rotation about the normal of a rim point of a
    quadric, where κ_n(θ) = κ1 cos²(θ-θ1) + κ2 sin²(θ-θ1)) fitted to the samples and evaluated
    over their range."""
    th = np.asarray(theta_deg, float)
    k = np.asarray(kappa, float)
    ok = np.isfinite(th) & np.isfinite(k) & (k > 0)
    if ok.sum() < 5:
        return {"sample_max_deg": None, "model_max_deg": None}
    th, k = th[ok], k[ok]
    r = np.radians(2 * th)
    M = np.column_stack([np.ones_like(r), np.cos(r), np.sin(r)])
    coef = np.linalg.lstsq(M, 1.0 / k, rcond=None)[0]
    grid = np.linspace(th.min(), th.max(), 2001)
    g = np.radians(2 * grid)
    inv = coef[0] + coef[1] * np.cos(g) + coef[2] * np.sin(g)
    j = int(np.argmin(inv))
    at_end = j in (0, len(grid) - 1)
    # Over a whole period (180 deg): where the special viewpoint lies, inside the range or not.
    phi = np.degrees(np.arctan2(coef[2], coef[1]))
    full = ((phi + 180.0) / 2.0 + 90.0) % 180.0 - 90.0
    amp = np.hypot(coef[1], coef[2])
    return {
        "sample_max_deg": float(th[int(np.argmax(k))]),
        "model_max_deg": float(grid[j]),
        "model_max_at_range_end": bool(at_end),
        "model_curvature_max_per_px": float(1.0 / inv[j]),
        "model_curvature_min_per_px": float(1.0 / np.max(inv)),
        "model_peak_over_full_turn_deg": float(full),
        "model_peak_curvature_per_px": float(1.0 / (coef[0] - amp)) if coef[0] > amp else None,
    }


def _nanmax_abs(v: ArrayLike) -> float | None:
    v = np.array([np.nan if x is None else x for x in v], float)
    return float(np.nanmax(np.abs(v))) if np.isfinite(v).any() else None


def _median_at_turntable_0(rows: list[evaluation.SampleRecord], values: np.ndarray) -> float:
    """The median of `values` over the samples nearest turntable 0 (within 2 deg, or the nearest)."""
    th = np.array([r.turntable_deg for r in rows])
    if not len(th):
        return float("nan")
    near = np.abs(th) <= max(2.0, np.min(np.abs(th)) + 1e-9)
    return float(np.median(values[near]))


def _rel_stats(rel: np.ndarray) -> dict:
    return {
        "median_abs_rel": float(np.median(np.abs(rel))) if len(rel) else None,
        "max_abs_rel": float(np.max(np.abs(rel))) if len(rel) else None,
    }


def _nanmin(v: list) -> float | None:
    a = np.asarray([np.nan if x is None else x for x in v], float)
    return float(np.nanmin(a)) if np.isfinite(a).any() else None


def _nanmax(v: list) -> float | None:
    a = np.asarray([np.nan if x is None else x for x in v], float)
    return float(np.nanmax(a)) if np.isfinite(a).any() else None


def curvature_error(tang: list[evaluation.SampleRecord]) -> dict:
    """Relative error of the measured contour curvature at p against the prediction, over the
    tangential samples not excluded, absolute and normalised at turntable 0."""
    used = [r for r in tang if r.excluded is None]
    excluded: dict[str, int] = {}
    for r in tang:
        if r.excluded is not None:
            excluded[r.excluded.label] = excluded.get(r.excluded.label, 0) + 1
    km = np.array([r.contour_curvature_per_px for r in used], float)
    kp = np.array([r.predicted_curvature_per_px for r in used], float)
    rel = (km - kp) / kp
    rel_norm = (
        (km / _median_at_turntable_0(used, km)) / (kp / _median_at_turntable_0(used, kp)) - 1.0
        if len(used)
        else np.array([])
    )
    return {
        "definition": "relative error (measured - predicted) / predicted of the contour curvature at p's "
        "predicted projection, over the tangential samples not excluded (see exclusion_rules); for a mesh "
        "object the mean curvature over the fitted arc (a circle fit) in the image and on the mesh's "
        "ray-cast silhouette alike, for an ellipsoid the curvature at p (a conic fit, exact there)",
        **_rel_stats(rel),
        "median_rel": float(np.median(rel)) if len(rel) else None,
        "normalised_at_turntable_0": {
            "definition": "(measured / measured at 0) / (predicted / predicted at 0) - 1: free of the image scale",
            **_rel_stats(rel_norm),
        },
        "samples_used": len(used),
        "samples_excluded": int(len(tang) - len(used)),
        "excluded_by_reason": excluded,
    }


NOTES = {
    "silhouette_distance": "second order in the rim angle: a surface point a small angle α off the rim "
    "projects inside the silhouette by about α²/(2 κ_n) (≈ 0.7 px at 10° for this head "
    "at 640x480), so it is small in the comparison too",
    "offset_to_row_point": "image only, first order: distance from p's predicted projection to the contour "
    "point with a row-parallel tangent followed from frame to frame (where the rim "
    "grazes the T_p(S) direction); ~0 while p stays on the rim",
    "true_p_*": "evaluation only: the same measures at the true projection of p",
}


def summarize(out: dict) -> dict:
    """The numbers of the README from `analyse`'s samples: rim stationarity (ground truth and
    image), curvature error and peak, the comparison, the targets."""
    rows: list[evaluation.SampleRecord] = out["samples"]
    tang = [r for r in rows if r.phase == "tangential"]
    comp = [r for r in rows if r.phase == "comparison"]
    used = [r for r in tang if r.excluded is None]
    measured = [r for r in tang if r.silhouette_distance_px is not None]

    def col(rs: list[dict], name: str):
        return [getattr(r, name) for r in rs]

    return {
        "max_rim_angle_deg": max(col(tang, "rim_angle_deg"), default=None),
        "max_abs_silhouette_distance_px": _nanmax_abs(col(measured, "silhouette_distance_px")),
        "max_abs_silhouette_distance_px_unoccluded": _nanmax_abs(col(used, "silhouette_distance_px")),
        "max_abs_contour_tangent_deg": _nanmax_abs(col(measured, "contour_tangent_deg")),
        "max_abs_contour_tangent_deg_unoccluded": _nanmax_abs(col(used, "contour_tangent_deg")),
        "max_p_prediction_error_px": _nanmax_abs(col(measured, "p_pred_error_px")),
        "max_offset_to_row_point_px": _nanmax_abs(col(measured, "offset_to_tracked_px")),
        "max_true_p_silhouette_distance_px": _nanmax_abs(col(measured, "true_p_silhouette_distance_px")),
        "triangulation_rms_px": out.get("affine_p", {}).get("triangulation_rms_px"),
        "curvature_error": curvature_error(tang),
        "curvature_peak_turntable_deg": {
            "measured": _peak_angle(col(used, "turntable_deg"), col(used, "contour_curvature_per_px")),
            "predicted": _peak_angle(col(tang, "turntable_deg"), col(tang, "predicted_curvature_per_px")),
        },
        "curvature_variation": {
            "measured_min_per_px": min(col(used, "contour_curvature_per_px"), default=None),
            "measured_max_per_px": max(col(used, "contour_curvature_per_px"), default=None),
            "predicted_min_per_px": _nanmin(col(tang, "predicted_curvature_per_px")),
            "predicted_max_per_px": _nanmax(col(tang, "predicted_curvature_per_px")),
        },
        "comparison_max_rim_angle_deg": max(col(comp, "rim_angle_deg"), default=None),
        "comparison_max_abs_silhouette_distance_px": _nanmax_abs(col(comp, "silhouette_distance_px")),
        "comparison_max_offset_to_row_point_px": _nanmax_abs(col(comp, "offset_to_tracked_px")),
        "comparison_max_true_p_silhouette_distance_px": _nanmax_abs(col(comp, "true_p_silhouette_distance_px")),
        "notes": NOTES,
        "samples": {"tangential": len(tang), "comparison": len(comp)},
        "range_clipped": out["range"]["clipped_by_joint_limits"],
        "targets": TARGETS,
    }


def public_result(res: dict) -> dict:
    """The JSON part: the keys not starting with "_", the samples as plain dicts (their arrays
    become lists when written)."""
    keep = {k: v for k, v in res.items() if not k.startswith("_")}
    if "samples" in keep:
        keep["samples"] = [r.as_dict() for r in keep["samples"]]
    return keep


def write_outputs(res: dict, out_dir: str | os.PathLike) -> dict:
    """Writes explore.json (and replay.html when the run recorded one) to out_dir; returns the
    JSON data, which is also what viz.explore_figures draws from (the caller saves the figures
    and lists them under data["figures"])."""
    from . import outputs

    out = outputs.prepare_dir(out_dir)
    data = public_result(res)
    data["figures"] = {}
    if res.get("_replay_html"):
        outputs.write_bytes(out / "replay.html", res["_replay_html"].encode())
        data["figures"]["replay"] = "replay.html"
    outputs.write_json(out / "explore.json", data)
    return data


__all__ = [
    "run_explore",
    "analyse",
    "summarize",
    "write_outputs",
    "public_result",
    "check_contour_point",
    "ExploreParams",
    "TARGETS",
]
