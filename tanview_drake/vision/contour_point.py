"""Step 3's image measurement: the contour point p's projection and the contour tangent [u v]
there, from the rendered initial image alone (OpenCV segmentation, sub-pixel contour fit).

The literal "uppermost point" of a smooth silhouette always has a horizontal tangent, which
would make T_p(S) project to a row before any motion; the paper's "top of the head" is the top
along the object's own axis, so `head_top` takes the silhouette point farthest along the
silhouette's principal axis (upwards end)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from . import contour

if TYPE_CHECKING:
    from collections.abc import Sequence


class ContourError(ValueError):
    """The contour point cannot be measured (no silhouette, or the contour is not smooth there)."""


@dataclass
class TangentSpec:
    mode: str = "head_top"  # head_top | uppermost | image_point | tangent_angle | image_line
    point_px: list = field(default_factory=list)
    tangent_angle_deg: float = 0.0
    half_window_px: float = 15.0  # local smoothness check (polynomial fit)
    conic_half_arc_px: float = 45.0  # tangent and curvature (conic fit)
    contour_sigma_px: float = 3.0
    max_conic_residual_px: float = 0.6  # a worse conic fit means the contour is not smooth there
    object_rgb: tuple = (0.45, 0.22, 0.07)
    exclude_rgb: tuple = ()  # other colours in the scene (the rod)


@dataclass
class TangentMeasurement:
    point: np.ndarray  # p's projection (pixels, sub-pixel)
    tangent: np.ndarray  # unit [u v], u >= 0
    angle_deg: float  # of the tangent against the rows
    curvature: float  # 1/px, > 0 convex
    residual_px: float
    mode: str

    def as_dict(self) -> dict:
        return {
            "point_px": self.point.tolist(),
            "tangent": self.tangent.tolist(),
            "angle_deg": self.angle_deg,
            "curvature_per_px": self.curvature,
            "fit_residual_px": self.residual_px,
            "mode": self.mode,
        }


def major_axis(mask: np.ndarray, what: str = "object silhouette") -> np.ndarray:
    """Unit direction of the major axis of a mask's pixels (second moments)."""
    ys, xs = np.nonzero(mask)
    if len(xs) < 10:
        raise ContourError(f"no {what} in the image")
    P = np.column_stack([xs, ys]).astype(float)
    P -= P.mean(axis=0)
    w, V = np.linalg.eigh(P.T @ P)
    return V[:, np.argmax(w)]


def principal_axis_up(mask: np.ndarray) -> np.ndarray:
    """The silhouette's major axis, pointing up the image (y decreasing)."""
    d = major_axis(mask)
    return d if d[1] < 0 else -d


def object_silhouette(rgba: np.ndarray, spec: TangentSpec) -> tuple[np.ndarray, np.ndarray]:
    mask = contour.silhouette_mask(rgba, spec.object_rgb, exclude_rgb=spec.exclude_rgb)
    if mask is None or int(np.count_nonzero(mask)) < 10:
        raise ContourError("no object silhouette in the image")
    return mask, contour.object_contour(mask, sigma=spec.contour_sigma_px)


def measure(rgba: np.ndarray, spec: TangentSpec) -> TangentMeasurement:
    """Find p's projection by `spec.mode` and fit the contour tangent there. `image_line` takes
    the plane's image line as given (point `point_px`, angle `tangent_angle_deg`): any plane
    whose intersection with the image is known (§1), no contour needed."""
    if spec.mode == "image_line":
        a = np.deg2rad(spec.tangent_angle_deg)
        t = np.array([np.cos(a), np.sin(a)])
        t = t if t[0] > 0 or (t[0] == 0 and t[1] > 0) else -t
        return TangentMeasurement(
            np.asarray(spec.point_px, float),
            t,
            float((spec.tangent_angle_deg + 90) % 180 - 90),
            float("nan"),
            0.0,
            spec.mode,
        )
    mask, c = object_silhouette(rgba, spec)
    h = spec.half_window_px
    if spec.mode == "head_top":
        idx, pt = contour.extreme_point_along(c, principal_axis_up(mask), h)
    elif spec.mode == "uppermost":
        idx, pt = contour.uppermost_point(c, h)
    elif spec.mode == "image_point":
        idx, pt = contour.snap_to_contour(c, np.asarray(spec.point_px, float))
    elif spec.mode == "tangent_angle":
        idx = contour.point_with_tangent_angle(c, spec.tangent_angle_deg, h)
        if idx is None:
            raise ContourError(f"no smooth contour point has tangent angle {spec.tangent_angle_deg} deg")
        pt = c[idx]
    else:
        raise ContourError(f"unknown contour point mode {spec.mode!r}")
    local = contour.fit_tangent(c, idx, h, at=pt)
    if not local.smooth:
        raise ContourError(
            f"the contour is not smooth at ({local.point[0]:.1f}, {local.point[1]:.1f}) "
            f"(fit residual {local.residual_px:.2f} px, curvature {local.curvature:.3f}/px)"
        )
    fit = fit_conic(c, np.asarray(local.point, float), spec.conic_half_arc_px)
    if fit.residual_px > spec.max_conic_residual_px:
        raise ContourError(
            f"the contour is not smooth around ({fit.point[0]:.1f}, {fit.point[1]:.1f}): "
            f"a conic fits it to {fit.residual_px:.2f} px RMS (limit {spec.max_conic_residual_px:.2f})"
        )
    return TangentMeasurement(fit.point, fit.tangent, fit.angle_deg, fit.curvature, fit.residual_px, spec.mode)


def line_angle_deg(rgba: np.ndarray, rgb: Sequence[float], tol: float = 0.06) -> float:
    """Angle (deg, in (-90, 90]) against the image rows of the line drawn by the pixels of colour
    `rgb` (the reference rod of Figure 4(d)): principal axis of the segmented pixels."""
    # open_px=0: the default speck removal would erase a rod two pixels wide.
    d = major_axis(contour.silhouette_mask(rgba, rgb, tol=tol, fill_holes=False, open_px=0), "reference rod")
    a = float(np.degrees(np.arctan2(d[1], d[0])))
    return (a + 90.0) % 180.0 - 90.0


@dataclass
class ConicFit:
    point: np.ndarray  # foot of the query point on the fitted conic
    tangent: np.ndarray  # unit, tangent[0] >= 0
    angle_deg: float
    curvature: float  # 1/px, > 0 where the silhouette is convex
    residual_px: float  # RMS geometric distance of the window's contour points to the conic


def _conic_eval(a: np.ndarray, x: float | np.ndarray, y: float | np.ndarray):
    A, B, C, D, E, F = a
    f = A * x * x + B * x * y + C * y * y + D * x + E * y + F
    fx, fy = 2 * A * x + B * y + D, B * x + 2 * C * y + E
    return f, fx, fy


def conic_coeffs(P: np.ndarray, centre: np.ndarray, scale: float) -> np.ndarray:
    """Algebraic conic A x² + B xy + C y² + D x + E y + F = 0 through points P (coordinates
    relative to `centre`, divided by `scale`), unit-norm coefficients by SVD."""
    x, y = (P[:, 0] - centre[0]) / scale, (P[:, 1] - centre[1]) / scale
    D = np.column_stack([x * x, x * y, y * y, x, y, np.ones_like(x)])
    return np.linalg.svd(D, full_matrices=False)[2][-1]


def _fit_conic_coeffs(contour_pts: np.ndarray, centre: np.ndarray, half_arc_px: float):
    c = np.asarray(contour_pts, float)
    k = int(np.argmin(np.linalg.norm(c - centre, axis=1)))
    P = c[contour.arc_window(c, k, half_arc_px)[0]]
    if len(P) < 12:
        raise ContourError("too few contour points for a conic fit")
    scale = max(half_arc_px, 1.0)
    x, y = (P[:, 0] - centre[0]) / scale, (P[:, 1] - centre[1]) / scale
    return conic_coeffs(P, centre, scale), scale, x, y


def fit_conic(contour_pts: np.ndarray, centre: np.ndarray, half_arc_px: float = 35.0) -> ConicFit:
    """Tangent and curvature of the contour at `centre` from a conic fitted to the contour over
    ±half_arc_px of arc length. The silhouette of an ellipsoid is exactly a conic, so a long
    window averages the staircase of an unsmoothed rendering without bending the fit: far more
    accurate than a short polynomial window (0.5–0.9° tangent errors at 640×480)."""
    a, scale, x, y = _fit_conic_coeffs(contour_pts, centre, half_arc_px)
    # Foot of the centre on the conic (Newton along the gradient).
    px, py = 0.0, 0.0
    for _ in range(20):
        f, fx, fy = _conic_eval(a, px, py)
        g2 = fx * fx + fy * fy
        if g2 == 0:
            break
        px, py = px - f * fx / g2, py - f * fy / g2
    f, fx, fy = _conic_eval(a, px, py)
    A, B, C = a[0], a[1], a[2]
    grad = np.hypot(fx, fy)
    t = np.array([fy, -fx]) / grad
    if t[0] < 0 or (t[0] == 0 and t[1] < 0):
        t = -t
    kappa = abs(fy * fy * 2 * A - 2 * fx * fy * B + fx * fx * 2 * C) / grad**3 / scale
    fr, gx, gy = _conic_eval(a, x, y)
    resid = float(np.sqrt(np.mean((fr / np.maximum(np.hypot(gx, gy), 1e-12)) ** 2)) * scale)
    angle = float((np.degrees(np.arctan2(t[1], t[0])) + 90.0) % 180.0 - 90.0)
    return ConicFit(np.array([centre[0] + px * scale, centre[1] + py * scale]), t, angle, float(kappa), resid)


def fit_conic_on_bending_arc(
    contour_pts: np.ndarray, centre: np.ndarray, half_arc_px: float, min_turn_rad: float = 1.2, max_grow: float = 4.0
) -> tuple[ConicFit, float]:
    """`fit_conic` at `centre` on an arc long enough to bend: an algebraic conic fitted to a
    nearly straight arc is ill-conditioned (a 120 x 70 px ellipse's flank, ±45 px: 47 % error in
    curvature), so while the arc turns by less than `min_turn_rad` (κ · 2 · half_arc) it is
    lengthened (up to `max_grow` times, and at most 0.3 of the contour). The apparent-contour
    curvature at p of Figure 1(b),(c) is measured this way. Returns (ConicFit, half arc used)."""
    c = np.asarray(contour_pts, float)
    fit = fit_conic(c, centre, half_arc_px)
    h = half_arc_px
    total = float(np.sum(np.linalg.norm(np.diff(c, axis=0, append=c[:1]), axis=1)))
    for _ in range(3):
        if not np.isfinite(fit.curvature) or fit.curvature * 2 * h >= min_turn_rad:
            break
        h_new = min(max_grow * half_arc_px, 0.5 * min_turn_rad / max(fit.curvature, 1e-9), 0.3 * total)
        if h_new <= 1.05 * h:
            break
        h = h_new
        fit = fit_conic(c, centre, h)
    return fit, h
