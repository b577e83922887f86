"""`tanview render`: the camera image at the initial pose, the lights tracked on it, and the
tracking error against the true projections (ground truth, evaluation only)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from ..evaluation import ground_truth
from ..sim.light_projector import visible_light_projections
from ..sim.station import make_station
from ..sim.tracking import add_light_tracking
from ..vision import assignment
from . import outputs

if TYPE_CHECKING:
    from pathlib import Path

    from pydrake.systems.framework import Diagram

    from ..sim.scenario import Scenario
    from ..sim.station import CameraModel
    from ..systems.light_tracker import LightTracker


def tracked_station(s: Scenario) -> tuple[Diagram, Diagram, LightTracker, CameraModel]:
    """Station + image noise + LightTracker, the arm held at the initial pose. The exported
    `color_image` is the noisy frame the tracker sees (the station's tracker view: the object as
    coarse as the tracker allows; its `contour_image` is Step 3's, `sim.station.make_station`)."""
    builder = DiagramBuilder()
    station, cam = make_station(s, tracker_view=True)
    builder.AddSystem(station)
    noise, tracker = add_light_tracking(builder, s, station.GetOutputPort("color_image"))
    builder.ExportInput(station.GetInputPort("joint_desired_state"), "joint_desired_state")
    builder.ExportOutput(tracker.GetOutputPort("light_uv"), "light_uv")
    builder.ExportOutput(tracker.GetOutputPort("light_valid"), "light_valid")
    builder.ExportOutput(noise.GetOutputPort("color_image"), "color_image")
    return builder.Build(), station, tracker, cam


def match_to_truth(uv: np.ndarray, truth: np.ndarray) -> list[int]:
    """Tracker identity -> true light index, by the assignment of least total distance (the
    tracker's identities come from its own deterministic rule, not from the model); lights the
    tracker lost take the true lights left over."""
    return assignment.match_points(uv, truth).tolist()


def draw_tracks(rgba: np.ndarray, uv: np.ndarray, valid: np.ndarray) -> np.ndarray:
    img = np.ascontiguousarray(rgba[:, :, :3]).copy()
    for i, (p, ok) in enumerate(zip(uv, valid, strict=False)):
        if not ok:
            continue
        c = (int(round(p[0])), int(round(p[1])))
        cv2.drawMarker(img, c, (255, 40, 40), cv2.MARKER_CROSS, 14, 1)
        cv2.putText(img, str(i), (c[0] + 8, c[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (80, 200, 255), 1, cv2.LINE_AA)
    return img


def render_tracked(s: Scenario, out_dir: str | Path) -> dict:
    out = outputs.prepare_dir(out_dir)
    diagram, station, tracker, cam = tracked_station(s)
    ctx = diagram.CreateDefaultContext()
    q = s.initial_q()
    plant = station.GetSubsystemByName("plant")
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), q)
    diagram.GetInputPort("joint_desired_state").FixValue(ctx, np.r_[q, np.zeros(6)])
    sim = Simulator(diagram, ctx)
    sim.AdvanceTo(2.0 / s.camera.fps)
    n = len(s.end_effector.lights)
    uv = diagram.GetOutputPort("light_uv").Eval(ctx).reshape(n, 2)
    valid = diagram.GetOutputPort("light_valid").Eval(ctx) > 0.5
    image = np.array(diagram.GetOutputPort("color_image").Eval(ctx).data, copy=True)
    q_now = plant.GetPositions(plant.GetMyContextFromRoot(ctx))
    truth = ground_truth.true_light_projections(s, cam, q_now)
    # Which lights a camera could see whole here (inside the image, not behind the object or the
    # arm): a light hidden at the start pose is not a tracking miss (issue 10: tracking starts with
    # any four), so the verdict counts the visible ones.
    _, seen = visible_light_projections(s, cam, RigidTransform(ground_truth.object_pose(s, q_now)), q_now)
    match = match_to_truth(uv, truth)
    err = np.array([np.linalg.norm(uv[i] - truth[match[i]]) if valid[i] else np.nan for i in range(n)])
    outputs.write_png(out / "render.png", draw_tracks(image, uv, valid))
    visible = np.array([bool(seen[match[i]]) for i in range(n)])
    rows = ["light  model#      u (px)      v (px)   error (px)"]
    for i in range(n):
        rows.append(
            f"{i:5d}  {match[i]:6d}  {uv[i, 0]:10.3f}  {uv[i, 1]:10.3f}  "
            + (f"{err[i]:10.3f}" if valid[i] else "   invalid" + ("" if visible[i] else " (hidden here)"))
        )
    rms = float(np.sqrt(np.nanmean(err**2))) if valid.any() else float("nan")
    hidden = n - int(visible.sum())
    # Read as a measurement ("RMS tracking error nan px") where the tracker had nothing to measure.
    rms_text = f"RMS tracking error {rms:.3f} px" if valid.any() else "no light tracked"
    rows.append(
        f"{rms_text} over {int(valid.sum())}/{n} lights"
        + (f" ({hidden} hidden or outside the image at this pose)" if hidden else "")
        + f"; image: {out / 'render.png'}"
    )
    return {
        "uv": uv,
        "valid": valid,
        "visible": visible,
        "truth": truth,
        "error_px": err,
        "rms_px": rms,
        "table": "\n".join(rows),
    }
