"""A new user's soft joint servo, round 4: t0's view waits for the arm to settle. With kp 100,
kd 8 (damping ratio 0.4) the fixed 0.5 s of strategy.settle_s took t0's lights and contour while
the arm still swung after Step 2's sweep, and the run ended 2.08 deg off (Step 3's tangent 1.17
deg off the commanded pose's); waiting until the lag is 1 % of itself gave 0.34 deg."""

import numpy as np
import pytest

from tanview_drake.core import motion
from tanview_drake.sim.diagram import SETTLED_LAG, STEP8_SETTLED_LAG, supervisor_params
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.systems.reorientation_supervisor import SupervisorParams


def _worst_lag_after(kp: float, kd: float, t: float) -> float:
    """The largest error of the step response of q'' = kp (1 - q) - kd q' from rest, from time t
    on (the simulated response, not the bound's formula)."""
    h = 1e-4
    q = v = 0.0
    worst = 0.0
    for k in range(int((t + 5.0) / h)):
        v += h * (kp * (1.0 - q) - kd * v)
        q += h * v
        if k * h >= t:
            worst = max(worst, abs(1.0 - q))
    return worst


def test_the_default_servo_keeps_settle_s():
    s = load_scenario()
    assert motion.servo_settle_time(s.kp, s.kd, remaining=SETTLED_LAG) < s.strategy.settle_s
    assert supervisor_params(s).settle == pytest.approx(s.strategy.settle_s)


@pytest.mark.parametrize(("kp", "kd"), [(100.0, 8.0), (25.0, 10.0), (150.0, 15.0)])
def test_a_soft_servo_waits_until_its_lag_has_decayed(kp, kd):
    s = load_scenario(data=f"kp: {kp}\nkd: {kd}\n")
    settle = supervisor_params(s).settle
    assert settle >= s.strategy.settle_s
    assert _worst_lag_after(kp, kd, settle) <= SETTLED_LAG * 1.05
    assert np.isfinite(settle)


def test_step8_probes_wait_for_a_soft_servo_too():
    """Round 4's "noticed": Step 8's probes waited a fixed 0.3 s after each move (measured at the
    default kp 400, kd 40), which left kp 100, kd 8 most of its lag when a noisy view was probed."""
    assert supervisor_params(load_scenario()).step8_hold == SupervisorParams.step8_hold
    s = load_scenario(data="kp: 100.0\nkd: 8.0\n")
    hold = supervisor_params(s).step8_hold
    assert _worst_lag_after(s.kp, s.kd, SupervisorParams.step8_hold) > 10 * STEP8_SETTLED_LAG  # too short
    assert _worst_lag_after(s.kp, s.kd, hold) <= STEP8_SETTLED_LAG * 1.05


@pytest.mark.parametrize(
    ("text", "warned"),
    [
        ("", False),
        ("kp: 100.0\nkd: 20.0\n", False),  # 0.30 s to 20 %, within the 0.4 s at rest
        ("kp: 25.0\nkd: 10.0\n", True),  # 0.60 s: 0.209 deg in 16 updates
        ("kp: 25.0\nkd: 10.0\ncontroller: {period_s: 2.0}\n", False),  # 0.8 s at rest
        ("kp: 100.0\nkd: 20.0\nstrategy: {move_fraction: 0.8}\n", True),  # 0.2 s at rest
    ],
)
def test_a_servo_too_soft_for_the_controllers_period_is_warned_of(text, warned):
    """After a servo step's blend the next update comes (1 - move_fraction) x period_s later: a
    servo whose lag has not decayed to 20 % by then leaves no frame at rest, and every update reads
    C of a moving arm (kp 9, kd 6: 0.476 deg)."""
    from tanview_drake.sim.scenario_checks import scenario_warnings, servo_rest_warnings

    s = load_scenario(data=text) if text else load_scenario()
    lines = servo_rest_warnings(s)
    assert bool(lines) == warned
    if warned:
        (line,) = lines
        assert f"kp {s.kp:g}, kd {s.kd:g}" in line and "controller.period_s" in line
        assert line in scenario_warnings(s, 0.3)
