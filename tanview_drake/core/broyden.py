"""Adaptive (Broyden) Jacobian servo for Step 6 of the Object Re-Orientation Strategy.

Section 4 of Kutulakos & Jagersand drives joints 5 and 6 so that the control vector (C1, C2) (or
the signed residuals (s1, s2)) goes to zero with "an adaptive controller which continuously
updates a local estimate of the image Jacobian" (their ref. [20], Jagersand & Nelson). The scheme
follows Jagersand's uncalibrated visual servoing: an initial Jacobian from one small move per joint,
then Broyden rank-one updates ``J += (dy - J dq) dq^T / (dq^T dq)`` after every move that is large
enough to carry information, and a (damped, clipped) Newton step ``dq = -gain J^+ y``.

The servo only ever sees the measured 2-vector y and its own joint commands q (offsets, radians,
relative to the servo start): no plant state, no camera model. Plain numpy; the Drake LeafSystem
that calls ``update`` once per control period lives elsewhere.
"""

from __future__ import annotations

import numpy as np

__all__ = ["broyden_update", "BroydenServo"]


def broyden_update(J, dq, dy):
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


def _cond(J) -> float:
    if not np.all(np.isfinite(J)):
        return float("inf")
    return float(np.linalg.cond(J))


class BroydenServo:
    """Uncalibrated 2-joint servo on a 2-vector y, with an online Broyden Jacobian estimate.

    Call ``update(y)`` once per control period with y measured after the previous command has
    settled; it returns the next joint-offset command q (2,), in radians.

    Phase 'probe' (first calls): y0 at q = 0, then a move of ``probe_step`` on joint a, then on
    joint b; each finite difference gives one column of J. If that J is ill-conditioned
    (cond > max_condition) the probes are repeated from where the arm is with the step doubled, up
    to ``max_step`` and ``max_probe_rounds`` rounds; if it stays ill-conditioned the best J found is
    used and ``warning`` says so. Phase 'servo': Broyden update with the last move (skipped when
    |dq| < min_update_step, since tiny moves mostly measure noise; rejected, keeping the last good
    J, when the updated J has cond > max_condition), then the Newton step, clipped to max_step.
    A measurement containing NaN updates nothing; the servo repeats its last Newton step up to
    ``max_blind_steps`` times (to cross a short blind spot, e.g. two lights merging in the image),
    then moves the command halfway back towards the last command that had a finite measurement.
    """

    def __init__(self, probe_step: float = np.deg2rad(2.0), max_step: float = np.deg2rad(8.0),
                 min_update_step: float = np.deg2rad(0.05), max_condition: float = 1e4,
                 gain: float = 1.0, max_probe_rounds: int = 3, max_blind_steps: int = 2):
        if not (0 < probe_step <= max_step):
            raise ValueError("need 0 < probe_step <= max_step")
        if min_update_step < 0 or max_condition <= 1 or not (0 < gain <= 1.0 + 1e-12):
            raise ValueError("need min_update_step >= 0, max_condition > 1, 0 < gain <= 1")
        self.probe_step = float(probe_step)
        self.max_step = float(max_step)
        self.min_update_step = float(min_update_step)
        self.max_condition = float(max_condition)
        self.gain = float(gain)
        self.max_probe_rounds = int(max_probe_rounds)
        self.max_blind_steps = int(max_blind_steps)
        self.reset()

    def reset(self) -> None:
        """Forget everything: next ``update`` starts probing again from q = 0."""
        self._J = np.full((2, 2), np.nan)
        self._q = np.zeros(2)
        self._blind = 0
        self._servo_step = np.zeros(2)   # the last Newton step, repeated through a short blind spot
        self._last_step = np.zeros(2)
        self._phase = "probe"
        # Last finite measurement and the command it was measured at: the Broyden secant pair
        # spans from there even if NaN measurements (holds) came in between.
        self._y_ref = None
        self._q_ref = None
        self._probe_joint = 0          # which column the pending probe move measures
        self._probe_round = 0
        self._probe_cur = self.probe_step
        self._probe_J = np.full((2, 2), np.nan)
        self._best_probe_J = None
        self.n_calls = 0
        self.n_updates = 0
        self.n_rejected = 0
        self.n_skipped_small = 0
        self.n_held = 0
        self.warning = ""
        self._y_last = np.full(2, np.nan)

    # -- reporting -----------------------------------------------------------------------------
    @property
    def jacobian(self) -> np.ndarray:
        """Current Jacobian estimate dy/dq (2x2); NaN-filled until probing has produced one."""
        return self._J.copy()

    @property
    def condition_number(self) -> float:
        """cond(J) (2-norm); NaN before J is known."""
        if not np.all(np.isfinite(self._J)):
            return float("nan")
        return _cond(self._J)

    @property
    def last_step(self) -> np.ndarray:
        """The joint move commanded by the last ``update`` (zeros on a hold)."""
        return self._last_step.copy()

    @property
    def q(self) -> np.ndarray:
        """Current joint-offset command (rad), relative to the servo start."""
        return self._q.copy()

    @property
    def phase(self) -> str:
        return self._phase

    def state_dict(self) -> dict:
        """Plain-Python snapshot for logging."""
        return {
            "phase": self._phase,
            "q": self._q.tolist(),
            "last_step": self._last_step.tolist(),
            "y": self._y_last.tolist(),
            "jacobian": self._J.tolist(),
            "condition_number": self.condition_number,
            "n_calls": self.n_calls,
            "n_updates": self.n_updates,
            "n_rejected": self.n_rejected,
            "n_skipped_small": self.n_skipped_small,
            "n_held": self.n_held,
            "probe_step": self._probe_cur,
            "warning": self.warning,
        }

    # -- control -------------------------------------------------------------------------------
    def _command(self, dq) -> np.ndarray:
        self._last_step = np.asarray(dq, dtype=float).copy()
        self._q = self._q + self._last_step
        return self._q.copy()

    def update(self, y) -> np.ndarray:
        """One control period: take y (2,) measured at the current command, return the next q."""
        y = np.asarray(y, dtype=float).reshape(2)
        self.n_calls += 1
        self._y_last = y.copy()
        if not np.all(np.isfinite(y)):
            # No measurement here (lights merged or hidden, Eq. 3 undefined): no update. Lights
            # that merge in the image part again a few degrees on, so first keep going the way
            # the last step went (up to max_blind_steps); then back off halfway towards the last
            # command that was measured. Holding still would wait for lights that the pose hides.
            self.n_held += 1
            self._blind += 1
            if self._phase == "servo" and self._blind <= self.max_blind_steps and np.any(self._servo_step):
                return self._command(self._servo_step)
            back = np.zeros(2) if self._q_ref is None else 0.5 * (self._q_ref - self._q)
            return self._command(back)
        self._blind = 0
        if self._phase == "probe":
            return self._probe(y)
        return self._servo(y)

    def _probe(self, y) -> np.ndarray:
        if self._y_ref is not None:
            dq = self._q - self._q_ref
            j = self._probe_joint
            self._probe_J[:, j] = (y - self._y_ref) / dq[j]
            self._probe_joint += 1
        self._y_ref, self._q_ref = y.copy(), self._q.copy()
        if self._probe_joint < 2:
            step = np.zeros(2)
            step[self._probe_joint] = self._probe_cur
            return self._command(step)

        Jp = self._probe_J.copy()
        c = _cond(Jp)
        if self._best_probe_J is None or c < _cond(self._best_probe_J):
            self._best_probe_J = Jp
        self._probe_round += 1
        if c > self.max_condition:
            if self._probe_round < self.max_probe_rounds and self._probe_cur < self.max_step:
                # A tiny probe can drown in noise or sit on a flat spot: probe again, larger.
                self._probe_cur = min(2.0 * self._probe_cur, self.max_step)
                self._probe_joint = 0
                self._probe_J = np.full((2, 2), np.nan)
                step = np.array([self._probe_cur, 0.0])
                return self._command(step)
            Jp = self._best_probe_J
            self.warning = (f"initial Jacobian ill-conditioned after {self._probe_round} probe "
                            f"round(s) (cond = {_cond(Jp):.3g} > {self.max_condition:g}); "
                            "servoing with the best one found")
        self._J = Jp
        self._phase = "servo"
        return self._newton(y)

    def _servo(self, y) -> np.ndarray:
        dq = self._q - self._q_ref
        if np.linalg.norm(dq) >= self.min_update_step:
            J_new = broyden_update(self._J, dq, y - self._y_ref)
            if _cond(J_new) <= self.max_condition:
                self._J = J_new
                self.n_updates += 1
            else:
                self.n_rejected += 1
        else:
            self.n_skipped_small += 1
        self._y_ref, self._q_ref = y.copy(), self._q.copy()
        return self._newton(y)

    def _newton(self, y) -> np.ndarray:
        # lstsq instead of inv: a nearly singular J gives the minimum-norm step, not a blow-up.
        step = -self.gain * np.linalg.lstsq(self._J, y, rcond=None)[0]
        if not np.all(np.isfinite(step)):
            step = np.zeros(2)
        norm = float(np.linalg.norm(step))
        if norm > self.max_step:
            step *= self.max_step / norm
        self._servo_step = step.copy()
        return self._command(step)
