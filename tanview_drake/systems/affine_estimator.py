"""`AffineEstimator`: Step 2 and Step 4 of the strategy. Records the tracked lights while its
`recording` input is high (the joint-4 sweep), builds the affine frame (Property 2, by
factorisation) when recording ends, and from then on outputs the projection matrix Π(t) of every
tracked frame (Property 1)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from ..core import affine
from .port_types import AffineFrameValue, Projection

# frame_status values
FRAME_NONE, FRAME_READY, FRAME_FAILED = 0.0, 1.0, -1.0

PROJECTION_SIZE = len(Projection.get_fields())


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

    def __deepcopy__(self, memo: dict) -> EstimatorState:
        # Drake clones abstract state at every update; the recorded frames are never changed
        # once appended and the frame is immutable, so share them instead of copying the sweep
        # (a deep copy made the update cost grow with the sweep's length).
        return EstimatorState(
            list(self.tracks), self.recording, self.frame, self.status, self.message, self.Pi.copy(), self.Pi_valid
        )


class AffineEstimator(LeafSystem):
    """Inputs: `light_uv` (2n), `light_valid` (n), `recording` (1).
    Outputs: `projection` (8, `Projection`: Π row-major then o), `projection_valid` (1),
    `frame_status` (1: 0 none, 1 ready, −1 failed), `affine_frame` (abstract `AffineFrameValue`)."""

    def __init__(
        self, n_lights: int, period: float = 1.0 / 30.0, min_sigma3_ratio: float = 1e-3, max_sigma43_ratio: float = 0.2
    ):
        super().__init__()
        self._n = n_lights
        self._thresholds = dict(min_sigma3_ratio=min_sigma3_ratio, max_sigma43_ratio=max_sigma43_ratio)
        self._uv = self.DeclareVectorInputPort("light_uv", 2 * n_lights)
        self._valid = self.DeclareVectorInputPort("light_valid", n_lights)
        self._rec = self.DeclareVectorInputPort("recording", 1)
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

    def _s(self, context: Context) -> EstimatorState:
        return context.get_abstract_state(self._state).get_value()

    def _update(self, context: Context, state: State) -> None:
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        uv = self._uv.Eval(context).reshape(self._n, 2).copy()
        valid = self._valid.Eval(context) > 0.5
        uv[~valid] = np.nan
        recording = self._rec.Eval(context)[0] > 0.5
        if recording:
            if not s.recording:  # a new sweep starts a new frame
                s.tracks, s.frame, s.status, s.message = [], None, FRAME_NONE, ""
            s.tracks.append(uv)
        elif s.recording:
            try:
                s.frame = affine.factorize(np.array(s.tracks), **self._thresholds)
                s.status, s.message = (
                    FRAME_READY,
                    (f"affine frame from {s.frame.n_frames_used} frames, sigma4/sigma3 = {s.frame.sigma_ratio_43:.3g}"),
                )
            except affine.DegenerateFrameError as exc:
                s.frame, s.status, s.message = None, FRAME_FAILED, str(exc)
        s.recording = recording
        s.Pi_valid = 0.0
        if s.frame is not None:
            try:
                Pi, o = affine.projection_matrix(s.frame.points, uv, valid)
                s.Pi, s.Pi_valid = projection_vector(Pi, o), 1.0
            except affine.DegenerateFrameError:
                pass
