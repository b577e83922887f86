"""`ReorientationSupervisor`: the Object Re-Orientation Strategy (§4.1, Steps 1–8) as explicit
phases held in abstract state. It commands the joints (smoothly blended targets), tells the
affine estimator when to record, asks the ContourPointMeasurer for the contour tangent (Step 3),
hands T_p(S) = span(Ξ(0), Q) to the C evaluator, enables the adaptive controller (Steps 4–7) and
finally restores the view by rotating joint 4 (Step 8). Motions before or after the strategy
(an experiment's own moves) are JointScripts composed around it (systems/joint_script.py).

It sees only tracked lights, quantities computed from them, Step 3's measurement and its own
joint commands: no image, no plant state, no camera model, no ground truth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State

from ..core import affine, motion
from .affine_estimator import FRAME_FAILED, FRAME_READY
from .contour_point_measurer import ContourMeasurement
from .phases import Phase
from .port_types import AffineFrameValue, ServoRecord, TangentPlane
from .reference_view import ReferenceView


@dataclass
class SupervisorParams:
    """What the strategy needs to know: its own commands, rates, tolerances, budgets and waits.
    No calibration."""

    q_home: np.ndarray  # joint command at the start (rad)
    n_lights: int
    joint_limits: np.ndarray  # 6×2 (rad): the arm's own limits, to stay inside
    period: float = 1.0 / 30.0  # the camera's frame period: the supervisor's rate
    control_period: float = 1.0  # the controller's (the paper's 1 Hz)
    residual: str = "signed"
    tolerance: float = 2e-3  # on |s| (signed) or on sqrt|C| (paper)
    consecutive: int = 2  # updates within tolerance in a row = converged
    max_updates: int = 30  # Steps 4-7 budget (control updates)
    move_fraction: float = 0.6  # a servo step's blend takes this share of a control period
    sweep_amplitude: float = np.deg2rad(20.0)
    sweep_duration: float = 3.0
    settle: float = 0.5  # hold after a sweep or Step 8's final move
    step8_range: float = np.deg2rad(40.0)
    step8_speed: float = np.deg2rad(20.0)
    limit_margin: float = np.deg2rad(0.5)
    # The accuracy experiment (§5): t0 is a view recorded at the goal (`reference_view` input),
    # not the image where the strategy starts.
    use_reference_view: bool = False
    # Steps 1 and 3: the affine frame needs four lights, not all of them (issue 10).
    min_lights: int = 4
    # Step 1. A run composed after a scripted move gets `start` when the move has settled: the
    # accuracy experiment's move to its start takes under 4 s (45 deg at 30 deg/s, blended, and
    # its settle), so 10 s means the script is stuck, not slow.
    start_timeout: float = 10.0
    # Step 1: the tracker initialises on the first frame that shows every light apart; at rest
    # that takes a few frames, 3 s only passes when a light is really hidden.
    lights_timeout: float = 3.0
    # Step 2b: the estimator factorises in the update after recording ends (one frame); 1 s is
    # thirty frames.
    frame_timeout: float = 1.0
    # Step 3: lights and Π(t0) must be valid at t0; the arm is at rest, so a second without them
    # means a light is lost, not late.
    measure_timeout: float = 1.0
    # Steps 4-7 failure counters. A command clipped at a joint limit on 3 updates in a row is the
    # controller pushing against the limit, not one overshooting step; 5 undefined control vectors
    # in a row (5 s at 1 Hz) are lights lost, not a tracker hiccup.
    max_limit_updates: int = 3
    max_undefined_updates: int = 5
    # Step 8: the coarse sweep runs this many times faster than `step8_speed` (it only brackets the
    # minimum), the fine sweeps at this fraction of it (the lag behind the command is smaller).
    step8_fast_factor: float = 3.0
    step8_slow_factor: float = 0.5
    # The fast sweep's minimum lags by up to a few degrees (arm and tracker behind the command):
    # the fine sweeps cover ±6 deg around it.
    step8_fine_half_range: float = np.deg2rad(6.0)


@dataclass
class SupervisorState:
    """The strategy's phase and what it carries between its updates (cloned by Drake at each
    update: only small values and immutable tuples)."""

    phase: Phase = Phase.INIT
    phase_t0: float = 0.0
    started_at: float | None = None  # when `start` arrived (Step 1)
    move: motion.Move | None = None
    plan: tuple = ()  # queued (q_to, duration, tag)
    tag: str = ""
    q_servo0: np.ndarray | None = None  # command when the servo started
    plane: np.ndarray = field(default_factory=lambda: np.full(6, np.nan))
    uv0: np.ndarray | None = None  # initial projections (Step 3a)
    tangent_fit: dict = field(default_factory=dict)
    seen_updates: float = 0.0
    ok_count: int = 0
    limit_count: int = 0
    nan_count: int = 0
    samples: tuple = ()  # Step 8: (tag, q4 command, rms)
    step8: dict = field(default_factory=dict)
    reason: str = ""


class ReorientationSupervisor(LeafSystem):
    """Inputs: `start` (1: Step 1 waits for it), `light_uv` (2n), `light_valid` (n),
    `projection` (8), `projection_valid` (1), `frame_status` (1), `affine_frame` (abstract),
    `control_vector` (2), `joint_offsets` (2), `controller_updates` (1), `contour_measurement`
    (abstract ContourMeasurement), `reference_view` (abstract ReferenceView; read only with
    `use_reference_view`).
    Outputs: `joint_desired_state` (12), `phase` (1, Phase code), `done` (1), `recording` (1),
    `measure_request` (1), `servo_enable` (1), `tangent_plane` (6, TangentPlane),
    `tangent_plane_valid` (1), `servo_record` (6, ServoRecord: the latest control update),
    `tangent_fit` (abstract dict: Step 3's measurement as used)."""

    def __init__(self, params: SupervisorParams):
        super().__init__()
        self.p = params
        n = params.n_lights
        self._start = self.DeclareVectorInputPort("start", 1)
        self._uv = self.DeclareVectorInputPort("light_uv", 2 * n)
        self._valid = self.DeclareVectorInputPort("light_valid", n)
        self._pi = self.DeclareVectorInputPort("projection", 8)
        self._pi_valid = self.DeclareVectorInputPort("projection_valid", 1)
        self._frame = self.DeclareVectorInputPort("frame_status", 1)
        self._y = self.DeclareVectorInputPort("control_vector", 2)
        self._offsets = self.DeclareVectorInputPort("joint_offsets", 2)
        self._updates = self.DeclareVectorInputPort("controller_updates", 1)
        self._affine = self.DeclareAbstractInputPort("affine_frame", AbstractValue.Make(AffineFrameValue()))
        self._contour = self.DeclareAbstractInputPort("contour_measurement", AbstractValue.Make(ContourMeasurement()))
        self._reference = self.DeclareAbstractInputPort("reference_view", AbstractValue.Make(ReferenceView()))
        init = SupervisorState(move=motion.hold(params.q_home))
        self._state = self.DeclareAbstractState(AbstractValue.Make(init))
        # Histories leave through this port into a VectorLogSink: one row per control update.
        self._record = self.DeclareDiscreteState(np.full(len(ServoRecord.get_fields()), np.nan))
        self.DeclarePeriodicUnrestrictedUpdateEvent(params.period, 0.0, self._update)
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareVectorOutputPort(
            "joint_desired_state", 12, self._calc_desired, prerequisites_of_calc={self.time_ticket(), *ticket}
        )
        flag = lambda f: lambda c, o: o.SetAtIndex(0, float(f(self.state(c))))  # noqa: E731
        self.DeclareVectorOutputPort("phase", 1, flag(lambda s: s.phase.code), prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("done", 1, flag(lambda s: s.phase is Phase.DONE), prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort(
            "recording", 1, flag(lambda s: s.phase is Phase.SWEEP), prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort("measure_request", 1, flag(self._wants_measurement), prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort(
            "servo_enable", 1, flag(lambda s: s.phase is Phase.SERVO), prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "tangent_plane",
            len(TangentPlane.get_fields()),
            lambda c, o: o.SetFromVector(self.state(c).plane),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "tangent_plane_valid", 1, flag(lambda s: np.all(np.isfinite(s.plane))), prerequisites_of_calc=ticket
        )
        self.DeclareStateOutputPort("servo_record", self._record)
        self.DeclareAbstractOutputPort(
            "tangent_fit",
            lambda: AbstractValue.Make({}),
            lambda c, o: o.set_value(self.state(c).tangent_fit),
            prerequisites_of_calc=ticket,
        )

    # ----------------------------------------------------------------------------------------
    def state(self, context: Context) -> SupervisorState:
        """The supervisor's state in `context` (for results after a run, and tests)."""
        return context.get_abstract_state(self._state).get_value()

    def _wants_measurement(self, s: SupervisorState) -> bool:
        return s.phase is Phase.MEASURE_TANGENT and not self.p.use_reference_view

    def _calc_desired(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self.state(context).move.state(context.get_time()))

    def _enter(self, s: SupervisorState, phase: Phase, t: float, reason: str = "") -> None:
        s.phase, s.phase_t0 = phase, t
        if reason:
            s.reason = reason

    def _go(self, s: SupervisorState, q_to: np.ndarray, duration: float, t: float, tag: str = "") -> None:
        s.move = motion.Move(s.move.position(t), np.asarray(q_to, float), t, duration)
        s.tag = tag

    def _queue(self, s: SupervisorState, t: float) -> bool:
        """Start the next queued move once the current one has finished; True when idle."""
        if not s.move.done(t):
            return False
        if s.plan:
            (q_to, duration, tag), s.plan = s.plan[0], s.plan[1:]
            self._go(s, q_to, duration, t, tag)
            return False
        return True

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.p.joint_limits[:, 0] + self.p.limit_margin, self.p.joint_limits[:, 1] - self.p.limit_margin

    def _limits_ok(self, q: np.ndarray) -> bool:
        lo, hi = self._bounds()
        return bool(np.all((q >= lo) & (q <= hi)))

    def _clip(self, q: np.ndarray) -> np.ndarray:
        return np.clip(q, *self._bounds())

    def _tracked(self, context: Context) -> tuple[np.ndarray, np.ndarray]:
        n = self.p.n_lights
        uv = self._uv.Eval(context).reshape(n, 2).copy()
        valid = self._valid.Eval(context) > 0.5
        uv[~valid] = np.nan
        return uv, valid

    # ----------------------------------------------------------------------------------------
    def _update(self, context: Context, state: State) -> None:
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        t = context.get_time()
        record = getattr(self, "_phase_" + s.phase.key)(context, s, t)
        if record is not None:
            state.get_mutable_discrete_state(self._record).set_value(record)

    def _phase_init(self, context: Context, s: SupervisorState, t: float) -> None:
        # Step 1: wait for `start`, then until the tracker holds every light.
        if s.started_at is None:
            if self._start.Eval(context)[0] > 0.5:
                s.started_at = t
            elif t - s.phase_t0 > self.p.start_timeout:
                self._enter(s, Phase.FAILED, t, f"no start within {self.p.start_timeout:g} s")
                return
            if self.p.use_reference_view and self._reference.Eval(context).failure:
                self._enter(s, Phase.FAILED, t, self._reference.Eval(context).failure)
                return
            if s.started_at is None:
                return
        _, valid = self._tracked(context)
        if valid.sum() >= self.p.min_lights:
            self._start_sweep(s, t)
        elif t - s.started_at > self.p.lights_timeout:
            self._enter(
                s,
                Phase.FAILED,
                t,
                f"the tracker sees {int(valid.sum())} of the {self.p.n_lights} lights at the start "
                f"(lights {np.flatnonzero(~valid).tolist()} missing; the affine frame needs {self.p.min_lights})",
            )

    def _start_sweep(self, s: SupervisorState, t: float) -> None:
        q0 = s.move.q_to.copy()
        a, d = self.p.sweep_amplitude, self.p.sweep_duration
        plus, minus = q0.copy(), q0.copy()
        plus[3] += a
        minus[3] -= a
        if not (self._limits_ok(plus) and self._limits_ok(minus)):
            self._enter(
                s, Phase.FAILED, t, f"the joint-4 sweep of +/-{np.degrees(a):.1f} deg would pass joint 4's limits"
            )
            return
        s.plan = ((plus, d / 4, "sweep"), (minus, d / 2, "sweep"), (q0, d / 4, "sweep"))
        self._enter(s, Phase.SWEEP, t)

    def _phase_sweep(self, context: Context, s: SupervisorState, t: float) -> None:
        # Step 2a: rotate z1 (joint 4) while the estimator records.
        if self._queue(s, t):
            self._enter(s, Phase.SETTLE, t)

    def _phase_settle(self, context: Context, s: SupervisorState, t: float) -> None:
        if t - s.phase_t0 >= self.p.settle:
            self._enter(s, Phase.BUILD_FRAME, t)

    def _phase_build_frame(self, context: Context, s: SupervisorState, t: float) -> None:
        # Step 2b: the estimator factorises when recording ends.
        status = self._frame.Eval(context)[0]
        if status == FRAME_READY:
            self._enter(s, Phase.MEASURE_TANGENT, t)
        elif status == FRAME_FAILED:
            self._enter(s, Phase.FAILED, t, f"affine frame: {self._affine.Eval(context).message}")
        elif t - s.phase_t0 > self.p.frame_timeout:
            self._enter(s, Phase.FAILED, t, "the affine estimator built no frame")

    def _phase_measure_tangent(self, context: Context, s: SupervisorState, t: float) -> None:
        # Step 3: Π(t0) from the tracked lights, [u v] from the contour, Q = u R(0) + v C(0).
        if self.p.use_reference_view:
            # Accuracy runs: t0 is the recorded reference view; its Π comes from its recorded
            # light projections in the affine frame built by this run's sweep.
            ref = self._reference.Eval(context)
            if not ref.recorded:
                self._enter(s, Phase.FAILED, t, ref.failure or "no reference view recorded")
                return
            frame = self._affine.Eval(context).frame
            ok = np.all(np.isfinite(ref.uv), axis=1)
            Pi0, _ = affine.projection_matrix(frame.points, ref.uv, ok)
            s.uv0, s.tangent_fit = ref.uv, ref.contour.measurement.as_dict()
            self._set_plane(s, Pi0, ref.contour.measurement.tangent)
            self._start_servo(s, t)
            return
        contour = self._contour.Eval(context)
        if contour.failure:
            self._enter(s, Phase.FAILED, t, contour.failure)
            return
        uv, valid = self._tracked(context)
        if self._pi_valid.Eval(context)[0] < 0.5 or valid.sum() < self.p.min_lights:
            if t - s.phase_t0 > self.p.measure_timeout:
                self._enter(
                    s, Phase.FAILED, t, f"fewer than {self.p.min_lights} lights tracked at t0: cannot compute Pi(t0)"
                )
            return
        if contour.pending:
            return
        Pi0, _ = affine.vector_to_pi(self._pi.Eval(context))
        self._set_plane(s, Pi0, contour.measurement.tangent)
        s.uv0, s.tangent_fit = uv, contour.measurement.as_dict()
        self._start_servo(s, t)

    def _set_plane(self, s: SupervisorState, Pi0: np.ndarray, uv_tangent: np.ndarray) -> None:
        _, _, Xi0 = affine.camera_vectors(Pi0)
        Q = affine.tangent_vector(Pi0, uv_tangent)
        plane = TangentPlane.Zero()
        plane.xi0_x, plane.xi0_y, plane.xi0_z = Xi0
        plane.q_x, plane.q_y, plane.q_z = Q
        s.plane = plane[:]

    def _start_servo(self, s: SupervisorState, t: float) -> None:
        s.q_servo0 = s.move.q_to.copy()
        s.ok_count = s.limit_count = s.nan_count = 0
        self._enter(s, Phase.SERVO, t)

    def _phase_servo(self, context: Context, s: SupervisorState, t: float) -> np.ndarray | None:
        # Steps 4–7: the controller closes the loop at its own rate; here its commands become
        # smooth joint targets and convergence is judged on each of its updates.
        updates = self._updates.Eval(context)[0]
        if updates == s.seen_updates:
            return None
        s.seen_updates = updates
        y = self._y.Eval(context)
        err = self.error_norm(y)
        q_new = s.q_servo0.copy()
        q_new[4:6] += self._offsets.Eval(context)
        q_clip = self._clip(q_new)
        row = np.zeros(len(ServoRecord.get_fields()))
        record = ServoRecord(row)
        record.update, record.t, record.y1, record.y2, record.q5, record.q6 = (
            updates,
            t,
            y[0],
            y[1],
            q_clip[4],
            q_clip[5],
        )
        s.limit_count = s.limit_count + 1 if np.any(q_clip != q_new) else 0
        self._go(s, q_clip, self.p.move_fraction * self.p.control_period, t, "servo")
        s.nan_count = s.nan_count + 1 if not np.isfinite(err) else 0
        s.ok_count = s.ok_count + 1 if err < self.p.tolerance else 0
        if s.ok_count >= self.p.consecutive:
            # Converged: the step just commanded from this update's y is kept (Step 8 starts when
            # it ends). Holding where the arm stood left that y, up to the tolerance (~0.1 deg),
            # in the result; the step is a Newton step on a Jacobian that has converged too.
            self._start_step8(s, t)
        elif s.limit_count >= self.p.max_limit_updates:
            self._enter(s, Phase.FAILED, t, "the controller keeps commanding past a joint limit of joints 5/6")
        elif s.nan_count >= self.p.max_undefined_updates:
            self._enter(
                s,
                Phase.FAILED,
                t,
                f"the control vector has been undefined for {self.p.max_undefined_updates} updates (lights lost?)",
            )
        elif updates >= self.p.max_updates:
            self._enter(
                s, Phase.FAILED, t, f"not converged within {self.p.max_updates} control updates (|y| = {err:.3g})"
            )
        return row

    def error_norm(self, y: Sequence[float]) -> float:
        """|y| for the convergence test: |s| (signed), or sqrt|C| (paper) so both are in radians."""
        y = np.asarray(y, float)
        if self.p.residual == "paper":
            return float(np.sqrt(np.linalg.norm(y)))
        return float(np.linalg.norm(y))

    # Step 8 -------------------------------------------------------------------------------
    def _start_step8(self, s: SupervisorState, t: float) -> None:
        """Step 8: rotate z1 (joint 4) to where the current projections match the initial ones up
        to an image rotation and translation: a fast sweep over ±step8_range finds the minimum of
        the Procrustes residual roughly, a slow sweep up and down around it finds it exactly."""
        q = s.move.q_to.copy()
        lo, hi = q.copy(), q.copy()
        lo[3] -= self.p.step8_range
        hi[3] += self.p.step8_range
        lo, hi = self._clip(lo), self._clip(hi)
        fast = self.p.step8_fast_factor * self.p.step8_speed
        s.plan = ((lo, motion.blend_duration(q, lo, fast), "move"), (hi, motion.blend_duration(lo, hi, fast), "coarse"))
        s.samples = ()
        s.step8 = {"q4_lo": float(lo[3]), "q4_hi": float(hi[3])}
        self._enter(s, Phase.RESTORE_VIEW, t)

    @staticmethod
    def _holds_t0_lights(valid: np.ndarray, s: SupervisorState) -> bool:
        """Step 8 compares with t0's view over one set of lights: those tracked at t0, all now."""
        return bool(valid[np.all(np.isfinite(s.uv0), axis=1)].all())

    def _phase_restore_view(self, context: Context, s: SupervisorState, t: float) -> None:
        uv, valid = self._tracked(context)
        if s.tag in ("coarse", "up", "down") and s.uv0 is not None and self._holds_t0_lights(valid, s):
            try:
                _, _, rms = affine.image_procrustes(uv, s.uv0)
                s.samples = s.samples + ((s.tag, float(s.move.position(t)[3]), float(rms)),)
            except ValueError:
                pass
        if not self._queue(s, t):
            return
        if s.tag == "coarse":
            rough = procrustes_minimum(s.samples, ("coarse",))
            if rough is None:
                self._enter(s, Phase.FAILED, t, "Step 8: no Procrustes minimum inside the joint-4 range")
                return
            q = s.move.q_to.copy()
            a, b = q.copy(), q.copy()
            a[3], b[3] = rough["q4"] - self.p.step8_fine_half_range, rough["q4"] + self.p.step8_fine_half_range
            a, b = self._clip(a), self._clip(b)
            # Slowly, both ways: the arm and the tracker lag the command, and the lag reverses
            # with the direction, so the mean of the two minima cancels it.
            slow = self.p.step8_slow_factor * self.p.step8_speed
            fast = self.p.step8_fast_factor * self.p.step8_speed
            s.plan = (
                (a, motion.blend_duration(q, a, fast), "move"),
                (b, motion.blend_duration(a, b, slow), "up"),
                (a, motion.blend_duration(b, a, slow), "down"),
            )
            s.step8["coarse_q4"] = rough["q4"]
        elif s.tag == "down":
            best = procrustes_minimum(s.samples)
            if best is None:
                self._enter(s, Phase.FAILED, t, "Step 8: no Procrustes minimum inside the fine joint-4 range")
                return
            s.step8.update(best)
            q = s.move.q_to.copy()
            q[3] = best["q4"]
            self._go(s, q, motion.blend_duration(s.move.position(t), q, self.p.step8_speed), t, "final")
        elif s.tag == "final" and t - (s.move.t0 + s.move.duration) >= self.p.settle:
            # Step 8's result: the restored view against the initial one, up to a rotation and a
            # translation in the image.
            if s.uv0 is not None and self._holds_t0_lights(valid, s):
                angle, _, rms = affine.image_procrustes(s.uv0, uv)
                s.step8.update(final_rms_px=float(rms), final_image_rotation_deg=float(np.degrees(angle)))
            s.step8["q4_restored"] = float(s.move.q_to[3])
            self._enter(s, Phase.DONE, t)

    def _phase_done(self, context: Context, s: SupervisorState, t: float) -> None:
        pass

    def _phase_failed(self, context: Context, s: SupervisorState, t: float) -> None:
        pass


def procrustes_minimum(
    samples: Sequence[tuple[str, float, float]], tags: Sequence[str] = ("up", "down")
) -> dict | None:
    """Step 8: the joint-4 command where the Procrustes residual between the current and the
    initial projections is least. `samples` are (direction, q4, rms) from a sweep up and a sweep
    down; each direction's minimum is refined by a parabola through its three lowest neighbours,
    and the two are averaged so that the lag of arm and tracker behind the command cancels."""
    minima = {}
    for tag in tags:
        pts = np.array([(q, r) for d, q, r in samples if d == tag], float)
        if len(pts) < 3:
            continue
        k = int(np.argmin(pts[:, 1]))
        if k == 0 or k == len(pts) - 1:
            continue  # at the end of the range: no minimum inside it
        (q0, r0), (q1, r1), (q2, r2) = pts[k - 1], pts[k], pts[k + 1]
        den = (q0 - q1) * (q0 - q2) * (q1 - q2)
        a = (q2 * (r1 - r0) + q1 * (r0 - r2) + q0 * (r2 - r1)) / den if den else 0.0
        b = (q2 * q2 * (r0 - r1) + q1 * q1 * (r2 - r0) + q0 * q0 * (r1 - r2)) / den if den else 0.0
        qm = -b / (2 * a) if a > 0 else q1
        minima[tag] = (float(np.clip(qm, min(q0, q2), max(q0, q2))), float(r1))
    if not minima:
        return None
    q4 = float(np.mean([m[0] for m in minima.values()]))
    return {
        "q4": q4,
        "rms_px": float(min(m[1] for m in minima.values())),
        "minima": {k: v[0] for k, v in minima.items()},
    }


__all__ = ["ReorientationSupervisor", "SupervisorParams", "SupervisorState", "procrustes_minimum"]
