"""The layouts of the strategy's vector ports and the values of its abstract ports, named once so
that every system, test and log reads them by name instead of by index."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.containers import namedview

from ..core.affine import AffineFrame

# Π(t) row-major, then the image offset o(t) (Property 1: q = Π A + o).
Projection = namedview("Projection", ["pi_00", "pi_01", "pi_02", "pi_10", "pi_11", "pi_12", "o_u", "o_v"])

# T_p(S) = span(Ξ(0), Q) (Step 3): the viewing direction at t0, then the tangent's affine vector.
TangentPlane = namedview("TangentPlane", ["xi0_x", "xi0_y", "xi0_z", "q_x", "q_y", "q_z"])

TrackerStats = namedview("TrackerStats", ["n_blobs", "extra_blobs", "frames"])

# The control vector (Theorem 1): (C1, C2), or the signed residuals (s1, s2).
ControlVector = namedview("ControlVector", ["y1", "y2"])

# One control update of Steps 4-7 as the supervisor judged it: the controller's update count, its
# time, the control vector and the (clipped) joint-5/6 command it led to.
ServoRecord = namedview("ServoRecord", ["update", "t", "y1", "y2", "q5", "q6"])


def pair_ports(
    n: int, pairs: np.ndarray, pair_uv: np.ndarray, pair_t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tracker's `light_partner` (n: the other light of each merged pair, -1 else),
    `light_pair_uv` (2n: the merged blob's centroid for both lights, NaN else) and
    `light_pair_weight` (n: each light's weight in the point the centroid is the image of,
    1 - t for the pair's first light, t for its second; NaN else) from the pairs (k, 2), their
    blobs' centroids (k, 2) and fractions t (k,)."""
    partner, uv, weight = np.full(n, -1.0), np.full((n, 2), np.nan), np.full(n, np.nan)
    if not np.size(pairs):  # (nearly every frame: the conversions below cost more than the rest)
        return partner, uv.reshape(-1), weight
    P = np.asarray(pairs, int).reshape(-1, 2)
    for (i, j), c, t in zip(P, np.asarray(pair_uv, float).reshape(-1, 2), np.asarray(pair_t, float), strict=True):
        partner[i], partner[j] = j, i
        uv[i] = uv[j] = c
        weight[i], weight[j] = 1.0 - t, t
    return partner, uv.reshape(-1), weight


def merged_pairs(
    partner: np.ndarray, pair_uv: np.ndarray, weight: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inverse of :func:`pair_ports`: the pairs (k, 2), i < j, their measurements (k, 2) and
    fractions t (k,: the weight of j), from the tracker's three pair ports' values."""
    partner = np.asarray(partner, float).reshape(-1)
    uv = np.asarray(pair_uv, float).reshape(-1, 2)
    w = np.asarray(weight, float).reshape(-1)
    n = partner.size
    pairs = [
        (i, int(j))
        for i, j in enumerate(partner)
        if np.isfinite(j) and i < int(j) < n and int(partner[int(j)]) == i and np.all(np.isfinite(uv[i]))
    ]
    if not pairs:
        return np.zeros((0, 2), int), np.zeros((0, 2)), np.zeros(0)
    P = np.asarray(pairs, int)
    return P, uv[P[:, 0]], w[P[:, 1]]


@dataclass(frozen=True)
class AffineFrameValue:
    """The `affine_frame` port: the frame built in Step 2 (None until one is built) and a one-line
    message saying how it was built or why it could not be."""

    frame: AffineFrame | None = None
    message: str = ""
