"""`ContourPointMeasurer`: Step 3's image measurement as its own system. When asked, it collects
consecutive frames (the arm is at rest at t0 and the camera noise is independent from frame to
frame: as many as the noise measured on the first two asks for), finds the contour point p's
projection and the contour tangent [u v] there on their average, with the tangent's uncertainty
(vision/contour_point.measure_stack), and holds the result until the request is withdrawn."""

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
    adds the image to the frames of this request (abstract state, a FrameStack) and, once there are
    as many as the noise needs, measures them (Step 3: p and [u v]); when the request drops, forgets
    frames and result, so the next request measures new images. The image is read only then, so it
    is rendered for this system only when Step 3 needs it."""

    def __init__(self, spec: contour_point.TangentSpec, period: float = 1.0 / 30.0):
        super().__init__()
        self.spec = spec
        self._image = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        self._request = self.DeclareVectorInputPort("measure_request", 1)
        self._held = self.DeclareAbstractState(AbstractValue.Make(ContourMeasurement()))
        self._frames = self.DeclareAbstractState(AbstractValue.Make(contour_point.FrameStack()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("contour_measurement", self._held)

    def held(self, context: Context) -> ContourMeasurement:
        return context.get_abstract_state(self._held).get_value()

    def _update(self, context: Context, state: State) -> None:
        requested = self._request.Eval(context)[0] > 0.5
        held = self.held(context)
        stack = context.get_abstract_state(self._frames).get_value()
        if not requested:
            if not held.pending:
                state.get_mutable_abstract_state(self._held).set_value(ContourMeasurement())
            if stack.frames:
                state.get_mutable_abstract_state(self._frames).set_value(contour_point.FrameStack())
            return
        if not held.pending:
            return
        image = self._image.Eval(context)
        if image.width() <= 0 or image.height() <= 0:
            state.get_mutable_abstract_state(self._held).set_value(
                ContourMeasurement(failure="contour tangent: no camera image")
            )
            return
        stack = stack.add(np.asarray(image.data), self.spec)
        state.get_mutable_abstract_state(self._frames).set_value(stack)
        if stack.complete:
            state.get_mutable_abstract_state(self._held).set_value(self.measure_frames(stack))

    def measure(self, context: Context) -> ContourMeasurement:
        """Step 3 on the current image alone (one frame, taken as noise-free)."""
        image = self._image.Eval(context)
        if image.width() <= 0 or image.height() <= 0:
            return ContourMeasurement(failure="contour tangent: no camera image")
        return self.measure_frames(contour_point.FrameStack().add(np.asarray(image.data), self.spec))

    def measure_frames(self, stack: contour_point.FrameStack) -> ContourMeasurement:
        """Step 3 on the collected frames: the measurement, or the reason it cannot be made."""
        try:
            return ContourMeasurement(contour_point.measure_stack(stack, self.spec))
        except contour_point.ContourError as exc:
            return ContourMeasurement(failure=f"contour tangent: {exc}")


__all__ = ["ContourMeasurement", "ContourPointMeasurer"]
