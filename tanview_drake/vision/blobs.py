"""Bright-blob detection and identity tracking for the end-effector lights.

Plain numpy + OpenCV; no Drake.  The Drake wrapper is
:class:`tanview_drake.systems.light_tracker.LightTracker`, which only calls
:func:`track_frame` once per camera frame.

Conventions
-----------
* Image points are ``(x, y) = (column, row)`` in the OpenCV pixel-index
  convention: the centre of pixel ``(i, j)`` (row ``i``, column ``j``) is at
  ``(j, i)``.  (Drake's renders sit half a pixel up-left of the pinhole model;
  that correction belongs to whoever computes ground-truth projections, not
  here.)
* A light's "brightness" is the minimum over its R, G, B values.  The lights
  are white, so this keeps them at full value while a saturated *coloured*
  pixel (object, reference rod) stays dark.

Identity rules (what :func:`track_frame` does)
----------------------------------------------
1. **First frame** (no light has ever been seen): exactly ``n`` clean blobs
   (none touching the border, none suspected merged) are required.  They are
   ordered by :func:`initial_identities` (top-to-bottom rows, left-to-right
   within a row).  Otherwise every light stays invalid and the next frame is
   tried again.
2. **Tracking**: every light that was valid in the previous frame is matched
   to a detection by an optimal (Hungarian) assignment minimising the sum of
   squared distances, with a gate of ``gate_px`` around its previous position.
   A light with no detection inside its gate is invalid (NaN), never guessed.
3. **Merged lights**: a detection whose area exceeds ``merge_area_ratio``
   times the median area of the other detections is "merged"; a light
   assigned to it is invalid.  A detection is also treated as shared when a
   previously-valid light that got no detection has it inside its gate and is
   nearly as close to it as the light it was assigned to
   (``d_lost <= share_ratio * max(d_owner, 1 px)``): then both lights are
   invalid.
4. **Border**: a detection touching the image border (within
   ``border_margin`` px) is assigned like any other (so it cannot be handed to
   another light) but its light is reported invalid.
5. **Re-acquisition**: a lost light keeps a *last known position*, which is
   moved every frame by the mean image displacement of the lights that were
   valid in both the previous and the current frame.  A leftover detection
   (unassigned, clean, and farther than ``gate_px`` from every light valid in
   this or the previous frame) may re-acquire a lost light if it lies within
   ``reacquire_gate_px`` of that light's last known position (again an
   optimal gated assignment).  The re-acquisition is refused as ambiguous if
   another lost light that got no detection has its last known position
   within ``max(gate_px, share_ratio * d)`` of the same detection (``d``: the
   distance of the winning light), e.g. two lost lights now merged into one
   blob.
6. **Extra blobs**: ``extra_blobs = max(0, n_blobs - n_lights)`` is reported.
   Extra detections are only ever assigned through a gate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = [
    "Blobs",
    "TrackParams",
    "add_image_noise",
    "frame_seed",
    "TrackResult",
    "brightness_image",
    "detect_blobs",
    "assign_identities",
    "initial_identities",
    "merged_flags",
    "track_frame",
]


# --------------------------------------------------------------------------
# Detection
# --------------------------------------------------------------------------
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
    def empty() -> "Blobs":
        return Blobs(np.zeros((0, 2)), np.zeros(0, int), np.zeros(0, bool),
                     np.zeros((0, 4), int))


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


def frame_seed(seed: int, t: float, stream: int = 0) -> np.random.SeedSequence:
    """The seed of one frame's noise: a pure function of the scenario's seed, the frame time
    (microseconds; frames are tens of milliseconds apart) and the noise source (`stream`: image
    noise and simulated pixel noise draw independent numbers from the same seed and time), so
    that re-simulating a run, or a clone of its context, draws the same noise on the same frame."""
    return np.random.SeedSequence([int(seed), int(round(float(t) * 1e6)), int(stream)])


def add_image_noise(rgba: np.ndarray, std: float, seed: np.random.SeedSequence | int | Sequence[int]) -> np.ndarray:
    """The scenario's camera noise: Gaussian intensity noise (grey levels) on the colour channels,
    rounded and clipped to uint8 like a sensor's output. The noise is drawn from a generator made
    from `seed` here and dropped, so equal seeds give equal images. Returns a new image, or
    `rgba` itself when std <= 0."""
    if std <= 0:
        return rgba
    rng = np.random.default_rng(seed)
    out = rgba.copy()
    noise = rng.standard_normal(out[..., :3].shape, dtype=np.float32) * np.float32(std)
    out[..., :3] = np.clip(np.rint(out[..., :3] + noise), 0, 255).astype(np.uint8)
    return out


def detect_blobs(rgba_or_gray: np.ndarray, threshold: int = 200,
                 min_area: int = 4, dilate_px: int = 2,
                 border_margin: int = 1,
                 subtract_background: bool = True) -> Blobs:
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
    n_lab, labels = cv2.connectedComponents(binary, connectivity=8,
                                            ltype=cv2.CV_32S)
    if n_lab <= 1:
        return Blobs.empty()
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_SIMPLE)
    pad = max(int(dilate_px), 0) + 1
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE,
                                       (2 * dilate_px + 1, 2 * dilate_px + 1)) \
        if dilate_px > 0 else None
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
        own = (lab_crop == lab)
        area = int(np.count_nonzero(own))
        if area < min_area:
            continue
        g = (brightness_image(a[y0:y1, x0:x1]) if gray is None
             else gray[y0:y1, x0:x1]).astype(np.float32)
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
    return Blobs(cents[order], np.asarray(areas, int)[order],
                 np.asarray(border, bool)[order], np.asarray(boxes, int)[order])


def _background_plane(g: np.ndarray, lab_crop: np.ndarray, thr: int):
    """Background under a blob: a plane a + b x + c y fitted to the crop's
    outer ring of pixels (those not in any component), one outlier-rejection
    pass; falls back to the ring median with fewer than 8 pixels.  Returns a
    crop-shaped array (or a scalar), capped at ``0.9 * thr``."""
    h, w = g.shape
    ys = np.concatenate([np.zeros(w, int), np.full(w, h - 1), np.arange(1, h - 1),
                         np.arange(1, h - 1)])
    xs = np.concatenate([np.arange(w), np.arange(w), np.zeros(h - 2, int),
                         np.full(h - 2, w - 1)])
    keep = lab_crop[ys, xs] == 0
    ys, xs = ys[keep], xs[keep]
    v = g[ys, xs].astype(np.float64)
    cap = 0.9 * thr
    if v.size < 8:
        return min(float(np.median(v)) if v.size else 0.0, cap)
    if v.max() - v.min() < 1.0:           # flat (e.g. black): no fit needed
        return min(float(v.mean()), cap)
    A = np.column_stack([np.ones_like(v), xs, ys])

    def fit(Am, vm):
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


# --------------------------------------------------------------------------
# Assignment
# --------------------------------------------------------------------------
def _hungarian(cost: np.ndarray) -> list[int]:
    """Minimum-cost assignment of every row to a distinct column (rows <= cols).

    Classic O(n^2 m) shortest-augmenting-path Hungarian method with dual
    potentials.  Returns the column of each row.
    """
    n, m = cost.shape
    if n == 0:
        return []
    if n > m:
        raise ValueError("more rows than columns")
    c = cost.tolist()
    inf = float("inf")
    u = [0.0] * (n + 1)
    v = [0.0] * (m + 1)
    p = [0] * (m + 1)      # p[j]: row (1-based) matched to column j
    way = [0] * (m + 1)
    for i in range(1, n + 1):
        p[0] = i
        j0 = 0
        minv = [inf] * (m + 1)
        used = [False] * (m + 1)
        while True:
            used[j0] = True
            i0 = p[j0]
            delta = inf
            j1 = 0
            row = c[i0 - 1]
            ui0 = u[i0]
            for j in range(1, m + 1):
                if not used[j]:
                    cur = row[j - 1] - ui0 - v[j]
                    if cur < minv[j]:
                        minv[j] = cur
                        way[j] = j0
                    if minv[j] < delta:
                        delta = minv[j]
                        j1 = j
            for j in range(m + 1):
                if used[j]:
                    u[p[j]] += delta
                    v[j] -= delta
                else:
                    minv[j] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while True:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
            if j0 == 0:
                break
    ans = [-1] * n
    for j in range(1, m + 1):
        if p[j] != 0:
            ans[p[j] - 1] = j - 1
    return ans


def _gated_assignment(prev: np.ndarray, dets: np.ndarray,
                      gate: float) -> np.ndarray:
    """Optimal one-to-one matching of rows of ``prev`` (k, 2) to ``dets``.

    Cost d^2 inside the gate; leaving a row unassigned costs gate^2 (dummy
    columns), so anything outside the gate is never assigned.  Rows with NaN
    are never assigned.  Returns (k,) detection index or -1.
    """
    k = prev.shape[0]
    out = -np.ones(k, int)
    m = dets.shape[0]
    rows = np.flatnonzero(np.all(np.isfinite(prev), axis=1))
    if rows.size == 0 or m == 0:
        return out
    d2 = ((prev[rows, None, :] - dets[None, :, :]) ** 2).sum(axis=2)
    g2 = float(gate) ** 2
    big = 1e12 + 1e6 * g2
    cost = np.full((rows.size, m + rows.size), g2)
    cost[:, :m] = np.where(d2 <= g2, d2, big)
    cols = _hungarian(cost)
    for a, (r, cidx) in enumerate(zip(rows, cols)):
        if 0 <= cidx < m and d2[a, cidx] <= g2:
            out[r] = cidx
    return out


def assign_identities(previous: np.ndarray, detections,
                      gate_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Keep light identities by gated optimal assignment to previous positions.

    previous: (n, 2) last positions, NaN rows for lights not currently valid.
    detections: :class:`Blobs` or (m, 2) array of centroids.
    Returns ``(uv, valid)``: (n, 2) positions (NaN where invalid) and (n,)
    bool.  Only the gate/assignment rule is applied here; merge, border and
    re-acquisition rules are in :func:`track_frame`.
    """
    prev = np.asarray(previous, float).reshape(-1, 2)
    dets = _centroids_of(detections)
    idx = _gated_assignment(prev, dets, gate_px)
    uv = np.full(prev.shape, np.nan)
    valid = idx >= 0
    uv[valid] = dets[idx[valid]]
    return uv, valid


def initial_identities(detections, n: int,
                       row_tol_px: float = 10.0) -> np.ndarray | None:
    """Deterministic identity order for the first frame.

    Requires exactly ``n`` detections (else returns None).  Rule: sort the
    centroids by row (y); walking down that list, a new "row band" starts
    whenever a centroid is more than ``row_tol_px`` below the first centroid
    of the current band; bands are taken top to bottom and, inside a band,
    left to right (x).  Light k is detection ``order[k]``.  Identical input
    gives identical identities.
    """
    c = _centroids_of(detections)
    if c.shape[0] != n:
        return None
    by_y = np.lexsort((c[:, 0], c[:, 1]))
    bands: list[list[int]] = []
    band_top = None
    for i in by_y:
        if band_top is None or c[i, 1] - band_top > row_tol_px:
            bands.append([])
            band_top = c[i, 1]
        bands[-1].append(int(i))
    order = [i for b in bands for i in sorted(b, key=lambda j: (c[j, 0], c[j, 1]))]
    return np.asarray(order, int)


def _centroids_of(detections) -> np.ndarray:
    if isinstance(detections, Blobs):
        return detections.centroids
    return np.asarray(detections, float).reshape(-1, 2)


# --------------------------------------------------------------------------
# One frame
# --------------------------------------------------------------------------
@dataclass
class TrackParams:
    threshold: int = 200
    min_area: int = 4
    gate_px: float = 25.0
    reacquire_gate_px: float | None = None   # None -> 3 * gate_px
    merge_area_ratio: float = 1.8
    # A blob smaller than this fraction of the median of the others is a light partly hidden
    # (by the object or the image edge): its centroid is biased by pixels, so it is not used.
    partial_area_ratio: float = 0.55
    share_ratio: float = 2.0
    expected_size: tuple[int, int] | None = None   # (W, H)
    dilate_px: int = 2
    border_margin: int = 1
    row_tol_px: float = 10.0

    @property
    def reacquire_gate(self) -> float:
        return (3.0 * self.gate_px if self.reacquire_gate_px is None
                else float(self.reacquire_gate_px))


@dataclass
class TrackResult:
    uv: np.ndarray            # (n, 2), NaN where invalid
    valid: np.ndarray         # (n,) bool
    n_blobs: int
    extra_blobs: int          # max(0, n_blobs - n_lights)
    status_str: str
    last_known: np.ndarray    # (n, 2) last known / predicted positions (NaN: never seen)
    assigned: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # det index or -1
    blobs: Blobs | None = None


def _invalid_result(n: int, status: str, last_known, n_blobs: int = 0) -> TrackResult:
    lk = (np.full((n, 2), np.nan) if last_known is None
          else np.array(last_known, float).reshape(n, 2))
    return TrackResult(np.full((n, 2), np.nan), np.zeros(n, bool), n_blobs,
                       max(0, n_blobs - n), status, lk, -np.ones(n, int), None)


def _check_image(image, params: TrackParams) -> str | None:
    if image is None:
        return "no image"
    a = np.asarray(image)
    if a.dtype != np.uint8:
        return f"bad dtype {a.dtype}"
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (1, 3, 4)):
        return f"bad shape {a.shape}"
    if a.shape[0] < 3 or a.shape[1] < 3:
        return f"image too small {a.shape[1]}x{a.shape[0]}"
    if params.expected_size is not None:
        W, H = params.expected_size
        if (a.shape[1], a.shape[0]) != (int(W), int(H)):
            return f"wrong size {a.shape[1]}x{a.shape[0]} (expected {W}x{H})"
    return None


def track_frame(previous_uv, image, n_lights: int,
                params: TrackParams | None = None,
                last_known=None) -> TrackResult:
    """Detect the lights in ``image`` and carry their identities forward.

    previous_uv: (n, 2) or flat (2n,) positions from the previous frame (NaN
        for invalid lights) or None.
    image: (H, W, 4|3) or (H, W) uint8 array, or None.
    last_known: (n, 2) last known / predicted positions (from the previous
        :class:`TrackResult`), or None.  If every entry of both
        ``previous_uv`` and ``last_known`` is NaN/None, the tracker is not yet
        initialised and the first-frame rule applies.
    Never raises for a bad image: returns all-invalid with a status string.
    See the module docstring for the rules.
    """
    p = params or TrackParams()
    n = int(n_lights)
    prev = (np.full((n, 2), np.nan) if previous_uv is None
            else np.array(previous_uv, float).reshape(n, 2))
    lk = (prev.copy() if last_known is None
          else np.array(last_known, float).reshape(n, 2))
    lk = np.where(np.isfinite(prev), prev, lk)
    initialised = bool(np.isfinite(lk).any())

    err = _check_image(image, p)
    if err is not None:
        return _invalid_result(n, err, lk if initialised else None)
    try:
        blobs = detect_blobs(np.asarray(image), p.threshold, p.min_area,
                             p.dilate_px, p.border_margin)
    except Exception as e:  # defensive: never take the simulation down
        return _invalid_result(n, f"detection failed: {e}", lk if initialised else None)
    m = len(blobs)
    extra = max(0, m - n)
    merged = merged_flags(blobs.areas, p.merge_area_ratio)
    partial = partial_flags(blobs.areas, p.partial_area_ratio)
    clean = ~merged & ~partial & ~blobs.touches_border
    dets = blobs.centroids

    if not initialised:
        if m == n and clean.all():
            order = initial_identities(blobs, n, p.row_tol_px)
            uv = dets[order].copy()
            return TrackResult(uv, np.ones(n, bool), m, extra, "initialised",
                               uv.copy(), order, blobs)
        res = _invalid_result(n, f"waiting for {n} clean blobs (found {m}"
                              f"{', merged' if merged.any() else ''}"
                              f"{', border' if blobs.touches_border.any() else ''})",
                              None, m)
        res.blobs = blobs
        return res

    # --- tracking of previously valid lights ---------------------------------
    idx = _gated_assignment(prev, dets, p.gate_px) if m else -np.ones(n, int)
    valid = idx >= 0
    notes = []
    # merged / border detections -> invalid light
    for k in np.flatnonzero(valid):
        if merged[idx[k]]:
            valid[k] = False
            notes.append(f"L{k} merged")
        elif partial[idx[k]]:
            valid[k] = False
            notes.append(f"L{k} partly hidden")
        elif blobs.touches_border[idx[k]]:
            valid[k] = False
            notes.append(f"L{k} at border")
    # shared detection: a lost light whose gate holds another light's blob
    prev_ok = np.all(np.isfinite(prev), axis=1)
    for L in np.flatnonzero(prev_ok & (idx < 0)):
        for M in np.flatnonzero(idx >= 0):
            D = dets[idx[M]]
            dL = float(np.hypot(*(D - prev[L])))
            dM = float(np.hypot(*(D - prev[M])))
            if dL <= p.gate_px and dL <= p.share_ratio * max(dM, 1.0):
                if valid[M]:
                    notes.append(f"L{L}/L{M} share a blob")
                valid[M] = False
    uv = np.full((n, 2), np.nan)
    uv[valid] = dets[idx[valid]]

    # --- predict lost lights by the mean displacement of the tracked ones ----
    both = valid & prev_ok
    shift = (uv[both] - prev[both]).mean(axis=0) if both.any() else np.zeros(2)
    new_lk = lk.copy()
    lost = ~prev_ok & np.all(np.isfinite(lk), axis=1)
    new_lk[lost] += shift
    # lights that just became invalid keep their previous position (+shift),
    # except border blobs, whose (biased) centroid is still the best estimate
    just_lost = prev_ok & ~valid
    new_lk[just_lost] = prev[just_lost] + shift
    for k in np.flatnonzero(just_lost & (idx >= 0)):
        if blobs.touches_border[idx[k]]:
            new_lk[k] = dets[idx[k]]

    # --- re-acquisition ------------------------------------------------------
    used = set(int(i) for i in idx[idx >= 0])
    if lost.any() and m:
        anchors = np.vstack([uv[valid], prev[prev_ok]]) if (valid.any() or prev_ok.any()) \
            else np.zeros((0, 2))
        left = []
        for j in range(m):
            if j in used or not clean[j]:
                continue
            if anchors.shape[0]:
                dmin = float(np.min(np.hypot(*(anchors - dets[j]).T)))
                if dmin <= p.gate_px:
                    continue
            left.append(j)
        if left:
            lost_idx = np.flatnonzero(lost)
            ridx = _gated_assignment(new_lk[lost_idx], dets[left], p.reacquire_gate)
            for a, (L, r) in enumerate(zip(lost_idx, ridx)):
                if r < 0:
                    continue
                j = left[r]
                # ambiguous if another lost light that found nothing could
                # equally be this blob (e.g. two lost lights now merged)
                dL = float(np.hypot(*(dets[j] - new_lk[L])))
                amb = False
                for b2, L2 in enumerate(lost_idx):
                    if b2 == a or ridx[b2] >= 0:
                        continue
                    d2 = float(np.hypot(*(dets[j] - new_lk[L2])))
                    if d2 <= max(p.gate_px, p.share_ratio * max(dL, 1.0)):
                        amb = True
                        break
                if amb:
                    notes.append(f"L{L} ambiguous re-acquisition refused")
                    continue
                idx[L] = j
                valid[L] = True
                uv[L] = dets[j]
                notes.append(f"L{L} re-acquired")
    new_lk[valid] = uv[valid]

    nv = int(valid.sum())
    status = f"tracking {nv}/{n} valid, {m} blobs"
    if extra:
        status += f", {extra} extra"
    if notes:
        status += "; " + "; ".join(notes)
    assigned = np.where(valid, idx, -1)
    return TrackResult(uv, valid, m, extra, status, new_lk, assigned, blobs)
