"""The servo's converged step (ReorientationSupervisor, FixValue, no station): the Newton step
commanded from the update that converges is taken when it is smaller than the step before it (a
converging iteration's steps shrink) and refused when several times larger, Step 8 then starting where y was
measured within tolerance (body_noise5, issue 10: a Jacobian gone wrong on noise-sized moves
commanded 0.75 deg from |y| = 0.0016 and the run ended 0.63 deg off T_p(S))."""

import numpy as np
import pytest
from test_strategy_systems import _control_update, _phase, _supervisor, _to_servo

from tanview_drake.systems.phases import Phase


def converge(last_offsets):
    """A servo run: one step out of tolerance, then two updates within it (the second converges)
    whose controller commands the offsets `last_offsets`. Returns the supervisor's state and the
    offsets commanded before the last update."""
    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    tol = sup.p.tolerance
    before = np.array([0.012, 0.011])
    _control_update(sup, sim, ctx, 1, [20 * tol, 20 * tol], (0.010, 0.010))
    _control_update(sup, sim, ctx, 2, [0.05 * tol, 0.05 * tol], before)
    _control_update(sup, sim, ctx, 3, [0.05 * tol, 0.05 * tol], last_offsets)
    assert _phase(sup, ctx) is Phase.RESTORE_VIEW
    return sup.state(ctx), before


def test_a_shrinking_converged_step_is_taken():
    s, before = converge((0.0125, 0.0105))  # 0.0007 rad after a 0.0022 rad step
    assert s.move.q_to[4:6] - s.q_servo0[4:6] == pytest.approx([0.0125, 0.0105])
    assert not s.jacobian_suspect


def test_a_converged_step_within_noises_growth_is_taken():
    """Near the goal successive steps are noise: one up to `converged_step_growth` times the one
    before it is taken (0.0022 rad, then three times that)."""
    s, before = converge(np.array([0.012, 0.011]) + (0.006, -0.0035))
    assert s.move.q_to[4:6] - s.q_servo0[4:6] == pytest.approx(before + (0.006, -0.0035))
    assert not s.jacobian_suspect


@pytest.mark.parametrize("jump", [(0.01, -0.02), (-0.0095, 0.0)])
def test_a_growing_converged_step_is_refused(jump):
    s, before = converge(np.array([0.012, 0.011]) + jump)
    assert s.move.q_to[4:6] - s.q_servo0[4:6] == pytest.approx(before)
    assert s.jacobian_suspect


def test_the_round_records_the_refusal():
    """The round's record says its last step was refused (summary.json step8.rounds[])."""
    from test_step8_supervisor import _restore

    for jump, refused in (((0.01, -0.02), True), ((0.0005, -0.0005), False)):
        sup, sim, ctx = _supervisor()
        _to_servo(sup, sim, ctx)
        tol = sup.p.tolerance
        _control_update(sup, sim, ctx, 1, [20 * tol, 20 * tol], (0.010, 0.010))
        _control_update(sup, sim, ctx, 2, [0.05 * tol, 0.05 * tol], (0.012, 0.011))
        _control_update(sup, sim, ctx, 3, [0.05 * tol, 0.05 * tol], np.array([0.012, 0.011]) + jump)
        _restore(sup, sim, ctx, sup.p.q_home[3] + np.deg2rad(5.0), y_during=(0.05 * tol, 0.0))
        s = sup.state(ctx)
        assert _phase(sup, ctx) is Phase.DONE, s.reason
        assert [r["last_step_refused"] for r in s.rounds] == [refused]
