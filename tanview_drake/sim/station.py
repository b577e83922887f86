"""One function builds the whole station from a `Scenario` (the pattern of
`manipulation/station.py`): the PUMA in a discrete MultibodyPlant holding the object and its
lights, SceneGraph with RenderEngineVtk, the RgbdSensor camera, and the arm's joint controller.

Exported ports of the station diagram:
  input  `joint_desired_state` (12: q, v)  position control of the six joints
  output `color_image` (ImageRgba8U)        rendered only when evaluated; through the scenario's
                                            camera faults, zoom and bump (sim/faults_camera.py);
                                            the 30 Hz tracker's frame
  output `contour_image` (ImageRgba8U)      the same camera with the object as fine as Step 3's
                                            contour needs (`color_image`'s own camera unless the
                                            station has a tracker view, `make_station`)
  output `plant_state` (12, `PlantState`: q then v) for evaluation and logging only
  output `body_poses`, `query_object`       for ground truth and visualisation
"""

from __future__ import annotations

import copy
import ctypes
import dataclasses
import functools
import os
import re
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.containers import namedview
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    Cylinder,
    DepthRange,
    DepthRenderCamera,
    Ellipsoid,
    GeometryInstance,
    LightParameter,
    MakeRenderEngineGl,
    MakeRenderEngineVtk,
    PerceptionProperties,
    RenderCameraCore,
    RenderEngineGlParams,
    RenderEngineVtkParams,
    Rgba,
    Role,
    Sphere,
)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import MatrixGain, Multiplexer
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from ..core import puma
from . import faults_camera, meshes, objects
from .scenario import Faults, Scenario, ScenarioError

if TYPE_CHECKING:
    from collections.abc import Sequence

    from pydrake.geometry import Meshcat, RenderEngine, SceneGraph, Shape
    from pydrake.multibody.tree import ModelInstanceIndex, RigidBody
    from pydrake.systems.framework import Context, Diagram, InputPort, OutputPort

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
# The renderer of every camera that sees the object as finely as Step 3's contour needs (all of
# them in a station without a tracker view); its engine is the scenario's (vtk or gl).
RENDERER = "vtk"
# The renderer of the 30 Hz camera in a station with a tracker view (`make_station`): the same
# scene with the object's ellipsoids at `tracker_sagitta_px`.
TRACKER_RENDERER = "tracker"

# The `plant_state` port: the six joint angles (rad), then their rates, in the arm's joint order.
PlantState = namedview("PlantState", [f"q{j}" for j in range(1, 7)] + [f"v{j}" for j in range(1, 7)])
N_JOINTS = 6


def joint_angles(x: np.ndarray) -> np.ndarray:
    """The joint angles of a `plant_state` value (12,) or of its log (12, T)."""
    return np.asarray(x)[:N_JOINTS]


@dataclass
class CameraModel:
    """The camera the station renders through: for ground truth and set-up only; nothing in the
    control path reads it (the paper's camera is uncalibrated)."""

    X_WC: RigidTransform
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def project(self, p_W: np.ndarray) -> np.ndarray:
        """Pinhole projection of world points (n×3) to pixel indices (n×2) in the convention the
        rendered images follow: Drake's images sit half a pixel up-left of the pinhole model
        (a point on the optical axis renders at (cx - 0.5, cy - 0.5)), docs/drake-facts.md."""
        # p_C = R_WCᵀ (p_W - p_WC), as rows: plain numpy (it runs at every frame of a projected study).
        p_C = (np.atleast_2d(p_W) - self.X_WC.translation()) @ self.X_WC.rotation().matrix()
        return p_C[:, :2] / p_C[:, 2:] * (self.fx, self.fy) + (self.cx - 0.5, self.cy - 0.5)


def add_puma(plant: MultibodyPlant) -> ModelInstanceIndex:
    """The arm, from the generated URDF under models/ (falls back to the generator's text when the
    package is installed without the repository's models/ folder)."""
    parser = Parser(plant)
    urdf = MODELS_DIR / "puma" / "puma560.urdf"
    if urdf.is_file():
        parser.package_map().Add("tanview_models", str(MODELS_DIR))
        (instance,) = parser.AddModels(str(urdf))
    else:
        (instance,) = parser.AddModelsFromString(puma.urdf_text(), "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base", instance))
    return instance


def draw_arm_last(
    plant: MultibodyPlant, scene_graph: SceneGraph, arm: ModelInstanceIndex, end_effector: RigidBody
) -> None:
    """Register the arm's camera geometry again after the object's and the lights', with the same
    shape, pose and material, and take the perception role from the parsed originals. Mesa's
    software rasteriser shades each fragment that passes the depth test when it is drawn (Drake's
    lighting shader, ~0.2 µs a pixel here), and RenderEngineGl draws in registration order: drawn
    first, the wrist sphere and the forearm behind the object were shaded and then painted over;
    drawn last, the depth test rejects them unshaded (GL: 9-12 % of a 640×480 frame;
    RenderEngineVtk orders its own draws: no change). The images are the same, bit for bit, with
    both engines (the depth test decides what is seen, not the order)."""
    inspector = scene_graph.model_inspector()
    camera_geometry = []
    # Everything read before anything is registered: the ids the plant returns refer into its own
    # lists, which a registration may reallocate.
    for body_index in plant.GetBodyIndices(arm):
        body = plant.get_body(body_index)
        if body.index() == end_effector.index():
            continue
        for gid in plant.GetVisualGeometriesForBody(body):
            props = inspector.GetPerceptionProperties(gid)
            if props is not None:
                inst = GeometryInstance(inspector.GetPoseInFrame(gid), inspector.GetShape(gid), inspector.GetName(gid))
                inst.set_perception_properties(PerceptionProperties(props))
                scene_graph.RemoveRole(plant.get_source_id(), gid, Role.kPerception)
                camera_geometry.append((body, inst))
    for body, inst in camera_geometry:
        plant.RegisterVisualGeometry(body, inst)


def mount_transform(s: Scenario) -> RigidTransform:
    e = s.end_effector
    return RigidTransform(RollPitchYaw(np.deg2rad(e.mount_rpy_deg)), np.asarray(e.mount_xyz, float))


def add_object(
    plant: MultibodyPlant,
    s: Scenario,
    instance: ModelInstanceIndex,
    visual: bool = True,
    tracker_view: bool = False,
) -> RigidBody:
    """The end-effector: body, head, rod and lights, one rigid body welded to the flange.
    `tracker_view`: the ellipsoids also as coarser meshes that only `TRACKER_RENDERER` draws,
    and the fine ones only `RENDERER` (ignored for a mesh object: `has_tracker_view`)."""
    e = s.end_effector
    if objects.is_mesh_object(s):
        M = objects.spatial_inertia(s)
    else:
        M = SpatialInertia(e.mass_kg, np.zeros(3), UnitInertia.SolidEllipsoid(*e.body_semi_axes))
    body = plant.AddRigidBody("object", instance, M)
    plant.WeldFrames(plant.GetFrameByName("flange", instance), body.body_frame(), mount_transform(s))
    if visual and objects.is_mesh_object(s):
        _add_mesh_visuals(plant, body, s)
    elif visual:
        col = np.asarray(e.object_rgba, float)
        head = RigidTransform([0, 0, e.head_center_z])
        # The camera sees finely tessellated ellipsoids (perception role); Meshcat draws Drake's
        # primitives (illustration role), which are light to send and to replay.
        for name, X, axes in (("body", RigidTransform(), e.body_semi_axes), ("head", head, e.head_semi_axes)):
            _register(plant, body, X, Ellipsoid(*axes), name, col, perception=False)
            radius = image_radius_px(s, X.translation(), axes)
            mesh = meshes.ellipsoid_mesh(axes, radius)
            only = RENDERER if tracker_view else None
            _register(plant, body, X, mesh, name + "_fine", col, illustration=False, renderer=only)
            if tracker_view:
                coarse = meshes.ellipsoid_mesh(axes, radius, tracker_sagitta_px(s))
                _register(plant, body, X, coarse, name + "_tracker", col, illustration=False, renderer=TRACKER_RENDERER)
        rod_z = e.head_center_z + e.head_semi_axes[2] + e.rod_height
        plant.RegisterVisualGeometry(
            body,
            RigidTransform(RotationMatrix.MakeYRotation(np.pi / 2), [0, 0, rod_z]),
            Cylinder(e.rod_radius, e.rod_length),
            "rod",
            np.asarray(e.rod_rgba, float),
        )
        _add_lights(plant, body, s)
    return body


def _add_lights(plant: MultibodyPlant, body: RigidBody, s: Scenario) -> None:
    """The five white light spheres. The camera sees each as an equal-edge sphere mesh as fine as
    its image size needs (`meshes.LIGHT_MAX_SAGITTA_PX`); Meshcat draws Drake's primitive. The
    renderers' own spheres have 50 bands whatever their size: ~4 900 triangles for a light ~10 px
    across at 640×480, a quarter of a frame's triangles with the object's meshes."""
    e = s.end_effector
    white = np.ones(4)
    for i, p in enumerate(e.lights):
        X = RigidTransform(np.asarray(p, float))
        axes = [e.light_radius] * 3
        _register(plant, body, X, Sphere(e.light_radius), f"light{i}", white, perception=False)
        mesh = meshes.ellipsoid_mesh(axes, image_radius_px(s, p, axes), meshes.LIGHT_MAX_SAGITTA_PX)
        _register(plant, body, X, mesh, f"light{i}_fine", white, illustration=False)


def image_radius_px(s: Scenario, centre_O: np.ndarray, semi_axes: Sequence[float]) -> float:
    """The most pixels an ellipsoid of the object (centre in the object frame O, semi-axes) can
    span a semi-axis in the camera's finest image: its largest semi-axis at the nearest it can
    come to the camera (the camera's distance from the wrist less the flange's, the mount's and
    the centre's offsets), through the focal length of the finest render (a zoom in's)."""
    c, e = s.camera, s.end_effector
    reach = puma.DH_D[5] + np.linalg.norm(e.mount_xyz) + np.linalg.norm(centre_O) + max(semi_axes)
    distance = max(c.distance_m - reach, c.near_m)
    focal_px = 0.5 * c.height / np.tan(np.deg2rad(c.fov_y_deg) / 2) * faults_camera.fine_scale(s.faults.zoom)
    return float(max(semi_axes) * focal_px / distance)


def _add_mesh_visuals(plant: MultibodyPlant, body: RigidBody, s: Scenario) -> None:
    """A mesh object (sim/objects.py) and its lights; no reference rod. One smoothed mesh for both
    roles, so that the camera and Meshcat show the same triangles."""
    e = s.end_effector
    _register(plant, body, RigidTransform(), objects.drake_shape(s), "object_mesh", np.asarray(e.object_rgba, float))
    _add_lights(plant, body, s)


def _register(
    plant: MultibodyPlant,
    body: RigidBody,
    X: RigidTransform,
    shape: Shape,
    name: str,
    rgba: Sequence[float],
    illustration: bool = True,
    perception: bool = True,
    renderer: str | None = None,
) -> None:
    """Register `shape` on `body`; `renderer`: the only renderer that draws it (None: every one)."""
    from pydrake.geometry import GeometryInstance, IllustrationProperties

    inst = GeometryInstance(X, shape, name)
    if illustration:
        props = IllustrationProperties()
        props.AddProperty("phong", "diffuse", Rgba(*rgba))
        inst.set_illustration_properties(props)
    if perception:
        props = PerceptionProperties() if renderer is None else accepted_by(renderer)
        props.AddProperty("phong", "diffuse", Rgba(*rgba))
        inst.set_perception_properties(props)
    plant.RegisterVisualGeometry(body, inst)


@functools.cache
def _accepting_properties(renderer: str) -> PerceptionProperties:
    # pydrake binds no std::set<std::string>, the type of ("renderer", "accepting"); the parser
    # makes one from a visual's <drake:accepting_renderer>, and a copy of its properties keeps it.
    scratch, scene_graph = AddMultibodyPlantSceneGraph(DiagramBuilder(), time_step=0.0)
    urdf = (
        '<robot name="r"><link name="l"><visual><geometry><box size="1 1 1"/></geometry>'
        f'<drake:accepting_renderer name="{renderer}"/></visual></link></robot>'
    )
    Parser(scratch).AddModelsFromString(urdf, "urdf")
    (gid,) = scratch.GetVisualGeometriesForBody(scratch.GetBodyByName("l"))
    props = PerceptionProperties(scene_graph.model_inspector().GetPerceptionProperties(gid))
    props.RemoveProperty("label", "id")  # the scratch body's; the station's plant labels its own
    return props


def accepted_by(renderer: str) -> PerceptionProperties:
    """Perception properties (a fresh copy) that only the renderer named `renderer` accepts."""
    return PerceptionProperties(_accepting_properties(renderer))


def tracker_sagitta_px(s: Scenario) -> float:
    """The sagitta bound of the 30 Hz camera's ellipsoids (px): `meshes.tracker_sagitta_px` for
    the smallest a light can image (its radius at the farthest it can be from the camera, through
    the ordinary frame's focal length, or a zoom out's) and the tracker's `max_bias_px`."""
    from ..vision.tracking import TrackParams

    c, e = s.camera, s.end_effector
    farthest = max(np.linalg.norm(np.asarray(p, float)) for p in e.lights) + e.light_radius
    distance = c.distance_m + puma.DH_D[5] + np.linalg.norm(e.mount_xyz) + farthest
    focal_px = 0.5 * c.height / np.tan(np.deg2rad(c.fov_y_deg) / 2) * min(1.0, s.faults.zoom.factor)
    return meshes.tracker_sagitta_px(e.light_radius * focal_px / distance, TrackParams().max_bias_px)


def has_tracker_view(s: Scenario, tracker_view: bool = True) -> bool:
    """Whether `make_station(s, tracker_view=...)` renders the 30 Hz camera on its own renderer
    (the object's ellipsoids coarser there): asked for, and the object is ellipsoids (a mesh
    object is the same mesh for every camera, so one renderer does)."""
    return bool(tracker_view) and not objects.is_mesh_object(s)


def camera_model(s: Scenario) -> CameraModel:
    """Camera pose from the nominal arm pose: optical ray along joint 6's axis, looking back at the
    wrist from `distance_m`; image columns along the projection of joint 4's axis (paper, §5)."""
    q = s.nominal_q()
    T6 = puma.dh_forward_kinematics(q, 6)
    T3 = puma.dh_forward_kinematics(q, 3)
    z6, wrist, z4axis = T6[:3, 2], T6[:3, 3], T3[:3, 2]
    Zc = -z6
    Yc = -(z4axis - z4axis.dot(Zc) * Zc)
    if np.linalg.norm(Yc) < 1e-6:
        raise ValueError("joint 4's axis is along the optical ray at the nominal pose: no image columns")
    Yc /= np.linalg.norm(Yc)
    Xc = np.cross(Yc, Zc)
    R = RotationMatrix(np.column_stack([Xc, Yc, Zc])) @ RotationMatrix.MakeZRotation(np.deg2rad(s.camera.roll_deg))
    X_WC = RigidTransform(R, wrist + s.camera.distance_m * z6)
    info = CameraInfo(s.camera.width, s.camera.height, np.deg2rad(s.camera.fov_y_deg))
    return CameraModel(
        X_WC, s.camera.width, s.camera.height, info.focal_x(), info.focal_y(), info.center_x(), info.center_y()
    )


def camera_at(s: Scenario, cam: CameraModel, t: float) -> CameraModel:
    """The camera the station renders through at time t (ground truth, for evaluation): `cam`
    (the camera at the start) moved by the bump once it has happened, its focal length scaled
    by the zoom about the unchanged principal point."""
    f = s.faults
    X_WC = cam.X_WC
    if f.bumps() and t >= f.camera_bump.t:
        X_WC = X_WC.multiply(faults_camera.bump_transform(f.camera_bump))
    k = faults_camera.zoom_at(f.zoom, t)
    return dataclasses.replace(cam, X_WC=X_WC, fx=cam.fx * k, fy=cam.fy * k)


def _add_sensor(
    builder: DiagramBuilder,
    scene_graph: SceneGraph,
    s: Scenario,
    X_WC: RigidTransform,
    scale: int,
    name: str,
    renderer: str = RENDERER,
) -> RgbdSensor:
    """One RgbdSensor at X_WC with the scenario's field of view, at `scale` x its resolution,
    rendering with `renderer`."""
    c = s.camera
    core = RenderCameraCore(
        renderer,
        CameraInfo(scale * c.width, scale * c.height, np.deg2rad(c.fov_y_deg)),
        ClippingRange(c.near_m, c.far_m),
        RigidTransform(),
    )
    sensor = builder.AddSystem(
        RgbdSensor(
            scene_graph.world_frame_id(),
            X_WC,
            ColorRenderCamera(core, False),
            DepthRenderCamera(core, DepthRange(c.near_m + 0.01, c.far_m - 0.01)),
        )
    )
    sensor.set_name(name)
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor


def _add_cameras(
    builder: DiagramBuilder,
    scene_graph: SceneGraph,
    s: Scenario,
    cam: CameraModel,
    renderer: str = RENDERER,
    prefix: str = "",
) -> OutputPort:
    """The camera, and the faults of the camera during the run (sim/faults_camera.py): a second
    sensor at the knocked pose switched in at the bump, a sensor at a finer resolution for a zoom
    in, the zoom lens; all rendering with `renderer`, their systems' names after `prefix`.
    Returns the port of the image the camera delivers."""
    f = s.faults
    sensor = _add_sensor(builder, scene_graph, s, cam.X_WC, 1, prefix + "camera", renderer)
    if not (f.zooms() or f.bumps()):
        return sensor.color_image_output_port()
    poses = [(prefix + "camera", cam.X_WC)]
    if f.bumps():
        poses.append((prefix + "camera_bumped", cam.X_WC.multiply(faults_camera.bump_transform(f.camera_bump))))
    k = faults_camera.fine_scale(f.zoom)
    images = {}
    for scale in sorted({1, k}):
        ports = []
        for name, X_WC in poses:
            if scale == 1 and name == prefix + "camera":
                one = sensor
            else:
                one = _add_sensor(
                    builder, scene_graph, s, X_WC, scale, name if scale == 1 else f"{name}_x{scale}", renderer
                )
            ports.append(one.color_image_output_port())
        if len(ports) > 1:
            switch = builder.AddSystem(faults_camera.CameraSwitch([f.camera_bump.t]))
            switch.set_name(prefix + ("camera_bump" if scale == 1 else f"camera_bump_x{scale}"))
            for i, port in enumerate(ports):
                builder.Connect(port, switch.GetInputPort(f"color_image_{i}"))
            ports = [switch.GetOutputPort("color_image")]
        images[scale] = ports[0]
    if not f.zooms():
        return images[1]
    lens = builder.AddSystem(faults_camera.ZoomLens(f.zoom, cam.width, cam.height, cam.cx, cam.cy, fine=k))
    lens.set_name(prefix + "zoom_lens")
    builder.Connect(images[1], lens.GetInputPort("color_image"))
    if k > 1:
        builder.Connect(images[k], lens.GetInputPort("color_image_fine"))
    return lens.GetOutputPort("color_image")


def add_joint_controller(builder: DiagramBuilder, plant: MultibodyPlant, kp: float, kd: float) -> InputPort:
    """The arm's own position servo (the paper's RCCL): inverse dynamics of a PD law,
    tau = M(q) (kp (q_d - q) + kd (v_d - v)) + C(q, v) - g(q). Returns its desired-state input (12).

    Drake's InverseDynamicsController computes the same torques but carries a PID integral
    state even with ki = 0: continuous state makes the Simulator integrate between the plant's
    steps and evaluate the commanded trajectory (Python) at every integrator stage. Built from
    C++ primitives without it, the diagram is discrete-only. The model is the station's own plant
    (the same arm and object; InverseDynamics keeps its own context of it), which the diagram
    owns, so it lives as long as the controller does."""
    n = plant.num_positions()
    # [x_d; x] -> kp (q_d - q) + kd (v_d - v), the desired acceleration.
    K = np.hstack([kp * np.eye(n), kd * np.eye(n)])
    stack = builder.AddSystem(Multiplexer([2 * n, 2 * n]))
    stack.set_name("joint_errors")
    pd = builder.AddSystem(MatrixGain(np.hstack([K, -K])))
    pd.set_name("joint_pd")
    inverse_dynamics = builder.AddSystem(InverseDynamics(plant))
    inverse_dynamics.set_name("joint_controller")
    builder.Connect(plant.get_state_output_port(), stack.get_input_port(1))
    builder.Connect(stack.get_output_port(), pd.get_input_port())
    builder.Connect(pd.get_output_port(), inverse_dynamics.get_input_port_desired_acceleration())
    builder.Connect(plant.get_state_output_port(), inverse_dynamics.get_input_port_estimated_state())
    # One actuator per joint, in joint order (B = I), so generalized forces are the actuation.
    assert np.array_equal(plant.MakeActuationMatrix(), np.eye(n))
    builder.Connect(inverse_dynamics.get_output_port_generalized_force(), plant.get_actuation_input_port())
    return stack.get_input_port(0)


def gl_display_problem(display: str | None = None) -> str | None:
    """Why RenderEngineGl cannot open its X display here, or None when it can (as far as can be
    known without connecting: DISPLAY set, and for a local display its server's socket present)."""
    display = os.environ.get("DISPLAY") if display is None else display
    if not display:
        return "DISPLAY is not set"
    m = re.fullmatch(r"(unix)?:(\d+)(\.\d+)?", display)
    if m and not Path(f"/tmp/.X11-unix/X{m.group(2)}").exists():
        return f"no X server on DISPLAY {display}"
    return None


def check_renderer(s: Scenario) -> None:
    """Refuse (ScenarioError, one line) a renderer this machine cannot run, before anything is built."""
    if s.camera.renderer == "gl":
        problem = gl_display_problem()
        if problem:
            raise ScenarioError(
                f"camera.renderer gl (--renderer gl) needs an X display, and {problem}: run `make xvfb` once, "
                "then run under `xvfb-run -a`, or use the default renderer vtk"
            )


# glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


@functools.cache
def keep_heap_between_frames() -> bool:
    """Let this process keep freed heap memory instead of handing it back to the kernel after
    every frame. Mesa's software rasteriser (both engines run on it without a GPU) frees its
    binned scene at the end of each frame; with glibc's default thresholds the top of the heap is
    then trimmed and the next frame faults every page in again: ~4 ms of kernel time in a
    RenderEngineGl frame of ~25 ms at 640×480, ~1.5 ms of RenderEngineVtk's ~42 ms. A fixed
    trim threshold keeps up to 64 MB; the mmap threshold, whose growth glibc stops once either is
    set, is fixed at the 32 MB glibc's own growth reaches, so that image-sized buffers still come
    from the heap. Images are unchanged (only where memory comes from). Returns whether it took."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc
        return False
    return bool(mallopt(_M_TRIM_THRESHOLD, 64 << 20)) and bool(mallopt(_M_MMAP_THRESHOLD, 32 << 20))


def make_render_engine(s: Scenario) -> RenderEngine:
    """The scenario's render engine, lit by one point light at the camera (white light spheres:
    bright, even blobs on the black background). "vtk" needs nothing; "gl" an X display."""
    keep_heap_between_frames()
    light = LightParameter(type="point", frame="camera", intensity=s.camera.light_intensity)
    if s.camera.renderer == "gl":
        check_renderer(s)
        return MakeRenderEngineGl(RenderEngineGlParams(default_clear_color=Rgba(0.0, 0.0, 0.0, 1.0), lights=[light]))
    return MakeRenderEngineVtk(RenderEngineVtkParams(default_clear_color=[0.0, 0.0, 0.0], lights=[light]))


def _scene_scenario(s: Scenario) -> Scenario:
    """The part of `s` the arm, the object and the renderer are built from (`_build_scene`),
    every other field at its default: a scene cached on it depends on nothing else."""
    return Scenario(
        camera=copy.deepcopy(s.camera),
        end_effector=copy.deepcopy(s.end_effector),
        plant_time_step=s.plant_time_step,
        faults=Faults(zoom=copy.deepcopy(s.faults.zoom)),
    )


# The scenes built in this process (`_scene`), per thread: the clones of one scene share its
# parsed meshes (and RenderEngineGl's its OpenGL context), which two threads must not render
# through at once (a Dask worker may run trials in threads). The oldest dropped past _MAX_SCENES.
_SCENES = threading.local()
_MAX_SCENES = 2


def _scenes() -> dict[str, tuple[MultibodyPlant, SceneGraph]]:
    """This thread's scenes, by key (`_scene`)."""
    if not hasattr(_SCENES, "by_key"):
        _SCENES.by_key = {}
    return _SCENES.by_key


def _scene(s: Scenario, lod: bool = False) -> tuple[MultibodyPlant, SceneGraph]:
    """The arm, the object and the renderers for `s` (`_build_scene`; `lod`: with the tracker's
    level of detail), built once per process and scene (and thread): its key is `lod`, the scene's
    fields (`_scene_scenario`) and, for a mesh object,
    the cache file named by its source's content hash (objects.object_obj_path), so that an edited
    mesh file makes a new scene. Never simulated nor changed: `make_station` adds clones of it."""
    scene = _scene_scenario(s)
    key = f"{lod} {scene!r}" + (str(objects.object_obj_path(scene)) if objects.is_mesh_object(scene) else "")
    scenes = _scenes()
    if key not in scenes:
        while len(scenes) >= _MAX_SCENES:
            scenes.pop(next(iter(scenes)))
        scenes[key] = _build_scene(scene, lod)
    return scenes[key]


def _build_scene(s: Scenario, lod: bool) -> tuple[MultibodyPlant, SceneGraph]:
    """The arm (its live output ports), the object and the renderer (and with `lod` the tracker's
    renderer, `TRACKER_RENDERER`), every geometry registered.
    Registering geometry with a render engine parses every mesh (the two fine ellipsoids: ~0.12
    s of a ~1.2 s projected trial at 640×480); a clone shares the parsed meshes (both engines'
    clones share their geometry, as every Context's copy of SceneGraph's state already does) and
    keeps the geometry ids, the registration order and the plant's settings: a station of clones
    renders the same images, bit for bit, and moves the same as one built afresh (README, "Trial
    cost")."""
    from pydrake.geometry import SceneGraph

    scene_graph = SceneGraph()
    plant = MultibodyPlant(time_step=s.plant_time_step)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    plant.set_name("plant")
    # Live output ports: the plant's step is then a discrete update of [q, v] alone instead of an
    # unrestricted one that also samples accelerations, reaction and contact forces, which nothing
    # here reads; and the Simulator collects witness functions from every leaf system after each
    # unrestricted update, i.e. at every 2 ms step. A projected trial costs ~25 % less CPU. The
    # arm's dynamics are the same (a constant command gives identical trajectories); what moves
    # is when a command takes effect: discrete updates follow the unrestricted ones at the same
    # tick, so a stage's new command (unrestricted, at a camera frame) drives that frame's plant
    # step, not the next one, 2 ms sooner (README, "Trial cost").
    plant.SetUseSampledOutputPorts(False)
    inst = add_puma(plant)
    end_effector = add_object(plant, s, inst, tracker_view=lod)
    draw_arm_last(plant, scene_graph, inst, end_effector)
    plant.Finalize()
    scene_graph.AddRenderer(RENDERER, make_render_engine(s))
    if lod:
        scene_graph.AddRenderer(TRACKER_RENDERER, make_render_engine(s))
    return plant, scene_graph


def make_station(
    s: Scenario, meshcat: Meshcat | None = None, tracker_view: bool = False
) -> tuple[Diagram, CameraModel]:
    """Build the station Diagram for scenario `s`: clones of its scene (`_scene`: the arm, the
    object and the renderers, made once per process), the camera and the joint controller.
    Returns (diagram, camera_model).

    A level of detail for the rendered tracker (`tracker_view`, where `has_tracker_view`): only
    Step 3 reads the object's silhouette, on the few frames of each of its requests, while the
    LightTracker reads every 30 Hz frame. Then `color_image` (the tracker's) renders on `TRACKER_RENDERER`
    with the ellipsoids at `tracker_sagitta_px`, and `contour_image` is the same camera (pose,
    intrinsics, faults) on `RENDERER` with the fine ellipsoids; RgbdSensor renders only when its
    port is read, so the fine scene costs only the frames Step 3 reads. Otherwise there is one
    renderer, with the fine ellipsoids, and `contour_image` is `color_image`'s camera."""
    builder = DiagramBuilder()
    lod = has_tracker_view(s, tracker_view)
    plant, scene_graph = (builder.AddSystem(x.Clone()) for x in _scene(s, lod))
    scene_graph.set_name("scene_graph")
    builder.Connect(plant.get_geometry_pose_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
    builder.Connect(scene_graph.get_query_output_port(), plant.get_geometry_query_input_port())
    cam = camera_model(s)
    contour_port = _add_cameras(builder, scene_graph, s, cam, RENDERER, "contour_" if lod else "")
    image_port = contour_port
    if lod:
        image_port = _add_cameras(builder, scene_graph, s, cam, TRACKER_RENDERER)

    desired = add_joint_controller(builder, plant, s.kp, s.kd)

    builder.ExportInput(desired, "joint_desired_state")
    builder.ExportOutput(image_port, "color_image")
    builder.ExportOutput(contour_port, "contour_image")
    builder.ExportOutput(plant.get_state_output_port(), "plant_state")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")

    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, MeshcatVisualizerParams())

    diagram = builder.Build()
    diagram.set_name("station")
    return diagram, cam


def set_initial_joints(station: Diagram, context: Context, q: np.ndarray) -> None:
    plant = station.GetSubsystemByName("plant")
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), np.asarray(q, float))
