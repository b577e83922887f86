"""Adaptive (Broyden) Jacobian servo for Step 6 of the Object Re-Orientation Strategy.

Section 4 of Kutulakos & Jagersand drives joints 5 and 6 so that the control vector (C1, C2) (or
the signed residuals (s1, s2)) goes to zero with "an adaptive controller which continuously
updates a local estimate of the image Jacobian" (their ref. [20], Jagersand & Nelson). The scheme
follows Jagersand's uncalibrated visual servoing: an initial Jacobian from one small move per joint,
then Broyden rank-one updates ``J += (dy - J dq) dq^T / (dq^T dq)`` after every move that is large
enough to carry information, and a (damped, clipped) Newton step ``dq = -gain J^+ y``.

The servo only ever sees the measured 2-vector y and its own joint commands q (offsets, radians,
relative to the servo start): no plant state, no camera model. Plain numpy; the Drake LeafSystem
that calls ``broyden_step`` once per control period lives elsewhere.

Where y is undefined (fewer than four lights: Π, hence Eq. 3, undefined; issue 14 fault 3) there is
no measurement and no update. The servo first holds (an occluder passing through the view
leaves); if y stays undefined it backtracks, as a line search does when a trial step lands where
the objective cannot be evaluated: back to the last command where y was defined, then a shorter
step, then the same shorter step turned to either side, the Jacobian kept throughout. Lights that
merge in the image, or one hidden behind the object or the arm, make a small patch of joint
space undefined; the goal generally lies beyond it, so the way round matters more than the wait.

The servo is a pure function, ``broyden_step(state, y, params) -> (new_state, q)``, over a frozen
``BroydenState`` (its arrays read-only), so that the state can live in a Drake Context and be
replaced, never changed in place. ``BroydenServo`` wraps it for use outside Drake.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "broyden_update",
    "broyden_step",
    "BroydenParams",
    "BroydenState",
    "BroydenServo",
    "PROBE_STEP_DEG",
    "MAX_STEP_DEG",
    "MIN_UPDATE_STEP_DEG",
    "MAX_CONDITION",
    "HOLD_PERIODS",
    "MAX_RETRIES",
    "RETRY_TURN_DEG",
    "retry_step",
    "GAVE_UP_RETRIES",
    "GAVE_UP_NOT_REPEATED",
    "GAVE_UP_LOST",
]

# The servo's defaults, in the units a scenario states them in (deg); the scenario, the
# controller system and the servo all take them from here.
PROBE_STEP_DEG = 2.0
MAX_STEP_DEG = 8.0
MIN_UPDATE_STEP_DEG = 0.02
MAX_CONDITION = 1e4
# An undefined control vector is waited out for this many control periods (seconds at the paper's
# 1 Hz: an occluder passing through the view) before the servo backtracks.
HOLD_PERIODS = 3
# Trial steps from the last defined command before the servo gives up: the shorter step, the two
# turned ones and the two turned twice as far, square to the blocked step (see `retry_step`): a
# patch where two lights merge while a third is cut can be wider than the step (the accuracy
# experiment's full box, run 7: every step within 45 deg of the Newton step was blocked; at 90 deg
# the servo went round).
MAX_RETRIES = 5
# A turned retry stays a descent direction of the linear model y + J dq (cos 45 deg > 0) while
# moving sideways by as much as forwards: round a patch the size of the step.
RETRY_TURN_DEG = 45.0
# Why the servo gave up (`BroydenState.gave_up`; 0: it has not). Every trial step met an undefined
# y; or y, measured again at the same command after a backtrack, did not repeat: a control vector
# that changes at a still pose is not the pose's (the lights' identities changed while they were
# hidden or merged: with four lights the affine fit is exact and cannot tell), and servoing on it
# would drive to a false zero.
GAVE_UP_RETRIES = 1
GAVE_UP_NOT_REPEATED = 2
# Or y stayed undefined for hold_periods more at the last command where it had been defined (after
# the return, or without a step to undo): lost where the lights were seen, not to the pose.
GAVE_UP_LOST = 3
# A repeat must agree to within this fraction of the change the blocked step was predicted to make
# (J dq): image noise moves y by far less than a step does, a swap of identities by as much.
REPEAT_TOLERANCE = 0.5


def broyden_update(J: np.ndarray, dq: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Broyden's rank-one secant update: the smallest change of J with ``J_new dq = dy``.

    Returns a new array; for dq = 0 (no information) J is returned unchanged (as a copy).
    """
    J = np.array(J, dtype=float)
    dq = np.asarray(dq, dtype=float).reshape(-1)
    dy = np.asarray(dy, dtype=float).reshape(-1)
    nn = float(dq @ dq)
    if nn == 0.0:
        return J
    return J + np.outer(dy - J @ dq, dq) / nn


def _cond(J: np.ndarray) -> float:
    if not np.all(np.isfinite(J)):
        return float("inf")
    return float(np.linalg.cond(J))


@dataclass(frozen=True)
class BroydenParams:
    """The servo's settings (radians). See :class:`BroydenServo` for what each one does."""

    probe_step: float = float(np.deg2rad(PROBE_STEP_DEG))
    max_step: float = float(np.deg2rad(MAX_STEP_DEG))
    min_update_step: float = float(np.deg2rad(MIN_UPDATE_STEP_DEG))
    max_condition: float = MAX_CONDITION
    gain: float = 1.0
    max_probe_rounds: int = 3
    hold_periods: int = HOLD_PERIODS
    max_retries: int = MAX_RETRIES

    def __post_init__(self) -> None:
        if not (0 < self.probe_step <= self.max_step):
            raise ValueError("need 0 < probe_step <= max_step")
        if self.min_update_step < 0 or self.max_condition <= 1 or not (0 < self.gain <= 1.0 + 1e-12):
            raise ValueError("need min_update_step >= 0, max_condition > 1, 0 < gain <= 1")
        if self.hold_periods < 0 or self.max_retries < 0:
            raise ValueError("need hold_periods >= 0, max_retries >= 0")
        for name in ("probe_step", "max_step", "min_update_step", "max_condition", "gain"):
            object.__setattr__(self, name, float(getattr(self, name)))
        for name in ("max_probe_rounds", "hold_periods", "max_retries"):
            object.__setattr__(self, name, int(getattr(self, name)))


def _nan(*shape: int) -> np.ndarray:
    return np.full(shape, np.nan)


@dataclass(frozen=True)
class BroydenState:
    """Everything the servo knows between two control periods. Immutable: its arrays are
    read-only and `broyden_step` returns a new state, so a copy can be shared (a Drake Context
    clones its abstract state at every update; sharing costs nothing and cannot alias)."""

    phase: str = "probe"  # probe | servo
    J: np.ndarray = field(default_factory=lambda: _nan(2, 2))  # current estimate dy/dq
    q: np.ndarray = field(default_factory=lambda: np.zeros(2))  # joint-offset command (rad)
    last_step: np.ndarray = field(default_factory=lambda: np.zeros(2))  # the last update's move
    y_last: np.ndarray = field(default_factory=lambda: _nan(2))
    blind: int = 0  # NaN measurements in a row
    # Last finite measurement and the command it was measured at: the Broyden secant pair spans
    # from there even if NaN measurements (holds) came in between, and a backtrack returns there.
    y_ref: np.ndarray | None = None
    q_ref: np.ndarray | None = None
    # Backtracking: the step from q_ref that met an undefined y, how many trial steps have been
    # taken from q_ref since, whether the current command is the return to q_ref, and why the
    # servo gave up (GAVE_UP_*; 0: it has not): it then holds at q_ref and says so in `warning`.
    blocked_step: np.ndarray = field(default_factory=lambda: np.zeros(2))
    retries: int = 0
    returning: bool = False
    gave_up: int = 0
    probe_joint: int = 0  # which column the pending probe measures
    probe_round: int = 0
    probe_step: float = float(np.deg2rad(PROBE_STEP_DEG))  # the current round's probe move
    probe_J: np.ndarray = field(default_factory=lambda: _nan(2, 2))
    best_probe_J: np.ndarray | None = None
    # The box the commands must stay in (offsets, rad; None: unbounded): the joints' own limits
    # seen from the servo start. A command that would leave it is cut at its face, and `pressed`
    # says which joints were cut (1.0) on the last update.
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    pressed: np.ndarray = field(default_factory=lambda: np.zeros(2))
    n_calls: int = 0
    n_updates: int = 0
    n_rejected: int = 0
    n_skipped_small: int = 0
    n_held: int = 0
    # Measurements taken back at the last defined command to check it repeats (a backtrack's
    # return): not Broyden iterations, so a budget of updates need not count them.
    n_remeasured: int = 0
    warning: str = ""

    def __post_init__(self) -> None:
        for name in _ARRAY_FIELDS:
            v = getattr(self, name)
            # An array already frozen here owns its data and has no writable alias: keep it.
            if v is None or (
                isinstance(v, np.ndarray) and not v.flags.writeable and v.base is None and v.dtype == float
            ):
                continue
            a = np.array(v, dtype=float)
            a.flags.writeable = False
            object.__setattr__(self, name, a)

    @staticmethod
    def initial(params: BroydenParams) -> BroydenState:
        """No Jacobian yet: the next step starts probing from q = 0."""
        return BroydenState(probe_step=params.probe_step)

    def __copy__(self) -> BroydenState:
        return self

    def __deepcopy__(self, memo: dict) -> BroydenState:
        return self

    @property
    def condition_number(self) -> float:
        """cond(J) (2-norm); NaN before J is known."""
        if not np.all(np.isfinite(self.J)):
            return float("nan")
        return _cond(self.J)

    def as_dict(self) -> dict:
        """Plain-Python snapshot for logging."""
        return {
            "phase": self.phase,
            "q": self.q.tolist(),
            "last_step": self.last_step.tolist(),
            "y": self.y_last.tolist(),
            "jacobian": self.J.tolist(),
            "condition_number": self.condition_number,
            "n_calls": self.n_calls,
            "n_updates": self.n_updates,
            "n_rejected": self.n_rejected,
            "n_skipped_small": self.n_skipped_small,
            "n_held": self.n_held,
            "n_remeasured": self.n_remeasured,
            "retries": self.retries,
            "gave_up": self.gave_up,
            "probe_step": self.probe_step,
            "warning": self.warning,
        }


_ARRAY_FIELDS = (
    "J",
    "q",
    "last_step",
    "blocked_step",
    "y_last",
    "y_ref",
    "q_ref",
    "probe_J",
    "best_probe_J",
    "lower",
    "upper",
    "pressed",
)
_replace = dataclasses.replace


def broyden_step(
    state: BroydenState,
    y: np.ndarray,
    params: BroydenParams,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[BroydenState, np.ndarray]:
    """One control period (Step 6): take y (2,) measured at the current command ``state.q``,
    return the new state and the next joint-offset command q (2,). `state` is not changed.
    `bounds` (lower, upper offsets, rad): the command never leaves that box (the joint limits,
    issue 14 fault 5); a probe that would leave it probes the other way, a Newton step is cut at
    the box's face and the new state's `pressed` flags the joints that were cut. A y with NaN (no
    measurement) updates nothing: the servo holds, then backtracks (`_undefined`, `_retry`)."""
    y = np.asarray(y, dtype=float).reshape(2)
    s = _replace(state, n_calls=state.n_calls + 1, y_last=y, pressed=np.zeros(2))
    if bounds is not None:
        lo, hi = (np.asarray(b, dtype=float).reshape(2) for b in bounds)
        s = _replace(s, lower=np.where(np.isfinite(lo), lo, -np.inf), upper=np.where(np.isfinite(hi), hi, np.inf))
    if not np.all(np.isfinite(y)):
        return _undefined(s, params)
    s = _replace(s, blind=0)
    if s.gave_up:
        return _command(s, np.zeros(2))
    if s.returning:
        return _retry(_replace(s, n_remeasured=s.n_remeasured + 1), y, params)
    if s.phase == "probe":
        return _probe(s, y, params)
    return _servo(s, y, params)


def retry_step(blocked: np.ndarray, k: int, phase: str) -> np.ndarray:
    """The k-th trial step (k >= 1) from the last command where y was defined, after `blocked`
    (the step from there that met an undefined y). Servo: half the step, then half the step turned
    by +RETRY_TURN_DEG, -RETRY_TURN_DEG, then by twice that each way, ... (another way round what
    hides the lights). Probe: the probe reversed, then halved each way (a finite difference needs
    a move along its own joint, in either direction)."""
    b = np.asarray(blocked, dtype=float).reshape(2)
    if phase == "probe":
        return (-1.0 if k % 2 else 1.0) * 0.5 ** (k // 2) * b
    turn = np.deg2rad(RETRY_TURN_DEG) * ((k // 2) * (1 if k % 2 == 0 else -1))
    c, s_ = np.cos(turn), np.sin(turn)
    return 0.5 * np.array([[c, -s_], [s_, c]]) @ b


def _undefined(s: BroydenState, p: BroydenParams) -> tuple[BroydenState, np.ndarray]:
    """No measurement (lights hidden or merged, Eq. 3 undefined): no update. Hold for
    `hold_periods`; then return to the last command where y was defined (once: if y is undefined
    there too, or the servo had not moved from there, it is not the step's doing: the servo waits
    there as long again, then gives up, GAVE_UP_LOST)."""
    s = _replace(s, n_held=s.n_held + 1, blind=s.blind + 1)
    at_ref = s.q_ref is not None and (s.returning or np.array_equal(s.q, s.q_ref))
    if at_ref and not s.gave_up and s.blind > 2 * p.hold_periods:
        # The wait at the step's pose, the return, and as long a wait where the lights were seen
        # (a tracker re-acquires lights at rest within a few frames; an occluder has had its time).
        s = _replace(
            s,
            gave_up=GAVE_UP_LOST,
            warning=(
                f"the control vector stayed undefined for {s.blind} periods, {p.hold_periods} or more "
                f"of them at q = {np.degrees(s.q_ref[0]):.2f}, {np.degrees(s.q_ref[1]):.2f} deg where it "
                "had been defined: lights lost, not to the pose"
            ),
        )
    if s.q_ref is None or s.gave_up or at_ref or s.blind <= p.hold_periods:
        return _command(s, np.zeros(2))
    # The retries are variations of the first step that met an undefined y, not of each other.
    s = _replace(s, returning=True, blocked_step=s.q - s.q_ref if s.retries == 0 else s.blocked_step)
    return _command_to(s, s.q_ref.copy())  # exactly there: it is where y was measured


def _retry(s: BroydenState, y: np.ndarray, p: BroydenParams) -> tuple[BroydenState, np.ndarray]:
    """y is defined again at the last defined command, q_ref (a backtrack's return): take the next
    trial step from there, the Jacobian unchanged (nothing was learned from the blocked step), or
    give up when the retries are spent."""
    predicted = float(np.linalg.norm(s.J @ s.blocked_step)) if s.phase == "servo" else np.inf
    changed = float(np.linalg.norm(y - s.y_ref))
    if changed > REPEAT_TOLERANCE * predicted:
        return _give_up(
            _replace(s, returning=False),
            GAVE_UP_NOT_REPEATED,
            f"the control vector measured again at q = {np.degrees(s.q[0]):.2f}, "
            f"{np.degrees(s.q[1]):.2f} deg changed by {changed:.3g} (a step there changes it by "
            f"{predicted:.3g}): the lights' identities changed while they were lost",
        )
    # y is fresh at the same command: the next secant pair starts from it.
    s = _replace(s, returning=False, y_ref=y, q_ref=s.q)
    k = s.retries
    while k < p.max_retries:
        k += 1
        dq = retry_step(s.blocked_step, k, s.phase)
        want = s.q + dq
        q = want if s.lower is None else np.clip(want, s.lower, s.upper)
        # A trial cut to nothing at a joint limit measures nothing: the next one.
        if np.any(q != s.q) and (s.phase != "probe" or q[s.probe_joint] != s.q[s.probe_joint]):
            return _command(_replace(s, retries=k), dq)
    return _give_up(
        _replace(s, retries=k),
        GAVE_UP_RETRIES,
        f"the control vector was undefined after every one of {k} trial step(s) from the "
        f"last command where it was defined, q = {np.degrees(s.q[0]):.2f}, "
        f"{np.degrees(s.q[1]):.2f} deg: lights lost to the pose",
    )


def _give_up(s: BroydenState, code: int, warning: str) -> tuple[BroydenState, np.ndarray]:
    """Stop trying (GAVE_UP_* `code`, `warning` says why) and hold at the current command."""
    return _command(_replace(s, gave_up=code, warning=warning), np.zeros(2))


def _command(s: BroydenState, dq: np.ndarray) -> tuple[BroydenState, np.ndarray]:
    return _command_to(s, s.q + np.array(dq, dtype=float))


def _command_to(s: BroydenState, want: np.ndarray) -> tuple[BroydenState, np.ndarray]:
    q = want
    if s.lower is not None:
        q = np.clip(want, s.lower, s.upper)
    # The step actually commanded: the next secant update must pair y's change with it.
    s = _replace(s, last_step=q - s.q, q=q, pressed=(q != want).astype(float))
    return s, s.q.copy()


def _probe_move(s: BroydenState, joint: int, size: float) -> np.ndarray:
    """A probe of `size` on `joint`, reversed when it would leave the bounds (the finite
    difference needs a move, not one cut to nothing at a limit)."""
    step = np.zeros(2)
    step[joint] = size
    if s.upper is not None and s.q[joint] + size > s.upper[joint]:
        step[joint] = -size
    return step


def _probe(s: BroydenState, y: np.ndarray, p: BroydenParams) -> tuple[BroydenState, np.ndarray]:
    probe_J, probe_joint = s.probe_J, s.probe_joint
    if s.y_ref is not None:
        dq = s.q - s.q_ref
        probe_J = probe_J.copy()
        probe_J[:, probe_joint] = (y - s.y_ref) / dq[probe_joint]
        probe_joint += 1
    s = _replace(s, probe_J=probe_J, probe_joint=probe_joint, y_ref=y, q_ref=s.q, retries=0)
    if probe_joint < 2:
        return _command(s, _probe_move(s, probe_joint, s.probe_step))

    Jp = s.probe_J
    c = _cond(Jp)
    best = s.best_probe_J
    if best is None or c < _cond(best):
        best = Jp
    s = _replace(s, best_probe_J=best, probe_round=s.probe_round + 1)
    if c > p.max_condition:
        if s.probe_round < p.max_probe_rounds and s.probe_step < p.max_step:
            # A tiny probe can drown in noise or sit on a flat spot: probe again, larger.
            probe_step = min(2.0 * s.probe_step, p.max_step)
            s = _replace(s, probe_step=probe_step, probe_joint=0, probe_J=_nan(2, 2))
            return _command(s, _probe_move(s, 0, probe_step))
        Jp = s.best_probe_J
        s = _replace(
            s,
            warning=(
                f"initial Jacobian ill-conditioned after {s.probe_round} probe "
                f"round(s) (cond = {_cond(Jp):.3g} > {p.max_condition:g}); "
                "servoing with the best one found"
            ),
        )
    s = _replace(s, J=Jp, phase="servo")
    return _newton(s, y, p)


def _servo(s: BroydenState, y: np.ndarray, p: BroydenParams) -> tuple[BroydenState, np.ndarray]:
    dq = s.q - s.q_ref
    if np.linalg.norm(dq) >= p.min_update_step:
        J_new = broyden_update(s.J, dq, y - s.y_ref)
        if _cond(J_new) <= p.max_condition:
            s = _replace(s, J=J_new, n_updates=s.n_updates + 1)
        else:
            s = _replace(s, n_rejected=s.n_rejected + 1)
    else:
        s = _replace(s, n_skipped_small=s.n_skipped_small + 1)
    s = _replace(s, y_ref=y, q_ref=s.q, retries=0)
    return _newton(s, y, p)


def _newton(s: BroydenState, y: np.ndarray, p: BroydenParams) -> tuple[BroydenState, np.ndarray]:
    # lstsq instead of inv: a nearly singular J gives the minimum-norm step, not a blow-up.
    step = -p.gain * np.linalg.lstsq(s.J, y, rcond=None)[0]
    if not np.all(np.isfinite(step)):
        step = np.zeros(2)
    norm = float(np.linalg.norm(step))
    if norm > p.max_step:
        step *= p.max_step / norm
    return _command(s, step)


class BroydenServo:
    """Uncalibrated 2-joint servo on a 2-vector y, with an online Broyden Jacobian estimate: the
    pure :func:`broyden_step` with its state kept here, for use outside a Drake Context.

    Call ``update(y)`` once per control period with y measured after the previous command has
    settled; it returns the next joint-offset command q (2,), in radians.

    Phase 'probe' (first calls): y0 at q = 0, then a move of ``probe_step`` on joint a, then on
    joint b; each finite difference gives one column of J. If that J is ill-conditioned
    (cond > max_condition) the probes are repeated from where the arm is with the step doubled, up
    to ``max_step`` and ``max_probe_rounds`` rounds; if it stays ill-conditioned the best J found is
    used and ``warning`` says so. Phase 'servo': Broyden update with the last move (skipped when
    |dq| < min_update_step, since tiny moves mostly measure noise; rejected, keeping the last good
    J, when the updated J has cond > max_condition), then the Newton step, clipped to max_step.
    A measurement containing NaN updates nothing: the servo holds for ``hold_periods`` calls, then
    backtracks to the last command with a finite measurement and tries up to ``max_retries``
    trial steps from there (:func:`retry_step`); when all of them meet NaN, or y measured again at
    that command does not repeat, it holds there and ``gave_up`` says why (``warning`` in words).
    """

    def __init__(
        self,
        probe_step: float = BroydenParams.probe_step,
        max_step: float = BroydenParams.max_step,
        min_update_step: float = BroydenParams.min_update_step,
        max_condition: float = BroydenParams.max_condition,
        gain: float = BroydenParams.gain,
        max_probe_rounds: int = BroydenParams.max_probe_rounds,
        hold_periods: int = BroydenParams.hold_periods,
        max_retries: int = BroydenParams.max_retries,
    ) -> None:
        self.params = BroydenParams(
            probe_step, max_step, min_update_step, max_condition, gain, max_probe_rounds, hold_periods, max_retries
        )
        self.reset()

    def reset(self) -> None:
        """Forget everything: next ``update`` starts probing again from q = 0."""
        self.state = BroydenState.initial(self.params)

    def update(self, y: np.ndarray) -> np.ndarray:
        """One control period: take y (2,) measured at the current command, return the next q."""
        self.state, q = broyden_step(self.state, y, self.params)
        return q

    # -- settings ------------------------------------------------------------------------------
    @property
    def probe_step(self) -> float:
        return self.params.probe_step

    @property
    def max_step(self) -> float:
        return self.params.max_step

    @property
    def min_update_step(self) -> float:
        return self.params.min_update_step

    @property
    def max_condition(self) -> float:
        return self.params.max_condition

    # -- reporting -----------------------------------------------------------------------------
    @property
    def jacobian(self) -> np.ndarray:
        """Current Jacobian estimate dy/dq (2x2); NaN-filled until probing has produced one."""
        return self.state.J.copy()

    @property
    def condition_number(self) -> float:
        """cond(J) (2-norm); NaN before J is known."""
        return self.state.condition_number

    @property
    def last_step(self) -> np.ndarray:
        """The joint move commanded by the last ``update`` (zeros on a hold)."""
        return self.state.last_step.copy()

    @property
    def q(self) -> np.ndarray:
        """Current joint-offset command (rad), relative to the servo start."""
        return self.state.q.copy()

    @property
    def phase(self) -> str:
        return self.state.phase

    @property
    def warning(self) -> str:
        return self.state.warning

    @property
    def n_calls(self) -> int:
        return self.state.n_calls

    @property
    def n_updates(self) -> int:
        return self.state.n_updates

    @property
    def n_rejected(self) -> int:
        return self.state.n_rejected

    @property
    def n_skipped_small(self) -> int:
        return self.state.n_skipped_small

    @property
    def n_held(self) -> int:
        return self.state.n_held

    @property
    def gave_up(self) -> int:
        """Why the servo stopped trying (GAVE_UP_*): every trial step from the last command with a
        finite measurement met NaN, or y measured again there did not repeat; 0 while it has not."""
        return self.state.gave_up

    def state_dict(self) -> dict:
        """Plain-Python snapshot for logging."""
        return self.state.as_dict()
