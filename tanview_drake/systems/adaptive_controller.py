"""`AdaptiveController`: Step 6 of the strategy, the adaptive (Broyden) Jacobian controller of
joints 5 and 6 (the paper's ref. [20]) at the paper's 1 Hz. It sees only the control vector and
its own joint commands (offsets from where the servo started): no camera, no plant state, no
ground truth."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, State

from ..core.broyden import BroydenParams, BroydenState, broyden_step


class AdaptiveController(LeafSystem):
    """Inputs: `control_vector` (2), `enable` (1), `offset_limits` (4, rad: lower 5, lower 6,
    upper 5, upper 6, the joint limits as offsets from the servo start; optional, NaN or
    unconnected: unbounded).
    Outputs: `joint_offsets` (2, rad, for joints 5 and 6), `controller_updates` (1: control updates
    made in this servo run, 0 while disabled), `jacobian` (4, row-major), `condition_number` (1), `step` (2, rad),
    `at_limit` (2: 1 where the last update's command was cut at a limit), `held_updates` (1:
    control periods in a row skipped because the control vector was undefined),
    `remeasured_updates` (1: updates of this servo run that measured again at the last defined
    command on a backtrack's return, not Broyden iterations), `gave_up` (1: 0, or
    why the controller stopped: core/broyden.py GAVE_UP_RETRIES, every trial step from the last
    command with a defined control vector met an undefined one; GAVE_UP_NOT_REPEATED, measured
    again at that command it did not repeat; GAVE_UP_LOST, it stayed undefined there too). The
    controller knows its own joints' limits, nothing of the camera: it never commands past them
    (issue 14 fault 5).

    An undefined control vector (fewer than four valid lights: Π, hence Eq. 3, undefined) is no
    measurement: no Broyden update, and the period is not counted (issue 14, fault 3). The
    controller holds for `hold_periods` (an occluder passing leaves the arm still; it resumes when
    the lights return), then backtracks: back to the last command where the control vector was
    defined and a shorter step from there, or one turned aside (core/broyden.py `retry_step`), the
    Jacobian kept; its own last step may have hidden or merged the lights. `held_updates` tells
    the supervisor how long it has been without a measurement; `gave_up` why it stopped trying.

    State: the Broyden estimate, a frozen `BroydenState` in abstract state, which each update
    replaces by the one `broyden_step` returns; the update count and the last `enable` in
    discrete state. Abstract state makes the periodic event the unrestricted kind (a discrete
    update cannot write abstract state). Each rising edge of `enable` starts afresh: no prior
    Jacobian, the first estimate from exploratory moves, unless `initial_jacobian` (4, optional)
    gives one (a later round of Steps 4-8)."""

    def __init__(
        self,
        period: float = 1.0,
        probe_step: float = BroydenParams.probe_step,
        max_step: float = BroydenParams.max_step,
        min_update_step: float = BroydenParams.min_update_step,
        max_condition: float = BroydenParams.max_condition,
        hold_periods: int = BroydenParams.hold_periods,
        max_retries: int = BroydenParams.max_retries,
    ) -> None:
        super().__init__()
        self._params = BroydenParams(
            probe_step=probe_step,
            max_step=max_step,
            min_update_step=min_update_step,
            max_condition=max_condition,
            hold_periods=hold_periods,
            max_retries=max_retries,
        )
        self._y = self.DeclareVectorInputPort("control_vector", 2)
        self._enable = self.DeclareVectorInputPort("enable", 1)
        self._limits = self.DeclareVectorInputPort("offset_limits", 4)
        # A later round of Steps 4-8 starts from the last round's Jacobian (row-major; NaN or
        # unconnected: probe afresh): Step 8 turned joint 4 by degrees, not the object's geometry.
        self._initial_J = self.DeclareVectorInputPort("initial_jacobian", 4)
        self._servo = self.DeclareAbstractState(AbstractValue.Make(BroydenState.initial(self._params)))
        self._count = self.DeclareDiscreteState(1)
        self._was_enabled = self.DeclareDiscreteState(1)
        self._held = self.DeclareDiscreteState(1)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        servo = self._get
        ticket = {self.abstract_state_ticket(self._servo)}
        self.DeclareVectorOutputPort(
            "joint_offsets", 2, lambda c, o: o.SetFromVector(servo(c).q), prerequisites_of_calc=ticket
        )
        self.DeclareStateOutputPort("controller_updates", self._count)
        self.DeclareStateOutputPort("held_updates", self._held)
        self.DeclareVectorOutputPort(
            "jacobian", 4, lambda c, o: o.SetFromVector(servo(c).J.ravel()), prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "condition_number", 1, lambda c, o: o.SetAtIndex(0, servo(c).condition_number), prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "step", 2, lambda c, o: o.SetFromVector(servo(c).last_step), prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "at_limit", 2, lambda c, o: o.SetFromVector(servo(c).pressed), prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "remeasured_updates",
            1,
            lambda c, o: o.SetAtIndex(0, float(servo(c).n_remeasured)),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "gave_up", 1, lambda c, o: o.SetAtIndex(0, float(servo(c).gave_up)), prerequisites_of_calc=ticket
        )

    @property
    def params(self) -> BroydenParams:
        return self._params

    def _get(self, context: Context) -> BroydenState:
        return context.get_abstract_state(self._servo).get_value()

    def _bounds(self, context: Context) -> tuple[np.ndarray, np.ndarray] | None:
        if not self._limits.HasValue(context):
            return None
        v = self._limits.Eval(context)
        return v[:2], v[2:]

    def _fresh(self, context: Context) -> BroydenState:
        """The state a servo run starts from: probing for a Jacobian, or servoing at once with
        `initial_jacobian` when it is given (finite and well conditioned)."""
        if self._initial_J.HasValue(context):
            J = np.asarray(self._initial_J.Eval(context), float).reshape(2, 2)
            if np.all(np.isfinite(J)) and np.linalg.cond(J) <= self._params.max_condition:
                # q_ref = q: the first update measures y there and takes the Newton step, no secant.
                return BroydenState(
                    phase="servo", J=J, q_ref=np.zeros(2), y_ref=np.zeros(2), probe_step=self._params.probe_step
                )
        return BroydenState.initial(self._params)

    def _update(self, context: Context, state: State) -> None:
        enabled = self._enable.Eval(context)[0] > 0.5
        was_enabled = context.get_discrete_state(self._was_enabled).GetAtIndex(0) > 0.5
        servo = self._get(context)
        count = context.get_discrete_state(self._count).GetAtIndex(0)
        held = context.get_discrete_state(self._held).GetAtIndex(0)
        if enabled and not was_enabled:
            servo, count, held = self._fresh(context), 0.0, 0.0
        if enabled:
            y = self._y.Eval(context)
            # An undefined y goes to the servo too: it decides between holding and backtracking.
            servo, _ = broyden_step(servo, y, self._params, self._bounds(context))
            if np.all(np.isfinite(y)):
                count, held = count + 1.0, 0.0
            else:
                held += 1.0
        state.get_mutable_abstract_state(self._servo).set_value(servo)
        # Disabled, the count is 0: a later run's first update (count 1) is then never taken for
        # the last update of the run before it (a warm round of Steps 4-8 may end at its first).
        state.get_mutable_discrete_state(self._count).SetAtIndex(0, count if enabled else 0.0)
        state.get_mutable_discrete_state(self._was_enabled).SetAtIndex(0, float(enabled))
        state.get_mutable_discrete_state(self._held).SetAtIndex(0, held if enabled else 0.0)
