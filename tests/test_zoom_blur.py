"""Step 1 under a zoom (issue 14, fault 1): a zoom's resampling, or a soft lens, blurs every light
alike; a blurred whole light is still a whole light (its centroid is unbiased), and a cut light
among blurred ones is still flagged. Synthetic discs (tests/test_blobs.py's renderer) and the
station's own ZoomLens resampling (sim/faults_camera.zoom_image)."""

import cv2
import numpy as np
import pytest
from test_blobs import PATTERN, H, W, render_discs
from test_detection_robust import cut_light_frame

from tanview_drake.sim import faults_camera as fc
from tanview_drake.vision.detection import cut_flags, detect_blobs
from tanview_drake.vision.tracking import TrackParams, track_frame

MAX_VALID_ERR_PX = 0.2  # issue 10's target for a valid light


def blurred(img: np.ndarray, sigma: float) -> np.ndarray:
    out = img.astype(np.float32)
    if sigma > 0:
        out[..., :3] = cv2.GaussianBlur(out[..., :3], (0, 0), sigma)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def nearest(b, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.linalg.norm(b.centroids[:, None] - centres[None], axis=2)
    return d.min(axis=1), d.argmin(axis=1)


@pytest.mark.parametrize("radius", [3.5, 4.5, 6.0, 9.0])
@pytest.mark.parametrize("sigma", [0.45, 0.6])
def test_blurred_whole_lights_are_whole(radius, sigma):
    """A blur of 0.45-0.6 px (a bilinear resample is up to 0.5) over lights of 3.5-9 px radius:
    every blob whole, within 0.2 px of its centre."""
    rng = np.random.default_rng(int(10 * radius + 100 * sigma))
    c = PATTERN + rng.uniform(-0.5, 0.5, PATTERN.shape)
    b = detect_blobs(blurred(render_discs(c, radius * rng.uniform(0.97, 1.03, 5)), sigma))
    err, _ = nearest(b, c)
    assert len(b) == 5 and not cut_flags(b).any(), (b.fill, b.radii)
    assert err.max() < MAX_VALID_ERR_PX, err


@pytest.mark.parametrize(
    ("radius", "sigma"),
    [
        (4.5, 0.3),
        # A grey occluder (the rod's 70) cutting 0.15 r into a 4.5 px light: the blur spreads it
        # into the rim, the coverage centroid moves 0.21 px and the third moment reads too little
        # of it; the robust circle through the outline (an anti-aliased frame) keeps the arc's
        # centre or is moved off the plain fit by the cut (detection.edge_circle_centres).
        (4.5, 0.45),
        (6.0, 0.45),
        (9.0, 0.45),
    ],
)
def test_a_cut_among_blurred_lights_never_biases_a_whole_light(radius, sigma):
    """As test_detection_robust's cut test, on an image blurred after the cut (the zoom resamples
    the whole frame; ZoomLens at 0.7 blurs by ~0.43 px): a blob taken for whole is within 0.2 px
    of its light, the cut is flagged at some depth, the uncut lights are whole."""
    rng = np.random.default_rng(int(radius * 10) + 7)
    flagged = 0
    for depth in np.linspace(0.0, 0.6, 13) * radius:
        for _ in range(3):
            img, c, k = cut_light_frame(rng, radius, depth)
            b = detect_blobs(blurred(img, sigma))
            err, light = nearest(b, c)
            whole = ~cut_flags(b)
            assert err[whole].max() < MAX_VALID_ERR_PX, (radius, depth, err, b.fill)
            assert whole[light != k].all(), (radius, depth, b.fill, b.asymmetry)
            flagged += int((~whole[light == k]).sum())
    assert flagged > 0


def zoomed_frame(centres: np.ndarray, radius: float, z: float) -> tuple[np.ndarray, np.ndarray]:
    """The sharp frame of five lights zoomed by z about the principal point as ZoomLens does it,
    and where the lights' centres go."""
    axis = (W / 2 - 1.0, H / 2 - 1.0)
    src = render_discs(centres, radius)
    out = fc.zoom_image(src, (W, H), z, axis, axis)
    return out, np.asarray(axis) + z * (centres - np.asarray(axis))


@pytest.mark.parametrize("z", [0.7, 0.77, 0.85])
def test_zoomed_out_lights_are_whole_where_the_zoom_puts_them(z):
    """A zoom out of the lights of a 640 x 480 frame (9 px radius, 6.3 px at 0.7): every light
    whole, within 0.2 px of its zoomed centre (the blur of the resampling biases none)."""
    img, truth = zoomed_frame(PATTERN, 9.0, z)
    b = detect_blobs(img)
    err, _ = nearest(b, truth)
    assert len(b) == 5 and not cut_flags(b).any(), (b.fill, b.radii)
    assert err.max() < MAX_VALID_ERR_PX, err


def test_tracker_keeps_every_light_through_a_zoom_out_and_at_rest_after():
    """Frames zoomed from 1 to 0.7 over 30 frames, then 30 frames at rest: the five lights stay
    valid with their identities (the tracker follows the shrinking lights; none is taken for
    cut)."""
    p = TrackParams()
    prev = lk = vel = lost = dv = prof = None

    def per_light(a: np.ndarray, shape: tuple) -> np.ndarray | None:
        return a if a.shape == shape else None  # the first frame's result carries no motion

    ids = None
    zs = list(1.0 + (0.7 - 1.0) * np.linspace(0, 1, 31) ** 2 * (3 - 2 * np.linspace(0, 1, 31))) + [0.7] * 30
    for z in zs:
        img, truth = zoomed_frame(PATTERN, 9.0, z)
        r = track_frame(prev, img, 5, p, lk, None, vel, lost, dv, prof)
        prev, lk = r.uv, r.last_known
        vel, prof = per_light(r.velocity, (5, 2)), per_light(r.profile, (5, 2))
        lost, dv = per_light(r.lost_frames, (5,)), per_light(r.velocity_change, (5,))
        assert r.valid.all(), (z, r.status_str)
        d = np.linalg.norm(r.uv[:, None] - truth[None], axis=2)
        ids = d.argmin(axis=1) if ids is None else ids
        assert (d.argmin(axis=1) == ids).all(), (z, "identity swapped")
        assert d.min(axis=1).max() < MAX_VALID_ERR_PX, (z, d.min(axis=1))
