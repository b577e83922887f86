"""A new user's soft joint servo, round 4: t0's view waits for the arm to settle. With kp 100,
kd 8 (damping ratio 0.4) the fixed 0.5 s of strategy.settle_s took t0's lights and contour while
the arm still swung after Step 2's sweep, and the run ended 2.08 deg off (Step 3's tangent 1.17
deg off the commanded pose's); waiting until the lag is 1 % of itself gave 0.34 deg."""

import numpy as np
import pytest

from tanview_drake.core import motion
from tanview_drake.sim.diagram import SETTLED_LAG, supervisor_params
from tanview_drake.sim.scenario import load_scenario


def test_the_default_servo_keeps_settle_s():
    s = load_scenario()
    assert motion.servo_settle_time(s.kp, s.kd, remaining=SETTLED_LAG) < s.strategy.settle_s
    assert supervisor_params(s).settle == pytest.approx(s.strategy.settle_s)


@pytest.mark.parametrize(("kp", "kd"), [(100.0, 8.0), (25.0, 10.0), (150.0, 15.0)])
def test_a_soft_servo_waits_until_its_lag_has_decayed(kp, kd):
    s = load_scenario(data=f"kp: {kp}\nkd: {kd}\n")
    settle = supervisor_params(s).settle
    assert settle >= s.strategy.settle_s
    # The step response of q'' = kp (1 - q) - kd q' from rest: its error stays within the settled
    # share from `settle` on (checked on the simulated response, not on the bound's formula).
    h = 1e-4
    q = v = 0.0
    worst_after = 0.0
    for k in range(int((settle + 5.0) / h)):
        v += h * (kp * (1.0 - q) - kd * v)
        q += h * v
        if k * h >= settle:
            worst_after = max(worst_after, abs(1.0 - q))
    assert worst_after <= SETTLED_LAG * 1.05
    assert np.isfinite(settle)
