"""Identities through occlusion and reflections (issue 10 item 1, issue 14 faults 3 and 4): the
LightTracker on synthetic frames of five lights seen by a moving affine camera, the image faults,
the estimator's rejection of measurements the affine fit does not explain, and the controller's
hold while the control vector is undefined."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from test_light_tracker import H, W, render_discs, step

from tanview_drake.core import affine
from tanview_drake.systems.adaptive_controller import AdaptiveController
from tanview_drake.systems.affine_estimator import affine_inliers
from tanview_drake.systems.image_faults import add_reflections, occlude_light
from tanview_drake.systems.light_tracker import LIGHT_LOST, LIGHT_PREDICTED, LIGHT_VALID, LightTracker
from tanview_drake.systems.port_types import AffineFrameValue
from tanview_drake.vision.detection import detect_blobs

R_PX = 6.0  # the discs' radius
# Affine coordinates of five non-coplanar lights (pixel units, centred).
A = np.array([[-60.0, -40.0, 10.0], [55.0, -35.0, -20.0], [0.0, 10.0, 45.0], [-45.0, 50.0, -25.0], [50.0, 30.0, 0.0]])
A -= A.mean(axis=0)


def camera(t: float) -> tuple[np.ndarray, np.ndarray]:
    """Π(t), o(t) of a camera turning slowly about the vertical and drifting right."""
    a = 0.4 * t
    Pi = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0]])
    return Pi, np.array([320.0 + 20.0 * t, 240.0])


def truth(t: float) -> np.ndarray:
    Pi, o = camera(t)
    return A @ Pi.T + o


def tracker_with_frame():
    """A tracker initialised on the frame at t = 0, then given the affine frame Step 2 would build
    from its tracks: row i the coordinates of the light identity i is on."""
    tracker = LightTracker(5, expected_size=(W, H))
    ctx = tracker.CreateDefaultContext()
    step(tracker, ctx, render_discs(truth(0.0), r=R_PX))
    first = identities(tracker, ctx, 0.0)
    assert sorted(first) == list(range(5))
    frame = affine.AffineFrame(points=A[first].copy(), singular_values=np.array([3.0, 2.0, 1.0, 0.0]), n_frames_used=2)
    tracker.GetInputPort("affine_frame").FixValue(ctx, AbstractValue.Make(AffineFrameValue(frame, "synthetic")))
    return tracker, ctx, first


def identities(tracker, ctx, t: float) -> np.ndarray:
    """For each identity, the true light its position is on (-1: invalid)."""
    uv = tracker.GetOutputPort("light_uv").Eval(ctx).reshape(5, 2)
    out = -np.ones(5, int)
    for i in range(5):
        if np.all(np.isfinite(uv[i])):
            d = np.linalg.norm(truth(t) - uv[i], axis=1)
            out[i] = int(np.argmin(d)) if d.min() < 1.0 else -2
    return out


def test_a_light_hidden_for_a_second_is_predicted_and_keeps_its_identity():
    tracker, ctx, first = tracker_with_frame()
    dt, hidden = 1.0 / 30.0, 2
    who = int(np.flatnonzero(first == hidden)[0])  # the identity the hidden light has
    errors = []
    for k in range(1, 70):
        t = k * dt
        occluded = 10 <= k < 40  # one second
        shown = np.delete(truth(t), hidden, axis=0) if occluded else truth(t)
        step(tracker, ctx, render_discs(shown, r=R_PX))
        status = tracker.GetOutputPort("light_status").Eval(ctx)
        ids = identities(tracker, ctx, t)
        if occluded:
            assert status[who] == LIGHT_PREDICTED
            assert tracker.GetOutputPort("light_valid").Eval(ctx)[who] == 0.0
            assert np.isnan(tracker.GetOutputPort("light_uv").Eval(ctx)[2 * who])  # never a measurement
            shown_uv = tracker.GetOutputPort("light_predicted_uv").Eval(ctx).reshape(5, 2)
            errors.append(np.linalg.norm(shown_uv[who] - truth(t)[hidden]))
            ids[who] = hidden
        else:
            assert (status == LIGHT_VALID).all()
        np.testing.assert_array_equal(ids, first)  # nobody swaps, before, during or after
    assert max(errors) < 0.5  # Eq. 1 from the four others (exact for an affine camera)
    assert tracker.GetOutputPort("light_radius_px").Eval(ctx)[0] == pytest.approx(R_PX, rel=0.3)


def test_a_reflection_next_to_a_light_does_not_take_its_identity():
    tracker, ctx, first = tracker_with_frame()
    dt = 1.0 / 30.0
    rng = np.random.default_rng(3)
    for k in range(1, 42):
        t = k * dt
        spots = truth(t)
        if k % 3 == 0 and k < 40:  # a reflection beside a light every third frame, 2.5 to 3.5 radii away
            j, a = rng.integers(5), rng.uniform(0, 2 * np.pi)
            d = rng.uniform(2.5, 3.5) * R_PX
            spots = np.vstack([spots, spots[j] + d * np.array([np.cos(a), np.sin(a)])])
        step(tracker, ctx, render_discs(spots, r=R_PX))
        ids = identities(tracker, ctx, t)
        assert not np.any(ids == -2), f"frame {k}: an identity on the reflection"
        valid = ids >= 0
        np.testing.assert_array_equal(ids[valid], first[valid])
    # A light crowded by a reflection may be flagged for that frame (never swapped); without
    # one, all are back.
    assert (identities(tracker, ctx, 41 * dt) == first).all()


@pytest.mark.parametrize("motion", ["cross", "turn back"])
def test_two_lights_that_merge_keep_their_identities(motion):
    """One joint moves all lights along one speed profile s(t). Two of them approach, merge and
    either cross (Step 8's fast sweep, 8 px per frame each way) or turn back with the others
    (the end of Step 2's sweep): when they part each keeps its identity."""
    tracker = LightTracker(5, expected_size=(W, H))
    ctx = tracker.CreateDefaultContext()
    base = np.array([[200.0, 100.0], [420.0, 120.0], [300.0, 380.0], [260.0, 240.0], [380.0, 242.0]])
    direction = np.array([[1.0, 0.3], [0.5, 1.0], [-0.4, 0.6], [8.0, 0.0], [-8.0, 0.0]]) / 8.0
    frames = 16
    # crossing at a constant speed, or up to s = 57 (the two 6 px apart) and back, slowing at the turn
    k = np.arange(frames)
    s = 8.0 * k if motion == "cross" else 57.0 * np.sin(np.pi * k / (frames - 1))

    def at(k: int) -> np.ndarray:
        return base + s[k] * direction

    step(tracker, ctx, render_discs(at(0), r=R_PX))
    first = tracker.GetOutputPort("light_uv").Eval(ctx).reshape(5, 2)
    who = [int(np.argmin(np.linalg.norm(first - at(0)[j], axis=1))) for j in range(5)]
    merged = False
    for k in range(1, frames):
        step(tracker, ctx, render_discs(at(k), r=R_PX))
        valid = tracker.GetOutputPort("light_valid").Eval(ctx)
        merged |= bool(valid[who[3]] == 0.0)
        uv = tracker.GetOutputPort("light_uv").Eval(ctx).reshape(5, 2)
        for j, i in enumerate(who):
            if valid[i]:
                assert np.linalg.norm(uv[i] - at(k)[j]) < 1.0, f"frame {k}: identity {i} left light {j}"
    assert merged, "the two lights never merged: nothing tested"
    assert tracker.GetOutputPort("light_valid").Eval(ctx).all()


def test_occluder_hides_the_light_and_reflections_follow_the_seed():
    img = render_discs(truth(0.0), r=R_PX)
    blobs = detect_blobs(img)
    hidden = img.copy()
    assert occlude_light(hidden, blobs, truth(0.0)[1] + 2.0, 2.5)  # the truth may be a frame old
    after = detect_blobs(hidden)
    assert len(after) == 4
    assert np.linalg.norm(after.centroids - truth(0.0)[1], axis=1).min() > 20
    counts = []
    for seed in (1, 1, 2):
        out = img.copy()
        add_reflections(out, blobs, np.random.default_rng(seed), 1.0, 3.0, 0.0, 1.5)
        counts.append(out)
    np.testing.assert_array_equal(counts[0], counts[1])  # same seed, same frame
    assert len(detect_blobs(counts[0])) == 6
    moved = img.copy()
    add_reflections(moved, blobs, np.random.default_rng(5), 0.0, 3.0, 1.0, 1.5)
    m = detect_blobs(moved)
    assert len(m) == 5
    shift = np.sort(np.linalg.norm(m.centroids[:, None] - truth(0.0)[None], axis=2).min(axis=1))
    assert shift[:4].max() < 0.5 and shift[4] == pytest.approx(1.5 * R_PX, abs=1.5)


def test_the_affine_fit_rejects_a_mis_tracked_light():
    """Weak perspective leaves each light some px off the others' fit, slowly varying; a
    mis-tracked blob makes that error jump, and is rejected for as long as it lasts."""
    rng = np.random.default_rng(0)
    model_error = rng.normal(0.0, 3.0, (5, 2))  # larger than the tolerance: not what is judged
    tol = 0.25 * R_PX
    for bad in range(5):
        ref = None
        for k in range(12):
            t = k / 30.0
            uv = truth(t) + model_error * (1.0 + 0.1 * t)
            if 4 <= k < 8:  # mis-tracked for four frames
                uv[bad] += [1.5 * R_PX, 0.5 * R_PX]
            keep, ref = affine_inliers(A, uv, np.ones(5, bool), tol, ref)
            expected = np.ones(5, bool)
            if 4 <= k < 8:
                expected[bad] = False
            np.testing.assert_array_equal(keep, expected, err_msg=f"light {bad}, frame {k}")


def test_controller_holds_still_and_uncounted_while_the_control_vector_is_undefined():
    ctrl = AdaptiveController(period=1.0)
    sim = Simulator(ctrl)
    ctx = sim.get_mutable_context()
    ctrl.GetInputPort("enable").FixValue(ctx, [1.0])
    ctrl.GetInputPort("control_vector").FixValue(ctx, [0.1, 0.2])
    sim.AdvanceTo(2.5)
    q = ctrl.GetOutputPort("joint_offsets").Eval(ctx).copy()
    assert ctrl.GetOutputPort("controller_updates").Eval(ctx)[0] == 3
    ctrl.GetInputPort("control_vector").FixValue(ctx, [np.nan, np.nan])
    sim.AdvanceTo(5.5)
    np.testing.assert_array_equal(ctrl.GetOutputPort("joint_offsets").Eval(ctx), q)
    assert ctrl.GetOutputPort("controller_updates").Eval(ctx)[0] == 3
    assert ctrl.GetOutputPort("held_updates").Eval(ctx)[0] == 3
    ctrl.GetInputPort("control_vector").FixValue(ctx, [0.05, 0.1])
    sim.AdvanceTo(6.5)
    assert ctrl.GetOutputPort("controller_updates").Eval(ctx)[0] == 4
    assert ctrl.GetOutputPort("held_updates").Eval(ctx)[0] == 0


def test_lost_status_without_a_frame():
    tracker = LightTracker(5, expected_size=(W, H))
    ctx = tracker.CreateDefaultContext()
    step(tracker, ctx, render_discs(truth(0.0), r=R_PX))
    step(tracker, ctx, render_discs(truth(0.0)[:4], r=R_PX))
    status = tracker.GetOutputPort("light_status").Eval(ctx)
    assert sorted(status) == [LIGHT_LOST] + [LIGHT_VALID] * 4  # no frame: nothing to predict by


def test_supervisor_waits_while_the_controller_holds_then_fails_after_its_budget():
    """Steps 4-7 with the controller holding (fewer than four lights): the servo waits, and fails
    with the reason after max_undefined_updates held periods; a return of the lights resumes."""
    from test_strategy_systems import _control_update, _phase, _step, _supervisor, _to_servo

    from tanview_drake.systems.phases import Phase

    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    _control_update(sup, sim, ctx, 1, [0.1, 0.1])
    for held in range(1, sup.p.max_undefined_updates):
        sup.GetInputPort("controller_held").FixValue(ctx, [float(held)])
        _step(sim)
        assert _phase(sup, ctx) is Phase.SERVO
    sup.GetInputPort("controller_held").FixValue(ctx, [0.0])  # the lights are back
    _control_update(sup, sim, ctx, 2, [0.05, 0.05])
    assert _phase(sup, ctx) is Phase.SERVO
    sup.GetInputPort("controller_held").FixValue(ctx, [float(sup.p.max_undefined_updates)])
    _step(sim)
    assert _phase(sup, ctx) is Phase.FAILED and "held still" in sup.state(ctx).reason


def test_crossing_lights_keep_their_identities_through_a_frame_with_no_light():
    """A frame where every light is lost (the image flickers) while two cross: their velocities
    carry them on, not the others' (undefined) mean motion."""
    tracker = LightTracker(5, expected_size=(W, H))
    ctx = tracker.CreateDefaultContext()
    base = np.array([[200.0, 100.0], [420.0, 120.0], [300.0, 380.0], [260.0, 240.0], [380.0, 242.0]])
    direction = np.array([[1.0, 0.3], [0.5, 1.0], [-0.4, 0.6], [8.0, 0.0], [-8.0, 0.0]]) / 8.0
    at = lambda k: base + 8.0 * k * direction  # noqa: E731
    step(tracker, ctx, render_discs(at(0), r=R_PX))
    first = tracker.GetOutputPort("light_uv").Eval(ctx).reshape(5, 2)
    who = [int(np.argmin(np.linalg.norm(first - at(0)[j], axis=1))) for j in range(5)]
    for k in range(1, 16):
        step(tracker, ctx, render_discs(at(k) if k != 6 else np.zeros((0, 2)), r=R_PX))
    uv = tracker.GetOutputPort("light_uv").Eval(ctx).reshape(5, 2)
    for j, i in enumerate(who):
        assert np.linalg.norm(uv[i] - at(15)[j]) < 1.0, f"identity {i} left light {j}"
