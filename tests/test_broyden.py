"""Tests of the Broyden servo on synthetic smooth 2-D maps with a root."""

import dataclasses

import numpy as np
import pytest

from tanview_drake.core.broyden import BroydenParams, BroydenServo, BroydenState, broyden_step, broyden_update
from tanview_drake.sim.scenario import ControllerParams
from tanview_drake.systems.adaptive_controller import AdaptiveController

A_LIN = np.array([[1.2, 0.4], [-0.3, 0.9]])
Q_ROOT = np.deg2rad([12.0, -9.0])


def f_mild(q):
    """y = A q + 0.1 sin(q) - b with its root at Q_ROOT."""

    def g(x):
        return A_LIN @ x + 0.1 * np.sin(x)

    return g(q) - g(Q_ROOT)


def f_rot(q):
    """Rotation-like coupling: the error vector turned by an angle that depends on q."""
    e = np.sin(q - Q_ROOT)
    a = 0.8 + 0.5 * q[0]
    Rm = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return Rm @ (np.array([1.0, 0.6]) * e) + 0.2 * np.array([e[0] * e[1], e[1] ** 2])


def run(servo, f, n_calls, noise=0.0, rng=None):
    qs, ys = [servo.q], []
    for _ in range(n_calls):
        y = f(servo.q)
        if noise:
            y = y + noise * rng.normal(size=2)
        ys.append(y)
        qs.append(servo.update(y))
    return np.array(qs), np.array(ys)


@pytest.mark.parametrize("f", [f_mild, f_rot])
def test_converges_from_no_jacobian(f):
    servo = BroydenServo()
    assert np.all(np.isnan(servo.jacobian)) and servo.phase == "probe"
    assert np.isnan(servo.condition_number)
    qs, ys = run(servo, f, 3 + 15)
    assert servo.phase == "servo"
    assert np.linalg.norm(f(servo.q)) < 1e-6
    np.testing.assert_allclose(servo.q, Q_ROOT, atol=1e-5)
    assert np.all(np.linalg.norm(np.diff(qs, axis=0), axis=1) <= servo.max_step + 1e-15)
    assert servo.n_updates >= 1
    d = servo.state_dict()
    assert d["phase"] == "servo" and len(d["jacobian"]) == 2 and d["n_calls"] == 18


def test_probe_sequence_and_initial_jacobian():
    servo = BroydenServo(probe_step=0.01)
    p = 0.01

    def y(q):
        return A_LIN @ q - np.array([0.5, 0.2])

    np.testing.assert_allclose(servo.update(y(servo.q)), [p, 0])
    np.testing.assert_allclose(servo.update(y(servo.q)), [p, p])
    servo.update(y(servo.q))
    np.testing.assert_allclose(servo.jacobian, A_LIN, atol=1e-12)
    assert servo.phase == "servo"


def test_far_start_steps_clipped():
    servo = BroydenServo(max_step=np.deg2rad(3))

    def far(q):
        return f_mild(q - np.deg2rad([40.0, 30.0]))

    qs, _ = run(servo, far, 30)
    steps = np.linalg.norm(np.diff(qs, axis=0), axis=1)
    assert np.all(steps <= servo.max_step + 1e-15)
    assert steps.max() == pytest.approx(servo.max_step)
    assert np.linalg.norm(far(servo.q)) < 1e-6


def test_tiny_steps_do_not_update_jacobian():
    servo = BroydenServo()
    p = servo.probe_step
    b = A_LIN @ np.array([p, p]) + 1e-6  # root within a hair of the probe end point

    def y(q):
        return A_LIN @ q - b

    for _ in range(3):
        servo.update(y(servo.q))
    J0 = servo.jacobian
    assert np.linalg.norm(servo.last_step) < servo.min_update_step
    servo.update(y(servo.q) + np.array([1e-4, -2e-4]))  # noise that would corrupt J
    np.testing.assert_array_equal(servo.jacobian, J0)
    assert servo.n_updates == 0 and servo.n_skipped_small == 1


def test_ill_conditioned_update_rejected():
    servo = BroydenServo(max_condition=1e3)

    def y(q):
        return q - np.deg2rad([5.0, 5.0])

    for _ in range(3):
        y_last = y(servo.q)
        servo.update(y_last)
    J0 = servo.jacobian
    np.testing.assert_allclose(J0, np.eye(2), atol=1e-12)
    assert np.linalg.norm(servo.last_step) > servo.min_update_step
    # y did not change although the joints moved: the secant would make J singular.
    dq = servo.last_step
    assert np.linalg.cond(broyden_update(J0, dq, np.zeros(2))) > 1e3
    servo.update(y_last)
    np.testing.assert_array_equal(servo.jacobian, J0)
    assert servo.n_rejected == 1 and servo.n_updates == 0


def test_nan_holds_then_backtracks_to_the_last_measured_command():
    """Issue 14 fault 3: an undefined y is waited out for hold_periods; then the servo returns to
    the command where y was last measured and takes half the blocked step from there, with no
    Broyden update from the undefined data."""
    servo = BroydenServo(hold_periods=3)
    run(servo, f_mild, 5)
    q_measured = servo.q.copy()  # run() measured here; the next update moves on
    q_moved = servo.update(f_mild(q_measured))
    assert np.linalg.norm(q_moved - q_measured) > 0
    J0, n0 = servo.jacobian, servo.n_updates
    for _ in range(3):  # an occluder passing: the arm stays put
        np.testing.assert_array_equal(servo.update([np.nan, 0.0]), q_moved)
    np.testing.assert_array_equal(servo.update([np.nan, 0.0]), q_measured)  # backtrack
    np.testing.assert_array_equal(servo.jacobian, J0)
    assert servo.n_updates == n0 and servo.n_held == 4
    # Measured again there: half the blocked step, the Jacobian still untouched.
    q_trial = servo.update(f_mild(q_measured))
    np.testing.assert_allclose(q_trial, q_measured + 0.5 * (q_moved - q_measured))
    np.testing.assert_array_equal(servo.jacobian, J0)
    run(servo, f_mild, 15)
    assert np.linalg.norm(f_mild(servo.q)) < 1e-6 and not servo.gave_up
    # NaN before the first measurement: nothing to return to, it holds; probing resumes.
    s2 = BroydenServo()
    for _ in range(6):
        np.testing.assert_array_equal(s2.update([np.nan, np.nan]), [0, 0])
    assert s2.phase == "probe"
    run(s2, f_mild, 3 + 15)
    assert np.linalg.norm(f_mild(s2.q)) < 1e-6


def test_an_occluder_that_passes_costs_no_move():
    servo = BroydenServo(hold_periods=3)
    run(servo, f_mild, 6)
    q = servo.q.copy()
    for _ in range(3):
        np.testing.assert_array_equal(servo.update([np.nan, np.nan]), q)
    run(servo, f_mild, 15)  # the lights are back, at the pose the servo stepped to
    assert np.linalg.norm(f_mild(servo.q)) < 1e-6 and servo.n_held == 3


def _hidden_patch(center_deg, radius_deg):
    """f_mild, undefined (NaN) within a disc of joint space: lights merged or hidden there."""
    c, r = np.deg2rad(center_deg), np.deg2rad(radius_deg)

    def f(q):
        return np.full(2, np.nan) if np.linalg.norm(q - c) < r else f_mild(q)

    return f


def test_backtracking_goes_round_a_patch_where_the_lights_are_hidden():
    """A patch of joint space with y undefined on the servo's own path to the root (where the
    unmodified servo steps into it and, without backtracking, would hold there for ever): the
    servo goes round it and converges, and no undefined y ever reaches the Jacobian."""
    plain = BroydenServo(hold_periods=3)
    qs, _ = run(plain, f_mild, 3 + 3)
    # The patch is centred where the servo's first Newton step lands (cut to max_step: half way).
    assert np.linalg.norm(f_mild(qs[3])) > 0.05
    f = _hidden_patch(np.degrees(qs[3]), 1.5)
    servo = BroydenServo(hold_periods=3)
    qs, ys = run(servo, f, 60)
    assert np.isnan(ys).any(), "the servo never met the patch: the test tests nothing"
    assert np.linalg.norm(f_mild(servo.q)) < 1e-6 and not servo.gave_up
    assert np.all(np.isfinite(servo.jacobian))


def test_retries_spent_the_servo_holds_at_the_last_measured_command_and_says_so():
    servo = BroydenServo(hold_periods=2, max_retries=3)
    run(servo, f_mild, 3)  # probed: the next step is the first Newton step, a long one
    q_ok = servo.q.copy()
    y = f_mild(q_ok)
    trials = []
    for _ in range(40):  # y is defined at q_ok only
        q = servo.update(y if np.array_equal(servo.q, q_ok) else [np.nan, np.nan])
        if not np.array_equal(q, q_ok) and (not trials or not np.array_equal(q, trials[-1])):
            trials.append(q.copy())
    assert servo.gave_up and "undefined after every one of 3" in servo.warning
    np.testing.assert_array_equal(servo.q, q_ok)
    assert len(trials) == 1 + 3  # the blocked Newton step and three retries, all different
    steps = [t - q_ok for t in trials]
    np.testing.assert_allclose(np.linalg.norm(steps[1:], axis=1), 0.5 * np.linalg.norm(steps[0]))
    cosines = [a @ steps[0] / np.linalg.norm(a) / np.linalg.norm(steps[0]) for a in steps[1:]]
    np.testing.assert_allclose(cosines, [1.0, np.cos(np.pi / 4), np.cos(np.pi / 4)])

    def cross(a, b):
        return a[0] * b[1] - a[1] * b[0]

    assert cross(steps[0], steps[2]) * cross(steps[0], steps[3]) < 0  # one to each side


def test_a_probe_that_meets_nan_probes_the_other_way():
    """A probe move into a patch: back to where the probe started and probe the other way; the
    finite difference (a linear map: exact) is that of the reversed move."""
    A = np.array([[1.0, 0.3], [-0.2, 0.8]])

    def f(q):
        return np.full(2, np.nan) if q[0] > 1e-9 else A @ q - [0.1, 0.1]

    servo = BroydenServo(hold_periods=1)
    q = servo.update(f(servo.q))  # probe joint a, +probe_step: into the patch
    assert q[0] > 0
    for _ in range(2):
        q = servo.update(f(q))
    np.testing.assert_array_equal(q, [0, 0])  # back
    q = servo.update(f(q))
    assert q[0] == pytest.approx(-servo.probe_step)
    for _ in range(2):
        q = servo.update(f(q))
    assert servo.phase == "servo"
    np.testing.assert_allclose(servo.jacobian, A, atol=1e-12)


def test_ill_conditioned_probe_retries_larger():
    servo = BroydenServo(probe_step=np.deg2rad(0.5), max_condition=1e3)
    # Joint b has no effect until it has moved more than 1 deg: a small probe sees a flat map.
    dead = np.deg2rad(1.0)

    def y(q):
        return np.array([q[0] - 0.1, np.sign(q[1]) * max(abs(q[1]) - dead, 0.0) + 0.05 * q[0]])

    for _ in range(3):
        servo.update(y(servo.q))
    assert servo.phase == "probe"  # first round rejected, retrying with a larger step
    for _ in range(4):
        servo.update(y(servo.q))
    assert servo.phase == "servo" and servo.condition_number < 1e3
    assert servo.warning == ""


def test_broyden_update_secant():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(2, 2))
    dq, dy = rng.normal(size=2), rng.normal(size=2)
    Jn = broyden_update(J, dq, dy)
    np.testing.assert_allclose(Jn @ dq, dy, atol=1e-12)
    # The change is rank one and orthogonal to directions perpendicular to dq.
    perp = np.array([-dq[1], dq[0]])
    np.testing.assert_allclose(Jn @ perp, J @ perp, atol=1e-12)
    np.testing.assert_array_equal(broyden_update(J, np.zeros(2), dy), J)


def test_broyden_step_is_pure_and_drives_the_servo():
    """The servo is `broyden_step` over a frozen state: the old state is never changed, the new
    one cannot be changed in place, and a servo object is only that function with its state."""
    params = BroydenParams()
    state = BroydenState.initial(params)
    servo = BroydenServo()
    history = [state]
    for _ in range(3 + 10):
        y = f_mild(state.q)
        before = (state.q.copy(), state.J.copy(), state.n_calls)
        state, q = broyden_step(state, y, params)
        np.testing.assert_array_equal(q, servo.update(y))
        # The previous state is untouched (a context holding it still reads the same values).
        np.testing.assert_array_equal(history[-1].q, before[0])
        np.testing.assert_array_equal(history[-1].J, before[1])
        assert history[-1].n_calls == before[2]
        history.append(state)
    assert state.phase == "servo" and np.linalg.norm(f_mild(state.q)) < 1e-6
    with pytest.raises(ValueError):
        state.J[0, 0] = 1.0  # read-only arrays
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.phase = "probe"  # type: ignore[misc]
    q = state.q.copy()
    broyden_step(state, [np.nan, np.nan], params)[1][0] = 99.0  # the command is the caller's copy
    np.testing.assert_array_equal(state.q, q)


def test_one_default_for_the_servo_settings():
    """The scenario, the controller system and the servo agree on every default (they all take
    it from core/broyden.py): 0.02 deg for the smallest move that updates J."""
    c = ControllerParams()
    servo = BroydenServo()
    ctrl = AdaptiveController()
    assert servo.min_update_step == pytest.approx(np.deg2rad(0.02))
    for deg, rad in (
        (c.min_update_deg, servo.min_update_step),
        (c.probe_deg, servo.probe_step),
        (c.max_step_deg, servo.max_step),
    ):
        assert np.deg2rad(deg) == pytest.approx(rad)
    assert c.max_condition == servo.max_condition
    assert ctrl.params == servo.params


def test_a_repeat_measurement_that_does_not_repeat_stops_the_servo():
    """Back at the last measured command, y must repeat (up to noise): if it changed by as much as
    a step would change it, the lights' identities changed while they were lost, and servoing on
    that y would drive to a false zero. Image noise alone does not stop it."""
    from tanview_drake.core.broyden import GAVE_UP_NOT_REPEATED

    rng = np.random.default_rng(1)
    for jump, stops in ((1e-4, False), (0.3, True)):
        servo = BroydenServo(hold_periods=1)
        run(servo, f_mild, 3)
        q_measured = servo.q.copy()
        q_moved = servo.update(f_mild(q_measured))
        servo.update([np.nan, np.nan])
        np.testing.assert_array_equal(servo.update([np.nan, np.nan]), q_measured)
        y_back = f_mild(q_measured) + jump * rng.normal(size=2) / np.sqrt(2)
        q = servo.update(y_back)
        if stops:
            assert servo.gave_up == GAVE_UP_NOT_REPEATED and "identities" in servo.warning
            np.testing.assert_array_equal(q, q_measured)
            np.testing.assert_array_equal(servo.update(f_mild(q)), q_measured)  # and stays
        else:
            assert not servo.gave_up
            np.testing.assert_allclose(q, q_measured + 0.5 * (q_moved - q_measured))


def test_lights_lost_where_they_were_seen_end_the_backtracking():
    """Undefined at the step's pose and still undefined back where y was last defined: not the
    pose's doing. The servo waits there as long as it waited at the step, then gives up."""
    from tanview_drake.core.broyden import GAVE_UP_LOST

    servo = BroydenServo(hold_periods=2)
    run(servo, f_mild, 3)
    q_measured = servo.q.copy()
    servo.update(f_mild(q_measured))
    for blind in range(1, 2 * 2 + 1):
        q = servo.update([np.nan, np.nan])
        assert not servo.gave_up, blind
    np.testing.assert_array_equal(q, q_measured)  # returned, and waited there
    np.testing.assert_array_equal(servo.update([np.nan, np.nan]), q_measured)
    assert servo.gave_up == GAVE_UP_LOST and "not to the pose" in servo.warning
