"""Brighter lights than the default (camera.light_intensity 4, 5): sharper rims, which VTK's FXAA
pass bends more. The outline's departure from one circle is then the pass's, and a light the FXAA
model explains as a whole sphere is not refused for it (detection.cut_flags), so Step 1 starts."""

import numpy as np
import pytest

from tanview_drake import load_scenario
from tanview_drake.sim.kinematic_camera import KinematicCamera
from tanview_drake.vision import detection
from tanview_drake.vision.tracking import track_frame


def _frame(intensity: float) -> np.ndarray:
    s = load_scenario(data=f"camera: {{light_intensity: {intensity}}}")
    return KinematicCamera(s).render(s.initial_q())


@pytest.mark.parametrize("intensity", [4.0, 5.0])
def test_bright_lights_start_the_tracker(intensity: float) -> None:
    frame = _frame(intensity)
    blobs = detection.detect_blobs(frame)
    assert len(blobs) == 5
    assert blobs.fxaa_fit.all(), blobs.fxaa_fit
    # The edge-shift test alone would refuse some of them: what this rule changes.
    edge_only = blobs.edge_shift > np.maximum(detection._EDGE_SHIFT_PER_BIAS * 0.1, blobs.edge_spread)
    valid = track_frame(None, frame, 5).valid
    assert np.count_nonzero(valid) >= 4, (valid, edge_only)


def test_a_light_the_fxaa_model_does_not_explain_keeps_the_edge_shift_test() -> None:
    """The exemption is the FXAA fit's: without it, the same blobs' edge shifts are judged."""
    blobs = detection.detect_blobs(_frame(4.0))
    shifted = blobs.edge_shift > np.maximum(detection._EDGE_SHIFT_PER_BIAS * 0.1, blobs.edge_spread)
    assert shifted.any(), "no light's outline is off one circle at intensity 4: nothing tested"
    assert not detection.cut_flags(blobs)[shifted].any()
    blobs.fxaa_fit = np.zeros(len(blobs), bool)
    assert detection.cut_flags(blobs)[shifted].all()


def test_bright_lights_stay_valid_while_the_arm_moves() -> None:
    """In motion the tracker takes the outline circles without the FXAA fit (tracking.fxaa_at_rest),
    but a frame with a light the edge-shift test alone refuses is fitted: at intensity 4 no light
    the outline test refuses is lost over a joint-4 turn of 0.3 deg a frame."""
    from pydrake.systems.sensors import ImageRgba8U

    from tanview_drake.sim.tracking import make_light_tracker

    s = load_scenario(data="camera: {light_intensity: 4.0}")
    cam = KinematicCamera(s)
    tracker = make_light_tracker(s)
    ctx = tracker.CreateDefaultContext()
    rescued = 0
    for k in range(6):
        q = s.initial_q().copy()
        q[3] += np.deg2rad(0.3 * k)
        frame = cam.render(q)
        plain = detection.detect_blobs(frame, fxaa_fit=False)
        shifted = detection.edge_shift_flags(plain) & plain.edge_fit
        img = ImageRgba8U(frame.shape[1], frame.shape[0])
        img.mutable_data[:] = frame
        tracker.GetInputPort("color_image").FixValue(ctx, img)
        state = ctx.get_discrete_state().Clone()
        tracker.CalcForcedDiscreteVariableUpdate(ctx, state)
        ctx.SetDiscreteState(state)
        valid = tracker.GetOutputPort("light_valid").Eval(ctx) > 0.5
        uv = tracker.GetOutputPort("light_uv").Eval(ctx).reshape(-1, 2)
        for c in np.asarray(plain.centroids)[shifted]:
            near = np.linalg.norm(uv[valid] - c, axis=1) < 1.0
            assert near.any(), (k, c, uv, valid)
            rescued += 1
    assert rescued >= 2, "the outline test refused no light in motion: nothing tested"
