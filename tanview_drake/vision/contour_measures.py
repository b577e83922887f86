"""What the image says at a point near the occluding contour (§2, the tangential exploration):
the signed distance to the silhouette, the contour's tangent angle and apparent curvature there,
the contour point with a given tangent angle nearest a guess (p's image while p stays on the
rim has a row-parallel tangent), and how close lights or the reference rod come to the arc used.

Image only (numpy + OpenCV on contours from `contour.object_contour`); nothing here reads true
geometry. The contour conventions are those of `contour`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np
from scipy.optimize import least_squares

from . import contour
from .contour_point import (
    ContourError,
    TangentSpec,
    conic_coeffs,
    fit_conic_on_bending_arc,
    half_arc_short_of_bend,
)

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = [
    "ContourAt",
    "contour_at",
    "arc_around",
    "circle_curvature",
    "conic_point_with_angle",
    "nearest_tangent_point",
    "occluder_mask",
    "occluder_distance",
]


def conic_point_with_angle(
    c: np.ndarray, near: np.ndarray, angle_deg: float, half_arc: float, spec: TangentSpec | None = None
) -> tuple[np.ndarray, bool]:
    """The point near `near` where a conic fitted to the contour over ±half_arc around the
    contour sample nearest `near` has tangent angle `angle_deg`. Returns (point, found). With
    `spec`, the arc stops short of a concave bend as Step 3's does (`half_arc_short_of_bend`: a
    neck 40 px of arc from p pulled p's image 3 px along the contour in `tanview explore
    --tangent-angle -60`, and the row-parallel point was lost).

    On the conic f(x) = xᵀ M x / 2 + gᵀ x + F = 0 the tangent is t where ∇f · t = 0, a line
    (M t) · x = -g · t (∇f is linear in x); the line meets the conic in at most two points, and
    the one nearest the foot of `near` is taken (found: within the fitted arc)."""
    c = np.asarray(c, float)
    idx, foot = contour.snap_to_contour(c, near)
    if spec is not None:
        half_arc = min(half_arc, half_arc_short_of_bend(c, foot, half_arc, spec))
    P = c[contour.arc_window(c, idx, half_arc)[0]]
    if len(P) < 12:
        return foot, False
    scale = max(half_arc, 1.0)
    A, B, C, D, E, F = conic_coeffs(P, foot, scale)
    M, g = np.array([[2 * A, B], [B, 2 * C]]), np.array([D, E])
    t = np.array([np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))])
    m = M @ t
    mm = float(m @ m)
    if mm < 1e-24:
        return foot, False
    x0, w = -(g @ t) / mm * m, np.array([-m[1], m[0]]) / np.sqrt(mm)
    # f(x0 + s w) = a s² + b s + f(x0)
    a, b = 0.5 * w @ M @ w, (M @ x0 + g) @ w
    f0 = 0.5 * x0 @ M @ x0 + g @ x0 + F
    roots = np.roots([a, b, f0]) if abs(a) > 1e-15 or abs(b) > 1e-15 else []
    pts = [x0 + float(r.real) * w for r in np.atleast_1d(roots) if abs(r.imag) <= 1e-12 * max(1.0, abs(r.real))]
    if not pts:
        return foot, False
    x = min(pts, key=np.linalg.norm)
    ok = bool(np.all(np.isfinite(x)) and np.linalg.norm(x) <= 1.0)
    return (foot + x * scale if ok else foot), ok


def nearest_tangent_point(
    c: np.ndarray,
    near: np.ndarray,
    angle_deg: float,
    half_window_px: float,
    half_arc: float,
    gate_px: float,
    spec: TangentSpec | None = None,
) -> np.ndarray | None:
    """The contour point with tangent angle `angle_deg` nearest `near` (within gate_px), refined
    on a fitted conic (short of a concave bend with `spec`, `conic_point_with_angle`); None if
    there is none."""
    cands = contour.tangent_angle_crossings(c, angle_deg, half_window_px)
    if not cands:
        return None
    near = np.asarray(near, float)
    best = min(cands, key=lambda q: np.linalg.norm(q - near))
    if np.linalg.norm(best - near) > gate_px:
        return None
    p, ok = conic_point_with_angle(c, best, angle_deg, half_arc, spec)
    # The conic refines the crossing; a refined point far along the arc is a different stretch.
    if not ok or np.linalg.norm(p - best) > 0.25 * half_arc:
        p = best
    return p


def occluder_mask(rgba: np.ndarray, rod_rgb: Sequence[float] | None = None, white_level: int = 200) -> np.ndarray:
    """Pixels of things that can hide or dent the object's outline: the lights (white) and the
    reference rod (its colour)."""
    a = np.asarray(rgba)
    occ = np.min(a[:, :, :3], axis=2) >= white_level
    if rod_rgb is not None:
        rod = contour.silhouette_mask(a, rod_rgb, fill_holes=False, open_px=0)
        occ |= rod > 0
    return occ


def occluder_distance(occ: np.ndarray, points: np.ndarray | None = None) -> np.ndarray:
    """Distance (px) of every pixel (or of the given (x, y) points, nearest pixel) to the nearest
    occluder pixel (1e6 where there is none)."""
    if not occ.any():
        dist = np.full(occ.shape, 1e6, np.float32)
    else:
        dist = cv2.distanceTransform((~occ).astype(np.uint8), cv2.DIST_L2, 5)
    if points is None:
        return dist
    ij = np.clip(np.round(np.asarray(points, float)[:, ::-1]).astype(int), 0, np.array(dist.shape) - 1)
    return dist[ij[:, 0], ij[:, 1]]


def arc_around(points: np.ndarray, centre: np.ndarray, half_arc_px: float, closed: bool = True) -> np.ndarray:
    """The samples of a contour within ±half_arc_px of arc length of its sample nearest `centre`:
    `contour.arc_window` on a closed contour, the cumulative arc length on an open polyline (the
    mesh's ray-cast silhouette in evaluation)."""
    P = np.asarray(points, float)
    if closed:
        idx, _ = contour.snap_to_contour(P, centre)
        return P[contour.arc_window(P, idx, half_arc_px)[0]]
    k = int(np.argmin(np.linalg.norm(P - np.asarray(centre, float), axis=1)))
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    return P[np.abs(s - s[k]) <= half_arc_px]


def circle_curvature(P: np.ndarray) -> tuple[float, float]:
    """(curvature 1/px, RMS residual px) of the circle fitted to the points P by geometric least
    squares (scipy, started from the algebraic Kåsa fit): the mean curvature of the arc they
    sample (§2's apparent-contour curvature at p, over the arc Step 3 fits).

    Three parameters, against the conic's five: a conic's curvature at p trades against its
    change along the arc, so on a contour that is not a conic (a mesh's) sub-pixel wiggles of the
    edge move it by 10-30 % from frame to frame (the bunny's back, ±25 px: the edge within 0.5 px
    of the ray-cast silhouette, the conic's curvature 0.018-0.029/px against 0.026 on the
    silhouette); the circle's moves by a few per cent. NaN where fewer than 5 points."""
    P = np.asarray(P, float)
    if len(P) < 5:
        return float("nan"), float("inf")
    c0 = P.mean(axis=0)
    x, y = P[:, 0] - c0[0], P[:, 1] - c0[1]
    a, *_ = np.linalg.lstsq(np.column_stack([x, y, np.ones_like(x)]), x * x + y * y, rcond=None)
    xc, yc = 0.5 * a[0], 0.5 * a[1]
    r0 = float(np.sqrt(max(a[2] + xc * xc + yc * yc, 1e-12)))

    def residual(z: np.ndarray) -> np.ndarray:
        return np.hypot(x - z[0], y - z[1]) - z[2]

    z = least_squares(residual, [xc, yc, r0], x_scale="jac").x
    return float(1.0 / abs(z[2])), float(np.sqrt(np.mean(residual(z) ** 2)))


@dataclass
class ContourAt:
    """What the image says at a point near the contour."""

    distance_px: float  # to the fitted conic, negative inside the silhouette
    foot: np.ndarray
    tangent_deg: float
    curvature: float  # 1/px, of the apparent contour (conic on a bending arc)
    conic_residual_px: float
    smooth: bool  # contour.fit_tangent's smoothness on its short window
    occluder_px: float  # distance from the fitted arc to the nearest light / rod pixel
    border_px: float  # distance from the fitted arc to the image border
    half_arc_px: float = float("nan")
    polyline_distance_px: float = float("nan")
    # 1/px, the mean curvature over the same arc (`circle_curvature`): what a mesh's ray-cast
    # silhouette predicts robustly (`curvature`, the conic's at p, is exact on an ellipsoid's)
    arc_curvature: float = float("nan")


def contour_at(
    c: np.ndarray,
    point: np.ndarray,
    spec: TangentSpec,
    occ_at_contour: np.ndarray | None = None,
    shape: tuple[int, int] | None = None,
) -> ContourAt:
    """Signed distance from `point` to the silhouette (negative inside) and the contour's tangent
    angle, curvature and conic residual at the nearest contour point; `occ_at_contour[i]`:
    distance of contour sample i to the nearest occluder pixel (see `occluder_distance`).

    The distance is taken to the conic fitted over ±conic_half_arc_px (`fit_conic_on_bending_arc`),
    not to the contour polyline: the renders are not anti-aliased, and where the outline runs along
    a row or a column (p's image is a row-parallel point) the binary staircase has a single step,
    so the polyline there is off by up to half a pixel; the conic is pinned by the whole arc. The
    polyline distance is kept as `polyline_distance_px`."""
    c = np.asarray(c, float)
    d_poly, foot_poly, idx = contour.signed_distance(c, point)
    h = spec.conic_half_arc_px
    d, foot = d_poly, foot_poly
    try:
        fit, h = fit_conic_on_bending_arc(c, point, spec.conic_half_arc_px, spec=spec)
        ang, kap, res = fit.angle_deg, fit.curvature, fit.residual_px
        if np.all(np.isfinite(fit.point)) and np.linalg.norm(fit.point - foot_poly) < 2.0 + abs(d_poly):
            N = len(c)
            tdir = c[(idx + 1) % N] - c[(idx - 1) % N]
            n_in = np.array([-tdir[1], tdir[0]]) / max(np.linalg.norm(tdir), 1e-12)  # interior side
            nc = np.array([-fit.tangent[1], fit.tangent[0]])
            nc = nc if nc.dot(n_in) >= 0 else -nc
            foot = fit.point
            d = float(-(np.asarray(point, float) - foot).dot(nc))
    except ContourError:
        ang, kap, res = float("nan"), float("nan"), float("inf")
    smooth = contour.fit_tangent(c, idx, spec.half_window_px, at=foot_poly).smooth
    win = contour.arc_window(c, idx, h)[0]
    arc = c[win]
    arc_kappa = circle_curvature(arc)[0] if np.isfinite(kap) else float("nan")
    occ_px = border = float("inf")
    if occ_at_contour is not None and len(arc):
        occ_px = float(np.min(np.asarray(occ_at_contour)[win]))
    if shape is not None and len(arc):
        hh, ww = shape[:2]
        border = float(np.min(np.concatenate([arc[:, 0], arc[:, 1], ww - 1 - arc[:, 0], hh - 1 - arc[:, 1]])))
    return ContourAt(d, foot, ang, kap, res, bool(smooth), occ_px, border, h, d_poly, arc_kappa)
