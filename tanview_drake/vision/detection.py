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

import bisect
import functools
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import cv2
import numpy as np
from scipy import ndimage, optimize, special

from .fxaa import _RESIDUAL_FLOOR as _FXAA_RESIDUAL_FLOOR
from .fxaa import LUMA, fxaa_sphere_centres

# any / all of a 1-d array (or along an axis given) by the ufuncs' reductions: the array methods'
# Python wrappers cost more than the work on a few lights (vision.tracking's too).
_any, _all = np.logical_or.reduce, np.logical_and.reduce
# np.clip's ufunc, which np.clip's wrapper calls (the same values for less overhead).
_clip = np.clip if not isinstance(getattr(np._core.umath, "clip", None), np.ufunc) else np._core.umath.clip


__all__ = [
    "Blobs",
    "area_flags",
    "brightness_image",
    "censored_noise_std",
    "cut_flags",
    "edge_shift_flags",
    "detect_blobs",
    "edge_circle_centres",
    "expected_light_radius",
    "half_coverage_points",
    "merged_flags",
    "merged_pair_fraction",
    "partial_flags",
    "shaded_sphere_centres",
    "two_disc_union",
]


@dataclass
class Blobs:
    """Detected bright blobs (``m`` of them).

    centroids: (m, 2) float, intensity-weighted sub-pixel (x=column, y=row).
    areas: (m,) int, number of pixels at or above the threshold.
    touches_border: (m,) bool, the blob's thresholded pixels come within
        ``border_margin`` px of the image edge (its centroid is unreliable).
    bboxes: (m, 4) int, (x, y, w, h) of the thresholded pixels.
    radii: (m,) float, moment radius ``sqrt(2 (l1 + l2))`` of the coverage weights (l1, l2 the
        eigenvalues of their covariance, less a pixel's own 1/12): the radius of a whole disc.
    anisotropy: (m,) float, ``1 - l_min / l_max``: 0 for a disc, grows with a cut (see
        :func:`cut_flags`).
    fill: (m,) float, coverage mass over ``pi * radii**2``: 1 for a disc, below for a disc with a
        notch or a hole (a rod across it).
    solidity: (m,) float, thresholded area over the area of its convex hull: below 1 when a curved
        occluder bites into the disc.
    crowded: (m,) bool, another blob's rim reaches into this one's footprint (its anti-aliased
        edge would weigh in the centroid).
    noise: (m,) float, robust std (grey levels) of the background ring around the blob.
    asymmetry: (m,) float, ``|E[(z - c)^3]| / radii**2`` of the coverage weights (z = x + i y,
        c the centroid): 0 for any centrally symmetric blob, about the centroid shift (px) that
        a cut has left (see :func:`cut_flags`).
    shaded_fit: (m,) bool, the centroid is the centre of the point-sampled shaded sphere fitted to
        the blob's rim (:func:`shaded_sphere_centres`), not the coverage-weighted mean (never a
        lone fit among two or more ``edge_fit`` lights: that frame is anti-aliased).
    coverage_centroids: (m, 2) float, the coverage-weighted mean (the centroid wherever
        ``shaded_fit`` is False; the point the shape measures above are taken about).
    occluder_edge: (m,) bool, a coloured occluder's edge (the rod's) touches the light's
        saturated pixels, where a whole point-sampled light's rim would fall off: in front of it
        (see :func:`cut_flags`). Evaluated where cut_flags reads it only: colour frames with two
        or more ``shaded_fit`` lights, on the others (False elsewhere).
    edge_fit: (m,) bool, the centroid is the centre of the circle fitted robustly to the blob's
        half-coverage contour (:func:`edge_circle_centres`): in a frame with fewer than two
        ``shaded_fit`` lights (anti-aliased), where that contour is one circle.
    edge_shift: (m,) float, how far (px) the robust circle's centre is from the plain least-squares
        one (0 where not fitted): a part of the outline off the circle (a cut), see :func:`cut_flags`.
    edge_spread: (m,) float, how far (px) a whole light's own roughness moves that centre (0 where
        not fitted).
    fxaa_fit: (m,) bool, the centroid is the centre of the shaded sphere seen through VTK's FXAA
        pass (:func:`fxaa_centres`), in a frame where two or more lights are that (``edge_fit``
        stays True: the shape measures and the outline's circle are the blob's).
    edge_jitter: (m,) float, the image noise's std (px, per axis) of the outline circle's centre
        (its weights' noise per unit of coverage over the root of half its points; 0 where not
        ``edge_fit``): how far a still light's outline centre moves from frame to frame.
    fxaa_doubt: (m,) bool, a light beside another surface under noise whose FXAA fit and outline
        circle disagree by more than OUTLINE_ERROR_PX: neither is its centre to that accuracy
        (:func:`fxaa_centres`; :func:`cut_flags` refuses it).
    fxaa_inputs: what :func:`refine_fxaa` needs to run the FXAA fit after a detection that skipped
        it (``fxaa_fit=False``; None else): views of the frame, valid while it is unchanged.
    """

    centroids: np.ndarray
    areas: np.ndarray
    touches_border: np.ndarray
    bboxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), int))
    radii: np.ndarray | None = None
    anisotropy: np.ndarray | None = None
    fill: np.ndarray | None = None
    solidity: np.ndarray | None = None
    crowded: np.ndarray | None = None
    noise: np.ndarray | None = None
    asymmetry: np.ndarray | None = None
    shaded_fit: np.ndarray | None = None
    coverage_centroids: np.ndarray | None = None
    occluder_edge: np.ndarray | None = None
    edge_fit: np.ndarray | None = None
    edge_shift: np.ndarray | None = None
    edge_spread: np.ndarray | None = None
    fxaa_fit: np.ndarray | None = None
    edge_jitter: np.ndarray | None = None
    fxaa_doubt: np.ndarray | None = None
    fxaa_inputs: tuple | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Blobs built by hand (tests, other callers) without shape measurements count as discs.
        m = len(self)
        self.radii = np.sqrt(np.asarray(self.areas, float) / np.pi) if self.radii is None else self.radii
        self.anisotropy = np.zeros(m) if self.anisotropy is None else self.anisotropy
        self.fill = np.ones(m) if self.fill is None else self.fill
        self.solidity = np.ones(m) if self.solidity is None else self.solidity
        self.crowded = np.zeros(m, bool) if self.crowded is None else self.crowded
        self.noise = np.zeros(m) if self.noise is None else self.noise
        self.asymmetry = np.zeros(m) if self.asymmetry is None else self.asymmetry
        self.shaded_fit = np.zeros(m, bool) if self.shaded_fit is None else self.shaded_fit
        self.occluder_edge = np.zeros(m, bool) if self.occluder_edge is None else self.occluder_edge
        self.edge_fit = np.zeros(m, bool) if self.edge_fit is None else self.edge_fit
        self.edge_shift = np.zeros(m) if self.edge_shift is None else self.edge_shift
        self.edge_spread = np.zeros(m) if self.edge_spread is None else self.edge_spread
        self.fxaa_fit = np.zeros(m, bool) if self.fxaa_fit is None else self.fxaa_fit
        self.edge_jitter = np.zeros(m) if self.edge_jitter is None else self.edge_jitter
        self.fxaa_doubt = np.zeros(m, bool) if self.fxaa_doubt is None else self.fxaa_doubt
        if self.coverage_centroids is None:
            self.coverage_centroids = np.array(self.centroids, float).reshape(m, 2)

    def __len__(self) -> int:
        return int(np.asarray(self.centroids).shape[0])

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
    rim_fit: bool = True,
    fxaa_fit: bool = True,
) -> Blobs:
    """Find bright blobs, their intensity-weighted sub-pixel centroids and their shape (Step 1).

    Pixels with brightness (min over RGB, see module doc) ``>= threshold`` are
    grouped into 8-connected components; components smaller than
    ``min_area`` pixels are dropped.  The centroid of each component is the
    brightness-weighted mean pixel position over its footprint: the component
    dilated by ``dilate_px`` (so the anti-aliased rim below the threshold
    counts), minus pixels of other components.  The weight of a pixel is its
    estimated coverage by the light, ``clip((v - bg) / (peak - bg), 0, 1)``,
    with ``bg`` a plane fitted robustly to the ring of pixels just outside the
    crop (so a light in front of a shaded object is not pulled towards the
    brighter side; inside a saturated light the background is hidden and every
    pixel weighs 1).  Under intensity noise of std ``s`` (measured on that same
    ring, never assumed; on a ring clipped at black, from the censored normal of
    its channels, :func:`censored_noise_std`) the weights are matched to it: a pixel less than
    ``2 s`` above the background weighs 0 and one within ``2 s`` of the
    light's plateau weighs 1, so the noise of the many background and plateau
    pixels does not enter the centroid, only that of the thin anti-aliased rim.
    ``dilate_px`` and ``border_margin`` are pixel-level (the width of the
    renderer's anti-aliased rim), not scale lengths.  The same weights give
    each blob's moment radius, anisotropy and fill, the thresholded pixels
    its solidity (:class:`Blobs`), from which :func:`cut_flags` tells a whole
    light from a cut one.  Where the image is a point-sampled render (each
    pixel the shading at its centre, as RenderEngineGl's), that centroid is
    off by the raster (0.1-0.25 px at 4.5 px of radius); each light's rim then
    gives its centre to a few thousandths of a pixel, and where the rim follows
    that model the centroid is the rim's (:func:`shaded_sphere_centres`,
    ``Blobs.shaded_fit``; the shape measures stay the coverage weights').
    In a frame where fewer than two rims follow it (anti-aliased: RenderEngineVtk's FXAA pass, a
    real sensor), each light's centre is that of the robust circle through its half-coverage
    outline (:func:`edge_circle_centres`, ``Blobs.edge_fit``), less biased than the coverage
    centroid and by a cut, which moves it off the plain fit's (``Blobs.edge_shift``).
    ``rim_fit=False`` skips the rim fit (every ``shaded_fit`` False, as in an anti-aliased frame,
    where it fails): for a caller that knows its frames are anti-aliased (the LightTracker, from the
    frames before: :func:`tanview_drake.vision.tracking.rim_fit_due`). In an anti-aliased frame
    whose lights are VTK's FXAA'd spheres, each outline's centre is refined to the sphere's seen
    through the pass (:func:`fxaa_centres`, ``Blobs.fxaa_fit``; 0.05 -> 0.005 px RMS at 9 px of
    radius, 0.09 -> 0.03 px at 4.5 px); ``fxaa_fit=False`` skips it (its cost is a few times the
    rest of the detector's: a caller that needs the centres only at rest may skip it in motion), and
    keeps what :func:`refine_fxaa` needs to run it later on the same frame (``Blobs.fxaa_inputs``).
    All per-blob work is done on a small crop around its bounding box.
    """
    a = np.asarray(rgba_or_gray)
    if a.dtype != np.uint8:
        raise TypeError("detect_blobs expects a uint8 image")
    thr = int(min(max(threshold, 1), 255))  # np.clip's value, without its overhead on a scalar
    dil = max(int(dilate_px), 0)
    pad = 2 * dil + 2
    if a.ndim == 3 and a.shape[2] in (3, 4):
        if not a.flags.c_contiguous:
            a = np.ascontiguousarray(a)
        binary, contours = _colour_blobs(a, thr, pad)
        gray = None
    else:
        gray = brightness_image(a)
        _, binary = cv2.threshold(gray, thr - 1, 255, cv2.THRESH_BINARY)
        # One outer contour per 8-connected component gives every blob's box for a fraction of a
        # full-frame labelling; the components are labelled inside each box only.
        contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    H, W = binary.shape
    if not contours:
        return Blobs.empty()
    kernel = _ellipse(2 * dil + 1) if dil > 0 else None
    kernel2 = _ellipse(4 * dil + 1) if dil > 0 else None
    m_border = int(border_margin)
    boxes = []
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        if w * h < min_area:  # cheap check first: the box bounds the area
            continue
        boxes.append((c, x, y, w, h, max(x - pad, 0), max(y - pad, 0), min(x + w + pad, W), min(y + h + pad, H)))
    if not boxes:
        return Blobs.empty()
    # Every crop's brightness (min over R, G, B) in one stack (the frame's is never taken whole),
    # unless the crops' sizes differ so much that its layers, each the largest crop's size, would
    # hold more than _STACK_AREA_RATIO times their pixels.
    ch = [y1 - y0 for *_, y0, _, y1 in boxes]
    cw = [x1 - x0 for *_, x0, _, x1, _ in boxes]
    gap = max(dil, 1)
    stack = None
    if len(boxes) * (max(ch) + gap) * (max(cw) + gap) <= _STACK_AREA_RATIO * sum(map(int.__mul__, ch, cw)):
        stack = _crop_stack(a if gray is None else gray, boxes, gap)
    # The usual blob (alone in its crop, on black, without the rim fit) is measured in one pass
    # over all crops at once (_stacked_measures); any other by itself, on its own crop.
    stacked = None
    if stack is not None and subtract_background and not rim_fit:
        stacked = _stacked_measures(stack, boxes, dil, kernel, thr)
    rows = []
    rims = []
    for k, (c, x, y, w, h, x0, y0, x1, y1) in enumerate(boxes):
        # A colour frame: the rim of a white light is grey, an occluder's edge may not be.
        rgb = a[y0:y1, x0:x1, :3] if gray is None else None
        if stacked is not None and stacked.fast[k]:
            area, meas = stacked.areas[k], stacked.measure(k)
            if area < min_area:
                continue
        else:
            bin_crop = binary[y0:y1, x0:x1]
            n_lab, lab_crop = cv2.connectedComponents(bin_crop, connectivity=8, ltype=cv2.CV_32S)
            components = lab_crop != 0
            if n_lab == 2:
                own, others = components, None
            else:
                own = lab_crop == lab_crop[int(c[0, 0, 1]) - y0, int(c[0, 0, 0]) - x0]
                others = components & ~own
            area = int(np.count_nonzero(own))
            if area < min_area:
                continue
            g = (stack[k, : y1 - y0, : x1 - x0] if stack is not None else brightness_image(a[y0:y1, x0:x1])).astype(
                np.float32
            )
            meas = _measure(g, own, others, components, kernel, kernel2, thr, subtract_background, rgb, rim_fit)
            meas = None if meas is None else (*meas, (g, own))
        if meas is None:
            continue
        cx, cy, radius, aniso, fill, crowded, noise, asym, (rim_y, rim_x, rim_v, rim_noise), wgt, (g, own) = meas
        if rim_fit:
            rim_x, rim_y = rim_x + x0, rim_y + y0
        rims.append((rim_x, rim_y, rim_v, rim_noise, (g, own, rgb, rim_noise), (*wgt, x0, y0)))
        hull = cv2.contourArea(cv2.convexHull(c))
        solidity = min(1.0, cv2.contourArea(c) / hull) if hull > 0 else 1.0
        rows.append(
            (
                cx + x0,
                cy + y0,
                area,
                x <= m_border or y <= m_border or x + w >= W - m_border or y + h >= H - m_border,
                (x, y, w, h),
                radius,
                aniso,
                fill,
                solidity,
                crowded,
                noise,
                asym,
            )
        )
    if not rows:
        return Blobs.empty()
    cols = list(zip(*rows, strict=True))
    coverage = np.array([cols[0], cols[1]], float).T.copy()
    rim_x, rim_y, rim_v, rim_noise, crops, weights = zip(*rims, strict=True)
    if rim_fit:
        rim_blob = np.repeat(np.arange(len(rims)), [r.size for r in rim_x])
        rim_x, rim_y, rim_v = np.concatenate(rim_x), np.concatenate(rim_y), np.concatenate(rim_v)
        rim_noise = np.asarray(rim_noise, float)
        if gray is None:
            # A point-sampled pixel is the light's or an occluder's: the rim of a white light is grey
            # (max - min over R, G, B within four noise stds or two levels of rounding), the rod's
            # green edge across it is not.
            px = a[rim_y, rim_x, :3].astype(np.int16)
            grey = px.max(axis=1) - px.min(axis=1) <= np.maximum(_SHADED_NOISE_STDS * rim_noise, 2.0)[rim_blob]
            rim_x, rim_y, rim_v, rim_blob = rim_x[grey], rim_y[grey], rim_v[grey], rim_blob[grey]
        cents, fitted = shaded_sphere_centres(
            rim_x, rim_y, rim_v, rim_blob, coverage, np.asarray(cols[5], float), rim_noise
        )
    else:
        cents, fitted = coverage.copy(), np.zeros(len(rows), bool)
    occluded = np.zeros(len(rows), bool)
    fxaa_kept = np.zeros(len(rows), bool)
    fxaa_doubt = np.zeros(len(rows), bool)
    fxaa_inputs = None
    radii = np.asarray(cols[5], float)
    if np.count_nonzero(fitted) >= _POINT_SAMPLED_LIGHTS:  # only where cut_flags asks
        jitter = np.zeros(len(rows))
        edge_fit, edge_shift, edge_spread = np.zeros(len(rows), bool), np.zeros(len(rows)), np.zeros(len(rows))
        for j in np.flatnonzero(~fitted):
            occluded[j] = _occluder_edge(*crops[j])
    else:
        # An anti-aliased frame (RenderEngineVtk's FXAA, a real sensor): the rim is a blend, and
        # its half-coverage contour is the light's outline (edge_circle_centres).
        wgts, w_noise, ox, oy = (np.asarray(v) if k else list(v) for k, v in enumerate(zip(*weights, strict=True)))
        w_noise = np.asarray(w_noise, float)
        if stacked is not None and len(rows) == len(boxes) and all(stacked.fast):
            ex, ey, eb = _layers_outline_points(stacked.weights)  # (the usual frame: every crop stacked)
        else:
            ex, ey, eb = half_coverage_points(wgts)
        ex, ey = ex + ox[eb], ey + oy[eb]
        e_cents, edge_fit, edge_shift, edge_spread = edge_circle_centres(ex, ey, eb, coverage, radii, w_noise)
        # A lone rim fit where two or more whole outlines show rims that are not the model is an
        # anti-aliased rim that happened to pass (a VTK light over the object's edge at 320 x 240
        # was put 0.29 px off): the outline's circle is its centre too. Without such outlines (a
        # point-sampled frame whose other lights are merged or cut) the rim fit stands.
        if np.count_nonzero(edge_fit & ~fitted) >= _POINT_SAMPLED_LIGHTS:
            fitted &= ~edge_fit
        else:
            edge_fit &= ~fitted
        if _any(fitted):
            edge_shift[fitted], edge_spread[fitted] = 0.0, 0.0
        cents = np.where(edge_fit[:, None], e_cents, cents)
        # Each outline point's noise is its weights' over the coverage's slope (about 1 per px);
        # the circle's centre averages half of them per axis.
        n_points = np.bincount(eb, minlength=len(rows)).astype(float)
        jitter = np.where(edge_fit, w_noise * np.sqrt(2.0 / np.maximum(n_points, 1.0)), 0.0)
        if _any(edge_fit):
            fit_args = (cents, edge_fit, crops, ox, oy, ex, ey, eb, np.asarray(cols[10], float))
            if fxaa_fit:
                # Under RenderEngineVtk the blended outline is FXAA's: the sphere seen through the
                # pass gives the centre its point-sampled rim holds (fxaa.fxaa_sphere_centres).
                cents, fxaa_kept, fxaa_doubt = fxaa_centres(*fit_args)
            else:
                fxaa_inputs = fit_args
    # Deterministic order independent of OpenCV's contour order.
    order = np.lexsort((cents[:, 0], cents[:, 1]))
    if fxaa_inputs is not None:
        fxaa_inputs = (*fxaa_inputs, order)

    # Each kind of measure ordered in one conversion and one selection (rows of one array each).
    floats = np.array([cols[5], cols[6], cols[7], cols[8], cols[10], cols[11], edge_shift, edge_spread, jitter], float)[
        :, order
    ]
    flags = np.array([cols[3], cols[9], fitted, occluded, edge_fit, fxaa_kept, fxaa_doubt], bool)[:, order]
    return Blobs(
        cents[order],
        np.asarray(cols[2], int)[order],
        flags[0],
        np.asarray(cols[4], int).reshape(-1, 4)[order],
        radii=floats[0],
        anisotropy=floats[1],
        fill=floats[2],
        solidity=floats[3],
        crowded=flags[1],
        noise=floats[4],
        asymmetry=floats[5],
        shaded_fit=flags[2],
        occluder_edge=flags[3],
        coverage_centroids=coverage[order],
        edge_fit=flags[4],
        edge_shift=floats[6],
        edge_spread=floats[7],
        fxaa_fit=flags[5],
        edge_jitter=floats[8],
        fxaa_doubt=flags[6],
        fxaa_inputs=fxaa_inputs,
    )


def refine_fxaa(blobs: Blobs) -> Blobs:
    """``blobs`` as :func:`detect_blobs` (``fxaa_fit=True``) would have given them: the FXAA fit
    (:func:`fxaa_centres`) run on a detection that skipped it, from its ``fxaa_inputs`` (the same
    frame, unchanged since). Blobs without them (nothing to fit, or fitted already) are returned
    as they are."""
    if blobs.fxaa_inputs is None:
        return blobs
    *args, order = blobs.fxaa_inputs
    cents, kept, doubt = fxaa_centres(*args)
    return replace(blobs, centroids=cents[order], fxaa_fit=kept[order], fxaa_doubt=doubt[order], fxaa_inputs=None)


# The stack's layers are each as large as the largest crop: beyond about this many times the
# crops' own pixels its per-pixel work costs what the per-crop calls it saves (five lights of
# 9 px radius at 640 x 480 and one bright region: 7-14 % less at 2.3-2.9 times, even at 3.5-3.9).
_STACK_AREA_RATIO = 3.0


def _crop_stack(image: np.ndarray, boxes: list[tuple], gap: int) -> np.ndarray:
    """The brightness (:func:`brightness_image`) of the crops ``image[y0:y1, x0:x1]`` of ``boxes``
    (:func:`detect_blobs`' rows, the crop's corners last) as one (k, hb, wb) uint8 array of zeros,
    each crop at its layer's top-left corner with at least ``gap`` rows and columns of zeros below
    and right of it: a filter of reach ``gap`` or less run on its (k hb, wb) view reads no other
    crop's pixel. A colour image's crops are copied whole first, their minimum over R, G, B taken
    once for all (each channel a strided view: one call instead of two per crop)."""
    hs = [y1 - y0 for *_, y0, _, y1 in boxes]
    ws = [x1 - x0 for *_, x0, _, x1, _ in boxes]
    stack = np.zeros((len(boxes), max(hs) + gap, max(ws) + gap, *image.shape[2:]), np.uint8)
    for layer, (*_, x0, y0, x1, y1) in zip(stack, boxes, strict=True):
        layer[: y1 - y0, : x1 - x0] = image[y0:y1, x0:x1]
    if image.ndim == 2:
        return stack
    bright = np.minimum(stack[..., 0], stack[..., 1])
    return np.minimum(bright, stack[..., 2], out=bright)


class _Stacked(NamedTuple):
    """:func:`_stacked_measures`' result."""

    fast: list[bool]
    areas: list[int]
    measure: Callable[[int], tuple | None] | None
    weights: np.ndarray | None


def _stacked_measures(stack: np.ndarray, boxes: list[tuple], dil: int, kernel: np.ndarray | None, thr: int) -> _Stacked:
    """:func:`_measure` (``rim_fit=False``, ``subtract_background``) of the usual blob, alone in
    its crop, on a black background (every pixel outside its footprint 0) and more than ``dil``
    px from its crop's edges (not where the image's edge clips it), for every crop of ``boxes`` at
    once: each numpy / OpenCV call costs a few microseconds whatever its size, and five lights'
    crops took ~25 of them each. The crops are one ``stack`` (:func:`_crop_stack`, its gaps at
    least ``dil`` px and zeros), each step run once on it. Away from its crop's edges a blob's
    dilation stays inside the crop and its erosion never reads the crop's border (OpenCV's rule
    there, set for an erosion, matters only to a blob the image's edge clips: that one is measured
    on its own crop). Only the moments stay per blob (on views: :func:`_shape`), a product whose
    sums another shape would block differently. Returns which crops were measured here, their
    areas, a function of the crop index giving :func:`_measure`'s tuple (None where no pixel
    weighs anything) and the crop's brightness and own pixels (views), and the (k, hb, wb) stack
    of the weights (every crop's outermost pixels 0 where measured here: a blob's footprint stays
    off its crop's edge)."""
    k, hb, wb = stack.shape
    # A noisy or lit background shows in a crop's first row already, outside the footprint of any
    # blob measured here: where no crop's is black (noise on the frame), none is.
    if not _any(np.maximum.reduce(stack[:, 0, :], axis=1) == 0):
        return _Stacked([False] * k, [0] * k, None, None)
    flat = stack.reshape(k * hb, wb)
    # (0 / 255 masks, OpenCV's: its saturating subtraction tests one mask's cover of another.)
    own = cv2.threshold(flat, thr - 1, 255, cv2.THRESH_BINARY)[1]
    n_lab, labels = cv2.connectedComponents(own, connectivity=8, ltype=cv2.CV_32S)
    if n_lab - 1 == len(boxes):  # every crop holds one component at least, its own blob's
        fast = [True] * k
    else:
        per_layer = labels.reshape(k, -1)
        last = np.maximum.reduce(per_layer, axis=1)
        fast = (last == np.minimum.reduce(np.where(per_layer > 0, per_layer, n_lab), axis=1)).tolist()
    foot = cv2.dilate(own, kernel) if kernel is not None else own
    lit_outside = np.maximum.reduce(cv2.subtract(flat, foot).reshape(k, -1), axis=1).tolist()
    areas = (cv2.reduce(own.reshape(k, -1), 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel() // 255).tolist()
    # (_measure's flat background needs 8 pixels outside the footprint: a crop more than dil px
    # wider than the blob's w x h box on every side has 2 (w + h) + 4 >= 8 beyond its dilation.)
    for j, (_, x, y, w, h, x0, y0, x1, y1) in enumerate(boxes):
        fast[j] = fast[j] and min(x - x0, y - y0, x1 - x - w, y1 - y - h) > dil and lit_outside[j] == 0
    if not any(fast):
        return _Stacked(fast, areas, None, None)
    # _plateau: the core (the blob less a one-pixel rim) if of 5 pixels or more, else the blob; a
    # saturated one (all 255) is the usual light's, any other is read from its values.
    core = cv2.erode(own, _TOUCH)
    cored = (cv2.reduce(core.reshape(k, -1), 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel() >= 5 * 255).tolist()
    sat = cv2.threshold(flat, 254, 255, cv2.THRESH_BINARY)[1]
    core_sat = np.maximum.reduce(cv2.subtract(core, sat).reshape(k, -1), axis=1).tolist()
    own_sat = np.maximum.reduce(cv2.subtract(own, sat).reshape(k, -1), axis=1).tolist() if not all(cored) else None
    g = stack.astype(np.float32)
    plateaus = []
    for j, (*_, x0, y0, x1, y1) in enumerate(boxes):
        if not fast[j] or (core_sat if cored[j] else own_sat)[j] == 0:
            plateaus.append((255.0, 0.0))
            continue
        mask = (core if cored[j] else own).reshape(k, hb, wb)[j, : y1 - y0, : x1 - x0]
        lo, hi = cv2.minMaxLoc(stack[j, : y1 - y0, : x1 - x0], mask)[:2]
        plateaus.append((float(lo), 0.0) if lo == hi else _plateau_spread(g[j, : y1 - y0, : x1 - x0][mask.view(bool)]))
    # _measure's weights (its background 0.0: peak - 0.0 is peak), each crop's divisor broadcast
    # over its layer; outside the footprint every pixel is 0 and weighs 0 (its product by the
    # footprint, a no-op here).
    wgt = g / np.array([max(pk - 2.0 * pn, 1.0) for pk, pn in plateaus])[:, None, None]
    _clip(wgt, 0.0, 1.0, out=wgt)
    own = own.reshape(k, hb, wb) > 0

    def measure(j: int) -> tuple | None:
        *_, x0, y0, x1, y1 = boxes[j]
        h, w = y1 - y0, x1 - x0
        shape = _shape(wgt[j, :h, :w])
        if shape is None:
            return None
        cx, cy, radius, aniso, fill, asym = shape
        rim = (_NO_PIXELS, _NO_PIXELS, _NO_VALUES, plateaus[j][1])
        crop = (g[j, :h, :w], own[j, :h, :w])
        return cx, cy, radius, aniso, fill, False, 0.0, asym, rim, (wgt[j, :h, :w], 0.0), crop

    return _Stacked(fast, areas, measure, wgt)


def _colour_blobs(a: np.ndarray, thr: int, pad: int) -> tuple[np.ndarray, tuple]:
    """A colour frame's brightness (min over R, G, B) thresholded at ``thr`` (0 / 255) and the
    outer contours of that binary image, as :func:`detect_blobs` reads them. In an RGBA frame
    each byte is compared with its channel's threshold (R, G and B with ``thr``, alpha with 0) and
    a pixel's four results read as one int32 are all set (-1) exactly where its R, G and B reach
    it: two SIMD passes over the frame. In an RGB frame, OpenCV's grey level (a weighted
    mean of R, G, B, rounded: never below their minimum, test_colour_blobs checks every colour)
    reaches the threshold wherever the minimum does: its bright regions hold every blob, and the
    minimum is taken in their boxes only, padded by ``pad`` px as every blob's crop is. Where the
    minimum leaves a region's binary as the grey level's (white lights; a saturated colour, the
    rod's green or the object's orange, is dark in both), its contours are the blobs'; else the
    corrected binary image is traced again."""
    H, W = a.shape[:2]
    if a.shape[2] == 4:
        # (alpha compared with 0: always set)
        t = cv2.compare(a, (thr, thr, thr, 0), cv2.CMP_GE).view(np.int32).reshape(H, W)
        binary = cv2.compare(t, -1, cv2.CMP_EQ)
        return binary, cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)[0]
    grey = cv2.cvtColor(a, cv2.COLOR_RGB2GRAY)
    _, binary = cv2.threshold(grey, thr - 1, 255, cv2.THRESH_BINARY, dst=grey)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    changed = False
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        x0, y0 = max(x - pad, 0), max(y - pad, 0)
        x1, y1 = min(x + w + pad, W), min(y + h + pad, H)
        block = a[y0:y1, x0:x1]
        b = np.minimum(block[:, :, 0], block[:, :, 1])
        np.minimum(b, block[:, :, 2], out=b)
        # Every pixel of the minimum's binary is one of the grey level's: they differ where a pixel
        # of the grey level's binary has a minimum below the threshold (one masked extreme for the
        # minimum's binary and two counts; an empty region holds nothing to differ).
        region = binary[y0:y1, x0:x1]
        if cv2.minMaxLoc(b, region)[0] < thr and cv2.countNonZero(region):
            region[...] = cv2.threshold(b, thr - 1, 255, cv2.THRESH_BINARY)[1]
            changed = True
    if changed:
        contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return binary, contours


@functools.lru_cache(maxsize=16)
def _ellipse(size: int) -> np.ndarray:
    """OpenCV's elliptic structuring element of a side (read-only, kept by size)."""
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    k.flags.writeable = False
    return k


@functools.lru_cache(maxsize=256)
def _powers(n: int) -> np.ndarray:
    """(n, 4) the powers 0..3 of the pixel coordinates of an n-pixel side about its centre (the
    values and layout of np.vander(..., 4, increasing=True), for a fraction of its cost):
    read-only, kept by side length (a pure function of it; the crops of a run have a few sizes)."""
    x = np.arange(n) - 0.5 * n
    V = np.empty((n, 4))
    V[:, 0] = 1.0
    V[:, 1] = x
    np.multiply(x, x, out=V[:, 2])
    np.multiply(V[:, 2], x, out=V[:, 3])
    V.flags.writeable = False
    return V


def _measure(
    g: np.ndarray,
    own: np.ndarray,
    others: np.ndarray | None,
    components: np.ndarray,
    kernel: np.ndarray | None,
    kernel2: np.ndarray | None,
    thr: int,
    subtract_background: bool,
    rgb: np.ndarray | None = None,
    rim_fit: bool = True,
) -> tuple[float, float, float, float, float, bool, float, float, tuple, tuple] | None:
    """One blob's coverage-weighted centroid (crop coordinates), moment radius, anisotropy, fill,
    crowding, background noise, asymmetry, rim pixels (rows, columns, values above the
    background, the plateau's noise: :func:`_rim_pixels`) and coverage weights (the crop's, with
    their noise per unit of coverage: :func:`half_coverage_points`), from its crop ``g`` (see
    :func:`detect_blobs`; empty without ``rim_fit``); None if no pixel weighs anything."""
    if kernel is not None:
        own8 = own.view(np.uint8)
        foot = cv2.dilate(own8, kernel).view(bool)
        crowded = False
        if others is not None:
            crowded = bool((cv2.dilate(own8, kernel2).view(bool) & others).any())
            foot = foot & ~others
    else:
        foot, crowded = own, False
    bg, noise = 0.0, 0.0
    if subtract_background:
        inside = foot if others is None else foot | others
        outside = g[~inside]
        # Cheap check first: most lights sit on a flat (black) background, which every pixel
        # outside the footprint shows to within a grey level; then that level is the background.
        # (minMaxLoc and sum / size: the values of max, min and mean for a fraction of their calls'
        # overhead, five blobs a frame.)
        lo_v, hi_v = cv2.minMaxLoc(outside)[:2] if outside.size >= 8 else (0.0, 255.0)
        if hi_v - lo_v < 1.0:
            # (Grey levels are integers: within one level every pixel is at lo_v, their mean.)
            bg = min(float(lo_v), 0.9 * thr)
        else:
            plane, noise = _background_plane(g, components, thr)
            noise = _unclipped_noise(g, rgb, components, noise)
            bg = _local_background(g, plane, inside, noise, 0.9 * thr)
    peak, plateau_noise = _plateau(g, own)
    # Dead zones of two noise stds at both ends: background noise weighs nothing, plateau
    # noise (a saturated light's pixels pulled below 255) does not dent the light.
    lo_cut, hi_cut = 2.0 * noise, 2.0 * plateau_noise
    # (On black, bg = 0.0: g - 0.0 is g itself, value for value; v is only read below.)
    v = g if type(bg) is float and bg == 0.0 else g - bg
    if isinstance(bg, np.ndarray):
        wgt = v / np.maximum(peak - bg - hi_cut, 1.0)
    else:  # (a float64 divisor, as np.maximum's: the weights are float64 either way)
        wgt = v / np.float64(max(peak - bg - hi_cut, 1.0))
    # np.clip's values, by its ufunc without the wrapper's overhead (no weight is -0.0 or NaN here,
    # where the ufunc and maximum / minimum would differ)
    _clip(wgt, 0.0, 1.0, out=wgt)
    if lo_cut > 0.0:
        wgt[~foot | (v <= lo_cut)] = 0.0
    else:  # v <= 0 weighs 0 already (clipped)
        np.multiply(wgt, foot, out=wgt)
    shape = _shape(wgt)
    if shape is None:
        return None
    cx, cy, radius, aniso, fill, asym = shape
    if rim_fit:
        out = ~foot if others is None else ~(foot | others)
        if isinstance(bg, np.ndarray):
            bg_max = float(np.max(g[out] - bg[out])) if out.any() else 0.0
        else:
            bg_max = cv2.minMaxLoc(g, out.view(np.uint8))[1] - bg if out.any() else 0.0
        rim = _rim_pixels(g, bg, foot, bg_max, plateau_noise)
    else:
        rim = (_NO_PIXELS, _NO_PIXELS, _NO_VALUES, plateau_noise)
    # The weights' own noise (per unit of coverage) sets how far noise moves a half-level crossing.
    w_noise = noise / max(peak - float(np.mean(bg)) - hi_cut, 1.0) if noise > 0.0 else 0.0
    return cx, cy, radius, aniso, fill, crowded, noise, asym, rim, (wgt, w_noise)


def _shape(wgt: np.ndarray) -> tuple[float, float, float, float, float, float] | None:
    """A blob's coverage-weighted centroid (crop coordinates), moment radius, anisotropy, fill and
    asymmetry (:class:`Blobs`) from its crop's coverage weights ``wgt`` (a view of a larger array
    gives the same values: BLAS packs its operands); None if no pixel weighs anything."""
    # Every raw moment up to the third, sum w x^p y^q (p, q <= 3), in one product; coordinates
    # about the crop's centre keep the central moments below clear of cancellation.
    h, w = wgt.shape
    # M[q, p] / s = E[y^q x^p]: the sums as Python floats in one conversion, each divided there
    # (the same IEEE division as numpy's).
    (s, mx, m02, m03), (my, m11, m12, _), (m20, m21, _, _), (m30, _, _, _) = (_powers(h).T @ wgt @ _powers(w)).tolist()
    if s <= 0.0:
        return None
    mx, m02, m03, my, m11, m12, m20, m21, m30 = (
        mx / s,
        m02 / s,
        m03 / s,
        my / s,
        m11 / s,
        m12 / s,
        m20 / s,
        m21 / s,
        m30 / s,
    )
    # Each pixel is a unit box: its own variance, 1/12 per axis, is not the light's.
    sxx = m02 - mx * mx - 1.0 / 12.0
    syy = m20 - my * my - 1.0 / 12.0
    sxy = m11 - mx * my
    half_tr, half_diff = 0.5 * (sxx + syy), float(np.hypot(0.5 * (sxx - syy), sxy))
    l_max, l_min = half_tr + half_diff, max(half_tr - half_diff, 0.0)
    radius = math.sqrt(max(2.0 * (l_max + l_min), 1e-12))
    aniso = 1.0 - l_min / l_max if l_max > 0 else 0.0
    # The third complex moment E[(z - c)^3], z = x + i y, vanishes for any centrally symmetric
    # blob; a cut that removes mass e at the rim leaves -e r^3 e^{3 i theta} while it moves the
    # centroid by e r, so |E[(z - c)^3]| / r^2 reads the bias itself.
    u30 = m03 - 3.0 * mx * m02 + 2.0 * mx**3
    u03 = m30 - 3.0 * my * m20 + 2.0 * my**3
    u21 = m12 - my * m02 - 2.0 * mx * m11 + 2.0 * mx * mx * my
    u12 = m21 - mx * m20 - 2.0 * my * m11 + 2.0 * mx * my * my
    asym = float(np.hypot(u30 - 3.0 * u12, 3.0 * u21 - u03)) / radius**2
    cx, cy = mx + 0.5 * w, my + 0.5 * h
    return cx, cy, radius, aniso, s / (np.pi * radius**2), asym


_NO_PIXELS = np.zeros(0, np.intp)
_NO_VALUES = np.zeros(0)

# The point-sampled shaded sphere: a renderer without anti-aliasing (RenderEngineGl) writes each
# pixel's shading at its centre, so a light, an opaque Lambertian sphere lit from the camera, is
# v = min(saturation, a sqrt(1 - d^2 / R^2)) for d < R (the background beyond), and each rim pixel
# between the background and saturation tells its own distance d from the centre. GL's rendered rims follow
# that model to 0.003-0.006 px of rim distance (the sphere is a mesh); VTK's anti-aliased rims miss
# it by 0.13-0.17 px (default scene, lights of 4.5 and 9 px). A fit is kept where the rim follows
# the model to _SHADED_RIM_PX on top of what the image noise moves a rim pixel by.
_SHADED_RIM_PX = 0.02
# Four unknowns (c_x, c_y, K, beta) and two degrees of freedom left for the residual test; with
# beta from the frame's other lights, three unknowns and one.
_SHADED_MIN_PIXELS = 6
_SHADED_MIN_PIXELS_SHARED = 4
# Shared only when every fitted light's 1 / a^2 is within this of their median (GL's lights: 1 %):
# a 5 % error in beta moves a rim distance by about 0.01 px at 4.5 px of radius.
_SHADED_SHARED_SPREAD = 0.05
# A rim pixel is brighter than every background pixel around the blob and this many noise stds
# of the plateau below saturation (a Gaussian tail of 3e-5), and within two pixels of the
# background: the rim of a saturated light is under a pixel wide, and a noise dip deep in its
# plateau would read as rim. A pixel off the fit by more than three of its tolerances is an
# outlier; at most a quarter of them are dropped, and a blob whose median pixel is one is not
# the model.
_SHADED_NOISE_STDS = 4.0
_SHADED_RIM_REACH = np.ones((5, 5), np.uint8)
_TOUCH = np.ones((3, 3), np.uint8)
_SHADED_OUTLIER = 3.0
# Point sampling moves a whole disc's coverage centroid by a fraction of a pixel (0.25 px at
# 4.5 px of radius): a fit farther off, or whose radius is not the blob's, fits something else.
_SHADED_MAX_SHIFT_PX = 0.5
_SHADED_RADIUS_TOL = 0.2
# The most standard error the fit's centre may have with every rim pixel off by its tolerance:
# half of the 0.1 px bias Step 1 tolerates in a whole light (TrackParams.max_bias_px), below the
# coverage centroid's raster error where a fit is needed at all.
_SHADED_MAX_SE_PX = 0.05


def _rim_pixels(
    g: np.ndarray,
    bg: np.ndarray | float,
    foot: np.ndarray,
    background_max: float,
    plateau_noise: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """A light's rim pixels for :func:`shaded_sphere_centres`: rows, columns and brightness of the
    pixels of ``foot`` brighter than every background pixel around the blob (``background_max``
    above the background ``bg``, grey levels) and than _SHADED_NOISE_STDS of the plateau's noise,
    as far below saturation and within two pixels of the background (in a colour frame
    :func:`detect_blobs` keeps the grey ones); also the plateau's noise ``plateau_noise`` (grey
    levels) their tolerances follow. The value is the brightness itself, not its excess over ``bg``: the light
    is opaque, its shading replaces the background rather than adds to it."""
    noise = float(plateau_noise)
    lo = max(float(background_max), _SHADED_NOISE_STDS * noise, 0.5)
    above = g - bg
    near_background = cv2.dilate((above <= lo).view(np.uint8), _SHADED_RIM_REACH).view(bool)
    rim = foot & near_background & (above > lo) & (g < 255.0 - max(_SHADED_NOISE_STDS * noise, 0.5))
    ys, xs = np.nonzero(rim)
    return ys, xs, g[ys, xs].astype(float), noise


def _occluder_edge(g: np.ndarray, own: np.ndarray, rgb: np.ndarray | None, plateau_noise: float) -> bool:
    """Whether a coloured occluder's edge touches a light's saturated pixels (``own``, its
    thresholded pixels in the crop ``g``, ``rgb`` the crop's colours): in front of the light,
    where a whole light's rim would fall off (:attr:`Blobs.occluder_edge`). Colour, not noise:
    max - min over R, G, B above eight noise stds (or four levels), at two pixels or more."""
    if rgb is None:
        return False
    noise = float(plateau_noise)
    saturated = (own & (g >= 255.0 - max(_SHADED_NOISE_STDS * noise, 0.5))).view(np.uint8)
    ty, tx = np.nonzero(cv2.dilate(saturated, _TOUCH).view(bool) & ~own)
    tp = rgb[ty, tx].astype(np.int16)
    return np.count_nonzero(tp.max(axis=1) - tp.min(axis=1) > 2.0 * max(_SHADED_NOISE_STDS * noise, 2.0)) >= 2


def shaded_sphere_centres(
    x: np.ndarray,
    y: np.ndarray,
    v: np.ndarray,
    blob: np.ndarray,
    centroids: np.ndarray,
    radii: np.ndarray,
    noise: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Each light's centre from its rim, where the rim is that of a point-sampled shaded sphere
    (Step 1's centroid at the image's own accuracy, issue 10): the centres (m, 2) (the given
    coverage ``centroids`` where not fitted) and which were fitted (m,) bool.

    A point-sampled Lambertian sphere lit from the camera has ``v^2 = a^2 (1 - d^2 / R^2)`` at
    every pixel between the background and saturation (``v`` its brightness, d its distance from
    the centre c), so ``x^2 + y^2 = 2 c_x x + 2 c_y y + K - beta v^2`` with
    ``K = R^2 - |c|^2``, ``beta = R^2 / a^2``: a linear least squares in (c_x, c_y, K, beta) per
    light, all lights' normal equations formed and solved at once. Input: the rim pixels' columns
    ``x``, rows ``y``, brightness ``v`` (grey levels) and blob index ``blob``
    (non-decreasing), and per blob its coverage centroid (the coordinates are taken about it), its
    moment radius ``radii`` and its plateau's ``noise`` (grey levels). Each equation is weighted
    by its pixel's tolerance in rim distance, the model's _SHADED_RIM_PX with the noise's
    ``beta v noise / d`` on top; gross outliers of an unweighted first solve go, then the worst
    pixel beyond three tolerances, one at a time, at most a quarter of them (a noise spike read
    as rim). A fit is kept only when the rim follows the model to its tolerances (rms, and the
    median pixel within three), the centre's standard error is below _SHADED_MAX_SE_PX (enough
    rim, around the centre), the radius is the moment radius within 20 % and the centre within
    half a pixel of the centroid: a smoothed or anti-aliased rim (VTK), a merge of two lights or
    a blob with too little rim keeps its coverage centroid. A rim of four or five pixels (a
    small light, or one an occluder hides in part) is fitted with beta from the frame's fitted
    lights (:func:`_shared_amplitude_centre`)."""
    centroids = np.asarray(centroids, float).reshape(-1, 2)
    m = centroids.shape[0]
    centres, fitted = centroids.copy(), np.zeros(m, bool)
    blob = blob_all = np.asarray(blob, int)
    counts = np.bincount(blob, minlength=m)
    sel = (counts >= _SHADED_MIN_PIXELS)[blob]
    if not sel.any():
        return centres, fitted
    blob = blob[sel]
    groups = np.flatnonzero(counts >= _SHADED_MIN_PIXELS)
    gi = np.searchsorted(groups, blob)  # each pixel's group
    starts = np.searchsorted(gi, np.arange(groups.size))
    c0 = centroids[groups]
    X, Y = np.asarray(x, float)[sel] - c0[gi, 0], np.asarray(y, float)[sel] - c0[gi, 1]
    u = np.asarray(v, float)[sel] / 255.0  # v in units of the full scale balances the equations
    sig = np.asarray(noise, float)[groups][gi] / 255.0
    A = np.empty((X.size, 4))
    A[:, 0], A[:, 1], A[:, 2], A[:, 3] = 2.0 * X, 2.0 * Y, 1.0, -u * u
    b = X * X + Y * Y
    eye = np.eye(4)

    def normal(wk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Aw = A * wk[:, None]
        N = np.add.reduceat(Aw[:, :, None] * Aw[:, None, :], starts)
        # A vanishing regulariser keeps a degenerate group (a rim on a line) from failing the
        # batch; its standard error then refuses it.
        N += 1e-12 * (np.trace(N, axis1=1, axis2=2)[:, None, None] + 1.0) * eye
        return N, np.add.reduceat(Aw * (b * wk)[:, None], starts)

    def solve(wk: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        N, rhs = normal(wk)
        p = np.linalg.solve(N, rhs[..., None])[..., 0]
        P = p[gi]
        d = np.maximum(np.hypot(X - P[:, 0], Y - P[:, 1]), 1e-6)
        wt = 1.0 / (2.0 * d * np.hypot(_SHADED_RIM_PX, np.abs(P[:, 3]) * u * sig / d))
        return p, wt, np.abs(b - np.einsum("ij,ij->i", A, P)) * wt

    def stats(z: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per group: kept count, median and largest kept z, and the pixel of the largest."""
        zz = np.where(keep, z, np.inf)
        order = np.lexsort((zz, gi))
        k = np.add.reduceat(keep.astype(int), starts)
        kk = np.maximum(k, 1)
        zs = zz[order]
        med = 0.5 * (zs[starts + (kk - 1) // 2] + zs[starts + kk // 2])
        worst = order[starts + kk - 1]
        return k, med, z[worst], worst

    n_g = counts[groups]
    budget = n_g // 4
    keep = np.ones(X.size, bool)
    alive = np.ones(groups.size, bool)
    p, w, z = solve(np.ones(X.size))
    # Without noise every tolerance is the model's and the rim's distances are alike: the
    # unweighted solve is the weighted one to within a few percent of its weights, and a rim
    # within three tolerances everywhere is judged on it. Otherwise the gross outliers it shows
    # go before the rim is judged on weighted solves.
    noisy = np.asarray(noise, float)[groups] > 0.0
    looping = noisy | (np.maximum.reduceat(z, starts) > _SHADED_OUTLIER)
    if looping.any():
        # Without noise there are no spikes to drop: half the rim off the model is the rim's.
        alive &= noisy | (2 * np.add.reduceat((z > _SHADED_OUTLIER).astype(np.int32), starts) <= n_g)
        if not alive.any():
            return centres, fitted
        looping &= alive
    if looping.any():
        _, med, _, _ = stats(z, keep)
        keep = ~looping[gi] | (z <= _SHADED_OUTLIER * np.maximum(med, 1.0)[gi])
        done = ~looping
        for it in range(int(budget[looping].max()) + 1):
            k = np.add.reduceat(keep.astype(int), starts)
            alive &= done | ((n_g - k <= budget) & (k >= _SHADED_MIN_PIXELS))
            going = alive & ~done
            if not going.any():
                break
            p, w, z = solve(w * keep)
            k, med, zmax, worst = stats(z, keep)
            if it == 0:
                alive &= ~(going & (med > _SHADED_OUTLIER))
            going &= alive
            done |= going & (zmax <= _SHADED_OUTLIER)
            keep[worst[going & (zmax > _SHADED_OUTLIER)]] = False
        alive &= done
        if not alive.any():
            return centres, fitted
        p, w, z = solve(w * keep)  # the kept pixels' last solve, for every group alike
        alive &= stats(z, keep)[1] <= _SHADED_OUTLIER
    k = np.add.reduceat(keep.astype(int), starts)
    N, _ = normal(w * keep)
    cov = np.linalg.inv(N)
    R2 = p[:, 2] + p[:, 0] ** 2 + p[:, 1] ** 2
    ok = (
        alive
        & (np.add.reduceat(np.where(keep, z * z, 0.0), starts) <= k)  # rms within one tolerance
        & (p[:, 3] > 0.0)
        & (R2 > 0.0)
        & (
            np.abs(np.sqrt(np.maximum(R2, 0.0)) / np.maximum(np.asarray(radii, float)[groups], 1e-6) - 1.0)
            <= _SHADED_RADIUS_TOL
        )
        & (np.hypot(p[:, 0], p[:, 1]) <= _SHADED_MAX_SHIFT_PX)
        & (np.sqrt(np.maximum(cov[:, 0, 0] + cov[:, 1, 1], 0.0)) <= _SHADED_MAX_SE_PX)
    )
    centres[groups[ok]] = c0[ok] + p[ok, :2]
    fitted[groups[ok]] = True
    alphas = p[ok, 3] / R2[ok]
    alpha = float(np.median(alphas)) if alphas.size >= 3 else 0.0
    if alpha > 0.0 and np.all(np.abs(alphas / alpha - 1.0) <= _SHADED_SHARED_SPREAD) and not fitted.all():
        # The lights of a frame are alike (one material, one lamp at the camera), as three or more
        # fitted ones show: their 1 / a^2 and their radius over the moment radius, for the rims
        # too small for four unknowns.
        ratio = float(np.median(np.sqrt(R2[ok]) / np.asarray(radii, float)[groups[ok]]))
        for j in np.flatnonzero(~fitted & (counts >= _SHADED_MIN_PIXELS_SHARED)):
            c = _shared_amplitude_centre(
                x, y, v, blob_all == j, centroids[j], float(radii[j]), float(noise[j]), alpha, ratio
            )
            if c is not None:
                centres[j], fitted[j] = c, True
    return centres, fitted


def _shared_amplitude_centre(
    x: np.ndarray,
    y: np.ndarray,
    v: np.ndarray,
    sel: np.ndarray,
    centroid: np.ndarray,
    radius_px: float,
    noise: float,
    alpha: float,
    ratio: float,
) -> np.ndarray | None:
    """One light's centre from a rim of too few pixels for the four unknowns of
    :func:`shaded_sphere_centres` (a small light, or one whose rim an occluder hides in part),
    with the frame's other lights' ``alpha`` = 1 / a^2 (per full-scale brightness squared):
    ``beta = alpha R^2`` leaves (c_x, c_y, K) linear, R^2 = K + |c|^2 taken from the last solve
    (from ``ratio`` times the moment radius first; a 1 % error in beta moves a rim distance by
    ~0.002 px). Kept on the same tests, every pixel within three tolerances; else None."""
    X = np.asarray(x, float)[sel] - float(centroid[0])
    Y = np.asarray(y, float)[sel] - float(centroid[1])
    u = np.asarray(v, float)[sel] / 255.0
    A = np.column_stack((2.0 * X, 2.0 * Y, np.ones(X.size)))
    R2 = (ratio * radius_px) ** 2
    w = np.ones(X.size)
    for _ in range(3):
        beta = alpha * R2
        b = X * X + Y * Y + beta * u * u
        Aw = A * w[:, None]
        try:
            N_inv = np.linalg.inv(Aw.T @ Aw)
        except np.linalg.LinAlgError:
            return None
        cx, cy, K = N_inv @ (Aw.T @ (b * w))
        R2 = K + cx * cx + cy * cy
        if not R2 > 0.0:
            return None
        d = np.maximum(np.hypot(X - cx, Y - cy), 1e-6)
        w = 1.0 / (2.0 * d * np.hypot(_SHADED_RIM_PX, beta * u * (noise / 255.0) / d))
    z = np.abs(b - A @ np.array([cx, cy, K])) * w
    Aw = A * w[:, None]
    try:
        cov = np.linalg.inv(Aw.T @ Aw)
    except np.linalg.LinAlgError:
        return None
    if (
        float(z.max()) > _SHADED_OUTLIER
        or float(z @ z) > z.size
        or abs(np.sqrt(R2) / max(radius_px, 1e-6) - 1.0) > _SHADED_RADIUS_TOL
        or np.hypot(cx, cy) > _SHADED_MAX_SHIFT_PX
        or np.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)) > _SHADED_MAX_SE_PX
    ):
        return None
    return np.array([cx + float(centroid[0]), cy + float(centroid[1])])


# An anti-aliased light (RenderEngineVtk: each pixel point-sampled, then FXAA's blend across every
# high-contrast edge) has no point-sampled rim to fit, and its coverage centroid keeps part of the
# raster's error (0.053 px RMS at 9 px of radius, 0.10 px at 4.5 px, over the lights of rendered
# runs of the robustness family). Its half-coverage outline (half_coverage_points) is the edge
# itself where the blend is the pixels' coverage (exactly for an area-sampled edge), and FXAA
# leaves it rough by ~0.1 px RMS (median over those lights; the most 0.16 px): a pixel-level fact,
# the tolerance _EDGE_RIM_PX of a circle fitted to it (its centre: 0.050 and 0.089 px RMS there;
# bench_light_centroid.py). A cut (the object, the arm, the rod) replaces an arc of the outline by
# its own edge, up to a pixel or more inside the circle; the robust fit gives it no weight beyond
# _EDGE_OUTLIER tolerances (Tukey's biweight, 95 % efficient on Gaussian residuals), so it keeps
# the centre of the arc that is the light's, and the distance between the plain and the robust
# fits' centres reads the cut (Blobs.edge_shift). A tolerance of 0.1 px flags ~2 % of whole lights
# at 640 x 480 (their roughness reaches 0.45 px); 0.15 px lets a cut that biases the centre by
# 0.21 px through (lights_offset's light 3): 0.12 px flags neither.
_EDGE_RIM_PX = 0.12
_EDGE_OUTLIER = 4.685
_EDGE_ITERATIONS = 3
# Three unknowns (c_x, c_y, K); a fit whose inliers are fewer than three quarters of its points is
# not of one circle (two lights merged, a light half hidden): the coverage centroid is kept.
_EDGE_MIN_POINTS = 8
_EDGE_MIN_INLIERS = 0.75
# The robust fit moves the centre by ~0.1-0.3 of the bias the cut left in the plain fit (VTK
# frames of lights_offset's light 3, which the object cuts, and of the rod's sweep over a light at
# 320 x 240 and at 6 m). Whole lights' roughness moves it by up to ~1.3 tolerances over the root of
# their number of points at 9 px of radius, ~2.3 at 4.5 px (the 99th percentiles over rendered
# runs): FXAA's endpoint search spans up to 12 px along an edge, so its pattern along the outline
# of a smaller light is correlated over a growing share of it, and the allowance (Blobs.
# edge_spread) grows as _FXAA_SPAN_PX / r below that radius. cut_flags allows
# _EDGE_SHIFT_PER_BIAS of the bias Step 1 tolerates, or that spread if more.
_FXAA_SPAN_PX = 12.0
_EDGE_SHIFT_PER_BIAS = 0.2


# edge_circle_centres' normal matrix from its six distinct sums.
_NORMAL_AT = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])
try:  # np.linalg.solve's own gufunc (the same LU, the same values), if this numpy has it
    from numpy.linalg._umath_linalg import solve as _lu_solve
except ImportError:  # pragma: no cover
    _lu_solve = None
try:  # np.einsum's kernel, which np.einsum calls without an optimize path
    from numpy._core._multiarray_umath import c_einsum as _c_einsum
except ImportError:  # pragma: no cover
    _c_einsum = np.einsum


def _solve_normal(S: np.ndarray) -> list[tuple[float, float, float]]:
    """:func:`edge_circle_centres`' systems from their nine sums per light (``S`` (g, 9): the six
    distinct entries of the symmetric matrix, then the right-hand side) by LU, with a vanishing
    regulariser when one is singular: it keeps a degenerate light from failing the batch, and its
    fit is refused afterwards."""
    N, rhs = S[:, _NORMAL_AT].reshape(-1, 3, 3), S[:, 6:, None]
    try:
        p = np.linalg.solve(N, rhs)[..., 0]
    except np.linalg.LinAlgError:
        N = N + 1e-12 * (np.trace(N, axis1=1, axis2=2)[:, None, None] + 1.0) * np.eye(3)
        p = np.linalg.solve(N, rhs)[..., 0]
    return [tuple(v) for v in p.tolist()]


def half_coverage_points(weights: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel points of each blob's outline from its coverage weights (:func:`detect_blobs`,
    one crop per blob): columns and rows (each in its own crop's coordinates) and the blob's index,
    one point between each pair of 4-neighbours on either side of 1/2 (the light's outline in an
    anti-aliased frame, :func:`edge_circle_centres`). Where an edge crosses a row between an
    inside pixel ``j`` (weight ``a``) and an outside one ``j + 1`` (``b``), the edge is at
    ``j - 1/2 + a + b``: exact for an area-sampled edge across the row (one of the two pixels is
    partly covered, the other whole or empty), where interpolating to the level 1/2 between the
    pixel centres is off by up to 1/8 px. All crops are stacked into one array (a row and a column
    of zeros between them, so that no pair spans two), two passes for every blob at once."""
    heights = [w.shape[0] + 1 for w in weights]
    row0 = np.array([0, *itertools.accumulate(heights[:-1])])
    stack = np.zeros((sum(heights), max(w.shape[1] for w in weights) + 1), np.float32)
    for w, r in zip(weights, row0.tolist(), strict=True):
        stack[r : r + w.shape[0], : w.shape[1]] = w
    return _stack_outline_points(stack, row0, np.repeat(np.arange(len(heights)), heights))


def _layers_outline_points(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`half_coverage_points` of the crops of a (k, hb, wb) stack of coverage weights
    (:func:`_stacked_measures`', each crop at its layer's top-left corner, zeros around), each of
    whose outermost pixels weighs 1/2 or less: then no pair at a crop's edge crosses 1/2, and the
    points are those of the crops' own list, each the same sum, stacked without a copy per crop."""
    k, hb, wb = weights.shape
    return _stack_outline_points(
        weights.astype(np.float32).reshape(k * hb, wb), np.arange(0, k * hb, hb), np.repeat(np.arange(k), hb)
    )


def _stack_outline_points(
    stack: np.ndarray, row0: np.ndarray, row_blob: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`half_coverage_points` of a float32 stack of crops, each crop's first row ``row0``
    and each row's crop ``row_blob``."""
    inside = stack > 0.5
    # (The pairs' pixels gathered from the flat stack by take: the values of the 2-d selections
    # by row and column, for a fraction of their cost.)
    flat, inside_flat, width = stack.ravel(), inside.ravel(), stack.shape[1]
    xs, ys, rows = [], [], []
    for horizontal, lo, hi in _NEIGHBOUR_PAIRS:
        crossing = inside[lo] != inside[hi]
        # (A 1-d nonzero and divmod: the same indices, a fraction of a 2-d nonzero's cost.)
        k = crossing.ravel().nonzero()[0]
        r, c = np.divmod(k, crossing.shape[1])
        if not horizontal:
            # A pair from the zero row under a crop to the next crop's first row spans two crops:
            # where the image's top edge clips that crop (its first row inside), the point went to
            # the crop above, an outlier in that light's outline circle. No crop's points depend
            # on another's.
            same = row_blob.take(r) == row_blob.take(r + 1)
            if not _all(same):
                k, r, c = k[same], r[same], c[same]
        # Each pair's first pixel in the flat stack (a row of the horizontal pairs is one shorter
        # than the stack's) and its neighbour, the next pixel or the next row's.
        f = k + r if horizontal else k
        ab = flat.take(f) + flat.take(f + (1 if horizontal else width))
        # Falling from inside to outside, the edge is as far past the inside pixel's far side as
        # the two weights' excess over one; rising, as far before the inside pixel.
        e = np.where(inside_flat.take(f), ab - 0.5, 1.5 - ab)
        xs.append(c + e if horizontal else c.astype(float))
        ys.append(r.astype(float) if horizontal else r + e)
        rows.append(r)
    x, y = np.concatenate(xs), np.concatenate(ys)
    # Each stacked row's blob, looked up (the rows of a blob are consecutive).
    blob = row_blob.take(np.concatenate(rows))
    order = np.argsort(blob, kind="stable")
    return x.take(order), (y - row0.take(blob)).take(order), blob.take(order)


# half_coverage_points' two passes: 4-neighbours along the rows, then along the columns.
_NEIGHBOUR_PAIRS = (
    (True, (slice(None), slice(None, -1)), (slice(None), slice(1, None))),
    (False, (slice(None, -1),), (slice(1, None),)),
)


def edge_circle_centres(
    x: np.ndarray,
    y: np.ndarray,
    blob: np.ndarray,
    centroids: np.ndarray,
    radii: np.ndarray,
    weight_noise: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each light's centre from its half-coverage contour (Step 1 in an anti-aliased frame, issue
    10): the centres (m, 2) (the given coverage ``centroids`` where not fitted), which were fitted
    (m,) bool, how far the robust fit's centre is from the plain one's (m,) px and how far a whole
    light's roughness moves it (m,) px, the tolerance over the root of the number of points (both
    0 where not fitted; :attr:`Blobs.edge_shift`, :attr:`Blobs.edge_spread`).

    The contour points ``x``, ``y`` (:func:`half_coverage_points`, image coordinates) of blob
    ``blob`` are fitted with a circle ``x^2 + y^2 = 2 c_x x + 2 c_y y + K`` (a
    linear least squares per light, every light's normal equations solved at once), then by
    iteratively reweighted least squares with Tukey's biweight of the distance to the circle at a
    tolerance of _EDGE_RIM_PX px (with the noise's ``weight_noise`` per unit of coverage, over a
    rim about a pixel wide, on top). Kept where at least three quarters of the points are inliers,
    the radius is the moment radius ``radii`` within 20 % and the centre within half a pixel of the
    coverage centroid (as :func:`shaded_sphere_centres` asks)."""
    centroids = np.asarray(centroids, float).reshape(-1, 2)
    m = centroids.shape[0]
    blob = np.asarray(blob, int)
    counts = np.bincount(blob, minlength=m)
    enough = counts >= _EDGE_MIN_POINTS
    x, y = np.asarray(x, float), np.asarray(y, float)
    # (The ufuncs' reductions for .all / .max / .sum, and no selection by every index: the same
    # values for fewer calls' overhead on five lights.)
    if _all(enough):  # the usual frame: no light to leave out
        groups, gi, n_g, c0 = np.arange(m), blob, counts, centroids
    else:
        groups = np.flatnonzero(enough)
        if groups.size == 0:
            return centroids.copy(), np.zeros(m, bool), np.zeros(m), np.zeros(m)
        sel = enough[blob]
        gi, x, y = np.searchsorted(groups, blob[sel]), x[sel], y[sel]
        n_g, c0 = counts[groups], centroids[groups]
    g = groups.size
    # One row per light, padded: every sum below is one reduction over the rows (the points come
    # by blob, so the row-major cells of the mask are theirs in order).
    nmax = int(np.maximum.reduce(n_g))
    cells = np.arange(nmax) < n_g[:, None]
    # The normal equations of [2x 2y 1] p = x^2 + y^2 (a symmetric matrix: six distinct sums) and
    # their right-hand side are nine weighted sums per light, their powers of two folded in
    # (exactly: a product by 2 or 4 is not rounded, nor is (4a + 4b) / 4 against a + b).
    prods = np.zeros((9, g, nmax))
    x2, y2, real, b = prods[2], prods[4], prods[5], prods[8]
    x2[cells] = 2.0 * (x - c0[gi, 0])
    y2[cells] = 2.0 * (y - c0[gi, 1])
    real[cells] = 1.0
    np.multiply(x2, x2, out=prods[0])
    np.multiply(x2, y2, out=prods[1])
    np.multiply(y2, y2, out=prods[3])
    np.add(prods[0], prods[3], out=b)
    b *= 0.25
    np.multiply(x2, b, out=prods[6])
    np.multiply(y2, b, out=prods[7])
    # The padding is put far off every circle: the biweight gives it no weight and no inlier.
    Z = np.where(cells, 0.5 * x2 + 0.5j * y2, 1e6)

    def solve(wk: np.ndarray) -> np.ndarray:
        """Each light's (c_x, c_y, K) (g, 3), by LAPACK's LU as np.linalg.solve (its gufunc called
        directly: the wrapper's checks are most of the cost on a few 3 x 3 systems)."""
        # (np.einsum's own kernel, without its wrapper; not matmul: BLAS threads stall on a busy
        # machine)
        S = _c_einsum("gn,kgn->gk", wk, prods)
        if _lu_solve is not None:
            # (take: the fancy index's values, without its overhead)
            p = _lu_solve(S.take(_NORMAL_AT, axis=1).reshape(-1, 3, 3), S[:, 6:, None], signature="dd->d")[..., 0]
            if _all(np.isfinite(p), axis=None):
                return p
        # A singular system (its gufunc gives NaN) goes through np.linalg.solve, which raises.
        return np.array(_solve_normal(S), float).reshape(g, 3)

    centre = np.empty(g, complex)
    # (A view of it as (g, 2) floats: the centres written in place, the same values as complex(x, y).)
    centre_xy = centre.view(float).reshape(g, 2)

    def distance(p: np.ndarray) -> np.ndarray:
        """Each point's distance (px) to its light's circle, in units of the biweight's reach."""
        centre_xy[...] = p[:, :2]
        d = np.abs(Z - centre[:, None])
        # (math.sqrt's and max's values, elementwise: IEEE's square root is exact to the rounding)
        r = p[:, 0] * p[:, 0]
        r += p[:, 1] * p[:, 1]
        r += p[:, 2]
        np.maximum(r, 0.0, out=r)
        d -= np.sqrt(r, out=r)[:, None]
        d *= scale
        return d

    tol = np.hypot(_EDGE_RIM_PX, np.asarray(weight_noise, float)[groups])
    scale = (1.0 / (_EDGE_OUTLIER * tol))[:, None]
    with np.errstate(invalid="ignore"):  # (a singular system's NaN is caught in solve)
        plain = p = solve(real)
        z = distance(p)
        for _ in range(_EDGE_ITERATIONS):
            # The algebraic residual is 2 R times the distance (to first order), alike within a
            # light: the biweight of the distance weighs it as it would the geometric fit.
            wk = z * z
            np.subtract(1.0, wk, out=wk)
            np.maximum(wk, 0.0, out=wk)
            wk *= wk
            p = solve(wk)
            z = distance(p)
    R2 = p[:, 2] + p[:, 0] ** 2 + p[:, 1] ** 2
    ok = (
        (np.add.reduce(np.abs(z) < 1.0, axis=1) >= _EDGE_MIN_INLIERS * n_g)
        & (R2 > 0.0)
        & (np.abs(np.sqrt(np.maximum(R2, 0.0)) / np.maximum(np.asarray(radii, float)[groups], 1e-6) - 1.0) <= 0.2)
        & (np.hypot(p[:, 0], p[:, 1]) <= _SHADED_MAX_SHIFT_PX)
        & _all(np.isfinite(p), axis=1)
    )
    # A whole light's roughness moves the robust centre by up to about one tolerance over the root
    # of the number of points, more on a light smaller than FXAA's blend spans (_FXAA_SPAN_PX).
    R = np.sqrt(np.maximum(R2, 1e-12))
    if g == m and _all(ok):  # the usual frame: every light fitted, nothing to select
        shift = np.hypot(p[:, 0] - plain[:, 0], p[:, 1] - plain[:, 1])
        return c0 + p[:, :2], ok, shift, tol / np.sqrt(n_g) * np.maximum(1.0, _FXAA_SPAN_PX / R)
    centres, fitted, shift, spread = centroids.copy(), np.zeros(m, bool), np.zeros(m), np.zeros(m)
    centres[groups[ok]] = c0[ok] + p[ok, :2]
    fitted[groups[ok]] = True
    shift[groups[ok]] = np.hypot(p[ok, 0] - plain[ok, 0], p[ok, 1] - plain[ok, 1])
    spread[groups[ok]] = (tol / np.sqrt(n_g) * np.maximum(1.0, _FXAA_SPAN_PX / R))[ok]
    return centres, fitted, shift, spread


# The FXAA fit's start: the shading's amplitude over saturation (the fit finds it: 2-4 for the
# lights of the shipped scenes) and the sphere's radius from the half-coverage outline's, the
# radius of the half level of that shading, sqrt(1 - 1 / (4 a^2)) of the sphere's.
_FXAA_START_AMPLITUDE = 3.0
# A fit explains its light as one seen through FXAA where its residual is within this many times
# the floor of fxaa._RESIDUAL_FLOOR plus the image's noise (VTK's whole lights: 1-3 grey levels
# RMS over their band, 99 % below 3.1 at 4.5 px of radius; an area-sampled disc, a sensor's or a
# synthetic one, 5-18; a light the object's edge or the rod reaches into, 10-15). A plausible fit
# has the outline's radius within _SHADED_RADIUS_TOL and its centre within _SHADED_MAX_SHIFT_PX
# of the outline circle's.
_FXAA_MAX_RESIDUAL = 2.0
# The half-coverage outline's circle's error budget under VTK: three quarters of the 0.2 px a
# valid light may be off, the rest left to the noise (tracking.MOTION_OUTLINE_ERROR_PX reads it).
OUTLINE_ERROR_PX = 0.15


def fxaa_centres(
    centres: np.ndarray,
    fit: np.ndarray,
    crops: list[tuple],
    ox: np.ndarray,
    oy: np.ndarray,
    ex: np.ndarray,
    ey: np.ndarray,
    eb: np.ndarray,
    noise: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The centres (m, 2) with those of the ``fit`` lights (their half-coverage outline one
    circle, :func:`edge_circle_centres`) refined by the FXAA fit
    (:func:`tanview_drake.vision.fxaa.fxaa_sphere_centres`) where it is kept (_FXAA_MAX_RESIDUAL).
    ``crops`` are :func:`detect_blobs`' per blob (brightness, own pixels, colour, noise), ``ox``,
    ``oy`` their origins, ``ex``, ``ey``, ``eb`` the outline points (image coordinates) and their
    blob (:func:`half_coverage_points`), ``noise`` each blob's background noise (grey levels).
    Also which were refined (:attr:`Blobs.fxaa_fit`) and which cannot be placed to
    OUTLINE_ERROR_PX (:attr:`Blobs.fxaa_doubt`). The frame is one of FXAA'd lights where two
    or more fits explain their lights to within _FXAA_MAX_RESIDUAL; then every fit whose radius
    and centre are plausible is kept, whatever its residual (another surface's edge blended with
    the rim, which the robust steps leave out: its fit is still nearer than the outline's circle,
    0.03-0.06 px against 0.13 px for the lights by the object's silhouette at 320 x 240); else
    none is (a sensor's frame, a synthetic one: the outline's circle is exact there)."""
    j = np.flatnonzero(fit)
    # The image's noise is one for every light (a sensor's, ImageNoise's): the median over the
    # blobs, where a light's own ring may hold another surface's edge that its robust plane fit
    # leaves as spread (the rod across it read as 10 grey levels of noise).
    noise = np.full(len(noise), _finite_median(np.asarray(noise, float))) if len(noise) >= 3 else noise
    lumas = []
    for k in j:
        g, _, rgb, _ = crops[k]
        lumas.append((rgb @ LUMA if rgb is not None else g) / 255.0)
    origin = np.column_stack((ox[j], oy[j])).astype(float)
    a0 = _FXAA_START_AMPLITUDE
    r_half = np.array([_finite_median(np.hypot(ex[eb == k] - centres[k, 0], ey[eb == k] - centres[k, 1])) for k in j])
    c, R, rms, _, _, beside = fxaa_sphere_centres(
        lumas, centres[j] - origin, r_half / np.sqrt(1.0 - 0.25 / a0**2), a0, noise[j]
    )
    plausible = (
        np.all(np.isfinite(c), axis=1)
        & (np.abs(R / np.maximum(r_half, 1e-6) - 1.0) <= _SHADED_RADIUS_TOL)
        & (np.hypot(*(c + origin - centres[j]).T) <= _SHADED_MAX_SHIFT_PX)
    )
    out, kept, doubt = centres.copy(), np.zeros(len(centres), bool), np.zeros(len(centres), bool)
    if np.count_nonzero(plausible & (rms <= _FXAA_MAX_RESIDUAL * (_FXAA_RESIDUAL_FLOOR + noise[j]))) < (
        _POINT_SAMPLED_LIGHTS
    ):
        return out, kept, doubt
    # Under noise the robust steps' scale is the noise's, and another surface's edge blended with
    # the rim (the rod across it, the object's silhouette behind it) is no longer left out, nor is
    # the background fitted beside it the surface's rather than the noise's: such a fit was 0.19-0.25
    # px off at 8 grey levels and 320 x 240 (0.11-0.13 px without noise), the outline's circle
    # 0.03-0.09 px. A light beside another surface keeps its outline's circle there, and is judged
    # by it (cut_flags' edge-shift test, as in a frame without the fit). Where the frame's noise
    # reads 0 (the rings' median), as before; a noise-free frame whose rings mostly hold other
    # surfaces' edges reads some spread there, and its fits beside them go too (res_320x240 0.195
    # -> 0.179 px, the worst valid light over the run).
    # Where the fit and the outline's circle (two estimates of the centre, one from the rim's
    # shading, one from its half-coverage contour) agree within the outline's own error budget
    # OUTLINE_ERROR_PX, the fit is kept beside a surface too: it is the better of the two there
    # (noise_5_res_320x240 under VTK, light 4 by the silhouette: 0.044 px RMS against the
    # outline's 0.068, 95% of its frames); where they disagree by more, one of them is off by
    # more than that budget and the image cannot say which: the light is doubted (cut_flags),
    # every sample of that run's and of 8 grey levels' over 0.2 px among them.
    beside_noise = (noise[j] > 0.0) & (beside > 0.0)
    agree = np.hypot(*(c + origin - centres[j]).T) <= OUTLINE_ERROR_PX
    use = plausible & (~beside_noise | agree)
    out[j[use]] = c[use] + origin[use]
    kept[j[use]] = True
    doubt[j[plausible & beside_noise & ~agree]] = True
    return out, kept, doubt


def _plateau(g: np.ndarray, own: np.ndarray) -> tuple[float, float]:
    """A light's plateau level and the noise on it, from its core (its thresholded pixels less a
    one-pixel rim): the level is a high percentile (not the noisy maximum), the noise the robust
    spread below it. Saturated and noise-free: (255, 0)."""
    own8 = own.view(np.uint8)
    core = cv2.erode(own8, _TOUCH)  # 0 / 1 in, 0 / 1 out
    mask = core if cv2.countNonZero(core) >= 5 else own8
    # (The extremes over the mask: the values of the selection's, which only a noisy plateau needs.)
    lo, hi = cv2.minMaxLoc(g, mask)[:2]
    if lo == hi:  # a saturated light without noise: nothing to estimate
        return float(lo), 0.0
    return _plateau_spread(g[mask.view(bool)])


def _plateau_spread(v: np.ndarray) -> tuple[float, float]:
    """:func:`_plateau`'s level and noise from the core's values ``v`` (float32; selections by
    partition: their order does not matter)."""
    k = int(0.9 * (v.size - 1))
    level = float(np.partition(v, k)[k])
    dev = np.abs(v - level)
    spread = 1.4826 * float(np.partition(dev, dev.size // 2)[dev.size // 2])
    return level, spread if spread >= 1.0 else 0.0


def _local_background(
    g: np.ndarray, plane: np.ndarray | float, inside: np.ndarray, noise: float, cap: float
) -> np.ndarray | float:
    """The background under each pixel of a light's footprint: the fitted plane plus the residual
    (image minus plane) of the nearest pixel outside the footprint. A plane cannot follow the
    step where the light sits on an edge of the object or the arm; the nearest outside pixel can,
    and on a smooth ramp its residual is ~0, so the plane's unbiased fit is kept there. Under
    noise the outside residuals are first averaged over 3 x 3 (outside pixels only)."""
    out = ~inside
    if not out.any():
        return plane
    resid = (g - plane).astype(np.float32, copy=False)
    resid[inside] = 0.0
    if float(np.abs(resid).max()) < 1.0:  # the plane explains the ring (e.g. black): done
        return np.minimum(plane, cap)
    if noise > 0:
        w = out.astype(np.float32)
        resid = cv2.boxFilter(resid, -1, (3, 3), normalize=False) / np.maximum(
            cv2.boxFilter(w, -1, (3, 3), normalize=False), 1e-6
        )
    # The exact Euclidean transform gives every pixel the index of the outside pixel nearest to it
    # (single-threaded: OpenCV's threaded transform stalls for milliseconds on a busy machine).
    iy, ix = ndimage.distance_transform_edt(inside, return_distances=False, return_indices=True)
    return np.minimum(plane + resid[iy, ix], cap)


def _ring(a: np.ndarray) -> np.ndarray:
    """The outermost pixels of a crop, as one flat array."""
    return np.concatenate((a[0], a[-1], a[1:-1, 0], a[1:-1, -1]))


def _median(v: np.ndarray) -> float:
    """np.median of a 1-d array by partition (a fraction of np.median's overhead on small rings)."""
    n = v.size
    k = n // 2
    if n % 2:
        return float(np.partition(v, k)[k])
    p = np.partition(v, (k - 1, k))
    return 0.5 * float(p[k - 1] + p[k])


def _finite_median(v: np.ndarray) -> float:
    """np.median of a 1-d array, by partition where every entry is finite (the tracker takes a
    few a frame: np.median's overhead is most of their cost)."""
    return _median(v) if _all(np.isfinite(v), axis=None) else float(np.median(v))


def _background_plane(g: np.ndarray, components: np.ndarray, thr: int) -> tuple[np.ndarray | float, float]:
    """Background under a blob and its noise: a plane a + b x + c y fitted to the crop's outer
    ring of pixels (those not in any component), with one outlier-rejection pass (an edge of the
    object or the rod crossing the ring); falls back to the ring median with fewer than 8 pixels.
    Returns the plane (crop-shaped array or scalar, capped at ``0.9 * thr``) and the robust std
    (1.4826 MAD, grey levels) of the ring about it, the noise the weights are matched to."""
    h, w = g.shape
    keep = ~_ring(components)
    v = _ring(g)[keep].astype(np.float64)
    cap = 0.9 * thr
    if v.size < 8:
        return min(_median(v) if v.size else 0.0, cap), 0.0
    if v.max() - v.min() < 1.0:  # flat (e.g. black): no fit needed
        return min(float(v.mean()), cap), 0.0
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    A = np.column_stack([np.ones_like(v), _ring(cols)[keep], _ring(rows)[keep]])

    def fit(Am: np.ndarray, vm: np.ndarray) -> np.ndarray:
        return np.linalg.solve(Am.T @ Am + 1e-9 * np.eye(3), Am.T @ vm)

    coef = fit(A, v)
    r = v - A @ coef
    ar = np.abs(r)
    ok = ar <= 4.0 * (_median(ar) + 0.5)
    if 8 <= ok.sum() < v.size:
        coef = fit(A[ok], v[ok])
        r = v[ok] - A[ok] @ coef
    # Quantisation alone (uint8) leaves a MAD of ~0.25 on a clean ramp: below one grey level
    # there is no noise to match.
    noise = 1.4826 * _median(np.abs(r - _median(r)))
    noise = noise if noise >= 1.0 else 0.0
    plane = coef[0] + coef[1] * cols[0][None, :] + coef[2] * rows[:, :1]
    return np.minimum(plane, cap), noise


# A ring is clipped at black where this share of its brightness (min over R, G, B) is 0: the MAD
# reads the quartiles about the median, so once a quarter of the ring sits at the clip it no longer
# measures the noise (on black, max(0, N(0, s)) per channel, the minimum is 0 with probability 7/8).
_CLIPPED_SHARE = 0.25
# The censored fit reads the empirical CDF where it is neither the clip's nor the tail's: its
# levels whose share is within these bounds (above the upper one a surface crossing the ring, or a
# few pixels of the light's own blend, would bend the tail).
_CDF_LO, _CDF_HI = 0.02, 0.9
# One background's noise: no more than this share of a ring's pixels beyond this many stds in its
# brightest channel (1e-4 of them for three channels of Gaussian noise; the fit's own error of up
# to ~20 % leaves 2e-3).
_TAIL_STDS = 4.0
_TAIL_SHARE = 0.02
# censored_noise_std's histogram offsets per channel and level centres (k + 1/2 for level k).
_CHANNEL_OFFSETS = 256 * np.arange(4)
_LEVELS = np.arange(255) + 0.5


def _min3_mad_std() -> float:
    """1.4826 MAD of the minimum of three standard normals (0.7406): what :func:`_background_plane`
    reads on an unclipped ring of the brightness image (min over R, G, B) for channel noise of
    std 1. (Roots of the minimum's CDF, 1 - Phi(-x)^3: its median, then the half-width holding
    half its mass about it.)"""

    def cdf(x: float) -> float:
        return 1.0 - float(special.ndtr(-x)) ** 3

    med = optimize.brentq(lambda x: cdf(x) - 0.5, -5.0, 5.0, xtol=1e-14)
    return 1.4826 * optimize.brentq(lambda d: cdf(med + d) - cdf(med - d) - 0.5, 0.0, 5.0, xtol=1e-14)


_MIN3_MAD_STD = _min3_mad_std()


def censored_noise_std(values: np.ndarray) -> float:
    """The std (grey levels) of Gaussian noise on integer levels rounded and clipped to [0, 255]
    (a sensor's output, ImageNoise's), from samples ``values`` (n,) or (n, c): c channels of one
    background, each its own level, one std. For a channel at level b, the share of samples at or
    below level k is Phi((k + 1/2 - b) / s) at every k the clip leaves (the clip at 0 holds the
    share below 1/2, not its values): the censored normal's quantiles above the clipped share are
    the normal's. So the probits of the empirical CDF are a line in k of slope 1 / s, fitted by
    weighted least squares (each level's weight its probit's binomial precision) over the levels
    whose share is within _CDF_LO and _CDF_HI, one intercept per channel. 0 where no two levels of
    a channel are (noise-free, or under a grey level).

    Written here rather than scipy.stats.norm.fit on CensoredData (the censored maximum likelihood):
    that iterates, about 19 ms for one ring against 0.05 ms for this closed-form line, and the
    tracker reads a ring per light per frame at 30 Hz."""
    v = np.asarray(values)
    v = v.reshape(v.shape[0], -1) if v.ndim else v.reshape(1, 1)
    n, c = v.shape
    if n == 0:
        return 0.0
    # One histogram for every channel (channel ch's levels at 256 ch + level), read up to the
    # highest level whose share is within _CDF_HI in some channel (the others are never used).
    counts = np.bincount((v.astype(np.intp) + _CHANNEL_OFFSETS[:c]).ravel(), minlength=256 * c).reshape(c, 256)
    F = np.cumsum(counts[:, :255], axis=1) * (1.0 / n)
    top = int(np.count_nonzero(F <= _CDF_HI, axis=1).max())  # (F rises: its levels below are those)
    F, counts = F[:, :top], counts[:, :top]
    # Only the levels up to the first empty one above the lowest: one background's noise fills
    # every level it spans, another surface's levels lie beyond a gap.
    use = (F >= _CDF_LO) & (F <= _CDF_HI) & np.logical_and.accumulate((counts > 0) | (F == 0.0), axis=1)
    use &= np.count_nonzero(use, axis=1)[:, None] >= 2
    if not use.any():
        return 0.0
    Fu = np.where(use, F, 0.5)
    z = special.ndtri(Fu)
    # Each level's weight: its probit's binomial precision, n phi(z)^2 / (F (1 - F)), constants
    # dropped; the shared slope about each channel's weighted means (its own intercept).
    w = np.where(use, np.exp(-z * z) / (Fu * (1.0 - Fu)), 0.0)
    sw = np.maximum(w.sum(axis=1, keepdims=True), 1e-300)
    levels = _LEVELS[:top]
    dx = levels - (w @ levels)[:, None] / sw
    dz = z - (w * z).sum(axis=1, keepdims=True) / sw
    wdx = w * dx
    slope = float(np.vdot(wdx, dz)) / max(float(np.vdot(wdx, dx)), 1e-12)
    return 1.0 / slope if slope > 0.0 else 0.0


def _unclipped_noise(g: np.ndarray, rgb: np.ndarray | None, components: np.ndarray, noise: float) -> float:
    """The ring's noise (grey levels, on the brightness image) where :func:`_background_plane`'s
    MAD cannot read it: a ring clipped at black (_CLIPPED_SHARE) reads ~0 there, every noise-scaled
    gate then is the noise-free one (the FXAA fit refused under noise: small lights on black fell
    back to their outline's circle). There the channels' std comes from the censored normal
    (:func:`censored_noise_std`, on every channel's ring: half of a black channel's samples are
    unclipped, against an eighth of the minimum's), given as the MAD would read it unclipped (the
    minimum of three channels: _MIN3_MAD_STD of theirs). Elsewhere ``noise``, the MAD's, as it is."""
    keep = ~_ring(components)
    ring = _ring(g)[keep]
    if ring.size < 8 or np.count_nonzero(ring == 0) < _CLIPPED_SHARE * ring.size:
        return noise
    channels = ring if rgb is None else _ring(rgb)[keep]
    s = censored_noise_std(channels)
    # One dark background's noise reaches _TAIL_STDS stds on a few pixels only; a ring that another
    # surface crosses (the object's edge, the rod) is not one, and the censored fit would read that
    # surface's levels as noise (hundreds of grey levels): there the MAD's reading stands.
    brightest = channels if rgb is None else channels.max(axis=1)
    if s <= 0.0 or np.count_nonzero(brightest > _TAIL_STDS * s + 0.5) > _TAIL_SHARE * ring.size:
        return noise
    s = s if rgb is None else _MIN3_MAD_STD * s
    # (As the MAD's: below one grey level there is no noise to match.)
    return max(noise, s) if s >= 1.0 else noise


# Up to this many blobs, the leave-one-out medians are taken in Python floats (numpy's overhead on
# a few values is most of their cost; the same values).
_FEW_BLOBS = 32


def _medians_of_others_few(vals: list[float]) -> list[float]:
    """:func:`_median_of_others` of a few finite values: one sort, each value's rank by bisection
    (a tie's rank does not matter: dropping either of two equal values leaves the same rest)."""
    srt = sorted(vals)
    m = len(srt)
    n = m - 1
    h = n // 2
    # The j-th of the rest is srt[j] below the dropped value's rank, srt[j + 1] from it on (written
    # out for j = h - 1 and h: a closure per value cost more than the medians).
    lo_j, hi_j = min(h, m - 1), min(h + 1, m - 1)
    out = []
    for v in vals:
        pos = bisect.bisect_left(srt, v)
        upper = srt[h] if h < pos else srt[hi_j]
        out.append(upper if n % 2 else 0.5 * ((srt[h - 1] if h - 1 < pos else srt[lo_j]) + upper))
    return out


def _median_of_others(a: np.ndarray) -> np.ndarray:
    """For each entry, the median of all the other entries (the entry itself when alone), from
    one sort: dropping the entry at sorted position i shifts every later one down by one."""
    a = np.asarray(a, float)
    m = a.size
    if m < 2:
        return a.copy()
    if m <= _FEW_BLOBS:
        vals = a.tolist()
        if all(map(math.isfinite, vals)):
            return np.array(_medians_of_others_few(vals))
    order = np.argsort(a, kind="stable")
    srt = a[order]
    pos = np.empty(m, int)
    pos[order] = np.arange(m)
    n = m - 1

    def kth_of_rest(j: int) -> np.ndarray:
        return np.where(j < pos, srt[j], srt[min(j + 1, m - 1)])

    if n % 2:
        return kth_of_rest(n // 2)
    return 0.5 * (kth_of_rest(n // 2 - 1) + kth_of_rest(n // 2))


def _area_vs_others(areas: np.ndarray) -> np.ndarray:
    """Each blob's area over the median area of the other blobs (1 when alone)."""
    areas = np.asarray(areas, float)
    if areas.size < 2:
        return np.ones(areas.size)
    return areas / np.maximum(_median_of_others(areas), 1e-9)


def merged_flags(areas: np.ndarray, ratio: float = 1.8) -> np.ndarray:
    """True for blobs whose area is > ``ratio`` x the median of the others."""
    return _area_vs_others(areas) > ratio


def partial_flags(areas: np.ndarray, ratio: float = 0.55) -> np.ndarray:
    """True for blobs whose area is < ``ratio`` x the median of the others."""
    return _area_vs_others(areas) < ratio


def area_flags(
    areas: np.ndarray, merge_ratio: float = 1.8, partial_ratio: float = 0.55
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`merged_flags` and :func:`partial_flags` from one leave-one-out median (the tracker
    asks for both every frame)."""
    ratio = _area_vs_others(areas)
    return ratio > merge_ratio, ratio < partial_ratio


# A straight cut that moves a disc's centroid by b (px) leaves its coverage covariance with an
# anisotropy of about 3.5 b / r (measured on supersampled discs of radius 3-18 px cut at every
# depth); the renderer's own raster leaves a whole light with up to ~3 / r**2 (its anti-aliasing
# is coarse at a few pixels of radius). Both are pixel-level facts, not lengths of the scene.
_ANISOTROPY_PER_BIAS = 3.2
_RASTER_ANISOTROPY_PX2 = 3.0
# The third moment reads a cut's bias directly (Blobs.asymmetry): ~0.6-0.9 of it for a chord
# cut (supersampled discs of radius 3-14 px, cuts shallow enough to pass every other test). The
# renderer's own sampling of the rim adds to it on whole lights: measured on the image as twice
# the median over its blobs (most are whole), capped at 0.4 / r so that a frame full of cuts
# cannot raise it (the cap alone with fewer than three blobs). Set on rendered runs at 6 m and
# at 320 x 240 (lights of 4-9 px radius), re-rendered frame by frame: every light the rod cut
# by more than 0.1 px flagged, about 1 % of whole lights. The coverage sampled on a disc's rim
# also loses mass, ~0.08 / r of it at most.
_ASYMMETRY_PER_BIAS = 0.6
_RASTER_ASYMMETRY_SPREAD = 2.0
_RASTER_ASYMMETRY_PX2 = 0.4
_RASTER_FILL_DEFICIT_PX = 0.1
# A pixel polygon's hull exceeds it by about one pixel of rim: solidity 1 - ~0.5 / r for a disc.
_RASTER_SOLIDITY_PX = 0.9
_MIN_RADIUS_VS_OTHERS = 0.8
# A blur of the whole image (a lens, or a zoom's resampling: issue 14 fault 1) turns a disc of
# radius R into one whose coverage has the same mass and centroid but a moment radius r with
# r**2 = R**2 + 4 s**2 (s the blur's std per axis): its fill falls by (1 - fill) r**2 = 4 s**2,
# the same for every whole light in the image whatever its size, while a notch or a rod across
# one light lowers that light's alone. So the fill deficit the other blobs share is the image's
# blur and is allowed on top of the raster's; capped at a blur of s = 0.7 px (a resample adds
# at most ~1 px**2, a bilinear one s**2 <= 0.25 per axis) so that a frame of cut lights cannot
# excuse a cut.
_MAX_BLUR_PX2 = 2.0


# A frame whose lights are point-sampled, as two or more rim fits show (shaded_sphere_centres):
# there a light an occluder's edge crosses at full brightness is cut unless its own rim was fitted
# (the coverage centroid of a light the rod bites into by a pixel is off by ~0.25 px at 4.5 px of
# radius, under every other cut test's threshold). An anti-aliased frame fits no light, and its
# blended edges are left to the other tests.
_POINT_SAMPLED_LIGHTS = 2


def expected_light_radius(blobs: Blobs) -> float:
    """The radius (px) of a whole light in this image: the median moment radius of the blobs
    (most lights are whole in any frame the tracker can use), NaN without blobs. This, not an
    image-size constant, is the scale every window and gate of Step 1 follows."""
    return _finite_median(np.asarray(blobs.radii, float)) if len(blobs) else float("nan")


def cut_flags(blobs: Blobs, max_bias_px: float = 0.1, whole: np.ndarray | None = None) -> np.ndarray:
    """True for blobs whose shape is not that of a whole light (Step 1: a light cut by the object,
    the arm, the rod, another light or the image edge must never be reported with a biased
    centroid).

    A whole light is a disc: centrally symmetric (its third moment, :attr:`Blobs.asymmetry`,
    reads ~0.6 of the centroid's bias; allowed that of ``max_bias_px`` plus the raster's own,
    twice the image's median, at most 0.4 / r), its coverage covariance isotropic (a cut that
    biases the centroid by ``max_bias_px`` raises the anisotropy to ~3.5 ``max_bias_px`` / r),
    its mass that of a disc of its moment radius (a notch or a rod across it lowers the fill
    below the raster's 1 - ~0.1 / r and the image's blur, the deficit the other blobs share:
    a zoom or a soft lens blurs every light alike and biases none), its outline convex (a curved occluder lowers the
    solidity), its rim its own (not ``crowded``), its radius within 20 % of the other blobs'
    (lights differ in depth by a few percent only) and, in a point-sampled frame, no coloured
    occluder's edge at its saturated pixels unless its own rim gave its centre
    (:attr:`Blobs.occluder_edge`, :attr:`Blobs.shaded_fit`), and, in an anti-aliased frame, its
    half-coverage outline one circle: the robust circle's centre within _EDGE_SHIFT_PER_BIAS
    ``max_bias_px`` of the plain fit's, or of what its own roughness moves it by
    (:attr:`Blobs.edge_shift`, :attr:`Blobs.edge_spread`). Every allowance is in units of the blob's
    own radius r (px), none is an image-size constant.

    ``whole`` (m,) bool, or None: blobs the caller has seen whole in the frame before (a tracked
    light's, where its motion put it). Their raster allowance is the cap 0.4 / r, not twice this
    frame's median: over five blobs that median swings 0.005-0.065 from frame to frame, and a
    whole light that a rod touches without cutting (third moment 0.074-0.104, centre within
    0.036 px: the exploration run at turntable -56 deg) was flagged whenever it dipped. The cap is
    what a frame of noisy whole lights already allows any blob: every other test is unchanged,
    and a cut that moves the centroid past the cap's bias is flagged at once."""
    m = len(blobs)
    if m == 0:
        return np.zeros(0, bool)
    # Per blob in Python floats: the same IEEE operations in the same order as numpy's elementwise
    # ones on a few blobs, for a fraction of their calls' overhead; every min / max propagates NaN
    # as np.minimum / np.maximum do.
    b = float(max_bias_px)
    r = [_max_nan(x, 0.5) for x in np.asarray(blobs.radii, float).tolist()]
    r2 = [x * x for x in r]  # (np.square's values, as r**2 on an array)
    asym = np.asarray(blobs.asymmetry, float)
    raster = [_RASTER_ASYMMETRY_PX2 / x for x in r]
    if m >= 3:
        cap = raster
        spread = _RASTER_ASYMMETRY_SPREAD * _finite_median(asym)
        raster = [_min_nan(spread, x) for x in raster]
        if whole is not None:
            held = np.asarray(whole, bool).reshape(m).tolist()
            raster = [c if w else x for c, w, x in zip(cap, held, raster, strict=True)]
    small = [False] * m
    if m >= 2:
        small = [x < _MIN_RADIUS_VS_OTHERS * o for x, o in zip(r, _medians_of_others_list(r), strict=True)]
    fill = np.asarray(blobs.fill, float).tolist()
    fitted = np.asarray(blobs.shaded_fit, bool)
    blur = [0.0] * m
    if m >= 3:
        deficit = _medians_of_others_list([(1.0 - f) * q for f, q in zip(fill, r2, strict=True)])
        blur = [_min_nan(_max_nan(x, 0.0), _MAX_BLUR_PX2) for x in deficit]
    # A light whose pixels a whole sphere seen through FXAA explains (Blobs.fxaa_fit, to within the
    # noise) has its outline's departure from one circle from the pass: the edge-shift test would
    # refuse it for FXAA's own blend (brighter lights have sharper rims, which the pass bends more:
    # 2 of 5 at camera.light_intensity 4). The moment tests still judge it: a sliver of a light
    # hidden by the object's edge can leave the fit's residual within the noise (lights_offset).
    point_sampled = np.count_nonzero(fitted) >= _POINT_SAMPLED_LIGHTS
    max_asym0 = _ASYMMETRY_PER_BIAS * b
    max_aniso0 = _ANISOTROPY_PER_BIAS * b
    shift0 = _EDGE_SHIFT_PER_BIAS * b
    out = [
        (a > max_asym0 + ra)
        or (an > max_aniso0 / x + _RASTER_ANISOTROPY_PX2 / x2)
        or (f < 1.0 - _RASTER_FILL_DEFICIT_PX / x - bl / x2)
        or (so < 1.0 - _RASTER_SOLIDITY_PX / x)
        or cr
        or sm
        or (oc and not fi and point_sampled)
        or (sh > _max_nan(shift0, sp) and not fx)
        or dt
        for a, ra, an, x, x2, f, bl, so, cr, sm, oc, fi, sh, sp, fx, dt in zip(
            asym.tolist(),
            raster,
            np.asarray(blobs.anisotropy, float).tolist(),
            r,
            r2,
            fill,
            blur,
            np.asarray(blobs.solidity, float).tolist(),
            np.asarray(blobs.crowded, bool).tolist(),
            small,
            np.asarray(blobs.occluder_edge, bool).tolist(),
            fitted.tolist(),
            np.asarray(blobs.edge_shift, float).tolist(),
            np.asarray(blobs.edge_spread, float).tolist(),
            np.asarray(blobs.fxaa_fit, bool).tolist(),
            np.asarray(blobs.fxaa_doubt, bool).tolist(),
            strict=True,
        )
    ]
    return np.array(out, bool)


def _max_nan(a: float, b: float) -> float:
    """np.maximum of two floats (NaN if either is), where Python's max keeps its first argument."""
    return a if a != a or a >= b else b


def _min_nan(a: float, b: float) -> float:
    """np.minimum of two floats (NaN if either is)."""
    return a if a != a or a <= b else b


def _medians_of_others_list(vals: list[float]) -> list[float]:
    """:func:`_median_of_others` of a list of floats, as a list."""
    if len(vals) <= _FEW_BLOBS and all(map(math.isfinite, vals)):
        return _medians_of_others_few(vals)
    return _median_of_others(np.array(vals, float)).tolist()


def edge_shift_flags(blobs: Blobs, max_bias_px: float = 0.1) -> np.ndarray:
    """:func:`cut_flags`' anti-aliased outline test: True where the robust circle through a blob's
    half-coverage outline is more than _EDGE_SHIFT_PER_BIAS ``max_bias_px`` from the plain fit's,
    and more than its own roughness moves it (:attr:`Blobs.edge_shift`, :attr:`Blobs.edge_spread`)."""
    spread = np.asarray(blobs.edge_spread, float)
    return np.asarray(blobs.edge_shift, float) > np.maximum(_EDGE_SHIFT_PER_BIAS * float(max_bias_px), spread)


# --------------------------------------------------------------------------------------------
# Two lights merged into one blob (issue 14). The union of two discs is symmetric about the line
# through their centres, so its centroid lies on that line, at a fraction t from the first centre
# that the two radii and the separation fix (1/2 for equal discs, by central symmetry); Eq. 1 is
# affine, so the centroid is the image of the 3-D point (1 - t) X_i + t X_j.


def two_disc_union(
    separation_px: np.ndarray | float, r1_px: float, r2_px: float, samples: int = 1201
) -> dict[str, np.ndarray]:
    """The union of two discs of radii r1, r2 (px) whose centres are ``separation_px`` apart, by
    chords across the line of centres (the union's chord at each abscissa is the longer of the
    two discs'): ``mass`` (px²), ``t`` (the centroid's fraction of the way from the first centre
    to the second), ``radius`` (moment radius ``sqrt(2 (l1 + l2))``, as :attr:`Blobs.radii`),
    ``anisotropy`` (``1 - l_min / l_max``) and ``asymmetry`` (``|E[(z - c)^3]| / radius²``, as
    :attr:`Blobs.asymmetry`); each an array over the separations."""
    d = np.atleast_1d(np.asarray(separation_px, float))[:, None]
    r1, r2 = float(r1_px), float(r2_px)
    lo, hi = -r1 * np.ones_like(d), np.maximum(d + r2, r1)
    x = lo + (hi - lo) * np.linspace(0.0, 1.0, samples)[None, :]
    h = np.maximum(np.sqrt(np.clip(r1 * r1 - x * x, 0.0, None)), np.sqrt(np.clip(r2 * r2 - (x - d) ** 2, 0.0, None)))
    w = 2.0 * h * (x[:, 1:2] - x[:, :1])
    mass = w.sum(axis=1, keepdims=True)
    xm = (w * x).sum(axis=1, keepdims=True) / mass
    X = x - xm
    sxx = (w * X**2).sum(axis=1, keepdims=True) / mass
    # E[Y²] over a chord of half-height h is h²/3; E[X Y²] likewise.
    syy = (w * h**2 / 3.0).sum(axis=1, keepdims=True) / mass
    third = ((w * X**3).sum(axis=1, keepdims=True) - 3.0 * (w * X * h**2 / 3.0).sum(axis=1, keepdims=True)) / mass
    l_max, l_min = np.maximum(sxx, syy), np.minimum(sxx, syy)
    radius = np.sqrt(2.0 * (sxx + syy))
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(d > 0, xm / d, 0.5)
    return {
        "mass": mass.ravel(),
        "t": t.ravel(),
        "radius": radius.ravel(),
        "anisotropy": (1.0 - l_min / l_max).ravel(),
        "asymmetry": (np.abs(third) / radius**2).ravel(),
    }


# A merge's third moment reads at least ~0.35 of the bias of its centroid from where the two-disc
# model puts it (supersampled unions of discs 4.5 px in radius, 2-9.5 px apart, radii 1-10 %
# apart, read against equal discs): less than a cut's 0.6 (_ASYMMETRY_PER_BIAS).
_MERGE_ASYMMETRY_PER_BIAS = 0.35
# The raster's rim: a band this wide (px) along the union's outline, the most by which its
# coverage mass and moment radius may differ from the two ideal discs' (a whole light's fill
# deficit is ~0.1 / r of its mass).
_MERGE_RIM_PX = 0.25


def merged_pair_fraction(
    blobs: Blobs, j: int, r1_px: float, r2_px: float, whole_fill: float = 1.0, max_bias_px: float = 0.1
) -> tuple[float, float]:
    """Blob ``j`` as two whole lights of radii r1, r2 (px, each measured while it was whole)
    merged: the fraction t (its centroid is (1 - t) c1 + t c2, c1, c2 the lights' images) and the
    separation (px) its shape gives; (NaN, NaN) when it is not that (Step 1 for issue 14: a merge
    is a measurement of that point, never of one light's position).

    The one rule: the blob is the union of two discs of radii r1, r2 (:func:`two_disc_union`),
    scaled by the whole lights' coverage ``whole_fill``. Its anisotropy gives the separation; its
    mass must then be the union's to within a band of _MERGE_RIM_PX along the outline, its moment
    radius to within _MERGE_RIM_PX, and its third moment the union's to within what a centroid
    bias of ``max_bias_px`` leaves (as :func:`cut_flags` asks of one light, plus the raster's).
    So refused are: lights whose size is not known or not what it was (perspective changes it
    slowly; the two-disc model takes the sizes as they were measured), a merge cut by anything
    else (mass, symmetry), a merge of three (mass), a blob at the border or crowded by another
    blob's rim."""
    none = float("nan"), float("nan")
    r1, r2 = float(r1_px), float(r2_px)
    if not (0 <= j < len(blobs) and np.isfinite(r1) and np.isfinite(r2) and min(r1, r2) > 0.5):
        return none
    if bool(blobs.touches_border[j]) or bool(np.asarray(blobs.crowded, bool)[j]):
        return none
    d = np.linspace(abs(r1 - r2), r1 + r2, 161)
    u = two_disc_union(d, r1, r2)
    a = float(np.asarray(blobs.anisotropy, float)[j])
    k = int(np.argmin(np.abs(u["anisotropy"] - a)))
    r_b = float(np.asarray(blobs.radii, float)[j])
    mass = float(np.asarray(blobs.fill, float)[j]) * np.pi * r_b**2
    m_model = float(u["mass"][k]) * float(whole_fill)
    outline = 2.0 * np.pi * float(u["radius"][k])
    asym = float(np.asarray(blobs.asymmetry, float)[j])
    raster = _RASTER_ASYMMETRY_PX2 / max(r_b, 0.5)
    if len(blobs) >= 3:
        raster = min(_RASTER_ASYMMETRY_SPREAD * float(np.median(np.asarray(blobs.asymmetry, float))), raster)
    if (
        abs(mass - m_model) > _MERGE_RIM_PX * outline
        or abs(r_b - float(u["radius"][k])) > _MERGE_RIM_PX
        or abs(asym - float(u["asymmetry"][k])) > _MERGE_ASYMMETRY_PER_BIAS * float(max_bias_px) + raster
    ):
        return none
    return float(u["t"][k]), float(d[k])
