"""Convergence judged on the control vector's mean over the frames at rest, against that mean's
own noise floor (ReorientationSupervisor, FixValue, no station; issue 10): where one frame's y
moves by more than `tolerance` at a still pose (noise_5_res_320x240 under GL: a light of 4.5 px
flagged in some frames and not others), the servo converges when the mean is within
`noise_sigmas` of its standard error, and not while the mean is off zero by more than that;
its last step is the Newton step of the mean, and Step 8's end-of-round test reads the mean too."""

import numpy as np
import pytest
from test_strategy_systems import _control_update, _phase, _step, _supervisor, _to_servo

from tanview_drake.systems.phases import Phase


def _at_rest(sup, sim, ctx, ys, seconds=1.0):
    """The frames of one control period, the control vector cycling through `ys` (the arm moves
    for the blend's share of it, then stands)."""
    for k in range(int(round(30 * seconds)) - 1):
        sup.GetInputPort("control_vector").FixValue(ctx, np.asarray(ys[k % len(ys)], float))
        _step(sim)


def _servo(ys_per_update, jacobian=None):
    """A servo run whose control vector at rest cycles through ys_per_update[k] after update k."""
    sup, sim, ctx = _supervisor()
    if jacobian is not None:
        sup.GetInputPort("controller_jacobian").FixValue(ctx, np.asarray(jacobian, float).ravel())
    _to_servo(sup, sim, ctx)
    offsets = np.zeros(2)
    for n, ys in enumerate(ys_per_update, start=1):
        _control_update(sup, sim, ctx, n, ys[-1], offsets)
        if _phase(sup, ctx) is not Phase.SERVO:
            break
        offsets = offsets + 1e-3
        _at_rest(sup, sim, ctx, ys)
    return sup, sim, ctx


def test_a_noisy_zero_converges_on_its_mean():
    """Single frames at +-3 tolerances (never within tolerance), their mean at zero."""
    tol = 2e-3
    noisy = [(0.0, 3 * tol), (0.0, -3 * tol)]
    sup, sim, ctx = _servo([[(0.3, 0.3)]] + [noisy] * 3)
    assert _phase(sup, ctx) is Phase.RESTORE_VIEW, sup.state(ctx).reason


def test_a_mean_off_zero_beyond_its_noise_does_not_converge():
    """The same spread about a mean of 4 tolerances: many standard errors from zero."""
    tol = 2e-3
    off = [(0.0, 4 * tol + 0.5 * tol), (0.0, 4 * tol - 0.5 * tol)]
    sup, sim, ctx = _servo([[(0.3, 0.3)]] + [off] * 3)
    assert _phase(sup, ctx) is Phase.SERVO
    assert sup.state(ctx).ok_count == 0


def test_without_noise_the_tolerance_stands():
    """Still frames (no spread) 1.5 tolerances off zero: not converged, as before the mean."""
    tol = 2e-3
    sup, sim, ctx = _servo([[(0.3, 0.3)]] + [[(0.0, 1.5 * tol)]] * 3)
    assert _phase(sup, ctx) is Phase.SERVO


def test_the_controller_reads_the_mean_of_the_frames_at_rest():
    """`control_vector_at_rest`: this frame's y while the arm moves or settles, then the mean of
    the frames at rest so far (the controller's Newton step and Broyden secant are the pose's)."""
    tol = 2e-3
    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    _control_update(sup, sim, ctx, 1, [0.3, 0.3], (0.01, 0.01))
    out = sup.GetOutputPort("control_vector_at_rest")
    seen, ys = [], [(tol, 3 * tol), (tol, -3 * tol), (tol, 0.0)]
    for k in range(28):
        sup.GetInputPort("control_vector").FixValue(ctx, np.asarray(ys[k % 3], float))
        seen.append(out.Eval(ctx).copy())
        _step(sim)
    frames = [np.asarray(ys[k % 3], float) for k in range(len(seen))]
    own = [k for k in range(len(seen)) if not np.allclose(seen[k], frames[k])]
    # The blend (0.6 s) and its settling (0.15 s): one frame's value; from then on the running
    # mean of the frames at rest, this one included.
    rest = own[0] - 1
    assert 21 <= rest <= 24 and own == list(range(rest + 1, len(seen)))
    for k in range(rest, len(seen)):
        assert seen[k] == pytest.approx(np.mean(frames[rest : k + 1], axis=0))
    sup.GetInputPort("control_vector").FixValue(ctx, [np.nan, np.nan])
    assert np.all(np.isnan(out.Eval(ctx)))  # no measurement is still none


def _restore_noisy(sup, sim, ctx, ys, seconds=40.0):
    """Step 8 on lights that deform with joint 4's distance from 5 deg off the start (as
    test_step8_supervisor's), the control vector cycling through `ys` frame by frame."""
    from test_strategy_systems import ortho_uv

    uv0 = ortho_uv(np.eye(3))
    q4_star = sup.p.q_home[3] + np.deg2rad(5.0)
    for k in range(int(30 * seconds)):
        q4 = sup.state(ctx).move.position(ctx.get_time())[3]
        uv = uv0.copy()
        uv[:, 0] = 320.0 + (uv0[:, 0] - 320.0) * (1.0 + 0.5 * abs(q4 - q4_star))
        sup.GetInputPort("light_uv").FixValue(ctx, uv.ravel())
        sup.GetInputPort("control_vector").FixValue(ctx, np.asarray(ys[k % len(ys)], float))
        _step(sim)
        if _phase(sup, ctx) is not Phase.RESTORE_VIEW:
            break


@pytest.mark.parametrize("spread, rounds", [(3.0, 1), (0.0, 2)])
def test_the_round_ends_within_the_noise_of_c_at_the_restored_view(spread, rounds):
    """After Step 8, C one frame 3 tolerances off zero: within its noise when the servo's frames at
    rest spread by as much (the run ends, one round), another round when they were still."""
    tol = 2e-3
    at_rest = [(0.0, spread * tol), (0.0, -spread * tol)]
    sup, sim, ctx = _servo([[(0.3, 0.3)]] + [at_rest] * 3)
    assert _phase(sup, ctx) is Phase.RESTORE_VIEW
    _restore_noisy(sup, sim, ctx, [(0.0, 3 * tol)])
    s = sup.state(ctx)
    assert len(s.rounds) == 1
    assert (_phase(sup, ctx) is Phase.DONE) == (rounds == 1), s.reason


def test_the_rest_frames_wait_for_the_joint_servo_to_settle():
    """The servo's rest frames start when the arm's own joint servo has settled: 0.15 s at the
    default gains, longer for a softer servo, as its step response says."""
    from tanview_drake.core.motion import servo_settle_time
    from tanview_drake.sim.diagram import supervisor_params
    from tanview_drake.sim.scenario import load_scenario, with_overrides

    assert abs(servo_settle_time(400.0, 40.0) - 0.15) < 0.002
    soft = servo_settle_time(100.0, 20.0)
    assert abs(soft - 2 * servo_settle_time(400.0, 40.0)) < 1e-9
    # the lag left then, critically damped: (1 + w t) exp(-w t) = 0.2
    w = 10.0
    assert abs((1 + w * soft) * np.exp(-w * soft) - 0.2) < 1e-6
    assert supervisor_params(with_overrides(load_scenario(), kp=100.0, kd=20.0)).rest_settle == soft
