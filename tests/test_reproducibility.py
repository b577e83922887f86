"""All state is in the Context: a noisy run of the re-orientation diagram (rendered, 160x120, image
noise on) simulated twice from the same initial context, and once from a clone of it, tracks the
same lights and commands the same joints, sample for sample; and the controller's state (its
Broyden estimate, update count, last `enable`) is context state that a clone carries."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import VectorLogSink

from tanview_drake.sim import diagram as reorientation
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.systems.adaptive_controller import AdaptiveController

# Short phases so that the servo has made Newton steps (which depend on the measured control
# vector, hence on the noise) within a few simulated seconds.
NOISY = """
camera: {width: 160, height: 120}
image_noise_std: 3.0
seed: 5
strategy: {sweep_duration_s: 1.5, settle_s: 0.2}
controller: {period_s: 0.5}
"""
# Step 3 averages (3 / 0.5)^2 = 36 frames (about 1.2 s at 30 Hz) before the servo starts.
T_END = 4.8


@pytest.fixture(scope="module")
def noisy():
    s = load_scenario(data=NOISY)
    sinks = {}

    def log_tracks_and_offsets(builder, d):
        period = 1.0 / s.camera.fps
        for name, port in (
            ("light_uv", d.tracker.GetOutputPort("light_uv")),
            ("joint_offsets", d.controller.GetOutputPort("joint_offsets")),
        ):
            sinks[name] = builder.AddSystem(VectorLogSink(port.size(), period))
            builder.Connect(port, sinks[name].get_input_port())

    d = reorientation.build_reorientation_diagram(s, diagram_hook=log_tracks_and_offsets)
    sinks["command"] = d.logs["command"]
    return s, d, sinks


def _run(d, sinks, context) -> dict:
    sim = Simulator(d.diagram, context)
    sim.AdvanceTo(T_END)
    return {name: sink.FindLog(context).data().copy() for name, sink in sinks.items()}


def test_noisy_run_repeats_from_the_same_context_and_from_a_clone(noisy):
    s, d, sinks = noisy
    context = reorientation.initial_context(d, s.initial_q())
    initial = context.Clone()
    first = _run(d, sinks, context)

    context.SetTimeStateAndParametersFrom(initial)
    for sink in sinks.values():
        sink.FindMutableLog(context).Clear()
    again = _run(d, sinks, context)
    cloned = _run(d, sinks, initial.Clone())

    # The run did something that depends on the noisy images: lights tracked, servo stepping.
    tracked = np.isfinite(first["light_uv"]).reshape(5, 2, -1).all(axis=1).sum(axis=0)
    # (at 160x120 with noise a light drops out now and then: four or more on most late frames)
    assert tracked.max() == 5 and np.median(tracked[-30:]) >= 4
    assert np.abs(first["joint_offsets"][:, -1]).max() > np.deg2rad(2.5)  # past the 2 deg probes
    for other in (again, cloned):
        for name in sinks:
            assert other[name].shape == first[name].shape, name
            np.testing.assert_array_equal(other[name], first[name], err_msg=name)

    # And the tracker did see noise: the frame it reads is not the clean render.
    noise_ctx = d.image_noise.GetMyContextFromRoot(context)
    station_ctx = d.station.GetMyContextFromRoot(context)
    noisy_frame = np.asarray(d.image_noise.GetOutputPort("color_image").Eval(noise_ctx).data)
    clean_frame = np.asarray(d.station.GetOutputPort("color_image").Eval(station_ctx).data)
    assert not np.array_equal(noisy_frame, clean_frame)


def test_controller_state_lives_in_its_context():
    """The servo's estimate, its update count and the last `enable` are context state: a clone
    taken mid-run continues exactly as the original, and updating one leaves the other as it was."""
    A = np.array([[1.1, 0.3], [-0.2, 0.8]])
    goal = np.deg2rad([4.0, -6.0])
    ctrl = AdaptiveController(period=1.0)

    def run(sim, ctx, t0, n):
        qs = []
        for k in range(n):
            q = ctrl.GetOutputPort("joint_offsets").Eval(ctx)
            ctrl.GetInputPort("control_vector").FixValue(ctx, A @ (q - goal))
            sim.AdvanceTo(t0 + k + 0.5)
            qs.append(ctrl.GetOutputPort("joint_offsets").Eval(ctx).copy())
        return np.array(qs)

    sim = Simulator(ctrl)
    ctx = sim.get_mutable_context()
    ctrl.GetInputPort("enable").FixValue(ctx, [1.0])
    run(sim, ctx, 0.0, 4)  # probes done, servoing
    clone = ctx.Clone()
    assert clone.get_discrete_state().num_groups() == 3  # update count, last enable, held periods
    frozen = ctrl.GetOutputPort("jacobian").Eval(clone).copy()
    ahead = run(sim, ctx, 4.0, 5)
    np.testing.assert_array_equal(ctrl.GetOutputPort("jacobian").Eval(clone), frozen)
    assert ctrl.GetOutputPort("controller_updates").Eval(clone)[0] == 4
    assert ctrl.GetOutputPort("controller_updates").Eval(ctx)[0] == 9
    sim2 = Simulator(ctrl, clone)
    np.testing.assert_array_equal(run(sim2, clone, 4.0, 5), ahead)
