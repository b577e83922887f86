"""Step 3 on rendered frames (issues 10 and 12): under image noise, at two resolutions, and
refusing a T-junction of two rims on a rendered mesh silhouette, with its reason."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tanview_drake.evaluation import ground_truth
from tanview_drake.sim.diagram import tangent_spec
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import make_station, set_initial_joints
from tanview_drake.vision import contour_point
from tanview_drake.vision.image_noise import add_image_noise, frame_seed

SCENARIOS = Path(__file__).resolve().parents[1] / "tanview_drake" / "sim" / "scenarios"


def _render(s):
    station, cam = make_station(s)
    ctx = station.CreateDefaultContext()
    set_initial_joints(station, ctx, s.initial_q())
    return cam, np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True)


def _true_tangent(s, cam, m: contour_point.TangentMeasurement) -> np.ndarray:
    """The image of the true tangent plane at the rim point under the measured point (ground
    truth, as benchmarks/bench_robustness.py), a unit direction."""
    q0 = s.initial_q()
    sp = ground_truth.rim_point_for_pixel(s, cam, q0, m.point)
    p, n = ground_truth.world_point_and_normal(s, q0, sp)
    d = np.cross(n, p - cam.X_WC.translation())
    d *= 1e-3 / np.linalg.norm(d)
    a, b = cam.project(np.array([p - d, p + d]))
    return (b - a) / np.linalg.norm(b - a)


def _true_tangent_error_deg(s, cam, m: contour_point.TangentMeasurement) -> float:
    """Angle between the measured tangent and the true one under the measured point."""
    return float(np.degrees(np.arccos(min(1.0, abs(float(_true_tangent(s, cam, m) @ m.tangent))))))


def _line_angle_deg(t: np.ndarray) -> float:
    return float((np.degrees(np.arctan2(t[1], t[0])) + 90.0) % 180.0 - 90.0)


def test_step3_on_noisy_frames_measures_the_noise_and_averages_enough_frames(default_frame):
    """8 grey levels of noise (the most issue 10 asks for): Step 3 measures the noise on its first
    two frames, averages as many as that needs, and its tangent stays within its target of the
    true one (issue 10: <= 0.3 deg at 8 grey levels); its reported uncertainty is finite and holds
    the frame-to-frame spread."""
    s, cam, clean = default_frame
    spec = tangent_spec(s)
    std = 8.0

    def frame(k: int) -> np.ndarray:
        return add_image_noise(clean, std, frame_seed(7, 4.0 + k / 30.0))

    m = contour_point.measure_frames(frame, spec)
    assert m.noise_std == pytest.approx(std, rel=0.15)
    # (8 / 0.5)^2 frames for the measured noise: the cap is set for this, the issue's largest noise
    assert m.frames == contour_point.frames_needed(m.noise_std, spec) > 32
    assert _true_tangent_error_deg(s, cam, m) < 0.3
    assert 0.0 < m.sigma_deg < 1.0 and m.sigma_frames_deg > 0.0
    # p (the head top along the silhouette's axis) moves along the contour with the noise, and
    # the tangent with it, so p is compared here and the tangent against the truth at p above.
    assert np.linalg.norm(m.point - contour_point.measure(clean, spec).point) < 2.0
    d = m.as_dict()
    assert d["frames"] == m.frames and d["tangent_sigma_deg"] == pytest.approx(m.sigma_deg)


def test_step3_on_a_clean_frame_reads_two_frames_and_reports_the_fit_uncertainty(default_frame):
    s, cam, clean = default_frame
    m = contour_point.measure_frames(lambda k: clean, tangent_spec(s))
    assert m.frames == 2 and m.noise_std == 0.0 and m.sigma_frames_deg == 0.0
    assert 0.0 < m.sigma_fit_deg == m.sigma_deg < 0.5
    assert _true_tangent_error_deg(s, cam, m) < 3.0 * m.sigma_deg + 0.05


def test_noise_measured_from_two_frames_of_a_still_scene(default_frame):
    _, _, clean = default_frame
    for std in (0.0, 2.0, 5.0):
        a = add_image_noise(clean, std, frame_seed(1, 0.0))
        b = add_image_noise(clean, std, frame_seed(1, 1 / 30))
        assert contour_point.noise_std_from_pair(a, b) == pytest.approx(std, abs=0.1 + 0.1 * std)


@pytest.mark.slow
def test_step3_at_two_resolutions_agrees_within_its_target():
    """The same view at 320x240 and 640x480 (pixel lengths scale with the image): each tangent is
    within 0.2 deg of the true one, and the two differ by what the truth does between the two
    points p found (a fraction of a pixel apart on a contour turning 1-2 deg per pixel) within
    0.2 deg: no bias from the resolution."""
    measured, true = [], []
    for w, h in ((320, 240), (640, 480)):
        s = load_scenario(data=f"camera: {{width: {w}, height: {h}}}\n")
        cam, rgba = _render(s)
        m = contour_point.measure(rgba, tangent_spec(s))
        assert _true_tangent_error_deg(s, cam, m) < 0.2
        measured.append(m.angle_deg)
        true.append(_line_angle_deg(_true_tangent(s, cam, m)))
    assert abs((measured[0] - measured[1]) - (true[0] - true[1])) < 0.2


def _turning(c: np.ndarray, k: int) -> np.ndarray:
    a, b = c - np.roll(c, k, axis=0), np.roll(c, -k, axis=0) - c
    return np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.sum(a * b, axis=1))


@pytest.mark.slow
def test_step3_refuses_a_t_junction_of_two_rims_on_the_rendered_bunny():
    """Where the bunny's ear passes in front of its head, the ear's rim ends against the head's
    (a T-junction: the two sides of the silhouette corner lie on surface parts centimetres apart
    in depth). Step 3 refuses a contour point there, saying the contour is not smooth; a point on
    the smooth back is measured."""
    pytest.importorskip("pybullet_data")
    s = load_scenario(SCENARIOS / "bunny.yaml")
    cam, rgba = _render(s)
    spec = tangent_spec(s)
    _, c = contour_point.object_silhouette(rgba, spec)
    turn = _turning(c, 8)
    corners = np.flatnonzero((turn < np.roll(turn, 1)) & (turn <= np.roll(turn, -1)) & (turn < -0.4))
    q0 = s.initial_q()
    R_WC = cam.X_WC.rotation().matrix()

    def depth(uv: np.ndarray) -> float:
        p, _ = ground_truth.world_point_and_normal(s, q0, ground_truth.rim_point_for_pixel(s, cam, q0, uv))
        return float((p - cam.X_WC.translation()) @ R_WC[:, 2])

    k = 16  # 8 px either side
    jumps = [abs(depth(c[(i - k) % len(c)]) - depth(c[(i + k) % len(c)])) for i in corners]
    junctions = [i for i, j in zip(corners, jumps, strict=True) if j > 0.01]
    assert junctions, "the bunny's ear crosses its head's rim"
    for i in junctions:
        spec.mode, spec.point_px = "image_point", c[i].tolist()
        with pytest.raises(contour_point.ContourError, match="not smooth"):
            contour_point.measure(rgba, spec)
    spec = tangent_spec(s)
    m = contour_point.measure(rgba, spec)
    assert _true_tangent_error_deg(s, cam, m) < 0.3


def test_tangent_angle_mode_says_which_candidate_it_took(default_frame):
    s, _, clean = default_frame
    spec = tangent_spec(s)
    spec.mode, spec.tangent_angle_deg = "tangent_angle", 20.0
    m = contour_point.measure(clean, spec)
    assert abs(m.angle_deg - 20.0) < 1.0
    assert "nearest 20 deg" in m.note and "smooth of" in m.note
    assert m.as_dict()["note"] == m.note


def _ellipse_mask(a: float, b: float, theta: float, bump: tuple | None = None) -> np.ndarray:
    """A binary (not anti-aliased) 640x480 ellipse, pixel centres sampled; `bump`: (x, y, r) of a
    disc added to it."""
    ys, xs = np.mgrid[0:480, 0:640].astype(float)
    c, s = np.cos(theta), np.sin(theta)
    u, v = (xs - 320.3) * c + (ys - 240.7) * s, -(xs - 320.3) * s + (ys - 240.7) * c
    inside = (u / a) ** 2 + (v / b) ** 2 <= 1
    if bump is not None:
        inside |= (xs - bump[0]) ** 2 + (ys - bump[1]) ** 2 <= bump[2] ** 2
    return inside.astype(np.uint8) * 255


def _ellipse_tangent(a: float, b: float, theta: float, pt: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    x, y = pt[0] - 320.3, pt[1] - 240.7
    gu, gv = (x * c + y * s) / a**2, (-x * s + y * c) / b**2
    g = np.array([gu * c - gv * s, gu * s + gv * c])
    return np.array([g[1], -g[0]]) / np.linalg.norm(g)


def test_a_longer_conic_arc_averages_the_staircase_of_a_binary_ellipse():
    """On binary ellipses at 14 orientations, the conic over the longest arc that still fits as a
    conic is nearer the true tangent at the top than the ±45 px one (median over orientations)."""
    base, grown = [], []
    for theta in np.radians(np.arange(5.0, 180.0, 13.0)):
        c = contour_point.contour.object_contour(_ellipse_mask(120, 70, theta), sigma=3.0)
        top = c[int(np.argmin(c[:, 1]))]
        f0 = contour_point.fit_conic(c, top, 45.0)
        f1, h = contour_point.fit_conic_on_longest_conic_arc(c, f0, 45.0, 0.6)
        assert h > 45.0  # an ellipse is a conic all round
        for fit, out in ((f0, base), (f1, grown)):
            t = _ellipse_tangent(120, 70, theta, fit.point)
            out.append(np.degrees(np.arccos(min(1.0, abs(float(t @ fit.tangent))))))
    assert np.median(grown) < 0.6 * np.median(base)


def test_the_arc_stops_growing_where_the_contour_is_no_longer_that_conic():
    """A disc bulging out of the ellipse 60-80 px along the contour from the top: the ±45 px arc
    does not reach it, a longer one would bend; the fit keeps the ±45 px arc."""
    theta = np.radians(10.0)
    plain = contour_point.contour.object_contour(_ellipse_mask(120, 70, theta), sigma=3.0)
    top = plain[int(np.argmin(plain[:, 1]))]
    k = int(np.argmin(plain[:, 1]))
    idx, off = contour_point.contour.arc_window(plain, k, 75.0)
    at = plain[idx[np.argmin(np.abs(off - 72.0))]]
    c = contour_point.contour.object_contour(_ellipse_mask(120, 70, theta, (at[0], at[1], 12.0)), sigma=3.0)
    f0 = contour_point.fit_conic(c, top, 45.0)
    _, h = contour_point.fit_conic_on_longest_conic_arc(c, f0, 45.0, 0.6)
    assert h == 45.0


@pytest.mark.slow
def test_step3_windows_follow_the_objects_image_size():
    """Issue 10, item 4: the same view at twice the resolution, measured with the settings made for
    the lower one, is an object twice as large in the image; the windows follow the silhouette, so
    the two tangents agree (relative to the truth at each one's p) within their uncertainties."""
    s1 = load_scenario()
    s2 = load_scenario(data="camera: {width: 1280, height: 960}\n")
    spec = tangent_spec(s1)  # lengths for 480 rows, used on both frames
    out = []
    for s in (s1, s2):
        cam, rgba = _render(s)
        m = contour_point.measure(rgba, spec)
        out.append((m, m.angle_deg - _line_angle_deg(_true_tangent(s, cam, m))))
    (m1, e1), (m2, e2) = out
    assert abs(e1 - e2) < np.hypot(m1.sigma_deg, m2.sigma_deg)
    # With windows of fixed pixel length the larger silhouette's arc is half as long in the
    # object's terms and its tangent 0.16 deg off, more than its own sigma (0.14 deg).
    assert abs(e2) < m2.sigma_deg
    # p is the same point of the view: twice as far from the image's origin, within a pixel.
    assert np.linalg.norm(2.0 * (m1.point + 0.5) - (m2.point + 0.5)) < 1.0


def test_step3s_head_top_does_not_wander_with_the_noise_draw(default_frame):
    """p of `head_top` is where the contour's tangent is normal to the silhouette's axis. Found on
    the short local fit alone, it moved along the contour by about a pixel from one draw of 5 grey
    levels of noise to the next (32 frames averaged then), and the tangent there by up to 1.3 deg; on
    the conic fitted over the whole arc (`point_with_conic_angle`) it stays put."""
    s, _, clean = default_frame
    spec = tangent_spec(s)
    ms = [
        contour_point.measure_frames(lambda k, t0=t0: add_image_noise(clean, 5.0, frame_seed(2, t0 + k / 30.0)), spec)
        for t0 in (10.0, 13.1, 16.2)
    ]
    angles = np.array([m.angle_deg for m in ms])
    points = np.array([m.point for m in ms])
    assert np.ptp(angles) < 0.2
    assert np.ptp(points, axis=0).max() < 0.3


@pytest.mark.parametrize("std", [2.0, 5.0, 8.0])
def test_step3_averages_enough_frames_to_reach_its_noise_target_up_to_issue_10s_largest_noise(std):
    """Issue 10 asks for up to 8 grey levels of noise: Step 3's frame cap lets the average reach
    `target_noise_grey` there (32 frames left 0.9 grey levels at 5, 1.4 at 8)."""
    spec = contour_point.TangentSpec()
    n = contour_point.frames_needed(std, spec)
    assert std / np.sqrt(n) <= spec.target_noise_grey + 1e-9
    assert n <= spec.max_frames
