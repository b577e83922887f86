"""A colour frame's binary image and blobs (detection._colour_blobs) and its crops' brightness
(detection._crop_stack) are those of the whole frame's min(R, G, B): an opaque RGBA frame's by its
bytes thresholded at once, any other's from the boxes of its bright grey-level regions (the grey
level is never below the minimum, for every colour, and a region the minimum changes, a yellow or
pale object next to a light, is traced again)."""

import cv2
import numpy as np
import pytest

from tanview_drake.vision.detection import _colour_blobs, _crop_stack, detect_blobs


def test_grey_level_never_below_the_minimum() -> None:
    v = np.arange(256, dtype=np.uint8)
    r, g, b = np.meshgrid(v, v, v, indexing="ij")
    rgba = np.stack([r, g, b, np.zeros_like(r)], axis=-1).reshape(4096, 4096, 4)
    low = rgba[..., :3].min(axis=2)
    assert np.all(cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY) >= low)
    assert np.all(cv2.cvtColor(np.ascontiguousarray(rgba[..., :3]), cv2.COLOR_RGB2GRAY) >= low)


def scene(channels: int, alpha: str = "opaque") -> np.ndarray:
    """White lights on black, one on a yellow disc (grey level above the threshold, minimum not),
    one touching a pale pink bar, one half on a saturated green bar, one at the image edge; an
    RGBA frame opaque, transparent, or with its alpha below any threshold in one corner."""
    img = np.zeros((120, 160, channels), np.uint8)
    if channels == 4:
        img[..., 3] = 0 if alpha == "transparent" else 255
    white = (255,) * channels
    cv2.circle(img, (40, 40), 14, (255, 255, 0, 255)[:channels], -1, cv2.LINE_AA)
    cv2.rectangle(img, (70, 60), (150, 66), (255, 215, 230, 255)[:channels], -1)
    cv2.rectangle(img, (10, 90), (60, 96), (40, 255, 40, 255)[:channels], -1)
    for c in ((40, 40), (100, 56), (30, 93), (120, 20), (157, 100)):
        cv2.circle(img, c, 5, white, -1, cv2.LINE_AA)
    if alpha == "corner":
        img[100:, 150:, 3] = 0
    return img


@pytest.mark.parametrize("channels, alpha", [(3, ""), (4, "opaque"), (4, "transparent"), (4, "corner")])
@pytest.mark.parametrize("thr", [150, 200, 250])
def test_colour_blobs_equal_the_whole_frame_minimum(channels: int, alpha: str, thr: int) -> None:
    img = scene(channels, alpha)
    low = img[..., :3].min(axis=2)
    pad = 6
    binary, contours = _colour_blobs(img, thr, pad)
    want = np.where(low >= thr, 255, 0).astype(np.uint8)
    np.testing.assert_array_equal(binary, want)
    ref, _ = cv2.findContours(want.copy(), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    assert len(contours) == len(ref)
    for c, r in zip(contours, ref, strict=True):
        np.testing.assert_array_equal(c, r)
    H, W = low.shape
    boxes = []
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        boxes.append((c, x, y, w, h, max(x - pad, 0), max(y - pad, 0), min(x + w + pad, W), min(y + h + pad, H)))
    stack = _crop_stack(img, boxes, 2)
    for layer, (*_, x0, y0, x1, y1) in zip(stack, boxes, strict=True):
        np.testing.assert_array_equal(layer[: y1 - y0, : x1 - x0], low[y0:y1, x0:x1])
        assert not layer[y1 - y0 :].any() and not layer[:, x1 - x0 :].any()


@pytest.mark.parametrize("alpha", ["opaque", "transparent"])
def test_detection_same_as_from_the_minimum_image(alpha: str) -> None:
    """The blobs of the colour frame are those of its min(R, G, B) given as a grey frame (the
    colour-only tests, the rim fit's and the occluder's, have nothing to do here)."""
    img = scene(4, alpha)
    a = detect_blobs(img, rim_fit=False)
    b = detect_blobs(np.ascontiguousarray(img[..., :3].min(axis=2)), rim_fit=False)
    assert len(a) == len(b) >= 4
    np.testing.assert_array_equal(a.centroids, b.centroids)
    np.testing.assert_array_equal(a.areas, b.areas)
