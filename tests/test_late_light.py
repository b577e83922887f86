"""A light hidden during the whole Step-2 sweep (start_light_hidden_b: hidden at t0, it shows
during the servo) gets affine coordinates by Property 2 from the frames that see it, with Π(t),
o(t) of the others; Π(t) stays fitted to Step 2's lights while four of them are seen (FixValue on
the AffineEstimator, synthetic orthographic views)."""

import numpy as np
from pydrake.systems.analysis import Simulator
from test_strategy_systems import POINTS, ortho_uv, rot_x, rot_z

from tanview_drake.core import affine
from tanview_drake.systems.affine_estimator import FRAME_READY, AffineEstimator

LATE = 4


def _estimator_after_sweep(noise=0.0, seed=0):
    """An estimator whose sweep never saw light LATE; returns it, its simulator and context."""
    rng = np.random.default_rng(seed)
    est = AffineEstimator(5, period=1.0)
    sim = Simulator(est)
    ctx = sim.get_mutable_context()
    valid = np.ones(5)
    valid[LATE] = 0.0
    est.GetInputPort("light_radius_px").FixValue(ctx, [9.0])
    t = 0.0
    for a in np.linspace(-0.35, 0.35, 21):
        uv = ortho_uv(rot_x(0.3) @ rot_z(a)) + rng.normal(0.0, noise, (5, 2))
        uv[LATE] = np.nan
        est.GetInputPort("light_uv").FixValue(ctx, uv.ravel())
        est.GetInputPort("light_valid").FixValue(ctx, valid)
        est.GetInputPort("recording").FixValue(ctx, [1.0])
        t += 1.0
        sim.AdvanceTo(t - 0.5)
    est.GetInputPort("recording").FixValue(ctx, [0.0])
    sim.AdvanceTo(t + 0.5)
    assert est.GetOutputPort("frame_status").Eval(ctx)[0] == FRAME_READY
    assert not np.isfinite(est.GetOutputPort("affine_frame").Eval(ctx).frame.points[LATE]).any()
    return est, sim, ctx, rng


def _servo_views(est, sim, ctx, rng, angles, noise=0.0):
    """Views with every light seen, the object turned about the image's x axis (the servo's
    joint 5, out of the image plane)."""
    t = ctx.get_time()
    for b in angles:
        uv = ortho_uv(rot_x(0.3 + b)) + rng.normal(0.0, noise, (5, 2))
        est.GetInputPort("light_uv").FixValue(ctx, uv.ravel())
        est.GetInputPort("light_valid").FixValue(ctx, np.ones(5))
        t += 1.0
        sim.AdvanceTo(t)
    return est.GetOutputPort("affine_frame").Eval(ctx)


def _affine_truth_error(points):
    """How far the LATE light's coordinates are from the truth mapped into the frame by the
    affine map that takes the true points of the other lights onto theirs (Property 2: the
    frame is the true geometry up to an affine map), in the frame's units (px)."""
    others = [i for i in range(5) if i != LATE]
    Ph = np.c_[POINTS[others], np.ones(len(others))]
    M, *_ = np.linalg.lstsq(Ph, points[others], rcond=None)
    return float(np.linalg.norm(np.r_[POINTS[LATE], 1.0] @ M - points[LATE]))


def test_a_light_first_seen_after_step2_gets_affine_coordinates_once_the_views_determine_it():
    est, sim, ctx, rng = _estimator_after_sweep()
    # Seen in views that differ only by a turn in the image plane: rank 2, no coordinates yet.
    value = _servo_views(est, sim, ctx, rng, [0.0, 0.0, 0.0])
    assert not np.isfinite(value.frame.points[LATE]).any()
    # Turned out of the image plane by 0.2 rad: determined (Property 2).
    value = _servo_views(est, sim, ctx, rng, np.linspace(0.0, 0.2, 6))
    assert np.isfinite(value.frame.points[LATE]).all()
    assert _affine_truth_error(value.frame.points) < 1e-6
    assert "triangulated later" in value.message or "added later" in value.message


def test_late_coordinates_are_within_the_noise_of_the_truth():
    noise = 0.05
    est, sim, ctx, rng = _estimator_after_sweep(noise=noise, seed=1)
    value = _servo_views(est, sim, ctx, rng, np.linspace(0.0, 0.3, 20), noise=noise)
    assert np.isfinite(value.frame.points[LATE]).all()
    # The frame's units are pixels: the late light is placed within a few times the noise.
    assert _affine_truth_error(value.frame.points) < 20 * noise


def test_pi_stays_fitted_to_step2s_lights_while_four_of_them_are_seen():
    est, sim, ctx, rng = _estimator_after_sweep()
    _servo_views(est, sim, ctx, rng, np.linspace(0.0, 0.2, 6))
    uv = ortho_uv(rot_x(0.4))
    frame = est.GetOutputPort("affine_frame").Eval(ctx).frame
    outputs = []
    for shift in (0.0, 3.0):  # the late light measured 3 px off: Π(t) does not move
        q = uv.copy()
        q[LATE] += shift
        est.GetInputPort("light_uv").FixValue(ctx, q.ravel())
        sim.AdvanceTo(ctx.get_time() + 1.0)
        outputs.append(est.GetOutputPort("projection").Eval(ctx).copy())
    np.testing.assert_allclose(outputs[0], outputs[1], atol=1e-9)
    # ... and with one of Step 2's lights lost the late light keeps Π(t) defined.
    valid = np.ones(5)
    valid[0] = 0.0
    est.GetInputPort("light_valid").FixValue(ctx, valid)
    est.GetInputPort("light_uv").FixValue(ctx, uv.ravel())
    sim.AdvanceTo(ctx.get_time() + 1.0)
    assert est.GetOutputPort("projection_valid").Eval(ctx)[0] == 1.0
    Pi, o = affine.vector_to_pi(est.GetOutputPort("projection").Eval(ctx))
    np.testing.assert_allclose(frame.points[1:] @ Pi.T + o, uv[1:], atol=1e-6)
