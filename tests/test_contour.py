"""Tests for tanview_drake.vision.contour on synthetic ellipses and polygons."""

import cv2
import numpy as np
import pytest

from tanview_drake.vision.contour import (
    _signed_area,
    arc_window,
    extreme_point_along,
    fit_tangent,
    iso_lines,
    object_contour,
    point_with_tangent_angle,
    signed_distance,
    silhouette_mask,
    snap_to_contour,
    tangent_angle_crossings,
    uppermost_point,
)

H, W = 480, 640
C0 = (320.37, 240.61)
A, B = 120.0, 70.0


# ------------------------------------------------------------------ helpers
def _grid(ss):
    off = (np.arange(ss) + 0.5) / ss - 0.5
    xs = (np.arange(W)[:, None] + off).ravel()
    ys = (np.arange(H)[:, None] + off).ravel()
    return np.meshgrid(xs, ys)


def _rho2(X, Y, c, a, b, phi):
    dx, dy = X - c[0], Y - c[1]
    u = dx * np.cos(phi) + dy * np.sin(phi)
    v = -dx * np.sin(phi) + dy * np.cos(phi)
    return (u / a) ** 2 + (v / b) ** 2


def ellipse_mask(c=C0, a=A, b=B, phi=0.0, ss=8, hard=False):
    """Anti-aliased (box filter of ss x ss samples) or hard (pixel centre) mask.

    Only pixels near the boundary are supersampled (the others are fully in
    or out), which keeps this fast."""
    X, Y = _grid(1)
    r2 = _rho2(X, Y, c, a, b, phi)
    cov = (r2 <= 1.0).astype(np.float64)
    if not hard:
        band = np.abs(np.sqrt(r2) - 1.0) < 2.0 / min(a, b)
        iy, ix = np.nonzero(band)
        off = (np.arange(ss) + 0.5) / ss - 0.5
        ox, oy = np.meshgrid(off, off)
        xs = ix[:, None] + ox.ravel()[None, :]
        ys = iy[:, None] + oy.ravel()[None, :]
        cov[iy, ix] = (_rho2(xs, ys, c, a, b, phi) <= 1.0).mean(axis=1)
    return np.round(cov * 255).astype(np.uint8)


def ell_point(t, c=C0, a=A, b=B, phi=0.0):
    R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    return np.asarray(c) + R @ [a * np.cos(t), b * np.sin(t)]


def ell_tangent_deg(t, a=A, b=B, phi=0.0):
    R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    d = R @ [-a * np.sin(t), b * np.cos(t)]
    ang = np.degrees(np.arctan2(d[1], d[0]))
    return (ang + 90.0) % 180.0 - 90.0


def ell_param_of(p, c=C0, a=A, b=B, phi=0.0):
    """Parameter of the ellipse point nearest to p."""
    R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    q = R.T @ (np.asarray(p) - c)
    ts = np.linspace(0, 2 * np.pi, 3600, endpoint=False)
    t = ts[np.argmin((a * np.cos(ts) - q[0]) ** 2 + (b * np.sin(ts) - q[1]) ** 2)]
    for _ in range(30):
        x, y, dx, dy = a * np.cos(t), b * np.sin(t), -a * np.sin(t), b * np.cos(t)
        g = (x - q[0]) * dx + (y - q[1]) * dy
        h = dx * dx + dy * dy - (x - q[0]) * x - (y - q[1]) * y
        t -= g / h
    return t


def ell_curvature(t, a=A, b=B):
    return a * b / (a * a * np.sin(t) ** 2 + b * b * np.cos(t) ** 2) ** 1.5


def angle_err(a1, a2):
    return abs((a1 - a2 + 90.0) % 180.0 - 90.0)


@pytest.fixture(scope="module")
def aa_contours():
    return {phi: object_contour(ellipse_mask(phi=phi)) for phi in (0.0, 0.3)}


# ------------------------------------------------------------------ contour
def test_contour_orientation_and_spacing(aa_contours):
    c = aa_contours[0.0]
    assert _signed_area(c) > 0
    assert abs(_signed_area(c) - np.pi * A * B) / (np.pi * A * B) < 2e-3
    seg = np.hypot(*np.diff(np.vstack([c, c[:1]]), axis=0).T)
    assert np.allclose(seg, 0.5, atol=0.05)
    t = np.array([ell_param_of(p) for p in c[::50]])
    dist = np.hypot(*(np.array([ell_point(tt) for tt in t]) - c[::50]).T)
    assert dist.max() < 0.08


@pytest.mark.parametrize("phi", [0.0, 0.3])
def test_tangent_angle_antialiased(aa_contours, phi):
    c = aa_contours[phi]
    for t in np.linspace(0, 2 * np.pi, 13)[:-1] + 0.1:
        i, q = snap_to_contour(c, ell_point(t, phi=phi))
        f = fit_tangent(c, i, 15, at=q)
        tt = ell_param_of(f.point, phi=phi)
        assert angle_err(f.angle_deg, ell_tangent_deg(tt, phi=phi)) <= 0.2
        assert np.hypot(*(f.point - ell_point(tt, phi=phi))) < 0.1
        assert f.smooth
        assert -90.0 < f.angle_deg <= 90.0
        assert f.tangent[0] >= 0 and abs(np.hypot(*f.tangent) - 1) < 1e-12


@pytest.mark.parametrize("phi", [0.0, 0.3])
def test_curvature_at_axis_ends(aa_contours, phi):
    c = aa_contours[phi]
    for t in (0.0, np.pi / 2, np.pi, 3 * np.pi / 2):
        i, q = snap_to_contour(c, ell_point(t, phi=phi))
        k = fit_tangent(c, i, 15, at=q).curvature
        want = ell_curvature(t)  # a/b^2 at t=0, pi; b/a^2 at pi/2, 3pi/2
        assert k > 0
        assert abs(k / want - 1) < 0.05, (t, k, want)


def test_hard_mask_is_worse_but_bounded():
    """A binary (pixel-centre) mask: the staircase limits accuracy; with a
    longer window errors stay around a degree (documented limitation)."""
    c = object_contour(ellipse_mask(phi=0.3, hard=True))
    errs = []
    for t in np.linspace(0, 2 * np.pi, 13)[:-1] + 0.1:
        i, q = snap_to_contour(c, ell_point(t, phi=0.3))
        f = fit_tangent(c, i, 25, at=q)
        errs.append(angle_err(f.angle_deg, ell_tangent_deg(ell_param_of(f.point, phi=0.3), phi=0.3)))
    assert max(errs) < 1.5
    for t in (0.0, np.pi):
        i, q = snap_to_contour(c, ell_point(t, phi=0.3))
        k = fit_tangent(c, i, 25, at=q).curvature
        assert abs(k / ell_curvature(t) - 1) < 0.2


def test_snap_to_contour(aa_contours):
    c = aa_contours[0.0]
    p = np.array([C0[0] + 30.0, C0[1] - B - 7.0])  # above the top
    i, q = snap_to_contour(c, p)
    d = np.hypot(*(c - p).T)
    assert i == int(np.argmin(d)) or abs(d[i] - d.min()) < 0.3
    assert np.hypot(*(q - p)) <= d.min() + 1e-9
    assert np.hypot(*(q - c[i])) <= 0.5
    assert np.hypot(*(q - ell_point(ell_param_of(q)))) < 0.08


def test_uppermost_and_extreme_points(aa_contours):
    for phi in (0.0, 0.3):
        c = aa_contours[phi]
        ts = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
        P = np.array([ell_point(t, phi=phi) for t in ts])
        i, p = uppermost_point(c)
        top = P[np.argmin(P[:, 1])]
        assert abs(p[1] - top[1]) < 0.05 and abs(p[0] - top[0]) < 1.0
        assert abs(fit_tangent(c, i, at=p).angle_deg) < 0.2
        u = np.array([1.0, 2.0]) / np.sqrt(5)
        j, q = extreme_point_along(c, u)
        assert abs(q @ u - (P @ u).max()) < 0.05


def test_point_with_tangent_angle(aa_contours):
    c = aa_contours[0.3]
    i, f = point_with_tangent_angle(c, 0.0, return_fit=True)
    _, top = uppermost_point(c)
    assert np.hypot(*(f.point - top)) < 1.0  # the top, not the bottom
    assert point_with_tangent_angle(c, 0.0) == i
    for ang in (30.0, -45.0, 89.0):
        i, f = point_with_tangent_angle(c, ang, return_fit=True)
        assert f.smooth and angle_err(f.angle_deg, ang) < 0.05
        assert angle_err(ell_tangent_deg(ell_param_of(f.point, phi=0.3), phi=0.3), ang) < 0.2
        # of the two (antipodal) points with this tangent it is the upper one
        assert f.point[1] < C0[1]


def _polygon_mask(pts, ss=8):
    big = np.zeros((H * ss, W * ss), np.uint8)
    P = np.round((np.asarray(pts) + 0.5) * ss - 0.5).astype(np.int32)
    cv2.fillPoly(big, [P], 255)
    return cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA)


@pytest.mark.parametrize("nside", [4, 6])
def test_polygon_corner_not_smooth(nside):
    ang = np.linspace(0, 2 * np.pi, nside + 1)[:-1] + 0.2
    pts = np.column_stack([320 + 120 * np.cos(ang), 240 + 120 * np.sin(ang)])
    c = object_contour(_polygon_mask(pts))
    for k in range(nside):
        i, _ = snap_to_contour(c, pts[k])
        assert not fit_tangent(c, i, 15).smooth
        mid = 0.5 * (pts[k] + pts[(k + 1) % nside])
        j, q = snap_to_contour(c, mid)
        f = fit_tangent(c, j, 15, at=q)
        assert f.smooth
        edge = pts[(k + 1) % nside] - pts[k]
        assert angle_err(f.angle_deg, np.degrees(np.arctan2(edge[1], edge[0]))) < 0.1
    # and the tangent-angle search refuses the corners
    i = point_with_tangent_angle(c, np.degrees(ang[0] + np.pi / 2 + np.pi / nside))
    assert i is None or fit_tangent(c, i).smooth


def test_iso_lines_and_empty():
    f = np.zeros((5, 5))
    f[2, 2] = 1.0
    loops = iso_lines(f, 0.5)
    assert len(loops) == 1 and loops[0].shape == (4, 2)
    np.testing.assert_allclose(sorted(loops[0][:, 0]), [1.5, 2.0, 2.0, 2.5])
    assert object_contour(np.zeros((20, 20), np.uint8)).shape == (0, 2)


def test_iso_lines_interpolate_the_level_between_pixel_centres():
    """skimage's marching squares on a field linear across each cell edge (a cone, R - r):
    its vertices are on the circle r = R to the interpolation error (the crossing is exact
    along the edge where the field is linear in it, off by < R (1 - cos) elsewhere), and the
    iso-line closes even where it touches the padded border."""
    R, cx, cy = 23.3, 30.4, 31.7
    ys, xs = np.mgrid[0:64, 0:64].astype(float)
    f = R - np.hypot(xs - cx, ys - cy)
    (loop,) = iso_lines(f, 0.0)
    r = np.hypot(loop[:, 0] - cx, loop[:, 1] - cy)
    assert np.max(np.abs(r - R)) < 0.02
    assert abs(abs(_signed_area(loop)) - np.pi * R * R) / (np.pi * R * R) < 1e-3
    edge = np.zeros((10, 10))
    edge[:, :4] = 1.0  # touches three borders: closed along them
    (loop,) = iso_lines(edge, 0.5)
    assert np.isclose(abs(_signed_area(loop)), 3.5 * 10.0, atol=1.0)


def test_arc_window_keeps_traversal_order_and_never_wraps_onto_itself(aa_contours):
    c = aa_contours[0.0]
    N = len(c)
    idx, off = arc_window(c, 3, 10.0)  # crosses index 0
    assert idx[0] == (3 - len(idx) // 2) % N and np.all(np.diff(off) > 0)
    assert np.max(np.abs(off)) <= 10.0 and np.isclose(off[-1], 10.0, atol=0.5)
    assert idx[np.argmin(np.abs(off))] == 3
    idx, _ = arc_window(c, 0, 1e6)  # longer than the contour
    assert len(idx) == N and len(set(idx.tolist())) == N


def test_signed_distance_is_negative_inside(aa_contours):
    c = aa_contours[0.0]
    top = ell_point(-np.pi / 2)  # (x, y - b): y grows downwards
    for dy, sign in ((3.0, -1.0), (-3.0, 1.0)):
        d, foot, i = signed_distance(c, top + [0.0, dy])
        assert np.sign(d) == sign and abs(abs(d) - 3.0) < 0.1, d
        assert np.linalg.norm(foot - top) < 0.2 and np.linalg.norm(c[i] - foot) <= 0.5


def test_tangent_angle_crossings_on_an_ellipse(aa_contours):
    c = aa_contours[0.3]
    for ang in (0.0, 35.0, -70.0):
        pts = tangent_angle_crossings(c, ang, 15.0)
        assert len(pts) == 2, (ang, pts)
        for p in pts:
            t = ell_param_of(p, phi=0.3)
            assert angle_err(ell_tangent_deg(t, phi=0.3), ang) < 1.0
            assert np.linalg.norm(p - ell_point(t, phi=0.3)) < 0.3


# ------------------------------------------------------------------ segmentation
OBJ = (150, 90, 40)
ROD = (40, 60, 160)


def _scene(phi=0.3, ss=4):
    """Headlit shaded ellipse + a light on it + a light off it + a rod.

    Shading sqrt(1 - rho^2) (a diffuse body lit from the camera goes dark at
    its limb), box-filtered with ss x ss samples near the boundary."""
    X, Y = _grid(1)
    rho2 = _rho2(X, Y, C0, A, B, phi)
    shade = np.sqrt(np.clip(1 - rho2, 0, 1))
    band = np.abs(np.sqrt(rho2) - 1.0) < 3.0 / B
    iy, ix = np.nonzero(band)
    off = (np.arange(ss) + 0.5) / ss - 0.5
    ox, oy = np.meshgrid(off, off)
    r2s = _rho2(ix[:, None] + ox.ravel(), iy[:, None] + oy.ravel(), C0, A, B, phi)
    shade[iy, ix] = np.sqrt(np.clip(1 - r2s, 0, 1)).mean(axis=1)
    img = np.zeros((H, W, 4), np.uint8)
    img[..., 3] = 255
    for k in range(3):
        img[..., k] = np.round(OBJ[k] * shade)
    cv2.line(img, (40, 60), (300, 120), ROD + (255,), 3, cv2.LINE_AA)  # rod
    cv2.circle(img, (330, 250), 8, (255, 255, 255, 255), -1, cv2.LINE_AA)  # light on object
    cv2.circle(img, (560, 420), 8, (255, 255, 255, 255), -1, cv2.LINE_AA)  # light off object
    return img, rho2


@pytest.fixture(scope="module")
def scene():
    return _scene()


def test_silhouette_mask_keeps_only_object(scene):
    img, rho2 = scene
    m = silhouette_mask(img, OBJ, exclude_rgb=[ROD])
    assert m.dtype == np.uint8 and set(np.unique(m)) <= {0, 255}
    inside = rho2 <= 1.0
    core = cv2.erode(inside.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    outer = cv2.dilate(inside.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    assert (m[core] == 255).all()  # includes the hole under the light
    assert (m[~outer] == 0).all()  # no rod, no outside light
    assert m[60:121, 40:301].max() == 0  # the rod
    assert m[420, 560] == 0 and m[250, 330] == 255


def test_soft_silhouette_gives_subpixel_contour(scene):
    img, _ = scene
    soft = silhouette_mask(img, OBJ, soft=True)
    hard = silhouette_mask(img, OBJ)
    np.testing.assert_array_equal(soft >= 128, hard > 0)
    c = object_contour(soft)
    errs = []
    for t in np.linspace(0, 2 * np.pi, 9)[:-1] + 0.1:
        i, q = snap_to_contour(c, ell_point(t, phi=0.3))
        f = fit_tangent(c, i, 15, at=q)
        errs.append(angle_err(f.angle_deg, ell_tangent_deg(ell_param_of(f.point, phi=0.3), phi=0.3)))
    # the headlight makes the limb dark, so this is looser than for a clean mask
    assert max(errs) < 0.6
