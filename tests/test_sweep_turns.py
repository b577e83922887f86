"""Step 2a in the ReorientationSupervisor (FixValue, no station): an outward leg of the joint-4
sweep turns back where a light tracked at its start is lost or two lights close in on each
other, and the sweep still ends at t0's pose with the estimator recording throughout."""

import numpy as np
import pytest
from test_strategy_systems import Q_HOME, _phase, _supervisor, ortho_uv

from tanview_drake.systems.phases import Phase

D = np.deg2rad
A = 20.0  # SupervisorParams.sweep_amplitude, deg


def _sweep(sup, sim, ctx, lights, seconds=5.0):
    """Step the supervisor through its sweep with `lights(q4 - q0) -> (uv, valid)` seen by an arm
    that follows the command; returns the joint-4 commands (deg from q0) and the phases."""
    q4, phases = [], []
    for k in range(int(30 * seconds)):
        d4 = np.degrees(sup.GetOutputPort("joint_desired_state").Eval(ctx)[3] - Q_HOME[3])
        q4.append(d4)
        uv, valid = lights(d4)
        sup.GetInputPort("light_uv").FixValue(ctx, uv.ravel())
        sup.GetInputPort("light_valid").FixValue(ctx, valid.astype(float))
        sim.AdvanceTo(k / 30.0)
        if not phases or phases[-1] is not _phase(sup, ctx):
            phases.append(_phase(sup, ctx))
    return np.array(q4), phases


def test_the_sweep_turns_back_where_a_light_tracked_at_its_start_is_lost():
    """Light 2 is hidden beyond +8 deg and light 4 (hidden at the start) shows beyond -5 deg and
    is lost again beyond -12: only the first turns the sweep back; the other side goes on to
    the whole amplitude, and the arm ends at t0's pose."""
    sup, sim, ctx = _supervisor()

    def lights(d4):
        valid = np.ones(5, bool)
        valid[2] = d4 <= 8.0
        valid[4] = -12.0 <= d4 <= -5.0
        return ortho_uv(np.eye(3)), valid

    q4, phases = _sweep(sup, sim, ctx, lights)
    assert phases[:2] == [Phase.SWEEP, Phase.SETTLE]
    # Turned within three frames' motion of the loss (1.6 deg each): lost for two frames in a row
    # (sweep_lost_frames), the second seen a frame late.
    assert 8.0 < q4.max() < 13.0
    assert q4.min() == pytest.approx(-A, abs=0.1)
    assert q4[-1] == pytest.approx(0.0, abs=1e-9)
    assert np.max(np.abs(np.diff(q4))) < 3.0
    (tag, deg), *rest = sup.state(ctx).sweep_turns
    assert tag == "sweep+" and 8.0 < deg < 13.0 and not rest


def test_a_light_lost_on_one_side_coming_back_does_not_stop_the_other_side():
    """Lost beyond +8 deg, light 2 is still lost for a while after the sweep has passed t0's pose
    on its way to the other side (the arm lags): the minus leg watches only the lights it has
    seen since it passed t0, and turns back where one of those is lost (light 0, beyond -15)."""
    sup, sim, ctx = _supervisor()

    def lights(d4):
        valid = np.ones(5, bool)
        valid[2] = -1.0 <= d4 <= 8.0  # back only 1 deg past t0, lost again beyond -1 deg
        valid[0] = d4 >= -15.0
        return ortho_uv(np.eye(3)), valid

    q4, _ = _sweep(sup, sim, ctx, lights)
    turns = sup.state(ctx).sweep_turns
    assert [t for t, _ in turns] == ["sweep+", "sweep-"]
    # Light 2's loss at -1 deg turned it back: it was seen since the leg passed t0.
    assert -6.0 < turns[1][1] < -1.0 and -6.0 < q4.min() < -1.0


def test_the_sweep_turns_back_before_two_lights_merge():
    """Lights 0 and 1 close in on each other as joint 4 turns up (lights 9 px in radius): the
    leg turns back while they will still be three radii apart when the turn takes effect,
    before their blobs touch (two radii)."""
    sup, sim, ctx = _supervisor()
    sup.GetInputPort("light_radius_px").FixValue(ctx, [9.0])
    # Lights far apart but for 0 and 1 (light 1 closes in on light 0 only).
    uv0 = np.array([[100.0, 100.0], [160.0, 100.0], [500.0, 100.0], [100.0, 400.0], [500.0, 400.0]])
    way = np.array([1.0, 0.0])

    def gap(d4):  # 60 px at t0, closing by 3 px per degree of joint 4 up
        return 60.0 - 3.0 * max(d4, 0.0)

    def lights(d4):
        uv = uv0.copy()
        uv[1] = uv0[0] + gap(d4) * way
        return uv, np.ones(5, bool)

    q4, _ = _sweep(sup, sim, ctx, lights)
    # Judged two frames ahead at their closing speed (about 5 px a frame here).
    assert 2 * 9.0 < gap(q4.max()) < 3 * 9.0 + 2 * 5.0
    assert q4.min() == pytest.approx(-A, abs=0.1)


def test_without_the_light_radius_only_a_loss_turns_the_sweep_back():
    sup, sim, ctx = _supervisor()
    uv0 = ortho_uv(np.eye(3))

    def lights(d4):
        uv = uv0.copy()
        uv[1] = uv0[0] + (uv0[1] - uv0[0]) * 0.1  # close together throughout
        return uv, np.ones(5, bool)

    q4, _ = _sweep(sup, sim, ctx, lights)
    assert q4.max() == pytest.approx(A, abs=0.1) and q4.min() == pytest.approx(-A, abs=0.1)
    assert sup.state(ctx).sweep_turns == ()


def test_a_light_blinking_out_for_one_frame_does_not_turn_the_sweep():
    """A light at the cut test's threshold drops out for single frames: every tenth frame here."""
    sup, sim, ctx = _supervisor()
    frame = [0]

    def lights(d4):
        frame[0] += 1
        valid = np.ones(5, bool)
        valid[3] = frame[0] % 10 != 0
        return ortho_uv(np.eye(3)), valid

    q4, _ = _sweep(sup, sim, ctx, lights)
    assert q4.max() == pytest.approx(A, abs=0.1) and q4.min() == pytest.approx(-A, abs=0.1)
    assert sup.state(ctx).sweep_turns == ()


def test_a_light_lost_next_to_another_turns_the_sweep_at_once():
    """Lost for a single frame, but within four radii of a tracked light: merging, not blinking."""
    sup, sim, ctx = _supervisor()
    sup.GetInputPort("light_radius_px").FixValue(ctx, [9.0])
    uv0 = ortho_uv(np.eye(3))
    uv0[1] = uv0[0] + np.array([30.0, 0.0])  # 3.3 radii apart, and staying so

    def lights(d4):
        valid = np.ones(5, bool)
        valid[1] = not (6.0 <= d4 <= 6.5 + 2.0) or d4 > 7.5
        return uv0, valid

    q4, _ = _sweep(sup, sim, ctx, lights)
    (tag, deg), *_ = sup.state(ctx).sweep_turns
    assert tag == "sweep+" and 6.0 < deg < 9.5
