"""The whole re-orientation diagram: station + LightTracker + AffineEstimator + CEvaluator +
AdaptiveController + ContourPointMeasurer + ReorientationSupervisor, the joint scripts an
experiment composes around the strategy, and `run_reorientation`, which simulates it and returns
what happened. Ground truth is not read here (evaluation/reorientation.py does, afterwards)."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, VectorLogSink

from ..core import motion, puma
from ..systems.adaptive_controller import AdaptiveController
from ..systems.affine_estimator import AffineEstimator
from ..systems.c_evaluator import CEvaluator
from ..systems.contour_point_measurer import ContourPointMeasurer
from ..systems.image_noise import ImageNoise
from ..systems.joint_script import JointScript, ScriptMove, StageSequencer, add_command_switch, joint_sweep
from ..systems.light_tracker import LightTracker
from ..systems.phases import Phase, phase_intervals
from ..systems.port_types import ServoRecord
from ..systems.reference_view import ReferenceViewRecorder
from ..systems.reorientation_supervisor import ReorientationSupervisor, SupervisorParams
from ..vision import contour_point as tangent
from ..vision.image_scale import REFERENCE_OBJECT_PX, pixel_scale
from .faults_image import any_image_fault
from .light_projector import projector_source
from .scenario import Scenario
from .station import PlantState, has_tracker_view, make_station
from .tracking import add_light_tracking, image_output, make_image_faults, make_image_noise

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from pydrake.geometry import Meshcat
    from pydrake.systems.framework import Context, Diagram, LeafSystem, OutputPort

    from .station import CameraModel


def tangent_spec(s: Scenario, outline_sigma: bool = True) -> tangent.TangentSpec:
    """Image-measurement settings; pixel lengths are given for 480 rows and scale with the image
    (`vision.image_scale`). `outline_sigma`: `TangentSpec.outline_sigma`."""
    cp, e = s.contour_point, s.end_effector
    k = pixel_scale(s.camera.height)
    return tangent.TangentSpec(
        mode=cp.mode,
        point_px=list(cp.point_px),
        tangent_angle_deg=cp.tangent_angle_deg,
        half_window_px=cp.half_window_px * k,
        conic_half_arc_px=cp.conic_half_arc_px * k,
        # The windows follow the silhouette's size only for the ellipsoids it was measured on: a
        # mesh's silhouette area (a doll's limbs, a bunny's ears) says nothing of the curvature
        # around p, and growing the arc there tilted Step 3's conic (doll_head_right 0.03 -> 0.68 deg).
        reference_object_px=REFERENCE_OBJECT_PX * k if e.object.kind == "ellipsoids" else 0.0,
        refine_p_on_conic=e.object.kind == "ellipsoids",
        contour_sigma_px=max(1.0, 3.0 * k),
        max_conic_residual_px=max(0.3, 0.6 * k),
        object_rgb=tuple(e.object_rgba[:3]),
        exclude_rgb=(tuple(e.rod_rgba[:3]),),
        # The median over edge levels undoes RenderEngineVtk's FXAA blend of the limb's dim pixels
        # (TangentSpec.clean_floor_spread). RenderEngineGl point-samples, so its edge at the one
        # level is not biased and the median only adds the other levels' raster noise (GL: the
        # default's Step 3 tangent 0.094 -> 0.121 deg, camera_roll's run 0.038 -> 0.109 deg).
        clean_floor_levels=1 if s.camera.renderer == "gl" else tangent.TangentSpec.clean_floor_levels,
        unmix_outline=cp.unmix_outline,
        outline_sigma=outline_sigma,
    )


# The share of a joint servo's lag left when the arm counts as at rest for t0's view (Steps 2-3).
SETTLED_LAG = 0.01
# ... and the share left when a Step 8 probe may be measured without the lights being still (under
# image noise they never are): 0.29 s at the default 400, 40, under the 0.3 s measured there
# (SupervisorParams.step8_hold), which stands; kp 100, kd 8 waits 1.46 s, where 0.3 s left up to
# 0.66 of the lag (the bound of core.motion.servo_settle_time) when the view was probed.
STEP8_SETTLED_LAG = 0.02


def supervisor_params(
    s: Scenario, q_home: np.ndarray | None = None, use_reference_view: bool = False
) -> SupervisorParams:
    """The strategy's parameters from the scenario; `q_home`: where the strategy takes over."""
    st, c = s.strategy, s.controller
    return SupervisorParams(
        q_home=np.asarray(s.initial_q() if q_home is None else q_home, float),
        n_lights=len(s.end_effector.lights),
        joint_limits=puma.LIMITS_RAD.copy(),
        period=1.0 / s.camera.fps,
        control_period=c.period_s,
        residual=c.residual,
        tolerance=c.tolerance,
        consecutive=c.consecutive,
        max_updates=c.max_updates,
        at_joint_limit=c.at_joint_limit,
        aligned_joint5=float(s.nominal_q()[4]),
        move_fraction=st.move_fraction,
        sweep_amplitude=np.deg2rad(st.sweep_amplitude_deg),
        sweep_duration=st.sweep_duration_s,
        # The wait after the start move and after Step 2's sweep, before t0's view is taken: at least
        # until the joint servo's lag has decayed to 1 % (0.33 s at the default 400, 40, so the
        # 0.5 s of settle_s rules). A soft servo still swings there: kp 100, kd 8 (1.7 s) took t0's
        # lights and contour half a degree off the commanded pose, and the run ended 2.1 deg off.
        settle=max(st.settle_s, motion.servo_settle_time(s.kp, s.kd, remaining=SETTLED_LAG)),
        step8_range=np.deg2rad(st.step8_range_deg),
        step8_speed=np.deg2rad(st.step8_speed_deg_s),
        step8_hold=max(SupervisorParams.step8_hold, motion.servo_settle_time(s.kp, s.kd, remaining=STEP8_SETTLED_LAG)),
        restore_rounds=st.restore_rounds,
        restore_tolerance=st.restore_tolerance,
        use_reference_view=use_reference_view,
        # The frames the servo averages C over start once the arm's own joint servo has settled
        # after a step: a softer kp or kd waits longer (0.15 s at the default 400, 40).
        rest_settle=motion.servo_settle_time(s.kp, s.kd),
    )


# The accuracy experiment's move from the goal to a run's start: as fast as Step 8's moves between
# probes (`step8_fast_factor` x `step8_speed`), which the tracker follows, and well within the
# PUMA's joint speeds (3 rad/s in models/puma); it holds `step8_hold` afterwards, the arm's
# measured time to come to rest after a blend at that speed. At 30 deg/s with Step 2's 0.5 s
# settle the move and its hold took 0.8 s longer, and as the controller's 1 Hz updates come at
# whole seconds, a run 0.9 s longer on average over the accuracy experiment's 20 starts.
START_MOVE_SPEED = np.deg2rad(60.0)
# The 30 Hz logs a run keeps (`ReorientationDiagram.logs`). A log costs its port's evaluation at every
# frame: C1, C2 (Theorem 1) are computed for the logs alone at the frames the controller does not
# read them (29 of 30), so a run that draws no plots of them (an accuracy trial) keeps only what
# its evaluation reads: `RUN_LOGS`.
LOG_NAMES = ("phase", "c_functions", "signed_residuals", "command", "plant_state", "servo_record")
RUN_LOGS = ("phase", "plant_state", "servo_record")
# Tangential viewpoint control after Step 8 (and its comparison sweep): slow enough that the
# views along it can be sampled densely at the camera's rate.
TANGENTIAL_SPEED = np.deg2rad(10.0)


@dataclass
class ReorientationDiagram:
    diagram: object
    station: object
    camera: object
    tracker: LightTracker
    estimator: AffineEstimator
    evaluator: CEvaluator
    controller: AdaptiveController
    supervisor: ReorientationSupervisor
    measurer: ContourPointMeasurer
    sequencer: StageSequencer
    q0: np.ndarray  # the pose the run starts in
    before: JointScript | None = None  # the stage before the strategy, if any
    after: JointScript | None = None  # the stage after it, if any
    reference: ReferenceViewRecorder | None = None
    logs: dict = field(default_factory=dict)
    image_noise: ImageNoise | None = None


def after_strategy_moves(
    tangential_range_deg: float = 0.0, comparison_range_deg: float = 0.0, comparison_joint: int = 4
) -> list[ScriptMove]:
    """Tangential viewpoint control after Step 8 (joint 4, normal to T_p(S): q4r -> q4r - range ->
    q4r + range -> q4r), then, for comparison, the same on a joint that is not (index)."""
    moves: list[ScriptMove] = []
    if tangential_range_deg > 0:
        moves += joint_sweep(Phase.TANGENTIAL, 3, np.deg2rad(tangential_range_deg), TANGENTIAL_SPEED)
        if comparison_range_deg > 0:
            moves += joint_sweep(Phase.COMPARISON, comparison_joint, np.deg2rad(comparison_range_deg), TANGENTIAL_SPEED)
    return moves


def _contour_image_path(
    builder: DiagramBuilder, s: Scenario, station: Diagram, light_uv_true: OutputPort | None
) -> OutputPort:
    """Step 3's image when the station has a tracker view: its `contour_image` through the same
    noise and image faults as the tracker's frame. Both are pure functions of (seed, frame time),
    so at a frame both readers see the same draw; the pass runs only when Step 3 reads."""
    noise = builder.AddSystem(make_image_noise(s))
    noise.set_name("contour_image_noise")
    builder.Connect(station.GetOutputPort("contour_image"), noise.GetInputPort("color_image"))
    image = noise.GetOutputPort("color_image")
    faults = make_image_faults(s)
    if faults is not None:
        builder.AddSystem(faults)
        faults.set_name("contour_image_faults")
        builder.Connect(image, faults.GetInputPort("color_image"))
        if light_uv_true is not None:
            builder.Connect(light_uv_true, faults.GetInputPort("light_uv_true"))
        image = faults.GetOutputPort("color_image")
    return image


def build_reorientation_diagram(
    s: Scenario,
    meshcat: Meshcat | None = None,
    q_home: np.ndarray | None = None,
    run_start: np.ndarray | None = None,
    tangential_range_deg: float = 0.0,
    light_source: Callable[[DiagramBuilder, Diagram, CameraModel], LeafSystem] | None = None,
    diagram_hook: Callable[[DiagramBuilder, ReorientationDiagram], None] | None = None,
    supervisor_overrides: dict | None = None,
    comparison_range_deg: float = 0.0,
    comparison_joint: int = 4,
    log_names: Sequence[str] = LOG_NAMES,
    step3_outline_sigma: bool = True,
) -> ReorientationDiagram:
    """Wire the strategy, and the stages composed around it. `q_home`: the pose the run starts
    in. `run_start` (accuracy runs): record the view at `q_home` first (lights and contour
    tangent), move to `run_start`, and let the strategy drive back to that view.
    `tangential_range_deg` / `comparison_range_deg` (explore): the motions after Step 8.
    `light_source`, if given, is a callable (builder, station, camera) -> system with outputs
    `light_uv` and `light_valid` that replaces the rendered tracker (the `--camera projected`
    studies); Step 3 still measures the rendered image. `diagram_hook(builder, d)`, if given, is
    called with the ReorientationDiagram (diagram still None) before the diagram is built, to add
    visualisation systems. `log_names`: the 30 Hz logs to keep, of `LOG_NAMES` ("phase" and
    "servo_record" are always kept: the run's record is read from them). `step3_outline_sigma`:
    `TangentSpec.outline_sigma` (a trial whose record reads no Step 3 uncertainty skips it)."""
    unknown = set(log_names) - set(LOG_NAMES)
    if unknown:
        raise ValueError(f"unknown logs {sorted(unknown)}; choose from {', '.join(LOG_NAMES)}")
    builder = DiagramBuilder()
    # The rendered tracker's frames show the object coarser than Step 3's (`make_station`).
    tracker_view = light_source is None
    station, cam = make_station(s, meshcat=meshcat, tracker_view=tracker_view)
    builder.AddSystem(station)
    q0 = np.asarray(s.initial_q() if q_home is None else q_home, float)
    n = len(s.end_effector.lights)
    period = 1.0 / s.camera.fps
    # The image the strategy sees: one noisy frame per camera tick, read by the tracker and by
    # Step 3 alike.
    # An occluder (issue 14, fault 3) is part of the simulated world: it knows where the light it
    # hides is, from the true projections (noise-free); the strategy still sees only the image.
    truth = None
    if any_image_fault(s.faults.occlusion, s.faults.reflection):
        truth = projector_source(s, 0.0, s.seed)(builder, station, cam)
        truth.set_name("occluder_light_truth")
        truth = truth.GetOutputPort("light_uv")
    image_noise, tracker = add_light_tracking(
        builder, s, station.GetOutputPort("color_image"), tracker=light_source is None, light_uv_true=truth
    )
    image = image_output(builder, image_noise)
    contour_image = image
    if has_tracker_view(s, tracker_view):
        contour_image = _contour_image_path(builder, s, station, truth)
    if light_source is not None:
        tracker = light_source(builder, station, cam)
    tracker.set_name("light_tracker")
    estimator = builder.AddSystem(AffineEstimator(n, period=period))
    evaluator = builder.AddSystem(CEvaluator(s.controller.residual, n_lights=n))
    c = s.controller
    controller = builder.AddSystem(
        AdaptiveController(
            period=c.period_s,
            probe_step=np.deg2rad(c.probe_deg),
            max_step=np.deg2rad(c.max_step_deg),
            min_update_step=np.deg2rad(c.min_update_deg),
            max_condition=c.max_condition,
        )
    )
    params = supervisor_params(s, q0 if run_start is None else run_start, use_reference_view=run_start is not None)
    if supervisor_overrides:
        params = dataclasses.replace(params, **supervisor_overrides)
    supervisor = builder.AddSystem(ReorientationSupervisor(params))
    measurer = builder.AddSystem(ContourPointMeasurer(tangent_spec(s, step3_outline_sigma), period=period))
    for sys_, name in (
        (estimator, "affine_estimator"),
        (evaluator, "c_evaluator"),
        (controller, "adaptive_controller"),
        (supervisor, "reorientation_supervisor"),
        (measurer, "contour_point_measurer"),
    ):
        sys_.set_name(name)

    for port in ("light_uv", "light_valid"):
        builder.Connect(tracker.GetOutputPort(port), estimator.GetInputPort(port))
        builder.Connect(tracker.GetOutputPort(port), supervisor.GetInputPort(port))
    builder.Connect(supervisor.GetOutputPort("recording"), estimator.GetInputPort("recording"))
    if light_source is None:  # the rendered tracker measures the light radius the residuals are judged in
        builder.Connect(tracker.GetOutputPort("light_radius_px"), estimator.GetInputPort("light_radius_px"))
        builder.Connect(tracker.GetOutputPort("light_radius_px"), supervisor.GetInputPort("light_radius_px"))
        for port in ("light_partner", "light_pair_uv", "light_pair_weight"):  # two lights merged (issue 14)
            builder.Connect(tracker.GetOutputPort(port), estimator.GetInputPort(port))
            builder.Connect(tracker.GetOutputPort(port), evaluator.GetInputPort(port))
    for port in ("projection", "projection_valid"):
        builder.Connect(estimator.GetOutputPort(port), evaluator.GetInputPort(port))
        builder.Connect(estimator.GetOutputPort(port), supervisor.GetInputPort(port))
    builder.Connect(estimator.GetOutputPort("frame_status"), supervisor.GetInputPort("frame_status"))
    builder.Connect(estimator.GetOutputPort("affine_frame"), supervisor.GetInputPort("affine_frame"))
    if light_source is None:
        builder.Connect(estimator.GetOutputPort("affine_frame"), tracker.GetInputPort("affine_frame"))
    for port in ("tangent_plane", "tangent_plane_valid"):
        builder.Connect(supervisor.GetOutputPort(port), evaluator.GetInputPort(port))
    # Π(0) and Π(t) on the lights both views see (the evaluator's docstring).
    for port in ("light_uv", "light_valid"):
        builder.Connect(tracker.GetOutputPort(port), evaluator.GetInputPort(port))
    for port in ("rejected_lights", "affine_frame"):
        builder.Connect(estimator.GetOutputPort(port), evaluator.GetInputPort(port))
    builder.Connect(supervisor.GetOutputPort("initial_view"), evaluator.GetInputPort("initial_view"))
    # The controller steps from C's mean over the frames at rest before its update (the supervisor
    # keeps them), not from one frame's: where the lights are a few pixels across one frame's C
    # moves by more than the tolerance at a still pose.
    builder.Connect(supervisor.GetOutputPort("control_vector_at_rest"), controller.GetInputPort("control_vector"))
    builder.Connect(evaluator.GetOutputPort("control_vector"), supervisor.GetInputPort("control_vector"))
    builder.Connect(supervisor.GetOutputPort("servo_enable"), controller.GetInputPort("enable"))
    builder.Connect(controller.GetOutputPort("joint_offsets"), supervisor.GetInputPort("joint_offsets"))
    builder.Connect(controller.GetOutputPort("controller_updates"), supervisor.GetInputPort("controller_updates"))
    builder.Connect(controller.GetOutputPort("at_limit"), supervisor.GetInputPort("at_limit"))
    builder.Connect(supervisor.GetOutputPort("offset_limits"), controller.GetInputPort("offset_limits"))
    builder.Connect(controller.GetOutputPort("held_updates"), supervisor.GetInputPort("controller_held"))
    builder.Connect(controller.GetOutputPort("gave_up"), supervisor.GetInputPort("controller_gave_up"))
    builder.Connect(controller.GetOutputPort("remeasured_updates"), supervisor.GetInputPort("controller_remeasured"))
    builder.Connect(controller.GetOutputPort("jacobian"), supervisor.GetInputPort("controller_jacobian"))
    builder.Connect(supervisor.GetOutputPort("initial_jacobian"), controller.GetInputPort("initial_jacobian"))
    builder.Connect(contour_image, measurer.GetInputPort("color_image"))
    builder.Connect(measurer.GetOutputPort("contour_measurement"), supervisor.GetInputPort("contour_measurement"))

    # The stages of the run, in order: [record the reference and move to the start], the strategy,
    # [the motions after Step 8]. Each takes over from the previous one's command.
    stages = []
    before = after = reference = None
    if run_start is not None:
        if not puma.within_limits(np.asarray(run_start, float), params.limit_margin).all():
            raise ValueError("the run's start pose is outside the joint limits")
        reference = builder.AddSystem(ReferenceViewRecorder(n, period=period, min_lights=params.min_lights))
        reference.set_name("reference_view_recorder")
        for port in ("light_uv", "light_valid"):
            builder.Connect(tracker.GetOutputPort(port), reference.GetInputPort(port))
        builder.Connect(measurer.GetOutputPort("contour_measurement"), reference.GetInputPort("contour_measurement"))
        builder.Connect(reference.GetOutputPort("reference_view"), supervisor.GetInputPort("reference_view"))
        requests = builder.AddSystem(Adder(2, 1))
        requests.set_name("measure_requests")
        builder.Connect(reference.GetOutputPort("measure_request"), requests.get_input_port(0))
        builder.Connect(supervisor.GetOutputPort("measure_request"), requests.get_input_port(1))
        builder.Connect(requests.get_output_port(), measurer.GetInputPort("measure_request"))
        before = builder.AddSystem(
            JointScript(
                [
                    ScriptMove(
                        Phase.MOVE_TO_START,
                        START_MOVE_SPEED,
                        target=tuple(np.asarray(run_start, float)),
                        settle=params.step8_hold,
                    )
                ],
                params.joint_limits,
                params.limit_margin,
                period,
                waiting_phase=Phase.RECORD_REFERENCE,
            )
        )
        before.set_name("move_to_start")
        hold = builder.AddSystem(ConstantVectorSource(np.concatenate([q0, np.zeros(6)])))
        builder.Connect(hold.get_output_port(), before.GetInputPort("q_from"))
        builder.Connect(reference.GetOutputPort("recorded"), before.GetInputPort("start"))
        builder.Connect(before.GetOutputPort("done"), supervisor.GetInputPort("start"))
        stages.append(before)
    else:
        builder.Connect(supervisor.GetOutputPort("measure_request"), measurer.GetInputPort("measure_request"))
        go = builder.AddSystem(ConstantVectorSource([1.0]))
        builder.Connect(go.get_output_port(), supervisor.GetInputPort("start"))
    stages.append(supervisor)
    moves = after_strategy_moves(tangential_range_deg, comparison_range_deg, comparison_joint)
    if moves:
        after = builder.AddSystem(JointScript(moves, params.joint_limits, params.limit_margin, period))
        after.set_name("tangential_motion")
        builder.Connect(supervisor.GetOutputPort("joint_desired_state"), after.GetInputPort("q_from"))
        builder.Connect(supervisor.GetOutputPort("done"), after.GetInputPort("start"))
        stages.append(after)
    sequencer = builder.AddSystem(StageSequencer(len(stages)))
    sequencer.set_name("stage_sequencer")
    for i, stage in enumerate(stages):
        builder.Connect(stage.GetOutputPort("joint_desired_state"), sequencer.GetInputPort(f"joint_desired_state_{i}"))
        builder.Connect(stage.GetOutputPort("phase"), sequencer.GetInputPort(f"phase_{i}"))
    command = add_command_switch(builder, sequencer, [st.GetOutputPort("joint_desired_state") for st in stages])
    builder.Connect(command.get_output_port(), station.GetInputPort("joint_desired_state"))

    # Rows of the `plant_state` log are laid out as `PlantState`: PlantState(data).q5 is joint 5's
    # angle at every sample.
    assert station.GetOutputPort("plant_state").size() == len(PlantState.get_fields())
    logs = {}
    keep = {"phase", "servo_record", *log_names}
    for name, port in (
        ("phase", sequencer.GetOutputPort("phase")),
        ("c_functions", evaluator.GetOutputPort("c_functions")),
        ("signed_residuals", evaluator.GetOutputPort("signed_residuals")),
        ("command", sequencer.GetOutputPort("joint_desired_state")),
        ("plant_state", station.GetOutputPort("plant_state")),
        ("servo_record", supervisor.GetOutputPort("servo_record")),
    ):
        if name not in keep:
            continue
        sink = builder.AddSystem(VectorLogSink(port.size(), period))
        sink.set_name(f"log_{name}")
        builder.Connect(port, sink.get_input_port())
        logs[name] = sink
    d = ReorientationDiagram(
        None,
        station,
        cam,
        tracker,
        estimator,
        evaluator,
        controller,
        supervisor,
        measurer,
        sequencer,
        q0,
        before,
        after,
        reference,
        logs,
        image_noise,
    )
    if diagram_hook is not None:
        diagram_hook(builder, d)
    d.diagram = builder.Build()
    d.diagram.set_name("reorientation")
    return d


def initial_context(d: ReorientationDiagram, q0: np.ndarray) -> object:
    context = d.diagram.CreateDefaultContext()
    plant = d.station.GetSubsystemByName("plant")
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), np.asarray(q0, float))
    return context


def simulate(
    d: ReorientationDiagram,
    q0: np.ndarray,
    max_time: float = 120.0,
    check_every: float = 0.5,
    on_progress: Callable[[float, str], None] | None = None,
    realtime_rate: float | None = None,
) -> tuple[Simulator, Context]:
    """Advance until the run is done or failed (its `phase`, looked at every camera frame; or
    max_time). Returns (simulator, context). `on_progress(t, phase name)` every `check_every`
    simulated seconds and at the end. `realtime_rate` (e.g. 1.0 when someone watches in
    Meshcat) paces the simulation; None = as fast as possible."""
    sim = Simulator(d.diagram, initial_context(d, q0))
    if realtime_rate is not None:
        sim.set_target_realtime_rate(float(realtime_rate))
    sim.Initialize()
    ctx = sim.get_mutable_context()
    phase_port = d.sequencer.GetOutputPort("phase")
    seq_ctx = d.sequencer.GetMyContextFromRoot(ctx)
    # Frame by frame, at the camera's own event times (k periods, as Drake's periodic events):
    # the run stops at the frame after the strategy's last. 0.5 s chunks ran on past it by up to
    # 0.5 s of frames nobody used (rendered and tracked in a rendered run): 0.07 s on the default
    # runs, whose Step 8 ended at x.43 s, 0.47 s once it ends at x.03 s (README, "Trial cost").
    period = d.supervisor.p.period
    terminal = {p.code for p in Phase if p.terminal}
    t, k, reported = 0.0, 0, 0.0
    while t < max_time:
        k += 1
        t = min(k * period, max_time)
        # Not `interruptible`: that checks Python's signals at every 2 ms plant step (taking the
        # GIL each time). Ctrl-C is still seen in the Python systems' callbacks and here, between
        # frames.
        sim.AdvanceTo(t, interruptible=False)
        code = round(phase_port.Eval(seq_ctx)[0])
        if on_progress is not None and (code in terminal or t >= max_time or t - reported >= check_every - 1e-9):
            reported = t
            on_progress(t, Phase.from_code(code).key)
        if code in terminal:
            break
    return sim, ctx


def image_of(d: ReorientationDiagram, context: Context) -> np.ndarray:
    """The camera image at the context's state (rendered now; for reports and evaluation), with
    the object as Step 3 sees it."""
    st_ctx = d.station.GetMyContextFromRoot(context)
    return np.array(d.station.GetOutputPort("contour_image").Eval(st_ctx).data, copy=True)


def plant_positions(d: ReorientationDiagram, context: Context) -> np.ndarray:
    plant = d.station.GetSubsystemByName("plant")
    return plant.GetPositions(plant.GetMyContextFromRoot(context))


def time_budget(d: ReorientationDiagram) -> float:
    """Simulated time the run of `d` may take (strategy_time_budget of its parts)."""
    return strategy_time_budget(d.supervisor.p, d.controller.params.hold_periods, d.q0, d.before, d.after)


def strategy_time_budget(
    p: SupervisorParams,
    hold_periods: int,
    q0: np.ndarray,
    before: JointScript | None = None,
    after: JointScript | None = None,
) -> float:
    """Simulated time a run may take: Step 2's sweep, Steps 4-7's update budget, Step 8's probes
    (each at most one step8_range move), the stages composed around the strategy, and slack for
    Steps 1 and 3 and the settles. Needs no diagram, so a scenario's check can ask it first."""
    t = p.sweep_duration + 15 + p.max_updates * p.control_period + p.step8_time_bound() + 8
    # Periods without a control vector are not updates: the controller's hold and return after a
    # step that hid the lights (core/broyden.py) can follow every update.
    t += p.max_updates * (hold_periods + 1) * p.control_period
    # Steps 4-7's own moves: the return to the best pose, and the half turn of joint 6 to the other
    # solution followed by a second servo run with its own budget (issue 14 fault 5).
    t += motion.blend_time(np.pi, p.servo_move_speed) + p.settle + p.control_period
    if p.at_joint_limit == "other_solution":
        t += motion.blend_time(np.pi, p.servo_move_speed) + p.settle + p.control_period
        t += p.max_updates * p.control_period
    for script in (before, after):
        if script is not None:
            t += script.duration_bound(q0 if script is before else p.q_home)
    return t


def servo_history(records: np.ndarray) -> list[tuple[float, float, float, float, float]]:
    """Steps 4-7 as the supervisor judged them, one (t, y1, y2, q5, q6) row per control update,
    from the logged `servo_record` (each record is held, hence logged, until the next update)."""
    rows, last = [], None
    fields = ServoRecord.get_fields()
    for r in records.T:
        rec = dict(zip(fields, r, strict=False))
        if not np.isfinite(rec["update"]) or rec["update"] == last:
            continue
        last = rec["update"]
        rows.append((float(rec["t"]), float(rec["y1"]), float(rec["y2"]), float(rec["q5"]), float(rec["q6"])))
    return rows


def best_servo(sup: object) -> dict | None:
    """Steps 4-7's best pose: the lowest |y| measured and the joints it was measured at (deg)."""
    if not sup.best:
        return None
    err, q, t = sup.best
    return {"error": float(err), "joints_deg": np.degrees(np.asarray(q, float)).tolist(), "t_s": float(t)}


def run_reorientation(
    s: Scenario,
    meshcat: Meshcat | None = None,
    q0: np.ndarray | None = None,
    run_start: np.ndarray | None = None,
    tangential_range_deg: float = 0.0,
    light_source: Callable[[DiagramBuilder, Diagram, CameraModel], LeafSystem] | None = None,
    max_time: float | None = None,
    on_progress: Callable[[float, str], None] | None = None,
    keep_images: bool = True,
    diagram_hook: Callable[[DiagramBuilder, ReorientationDiagram], None] | None = None,
    after_run: Callable[[ReorientationDiagram, Context], None] | None = None,
    before_run: Callable[[ReorientationDiagram], None] | None = None,
    realtime_rate: float | None = None,
    supervisor_overrides: dict | None = None,
    comparison_range_deg: float = 0.0,
    comparison_joint: int = 4,
    log_names: Sequence[str] = LOG_NAMES,
    step3_outline_sigma: bool = True,
) -> dict:
    """Run Steps 1–8 on scenario `s` (and the stages composed around them, see
    `build_reorientation_diagram`) and return what happened: the supervisor's record and the logs.
    Ground-truth figures are not computed here: `evaluation.reorientation.evaluate_run(s, result)`
    adds them afterwards. `before_run(d)` is called just before the simulation starts (e.g. to
    start a recording); `realtime_rate` is passed to `simulate`; `log_names` and
    `step3_outline_sigma` to `build_reorientation_diagram`."""
    q0 = s.initial_q() if q0 is None else np.asarray(q0, float)
    d = build_reorientation_diagram(
        s,
        meshcat,
        q_home=q0,
        run_start=run_start,
        tangential_range_deg=tangential_range_deg,
        light_source=light_source,
        diagram_hook=diagram_hook,
        supervisor_overrides=supervisor_overrides,
        comparison_range_deg=comparison_range_deg,
        comparison_joint=comparison_joint,
        log_names=log_names,
        step3_outline_sigma=step3_outline_sigma,
    )
    if max_time is None:
        max_time = time_budget(d)
    wall0 = time.perf_counter()
    image0 = None
    if keep_images:
        image0 = image_of(d, initial_context(d, q0))
    if before_run is not None:
        before_run(d)
    sim, ctx = simulate(d, q0, max_time=max_time, on_progress=on_progress, realtime_rate=realtime_rate)
    wall = time.perf_counter() - wall0
    if after_run is not None:
        after_run(d, ctx)
    sup = d.supervisor.state(d.supervisor.GetMyContextFromRoot(ctx))
    seq_ctx = d.sequencer.GetMyContextFromRoot(ctx)
    run_phase = Phase.from_code(d.sequencer.GetOutputPort("phase").Eval(seq_ctx)[0])
    t_end = ctx.get_time()
    logs = {k: (v.FindLog(ctx).sample_times().copy(), v.FindLog(ctx).data().copy()) for k, v in d.logs.items()}
    # The sinks publish before the updates of their tick: a value logged at t was set at t - period.
    t_ph, codes = logs["phase"]
    period = d.supervisor.p.period
    phases = phase_intervals(np.maximum(0.0, t_ph - period), codes[0], t_end) if t_ph.size else []
    if not phases or phases[-1]["name"] != run_phase.key:  # entered after the last sample
        if phases:
            phases[-1]["end"] = float(t_end)
        t_in = sup.phase_t0 if run_phase is sup.phase else t_end
        phases.append({"name": run_phase.key, "start": float(t_in), "end": float(t_in)})
    records = logs["servo_record"][1]
    final_record = d.supervisor.GetOutputPort("servo_record").Eval(d.supervisor.GetMyContextFromRoot(ctx))
    history = servo_history(np.column_stack([records, final_record]))
    q_final = plant_positions(d, ctx)
    command = d.sequencer.GetOutputPort("joint_desired_state").Eval(seq_ctx)[:6]
    result = {
        "converged": sup.phase is Phase.DONE,
        "phase": run_phase.key,
        "reason": sup.reason,
        "phases": phases,
        "control_updates": len(history),
        "sim_time_s": float(t_end),
        "wall_time_s": float(wall),
        "residual": s.controller.residual,
        "final_joints_deg": np.degrees(q_final).tolist(),
        "final_command_deg": np.degrees(command).tolist(),
        "tangent_fit": dict(sup.tangent_fit),
        "step8": dict(sup.step8),
        "history": history,
        "q0_deg": np.degrees(q0).tolist(),
        "best_servo": best_servo(sup),
    }
    ev_ctx = d.evaluator.GetMyContextFromRoot(ctx)
    for key, name in (("final_C", "c_functions"), ("final_s", "signed_residuals")):
        if name in logs:  # the last frame's value, as logged
            v = logs[name][1]
            result[key] = v[:, -1].tolist() if v.size else [float("nan")] * 2
        else:
            result[key] = np.asarray(d.evaluator.GetOutputPort(name).Eval(ev_ctx), float).tolist()
    result["_logs"] = logs
    result["_diagram"] = d
    result["_context"] = ctx
    if keep_images:
        result["_image0"] = image0
        result["_image_final"] = image_of(d, ctx)
    return result


def public(result: dict) -> dict:
    """The JSON-serialisable part of a result."""
    return {k: v for k, v in result.items() if not k.startswith("_")}


__all__ = [
    "build_reorientation_diagram",
    "run_reorientation",
    "simulate",
    "public",
    "supervisor_params",
    "tangent_spec",
    "after_strategy_moves",
    "strategy_time_budget",
    "time_budget",
    "LOG_NAMES",
    "RUN_LOGS",
]
