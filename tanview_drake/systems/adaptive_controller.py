"""`AdaptiveController`: Step 6 of the strategy, the adaptive (Broyden) Jacobian controller of
joints 5 and 6 (the paper's ref. [20]) at the paper's 1 Hz. It sees only the control vector and
its own joint commands (offsets from where the servo started): no camera, no plant state, no
ground truth."""
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from ..core.broyden import BroydenServo


class AdaptiveController(LeafSystem):
    """Inputs: `control_vector` (2), `enable` (1).
    Outputs: `joint_offsets` (2, rad, for joints 5 and 6), `controller_updates` (1: control updates
    made in this servo run), `jacobian` (4, row-major), `condition_number` (1), `step` (2, rad).

    The estimate lives in abstract state (a `BroydenServo`), so the periodic event is the
    unrestricted kind: a discrete update cannot write abstract state. Each rising edge of
    `enable` starts afresh: no prior Jacobian, the first estimate from exploratory moves."""

    def __init__(self, period: float = 1.0, probe_step: float = np.deg2rad(2.0),
                 max_step: float = np.deg2rad(8.0), min_update_step: float = np.deg2rad(0.02),
                 max_condition: float = 1e4):
        super().__init__()
        self._servo_args = dict(probe_step=probe_step, max_step=max_step,
                                min_update_step=min_update_step, max_condition=max_condition)
        self._y = self.DeclareVectorInputPort("control_vector", 2)
        self._enable = self.DeclareVectorInputPort("enable", 1)
        self._servo = self.DeclareAbstractState(AbstractValue.Make(self._new_servo()))
        self._count = self.DeclareAbstractState(AbstractValue.Make(0))
        self._was_enabled = self.DeclareAbstractState(AbstractValue.Make(False))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        get = self._get
        self.DeclareVectorOutputPort("joint_offsets", 2, lambda c, o: o.SetFromVector(get(c).q),
            prerequisites_of_calc={self.all_state_ticket()})
        self.DeclareVectorOutputPort("controller_updates", 1,
                                     lambda c, o: o.SetAtIndex(0, c.get_abstract_state(self._count).get_value()),
            prerequisites_of_calc={self.all_state_ticket()})
        self.DeclareVectorOutputPort("jacobian", 4, lambda c, o: o.SetFromVector(get(c).jacobian.ravel()),
            prerequisites_of_calc={self.all_state_ticket()})
        self.DeclareVectorOutputPort("condition_number", 1, lambda c, o: o.SetAtIndex(0, get(c).condition_number),
            prerequisites_of_calc={self.all_state_ticket()})
        self.DeclareVectorOutputPort("step", 2, lambda c, o: o.SetFromVector(get(c).last_step),
            prerequisites_of_calc={self.all_state_ticket()})

    def _new_servo(self) -> BroydenServo:
        return BroydenServo(**self._servo_args)

    def _get(self, context) -> BroydenServo:
        return context.get_abstract_state(self._servo).get_value()

    def _update(self, context, state):
        enabled = self._enable.Eval(context)[0] > 0.5
        was = state.get_mutable_abstract_state(self._was_enabled)
        if enabled and not was.get_value():
            state.get_mutable_abstract_state(self._servo).set_value(self._new_servo())
            state.get_mutable_abstract_state(self._count).set_value(0)
        was.set_value(enabled)
        if not enabled:
            return
        servo = state.get_mutable_abstract_state(self._servo).get_mutable_value()
        servo.update(self._y.Eval(context))
        count = state.get_mutable_abstract_state(self._count)
        count.set_value(count.get_value() + 1)
