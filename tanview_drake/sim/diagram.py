"""The whole re-orientation diagram: station + LightTracker + AffineEstimator + CEvaluator +
AdaptiveController + ReorientationSupervisor, and `run_reorientation`, which simulates it and
returns what happened, with ground-truth figures computed afterwards for evaluation."""
import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import VectorLogSink

from ..evaluation import ground_truth
from ..core import puma
from ..vision import contour_point as tangent
from ..systems.adaptive_controller import AdaptiveController
from ..systems.affine_estimator import AffineEstimator
from ..systems.c_evaluator import CEvaluator
from ..systems.image_noise import ImageNoise
from ..systems.light_tracker import LightTracker
from ..systems.reorientation_supervisor import PHASES, ReorientationSupervisor, SupervisorParams
from .scenario import Scenario
from .station import PlantState, make_station
from .tracking import add_light_tracking


def tangent_spec(s: Scenario) -> tangent.TangentSpec:
    """Image-measurement settings; pixel lengths are given for 480 rows and scale with the image."""
    cp, e = s.contour_point, s.end_effector
    k = s.camera.height / 480.0
    return tangent.TangentSpec(mode=cp.mode, point_px=list(cp.point_px), tangent_angle_deg=cp.tangent_angle_deg,
                               half_window_px=cp.half_window_px * k, conic_half_arc_px=cp.conic_half_arc_px * k,
                               contour_sigma_px=max(1.0, 3.0 * k), max_conic_residual_px=max(0.3, 0.6 * k),
                               object_rgb=tuple(e.object_rgba[:3]),
                               exclude_rgb=(tuple(e.rod_rgba[:3]),))


def supervisor_params(s: Scenario, q_home=None, run_start=None, tangential_range_deg: float = 0.0) -> SupervisorParams:
    st, c = s.strategy, s.controller
    return SupervisorParams(
        q_home=np.asarray(s.initial_q() if q_home is None else q_home, float),
        n_lights=len(s.end_effector.lights), joint_limits=puma.LIMITS_RAD.copy(),
        period=1.0 / s.camera.fps, control_period=c.period_s, residual=c.residual,
        tolerance=c.tolerance, consecutive=c.consecutive, max_updates=c.max_updates,
        move_fraction=st.move_fraction, sweep_amplitude=np.deg2rad(st.sweep_amplitude_deg),
        sweep_duration=st.sweep_duration_s, settle=st.settle_s,
        step8_range=np.deg2rad(st.step8_range_deg), step8_speed=np.deg2rad(st.step8_speed_deg_s),
        tangent_spec=tangent_spec(s), image_noise_std=s.image_noise_std, seed=s.seed,
        record_reference=run_start is not None,
        q_run_start=None if run_start is None else np.asarray(run_start, float),
        tangential_range=np.deg2rad(tangential_range_deg))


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
    logs: dict = field(default_factory=dict)
    image_noise: ImageNoise | None = None


def build_reorientation_diagram(s: Scenario, meshcat=None, q_home=None, run_start=None,
                                tangential_range_deg: float = 0.0, light_source=None,
                                diagram_hook=None, supervisor_overrides=None) -> ReorientationDiagram:
    """Wire the strategy. `light_source`, if given, is a callable (builder, station, camera) ->
    system with outputs `light_uv` and `light_valid` that replaces the rendered tracker (the
    `--camera projected` studies); the supervisor still reads the rendered image in Step 3.
    `diagram_hook(builder, d)`, if given, is called with the ReorientationDiagram (diagram still
    None) before the diagram is built, to add visualisation systems."""
    builder = DiagramBuilder()
    station, cam = make_station(s, meshcat=meshcat)
    builder.AddSystem(station)
    n = len(s.end_effector.lights)
    # One noisy frame per camera tick, read by the tracker and by Step 3 alike.
    image_noise, tracker = add_light_tracking(builder, s, station.GetOutputPort("color_image"),
                                              tracker=light_source is None)
    if light_source is not None:
        tracker = light_source(builder, station, cam)
        tracker.set_name("light_tracker")
    estimator = builder.AddSystem(AffineEstimator(n, period=1.0 / s.camera.fps))
    evaluator = builder.AddSystem(CEvaluator(s.controller.residual))
    c = s.controller
    controller = builder.AddSystem(AdaptiveController(
        period=c.period_s, probe_step=np.deg2rad(c.probe_deg), max_step=np.deg2rad(c.max_step_deg),
        min_update_step=np.deg2rad(c.min_update_deg), max_condition=c.max_condition))
    params = supervisor_params(s, q_home, run_start, tangential_range_deg)
    if supervisor_overrides:
        params = dataclasses.replace(params, **supervisor_overrides)
    supervisor = builder.AddSystem(ReorientationSupervisor(params))
    for sys_, name in ((estimator, "affine_estimator"), (evaluator, "c_evaluator"),
                       (controller, "adaptive_controller"), (supervisor, "reorientation_supervisor")):
        sys_.set_name(name)

    for port in ("light_uv", "light_valid"):
        builder.Connect(tracker.GetOutputPort(port), estimator.GetInputPort(port))
        builder.Connect(tracker.GetOutputPort(port), supervisor.GetInputPort(port))
    builder.Connect(supervisor.GetOutputPort("recording"), estimator.GetInputPort("recording"))
    for port in ("projection", "projection_valid"):
        builder.Connect(estimator.GetOutputPort(port), evaluator.GetInputPort(port))
        builder.Connect(estimator.GetOutputPort(port), supervisor.GetInputPort(port))
    builder.Connect(estimator.GetOutputPort("frame_status"), supervisor.GetInputPort("frame_status"))
    builder.Connect(estimator.GetOutputPort("affine_frame"), supervisor.GetInputPort("affine_frame"))
    if light_source is None:
        builder.Connect(estimator.GetOutputPort("affine_frame"), tracker.GetInputPort("affine_frame"))
    for port in ("tangent_plane", "tangent_plane_valid"):
        builder.Connect(supervisor.GetOutputPort(port), evaluator.GetInputPort(port))
    builder.Connect(evaluator.GetOutputPort("control_vector"), controller.GetInputPort("control_vector"))
    builder.Connect(evaluator.GetOutputPort("control_vector"), supervisor.GetInputPort("control_vector"))
    builder.Connect(supervisor.GetOutputPort("servo_enable"), controller.GetInputPort("enable"))
    builder.Connect(controller.GetOutputPort("joint_offsets"), supervisor.GetInputPort("joint_offsets"))
    builder.Connect(controller.GetOutputPort("controller_updates"), supervisor.GetInputPort("controller_updates"))
    builder.Connect(image_noise.GetOutputPort("color_image"), supervisor.GetInputPort("color_image"))
    builder.Connect(supervisor.GetOutputPort("joint_desired_state"), station.GetInputPort("joint_desired_state"))

    # Rows of the `plant_state` log are laid out as `PlantState`: PlantState(data).q5 is joint 5's
    # angle at every sample.
    assert station.GetOutputPort("plant_state").size() == len(PlantState.get_fields())
    logs = {}
    period = 1.0 / s.camera.fps
    for name, port in (("phase", supervisor.GetOutputPort("phase")),
                       ("c_functions", evaluator.GetOutputPort("c_functions")),
                       ("signed_residuals", evaluator.GetOutputPort("signed_residuals")),
                       ("command", supervisor.GetOutputPort("joint_desired_state")),
                       ("plant_state", station.GetOutputPort("plant_state"))):
        sink = builder.AddSystem(VectorLogSink(port.size(), period))
        sink.set_name(f"log_{name}")
        builder.Connect(port, sink.get_input_port())
        logs[name] = sink
    d = ReorientationDiagram(None, station, cam, tracker, estimator, evaluator, controller, supervisor, logs,
                             image_noise)
    if diagram_hook is not None:
        diagram_hook(builder, d)
    d.diagram = builder.Build()
    d.diagram.set_name("reorientation")
    return d


def initial_context(d: ReorientationDiagram, q0) -> object:
    context = d.diagram.CreateDefaultContext()
    plant = d.station.GetSubsystemByName("plant")
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), np.asarray(q0, float))
    return context


def simulate(d: ReorientationDiagram, q0, max_time: float = 120.0, check_every: float = 0.5,
             on_progress=None, realtime_rate: float | None = None):
    """Advance until the supervisor is done or failed (or max_time). Returns (simulator, context).
    `realtime_rate` (e.g. 1.0 when someone watches in Meshcat) paces the simulation; None = as fast
    as possible."""
    sim = Simulator(d.diagram, initial_context(d, q0))
    if realtime_rate is not None:
        sim.set_target_realtime_rate(float(realtime_rate))
    sim.Initialize()
    ctx = sim.get_mutable_context()
    sup_ctx = d.supervisor.GetMyContextFromRoot(ctx)
    t = 0.0
    while t < max_time:
        t = min(t + check_every, max_time)
        sim.AdvanceTo(t)
        phase = d.supervisor.GetOutputPort("supervisor_state").Eval(sup_ctx).phase
        if on_progress is not None:
            on_progress(t, phase)
        if phase in ("done", "failed"):
            break
    return sim, ctx


def image_of(d: ReorientationDiagram, context) -> np.ndarray:
    """The camera image at the context's state (rendered now; for reports and evaluation)."""
    st_ctx = d.station.GetMyContextFromRoot(context)
    return np.array(d.station.GetOutputPort("color_image").Eval(st_ctx).data, copy=True)


def plant_positions(d: ReorientationDiagram, context) -> np.ndarray:
    plant = d.station.GetSubsystemByName("plant")
    return plant.GetPositions(plant.GetMyContextFromRoot(context))


def run_reorientation(s: Scenario, meshcat=None, q0=None, run_start=None, tangential_range_deg: float = 0.0,
                      light_source=None, max_time: float | None = None, on_progress=None,
                      keep_images: bool = True, diagram_hook=None, after_run=None, before_run=None,
                      realtime_rate: float | None = None, supervisor_overrides=None) -> dict:
    """Run Steps 1–8 on scenario `s` and return the result: the supervisor's record, the logs,
    and ground-truth evaluation (computed here, after the run, never fed back).
    `before_run(d)` is called just before the simulation starts (e.g. to start a recording);
    `realtime_rate` is passed to `simulate`."""
    q0 = s.initial_q() if q0 is None else np.asarray(q0, float)
    d = build_reorientation_diagram(s, meshcat, q_home=q0, run_start=run_start,
                                    tangential_range_deg=tangential_range_deg, light_source=light_source,
                                    diagram_hook=diagram_hook, supervisor_overrides=supervisor_overrides)
    if max_time is None:
        # Each sweep goes q -> q - r -> q + r -> q: 4 r at a blend's mean speed, 8/15 of its peak.
        p = d.supervisor.p
        extra = 1.875 * 4 * (p.tangential_range + p.comparison_range) / p.tangential_speed
        max_time = (p.sweep_duration + 15 + p.max_updates * p.control_period
                    + 1.875 * 4 * p.step8_range / p.step8_speed + 8 + extra)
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
    sup = d.supervisor.GetOutputPort("supervisor_state").Eval(d.supervisor.GetMyContextFromRoot(ctx))
    t_end = ctx.get_time()
    phases = [{"name": n, "start": float(a), "end": float(b if b is not None else t_end)} for n, a, b in sup.log]
    q_final = plant_positions(d, ctx)
    logs = {k: (v.FindLog(ctx).sample_times().copy(), v.FindLog(ctx).data().copy()) for k, v in d.logs.items()}
    result = {
        "converged": sup.phase == "done",
        "phase": sup.phase,
        "reason": sup.reason,
        "phases": phases,
        "control_updates": int(len(sup.history)),
        "sim_time_s": float(t_end),
        "wall_time_s": float(wall),
        "residual": s.controller.residual,
        "final_joints_deg": np.degrees(q_final).tolist(),
        "final_command_deg": np.degrees(sup.move.q_to).tolist(),
        "tangent_fit": sup.tangent_fit,
        "step8": sup.step8,
        "history": sup.history,
        "q0_deg": np.degrees(q0).tolist(),
    }
    C = logs["c_functions"][1]
    S = logs["signed_residuals"][1]
    result["final_C"] = C[:, -1].tolist() if C.size else [float("nan")] * 2
    result["final_s"] = S[:, -1].tolist() if S.size else [float("nan")] * 2
    result["_logs"] = logs
    result["_diagram"] = d
    result["_context"] = ctx
    if keep_images:
        result["_image0"] = image0
        result["_image_final"] = image_of(d, ctx)
    evaluate(s, d, q0, q_final, sup, result)
    return result


def evaluate(s: Scenario, d: ReorientationDiagram, q0, q_final, sup, result: dict) -> None:
    """Ground-truth figures (evaluation only): the true rim point p picked in the initial image,
    the angle of its tangent plane against the row plane at the end, and the rod's image angle."""
    cam = d.camera
    fit = sup.tangent_fit or {}
    if "point_px" in fit:
        sp = ground_truth.rim_point_for_pixel(s, cam, q0, fit["point_px"])
    else:
        sp = ground_truth.head_apex(s)
    result["p_object_m"] = sp.p_O.tolist()
    result["tangent_plane_error_deg"] = ground_truth.tangent_plane_error_deg(s, cam, q_final, sp)
    result["rim_angle_deg"] = ground_truth.rim_angle_deg(s, cam, q_final, sp)
    result["initial_tangent_plane_error_deg"] = ground_truth.tangent_plane_error_deg(s, cam, q0, sp)
    img = result.get("_image_final")
    result["rod_angle_deg"] = float("nan")
    if img is not None:
        try:
            result["rod_angle_deg"] = abs(tangent.line_angle_deg(img, tuple(s.end_effector.rod_rgba[:3])))
        except tangent.ContourError:
            pass
        if result.get("_image0") is not None:
            try:
                result["rod_angle_initial_deg"] = tangent.line_angle_deg(result["_image0"], tuple(s.end_effector.rod_rgba[:3]))
            except tangent.ContourError:
                pass


def public(result: dict) -> dict:
    """The JSON-serialisable part of a result."""
    return {k: v for k, v in result.items() if not k.startswith("_")}


__all__ = ["build_reorientation_diagram", "run_reorientation", "simulate", "public", "PHASES"]
