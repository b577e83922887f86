"""`AffineEstimator`: Step 2 and Step 4 of the strategy. Records the tracked lights while its
`recording` input is high (the joint-4 sweep), builds the affine frame (Property 2, by
factorisation) when recording ends, and from then on outputs the projection matrix Π(t) of every
tracked frame (Property 1).

Measurements that the affine model does not explain are rejected before they reach Π(t), hence
the control vector and the Broyden update (issue 14, fault 4: a reflection taken for a light, a
light mis-tracked for a few frames): a light whose error against Eq. 1 fitted to the others jumps
by more than `outlier_radii` light radii from one frame to the next is dropped
(:func:`affine_inliers`), in every frame of Step 2's sweep (then the frame is factorised again)
and in every frame after it. The light radius comes from the
tracker (`light_radius_px`), so the threshold follows the image.

Two lights merged into one blob of two whole lights (the tracker's `light_partner`,
`light_pair_uv`, `light_pair_weight`) are one more point for Π(t): the blob's centroid is the image
of the point (1 - t) X_i + t X_j (t = 1/2, the midpoint, for two equal discs), affine coordinates
(1 - t) A_i + t A_j (Eq. 1 is affine; :func:`~tanview_drake.core.affine.
projection_matrix_merged`). Three valid lights and one merge give Step 4 its four points."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from ..core import affine
from .port_types import AffineFrameValue, Projection, merged_pairs

# frame_status values
FRAME_NONE, FRAME_READY, FRAME_FAILED = 0.0, 1.0, -1.0
_NO_PAIRS = (np.zeros((0, 2), int), np.zeros((0, 2)), np.zeros(0))

PROJECTION_SIZE = len(Projection.get_fields())


def leave_one_out_errors(points: np.ndarray, uv: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Each `ok` light's image minus its prediction by Eq. 1 fitted to the other `ok` lights
    ((n, 2), NaN elsewhere or where the others do not determine Π)."""
    A, q = np.asarray(points, float), np.asarray(uv, float)
    out = np.full(q.shape, np.nan)
    for j in np.flatnonzero(ok):
        others = ok.copy()
        others[j] = False
        with contextlib.suppress(affine.DegenerateFrameError):
            Pi, o = affine.projection_matrix(A, q, others)
            out[j] = q[j] - (A[j] @ Pi.T + o)
    return out


@dataclass(frozen=True)
class JumpReference:
    """The last accepted frame's leave-one-out errors and Π, o, against which the next frame's
    are compared (`affine_inliers`), and how many frames ago it was accepted."""

    errors: np.ndarray
    Pi: np.ndarray
    o: np.ndarray
    age: int = 0


def affine_inliers(
    points: np.ndarray,
    uv: np.ndarray,
    valid: np.ndarray,
    tolerance_px: float,
    reference: JumpReference | None = None,
    max_age: int = 15,
) -> tuple[np.ndarray, JumpReference | None]:
    """The valid lights whose measurement is consistent with the last accepted frame, and the
    reference for the next frame.

    The weak-perspective model error is not small against a light radius everywhere: predicted
    from the other four by Eq. 1 (four lights fit any Π exactly), a correctly tracked light can be
    several pixels off where the lights are far from p (lights_offset: 4 px typical, 15 px at
    worst). But that error changes slowly with the view, while a reflection taken for a light or a
    mis-tracked blob makes it jump. So each light's leave-one-out error is compared with the last
    accepted frame's; when some light's moved by more than `tolerance_px`, the light dropped is
    the one whose removal leaves the Π that moves least from the last accepted one (lights move
    smoothly between frames, a mis-tracked one does not), and the reference is kept, so that a
    light mis-tracked for a few frames stays rejected; after `max_age` frames, or when the set of
    lights changes, the frame is accepted and becomes the reference."""
    A = np.asarray(points, float)
    q = np.asarray(uv, float)
    ok = np.asarray(valid, bool) & np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(A), axis=1)
    if ok.sum() < 5:
        return ok, None  # four lights fit any Π: nothing to check
    errors = leave_one_out_errors(A, q, ok)

    def accept() -> tuple[np.ndarray, JumpReference | None]:
        try:
            Pi, o = affine.projection_matrix(A, q, ok)
        except affine.DegenerateFrameError:
            return ok, None
        return ok, JumpReference(errors, Pi, o)

    if reference is None or reference.age >= max_age:
        return accept()
    same = np.all(np.isfinite(reference.errors), axis=1)
    if not np.array_equal(same, ok):
        return accept()  # another set of lights: other fits, not comparable
    jump = np.linalg.norm(errors - reference.errors, axis=1)
    if np.nanmax(jump[ok]) <= float(tolerance_px):
        return accept()
    best, best_cost = -1, np.inf
    for j in np.flatnonzero(ok):
        trial = ok.copy()
        trial[j] = False
        try:
            Pi, o = affine.projection_matrix(A, q, trial)
        except affine.DegenerateFrameError:
            continue
        cost = float(np.sqrt(np.mean(np.sum((A[trial] @ (Pi - reference.Pi).T + (o - reference.o)) ** 2, axis=1))))
        if cost < best_cost:
            best, best_cost = j, cost
    if best < 0:
        return accept()
    keep = ok.copy()
    keep[best] = False
    return keep, JumpReference(reference.errors, reference.Pi, reference.o, reference.age + 1)


def projection_vector(Pi: np.ndarray, o: np.ndarray) -> np.ndarray:
    """Π(t) and o(t) (Property 1: q = Π A + o) laid out as the `projection` port's `Projection`."""
    # `Projection`'s order is Π row-major, then o: filled as slices (this runs at every frame).
    v = np.empty(PROJECTION_SIZE)
    v[:6] = np.asarray(Pi, float).ravel()
    v[6:] = np.asarray(o, float)
    return v


@dataclass
class EstimatorState:
    tracks: list = field(default_factory=list)  # F entries of n×2 (NaN where invalid)
    recording: bool = False
    frame: object = None  # affine.AffineFrame
    status: float = FRAME_NONE
    message: str = ""
    Pi: np.ndarray = field(default_factory=lambda: np.full(PROJECTION_SIZE, np.nan))  # a `Projection`
    Pi_valid: float = 0.0
    rejected: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (n,) 1: dropped this frame
    reference: object = None  # JumpReference: the last accepted frame (immutable)
    # Lights without affine coordinates after Step 2 (hidden during the whole sweep) that have
    # been seen since: per light, the (Π, o, uv) of each frame that saw it (an immutable tuple).
    late_views: dict = field(default_factory=dict)
    primary: np.ndarray | None = None  # (n,) the lights Step 2's factorisation gave coordinates

    def __deepcopy__(self, memo: dict) -> EstimatorState:
        # Drake clones abstract state at every update; the recorded frames are never changed
        # once appended and the frame is immutable, so share them instead of copying the sweep
        # (a deep copy made the update cost grow with the sweep's length).
        return EstimatorState(
            list(self.tracks),
            self.recording,
            self.frame,
            self.status,
            self.message,
            self.Pi.copy(),
            self.Pi_valid,
            self.rejected.copy(),
            self.reference,
            dict(self.late_views),
            self.primary,
        )


class AffineEstimator(LeafSystem):
    """Inputs: `light_uv` (2n), `light_valid` (n), `recording` (1), `light_radius_px` (1, optional:
    without it no measurement is rejected), `light_partner` (n), `light_pair_uv` (2n) and
    `light_pair_weight` (n) (optional: the tracker's merged pairs, see the module docstring).
    Outputs: `projection` (8, `Projection`: Π row-major then o), `projection_valid` (1),
    `frame_status` (1: 0 none, 1 ready, −1 failed), `affine_frame` (abstract `AffineFrameValue`),
    `rejected_lights` (n: 1 for a valid light this frame's fit rejected).

    `outlier_radii`: the largest change (light radii) from one frame to the next of a light's error
    against the fit of the others; a whole light's centroid is good to a tenth of a pixel and the
    model error changes slowly with the view (a light is about 9 px in radius at 480 rows: 0.25
    radii is 2 px), while a reflection or a mis-tracked blob moves it by a radius or more."""

    def __init__(
        self,
        n_lights: int,
        period: float = 1.0 / 30.0,
        min_sigma3_ratio: float = 1e-3,
        max_sigma43_ratio: float = 0.2,
        outlier_radii: float = 0.25,
    ):
        super().__init__()
        self._n = n_lights
        self._thresholds = dict(min_sigma3_ratio=min_sigma3_ratio, max_sigma43_ratio=max_sigma43_ratio)
        self._outlier_radii = float(outlier_radii)
        self._uv = self.DeclareVectorInputPort("light_uv", 2 * n_lights)
        self._valid = self.DeclareVectorInputPort("light_valid", n_lights)
        self._rec = self.DeclareVectorInputPort("recording", 1)
        self._radius = self.DeclareVectorInputPort("light_radius_px", 1)
        self._partner = self.DeclareVectorInputPort("light_partner", n_lights)
        self._pair_uv = self.DeclareVectorInputPort("light_pair_uv", 2 * n_lights)
        self._pair_weight = self.DeclareVectorInputPort("light_pair_weight", n_lights)
        self._state = self.DeclareAbstractState(AbstractValue.Make(EstimatorState()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "projection",
            PROJECTION_SIZE,
            lambda c, o: o.SetFromVector(self._s(c).Pi),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)},
        )
        self.DeclareVectorOutputPort(
            "projection_valid",
            1,
            lambda c, o: o.SetAtIndex(0, self._s(c).Pi_valid),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)},
        )
        self.DeclareVectorOutputPort(
            "frame_status",
            1,
            lambda c, o: o.SetAtIndex(0, self._s(c).status),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)},
        )
        self.DeclareAbstractOutputPort(
            "affine_frame",
            lambda: AbstractValue.Make(AffineFrameValue()),
            lambda c, o: o.set_value(AffineFrameValue(self._s(c).frame, self._s(c).message)),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)},
        )
        self.DeclareVectorOutputPort(
            "rejected_lights",
            n_lights,
            lambda c, o: o.SetFromVector(self._s(c).rejected if self._s(c).rejected.size else np.zeros(n_lights)),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)},
        )

    def _s(self, context: Context) -> EstimatorState:
        return context.get_abstract_state(self._state).get_value()

    def _tolerance(self, context: Context) -> float | None:
        """The rejection threshold (px), or None without the tracker's light radius."""
        if not self._radius.HasValue(context):
            return None
        r = float(self._radius.Eval(context)[0])
        return self._outlier_radii * r if np.isfinite(r) and r > 0 else None

    def _pairs(self, context: Context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tracker's merged pairs (k, 2), their blobs' centroids (k, 2) and fractions t (k,);
        none when the ports are not connected."""
        ports = (self._partner, self._pair_uv, self._pair_weight)
        if not all(p.HasValue(context) for p in ports):
            return _NO_PAIRS
        return merged_pairs(*(p.Eval(context) for p in ports))

    def _factorize(self, tracks: np.ndarray, tol: float | None) -> affine.AffineFrame:
        """Step 2b, then the sweep's frames cleaned of measurements that frame does not explain
        (each frame's fit referred to the previous frame's) and factorised again."""
        frame = affine.factorize(tracks, **self._thresholds)
        if tol is None:
            return frame
        cleaned, ref, dropped = tracks.copy(), None, 0
        for f in range(len(cleaned)):
            seen = np.all(np.isfinite(cleaned[f]), axis=1)
            keep, ref = affine_inliers(frame.points, cleaned[f], seen, tol, ref)
            bad = seen & ~keep & np.all(np.isfinite(frame.points), axis=1)
            dropped += int(bad.sum())
            cleaned[f][bad] = np.nan
        return affine.factorize(cleaned, **self._thresholds) if dropped else frame

    # A late light's coordinates need views whose stacked Π has rank 3 (Property 2): sigma3 of
    # the stacked Π at least this fraction of sigma1, about 6 deg of rotation out of the image
    # plane between the views, against the affine frame's own 3-D spread.
    LATE_MIN_SIGMA_RATIO = 0.1

    def _add_late_lights(
        self, s: EstimatorState, Pi: np.ndarray, o: np.ndarray, uv: np.ndarray, valid: np.ndarray, tol: float | None
    ) -> None:
        """Property 2 for a light hidden during the whole sweep and seen since (start_light_hidden_b:
        hidden at t0, it shows during the servo): triangulated from Π(t), o(t) of the others in
        the frames that see it (`affine.triangulate_affine`), it joins the frame once those views
        determine it and Eq. 1 explains them to within the rejection tolerance (one light radius
        without the tracker's radius). The tracker then predicts it by Eq. 1 and checks its
        identity with the others."""
        missing = valid & ~np.all(np.isfinite(s.frame.points), axis=1)
        if not missing.any():
            return
        points = None
        for i in np.flatnonzero(missing):
            views = s.late_views.get(int(i), ()) + ((Pi, o, uv[i].copy()),)
            s.late_views[int(i)] = views
            if len(views) < 2:
                continue
            try:
                A, _, rms, sv = affine.triangulate_affine(*zip(*views, strict=True))
            except affine.DegenerateFrameError:
                continue
            if sv[2] < self.LATE_MIN_SIGMA_RATIO * sv[0] or rms > (tol if tol is not None else 1.0):
                continue
            points = s.frame.points.copy() if points is None else points
            points[i] = A
            del s.late_views[int(i)]
        if points is not None:
            f = s.frame
            s.frame = affine.AffineFrame(
                points=points, singular_values=f.singular_values, n_frames_used=f.n_frames_used
            )
            s.message += (
                f"; lights {np.flatnonzero(missing & np.all(np.isfinite(points), axis=1)).tolist()} added later"
            )

    def _update(self, context: Context, state: State) -> None:
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        uv = self._uv.Eval(context).reshape(self._n, 2).copy()
        valid = self._valid.Eval(context) > 0.5
        uv[~valid] = np.nan
        tol = self._tolerance(context)
        recording = self._rec.Eval(context)[0] > 0.5
        if recording:
            if not s.recording:  # a new sweep starts a new frame
                s.tracks, s.frame, s.status, s.message, s.reference = [], None, FRAME_NONE, "", None
            s.tracks.append(uv)
        elif s.recording:
            s.late_views, s.primary = {}, None
            try:
                s.frame = self._factorize(np.array(s.tracks), tol)
                s.primary = np.all(np.isfinite(s.frame.points), axis=1)
                s.status, s.message = (
                    FRAME_READY,
                    (f"affine frame from {s.frame.n_frames_used} frames, sigma4/sigma3 = {s.frame.sigma_ratio_43:.3g}"),
                )
            except affine.DegenerateFrameError as exc:
                s.frame, s.status, s.message = None, FRAME_FAILED, str(exc)
        s.recording = recording
        s.Pi_valid = 0.0
        s.rejected = np.zeros(self._n)
        if s.frame is not None:
            use = valid
            if tol is not None:
                use, s.reference = affine_inliers(s.frame.points, uv, valid, tol, s.reference)
                use = use | (valid & ~np.all(np.isfinite(s.frame.points), axis=1))
                s.rejected = (valid & ~use).astype(float)
            # Π(t) from Step 2's lights while four of them are seen, as Π(t0) was (a light added
            # later changes the fit's perspective bias, and Π's jump would reach the Broyden
            # update); the lights triangulated since keep Π(t) defined when they are not.
            fit = use & s.primary if s.primary is not None and (use & s.primary).sum() >= 4 else use
            # Two merged lights are one more point only when the lights alone cannot define Π(t)
            # (the same reason: a changed set of points moves the fit's linearisation point).
            pairs, pair_uv, pair_t = self._pairs(context) if fit.sum() < 4 else _NO_PAIRS
            try:
                Pi, o = affine.projection_matrix_merged(s.frame.points, uv, fit, pairs, pair_uv, pair_t)
                s.Pi, s.Pi_valid = projection_vector(Pi, o), 1.0
                self._add_late_lights(s, Pi, o, uv, valid, tol)
            except affine.DegenerateFrameError:
                pass
