"""Tests for the LightTracker LeafSystem (ports, state, periodic update)."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource
from pydrake.systems.sensors import ImageRgba8U

from tanview_drake.systems.light_tracker import LightTracker
from tanview_drake.systems.port_types import TrackerStats
from tanview_drake.vision.assignment import initial_identities

H, W = 480, 640
PATTERN = np.array([[250.3, 180.7], [330.1, 190.2], [290.6, 250.4], [230.9, 300.8], [350.2, 310.5]])


def render_discs(centres, r=7.0, shape=(H, W), ss=8):
    """White discs, box-filtered from ss x ss samples per pixel, as RGBA."""
    img = np.zeros(shape)
    off = (np.arange(ss) + 0.5) / ss - 0.5
    for cx, cy in centres:
        x0, x1 = max(int(cx - r - 2), 0), min(int(cx + r + 3), shape[1])
        y0, y1 = max(int(cy - r - 2), 0), min(int(cy + r + 3), shape[0])
        if x1 <= x0 or y1 <= y0:
            continue
        X, Y = np.meshgrid((np.arange(x0, x1)[:, None] + off).ravel(), (np.arange(y0, y1)[:, None] + off).ravel())
        inside = ((X - cx) ** 2 + (Y - cy) ** 2 <= r * r) * 255.0
        img[y0:y1, x0:x1] = np.maximum(img[y0:y1, x0:x1], inside.reshape(y1 - y0, ss, x1 - x0, ss).mean(axis=(1, 3)))
    g = np.round(img).astype(np.uint8)
    return np.dstack([g, g, g, np.full(shape, 255, np.uint8)])


def to_image(arr):
    img = ImageRgba8U(arr.shape[1], arr.shape[0])
    img.mutable_data[:] = arr
    return img


def step(system, context, arr):
    """Fix the input to ``arr`` and run one forced discrete update."""
    system.get_input_port(0).FixValue(context, to_image(arr))
    state = context.get_discrete_state().Clone()
    system.CalcForcedDiscreteVariableUpdate(context, state)
    context.SetDiscreteState(state)


def outputs(system, context):
    uv = system.GetOutputPort("light_uv").Eval(context)
    valid = system.GetOutputPort("light_valid").Eval(context)
    stats = TrackerStats(np.asarray(system.GetOutputPort("tracker_stats").Eval(context)))
    return np.asarray(uv), np.asarray(valid), stats


def test_ports_and_initial_outputs():
    s = LightTracker(5)
    assert s.get_input_port(0).get_name() == "color_image"
    assert s.GetOutputPort("light_uv").size() == 10
    assert s.GetOutputPort("light_valid").size() == 5
    assert s.GetOutputPort("tracker_stats").size() == 3
    ctx = s.CreateDefaultContext()
    uv, valid, stats = outputs(s, ctx)
    assert np.isnan(uv).all() and (valid == 0).all()
    assert stats.n_blobs == stats.extra_blobs == stats.frames == 0


def test_forced_update_tracks_and_holds():
    s = LightTracker(5, expected_size=(W, H))
    ctx = s.CreateDefaultContext()
    order = initial_identities(PATTERN, 5)
    step(s, ctx, render_discs(PATTERN))
    uv, valid, stats = outputs(s, ctx)
    assert (valid == 1).all()
    np.testing.assert_allclose(uv.reshape(5, 2), PATTERN[order], atol=0.05)
    assert (stats.n_blobs, stats.extra_blobs, stats.frames) == (5, 0, 1)
    # move by 8 px: identities are kept
    step(s, ctx, render_discs(PATTERN + [8.0, -5.0]))
    uv, valid, stats = outputs(s, ctx)
    np.testing.assert_allclose(uv.reshape(5, 2), (PATTERN + [8.0, -5.0])[order], atol=0.05)
    # outputs come from the state: a new input alone does not change them
    s.get_input_port(0).FixValue(ctx, to_image(render_discs(PATTERN + 20.0)))
    uv2, _, _ = outputs(s, ctx)
    np.testing.assert_array_equal(uv2, uv)


def test_first_frames_without_n_blobs_stay_invalid_then_initialise():
    s = LightTracker(5)
    ctx = s.CreateDefaultContext()
    step(s, ctx, render_discs(PATTERN[:3]))
    _, valid, stats = outputs(s, ctx)
    assert (valid == 0).all() and stats.n_blobs == 3
    step(s, ctx, render_discs(np.vstack([PATTERN, [[550.0, 420.0]]])))
    _, valid, stats = outputs(s, ctx)
    assert (valid == 0).all() and stats.extra_blobs == 1
    step(s, ctx, render_discs(PATTERN))
    _, valid, stats = outputs(s, ctx)
    assert (valid == 1).all() and stats.frames == 3


@pytest.mark.parametrize(
    "arr",
    [
        np.zeros((H, W, 4), np.uint8),  # all black
        np.zeros((240, 320, 4), np.uint8),
    ],
)  # wrong size
def test_bad_frames_all_invalid_and_keeps_running(arr):
    s = LightTracker(5, expected_size=(W, H))
    ctx = s.CreateDefaultContext()
    step(s, ctx, render_discs(PATTERN))
    step(s, ctx, arr)
    uv, valid, stats = outputs(s, ctx)
    assert (valid == 0).all() and np.isnan(uv).all() and stats.frames == 2
    step(s, ctx, render_discs(PATTERN + 2.0))
    uv, valid, _ = outputs(s, ctx)
    assert (valid == 1).all()
    order = initial_identities(PATTERN, 5)
    np.testing.assert_allclose(uv.reshape(5, 2), (PATTERN + 2.0)[order], atol=0.05)


def test_empty_image_and_unconnected_input():
    s = LightTracker(5)
    ctx = s.CreateDefaultContext()
    state = ctx.get_discrete_state().Clone()
    s.CalcForcedDiscreteVariableUpdate(ctx, state)  # input not connected
    ctx.SetDiscreteState(state)
    _, valid, stats = outputs(s, ctx)
    assert (valid == 0).all() and stats.frames == 1
    s.get_input_port(0).FixValue(ctx, ImageRgba8U())  # 0 x 0 image
    state = ctx.get_discrete_state().Clone()
    s.CalcForcedDiscreteVariableUpdate(ctx, state)
    ctx.SetDiscreteState(state)
    _, valid, stats = outputs(s, ctx)
    assert (valid == 0).all() and stats.frames == 2


def test_simulator_periodic_update_in_diagram():
    builder = DiagramBuilder()
    src = builder.AddSystem(ConstantValueSource(AbstractValue.Make(to_image(render_discs(PATTERN)))))
    tracker = builder.AddSystem(LightTracker(5, period=1.0 / 30.0, expected_size=(W, H)))
    builder.Connect(src.get_output_port(0), tracker.GetInputPort("color_image"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.Initialize()
    ctx = tracker.GetMyContextFromRoot(sim.get_context())
    sim.AdvanceTo(0.25)
    uv, valid, stats = outputs(tracker, ctx)
    assert (valid == 1).all()
    order = initial_identities(PATTERN, 5)
    np.testing.assert_allclose(uv.reshape(5, 2), PATTERN[order], atol=0.05)
    # updates at t = 0, 1/30, ..., 7/30 (< 0.25)
    assert stats.frames == 8


def test_one_factory_gives_every_tracker_the_scenarios_rate_size_and_noise():
    """The re-orientation diagram, `tanview render` and Figure 4's sequence build the image path
    with the same factory: the scenario's frame rate, image size, noise and seed."""
    from tanview_drake.experiments.fig4 import TrackedSequence
    from tanview_drake.experiments.render import tracked_station
    from tanview_drake.sim.diagram import build_reorientation_diagram
    from tanview_drake.sim.kinematic_camera import KinematicCamera
    from tanview_drake.sim.scenario import load_scenario

    s = load_scenario(data="camera: {width: 160, height: 120, fps: 20.0}\nimage_noise_std: 2.5\nseed: 9")
    d = build_reorientation_diagram(s)
    render_diagram, _, render_tracker, _ = tracked_station(s)
    seq = TrackedSequence(KinematicCamera(s))
    for diagram, tracker in ((d.diagram, d.tracker), (render_diagram, render_tracker), (seq.diagram, seq.tracker)):
        assert tracker.period == pytest.approx(1.0 / 20.0)
        assert tracker.params.expected_size == (160, 120)
        noise = diagram.GetSubsystemByName("image_noise")
        assert (noise.std, noise.seed) == (2.5, 9)
    # Step 3 reads the same camera's frame with the same noise as the tracker (its own render of
    # the object, finer: the station's `contour_image`).
    sup_image = d.measurer.GetInputPort("color_image")
    trk_image = d.tracker.GetInputPort("color_image")
    conn = d.diagram.connection_map()
    key = lambda port: (port.get_system(), port.get_index())  # noqa: E731
    assert conn[key(trk_image)][0] is d.image_noise
    step3_noise = conn[key(sup_image)][0]
    assert (step3_noise.std, step3_noise.seed) == (d.image_noise.std, d.image_noise.seed)
    assert conn[key(step3_noise.get_input_port())] == (d.station, d.station.GetOutputPort("contour_image").get_index())
