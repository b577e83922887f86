"""Step 1's noise estimate on a black background (issue 10, deliverable 3). A noisy black pixel is
max(0, N(0, s)) per channel, rounded: the brightness (min over R, G, B) is 0 with probability 7/8,
so the MAD of the ring around a light reads ~0 and every noise-scaled gate is the noise-free one
(the FXAA fit was refused for every light at 8 grey levels). The censored normal's quantiles above
the clipped share are the normal's: ``censored_noise_std`` reads the channels' std from them."""

import sys
from pathlib import Path

import numpy as np
import pytest

from tanview_drake.vision import detection
from tanview_drake.vision.detection import OUTLINE_ERROR_PX, censored_noise_std, cut_flags, detect_blobs
from tanview_drake.vision.image_noise import add_image_noise

sys.path.insert(0, str(Path(__file__).parent))
from test_fxaa_centres import shaded_sphere, whole_pass  # noqa: E402

MAX_VALID_ERR_PX = 0.2


def black_crop(rng: np.random.Generator, sigma: float, shape: tuple[int, int] = (32, 32)) -> np.ndarray:
    """A black RGBA crop with ImageNoise's noise of ``sigma`` grey levels (rounded, clipped at 0)."""
    rgba = np.zeros((*shape, 4), np.uint8)
    rgba[..., 3] = 255
    return add_image_noise(rgba, sigma, int(rng.integers(1 << 30)))


@pytest.mark.parametrize("sigma", [2.0, 3.0, 5.0, 8.0])
def test_censored_estimate_of_a_clipped_black_crop(sigma):
    """The ring of a 32 x 32 black crop (124 pixels, three channels; a 640 x 480 light's): the estimate is within 15 %
    of the true std for most crops, and their median within 6 %; the brightness image's MAD, on
    the same rings, reads nothing (the fault this estimate replaces)."""
    rng = np.random.default_rng(int(sigma * 10))
    est, mad = [], []
    for _ in range(40):
        crop = black_crop(rng, sigma)
        ring = detection._ring(crop[..., :3])
        est.append(censored_noise_std(ring))
        g = detection._ring(detection.brightness_image(crop)).astype(float)
        mad.append(1.4826 * np.median(np.abs(g - np.median(g))))
    est = np.asarray(est) / sigma
    assert abs(np.median(est) - 1.0) < 0.06, np.median(est)
    assert np.mean(np.abs(est - 1.0) <= 0.15) >= 0.8, est
    assert max(mad) < 0.5 * sigma, mad


def test_censored_estimate_is_the_normal_std_where_nothing_is_clipped():
    """On a grey background far from the clip the censored fit is the plain normal's (one level
    per channel, here three different ones), and a noise-free or sub-level crop reads 0."""
    rng = np.random.default_rng(5)
    v = np.clip(np.rint(rng.normal([60.0, 90.0, 30.0], 6.0, (400, 3))), 0, 255).astype(np.uint8)
    assert censored_noise_std(v) == pytest.approx(6.0, rel=0.1)
    assert censored_noise_std(np.zeros((100, 3), np.uint8)) == 0.0
    assert censored_noise_std(np.full((100, 3), 7, np.uint8)) == 0.0


def test_a_ring_crossed_by_another_surface_keeps_the_mad():
    """A ring a fifth of which is another surface (the object's edge): the censored fit would read
    that surface's levels as noise; the detector keeps the MAD's reading there."""
    rng = np.random.default_rng(7)
    crop = black_crop(rng, 5.0)
    crop[:, :5, :3] = np.clip(crop[:, :5, :3].astype(int) + [150, 60, 20], 0, 255).astype(np.uint8)
    g = detection.brightness_image(crop).astype(np.float32)
    components = np.zeros(g.shape, bool)
    assert detection._unclipped_noise(g, crop[..., :3], components, 1.5) == 1.5


def fxaa_lights_on_black(rng: np.random.Generator, radius: float, n: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """``n`` point-sampled shaded spheres of ``radius`` px on black through the modelled FXAA pass
    (a VTK frame), rounded: RGBA image and true centres."""
    cs = np.array([[20.0 + 40 * k, 20.0] for k in range(n)]) + rng.uniform(-0.5, 0.5, (n, 2))
    luma = np.maximum.reduce([shaded_sphere(c, radius, size=40 * n)[:40] for c in cs])
    img = np.round(whole_pass(luma) * 255.0).astype(np.uint8)
    return np.dstack([img, img, img, np.full_like(img, 255)]), cs


def test_noisy_small_lights_on_black_keep_their_fxaa_fit():
    """Lights of 4.5 px (320 x 240) on black at 8 grey levels: the ring reads the noise (0.74 s on
    the brightness image), the FXAA fit is used for every light (it was refused for all: the
    outline's circle, ~0.2 px at this radius), every light is whole and within 0.2 px, and nearer
    than its outline's circle on the whole."""
    sigma, radius = 8.0, 4.5
    rng = np.random.default_rng(11)
    fit, outline, noise = [], [], []
    for t in range(8):
        rgba, cs = fxaa_lights_on_black(rng, radius)
        noisy = add_image_noise(rgba, sigma, t)
        b = detect_blobs(noisy, rim_fit=False)
        assert len(b) == len(cs)
        assert b.fxaa_fit.all(), b.noise
        assert not cut_flags(b).any()
        j = np.linalg.norm(b.centroids[:, None] - cs[None], axis=2).argmin(axis=0)
        fit += list(np.linalg.norm(b.centroids[j] - cs, axis=1))
        raw = detect_blobs(noisy, rim_fit=False, fxaa_fit=False)
        k = np.linalg.norm(raw.centroids[:, None] - cs[None], axis=2).argmin(axis=0)
        outline += list(np.linalg.norm(raw.centroids[k] - cs, axis=1))
        noise += list(b.noise)
    assert np.median(noise) == pytest.approx(detection._MIN3_MAD_STD * sigma, rel=0.15)
    assert max(fit) <= MAX_VALID_ERR_PX, max(fit)
    assert np.sqrt(np.mean(np.square(fit))) < 0.8 * np.sqrt(np.mean(np.square(outline)))


def emerging_light_frame(rng: np.random.Generator, radius: float, hidden: float) -> tuple[np.ndarray, np.ndarray]:
    """Five FXAA'd lights on black, the middle one coming out from behind a straight occluder (dark
    or grey, the object or the rod) that still hides ``hidden`` of its radius: RGBA and centres."""
    n = 5
    cs = np.array([[20.0 + 40 * k, 20.0] for k in range(n)]) + rng.uniform(-0.5, 0.5, (n, 2))
    luma = np.maximum.reduce([shaded_sphere(c, radius, size=40 * n)[:40] for c in cs])
    yy, xx = np.mgrid[0:40, 0 : 40 * n]
    a = rng.uniform(0, 2 * np.pi)
    beyond = (xx - cs[2, 0]) * np.cos(a) + (yy - cs[2, 1]) * np.sin(a) > radius * (1.0 - hidden)
    luma[beyond & (np.hypot(xx - cs[2, 0], yy - cs[2, 1]) < 2.5 * radius)] = rng.choice([0.0, 70.0 / 255.0])
    img = np.round(whole_pass(luma) * 255.0).astype(np.uint8)
    return np.dstack([img, img, img, np.full_like(img, 255)]), cs


@pytest.mark.parametrize("radius", [4.5, 9.0])
def test_an_emerging_light_is_still_flagged_under_noise(radius):
    """A light coming out from behind an occluder, at 8 grey levels on black, now that its FXAA fit
    is used: wherever a third of its radius or more is still hidden it is flagged, and no whole
    light is."""
    rng = np.random.default_rng(int(radius * 10) + 1)
    for hidden in np.linspace(1.0 / 3.0, 0.6, 5):
        for t in range(4):
            rgba, cs = emerging_light_frame(rng, radius, hidden)
            b = detect_blobs(add_image_noise(rgba, 8.0, t), rim_fit=False)
            d = np.linalg.norm(b.centroids[:, None] - cs[None], axis=2)
            flags, light = cut_flags(b), d.argmin(axis=1)
            assert flags[light == 2].all(), (radius, hidden, d.min(axis=1), b.fxaa_fit)
            assert not flags[light != 2].any(), (radius, hidden)


def light_beside_a_surface(rng: np.random.Generator, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Five FXAA'd lights on black, the middle one in front of a grey surface's edge (the object's
    silhouette behind it) a pixel beyond its centre, half its ring the surface's: RGBA, centres."""
    n = 5
    cs = np.array([[20.0 + 40 * k, 20.0] for k in range(n)]) + rng.uniform(-0.5, 0.5, (n, 2))
    yy, xx = np.mgrid[0:40, 0 : 40 * n]
    a = rng.uniform(0, 2 * np.pi)
    behind = ((xx - cs[2, 0]) * np.cos(a) + (yy - cs[2, 1]) * np.sin(a) > 1.0) & (np.abs(xx - cs[2, 0]) < 18)
    luma = np.where(behind, 0.45, 0.0)
    luma = np.maximum.reduce([luma, *(shaded_sphere(c, radius, size=40 * n)[:40] for c in cs)])
    img = np.round(whole_pass(luma) * 255.0).astype(np.uint8)
    return np.dstack([img, img, img, np.full_like(img, 255)]), cs


def test_under_noise_a_light_beside_another_surface_is_fitted_where_its_outline_agrees():
    """Under noise a light in front of another surface's edge keeps the FXAA fit only where the fit
    and its outline's circle agree within the outline's budget (OUTLINE_ERROR_PX); where they do
    not it is doubted (cut_flags refuses it). The lights on black keep their fits; every light
    not refused is within 0.2 px. Without noise the fit is kept, as before."""
    rng = np.random.default_rng(21)
    errs, taken, doubted = [], 0, 0
    for t in range(12):
        rgba, cs = light_beside_a_surface(rng, 4.5)
        assert detect_blobs(rgba, rim_fit=False).fxaa_fit.all()
        noisy = add_image_noise(rgba, 8.0, t)
        b, outline = detect_blobs(noisy, rim_fit=False), detect_blobs(noisy, rim_fit=False, fxaa_fit=False)
        d = np.linalg.norm(b.centroids[:, None] - cs[None], axis=2)
        k = d[:, 2].argmin()
        assert np.delete(b.fxaa_fit, k).all() and not np.delete(b.fxaa_doubt, k).any(), b.fxaa_fit
        moved = float(np.min(np.linalg.norm(outline.centroids - b.centroids[k], axis=1)))
        if b.fxaa_fit[k]:
            assert moved <= OUTLINE_ERROR_PX and not b.fxaa_doubt[k]
            taken += 1
        else:
            assert moved == 0.0  # the outline's circle stands
            doubted += int(b.fxaa_doubt[k])
        flags = cut_flags(b)
        assert (flags[k] or not b.fxaa_doubt[k]) and not np.delete(flags, k).any()  # a doubt is refused
        errs += list(d.min(axis=1)[~flags])
    assert taken >= 6  # the fit is the rule beside a surface, a doubt the exception
    assert max(errs) <= MAX_VALID_ERR_PX, max(errs)


def test_a_doubted_lights_correction_is_not_kept_for_reuse(monkeypatch):
    """tracking._fit: a doubted light has no fitted point (NaN), so a frame at rest fits it again
    rather than reusing a correction that was never its centre; the others keep theirs."""
    from dataclasses import replace

    import tanview_drake.vision.tracking as tracking
    from tanview_drake.vision.detection import Blobs

    blobs = Blobs(np.array([[10.0, 10.0], [30.0, 10.0]]), np.array([50, 50]), np.zeros(2, bool))
    blobs.edge_fit = np.ones(2, bool)
    doubt = np.array([False, True])
    monkeypatch.setattr(tracking, "refine_fxaa", lambda b: replace(b, fxaa_doubt=doubt))
    _, at, _, ran = tracking._fit(blobs, blobs.centroids.copy(), blobs.edge_fit)
    assert ran and np.all(np.isfinite(at[0])) and np.all(np.isnan(at[1]))
