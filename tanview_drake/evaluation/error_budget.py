"""The tangent-plane error of a run split into its sources (ground truth, after the run, never fed
back). The strategy drives to zero the signed Theorem-1 residuals s(q) of its own model: Π(t)
fitted to the tracked lights in the affine frame of Step 2, T_p(S) = span(Ξ(0), Q) from Π(t0) and
Step 3's tangent [u v]. Replacing the measured parts of that model by true ones one at a time and
solving s(q) = 0 on the true light projections gives, in order:

- `perspective`: the affine model itself (frame from the true projections over the sweep, true
  lights at t0, true tangent): the affine camera fitted to a pinhole camera's lights;
- `affine_frame`: the run's own affine frame (Step 2, tracked lights over the sweep);
- `pi0`: the tracked lights at t0 (Π(t0), hence Ξ(0) and Q);
- `step3`: Step 3's measured tangent: the goal the strategy aims at;
- `servo`: where Steps 4-7 left the arm, against that goal (stopping rule, Π(t) noise);
- `step8`: the first round's Step 8, its joint-4 turn (joint 4's axis is normal to T_p(S) only
  when p's line of sight is the optical axis and the rows are normal to joint 4's image);
- `rounds`: the later rounds of Steps 4-8 (zero when there were none): they converge to where the
  view is t0's turned in the image and C = 0, which is the goal whatever the perspective, so what
  remains is the measurements' (t0's lights and those at the end, Step 3's tangent).

Each source is reported as its increment of the two signed goal conditions of
`ground_truth.goal_residual` (p on the rim, T_p(S) holding the row), in degrees, which add to the
final pair, and as the tangent-plane error of the pose it leads to."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy import optimize

from ..core import affine
from . import ground_truth

if TYPE_CHECKING:
    from ..sim.scenario import Scenario
    from ..sim.station import CameraModel

STAGES = ("perspective", "affine_frame", "pi0", "step3", "servo", "step8", "rounds")


def true_tangent(s: Scenario, camera: CameraModel, q: np.ndarray, sp: ground_truth.SurfacePoint) -> np.ndarray:
    """Unit image direction of the contour tangent at p: the image of T_p(S), which holds the line
    of sight when p is on the rim, taken along n × (p − eye)."""
    p, n = ground_truth.world_point_and_normal(s, q, sp)
    d = np.cross(n, p - camera.X_WC.translation())
    d *= 1e-3 / np.linalg.norm(d)
    a, b = camera.project(np.array([p - d, p + d]))
    return (b - a) / np.linalg.norm(b - a)


def model_goal(
    s: Scenario,
    camera: CameraModel,
    q_start: np.ndarray,
    points: np.ndarray,
    uv0: np.ndarray,
    tangent: np.ndarray,
) -> np.ndarray:
    """Joint angles (joints 5, 6 moved from q_start) where the strategy's model has s = 0 on the
    true light projections: Π(t0) from `uv0` in the affine frame `points` (lights in the model's
    numbering; NaN rows not used), T_p(S) = span(Ξ(0), u R(0) + v C(0)) with `tangent` = [u v]."""
    used = np.all(np.isfinite(points), axis=1) & np.all(np.isfinite(uv0), axis=1)
    Pi0, _ = affine.projection_matrix(points, uv0, used)
    _, _, Xi0 = affine.camera_vectors(Pi0)
    Q = affine.tangent_vector(Pi0, tangent)

    def residual(x: np.ndarray) -> np.ndarray:
        q = np.array(q_start, float)
        q[4:6] = x
        Pi, _ = affine.projection_matrix(points, ground_truth.true_light_projections(s, camera, q), used)
        return np.array(affine.signed_residuals(Pi, Xi0, Q))

    sol = optimize.root(residual, np.asarray(q_start, float)[4:6], method="hybr", options={"xtol": 1e-12})
    q = np.array(q_start, float)
    q[4:6] = sol.x
    return q


def error_budget(
    s: Scenario,
    camera: CameraModel,
    *,
    q_t0: np.ndarray,
    point_px: np.ndarray,
    sweep_q: np.ndarray,
    points: np.ndarray,
    uv0: np.ndarray,
    tangent: np.ndarray,
    q_servo: np.ndarray,
    q_final: np.ndarray,
    q_step8: np.ndarray | None = None,
) -> dict:
    """The sources of the final tangent-plane error (module docstring). `q_t0`: the pose at t0;
    `point_px`: Step 3's contour point (p is the rim point it sees); `sweep_q`: F×6 poses of Step
    2's sweep; `points`, `uv0`: the run's affine frame and tracked lights at t0, in the tracker's
    identities (mapped here to the model's lights by their nearest true projection at t0);
    `tangent`: Step 3's [u v]; `q_servo`, `q_final`: where Steps 4-7 first stopped and where the
    run ended; `q_step8`: where the first round's Step 8 ended (default `q_final`: one round).
    Returns per stage `{stage}_deg` (increment of the two signed conditions, deg) and
    `{stage}_tangent_plane_error_deg`, plus `step3_tangent_error_deg` (signed, image angle)."""
    q_t0 = np.asarray(q_t0, float)
    sp = ground_truth.rim_point_for_pixel(s, camera, q_t0, np.asarray(point_px, float))
    truth0 = ground_truth.true_light_projections(s, camera, q_t0)
    n = len(truth0)
    uv0 = np.asarray(uv0, float)
    pts = np.full((n, 3), np.nan)
    uv0_l = np.full((n, 2), np.nan)
    for i in np.flatnonzero(np.all(np.isfinite(uv0), axis=1)):
        j = int(np.argmin(np.linalg.norm(truth0 - uv0[i], axis=1)))
        pts[j], uv0_l[j] = points[i], uv0[i]
    seen = np.all(np.isfinite(pts), axis=1)
    sweep = np.array([ground_truth.true_light_projections(s, camera, q) for q in np.asarray(sweep_q, float)])
    sweep[:, ~seen] = np.nan
    true_pts = affine.factorize(sweep).points
    truth0_l = np.where(np.isfinite(uv0_l), truth0, np.nan)
    t_true = true_tangent(s, camera, q_t0, sp)
    t_meas = np.asarray(tangent, float) / np.linalg.norm(tangent)
    if t_meas @ t_true < 0:
        t_true = -t_true
    goal = ground_truth.solve_goal(s, camera, q_t0, sp)
    poses = {
        "perspective": model_goal(s, camera, goal, true_pts, truth0_l, t_true),
        "affine_frame": model_goal(s, camera, goal, pts, truth0_l, t_true),
        "pi0": model_goal(s, camera, goal, pts, uv0_l, t_true),
        "step3": model_goal(s, camera, goal, pts, uv0_l, t_meas),
        "servo": np.asarray(q_servo, float),
        "step8": np.asarray(q_final if q_step8 is None else q_step8, float),
        "rounds": np.asarray(q_final, float),
    }
    out = {
        "step3_tangent_error_deg": float(
            np.degrees(np.arctan2(t_true[0] * t_meas[1] - t_true[1] * t_meas[0], t_true @ t_meas))
        )
    }
    prev = np.zeros(2)
    for stage in STAGES:
        q = poses[stage]
        c = np.degrees(np.arcsin(np.clip(ground_truth.goal_residual(s, camera, q, sp), -1.0, 1.0)))
        out[f"{stage}_deg"] = (c - prev).tolist()
        out[f"{stage}_tangent_plane_error_deg"] = ground_truth.tangent_plane_error_deg(s, camera, q, sp)
        prev = c
    return out


def run_error_budget(s: Scenario, result: dict, camera: CameraModel | None = None) -> dict | None:
    """`error_budget` of a `run_reorientation` result (with its `_diagram`, `_context` and logs):
    the sweep's poses and t0 from the `plant_state` log and phases, the affine frame from the
    estimator's state, t0's lights and Step 3's tangent from the supervisor's. None when the run
    did not reach Step 8."""
    from .reorientation import servo_end_joints

    d, ctx = result["_diagram"], result["_context"]
    camera = d.camera if camera is None else camera
    q_servo = servo_end_joints(result)
    sup = d.supervisor.state(d.supervisor.GetMyContextFromRoot(ctx))
    frame = d.estimator.GetOutputPort("affine_frame").Eval(d.estimator.GetMyContextFromRoot(ctx)).frame
    fit = result.get("tangent_fit") or {}
    if q_servo is None or frame is None or sup.uv0 is None or "point_px" not in fit:
        return None
    t, x = result["_logs"]["plant_state"]
    phases = {p["name"]: p for p in result["phases"]}
    sw = phases["sweep"]
    t0 = phases.get("measure_tangent", sw)["end"]
    # `phases` keeps a phase's last visit: the first round's Step 8 ends where its first visit does.
    first_restore = next(p for p in result["phases"] if p["name"] == "restore_view")
    k8 = min(int(np.searchsorted(t, first_restore["end"])), len(t) - 1)
    return error_budget(
        s,
        camera,
        q_t0=x[:6, min(int(np.searchsorted(t, t0)), len(t) - 1)],
        point_px=fit["point_px"],
        sweep_q=x[:6, (t >= sw["start"]) & (t <= sw["end"])].T,
        points=frame.points,
        uv0=sup.uv0,
        tangent=fit["tangent"],
        q_servo=q_servo,
        q_final=np.deg2rad(result["final_joints_deg"]),
        q_step8=x[:6, k8],
    )


__all__ = ["STAGES", "error_budget", "model_goal", "run_error_budget", "true_tangent"]
