"""Ground-truth figures of one re-orientation run (evaluation only, after the run, never fed
back): how far T_p(S) of the true rim point p is from the row plane at the end, the rim's and the
rod's image angles."""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING

import numpy as np

from ..sim.light_projector import ARM_PARTS
from ..sim.scenario import Scenario
from ..sim.station import camera_at, camera_model
from ..vision import contour_point
from . import ground_truth

if TYPE_CHECKING:
    from ..sim.kinematic_camera import KinematicCamera


def evaluate_run(s: Scenario, result: dict, camera: KinematicCamera | None = None) -> dict:
    """Add the ground-truth figures to `result` (a `run_reorientation` result) and return it:
    `p_object_m` (the true rim point picked by Step 3's pixel, or the head apex),
    `p_normal_sigma_deg` and `p_normal_note` (how far a mesh fixes the normal there, and why it
    has none: `ground_truth.mesh_point`; 0 and "" on the ellipsoids), the final and
    initial `tangent_plane_error_deg`, `rim_angle_deg`, and, from the kept images,
    `rod_angle_deg` (|angle| at the end) and `rod_angle_initial_deg`;
    `servo_tangent_plane_error_deg`, the tangent-plane error where Steps 4-7 stopped, before Step
    8's joint-4 turn (NaN when the run never got there). The two differ because joint 4's axis is
    normal to T_p(S) only when p's line of sight is the optical axis and the rows are normal to
    joint 4's image: otherwise Step 8's turn by θ tilts T_p(S) by about θ times that offset.
    `camera`: the run's camera model at the start (default: its diagram's, else the scenario's).
    The final figures are taken in the camera as it is at the end of the run: moved by a camera
    bump, zoomed (issue 14); the servo's in the camera as it was when Steps 4-7 stopped."""
    if camera is None:
        d = result.get("_diagram")
        camera = d.camera if d is not None else camera_model(s)
    q0 = np.deg2rad(result["q0_deg"])
    q_final = np.deg2rad(result["final_joints_deg"])
    fit = result.get("tangent_fit") or {}
    if "point_px" in fit:
        sp = ground_truth.rim_point_for_pixel(s, camera, q0, fit["point_px"])
    else:
        sp = ground_truth.head_apex(s)
    result["p_object_m"] = sp.p_O.tolist()
    result["p_normal_sigma_deg"], result["p_normal_note"] = sp.n_sigma_deg, sp.note
    final_camera = camera_at(s, camera, result.get("sim_time_s", 0.0))
    result["tangent_plane_error_deg"] = ground_truth.tangent_plane_error_deg(s, final_camera, q_final, sp)
    result["rim_angle_deg"] = ground_truth.rim_angle_deg(s, final_camera, q_final, sp)
    result["initial_tangent_plane_error_deg"] = ground_truth.tangent_plane_error_deg(s, camera, q0, sp)
    q_servo = servo_end_joints(result)
    result["servo_tangent_plane_error_deg"] = (
        float("nan")
        if q_servo is None
        else ground_truth.tangent_plane_error_deg(
            s, camera_at(s, camera, _phase_start(result, "restore_view")), q_servo, sp
        )
    )
    result["light_arm_overlap"] = light_arm_overlap(s, result)
    rod = tuple(s.end_effector.rod_rgba[:3])
    result["rod_angle_deg"] = float("nan")
    img = result.get("_image_final")
    if img is not None:
        with contextlib.suppress(contour_point.ContourError):
            result["rod_angle_deg"] = abs(contour_point.line_angle_deg(img, rod))
        if result.get("_image0") is not None:
            with contextlib.suppress(contour_point.ContourError):
                result["rod_angle_initial_deg"] = contour_point.line_angle_deg(result["_image0"], rod)
    return result


def _phase_start(result: dict, name: str) -> float:
    return next((p["start"] for p in result.get("phases", ()) if p["name"] == name), 0.0)


def servo_end_joints(result: dict) -> np.ndarray | None:
    """The measured joint angles (rad) where Steps 4-7 left the arm: the last `plant_state` sample
    of the `restore_view` phase before Step 8 turns joint 4 (Steps 4-7 move only joints 5 and 6,
    so their last step, if still under way when the phase starts, has ended by then). None
    without that log or phase."""
    logs = result.get("_logs") or {}
    start = next((p["start"] for p in result.get("phases", ()) if p["name"] == "restore_view"), None)
    if start is None or "plant_state" not in logs:
        return None
    t, x = logs["plant_state"]
    k = int(np.searchsorted(t, start))
    if k >= len(t):
        return None
    turned = np.flatnonzero(np.abs(x[3, k:] - x[3, k]) > np.deg2rad(JOINT4_AT_REST_DEG))
    end = k + (int(turned[0]) - 1 if turned.size else len(t) - 1 - k)
    return np.asarray(x[:6, max(k, end)], float)


def light_arm_overlap(s: Scenario, result: dict) -> dict | None:
    """Where the run took the arm through a light (`ground_truth.light_arm_depth_m`, at every
    `plant_state` sample): None where it never did (or without that log), else the lights (model
    indices), the arm's parts, the deepest reach (mm) and the first and last times (s). Such a
    light is hidden in part by the solid it sinks into, which is what an occluder in front would
    leave of it, and the tracker is judged on it all the same; the record says the set-up is one
    a real arm would collide in (a light mounted where the forearm passes)."""
    logs = result.get("_logs") or {}
    if "plant_state" not in logs:
        return None
    t, x = logs["plant_state"]
    depth = np.array([ground_truth.light_arm_depth_m(s, x[:6, k]) for k in range(len(t))])  # N x n x parts
    if depth.size == 0 or float(depth.max()) <= 0.0:
        return None
    hit = np.flatnonzero(np.any(depth > 0.0, axis=(1, 2)))
    lights, parts = np.nonzero(np.any(depth > 0.0, axis=0))
    return {
        "lights": sorted({int(i) for i in lights}),
        "parts": sorted({ARM_PARTS[int(k)] for k in parts}),
        "max_depth_mm": float(1e3 * depth.max()),
        "from_s": float(t[hit[0]]),
        "to_s": float(t[hit[-1]]),
    }


# Joint 4 is held during Steps 4-7: it has started Step 8's turn once it is this far from there
# (far below any Step 8 motion, far above the controller's tracking error at rest).
JOINT4_AT_REST_DEG = 1e-3


__all__ = ["evaluate_run", "light_arm_overlap", "servo_end_joints"]
