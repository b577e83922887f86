"""`ReferenceViewRecorder`: the accuracy experiment's goal view (§5). At the pose the arm starts
in, once every light is tracked, it asks the ContourPointMeasurer for the contour tangent and
records it with the tracked lights; the supervisor then uses this view as its t0 (Step 3)
instead of measuring one, and the run's start move waits for `recorded`."""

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

    def __deepcopy__(self, memo: dict) -> _RecorderState:
        return self  # frozen, and replaced whole when it changes: Drake's clones can share it


class ReferenceViewRecorder(LeafSystem):
    """Inputs: `light_uv` (2n), `light_valid` (n), `contour_measurement` (abstract).
    Outputs: `measure_request` (1), `reference_view` (abstract ReferenceView), `recorded` (1)."""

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
        if valid.sum() < self.min_lights:
            return
        if not s.requesting:
            state.get_mutable_abstract_state(self._state).set_value(_RecorderState(True, s.view))
            return
        contour = self._contour.Eval(context)
        if contour.pending:
            return
        uv = self._uv.Eval(context).reshape(self.n, 2).copy()
        uv[~valid] = np.nan
        state.get_mutable_abstract_state(self._state).set_value(_RecorderState(False, ReferenceView(uv, contour)))


__all__ = ["ReferenceView", "ReferenceViewRecorder"]
