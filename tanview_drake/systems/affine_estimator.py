"""`AffineEstimator`: Step 2 and Step 4 of the strategy. Records the tracked lights while its
`recording` input is high (the joint-4 sweep), builds the affine frame (Property 2, by
factorisation) when recording ends, and from then on outputs the projection matrix Π(t) of every
tracked frame (Property 1).

Measurements that the affine model does not explain are rejected before they reach Π(t), hence
the control vector and the Broyden update (issue 14, fault 4: a reflection taken for a light, a
light mis-tracked for a few frames): a light whose residual against the fit of Eq. 1 exceeds
`outlier_radii` light radii is dropped (:func:`affine_inliers`), in every frame of Step 2's sweep
(then the frame is factorised again) and in every frame after it. The light radius comes from the
tracker (`light_radius_px`), so the threshold follows the image."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from ..core import affine
from .port_types import AffineFrameValue, Projection

# frame_status values
FRAME_NONE, FRAME_READY, FRAME_FAILED = 0.0, 1.0, -1.0

PROJECTION_SIZE = len(Projection.get_fields())


def _fit_residuals(A: np.ndarray, uv: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Π, o fitted to the `ok` lights and every light's residual (px) against them."""
    Pi, o = affine.projection_matrix(A, uv, ok)
    return Pi, o, np.linalg.norm(A @ Pi.T + o - uv, axis=1)


def affine_inliers(
    points: np.ndarray,
    uv: np.ndarray,
    valid: np.ndarray,
    tolerance_px: float,
    reference: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """The valid lights that one affine projection explains (Eq. 1: q = Π A + o) within
    `tolerance_px`, dropping one light at a time while some light is not where the others put it.

    Four lights fit any Π exactly and five leave only two redundant equations, so the
    least-squares residual hides one bad light (the fit spreads its error over all). Each light is
    therefore predicted from the others (a leave-one-out fit). With a bad light, every prediction
    may be off; the one to drop is the one whose removal leaves a projection that explains the
    rest and, when `reference` (the last accepted Π, o) is given, moves the image of the lights
    least from it: lights move smoothly between frames, a mis-tracked one does not. Returns the
    inlier mask; with four lights left nothing more can be checked."""
    A = np.asarray(points, float)
    q = np.asarray(uv, float)
    ok = np.asarray(valid, bool) & np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(A), axis=1)
    tol = float(tolerance_px)
    while ok.sum() >= 5:
        best, best_cost, worst = -1, (np.inf, 0.0), 0.0
        for j in np.flatnonzero(ok):
            trial = ok.copy()
            trial[j] = False
            try:
                Pi, o, rj = _fit_residuals(A, q, trial)
            except affine.DegenerateFrameError:
                continue
            worst = max(worst, float(rj[j]))
            if rj[j] <= tol:
                continue  # the others predict this light well: it is not the bad one
            misfit = float(np.sqrt(np.mean(rj[trial] ** 2)))
            if reference is not None:
                Pr, orf = reference
                misfit += float(np.sqrt(np.mean(np.sum((A[trial] @ (Pi - Pr).T + (o - orf)) ** 2, axis=1))))
            # Ties (five lights, no reference: every four fit exactly) go to the light the others
            # explain least.
            cost = (misfit, -float(rj[j]))
            if cost < best_cost:
                best, best_cost = j, cost
        if worst <= tol or best < 0:
            return ok
        ok[best] = False
    return ok


def projection_vector(Pi: np.ndarray, o: np.ndarray) -> np.ndarray:
    """Π(t) and o(t) (Property 1: q = Π A + o) laid out as the `projection` port's `Projection`."""
    v = np.empty(PROJECTION_SIZE)
    p = Projection(v)
    (p.pi_00, p.pi_01, p.pi_02), (p.pi_10, p.pi_11, p.pi_12) = np.asarray(Pi, float)
    p.o_u, p.o_v = np.asarray(o, float)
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
        )


class AffineEstimator(LeafSystem):
    """Inputs: `light_uv` (2n), `light_valid` (n), `recording` (1), `light_radius_px` (1, optional:
    without it no measurement is rejected).
    Outputs: `projection` (8, `Projection`: Π row-major then o), `projection_valid` (1),
    `frame_status` (1: 0 none, 1 ready, −1 failed), `affine_frame` (abstract `AffineFrameValue`),
    `rejected_lights` (n: 1 for a valid light this frame's fit rejected).

    `outlier_radii`: the largest residual (light radii) of a light against the fit of the others;
    a whole light's centroid is good to a tenth of a pixel and weak perspective leaves sub-pixel
    residuals (a light is about 9 px in radius at 480 rows: 0.25 radii is 2 px), while a
    reflection or a mis-tracked blob is off by a radius or more."""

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

    def _factorize(self, tracks: np.ndarray, tol: float | None) -> affine.AffineFrame:
        """Step 2b, then the sweep's frames cleaned of measurements that frame does not explain
        (each frame's fit referred to the previous frame's) and factorised again."""
        frame = affine.factorize(tracks, **self._thresholds)
        if tol is None:
            return frame
        cleaned, ref, dropped = tracks.copy(), None, 0
        for f in range(len(cleaned)):
            seen = np.all(np.isfinite(cleaned[f]), axis=1)
            keep = affine_inliers(frame.points, cleaned[f], seen, tol, ref)
            dropped += int((seen & ~keep).sum())
            cleaned[f][~keep] = np.nan
            with contextlib.suppress(affine.DegenerateFrameError):
                ref = affine.projection_matrix(frame.points, cleaned[f], keep)
        return affine.factorize(cleaned, **self._thresholds) if dropped else frame

    def _update(self, context: Context, state: State) -> None:
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        uv = self._uv.Eval(context).reshape(self._n, 2).copy()
        valid = self._valid.Eval(context) > 0.5
        uv[~valid] = np.nan
        tol = self._tolerance(context)
        recording = self._rec.Eval(context)[0] > 0.5
        if recording:
            if not s.recording:  # a new sweep starts a new frame
                s.tracks, s.frame, s.status, s.message = [], None, FRAME_NONE, ""
            s.tracks.append(uv)
        elif s.recording:
            try:
                s.frame = self._factorize(np.array(s.tracks), tol)
                s.status, s.message = (
                    FRAME_READY,
                    (f"affine frame from {s.frame.n_frames_used} frames, sigma4/sigma3 = {s.frame.sigma_ratio_43:.3g}"),
                )
            except affine.DegenerateFrameError as exc:
                s.frame, s.status, s.message = None, FRAME_FAILED, str(exc)
        s.recording = recording
        was_valid = s.Pi_valid > 0.5
        s.Pi_valid = 0.0
        s.rejected = np.zeros(self._n)
        if s.frame is not None:
            use = valid
            if tol is not None:
                p = Projection(s.Pi)
                ref = (
                    (np.array([[p.pi_00, p.pi_01, p.pi_02], [p.pi_10, p.pi_11, p.pi_12]]), np.array([p.o_u, p.o_v]))
                    if was_valid
                    else None
                )
                use = affine_inliers(s.frame.points, uv, valid, tol, ref)
                s.rejected = (valid & ~use).astype(float)
            try:
                Pi, o = affine.projection_matrix(s.frame.points, uv, use)
                s.Pi, s.Pi_valid = projection_vector(Pi, o), 1.0
            except affine.DegenerateFrameError:
                pass
