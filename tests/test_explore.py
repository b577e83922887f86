"""Tangential exploration: the contour-curvature estimator on synthetic conics, the
rim-stationarity measures on a synthetic sphere, the apparent-curvature prediction against a
brute-force projection of an ellipsoid's silhouette, the affine triangulation of p, and a short
low-resolution `tanview explore` run plus bad contour points refused before anything runs."""

import json

import cv2
import numpy as np
import pytest

from tanview_drake.cli import main as cli
from tanview_drake.core import affine, ellipsoid
from tanview_drake.evaluation import ground_truth
from tanview_drake.experiments import explore
from tanview_drake.vision import contour
from tanview_drake.vision import contour_measures as measures
from tanview_drake.vision import contour_point as tangent

RGB = (0.45, 0.22, 0.07)


# ---------------------------------------------------------------------------------------------
# (a) curvature of synthetic conics
def ellipse_image(W, H, centre, a, b, rot_deg, supersample=1):
    """RGBA image of a filled ellipse in the object's colour on black: hard edges (pixel centre
    inside) or, with supersample > 1, area-averaged (anti-aliased) edges."""
    ss = supersample
    ys, xs = np.mgrid[0 : H * ss, 0 : W * ss].astype(float)
    xs, ys = (xs + 0.5) / ss - 0.5, (ys + 0.5) / ss - 0.5
    r = np.radians(rot_deg)
    dx, dy = xs - centre[0], ys - centre[1]
    u, v = np.cos(r) * dx + np.sin(r) * dy, -np.sin(r) * dx + np.cos(r) * dy
    inside = ((u / a) ** 2 + (v / b) ** 2 <= 1.0).astype(np.float32)
    if ss > 1:
        inside = cv2.resize(inside, (W, H), interpolation=cv2.INTER_AREA)
    img = np.zeros((H, W, 4), np.uint8)
    img[..., 3] = 255
    for k in range(3):
        img[..., k] = np.round(255 * RGB[k] * inside).astype(np.uint8)
    return img


def ellipse_point(centre, a, b, rot_deg, t):
    r = np.radians(rot_deg)
    x, y = a * np.cos(t), b * np.sin(t)
    return np.array([centre[0] + np.cos(r) * x - np.sin(r) * y, centre[1] + np.sin(r) * x + np.cos(r) * y])


def ellipse_curvature(a, b, t):
    return a * b / (a * a * np.sin(t) ** 2 + b * b * np.cos(t) ** 2) ** 1.5


@pytest.mark.parametrize(
    "a,b,supersample,tol",
    [(40, 30, 1, 0.03), (40, 30, 8, 0.03), (55, 35, 1, 0.03), (120, 70, 1, 0.03), (20, 15, 1, 0.06)],
)
def test_conic_curvature_on_synthetic_ellipses(a, b, supersample, tol):
    """The head's silhouette at 640x480 is about 40 x 35 px; the estimator (conic fit over ±45 px,
    lengthened on flat arcs) is within a few % at points all round; the short cubic window of
    contour.fit_tangent is not (its errors are reported for comparison, 5-30 %)."""
    W, H = int(2 * a + 60), int(2 * a + 60)  # a small canvas keeps the supersampled render cheap
    centre, rot = (W / 2 + 0.3, H / 2 + 0.7), 17.0
    img = ellipse_image(W, H, centre, a, b, rot, supersample)
    spec = tangent.TangentSpec(object_rgb=RGB, contour_sigma_px=3.0)
    _, c = tangent.object_silhouette(img, spec)
    errs, cubic = [], []
    for t in np.radians([0, 30, 60, 90, 135, 200, 270, 320]):
        p = ellipse_point(centre, a, b, rot, t)
        at = measures.contour_at(c, p, spec)
        errs.append(at.curvature / ellipse_curvature(a, b, t) - 1.0)
        i, foot = contour.snap_to_contour(c, p)
        cubic.append(contour.fit_tangent(c, i, 15.0, at=foot).curvature / ellipse_curvature(a, b, t) - 1.0)
        # the true ellipse point is on the measured contour (anti-aliased edges: the segmentation keeps
        # pixels down to ~7 % coverage, which moves the contour out by ~0.4 px)
        # and smoothing (sigma 3) pulls it in by sigma^2 / (2 R) where the radius R is small.
        tol_d = (0.25 if supersample == 1 else 0.5) + 4.5 * ellipse_curvature(a, b, t)
        assert abs(at.distance_px) < tol_d, (np.degrees(t), at.distance_px)
    assert np.max(np.abs(errs)) < tol, (np.round(errs, 4), np.round(cubic, 3))


def test_nearest_row_tangent_point_is_the_top_of_an_ellipse():
    centre, a, b, rot = (300.4, 250.2), 45.0, 32.0, 0.0
    img = ellipse_image(640, 480, centre, a, b, rot)
    _, c = tangent.object_silhouette(img, tangent.TangentSpec(object_rgb=RGB, contour_sigma_px=3.0))
    top = np.array([centre[0], centre[1] - b])
    p = measures.nearest_tangent_point(c, top + [6.0, 2.0], 0.0, 15.0, 45.0, gate_px=12.0)
    assert p is not None and np.linalg.norm(p - top) < 0.3, p
    bottom = np.array([centre[0], centre[1] + b])
    p = measures.nearest_tangent_point(c, bottom + [-5.0, 0.0], 0.0, 15.0, 45.0, gate_px=12.0)
    assert p is not None and np.linalg.norm(p - bottom) < 0.3, p
    assert measures.nearest_tangent_point(c, centre + np.array([a, 0.0]), 0.0, 15.0, 45.0, gate_px=12.0) is None


# ---------------------------------------------------------------------------------------------
# (b) rim stationarity on a synthetic sphere (perspective)
F, W, H = 800.0, 320, 240
CX, CY = (W - 1) / 2.0, (H - 1) / 2.0


def project(x):
    return np.array([F * x[0] / x[2] + CX, F * x[1] / x[2] + CY])


def sphere_image(C, r, ss=4):
    ys, xs = np.mgrid[0 : H * ss, 0 : W * ss].astype(float)
    xs, ys = (xs + 0.5) / ss - 0.5, (ys + 0.5) / ss - 0.5
    d = np.stack([(xs - CX) / F, (ys - CY) / F, np.ones_like(xs)], axis=-1)
    disc = ellipsoid.silhouette_discriminant([r, r, r], -np.asarray(C, float), d)
    # Soft (area coverage) mask: a binary one is off by up to half a pixel where the outline is
    # parallel to the rows or columns (its staircase has one step there).
    return cv2.resize((disc > 0).astype(np.float32), (W, H), interpolation=cv2.INTER_AREA)


def test_rim_measures_on_a_sphere():
    C, r = np.array([0.03, -0.02, 1.0]), 0.1  # sphere centre (camera frame), radius
    eye = np.zeros(3)
    d = np.linalg.norm(C - eye)
    w = (eye - C) / d
    e1 = np.cross(w, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(w, e1)
    c = contour.object_contour(sphere_image(C, r), sigma=2.0)
    for phi in np.radians([0.0, 70.0, 160.0, 250.0]):
        u = np.cos(phi) * e1 + np.sin(phi) * e2
        rim = C + r * ((r / d) * w + np.sqrt(1 - (r / d) ** 2) * u)  # (x - C).(x - eye) = 0
        n = (rim - C) / r
        assert ground_truth.sight_angle_deg(rim, n, eye) < 1e-6
        dist, _, _ = contour.signed_distance(c, project(rim))
        assert abs(dist) < 0.1, dist
        # 10 deg along the great circle towards the camera: off the rim, projecting inside.
        beta = np.radians(10.0)
        off_n = np.cos(beta) * n + np.sin(beta) * np.cross(np.cross(n, w), n) / np.linalg.norm(np.cross(n, w))
        off = C + r * off_n
        assert ground_truth.sight_angle_deg(off, off_n, eye) > 5.0
        dist_off, _, _ = contour.signed_distance(c, project(off))
        # the exact silhouette of the sphere: ray angles beyond asin(r / d) are outside it
        ang = np.arccos(np.dot(off - eye, C - eye) / (np.linalg.norm(off - eye) * d))
        assert ang < np.arcsin(r / d) and dist_off < -0.5, dist_off


def test_affine_triangulation_recovers_a_point():
    rng = np.random.default_rng(3)
    A = np.array([0.3, -0.7, 1.2])
    Pis, os_, uvs = [], [], []
    for th in np.radians([-40.0, 0.0, 40.0]):  # rotations about the image column axis
        R = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
        Pi = 150.0 * R[:2] @ np.array([[1, 0.2, 0], [0, 1, 0.1], [0.3, 0, 1]])
        o = rng.uniform(100, 200, 2)
        Pis.append(Pi)
        os_.append(o)
        uvs.append(affine.project_affine(Pi, o, A))
    A_hat, res, rms, _ = affine.triangulate_affine(Pis, os_, uvs)
    assert np.allclose(A_hat, A, atol=1e-9) and rms < 1e-9
    noisy = [u + rng.normal(0, 0.1, 2) for u in uvs]
    _, _, rms, _ = affine.triangulate_affine(Pis, os_, noisy)
    assert 0 < rms < 0.3
    with pytest.raises(affine.DegenerateFrameError):
        affine.triangulate_affine(Pis[:1], os_[:1], uvs[:1])  # one view: rank 2


# ---------------------------------------------------------------------------------------------
# (c) apparent-curvature prediction against a brute-force silhouette
def test_ellipsoid_shape_operator_at_the_apex():
    abc = np.array([0.045, 0.035, 0.04])
    x = np.array([0.0, 0.0, abc[2]])
    k1, k2, d1, d2 = ellipsoid.principal_curvatures(abc, x)
    assert np.isclose(k1, abc[2] / abc[1] ** 2) and np.isclose(k2, abc[2] / abc[0] ** 2)
    assert abs(d1[1]) > 0.999 and abs(d2[0]) > 0.999
    assert np.isclose(ellipsoid.gaussian_curvature(abc, x), k1 * k2)
    # seen along x, the contour is the y-z section (curvature c / b^2), and vice versa
    assert np.isclose(ellipsoid.apparent_curvature(abc, x, x + [3.0, 0, 0]), abc[2] / abc[1] ** 2)
    assert np.isclose(ellipsoid.apparent_curvature(abc, x, x + [0, 3.0, 0]), abc[2] / abc[0] ** 2)


def _bisect(f, lo, hi, n=80):
    flo = f(lo)
    for _ in range(n):
        mid = 0.5 * (lo + hi)
        fm = f(mid)
        if (fm > 0) == (flo > 0):
            lo, flo = mid, fm
        else:
            hi = mid
    return 0.5 * (lo + hi)


def brute_force_curvature_px(abc, centre, R_CE, eye, x, f):
    """Curvature (1/px) of the image of the ellipsoid's silhouette at the projection of x: the
    silhouette is where the ray through an image point grazes the ellipsoid (discriminant 0);
    it is found by bisection along the normal at points along the tangent, and a quadratic is
    fitted. Camera at `eye`, rotation R_CE (camera axes in the ellipsoid frame), pinhole f."""

    def ray(uv):
        return R_CE @ np.array([uv[0] / f, uv[1] / f, 1.0])

    def disc(uv):
        return float(ellipsoid.silhouette_discriminant(abc, eye - centre, ray(uv)))

    xc = R_CE.T @ (x - eye)
    uv0 = f * xc[:2] / xc[2]
    h = 1e-3
    g = np.array([disc(uv0 + [h, 0]) - disc(uv0 - [h, 0]), disc(uv0 + [0, h]) - disc(uv0 - [0, h])])
    nrm = g / np.linalg.norm(g)  # towards the inside (discriminant grows)
    tan = np.array([-nrm[1], nrm[0]])
    s = np.linspace(-3.0, 3.0, 25)
    w = [_bisect(lambda ww, si=si: disc(uv0 + si * tan + ww * nrm), -2.0, 2.0) for si in s]
    c2, c1, _ = np.polyfit(s, w, 2)
    return 2 * c2 / (1 + c1**2) ** 1.5


@pytest.mark.parametrize("seed", range(4))
def test_apparent_curvature_against_brute_force(seed):
    rng = np.random.default_rng(seed)
    abc = np.array([0.045, 0.035, 0.04]) * rng.uniform(0.7, 1.5, 3)
    centre = rng.normal(0, 0.05, 3)
    f = 2743.0
    # a surface point, a line of sight tangent to the surface there, the eye 3 m back along it
    u = rng.normal(size=3)
    x = centre + abc * u / np.linalg.norm(u)
    n = ellipsoid.normal(abc, x - centre)
    t = np.cross(n, rng.normal(size=3))
    t /= np.linalg.norm(t)
    eye = x - 3.0 * t
    # camera looking at the ellipsoid centre (x is slightly off the optical axis)
    z = (centre - eye) / np.linalg.norm(centre - eye)
    xax = np.cross([0.3, 1.0, 0.2], z)
    xax /= np.linalg.norm(xax)
    R_CE = np.column_stack([xax, np.cross(z, xax), z])
    depth = float((R_CE.T @ (x - eye))[2])
    pred = ellipsoid.image_curvature_px(ellipsoid.apparent_curvature(abc, x - centre, eye - centre), depth, f)
    brute = brute_force_curvature_px(abc, centre, R_CE, eye, x, f)
    assert abs(brute / pred - 1.0) < 0.01, (brute, pred)


# ---------------------------------------------------------------------------------------------
# (d) the command
LOW = "camera: {width: 320, height: 240}\n"


def _one_error_line(err, *words):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tanview: error:"), err
    for w in words:
        assert w in lines[0], err


@pytest.mark.slow
def test_explore_command_low_resolution(tmp_path, capsys):
    scen = tmp_path / "low.yaml"
    scen.write_text(LOW)
    out = tmp_path / "out"
    rc = cli.main(
        [
            "explore",
            "--scenario",
            str(scen),
            "--range",
            "20",
            "--comparison",
            "5",
            "--sample-every",
            "6",
            "--out",
            str(out),
        ]
    )
    cap = capsys.readouterr()
    assert rc == 0, cap.err + cap.out
    data = json.loads((out / "explore.json").read_text())
    assert data["converged"]
    for f in ("explore.png", "curvature.png"):
        assert (out / f).stat().st_size > 10_000
    assert (out / "replay.html").stat().st_size > 100_000 and data["figures"]["replay"] == "replay.html"
    row_keys = {
        "turntable_deg",
        "rim_angle_deg",
        "silhouette_distance_px",
        "contour_tangent_deg",
        "contour_curvature_per_px",
        "predicted_curvature_per_px",
        "excluded",
        "phase",
    }
    assert data["samples"] and row_keys <= set(data["samples"][0])
    summ = data["summary"]
    for k in (
        "max_rim_angle_deg",
        "max_abs_silhouette_distance_px",
        "curvature_error",
        "curvature_peak_turntable_deg",
        "comparison_max_rim_angle_deg",
        "triangulation_rms_px",
        "range_clipped",
    ):
        assert k in summ, k
    assert {"median_abs_rel", "max_abs_rel", "excluded_by_reason", "samples_used"} <= set(summ["curvature_error"])
    assert data["range"]["clipped_by_joint_limits"] is False
    # loose physical checks at this resolution (the targets are for 640x480: benchmarks/bench_explore.py)
    assert summ["max_rim_angle_deg"] < 1.0
    assert summ["comparison_max_rim_angle_deg"] > 2.5
    assert summ["max_abs_silhouette_distance_px"] < 1.5
    assert summ["triangulation_rms_px"] < 1.0


@pytest.fixture(scope="module")
def low_res_contour():
    from tanview_drake.sim.diagram import tangent_spec
    from tanview_drake.sim.kinematic_camera import KinematicCamera
    from tanview_drake.sim.scenario import load_scenario

    s = load_scenario(data=LOW)
    img = KinematicCamera(s).render(s.initial_q())
    spec = tangent_spec(s)
    _, c = tangent.object_silhouette(img, spec)
    return s, spec, c


def test_explore_refuses_a_point_far_from_the_silhouette(tmp_path, capsys, low_res_contour):
    scen = tmp_path / "low.yaml"
    scen.write_text(LOW)
    out = tmp_path / "out"
    assert cli.main(["explore", "--scenario", str(scen), "--point", "20,20", "--out", str(out)]) == 2
    _one_error_line(capsys.readouterr().err, "(20, 20)", "from the object's contour")
    assert not out.exists()


def test_explore_refuses_a_point_where_the_contour_is_not_smooth(tmp_path, capsys, low_res_contour):
    s, spec, c = low_res_contour
    fits = [(i, contour.fit_tangent(c, i, spec.half_window_px)) for i in range(len(c))]
    bad = [(f.residual_px, i) for i, f in fits if not f.smooth and f.residual_px < 5]
    assert bad, "the default object has a non-smooth neck"
    i = max(bad)[1]
    scen = tmp_path / "low.yaml"
    scen.write_text(LOW)
    rc = cli.main(
        ["explore", "--scenario", str(scen), "--point", f"{c[i][0]:.3f},{c[i][1]:.3f}", "--out", str(tmp_path / "out")]
    )
    assert rc == 2
    _one_error_line(capsys.readouterr().err, "not smooth")


@pytest.mark.parametrize(
    "argv,word",
    [
        (["--point", "1,2,3"], "--point"),
        (["--line", "10,20"], "--line"),
        (["--point", "5,5", "--tangent-angle", "10"], "not allowed"),
        (["--range", "0"], "--range"),
        (["--tangent-angle", "abc"], "tangent-angle"),
    ],
)
def test_explore_bad_arguments(tmp_path, capsys, argv, word):
    assert cli.main(["explore", *argv, "--out", str(tmp_path / "out")]) == 2
    _one_error_line(capsys.readouterr().err, word)


def test_contour_point_modes_from_the_initial_image(low_res_contour):
    """--tangent-angle picks the smooth contour point with that tangent (its fit quality is
    reported); --point snaps to the silhouette; a --line point outside the image is refused."""
    import dataclasses

    from tanview_drake.sim.kinematic_camera import KinematicCamera

    s, spec, c = low_res_contour
    img = KinematicCamera(s).render(s.initial_q())

    def with_point(**kw):
        return dataclasses.replace(s, contour_point=dataclasses.replace(s.contour_point, **kw))

    m = explore.check_contour_point(with_point(mode="tangent_angle", tangent_angle_deg=20.0), img)
    assert abs(m.angle_deg - 20.0) < 1.0 and m.residual_px < 0.3 and m.curvature > 0
    # -30 deg is found on the body next to the neck, where the conic window reaches the corner: the
    # conic stops short of it (12 of its 23 px of arc) and says how little that pins the tangent
    # (it was refused as "not smooth around"; its error against the truth is 0.22 deg)
    m = explore.check_contour_point(with_point(mode="tangent_angle", tangent_angle_deg=-30.0), img)
    assert abs(m.angle_deg + 30.0) < 1.0 and m.residual_px < 0.3 and m.sigma_deg > 1.0
    # --point snaps to the silhouette: a smooth place is measured there, the neck is refused.
    fits = [contour.fit_tangent(c, i, spec.half_window_px) for i in range(len(c))]
    smooth = [
        i
        for i, f in enumerate(fits)
        if f.smooth and f.residual_px < 0.1 and all(fits[(i + d) % len(c)].smooth for d in range(-90, 91, 10))
    ]
    assert smooth, "the default object has smooth stretches"
    i = smooth[len(smooth) // 2]
    tdir = c[(i + 1) % len(c)] - c[i - 1]
    outward = np.array([tdir[1], -tdir[0]]) / np.linalg.norm(tdir)  # the interior is on (-dy, dx)
    m = explore.check_contour_point(with_point(mode="image_point", point_px=(c[i] + 1.5 * outward).tolist()), img)
    assert np.linalg.norm(m.point - c[i]) < 1.0, (m.point, c[i])
    corner = max((f.residual_px, k) for k, f in enumerate(fits) if not f.smooth and f.residual_px < 5)[1]
    with pytest.raises(tangent.ContourError, match="not smooth"):
        explore.check_contour_point(with_point(mode="image_point", point_px=c[corner].tolist()), img)
    with pytest.raises(tangent.ContourError, match="outside"):
        explore.check_contour_point(with_point(mode="image_line", point_px=[-5.0, 10.0], tangent_angle_deg=0.0), img)
