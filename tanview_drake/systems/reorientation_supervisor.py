"""`ReorientationSupervisor`: the Object Re-Orientation Strategy (§4.1, Steps 1–8) as explicit
phases held in abstract state. It commands the joints (smoothly blended targets), tells the
affine estimator when to record, measures the contour tangent in the initial image (Step 3),
hands T_p(S) = span(Ξ(0), Q) to the C evaluator, enables the adaptive controller (Steps 4–7) and
finally restores the view by rotating joint 4 (Step 8).

It sees only images, tracked lights, quantities computed from them and its own joint commands:
no plant state, no camera model, no ground truth.
"""
import copy
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from ..core import affine
from ..vision.image_noise import add_image_noise
from ..core import motion
from ..vision import contour_point as tangent
from .affine_estimator import FRAME_FAILED, FRAME_READY
from .port_types import AffineFrameValue

PHASES = ("init", "record_reference", "move_to_start", "sweep", "settle", "build_frame", "measure_tangent",
          "servo", "restore_view", "tangential", "comparison", "done", "failed")
PHASE_CODE = {name: i for i, name in enumerate(PHASES)}


@dataclass
class SupervisorParams:
    """What the strategy needs to know: its own commands, rates, tolerances and budgets, and how
    to find the contour point in the image. No calibration."""
    q_home: np.ndarray                      # joint command at the start (rad)
    n_lights: int
    joint_limits: np.ndarray                # 6×2 (rad): the arm's own limits, to stay inside
    period: float = 1.0 / 30.0
    control_period: float = 1.0
    residual: str = "signed"
    tolerance: float = 2e-3                 # on |s| (signed) or on sqrt|C| (paper)
    consecutive: int = 2
    max_updates: int = 30
    move_fraction: float = 0.6
    sweep_amplitude: float = np.deg2rad(20.0)
    sweep_duration: float = 3.0
    settle: float = 0.5
    step8_range: float = np.deg2rad(40.0)
    step8_speed: float = np.deg2rad(20.0)
    limit_margin: float = np.deg2rad(0.5)
    min_lights: int = 4                     # Steps 1, 3: the affine frame needs four (issue 10)
    tangent_spec: tangent.TangentSpec = field(default_factory=tangent.TangentSpec)
    image_noise_std: float = 0.0            # the camera's intensity noise, as the tracker sees it
    seed: int = 0
    # The accuracy experiment (§5): record the view at the pose the arm starts in (tracked lights
    # and contour tangent), move to `q_run_start` while tracking, then drive back to that view.
    record_reference: bool = False
    q_run_start: np.ndarray | None = None
    # Tangential viewpoint control after Step 8 (joint-4 range in rad; 0 = none), then, for
    # comparison, the same kind of sweep of a joint that is not normal to T_p(S) (index, rad).
    tangential_range: float = 0.0
    tangential_speed: float = np.deg2rad(10.0)
    comparison_joint: int = 4
    comparison_range: float = 0.0


@dataclass
class SupervisorState:
    phase: str = "init"
    phase_t0: float = 0.0
    log: list = field(default_factory=list)            # [name, t_start, t_end]
    move: motion.Move | None = None
    plan: list = field(default_factory=list)           # queued (q_to, duration, tag)
    tag: str = ""
    q_servo0: np.ndarray | None = None                 # command when the servo started
    plane: np.ndarray = field(default_factory=lambda: np.full(6, np.nan))
    uv0: np.ndarray | None = None                      # initial projections (Step 3a)
    tangent_fit: dict = field(default_factory=dict)
    ref_uv: np.ndarray | None = None                   # recorded reference view (accuracy runs)
    ref_tangent: np.ndarray | None = None
    seen_updates: float = 0.0
    ok_count: int = 0
    limit_count: int = 0
    nan_count: int = 0
    samples: list = field(default_factory=list)         # Step 8: (tag, q4 command, rms)
    step8: dict = field(default_factory=dict)
    reason: str = ""
    history: list = field(default_factory=list)         # per control update: t, y, q5, q6

    def __deepcopy__(self, memo):
        # Drake clones abstract state at every update. Histories and samples are append-only
        # lists of immutable rows and moves are frozen, so copy the lists, not their rows.
        new = copy.copy(self)
        for name in ("plan", "samples", "history"):
            setattr(new, name, list(getattr(self, name)))
        new.log = [list(entry) for entry in self.log]
        new.tangent_fit, new.step8 = dict(self.tangent_fit), dict(self.step8)
        new.plane = self.plane.copy()
        return new


class ReorientationSupervisor(LeafSystem):
    """Inputs: `light_uv` (2n), `light_valid` (n), `projection` (8), `projection_valid` (1),
    `frame_status` (1), `affine_frame` (abstract), `control_vector` (2), `joint_offsets` (2),
    `controller_updates` (1), `color_image` (ImageRgba8U: read once, in Step 3).
    Outputs: `joint_desired_state` (12), `phase` (1), `recording` (1), `servo_enable` (1),
    `tangent_plane` (6), `tangent_plane_valid` (1), `supervisor_state` (abstract)."""

    def __init__(self, params: SupervisorParams):
        super().__init__()
        self.p = params
        n = params.n_lights
        self._uv = self.DeclareVectorInputPort("light_uv", 2 * n)
        self._valid = self.DeclareVectorInputPort("light_valid", n)
        self._pi = self.DeclareVectorInputPort("projection", 8)
        self._pi_valid = self.DeclareVectorInputPort("projection_valid", 1)
        self._frame = self.DeclareVectorInputPort("frame_status", 1)
        self._y = self.DeclareVectorInputPort("control_vector", 2)
        self._offsets = self.DeclareVectorInputPort("joint_offsets", 2)
        self._updates = self.DeclareVectorInputPort("controller_updates", 1)
        self._image = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        self._affine = self.DeclareAbstractInputPort("affine_frame", AbstractValue.Make(AffineFrameValue()))
        init = SupervisorState(move=motion.hold(params.q_home))
        self._state = self.DeclareAbstractState(AbstractValue.Make(init))
        self.DeclarePeriodicUnrestrictedUpdateEvent(params.period, 0.0, self._update)
        self.DeclareVectorOutputPort("joint_desired_state", 12, self._calc_desired,
            prerequisites_of_calc={self.time_ticket(), self.abstract_state_ticket(self._state)})
        self.DeclareVectorOutputPort("phase", 1, lambda c, o: o.SetAtIndex(0, PHASE_CODE[self._s(c).phase]),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        self.DeclareVectorOutputPort("recording", 1, lambda c, o: o.SetAtIndex(0, float(self._s(c).phase == "sweep")),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        self.DeclareVectorOutputPort("servo_enable", 1, lambda c, o: o.SetAtIndex(0, float(self._s(c).phase == "servo")),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        self.DeclareVectorOutputPort("tangent_plane", 6, lambda c, o: o.SetFromVector(self._s(c).plane),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        self.DeclareVectorOutputPort("tangent_plane_valid", 1,
                                     lambda c, o: o.SetAtIndex(0, float(np.all(np.isfinite(self._s(c).plane)))),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)})
        self.DeclareAbstractOutputPort("supervisor_state", lambda: AbstractValue.Make(SupervisorState()),
                                       lambda c, o: o.set_value(self._s(c)),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)})

    # ----------------------------------------------------------------------------------------
    def _s(self, context) -> SupervisorState:
        return context.get_abstract_state(self._state).get_value()

    def _calc_desired(self, context, output):
        output.SetFromVector(self._s(context).move.state(context.get_time()))

    def _enter(self, s: SupervisorState, phase: str, t: float, reason: str = ""):
        if s.log:
            s.log[-1][2] = t
        s.log.append([phase, t, None])
        s.phase, s.phase_t0 = phase, t
        if reason:
            s.reason = reason
        if phase in ("done", "failed") and s.log:
            s.log[-1][2] = t

    def _command(self, s: SupervisorState) -> np.ndarray:
        return s.move.q_to.copy()

    def _go(self, s, q_to, duration, t, tag=""):
        s.move = motion.Move(s.move.position(t), np.asarray(q_to, float), t, duration)
        s.tag = tag

    def _queue(self, s, t):
        """Start the next queued move once the current one has finished; True when idle."""
        if not s.move.done(t):
            return False
        if s.plan:
            q_to, duration, tag = s.plan.pop(0)
            self._go(s, q_to, duration, t, tag)
            return False
        return True

    def _limits_ok(self, q) -> bool:
        lo = self.p.joint_limits[:, 0] + self.p.limit_margin
        hi = self.p.joint_limits[:, 1] - self.p.limit_margin
        return bool(np.all((q >= lo) & (q <= hi)))

    def _clip(self, q):
        lo = self.p.joint_limits[:, 0] + self.p.limit_margin
        hi = self.p.joint_limits[:, 1] - self.p.limit_margin
        return np.clip(q, lo, hi)

    def _tracked(self, context):
        n = self.p.n_lights
        uv = self._uv.Eval(context).reshape(n, 2).copy()
        valid = self._valid.Eval(context) > 0.5
        uv[~valid] = np.nan
        return uv, valid

    # ----------------------------------------------------------------------------------------
    def _update(self, context, state):
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        t = context.get_time()
        if not s.log:
            self._enter(s, "init", t)
        getattr(self, "_phase_" + s.phase)(context, s, t)

    def _phase_init(self, context, s, t):
        # Step 1: wait until the tracker holds enough lights for the affine frame (issue 10).
        _, valid = self._tracked(context)
        if valid.sum() >= self.p.min_lights:
            if self.p.record_reference:
                self._enter(s, "record_reference", t)
            else:
                self._start_sweep(s, t)
        elif t - s.phase_t0 > 3.0:
            self._enter(s, "failed", t,
                        f"the tracker does not see {self.p.min_lights} of the {self.p.n_lights} lights at the start")

    def _phase_record_reference(self, context, s, t):
        uv, valid = self._tracked(context)
        fit = self._measure_contour(context, s, t)
        if fit is None:
            return
        s.ref_uv, s.ref_tangent, s.tangent_fit = uv, fit.tangent, fit.as_dict()
        q = np.asarray(self.p.q_run_start, float)
        if not self._limits_ok(q):
            self._enter(s, "failed", t, "the run's start pose is outside the joint limits")
            return
        self._go(s, q, motion.blend_duration(self._command(s), q, np.deg2rad(30.0)), t, "to_start")
        self._enter(s, "move_to_start", t)

    def _phase_move_to_start(self, context, s, t):
        if s.move.done(t) and t - (s.move.t0 + s.move.duration) >= self.p.settle:
            _, valid = self._tracked(context)
            if valid.sum() >= self.p.min_lights:
                self._start_sweep(s, t)
            elif t - s.phase_t0 > 10.0:
                self._enter(s, "failed", t, "lights not all tracked at the run's start pose")

    def _start_sweep(self, s, t):
        q0 = self._command(s)
        a, d = self.p.sweep_amplitude, self.p.sweep_duration
        plus, minus = q0.copy(), q0.copy()
        plus[3] += a
        minus[3] -= a
        if not (self._limits_ok(plus) and self._limits_ok(minus)):
            self._enter(s, "failed", t, f"the joint-4 sweep of +/-{np.degrees(a):.1f} deg would pass joint 4's limits")
            return
        s.plan = [(plus, d / 4, "sweep"), (minus, d / 2, "sweep"), (q0, d / 4, "sweep")]
        self._enter(s, "sweep", t)

    def _phase_sweep(self, context, s, t):
        # Step 2a: rotate z1 (joint 4) while the estimator records.
        if self._queue(s, t):
            self._enter(s, "settle", t)

    def _phase_settle(self, context, s, t):
        if t - s.phase_t0 >= self.p.settle:
            self._enter(s, "build_frame", t)

    def _phase_build_frame(self, context, s, t):
        # Step 2b: the estimator factorises when recording ends.
        status = self._frame.Eval(context)[0]
        if status == FRAME_READY:
            self._enter(s, "measure_tangent", t)
        elif status == FRAME_FAILED:
            self._enter(s, "failed", t, f"affine frame: {self._affine.Eval(context).message}")
        elif t - s.phase_t0 > 1.0:
            self._enter(s, "failed", t, "the affine estimator built no frame")

    def _measure_contour(self, context, s, t):
        """The contour point and tangent in the current image, or None (and `failed`)."""
        image = add_image_noise(np.array(self._image.Eval(context).data, copy=True), self.p.image_noise_std,
                                np.random.default_rng([self.p.seed, int(round(t * 1000))]))
        try:
            return tangent.measure(image, self.p.tangent_spec)
        except tangent.ContourError as exc:
            self._enter(s, "failed", t, f"contour tangent: {exc}")
            return None

    def _phase_measure_tangent(self, context, s, t):
        # Step 3: Π(t0) from the tracked lights, [u v] from the contour, Q = u R(0) + v C(0).
        if s.ref_uv is not None:
            # Accuracy runs: t0 is the recorded reference view; its Π comes from its recorded
            # light projections in the affine frame built by this run's sweep.
            frame = self._affine.Eval(context).frame
            ok = np.all(np.isfinite(s.ref_uv), axis=1)
            Pi0, _ = affine.projection_matrix(frame.points, s.ref_uv, ok)
            s.uv0 = s.ref_uv
            self._set_plane(s, Pi0, s.ref_tangent)
            self._start_servo(s, t)
            return
        uv, valid = self._tracked(context)
        if self._pi_valid.Eval(context)[0] < 0.5 or valid.sum() < self.p.min_lights:
            if t - s.phase_t0 > 1.0:
                self._enter(s, "failed", t, "lights not all tracked at t0: cannot compute Pi(t0)")
            return
        fit = self._measure_contour(context, s, t)
        if fit is None:
            return
        Pi0, _ = affine.vector_to_pi(self._pi.Eval(context))
        self._set_plane(s, Pi0, fit.tangent)
        s.uv0 = uv
        s.tangent_fit = fit.as_dict()
        self._start_servo(s, t)

    def _set_plane(self, s, Pi0, uv_tangent):
        _, _, Xi0 = affine.camera_vectors(Pi0)
        Q = affine.tangent_vector(Pi0, uv_tangent)
        s.plane = np.concatenate([Xi0, Q])

    def _start_servo(self, s, t):
        s.q_servo0 = self._command(s)
        s.ok_count = s.limit_count = s.nan_count = 0
        self._enter(s, "servo", t)

    def _phase_servo(self, context, s, t):
        # Steps 4–7: the controller closes the loop at its own rate; here its commands become
        # smooth joint targets and convergence is judged on each of its updates.
        updates = self._updates.Eval(context)[0]
        if updates == s.seen_updates:
            return
        s.seen_updates = updates
        y = self._y.Eval(context)
        err = self.error_norm(y)
        offsets = self._offsets.Eval(context)
        q_new = s.q_servo0.copy()
        q_new[4:6] += offsets
        q_clip = self._clip(q_new)
        s.history.append((t, float(y[0]), float(y[1]), float(q_clip[4]), float(q_clip[5])))
        s.limit_count = s.limit_count + 1 if np.any(q_clip != q_new) else 0
        self._go(s, q_clip, self.p.move_fraction * self.p.control_period, t, "servo")
        s.nan_count = s.nan_count + 1 if not np.isfinite(err) else 0
        s.ok_count = s.ok_count + 1 if err < self.p.tolerance else 0
        if s.ok_count >= self.p.consecutive:
            self._go(s, s.move.position(t), 0.0, t, "hold")  # converged: stay where it is
            self._start_step8(s, t)
        elif s.limit_count >= 3:
            self._enter(s, "failed", t, "the controller keeps commanding past a joint limit of joints 5/6")
        elif s.nan_count >= 5:
            self._enter(s, "failed", t, "the control vector has been undefined for 5 updates (lights lost?)")
        elif updates >= self.p.max_updates:
            self._enter(s, "failed", t, f"not converged within {self.p.max_updates} control updates (|y| = {err:.3g})")

    def error_norm(self, y) -> float:
        y = np.asarray(y, float)
        if self.p.residual == "paper":
            return float(np.sqrt(np.linalg.norm(y)))
        return float(np.linalg.norm(y))

    # Step 8 -------------------------------------------------------------------------------
    def _start_step8(self, s, t):
        """Step 8: rotate z1 (joint 4) to where the current projections match the initial ones up
        to an image rotation and translation: a fast sweep over ±step8_range finds the minimum of
        the Procrustes residual roughly, a slow sweep up and down around it finds it exactly."""
        q = self._command(s)
        lo, hi = q.copy(), q.copy()
        lo[3] -= self.p.step8_range
        hi[3] += self.p.step8_range
        lo, hi = self._clip(lo), self._clip(hi)
        fast = 3.0 * self.p.step8_speed
        s.plan = [(lo, motion.blend_duration(q, lo, fast), "move"),
                  (hi, motion.blend_duration(lo, hi, fast), "coarse")]
        s.samples = []
        s.step8 = {"q4_lo": float(lo[3]), "q4_hi": float(hi[3])}
        self._enter(s, "restore_view", t)

    @staticmethod
    def _holds_t0_lights(valid, s) -> bool:
        """Step 8 compares with t0's view over one set of lights: those tracked at t0, all now."""
        return bool(valid[np.all(np.isfinite(s.uv0), axis=1)].all())

    # The fast sweep's minimum lags by up to a few degrees (arm and tracker behind the command).
    FINE_HALF_RANGE = np.deg2rad(6.0)

    def _phase_restore_view(self, context, s, t):
        uv, valid = self._tracked(context)
        if s.tag in ("coarse", "up", "down") and s.uv0 is not None and self._holds_t0_lights(valid, s):
            try:
                _, _, rms = affine.image_procrustes(uv, s.uv0)
                s.samples.append((s.tag, float(s.move.position(t)[3]), float(rms)))
            except ValueError:
                pass
        if not self._queue(s, t):
            return
        if s.tag == "coarse":
            rough = procrustes_minimum(s.samples, ("coarse",))
            if rough is None:
                self._enter(s, "failed", t, "Step 8: no Procrustes minimum inside the joint-4 range")
                return
            q = self._command(s)
            a, b = q.copy(), q.copy()
            a[3], b[3] = rough["q4"] - self.FINE_HALF_RANGE, rough["q4"] + self.FINE_HALF_RANGE
            a, b = self._clip(a), self._clip(b)
            # Slowly, both ways: the arm and the tracker lag the command, and the lag reverses
            # with the direction, so the mean of the two minima cancels it.
            slow = self.p.step8_speed / 2.0
            s.plan = [(a, motion.blend_duration(q, a, 3.0 * self.p.step8_speed), "move"),
                      (b, motion.blend_duration(a, b, slow), "up"), (a, motion.blend_duration(b, a, slow), "down")]
            s.step8["coarse_q4"] = rough["q4"]
        elif s.tag == "down":
            best = procrustes_minimum(s.samples)
            if best is None:
                self._enter(s, "failed", t, "Step 8: no Procrustes minimum inside the fine joint-4 range")
                return
            s.step8.update(best)
            q = self._command(s)
            q[3] = best["q4"]
            self._go(s, q, motion.blend_duration(s.move.position(t), q, self.p.step8_speed), t, "final")
        elif s.tag == "final" and t - (s.move.t0 + s.move.duration) >= self.p.settle:
            # Step 8's result: the restored view against the initial one, up to a rotation and a
            # translation in the image.
            if s.uv0 is not None and self._holds_t0_lights(valid, s):
                angle, _, rms = affine.image_procrustes(s.uv0, uv)
                s.step8.update(final_rms_px=float(rms), final_image_rotation_deg=float(np.degrees(angle)))
            if self.p.tangential_range > 0:
                self._start_tangential(s, t)
            else:
                self._enter(s, "done", t)

    # Tangential viewpoint control (after Step 8) ------------------------------------------
    def _start_tangential(self, s, t):
        s.step8["q4_restored"] = float(self._command(s)[3])
        self._start_joint_sweep(s, t, 3, self.p.tangential_range, "tangential")

    def _start_joint_sweep(self, s, t, joint, rng, phase):
        """q -> q - rng -> q + rng -> q on one joint (bounded by the limits) at tangential_speed."""
        q = self._command(s)
        lo, hi = q.copy(), q.copy()
        lo[joint] -= rng
        hi[joint] += rng
        lo, hi = self._clip(lo), self._clip(hi)
        v = self.p.tangential_speed
        s.plan = [(lo, motion.blend_duration(q, lo, v), phase), (hi, motion.blend_duration(lo, hi, v), phase),
                  (q, motion.blend_duration(hi, q, v), phase)]
        self._enter(s, phase, t)

    def _phase_tangential(self, context, s, t):
        if self._queue(s, t):
            if self.p.comparison_range > 0:
                self._start_joint_sweep(s, t, self.p.comparison_joint, self.p.comparison_range, "comparison")
            else:
                self._enter(s, "done", t)

    def _phase_comparison(self, context, s, t):
        if self._queue(s, t):
            self._enter(s, "done", t)

    def _phase_done(self, context, s, t):
        pass

    def _phase_failed(self, context, s, t):
        pass


def procrustes_minimum(samples, tags=("up", "down")):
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
    return {"q4": q4, "rms_px": float(min(m[1] for m in minima.values())),
            "minima": {k: v[0] for k, v in minima.items()}}
