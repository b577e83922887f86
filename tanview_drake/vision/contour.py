"""Occluding-contour measurement from a rendered image (numpy + OpenCV, no Drake).

Pipeline: :func:`silhouette_mask` (colour segmentation of the object) ->
:func:`object_contour` (sub-pixel closed outer boundary) -> local fits:
:func:`fit_tangent`, :func:`snap_to_contour`, :func:`signed_distance`,
:func:`uppermost_point`, :func:`extreme_point_along`, :func:`point_with_tangent_angle`,
:func:`tangent_angle_crossings` (both on :func:`chord_angle_error`), all taking their
samples from :func:`arc_window`.

Conventions
-----------
* Points are ``(x, y) = (column, row)``, OpenCV pixel-index convention (pixel
  ``(i, j)`` has its centre at ``(j, i)``); y grows downwards.
* A contour is an (N, 2) float array, a closed polyline (the last point
  connects back to the first; it is not repeated), sampled at a uniform arc
  length spacing and oriented so that its shoelace area
  ``0.5 * sum(x_k y_{k+1} - x_{k+1} y_k)`` is positive.  With that
  orientation the interior is on the side of ``(-dy, dx)`` for a traversal
  direction ``(dx, dy)``, and the signed curvature of a convex arc is
  positive.
* Tangent angles are ``atan2(ty, tx)`` in image coordinates (y down) of the
  unit tangent with ``tx >= 0`` (``+y`` if vertical), i.e. in (-90, 90]
  degrees: 0 is an image row, +45 points right-and-down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np
from skimage import measure

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = [
    "TangentFit",
    "silhouette_mask",
    "object_contour",
    "iso_lines",
    "arc_window",
    "snap_to_contour",
    "signed_distance",
    "fit_tangent",
    "uppermost_point",
    "extreme_point_along",
    "point_with_tangent_angle",
    "chord_angle_error",
    "tangent_angle_crossings",
    "bend_deg",
    "convex_half_arc",
]


# --------------------------------------------------------------------------
# Segmentation
# --------------------------------------------------------------------------
def _chroma(rgb: np.ndarray) -> np.ndarray:
    s = rgb.sum(axis=-1, keepdims=True)
    return rgb / np.maximum(s, 1e-6)


# A channel at or above this grey level is clipped: the sensor's 255 less a grey level of the
# renderer's rounding.
_CLIPPED_LEVEL = 254.0


def _clipped_colour_dist2(
    planes: list[np.ndarray], chroma: list[np.ndarray], object_rgb: Sequence[float]
) -> np.ndarray:
    """Squared chromaticity distance of each pixel from the nearest colour the object can take in
    an 8-bit image: min(255, k * object_rgb) for some brightness k. Where no channel is clipped
    that is the object's own chromaticity (the plain test); where the headlight drives a channel
    to 255 (a bright yellow's red and green) the pixel's chromaticity moves off the object's, yet
    the pixel is the object's if its unclipped channels are a scaled copy of the object's and its
    clipped ones would exceed 255 at that scale. k is read off the unclipped channels; a pixel
    clipped in all three is white (the lights), which `silhouette_mask`'s white test refuses."""
    c = np.maximum(np.asarray(object_rgb, np.float32)[:3], 1e-6)
    chroma_c = c / c.sum()
    d = sum((chroma[k] - chroma_c[k]) ** 2 for k in range(3))
    clipped = [p >= _CLIPPED_LEVEL for p in planes]
    any_clipped = clipped[0] | clipped[1] | clipped[2]
    if not any_clipped.any():
        return d
    idx = np.nonzero(any_clipped)
    x = np.stack([p[idx] for p in planes], axis=-1)
    free = ~np.stack([cl[idx] for cl in clipped], axis=-1)
    k = (x * free).sum(axis=-1) / np.maximum((c[None, :] * free).sum(axis=-1), 1e-6)
    # A clipped channel says k * c >= its level: where the free channels hold (almost) none of the
    # object's colour (a pure red's green and blue) they cannot give k, and the clip does.
    k = np.maximum(k, np.max(np.where(free, 0.0, _CLIPPED_LEVEL / c[None, :]), axis=-1))
    y = np.minimum(255.0, k[:, None] * c[None, :])
    cy = y / np.maximum(y.sum(axis=-1, keepdims=True), 1e-6)
    cx = x / np.maximum(x.sum(axis=-1, keepdims=True), 1e-6)
    d[idx] = ((cx - cy) ** 2).sum(axis=-1)
    return d


def silhouette_mask(
    rgba: np.ndarray,
    object_rgb: Sequence[float],
    tol: float = 0.06,
    min_value: float = 8.0,
    white_level: int = 200,
    exclude_rgb: Sequence[Sequence[float]] = (),
    open_px: int = 1,
    fill_holes: bool = True,
    soft: bool = False,
    unmix_edge: bool = False,
    noise_std: float = 0.0,
) -> np.ndarray:
    """Binary mask (uint8 0/255) of the object's silhouette.

    The object is one diffuse colour lit by a light at the camera, so each of
    its pixels is (up to quantisation) a scaled copy of ``object_rgb``; its
    chromaticity ``rgb / (r + g + b)`` is constant.  A pixel belongs to the
    object when

    * its chromaticity is within ``tol`` (Euclidean, chromaticity units) of the
      object's, or, where a channel is clipped at 255, of the clipped scaled copy
      it would be (:func:`_clipped_colour_dist2`: a bright object's lit middle),
    * its largest channel is ``>= min_value`` (dark pixels have meaningless
      chromaticity; the headlight shading goes to zero at the limb, so this
      floor moves the boundary inwards by a small fraction of a pixel),
    * it is not white (``min(r, g, b) < white_level``: rejects the lights even
      for a grey object),
    * its chromaticity is not closer to any colour in ``exclude_rgb`` (e.g.
      the reference rod) than to the object's.

    Then a morphological opening (radius ``open_px``) removes specks, the
    largest 8-connected component is kept and, if ``fill_holes``, its interior
    holes are filled (a light in front of the object's interior leaves a hole;
    filling it does not change the outer contour).  A light that overlaps the
    object's *outline* dents the silhouette; that cannot be repaired here, but
    :func:`fit_tangent` will normally report such a point as not smooth.

    ``unmix_edge``: a pixel on the object's outline that covers both the object and a background
    that is not black (the arm, the rod behind the limb) has neither's chromaticity, and the
    chromaticity test above drops it: there the silhouette shrinks by up to a pixel and bends
    Step 3's tangent (a sphere with the arm behind p: 0.2-0.5 deg, `_mixed_edge_pixels`). Such a
    pixel is unmixed into its local background's colour plus a share of the object's colour,
    and the object's share is what the brightness floor is applied to: against a black
    background that is the pixel itself, so the edge is where it would be against black.

    ``soft=False`` returns 0/255.  A binary mask throws away the sub-pixel
    position of the edge; its staircase limits contour tangents to about 1-3
    degrees and curvature to tens of percent.  ``soft=True`` keeps it: pixels
    within one pixel of the binary boundary get ``255 * clip(v / (2 *
    min_value), 0, 1)`` (``v`` = largest channel), so the 0.5 level of the
    result is the iso-brightness line ``v = min_value`` interpolated between
    pixels (the anti-aliased edge of the render), interior pixels are 255 and
    the 0.5 level never crosses the binary decision (in-mask pixels are kept
    above, out-of-mask ones below).  Feed the soft mask to
    :func:`object_contour`; use ``mask >= 128`` for a binary view of it.

    ``noise_std`` (grey levels, of this image: a frame average's): with noise, the chromaticity
    test reads each pixel against its two-colour model (:func:`_chroma_ok_under_noise`) instead
    of the plain distance, which noise inflates for every dim pixel, and the opening's support
    is the tests relaxed by the noise (a pixel the noise dropped does not take its neighbours
    with it). 0 (a clean frame): the plain tests and opening, unchanged.
    """
    a = np.asarray(rgba)
    planes8 = [np.ascontiguousarray(a[..., k]) for k in range(3)]
    vmax = cv2.max(cv2.max(planes8[0], planes8[1]), planes8[2])
    vmin = cv2.min(cv2.min(planes8[0], planes8[1]), planes8[2])
    planes = [p.astype(np.float32) for p in planes8]
    inv_s = 1.0 / np.maximum(planes[0] + planes[1] + planes[2], 1e-6)
    chroma = [p * inv_s for p in planes]

    def dist2(rgb_ref: Sequence[float]):
        c = _chroma(np.asarray(rgb_ref, np.float32)[None, :3])[0]
        d = (chroma[0] - c[0]) ** 2
        d += (chroma[1] - c[1]) ** 2
        d += (chroma[2] - c[2]) ** 2
        return d

    d_obj = _clipped_colour_dist2(planes, chroma, object_rgb)
    chroma_ok = d_obj <= tol * tol
    near_ok = None
    if noise_std > 0:
        chroma_ok, near_ok = _chroma_ok_under_noise(
            planes, chroma, d_obj, chroma_ok, vmax, vmin, object_rgb, tol, noise_std, white_level, _OPENING_SLACK_SIGMAS
        )
    keep = chroma_ok & (vmax >= min_value) & (vmin < white_level)
    for ex in exclude_rgb:
        keep &= d_obj < dist2(ex)
    value = vmax.astype(np.float32)
    if unmix_edge:
        extra, share = _mixed_edge_pixels(
            a, keep, chroma_ok, object_rgb, tol, min_value, white_level, _MAX_BACKGROUND_SHARE
        )
        keep |= extra
        value[extra] = share[extra]
    mask = keep.astype(np.uint8) * 255
    support = mask
    if near_ok is not None and open_px > 0:
        # The opening removes a pixel none of whose 4-neighbours' crosses fits the mask: under noise
        # one outline pixel dropped at random takes its staircase neighbours with it, while a pixel
        # added at random outside is a speck the opening removes, so the noise's flips, even, step
        # the edge in. The opening's support is read with the tests relaxed by
        # `_OPENING_SLACK_SIGMAS` of the noise: a pixel the noise may have dropped still holds its
        # neighbours, and what the opening keeps must pass the tests themselves. On a clean frame
        # the relaxed tests are the tests.
        slack = _OPENING_SLACK_SIGMAS
        s_eff = float(np.hypot(noise_std, 1.0 / math.sqrt(12.0)))
        lenient = near_ok & (vmax >= min_value - slack * s_eff) & (vmin < white_level)
        for ex in exclude_rgb:
            lenient &= d_obj < dist2(ex)
        support = (lenient | keep).astype(np.uint8) * 255
    if open_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * open_px + 1, 2 * open_px + 1))
        mask = cv2.morphologyEx(support, cv2.MORPH_OPEN, k) & mask
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return np.zeros(mask.shape, np.uint8)
    big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    mask = (lab == big).astype(np.uint8) * 255
    if fill_holes:
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        filled = np.zeros_like(mask)
        cv2.drawContours(filled, contours, -1, 255, thickness=cv2.FILLED)
        mask = filled
    if not soft:
        return mask
    k3 = np.ones((3, 3), np.uint8)
    inside = mask > 0
    band = cv2.dilate(mask, k3) > 0
    core = cv2.erode(mask, k3) > 0
    ramp = np.clip(value / (2.0 * max(min_value, 1e-3)), 0.0, 1.0)
    out = np.where(band, ramp, 0.0)
    out[core] = 1.0
    hi, lo = 0.5 + 1.0 / 255.0, 0.5 - 1.0 / 255.0
    out[inside] = np.maximum(out[inside], hi)
    outside_band = band & ~inside
    out[outside_band] = np.minimum(out[outside_band], lo)
    return np.round(out * 255.0).astype(np.uint8)


# How far (noise sigmas) the tests are relaxed for the opening's support on a noisy image
# (`silhouette_mask`): a pixel within two sigmas of passing is one the noise may have dropped.
_OPENING_SLACK_SIGMAS = 2.0
# A mixed edge pixel's background is sampled this far (px) beyond the object's outline: the
# outline pixel itself is mixed, the next ones out are background (rendered edges blend over one
# pixel). The lights' own blended rims are kept out of the sample by as much.
_BACKGROUND_RING_PX = 4
# Below this brightness (grey levels) a pixel's chromaticity is quantisation noise (the default
# brightness floor of `silhouette_mask`).
_CHROMA_FLOOR = 8.0
# An outline pixel is the object's when the local background is at most this share of it
# (`_mixed_edge_pixels`).
_MAX_BACKGROUND_SHARE = 0.5


def _local_exterior(
    planes: list[np.ndarray], objectish: np.ndarray, vmin: np.ndarray, white_level: int
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """The local exterior colour B of every pixel (one float32 image per channel), the number of
    exterior pixels it is the mean of, and the pixels near a light: B is the mean colour of the
    pixels within `_BACKGROUND_RING_PX` that are not `objectish` or next to it (the outline's outer
    neighbours may still hold a trace of the object) and not near a light (the lights' own blended
    rims), 0 where there are none."""
    r = _BACKGROUND_RING_PX
    box = (2 * r + 1, 2 * r + 1)
    near_light = cv2.dilate((vmin >= white_level).astype(np.uint8), np.ones(box, np.uint8)) > 0
    bg = (~(cv2.dilate(objectish.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0) & ~near_light).astype(np.float32)
    n_bg = cv2.boxFilter(bg, -1, box, normalize=False)
    B = [cv2.boxFilter(p.astype(np.float32) * bg, -1, box, normalize=False) / np.maximum(n_bg, 1.0) for p in planes]
    return B, n_bg, near_light


def _chroma_ok_under_noise(
    planes: list[np.ndarray],
    chroma: list[np.ndarray],
    d_obj: np.ndarray,
    chroma_ok: np.ndarray,
    vmax: np.ndarray,
    vmin: np.ndarray,
    object_rgb: Sequence[float],
    tol: float,
    noise_std: float,
    white_level: int = 200,
    slack: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The chromaticity test of `silhouette_mask` on a noisy image (issue 10: Step 3 on a frame
    average). A pixel on the outline is a mixture of the object's colour o and its local exterior
    colour B (black, or the arm's grey behind the limb), so its noise-free chromaticity lies on
    the segment from o's to B's, and the plain test (distance to o's <= `tol`) is a test of how
    far along that segment it lies. Noise adds a component off the segment too: the distance,
    the norm of both, is biased up by it, by as much as the tolerance on a dim limb pixel (a
    pixel of 25 grey levels under 0.9 grey levels of noise: 0.05 chromaticity units), so the
    dim pixels that pass on the clean frame fail at random, most against black (where every
    direction is off the segment), and the silhouette's edge steps in.

    Here the distance along the segment is held to `tol` raised by as many of its noise sigmas
    as keep the noise's flips across it balanced (`balanced_allowance_sigmas`: none where the
    outline's pixels spread evenly across `tol`, up to three where they crowd below it), and the
    distance off it to `tol` plus three of its noise sigmas (the chromaticity noise of x / sum(x) is
    noise_std sqrt(1 + 3 |c|^2 / 2) / sum(x) per direction). B is the mean colour of the
    exterior pixels within `_BACKGROUND_RING_PX` (not of the object's chromaticity, not next to
    it, not near a light); where it is black to the noise of that mean, there is no segment and
    the whole distance is off it. On a noise-free image the two tests agree (the off-segment
    part is quantisation), which is why a clean frame keeps the plain test. Returns the test and
    the test relaxed by `slack` of the noise sigmas along the segment (the opening's support)."""
    s_eff = float(np.hypot(noise_std, 1.0 / math.sqrt(12.0)))  # and the average's rounding to uint8
    S = np.maximum(planes[0] + planes[1] + planes[2], 1e-6)
    c = _chroma(np.asarray(object_rgb, np.float32)[None, :3])[0]
    B, n_bg, _ = _local_exterior(planes, chroma_ok & (vmax >= _CHROMA_FLOOR), vmin, white_level)
    SB = B[0] + B[1] + B[2]
    # Black reads above 0 in a frame average (its clipped frames, unclipped and rounded, are >= 0:
    # 0.3-0.5 grey levels a channel at 0.9-1.5 of the average's noise), and the ring's mean of it
    # passed the three sigmas of that mean on half the black outline of the bunny: the along test,
    # toward that spurious grey, then dropped the dim limb pixels there. Lit: above three of one
    # pixel's sigmas on the sum as well.
    lit = 3.0 * s_eff * np.maximum(np.sqrt(3.0 / np.maximum(n_bg, 1.0)), 1.0) < SB
    e = [np.where(lit, B[k] / np.maximum(SB, 1e-6) - float(c[k]), 0.0) for k in range(3)]
    e_norm = np.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
    lit &= e_norm > 1e-6
    along = sum((chroma[k] - float(c[k])) * e[k] for k in range(3)) / np.maximum(e_norm, 1e-9)
    along = np.where(lit, along, 0.0)
    off = np.sqrt(np.maximum(d_obj - along * along, 0.0))
    sigma = s_eff * math.sqrt(0.5 * (1.0 + 3.0 * float(c @ c))) / S
    off_ok = off <= tol + 3.0 * sigma
    # The pixels the noise can flip across the along test: those on the outline (either side of it)
    # against a lit exterior.
    plain = ((along <= tol) & off_ok & (vmax >= _CHROMA_FLOOR)).astype(np.uint8)
    k3 = np.ones((3, 3), np.uint8)
    outline = (cv2.dilate(plain, k3) > 0) & ~(cv2.erode(plain, k3) > 0) & lit & off_ok & (vmax >= _CHROMA_FLOOR)
    z = (along - tol) / sigma
    k = balanced_allowance_sigmas(z[outline])
    along_tol = tol + k * sigma
    return (along <= along_tol) & off_ok, (along <= along_tol + slack * sigma) & off_ok


# The outline's margins are read within this many noise sigmas of the along test's tolerance
# (`balanced_allowance_sigmas`), in bins of `_STEP_BIN_SIGMAS`: beyond four the noise flips none across.
_STEP_FIT_SIGMAS = 4.0
_STEP_BIN_SIGMAS = 0.5
# Fewer outline pixels than this there: no population to balance, the plain tolerance.
_MIN_POPULATION = 8
# The allowance's upper bound (sigmas): past three, the noise flips nothing more across.
_MAX_ALLOWANCE_SIGMAS = 3.0


def _expected_overshoot(d: np.ndarray | float) -> np.ndarray:
    """G(d) = integral of Phi from -inf to d = d Phi(d) + phi(d) (`balanced_allowance_sigmas`)."""
    from scipy.stats import norm

    d = np.asarray(d, float)
    return d * norm.cdf(d) + norm.pdf(d)


def balanced_allowance_sigmas(z: np.ndarray) -> float:
    """How many noise sigmas the along test's tolerance is raised by on a noisy image so that the
    noise flips as many outline pixels in across it as out (issue 10). `z`: each outline pixel's
    measured margin (along - tol) / sigma.

    A hard test on a noisy value keeps a pixel of noise-free margin u with probability
    Phi(d - u) at a tolerance raised by d sigmas. Over a population of density f- just below the
    tolerance and f+ just above it, the expected count kept minus the noise-free count is
    sigma (f+ G(d) - f- G(-d)), G(d) = d Phi(d) + phi(d): at d = 0, 0.4 sigma (f+ - f-). So where the
    outline's pixels crowd below the tolerance and thin out above it, the noise drops more than
    it adds and the edge steps in. That is so in this project's renders: they are point-sampled,
    so an outline pixel against the arm is either the object's colour (along 0-0.06, its dim
    pixels' rounding) or the arm's (0.18 and more), with FXAA's blends between; on the bunny's
    back the noise of a 32-frame average (0.9 grey levels) dropped the dim object pixels against
    the arm and tilted Step 3's tangent by 0.5-1.2 deg.

    f- and f+ are fitted to the measured margins within `_STEP_FIT_SIGMAS` of the tolerance as
    that step density seen through the noise (a bin [a, b] holds f+ (G(b) - G(a)) + f- (G(-a) -
    G(-b)) pixels; non-negative least squares), and d solves f+ G(d) = f- G(-d): 0 where the two
    are even (the duck's outline, with FXAA's blends spread across the tolerance; an
    area-anti-aliased edge), up to `_MAX_ALLOWANCE_SIGMAS` where nothing lies above (the bunny's)."""
    from scipy.optimize import nnls

    z = np.asarray(z, float)
    w = _STEP_FIT_SIGMAS
    edges = np.arange(-w, w + 0.5 * _STEP_BIN_SIGMAS, _STEP_BIN_SIGMAS)
    counts, _ = np.histogram(z, bins=edges)
    if counts.sum() < _MIN_POPULATION:
        return 0.0
    G = _expected_overshoot
    A = np.column_stack([G(edges[1:]) - G(edges[:-1]), G(-edges[:-1]) - G(-edges[1:])])
    (f_above, f_below), _ = nnls(A, counts.astype(float))
    if f_below <= 0.0 or f_above >= f_below:
        return 0.0
    d = np.linspace(0.0, _MAX_ALLOWANCE_SIGMAS, 301)
    r = G(-d) / G(d)  # decreasing from 1
    return float(np.interp(f_above / f_below, r[::-1], d[::-1]))


def _mixed_edge_pixels(
    rgba: np.ndarray,
    keep: np.ndarray,
    chroma_ok: np.ndarray,
    object_rgb: Sequence[float],
    tol: float,
    min_value: float,
    white_level: int,
    max_background_share: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """(mask, object share): the pixels next to the object's pixels `keep` and without the
    object's chromaticity (`chroma_ok` false; those with it are judged by their brightness
    already) that are a mixture u B + b o of their local background colour B and the object's
    colour o (unit sum): residual within `tol` of the pixel's sum (the chromaticity test's
    tolerance), 0 <= u <= `max_background_share` (the pixel is mostly the object's: it was an
    object pixel before the render blended it), and an object share b max(o) of at least
    `min_value`. Returns the mask and the share (grey levels) of every pixel.

    B is the mean colour of the background pixels within `_BACKGROUND_RING_PX` (not of the
    object's chromaticity at any brightness the segmentation can tell, not next to the object,
    not near a light), 0 where there are none: against black the mixture is b o alone, the
    pixel's own colour, and nothing changes. Pixels near a light are never added."""
    a = np.asarray(rgba)
    planes8 = [np.ascontiguousarray(a[..., k]) for k in range(3)]
    vmax = cv2.max(cv2.max(planes8[0], planes8[1]), planes8[2])
    vmin = cv2.min(cv2.min(planes8[0], planes8[1]), planes8[2])
    k3 = np.ones((3, 3), np.uint8)
    near = (cv2.dilate(keep.astype(np.uint8), k3) > 0) & ~keep & ~chroma_ok & (vmin < white_level)
    # The object's own pixels below a raised floor (Step 3's edge up the limb's ramp) are not
    # background: only the segmentation's own floor tells dark pixels' colour from noise.
    tinted = chroma_ok & (vmax >= min(min_value, _CHROMA_FLOOR))
    B_img, _, near_light = _local_exterior(planes8, keep | tinted, vmin, white_level)
    # A light in front of the limb is an occluder, not background: the outline there is the
    # light's, and the silhouette keeps its dent (which Step 3's smoothness test refuses).
    near &= ~near_light
    mixed = np.zeros(keep.shape, bool)
    share = np.zeros(keep.shape, np.float32)
    ys, xs = np.nonzero(near)
    if not len(ys):
        return mixed, share
    # Only the outline's pixels are unmixed: the local background's sums (box filters) are read there.
    B = np.column_stack([b[ys, xs] for b in B_img])
    x = a[ys, xs, :3].astype(np.float32)
    o = np.asarray(object_rgb, np.float32)[:3]
    o = o / max(float(o.sum()), 1e-6)
    # Least squares of x ~ u B + b o per pixel (2x2 normal equations); b alone where B is black
    # or the object's colour.
    bb, bo, oo = np.sum(B * B, -1), B @ o, float(o @ o)
    bx, ox = np.sum(B * x, -1), x @ o
    det = bb * oo - bo * bo
    ok2 = det > 1e-6 * np.maximum(bb * oo, 1e-12)
    safe = np.where(ok2, det, 1.0)
    u = np.where(ok2, (oo * bx - bo * ox) / safe, 0.0)
    b = np.where(ok2, (bb * ox - bo * bx) / safe, ox / oo)
    res = np.linalg.norm(x - u[:, None] * B - b[:, None] * o, axis=-1)
    sh = b * float(o.max())
    # The background's share u is how much of the pixel is the arm: one the renderer blended
    # from an object pixel keeps most of itself (a point-sampled pixel whose centre is on the
    # object; area anti-aliasing's coverage over one half; FXAA's blend with the neighbour across
    # a luminance edge), and an arm pixel the blend tinted with the object is mostly arm. Under
    # RenderEngineVtk's FXAA the arm pixels beside the limb read u 0.8-1.2, the object's greyed
    # limb pixels 0.1-0.4 (RenderEngineGl renders those as pure object).
    ok = (u >= 0.0) & (u <= max_background_share) & (sh >= min_value) & (res <= tol * np.maximum(x.sum(-1), 1e-6))
    mixed[ys[ok], xs[ok]] = True
    share[ys, xs] = sh
    return mixed, share


# --------------------------------------------------------------------------
# Sub-pixel contour
# --------------------------------------------------------------------------
def iso_lines(field: np.ndarray, level: float = 0.5) -> list[np.ndarray]:
    """All closed iso-lines of ``field`` at ``level`` as (K, 2) (x, y) polylines (not repeating
    their first point), by ``skimage.measure.find_contours`` (marching squares, linear
    interpolation on the pixel-centre grid).  The field is padded by one low-valued pixel so
    every curve closes.

    skimage replaces a hand-written marching squares: on the smoothed masks of these renders
    (anti-aliased and hard-edged ellipses, 15-120 px) the two gave the same vertices to the
    last bit (tests/test_contour.py checks the accuracy against the true ellipse).
    """
    f = np.asarray(field, np.float64)
    lo = min(float(f.min()), level) - 1.0 if f.size else level - 1.0
    f = np.pad(f, 1, constant_values=lo)
    return [lp[:-1, ::-1] - 1.0 for lp in measure.find_contours(f, level) if len(lp) > 3]


def _signed_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _resample_closed(p: np.ndarray, spacing: float) -> np.ndarray:
    q = np.vstack([p, p[:1]])
    d = np.hypot(*np.diff(q, axis=0).T)
    q = q[np.concatenate([[True], d > 1e-12])]
    d = d[d > 1e-12]
    cum = np.concatenate([[0.0], np.cumsum(d)])
    L = cum[-1]
    n = max(int(round(L / spacing)), 8)
    s = np.arange(n) * (L / n)
    return np.column_stack([np.interp(s, cum, q[:, 0]), np.interp(s, cum, q[:, 1])])


def _resampling_start(loop: np.ndarray) -> int:
    """Index of the vertex the resampling of a positively oriented iso-line starts from: the one
    after the leftmost crossing of the topmost pixel row crossed. The resampled samples depend on
    it (by a fraction of the spacing); this is where the former hand-written marching squares
    started, so the contour, and Step 3's measurement on it, did not change with skimage."""
    on_row = np.flatnonzero(loop[:, 1] == np.round(loop[:, 1]))  # crossings of horizontal cell edges
    if not len(on_row):
        return 0
    first = on_row[np.lexsort((loop[on_row, 0], loop[on_row, 1]))[0]]
    return int(first + 1) % len(loop)


def object_contour(mask: np.ndarray, sigma: float = 2.0, spacing: float = 0.5, level: float = 0.5) -> np.ndarray:
    """Sub-pixel outer boundary of the largest blob in ``mask``.

    ``mask``: uint8 (0..255) or bool/float (0..1); soft (anti-aliased) edges
    are used as such.  It is normalised to [0, 1], smoothed with a Gaussian of
    standard deviation ``sigma`` px, and the iso-line at
    ``level`` is extracted by marching squares (:func:`iso_lines`) on a crop around the mask.  The
    closed curve enclosing the largest area is returned, positively oriented
    (see module doc), resampled at ``spacing`` px, starting at its uppermost
    sample.  Smoothing a convex boundary of radius R by sigma moves the 0.5
    level inwards by about sigma^2 / (2 R) (0.02 px for sigma 2, R 100).
    Returns an empty (0, 2) array if the mask is empty.  A mask touching the
    image edge is closed along the edge (zero outside): those straight
    stretches are not the object's contour, so callers should ignore contour
    points within a few pixels of the image border.
    """
    m = np.asarray(mask)
    if m.dtype == np.bool_:
        f = m.astype(np.float32)
    elif m.dtype == np.uint8:
        f = m.astype(np.float32) / 255.0
    else:
        f = m.astype(np.float32)
        mx = float(f.max()) if f.size else 0.0
        if mx > 1.0:
            f = f / mx
    if f.size == 0 or not np.any(f >= level):
        return np.zeros((0, 2))
    ys, xs = np.nonzero(f > 0)
    pad = int(np.ceil(4 * sigma)) + 2
    y0, y1 = max(ys.min() - pad, 0), min(ys.max() + pad + 1, f.shape[0])
    x0, x1 = max(xs.min() - pad, 0), min(xs.max() + pad + 1, f.shape[1])
    crop = f[y0:y1, x0:x1]
    if sigma > 0:
        crop = cv2.GaussianBlur(crop, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_CONSTANT)
    loops = iso_lines(crop, level)
    if not loops:
        return np.zeros((0, 2))
    areas = [abs(_signed_area(lp)) for lp in loops]
    best = loops[int(np.argmax(areas))] + np.array([x0, y0], float)
    if _signed_area(best) < 0:
        best = best[::-1]
    best = np.roll(best, -_resampling_start(best), axis=0)
    c = _resample_closed(best, spacing)
    top = int(np.argmin(c[:, 1] * 1e6 + c[:, 0]))
    return np.roll(c, -top, axis=0)


# --------------------------------------------------------------------------
# Local fits
# --------------------------------------------------------------------------
@dataclass
class TangentFit:
    point: np.ndarray  # (2,) point on the fitted curve
    tangent: np.ndarray  # (2,) unit, tangent[0] >= 0 (+y if vertical)
    angle_deg: float  # atan2(tangent[1], tangent[0]) in (-90, 90]
    curvature: float  # 1/px, > 0 where the contour is convex
    residual_px: float  # RMS distance of the window samples to the fit
    smooth: bool  # False at corners / badly fitting points
    direction: np.ndarray  # (2,) unit tangent along the contour traversal
    index: int  # contour index the fit is centred on


def _canonical_tangent(d: np.ndarray) -> np.ndarray:
    t = np.asarray(d, float) / max(float(np.hypot(*d)), 1e-300)
    if t[0] < 0 or (t[0] == 0 and t[1] < 0):
        t = -t
    if abs(t[0]) < 1e-15:
        t = np.array([0.0, 1.0])
    return t


def _angle_of(t: np.ndarray) -> float:
    a = float(np.degrees(np.arctan2(t[1], t[0])))
    if a <= -90.0:
        a += 180.0
    return a


def arc_window(contour: np.ndarray, index: int, half: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the samples within arc length ``half`` of ``contour[index]`` (both sides, in
    traversal order, never wrapping onto itself) and their signed arc offsets.  Every local fit
    (the cubic of :func:`fit_tangent`, the conic of Step 3 and of the explore measurements) takes
    its samples from here."""
    N = contour.shape[0]
    index = int(index) % N
    seg = np.hypot(*np.diff(np.vstack([contour, contour[:1]]), axis=0).T)
    segr = np.roll(seg, -index)  # segr[k]: sample index+k -> index+k+1
    fwd = np.cumsum(segr)[: N // 2]  # arc offset of index+1, index+2, ...
    bwd = np.cumsum(segr[::-1])[: (N - 1) // 2]  # arc offset of index-1, index-2, ...
    nf = int(np.count_nonzero(fwd <= half))
    nb = int(np.count_nonzero(bwd <= half))
    rel = np.arange(-nb, nf + 1)
    off = np.concatenate([-bwd[:nb][::-1], [0.0], fwd[:nf]])
    return (index + rel) % N, off


def _local_fit(contour: np.ndarray, index: int, half: float, at: np.ndarray | None = None, degree: int = 3):
    """Quadratic w = c0 + c1 s + c2 s^2 in the frame of the window's chord.

    Returns dict with p0 (origin), d (chord direction along traversal),
    n (interior normal (-dy, dx)), coefficients, residual and the abscissa of
    the evaluation point."""
    idx, _ = arc_window(contour, index, half)
    P = contour[idx]
    p0 = contour[index]
    chord = P[-1] - P[0]
    if np.hypot(*chord) < 1e-9:
        chord = P[min(1, len(P) - 1)] - P[0]
    d = chord / max(np.hypot(*chord), 1e-300)
    nrm = np.array([-d[1], d[0]])
    rel = P - p0
    s = rel @ d
    w = rel @ nrm
    A = np.column_stack([np.ones_like(s), s, s * s, s * s * s][: degree + 1])
    if P.shape[0] < degree + 3:
        coef = np.zeros(degree + 1)
        resid = float("inf")
    else:
        coef, *_ = np.linalg.lstsq(A, w, rcond=None)
        r = w - A @ coef
        resid = float(np.sqrt(np.mean(r * r)))
    s_at = 0.0 if at is None else float((np.asarray(at, float) - p0) @ d)
    return dict(p0=p0, d=d, n=nrm, c=coef, resid=resid, s_at=s_at, s_min=float(s.min()), s_max=float(s.max()))


def _eval_fit(F: dict, s: float | np.ndarray):
    c = np.concatenate([F["c"], np.zeros(4 - len(F["c"]))])
    c0, c1, c2, c3 = c
    w = c0 + c1 * s + c2 * s * s + c3 * s**3
    slope = c1 + 2 * c2 * s + 3 * c3 * s * s
    curv2 = 2 * c2 + 6 * c3 * s
    point = F["p0"] + s * F["d"] + w * F["n"]
    direction = F["d"] + slope * F["n"]
    direction = direction / np.hypot(*direction)
    kappa = curv2 / (1 + slope * slope) ** 1.5
    return point, direction, float(kappa)


def _abscissa_with_slope(F: dict, slope: float) -> float | None:
    """The abscissa s nearest the window's origin where the local fit's slope w'(s) equals
    ``slope`` (w' is a quadratic: its real root nearest 0), or None if there is none."""
    c = np.concatenate([F["c"], np.zeros(4 - len(F["c"]))])
    roots = np.roots([3 * c[3], 2 * c[2], c[1] - slope]) if abs(c[3]) > 1e-15 or abs(c[2]) > 1e-15 else []
    real = [float(r.real) for r in np.atleast_1d(roots) if abs(r.imag) <= 1e-12 * max(1.0, abs(r.real))]
    return min(real, key=abs) if real else None


def fit_tangent(
    contour: np.ndarray,
    index: int,
    half_window_px: float = 15.0,
    at: np.ndarray | None = None,
    max_residual_px: float = 0.25,
    max_curvature: float = 0.5,
    max_curvature_jump: float = 0.5,
) -> TangentFit:
    """Local polynomial fit around ``contour[index]``.

    The samples within arc length ``half_window_px`` on either side are
    expressed in the frame of the window's chord (abscissa ``s`` along the
    chord, ordinate ``w`` along the interior normal) and fitted by least
    squares with ``w = c0 + c1 s + c2 s^2 + c3 s^3``.  (A plain quadratic
    lets the change of curvature along the window tilt the tangent: about
    0.5 deg on a 120 x 70 px ellipse with a 15 px half-window; the cubic term
    absorbs it.)  The fit is evaluated at the foot of ``contour[index]`` (or
    of ``at``, a point near the contour such as the one returned by
    :func:`snap_to_contour`), giving a sub-pixel point, the unit tangent, its
    angle and the signed curvature ``w'' / (1 + w'^2)^1.5`` (positive =
    convex, for a positively oriented contour).  ``residual_px`` is the RMS of
    the fit residuals.

    Accuracy measured on a 640 x 480 image, ellipse 120 x 70 px, 15 px
    half-window: anti-aliased mask, tangent <= 0.11 deg, curvature <= 4 %;
    binary (pixel-centre) mask, tangent up to ~3 deg and curvature tens of %
    (a 25 px half-window halves that); soft mask from a headlit shaded render
    (:func:`silhouette_mask` with ``soft=True``), tangent <= 0.35 deg
    (0.19 deg with a 25 px half-window).

    ``smooth`` is False when the RMS residual exceeds ``max_residual_px``,
    when the curvature exceeds ``max_curvature`` (radius < 2 px cannot be
    resolved), or when the curvature of the fit over half the window differs
    from the full-window one by more than ``max_curvature_jump`` times the
    larger magnitude plus 0.02/px (curvature changing abruptly: a corner).
    """
    c = np.asarray(contour, float)
    N = c.shape[0]
    index = int(index) % N
    F = _local_fit(c, index, half_window_px, at)
    point, direction, kappa = _eval_fit(F, F["s_at"])
    smooth = np.isfinite(F["resid"]) and F["resid"] <= max_residual_px and abs(kappa) <= max_curvature
    if smooth and max_curvature_jump is not None:
        Fh = _local_fit(c, index, 0.5 * half_window_px, at)
        if np.isfinite(Fh["resid"]):
            _, _, kh = _eval_fit(Fh, Fh["s_at"])
            tol = max_curvature_jump * max(abs(kh), abs(kappa)) + 0.02
            if abs(kh - kappa) > tol:
                smooth = False
    t = _canonical_tangent(direction)
    return TangentFit(
        point=point,
        tangent=t,
        angle_deg=_angle_of(t),
        curvature=kappa,
        residual_px=F["resid"],
        smooth=bool(smooth),
        direction=direction,
        index=index,
    )


def bend_deg(contour: np.ndarray, chord_px: float) -> np.ndarray:
    """Signed turn (deg) of the contour at every sample: the angle from the chord that arrives
    there over ``chord_px`` of arc to the chord that leaves it, positive where the contour is
    convex (positive orientation, module doc)."""
    c = np.asarray(contour, float)
    N = c.shape[0]
    seg = float(np.mean(np.hypot(*np.diff(np.vstack([c, c[:1]]), axis=0).T)))
    k = max(1, min(N // 8, int(round(chord_px / max(seg, 1e-9)))))
    b = c - np.roll(c, k, axis=0)
    a = np.roll(c, -k, axis=0) - c
    cross = b[:, 0] * a[:, 1] - b[:, 1] * a[:, 0]
    return np.degrees(np.arctan2(cross, np.sum(a * b, axis=1)))


def convex_half_arc(
    contour: np.ndarray, index: int, max_half_px: float, chord_px: float, max_bump_px: float
) -> tuple[float, np.ndarray | None]:
    """The longest half arc (px, at most ``max_half_px``) around ``contour[index]`` that holds no
    concave bend, and the bend's sample (None when there is none within ``max_half_px``).

    A conic arc turns one way only, so a contour that turns back (a neck where a head meets a body,
    a dent) is no longer one conic there: Step 3's conic must end before it. A bend is concave
    where the contour turns back (:func:`bend_deg` over ``chord_px``) by more than a bump of
    ``max_bump_px`` at the middle of two such chords would turn it, 2 atan(bump / chord): the
    raster's staircase and the edge noise left after smoothing stay under the bump the local
    smoothness gate allows. The arc stops where the concave stretch holding that bend starts
    (where the contour first turns back at all)."""
    c = np.asarray(contour, float)
    N = c.shape[0]
    if N < 16:
        return float(max_half_px), None
    turn = bend_deg(c, chord_px)
    limit = float(np.degrees(2.0 * np.arctan2(max_bump_px, chord_px)))
    idx, off = arc_window(c, index, max_half_px + chord_px)
    concave = turn[idx] < -limit
    if not concave.any():
        return float(max_half_px), None
    back = turn[idx] < 0.0
    centre = int(np.flatnonzero(idx == int(index) % N)[0])
    best, where = float(max_half_px), None
    for side in (1, -1):
        steps = range(centre, len(idx)) if side > 0 else range(centre, -1, -1)
        first = next((j for j in steps if concave[j]), None)
        if first is None:
            continue
        start = first
        while 0 <= start - side < len(idx) and back[start - side] and (start - side) != centre:
            start -= side
        half = abs(float(off[start]))
        if half < best:
            best, where = max(half, 0.0), c[idx[first]]
    return best, where


def snap_to_contour(contour: np.ndarray, point: np.ndarray) -> tuple[int, np.ndarray]:
    """Nearest contour sample index and the nearest point on the polyline."""
    c = np.asarray(contour, float)
    q = np.asarray(point, float).reshape(2)
    a = c
    b = np.roll(c, -1, axis=0)
    ab = b - a
    L2 = np.maximum((ab * ab).sum(axis=1), 1e-300)
    t = np.clip(((q - a) * ab).sum(axis=1) / L2, 0.0, 1.0)
    proj = a + t[:, None] * ab
    d2 = ((proj - q) ** 2).sum(axis=1)
    k = int(np.argmin(d2))
    p = proj[k]
    N = c.shape[0]
    idx = k if t[k] <= 0.5 else (k + 1) % N
    return idx, p


def signed_distance(contour: np.ndarray, point: np.ndarray) -> tuple[float, np.ndarray, int]:
    """(d, foot, index): distance from ``point`` to the closed contour polyline, negative inside
    the silhouette; ``foot`` is the nearest point on the polyline, ``index`` the nearest sample."""
    idx, foot = snap_to_contour(contour, point)
    d = float(np.linalg.norm(np.asarray(point, float) - foot))
    inside = (
        cv2.pointPolygonTest(
            np.asarray(contour, np.float32).reshape(-1, 1, 2), (float(point[0]), float(point[1])), False
        )
        > 0
    )
    return (-d if inside else d), foot, idx


def extreme_point_along(
    contour: np.ndarray, direction: np.ndarray, half_window_px: float = 15.0, refine: bool = True
) -> tuple[int, np.ndarray]:
    """Contour point maximising ``dot(point, direction)``.

    Returns ``(index, point)``; with ``refine`` the point is the sub-sample
    extremum of the local fit (see :func:`fit_tangent`) (where the tangent is perpendicular
    to ``direction``) and index is the sample nearest to it.
    """
    c = np.asarray(contour, float)
    u = np.asarray(direction, float).reshape(2)
    u = u / np.hypot(*u)
    k = int(np.argmax(c @ u))
    if not refine:
        return k, c[k].copy()
    F = _local_fit(c, k, half_window_px)
    ud, un = float(u @ F["d"]), float(u @ F["n"])
    # maximise u.(s d + w(s) n): ud + un * w'(s) = 0
    s = _abscissa_with_slope(F, -ud / un) if abs(un) > 1e-12 else None
    ok = s is not None
    if ok and F["s_min"] <= s <= F["s_max"]:
        p, _, _ = _eval_fit(F, s)
        if p @ u >= c[k] @ u - 1e-6:
            idx, _ = snap_to_contour(c, p)
            return idx, p
    return k, c[k].copy()


def uppermost_point(contour: np.ndarray, half_window_px: float = 15.0, refine: bool = True) -> tuple[int, np.ndarray]:
    """Topmost contour point (smallest y), see :func:`extreme_point_along`."""
    return extreme_point_along(contour, (0.0, -1.0), half_window_px, refine)


def _wrap180(a: float | np.ndarray):
    return (np.asarray(a) + 90.0) % 180.0 - 90.0


def chord_angle_error(contour: np.ndarray, angle_deg: float, half_window_px: float) -> np.ndarray:
    """Signed error (deg, wrapped to [-90, 90)) of a cheap tangent estimate at every sample
    against the line angle ``angle_deg``: the direction of the chord between the samples
    ``half_window_px / 2`` of arc before and after.  The one tangent-angle search of the
    package: :func:`point_with_tangent_angle` takes its local minima of ``|error|``,
    :func:`tangent_angle_crossings` its zero crossings."""
    c = np.asarray(contour, float)
    N = c.shape[0]
    seg = float(np.mean(np.hypot(*np.diff(np.vstack([c, c[:1]]), axis=0).T)))
    k = max(1, min(N // 8, int(round(0.5 * half_window_px / max(seg, 1e-9)))))
    d = np.roll(c, -k, axis=0) - np.roll(c, k, axis=0)
    return _wrap180(np.degrees(np.arctan2(d[:, 1], d[:, 0])) - angle_deg)


def tangent_angle_crossings(contour: np.ndarray, angle_deg: float, half_window_px: float) -> list[np.ndarray]:
    """Contour points whose tangent has angle ``angle_deg`` (mod 180): the zero crossings of
    :func:`chord_angle_error` along the contour, linearly interpolated, one point per crossing
    (a jump of 30 deg or more is the error wrapping, not a crossing)."""
    c = np.asarray(contour, float)
    N = c.shape[0]
    if N < 16:
        return []
    err = chord_angle_error(c, angle_deg, half_window_px)
    nxt = np.roll(err, -1)
    cross = np.flatnonzero((np.sign(err) != np.sign(nxt)) & (np.abs(err - nxt) < 30.0))
    out = []
    for i in cross:
        w = err[i] / (err[i] - nxt[i]) if err[i] != nxt[i] else 0.0
        out.append(c[i] + w * (c[(i + 1) % N] - c[i]))
    return out


def point_with_tangent_angle(
    contour: np.ndarray,
    angle_deg: float,
    half_window_px: float = 15.0,
    tie_deg: float = 0.5,
    return_fit: bool = False,
    info: dict | None = None,
) -> int | None | tuple[int | None, TangentFit | None]:
    """Index of the smooth contour point whose tangent angle is closest to
    ``angle_deg`` (an undirected line angle, compared modulo 180 deg).

    Candidates are the local minima of the angle error of a chord-based
    tangent estimate along the contour; each is refined by :func:`fit_tangent`
    on its neighbourhood and non-smooth ones are dropped.  Among the
    candidates whose error is within ``tie_deg`` of the best, the one nearest
    the top of the image (smallest y) is returned (e.g. for 0 deg on a convex
    outline: the top, not the bottom).  Returns None if no smooth point
    exists.  With ``return_fit`` returns ``(index, TangentFit)`` where the
    fit is evaluated at the sub-sample point of the chosen stretch whose
    tangent has exactly the requested angle (when the fit allows it). ``info``, if given, is
    filled with ``candidates`` (stretches whose tangent comes near the angle), ``smooth`` (how
    many of them are smooth) and ``angle_deg`` (the chosen point's tangent angle), so that the
    caller can say which candidate it took.
    """
    info = {} if info is None else info
    info.update(candidates=0, smooth=0)
    c = np.asarray(contour, float)
    N = c.shape[0]
    if N < 8:
        return (None, None) if return_fit else None
    seg = float(np.mean(np.hypot(*np.diff(np.vstack([c, c[:1]]), axis=0).T)))
    err = np.abs(chord_angle_error(c, angle_deg, half_window_px))
    left, right = np.roll(err, 1), np.roll(err, -1)
    cand = np.flatnonzero((err <= left) & (err <= right) & (err < 20.0))
    if cand.size == 0:
        cand = np.array([int(np.argmin(err))])
    # collapse plateaus: keep the best sample of each run of neighbours
    results = []
    for j in cand:
        best = None
        for di in range(-3, 4):
            i = (j + di) % N
            f = fit_tangent(c, i, half_window_px)
            e = abs(float(_wrap180(f.angle_deg - angle_deg)))
            if best is None or e < best[0]:
                best = (e, i, f)
        if best[2].smooth:
            results.append(best)
    info.update(candidates=int(len(cand)), smooth=len(results))
    if not results:
        return (None, None) if return_fit else None
    emin = min(r[0] for r in results)
    ties = [r for r in results if r[0] <= emin + tie_deg]
    e, i, f = min(ties, key=lambda r: (r[2].point[1], r[2].point[0]))
    # sub-sample refinement: where the local fit's tangent has the angle
    F = _local_fit(c, i, half_window_px)
    theta_d = float(np.degrees(np.arctan2(F["d"][1], F["d"][0])))
    want = float(_wrap180(angle_deg - theta_d))
    if abs(want) < 89.0:
        s_ = _abscissa_with_slope(F, float(np.tan(np.radians(want))))
        if s_ is not None and abs(s_) <= 4.0 * seg:
            at = F["p0"] + s_ * F["d"]
            f2 = fit_tangent(c, i, half_window_px, at=at)
            if abs(float(_wrap180(f2.angle_deg - angle_deg))) <= e:
                f = f2
                i, _ = snap_to_contour(c, f2.point)
    info["angle_deg"] = float(f.angle_deg)
    return (i, f) if return_fit else i
