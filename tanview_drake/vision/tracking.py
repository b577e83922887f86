"""Step 1 per frame: detect the lights and carry their identities forward (:func:`track_frame`).

Plain numpy + OpenCV + scipy; no Drake.  The Drake wrapper is
:class:`tanview_drake.systems.light_tracker.LightTracker`, which only calls :func:`track_frame` once
per camera frame.  Detection is :mod:`.detection`, the assignment itself :mod:`.assignment`.

Identity rules (what :func:`track_frame` does)
----------------------------------------------
0. **Scale**: every window and gate is a multiple of the radius of a whole
   light in the current image (:func:`.detection.expected_light_radius`), so
   resolution and camera distance change nothing but the information
   available; an explicit ``*_px`` in :class:`TrackParams` overrides.
1. **First frame** (no light has ever been seen): between ``min_lights``
   (4, what the affine frame needs) and ``n`` clean blobs (whole lights: not
   touching the border, not merged, not cut, see :func:`.detection.cut_flags`).
   They take identities 0..k-1 in the order of :func:`initial_identities`
   (top-to-bottom rows, left-to-right within a row); the other identities
   wait for rule 7.  Otherwise every light stays invalid and the next frame
   is tried again.  The identities only need to be consistent from frame to
   frame (Step 2 factorises tracks with missing entries); which model light
   each one is, is for evaluation alone.
2. **Tracking**: every light that was valid in the previous frame is matched
   to a detection by an optimal assignment (:func:`.assignment.gated_assignment`) minimising the sum of
   squared distances, with a gate of ``gate_radii`` light radii around its constant-velocity
   prediction (previous position plus its last image velocity: in Step 8's fast sweep lights
   move several radii per frame and two that cross move in opposite directions).  A light whose
   velocity changed by ``dv`` px from one frame to the next has a prediction uncertain by as much
   (a blob mis-tracked for one frame gives a velocity off by twice its displacement): its gate is
   widened by ``dv``, by at most one gate, so that one bad measurement cannot throw the light out
   of its gate and leave its blob to another light (issue 14, fault 4).
   A light with no detection inside its gate is invalid (NaN), never guessed.
3. **Merged or cut lights**: a detection whose area exceeds ``merge_area_ratio``
   times the median area of the other detections is "merged", one whose
   shape is not that of a whole light is "cut"; a light
   assigned to either is invalid, except a light valid in the previous frame whose blob is
   within ``max_bias_px`` of it while the scene is still (the lights' median displacement below
   ``max_bias_px``): a rigid scene at rest cannot start to cut a light, so the flag is the
   raster's noise at the test's threshold. In motion, a light valid in the previous frame whose
   blob is within ``max_bias_px`` of its constant-velocity prediction is judged with the raster
   allowance of a whole light (:func:`.detection.cut_flags`' ``whole``: the cap, not twice the
   frame's noisy median third moment); every other shape test is unchanged.  A detection is also
   treated as shared when a previously-valid light that got no detection has it inside its gate and is
   nearly as close to it as the light it was assigned to
   (``d_lost <= share_ratio * max(d_owner, 1 px)``): then both lights are
   invalid.
4. **Border**: a detection touching the image border (within
   ``border_margin`` px) is assigned like any other (so it cannot be handed to
   another light) but its light is reported invalid.
5. **Re-acquisition**: a lost light keeps a *last known position*, which
   coasts at the light's own velocity in the last frame the scene moved (its *speed profile*),
   scaled as the tracked lights' velocities scale against theirs, for ``coast_frames`` frames
   and for as long after as that scaling explains the tracked lights' motion (two
   lights that merge come apart where their own motion takes them, crossing
   or turning back with the others, through a stop: the swaps of the robustness family), then
   is moved every frame by the
   mean image displacement of the lights that were
   valid in both the previous and the current frame or, once Step 2 has built
   the affine frame (``points``) and four lights with coordinates are valid,
   set to the frame's prediction ``Π A_i + o`` (Eq. 1 fitted to them): a
   light that moves unlike the others (its depth differs) is then looked for
   where it is, not where the mean motion puts it. A light lost in this frame or the one before
   keeps its own constant-velocity prediction instead, within its tracking gate (Eq. 1 of four
   lights is exactly determined and carries their perspective error whole), and a velocity is
   only ever the difference of two measurements or of two predictions.  A leftover detection
   (unassigned, clean, and farther than ``gate_px`` from every light valid in
   this or the previous frame, the latter's gate widened as in rule 2) may re-acquire a lost
   light if it lies within ``reacquire_gate_px`` of that light's last known position; a leftover
   blob that is not a whole light (cut, merged, at the border) takes part in this assignment
   too, and the lost light it goes to stays invalid: its own blob is still seen, cut, and it
   must not take a whole blob farther away (again an
   optimal gated assignment, first among the lights whose position is a fresh
   prediction, by the affine frame or coasting, then among the others on the
   detections left).  The re-acquisition is refused as ambiguous if
   another lost light that got no detection has its last known position
   within ``max(gate_px, share_ratio * d)`` of the same detection (``d``: the
   distance of the winning light), e.g. two lost lights now merged into one
   blob.  In a still scene, lights lost for ``coast_frames`` or more without the frame's
   prediction are not bound to their (possibly far-coasted) guesses: when the leftover clean
   blobs are no more than these lights, their gate is the whole image (a wrong pairing is
   undone by Property 1 in the LightTracker).
6. **Extra blobs**: ``extra_blobs = max(0, n_blobs - n_lights)`` is reported.
   Extra detections are only ever assigned through a gate (the image-wide one above only when
   there is no extra blob to take).
7. **New lights**: an identity that has never been seen (hidden at the start)
   takes a leftover clean detection that is farther than the gate from every
   tracked light and farther than the re-acquisition gate from every lost
   light's last known position (so it cannot be a lost light coming back);
   several at once in reading order.
8. **Mis-tracked lights** (a reflection on a light, issue 14 fault 4): a tracked light whose
   motion in this frame departs from the others' by more than ``MISTRACK_RADII`` light radii
   (each against their speed ratio times its own profile, leave one out) stays valid, its
   measurement is for the estimator to reject by the affine fit, but it is left out of the
   hidden lights' Eq. 1 prediction, and its velocity and last known position are what the
   others' motion gives it, so the next frame looks for it where the light is. Without a speed
   profile (the scene has not moved yet, or a jump in a still scene was all that moved) and with
   the others still, their median motion is what a light may do: at rest a light cannot jump
   while the others stay, with any number of lights tracked (the faulted 320x240 run: a mis-track
   taught a light a 7 px velocity with four lights valid, and it followed reflections next to a
   hidden light for three frames). Its jump is not the scene moving: it teaches no light a speed
   profile. The estimator can reject one such light a frame, by Eq. 1 fitted to the others, and
   only with ``REJECT_MIN_LIGHTS`` (5) valid lights with affine coordinates counting it (four fit
   any Π exactly): with fewer, the mis-tracked lights are reported invalid for the frame
   (*withheld*: ``mistracked_uv`` keeps the measurement, and the next frame tracks the light on
   as if valid). Π, hence C, is then defined by the others only (three lights and a merged pair)
   or undefined, and the controller holds instead of taking a corrupt sample into its Broyden
   update. A light whose measurement moves again by as much as it was doubted for is moving at
   its own constant velocity, not jumping: it is followed (not a rigid scene's motion, but the
   crossing tests' synthetic one).
9. **Merged pairs** (issue 14): two untracked lights whose predictions (rule 5) both have one
   blob as their nearest, within the gate, and no third one, while no tracked light has it, are
   that blob merged when its shape is the union of two discs of the radii the two lights had
   when last whole (:func:`.detection.merged_pair_fraction`; each light's radius is kept,
   ``light_radii``: under perspective a nearer light is larger, and the union's centroid leans
   to it). The union is symmetric about the line of centres, so its centroid is the image of
   the point at the fraction t the radii and separation fix (the midpoint for equal discs): it
   is reported as the pair's measurement (``pairs``, ``pair_uv``, ``pair_t``), never as either
   light's position; both stay invalid. Eq. 1 fitted to the valid lights and the pairs predicts
   both lights (rule 5), so they come apart with their own identities.
10. **Return to a pose seen at rest**: every frame at rest (rule 5's sense), each tracked light
   keeps a snapshot of where all the tracked lights are (``rest_at``). A lost light without Eq.
   1's prediction whose snapshot shares at least ``RETURN_MIN_LIGHTS`` (three) lights tracked now
   is predicted once they are back near where they were in it (RMS within ``RETURN_RADII`` light
   radii, over its speed ratio to them): its position then, moved by the :func:`displacement_field`
   of those lights since. The scene is rigid, so the same image of four lights not on one plane
   is the same Π of Eq. 1 (eight unknowns), hence the same image of every light; three fix Π on
   their plane only, and a pose that turns about it puts the others anywhere (doll_head_right:
   after Step 8's turn two lights merged and three came back to within a radius of a snapshot
   taken before it, the lost light was put 36 px off, onto its neighbour's blob, and the
   identities stayed swapped for 7 s), so once Step 2's affine coordinates exist the lights must
   not lie on one plane in them, which refuses three; before them (Step 2's sweep, one joint out
   and back) three are taken. A field that moves the light by more than a radius past
   that bound extrapolates (lights near one line) and predicts nothing. This follows any
   path out and back (Step 2's sweep and its reversals, which rule 5's speed profile does not:
   the full-box accuracy run 3 lost a light in the sweep, and its coasted guess was 81 px off when
   the sweep came back to its start). The light is then looked for first, like a light Eq. 1
   predicts, but only within a light radius and that bound of the prediction: a reflection two
   radii from where the light was is not it, and an ambiguous blob stays unassigned.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..core import affine
from .assignment import gated_assignment, initial_identities
from .detection import (
    OUTLINE_ERROR_PX,
    Blobs,
    _all,
    _any,
    area_flags,
    cut_flags,
    detect_blobs,
    expected_light_radius,
    merged_pair_fraction,
    refine_fxaa,
)

__all__ = [
    "RIM_FIT_STATE0",
    "TrackParams",
    "TrackResult",
    "displacement_field",
    "fxaa_at_rest",
    "rest_bound_px",
    "next_rim_fit_state",
    "rim_fit_due",
    "track_frame",
]


@dataclass
class TrackParams:
    """Thresholds of Step 1's tracker (see the identity rules in the module docstring)."""

    threshold: int = 200
    min_area: int = 4
    # Gates in light radii (a light moves a few radii per frame at most in any set-up where it is
    # tracked at all): 3 radii is the former 25 px at 480 rows. gate_px, if given, overrides.
    gate_radii: float = 3.0
    gate_px: float | None = None
    reacquire_gate_px: float | None = None  # None -> 3 * gate
    merge_area_ratio: float = 1.8
    # A blob smaller than this fraction of the median of the others is a light partly hidden
    # (by the object or the image edge): its centroid is biased by pixels, so it is not used.
    partial_area_ratio: float = 0.55
    share_ratio: float = 2.0
    expected_size: tuple[int, int] | None = None  # (W, H)
    dilate_px: int = 2
    border_margin: int = 1
    # Two lights are in one row of the reading order when their heights differ by less than this
    # many light radii (the former 10 px at 480 rows).
    row_tol_radii: float = 1.2
    row_tol_px: float | None = None
    # The most a cut may bias a centroid before the light is flagged (see detection.cut_flags).
    max_bias_px: float = 0.1
    # The affine frame needs four lights (Step 2): tracking may start with that many.
    min_lights: int = 4
    # A light lost with fewer than four others valid (no affine prediction) coasts at its own
    # last velocity for this many frames (two lights crossing in a fast sweep move apart at their
    # own speeds, not at the others' mean), then follows the others' mean motion.
    coast_frames: int = 15

    def gate(self, light_radius_px: float) -> float:
        """The tracking gate (px) for lights of this radius in the image."""
        return float(self.gate_px) if self.gate_px is not None else self.gate_radii * float(light_radius_px)

    def reacquire_gate(self, light_radius_px: float) -> float:
        """The re-acquisition gate (px) around a lost light's last known position."""
        if self.reacquire_gate_px is not None:
            return float(self.reacquire_gate_px)
        return 3.0 * self.gate(light_radius_px)

    def row_tol(self, light_radius_px: float) -> float:
        """The row band (px) of the first frame's reading order."""
        return float(self.row_tol_px) if self.row_tol_px is not None else self.row_tol_radii * float(light_radius_px)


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
    # Invalid lights whose `last_known` is this frame's affine prediction (Eq. 1 from the valid
    # ones): an estimate to show, never a measurement.
    predicted: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    radius_px: float = float("nan")  # the radius of a whole light in this frame (rule 0)
    # (n, 2) image velocity (px per frame) of each light: measured for valid lights, the motion
    # given to its prediction for the others (rule 2); and frames since each light was valid or
    # predicted by the affine frame (how long its prediction has been a guess).
    velocity: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    lost_frames: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # (n,) how much each light's velocity changed in this frame (px per frame): the uncertainty
    # of its next constant-velocity prediction, which widens its next gate (rule 2).
    velocity_change: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # (n, 2) each light's velocity in the last frame the scene moved (rule 5's speed profile).
    profile: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    # (k, 2) light indices of the blobs that are two lights merged (rule 9), and (k, 2) each
    # blob's centroid: the image of the midpoint of the two, a measurement for Eq. 1 with the
    # affine coordinates (A_i + A_j) / 2, never the position of either light.
    pairs: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), int))
    pair_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    pair_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (k,) the fraction t of rule 9
    # (n,) each light's moment radius (px) when it was last tracked whole (NaN: never), rule 9.
    light_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # (n, n, 2) rule 10's snapshots: row L holds every light's position (NaN: not tracked) in the
    # last frame at rest in which light L was tracked.
    rest_at: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))
    # (n, 2) the blob a withheld light (rule 8: mis-tracked, with no redundancy left for the
    # estimator to reject it) was measured at, NaN for every other light: invalid in `uv`, it is
    # tracked on from `last_known` in the next frame, and its measurement is what a camera bump is
    # told by there (pass it back as `mistracked_uv`).
    mistracked_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    # (n,) the lights rule 8 doubted in this frame, valid (for the estimator to reject) or withheld:
    # a fit of Eq. 1 to this frame's lights is off by their error, not by a swap of identities.
    mistracked: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    # (n,) frames in a row each light has been tracked (withheld ones too; 0: not tracked now).
    tracked_frames: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # (n, 2) each valid light's outline centre in this frame (NaN else; the FXAA fit's rest test,
    # :func:`fxaa_at_rest`), where its FXAA correction was fitted in this rest period (NaN: none)
    # and that correction (px: the fit's centre less the outline's, 0 where the fit is not kept).
    outline_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    fxaa_at: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    fxaa_correction: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    fxaa_fitted: bool = False  # whether this frame ran the FXAA fit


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


def _affine_prediction(
    points: np.ndarray | None,
    uv: np.ndarray,
    valid: np.ndarray,
    pairs: np.ndarray | None = None,
    pair_uv: np.ndarray | None = None,
    pair_t: np.ndarray | None = None,
) -> np.ndarray | None:
    """Every light's image position by the affine frame fitted to this frame's valid lights and
    merged pairs (Eq. 1, as Step 4's Π), or None without a frame or with fewer than four points."""
    if points is None:
        return None
    A = np.asarray(points, float).reshape(-1, 3)
    if A.shape[0] != uv.shape[0]:
        return None
    P = np.zeros((0, 2), int) if pairs is None else pairs
    Q = np.zeros((0, 2)) if pair_uv is None else pair_uv
    try:
        Pi, o = affine.projection_matrix_merged(A, uv, valid, P, Q, pair_t)
    except (affine.DegenerateFrameError, ValueError):
        return None
    return A @ Pi.T + o


def _merged_pairs(
    blobs: Blobs,
    clean: np.ndarray,
    predicted_uv: np.ndarray,
    candidate: np.ndarray,
    taken: set[int],
    gate: float,
    light_radii: np.ndarray,
    max_bias_px: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Rule 9: the blobs that are two untracked lights merged, as (k, 2) light pairs, the blobs'
    indices (k,) and the fractions t (k,), with a note for each merge refused. `predicted_uv`
    (n, 2): where each light is looked for in this frame; `candidate` (n,): the lights not
    tracked in it; `taken`: the blobs tracked lights hold; `light_radii` (n,): each light's
    radius when last whole."""
    none = np.zeros((0, 2), int), np.zeros(0, int), np.zeros(0), []
    m = len(blobs)
    if m == 0 or not _any(clean):
        return none
    lights = np.flatnonzero(candidate & _all(np.isfinite(predicted_uv), axis=1))
    if lights.size < 2:
        return none
    # The whole lights' coverage over their discs' (the raster's rim), which a merge shares.
    whole_fill = float(_median0(np.asarray(blobs.fill)[clean]))
    d = np.hypot(*(predicted_uv[lights, None, :] - blobs.centroids[None, :, :]).transpose(2, 0, 1))
    nearest = np.argmin(d, axis=1)
    inside = d[np.arange(lights.size), nearest] <= gate
    pairs, which, ts, notes = [], [], [], []
    for j in np.unique(nearest[inside]):
        in_j = lights[inside & (nearest == j)]
        if int(j) in taken or in_j.size < 2:
            continue
        if in_j.size > 2:
            notes.append(f"L{'/L'.join(map(str, in_j))} merged: more than two, no measurement")
            continue
        t, sep = merged_pair_fraction(
            blobs, int(j), light_radii[in_j[0]], light_radii[in_j[1]], whole_fill, max_bias_px
        )
        # Both lights are looked for inside the blob: within half the separation its shape gives
        # and a light's radius of its centroid (a light lost elsewhere whose guess drifted next to
        # a whole light is not half of it).
        reach = 0.5 * sep + float(np.nanmax(light_radii[in_j])) if np.isfinite(t) else np.nan
        if not np.isfinite(t) or _any(np.hypot(*(predicted_uv[in_j] - blobs.centroids[j]).T) > reach):
            notes.append(f"L{in_j[0]}/L{in_j[1]} merged, not two whole lights: no measurement")
            continue
        pairs.append(in_j)
        which.append(int(j))
        ts.append(t)
    if not pairs:
        return np.zeros((0, 2), int), np.zeros(0, int), np.zeros(0), notes
    return np.asarray(pairs, int), np.asarray(which, int), np.asarray(ts, float), notes


# Below this many light radii per frame (RMS over the tracked lights) the scene is at rest: its
# motion has no direction to learn a speed profile from.
REST_RADII_PER_FRAME = 0.01
# The tracked lights move along the speed profile when it explains their motion to within this
# fraction of its size (or REST_RADII_PER_FRAME, whichever is larger).
PROFILE_FIT = 0.5


def _is_moving(v: np.ndarray, radius_px: float) -> bool:
    """Whether the tracked lights' image velocities v (k, 2) show the scene moving."""
    if v.shape[0] == 0 or not np.isfinite(radius_px):
        return v.shape[0] == 0  # nothing tracked in both frames: keep what is known
    return float(_sum(v**2)) >= v.shape[0] * (REST_RADII_PER_FRAME * radius_px) ** 2


# A tracked light whose motion departs from the others' (along the speed profile) by more than
# this many light radii was mis-tracked in this frame (a reflection on it, issue 14 fault 4): its
# blob is not where the rigid scene puts the light.
MISTRACK_RADII = 0.5
# Lights whose median motion in a frame is below this many light radii (or max_bias_px) are still:
# at rest the centroids of whole lights jitter by hundredths of a radius.
STILL_RADII = 0.05


def displacement_field(before: np.ndarray, after: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Where the image points ``at`` (k, 2) go under the 2-D motion that takes the tracked lights
    from ``before`` to ``after`` (m, 2 each; rows with NaN are left out): an affine map for three
    or more lights not on one line (least squares), a similarity for two, a translation for one;
    NaN for none. The lights are rigid with one another, so a light not tracked moves as the
    image of the scene does around it (rule 10): this follows stops and reversals of any motion,
    needs no speed profile and no affine frame, and is exact where the others are back where they
    were."""
    at = np.asarray(at, float).reshape(-1, 2)
    b, a = np.asarray(before, float).reshape(-1, 2), np.asarray(after, float).reshape(-1, 2)
    ok = _all(np.isfinite(b) & np.isfinite(a), axis=1)
    b, a = b[ok], a[ok]
    if b.shape[0] == 0:
        return np.full(at.shape, np.nan)
    cb, ca = b.mean(axis=0), a.mean(axis=0)
    B, Ab = b - cb, a - ca
    if b.shape[0] >= 3 and np.linalg.matrix_rank(B, tol=1e-6 * max(1.0, float(np.abs(B).max()))) == 2:
        M, *_ = np.linalg.lstsq(B, Ab, rcond=None)  # (2, 2): rows of the linear part, transposed
        return ca + (at - cb) @ M
    zb, za = B[:, 0] + 1j * B[:, 1], Ab[:, 0] + 1j * Ab[:, 1]
    den = float(np.vdot(zb, zb).real)
    s = np.vdot(zb, za) / den if den > 1e-12 else 1.0  # rotation and scale (1 for one light)
    z = ((at - cb) @ np.array([1.0, 1j])) * s
    return ca + np.c_[z.real, z.imag]


def _finite(a: np.ndarray) -> np.ndarray:
    """np.nan_to_num(a) (a itself when every entry is finite, as nearly always: the check is a
    fraction of nan_to_num's cost)."""
    return a if _all(np.isfinite(a), axis=None) else np.nan_to_num(a)


def _median0(a: np.ndarray) -> np.ndarray:
    """np.median(a, axis=0), the same values by one sort (np.median's own overhead is most of the
    cost of a median of a few lights)."""
    a = np.asarray(a, float)
    n = a.shape[0]
    if n == 0 or not _all(np.isfinite(a), axis=None):
        return np.median(a, axis=0)
    srt = np.sort(a, axis=0)
    h = n // 2
    return srt[h] if n % 2 else 0.5 * (srt[h - 1] + srt[h])


def _others_medians(values: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Row i: np.median(values[others[i]], axis=0) for finite ``values`` (k, ...) and a mask
    ``others`` (k, k) (NaN for an empty row): every light's leave-one-out median from one sort of a
    (k, k, ...) array in which the entries left out are +inf (rule 8 takes two per light, every
    frame), the same values as :func:`_median0` of each row."""
    k = values.shape[0]
    masked = np.where(others.reshape((k, k) + (1,) * (values.ndim - 1)), values[None], np.inf)
    srt = np.sort(masked, axis=1)
    count = np.count_nonzero(others, axis=1)
    rows = np.arange(k)
    hi = count // 2
    lo = np.maximum(hi - 1 + count % 2, 0)
    # The middle entry twice for an odd count: 0.5 * (x + x) is x exactly.
    med = 0.5 * (srt[rows, lo] + srt[rows, np.minimum(hi, k - 1)])
    med[count == 0] = np.nan
    return med


def _motions_without(
    v: np.ndarray, profile: np.ndarray, out: np.ndarray, radius_px: float, still_px: float
) -> np.ndarray:
    """Rule 8: the motion (k, 2) the tracked lights not yet doubted (``~out``), less the light
    itself, give each light (velocities v (k, 2), speed profiles (k, 2)): its profile at their speed
    ratio (least squares), or without a profile among them, while they are still (median motion
    within ``still_px``), their median motion; NaN where they move without a profile."""
    k = v.shape[0]
    others = ~out[None, :] & ~np.eye(k, dtype=bool)
    w = others.astype(float)
    den = w @ np.einsum("ij,ij->i", profile, profile)
    # No speed profile yet (or none given) among the others: nothing to compare with.
    known = den >= np.count_nonzero(others, axis=1) * (REST_RADII_PER_FRAME * radius_px) ** 2
    e = np.empty((k, 2))
    if known.any():
        num = w @ np.einsum("ij,ij->i", v, profile)
        ratio = np.clip(num / np.where(known, den, 1.0), -3.0, 3.0)
        e[:] = ratio[:, None] * profile
    if not known.all():
        # The others' median speed and median motion, from one sort.
        med = _others_medians(np.column_stack((np.hypot(v[:, 0], v[:, 1]), v)), others)
        rest = ~known
        e[rest] = np.where((med[:, 0] <= still_px)[:, None], med[:, 1:], np.nan)[rest]
    return e


def _deviations(v: np.ndarray, profile: np.ndarray, out: np.ndarray, radius_px: float, still_px: float) -> np.ndarray:
    """Rule 8: how far (k,) each light not yet doubted moves from the motion the others give it
    (:func:`_motions_without`), in units of MISTRACK_RADII light radii or PROFILE_FIT of its own
    motion, whichever is larger; 0 for the doubted lights and where the others give no motion."""
    e = _motions_without(v, profile, out, radius_px, still_px)
    given = ~out & np.isfinite(e).all(axis=1)
    off = np.hypot(v[:, 0] - e[:, 0], v[:, 1] - e[:, 1])
    bound = np.maximum(MISTRACK_RADII * radius_px, PROFILE_FIT * np.hypot(v[:, 0], v[:, 1]))
    return np.where(given, off / bound, 0.0)


def _none_beyond(v: np.ndarray, profile: np.ndarray, radius_px: float) -> bool:
    """Whether no light can depart from the motion the others give it by MISTRACK_RADII light
    radii (rule 8, nothing doubted yet), from bounds on that motion alone: the others' median
    motion is within the range of the lights' motions, and a speed ratio fitted to k - 1 lights
    with a known profile is at most 3 and at most ``|v| / (sqrt(k - 1) floor)`` (Cauchy-Schwarz,
    their profiles' squared sum being at least (k - 1) floor**2). At rest every light's bound is a
    fraction of a radius, and the leave-one-out fits need not be made."""
    k = v.shape[0]
    floor = REST_RADII_PER_FRAME * radius_px
    v_norm = float(np.sqrt(np.add.reduce(v * v, axis=None)))
    ratio = min(3.0, v_norm / (np.sqrt(k - 1) * floor)) if floor > 0.0 else 3.0
    spread = np.maximum.reduce(v, axis=0) - np.minimum.reduce(v, axis=0)  # np.ptp's values
    reach = np.maximum(
        np.hypot(spread[0], spread[1]),
        np.hypot(v[:, 0], v[:, 1]) + ratio * np.hypot(profile[:, 0], profile[:, 1]),
    )
    # (A margin far above the rounding of the fits' sums.)
    return bool(float(np.maximum.reduce(reach)) * (1.0 + 1e-9) < MISTRACK_RADII * radius_px)


def _mistracked(
    v: np.ndarray, profile: np.ndarray, radius_px: float, still_px: float = -1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Which of the tracked lights (velocities v (k, 2) this frame, speed profiles (k, 2)) moved
    unlike the others, and the motion (k, 2) the others give each (its profile at their speed
    ratio). Each light is held against the ratio fitted to the others not yet doubted (leave one
    out); the worst beyond MISTRACK_RADII light radii and PROFILE_FIT of its own motion is doubted,
    and so on, a minority at most (a mis-tracked light is one among the others; all lights moving
    at once unlike their profile is the scene: a bump of the camera). Where no speed profile is
    known (the scene has not moved yet, or only a light's jump in a still scene moved it) and the
    others are still (their median motion within ``still_px``), the motion they give it is their
    median: at rest a light cannot jump while the others stay, whatever the number of lights (a
    median, not a fitted field: another light's jump must not move the others' prediction). While
    they move, without a profile, nothing says how far a light's own motion may differ from
    theirs (parallax). Every light's leave-one-out motion is computed at once
    (:func:`_motions_without`)."""
    k = v.shape[0]
    out, expected = np.zeros(k, bool), v.copy()
    if k < 3 or not np.isfinite(radius_px) or _none_beyond(v, profile, radius_px):
        return out, expected
    while out.sum() < (k - 1) // 2:
        beyond = np.flatnonzero(_deviations(v, profile, out, radius_px, still_px) > 1.0)
        if not beyond.size:
            break
        # Of the lights beyond the bound, the one whose doubt leaves the others agreeing best: a
        # mis-tracked light's jump along its profile inflates the ratio fitted with it, and the
        # fastest light, correctly tracked, then looks the worst (the 320x240 faulted run's sweep
        # at 0.43 s doubted both).
        spread = np.zeros(beyond.size)
        for a, i in enumerate(beyond):
            out[i] = True
            spread[a] = float(np.max(_deviations(v, profile, out, radius_px, still_px), initial=0.0))
            out[i] = False
        out[beyond[int(np.argmin(spread))]] = True
    if _any(out):
        expected[out] = _finite(_motions_without(v, profile, out, radius_px, still_px)[out])
    return out, expected


# The estimator rejects a mis-tracked light by Eq. 1 fitted to the others (systems/affine_estimator.py
# `affine_inliers`): four lights fit any Π exactly, so it needs this many valid lights with affine
# coordinates, and it drops one light a frame. A merged pair is no such light: the estimator fits
# it only when fewer than four lights define Π, and never checks it.
REJECT_MIN_LIGHTS = 5


def _withheld(
    mistracked: np.ndarray, valid: np.ndarray, points: np.ndarray | None, own_motion: np.ndarray
) -> np.ndarray:
    """Rule 8: which mis-tracked lights ((n,) bool) the estimator could not reject, and are reported
    invalid: all of them, unless REJECT_MIN_LIGHTS valid lights with affine coordinates (``points``
    (n, 3), NaN rows for lights without; None before Step 2: every light counts, the sweep's frames
    are checked as they are factorised) counting them, and each of them with coordinates. Only a
    light whose own motion is known (``own_motion``: tracked in the two frames before, so that its
    velocity and profile are its measurements, not a coasted guess) is withheld: one re-acquired in
    the previous frame, two lights coming apart after a merge in Step 2's sweep, moves at a speed
    nothing has measured yet (the full-box accuracy run 3 at 2.5 s). (Two mis-tracked among five
    are more than the estimator drops in a frame; they are left to it as before: a false doubt
    would withhold a good light.)"""
    judged = valid.copy()
    if points is not None and np.shape(points) == (valid.size, 3):
        judged &= _all(np.isfinite(np.asarray(points, float)), axis=1)
    if _all(judged[mistracked]) and int(np.count_nonzero(judged)) >= REJECT_MIN_LIGHTS:
        return np.zeros(valid.size, bool)
    return mistracked & valid & own_motion


def _profile_ratio(v_now: np.ndarray, profile: np.ndarray, radius_px: float) -> tuple[float, bool]:
    """How the image motion of the tracked lights scales against their speed profile (their
    velocities in the last frame the scene moved; least squares: v_now ~ k profile), and whether
    that explains their motion (see PROFILE_FIT). Every motion of the strategy is one
    joint-space path (a sweep and its return, a servo step's blend): image velocities follow one
    speed profile, through stops and reversals (k 0 at rest, negative going back).

    NaN when no profile is known (the scene has not moved yet); 1 when no light was tracked in
    both frames (start_light_hidden_b lost every light for one frame while two crossed: setting
    the lost ones' velocities to the others' mean motion, zero, froze them and swapped the two)."""
    if v_now.shape[0] == 0:
        # No light tracked in both frames (all merged or hidden): keep every velocity, but nothing
        # confirms the profile, so no lost light coasts on it past coast_frames (zoom_out lost all
        # five while they shrank, and coasting on unconfirmed drove their guesses away).
        return 1.0, False
    den = float(_sum(profile**2))
    floor2 = v_now.shape[0] * (REST_RADII_PER_FRAME * radius_px) ** 2
    if not np.isfinite(radius_px) or den < floor2:
        return float("nan"), False
    k = min(max(float(_sum(v_now * profile) / den), -3.0), 3.0)  # (np.clip's value)
    misfit = float(_sum((v_now - k * profile) ** 2))
    return k, misfit <= max(PROFILE_FIT**2 * float(_sum(v_now**2)), floor2)


# A lost light's snapshot (rule 10) predicts it once the lights tracked in both have come back to
# within this many light radii (RMS, over the light's speed ratio to them) of where they were in
# it: the field's correction is then at most about a radius, and the light is looked for within a
# radius plus that bound (less than the tracking gate: a reflection beside it is not it).
RETURN_RADII = 1.0
# Rule 10 needs this many lights back where they were. Four not on one plane fix Eq. 1's Π (eight
# unknowns); three leave it free off their plane, so once Step 2's coordinates exist three are
# refused as coplanar (doll_head_right after Step 8's turn). Before them three are taken: the
# motion is then Step 2's joint-4 sweep, one joint out and back, where the same image of three
# lights is the same pose (the full-box accuracy run 3 needs it: with four it never converges).
RETURN_MIN_LIGHTS = 3


# Step 1's rim fit (detection.shaded_sphere_centres) gives a point-sampled frame's (RenderEngineGl's)
# light centres to a few thousandths of a pixel and fails on every anti-aliased one (VTK's FXAA, a
# real sensor), where it costs ~0.2 ms of the tracker's 2 ms. The renderer does not change within a
# run, so the frames before tell which one this is: after this many tried frames in a row with no rim
# fit and two or more lights fitted by their outline (detection.edge_circle_centres: an anti-aliased
# frame by the detector's own rule) the fit is skipped, tried again every RIM_FIT_RETRY_FRAMES
# frames and whenever the number of blobs changes. A frame with any rim fit kept starts the count
# again, so a point-sampled run, whose frames with four or more whole lights fit their rims, tries
# every frame; a frame showing neither (too few whole lights) tells nothing.
RIM_FIT_EVIDENCE_FRAMES = 3
RIM_FIT_RETRY_FRAMES = 30
# The state: anti-aliased frames in a row (while tried), frames since the fit was last tried, the
# number of blobs then (-1: never tried).
RIM_FIT_STATE0 = (0.0, 0.0, -1.0)


def rim_fit_due(state: np.ndarray, n_blobs_before: float) -> bool:
    """Whether this frame's detection tries the rim fit, from the tracker's ``state`` (laid out
    as :data:`RIM_FIT_STATE0`) and the previous frame's number of blobs."""
    streak, since, blobs_then = np.asarray(state, float).tolist()
    return (
        streak < RIM_FIT_EVIDENCE_FRAMES or since + 1.0 >= RIM_FIT_RETRY_FRAMES or float(n_blobs_before) != blobs_then
    )


def next_rim_fit_state(state: np.ndarray, tried: bool, blobs: Blobs | None) -> np.ndarray:
    """The state after a frame in which the rim fit was ``tried`` (or not) and detection gave
    ``blobs`` (None: no frame was detected, nothing learned)."""
    streak, since, blobs_then = np.asarray(state, float).tolist()
    if blobs is None:
        return np.array([streak, since, blobs_then])
    if not tried:
        return np.array([streak, since + 1.0, blobs_then])
    if np.count_nonzero(blobs.shaded_fit):
        streak = 0.0
    elif np.count_nonzero(blobs.edge_fit) >= 2:
        streak += 1.0
    return np.array([streak, 0.0, float(len(blobs))])


# The FXAA fit (detection.fxaa_centres: Step 1's light centres under VTK) costs several times the
# rest of the tracker, and matters where the lights are used at rest (t0, after each servo move,
# Step 8's probes); in motion (Step 2's sweep) the outline's roughness averages out. Its
# correction (the fit's centre less the outline circle's) is a function of the light's sub-pixel
# phase: on the modelled pass its slope is at most about (FXAA_SLOPE_RADIUS_PX / R)^2 px per px
# (90th percentile 0.75 at R = 9 px, 2.6 at 4.5 px; peak 0.06 px at 9 px), so an outline within
# FXAA_REUSE_ERROR_PX / slope of where the correction was fitted keeps it to FXAA_REUSE_ERROR_PX
# (a twentieth of the 0.2 px a valid light may be off). Above the noise's jitter: REST_JITTER_STDS
# stds of the difference of two frames' outline centres (Blobs.edge_jitter; 0.007 px at 8 grey
# levels and 9 px), which a still light's fresh fit shares anyway.
FXAA_SLOPE_RADIUS_PX = 8.0
FXAA_REUSE_ERROR_PX = 0.01
REST_JITTER_STDS = 3.0
# In motion the outline circle stands where it is accurate enough: its worst error under VTK goes
# as the inverse of the light's radius, OUTLINE_ROUGHNESS_PX2 / R (0.10 px at R = 9 px, 0.21 px at
# 4.5 px over whole runs: FXAA's blend spans more of a small light's rim), and where that exceeds
# MOTION_OUTLINE_ERROR_PX (three quarters of the 0.2 px a valid light may be off, the rest left to
# the noise) the fit runs on every frame, at rest or not: lights under 6 px of radius (320 x 240).
OUTLINE_ROUGHNESS_PX2 = 0.9
MOTION_OUTLINE_ERROR_PX = OUTLINE_ERROR_PX


def rest_bound_px(blobs: Blobs) -> np.ndarray:
    """Per blob, how far (px) its outline centre may be from a previous one for the light to be
    at rest there and the FXAA correction fitted there to hold (:func:`fxaa_at_rest`)."""
    R = np.maximum(np.asarray(blobs.radii, float), 1.0)
    R /= FXAA_SLOPE_RADIUS_PX
    phase = FXAA_REUSE_ERROR_PX * (R * R)
    return np.maximum(phase, REST_JITTER_STDS * np.sqrt(2.0) * np.asarray(blobs.edge_jitter, float))


def _sum(a: np.ndarray) -> float:
    """np.sum(a) of every entry (its reduction, without the wrapper)."""
    return np.add.reduce(a, axis=None)


def _nearest(points: np.ndarray, to: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each row of ``to`` (k, 2), the nearest finite row of ``points`` (m, 2) and its distance
    (-1 and inf where none)."""
    ok = _all(np.isfinite(points), axis=1)
    if not len(to) or not _any(ok):
        return np.full(len(to), -1), np.full(len(to), np.inf)
    every = _all(ok)
    diff = to[:, None, :] - (points if every else points[ok])[None, :, :]
    d = np.hypot(diff[..., 0], diff[..., 1])
    j = d.argmin(axis=1)
    return (j if every else np.flatnonzero(ok)[j]), np.minimum.reduce(d, axis=1)


def fxaa_at_rest(
    blobs: Blobs,
    outline_uv: np.ndarray | None,
    fxaa_at: np.ndarray | None,
    fxaa_correction: np.ndarray | None,
    max_bias_px: float = 0.1,
) -> tuple[Blobs, np.ndarray, np.ndarray, bool]:
    """Step 1's FXAA fit only where the lights are at rest, from a detection that skipped it
    (``detect_blobs(..., fxaa_fit=False)``). The previous frame's valid lights' outline centres
    ``outline_uv`` (k, 2), the points their correction was fitted at ``fxaa_at`` (k, 2) and the
    corrections ``fxaa_correction`` (k, 2) are a set of points (NaN rows: none), matched to the
    blobs by position, not by identity. The frame is at rest when every previous light has a blob
    within :func:`rest_bound_px` of it (no previous lights: unknown, taken as at rest); then each
    ``edge_fit`` blob within that bound of a fitted point takes its correction, and if one of the
    previous lights' blobs has none the fit runs on the frame (:func:`detection.refine_fxaa`). In
    motion the outline circles stand, but for lights too small for them (MOTION_OUTLINE_ERROR_PX),
    which are fitted on every frame, and for a frame where a test the fit may overrule refuses a
    light (:func:`_outline_doubted`). ``max_bias_px`` is the tracker's (cut_flags).
    Returns the blobs (centroids corrected), each blob's fitted point and correction (m, 2; NaN
    and 0 where none) and whether the fit ran."""
    return _fxaa_at_rest(blobs, outline_uv, fxaa_at, fxaa_correction, max_bias_px)[:4]


def _fxaa_at_rest(
    blobs: Blobs,
    outline_uv: np.ndarray | None,
    fxaa_at: np.ndarray | None,
    fxaa_correction: np.ndarray | None,
    max_bias_px: float,
) -> tuple[Blobs, np.ndarray, np.ndarray, bool, np.ndarray | None]:
    """:func:`fxaa_at_rest`'s return and, where it took them for the blobs it returns, their
    :func:`cut_flags` at ``max_bias_px`` (None else): the tracker's own test of the same blobs
    (in motion the outline's test is taken on every frame, and is a third of the tracker's cost
    outside detection)."""
    m = len(blobs)
    at, corr = np.full((m, 2), np.nan), np.zeros((m, 2))
    if not m or blobs.fxaa_inputs is None:
        return blobs, at, corr, False, None
    outline = np.asarray(blobs.centroids, float)
    bound = rest_bound_px(blobs)
    edge = np.asarray(blobs.edge_fit, bool)
    prev = np.zeros((0, 2)) if outline_uv is None else np.asarray(outline_uv, float).reshape(-1, 2)
    finite = _all(np.isfinite(prev), axis=1)
    if not _all(finite):
        prev = prev[finite]
    if prev.size:
        j, d = _nearest(outline, prev)
        if _any(j < 0) or _any(d > bound[np.maximum(j, 0)]):  # in motion
            radius = float(_median0(np.asarray(blobs.radii, float)[edge])) if _any(edge) else np.inf
            if OUTLINE_ROUGHNESS_PX2 / radius <= MOTION_OUTLINE_ERROR_PX:
                cut = cut_flags(blobs, max_bias_px)
                if not _outline_doubted(blobs, max_bias_px, cut):
                    return blobs, at, corr, False, cut
            return *_fit(blobs, outline, edge), None
        tracked = np.zeros(m, bool)
        tracked[j] = True
    else:
        tracked = np.ones(m, bool)
    if fxaa_at is not None and fxaa_correction is not None:
        fa = np.asarray(fxaa_at, float).reshape(-1, 2)
        fc = np.asarray(fxaa_correction, float).reshape(-1, 2)
        k, d = _nearest(fa, outline)
        reuse = edge & (k >= 0) & (d <= bound)
        at[reuse], corr[reuse] = fa[k[reuse]], fc[k[reuse]]
    else:
        reuse = np.zeros(m, bool)
    if not _any(edge & tracked & ~reuse):
        if _any(reuse):
            # (a shallow copy with the two fields set: dataclasses.replace's values, without its
            # re-initialisation or copy.copy's reduction protocol)
            shallow = object.__new__(type(blobs))
            shallow.__dict__.update(blobs.__dict__)
            shallow.centroids, shallow.fxaa_inputs = outline + corr, None
            blobs = shallow
        return blobs, at, corr, False, None
    return *_fit(blobs, outline, edge), None


def _outline_doubted(blobs: Blobs, max_bias_px: float, cut: np.ndarray | None = None) -> bool:
    """Whether a blob is refused by a test that the FXAA fit may overrule (:func:`cut_flags`: the
    outline's edge shift, for a whole sphere seen through the pass; brighter lights' sharper rims,
    which FXAA bends more). Such a frame in motion is fitted too, or those lights would be lost for
    as long as the arm moves. ``cut``: the blobs' cut_flags at ``max_bias_px``, if taken."""
    edge = np.asarray(blobs.edge_fit, bool)
    cut = (cut_flags(blobs, max_bias_px) if cut is None else cut) & edge
    if not cut.any():
        return False
    return bool(_any(cut & ~cut_flags(replace(blobs, fxaa_fit=edge), max_bias_px)))


def _fit(blobs: Blobs, outline: np.ndarray, edge: np.ndarray) -> tuple[Blobs, np.ndarray, np.ndarray, bool]:
    """:func:`fxaa_at_rest`'s return after the fit on the frame: its correction held at every
    ``edge`` blob's outline centre ``outline``, where a frame at rest may reuse it."""
    fitted = refine_fxaa(blobs)
    # A doubted light's correction is not one to reuse: the next frame fits it again.
    at = np.where((edge & ~np.asarray(fitted.fxaa_doubt, bool))[:, None], outline, np.nan)
    corr = np.where(edge[:, None], np.asarray(fitted.centroids, float) - outline, 0.0)
    return fitted, at, corr, True


def _snapshots(x: np.ndarray | None, n: int) -> np.ndarray:
    """Rule 10's (n, n, 2) snapshots from the previous result's, or all NaN."""
    if x is None or np.size(x) != n * n * 2:
        return np.full((n, n, 2), np.nan)
    return np.array(x, float).reshape(n, n, 2)


def _return_prediction(
    L: int,
    uv: np.ndarray,
    tracked: np.ndarray,
    snapshot: np.ndarray,
    profile: np.ndarray,
    radius_px: float,
    points: np.ndarray | None = None,
) -> tuple[np.ndarray, float] | None:
    """Rule 10: where lost light L is once the lights ``tracked`` now ((n,) bool, at ``uv``
    (n, 2)) are back where they were in its snapshot (n, 2), at least RETURN_MIN_LIGHTS of them,
    not on one plane where Step 2's affine coordinates ``points`` (n, 3) say so: its position
    then, moved by their :func:`displacement_field` since. The field does not know that a light
    may move faster than the others (nearer the camera, farther from the axis: two lights that
    cross in Step 8 move eight times as fast as the rest), so the others must be back to within
    RETURN_RADII light radii (RMS) divided by that speed ratio (L's speed profile (n, 2) over
    theirs, at least 1). Returns the prediction and how far from it the light is looked for: a
    light radius (a whole light on the prediction) and that bound; None while they are not back."""
    if not _all(np.isfinite(snapshot[L])):
        return None
    common = tracked & _all(np.isfinite(snapshot), axis=1)
    common[L] = False
    if common.sum() < RETURN_MIN_LIGHTS:
        return None
    if points is not None and np.shape(points) == (uv.shape[0], 3):
        A = np.asarray(points, float)[common]
        A = A[_all(np.isfinite(A), axis=1)]
        if A.shape[0] >= RETURN_MIN_LIGHTS and np.linalg.matrix_rank(A - A.mean(axis=0)) < 3:
            return None  # on one plane: the same image of them is not one pose
    moved = float(np.sqrt(np.mean(np.sum((uv[common] - snapshot[common]) ** 2, axis=1))))
    speed = float(np.hypot(*np.nan_to_num(profile[L])))
    theirs = float(np.sqrt(np.mean(np.sum(np.nan_to_num(profile[common]) ** 2, axis=1))))
    ratio = max(1.0, speed / theirs) if theirs > 0 else 1.0
    if ratio * moved > RETURN_RADII * radius_px:
        return None
    at = displacement_field(snapshot[common], uv[common], snapshot[L])[0]
    # Lights back to within a radius move L by about as much; a field that moves it farther is
    # extrapolating (L far outside lights near one line), not returning it (doll_head_right: an
    # exact affine map of three lights 8.5 px RMS off their snapshot moved a light 36 px).
    if float(np.hypot(*(at - snapshot[L]))) > RETURN_RADII * radius_px + ratio * moved:
        return None
    return at, radius_px + ratio * moved


def track_frame(
    previous_uv: np.ndarray | None,
    image: np.ndarray | None,
    n_lights: int,
    params: TrackParams | None = None,
    last_known: np.ndarray | None = None,
    points: np.ndarray | None = None,
    velocity: np.ndarray | None = None,
    lost_frames: np.ndarray | None = None,
    velocity_change: np.ndarray | None = None,
    profile: np.ndarray | None = None,
    light_radii: np.ndarray | None = None,
    rest_at: np.ndarray | None = None,
    mistracked_uv: np.ndarray | None = None,
    tracked_frames: np.ndarray | None = None,
    rim_fit: bool = True,
    outline_uv: np.ndarray | None = None,
    fxaa_at: np.ndarray | None = None,
    fxaa_correction: np.ndarray | None = None,
) -> TrackResult:
    """Detect the lights in ``image`` and carry their identities forward.

    previous_uv: (n, 2) or flat (2n,) positions from the previous frame (NaN
        for invalid lights) or None.
    image: (H, W, 4|3) or (H, W) uint8 array, or None.
    last_known: (n, 2) last known / predicted positions (from the previous
        :class:`TrackResult`), or None.  If every entry of both
        ``previous_uv`` and ``last_known`` is NaN/None, the tracker is not yet
        initialised and the first-frame rule applies.
    points: (n, 3) affine coordinates of the lights from Step 2 (NaN rows for lights without
        any), or None: with them lost lights are predicted by the affine frame (rule 5).
    velocity, lost_frames, velocity_change: the previous result's (constant-velocity prediction
        and its uncertainty, rule 2), or None (no motion known); profile: the previous result's
        speed profile (rule 5), or None (the velocity); light_radii: the previous result's (rule 9),
        or None (none known); rest_at: the previous result's snapshots (rule 10), or None;
        mistracked_uv: the previous result's withheld measurements (rule 8), or None;
        tracked_frames: the previous result's (rule 8), or None (no light's own motion known);
        rim_fit: whether detection tries the point-sampled rim fit (:func:`rim_fit_due`);
        outline_uv, fxaa_at, fxaa_correction: the previous result's (:func:`fxaa_at_rest`: the
        FXAA fit runs at rest only and its correction is kept), or None (the fit on every frame).
    Never raises for a bad image: returns all-invalid with a status string.
    See the module docstring for the rules.
    """
    p = params or TrackParams()
    n = int(n_lights)
    measured = np.full((n, 2), np.nan) if previous_uv is None else np.array(previous_uv, float).reshape(n, 2)
    previous_uv_arr = measured.copy()  # (before a withheld light's measurement fills it in)
    if mistracked_uv is not None and np.size(mistracked_uv) == 2 * n:
        # A light withheld in the previous frame (rule 8) was tracked there all the same.
        held = np.array(mistracked_uv, float).reshape(n, 2)
        measured = np.where(np.isfinite(held), held, measured)
    lk = measured.copy() if last_known is None else np.array(last_known, float).reshape(n, 2)
    # Motion is taken from where each light was, which is its measurement except for a light
    # mis-tracked in the previous frame: there, where the others' motion put it (its last known
    # position; its measurement went to the estimator, which rejects it by the affine fit).
    prev = np.where(np.isfinite(measured) & np.isfinite(lk), lk, measured)
    lk = np.where(np.isfinite(prev), prev, lk)
    lk_ok = np.isfinite(lk)  # (lk is not written below)
    initialised = bool(_any(lk_ok, axis=None))
    lk_ok = _all(lk_ok, axis=1)
    vel = np.zeros((n, 2)) if velocity is None else _finite(np.array(velocity, float).reshape(n, 2))
    lost_for = np.zeros(n) if lost_frames is None else np.array(lost_frames, float).reshape(n)
    dv = np.zeros(n) if velocity_change is None else _finite(np.array(velocity_change, float).reshape(n))
    prof = vel.copy() if profile is None else _finite(np.array(profile, float).reshape(n, 2))
    radii = np.full(n, np.nan)
    if light_radii is not None and np.size(light_radii) == n:
        radii = np.array(light_radii, float).reshape(n)
    rest = _snapshots(rest_at, n)

    err = _check_image(image, p)
    if err is not None:
        return _invalid_result(n, err, lk if initialised else None)
    try:
        blobs = detect_blobs(
            np.asarray(image),
            p.threshold,
            p.min_area,
            p.dilate_px,
            p.border_margin,
            rim_fit=bool(rim_fit),
            fxaa_fit=False,
        )
        outline = np.asarray(blobs.centroids, float).copy()
        blobs, blob_at, blob_corr, fxaa_fitted, cut = _fxaa_at_rest(
            blobs, outline_uv, fxaa_at, fxaa_correction, p.max_bias_px
        )
    except Exception as e:  # defensive: never take the simulation down
        return _invalid_result(n, f"detection failed: {e}", lk if initialised else None)
    m = len(blobs)
    extra = max(0, m - n)
    merged, partial = area_flags(blobs.areas, p.merge_area_ratio, p.partial_area_ratio)
    # (De Morgan's: the same flags in fewer passes)
    cut = (cut_flags(blobs, p.max_bias_px) if cut is None else cut) & ~(merged | partial)
    clean = ~(merged | partial | cut | blobs.touches_border)
    dets = blobs.centroids
    radius = expected_light_radius(blobs)
    gate = p.gate(radius) if m else 0.0
    reacquire_gate = p.reacquire_gate(radius) if m else 0.0

    if not initialised:
        k = int(clean.sum())
        if min(p.min_lights, n) <= k <= n:
            cl = np.flatnonzero(clean)
            order = cl[initial_identities(dets[cl], k, p.row_tol(radius))]
            uv = np.full((n, 2), np.nan)
            uv[:k] = dets[order]
            valid = np.arange(n) < k
            assigned = np.r_[order, -np.ones(n - k, int)]
            res = TrackResult(uv, valid, m, extra, f"initialised with {k}/{n}", uv.copy(), assigned, blobs)
            _keep_fxaa(res, assigned, outline, blob_at, blob_corr, fxaa_fitted)
            return res
        res = _invalid_result(
            n,
            f"waiting for {min(p.min_lights, n)}..{n} clean blobs (found {k} clean of {m}"
            f"{', merged' if merged.any() else ''}{', cut' if cut.any() else ''}"
            f"{', border' if blobs.touches_border.any() else ''})",
            None,
            m,
        )
        res.blobs = blobs
        return res

    # --- tracking of previously valid lights ---------------------------------
    # Each light is looked for where its own velocity takes it (rule 2): in Step 8's fast sweep
    # lights move several radii per frame, and two that cross move in opposite directions.
    ahead = prev + vel
    gates = gate + np.minimum(np.maximum(dv, 0.0), gate)  # (np.clip's values)
    idx = gated_assignment(ahead, dets, gates) if m else -np.ones(n, int)
    valid = idx >= 0
    notes = []
    # The scene is still when the lights found again moved by less than the bias Step 1 tolerates
    # (max_bias_px): the object, rod and arm are rigid with the lights, so nothing can start to
    # cut a light that is not moving, and a whole light's shape verdict flickering at rest is the
    # raster's noise at the threshold of cut_flags (the doll at 320x240 held two lights lost in
    # Steps 4-7).
    # Which lights the previous frame had: taken before rule 8 below may put a believed light's
    # measurement into prev (it had one: the rules below read prev_ok as the previous frame's).
    prev_ok = _all(np.isfinite(prev), axis=1)
    if n and _all(valid):  # (each light assigned, so valid in the previous frame: no selection)
        moved_px = np.hypot(*(dets[idx] - measured).T)
    else:
        assigned_prev = np.flatnonzero(valid & prev_ok)
        moved_px = np.zeros(0)
        if assigned_prev.size:
            moved_px = np.hypot(*(dets[idx[assigned_prev]] - measured[assigned_prev]).T)
    still = bool(moved_px.size) and float(_median0(moved_px)) <= p.max_bias_px
    # A light whole in the previous frame whose blob is where its constant velocity puts it (within
    # max_bias_px) is judged by cut_flags' raster allowance for a whole light, not by this frame's
    # median (rule 3's hysteresis: a light judged whole stays whole unless its shape clearly says
    # otherwise; the rod touching light 1's rim in the exploration run flagged it frame to frame).
    held = np.zeros(m, bool)
    if _any(cut):  # (most frames have no cut blob)
        was_whole = _all(np.isfinite(previous_uv_arr), axis=1) & valid
        for k in np.flatnonzero(was_whole):
            held[idx[k]] = cut[idx[k]] and float(np.hypot(*(dets[idx[k]] - ahead[k]))) <= p.max_bias_px
        if _any(held):
            held &= ~cut_flags(blobs, p.max_bias_px, whole=held)
    # merged / border detections -> invalid light
    # (The flags as Python lists: the same tests, without a numpy scalar per look-up.)
    idx_l, cut_l, held_l = idx.tolist(), cut.tolist(), held.tolist()
    merged_l, partial_l, border_l = merged.tolist(), partial.tolist(), np.asarray(blobs.touches_border).tolist()
    for k in valid.nonzero()[0].tolist():
        j = idx_l[k]
        # A light whole in the previous frame whose blob is where it was in a still scene: its
        # centroid is within max_bias_px of one accepted as unbiased, which is all the cut test asks.
        kept_whole = still and cut_l[j] and float(np.hypot(*(dets[j] - measured[k]))) <= p.max_bias_px
        kept_whole = kept_whole or held_l[j]
        if merged_l[j]:
            valid[k] = False
            notes.append(f"L{k} merged")
        elif partial_l[j] or (cut_l[j] and not kept_whole):
            valid[k] = False
            notes.append(f"L{k} partly hidden")
        elif border_l[j]:
            valid[k] = False
            notes.append(f"L{k} at border")
    # shared detection: a lost light whose gate holds another light's blob
    unmatched = prev_ok & (idx < 0)
    for L in np.flatnonzero(unmatched) if _any(unmatched) else ():
        for M in np.flatnonzero(idx >= 0):
            D = dets[idx[M]]
            dL = float(np.hypot(*(D - ahead[L])))
            dM = float(np.hypot(*(D - ahead[M])))
            if dL <= gates[L] and dL <= p.share_ratio * max(dM, 1.0):
                if valid[M]:
                    notes.append(f"L{L}/L{M} share a blob")
                valid[M] = False
    # Every light tracked, as in most frames: none is lost, just lost or merged (a light assigned
    # here was valid in the previous frame), so the coasting, merged pairs, Eq. 1's prediction and
    # re-acquisition below have nothing to move or find; each is skipped in such a frame.
    every_valid = bool(_all(valid))
    if every_valid:
        uv = dets[idx]
    else:
        uv = np.full((n, 2), np.nan)
        uv[valid] = dets[idx[valid]]

    # --- lights mis-tracked in this frame (rule 8) ------------------------------
    both = valid & prev_ok
    mistracked = np.zeros(n, bool)
    # (Still: within the bias Step 1 tolerates or the centroids' jitter at rest, STILL_RADII.)
    still_px = max(p.max_bias_px, STILL_RADII * radius)
    if every_valid:  # (both is every light: the rows without a selection; neither is written)
        v_both = uv - prev
        from_belief, expected = _mistracked(v_both, prof, radius, still_px)
    else:
        expected = np.zeros((n, 2))
        from_belief, expected[both] = _mistracked(uv[both] - prev[both], prof[both], radius, still_px)
    # (Only a light doubted from its belief is asked about its measurement: every use below is
    # with from_belief.)
    doubted = bool(_any(from_belief))
    if doubted:
        from_measured, _ = _mistracked(uv[both] - measured[both], prof[both], radius, still_px)
    # A light put where the others' motion took it in the previous frame whose measurement has
    # moved as theirs since: the measurement was right after all (the whole image jumped, a
    # camera bump), and its motion is taken from it again.
    # And one whose measurement has moved again by as much as it was off its belief then is
    # moving at its own constant velocity, not jumping: a jump does not repeat itself frame after
    # frame (two lights that start to cross while the others stay, the synthetic scenes of the
    # tests, which no rigid scene makes).
    # (Nothing doubted from its belief, as nearly always: no light believed, none mis-tracked.)
    if doubted:
        off_then = measured[both] - prev[both]
        again = np.hypot(*(uv[both] - measured[both] - off_then).T) <= MISTRACK_RADII * radius
        repeated = again & (np.hypot(*off_then.T) > MISTRACK_RADII * radius)
        believed = np.zeros(n, bool)
        believed[both] = from_belief & (~from_measured | repeated)
        prev[believed] = measured[believed]
        mistracked[both] = from_belief & from_measured & ~repeated
    # The scene's motion is the lights that moved as one: a mis-tracked light's jump is not the
    # scene moving (it would teach every light a speed profile of that jump, and at rest leave
    # none to hold the next jump against).
    steady = both & ~mistracked

    # --- predict lost lights by the mean displacement of the tracked ones ----
    # (read three times below, never written; with every light valid and none doubted, as above)
    v_steady = v_both if every_valid and not doubted else uv[steady] - prev[steady]
    moving = _is_moving(v_steady, radius)
    new_lk = lk.copy()
    lost = ~prev_ok & lk_ok
    if every_valid:
        # (Nothing below reads Eq. 1's prediction then but a withheld light, for which it is fitted
        # there, to the same lights: uv is not written in between.)
        pairs, pair_blobs, pair_t = np.zeros((0, 2), int), np.zeros(0, int), np.zeros(0)
        pair_uv = dets[pair_blobs]
        consistent = valid & ~mistracked
        predicted = None
        by_frame = np.zeros(n, bool)
        by_motion = np.zeros(n, bool)
    else:
        # (np.mean's values: the same sum over the same count, without its wrapper)
        shift = np.add.reduce(v_steady, axis=0) / v_steady.shape[0] if _any(steady) else np.zeros(2)
        # A lost light coasts along its speed profile, scaled as the others' velocities scale
        # against theirs: every motion of the strategy is one joint-space path (a sweep, a servo
        # step's blend), so all image velocities follow one speed profile, and two lights that merge
        # come apart where their own motion takes them, crossing (Step 8) or turning back with the
        # others (the end of a sweep, after a stop: start_light_cut_b's two lights met, stopped and
        # went back while merged). One lost for longer follows the others' mean motion once the
        # profile no longer explains theirs.
        k, fits = _profile_ratio(v_steady, prof[steady], radius)
        # (At rest every profile fits, k = 0: a light lost for long is then where it stopped, rule 5's
        # still scene, not coasting.)
        coasting = ((lost_for < p.coast_frames) | (fits & moving)) & (velocity is not None)  # else: mean motion
        own = np.where(coasting[:, None], k * prof, shift)
        own[coasting & ~_all(np.isfinite(own), axis=1)] = shift
        # (Each update by a mask below is skipped where the mask is empty: it would write nothing.)
        if _any(lost):
            new_lk[lost] += own[lost]
        # lights that just became invalid go on from their previous position likewise,
        # except border blobs, whose (biased) centroid is still the best estimate
        just_lost = prev_ok & ~valid
        if _any(just_lost):
            new_lk[just_lost] = prev[just_lost] + own[just_lost]
            for k in np.flatnonzero(just_lost & (idx >= 0)):
                if blobs.touches_border[idx[k]]:
                    new_lk[k] = dets[idx[k]]
        # --- two lights merged into one blob: the midpoint's measurement (rule 9) ----
        pairs, pair_blobs, pair_t, pair_notes = _merged_pairs(
            blobs, clean, new_lk, ~valid, {int(i) for i in idx[valid]}, gate, radii, p.max_bias_px
        )
        notes += pair_notes
        pair_uv = dets[pair_blobs]
        consistent = valid & ~mistracked
        predicted = _affine_prediction(points, uv, consistent, pairs, pair_uv, pair_t)
        if predicted is None and pairs.size:
            # Without Eq. 1's prediction each pair's guesses are moved together so that the point
            # at t between them is the measured one: they separate from where the lights are.
            for (i, j), c, t in zip(pairs, pair_uv, pair_t, strict=True):
                new_lk[[i, j]] += c - ((1.0 - t) * new_lk[i] + t * new_lk[j])
        by_frame = np.zeros(n, bool)
        by_motion = np.zeros(n, bool)
        # A light lost in this frame or the one before is where its own constant velocity takes it
        # from its last measurement, to within one or two frames of acceleration (hundredths of a
        # pixel): Eq. 1 fitted to the four others left is exactly determined and carries their whole
        # perspective error (11 px far from Step 2's sweep, the exploration run at turntable -56 deg),
        # and a velocity learnt from that jump threw the light out of its gate every third frame and
        # swapped it with a neighbour 36 px away. A merged pair's lights are the pair's (rule 9).
        in_pair = np.zeros(n, bool)
        if pairs.size:
            in_pair[pairs.reshape(-1)] = True
        recent = (just_lost | (lost & (lost_for == 1))) & ~in_pair & (velocity is not None)
        if predicted is not None:
            use = ~valid & _all(np.isfinite(predicted), axis=1) & ~recent
            new_lk[use] = predicted[use]
            lost = lost | (use & ~prev_ok)
            by_frame = use
            # (Shown as predicted all the same: the affine frame predicts it, its own motion better.)
            by_motion = recent & ~valid & _all(np.isfinite(predicted), axis=1)
    # --- lost lights where the scene was when they were last seen (rule 10) ----
    # (Both only for lost lights: nothing below reads them in a frame without one.)
    any_lost = bool(_any(lost))
    if any_lost:
        by_return = np.zeros(n, bool)
        look = np.full(n, np.inf)  # a bound on the gate a lost light is looked for within
        for L in np.flatnonzero(lost & ~by_frame):
            back = _return_prediction(int(L), uv, consistent, rest[L], prof, radius, points)
            if back is not None:
                new_lk[L], look[L] = back
                by_return[L] = True

    # --- re-acquisition ------------------------------------------------------
    if any_lost and m:
        used = set(int(i) for i in idx[idx >= 0])
        # A blob within the gate of a light tracked in this frame, or of one tracked in the
        # previous frame (its own, widened gate: the light may have just lost it), is not free.
        anchors = np.vstack([uv[valid], ahead[prev_ok]])
        anchor_gates = np.r_[np.full(int(valid.sum()), gate), gates[prev_ok]]
        left = []
        for j in range(m):
            if j in used:
                continue
            if anchors.shape[0] and _any(np.hypot(*(anchors - dets[j]).T) <= anchor_gates):
                continue
            left.append(j)
        # Blobs that are not a whole light (cut, merged, at the border) are candidates too: a
        # lost light whose own blob is still seen, cut, near its prediction is that blob and stays
        # invalid; it must not take a clean blob farther away, another light's that has just
        # slipped out of its gate (issue 14, fault 4: the swap at 0.73 s under reflections).
        flagged = {j for j in left if not clean[j]}
        left_clean = [j for j in left if clean[j]]
        # Lights whose prediction is fresh (by the affine frame this frame, or coasting) choose
        # first; those moved only by the others' mean motion for a while take what is left:
        # a stale guess must not take the blob a good prediction puts another light on (the
        # swaps of start_light_hidden when a long-hidden light reappears next to one just lost).
        # A light the affine frame predicts is looked for within the tracking gate only: the
        # prediction is good to a pixel or two, and a reflection a few radii from another light
        # must not pass for it (issue 14, fault 4).
        lost_all = np.flatnonzero(lost)
        framed = (by_frame | by_return | recent)[lost_all]
        coasts = (coasting & ~by_frame & ~by_return & ~recent)[lost_all]
        # In a still scene a light lost for longer than it coasts, without the affine frame's
        # prediction, is where it stopped, not where its guess went (a guess extrapolated through
        # the end of a servo step can end far from it, and the others' mean motion no longer
        # moves it back): when the leftover clean blobs are no more than these lights, none is an
        # extra blob, and each is one of them, nearest guess first; a wrong pairing is Property
        # 1's to undo once five lights are valid (LightTracker). A light lost only just keeps its
        # gate: a reflection next to a light must not pass for one that has just vanished.
        stale = ~framed & ~coasts & (lost_for[lost_all] >= p.coast_frames)
        unbounded = still and 0 < len(left_clean) <= int(stale.sum())
        stale_gate = float(np.hypot(*np.asarray(image).shape[:2])) if unbounded else reacquire_gate
        # A light lost one frame ago is looked for within its own tracking gate (rule 2's,
        # widened by its velocity's change), around its constant-velocity prediction.
        for group, group_gate, candidates in (
            (lost_all[framed], np.where(recent[lost_all[framed]], gates[lost_all[framed]], gate), left),
            (lost_all[coasts], reacquire_gate, left),
            (lost_all[~framed & ~coasts & ~stale], reacquire_gate, left),
            # An image-wide gate only ever pairs stale lights with whole lights.
            (lost_all[stale], stale_gate, left_clean if unbounded else left),
        ):
            free = [j for j in candidates if j not in set(int(i) for i in idx[idx >= 0])]
            if not group.size or not free:
                continue
            ridx = gated_assignment(new_lk[group], dets[free], np.minimum(look[group], group_gate))
            for a, (L, r) in enumerate(zip(group, ridx, strict=True)):
                if r < 0:
                    continue
                j = free[r]
                if j in flagged:
                    idx[L] = j  # the light's own blob, not whole: it stays invalid
                    continue
                # ambiguous if another lost light of the group that found nothing could
                # equally be this blob (e.g. two lost lights now merged)
                dL = float(np.hypot(*(dets[j] - new_lk[L])))
                amb = False
                for b2, L2 in enumerate(group):
                    if b2 == a or ridx[b2] >= 0:
                        continue
                    d2 = float(np.hypot(*(dets[j] - new_lk[L2])))
                    if d2 <= max(gate, p.share_ratio * max(dL, 1.0)):
                        amb = True
                        break
                if amb:
                    notes.append(f"L{L} ambiguous re-acquisition refused")
                    continue
                idx[L] = j
                valid[L] = True
                uv[L] = dets[j]
                notes.append(f"L{L} re-acquired")

    # --- new lights: identities hidden since the start ----------------------
    never = ~lk_ok & ~valid
    if _any(never) and m:
        used = set(int(i) for i in idx[idx >= 0])
        anchors = np.vstack([uv[valid], ahead[prev_ok]])
        known_lost = new_lk[~valid & _all(np.isfinite(new_lk), axis=1)]
        fresh = []
        for j in range(m):
            if j in used or not clean[j]:
                continue
            if anchors.shape[0] and float(np.min(np.hypot(*(anchors - dets[j]).T))) <= gate:
                continue
            if known_lost.shape[0] and float(np.min(np.hypot(*(known_lost - dets[j]).T))) <= reacquire_gate:
                continue
            fresh.append(j)
        if fresh:
            fresh = np.asarray(fresh)[initial_identities(dets[fresh], len(fresh), p.row_tol(radius))]
            for L, j in zip(np.flatnonzero(never), fresh, strict=False):
                idx[L] = j
                valid[L] = True
                uv[L] = dets[j]
                notes.append(f"L{L} new")
    if every_valid:
        new_lk = uv.copy()
    else:
        new_lk[valid] = uv[valid]
    # A light found in this frame is no longer part of a merge.
    if pairs.size:
        kept = ~_any(valid[pairs], axis=1)
        pairs, pair_uv, pair_t = pairs[kept], pair_uv[kept], pair_t[kept]
        for (i, j), t in zip(pairs, pair_t, strict=True):
            notes.append(f"L{i}/L{j} merged: measured at t = {t:.3f}")
    # Each light's size while whole (rule 9); a light seen only merged or cut keeps its last.
    if every_valid:
        whole = clean[idx]
    else:
        whole = valid & (idx >= 0)
        whole[whole] = clean[idx[whole]]
    radii[whole] = np.asarray(blobs.radii, float)[idx[whole]]
    # Velocities: measured where a light was valid in both frames, else the motion its prediction
    # was given (a light found again after a blank frame keeps its own, not the others' mean).
    # A light the affine frame predicted moves as predicted, and may coast on from there.
    # (Only after a frame it was seen or predicted in: the first prediction corrects a guess.)
    # (Between two predictions only: a prediction less a measurement, or a measurement less a
    # prediction, is the prediction's error, not the light's motion.)
    if every_valid:
        new_vel = uv - prev
    else:
        moved_lk = new_lk - lk
        motion = by_frame & ~valid & (lost_for == 0) & _all(np.isfinite(moved_lk), axis=1)
        own = np.where(motion[:, None], moved_lk, own)
        new_vel = np.where((valid & prev_ok)[:, None], uv - prev, own)
    # ... and a light mis-tracked in this frame moves on as the others say (its measured motion,
    # off by its error, would be learnt into its prediction and its speed profile).
    if _any(mistracked):
        new_vel[mistracked] = expected[mistracked]
        new_lk[mistracked] = prev[mistracked] + expected[mistracked]
    new_vel = _finite(new_vel)
    new_dv = np.hypot(*(new_vel - vel).T)
    # The speed profile moves on only while the scene moves (rule 5).
    new_prof = new_vel if moving else prof
    lost_for = np.zeros(n) if every_valid else np.where(valid | by_frame, 0.0, lost_for + 1.0)
    # Rule 10's snapshots: at rest, every consistent light's position, for each of them.
    if not moving:
        fresh = valid & ~mistracked
        rest[fresh] = np.where(fresh[:, None], uv, np.nan)

    # A mis-tracked light the estimator could not reject is withheld (rule 8): reported invalid,
    # where Eq. 1 fitted to the others puts it when they determine it (else the others' motion),
    # tracked on in the next frame from there.
    runs = np.zeros(n) if tracked_frames is None or np.size(tracked_frames) != n else np.asarray(tracked_frames, float)
    # (Nothing doubted, as nearly always: none mis-tracked, none withheld.)
    withheld = _withheld(mistracked, valid, points, runs.reshape(n) >= 2) if doubted else np.zeros(n, bool)
    new_runs = np.where(valid, runs.reshape(n) + 1.0, 0.0)
    shown_predicted = (by_frame | by_motion) & ~valid
    held_uv = np.full((n, 2), np.nan)
    if _any(withheld):
        held_uv[withheld] = uv[withheld]
        if every_valid:
            predicted = _affine_prediction(points, uv, consistent, pairs, pair_uv, pair_t)
        if predicted is not None:
            by_eq1 = withheld & _all(np.isfinite(predicted), axis=1)
            new_lk[by_eq1] = predicted[by_eq1]
            shown_predicted |= by_eq1
        valid = valid & ~withheld
        uv[withheld] = np.nan
        notes.append(f"L{'/L'.join(map(str, np.flatnonzero(withheld)))} mis-tracked, withheld")

    nv = int(np.count_nonzero(valid))
    status = f"tracking {nv}/{n} valid, {m} blobs"
    if extra:
        status += f", {extra} extra"
    if notes:
        status += "; " + "; ".join(notes)
    assigned = np.where(valid, idx, -1)
    res = TrackResult(
        uv,
        valid,
        m,
        extra,
        status,
        new_lk,
        assigned,
        blobs,
        shown_predicted,
        radius,
        new_vel,
        lost_for,
        new_dv,
        new_prof,
        pairs,
        pair_uv,
        pair_t,
        radii,
        rest,
        held_uv,
        mistracked,
        new_runs,
    )
    _keep_fxaa(res, assigned, outline, blob_at, blob_corr, fxaa_fitted)
    return res


def _keep_fxaa(
    res: TrackResult, assigned: np.ndarray, outline: np.ndarray, at: np.ndarray, corr: np.ndarray, fitted: bool
) -> None:
    """Puts each valid light's blob's outline centre, fitted point and correction (per blob,
    :func:`fxaa_at_rest`) in ``res`` (per light, NaN where not valid)."""
    n = len(assigned)
    ok = (assigned >= 0) & res.valid[:n].astype(bool)
    if _all(ok):  # (every light valid: each row is its blob's, nothing to fill in)
        res.outline_uv, res.fxaa_at, res.fxaa_correction = outline[assigned], at[assigned], corr[assigned]
    else:
        j = assigned[ok]
        res.outline_uv, res.fxaa_at = np.full((n, 2), np.nan), np.full((n, 2), np.nan)
        res.fxaa_correction = np.zeros((n, 2))
        res.outline_uv[ok], res.fxaa_at[ok], res.fxaa_correction[ok] = outline[j], at[j], corr[j]
    res.fxaa_fitted = fitted
