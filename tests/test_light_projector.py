"""The LightProjector's vectorised geometry (`--camera projected`) against plain one-at-a-time
references: closest distances between segments by dense sampling, the ellipsoid test ray by ray,
the camera projection through Drake's RigidTransform, Definition 1's vectors through pinv and
np.cross."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from tanview_drake.core import affine
from tanview_drake.sim import light_projector as lp
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import camera_model


def _sampled_distance(p0, p1, a, b, n=2001):
    """Closest distance of two segments, and the parameter along p0→p1, by dense sampling."""
    s = np.linspace(0.0, 1.0, n)
    P = p0 + s[:, None] * (p1 - p0)
    Q = a + s[:, None] * (b - a)
    d = np.linalg.norm(P[:, None] - Q[None], axis=2)
    i, _ = np.unravel_index(np.argmin(d), d.shape)
    return d.min(), s[i]


def _segments():
    rng = np.random.default_rng(3)
    p0 = rng.normal(size=3)
    P1 = rng.normal(size=(6, 3))
    A = rng.normal(size=(4, 3))
    B = rng.normal(size=(4, 3))
    B[2] = A[2] + 1e-3 * rng.normal(size=3)  # a short capsule
    B[3] = A[3] + (P1[0] - p0)  # parallel to the first segment
    return p0, P1, A, B


def test_segment_distances_match_dense_sampling():
    p0, P1, A, B = _segments()
    dist, s = lp._segment_distances(p0, P1, A, B)
    assert dist.shape == s.shape == (6, 4)
    for i in range(6):
        for j in range(4):
            ref, ref_s = _sampled_distance(p0, P1[i], A[j], B[j])
            assert dist[i, j] == pytest.approx(ref, abs=2e-3)
            if j != 3:  # parallel segments have no unique closest point
                assert s[i, j] == pytest.approx(ref_s, abs=2e-2)


@pytest.mark.xfail(
    strict=True,
    reason="known, kept as it was: a capsule of zero length (the wrist's sphere) is measured from the "
    "camera, not from the line of sight (both denominators vanish and s stays 0), so it never hides a light",
)
def test_a_sphere_capsule_is_measured_from_the_line_of_sight():
    p0, P1, A, B = _segments()
    B[2] = A[2]
    dist, _ = lp._segment_distances(p0, P1, A, B)
    for i in range(6):
        assert dist[i, 2] == pytest.approx(_sampled_distance(p0, P1[i], A[2], B[2])[0], abs=2e-3)


def test_ellipsoid_test_over_every_light_matches_the_ray_by_ray_one():
    rng = np.random.default_rng(4)
    centres = np.array([[0.0, 0.0, 0.0], [0.0, 0.05, 0.2]])
    axes = np.array([[0.1, 0.15, 0.2], [0.08, 0.08, 0.05]])
    o = np.array([0.0, 0.0, 3.0])
    targets = rng.uniform(-0.3, 0.3, size=(200, 3))
    hidden = lp._hidden_by_ellipsoids(o, targets - o, centres, axes)
    ref = np.array(
        [any(lp.ray_hits_ellipsoid(o, t, c, np.eye(3), a) for c, a in zip(centres, axes, strict=True)) for t in targets]
    )
    assert 5 < ref.sum() < 195  # both outcomes occur
    np.testing.assert_array_equal(hidden, ref)


def test_projection_matches_drakes_transform_and_geometry_can_be_kept():
    s = load_scenario(data="camera: {width: 320, height: 240}")
    cam = camera_model(s)
    p_W = cam.X_WC.translation() + np.random.default_rng(5).normal(size=(7, 3)) * 0.2 + cam.X_WC.rotation().col(2) * 3
    p_C = cam.X_WC.inverse().multiply(p_W.T).T
    ref = np.column_stack(
        [cam.fx * p_C[:, 0] / p_C[:, 2] + cam.cx - 0.5, cam.fy * p_C[:, 1] / p_C[:, 2] + cam.cy - 0.5]
    )
    np.testing.assert_allclose(cam.project(p_W), ref, rtol=0, atol=1e-9)

    q = s.initial_q()
    X_WO = RigidTransform(RollPitchYaw(0.1, -0.2, 0.3), cam.X_WC.translation() + cam.X_WC.rotation().col(2) * 3)
    a = lp.visible_light_projections(s, cam, X_WO, q)
    b = lp.visible_light_projections(s, cam, X_WO, q, lp.LightGeometry.of(s))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_camera_vectors_are_pinv_and_cross_product():
    rng = np.random.default_rng(6)
    for _ in range(200):
        Pi = rng.normal(size=(2, 3)) * 10.0 ** rng.uniform(-3, 3)
        R, C, Xi = affine.camera_vectors(Pi)
        P = np.linalg.pinv(Pi)
        np.testing.assert_allclose(np.column_stack([R, C]), P, rtol=1e-12, atol=1e-15 * np.abs(P).max())
        np.testing.assert_array_equal(Xi, np.cross(R, C))
