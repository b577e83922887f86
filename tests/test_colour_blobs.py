"""A colour frame's brightness and blobs taken only in the boxes of its bright grey-level regions
(detection._colour_blobs) are those of the whole frame's min(R, G, B): the grey level is never
below the minimum, for every colour, and a region the minimum changes (a yellow or pale object
next to a light) is traced again."""

import cv2
import numpy as np
import pytest

from tanview_drake.vision.detection import _colour_blobs, detect_blobs


def test_grey_level_never_below_the_minimum() -> None:
    v = np.arange(256, dtype=np.uint8)
    r, g, b = np.meshgrid(v, v, v, indexing="ij")
    rgba = np.stack([r, g, b, np.zeros_like(r)], axis=-1).reshape(4096, 4096, 4)
    low = rgba[..., :3].min(axis=2)
    assert np.all(cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY) >= low)
    assert np.all(cv2.cvtColor(np.ascontiguousarray(rgba[..., :3]), cv2.COLOR_RGB2GRAY) >= low)


def scene(channels: int) -> np.ndarray:
    """White lights on black, one on a yellow disc (grey level above the threshold, minimum not),
    one touching a pale pink bar, one half on a saturated green bar, one at the image edge."""
    img = np.zeros((120, 160, channels), np.uint8)
    if channels == 4:
        img[..., 3] = 255
    white = (255,) * channels
    cv2.circle(img, (40, 40), 14, (255, 255, 0, 255)[:channels], -1, cv2.LINE_AA)
    cv2.rectangle(img, (70, 60), (150, 66), (255, 215, 230, 255)[:channels], -1)
    cv2.rectangle(img, (10, 90), (60, 96), (40, 255, 40, 255)[:channels], -1)
    for c in ((40, 40), (100, 56), (30, 93), (120, 20), (157, 100)):
        cv2.circle(img, c, 5, white, -1, cv2.LINE_AA)
    return img


@pytest.mark.parametrize("channels", [3, 4])
@pytest.mark.parametrize("thr", [150, 200, 250])
def test_colour_blobs_equal_the_whole_frame_minimum(channels: int, thr: int) -> None:
    img = scene(channels)
    low = img[..., :3].min(axis=2)
    pad = 6
    bright, binary, contours = _colour_blobs(img, thr, pad)
    want = np.where(low >= thr, 255, 0).astype(np.uint8)
    np.testing.assert_array_equal(binary, want)
    ref, _ = cv2.findContours(want.copy(), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    assert len(contours) == len(ref)
    for c, r in zip(contours, ref, strict=True):
        np.testing.assert_array_equal(c, r)
    H, W = low.shape
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        box = np.s_[max(y - pad, 0) : min(y + h + pad, H), max(x - pad, 0) : min(x + w + pad, W)]
        np.testing.assert_array_equal(bright[box], low[box])


def test_detection_same_as_from_the_minimum_image() -> None:
    """The blobs of the colour frame are those of its min(R, G, B) given as a grey frame (the
    colour-only tests, the rim fit's and the occluder's, have nothing to do here)."""
    img = scene(4)
    a = detect_blobs(img, rim_fit=False)
    b = detect_blobs(np.ascontiguousarray(img[..., :3].min(axis=2)), rim_fit=False)
    assert len(a) == len(b) >= 4
    np.testing.assert_array_equal(a.centroids, b.centroids)
    np.testing.assert_array_equal(a.areas, b.areas)
