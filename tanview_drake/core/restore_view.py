"""Step 8 of the Object Re-Orientation Strategy as a 1-D search: the joint-4 angle where the 2-D
Procrustes residual between the current and the initial light projections is least.

Step 8 (§4.1): "Rotate axis z1 until the current projections of p1..pn are identical to those at
the initial viewpoint up to a rotation and/or translation in the image plane." The residual is
`affine.image_procrustes`'s rms. Near its minimum the residual vector of the lights is linear in
the joint-4 error, so rms² is a parabola there (rms² = A²(q - q*)² + rms*²) and rms itself is,
away from the minimum, about A|q - q*|. The search probes joint 4 at a few still poses:

* probe 0 is where the servo converged; probe 1 one `first_step` away;
* with two probes, the secant through their rms (the |q - q*| model) predicts q*;
* with three or more, the parabola through the best probe and its two neighbours (in q) on rms²
  predicts q*: inside a bracket (a probe each side higher) it interpolates; at an edge the search
  steps outwards, towards the parabola's vertex, by at most `growth` times its last step and
  `max_step`, never past the joint-4 limits;
* it stops, inside a bracket, when the step to the parabola's vertex would move the rms by less
  than the rms's own spread (at the parabola's steepest slope): the residual's floor at the best
  probe is the lights' own error (their noise and raster bias, and the affine model's), and an rms
  over 2n - 3 degrees of freedom spreads by floor / sqrt(2 (2n - 3)); with small lights that
  floor is higher, and so is what a probe can still tell apart;
* at an edge, a step outward that gained less than that spread, with no more promised beyond,
  ends the search at the best probe: the floor is flatter there than the lights can tell;
* a pose where t0's lights were not all tracked is never probed again: past the last probe where
  they were, it bounds the search like a limit; between two probes where they were (a light
  flagged at one pose only), the search stays off it, on the best probe's side;
* it fails only when the residual still falls at a joint-4 limit (or where t0's lights stop
  being tracked).

Plain numpy, no Drake: the supervisor keeps the probes in its Context and calls `next_probe`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["SearchParams", "Decision", "next_probe", "parabola_vertex", "rms_spread"]


@dataclass(frozen=True)
class SearchParams:
    """The search's steps (rad) and its stopping rule (px); see SupervisorParams for defaults."""

    first_step: float
    max_step: float
    growth: float = 3.0
    # The stopping rule's rms change (px) when the number of lights compared is not given;
    # with it, the rms's own spread at the best probe (`rms_spread`), but at least
    # `least_tolerance` (what the probes resolve at all: the supervisor's still test).
    rms_tolerance: float = 0.05
    least_tolerance: float = 0.0
    max_probes: int = 12
    # How close the search closes in on a probe where t0's lights were lost (rad).
    barrier_gap: float = float(np.deg2rad(1.0))


@dataclass(frozen=True)
class Decision:
    """What to do next: `probe` joint 4 at q4, or `done` (move to q4, the minimum), or `failed`
    (with `reason`). `predicted_rms` is the parabola's rms at q4 (NaN when there is none)."""

    kind: str
    q4: float = float("nan")
    reason: str = ""
    predicted_rms: float = float("nan")


def parabola_vertex(q: Sequence[float], r2: Sequence[float]) -> tuple[float, float] | None:
    """The vertex (q, value) of the parabola through three (q, r2) points; None unless it opens
    upwards (a maximum or a line says nothing about the minimum)."""
    q = np.asarray(q, float)
    r2 = np.asarray(r2, float)
    qc = q - q[1]  # centred on the middle point: the fit stays well conditioned at any q
    a, b, c = np.polyfit(qc, r2, 2)
    if not a > 0:
        return None
    v = -b / (2 * a)
    return float(v + q[1]), float(c - b * b / (4 * a))


def rms_spread(rms: float, n_lights: int) -> float:
    """The spread (std, px) of a Procrustes rms over `n_lights` lights whose own errors leave the
    residual `rms` at the best pose: rms² is a chi-square over 2n - 3 degrees of freedom (2n
    coordinates less the image rotation and translation), whose relative std is sqrt(2 / dof),
    so the rms's is 1 / sqrt(2 dof). A step that would change the rms by less is within what the
    lights can tell apart."""
    dof = max(2 * int(n_lights) - 3, 1)
    return float(rms) / np.sqrt(2.0 * dof)


def _limit_failure(q_edge: float, r_edge: float, why: str) -> Decision:
    return Decision(
        "failed",
        q_edge,
        f"Step 8: the Procrustes residual still falls at {why} (q4 = {np.degrees(q_edge):.1f} deg, "
        f"rms {r_edge:.2f} px): no minimum inside the joint-4 limits",
    )


def next_probe(
    probes: Sequence[tuple[float, float]],
    lo: float,
    hi: float,
    p: SearchParams,
    direction: float = 1.0,
    n_lights: int | None = None,
) -> Decision:
    """Step 8's next joint-4 probe, or the minimum, from the probes so far.

    `probes`: (q4 command, rms px) in the order measured, probe 0 where the search started; an
    rms of +inf marks a pose where t0's lights were not all tracked (the search stays on the near
    side of it). `lo`, `hi`: joint 4's limits (with the margin). `direction` (+1/-1): where probe 1
    goes when both sides are free. `n_lights`: how many lights the rms compares; with it the
    stopping rule is the rms's own spread at the best probe (`rms_spread`), else
    `p.rms_tolerance`.
    """
    if not probes:
        raise ValueError("next_probe needs the residual where the search starts")
    pts = np.array(sorted((float(q), float(r)) for q, r in probes), float)
    q, r = pts[:, 0], pts[:, 1]
    finite = np.isfinite(r)
    if not finite.any():
        return Decision("failed", float(q[0]), "Step 8: t0's lights are not all tracked at any joint-4 probe")
    # Lights lost past the outermost probe where they were tracked bound the search like a limit
    # does, on the near side; a lost pose between two tracked ones (a light flagged at that pose
    # alone: x02_small_lights' 2.7 px lights at one still pose) bounds nothing, the search only
    # stays off it.
    q_fin = q[finite]
    lost = q[~finite]
    lo_eff = max([lo] + [float(x) for x in lost[lost < q_fin.min()]])
    hi_eff = min([hi] + [float(x) for x in lost[lost > q_fin.max()]])
    gaps = lost[(lost > q_fin.min()) & (lost < q_fin.max())]
    q, r = q[finite], r[finite]
    k = int(np.argmin(r))
    eps = 1e-9
    tolerance = p.rms_tolerance if n_lights is None else max(rms_spread(float(r[k]), n_lights), p.least_tolerance)

    def bounded(x: float) -> float:
        # Never past a limit; a probe where lights were lost is approached half-way, not reached.
        a = lo if lo_eff == lo else 0.5 * (lo_eff + q[0])
        b = hi if hi_eff == hi else 0.5 * (hi_eff + q[-1])
        return float(np.clip(x, a, b))

    if len(probes) >= p.max_probes:
        if 0 < k < len(q) - 1:
            return Decision("done", float(q[k]), predicted_rms=float(r[k]))
        return Decision("failed", float(q[k]), f"Step 8: no Procrustes minimum bracketed in {p.max_probes} probes")

    if len(q) == 1:
        step = p.first_step * (1.0 if direction >= 0 else -1.0)
        room_up, room_down = hi_eff - q[0], q[0] - lo_eff
        if (step > 0 and room_up < eps) or (step < 0 and room_down < eps):
            step = -step
        x = bounded(q[0] + step)
        if abs(x - q[0]) < eps:
            return Decision("failed", float(q[0]), "Step 8: joint 4 has no room to move inside its limits")
        return Decision("probe", x)

    if len(q) == 2:
        # Secant on rms ~ A|q - q*| from the worse probe through the better one, at most `growth`
        # times their distance beyond the better one, at least an eighth of it (the better probe
        # at the minimum itself, as a later round starts, still needs a probe past it to bracket).
        (qa, ra), (qb, rb) = (q[0], r[0]), (q[1], r[1])
        if ra < rb:
            (qa, ra), (qb, rb) = (qb, rb), (qa, ra)  # b is the better one
        d = qb - qa
        cap = p.growth * abs(d)
        reach = max(rb * abs(d) / (ra - rb), abs(d) / 8) if ra > rb else cap
        x = qb + np.sign(d) * min(reach, cap, p.max_step)
        return _expand_or_fail(qb, rb, x, bounded, lo_eff, hi_eff, lo, hi, p.barrier_gap)

    # Three or more: a parabola on rms² through the best probe and its neighbours.
    j = min(max(k, 1), len(q) - 2)
    trio = slice(j - 1, j + 2)
    vertex = parabola_vertex(q[trio], r[trio] ** 2)
    if 0 < k < len(q) - 1:
        # Bracketed: interpolate. Done when the step to the vertex would change the rms by at most
        # rms_tolerance even at the parabola's asymptotic slope sqrt(a) (px/rad), which bounds it.
        if vertex is None:
            return Decision("done", float(q[k]), predicted_rms=float(r[k]))
        x = float(np.clip(vertex[0], q[k - 1], q[k + 1]))
        rms_x = float(np.sqrt(max(vertex[1], 0.0)))
        # The vertex nearer a lost pose on its side of the best probe than the best probe itself
        # (or past it): half-way to that pose instead; the lights were tracked at the best probe,
        # and lost once at that pose.
        side = gaps[(gaps - q[k]) * (x - q[k]) > 0]
        side = side[(np.abs(side - x) < abs(x - q[k])) | (np.abs(side - q[k]) <= abs(x - q[k]))]
        held_off = side.size > 0
        if held_off:
            x = 0.5 * (q[k] + float(side[np.argmin(np.abs(side - q[k]))]))
        slope = _asymptotic_slope(q[trio], r[trio] ** 2)
        if slope * abs(x - q[k]) <= tolerance or np.min(np.abs(q - x)) < 1e-9:
            if held_off:  # the result is a pose where the lights were measured
                return Decision("done", float(q[k]), predicted_rms=float(r[k]))
            return Decision("done", x, predicted_rms=rms_x)
        return Decision("probe", x, predicted_rms=rms_x)
    # The best probe is at an edge: the minimum lies beyond it. Step out a little past the
    # parabola's vertex (1.2 times as far: far from the minimum the vertex errs, rms² being a
    # parabola only near it) so that the next probe brackets the minimum; at least an eighth of
    # the last step (a vertex on the inner side says nothing), at most one growing step.
    outward = -1.0 if k == 0 else 1.0
    neighbour = q[1] if k == 0 else q[-2]
    last = abs(q[k] - neighbour)
    # A floor flatter than the lights can tell: the last step outward gained less than the rms's
    # own spread, and the parabola promises no more beyond. The view is restored as well as the
    # lights measure it; stepping on only creeps (s21_lights_facing_plane: lights nearly in a
    # plane facing the camera, whose turn about joint 4 is nearly an image rotation, crept
    # 0.02 deg at a time through 12 probes).
    gained = float((r[1] if k == 0 else r[-2]) - r[k])
    promised = float(r[k] - np.sqrt(max(vertex[1], 0.0))) if vertex is not None else 0.0
    if n_lights is not None and gained <= tolerance and promised <= tolerance:
        return Decision("done", float(q[k]), predicted_rms=float(r[k]))
    cap = min(p.growth * last, p.max_step)
    reach = (vertex[0] - q[k]) * outward if vertex is not None else cap
    step = float(np.clip(1.2 * reach, last / 8, cap))
    return _expand_or_fail(q[k], r[k], q[k] + outward * step, bounded, lo_eff, hi_eff, lo, hi, p.barrier_gap)


def _asymptotic_slope(q: np.ndarray, r2: np.ndarray) -> float:
    """sqrt(a) of the parabola a q² + b q + c through three (q, rms²) points: the rms's slope far
    from the minimum (px/rad), and an upper bound of it everywhere."""
    a = np.polyfit(q - q[1], r2, 2)[0]
    return float(np.sqrt(max(a, 0.0)))


def _expand_or_fail(
    q_edge: float,
    r_edge: float,
    x: float,
    bounded: Callable[[float], float],
    lo_eff: float,
    hi_eff: float,
    lo: float,
    hi: float,
    barrier_gap: float,
) -> Decision:
    """Probe x beyond the best probe q_edge, or fail when a limit (or lost lights) leaves no room."""
    if (x > q_edge and hi_eff < hi and hi_eff - q_edge <= barrier_gap) or (
        x < q_edge and lo_eff > lo and q_edge - lo_eff <= barrier_gap
    ):
        return _limit_failure(q_edge, r_edge, "the last joint-4 pose where t0's lights are all tracked")
    xb = bounded(x)
    if abs(xb - q_edge) < 1e-9:
        return _limit_failure(q_edge, r_edge, "joint 4's limit")
    return Decision("probe", xb)
