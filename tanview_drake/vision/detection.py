"""Step 1's measurement: bright blobs and their sub-pixel centroids in one camera frame.

Plain numpy + OpenCV; no Drake, no identities (those are :mod:`.assignment` and :mod:`.tracking`).

Conventions
-----------
* Image points are ``(x, y) = (column, row)`` in the OpenCV pixel-index convention: the centre of
  pixel ``(i, j)`` (row ``i``, column ``j``) is at ``(j, i)``.  Drake's renders sit half a pixel
  up-left of the pinhole model (docs/drake-facts.md); that correction belongs to whoever computes
  ground-truth projections, not here.
* A light's "brightness" is the minimum over its R, G, B values.  The lights are white, so this
  keeps them at full value while a saturated *coloured* pixel (object, reference rod) stays dark.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = [
    "Blobs",
    "brightness_image",
    "detect_blobs",
    "merged_flags",
    "partial_flags",
]


@dataclass
class Blobs:
    """Detected bright blobs (``m`` of them).

    centroids: (m, 2) float, intensity-weighted sub-pixel (x=column, y=row).
    areas: (m,) int, number of pixels at or above the threshold.
    touches_border: (m,) bool, the blob's thresholded pixels come within
        ``border_margin`` px of the image edge (its centroid is unreliable).
    bboxes: (m, 4) int, (x, y, w, h) of the thresholded pixels.
    """

    centroids: np.ndarray
    areas: np.ndarray
    touches_border: np.ndarray
    bboxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), int))

    def __len__(self) -> int:
        return int(self.centroids.shape[0])

    @staticmethod
    def empty() -> Blobs:
        return Blobs(np.zeros((0, 2)), np.zeros(0, int), np.zeros(0, bool), np.zeros((0, 4), int))


def brightness_image(rgba_or_gray: np.ndarray) -> np.ndarray:
    """uint8 (H, W) brightness: the image itself if grey, else min over R, G, B."""
    a = rgba_or_gray
    if a.ndim == 2:
        return a if a.flags.c_contiguous else np.ascontiguousarray(a)
    if a.ndim == 3 and a.shape[2] == 1:
        return np.ascontiguousarray(a[:, :, 0])
    g = np.minimum(a[:, :, 0], a[:, :, 1])
    np.minimum(g, a[:, :, 2], out=g)
    return g


def detect_blobs(
    rgba_or_gray: np.ndarray,
    threshold: int = 200,
    min_area: int = 4,
    dilate_px: int = 2,
    border_margin: int = 1,
    subtract_background: bool = True,
) -> Blobs:
    """Find bright blobs and their intensity-weighted sub-pixel centroids.

    Pixels with brightness (min over RGB, see module doc) ``>= threshold`` are
    grouped into 8-connected components; components smaller than
    ``min_area`` pixels are dropped.  The centroid of each component is the
    brightness-weighted mean pixel position over its footprint: the component
    dilated by ``dilate_px`` (so the anti-aliased rim below the threshold
    counts), minus pixels of other components.  The weight of a pixel is its
    estimated coverage by the light, ``clip((v - bg) / (peak - bg), 0, 1)``,
    with ``peak`` the blob's brightest value and ``bg`` a plane fitted to the
    ring of pixels just outside the crop (so a light in front of a shaded
    object is not pulled towards the brighter side; inside a saturated light
    the background is hidden and every pixel weighs 1).  On a black
    background this is plain intensity weighting.  All per-blob work is done
    on a small crop around its bounding box.
    """
    a = np.asarray(rgba_or_gray)
    if a.dtype != np.uint8:
        raise TypeError("detect_blobs expects a uint8 image")
    thr = int(np.clip(threshold, 1, 255))
    if a.ndim == 3 and a.shape[2] in (3, 4):
        # min(R, G, B) >= thr  <=>  every colour channel >= thr; one pass,
        # and the brightness itself is only computed on the small crops.
        if not a.flags.c_contiguous:
            a = np.ascontiguousarray(a)
        lo = (thr,) * 3 + ((0,) if a.shape[2] == 4 else ())
        binary = cv2.inRange(a, lo, (255,) * a.shape[2])
        gray = None
    else:
        gray = brightness_image(a)
        _, binary = cv2.threshold(gray, thr - 1, 255, cv2.THRESH_BINARY)
    H, W = binary.shape
    # connectedComponents without stats is ~7x cheaper than WithStats on this
    # machine; the outer contours give the bounding boxes for almost nothing.
    n_lab, labels = cv2.connectedComponents(binary, connectivity=8, ltype=cv2.CV_32S)
    if n_lab <= 1:
        return Blobs.empty()
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    pad = max(int(dilate_px), 0) + 1
    kernel = (
        cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1, 2 * dilate_px + 1)) if dilate_px > 0 else None
    )
    cents, areas, border, boxes = [], [], [], []
    seen = set()
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        px, py = int(c[0, 0, 0]), int(c[0, 0, 1])
        lab = int(labels[py, px])
        if lab == 0 or lab in seen:
            continue
        seen.add(lab)
        x0, y0 = max(x - pad, 0), max(y - pad, 0)
        x1, y1 = min(x + w + pad, W), min(y + h + pad, H)
        lab_crop = labels[y0:y1, x0:x1]
        own = lab_crop == lab
        area = int(np.count_nonzero(own))
        if area < min_area:
            continue
        g = (brightness_image(a[y0:y1, x0:x1]) if gray is None else gray[y0:y1, x0:x1]).astype(np.float32)
        if kernel is not None:
            foot = cv2.dilate(own.view(np.uint8), kernel).astype(bool)
            foot &= (lab_crop == 0) | own
        else:
            foot = own
        peak = float(g[own].max())
        if subtract_background:
            bg = _background_plane(g, lab_crop, thr)
            den = np.maximum(peak - bg, 1.0)
            wgt = np.where(foot, np.clip((g - bg) / den, 0.0, 1.0), 0.0)
        else:
            wgt = np.where(foot, g / max(peak, 1.0), 0.0)
        s = float(wgt.sum())
        if s <= 0.0:
            continue
        cx = float((wgt.sum(axis=0) * np.arange(x0, x1)).sum() / s)
        cy = float((wgt.sum(axis=1) * np.arange(y0, y1)).sum() / s)
        cents.append((cx, cy))
        areas.append(area)
        m = int(border_margin)
        border.append(x <= m or y <= m or x + w >= W - m or y + h >= H - m)
        boxes.append((x, y, w, h))
    if not cents:
        return Blobs.empty()
    # Deterministic order independent of OpenCV's contour order.
    cents = np.asarray(cents, float)
    order = np.lexsort((cents[:, 0], cents[:, 1]))
    return Blobs(
        cents[order], np.asarray(areas, int)[order], np.asarray(border, bool)[order], np.asarray(boxes, int)[order]
    )


def _background_plane(g: np.ndarray, lab_crop: np.ndarray, thr: int) -> np.ndarray | float:
    """Background under a blob: a plane a + b x + c y fitted to the crop's
    outer ring of pixels (those not in any component), one outlier-rejection
    pass; falls back to the ring median with fewer than 8 pixels.  Returns a
    crop-shaped array (or a scalar), capped at ``0.9 * thr``."""
    h, w = g.shape
    ys = np.concatenate([np.zeros(w, int), np.full(w, h - 1), np.arange(1, h - 1), np.arange(1, h - 1)])
    xs = np.concatenate([np.arange(w), np.arange(w), np.zeros(h - 2, int), np.full(h - 2, w - 1)])
    keep = lab_crop[ys, xs] == 0
    ys, xs = ys[keep], xs[keep]
    v = g[ys, xs].astype(np.float64)
    cap = 0.9 * thr
    if v.size < 8:
        return min(float(np.median(v)) if v.size else 0.0, cap)
    if v.max() - v.min() < 1.0:  # flat (e.g. black): no fit needed
        return min(float(v.mean()), cap)
    A = np.column_stack([np.ones_like(v), xs, ys])

    def fit(Am: np.ndarray, vm: np.ndarray) -> np.ndarray:
        return np.linalg.solve(Am.T @ Am + 1e-9 * np.eye(3), Am.T @ vm)

    coef = fit(A, v)
    r = v - A @ coef
    mad = float(np.median(np.abs(r))) + 0.5
    ok = np.abs(r) <= 4.0 * mad
    if 8 <= ok.sum() < v.size:
        coef = fit(A[ok], v[ok])
    plane = coef[0] + coef[1] * np.arange(w)[None, :] + coef[2] * np.arange(h)[:, None]
    return np.minimum(plane, cap)


def _area_vs_others(areas: np.ndarray) -> np.ndarray:
    """Each blob's area over the median area of the other blobs (1 when alone)."""
    areas = np.asarray(areas, float)
    if areas.size < 2:
        return np.ones(areas.size)
    return np.array([areas[k] / max(float(np.median(np.delete(areas, k))), 1e-9) for k in range(areas.size)])


def merged_flags(areas: np.ndarray, ratio: float = 1.8) -> np.ndarray:
    """True for blobs whose area is > ``ratio`` x the median of the others."""
    return _area_vs_others(areas) > ratio


def partial_flags(areas: np.ndarray, ratio: float = 0.55) -> np.ndarray:
    """True for blobs whose area is < ``ratio`` x the median of the others."""
    return _area_vs_others(areas) < ratio
