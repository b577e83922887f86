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

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem, State

from ..core import affine, broyden, motion, restore_view
from .affine_estimator import FRAME_FAILED, FRAME_READY
from .c_evaluator import InitialView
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
    settle: float = 0.5  # hold after the Step-2 sweep
    step8_range: float = np.deg2rad(40.0)  # Step 8: the largest single joint-4 move of its search
    step8_speed: float = np.deg2rad(20.0)
    limit_margin: float = np.deg2rad(0.5)
    # The accuracy experiment (§5): t0 is a view recorded at the goal (`reference_view` input),
    # not the image where the strategy starts.
    use_reference_view: bool = False
    # Steps 1 and 3: the affine frame needs four lights, not all of them (issue 10).
    min_lights: int = 4
    # Step 8 compares views up to an image rotation and translation (3 dof): three lights leave
    # three equations for the residual. It needs no affine frame, so not the four of min_lights
    # (start_light_cut_b restores a view where the pose cuts two of the five lights).
    step8_min_lights: int = 3
    # Step 1. A run composed after a scripted move gets `start` when the move has settled: the
    # accuracy experiment's move to its start takes under 3 s (45 deg at 60 deg/s, blended, and
    # its settle), so 10 s means the script is stuck, not slow.
    start_timeout: float = 10.0
    # Step 1: the tracker initialises on the first frame that shows every light apart; at rest
    # that takes a few frames, 3 s only passes when a light is really hidden.
    lights_timeout: float = 3.0
    # Step 2a: an outward leg of the sweep also turns back when two of its lights will be within
    # this many light radii of each other by the time the turn takes effect, at the speed they
    # close in at (the tracker's `light_radius_px`): under GL a light is flagged cut at about 3.2
    # radii from a neighbour closing in head-on (start_light_hidden_b), while two lights passing
    # side by side at 3.6 radii stay whole (its minus leg).
    sweep_apart_radii: float = 3.0
    # A light lost within this many radii of another one (in the frame before) is merging with
    # it, not blinking: the sweep turns at once, without waiting for `sweep_lost_frames`.
    sweep_near_radii: float = 4.0
    # ... and a light counts as lost there after this many frames in a row: a light at the cut
    # test's threshold blinks out for single frames, at rest too (start_light_cut_b under VTK:
    # one blink 3 deg into the sweep cut it to a sixth of its amplitude).
    sweep_lost_frames: int = 2
    # Step 2b: the estimator factorises in the update after recording ends (one frame); 1 s is
    # thirty frames.
    frame_timeout: float = 1.0
    # Step 3: lights and Π(t0) must be valid at t0; the arm is at rest, so a second without them
    # means a light is lost, not late.
    measure_timeout: float = 1.0
    # Steps 4-7 failure counters. A command clipped at a joint limit on 3 updates in a row is the
    # controller pushing against the limit, not one overshooting step. Undefined control vectors
    # are the controller's to judge (it holds, backtracks, and gives up with a reason after
    # 2 HOLD_PERIODS + 1 = 7 periods, core/broyden.py); 8 in a row is only the backstop.
    max_limit_updates: int = 3
    max_undefined_updates: int = 8
    # Steps 4-7 at a joint limit (issue 14 fault 5): "other_solution" turns joint 6 half a turn and
    # servos again (the zero set's other solution, Figure 3), "fail" ends failed.
    at_joint_limit: str = "other_solution"
    # Joint 5's angle where the camera was set up with joint 6's axis on its optical ray (§5: the
    # camera aligned by hand at the nominal pose). Joints 4-6 meet at the wrist, on that ray, so
    # (q5, q6) -> (2 aligned_joint5 - q5, q6 +- pi) turns the object half a turn about the ray:
    # the image turns about the principal point, T_p(S) keeps the ray and image rows stay rows,
    # and the zero of C past the limit maps to the other solution (Figure 3). The set-up's one
    # number, as joint 6's half turn itself; off it, the servo closes what is left.
    aligned_joint5: float = np.pi / 2
    # That half turn, and the return to the best pose when the servo gives up: the tracker's gate
    # (3 light radii a frame) follows far faster; at 45 deg/s peak a light 150 px from the centre
    # of the turn moves 4 px a frame.
    servo_move_speed: float = np.deg2rad(45.0)
    # Step 8 (core/restore_view.py): joint 4 is probed at still poses. Probe 1 is
    # `step8_first_step` from where the servo converged: at about 1.5 px of Procrustes rms per
    # degree of joint 4 (the default object, 3 m), 5 deg moves the rms by ~8 px, far above the
    # tracker's 0.05 px, so the secant through probes 0 and 1 already predicts the minimum; a
    # bracket then grows by at most `step8_growth` times its last step and `step8_range`, up to
    # joint 4's limits (with limit_margin). 3 rather than 2: on synthetic residuals with minima
    # 5-60 deg away it saves a probe more often than it overshoots (tests/test_step8_search.py).
    step8_first_step: float = np.deg2rad(5.0)
    step8_growth: float = 3.0
    # Between probes the arm moves this many times faster than `step8_speed` (the old coarse
    # sweep's 60 deg/s, which the tracker follows): it is still when the residual is measured.
    step8_fast_factor: float = 3.0
    # Each probe is measured once the arm is still: no tracked light moved more than
    # `step8_still_px` between two frames. At ~1.7 px per degree of joint 4 that is the arm turning
    # under 0.4 deg/s, i.e. (critically damped at 20 rad/s) within ~0.02 deg of rest; under image
    # noise the lights jitter more than that and the probe waits the whole hold. Measured on the
    # default run (rendered, kp = 400): after a 60 deg/s blend ends the arm is
    # 1.3 deg behind its command, 0.23 deg 0.2 s later and 0.0004 deg 0.3 s later, so
    # `step8_hold` = 0.3 s, after which the rms is averaged over `step8_probe_frames` frames.
    step8_still_px: float = 0.02
    step8_hold: float = 0.3
    step8_probe_frames: int = 3
    # Inside a bracket the search stops when the step to the parabola's vertex would move the rms
    # by less than the rms's own spread at the best probe (restore_view.rms_spread: the floor /
    # sqrt(2 (2n - 3)), 0.047 px on the default's 0.175 px floor with five lights), not a fixed
    # 0.05 px: with lights of 2.7 px the floor is 0.27 px and its raster part changes from pose
    # to pose.
    # A parabola's interpolation converges superlinearly; 12 probes are a stuck search.
    step8_max_probes: int = 12
    # Where t0's lights were lost at a probe, the search closes in to this far from it: a light is
    # cut or hidden over degrees of joint 4, not fractions of one.
    step8_barrier_gap: float = np.deg2rad(1.0)
    # Steps 4-8 again while C is out of tolerance after Step 8: joint 4 keeps T_p(S) on a row
    # only while it projects to an image column (the paper aligned the camera by hand, §5). Each
    # round's Step 8 turns joint 4 less than the last, so its tilt shrinks with it.
    # The servo's own `tolerance`: the rounds converge to where the view is t0's turned in the
    # image with C = 0, the goal under perspective too (p on the rim, its tangent on a row).
    restore_rounds: int = 3
    restore_tolerance: float = 2e-3
    # A converged update's Newton step is refused when it is this many times the step before it.
    # Near the goal both are image noise through J^-1, two draws of one 2-D Gaussian: their ratio
    # exceeds k with probability 1 / (1 + k^2), 6% at 4 (a refusal then costs a round, ~3 updates).
    # A Jacobian gone wrong commands far more (body_noise5: 14 times).
    converged_step_growth: float = 4.0
    # Convergence is judged on the mean of the control vector over the frames at rest before
    # each update, not on one frame's: where the lights are a few pixels across, y moves from
    # frame to frame by more than `tolerance` at a still pose (noise_5_res_320x240 under GL: 3.5e-3
    # in s2, a light flagged in some frames and not others, centres jumping 0.1 px). A frame
    # counts once the arm has settled after its step (`motion.servo_settle_time` of the scenario's
    # kp, kd): critically damped at 20 rad/s (the default), a lag decays to (1 + w t) exp(-w t) =
    # 20% in 0.15 s, under 0.01 deg for the steps near the goal (<= 0.5 deg over 0.6 s); the
    # servo's 0.4 s at rest leave 7-8 frames. Where none is left (a short period, a soft servo)
    # the judged y is one frame's, as before.
    rest_settle: float = 0.15
    # The mean is within `tolerance`, or within `noise_sigmas` of its own standard error (the
    # frames' spread over the root of their number): a mean of a zero residual falls outside two
    # of them with probability under 5% (chi-square with 1 or 2 degrees of freedom), and a
    # tighter test asks for a zero the image cannot resolve.
    noise_sigmas: float = 2.0

    def step8_time_bound(self) -> float:
        """Simulated time Step 8 may take: every probe (and the final move) one longest move and
        its hold."""
        move = motion.blend_duration(0.0, self.step8_range, self.step8_fast_factor * self.step8_speed)
        return (self.step8_max_probes + 1) * (move + self.step8_hold + 2 * self.period)


# The controller's `gave_up` codes (core/broyden.py GAVE_UP_*) in words.
_GAVE_UP_REASONS = {
    broyden.GAVE_UP_RETRIES: "fewer than {n} lights valid after every trial step the controller made from its "
    "last pose with a defined control vector (lights lost to the pose)",
    broyden.GAVE_UP_NOT_REPEATED: "the control vector measured again at the controller's last defined pose did "
    "not repeat (the lights' identities changed while fewer than {n} were valid)",
    broyden.GAVE_UP_LOST: "fewer than {n} lights valid, even back at the controller's last pose where they "
    "had been (lights lost, not to the pose)",
}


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
    # Steps 4-7's own moves, while the controller is disabled: "flip" (half a turn of joint 6 to
    # the other solution), "return" (to the best pose, then failed with `pending_reason`),
    # "round" (a pause before another round of Steps 4-8).
    servo_move: str = ""
    servo_move_t0: float = 0.0
    pending_reason: str = ""
    flipped: bool = False
    flip_targets: tuple = ()  # (q5, q6) of the other solution's ways, not yet tried
    restarting: bool = False  # after the flip, until the controller's first update of its new run
    updates_before: float = 0.0  # control updates of the servo runs before the flip
    best: tuple = ()  # (|y|, joint command where y was measured (6,), t): the lowest |y| so far
    samples: tuple = ()  # Step 8: the finished probes, (q4 command, rms px)
    probe_frames: tuple = ()  # Step 8: the lights (n, 2; NaN where not tracked) in the probe's last frames at rest
    probe_uv: np.ndarray | None = None  # Step 8: the lights in the probe's previous frame
    step8_lights: tuple = ()  # Step 8: the lights it compares (tracked at t0 and where it starts)
    step8_views: tuple = ()  # Step 8: the lights (n, 2) at each finished probe, in step with samples
    step8_view: np.ndarray | None = None  # Step 8: the lights the probe measured (its frames' mean)
    step8: dict = field(default_factory=dict)
    rounds: tuple = ()  # per finished round of Steps 4-8: {updates, q4_turn_deg, residual_after, last_step_refused}
    round_pose: tuple = ()  # the joint command where the last finished round's Step 8 ended
    pending_done: bool = False  # the return ends DONE (a later round given up), not FAILED
    # Step 2a: the lights tracked when the sweep started, those seen on the current outward leg
    # (a loss among them turns the sweep back), and where each leg turned, (tag, deg from q0).
    sweep_lights: tuple = ()
    sweep_watch: tuple = ()
    sweep_gaps: np.ndarray | None = None  # (n, n) image distances of the lights when the leg was watched first
    sweep_lost: tuple = ()  # per light, frames in a row it has been lost while watched
    sweep_prev_uv: np.ndarray | None = None  # the lights in the sweep's previous frame
    sweep_turns: tuple = ()
    # The controller's Jacobian when the last round ended (4, row-major), offered to the next
    # round's first update; () once that round's controller has started.
    warm_jacobian: tuple = ()
    # This servo run started from the last round's Jacobian: one update within tolerance ends it.
    warm_run: bool = False
    # Joints 5, 6's step commanded at this servo run's last update (rad; () before its first): a
    # Newton iteration that converges takes shrinking steps, so a step at convergence far larger
    # than it comes from a Jacobian gone wrong (Broyden secants on noise-sized moves, issue 10).
    servo_step: tuple = ()
    # The converged run's last step was refused (that Jacobian is not offered to the next round).
    jacobian_suspect: bool = False
    # The control vector in the frames at rest since the last move (Steps 4-7, and Step 8's final
    # probe), and its per-frame variance (trace) where the servo last judged it.
    rest_y: tuple = ()
    y_frame_var: float = 0.0
    y_frame_dof: int = 0
    reason: str = ""

    def __deepcopy__(self, memo: dict) -> SupervisorState:
        # Drake clones this state twice per camera frame. Scalars, tuples and the Move are replaced,
        # never changed in place, so a clone shares them; arrays, lists and dicts (Step 8's record
        # is updated in place, one level deep) are copied one level deep.
        out = copy.copy(self)
        for name, value in vars(self).items():
            if isinstance(value, np.ndarray | dict | list):
                setattr(out, name, value.copy())
        return out


class ReorientationSupervisor(LeafSystem):
    """Inputs: `start` (1: Step 1 waits for it), `light_uv` (2n), `light_valid` (n),
    `projection` (8), `projection_valid` (1), `frame_status` (1), `affine_frame` (abstract),
    `control_vector` (2), `joint_offsets` (2), `controller_updates` (1), `at_limit` (2: the
    controller's last command cut at a limit of joint 5, 6), `controller_held` (1: its periods
    without a control vector), `controller_gave_up` (1: 0, or why the controller gave up:
    core/broyden.py GAVE_UP_*), `controller_remeasured` (1: its updates that measured again on a
    backtrack, not counted against `max_updates`),
    `contour_measurement` (abstract ContourMeasurement), `reference_view` (abstract ReferenceView;
    read only with `use_reference_view`).
    Outputs: `joint_desired_state` (12), `phase` (1, Phase code), `done` (1), `recording` (1),
    `measure_request` (1), `servo_enable` (1), `tangent_plane` (6, TangentPlane),
    `tangent_plane_valid` (1), `servo_record` (6, ServoRecord: the latest control update),
    `offset_limits` (4: joints 5 and 6's limits as offsets from the servo start, for the controller),
    `tangent_fit` (abstract dict: Step 3's measurement as used), `initial_view` (abstract
    InitialView: t0's lights and tangent, for the evaluator), `control_vector_at_rest` (2: in
    Steps 4-7, C's mean over the frames at rest since the arm's last step, for the controller)."""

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
        self._at_limit = self.DeclareVectorInputPort("at_limit", 2)
        # The controller's periods held for want of a control vector (fewer than four lights).
        self._held = self.DeclareVectorInputPort("controller_held", 1)
        # Non-zero once the controller has given up on an undefined control vector (the code says why).
        self._gave_up = self.DeclareVectorInputPort("controller_gave_up", 1)
        # Of its updates, those that only measured again on a backtrack's return (optional).
        self._remeasured = self.DeclareVectorInputPort("controller_remeasured", 1)
        # The controller's Jacobian estimate (4, row-major), kept from one round to the next.
        self._jacobian = self.DeclareVectorInputPort("controller_jacobian", 4)
        self._affine = self.DeclareAbstractInputPort("affine_frame", AbstractValue.Make(AffineFrameValue()))
        self._contour = self.DeclareAbstractInputPort("contour_measurement", AbstractValue.Make(ContourMeasurement()))
        self._reference = self.DeclareAbstractInputPort("reference_view", AbstractValue.Make(ReferenceView()))
        # Optional (the rendered tracker's): without it the sweep turns back only on a lost light.
        self._radius = self.DeclareVectorInputPort("light_radius_px", 1)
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
            "servo_enable",
            1,
            flag(lambda s: s.phase is Phase.SERVO and not s.servo_move),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "offset_limits",
            4,
            lambda c, o: o.SetFromVector(self._offset_limits(self.state(c))),
            prerequisites_of_calc=ticket,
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
        # The controller's control vector: its mean over the frames at rest since the arm's last
        # move (this frame's among them), so that its Newton steps and Broyden secants are the
        # pose's, not one frame's noise; this frame's where there are none (moving, or y undefined).
        self.DeclareVectorOutputPort(
            "control_vector_at_rest",
            2,
            lambda c, o: o.SetFromVector(self._y_at_rest(c)),
            prerequisites_of_calc={self.time_ticket(), self._y.ticket(), *ticket},
        )
        self.DeclareVectorOutputPort(
            "initial_jacobian",
            4,
            lambda c, o: o.SetFromVector(np.asarray(self.state(c).warm_jacobian or np.full(4, np.nan), float)),
            prerequisites_of_calc=ticket,
        )
        # t0's lights and tangent, for the evaluator to fit Π(0) again to the lights it sees now.
        self.DeclareAbstractOutputPort(
            "initial_view",
            lambda: AbstractValue.Make(InitialView()),
            lambda c, o: o.set_value(self._initial_view(self.state(c))),
            prerequisites_of_calc=ticket,
        )

    # ----------------------------------------------------------------------------------------
    def state(self, context: Context) -> SupervisorState:
        """The supervisor's state in `context` (for results after a run, and tests)."""
        return context.get_abstract_state(self._state).get_value()

    @staticmethod
    def _initial_view(s: SupervisorState) -> InitialView:
        tangent = s.tangent_fit.get("tangent")
        if s.uv0 is None or tangent is None:
            return InitialView()
        return InitialView(np.asarray(s.uv0, float), np.asarray(tangent, float))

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
        s.rest_y = ()

    def _at_rest(self, s: SupervisorState, t: float) -> bool:
        return s.move.done(t) and t - (s.move.t0 + s.move.duration) >= self.p.rest_settle - 1e-9

    def _collect_rest_y(self, context: Context, s: SupervisorState, t: float) -> None:
        """Keep this frame's control vector when the arm has settled after its last move."""
        if self._at_rest(s, t):
            y = self._y.Eval(context)
            if np.all(np.isfinite(y)):
                s.rest_y = s.rest_y + (tuple(float(v) for v in y),)

    def _y_at_rest(self, context: Context) -> np.ndarray:
        """The `control_vector_at_rest` output: in Steps 4-7, the mean of the frames at rest so
        far and this one (the frames the supervisor judges the update by)."""
        s, t = self.state(context), context.get_time()
        y = np.asarray(self._y.Eval(context), float)
        if s.phase is not Phase.SERVO or not np.all(np.isfinite(y)) or not self._at_rest(s, t):
            return y
        return np.mean(np.array(s.rest_y + (tuple(y),), float), axis=0)

    def _rest_mean(self, s: SupervisorState, var: tuple | None = None) -> tuple[np.ndarray, float, float]:
        """(mean y, its noise floor, per-frame variance) over the frames at rest: the floor is
        `noise_sigmas` standard errors of the mean, in the units of `error_norm`. `var`: a
        per-frame variance measured elsewhere and its degrees of freedom, pooled with these
        frames' own (few frames, as at Step 8's final probe, say little about their spread)."""
        Y = np.array(s.rest_y, float).reshape(-1, 2)
        n = len(Y)
        dof = max(n - 1, 0)
        own = float(np.trace(np.atleast_2d(np.cov(Y.T)))) if dof else 0.0
        if var is not None and var[1] > 0:
            own = (own * dof + var[0] * var[1]) / (dof + var[1])
        se = np.sqrt(own / n)
        return Y.mean(axis=0), self.error_norm([self.p.noise_sigmas * se, 0.0]), own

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
            self._start_sweep(s, t, valid)
        elif t - s.started_at > self.p.lights_timeout:
            self._enter(
                s,
                Phase.FAILED,
                t,
                f"the tracker sees {int(valid.sum())} of the {self.p.n_lights} lights at the start "
                f"(lights {np.flatnonzero(~valid).tolist()} missing; the affine frame needs {self.p.min_lights})",
            )

    def _start_sweep(self, s: SupervisorState, t: float, valid: np.ndarray) -> None:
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
        s.plan = ((plus, d / 4, "sweep+"), (minus, d / 2, "sweep-"), (q0, d / 4, "sweep0"))
        s.sweep_lights, s.sweep_watch, s.sweep_turns = tuple(bool(v) for v in valid), (), ()
        self._enter(s, Phase.SWEEP, t)

    def _phase_sweep(self, context: Context, s: SupervisorState, t: float) -> None:
        # Step 2a: rotate z1 (joint 4) while the estimator records.
        self._turn_sweep_on_loss(context, s, t)
        if self._queue(s, t):
            self._enter(s, Phase.SETTLE, t)

    def _turn_sweep_on_loss(self, context: Context, s: SupervisorState, t: float) -> None:
        """Step 2a needs views of the lights, not a given angle: Property 2 asks for >= 2 views
        of >= 4 non-coplanar lights with 3-D motion between them. So an outward leg of the sweep
        turns back as soon as a light tracked at its start is lost (`sweep_lost_frames` frames:
        cut or hidden by the object or the arm, or merged with another) or two lights close in
        on each other (`_closing`), instead of sweeping on through poses where lights are lost,
        merge and cross and come back with their identities in doubt (start_light_cut_b under
        GL: two lights merged at +13 deg and came apart swapped; the accuracy experiment's
        full-box starts, where Step 2 found no four lights seen together). Same joint-4 speed;
        only the angle changes, to where the lights stay tracked. A leg that turns back goes on
        to the other side (the + leg) or back to t0's pose (the - leg)."""
        if s.tag not in ("sweep+", "sweep-") or not s.sweep_lights:
            return
        q0 = s.plan[-1][0] if s.plan else s.move.q_to
        pos = s.move.position(t)
        if s.tag == "sweep-" and pos[3] >= q0[3]:
            # The way back from the + side: lights lost there return.
            s.sweep_watch, s.sweep_gaps, s.sweep_lost, s.sweep_prev_uv = (), None, (), None
            return
        uv, valid = self._tracked(context)
        start = np.array(s.sweep_lights)
        first = not s.sweep_watch
        watch = start & valid if first else np.array(s.sweep_watch)
        gaps = np.linalg.norm(uv[:, None] - uv[None], axis=2)
        if first or s.sweep_gaps is None:
            s.sweep_gaps = gaps
        prev_uv = uv if s.sweep_prev_uv is None else s.sweep_prev_uv
        prev_gaps = np.linalg.norm(prev_uv[:, None] - prev_uv[None], axis=2)
        s.sweep_prev_uv = uv
        lost = np.where(watch & ~valid, np.asarray(s.sweep_lost or np.zeros(len(valid)), int) + 1, 0)
        s.sweep_lost = tuple(int(k) for k in lost)
        lost_now = lost >= self.p.sweep_lost_frames
        # A light lost next to another one is merging with it, not blinking: no second frame.
        lost_now |= (lost == 1) & self._near(context, prev_gaps, valid)
        if not lost_now.any() and not self._closing(context, gaps, prev_gaps, s.sweep_gaps, watch, valid):
            s.sweep_watch = tuple(bool(w) for w in watch | (start & valid))
            s.sweep_gaps = np.fmin(s.sweep_gaps, np.where(np.isfinite(s.sweep_gaps), np.inf, gaps))
            return
        # At the very end of a leg the command is stopping anyway: a turn would only break its blend.
        left = abs(s.move.q_to[3] - pos[3])
        if left < 2.0 * abs(pos[3] - s.move.position(t - self.p.period)[3]):
            return
        a, d = self.p.sweep_amplitude, self.p.sweep_duration
        s.sweep_turns = s.sweep_turns + ((s.tag, float(np.degrees(pos[3] - q0[3]))),)
        s.sweep_watch, s.sweep_gaps, s.sweep_lost, s.sweep_prev_uv = (), None, (), None
        target = q0.copy()
        if s.tag == "sweep+":
            # On to the other side at the sweep's own speed (d/2 for 2a), then back to q0.
            target[3] -= a
            duration, tag, s.plan = d / 2 * abs(target[3] - pos[3]) / (2 * a), "sweep-", ((q0, d / 4, "sweep0"),)
        else:
            duration, tag, s.plan = d / 4 * abs(q0[3] - pos[3]) / a, "sweep0", ()
        self._go(s, target, max(duration, 2 * self.p.period), t, tag)

    def _radius_px(self, context: Context) -> float | None:
        if not self._radius.HasValue(context):
            return None
        r = float(self._radius.Eval(context)[0])
        return r if np.isfinite(r) and r > 0 else None

    def _near(self, context: Context, prev_gaps: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Per light: within `sweep_near_radii` light radii of a light tracked now, in the previous
        frame."""
        r = self._radius_px(context)
        if r is None:
            return np.zeros(len(valid), bool)
        with np.errstate(invalid="ignore"):
            near = (prev_gaps < self.p.sweep_near_radii * r) & valid[None, :] & ~np.eye(len(valid), dtype=bool)
        return near.any(axis=1)

    # The sweep's turn takes effect about this many frames after the frame that calls for it (the
    # tracker's frame is one old, and the arm runs on while it stops): two closing lights are
    # judged where they will be then.
    SWEEP_TURN_LAG_FRAMES = 2.0

    def _closing(
        self,
        context: Context,
        gaps: np.ndarray,
        prev_gaps: np.ndarray,
        gaps0: np.ndarray,
        watch: np.ndarray,
        valid: np.ndarray,
    ) -> bool:
        """A watched light and another tracked light (one that shows during the sweep counts) that
        will be within `sweep_apart_radii` light radii when the turn takes effect, at the speed
        they close in at, and closer than when the leg first saw them both by more than the
        centroids' jitter (a quarter radius: a pair that starts close is not turned back from)."""
        r = self._radius_px(context)
        if r is None:
            return False
        pair = (watch[:, None] | watch[None]) & valid[:, None] & valid[None] & ~np.eye(len(valid), dtype=bool)
        with np.errstate(invalid="ignore"):
            speed = np.nan_to_num(np.clip(prev_gaps - gaps, 0.0, None))
            ahead = gaps - self.SWEEP_TURN_LAG_FRAMES * speed
            near = pair & (ahead < self.p.sweep_apart_radii * r) & (gaps < gaps0 - 0.25 * r)
        return bool(near.any())

    def _phase_settle(self, context: Context, s: SupervisorState, t: float) -> None:
        if t - s.phase_t0 >= self.p.settle:
            self._enter(s, Phase.BUILD_FRAME, t)

    def _phase_build_frame(self, context: Context, s: SupervisorState, t: float) -> None:
        # Step 2b: the estimator factorises when recording ends.
        status = self._frame.Eval(context)[0]
        if status == FRAME_READY:
            self._enter(s, Phase.MEASURE_TANGENT, t)
        elif status == FRAME_FAILED:
            turns = ", ".join(f"{deg:+.1f} deg" for _, deg in s.sweep_turns)
            where = f" (the sweep turned back at joint 4 {turns} from t0: lights lost beyond)" if turns else ""
            self._enter(s, Phase.FAILED, t, f"affine frame: {self._affine.Eval(context).message}{where}")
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
        s.servo_step, s.jacobian_suspect = (), False
        self._enter(s, Phase.SERVO, t)

    def _offset_limits(self, s: SupervisorState) -> np.ndarray:
        """Joints 5 and 6's limits (inside the margin) as offsets from the servo start: the box
        the controller's commands stay in. NaN (unbounded) before the servo starts."""
        if s.q_servo0 is None:
            return np.full(4, np.nan)
        lo, hi = self._bounds()
        return np.concatenate([lo[4:6] - s.q_servo0[4:6], hi[4:6] - s.q_servo0[4:6]])

    def _phase_servo(self, context: Context, s: SupervisorState, t: float) -> np.ndarray | None:
        # Steps 4–7: the controller closes the loop at its own rate; here its commands become
        # smooth joint targets and convergence is judged on each of its updates.
        # The frames up to the last tick are those the controller averaged when it updated there
        # (`control_vector_at_rest`); this update sees that update's count.
        judged = s.rest_y
        self._collect_rest_y(context, s, t)
        if s.servo_move:
            self._servo_move(context, s, t)
            return None
        held = self._held.Eval(context)[0] if self._held.HasValue(context) else 0.0
        if held >= self.p.max_undefined_updates:
            self._fail(
                s,
                t,
                f"the controller held still for {int(held)} control periods: fewer than "
                f"{self.p.min_lights} lights valid (lights lost?)",
            )
            return None
        gave_up = int(self._gave_up.Eval(context)[0]) if self._gave_up.HasValue(context) else 0
        if gave_up:
            self._give_up(s, t, _GAVE_UP_REASONS.get(gave_up, "the controller gave up").format(n=self.p.min_lights))
            return None
        updates = self._updates.Eval(context)[0]
        if held > 0 and not s.restarting:
            # Without a measurement the controller's command moves only to backtrack (back to where
            # the control vector was defined): follow it, with no record and no judgement.
            q_new = s.q_servo0.copy()
            q_new[4:6] += self._offsets.Eval(context)
            q_new = self._clip(q_new)
            if not np.array_equal(q_new, s.move.q_to):
                self._go(s, q_new, self.p.move_fraction * self.p.control_period, t, "servo")
            return None
        # After the flip or a round's Step 8 the controller starts a new run (the rising edge of
        # servo_enable) whose first update counts 1; while disabled its count is 0, so the old
        # run's count (a warm round may end at 1) cannot pass for the new run's first update.
        if updates == s.seen_updates or (s.restarting and updates != 1.0):
            return None
        s.seen_updates, s.restarting, s.warm_jacobian = updates, False, ()
        total = s.updates_before + updates
        remeasured = self._remeasured.Eval(context)[0] if self._remeasured.HasValue(context) else 0.0
        y = self._y.Eval(context)
        # One frame's y moves by more than the tolerance at a still pose where the lights are a few
        # pixels across: its mean over the frames at rest is the pose's (the controller stepped
        # from it), judged against its own noise floor.
        floor = 0.0
        if np.all(np.isfinite(y)) and judged:
            s.rest_y = judged
            y, floor, var = self._rest_mean(s)
            s.y_frame_var, s.y_frame_dof = var, len(judged) - 1
        err = self.error_norm(y)
        if np.isfinite(err) and (not s.best or err < s.best[0]):
            # y was measured at the command of the previous update, which the arm has reached.
            s.best = (err, tuple(s.move.q_to), t)
        q_new = s.q_servo0.copy()
        q_new[4:6] += self._offsets.Eval(context)
        q_clip = self._clip(q_new)  # the controller keeps inside the limits; this only guards
        row = np.zeros(len(ServoRecord.get_fields()))
        record = ServoRecord(row)
        record.update, record.t, record.y1, record.y2, record.q5, record.q6 = (
            total,
            t,
            y[0],
            y[1],
            q_clip[4],
            q_clip[5],
        )
        pressed = q_clip[4:6] != q_new[4:6]
        if self._at_limit.HasValue(context):
            pressed |= self._at_limit.Eval(context) > 0.5
        s.limit_count = s.limit_count + 1 if pressed.any() else 0
        s.nan_count = s.nan_count + 1 if not np.isfinite(err) else 0
        s.ok_count = s.ok_count + 1 if err < max(self.p.tolerance, floor) else 0
        # Two in a row guard a Jacobian just probed; a later round's is the last round's converged
        # one, and the round starts a Newton step from the goal: one update within tolerance (its
        # step is still taken) ends it.
        converged = s.ok_count >= (1 if s.warm_run else self.p.consecutive)
        step = q_clip[4:6] - s.move.q_to[4:6]
        growth = self.p.converged_step_growth
        if converged and s.servo_step and np.linalg.norm(step) > growth * np.linalg.norm(s.servo_step):
            # y is within tolerance where the arm stands, but the Jacobian predicts a step far
            # larger than the one that brought it there: a converging iteration's steps shrink, so
            # that Jacobian is off (body_noise5: 0.75 deg from |y| = 0.0016, C 0.02 after Step 8,
            # 0.63 deg off T_p(S)). Stay where y was measured; the next round probes afresh.
            q_clip, step, s.jacobian_suspect = s.move.q_to.copy(), np.zeros(2), True
            record.q5, record.q6 = q_clip[4], q_clip[5]
        s.servo_step = tuple(step)
        duration = self.p.move_fraction * self.p.control_period
        if converged:
            # The last step is of the order of the tolerance: blended at Step 8's speed between
            # probes (at least motion.blend_duration's 0.2 s) instead of over the servo's share
            # of a control period, as no update waits for it; Step 8's first probe waits for the
            # arm to be still after it either way. 0.4 s less of every run (README, "Trial cost").
            duration = motion.blend_duration(s.move.q_to, q_clip, self.p.step8_fast_factor * self.p.step8_speed)
        self._go(s, q_clip, duration, t, "servo")
        if converged:
            # Converged: the step just commanded from this update's y is kept (Step 8 starts when
            # it ends). Holding where the arm stood left that y, up to the tolerance (~0.1 deg),
            # in the result; the step is a Newton step on a Jacobian that has converged too.
            self._start_step8(s, t)
        elif s.limit_count >= self.p.max_limit_updates:
            self._at_joint_limit(s, t, 4 if pressed[0] else 5)
        elif s.nan_count >= self.p.max_undefined_updates:
            self._fail(
                s, t, f"the control vector has been undefined for {self.p.max_undefined_updates} updates (lights lost?)"
            )
        elif updates - remeasured >= self.p.max_updates:
            # The budget is per servo run: the run after the flip starts far from its zero, with no
            # Jacobian, as the first one did. It counts Broyden iterations: a backtrack's measurement
            # again at the last defined command (to check it repeats) is not one, and going round a
            # patch where lights merge or hide would otherwise spend the budget on it.
            spent = f" ({int(remeasured)} more measured again on backtracking)" if remeasured else ""
            self._give_up(s, t, f"not converged within {self.p.max_updates} control updates{spent} (|y| = {err:.3g})")
        return row

    def _at_joint_limit(self, s: SupervisorState, t: float, joint: int) -> None:
        """The controller has held `joint` at its limit for max_limit_updates updates: the zero it
        heads for lies past the limit. Joint 5: turn the object half a turn about the optical ray
        (joint 6 half a turn, joint 5 mirrored about `aligned_joint5`), onto the other solution
        of the zero set (Figure 3), once; otherwise give up. Joint 6's half turn alone left the
        servo as far from that solution as joint 5 was from its mirror (23 deg in
        joint_limit_other_solution), where its probes' Jacobian did not lead it there."""
        lo, hi = self._bounds()
        at = np.degrees(s.move.q_to[joint])
        lim_lo, lim_hi = np.degrees(self.p.joint_limits[joint])
        why = (
            f"goal beyond joint {joint + 1}'s limit: the controller held joint {joint + 1} at {at:.1f} deg "
            f"(limits [{lim_lo:g}, {lim_hi:g}] deg) for {s.limit_count} updates"
        )
        if joint != 4 or self.p.at_joint_limit != "other_solution" or s.flipped:
            self._give_up(s, t, why + (", also after turning to the other solution" if s.flipped else ""))
            return
        q6 = s.move.q_to[5]
        turns = sorted((x for x in (q6 + np.pi, q6 - np.pi) if lo[5] <= x <= hi[5]), key=abs)
        if not turns:
            self._give_up(s, t, why + "; joint 6 cannot turn half a turn to the other solution within its limits")
            return
        q5 = float(np.clip(2.0 * self.p.aligned_joint5 - s.move.q_to[4], lo[4], hi[4]))
        s.flip_targets, s.flipped = tuple((q5, q6_to) for q6_to in turns), True
        s.pending_reason = why
        self._turn_joint6(s, t)

    def _turn_joint6(self, s: SupervisorState, t: float) -> None:
        """Half a turn of joint 6 (and joint 5 to its mirror), the next way not tried yet (the
        lights' paths differ: one way may pass them across each other or behind the object)."""
        q = s.move.q_to.copy()
        s.warm_run = False  # the other solution's servo run probes its Jacobian afresh
        (q[4], q[5]), s.flip_targets = s.flip_targets[0], s.flip_targets[1:]
        self._go(s, q, motion.blend_duration(s.move.position(t), q, self.p.servo_move_speed), t, "flip")
        s.servo_move, s.servo_move_t0 = "flip", t

    def _fail(self, s: SupervisorState, t: float, reason: str) -> None:
        if not self._back_to_last_round(s, t, reason):
            self._enter(s, Phase.FAILED, t, reason)

    def _back_to_last_round(self, s: SupervisorState, t: float, reason: str) -> bool:
        """A later round of Steps 4-8 that fails is abandoned: the arm returns to where the last
        finished round's Step 8 left it (C within tolerance where that round's servo converged,
        the view restored: the paper's strategy's own end) and the run ends done. False in the
        first round."""
        if not s.round_pose:
            return False
        q = np.asarray(s.round_pose, float)
        k = len(s.rounds)
        # Said plainly: the view is restored there, but C was off its tolerance after that Step 8
        # (why the round ran), so Theorem 1's goal holds there only to that |C|.
        after = s.rounds[-1]["residual_after"]
        s.pending_reason = (
            f"round {k + 1} of Steps 4-8 abandoned ({reason}); back at round {k}'s restored view, where "
            f"|y| = {after:.3g} after Step 8, {after / self.p.restore_tolerance:.0f} x the tolerance "
            f"{self.p.restore_tolerance:g}: C is not within tolerance at the end"
        )
        s.pending_done = True
        self._enter(s, Phase.SERVO, t)
        self._go(s, q, motion.blend_duration(s.move.position(t), q, self.p.servo_move_speed), t, "return")
        s.servo_move, s.servo_move_t0 = "return", t
        return True

    def _give_up(self, s: SupervisorState, t: float, reason: str) -> None:
        """Steps 4-7 end failed: back to the best pose reached (lowest |y|), then FAILED with the
        reason and that pose (or, in a later round, back where the last round ended)."""
        if self._back_to_last_round(s, t, reason):
            return
        if not s.best:
            self._enter(s, Phase.FAILED, t, reason)
            return
        err, q_best, _ = s.best
        q_best = np.asarray(q_best, float)
        s.pending_reason = (
            f"{reason}; best |y| = {err:.3g} at joints 5, 6 = {np.degrees(q_best[4]):.2f}, "
            f"{np.degrees(q_best[5]):.2f} deg, where the arm returned"
        )
        self._go(s, q_best, motion.blend_duration(s.move.position(t), q_best, self.p.servo_move_speed), t, "return")
        s.servo_move, s.servo_move_t0 = "return", t

    def _servo_move(self, context: Context, s: SupervisorState, t: float) -> None:
        """The flip, the return or the pause before another round, with the controller disabled;
        after it settles (and at least a
        control period, so that the controller sees servo_enable fall and starts afresh). A flip
        that loses the lights (fewer than min_lights tracked) turns back and tries the other way;
        with none left, or still without them at the end, the servo gives up."""
        settled = s.move.done(t) and t - (s.move.t0 + s.move.duration) >= self.p.settle
        if s.servo_move == "flip":
            n_valid = int(self._tracked(context)[1].sum())
            if n_valid < self.p.min_lights and s.flip_targets:
                self._turn_joint6(s, t)
                return
            if settled and n_valid < self.p.min_lights:
                self._give_up(
                    s,
                    t,
                    f"{s.pending_reason}; turning joint 6 to the other solution lost the lights "
                    f"({n_valid} of {self.p.n_lights} tracked)",
                )
                return
        if not settled or t - s.servo_move_t0 < self.p.control_period:
            return
        if s.servo_move == "return":
            s.servo_move = ""
            if s.pending_done:
                s.step8["last_round_abandoned"] = s.pending_reason
                # Done (round k's result stands: its servo converged, its view restored), with the
                # reason on record: a converged run whose C is off its tolerance says so.
                self._enter(s, Phase.DONE, t, s.pending_reason)
                return
            self._enter(s, Phase.FAILED, t, s.pending_reason)
            return
        s.servo_move, s.restarting = "", True
        s.updates_before += s.seen_updates
        s.seen_updates = 0.0  # the controller counts its new run from 0 (0 while disabled)
        s.q_servo0 = s.move.q_to.copy()
        s.ok_count = s.limit_count = s.nan_count = 0
        s.servo_step = ()

    def error_norm(self, y: Sequence[float]) -> float:
        """|y| for the convergence test: |s| (signed), or sqrt|C| (paper) so both are in radians."""
        y = np.asarray(y, float)
        if self.p.residual == "paper":
            return float(np.sqrt(np.linalg.norm(y)))
        return float(np.linalg.norm(y))

    # Step 8 -------------------------------------------------------------------------------
    def _search_params(self) -> restore_view.SearchParams:
        p = self.p
        return restore_view.SearchParams(
            first_step=p.step8_first_step,
            max_step=p.step8_range,
            growth=p.step8_growth,
            max_probes=p.step8_max_probes,
            # A probe is measured once no light moves more than step8_still_px a frame: a smaller
            # change of the rms is not resolved (a floor of zero, exact lights, would ask for more).
            least_tolerance=p.step8_still_px,
            barrier_gap=p.step8_barrier_gap,
        )

    def _start_step8(self, s: SupervisorState, t: float) -> None:
        """Step 8: rotate z1 (joint 4) to where the current projections match the initial ones up
        to an image rotation and translation: a search over still joint-4 probes for the minimum
        of the Procrustes residual (core/restore_view.py), the first probe where the servo
        converged."""
        s.samples, s.probe_frames, s.probe_uv, s.step8_lights = (), (), None, ()
        s.step8_views, s.step8_view = (), None
        s.tag = "probe"
        q4 = float(s.move.q_to[3])
        s.step8 = {"q4_start": q4, "q4_lo": q4, "q4_hi": q4, "probes": 0}
        if s.rounds:
            s.step8["rounds"] = [dict(r) for r in s.rounds]
        self._enter(s, Phase.RESTORE_VIEW, t)

    def _step8_lights(self, valid: np.ndarray, s: SupervisorState) -> np.ndarray | None:
        """The lights Step 8 compares with t0's view, one set for the whole search (rms over other
        sets would not compare): those tracked at t0 and where the search starts, less any lost
        at a probe (`valid`: tracked in the probe's measurement, not in a single frame) while
        `step8_min_lights` remain (the probes so far are compared again on those). None when
        fewer than `step8_min_lights`."""
        if not s.step8_lights:
            both = np.all(np.isfinite(s.uv0), axis=1) & valid
            if both.sum() < self.p.step8_min_lights:
                return None
            s.step8_lights = tuple(bool(b) for b in both)
        lights = np.array(s.step8_lights)
        kept = lights & valid
        if self.p.step8_min_lights <= kept.sum() < lights.sum():
            # A light of the set is lost at this probe (cut or hidden by the pose: start_light_cut_b
            # cuts a light near the start pose, where the view is restored): the search goes on with
            # the lights it still sees, every probe so far compared again on them (one set for all).
            s.step8_lights = tuple(bool(b) for b in kept)
            s.samples = tuple(
                (q, float(affine.image_procrustes(view, s.uv0, kept)[2]) if np.isfinite(r) else r)
                for (q, r), view in zip(s.samples, s.step8_views, strict=True)
            )
            return kept
        return lights

    def _probe_rms(self, context: Context, s: SupervisorState, t: float) -> float | None:
        """The current probe's rms once the arm is still (the tracked lights stopped moving), or
        after `step8_hold`: the Procrustes rms of the lights' mean over the probe's last frames
        (+inf when fewer than `step8_min_lights` of Step 8's set were tracked there); None while
        the arm moves or settles. Which lights a probe lost is judged on those frames together:
        a light the tracker drops for a frame as the arm comes to rest (x02_small_lights' lights
        of 2.7 px, flagged at single frames) is not lost there, and would otherwise have left the
        whole search with the few lights still tracked in that frame."""
        if not s.move.done(t):
            s.probe_frames, s.probe_uv = (), None
            return None
        uv, _ = self._tracked(context)
        moved = np.inf
        if s.probe_uv is not None:
            d = np.abs(uv - s.probe_uv)
            d = d[np.all(np.isfinite(d), axis=1)]
            moved = float(d.max()) if d.size else np.inf
        s.probe_frames, s.probe_uv = (s.probe_frames + (uv,))[-self.p.step8_probe_frames :], uv
        if moved <= self.p.step8_still_px:
            frames = s.probe_frames[-2:]
        elif t - (s.move.t0 + s.move.duration) >= self.p.step8_hold - 1e-9:
            frames = s.probe_frames
        else:
            return None
        stack = np.array(frames)
        seen = np.any(np.isfinite(stack[..., 0]), axis=0)
        view = np.full_like(uv, np.nan)
        view[seen] = np.nanmean(stack[:, seen], axis=0)
        s.probe_frames, s.probe_uv, s.step8_view = (), None, view
        lights = self._step8_lights(seen, s)
        if lights is None or not seen[lights].all():
            return float("inf")
        return float(affine.image_procrustes(view, s.uv0, lights)[2])

    def _phase_restore_view(self, context: Context, s: SupervisorState, t: float) -> None:
        if s.tag == "final":
            self._collect_rest_y(context, s, t)
        rms = self._probe_rms(context, s, t)
        if rms is None:
            return
        q4 = float(s.move.q_to[3])
        if s.tag == "final":
            # Step 8's result: the restored view against the initial one, up to a rotation and a
            # translation in the image.
            lights = np.array(s.step8_lights)
            if np.isfinite(rms):
                angle, _, _ = affine.image_procrustes(s.uv0, s.step8_view, lights)
                s.step8.update(final_rms_px=float(rms), final_image_rotation_deg=float(np.degrees(angle)))
            s.step8["q4_restored"] = q4
            self._end_round(context, s, t)
            return
        s.samples = s.samples + ((q4, rms),)
        s.step8_views = s.step8_views + (s.step8_view,)
        qs = [q for q, _ in s.samples]
        s.step8.update(q4_lo=min(qs), q4_hi=max(qs), probes=len(s.samples))
        # The probes as measured (deg, px; rms null where t0's lights were not all tracked): what
        # a failed search is judged by.
        s.step8["probes_deg_px"] = [[float(np.degrees(q)), float(r) if np.isfinite(r) else None] for q, r in s.samples]
        lo, hi = self._bounds()
        step = restore_view.next_probe(
            s.samples, float(lo[3]), float(hi[3]), self._search_params(), n_lights=int(sum(s.step8_lights))
        )
        if step.kind == "failed":
            self._fail(s, t, step.reason)
            return
        q = s.move.q_to.copy()
        q[3] = step.q4
        self._go(s, q, motion.blend_duration(s.move.q_to, q, self.p.step8_fast_factor * self.p.step8_speed), t)
        s.tag = "probe"
        if step.kind == "done":
            finite = [r for _, r in s.samples if np.isfinite(r)]
            s.step8.update(q4=float(step.q4), rms_px=float(min(finite)))
            s.tag = "final"

    def _end_round(self, context: Context, s: SupervisorState, t: float) -> None:
        """After Step 8 the view is restored; Theorem 1's goal holds there only if C is still
        near zero (within `restore_tolerance`, on the still arm). Otherwise Steps 4-8 run again
        from here (a fresh Broyden run: its Jacobian was for the old joint 4), up to
        `restore_rounds`."""
        # C at the restored view: the mean over the final probe's frames at rest (this frame's when
        # the arm came to rest sooner), against the noise floor of that mean, its frames' spread
        # pooled with the servo's last (a few frames say little about their own spread).
        y = self._y.Eval(context)
        if not s.rest_y and np.all(np.isfinite(y)):
            s.rest_y = (tuple(float(v) for v in y),)
        floor = 0.0
        if s.rest_y:
            y, floor, _ = self._rest_mean(s, (s.y_frame_var, s.y_frame_dof))
        err = self.error_norm(y)
        total = s.updates_before + s.seen_updates
        done_before = sum(r["updates"] for r in s.rounds)
        s.rounds = s.rounds + (
            {
                "updates": int(total - done_before),
                "q4_turn_deg": float(np.degrees(s.step8["q4_restored"] - s.step8["q4_start"])),
                "residual_after": err,
                "last_step_refused": s.jacobian_suspect,
            },
        )
        s.step8["rounds"] = [dict(r) for r in s.rounds]
        s.round_pose = tuple(s.move.q_to)
        if not np.isfinite(err) or err < max(self.p.restore_tolerance, floor):
            self._enter(s, Phase.DONE, t)
            return
        if len(s.rounds) >= self.p.restore_rounds:
            # The rounds are spent with C still off its tolerance after the last Step 8: done (the
            # view restored, the last servo converged), saying how far C is from its goal there.
            self._enter(
                s,
                Phase.DONE,
                t,
                f"{len(s.rounds)} rounds of Steps 4-8 run: |y| = {err:.3g} after the last Step 8, "
                f"{err / self.p.restore_tolerance:.1f} x the tolerance {self.p.restore_tolerance:g}: "
                "C is not within tolerance at the end",
            )
            return
        # Through the servo's own moves: the controller must see servo_enable low for a control
        # period to start afresh, and Step 8 may have taken less. It starts from this round's
        # Jacobian: Step 8 turned joint 4 by a few degrees, which changes dC/dq5,6 little, and
        # probing it again would cost two control updates of every round.
        if self._jacobian.HasValue(context) and not s.jacobian_suspect:
            J = np.asarray(self._jacobian.Eval(context), float)
            s.warm_jacobian = tuple(J.tolist()) if np.all(np.isfinite(J)) else ()
        s.warm_run, s.jacobian_suspect = bool(s.warm_jacobian), False
        self._enter(s, Phase.SERVO, t)
        s.servo_move, s.servo_move_t0 = "round", t

    def _phase_done(self, context: Context, s: SupervisorState, t: float) -> None:
        pass

    def _phase_failed(self, context: Context, s: SupervisorState, t: float) -> None:
        pass


__all__ = ["ReorientationSupervisor", "SupervisorParams", "SupervisorState"]
