"""detect_blobs measures the usual blob (alone in its crop, on black, away from the image's edge)
in one pass over every crop at once (vision/detection._stacked_measures), for the overhead of its
calls (the tracker's update, issue 10): every field must be what the per-blob path gives, bit for
bit, on the usual frame and next to each of the cases that path keeps (a blob at or near each image
edge, two blobs in a crop, a merged pair, a dim or small light, a grey or shaded background, a
grey image); and the stacked pass must take the usual blobs, not hand them all to the per-blob
path."""

import numpy as np
import pytest

from tanview_drake.vision import detection

H, W = 120, 160
_YY, _XX = np.mgrid[0:H, 0:W]
LIGHTS = ((30.3, 30.7), (80.2, 25.4), (120.6, 40.1), (50.5, 85.3), (110.1, 90.8))


def disc(cx: float, cy: float, r: float, peak: float = 255.0, ss: int = 4) -> np.ndarray:
    """An area-sampled (anti-aliased) disc's coverage times ``peak``."""
    acc = np.zeros((H, W))
    for i in range(ss):
        for j in range(ss):
            acc += (_XX + (j + 0.5) / ss - 0.5 - cx) ** 2 + (_YY + (i + 0.5) / ss - 0.5 - cy) ** 2 <= r * r
    return acc / ss**2 * peak


def dome(cx: float, cy: float, r: float) -> np.ndarray:
    """A disc whose pixels (sampled at their centres) rise from 200 at its rim to 250 at its
    centre: above the threshold, below saturation, on black."""
    d2 = ((_XX - cx) ** 2 + (_YY - cy) ** 2) / r**2
    return np.where(d2 < 1.0, 200.0 + 50.0 * np.sqrt(np.clip(1.0 - d2, 0.0, None)), 0.0)


def rgba(v: np.ndarray, background: np.ndarray | float = 0.0) -> np.ndarray:
    out = np.zeros((H, W, 4), np.uint8)
    out[..., :3] = np.round(np.clip(np.maximum(v, background), 0, 255))[..., None]
    out[..., 3] = 255
    return out


def frames() -> dict[str, np.ndarray]:
    lights = sum(disc(x, y, 5.0) for x, y in LIGHTS)
    out = {"whole": rgba(lights)}
    # A sixth light at the image's edge, clipped by it, and 0.6-4.5 px from it (its crop clipped).
    for d in (-7.0, -3.0, 0.0, 0.6, 1.6, 2.3, 3.4, 4.5):
        for side, (x, y) in {
            "left": (5.0 + d, 60.2),
            "right": (W - 5.0 - d, 60.3),
            "top": (70.2, 5.0 + d),
            "bottom": (70.6, H - 5.0 - d),
        }.items():
            out[f"{side}_{d}"] = rgba(lights + disc(x, y, 5.0))
    # Lights whose plateau is not flat (its level and spread read from the core's values), clipped
    # by the image's edge: the erosion there counts the outside as set.
    for side, (x, y) in {
        "left": (1.0, 60.2),
        "right": (W - 2.0, 60.3),
        "top": (70.2, 1.0),
        "bottom": (70.6, H - 2.0),
    }.items():
        out[f"dome_{side}"] = rgba(lights + dome(x, y, 6.0))
    out["corner"] = rgba(lights + disc(1.2, 1.7, 5.0) + disc(W - 1.1, H - 1.9, 5.0))
    out["two_in_crop"] = rgba(lights + disc(43.3, 32.2, 4.0))
    out["merged"] = rgba(lights + disc(36.3, 32.7, 5.0))
    out["dim"] = rgba(sum(disc(x, y, 5.0, peak=230.0) for x, y in LIGHTS))
    out["small"] = rgba(sum(disc(x, y, r) for (x, y), r in zip(LIGHTS, (1.5, 1.8, 2.5, 8.0, 12.0), strict=True)))
    out["grey_background"] = rgba(lights, 50.0)
    out["shaded"] = rgba(lights, 40.0 + 0.6 * _XX + 0.3 * _YY)
    out["grey_image"] = out["whole"][..., 0].copy()
    return out


def per_blob(monkeypatch: pytest.MonkeyPatch, img: np.ndarray, **kw: object) -> detection.Blobs:
    """detect_blobs with the stacked pass taking no blob (each measured on its own crop)."""

    def none_stacked(stack, boxes, dil, kernel, thr):
        return detection._Stacked([False] * len(boxes), [0] * len(boxes), None, None)

    with monkeypatch.context() as m:
        m.setattr(detection, "_stacked_measures", none_stacked)
        return detection.detect_blobs(img, **kw)


def stacked_count(monkeypatch: pytest.MonkeyPatch, img: np.ndarray, **kw: object) -> tuple[int, int]:
    """How many crops the stacked pass measured, of how many."""
    taken = []
    real = detection._stacked_measures

    def counting(*args):
        out = real(*args)
        taken.append((sum(out.fast), len(out.fast)))
        return out

    with monkeypatch.context() as m:
        m.setattr(detection, "_stacked_measures", counting)
        detection.detect_blobs(img, **kw)
    return taken[0] if taken else (0, 0)


FIELDS = [f for f in detection.Blobs.__dataclass_fields__ if f != "fxaa_inputs"]


@pytest.mark.parametrize("fxaa_fit", [False, True])
def test_stacked_pass_gives_the_per_blob_values_bit_for_bit(monkeypatch: pytest.MonkeyPatch, fxaa_fit: bool):
    for name, img in frames().items():
        kw = dict(rim_fit=False, fxaa_fit=fxaa_fit)
        a, b = detection.detect_blobs(img, **kw), per_blob(monkeypatch, img, **kw)
        assert len(a) >= 5, name
        for f in FIELDS:
            va, vb = np.asarray(getattr(a, f)), np.asarray(getattr(b, f))
            assert va.dtype == vb.dtype and np.array_equal(va, vb, equal_nan=True), (name, f)
        if not fxaa_fit:  # the fit run later on the kept inputs: the same again
            ra, rb = detection.refine_fxaa(a), detection.refine_fxaa(b)
            assert np.array_equal(ra.centroids, rb.centroids) and np.array_equal(ra.fxaa_fit, rb.fxaa_fit), name


def test_stacked_pass_takes_the_usual_blobs_and_leaves_the_others(monkeypatch: pytest.MonkeyPatch):
    f = frames()
    kw = dict(rim_fit=False, fxaa_fit=False)
    assert stacked_count(monkeypatch, f["whole"], **kw) == (5, 5)
    assert stacked_count(monkeypatch, f["grey_image"], **kw) == (5, 5)
    assert stacked_count(monkeypatch, f["dim"], **kw) == (5, 5)
    # A crop the image's edge clips is stacked while its blob is more than dilate_px from that edge.
    assert stacked_count(monkeypatch, f["left_4.5"], **kw) == (6, 6)
    assert stacked_count(monkeypatch, f["left_0.0"], **kw) == (5, 6)
    assert stacked_count(monkeypatch, f["two_in_crop"], **kw) == (4, 6)
    assert stacked_count(monkeypatch, f["grey_background"], **kw) == (0, 5)
    assert stacked_count(monkeypatch, f["shaded"], **kw) == (0, 5)
    # The rim fit keeps the per-blob path.
    assert stacked_count(monkeypatch, f["whole"], rim_fit=True, fxaa_fit=False) == (0, 0)


def test_outline_points_of_the_stacked_weights_are_those_of_the_crops():
    """The usual frame's outline points come from the weights' stack itself: the points, their
    order and every value are half_coverage_points' of the crops' list."""
    import cv2

    for name in ("whole", "small", "left_4.5", "grey_image"):
        img = frames()[name]
        a = img if img.ndim == 3 else img
        binary = cv2.threshold(a if a.ndim == 2 else a[..., :3].min(axis=2), 199, 255, cv2.THRESH_BINARY)[1]
        contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        H, W = binary.shape
        boxes = []
        for c in contours:
            x, y, w, h = cv2.boundingRect(c)
            boxes.append((c, x, y, w, h, max(x - 6, 0), max(y - 6, 0), min(x + w + 6, W), min(y + h + 6, H)))
        stack = detection._crop_stack(img, boxes, 2)
        fast, _, _, weights = detection._stacked_measures(stack, boxes, 2, detection._ellipse(5), 200)
        assert all(fast), name
        crops = [weights[j, : y1 - y0, : x1 - x0] for j, (*_, x0, y0, x1, y1) in enumerate(boxes)]
        for got, want in zip(
            detection._layers_outline_points(weights), detection.half_coverage_points(crops), strict=True
        ):
            assert got.dtype == want.dtype and np.array_equal(got, want), name


def test_crops_of_very_different_sizes_are_measured_each_on_its_own(monkeypatch: pytest.MonkeyPatch):
    """A bright region far larger than the lights would make every layer of the stack its size:
    no stack then, each crop's brightness taken from the frame, the same values as the stack's."""
    img = rgba(sum(disc(x, y, 5.0) for x, y in LIGHTS[:3]))
    img[66:112, 20:150, :3] = 255
    kw = dict(rim_fit=False, fxaa_fit=False)
    assert stacked_count(monkeypatch, img, **kw) == (0, 0)
    a = detection.detect_blobs(img, **kw)
    with monkeypatch.context() as m:
        m.setattr(detection, "_STACK_AREA_RATIO", float("inf"))
        assert stacked_count(monkeypatch, img, **kw) == (4, 4)
        b = detection.detect_blobs(img, **kw)
    assert len(a) == 4
    for f in FIELDS:
        va, vb = np.asarray(getattr(a, f)), np.asarray(getattr(b, f))
        assert va.dtype == vb.dtype and np.array_equal(va, vb, equal_nan=True), f


def test_each_crop_s_outline_points_are_its_own_whatever_crop_follows():
    """half_coverage_points stacks the crops with a zero row between them: a pair from that row to
    the next crop's first row spans two crops. Where the image's top edge clips the next crop (its
    first row inside), that crossing gave the crop above a point below its own last row (a 6 x 6
    crop's blob 0 at y = 6.5), an outlier in that light's outline circle."""
    from tanview_drake.vision.detection import half_coverage_points

    yy, xx = np.mgrid[0:14, 0:14]
    disc = np.clip(5.0 - np.hypot(xx - 6.7, yy - 7.2), 0.0, 1.0)
    clipped = np.clip(4.0 - np.hypot(xx[:8, :10] - 4.3, yy[:8, :10] + 1.0), 0.0, 1.0)  # cut by the top edge
    assert (clipped[0] > 0.5).any()
    alone = half_coverage_points([disc])
    x, y, b = half_coverage_points([disc, clipped])
    assert np.array_equal(x[b == 0], alone[0]) and np.array_equal(y[b == 0], alone[1])
    assert y[b == 0].max() < disc.shape[0]
    x1, y1, _ = half_coverage_points([clipped])
    assert np.array_equal(x[b == 1], x1) and np.array_equal(y[b == 1], y1)
