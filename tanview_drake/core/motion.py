"""Smooth joint-target profiles. Targets change only at update times; between them the commanded
joint state follows a quintic (minimum-jerk) blend, so the arm moves, and the tracker sees it
move, continuously, as on the real system."""

import functools
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Move:
    """A blend from q_from to q_to over [t0, t0 + duration]; holds q_to afterwards."""

    q_from: np.ndarray
    q_to: np.ndarray
    t0: float
    duration: float

    def state(self, t: float) -> np.ndarray:
        """Joint positions and velocities (12) at time t. Evaluated at every plant step, so
        scalar arithmetic rather than array calls."""
        if self.duration <= 0.0 or t >= self.t0 + self.duration:
            return self._held.copy()
        tau = max(0.0, (t - self.t0) / self.duration)
        s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / self.duration
        d = self._delta
        return np.concatenate([self.q_from + s * d, ds * d])

    # Worked out once per Move (it is immutable), not at every plant step.
    @functools.cached_property
    def _held(self) -> np.ndarray:
        return np.concatenate([self.q_to, np.zeros_like(self.q_to)])

    @functools.cached_property
    def _delta(self) -> np.ndarray:
        return self.q_to - self.q_from

    def __deepcopy__(self, memo: dict) -> "Move":
        # Immutable once made (its arrays are only read): Drake clones the abstract states that
        # hold a Move at every update, and sharing it saves a copy per clone.
        return self

    def position(self, t: float) -> np.ndarray:
        return self.state(t)[: len(self.q_to)]

    def done(self, t: float) -> bool:
        return t >= self.t0 + self.duration - 1e-9


def hold(q: np.ndarray, t: float = 0.0) -> Move:
    q = np.asarray(q, float)
    return Move(q, q, t, 0.0)


# A quintic (minimum-jerk) blend's peak speed is 15/8 of its mean speed.
PEAK_TO_MEAN_SPEED = 15.0 / 8.0


def blend_time(distance: float, peak_speed: float) -> float:
    """How long a quintic blend over `distance` takes when its peak speed is `peak_speed`."""
    return PEAK_TO_MEAN_SPEED * float(distance) / float(peak_speed)


def blend_duration(q_from: np.ndarray, q_to: np.ndarray, speed_rad_s: float, min_duration: float = 0.2) -> float:
    """The blend from q_from to q_to whose fastest joint peaks at `speed_rad_s` (at least
    `min_duration`, so that a tiny move is not a jerk)."""
    dist = float(np.max(np.abs(np.asarray(q_to) - np.asarray(q_from))))
    return max(min_duration, blend_time(dist, speed_rad_s))


def servo_settle_time(kp: float, kd: float, remaining: float = 0.2) -> float:
    """Time (s) for the joint servo's lag after a blended step to decay to `remaining` of itself.
    The servo q'' = kp (q_d - q) - kd q' has poles at kd / 2 -+ sqrt(kd^2 / 4 - kp); the slower
    rate a (kd / 2 when under-damped, the envelope) bounds the lag by (1 + a t) exp(-a t), the
    critically damped form: t solves (1 + x) exp(-x) = remaining, x = a t (2.99 at 0.2)."""
    from scipy.optimize import brentq

    a = 0.5 * kd - np.sqrt(max(0.25 * kd * kd - kp, 0.0))
    x = brentq(lambda x: (1.0 + x) * np.exp(-x) - remaining, 1e-9, 60.0)
    return float(x / a)
