"""Step 8 in the ReorientationSupervisor (FixValue, no station): still probes, the limits, the
reason when there is no minimum, the state all in the Context."""

import numpy as np
import pytest
from test_strategy_systems import _control_update, _phase, _step, _supervisor, _to_servo, ortho_uv

from tanview_drake.core import puma
from tanview_drake.systems.phases import Phase

D = np.deg2rad


def _restore(sup, sim, ctx, q4_star, lag_s=0.0, seconds=40.0, lost_within=0.0, y_during=(1e-4, 1e-4)):
    """Run Step 8 against lights that deform in proportion to joint 4's distance from q4_star, as
    seen by an arm that follows the command `lag_s` late, with the control vector `y_during`
    while it runs; returns the joint-4 commands. `lost_within`: light 2 is not tracked within
    this far (rad) of q4_star (cut by the pose there)."""
    uv0 = ortho_uv(np.eye(3))
    _control_update(sup, sim, ctx, 1, [1e-4, 1e-4])
    _control_update(sup, sim, ctx, 2, [1e-4, 1e-4])
    assert _phase(sup, ctx) is Phase.RESTORE_VIEW
    sup.GetInputPort("control_vector").FixValue(ctx, np.asarray(y_during, float))
    commands = []
    for _ in range(int(30 * seconds)):
        t = ctx.get_time()
        q4 = sup.state(ctx).move.position(max(0.0, t - lag_s))[3]
        commands.append(sup.GetOutputPort("joint_desired_state").Eval(ctx)[3])
        uv = uv0.copy()
        uv[:, 0] = 320.0 + (uv0[:, 0] - 320.0) * (1.0 + 0.5 * abs(q4 - q4_star))
        sup.GetInputPort("light_uv").FixValue(ctx, uv.ravel())
        if lost_within > 0.0:
            valid = np.ones(len(uv))
            valid[2] = float(abs(q4 - q4_star) >= lost_within)
            sup.GetInputPort("light_valid").FixValue(ctx, valid)
        _step(sim)
        if _phase(sup, ctx) is not Phase.RESTORE_VIEW:
            break
    return np.array(commands)


def test_probes_wait_for_the_arm_so_a_lagging_arm_finds_the_same_minimum():
    """An arm 0.1 s behind its command: each probe is measured after the hold, at rest."""
    q4_star = D(12.0)
    results = []
    for lag in (0.0, 0.1):
        sup, sim, ctx = _supervisor()
        _to_servo(sup, sim, ctx)
        _restore(sup, sim, ctx, q4_star, lag_s=lag)
        assert _phase(sup, ctx) is Phase.DONE, sup.state(ctx).reason
        results.append(sup.state(ctx).step8)
    for step8 in results:
        assert step8["q4"] == pytest.approx(q4_star, abs=D(0.1))
        assert step8["final_rms_px"] == pytest.approx(0.0, abs=0.5)
    assert results[0]["q4"] == pytest.approx(results[1]["q4"], abs=D(0.05))
    assert [len(r["rounds"]) for r in results] == [1, 1]  # C within tolerance after Step 8
    assert sup.state(ctx).reason == ""  # nothing to say


def test_c_out_of_tolerance_after_step8_runs_steps_4_to_8_again_up_to_the_rounds():
    """A camera whose columns are not along joint 4: Step 8's turn takes C off zero. The servo
    starts afresh (servo_enable low for a control period first), from the restored joint 4; with
    C still off after the last round the run ends there, each round recorded."""
    sup, sim, ctx = _supervisor(restore_rounds=2)
    _to_servo(sup, sim, ctx)
    q4_star = sup.p.q_home[3] + D(9.0)
    y_off = (3.0 * sup.p.restore_tolerance, 0.0)
    _restore(sup, sim, ctx, q4_star, y_during=y_off)
    s = sup.state(ctx)
    assert _phase(sup, ctx) is Phase.SERVO and len(s.rounds) == 1
    assert s.rounds[0]["residual_after"] == pytest.approx(3.0 * sup.p.restore_tolerance)
    assert s.rounds[0]["q4_turn_deg"] == pytest.approx(9.0, abs=0.1)
    enable = []
    # The servo judges C's mean over the frames at rest before an update: the value its first
    # update reads holds from the pause on (the arm does not move in between).
    sup.GetInputPort("control_vector").FixValue(ctx, [1e-4, 1e-4])  # C at rest where round 2 starts
    for _ in range(75):
        enable.append(sup.GetOutputPort("servo_enable").Eval(ctx)[0])
        _step(sim)
    # The pause: at least a whole control period (30 frames) with the controller disabled.
    assert 30 <= enable.index(1.0) <= 45 and enable[-1] == 1.0
    assert sup.state(ctx).q_servo0[3] == pytest.approx(q4_star, abs=D(0.1))  # from the restored joint 4
    _restore(sup, sim, ctx, q4_star, y_during=y_off)  # the new run's updates count from 1 again
    s = sup.state(ctx)
    assert _phase(sup, ctx) is Phase.DONE, s.reason
    assert [r["updates"] for r in s.rounds] == [2, 2]
    assert abs(s.rounds[1]["q4_turn_deg"]) < 0.1
    assert "C is not within tolerance at the end" in s.reason  # done, saying C is still off
    assert s.step8["rounds"] == [dict(r) for r in s.rounds]


def test_a_later_round_that_fails_ends_done_back_at_the_last_rounds_restored_view():
    """Round 2's servo loses the lights: the run keeps round 1's result (C converged, view
    restored), returning there, instead of failing a run whose first round succeeded."""
    sup, sim, ctx = _supervisor(restore_rounds=3)
    _to_servo(sup, sim, ctx)
    q4_star = sup.p.q_home[3] + D(9.0)
    _restore(sup, sim, ctx, q4_star, y_during=(3.0 * sup.p.restore_tolerance, 0.0))
    restored = np.array(sup.state(ctx).round_pose)
    for _ in range(75):
        _step(sim)
    assert sup.GetOutputPort("servo_enable").Eval(ctx)[0] == 1.0
    sup.GetInputPort("joint_offsets").FixValue(ctx, np.array([D(3.0), D(-2.0)]))  # round 2 moved
    sup.GetInputPort("controller_updates").FixValue(ctx, [1.0])
    _step(sim)
    sup.GetInputPort("controller_held").FixValue(ctx, [float(sup.p.max_undefined_updates)])
    for _ in range(30 * 5):
        _step(sim)
    s = sup.state(ctx)
    assert _phase(sup, ctx) is Phase.DONE, s.reason
    assert "round 2 of Steps 4-8 abandoned" in s.step8["last_round_abandoned"]
    assert "C is not within tolerance at the end" in s.reason  # done, and it says what holds
    assert np.allclose(s.move.q_to, restored)
    assert len(s.rounds) == 1


def test_minimum_past_joint_4_limit_fails_with_the_reason_and_never_commands_past_it():
    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    hi = puma.LIMITS_RAD[3, 1] - sup.p.limit_margin
    commands = _restore(sup, sim, ctx, q4_star=hi + D(15.0), seconds=60.0)
    assert _phase(sup, ctx) is Phase.FAILED
    assert "no minimum inside the joint-4 limits" in sup.state(ctx).reason
    assert commands.max() <= hi + 1e-9
    assert commands.max() == pytest.approx(hi)  # it looked all the way to the limit


def test_minimum_far_outside_the_old_sweep_is_found():
    """Joint 4's minimum 55 deg from where the servo converged: the old +/-40 deg sweep failed."""
    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    q4_star = sup.p.q_home[3] - D(55.0)
    commands = _restore(sup, sim, ctx, q4_star)
    assert _phase(sup, ctx) is Phase.DONE, sup.state(ctx).reason
    assert sup.state(ctx).step8["q4_restored"] == pytest.approx(q4_star, abs=D(0.1))
    assert np.max(np.abs(np.diff(commands))) * 30 <= sup.p.step8_fast_factor * sup.p.step8_speed * 1.9


def test_step8_compares_the_lights_tracked_where_it_starts():
    """A light of t0's view lost where the servo converged: Step 8 compares the other four."""
    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    valid = np.ones(5)
    valid[2] = 0.0
    sup.GetInputPort("light_valid").FixValue(ctx, valid)
    q4_star = sup.p.q_home[3] + D(9.0)
    _restore(sup, sim, ctx, q4_star)
    assert _phase(sup, ctx) is Phase.DONE, sup.state(ctx).reason
    assert sup.state(ctx).step8_lights == (True, True, False, True, True)
    assert sup.state(ctx).step8["q4_restored"] == pytest.approx(q4_star, abs=D(0.1))


def test_fewer_than_three_lights_at_every_probe_fail_with_the_reason():
    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    _control_update(sup, sim, ctx, 1, [1e-4, 1e-4])
    _control_update(sup, sim, ctx, 2, [1e-4, 1e-4])
    valid = np.ones(5)
    valid[[1, 2, 3]] = 0.0  # Procrustes (3 dof) needs three
    sup.GetInputPort("light_valid").FixValue(ctx, valid)
    for _ in range(30 * 5):
        _step(sim)
    assert _phase(sup, ctx) is Phase.FAILED
    assert "t0's lights are not all tracked" in sup.state(ctx).reason


def test_a_light_lost_near_the_minimum_leaves_step8_the_other_four():
    """start_light_cut_b: a light of the set is cut by the pose near the view to restore. The
    search goes on with the four it still sees, the probes so far compared again on them, and
    finds the minimum (it failed at the last pose where all five were tracked)."""
    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    q4_star = sup.p.q_home[3] + D(12.0)
    _restore(sup, sim, ctx, q4_star, lost_within=D(4.0))
    assert _phase(sup, ctx) is Phase.DONE, sup.state(ctx).reason
    assert sup.state(ctx).step8_lights == (True, True, False, True, True)
    assert sup.state(ctx).step8["q4_restored"] == pytest.approx(q4_star, abs=D(0.1))


def test_a_later_round_offers_the_controller_the_last_rounds_jacobian_for_its_first_update_only():
    """Round 2 starts from round 1's Jacobian (no probing: two control updates saved per round);
    once its controller has made its first update the offer is withdrawn (a flip to the other
    solution later in the round must probe afresh)."""
    sup, sim, ctx = _supervisor(restore_rounds=2)
    _to_servo(sup, sim, ctx)
    assert np.all(np.isnan(sup.GetOutputPort("initial_jacobian").Eval(ctx)))  # round 1: probe
    J = np.array([0.8, -0.1, 0.2, 1.1])
    sup.GetInputPort("controller_jacobian").FixValue(ctx, J)
    _restore(sup, sim, ctx, sup.p.q_home[3] + D(9.0), y_during=(3.0 * sup.p.restore_tolerance, 0.0))
    assert _phase(sup, ctx) is Phase.SERVO and len(sup.state(ctx).rounds) == 1
    assert np.allclose(sup.GetOutputPort("initial_jacobian").Eval(ctx), J)
    # The servo judges C's mean over the frames at rest before an update: the value its first
    # update reads holds from the pause on (the arm does not move in between).
    sup.GetInputPort("control_vector").FixValue(ctx, [1e-4, 1e-4])  # C at rest where round 2 starts
    for _ in range(75):  # the pause, then servo_enable rises: the controller reads the offer
        _step(sim)
    assert sup.GetOutputPort("servo_enable").Eval(ctx)[0] == 1.0
    assert np.allclose(sup.GetOutputPort("initial_jacobian").Eval(ctx), J)
    _control_update(sup, sim, ctx, 1, [1e-4, 1e-4])
    assert np.all(np.isnan(sup.GetOutputPort("initial_jacobian").Eval(ctx)))
    # On that Jacobian one update within tolerance ends the round (round 1 needed two in a row).
    assert _phase(sup, ctx) is Phase.RESTORE_VIEW


def test_the_supervisor_gives_the_evaluator_t0s_lights_and_tangent():
    sup, sim, ctx = _supervisor()
    assert sup.GetOutputPort("initial_view").Eval(ctx).uv is None  # before Step 3
    _to_servo(sup, sim, ctx)
    view = sup.GetOutputPort("initial_view").Eval(ctx)
    assert np.allclose(view.uv, ortho_uv(np.eye(3)))
    assert np.allclose(view.tangent, np.array([1.0, 0.5]) / np.hypot(1.0, 0.5))


def test_lights_dropped_for_a_frame_as_the_arm_stops_leave_step8_its_lights():
    """x02_small_lights (lights of 2.7 px): the tracker drops two lights for single frames as
    the arm comes to rest. Judged frame by frame, one such frame cut Step 8's set to the three
    lights it still showed, and a fourth light lost near the minimum then left too few: the
    search took that pose for the edge of lost lights and failed beside it. Judged on the
    probe's frames together, the blink changes nothing, and the light really lost near the
    minimum leaves the other four."""
    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    uv0 = ortho_uv(np.eye(3))
    q4_star = sup.p.q_home[3] + D(-8.7)
    _control_update(sup, sim, ctx, 1, [1e-4, 1e-4])
    _control_update(sup, sim, ctx, 2, [1e-4, 1e-4])
    assert _phase(sup, ctx) is Phase.RESTORE_VIEW
    was_moving = True
    for _ in range(30 * 40):
        s = sup.state(ctx)
        t = ctx.get_time()
        q4 = s.move.position(t)[3]
        uv = uv0.copy()
        uv[:, 0] = 320.0 + (uv0[:, 0] - 320.0) * (1.0 + 0.5 * abs(q4 - q4_star))
        valid = np.ones(len(uv))
        moving = not s.move.done(t)
        if was_moving and not moving:
            valid[[1, 2]] = 0.0  # the frame the arm stops in
        if abs(q4 - q4_star) < D(0.3):
            valid[4] = 0.0  # cut by the pose near the view to restore
        was_moving = moving
        sup.GetInputPort("light_uv").FixValue(ctx, uv.ravel())
        sup.GetInputPort("light_valid").FixValue(ctx, valid)
        _step(sim)
        if _phase(sup, ctx) is not Phase.RESTORE_VIEW:
            break
    s = sup.state(ctx)
    assert _phase(sup, ctx) is Phase.DONE, s.reason
    assert s.step8_lights == (True, True, True, True, False)
    assert s.step8["q4_restored"] == pytest.approx(q4_star, abs=D(0.1))
