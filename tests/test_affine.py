"""Tests of tanview_drake.core.affine against an analytic (scaled) orthographic camera.

Camera model: image = s * E * Rot * P + o, with E = [[1,0,0],[0,1,0]] (rows: image u, v; the
camera looks along +z of its own frame). In the object frame the camera's row axis is Rot^T e1,
its column axis Rot^T e2 and its viewing direction Rot^T e3.
"""

import numpy as np
import pytest

from tanview_drake.core import affine
from tanview_drake.core.affine import (
    AffineFrame,
    DegenerateFrameError,
    c_functions,
    camera_vectors,
    factorize,
    image_procrustes,
    pi_to_vector,
    projection_matrix,
    signed_residuals,
    tangent_vector,
    vector_to_pi,
)

E = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def rot(axis, angle):
    """Rotation matrix about ``axis`` by ``angle`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def camera(Rot, scale=2.0, offset=(320.0, 240.0)):
    """Scaled orthographic projection of object points for object rotation Rot: (Pi, o)."""
    return scale * E @ Rot, np.asarray(offset, dtype=float)


def project(P, Pi, o):
    return P @ Pi.T + o


def random_points(rng, n=7, spread=(1.0, 0.8, 0.6)):
    """n random non-coplanar 3-D points."""
    return rng.normal(size=(n, 3)) * np.asarray(spread)


def sweep(rng, P, n_frames=30, amplitude=np.pi / 9, axis=(0, 1, 0), scale=300.0, noise=0.05, base=None):
    """Tracks F x n x 2 of a rotation about one axis (Step 2a), with pixel noise."""
    base = np.eye(3) if base is None else base
    out = []
    for a in np.linspace(-amplitude, amplitude, n_frames):
        Pi, o = camera(rot(axis, a) @ base, scale=scale, offset=(320.0 + 3 * a, 240.0 - 2 * a))
        out.append(project(P, Pi, o))
    tracks = np.array(out)
    return tracks + noise * rng.normal(size=tracks.shape)


def drop(rng, tracks, frac=0.2, keep_complete=True):
    """NaN out ~frac of the entries; every frame keeps >= 5 lights."""
    tracks = tracks.copy()
    F, n, _ = tracks.shape
    for f in range(F):
        if keep_complete and f % 10 == 0:
            continue
        k = rng.binomial(n, frac)
        k = min(k, n - 5) if keep_complete else max(1, min(k, n - 5))
        tracks[f, rng.choice(n, size=k, replace=False)] = np.nan
    return tracks


def affine_fit_residual(P, A):
    """RMS residual of the best A ~ P M + c, relative to the spread of A."""
    Ph = np.concatenate([P, np.ones((len(P), 1))], axis=1)
    X, *_ = np.linalg.lstsq(Ph, A, rcond=None)
    return np.sqrt(np.mean((Ph @ X - A) ** 2)) / np.sqrt(np.mean((A - A.mean(0)) ** 2))


# -- Definition 1 -------------------------------------------------------------------------------


def test_camera_vectors_definition1():
    rng = np.random.default_rng(1)
    Pi = rng.normal(size=(2, 3))
    R, C, Xi = camera_vectors(Pi)
    np.testing.assert_allclose(Pi @ Xi, 0, atol=1e-13)
    np.testing.assert_allclose(Pi @ R, [1, 0], atol=1e-13)
    np.testing.assert_allclose(Pi @ C, [0, 1], atol=1e-13)
    # R is parallel to the image rows: moving along R moves the image point along u only.
    Pi_o, _ = camera(rot([1, 2, 3], 0.4), scale=250.0)
    R, C, Xi = camera_vectors(Pi_o)
    np.testing.assert_allclose(Pi_o @ R, [1, 0], atol=1e-13)
    np.testing.assert_allclose(Pi_o @ C, [0, 1], atol=1e-13)
    np.testing.assert_allclose(Pi_o @ Xi, 0, atol=1e-13)
    # For an orthographic camera Xi is the true viewing direction Rot^T e3.
    Xi_true = rot([1, 2, 3], 0.4).T @ [0, 0, 1]
    np.testing.assert_allclose(Xi / np.linalg.norm(Xi), Xi_true, atol=1e-12)


def test_pi_vector_roundtrip():
    Pi = np.arange(6.0).reshape(2, 3)
    o = np.array([7.0, 8.0])
    v = pi_to_vector(Pi, o)
    assert v.shape == (8,)
    np.testing.assert_array_equal(v, [0, 1, 2, 3, 4, 5, 7, 8])
    Pi2, o2 = vector_to_pi(v)
    np.testing.assert_array_equal(Pi2, Pi)
    np.testing.assert_array_equal(o2, o)


# -- projection_matrix --------------------------------------------------------------------------


def test_projection_matrix_recovers_pi_with_missing_rows():
    rng = np.random.default_rng(2)
    P = random_points(rng)
    Pi, o = camera(rot([0.3, 1, 0.2], 0.5), scale=310.0)
    uv = project(P, Pi, o)
    uv[2] = np.nan
    valid = np.ones(len(P), bool)
    valid[4] = False
    uv[4] = 1e6  # masked out, so its value must not matter
    Pi_e, o_e = projection_matrix(P, uv, valid)
    np.testing.assert_allclose(Pi_e, Pi, atol=1e-9)
    np.testing.assert_allclose(o_e, o, atol=1e-7)


def test_projection_matrix_three_lights_raises():
    rng = np.random.default_rng(3)
    P = random_points(rng, n=6)
    Pi, o = camera(np.eye(3))
    uv = project(P, Pi, o)
    uv[:3] = np.nan
    with pytest.raises(DegenerateFrameError, match=">= 4"):
        projection_matrix(P, uv)


def test_projection_matrix_coplanar_raises():
    rng = np.random.default_rng(4)
    P = random_points(rng, n=6)
    P[:, 2] = 0.5
    Pi, o = camera(np.eye(3))
    with pytest.raises(DegenerateFrameError, match="coplanar"):
        projection_matrix(P, project(P, Pi, o))


# -- factorize (Step 2) -------------------------------------------------------------------------


@pytest.mark.parametrize("keep_complete", [True, False])
def test_factorize_with_missing_entries(keep_complete):
    rng = np.random.default_rng(5)
    P = random_points(rng, n=8)
    noise = 0.05
    tracks = sweep(rng, P, noise=noise, base=rot([1, 0.2, 0.1], 0.3))
    tracks = drop(rng, tracks, frac=0.2, keep_complete=keep_complete)
    missing = np.isnan(tracks[..., 0]).mean()
    assert 0.1 < missing < 0.3
    if not keep_complete:
        assert not np.any(np.all(np.isfinite(tracks[..., 0]), axis=1))

    frame = factorize(tracks)
    assert isinstance(frame, AffineFrame)
    A = frame.points
    assert A.shape == (8, 3)
    np.testing.assert_allclose(A.mean(axis=0), 0, atol=1e-9)
    assert frame.n_frames_used == len(tracks)
    assert np.all(np.diff(frame.singular_values) <= 0)
    assert frame.sigma_ratio_43 < 0.01
    # Affine reconstruction (Property 2): A is the true geometry up to an affine map.
    assert affine_fit_residual(P, A) < 1e-3
    # Re-projection error over the observed entries is at the noise level.
    errs = []
    for uv in tracks:
        Pi, o = projection_matrix(A, uv)
        ok = np.isfinite(uv[:, 0])
        errs.append(project(A, Pi, o)[ok] - uv[ok])
    rms = np.sqrt(np.mean(np.concatenate(errs) ** 2))
    assert rms < 2 * noise


def test_factorize_noise_free_complete_is_exact():
    rng = np.random.default_rng(6)
    P = random_points(rng, n=5)
    tracks = sweep(rng, P, n_frames=6, noise=0.0)
    frame = factorize(tracks)
    assert affine_fit_residual(P, frame.points) < 1e-10
    # With missing entries and no noise ALS must also be (nearly) exact.
    tracks[1, 0] = tracks[3, 2] = tracks[4, 4] = np.nan
    frame = factorize(tracks)
    assert affine_fit_residual(P, frame.points) < 1e-8


def test_factorize_coplanar_raises():
    rng = np.random.default_rng(7)
    P = random_points(rng, n=6)
    P = P - np.outer(P @ [0.2, 0.3, 0.93], [0.2, 0.3, 0.93]) / (0.2**2 + 0.3**2 + 0.93**2)
    with pytest.raises(DegenerateFrameError, match="coplanar"):
        factorize(sweep(rng, P, noise=0.0))
    # With noise the rank-2 data fails one of the two tests, both messages name coplanarity.
    with pytest.raises(DegenerateFrameError, match="coplanar"):
        factorize(sweep(rng, P, noise=0.3))


def test_factorize_no_motion_raises():
    rng = np.random.default_rng(8)
    P = random_points(rng, n=6)
    tracks = sweep(rng, P, amplitude=0.0, noise=0.0)
    with pytest.raises(DegenerateFrameError, match="sweep too small"):
        factorize(tracks)
    # Rotating about the viewing direction only rotates the image: still rank 2.
    with pytest.raises(DegenerateFrameError, match="sweep too small"):
        factorize(sweep(rng, P, axis=(0, 0, 1), noise=0.0))


def test_factorize_too_few_lights_or_frames_raises():
    rng = np.random.default_rng(9)
    P = random_points(rng, n=6)
    tracks = sweep(rng, P)
    with pytest.raises(DegenerateFrameError, match="at least 4"):
        factorize(tracks[:, :3])
    t = tracks.copy()
    t[1:, :3] = np.nan  # only frame 0 sees >= 4 lights
    with pytest.raises(DegenerateFrameError, match="2 frames"):
        factorize(t)


def test_factorize_not_rank3_raises():
    rng = np.random.default_rng(10)
    P = random_points(rng, n=7)
    # Light identities shuffled by the tracker half-way through the sweep.
    tracks = sweep(rng, P, noise=0.05)
    tracks[15:] = tracks[15:, [1, 4, 3, 6, 0, 5, 2]]
    with pytest.raises(DegenerateFrameError, match="not rank 3"):
        factorize(tracks)
    # Strong perspective: object depth comparable to its distance from the camera.
    out = []
    for a in np.linspace(-0.35, 0.35, 30):
        X = P @ rot([0, 1, 0], a).T
        out.append(300.0 * X[:, :2] * 1.5 / (1.5 + X[:, 2:3]) + 320.0)
    with pytest.raises(DegenerateFrameError, match="perspective"):
        factorize(np.array(out))


# -- Theorem 1 ----------------------------------------------------------------------------------


class Scene:
    """True-frame geometry: initial object rotation Rot0, contour tangent [u v] at t = 0.

    The tangent plane is T = span(Xi(0), Q) = Rot0^T span(e3, (u, v, 0)). The object rotation
    Rot(t) = (Rot0^T Rz(theta) X)^T, theta = atan2(v, u), maps the camera frame's e1, e3 into T
    whenever X preserves span(e1, e3) (X = Ry(phi): the turntable motion); X = Rx(eps) keeps only
    the row axis in T; X = Rz(eps) keeps only the viewing direction in T.
    """

    def __init__(self, seed=11, scale=2.0, tangent_angle=0.5, n=7):
        rng = np.random.default_rng(seed)
        self.P = random_points(rng, n=n)
        self.rng = rng
        self.scale = scale
        self.Rot0 = rot(rng.normal(size=3), 0.7)
        self.uv_tan = 3.0 * np.array([np.cos(tangent_angle), np.sin(tangent_angle)])
        self.theta = tangent_angle

    def rotation(self, X):
        return (self.Rot0.T @ rot([0, 0, 1], self.theta) @ X).T

    def images(self, Rot_t, points=None):
        Pi0, o0 = camera(self.Rot0, self.scale)
        Pit, ot = camera(Rot_t, self.scale, offset=(300.0, 200.0))
        return project(self.P, Pi0, o0), project(self.P, Pit, ot)

    def evaluate(self, X, points=None):
        """(C1, C2), (s1, s2) computed from images only, in the frame of ``points``."""
        pts = self.P if points is None else points
        uv0, uvt = self.images(self.rotation(X))
        Pi0, _ = projection_matrix(pts, uv0)
        Pit, _ = projection_matrix(pts, uvt)
        _, _, Xi0 = camera_vectors(Pi0)
        Q = tangent_vector(Pi0, self.uv_tan)
        return np.array(c_functions(Pit, Xi0, Q)), np.array(signed_residuals(Pit, Xi0, Q))


def test_theorem1_zero_at_goal():
    sc = Scene()
    for phi in (0.0, 0.3, -1.1, 2.5):
        C, s = sc.evaluate(rot([0, 1, 0], phi))
        assert np.all(np.abs(C) <= 1e-12), (phi, C)
        assert np.all(np.abs(s) <= 1e-10), (phi, s)
        np.testing.assert_array_equal(C, s * s)


def test_theorem1_generic_nonzero_and_partial_zeros():
    sc = Scene()
    C, s = sc.evaluate(rot([1, 2, 3], 0.4))
    assert np.all(C > 1e-4), C
    np.testing.assert_array_equal(C, s * s)
    # Only the row axis in T: C1 = 0, C2 != 0.
    C, s = sc.evaluate(rot([1, 0, 0], 0.2))
    assert C[0] <= 1e-12 and C[1] > 1e-4, C
    # Only the viewing direction in T: C2 = 0, C1 != 0.
    C, s = sc.evaluate(rot([0, 0, 1], 0.2))
    assert C[1] <= 1e-12 and C[0] > 1e-4, C


def test_c_equals_s_squared_everywhere():
    sc = Scene(seed=12)
    rng = np.random.default_rng(0)
    for _ in range(20):
        C, s = sc.evaluate(rot(rng.normal(size=3), rng.uniform(-1.5, 1.5)))
        np.testing.assert_array_equal(C, s * s)
        assert np.all((C >= 0) & (C <= 1))


def test_signed_residual_regular_root():
    sc = Scene(seed=13)
    # Error about the viewing axis drives only C1 / s1; about the row axis only C2 / s2.
    for idx, axis in ((0, [0, 0, 1]), (1, [1, 0, 0])):
        e = 1e-3
        (C_a, s_a), (C_b, s_b), (_, s_m) = (
            sc.evaluate(rot(axis, e)),
            sc.evaluate(rot(axis, 2 * e)),
            sc.evaluate(rot(axis, -e)),
        )
        assert s_a[idx] * s_m[idx] < 0, "s must change sign across the zero set"
        assert s_b[idx] / s_a[idx] == pytest.approx(2.0, rel=1e-2)  # linear
        assert C_b[idx] / C_a[idx] == pytest.approx(4.0, rel=2e-2)  # quadratic
        assert s_m[idx] == pytest.approx(-s_a[idx], rel=1e-2)


def test_invariant_to_rigid_change_of_frame():
    sc = Scene(seed=14)
    Rm = rot([0.3, -1, 2], 1.2)
    pts = sc.P @ Rm.T + np.array([1.0, -2.0, 0.5])
    for X in (rot([1, 2, 3], 0.4), rot([1, 0, 0], 0.2), rot([0, 1, 0], 0.7)):
        C, s = sc.evaluate(X)
        C2, s2 = sc.evaluate(X, points=pts)
        np.testing.assert_allclose(C2, C, atol=1e-9)
        np.testing.assert_allclose(s2, s, atol=1e-9)
    # A uniform scale k of the frame scales R, C by k but Xi by k^2: C1 is unchanged, C2 is not
    # (its zero set is).
    C, _ = sc.evaluate(rot([1, 2, 3], 0.4))
    C3, _ = sc.evaluate(rot([1, 2, 3], 0.4), points=3.7 * pts)
    assert C3[0] == pytest.approx(C[0], rel=1e-9)
    assert abs(C3[1] - C[1]) > 1e-3 * C[1]


def test_affine_change_of_frame_keeps_goal_and_c2_zero_set():
    """A general 3x3 change of frame keeps the joint zero (Theorem 1) and the zero set of C2.

    It does NOT keep C values, nor the zero set of C1 alone: R(t) = pinv(Pi)[:, 0] is only
    defined up to a multiple of Xi(t) by the image, and the pseudo-inverse picks the multiple
    with the frame's own (non-invariant) inner product.
    """
    sc = Scene(seed=15)
    M = np.array([[1.3, 0.4, -0.2], [0.1, 0.7, 0.5], [-0.3, 0.2, 1.6]])
    pts = sc.P @ M.T + 0.3
    C, _ = sc.evaluate(rot([0, 1, 0], 0.9), points=pts)  # goal
    assert np.all(C <= 1e-12), C
    C, _ = sc.evaluate(rot([0, 0, 1], 0.2), points=pts)  # only Xi(t) in T
    assert C[1] <= 1e-12 and C[0] > 1e-4, C
    C_true, _ = sc.evaluate(rot([1, 0, 0], 0.2))  # only R(t) in T (true frame)
    C_aff, _ = sc.evaluate(rot([1, 0, 0], 0.2), points=pts)
    assert C_true[0] <= 1e-12
    assert C_aff[0] > 1e-6 and C_aff[1] > 1e-6  # frame-dependent C1 zero set


def test_goal_in_factorized_frame():
    """End to end: Step 2 sweep -> affine frame -> Theorem 1 at the goal and off it."""
    sc = Scene(seed=19, n=6)
    rng = np.random.default_rng(19)
    tracks = drop(rng, sweep(rng, sc.P, noise=0.0, base=sc.Rot0), frac=0.2)
    A = factorize(tracks).points
    C, s = sc.evaluate(rot([0, 1, 0], 0.6), points=A)
    assert np.all(C <= 1e-12), C
    C, s = sc.evaluate(rot([1, 2, 3], 0.3), points=A)
    assert np.all(C > 1e-4), C


def test_c_functions_undefined_cases_return_nan():
    sc = Scene(seed=16)
    Pi0, _ = camera(sc.Rot0, sc.scale)
    _, _, Xi0 = camera_vectors(Pi0)
    Q = tangent_vector(Pi0, sc.uv_tan)
    # Both R(t) and C(t) in T (T is the image plane at t): rank 2, null vector not unique.
    Pit, _ = camera(sc.rotation(rot([1, 0, 0], np.pi / 2)), sc.scale)
    C = c_functions(Pit, Xi0, Q)
    s = signed_residuals(Pit, Xi0, Q)
    assert np.isnan(C[0]) and np.isnan(s[0])
    assert C[1] == pytest.approx(1.0)  # Xi(t) is normal to T: C2 is defined (= 1)
    # Zero tangent: null vector (0, 0, 0, 1), kappa^2 + lambda^2 = 0.
    C = c_functions(Pit, Xi0, np.zeros(3))
    assert np.all(np.isnan(C))
    Pi_g, _ = camera(rot([1, 2, 3], 0.4), sc.scale)
    assert np.all(np.isnan(c_functions(Pi_g, Xi0, np.zeros(3))))
    # Xi(0) parallel to Q: T is not a plane.
    assert np.all(np.isnan(c_functions(Pi_g, Xi0, 2.0 * Xi0)))
    # Degenerate projection matrix.
    assert np.all(np.isnan(c_functions(np.zeros((2, 3)), Xi0, Q)))
    assert np.all(np.isnan(signed_residuals(np.full((2, 3), np.nan), Xi0, Q)))


def test_c_values_scale_with_pi_but_zero_sets_do_not():
    """Documented property of Eq. (3) without normalisation: |Xi| ~ |Pi|^-2 while |C| ~ |Pi|^-1."""
    sc = Scene(seed=17)
    X = rot([1, 2, 3], 0.4)
    Pi0, _ = camera(sc.Rot0, sc.scale)
    Pit, _ = camera(sc.rotation(X), sc.scale)
    _, _, Xi0 = camera_vectors(Pi0)
    Q = tangent_vector(Pi0, sc.uv_tan)
    C_a = c_functions(Pit, Xi0, Q)
    C_b = c_functions(10.0 * Pit, Xi0, Q)
    assert C_b[0] == pytest.approx(C_a[0], rel=1e-9)  # R, C scale together: C1 unchanged
    assert C_b[1] < 0.05 * C_a[1]  # Xi shrinks faster than C: C2 shrinks


# -- Step 8 -------------------------------------------------------------------------------------


def test_image_procrustes():
    rng = np.random.default_rng(18)
    a = rng.uniform(0, 640, size=(6, 2))
    ang = 0.37
    Rm = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    t = np.array([12.5, -40.0])
    b = a @ Rm.T + t
    b[2] = np.nan
    angle, trans, rms = image_procrustes(a, b)
    assert angle == pytest.approx(ang, abs=1e-12)
    np.testing.assert_allclose(trans, t, atol=1e-9)
    assert rms < 1e-9
    # A non-rigid change leaves a residual.
    b2 = a @ (Rm @ np.diag([1.1, 0.9])).T + t
    _, _, rms2 = image_procrustes(a, b2)
    assert rms2 > 1.0
    with pytest.raises(ValueError):
        image_procrustes(a, b, valid=np.array([1, 0, 0, 0, 0, 0], bool))


def test_the_direct_svd_gives_numpys_own_numbers():
    """affine._svd calls np.linalg.svd's gufunc without its wrapper (Theorem 1 at every frame): the
    same LAPACK call, so the same bits, for the shapes Theorem 1 uses and for a rank-deficient one."""
    rng = np.random.default_rng(5)
    for shape in ((2, 3), (3, 4), (3, 4), (4, 3)):
        for full in (False, True):
            a = rng.normal(size=shape) * 10.0 ** rng.uniform(-4, 4)
            if shape == (4, 3):
                a[1] = 2.0 * a[0]
            for mine, numpys in zip(affine._svd(a, full), np.linalg.svd(a, full_matrices=full), strict=True):
                assert mine.shape == numpys.shape
                assert np.array_equal(mine, numpys)
