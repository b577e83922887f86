"""The exploration's curvature truth on the ellipsoid object (evaluation/explore.truth_at):
K / κ_n(line of sight) · Z / f at p against the curvature of the exact image of the ellipsoid (a
conic: the image of the quadric's dual, P Q* Pᵀ) at p's projection, for rim points all round the
head and the body; and κ_n itself against the curvature of the ellipsoid's normal section,
computed on the surface."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize

from tanview_drake.core import ellipsoid
from tanview_drake.evaluation import explore, ground_truth
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import camera_model


def image_conic(s, cam, q, centre_O: np.ndarray, semi_axes: np.ndarray) -> np.ndarray:
    """3x3 conic C (uᵀ C u = 0, u = (col, row, 1) in CameraModel.project's pixels) of the
    ellipsoid's outline at joint angles q."""
    R_WC, c_W = cam.X_WC.rotation().matrix(), cam.X_WC.translation()
    K = np.array([[cam.fx, 0, cam.cx - 0.5], [0, cam.fy, cam.cy - 0.5], [0, 0, 1]])
    P = K @ np.hstack([R_WC.T, (-R_WC.T @ c_W)[:, None]])
    Tc = np.eye(4)
    Tc[:3, 3] = centre_O
    Q = np.linalg.inv(Tc).T @ np.diag(np.r_[1 / np.square(semi_axes), -1.0]) @ np.linalg.inv(Tc)
    T = ground_truth.object_pose(s, q)
    Q_W = np.linalg.inv(T).T @ Q @ np.linalg.inv(T)
    return np.linalg.inv(P @ np.linalg.inv(Q_W) @ P.T)


def conic_points(C: np.ndarray, k: int) -> np.ndarray:
    A, b = C[:2, :2], C[:2, 2]
    u0 = -np.linalg.solve(A, b)
    level = -(b @ u0 + C[2, 2])
    w, U = np.linalg.eigh(A)
    t = np.linspace(0, 2 * np.pi, k, endpoint=False)
    return u0 + (U @ (np.sqrt(level / w)[:, None] * np.vstack([np.cos(t), np.sin(t)]))).T


def conic_curvature(C: np.ndarray, u: np.ndarray) -> float:
    """Curvature (1/px) of the implicit curve uᵀ C u = 0 at its point u."""
    g = 2 * C @ np.r_[u, 1.0]
    H = 2 * C[:2, :2]
    fu, fv = g[0], g[1]
    return abs(H[0, 0] * fv**2 - 2 * H[0, 1] * fu * fv + H[1, 1] * fu**2) / (fu**2 + fv**2) ** 1.5


@pytest.mark.parametrize(
    "camera, off_axis_limit_deg, rel_tol",
    [
        ("{width: 640, height: 480}", 4.0, 3e-3),  # the default: p within 4 deg of the axis
        ("{width: 640, height: 480, distance_m: 1.2, fov_y_deg: 24}", 11.0, 2e-2),  # wide: up to 10 deg off
    ],
)
def test_curvature_truth_is_the_exact_image_curvature_of_the_ellipsoid(camera, off_axis_limit_deg, rel_tol):
    """Within rel_tol: Koenderink's K / κ_n is the curvature on the view sphere, scaled by depth;
    the image plane stretches it by a factor that grows with the angle off the optical axis
    (0.01 % at 1 deg, 0.2 % at 4 deg, 1.6 % at 10 deg)."""
    s = load_scenario(data=f"camera: {camera}")
    cam = camera_model(s)
    q = s.initial_q()
    q[3] += 0.3
    q[5] -= 0.4
    checked = 0
    for name, centre, axes in ground_truth.object_ellipsoids(s):
        C = image_conic(s, cam, q, centre, axes)
        for u in conic_points(C, 12):
            pt = ground_truth.rim_point_for_pixel(s, cam, q, u)
            if pt.part != name:  # where the other part covers this one's outline
                continue
            truth = explore.truth_at(s, cam, q, pt)
            assert np.linalg.norm(truth.uv - u) < 1e-6  # p's projection is the outline's point
            off = np.degrees(np.arctan(np.linalg.norm(u - (cam.cx - 0.5, cam.cy - 0.5)) / cam.fx))
            assert off < off_axis_limit_deg
            assert truth.curvature_per_px == pytest.approx(conic_curvature(C, u), rel=rel_tol)
            # the evaluation's own exact image curvature, for the benchmark's check of the truth
            assert explore.ellipsoid_image_curvature_px(s, cam, q, pt) == pytest.approx(conic_curvature(C, u), rel=1e-6)
            checked += 1
    assert checked >= 12


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_normal_curvature_is_the_normal_sections_curvature(seed):
    """κ_n(v) = vᵀ S v against the curvature of the curve where the plane through x spanned by n
    and v cuts the ellipsoid: heights h(t) of the surface above x + t v along -n, h ≈ κ t² / 2."""
    rng = np.random.default_rng(seed)
    abc = np.array([0.045, 0.035, 0.04])
    x = rng.normal(size=3)
    x = x / np.linalg.norm(x / abc)
    n = ellipsoid.normal(abc, x)
    v = np.cross(n, rng.normal(size=3))
    v /= np.linalg.norm(v)
    t = 1e-4

    def depth(t: float) -> float:
        return optimize.brentq(lambda h: ellipsoid.implicit(abc, x + t * v - h * n), 0.0, 0.01, xtol=1e-16)

    kappa_section = (depth(t) + depth(-t)) / t**2
    assert ellipsoid.normal_curvature(abc, x, v) == pytest.approx(kappa_section, rel=1e-4)
