"""Figure 4(a)–(f): the predicted variation of the control vector. As in the paper: rotate joint 4
while tracking the lights to build the affine frame, return it, then evaluate C1 and C2 from the
tracked rendered lights at every point of a grid of joint-5/6 angles around the initial pose, for
T_p(S) along an image row there and for other orientations of [u v] (the valleys "shift").

The grid is rendered kinematically (the arm is placed at each pose, no dynamics): every frame is
rendered by the station's RgbdSensor and tracked by the LightTracker's own `track_frame`, in a
serpentine order so that light identities carry from frame to frame."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import ImageRgba8U

from ..core import affine, puma
from ..sim.diagram import tangent_spec
from ..sim.kinematic_camera import KinematicCamera
from ..sim.scenario import Scenario
from ..sim.tracking import add_light_tracking
from ..systems.port_types import AffineFrameValue
from ..vision import contour_point as tangent
from . import outputs

if TYPE_CHECKING:
    from ..core.affine import AffineFrame

LIMIT_MARGIN_DEG = 0.5


class TrackedSequence:
    """Renders poses one after another and tracks them through the scenario's image path itself
    (image noise, then the LightTracker, as in the re-orientation diagram), one camera frame per
    pose: forced updates on its own context, whose time advances by one frame period per pose so
    that every frame draws its own noise, and identities carry over from frame to frame."""

    def __init__(self, cam: KinematicCamera):
        self.cam = cam
        self.n = len(cam.s.end_effector.lights)
        builder = DiagramBuilder()
        _, self.tracker = add_light_tracking(builder, cam.s, None)
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self._tracker_context = self.tracker.GetMyContextFromRoot(self.context)
        self._image = ImageRgba8U(cam.s.camera.width, cam.s.camera.height)
        self._state = self.context.get_discrete_state().Clone()
        self._frames = 0
        self.set_frame(None)

    def set_frame(self, frame: affine.AffineFrame | None) -> None:
        """Once the affine frame exists, re-acquired lights take the identities it agrees with."""
        self.tracker.GetInputPort("affine_frame").FixValue(
            self._tracker_context, AbstractValue.Make(AffineFrameValue(frame))
        )

    def step(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Track the frame rendered at joint angles q: (light_uv as n×2, NaN = invalid; the clean image)."""
        image = self.cam.render(q)
        self._image.mutable_data[:] = image
        self.context.SetTime(self._frames * self.tracker.period)
        self._frames += 1
        self.diagram.GetInputPort("color_image").FixValue(self.context, self._image)
        self.diagram.CalcForcedDiscreteVariableUpdate(self.context, self._state)
        self.context.SetDiscreteState(self._state)
        uv = self.tracker.GetOutputPort("light_uv").Eval(self._tracker_context).reshape(self.n, 2)
        return uv.copy(), image


class ProjectedSequence:
    """The same interface from the lights' true projections (no rendering, no noise): for quick
    contour backgrounds of figures, labelled as such."""

    def __init__(self, cam: KinematicCamera):
        self.cam = cam

    def set_frame(self, frame: AffineFrame) -> None:
        pass

    def step(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        from pydrake.math import RigidTransform

        from ..evaluation import ground_truth
        from ..sim.light_projector import visible_light_projections

        uv, valid = visible_light_projections(
            self.cam.s, self.cam.camera, RigidTransform(ground_truth.object_pose(self.cam.s, q)), q
        )
        uv = uv.copy()
        uv[~valid] = np.nan
        return uv, None


def ramp(q_from: np.ndarray, q_to: np.ndarray, step_deg: float = 1.0) -> list[np.ndarray]:
    """Intermediate poses from q_from to q_to, at most step_deg apart on any joint."""
    q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
    n = max(1, int(np.ceil(np.degrees(np.max(np.abs(q_to - q_from))) / step_deg)))
    return [q_from + (q_to - q_from) * (k / n) for k in range(1, n + 1)]


@dataclass
class Fig4Grid:
    q5_deg: np.ndarray  # grid axes (absolute joint angles, deg)
    q6_deg: np.ndarray
    C1: np.ndarray  # [orientation, i5, i6]
    C2: np.ndarray
    s1: np.ndarray
    s2: np.ndarray
    reachable: np.ndarray  # [i5, i6] False where the pose is outside the joint limits
    tangents: np.ndarray  # [orientation, 2]: the [u v] used
    tangent_angles_deg: np.ndarray
    q_center: np.ndarray
    frame: affine.AffineFrame
    image0: np.ndarray


def affine_frame_by_sweep(
    seq: TrackedSequence, q0: np.ndarray, amplitude_deg: float, step_deg: float = 1.0
) -> AffineFrame:
    """Step 2: rotate joint 4 by ±amplitude and back while tracking; factorise."""
    plus, minus = np.array(q0, float), np.array(q0, float)
    plus[3] += np.deg2rad(amplitude_deg)
    minus[3] -= np.deg2rad(amplitude_deg)
    seq.step(q0)
    seq.step(q0)
    tracks = []
    for q in ramp(q0, plus, step_deg) + ramp(plus, minus, step_deg) + ramp(minus, q0, step_deg):
        tracks.append(seq.step(q)[0])
    return affine.factorize(np.array(tracks))


def compute_grid(
    s: Scenario,
    q_center: np.ndarray,
    span_deg: float = 20.0,
    n: int = 41,
    extra_tangent_deg: tuple[float, float] = (-20.0, 20.0),
    on_progress: Callable[[int, int], None] | None = None,
    grid_offset_deg: tuple[float, float] = (0.0, 0.0),
    span6_deg: float | None = None,
    projected: bool = False,
) -> Fig4Grid:
    """C1, C2 (and s1, s2) over joints 5, 6 within ±span of q_center (shifted by
    `grid_offset_deg`; joint 6 may have its own `span6_deg`), from tracked rendered lights, for
    the contour tangent measured at q_center and for tangents rotated from it. `projected`
    takes the lights' true projections instead of tracking rendered frames (the contour tangent
    is still measured on the rendered initial image)."""
    cam = KinematicCamera(s)
    seq = ProjectedSequence(cam) if projected else TrackedSequence(cam)
    frame = affine_frame_by_sweep(seq, q_center, s.strategy.sweep_amplitude_deg)
    seq.set_frame(frame)
    uv0, _ = seq.step(q_center)
    image0 = cam.render(q_center)
    ok0 = np.all(np.isfinite(uv0), axis=1)
    Pi0, _ = affine.projection_matrix(frame.points, uv0, ok0)
    fit = tangent.measure(image0, tangent_spec(s))
    base = np.degrees(np.arctan2(fit.tangent[1], fit.tangent[0]))
    angles = np.array([base] + [base + d for d in extra_tangent_deg])
    tangents = np.column_stack([np.cos(np.deg2rad(angles)), np.sin(np.deg2rad(angles))])
    _, _, Xi0 = affine.camera_vectors(Pi0)
    Qs = [affine.tangent_vector(Pi0, t) for t in tangents]

    off = np.linspace(-1.0, 1.0, n)
    q5 = np.degrees(q_center[4]) + grid_offset_deg[0] + span_deg * off
    q6 = np.degrees(q_center[5]) + grid_offset_deg[1] + (span6_deg or span_deg) * off
    shape = (len(angles), n, n)
    C1, C2, S1, S2 = (np.full(shape, np.nan) for _ in range(4))
    reachable = np.zeros((n, n), bool)
    for i in range(n):
        for j in range(n):
            q = np.array(q_center, float)
            q[4], q[5] = np.deg2rad(q5[i]), np.deg2rad(q6[j])
            reachable[i, j] = bool(np.all(puma.within_limits(q, np.deg2rad(LIMIT_MARGIN_DEG))))
    # Serpentine over the reachable grid, led in from the centre so identities carry over.
    order = [(i, j) for i in range(n) for j in (range(n) if i % 2 == 0 else range(n - 1, -1, -1)) if reachable[i, j]]
    q_prev = np.array(q_center, float)
    total = len(order)
    for k, (i, j) in enumerate(order):
        q = np.array(q_center, float)
        q[4], q[5] = np.deg2rad(q5[i]), np.deg2rad(q6[j])
        for q_mid in ramp(q_prev, q, 1.0)[:-1]:
            seq.step(q_mid)
        uv, _ = seq.step(q)
        q_prev = q
        valid = np.all(np.isfinite(uv), axis=1)
        try:
            Pi, _ = affine.projection_matrix(frame.points, uv, valid)
        except affine.DegenerateFrameError:
            continue
        for m, Q in enumerate(Qs):
            C1[m, i, j], C2[m, i, j] = affine.c_functions(Pi, Xi0, Q)
            S1[m, i, j], S2[m, i, j] = affine.signed_residuals(Pi, Xi0, Q)
        if on_progress:
            on_progress(k + 1, total)
    return Fig4Grid(q5, q6, C1, C2, S1, S2, reachable, tangents, angles, np.asarray(q_center, float), frame, image0)


def key_numbers(g: Fig4Grid) -> dict:
    """For the row-aligned case (orientation 0): √(C1² + C2²) at the initial pose and at its
    minimum over the grid, and where the minimum is."""
    r = np.sqrt(g.C1[0] ** 2 + g.C2[0] ** 2)
    c = len(g.q5_deg) // 2  # the initial pose (key numbers are for an unshifted grid)
    k = np.nanargmin(r)
    i, j = np.unravel_index(k, r.shape)
    return {
        "tangent_angle_deg": float(g.tangent_angles_deg[0]),
        "norm_at_initial_pose": float(r[c, c]),
        "norm_max_over_grid": float(np.nanmax(r)),
        "norm_at_initial_over_max": float(r[c, c] / np.nanmax(r)),
        "norm_min_over_grid": float(r[i, j]),
        "min_at_joints_deg": [float(g.q5_deg[i]), float(g.q6_deg[j])],
        "initial_joints_deg": [float(g.q5_deg[c]), float(g.q6_deg[c])],
        "unreachable_fraction": float(1.0 - g.reachable.mean()),
        "affine_sigma43": float(g.frame.sigma_ratio_43),
    }


# ---------------------------------------------------------------------------------------------
# The `tanview fig4` experiment and the background of Figure 4(j)


@dataclass
class Fig4Result:
    """What `run_fig4` measured: the key numbers (also in fig4.json), the row-aligned grid around
    the goal (Figure 4(a),(b), valleys), the grid around the strategy's path and its run ((c)-(f))."""

    key: dict
    row_aligned: Fig4Grid
    run_grid: Fig4Grid
    run: dict


def run_fig4(
    s: Scenario,
    out_dir: str | Path,
    n: int = 41,
    span_deg: float = 20.0,
    meshcat: Meshcat | None = None,
    on_progress: Callable[[int, int], None] | None = None,
) -> Fig4Result:
    """Figure 4(a)-(f)'s data: C1, C2 over joints 5, 6 around the pose where T_p(S) projects to a
    row, then one run of Steps 1-8 from the initial pose and a grid that covers its path. Writes
    fig4_row_aligned.npz, fig4_run.npz and fig4.json to `out_dir`; `on_progress(done, total)` counts
    grid poses over both grids; `meshcat` shows the run live."""
    from ..evaluation.reorientation import evaluate_run
    from ..sim.diagram import run_reorientation
    from .accuracy import goal_pose

    out = outputs.prepare_dir(out_dir)
    total = 2 * n * n
    done = [0]

    def tick(k: int, _total: int) -> None:
        if on_progress is not None:
            on_progress(done[0] + k, total)

    g_row = compute_grid(s, goal_pose(s), span_deg=span_deg, n=n, on_progress=tick)
    done[0] = n * n
    run = evaluate_run(s, run_reorientation(s, meshcat=meshcat))
    # The run's grid covers its path: centred between start and end, wide enough for both.
    d = np.asarray(run["final_joints_deg"][4:6]) - np.degrees(s.initial_q()[4:6])
    g_run = compute_grid(
        s,
        s.initial_q(),
        span_deg=max(span_deg, abs(d[0]) / 2 + 8),
        n=n,
        extra_tangent_deg=(),
        on_progress=tick,
        grid_offset_deg=d / 2,
        span6_deg=max(span_deg, abs(d[1]) / 2 + 8),
    )
    if on_progress is not None:
        on_progress(total, total)
    key = key_numbers(g_row)
    key["strategy_run"] = {
        k: run[k]
        for k in ("converged", "control_updates", "tangent_plane_error_deg", "rod_angle_deg", "final_joints_deg")
    }
    key["grid"] = {"n": n, "span_deg": span_deg, "resolution": [s.camera.width, s.camera.height]}
    for name, g in (("row_aligned", g_row), ("run", g_run)):
        outputs.write_npz(
            out / f"fig4_{name}.npz",
            q5_deg=g.q5_deg,
            q6_deg=g.q6_deg,
            C1=g.C1,
            C2=g.C2,
            s1=g.s1,
            s2=g.s2,
            reachable=g.reachable,
            tangent_angles_deg=g.tangent_angles_deg,
        )
    outputs.write_json(out / "fig4.json", key)
    return Fig4Result(key, g_row, g_run, run)


def goal_grid(s: Scenario, goal_joints_deg: Sequence[float]) -> Fig4Grid:
    """Figure 4(j)'s background: √(C1² + C2²) around the accuracy experiment's goal pose, from the
    lights' true projections (a view of the function, not a measurement): seconds instead of
    rendering ~1000 frames."""
    return compute_grid(s, np.deg2rad(goal_joints_deg), span_deg=45.0, n=31, extra_tangent_deg=(), projected=True)
