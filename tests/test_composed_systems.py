"""The systems composed around the strategy, alone through Drake contexts (FixValue, no render):
Step 3's ContourPointMeasurer on a synthetic frame, the JointScript, the StageSequencer, the
ReferenceViewRecorder, and a small diagram that runs a script after a stand-in strategy."""

import cv2
import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink
from pydrake.systems.sensors import ImageRgba8U

from tanview_drake.core import motion, puma
from tanview_drake.systems.contour_point_measurer import ContourMeasurement, ContourPointMeasurer
from tanview_drake.systems.joint_script import JointScript, ScriptMove, StageSequencer, add_command_switch, joint_sweep
from tanview_drake.systems.phases import Phase, phase_intervals
from tanview_drake.systems.reference_view import ReferenceViewRecorder
from tanview_drake.vision.contour_point import TangentSpec

OBJECT_RGB = (0.45, 0.22, 0.07)
Q0 = np.deg2rad([0, 90, -90, 10, 75, 0])


def _ellipse_image(angle_deg: float, w: int = 320, h: int = 240) -> ImageRgba8U:
    """A dark background with one object-coloured ellipse, its major axis `angle_deg` from the
    image's up direction (towards +u)."""
    rgb = np.full((h, w, 3), 20, np.uint8)
    colour = tuple(int(round(255 * c)) for c in OBJECT_RGB)
    cv2.ellipse(rgb, (w // 2, h // 2), (40, 80), angle_deg, 0, 360, colour, -1, cv2.LINE_AA)
    img = ImageRgba8U(w, h)
    img.mutable_data[:, :, :3] = rgb
    img.mutable_data[:, :, 3] = 255
    return img


def _measurer():
    m = ContourPointMeasurer(
        TangentSpec(
            mode="head_top",
            object_rgb=OBJECT_RGB,
            half_window_px=8.0,
            conic_half_arc_px=22.0,
            contour_sigma_px=1.5,
            max_conic_residual_px=0.5,
        )
    )
    sim = Simulator(m)
    ctx = sim.get_mutable_context()
    return m, sim, ctx


def test_measurer_measures_only_when_asked_and_forgets_when_the_request_drops():
    m, sim, ctx = _measurer()
    m.GetInputPort("color_image").FixValue(ctx, _ellipse_image(20.0))
    m.GetInputPort("measure_request").FixValue(ctx, [0.0])
    sim.AdvanceTo(0.2)
    assert m.GetOutputPort("contour_measurement").Eval(ctx).pending
    m.GetInputPort("measure_request").FixValue(ctx, [1.0])
    sim.AdvanceTo(0.3)
    result = m.GetOutputPort("contour_measurement").Eval(ctx)
    assert result.ok, result.failure
    # The top of a tilted ellipse along its own axis: the tangent is across that axis.
    axis = np.array([np.sin(np.deg2rad(20.0)), -np.cos(np.deg2rad(20.0))])
    assert abs(float(np.dot(result.measurement.tangent, axis))) < np.sin(np.deg2rad(3.0))
    top = np.array([160.0, 120.0]) + 80.0 * axis
    assert np.linalg.norm(result.measurement.point - top) < 3.0
    # Held while asked, even if the image changes; forgotten when the request drops.
    m.GetInputPort("color_image").FixValue(ctx, _ellipse_image(-20.0))
    sim.AdvanceTo(0.4)
    assert m.GetOutputPort("contour_measurement").Eval(ctx).measurement.point == pytest.approx(result.measurement.point)
    m.GetInputPort("measure_request").FixValue(ctx, [0.0])
    sim.AdvanceTo(0.5)
    assert m.GetOutputPort("contour_measurement").Eval(ctx).pending


def test_measurer_reports_why_there_is_no_measurement():
    m, sim, ctx = _measurer()
    blank = ImageRgba8U(320, 240)
    blank.mutable_data[:] = 20
    m.GetInputPort("color_image").FixValue(ctx, blank)
    m.GetInputPort("measure_request").FixValue(ctx, [1.0])
    sim.AdvanceTo(0.1)
    result = m.GetOutputPort("contour_measurement").Eval(ctx)
    assert not result.ok and not result.pending and "silhouette" in result.failure


def _script(moves, **kw):
    script = JointScript(moves, puma.LIMITS_RAD.copy(), **kw)
    sim = Simulator(script)
    ctx = sim.get_mutable_context()
    script.GetInputPort("q_from").FixValue(ctx, np.concatenate([Q0, np.zeros(6)]))
    script.GetInputPort("start").FixValue(ctx, [0.0])
    return script, sim, ctx


def test_joint_script_holds_the_previous_command_until_started_then_plays_its_moves():
    target = Q0 + np.deg2rad([0, 0, 0, 0, 20, -15])
    moves = [ScriptMove(Phase.MOVE_TO_START, np.deg2rad(30.0), target=tuple(target), settle=0.5)]
    script, sim, ctx = _script(moves, waiting_phase=Phase.RECORD_REFERENCE)
    sim.AdvanceTo(1.0)
    out = lambda name: script.GetOutputPort(name).Eval(ctx)  # noqa: E731
    assert out("joint_desired_state")[:6] == pytest.approx(Q0)
    assert Phase.from_code(out("phase")[0]) is Phase.RECORD_REFERENCE and out("done")[0] == 0.0
    script.GetInputPort("start").FixValue(ctx, [1.0])
    duration = motion.blend_duration(Q0, target, np.deg2rad(30.0))
    speeds = []
    t = 1.0
    while t < 1.0 + duration:
        t += 1.0 / 30.0
        sim.AdvanceTo(t)
        speeds.append(np.max(np.abs(out("joint_desired_state")[6:])))
        assert Phase.from_code(out("phase")[0]) is Phase.MOVE_TO_START
    # Blended: the peak joint speed is the script's speed, reached, not exceeded.
    assert max(speeds) == pytest.approx(np.deg2rad(30.0), rel=0.05)
    sim.AdvanceTo(t + 0.3)
    assert out("done")[0] == 0.0  # still settling
    sim.AdvanceTo(t + 0.6)
    assert out("done")[0] == 1.0 and Phase.from_code(out("phase")[0]) is Phase.DONE
    assert out("joint_desired_state")[:6] == pytest.approx(target)


def test_joint_sweep_is_relative_to_where_the_script_started_and_stays_inside_the_limits():
    r = np.deg2rad(10.0)
    moves = joint_sweep(Phase.TANGENTIAL, 3, r, np.deg2rad(40.0)) + joint_sweep(
        Phase.COMPARISON, 4, 4.0, np.deg2rad(80.0)
    )
    script, sim, ctx = _script(moves)
    script.GetInputPort("start").FixValue(ctx, [1.0])
    q4, q5, phases = [], [], []
    for k in range(1, 30 * 20):
        sim.AdvanceTo(k / 30.0)
        q = script.GetOutputPort("joint_desired_state").Eval(ctx)[:6]
        q4.append(q[3])
        q5.append(q[4])
        ph = Phase.from_code(script.GetOutputPort("phase").Eval(ctx)[0])
        if not phases or phases[-1] is not ph:
            phases.append(ph)
    assert phases == [Phase.TANGENTIAL, Phase.COMPARISON, Phase.DONE]
    assert min(q4) == pytest.approx(Q0[3] - r) and max(q4) == pytest.approx(Q0[3] + r)
    # A ±4 rad comparison on joint 5 is clipped 0.5 deg inside its limits.
    lo, hi = puma.LIMITS_RAD[4] + np.array([1, -1]) * np.deg2rad(0.5)
    assert min(q5) == pytest.approx(lo) and max(q5) == pytest.approx(hi)
    assert script.GetOutputPort("joint_desired_state").Eval(ctx)[:6] == pytest.approx(Q0)


def test_stage_sequencer_hands_over_when_a_stage_is_done_and_stops_at_a_failure():
    seq = StageSequencer(3)
    ctx = seq.CreateDefaultContext()
    for i in range(3):
        seq.GetInputPort(f"joint_desired_state_{i}").FixValue(ctx, np.full(12, float(i)))

    def run(*phases):
        for i, p in enumerate(phases):
            seq.GetInputPort(f"phase_{i}").FixValue(ctx, [p.code])
        q = seq.GetOutputPort("joint_desired_state").Eval(ctx)[0]
        return q, Phase.from_code(seq.GetOutputPort("phase").Eval(ctx)[0])

    assert run(Phase.RECORD_REFERENCE, Phase.INIT, Phase.TANGENTIAL) == (0.0, Phase.RECORD_REFERENCE)
    assert run(Phase.DONE, Phase.SERVO, Phase.TANGENTIAL) == (1.0, Phase.SERVO)
    assert run(Phase.DONE, Phase.FAILED, Phase.TANGENTIAL) == (1.0, Phase.FAILED)
    assert run(Phase.DONE, Phase.DONE, Phase.COMPARISON) == (2.0, Phase.COMPARISON)
    assert run(Phase.DONE, Phase.DONE, Phase.DONE) == (2.0, Phase.DONE)


def test_command_switch_passes_on_the_current_stages_command():
    """The PortSwitch the station reads (add_command_switch) gives what the sequencer's own
    `joint_desired_state` gives, stage by stage."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    b = DiagramBuilder()
    seq = b.AddSystem(StageSequencer(3))
    commands = [b.AddSystem(ConstantVectorSource(np.full(12, 10.0 + i))).get_output_port() for i in range(3)]
    for i, port in enumerate(commands):
        b.Connect(port, seq.GetInputPort(f"joint_desired_state_{i}"))
    switch = add_command_switch(b, seq, commands)
    for i in range(3):
        b.ExportInput(seq.GetInputPort(f"phase_{i}"), f"phase_{i}")
    d = b.Build()
    ctx = d.CreateDefaultContext()
    for phases in (
        (Phase.RECORD_REFERENCE, Phase.INIT, Phase.TANGENTIAL),
        (Phase.DONE, Phase.SERVO, Phase.TANGENTIAL),
        (Phase.DONE, Phase.DONE, Phase.COMPARISON),
        (Phase.DONE, Phase.DONE, Phase.DONE),
    ):
        for i, p in enumerate(phases):
            d.GetInputPort(f"phase_{i}").FixValue(ctx, [p.code])
        want = seq.GetOutputPort("joint_desired_state").Eval(seq.GetMyContextFromRoot(ctx))
        got = switch.get_output_port().Eval(switch.GetMyContextFromRoot(ctx))
        assert got[0] == want[0] == 10.0 + seq.current(seq.GetMyContextFromRoot(ctx))


def test_reference_view_recorder_asks_for_a_measurement_once_the_lights_are_tracked():
    rec = ReferenceViewRecorder(2)
    sim = Simulator(rec)
    ctx = sim.get_mutable_context()
    uv = np.array([10.0, 20.0, 30.0, 40.0])
    rec.GetInputPort("light_uv").FixValue(ctx, uv)
    rec.GetInputPort("light_valid").FixValue(ctx, [1.0, 0.0])
    rec.GetInputPort("contour_measurement").FixValue(ctx, AbstractValue.Make(ContourMeasurement()))
    sim.AdvanceTo(0.2)
    assert rec.GetOutputPort("measure_request").Eval(ctx)[0] == 0.0  # a light is missing
    rec.GetInputPort("light_valid").FixValue(ctx, [1.0, 1.0])
    sim.AdvanceTo(0.3)
    assert rec.GetOutputPort("measure_request").Eval(ctx)[0] == 1.0
    assert rec.GetOutputPort("recorded").Eval(ctx)[0] == 0.0  # waiting for the measurement
    m, msim, mctx = _measurer()
    m.GetInputPort("color_image").FixValue(mctx, _ellipse_image(0.0))
    m.GetInputPort("measure_request").FixValue(mctx, [1.0])
    msim.AdvanceTo(0.0)
    rec.GetInputPort("contour_measurement").FixValue(ctx, AbstractValue.Make(m.measure(mctx)))
    sim.AdvanceTo(0.4)
    view = rec.GetOutputPort("reference_view").Eval(ctx)
    assert rec.GetOutputPort("recorded").Eval(ctx)[0] == 1.0 and view.recorded
    assert view.uv == pytest.approx(uv.reshape(2, 2))
    assert rec.GetOutputPort("measure_request").Eval(ctx)[0] == 0.0


def test_reference_view_is_recorded_with_four_lights_and_the_hidden_one_as_nan():
    rec = ReferenceViewRecorder(5, min_lights=4)
    sim = Simulator(rec)
    ctx = sim.get_mutable_context()
    uv = np.arange(10.0)
    rec.GetInputPort("light_uv").FixValue(ctx, uv)
    rec.GetInputPort("light_valid").FixValue(ctx, [1.0, 1.0, 0.0, 1.0, 0.0])
    rec.GetInputPort("contour_measurement").FixValue(ctx, AbstractValue.Make(ContourMeasurement()))
    sim.AdvanceTo(0.2)
    assert rec.GetOutputPort("measure_request").Eval(ctx)[0] == 0.0  # three lights: not enough
    rec.GetInputPort("light_valid").FixValue(ctx, [1.0, 1.0, 0.0, 1.0, 1.0])
    sim.AdvanceTo(0.3)
    assert rec.GetOutputPort("measure_request").Eval(ctx)[0] == 1.0
    m, msim, mctx = _measurer()
    m.GetInputPort("color_image").FixValue(mctx, _ellipse_image(0.0))
    m.GetInputPort("measure_request").FixValue(mctx, [1.0])
    msim.AdvanceTo(0.0)
    rec.GetInputPort("contour_measurement").FixValue(ctx, AbstractValue.Make(m.measure(mctx)))
    sim.AdvanceTo(0.4)
    view = rec.GetOutputPort("reference_view").Eval(ctx)
    assert view.recorded and np.isnan(view.uv[2]).all()
    assert view.uv[[0, 1, 3, 4]] == pytest.approx(uv.reshape(5, 2)[[0, 1, 3, 4]])


def test_a_script_composed_after_a_strategy_takes_over_from_its_final_command():
    """A stand-in strategy (a script that moves joint 5 and ends DONE) and, after it, a joint-4
    sweep started by the first one's `done`, both through a StageSequencer, logged as one phase."""
    b = DiagramBuilder()
    hold = b.AddSystem(ConstantVectorSource(np.concatenate([Q0, np.zeros(6)])))
    go = b.AddSystem(ConstantVectorSource([1.0]))
    first = b.AddSystem(
        JointScript(
            [ScriptMove(Phase.SERVO, np.deg2rad(30.0), joint=4, offset=np.deg2rad(10.0))], puma.LIMITS_RAD.copy()
        )
    )
    after = b.AddSystem(
        JointScript(joint_sweep(Phase.TANGENTIAL, 3, np.deg2rad(5.0), np.deg2rad(20.0)), puma.LIMITS_RAD.copy())
    )
    seq = b.AddSystem(StageSequencer(2))
    b.Connect(hold.get_output_port(), first.GetInputPort("q_from"))
    b.Connect(go.get_output_port(), first.GetInputPort("start"))
    b.Connect(first.GetOutputPort("joint_desired_state"), after.GetInputPort("q_from"))
    b.Connect(first.GetOutputPort("done"), after.GetInputPort("start"))
    for i, stage in enumerate((first, after)):
        b.Connect(stage.GetOutputPort("joint_desired_state"), seq.GetInputPort(f"joint_desired_state_{i}"))
        b.Connect(stage.GetOutputPort("phase"), seq.GetInputPort(f"phase_{i}"))
    log_q = b.AddSystem(VectorLogSink(12, 1.0 / 30.0))
    log_ph = b.AddSystem(VectorLogSink(1, 1.0 / 30.0))
    b.Connect(seq.GetOutputPort("joint_desired_state"), log_q.get_input_port())
    b.Connect(seq.GetOutputPort("phase"), log_ph.get_input_port())
    diagram = b.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(5.0)
    ctx = sim.get_context()
    q = log_q.FindLog(ctx).data()
    ph = log_ph.FindLog(ctx)
    names = [p["name"] for p in phase_intervals(ph.sample_times(), ph.data()[0], 5.0)]
    assert names == ["servo", "tangential", "done"]
    # The sweep happens about the first stage's final pose (joint 5 moved), continuously.
    assert np.max(q[4]) == pytest.approx(Q0[4] + np.deg2rad(10.0))
    assert np.max(q[3]) == pytest.approx(Q0[3] + np.deg2rad(5.0))
    assert np.min(q[3]) == pytest.approx(Q0[3] - np.deg2rad(5.0))
    assert np.max(np.abs(np.diff(q[:6], axis=1))) < np.deg2rad(1.5)
    assert q[:6, -1] == pytest.approx(Q0 + np.deg2rad([0, 0, 0, 0, 10, 0]))


def test_phase_intervals_keep_terminal_phases_as_instants():
    t = np.arange(6) / 10.0
    codes = [Phase.INIT.code, Phase.INIT.code, Phase.SWEEP.code, Phase.SWEEP.code, Phase.FAILED.code, Phase.FAILED.code]
    iv = phase_intervals(t, codes, 0.9)
    assert [(p["name"], p["start"], p["end"]) for p in iv] == [
        ("init", 0.0, 0.2),
        ("sweep", 0.2, 0.4),
        ("failed", 0.4, 0.4),
    ]
    assert phase_intervals(t[:2], codes[:2], 0.9)[-1]["end"] == 0.9


def test_reference_view_lights_are_averaged_over_step3s_frames():
    """At 5 grey levels of noise one frame's light projections scatter by ~0.1 px; the goal view
    averages them over the frames Step 3 averages, and drops a light valid in too few of them."""
    rec = ReferenceViewRecorder(3, min_lights=2)
    sim = Simulator(rec)
    ctx = sim.get_mutable_context()
    rng = np.random.default_rng(7)
    truth = np.array([[100.0, 50.0], [200.0, 60.0], [150.0, 120.0]])
    rec.GetInputPort("contour_measurement").FixValue(ctx, AbstractValue.Make(ContourMeasurement()))
    rec.GetInputPort("light_valid").FixValue(ctx, [1.0, 1.0, 1.0])
    rec.GetInputPort("light_uv").FixValue(ctx, truth.ravel())
    sim.AdvanceTo(0.0)  # the request is raised
    assert rec.GetOutputPort("measure_request").Eval(ctx)[0] == 1.0
    seen, frames = [], 24
    for k in range(frames):
        uv = truth + rng.normal(0.0, 0.1, truth.shape)
        rec.GetInputPort("light_uv").FixValue(ctx, uv.ravel())
        rec.GetInputPort("light_valid").FixValue(ctx, [1.0, 1.0, float(k < frames // 4)])
        sim.AdvanceTo((k + 1.01) / 30.0)  # the update at (k + 1) / 30 reads this frame
        seen.append(uv)
    m = _tangent_measurement_with_frames(frames)
    rec.GetInputPort("contour_measurement").FixValue(ctx, AbstractValue.Make(m))
    sim.AdvanceTo((frames + 1.01) / 30.0)
    view = rec.GetOutputPort("reference_view").Eval(ctx)
    assert view.recorded
    assert view.uv[:2] == pytest.approx(np.mean(seen, axis=0)[:2], abs=1e-9)
    assert np.abs(view.uv[:2] - truth[:2]).max() < 0.1  # one frame's scatter is 0.1 px
    assert np.isnan(view.uv[2]).all()  # valid in a quarter of the frames


def _tangent_measurement_with_frames(frames: int) -> ContourMeasurement:
    from tanview_drake.vision.contour_point import TangentMeasurement

    return ContourMeasurement(
        TangentMeasurement(np.array([320.0, 200.0]), np.array([1.0, 0.0]), 0.0, 0.01, 0.1, "head_top", frames=frames)
    )
