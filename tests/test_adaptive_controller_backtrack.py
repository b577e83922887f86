"""The controller's backtracking when its own step hides the lights (issue 14 fault 3: a light lost
to the pose, not to a passing occluder), with FixValue on the AdaptiveController and the
ReorientationSupervisor."""

import numpy as np
from pydrake.systems.analysis import Simulator

from tanview_drake.systems.adaptive_controller import AdaptiveController
from tanview_drake.systems.phases import Phase

A = np.array([[1.0, 0.3], [-0.2, 0.8]])
B = np.deg2rad([12.0, -9.0]) @ A.T  # root of A q - B at (12, -9) deg


def _controller(hold_periods=3):
    ctrl = AdaptiveController(period=1.0, hold_periods=hold_periods)
    sim = Simulator(ctrl)
    ctx = sim.get_mutable_context()
    ctrl.GetInputPort("enable").FixValue(ctx, [1.0])
    return ctrl, sim, ctx


def _period(ctrl, sim, ctx, y):
    """Set the control vector measured at the current command, then run one control update."""
    ctrl.GetInputPort("control_vector").FixValue(ctx, np.asarray(y, float))
    t = ctx.get_time()
    sim.AdvanceTo((0 if t == 0 else int(t + 0.5)) + 0.5)  # the update at the next whole second
    return ctrl.GetOutputPort("joint_offsets").Eval(ctx).copy()


def _out(ctrl, ctx, name):
    return ctrl.GetOutputPort(name).Eval(ctx)[0]


def test_controller_returns_to_the_last_defined_command_when_its_step_hides_the_lights():
    ctrl, sim, ctx = _controller(hold_periods=3)
    q = np.zeros(2)
    # Probes, then the first Newton step (cut to max_step) from q_measured.
    for _ in range(3):
        q_measured = q
        q = _period(ctrl, sim, ctx, A @ q - B)
    assert np.linalg.norm(q - q_measured) > np.deg2rad(1.0)
    J = ctrl.GetOutputPort("jacobian").Eval(ctx).copy()
    updates = _out(ctrl, ctx, "controller_updates")
    # The step landed where fewer than four lights are valid.
    for k in range(1, 4):
        np.testing.assert_array_equal(_period(ctrl, sim, ctx, [np.nan, np.nan]), q)  # the wait
        assert _out(ctrl, ctx, "held_updates") == k
    np.testing.assert_array_equal(_period(ctrl, sim, ctx, [np.nan, np.nan]), q_measured)  # back
    assert _out(ctrl, ctx, "held_updates") == 4 and _out(ctrl, ctx, "gave_up") == 0.0
    assert _out(ctrl, ctx, "controller_updates") == updates
    np.testing.assert_array_equal(ctrl.GetOutputPort("jacobian").Eval(ctx), J)
    # Lights valid again there: a shorter trial step, the Jacobian kept.
    q_trial = _period(ctrl, sim, ctx, A @ q_measured - B)
    np.testing.assert_allclose(q_trial, q_measured + 0.5 * (q - q_measured))
    np.testing.assert_array_equal(ctrl.GetOutputPort("jacobian").Eval(ctx), J)
    assert _out(ctrl, ctx, "held_updates") == 0 and _out(ctrl, ctx, "controller_updates") == updates + 1
    # That update only measured again where y had been defined: not a Broyden iteration.
    assert _out(ctrl, ctx, "remeasured_updates") == 1.0
    # It servos on from there to the root.
    q = q_trial
    for _ in range(15):
        q = _period(ctrl, sim, ctx, A @ q - B)
    np.testing.assert_allclose(q, np.deg2rad([12.0, -9.0]), atol=1e-6)
    assert _out(ctrl, ctx, "remeasured_updates") == 1.0  # the servo's own updates are not counted


def test_controller_gives_up_when_every_trial_step_hides_the_lights():
    ctrl, sim, ctx = _controller(hold_periods=1)
    q = np.zeros(2)
    for _ in range(3):
        q = _period(ctrl, sim, ctx, A @ q - B)
    q_ok = q  # defined here only
    for _ in range(30):
        y = A @ q - B if np.array_equal(q, q_ok) else [np.nan, np.nan]
        q = _period(ctrl, sim, ctx, y)
        if _out(ctrl, ctx, "gave_up"):
            break
    assert _out(ctrl, ctx, "gave_up") == 1.0
    np.testing.assert_array_equal(q, q_ok)  # it waits where the lights were seen


def test_supervisor_follows_the_backtrack_and_fails_when_the_controller_gives_up():
    from test_strategy_systems import _control_update, _phase, _step, _supervisor, _to_servo

    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    q0 = sup.state(ctx).q_servo0.copy()
    step = np.deg2rad([6.0, -2.0])
    _control_update(sup, sim, ctx, 1, [0.1, 0.1], offsets=step)
    sim.AdvanceTo(sim.get_context().get_time() + 1.0)
    np.testing.assert_allclose(sup.GetOutputPort("joint_desired_state").Eval(ctx)[4:6], q0[4:6] + step)
    # The controller, holding (no new update), commands the return to where y was defined.
    sup.GetInputPort("controller_held").FixValue(ctx, [4.0])
    sup.GetInputPort("joint_offsets").FixValue(ctx, np.zeros(2))
    _step(sim)
    sim.AdvanceTo(sim.get_context().get_time() + 1.0)
    assert _phase(sup, ctx) is Phase.SERVO
    np.testing.assert_allclose(sup.GetOutputPort("joint_desired_state").Eval(ctx)[4:6], q0[4:6])
    assert sup.GetOutputPort("servo_record").Eval(ctx)[0] == 1.0  # no record of its own
    # Its trial steps spent: the servo ends failed with the reason (after returning to its best pose).
    sup.GetInputPort("controller_gave_up").FixValue(ctx, [1.0])
    for _ in range(200):
        _step(sim)
        if _phase(sup, ctx) is Phase.FAILED:
            break
    assert _phase(sup, ctx) is Phase.FAILED
    assert "lost to the pose" in sup.state(ctx).reason
