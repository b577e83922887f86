"""`ReferenceViewRecorder`: the accuracy experiment's goal view (§5). At the pose the arm starts
in, once every light is tracked, it asks the ContourPointMeasurer for the contour tangent and
records it with the tracked lights; the supervisor then uses this view as its t0 (Step 3)
instead of measuring one, and the run's start move waits for `recorded`.

The lights are averaged over the frames Step 3 averages for the tangent (the arm is at rest and
the camera's noise is independent from frame to frame): one frame's light noise would be recorded
in the goal view of every run alike (the noise is drawn from the seed and the frame time), and
Step 8, which restores the view from these projections, would end every run off the goal by the
same amount (issue 10: 1.8 deg at 5 grey levels of noise)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from .contour_point_measurer import ContourMeasurement


@dataclass(frozen=True)
class ReferenceView:
    """The `reference_view` port: the tracked lights (n×2, pixels) and the contour measurement
    at the goal pose; empty until recorded; `contour.failure` says why it could not be."""

    uv: np.ndarray | None = None
    contour: ContourMeasurement = ContourMeasurement()

    @property
    def recorded(self) -> bool:
        return self.uv is not None and self.contour.ok

    @property
    def failure(self) -> str:
        return self.contour.failure

    def __deepcopy__(self, memo: dict) -> ReferenceView:
        return self  # never written after it is made


@dataclass(frozen=True)
class _RecorderState:
    requesting: bool = False
    view: ReferenceView = ReferenceView()
    uv_sum: np.ndarray | None = None  # n×2, over the frames of the request where each light was valid
    uv_count: np.ndarray | None = None  # n

    def add(self, uv: np.ndarray, valid: np.ndarray) -> _RecorderState:
        n = len(valid)
        total = np.zeros((n, 2)) if self.uv_sum is None else self.uv_sum
        count = np.zeros(n, int) if self.uv_count is None else self.uv_count
        return _RecorderState(
            self.requesting, self.view, total + np.where(valid[:, None], uv, 0.0), count + valid.astype(int)
        )

    def __deepcopy__(self, memo: dict) -> _RecorderState:
        return self  # frozen, and `add` makes new arrays: Drake's clones can share it


def averaged_light_uv(uv_sum: np.ndarray | None, uv_count: np.ndarray | None, frames: int) -> np.ndarray | None:
    """The mean projection of each light over the frames it was valid in; NaN for a light valid in
    fewer than half the frames (at rest a light that is mostly flagged is cut or hidden: its few
    valid frames are not the whole light's). None when no frame was added."""
    if uv_sum is None or uv_count is None or frames <= 0:
        return None
    mean = uv_sum / np.maximum(uv_count, 1)[:, None]
    mean[uv_count < 0.5 * frames] = np.nan
    return mean


class ReferenceViewRecorder(LeafSystem):
    """Inputs: `light_uv` (2n), `light_valid` (n), `contour_measurement` (abstract).
    Outputs: `measure_request` (1), `reference_view` (abstract ReferenceView), `recorded` (1).
    While the contour measurement is pending it sums the tracked lights of each frame (abstract
    state); the recorded lights are their mean over the same frames as Step 3's tangent."""

    def __init__(self, n_lights: int, period: float = 1.0 / 30.0, min_lights: int | None = None):
        """`min_lights`: how many lights must be tracked to record the view (the affine frame
        needs four; default every light); the others are recorded as NaN."""
        super().__init__()
        self.n = int(n_lights)
        self.min_lights = self.n if min_lights is None else int(min_lights)
        self._uv = self.DeclareVectorInputPort("light_uv", 2 * self.n)
        self._valid = self.DeclareVectorInputPort("light_valid", self.n)
        self._contour = self.DeclareAbstractInputPort("contour_measurement", AbstractValue.Make(ContourMeasurement()))
        self._state = self.DeclareAbstractState(AbstractValue.Make(_RecorderState()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareVectorOutputPort(
            "measure_request",
            1,
            lambda c, o: o.SetAtIndex(0, float(self._s(c).requesting)),
            prerequisites_of_calc=ticket,
        )
        self.DeclareAbstractOutputPort(
            "reference_view",
            lambda: AbstractValue.Make(ReferenceView()),
            lambda c, o: o.set_value(self._s(c).view),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "recorded", 1, lambda c, o: o.SetAtIndex(0, float(self._s(c).view.recorded)), prerequisites_of_calc=ticket
        )

    def _s(self, context: Context) -> _RecorderState:
        return context.get_abstract_state(self._state).get_value()

    def _update(self, context: Context, state: State) -> None:
        s = self._s(context)
        if s.view.recorded or s.view.failure:
            return
        valid = self._valid.Eval(context) > 0.5
        if not s.requesting:
            if valid.sum() >= self.min_lights:
                state.get_mutable_abstract_state(self._state).set_value(_RecorderState(True, s.view))
            return
        contour = self._contour.Eval(context)
        uv = self._uv.Eval(context).reshape(self.n, 2)
        if contour.pending:
            # The measurer adds this period's image to its frames: the lights of the same frame.
            state.get_mutable_abstract_state(self._state).set_value(s.add(uv, valid))
            return
        frames = contour.measurement.frames if contour.ok else 0
        mean = averaged_light_uv(s.uv_sum, s.uv_count, frames)
        if mean is None:  # the measurement came back before any frame was summed here
            mean = uv.copy()
            mean[~valid] = np.nan
        if contour.ok and np.all(np.isfinite(mean), axis=1).sum() < self.min_lights:
            contour = ContourMeasurement(
                failure=f"reference view: fewer than {self.min_lights} lights tracked through Step 3's frames"
            )
        state.get_mutable_abstract_state(self._state).set_value(_RecorderState(False, ReferenceView(mean, contour)))


__all__ = ["ReferenceView", "ReferenceViewRecorder", "averaged_light_uv"]
