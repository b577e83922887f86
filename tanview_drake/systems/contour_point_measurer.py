"""`ContourPointMeasurer`: Step 3's image measurement as its own system. When asked, it finds the
contour point p's projection and the contour tangent [u v] there in the current image
(vision/contour_point.measure) and holds the result until the request is withdrawn."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State
from pydrake.systems.sensors import ImageRgba8U

from ..vision import contour_point


@dataclass(frozen=True)
class ContourMeasurement:
    """The `contour_measurement` port: nothing yet (pending), the measurement, or why there is none."""

    measurement: contour_point.TangentMeasurement | None = None
    failure: str = ""

    @property
    def pending(self) -> bool:
        return self.measurement is None and not self.failure

    @property
    def ok(self) -> bool:
        return self.measurement is not None

    def __deepcopy__(self, memo: dict) -> ContourMeasurement:
        # Immutable once made (the measurement's arrays are never written): Drake's clones of
        # the state can share it.
        return self


class ContourPointMeasurer(LeafSystem):
    """Inputs: `color_image` (ImageRgba8U), `measure_request` (1). Output: `contour_measurement`
    (abstract ContourMeasurement). At each period, while `measure_request` > 0.5 and nothing is held,
    measures the image once (Step 3: p and [u v]); when the request drops, forgets the result, so
    the next request measures a new image. The image is read only then, so it is rendered for
    this system only when Step 3 needs it."""

    def __init__(self, spec: contour_point.TangentSpec, period: float = 1.0 / 30.0):
        super().__init__()
        self.spec = spec
        self._image = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        self._request = self.DeclareVectorInputPort("measure_request", 1)
        self._held = self.DeclareAbstractState(AbstractValue.Make(ContourMeasurement()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("contour_measurement", self._held)

    def held(self, context: Context) -> ContourMeasurement:
        return context.get_abstract_state(self._held).get_value()

    def _update(self, context: Context, state: State) -> None:
        requested = self._request.Eval(context)[0] > 0.5
        held = self.held(context)
        if not requested:
            if not held.pending:
                state.get_mutable_abstract_state(self._held).set_value(ContourMeasurement())
            return
        if held.pending:
            state.get_mutable_abstract_state(self._held).set_value(self.measure(context))

    def measure(self, context: Context) -> ContourMeasurement:
        """Step 3 on the current image: the measurement, or the reason it cannot be made."""
        image = self._image.Eval(context)
        if image.width() <= 0 or image.height() <= 0:
            return ContourMeasurement(failure="contour tangent: no camera image")
        try:
            return ContourMeasurement(contour_point.measure(np.array(image.data, copy=True), self.spec))
        except contour_point.ContourError as exc:
            return ContourMeasurement(failure=f"contour tangent: {exc}")


__all__ = ["ContourMeasurement", "ContourPointMeasurer"]
