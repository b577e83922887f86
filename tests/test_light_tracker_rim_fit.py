"""The LightTracker tries Step 1's point-sampled rim fit (detection.shaded_sphere_centres) only
where the frames before did not show an anti-aliased renderer (vision.tracking.rim_fit_due): a
point-sampled run (RenderEngineGl's) never loses a rim fit, an anti-aliased one (VTK's FXAA, a
real sensor) skips the fit, which fails there, but for a retry every RIM_FIT_RETRY_FRAMES frames
and when the number of blobs changes; what it reports is what always trying would have."""

import numpy as np
import pytest
from pydrake.systems.sensors import ImageRgba8U

from tanview_drake.systems.light_tracker import LightTracker
from tanview_drake.vision import detection
from tanview_drake.vision.image_noise import add_image_noise
from tanview_drake.vision.tracking import (
    RIM_FIT_EVIDENCE_FRAMES,
    RIM_FIT_RETRY_FRAMES,
    RIM_FIT_STATE0,
    next_rim_fit_state,
    rim_fit_due,
)

H, W = 240, 320
PATTERN = np.array([[100.3, 80.7], [180.1, 90.2], [140.6, 130.4], [90.9, 170.8], [200.2, 160.5]])


def point_sampled(centres: np.ndarray, radius: float) -> np.ndarray:
    """Lights as RenderEngineGl draws them: each pixel min(255, 3 * 255 * sqrt(1 - d^2 / R^2)) at
    its centre (an opaque Lambertian sphere lit from the camera, saturating by 3x), black beyond."""
    img = np.zeros((H, W))
    yy, xx = np.mgrid[0:H, 0:W]
    for cx, cy in centres:
        rho2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / radius**2
        img = np.where(rho2 < 1.0, np.minimum(255.0, 3.0 * 255.0 * np.sqrt(np.clip(1.0 - rho2, 0.0, 1.0))), img)
    g = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return np.dstack([g, g, g, np.full((H, W), 255, np.uint8)])


def area_sampled(centres: np.ndarray, radius: float, ss: int = 8) -> np.ndarray:
    """White discs box-filtered from ss x ss samples per pixel: an anti-aliased frame."""
    img = np.zeros((H, W))
    off = (np.arange(ss) + 0.5) / ss - 0.5
    for cx, cy in centres:
        x0, x1 = int(cx - radius - 2), int(cx + radius + 3)
        y0, y1 = int(cy - radius - 2), int(cy + radius + 3)
        X, Y = np.meshgrid((np.arange(x0, x1)[:, None] + off).ravel(), (np.arange(y0, y1)[:, None] + off).ravel())
        inside = ((X - cx) ** 2 + (Y - cy) ** 2 <= radius**2) * 255.0
        cover = inside.reshape(y1 - y0, ss, x1 - x0, ss).mean(axis=(1, 3))
        img[y0:y1, x0:x1] = np.maximum(img[y0:y1, x0:x1], cover)
    g = np.rint(img).astype(np.uint8)
    return np.dstack([g, g, g, np.full((H, W), 255, np.uint8)])


def run(frames: list[np.ndarray], monkeypatch: pytest.MonkeyPatch) -> tuple[list[bool], list[np.ndarray]]:
    """A LightTracker's forced updates over the frames, each from the last one's state: per frame,
    whether the rim fit was tried, and the reported light positions."""
    tried = []
    fit = detection.shaded_sphere_centres

    def spy(*a: object) -> tuple[np.ndarray, np.ndarray]:
        tried[-1] = True
        return fit(*a)

    monkeypatch.setattr(detection, "shaded_sphere_centres", spy)
    tracker = LightTracker(5)
    ctx = tracker.CreateDefaultContext()
    state = ctx.get_discrete_state().Clone()
    uv = []
    for f in frames:
        img = ImageRgba8U(W, H)
        img.mutable_data[:] = f
        tracker.GetInputPort("color_image").FixValue(ctx, img)
        tried.append(False)
        tracker.CalcForcedDiscreteVariableUpdate(ctx, state)
        ctx.SetDiscreteState(state)
        uv.append(tracker.GetOutputPort("light_uv").Eval(ctx).reshape(5, 2).copy())
    return tried, uv


def assert_as_if_always_tried(frames: list[np.ndarray], uv: list[np.ndarray]) -> list[np.ndarray]:
    """Every reported light is a blob of the frame's detection with the rim fit tried, to 1e-9 px;
    returns those detections' shaded_fit of the reported lights."""
    fits = []
    for f, u in zip(frames, uv, strict=True):
        b = detection.detect_blobs(f)
        d = np.linalg.norm(b.centroids[None] - u[:, None], axis=2)
        assert np.all(np.isfinite(u)) and d.min(axis=1).max() < 1e-9
        fits.append(b.shaded_fit[d.argmin(axis=1)])
    return fits


def test_a_point_sampled_run_tries_the_rim_fit_on_every_frame(monkeypatch):
    rng = np.random.default_rng(7)
    frames = [
        add_image_noise(point_sampled(PATTERN + 0.37 * k, 7.0), 4.0 if k % 3 == 2 else 0.0, int(rng.integers(1 << 30)))
        for k in range(RIM_FIT_EVIDENCE_FRAMES + 5)
    ]
    tried, uv = run(frames, monkeypatch)
    assert all(tried)
    fits = assert_as_if_always_tried(frames, uv)
    assert all(f.sum() >= 4 for f in fits)  # the centres are the rims' (what is at stake)


def test_an_anti_aliased_run_skips_the_rim_fit_and_reports_the_same(monkeypatch):
    # A sixth blob in one frame (a reflection): the number of blobs changes, so the next frame
    # tries the fit; then the retry, RIM_FIT_RETRY_FRAMES frames after that.
    odd = RIM_FIT_EVIDENCE_FRAMES + 4
    n = odd + 2 + RIM_FIT_RETRY_FRAMES + 2
    frames = [area_sampled(PATTERN + 0.21 * k, 6.0) for k in range(n)]
    frames[odd] = np.maximum(frames[odd], area_sampled(np.array([[280.0, 40.0]]), 6.0))
    tried, uv = run(frames, monkeypatch)
    expected = [*range(RIM_FIT_EVIDENCE_FRAMES), odd + 1, odd + 1 + RIM_FIT_RETRY_FRAMES]
    assert list(np.flatnonzero(tried)) == expected
    fits = assert_as_if_always_tried(frames, uv)
    assert not any(f.any() for f in fits)


def test_the_state_learns_the_renderer_from_the_detector_rule():
    s = np.array(RIM_FIT_STATE0)
    assert rim_fit_due(s, 0)
    aa = detection.Blobs(np.zeros((5, 2)), np.full(5, 100), np.zeros(5, bool), edge_fit=np.ones(5, bool))
    gl = detection.Blobs(np.zeros((5, 2)), np.full(5, 100), np.zeros(5, bool), shaded_fit=np.ones(5, bool))
    few = detection.Blobs(np.zeros((5, 2)), np.full(5, 100), np.zeros(5, bool))
    for _ in range(RIM_FIT_EVIDENCE_FRAMES):
        assert rim_fit_due(s, 5)
        s = next_rim_fit_state(s, True, aa)
    assert not rim_fit_due(s, 5) and rim_fit_due(s, 6)
    # Nothing learned from a frame without blobs or without fits of either kind.
    assert np.array_equal(next_rim_fit_state(s, True, None), s)
    assert not rim_fit_due(next_rim_fit_state(s, True, few), 5)
    # Skipped frames count towards the retry.
    t = s
    for _ in range(RIM_FIT_RETRY_FRAMES - 2):
        t = next_rim_fit_state(t, False, aa)
        assert not rim_fit_due(t, 5)
    assert rim_fit_due(next_rim_fit_state(t, False, aa), 5)
    # One frame with a rim fit kept (point-sampled after all) and the fit is tried on every frame.
    s = next_rim_fit_state(s, True, gl)
    for _ in range(RIM_FIT_EVIDENCE_FRAMES - 1):
        assert rim_fit_due(s, 5)
        s = next_rim_fit_state(s, True, aa)
    assert rim_fit_due(s, 5)
