"""core/ellipsoid.py: the one ray–ellipsoid intersection (against a dense march along the ray, and
as the light projector and ground truth use it) and the surface geometry on random ellipsoids."""

import numpy as np
import pytest

from tanview_drake.core import ellipsoid
from tanview_drake.sim.light_projector import ray_hits_ellipsoid


def _rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.mark.parametrize("seed", range(3))
def test_ray_intersection_against_marching_along_the_ray(seed):
    rng = np.random.default_rng(seed)
    abc = rng.uniform(0.03, 0.09, 3)
    centre, R = rng.normal(0, 0.1, 3), _rotation(rng)
    origin = centre + rng.normal(0, 1.0, 3) + np.array([0, 0, 1.0])
    targets = centre + (abc * rng.uniform(-1.6, 1.6, (64, 3))) @ R.T  # around the ellipsoid
    dirs = (targets - origin) * rng.uniform(0.5, 2.0, (64, 1))  # direction lengths do not matter
    hit = ellipsoid.ray_intersection(origin, dirs, abc, centre, R)
    ts = np.linspace(0.0, 3.0, 30001)
    for k, d in enumerate(dirs):
        pts = origin + ts[:, None] * d
        inside = ellipsoid.implicit(abc, (pts - centre) @ R) < 0
        assert inside.any() == (hit.discriminant[k] > 0)
        if inside.any():
            assert abs(ts[np.argmax(inside)] - hit.t_near[k]) < 2e-4
            assert abs(ts[len(ts) - 1 - np.argmax(inside[::-1])] - hit.t_far[k]) < 2e-4
            assert np.isclose(hit.t_closest[k], 0.5 * (hit.t_near[k] + hit.t_far[k]))
        else:
            assert np.isnan(hit.t_near[k]) and np.isnan(hit.t_far[k])


def test_the_light_projector_hides_lights_behind_an_ellipsoid_only():
    abc, centre, R = np.array([0.05, 0.04, 0.08]), np.array([0.0, 0.0, 1.0]), np.eye(3)
    eye = np.zeros(3)
    assert ray_hits_ellipsoid(eye, np.array([0.0, 0.0, 1.5]), centre, R, abc)  # behind it
    assert not ray_hits_ellipsoid(eye, np.array([0.0, 0.0, 0.85]), centre, R, abc)  # in front of it
    assert not ray_hits_ellipsoid(eye, np.array([0.2, 0.0, 1.5]), centre, R, abc)  # beside it
    assert not ray_hits_ellipsoid(eye, np.array([0.0, 0.0, 1.5]), centre, R, abc, margin=0.0 + 1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_shape_operator_curvatures_on_a_random_ellipsoid(seed):
    rng = np.random.default_rng(seed)
    abc = rng.uniform(0.03, 0.09, 3)
    x = ellipsoid.radial_projection(abc, rng.normal(size=3))
    assert abs(ellipsoid.implicit(abc, x)) < 1e-12
    n, S = ellipsoid.shape_operator(abc, x)
    assert np.allclose(n, ellipsoid.normal(abc, x)) and np.allclose(S @ n, 0, atol=1e-9) and np.allclose(S, S.T)
    k1, k2, d1, d2 = ellipsoid.principal_curvatures(abc, x)
    assert k1 >= k2 > 0 and abs(d1 @ n) < 1e-9 and abs(d2 @ n) < 1e-9
    assert np.isclose(ellipsoid.gaussian_curvature(abc, x), k1 * k2)
    # Euler: the normal curvature between the principal directions
    th = rng.uniform(0, np.pi)
    v = np.cos(th) * d1 + np.sin(th) * d2
    assert np.isclose(ellipsoid.normal_curvature(abc, x, v), k1 * np.cos(th) ** 2 + k2 * np.sin(th) ** 2)
    # the normal derivative numerically: n(x + h v) - n(x) ≈ h S v along the surface
    h = 1e-6
    x2 = ellipsoid.radial_projection(abc, x + h * v)
    assert np.allclose(ellipsoid.normal(abc, x2) - n, S @ (x2 - x), atol=1e-9)


def test_silhouette_discriminant_vanishes_on_the_rim():
    abc = np.array([0.045, 0.035, 0.04])
    x = ellipsoid.radial_projection(abc, [0.3, -0.5, 0.8])
    t = np.cross(ellipsoid.normal(abc, x), [0.2, 0.9, -0.1])
    eye = x - 2.0 * t / np.linalg.norm(t)  # a line of sight tangent at x
    # The discriminant b² - A (|e|² - 1) is a difference of terms of ~b² (~1e7 here): zero to
    # rounding means within a few ulps of them, which is 9.3e-10 on one CPU and below 1e-12 on
    # another (numpy's SIMD paths differ), so the tolerance is relative.
    b = ((x - eye) / abc) @ (eye / abc)
    assert abs(ellipsoid.silhouette_discriminant(abc, eye, x - eye)) < 64 * np.finfo(float).eps * b * b
    n = ellipsoid.normal(abc, x)
    assert ellipsoid.silhouette_discriminant(abc, eye, x - 1e-3 * n - eye) > 0  # inside: pierces
    assert ellipsoid.silhouette_discriminant(abc, eye, x + 1e-3 * n - eye) < 0  # outside: misses
