"""Theorem 1 on the lights both views see (core/affine.py `common_signed_residuals`, the
CEvaluator's `initial_view` path): under perspective the affine camera of a set of lights is the
one linearised near that set's centroid, so Π(0) and Π(t) must come from the same lights."""

import numpy as np
import pytest

from tanview_drake.core import affine
from tanview_drake.systems.c_evaluator import CEvaluator, InitialView
from tanview_drake.systems.port_types import AffineFrameValue, pair_ports

F_PX = 2700.0  # a 10-degree field of view on 480 rows
DISTANCE_M = 3.0


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    R = np.eye(3)
    R[i, i] = R[j, j] = c
    R[i, j], R[j, i] = -s, s
    return R


def _lights() -> np.ndarray:
    rng = np.random.default_rng(3)
    return rng.normal(0.0, 0.03, (5, 3))  # a few cm around the object's origin


def _project(X: np.ndarray, R: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Pinhole image (px, principal point at 0) of object points X posed by R about the object
    origin, the origin at `offset` (m, camera frame)."""
    P = X @ R.T + offset
    return F_PX * P[:, :2] / P[:, 2:]


@pytest.fixture()
def scene():
    X = _lights()
    # The object off the optical axis (its lights' centroid 0.15 m aside at 3 m): perspective.
    offset = np.array([0.15, -0.08, DISTANCE_M])
    R0 = _rot("x", 0.3) @ _rot("y", -0.2)
    sweep = np.array(
        [_project(X, _rot("z", a) @ _rot("y", 0.5 * a) @ R0, offset) for a in np.linspace(-0.35, 0.35, 41)]
    )
    points = affine.factorize(sweep).points
    return X, offset, R0, points


def test_a_view_turned_about_the_optical_axis_is_the_goal_on_common_lights(scene):
    X, offset, R0, points = scene
    rho = np.deg2rad(35.0)
    # A turn about the optical axis turns the image by rho about the principal point; the tangent
    # measured at t0 that this turn takes to a row:
    tangent0 = np.array([np.cos(-rho), np.sin(-rho)])
    Rz = _rot("z", rho)
    uv0 = _project(X, R0, offset)
    uv_t = _project(X, Rz @ R0, Rz @ offset)  # the whole object turned about the axis
    s_all = affine.common_signed_residuals(points, uv0, tangent0, uv_t)
    assert np.allclose(s_all, 0.0, atol=1e-9)
    for hidden in range(5):
        lost = uv_t.copy()
        lost[hidden] = np.nan
        # One light hidden now (by the arm): on the lights both views see, still the goal ...
        assert np.allclose(affine.common_signed_residuals(points, uv0, tangent0, lost), 0.0, atol=1e-9)
        # ... while Π(0) of all five against Π(t) of four reads a perspective error as one of
        # orientation (the old evaluation).
        Pi0, _ = affine.projection_matrix(points, uv0)
        Pi_t, _ = affine.projection_matrix(points, lost)
        _, _, Xi0 = affine.camera_vectors(Pi0)
        s_mixed = affine.signed_residuals(Pi_t, Xi0, affine.tangent_vector(Pi0, tangent0))
        assert np.hypot(*s_mixed) > 1e-4
        # The same for a light seen now that was hidden at t0.
        late = uv0.copy()
        late[hidden] = np.nan
        assert np.allclose(affine.common_signed_residuals(points, late, tangent0, uv_t), 0.0, atol=1e-9)


def test_fewer_than_four_common_lights_is_undefined(scene):
    X, offset, R0, points = scene
    uv0 = _project(X, R0, offset)
    uv_t = uv0.copy()
    uv0[0] = np.nan
    uv_t[1] = np.nan  # four seen in each view, three in both
    assert np.all(np.isnan(affine.common_signed_residuals(points, uv0, [1.0, 0.0], uv_t)))
    assert affine.common_lights(points, uv0, uv_t).sum() == 3
    used = np.ones(5, bool)
    used[2] = False  # a light the estimator rejected counts as unseen
    assert not affine.common_lights(points, uv0, uv0, used)[2]


def _evaluator(points, uv0, tangent0, uv_t, valid_t, rejected=None):
    ev = CEvaluator("signed", n_lights=5)
    ctx = ev.CreateDefaultContext()
    use = np.all(np.isfinite(uv_t), axis=1) & valid_t
    if rejected is not None:
        use &= ~rejected
    Pi_t, o_t = affine.projection_matrix(points, uv_t, use)
    seen0 = np.all(np.isfinite(uv0), axis=1)
    Pi0, _ = affine.projection_matrix(points, uv0, seen0)
    _, _, Xi0 = affine.camera_vectors(Pi0)
    ev.GetInputPort("projection").FixValue(ctx, affine.pi_to_vector(Pi_t, o_t))
    ev.GetInputPort("projection_valid").FixValue(ctx, [1.0])
    ev.GetInputPort("tangent_plane").FixValue(ctx, np.r_[Xi0, affine.tangent_vector(Pi0, tangent0)])
    ev.GetInputPort("tangent_plane_valid").FixValue(ctx, [1.0])
    ev.GetInputPort("light_uv").FixValue(ctx, np.nan_to_num(uv_t, nan=-1.0).ravel())
    ev.GetInputPort("light_valid").FixValue(ctx, valid_t.astype(float))
    ev.GetInputPort("rejected_lights").FixValue(ctx, np.zeros(5) if rejected is None else rejected.astype(float))
    ev.GetInputPort("affine_frame").FixValue(ctx, AffineFrameValue(affine.AffineFrame(points, np.ones(3), 2)))
    ev.GetInputPort("initial_view").FixValue(ctx, InitialView(uv0, np.asarray(tangent0, float)))
    return ev, ctx, Pi_t, Xi0, affine.tangent_vector(Pi0, tangent0)


def test_c_evaluator_fits_both_views_to_the_common_lights(scene):
    X, offset, R0, points = scene
    rho = np.deg2rad(20.0)
    tangent0 = np.array([np.cos(-rho + 0.05), np.sin(-rho + 0.05)])  # not quite the goal
    Rz = _rot("z", rho)
    uv0 = _project(X, R0, offset)
    uv_t = _project(X, Rz @ R0, Rz @ offset)
    valid = np.ones(5, bool)
    # Every light in both views: the estimator's Π(t) and the supervisor's plane, as before.
    ev, ctx, Pi_t, Xi0, Q = _evaluator(points, uv0, tangent0, uv_t, valid)
    assert np.allclose(ev.GetOutputPort("control_vector").Eval(ctx), affine.signed_residuals(Pi_t, Xi0, Q))
    # Light 3 lost now: both Π on the other four.
    valid[3] = False
    ev, ctx, Pi_t, Xi0, Q = _evaluator(points, uv0, tangent0, uv_t, valid)
    y = ev.GetOutputPort("control_vector").Eval(ctx)
    assert np.allclose(y, affine.common_signed_residuals(points, uv0, tangent0, np.where(valid[:, None], uv_t, np.nan)))
    assert not np.allclose(y, affine.signed_residuals(Pi_t, Xi0, Q), atol=1e-6)
    # A light the estimator rejected is not used either.
    rejected = np.zeros(5, bool)
    rejected[1] = True
    ev, ctx, *_ = _evaluator(points, uv0, tangent0, uv_t, np.ones(5, bool), rejected)
    keep = ~rejected
    assert np.allclose(
        ev.GetOutputPort("control_vector").Eval(ctx),
        affine.common_signed_residuals(points, uv0, tangent0, np.where(keep[:, None], uv_t, np.nan)),
    )


def test_a_merged_pair_is_one_more_common_point(scene):
    """Three lights common to both views and two merged into one blob now: the blob's centroid
    (the image of their midpoint for equal discs) and the same blend of their t0 images are a
    fourth common point, so C is defined, and zero at the view turned about the optical axis."""
    X, offset, R0, points = scene
    rho = np.deg2rad(20.0)
    Rz = _rot("z", rho)
    uv0 = _project(X, R0, offset)
    uv_t = _project(X, Rz @ R0, Rz @ offset)
    tangent0 = np.array([np.cos(-rho), np.sin(-rho)])
    valid = np.array([False, True, True, True, False])
    pairs, t = np.array([[0, 4]]), np.array([0.5])
    blob = affine.merged_points(uv_t, pairs, t)
    Pi_t, o_t = affine.projection_matrix_merged(points, uv_t, valid, pairs, blob, t)
    Pi0, _ = affine.projection_matrix(points, uv0)
    _, _, Xi0 = affine.camera_vectors(Pi0)

    def evaluate(with_pairs: bool, tangent: np.ndarray = tangent0) -> np.ndarray:
        ev = CEvaluator("signed", n_lights=5)
        ctx = ev.CreateDefaultContext()
        ev.GetInputPort("projection").FixValue(ctx, affine.pi_to_vector(Pi_t, o_t))
        ev.GetInputPort("projection_valid").FixValue(ctx, [1.0])
        ev.GetInputPort("tangent_plane").FixValue(ctx, np.r_[Xi0, affine.tangent_vector(Pi0, tangent)])
        ev.GetInputPort("tangent_plane_valid").FixValue(ctx, [1.0])
        ev.GetInputPort("light_uv").FixValue(ctx, uv_t.ravel())
        ev.GetInputPort("light_valid").FixValue(ctx, valid.astype(float))
        ev.GetInputPort("rejected_lights").FixValue(ctx, np.zeros(5))
        ev.GetInputPort("affine_frame").FixValue(ctx, AffineFrameValue(affine.AffineFrame(points, np.ones(3), 2)))
        ev.GetInputPort("initial_view").FixValue(ctx, InitialView(uv0, tangent))
        if with_pairs:
            for name, value in zip(
                ("light_partner", "light_pair_uv", "light_pair_weight"), pair_ports(5, pairs, blob, t), strict=True
            ):
                ev.GetInputPort(name).FixValue(ctx, value)
        return ev.GetOutputPort("control_vector").Eval(ctx)

    assert np.all(np.isnan(evaluate(False)))  # three common lights: undefined
    assert np.allclose(evaluate(True), 0.0, atol=1e-9)
    # Off the goal the pair's C is the five lights' C to first order, not zero.
    tilted = np.array([np.cos(-rho + 0.05), np.sin(-rho + 0.05)])
    y = evaluate(True, tilted)
    assert np.all(np.isfinite(y)) and np.hypot(*y) > 1e-3
    assert np.allclose(y, affine.common_signed_residuals(points, uv0, tilted, uv_t), rtol=0.05, atol=1e-4)
