"""Light identities: which detection is which light (the tracking half of Step 1).

Identities are kept by an optimal one-to-one assignment (``scipy.optimize.linear_sum_assignment``)
of previous positions to detections, gated so that a light is never guessed; the first frame's
identities come from a deterministic reading order of the image (:func:`initial_identities`).
Plain numpy + scipy; no Drake.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment

from .detection import Blobs

__all__ = [
    "assign_identities",
    "gated_assignment",
    "initial_identities",
    "match_points",
]


def gated_assignment(prev: np.ndarray, dets: np.ndarray, gate: float | np.ndarray) -> np.ndarray:
    """Optimal one-to-one matching of rows of ``prev`` (k, 2) to ``dets`` (m, 2).

    Minimises the sum of squared distances, where leaving a row unassigned costs its ``gate**2``:
    one dummy column per row carries that cost, so an assignment always exists and a detection
    outside the gate (infinite cost) is never taken.  ``gate`` is one radius for every row or one
    per row (k,): a row whose prediction is less certain looks farther.  Rows with NaN are never
    assigned.  Returns (k,) detection index or -1.
    """
    k = prev.shape[0]
    m = dets.shape[0]
    if 0 < k <= _FEW and 0 < m <= _FEW:
        unique = _unique_in_gate(prev, dets, gate)
        if unique is not None:
            return unique
    return _solved(prev, dets, gate)


def _solved(prev: np.ndarray, dets: np.ndarray, gate: float | np.ndarray) -> np.ndarray:
    """:func:`gated_assignment` by the solver, for any input."""
    k = prev.shape[0]
    m = dets.shape[0]
    out = np.full(k, -1)
    # (The ufuncs' reductions and plain indexing: the same values as np.all, .sum and
    # np.broadcast_to, whose wrappers cost more than the work on a few lights.)
    rows = np.flatnonzero(np.logical_and.reduce(np.isfinite(prev), axis=1))
    if rows.size == 0 or m == 0:
        return out
    diff = prev[rows, None, :] - dets[None, :, :]
    diff *= diff
    d2 = diff[:, :, 0] + diff[:, :, 1]
    gate = np.asarray(gate, float)
    g2 = (gate[rows] if gate.ndim else np.full(rows.size, gate)) ** 2
    g2 = g2[:, None]
    cost = np.empty((rows.size, m + rows.size))
    cost[:, m:] = g2
    cost[:, :m] = np.where(d2 <= g2, d2, np.inf)
    r_ind, cols = linear_sum_assignment(cost)
    taken = cols < m
    out[rows[r_ind[taken]]] = cols[taken]
    return out


# Up to this many rows and detections the usual frame's assignment is looked for in Python floats
# first (numpy's overhead on a few lights is most of the general path's cost).
_FEW = 16


def _unique_in_gate(prev: np.ndarray, dets: np.ndarray, gate: float | np.ndarray) -> np.ndarray | None:
    """:func:`gated_assignment`'s result when it is the only optimum, as in nearly every frame:
    each row has at most one detection within its gate, strictly inside it, and no two rows the
    same one (every other assignment then costs strictly more, whatever the solver's order of
    ties). None otherwise, and for a gate that is not finite. The squared distances are the
    general path's operations in its order (the gate tests are the same comparisons)."""
    g = np.asarray(gate, float)
    if g.ndim and g.shape != (prev.shape[0],):
        return None
    gates = g.tolist() if g.ndim else [float(g)] * prev.shape[0]
    points = dets.tolist()
    out, taken = [], set()
    for (px, py), gi in zip(prev.tolist(), gates, strict=True):
        g2 = gi * gi
        if not math.isfinite(g2):
            return None
        if not (math.isfinite(px) and math.isfinite(py)):
            out.append(-1)  # never assigned
            continue
        hit = -1
        for j, (qx, qy) in enumerate(points):
            dx, dy = px - qx, py - qy
            d2 = dx * dx + dy * dy
            if d2 <= g2:
                if hit >= 0 or d2 == g2:
                    return None  # two candidates, or a tie with leaving the row unassigned
                hit = j
        if hit >= 0:
            if hit in taken:
                return None
            taken.add(hit)
        out.append(hit)
    return np.array(out)


def match_points(points: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """The permutation ``perm`` (target index of each point) of least total distance.

    ``points`` (n, 2) may hold NaN rows (lights not seen): they cost nothing anywhere and take the
    targets left over.  ``targets`` is (n, 2).  Returns (n,) int, a permutation of ``range(n)``.
    """
    p = np.asarray(points, float).reshape(-1, 2)
    t = np.asarray(targets, float).reshape(-1, 2)
    if p.shape != t.shape:
        raise ValueError(f"points {p.shape} and targets {t.shape} differ in shape")
    d = np.linalg.norm(p[:, None, :] - t[None, :, :], axis=2)
    d[~np.all(np.isfinite(p), axis=1)] = 0.0
    _, perm = linear_sum_assignment(d)
    return perm


def assign_identities(
    previous: np.ndarray, detections: Blobs | np.ndarray, gate_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """Keep light identities by gated optimal assignment to previous positions.

    previous: (n, 2) last positions, NaN rows for lights not currently valid.
    detections: :class:`Blobs` or (m, 2) array of centroids.
    Returns ``(uv, valid)``: (n, 2) positions (NaN where invalid) and (n,)
    bool.  Only the gate/assignment rule is applied here; merge, border and
    re-acquisition rules are in :func:`track_frame`.
    """
    prev = np.asarray(previous, float).reshape(-1, 2)
    dets = _centroids_of(detections)
    idx = gated_assignment(prev, dets, gate_px)
    uv = np.full(prev.shape, np.nan)
    valid = idx >= 0
    uv[valid] = dets[idx[valid]]
    return uv, valid


def initial_identities(detections: Blobs | np.ndarray, n: int, row_tol_px: float | None = None) -> np.ndarray | None:
    """Deterministic identity order for the first frame (Step 1).

    Requires exactly ``n`` detections (else returns None).  Rule: sort the
    centroids by row (y); walking down that list, a new "row band" starts
    whenever a centroid is more than ``row_tol_px`` below the first centroid
    of the current band; bands are taken top to bottom and, inside a band,
    left to right (x).  Light k is detection ``order[k]``.  Identical input
    gives identical identities.  Without ``row_tol_px`` the band follows the
    image: 1.2 light radii for :class:`Blobs`, a quarter of the median
    nearest-neighbour spacing for bare points.
    """
    c = _centroids_of(detections)
    if c.shape[0] != n:
        return None
    if row_tol_px is None:
        row_tol_px = _row_tolerance(detections, c)
    by_y = np.lexsort((c[:, 0], c[:, 1]))
    bands: list[list[int]] = []
    band_top = None
    for i in by_y:
        if band_top is None or c[i, 1] - band_top > row_tol_px:
            bands.append([])
            band_top = c[i, 1]
        bands[-1].append(int(i))
    order = [i for b in bands for i in sorted(b, key=lambda j: (c[j, 0], c[j, 1]))]
    return np.asarray(order, int)


def _row_tolerance(detections: Blobs | np.ndarray, c: np.ndarray) -> float:
    if isinstance(detections, Blobs) and len(detections):
        return 1.2 * float(np.median(detections.radii))
    if c.shape[0] < 2:
        return 0.0
    d = np.linalg.norm(c[:, None] - c[None], axis=2)
    np.fill_diagonal(d, np.inf)
    return 0.25 * float(np.median(d.min(axis=1)))


def _centroids_of(detections: Blobs | np.ndarray) -> np.ndarray:
    if isinstance(detections, Blobs):
        return detections.centroids
    return np.asarray(detections, float).reshape(-1, 2)
