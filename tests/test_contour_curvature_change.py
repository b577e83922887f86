"""Step 3 where the contour's curvature changes along the conic's arc (issue 10: a capsule's cap
meeting its side, a rounded box's edge meeting a face): the conic is a compromise there whose
tangent tilts with the arc's length while its residual stays at the staircase's, so the point is
flagged (`curvature_change`, the summary's `tangent_fit.warning`) and the model error joins the
tangent's sigma; on a conic contour nothing is flagged and the sigma is the fit's."""

from __future__ import annotations

import numpy as np
import pytest

from tanview_drake.vision import contour_point

OBJ = (0.45, 0.22, 0.07)
SS = 4  # supersampling: an anti-aliased render


def _render(sdf, size: tuple[int, int] = (480, 640), ramp_px: float = 12.0) -> np.ndarray:
    """The object's colour shaded up from 0 at the outline (sdf = 0, px, negative inside) over
    `ramp_px` like a headlit limb, black outside, 4x4 supersampled."""
    h, w = size
    gy, gx = (np.arange(h * SS) + 0.5) / SS - 0.5, (np.arange(w * SS) + 0.5) / SS - 0.5
    X, Y = np.meshgrid(gx, gy)
    shade = 300.0 * np.sqrt(np.clip(-sdf(X, Y) / ramp_px, 0.0, 1.0))
    img = np.clip(shade[..., None] * np.array(OBJ), 0, 255).reshape(h, SS, w, SS, 3).mean(axis=(1, 3))
    out = np.zeros((h, w, 4), np.uint8)
    out[..., :3] = np.round(img)
    out[..., 3] = 255
    return out


# A stadium (a capsule's silhouette): half-length L of its straight sides, cap radius R, at C; its
# sides are rows, its outline's curvature jumps from 0 to 1/R where a cap meets a side.
C, L, R = np.array([320.0, 240.0]), 110.0, 70.0


def _stadium(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    dx = np.maximum(np.abs(X - C[0]) - L, 0.0)
    return np.hypot(dx, Y - C[1]) - R


def _ellipse(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    a, b = 150.0, 95.0
    u, v = (X - C[0]) / a, (Y - C[1]) / b
    r = np.hypot(u, v)
    return (r - 1.0) * np.minimum(a, b)  # a distance to first order: enough for a shading ramp


def _stadium_true_angle(p: np.ndarray) -> float:
    """Tangent angle (deg) of the stadium's outline (or a parallel offset of it) nearest p."""
    dx = abs(p[0] - C[0]) - L
    if dx <= 0:
        return 0.0
    n = np.array([np.sign(p[0] - C[0]) * dx, p[1] - C[1]])
    t = np.array([-n[1], n[0]])
    return float((np.degrees(np.arctan2(t[1], t[0])) + 90.0) % 180.0 - 90.0)


def _gap(a: float, b: float) -> float:
    return abs((a - b + 90.0) % 180.0 - 90.0)


@pytest.fixture(scope="module")
def stadium() -> np.ndarray:
    return _render(_stadium)


@pytest.mark.parametrize("where_deg", [-60.0, 20.0, 135.0])
def test_no_flag_on_a_conic_contour_or_an_even_cap(where_deg):
    """An ellipse's silhouette is a conic: its tangent does not depend on the arc's length, so
    nothing is flagged there and the reported sigma is the fit's; the middle of the stadium's cap
    (a circle over the whole arc) likewise."""
    a = np.radians(where_deg)
    img = _render(_ellipse)
    p = C + np.array([150.0 * np.cos(a), 95.0 * np.sin(a)])
    m = contour_point.measure(img, contour_point.TangentSpec(mode="image_point", point_px=p.tolist(), object_rgb=OBJ))
    assert not m.curvature_change and m.sigma_model_deg == 0.0 and m.as_dict()["warning"] == ""


def test_no_flag_in_the_middle_of_a_cap(stadium):
    p = C + np.array([L + R, 0.0])
    spec = contour_point.TangentSpec(mode="image_point", point_px=p.tolist(), object_rgb=OBJ)
    m = contour_point.measure(stadium, spec)
    assert not m.curvature_change
    assert _gap(m.angle_deg, _stadium_true_angle(m.point)) < 0.2


def _bend(r_near: float, r_far: float, at: float) -> np.ndarray:
    """A C1 contour through the origin, tangent along x there: radius r_near up to arc length
    `at`, then r_far (negative: it bends the other way, an inflection), sampled every 0.5 px."""
    ds = 0.5
    s = np.arange(-250.0, 250.0, ds)
    th = np.concatenate([[0.0], np.cumsum(np.where(s < at, 1.0 / r_near, 1.0 / r_far)[:-1] * ds)])
    th -= th[np.argmin(np.abs(s))]
    P = np.column_stack([np.cumsum(np.cos(th)), np.cumsum(np.sin(th))]) * ds
    return P - P[np.argmin(np.abs(s))]


def test_the_tangent_moving_with_the_arc_is_flagged_and_joins_the_sigma():
    """The check alone, on exact contours: where the contour bends the other way beyond half the
    arc (no conic does) the tangent at p moves between half the arc and the arc, the point is
    flagged and the model error brings the error within two sigma; a circle's is not flagged."""
    for c, flagged in ((_bend(100.0, -40.0, 28.0), True), (_bend(100.0, 100.0, 0.0), False)):
        k = int(np.argmin(np.linalg.norm(c, axis=1)))
        fit = contour_point.fit_conic(c, c[k], 45.0)
        sig = contour_point.tangent_sigma_fit_deg(c, fit, 45.0, 24.0)
        model, change = contour_point.arc_dependence_deg(c, fit, 45.0, sig, 24.0)
        assert change is flagged and (model > 0) is flagged
        err = _gap(fit.angle_deg, 0.0)
        if flagged:
            assert err > 2.0 * sig and err <= 2.0 * np.hypot(sig, model)
