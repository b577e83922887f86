"""Step 1's FXAA fit at rest only (issue 10; vision.tracking.fxaa_at_rest): the LightTracker fits
the lights seen through VTK's FXAA pass on the first frame of a rest period, keeps each light's
correction (the fit's centre less the outline circle's) in its Context and reuses it on the still
frames after it; a frame in motion takes the outline circles, and the next rest period fits again.
Synthetic frames through the modelled pass (vision/fxaa.py), five lights of 9 px."""

import numpy as np
import pytest
from pydrake.systems.sensors import ImageRgba8U

from tanview_drake.systems.light_tracker import LightTracker
from tanview_drake.vision import detection, fxaa
from tanview_drake.vision.detection import detect_blobs
from tanview_drake.vision.tracking import rest_bound_px

RADIUS = 9.0
CENTRES = np.array([[30.3, 30.1], [80.6, 28.7], [130.2, 31.4], [55.8, 80.45], [105.1, 79.9]])
SIZE = (120, 160)


def fxaa_frame(shift: np.ndarray, radius: float = RADIUS) -> np.ndarray:
    """Five point-sampled shaded spheres on black moved by ``shift`` (px), through the modelled
    pass, as an (H, W, 4) uint8 frame."""
    yy, xx = np.mgrid[0 : SIZE[0], 0 : SIZE[1]]
    luma = np.zeros(SIZE)
    for c in CENTRES + shift:
        d2 = (xx - c[0]) ** 2 + (yy - c[1]) ** 2
        luma = np.maximum(luma, np.minimum(1.0, 3.0 * np.sqrt(np.clip(1.0 - d2 / radius**2, 0.0, None))))
    m = fxaa._MARGIN + fxaa._SEARCH_STEPS
    canvas = np.pad(luma, m, mode="edge")
    ry, rx = np.mgrid[m : m + SIZE[0], m : m + SIZE[1]]
    dec = fxaa.fxaa_decisions(canvas.ravel(), canvas.shape[1], (ry * canvas.shape[1] + rx).ravel())
    grey = np.round(fxaa.apply_fxaa(dec, canvas.ravel()).reshape(SIZE) * 255.0).astype(np.uint8)
    return np.dstack([grey, grey, grey, np.full(SIZE, 255, np.uint8)])


def area_sampled_frame(shift: np.ndarray) -> np.ndarray:
    """The same lights as discs area-sampled (a sensor's blur, no FXAA): the fit is not kept."""
    sub = 4
    yy, xx = (np.mgrid[0 : SIZE[0] * sub, 0 : SIZE[1] * sub] + 0.5) / sub - 0.5
    inside = np.zeros(yy.shape, bool)
    for c in CENTRES + shift:
        inside |= (xx - c[0]) ** 2 + (yy - c[1]) ** 2 <= RADIUS**2
    grey = np.round(255.0 * inside.reshape(SIZE[0], sub, SIZE[1], sub).mean(axis=(1, 3))).astype(np.uint8)
    return np.dstack([grey, grey, grey, np.full(SIZE, 255, np.uint8)])


@pytest.fixture
def fit_calls(monkeypatch: pytest.MonkeyPatch) -> list:
    """Counts the FXAA fit's runs (detection calls fxaa_sphere_centres once per fitted frame)."""
    calls = []
    real = detection.fxaa_sphere_centres

    def counted(*args: object, **kwargs: object) -> object:
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(detection, "fxaa_sphere_centres", counted)
    return calls


class Run:
    """A LightTracker stepped by forced updates on given frames, its state kept in its Context."""

    def __init__(self) -> None:
        self.tracker = LightTracker(5)
        self.ctx = self.tracker.CreateDefaultContext()

    def step(self, rgba: np.ndarray) -> np.ndarray:
        img = ImageRgba8U(rgba.shape[1], rgba.shape[0])
        img.mutable_data[:] = rgba
        self.tracker.GetInputPort("color_image").FixValue(self.ctx, img)
        state = self.ctx.get_discrete_state().Clone()
        self.tracker.CalcForcedDiscreteVariableUpdate(self.ctx, state)
        self.ctx.SetDiscreteState(state)
        uv = self.tracker.GetOutputPort("light_uv").Eval(self.ctx).reshape(5, 2)
        assert np.all(np.isfinite(uv))
        return uv


def matched(uv: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """``centres`` in the order of the tracked lights ``uv``."""
    return centres[np.linalg.norm(uv[:, None] - centres[None], axis=2).argmin(axis=1)]


def test_correction_is_reused_at_rest_without_fitting_again(fit_calls: list):
    """On a still frame the first update fits; the next ones run no fit and report the fresh
    fit's centres to within 1e-3 px, which differ from the outline circles' (so the correction
    is applied, not dropped)."""
    frame = fxaa_frame(np.zeros(2))
    fresh = detect_blobs(frame[..., :3], rim_fit=False)
    outline = detect_blobs(frame[..., :3], rim_fit=False, fxaa_fit=False)
    assert fresh.fxaa_fit.all()
    calls_fresh = len(fit_calls)
    run = Run()
    run.step(frame)
    assert len(fit_calls) - calls_fresh == 1
    fitted_calls = len(fit_calls)
    for _ in range(3):
        uv = run.step(frame)
    assert len(fit_calls) == fitted_calls, "the fit ran again on a frame at rest"
    assert np.max(np.linalg.norm(uv - matched(uv, fresh.centroids), axis=1)) < 1e-3
    assert np.max(np.linalg.norm(uv - matched(uv, outline.centroids), axis=1)) > 5e-3


def test_motion_takes_the_outline_and_a_new_rest_period_fits_again(fit_calls: list):
    """A frame whose lights moved by more than the rest bound takes the outline circles (no fit);
    the first still frame after it fits again, and gives that frame's fresh fit."""
    run = Run()
    run.step(fxaa_frame(np.zeros(2)))
    run.step(fxaa_frame(np.zeros(2)))
    before = len(fit_calls)
    moved = np.array([0.06, -0.04])
    frame = fxaa_frame(moved)
    outline = detect_blobs(frame[..., :3], rim_fit=False, fxaa_fit=False)
    fresh = detect_blobs(frame[..., :3], rim_fit=False)
    assert np.hypot(*moved) > rest_bound_px(outline).max()
    calls = len(fit_calls)
    uv = run.step(frame)
    # (The counts exclude the two reference detections above, which fitted once.)
    assert len(fit_calls) == calls and calls - before == 1
    assert np.max(np.linalg.norm(uv - matched(uv, outline.centroids), axis=1)) < 1e-9
    uv = run.step(frame)
    assert len(fit_calls) == calls + 1
    assert np.max(np.linalg.norm(uv - matched(uv, fresh.centroids), axis=1)) < 1e-3
    run.step(frame)
    assert len(fit_calls) == calls + 1


def test_a_frame_the_fit_does_not_explain_keeps_the_outline_and_is_not_refitted(fit_calls: list):
    """Area-sampled lights (a sensor's, not FXAA'd): the fit is tried once, not kept; the frames
    at rest after it report the outline circles and try it no more."""
    frame = area_sampled_frame(np.zeros(2))
    outline = detect_blobs(frame[..., :3], rim_fit=False, fxaa_fit=False)
    assert not detect_blobs(frame[..., :3], rim_fit=False).fxaa_fit.any()
    calls = len(fit_calls)
    run = Run()
    for _ in range(4):
        uv = run.step(frame)
    assert len(fit_calls) - calls <= 1
    assert np.max(np.linalg.norm(uv - matched(uv, outline.centroids), axis=1)) < 1e-9


def test_rest_bound_grows_with_the_noise_and_the_light():
    """The bound is above the outline's noise jitter and grows with the light's radius (the
    correction changes more slowly with the phase of a larger light), always under a pixel."""
    clean = detect_blobs(fxaa_frame(np.zeros(2))[..., :3], rim_fit=False, fxaa_fit=False)
    rng = np.random.default_rng(0)
    noisy_rgba = fxaa_frame(np.zeros(2)).astype(float)
    # A grey background, so the noise is not clipped at black.
    noisy_rgba[..., :3] = np.clip(np.maximum(noisy_rgba[..., :3], 60.0) + rng.normal(0, 8.0, SIZE)[..., None], 0, 255)
    noisy = detect_blobs(noisy_rgba.astype(np.uint8)[..., :3], rim_fit=False, fxaa_fit=False)
    b_clean, b_noisy = rest_bound_px(clean), rest_bound_px(noisy)
    assert np.all(b_noisy > b_clean)
    assert np.all(b_noisy >= 3.0 * np.sqrt(2.0) * noisy.edge_jitter - 1e-12)
    small = detection.Blobs(clean.centroids, clean.areas, clean.touches_border, radii=clean.radii / 2)
    assert np.all(rest_bound_px(small) < b_clean) and np.all(b_noisy < 1.0)


def test_lights_too_small_for_their_outline_are_fitted_in_motion_too(fit_calls: list):
    """At 4.5 px of radius (320 x 240) the outline's roughness is near the 0.2 px a valid light
    may be off: a frame in motion runs the fit and reports its centres; at 9 px it does not."""
    run = Run()
    run.step(fxaa_frame(np.zeros(2), 4.5))
    frame = fxaa_frame(np.array([0.06, -0.04]), 4.5)
    fresh = detect_blobs(frame[..., :3], rim_fit=False)
    assert fresh.fxaa_fit.all()
    calls = len(fit_calls)
    uv = run.step(frame)
    assert len(fit_calls) == calls + 1
    assert np.max(np.linalg.norm(uv - matched(uv, fresh.centroids), axis=1)) < 1e-3


def test_in_motion_the_cut_flags_handed_to_the_tracker_are_the_returned_blobs():
    """fxaa_at_rest's motion test takes cut_flags of the blobs it returns, which the tracker then
    reads instead of taking them again: they must be those blobs' flags at the tracker's
    max_bias_px, with fxaa_at_rest's own return unchanged (and none handed over when the fit ran,
    its blobs are new)."""
    from tanview_drake.vision.tracking import _fxaa_at_rest, fxaa_at_rest

    frame = fxaa_frame(np.array([0.06, -0.04]))
    blobs = detect_blobs(frame[..., :3], rim_fit=False, fxaa_fit=False)
    prev = np.asarray(blobs.centroids, float) - np.array([0.06, -0.04])  # the lights moved since
    for bias in (0.1, 0.02):
        *out, cut = _fxaa_at_rest(blobs, prev, None, None, bias)
        public = fxaa_at_rest(blobs, prev, None, None, bias)
        assert out[0] is public[0] and out[3] is public[3] is False
        assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(out[1:3], public[1:3], strict=True))
        assert cut is not None and cut.tolist() == detection.cut_flags(out[0], bias).tolist()
    # At rest (the previous outline where it is) the fit runs: no flags handed over.
    *out, cut = _fxaa_at_rest(blobs, np.asarray(blobs.centroids, float), None, None, 0.1)
    assert out[3] is True and cut is None
