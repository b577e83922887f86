"""Step 1 per frame: detect the lights and carry their identities forward (:func:`track_frame`).

Plain numpy + OpenCV + scipy; no Drake.  The Drake wrapper is
:class:`tanview_drake.systems.light_tracker.LightTracker`, which only calls :func:`track_frame` once
per camera frame.  Detection is :mod:`.detection`, the assignment itself :mod:`.assignment`.

Identity rules (what :func:`track_frame` does)
----------------------------------------------
1. **First frame** (no light has ever been seen): exactly ``n`` clean blobs
   (none touching the border, none suspected merged) are required.  They are
   ordered by :func:`initial_identities` (top-to-bottom rows, left-to-right
   within a row).  Otherwise every light stays invalid and the next frame is
   tried again.
2. **Tracking**: every light that was valid in the previous frame is matched
   to a detection by an optimal assignment (:func:`.assignment.gated_assignment`) minimising the sum of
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

from dataclasses import dataclass, field

import numpy as np

from .assignment import gated_assignment, initial_identities
from .detection import Blobs, detect_blobs, merged_flags, partial_flags

__all__ = ["TrackParams", "TrackResult", "track_frame"]


@dataclass
class TrackParams:
    """Thresholds of Step 1's tracker (see the identity rules in the module docstring)."""

    threshold: int = 200
    min_area: int = 4
    gate_px: float = 25.0
    reacquire_gate_px: float | None = None  # None -> 3 * gate_px
    merge_area_ratio: float = 1.8
    # A blob smaller than this fraction of the median of the others is a light partly hidden
    # (by the object or the image edge): its centroid is biased by pixels, so it is not used.
    partial_area_ratio: float = 0.55
    share_ratio: float = 2.0
    expected_size: tuple[int, int] | None = None  # (W, H)
    dilate_px: int = 2
    border_margin: int = 1
    row_tol_px: float = 10.0

    @property
    def reacquire_gate(self) -> float:
        return 3.0 * self.gate_px if self.reacquire_gate_px is None else float(self.reacquire_gate_px)


@dataclass
class TrackResult:
    """One frame's tracks: positions and validity per light, and what the detector saw."""

    uv: np.ndarray  # (n, 2), NaN where invalid
    valid: np.ndarray  # (n,) bool
    n_blobs: int
    extra_blobs: int  # max(0, n_blobs - n_lights)
    status_str: str
    last_known: np.ndarray  # (n, 2) last known / predicted positions (NaN: never seen)
    assigned: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # det index or -1
    blobs: Blobs | None = None


def _invalid_result(n: int, status: str, last_known: np.ndarray | None, n_blobs: int = 0) -> TrackResult:
    lk = np.full((n, 2), np.nan) if last_known is None else np.array(last_known, float).reshape(n, 2)
    return TrackResult(
        np.full((n, 2), np.nan), np.zeros(n, bool), n_blobs, max(0, n_blobs - n), status, lk, -np.ones(n, int), None
    )


def _check_image(image: np.ndarray | None, params: TrackParams) -> str | None:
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


def track_frame(
    previous_uv: np.ndarray | None,
    image: np.ndarray | None,
    n_lights: int,
    params: TrackParams | None = None,
    last_known: np.ndarray | None = None,
) -> TrackResult:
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
    prev = np.full((n, 2), np.nan) if previous_uv is None else np.array(previous_uv, float).reshape(n, 2)
    lk = prev.copy() if last_known is None else np.array(last_known, float).reshape(n, 2)
    lk = np.where(np.isfinite(prev), prev, lk)
    initialised = bool(np.isfinite(lk).any())

    err = _check_image(image, p)
    if err is not None:
        return _invalid_result(n, err, lk if initialised else None)
    try:
        blobs = detect_blobs(np.asarray(image), p.threshold, p.min_area, p.dilate_px, p.border_margin)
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
            return TrackResult(uv, np.ones(n, bool), m, extra, "initialised", uv.copy(), order, blobs)
        res = _invalid_result(
            n,
            f"waiting for {n} clean blobs (found {m}"
            f"{', merged' if merged.any() else ''}"
            f"{', border' if blobs.touches_border.any() else ''})",
            None,
            m,
        )
        res.blobs = blobs
        return res

    # --- tracking of previously valid lights ---------------------------------
    idx = gated_assignment(prev, dets, p.gate_px) if m else -np.ones(n, int)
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
        anchors = np.vstack([uv[valid], prev[prev_ok]]) if (valid.any() or prev_ok.any()) else np.zeros((0, 2))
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
            ridx = gated_assignment(new_lk[lost_idx], dets[left], p.reacquire_gate)
            for a, (L, r) in enumerate(zip(lost_idx, ridx, strict=True)):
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
