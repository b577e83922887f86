"""Step 1's light centres through VTK's FXAA pass (issue 10, `vision/fxaa.py`): the pass modelled
as a function of the point-sampled image before it, and each light's centre as the shaded sphere
whose image after the pass is the observed one. On rendered VTK frames the half-coverage
outline's circle keeps FXAA's roughness (0.05 px RMS at 9 px of radius), which the lights' lever
arm to a far contour point turns into contour_body's 0.21 deg; the fit is not biased by it."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import tanview_drake.sim.scenario as scenario_module
from tanview_drake.evaluation import ground_truth
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import make_station, set_initial_joints
from tanview_drake.vision import fxaa
from tanview_drake.vision.detection import cut_flags, detect_blobs

FAMILY = Path(scenario_module.__file__).parent / "scenarios" / "robustness"


def shaded_sphere(c: np.ndarray, radius: float, a: float = 3.0, size: int = 40) -> np.ndarray:
    """A point-sampled saturated Lambertian sphere on black, luma in [0, 1]."""
    yy, xx = np.mgrid[0:size, 0:size]
    d2 = (xx - c[0]) ** 2 + (yy - c[1]) ** 2
    return np.minimum(1.0, a * np.sqrt(np.clip(1.0 - d2 / radius**2, 0.0, None)))


def whole_pass(luma: np.ndarray) -> np.ndarray:
    """The modelled pass over a whole image (edge pixels beyond its border)."""
    m = fxaa._MARGIN + fxaa._SEARCH_STEPS
    canvas = np.pad(luma, m, mode="edge")
    h, w = luma.shape
    yy, xx = np.mgrid[m : m + h, m : m + w]
    index = (yy * canvas.shape[1] + xx).ravel()
    dec = fxaa.fxaa_decisions(canvas.ravel(), canvas.shape[1], index)
    return apply(dec, canvas).reshape(h, w)


def apply(dec: fxaa.FxaaDecisions, canvas: np.ndarray) -> np.ndarray:
    return fxaa.apply_fxaa(dec, canvas.ravel())


def test_the_pass_leaves_flat_regions_and_blends_only_edges():
    """Where no pixel differs from its neighbours by the contrast threshold the pass returns the
    image; across a hard edge it moves pixels towards the other side, by at most half of it."""
    flat = np.full((20, 20), 0.4)
    assert np.array_equal(whole_pass(flat), flat)
    disc = shaded_sphere(np.array([20.3, 19.8]), 8.0)
    out = whole_pass(disc)
    changed = np.abs(out - disc) > 1e-9
    assert changed.any()
    # Only pixels at the rim change (within a pixel of the disc's edge).
    yy, xx = np.mgrid[0:40, 0:40]
    d = np.hypot(xx - 20.3, yy - 19.8)
    assert np.all(np.abs(d[changed] - 8.0) < 1.6)
    assert np.all((out >= -1e-12) & (out <= 1.0 + 1e-12))


def test_fit_recovers_a_synthetic_sphere_seen_through_the_pass():
    """Frames of three spheres of 4.5 or 9 px at random sub-pixel positions, through the modelled
    pass: the coverage centroid is off by the pass's roughness; the fit's centre is within a
    hundredth of a pixel at 9 px, where the rim's shading holds the information. At 4.5 px few
    pixel centres fall on the shaded rim, and at some phases the image holds the centre to
    ~0.1 px only."""
    rng = np.random.default_rng(3)
    for radius, tol, ratio in ((9.0, 0.01, 1.0 / 3.0), (4.5, 0.06, 0.6)):
        old, new = [], []
        for _ in range(5):
            cs = np.array([[20.0, 20.0], [60.0, 20.0], [100.0, 20.0]]) + rng.uniform(-0.5, 0.5, (3, 2))
            luma = np.maximum.reduce([shaded_sphere(c, radius, size=120)[:40] for c in cs])
            image = np.round(whole_pass(luma) * 255.0).astype(np.uint8)
            b = detect_blobs(np.repeat(image[..., None], 3, axis=2), rim_fit=False)
            assert len(b) == 3 and b.fxaa_fit.all(), b.fxaa_fit
            j = np.linalg.norm(b.centroids[:, None] - cs[None], axis=2).argmin(axis=0)
            new += list(np.linalg.norm(b.centroids[j] - cs, axis=1))
            old += list(np.linalg.norm(b.coverage_centroids[j] - cs, axis=1))
        new, old = np.asarray(new), np.asarray(old)
        assert np.sqrt(np.mean(new**2)) < ratio * np.sqrt(np.mean(old**2)), (radius, new, old)
        assert np.sqrt(np.mean(new**2)) < tol, (radius, new)


def test_an_area_sampled_disc_keeps_its_centre():
    """A disc whose rim is its pixels' coverage (a sensor, not FXAA) is not the model: its
    centre is the outline's, within 0.02 px."""
    rng = np.random.default_rng(5)
    ss = 8
    for _ in range(6):
        c = np.array([20.0, 20.0]) + rng.uniform(-0.5, 0.5, 2)
        yy, xx = np.mgrid[0 : 40 * ss, 0 : 40 * ss]
        inside = ((xx + 0.5) / ss - 0.5 - c[0]) ** 2 + ((yy + 0.5) / ss - 0.5 - c[1]) ** 2 < 6.0**2
        image = np.round(inside.reshape(40, ss, 40, ss).mean(axis=(1, 3)) * 255.0).astype(np.uint8)
        b = detect_blobs(np.repeat(image[..., None], 3, axis=2), rim_fit=False)
        assert np.linalg.norm(b.centroids[0] - c) < 0.02


@pytest.mark.slow
def test_vtk_lights_of_contour_body_are_within_hundredths_of_a_pixel():
    """contour_body rendered by VTK at its start pose with joint 4 turned by -4..4 deg (the
    sweep's sub-pixel motion), its lights of ~9 px radius: every whole light's centre is within
    0.03 px of its true projection (0.09 px with the outline's circle), the RMS under a third of
    the coverage centroid's."""
    s = load_scenario(FAMILY / "contour_body.yaml")
    s = dataclasses.replace(s, camera=dataclasses.replace(s.camera, renderer="vtk"))
    station, cam = make_station(s)
    ctx = station.CreateDefaultContext()
    new, old = [], []
    for a in np.linspace(-4.0, 4.0, 9):
        q = s.initial_q()
        q[3] += np.deg2rad(a)
        set_initial_joints(station, ctx, q)
        b = detect_blobs(np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True))
        truth = ground_truth.true_light_projections(s, cam, q)
        dist = np.linalg.norm(b.coverage_centroids[:, None] - truth[None], axis=2)
        j = dist.argmin(axis=0)
        # A light the object hides at this pose has no blob of its own.
        whole = (~cut_flags(b) & ~b.touches_border & b.edge_fit)[j] & (dist.min(axis=0) < 1.0)
        new += list(np.linalg.norm(b.centroids[j] - truth, axis=1)[whole])
        old += list(np.linalg.norm(b.coverage_centroids[j] - truth, axis=1)[whole])
    new, old = np.asarray(new), np.asarray(old)
    assert new.size >= 30, new.size
    assert new.max() < 0.03, new
    assert np.sqrt(np.mean(new**2)) < np.sqrt(np.mean(old**2)) / 3.0, (new, old)


def test_a_light_running_off_the_image_edge_does_not_fail_the_frame():
    """A 147 x 53 frame (tests/data, a frame of the tracker's randomised replay check) whose
    leftmost light runs off the image: the band of its fit reached into the canvas's margin and
    the modelled pass read beyond the canvas (IndexError), which failed the whole frame's
    detection. The cut light is now only one of the frame's lights, touching the border."""
    import cv2

    path = Path(__file__).parent / "data" / "fxaa_light_off_edge.png"
    frame = cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_UNCHANGED), cv2.COLOR_BGRA2RGBA)
    b = detect_blobs(frame, dilate_px=2)
    assert len(b) == 4
    left = int(np.argmin(b.centroids[:, 0]))
    assert b.centroids[left, 0] < 2.0 and b.touches_border[left] and not b.fxaa_fit[left]
