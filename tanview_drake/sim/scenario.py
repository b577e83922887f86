"""The `Scenario`: everything a run depends on, loaded from YAML with pydrake's `yaml_load_typed`
(the pattern of `manipulation/station.py`). Bad values raise `ScenarioError` with one line.

Every field carries its own documentation (meaning, unit, range) in its dataclass metadata, written
with `param`; `validate` checks every value against it, and `describe_scenario` renders it as the
scenario reference (`tanview scenario --describe`, `docs/scenario.md`). Checks that need the
station's geometry (lights hidden at the start pose, the clipping range) are in `scenario_checks`.
"""

import dataclasses
import math
import re
import textwrap
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core import broyden, puma
from .faults_image import OcclusionFault, ReflectionFault
from .files import why_missing
from .scenario_fields import COLOUR, COUNT, FINITE, NON_NEGATIVE, POSITIVE, Range, _num, param

DEFAULT_SCENARIO = Path(__file__).parent / "scenarios" / "default.yaml"

# Largest image side. The colour and depth images of one frame cost 8 bytes per pixel in the
# renderer and the tracker holds several float copies of each frame (about 40 bytes per pixel in
# all): 8192 x 8192 is already a few GB, and 8192 is a common maximum of OpenGL render buffers.
# A 100000 x 100000 camera would need 40 GB for one RGBA frame and runs until it is killed.
MAX_IMAGE_SIDE = 8192
# Plant steps per camera frame, at most: the default takes 17. A step of the arm costs about 40 us
# (measured, 0.5 s at h = 1e-4), so 1000 a frame at 30 Hz is 1.2 s of stepping per simulated
# second, five minutes for a run's time budget (about 250 s); 1e-12 s steps never end.
MAX_STEPS_PER_FRAME = 1000
# Drake's CameraInfo puts the principal point at the image centre and wants it strictly inside the
# image; a 1-pixel side has none. (Lights too small to track are refused by scenario_checks.)
MIN_IMAGE_SIDE = 2

_LIMITS = ", ".join(f"q{i + 1} [{lo:g}, {hi:g}]" for i, (lo, hi) in enumerate(puma.LIMITS_DEG))
CONTOUR_POINT_MODES = ("head_top", "uppermost", "image_point", "tangent_angle", "image_line")
RESIDUALS = ("signed", "paper")
AT_JOINT_LIMIT = ("other_solution", "fail")
RENDERERS = ("vtk", "gl")


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message is one line naming the key and the problem."""


@dataclass
class CameraParams:
    """The camera nobody calibrated (paper §5: a camcorder about 3 m from the end-effector, its
    columns aligned by hand with joint 4). It is placed from the arm's nominal pose; nothing in the
    control path reads these values."""

    distance_m: float = param(
        3.0,
        """Distance of the camera's optical centre from the wrist (the
        origin of joint 6's frame), along joint 6's axis at the nominal pose; the camera looks back
        along that axis. Must lie between near_m and far_m, with the whole object inside the
        clipping range at the start pose.""",
        "m",
        POSITIVE,
        also="near_m < distance_m < far_m; the object inside the clipping range at the start pose",
    )
    width: int = param(
        640,
        f"""Image width. At most {MAX_IMAGE_SIDE} pixels: above that one frame's
        colour, depth and tracker copies take several GB.""",
        "px",
        Range(MIN_IMAGE_SIDE, MAX_IMAGE_SIDE),
    )
    height: int = param(
        480,
        f"""Image height. Pixel lengths in contour_point are given for 480
        rows and scale with it. At most {MAX_IMAGE_SIDE} pixels, as width.""",
        "px",
        Range(MIN_IMAGE_SIDE, MAX_IMAGE_SIDE),
    )
    fov_y_deg: float = param(
        10.0,
        """Vertical field of view (the camcorder's zoom). At 10 deg the
        object (about 0.25 m tall) fills about half the image height at 3 m, close to the weak perspective the
        paper assumes.""",
        "deg",
        Range(0.0, 170.0, lo_open=True, hi_open=True),
    )
    fps: float = param(
        30.0,
        """Frame rate: images are rendered and the lights tracked at this rate
        (the paper tracked its lights at 30 Hz).""",
        "Hz",
        POSITIVE,
        also="1 / fps <= controller.period_s; the run at most 2592000 frames",
    )
    near_m: float = param(
        1.0,
        """Near clipping distance of the renderer (depth along the optical
        axis). The depth image starts 1 cm beyond it. Must be nearer than every point of the
        object at the start pose.""",
        "m",
        POSITIVE,
        also="< far_m - 0.02",
    )
    far_m: float = param(
        6.0,
        """Far clipping distance of the renderer; more than 0.02 m beyond
        near_m (the depth image ends 1 cm before it) and farther than every point of the object at
        the start pose: beyond it nothing is rendered and the image is black.""",
        "m",
        POSITIVE,
        also="> near_m + 0.02",
    )
    light_intensity: float = param(
        3.0,
        """Intensity of the renderer's point light at the camera
        (the render engine's LightParameter.intensity; Drake's own default is 1): it makes the white
        light spheres saturate into bright, even discs on the black background, which the tracker
        needs. At 1 the spheres are shaded, not saturated, and no light is whole; 2-3 suit the
        default white spheres. The start-frame check refuses a value whose lights do not render as
        whole discs.""",
        "",
        POSITIVE,
    )
    roll_deg: float = param(
        0.0,
        """Extra roll of the camera about its optical ray. 0 puts the
        image columns along the projection of joint 4's axis, as the paper's set-up requires; other
        values break that alignment on purpose.""",
        "deg",
        Range(-180.0, 180.0),
    )
    renderer: str = param(
        "vtk",
        """Drake's render engine for the camera. vtk: RenderEngineVtk,
        which needs nothing (the default). gl: RenderEngineGl, faster, which needs an X display
        (DISPLAY set; on a headless machine a virtual one: `make xvfb`, then Xvfb or xvfb-run).""",
        "",
        None,
        choices=RENDERERS,
    )


OBJECT_KINDS = ("ellipsoids", "mesh", "doll")


@dataclass
class ObjectParams:
    """The object's surface S: the present ellipsoid body and head, a triangle mesh of your own,
    or the project's doll (an implicit surface meshed at load time). A mesh is placed in O by
    `scale`, `xyz` and `rpy_deg`, then smoothed (Loop subdivision, Taubin smoothing) so that its
    silhouette is smooth enough for Step 3; the camera, Meshcat and the ground truth all use that
    same smoothed mesh (`sim/objects.py`). The lights stay `end_effector.lights`, in O."""

    kind: str = param(
        "ellipsoids",
        """ellipsoids: body and head from body_semi_axes, head_semi_axes,
        head_center_z, with the reference rod (the paper's Figure 4 set-up). mesh: the triangle
        mesh in `mesh`. doll: the project's own doll-like figure (head, neck, body, arms, legs: a
        smooth union of ellipsoids and capsules whose body and head are those of ellipsoids),
        which needs no file. mesh and doll have no reference rod.""",
        "",
        None,
        choices=OBJECT_KINDS,
    )
    mesh: str = param(
        "",
        """The mesh file when kind is mesh: a path (.obj, .stl or .ply; relative
        to the working directory, or else to the scenario file's folder), a package:// URI (Drake's package map) or
        pybullet_data://NAME (a mesh shipped in the pybullet package: pip install
        'tanview_drake[objects]'). Refused with the other kinds (the run would use their own shape).""",
        "path",
        None,
        also="required, an existing .obj/.stl/.ply, when kind is mesh",
    )
    scale: float = param(
        1.0,
        """Scale from the mesh file's units to metres (the doll is
        built in metres: 1 keeps its height of about 0.31 m).""",
        "",
        POSITIVE,
    )
    xyz: list[float] = param(
        [0.0, 0.0, 0.0],
        """Position of the mesh file's origin in O (after
        scaling), so that O's origin can sit inside the object.""",
        "m",
        lengths=(3,),
    )
    rpy_deg: list[float] = param(
        [0.0, 0.0, 0.0],
        """Orientation of the mesh file's axes in O: roll,
        pitch, yaw (as mount_rpy_deg).""",
        "deg",
        Range(-360.0, 360.0),
        lengths=(3,),
    )
    max_edge_m: float = param(
        0.003,
        """Loop subdivision is repeated (at most 3 times) until the
        mesh's mean edge is at most this long: facets of a coarse mesh would bend the measured
        contour tangents. Mesh files only: the doll is built on its exact surface.""",
        "m",
        POSITIVE,
    )
    smoothing_iterations: int = param(
        10,
        """Iterations of Taubin smoothing (a Laplacian filter that
        keeps the volume) after subdivision; 0 keeps the subdivided surface. Mesh files only.""",
        "",
        Range(0, 500),
    )


@dataclass
class EndEffectorParams:
    """The curved object standing in for the paper's doll: an ellipsoid body and an ellipsoid head
    (distinct principal curvatures at the top, so the curvature experiments test something), a
    thin reference rod above the head, and the lights (Step 1's p_1 ... p_n). Object frame O:
    origin at the body centre, +z from body to head, +x along the rod."""

    body_semi_axes: list[float] = param(
        [0.05, 0.04, 0.08],
        """Semi-axes (x, y, z) of the body
        ellipsoid, centred at O's origin with its axes along O's.""",
        "m",
        POSITIVE,
        lengths=(3,),
    )
    head_semi_axes: list[float] = param(
        [0.045, 0.035, 0.04],
        """Semi-axes (x, y, z) of the head
        ellipsoid, centred at (0, 0, head_center_z). Distinct x and y give distinct principal
        curvatures at the top of the head.""",
        "m",
        POSITIVE,
        lengths=(3,),
    )
    head_center_z: float = param(0.115, "Height of the head's centre above the body's centre, along O's z.", "m")
    object_rgba: list[float] = param(
        [0.45, 0.22, 0.07, 1.0],
        """Colour of body and head (red, green,
        blue, alpha, each 0-1). Step 3 segments the silhouette by this colour.""",
        "",
        COLOUR,
        lengths=(4,),
    )
    rod_rgba: list[float] = param(
        [0.1, 0.35, 0.1, 1.0],
        """Colour of the reference rod (each 0-1):
        segmented to measure the rod's image angle (Figure 4(d)) and kept out of the
        silhouette.""",
        "",
        COLOUR,
        lengths=(4,),
    )
    rod_length: float = param(0.16, "Length of the reference rod (along O's x).", "m", POSITIVE)
    rod_radius: float = param(0.0025, "Radius of the reference rod.", "m", POSITIVE)
    rod_height: float = param(
        0.03,
        """Height of the rod's axis above the top of the head. The rod is
        parallel to T_p(S) at the top of the head, so its image angle shows how far that plane is
        from an image row; a 3-D marker for evaluation, never read by the strategy.""",
        "m",
        NON_NEGATIVE,
    )
    light_radius: float = param(
        0.01,
        """Radius of each light's white sphere (about 9 px in
        radius in the image at 3 m, 10 deg, 640x480). Lights closer than two radii merge into one blob.""",
        "m",
        POSITIVE,
        also="lights at least 2 light_radius apart; at least 2 px in radius in the image",
    )
    lights: list[list[float]] = param(
        [[0.11, -0.02, 0.155], [-0.11, 0.06, 0.175], [0.04, -0.14, 0.225], [-0.12, -0.10, 0.095], [0.08, 0.20, 0.125]],
        """Centres of the lights in O, one [x, y, z]
        per light: the tracked points of Step 1. At least 4 and not coplanar (the affine frame of
        Step 2 needs four non-coplanar points, Property 2), at least 2 light_radius apart, outside
        body and head, and at least 4 of them visible at the start pose.""",
        "m",
        FINITE,
        row_length=3,
        min_rows=4,
        also="not coplanar; at least 2 light_radius apart; outside body and head; at least 4 visible at the start pose",
    )
    mount_xyz: list[float] = param(
        [0.0, 0.0, 0.15], "Position of O's origin in the flange frame (joint 6's DH frame).", "m", lengths=(3,)
    )
    mount_rpy_deg: list[float] = param(
        [0.0, 0.0, 0.0],
        """Orientation of O in the flange frame:
        roll, pitch, yaw (Drake's RollPitchYaw: about the fixed x, then y, then z axis).""",
        "deg",
        Range(-360.0, 360.0),
        lengths=(3,),
    )
    mass_kg: float = param(
        0.3,
        """Mass of the object, for the arm's dynamics (inertia of a solid
        ellipsoid with the body's semi-axes; for a mesh or the doll, with its bounding box's
        half-extents, at the box's centre).""",
        "kg",
        POSITIVE,
    )
    object: ObjectParams = field(default_factory=ObjectParams)


@dataclass
class ContourPointParams:
    """Step 3: which point p of the occluding contour is re-oriented, and how its contour tangent
    [u v] is measured in the initial image (T_p(S) = span(Xi(t0), u R(t0) + v C(t0)))."""

    mode: str = param(
        "head_top",
        """How p is chosen. head_top: the silhouette point farthest along
        the silhouette's principal axis, upwards (the paper's "top of the head", Figure 4(c)).
        uppermost: the literal topmost silhouette point (smallest image row); its tangent is always
        horizontal, so T_p(S) already projects to a row before any motion. image_point: point_px
        snapped to the nearest point of the silhouette. tangent_angle: the smooth contour point
        whose tangent is closest to tangent_angle_deg. image_line: no contour at all: the plane
        whose image is the line through point_px at tangent_angle_deg (§1: any plane whose
        intersection with the image is known).""",
        "",
        None,
        choices=CONTOUR_POINT_MODES,
    )
    point_px: list[float] = param(
        [],
        """Image point [x, y] (x = column, y = row, from the centre of
        the top-left pixel). Required for image_point and image_line, ignored (may be empty)
        otherwise; must lie inside the image: 0 <= x <= width - 1, 0 <= y <= height - 1.""",
        "px",
        lengths=(0, 2),
        also="2 entries, inside the image, for image_point and image_line",
    )
    tangent_angle_deg: float = param(
        0.0,
        """Angle against the image rows of the wanted tangent
        (tangent_angle) or of the line (image_line); positive turns down-right (image y points
        down); compared modulo 180 deg.""",
        "deg",
        Range(-180.0, 180.0),
    )
    half_window_px: float = param(
        15.0,
        """Half-length of the contour arc that checks the contour is
        smooth at p and refines p (local polynomial fit). Given for 480 image rows; scaled by
        height / 480.""",
        "px",
        POSITIVE,
        also="at least 3 px in the image; 2 x it within the object's image; point_px within it of the contour",
    )
    conic_half_arc_px: float = param(
        45.0,
        """Half-length of the contour arc fitted by a conic, which
        gives the tangent [u v] and the curvature at p. Given for 480 image rows; scaled by
        height / 480.""",
        "px",
        POSITIVE,
        also="at least 5 px in the image; 2 x it within the object's image",
    )
    unmix_outline: bool = param(
        False,
        """Step 3 keeps the outline pixels that blend the object with a
        lit background (the arm behind the limb), unmixed into the local background's colour plus
        a share of the object's, where the plain segmentation drops them and the edge steps in.
        It helps an object whose limb passes in front of the arm (a researcher's icosphere under
        VTK: 0.512 -> 0.094 deg) but harms where FXAA brightens the limb (the default object
        0.083 -> 0.168 deg), so it is off; clean frames only; RenderEngineGl unmixes nothing.""",
        "",
        None,
    )


@dataclass
class ControllerParams:
    """Steps 4-7: the adaptive (Broyden) Jacobian controller of joints 5 and 6 (the paper's ref.
    [20]) and its stopping rule. It sees only the control vector and its own joint commands."""

    period_s: float = param(
        1.0,
        """Control period: one Jacobian update and one new command for
        joints 5 and 6 per period (the paper's adaptive loop ran at about 1 Hz).""",
        "s",
        POSITIVE,
        also=">= 1 / camera.fps",
    )
    residual: str = param(
        "signed",
        """What the controller drives to zero. signed: the signed
        residuals s_i = lambda_i / sqrt(kappa_i^2 + lambda_i^2), with C_i = s_i^2: the same zero
        set as Theorem 1 but a regular root, so the Broyden steps do not stall near the goal.
        paper: Theorem 1's C_1, C_2 (Eq. 3) themselves, as the paper did.""",
        "",
        None,
        choices=RESIDUALS,
    )
    probe_deg: float = param(
        broyden.PROBE_STEP_DEG,
        """Size of the exploratory move of each of joints 5 and 6 that
        gives the initial Jacobian by finite differences (no prior estimate, Lemma 1); doubled, up
        to max_step_deg, while that Jacobian is ill-conditioned.""",
        "deg",
        POSITIVE,
        also="<= max_step_deg",
    )
    max_step_deg: float = param(
        broyden.MAX_STEP_DEG,
        """Largest joint move per control period (norm over joints 5
        and 6); longer Newton steps are shortened to it.""",
        "deg",
        Range(0.0, 90.0, lo_open=True),
    )
    min_update_deg: float = param(
        broyden.MIN_UPDATE_STEP_DEG,
        """Moves shorter than this do not update the Broyden
        Jacobian: they mostly measure tracking noise.""",
        "deg",
        NON_NEGATIVE,
    )
    max_condition: float = param(
        broyden.MAX_CONDITION,
        """Largest accepted condition number of the 2x2 Jacobian
        estimate; an update beyond it is rejected and the last good Jacobian kept.""",
        "",
        Range(1.0, None, lo_open=True),
    )
    tolerance: float = param(
        2e-3,
        """Convergence threshold (Step 7) on |s| (residual: signed) or
        on sqrt(|C|) (residual: paper): a pure number, the sine of an angle measured in the affine
        frame, so at most 1.""",
        "",
        Range(0.0, 1.0, lo_open=True),
    )
    consecutive: int = param(
        2, "Consecutive control updates below tolerance that count as converged.", "", COUNT, also="<= max_updates"
    )
    max_updates: int = param(
        30,
        """Budget of control updates, probes included, of each servo run (the
        half turn to the other solution at a joint limit starts a second run); a run not
        converged within it ends failed, back at its best pose.""",
        "",
        COUNT,
    )
    at_joint_limit: str = param(
        "other_solution",
        """What Steps 4-7 do when the zero of C they head for lies past
        joint 5's limit (the controller keeps pushing a joint held at its limit, issue 14 fault 5).
        other_solution: turn joint 6 half a turn (it lies near the optical ray, paper §5), which
        turns the image of T_p(S) by 180 deg, and servo again from there towards the zero set's
        other solution (Figure 3). fail: end failed, "goal beyond joint 5's limit". Commands never
        pass a limit either way.""",
        "",
        None,
        choices=AT_JOINT_LIMIT,
    )


@dataclass
class StrategyParams:
    """Steps 2 and 8 of the Object Re-Orientation Strategy, and how joint commands become
    motion."""

    sweep_amplitude_deg: float = param(
        20.0,
        """Step 2: joint 4 (the paper's z_1) turns by + and -
        this amplitude while the lights are tracked; the factorisation of all those frames gives
        the affine frame. The sweep must stay inside joint 4's limits.""",
        "deg",
        Range(0.0, 180.0, lo_open=True),
        also="start joint 4 +/- it within joint 4's limits",
    )
    sweep_duration_s: float = param(3.0, "Step 2: duration of the whole sweep (to +a, to -a, back).", "s", POSITIVE)
    settle_s: float = param(
        0.5,
        """Wait after a move before measuring: after the start move and
        after the Step-2 sweep (the arm and the tracker lag the command). Lengthened to the joint
        servo's settling time where that is longer (its lag decayed to 1 %, from kp and kd: 0.33 s
        at the defaults, 1.7 s at kp 100, kd 8).""",
        "s",
        POSITIVE,
    )
    step8_range_deg: float = param(
        40.0,
        """Step 8: the longest single joint-4 move of its search for
        the minimum of the 2-D Procrustes residual between the current and the initial light
        projections (same view up to an image rotation and translation). The search starts where
        the servo converged and may go, in such steps, as far as joint 4's limits.""",
        "deg",
        Range(0.0, 180.0, lo_open=True),
    )
    step8_speed_deg_s: float = param(
        20.0,
        """Step 8's joint-4 speed: its moves between the still poses
        where it measures the residual peak at 3x it.""",
        "deg/s",
        POSITIVE,
    )
    restore_rounds: int = param(
        3,
        """Rounds of Steps 4-8 at most. Step 8 turns joint 4, which keeps
        T_p(S) on a row only while joint 4 projects to an image column (the paper aligned the
        camera by hand, §5); when C is outside the tolerance after Step 8 (a rolled camera, p's
        line of sight off the optical axis), Steps 4-8 run again from there. 1: the paper's
        strategy, Step 8 once.""",
        "",
        COUNT,
    )
    restore_tolerance: float = param(
        2e-3,
        """|y| after Step 8 (the convergence test's norm, as
        controller.tolerance, whose value it has by default) above which another round of Steps
        4-8 runs: Theorem 1's goal holds at the restored view only if C still passes the servo's
        own test there. Each round converges to where the view is t0's turned in the image and C
        = 0, which is the goal under perspective too (p stays on the rim, its tangent on a row);
        one round stops |s| ~ 0.006-0.01 short of it at 2-3 m (0.1-0.2 deg). A later round starts
        from the last round's Jacobian, so it costs about three control updates.""",
        "",
        Range(0.0, 1.0, lo_open=True),
    )
    move_fraction: float = param(
        0.6,
        """Fraction of each control period spent moving smoothly to the
        new command; the rest lets the arm settle before the control vector is sampled again.""",
        "",
        Range(0.0, 1.0, lo_open=True),
    )


@dataclass
class ZoomFault:
    """Fault 1 (issue 14): the camcorder's zoom changes its focal length during the run (the
    paper's camera had a zoom). The controller is not told: the affine frame and Theorem 1's
    C functions are measured in whatever image arrives, and the Broyden Jacobian adapts. The
    station renders it by resampling about the principal point (`sim/faults_camera.py`)."""

    t: float = param(
        0.0,
        """Simulated time at which the zoom starts, from the start of the
        run (the default scenario servos from about 5 s to 20 s).""",
        "s",
        NON_NEGATIVE,
        also="before the run's end (its time budget)",
    )
    factor: float = param(
        1.0,
        """Focal length after the zoom over the focal length before it:
        1 is no zoom (no fault), 1.3 zooms in by 30 %, 0.7 out by 30 %. A zoom in is rendered at
        ceil(factor) times the resolution so that the magnified frames keep their detail.""",
        "",
        Range(0.5, 2.0),
        also="width and height x ceil(factor) <= 8192 when factor > 1",
    )
    duration_s: float = param(
        1.0,
        """Time the zoom takes, from the old focal length to the new one
        (a smooth blend; a camcorder's zoom motor takes about a second for 30 %); 0 is a jump
        between two frames.""",
        "s",
        NON_NEGATIVE,
        also="t + duration_s before the run's end (its time budget)",
    )


@dataclass
class CameraBumpFault:
    """Fault 2 (issue 14): the camera is knocked during the run: it turns about its optical ray
    and/or moves, between two frames, and stays there. The affine frame (attached to the lights)
    stays valid; the goal becomes T_p(S) projecting to a row of the moved camera, and the ground
    truth is evaluated in the moved camera."""

    t: float = param(
        0.0,
        """Simulated time of the bump, from the start of the run. No bump
        while roll_deg and shift_m are zero.""",
        "s",
        NON_NEGATIVE,
        also="before the run's end (its time budget)",
    )
    roll_deg: float = param(
        0.0,
        """Turn of the camera about its own optical ray (positive turns the
        image clockwise: x right, y down, z along the ray).""",
        "deg",
        Range(-45.0, 45.0),
    )
    shift_m: list[float] = param(
        [0.0, 0.0, 0.0],
        """Move of the camera's optical centre in its own frame before
        the bump (x along the image rows, y down the columns, z along the ray).""",
        "m",
        Range(-0.5, 0.5),
        lengths=(3,),
    )


@dataclass
class Faults:
    """Faults during a run (issue 14), each at a time of its own; none by default. The control
    path is never told of them: the run must cope with what the camera shows."""

    zoom: ZoomFault = field(default_factory=ZoomFault)
    camera_bump: CameraBumpFault = field(default_factory=CameraBumpFault)
    # Image-space faults (sim/faults_image.py): a light hidden for a while, spurious reflections.
    occlusion: OcclusionFault = field(default_factory=OcclusionFault)
    reflection: ReflectionFault = field(default_factory=ReflectionFault)

    def zooms(self) -> bool:
        """True when the focal length changes during the run."""
        return self.zoom.factor != 1.0

    def bumps(self) -> bool:
        """True when the camera is moved during the run."""
        return self.camera_bump.roll_deg != 0.0 or any(x != 0.0 for x in self.camera_bump.shift_m)


@dataclass
class Scenario:
    """One run's whole set-up: the arm's poses, the camera, the object and its lights, Step 3's
    contour point, the controller, the strategy, the camera noise, the simulation and the faults
    during the run."""

    seed: int = param(
        0,
        """Seed of every random draw: the camera's intensity noise (drawn from the
        seed and the frame time) and the accuracy experiment's start poses. Same seed, same
        run.""",
        "",
        Range(0, 2**32 - 1),
    )
    nominal_joints_deg: list[float] = param(
        [0.0, 90.0, -90.0, 0.0, 90.0, 0.0],
        """Joint angles 1-6 of
        the pose the camera is aligned at (paper §5): it looks along joint 6's axis, image columns
        along joint 4's axis; the 90 deg bend of joint 5 puts joint 6 on the optical ray. Changing
        it moves the camera, not the start of the run. Within the PUMA 560's joint limits.""",
        "deg",
        lengths=(6,),
        also=f"within the joint limits {_LIMITS}",
    )
    initial_joints_deg: list[float] = param(
        [],
        """Joint angles 1-6 every run starts from (the
        initial view of Step 1, Figure 4(c)); empty means nominal_joints_deg, the camera already
        aligned (Figure 4(a,b)). The packaged default starts joint 5 at 75 deg, 15 deg off the
        alignment. Within the joint limits.""",
        "deg",
        lengths=(0, 6),
        also="within the joint limits, as nominal_joints_deg",
    )
    camera: CameraParams = field(default_factory=CameraParams)
    end_effector: EndEffectorParams = field(default_factory=EndEffectorParams)
    contour_point: ContourPointParams = field(default_factory=ContourPointParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    strategy: StrategyParams = field(default_factory=StrategyParams)
    image_noise_std: float = param(
        0.0,
        """Standard deviation of the zero-mean Gaussian intensity
        noise added to every rendered frame before the strategy reads it (the tracker and Step 3), in
        grey levels of the 8-bit image (0-255 scale). 0: noiseless images.""",
        "grey levels (0-255)",
        Range(0.0, 255.0),
    )
    plant_time_step: float = param(
        0.002,
        """Time step of the arm's discrete MultibodyPlant; at most
        one camera frame (1 / camera.fps).""",
        "s",
        POSITIVE,
        also="<= 1 / camera.fps; >= 1 / (1000 camera.fps); kd h < 2 and kp h^2 + 2 kd h < 4 (h = it)",
    )
    kp: float = param(
        400.0,
        """Proportional gain of the arm's own joint controller (inverse
        dynamics, the same on every joint): the low-level position servo under the strategy's
        commands (the paper's RCCL), not the visual servo.""",
        "1/s^2",
        POSITIVE,
        also="kp h^2 + 2 kd h < 4, h = plant_time_step (a stable joint servo)",
    )
    kd: float = param(
        40.0,
        """Derivative gain of that joint controller; kd = 2 sqrt(kp) is critical
        damping.""",
        "1/s",
        POSITIVE,
        also="kd h < 2 and kp h^2 + 2 kd h < 4, h = plant_time_step",
    )
    faults: Faults = field(default_factory=Faults)

    def initial_q(self) -> np.ndarray:
        """The start pose (rad): `initial_joints_deg`, or the nominal pose when it is empty."""
        q = self.initial_joints_deg or self.nominal_joints_deg
        return np.deg2rad(np.asarray(q, float))

    def nominal_q(self) -> np.ndarray:
        """The pose the camera is aligned at (rad)."""
        return np.deg2rad(np.asarray(self.nominal_joints_deg, float))


# ----------------------------------------------------------------------------------------------
# Validation: every number finite and in its documented range, then the relations between fields
# ----------------------------------------------------------------------------------------------
def _number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


_NUMBER_WITH_UNIT = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*[^\d\s.].*$")


def _number_hint(value: Any, schema: Any) -> str:
    """For a number written with its unit or in quotes ("3 m", "10°", "3"): how to write it."""
    if schema not in (int, float) or not isinstance(value, str):
        return ""
    m = _NUMBER_WITH_UNIT.match(value)
    if m:
        return ": write the number alone, in the key's unit"
    if _YAML12_FLOAT.match(value.strip()) or _YAML_INT.match(value.strip()):
        return f": write it without quotes ({value.strip()})"
    return ""


def _fmt(v: Any, limit: int = 60) -> str:
    text = repr(v)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _check_number(key: str, v: Any, rng: Range | None, unit: str) -> None:
    if not _number(v):
        raise ScenarioError(f"{key} must be a number, got {_fmt(v)}")
    if not math.isfinite(float(v)):
        raise ScenarioError(f"{key} must be a finite number, got {v}")
    if rng is not None and float(v) not in rng:
        raise ScenarioError(f"{key} must be in {rng}{' ' + unit if unit else ''}, got {_num(v)}")


def _check_fields(obj: Any, prefix: str = "") -> None:
    """Each field against its metadata (param): lengths, finiteness, range, choices."""
    for f in dataclasses.fields(obj):
        key, v, m = f"{prefix}{f.name}", getattr(obj, f.name), f.metadata
        if dataclasses.is_dataclass(v):
            _check_fields(v, key + ".")
        elif m.get("choices"):
            if v not in m["choices"]:
                raise ScenarioError(f"{key} must be one of {', '.join(m['choices'])}, got {v!r}")
        elif isinstance(v, str) or m.get("switch"):
            continue  # free text (a file name): checked where it is used; a switch: typed on load
        elif isinstance(v, list):
            if m.get("lengths") and len(v) not in m["lengths"]:
                want = " or ".join(str(n) for n in m["lengths"])
                raise ScenarioError(f"{key} must have {want} entries, got {len(v)}")
            for i, item in enumerate(v):
                if m.get("row_length"):
                    if not isinstance(item, list) or len(item) != m["row_length"]:
                        raise ScenarioError(f"{key}[{i}] must be [x, y, z], got {_fmt(item)}")
                    for j, x in enumerate(item):
                        _check_number(f"{key}[{i}][{j}]", x, m["range"], m["unit"])
                else:
                    _check_number(f"{key}[{i}]", item, m["range"], m["unit"])
        else:
            _check_number(key, v, m.get("range"), m.get("unit", ""))


def validate(s: Scenario) -> Scenario:
    """Refuse (ScenarioError, one line naming the key) any value outside its documented range,
    NaN or infinity, a vector of the wrong length, and relations between fields that cannot hold.
    Needs no geometry; `scenario_checks.check_scenario` adds the checks that do."""
    c = s.camera
    if not all(_number(v) and MIN_IMAGE_SIDE <= v <= MAX_IMAGE_SIDE for v in (c.width, c.height)):
        raise ScenarioError(
            f"camera resolution (camera.width x camera.height) must be positive, {MIN_IMAGE_SIDE} to "
            f"{MAX_IMAGE_SIDE} px per side, got {c.width}x{c.height}"
        )
    lights = s.end_effector.lights
    if len(lights) < 4:
        raise ScenarioError(f"need at least 4 lights for an affine frame (end_effector.lights), got {len(lights)}")
    _check_fields(s)

    if c.far_m <= c.near_m + 0.02:
        raise ScenarioError(
            f"camera.far_m ({c.far_m:g} m) must exceed camera.near_m ({c.near_m:g} m) by more "
            "than 0.02 m (the depth image spans 1 cm inside each end)"
        )
    if not c.near_m < c.distance_m < c.far_m:
        raise ScenarioError(
            f"camera.distance_m ({c.distance_m:g} m) must lie inside the clipping range "
            f"camera.near_m .. camera.far_m ({c.near_m:g} .. {c.far_m:g} m)"
        )
    if s.plant_time_step > 1.0 / c.fps:
        raise ScenarioError(
            f"plant_time_step ({s.plant_time_step:g} s) must not exceed one camera frame "
            f"(1 / camera.fps = {1.0 / c.fps:g} s)"
        )
    if 1.0 / c.fps > s.controller.period_s:
        raise ScenarioError(
            f"camera.fps ({c.fps:g} Hz) gives no frame within a control period (controller.period_s "
            f"{s.controller.period_s:g} s): the controller would measure the same image twice"
        )
    if 1.0 / c.fps / s.plant_time_step > MAX_STEPS_PER_FRAME:
        raise ScenarioError(
            f"plant_time_step ({s.plant_time_step:g} s) takes {1.0 / c.fps / s.plant_time_step:.3g} plant steps per "
            f"camera frame (1 / camera.fps), more than {MAX_STEPS_PER_FRAME} (each about 40 us of computing)"
        )
    h = s.plant_time_step
    # The joint servo's torque is computed from the state at the start of each plant step and held
    # over it, v+ = v + h (-kp e - kd v), e+ = e + h v+ (unit inertia after M(q)): Jury's test
    # gives the stable gains, kd h < 2 and kp h^2 + 2 kd h < 4. Beyond them the arm diverges.
    if not (s.kd * h < 2.0 and s.kp * h * h + 2.0 * s.kd * h < 4.0):
        raise ScenarioError(
            f"kp ({s.kp:g} 1/s^2) and kd ({s.kd:g} 1/s) at plant_time_step {h:g} s make the arm's joint servo "
            f"unstable: need kd * plant_time_step < 2 and kp * plant_time_step^2 + 2 kd * plant_time_step < 4 "
            f"(got {s.kd * h:.3g} and {s.kp * h * h + 2.0 * s.kd * h:.3g})"
        )
    for name in ("nominal_joints_deg", "initial_joints_deg"):
        q = getattr(s, name)
        if not q:
            continue
        bad = ~puma.within_limits(np.deg2rad(q))
        if bad.any():
            j = int(np.argmax(bad))
            lo, hi = puma.LIMITS_DEG[j]
            raise ScenarioError(f"{name}: joint {j + 1} = {q[j]} deg is outside its limits [{lo:g}, {hi:g}] deg")
    ctl = s.controller
    if ctl.consecutive > ctl.max_updates:
        raise ScenarioError(
            f"controller.consecutive ({ctl.consecutive}) must not exceed controller.max_updates "
            f"({ctl.max_updates}): the run could never count that many updates below tolerance"
        )
    if ctl.probe_deg > ctl.max_step_deg:
        raise ScenarioError(
            f"controller.probe_deg ({ctl.probe_deg:g} deg) must not exceed controller.max_step_deg "
            f"({ctl.max_step_deg:g} deg)"
        )
    cp = s.contour_point
    if cp.mode in ("image_point", "image_line"):
        if len(cp.point_px) != 2:
            raise ScenarioError(f"contour_point.point_px must be [x, y] when mode is {cp.mode}")
        x, y = cp.point_px
        if not (0 <= x <= c.width - 1 and 0 <= y <= c.height - 1):
            raise ScenarioError(
                f"contour_point.point_px ({x:g}, {y:g}) is outside the {c.width}x{c.height} image "
                f"(0 <= x <= {c.width - 1}, 0 <= y <= {c.height - 1})"
            )
    z = s.faults.zoom
    if z.factor > 1.0 and max(c.width, c.height) * math.ceil(z.factor) > MAX_IMAGE_SIDE:
        raise ScenarioError(
            f"faults.zoom.factor {z.factor:g}: a zoom in renders at {math.ceil(z.factor)}x the "
            f"{c.width}x{c.height} image, more than {MAX_IMAGE_SIDE} px a side"
        )
    _check_occlusion(s)
    _check_object(s.end_effector.object)
    return s


def _check_occlusion(s: Scenario) -> None:
    """The occluder hides lights that exist, each named once, at least one (issue 14, fault 3)."""
    o, n = s.faults.occlusion, len(s.end_effector.lights)
    if not o.active():
        return
    if not o.lights:
        raise ScenarioError(
            f"faults.occlusion.lights is empty but faults.occlusion.duration_s is {o.duration_s:g} s: "
            "name the lights to hide, or set duration_s to 0 (no occlusion)"
        )
    bad = [k for k in o.lights if not 0 <= k < n]
    if bad:
        raise ScenarioError(f"faults.occlusion.lights must name lights 0..{n - 1} (end_effector.lights), got {bad}")
    twice = sorted({k for k in o.lights if o.lights.count(k) > 1})
    if twice:
        raise ScenarioError(f"faults.occlusion.lights names light {twice[0]} more than once: {o.lights}")


def _check_object(o: ObjectParams) -> None:
    """A mesh object needs a mesh file that exists (or whose package is installed); a mesh file
    given to another kind is a forgotten `kind: mesh` (the run went on with the ellipsoids)."""
    if o.kind != "mesh":
        if o.mesh:
            raise ScenarioError(
                f"end_effector.object.mesh names {o.mesh}, but end_effector.object.kind is {o.kind}, which "
                "ignores it: add `kind: mesh` to end_effector.object (or remove mesh)"
            )
        return
    from .mesh_source import MeshSourceError, resolve_mesh

    if not o.mesh:
        raise ScenarioError("end_effector.object.mesh must name a mesh file when end_effector.object.kind is mesh")
    try:
        resolve_mesh(o.mesh)
    except MeshSourceError as exc:
        raise ScenarioError(f"end_effector.object.mesh: {exc}") from None


# ----------------------------------------------------------------------------------------------
# Loading and writing
# ----------------------------------------------------------------------------------------------
# Keys of earlier versions' scenarios and where they went: a scenario from an older version names
# them, and "unknown key" alone sent its user to the reference to guess the new name.
RENAMED_KEYS = {
    "occlusion": "faults.occlusion (the image faults moved under faults:)",
    "reflection": "faults.reflection (the image faults moved under faults:)",
    "faults.occlusion.light": "faults.occlusion.lights, a list of indices (light: 2 is now lights: [2])",
}


def _leaf_keys(schema: Any, prefix: str = "") -> list[str]:
    """Every dotted leaf key of a dataclass schema (camera.width, ...; not the sections)."""
    out = []
    for name, hint in typing.get_type_hints(schema).items():
        if dataclasses.is_dataclass(hint):
            out += _leaf_keys(hint, f"{prefix}{name}.")
        else:
            out.append(prefix + name)
    return out


def unknown_key_hint(where: str, key: str, keys: list[str], in_spec: bool = False) -> str:
    """The rest of an "unknown key" message: the key's new name if it was renamed, else where a
    key of that name is in the scenario (one level off: `end_effector.mesh`), else the nearest
    key of that section (a typo), else nothing."""
    import difflib

    if where in RENAMED_KEYS:
        return f": renamed to {RENAMED_KEYS[where]}"
    parent = where[: -len(key)]  # "camera." of "camera.distnace_m"; "" at the root
    # A sweep spec holds a scenario under `scenario:`; its own keys are not the scenario's.
    base = "scenario." if in_spec else ""
    if (
        (not in_spec and where.split(".")[0] in (*_SECTIONS, key))
        or where.startswith("scenario.")
        or (in_spec and "." not in where)
    ):
        elsewhere = [k for k in _leaf_keys(Scenario) if k.rsplit(".", 1)[-1] == key and base + k != where]
        if len(elsewhere) == 1:
            return f": it is {base + elsewhere[0]!r}"
    near = difflib.get_close_matches(key, keys, n=1, cutoff=0.6)
    if near:
        return f": did you mean {parent + near[0]!r}?"
    return f" ({parent.rstrip('.') or 'top-level'} keys: {', '.join(keys)})" if keys else ""


_SECTIONS = ("camera", "end_effector", "contour_point", "controller", "strategy", "faults")


def check_yaml_types(
    value: Any,
    schema: Any,
    path: str = "",
    error: type[ScenarioError] = ScenarioError,
    root: str = "the scenario (its YAML root)",
) -> None:
    """Check raw YAML `value` against a dataclass `schema` (nested dataclasses, lists, optional
    and union fields, int/float/str/bool) before `yaml_load_typed` reads it, and raise `error`
    naming the offending key: yaml_load_typed's own errors ("invalid literal for int()") do not.
    Used for scenarios and for sweep specs (`root` names the top level in messages)."""
    origin = typing.get_origin(schema)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(schema) if a is not type(None)]
        if value is None and len(options) < len(typing.get_args(schema)):
            return
        sections = [o for o in options if dataclasses.is_dataclass(o)]
        if isinstance(value, dict) and len(sections) == 1:
            # A mapping can only be that section: its own error names the key ("range must be
            # ValueRange, got {...}" hid an unknown key inside it).
            check_yaml_types(value, sections[0], path, error, root)
            return
        for option in options:
            try:
                check_yaml_types(value, option, path, error, root)
                return
            except ScenarioError:
                pass
        names = " or ".join(getattr(o, "__name__", str(o)) for o in options)
        raise error(f"{path} must be {names}, got {_fmt(value)}")
    if dataclasses.is_dataclass(schema):
        if not isinstance(value, dict):
            keys = ", ".join(typing.get_type_hints(schema))
            hint = ""
            if isinstance(value, str) and Path(value).suffix.lower() in (".obj", ".stl", ".ply"):
                hint = f"; a mesh file: {path}: {{kind: mesh, mesh: {value}}}"
            raise error(f"{path or root} must be a mapping of keys ({keys}), got {_fmt(value)}{hint}")
        hints = typing.get_type_hints(schema)
        units = {f.name: f.metadata.get("unit", "") for f in dataclasses.fields(schema)}
        for key, v in value.items():
            where = f"{path}.{key}" if path else str(key)
            if key not in hints:
                hint = unknown_key_hint(where, str(key), list(hints), in_spec=root == "spec")
                raise error(f"unknown key {where!r}{hint}")
            try:
                check_yaml_types(v, hints[key], where, error, root)
            except ScenarioError as exc:
                # "3 m" for a number: the hint names the key's own unit, so that "10 mm" is not
                # taken for 10 m.
                tail = "the key's unit"
                if units.get(key) and str(exc).endswith(tail):
                    raise error(f"{str(exc)[: -len(tail)]}{units[key]} (the key's unit)") from None
                raise
        return
    if origin is list:
        if not isinstance(value, list):
            raise error(f"{path} must be a list, got {_fmt(value)}")
        (item,) = typing.get_args(schema) or (None,)
        for i, v in enumerate(value):
            if item is not None:
                check_yaml_types(v, item, f"{path}[{i}]", error, root)
        return
    ok = {
        int: lambda v: isinstance(v, int) and not isinstance(v, bool),
        float: lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
        str: lambda v: isinstance(v, str),
        bool: lambda v: isinstance(v, bool),
    }.get(schema)
    if ok is not None and not ok(value):
        raise error(f"{path} must be {schema.__name__}, got {_fmt(value)}{_number_hint(value, schema)}")


# YAML 1.2's floats (the core schema, which Drake's yaml_load_typed reads): PyYAML's YAML 1.1
# resolver wants a dot in a float, so `1e-3`, `1E6` and `-2e+1` would reach check_yaml_types as
# strings and be refused although yaml_load_typed reads them (and yaml_dump_typed writes them).
_YAML12_FLOAT = re.compile(
    r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
)
_YAML_INT = re.compile(r"^[-+]?[0-9]+$")


def _strict_loader() -> type:
    """A PyYAML SafeLoader with YAML 1.2's float syntax that refuses a key given twice in one
    mapping: PyYAML keeps the last silently, so `seed: 1` then `seed: 2` would run with 2 while
    the file also says 1."""
    import yaml

    class StrictLoader(yaml.SafeLoader):
        pass

    StrictLoader.yaml_implicit_resolvers = {
        k: [(tag, rx) for tag, rx in v if tag != "tag:yaml.org,2002:float"]
        for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }
    StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _YAML12_FLOAT, list("-+0123456789."))

    def construct_float(loader: yaml.SafeLoader, node: yaml.Node) -> float | int:
        text = loader.construct_scalar(node)
        return int(text) if _YAML_INT.match(text) else float(text.lower().replace(".inf", "inf").replace(".nan", "nan"))

    def construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict:
        seen: dict = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                # `<<: *base` is not a key given twice: the mapping's own keys override what it
                # merges (SafeLoader.construct_mapping flattens it below, as yaml_load_typed reads
                # it). Constructing the `<<` key itself failed: "no constructor for ...:merge".
                continue
            key = loader.construct_object(key_node)
            if key in seen:
                mark = key_node.start_mark
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} given twice (line {seen[key]} and line {mark.line + 1})", mark
                )
            seen[key] = key_node.start_mark.line + 1
        return yaml.SafeLoader.construct_mapping(loader, node)

    StrictLoader.add_constructor("tag:yaml.org,2002:float", construct_float)
    StrictLoader.add_constructor("tag:yaml.org,2002:map", construct_mapping)
    return StrictLoader


def read_yaml(text: str) -> Any:
    """Parse YAML text as yaml_load_typed will read it (YAML 1.2 floats), refusing duplicate keys
    (yaml.YAMLError). For scenarios and sweep specs, before their types are checked."""
    import yaml

    return yaml.load(text, Loader=_strict_loader())  # noqa: S506 -- a SafeLoader subclass


def yaml_problem(exc: Exception) -> str:
    """A YAML parse error (read_yaml's) in one line: where, and what in the user's terms. For
    scenarios and sweep specs alike: the spec's said only "not valid YAML at line 2, column 1",
    not that a key was given twice there."""
    mark = getattr(exc, "problem_mark", None)
    at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
    problem = getattr(exc, "problem", None) or "parse error"
    if "'\\t'" in problem:
        problem += " (YAML indents with spaces, never tabs)"
    if problem == "but found another document":
        # PyYAML's "expected a single document in the stream; but found another document".
        problem = "a second YAML document starts here (a `---` line): the file must hold one"
    return f"not valid YAML{at}: {problem}"


def not_utf8(exc: UnicodeDecodeError) -> str:
    """Where a YAML file stops being UTF-8, in an editor's terms: Python's "'utf-8' codec can't
    decode byte 0xe9 in position 39" counts bytes from the start, which no editor shows, and does
    not say what to do. A comment's accented letter saved as Latin-1 (or a Windows code page) is
    the usual cause."""
    raw = bytes(exc.object)
    before = raw[: exc.start]
    line = before.count(b"\n") + 1
    column = exc.start - (before.rfind(b"\n") + 1) + 1
    return (
        f"not UTF-8 text: byte 0x{raw[exc.start]:02x} at line {line}, column {column} "
        "(saved in another encoding, e.g. Latin-1 or UTF-16): save it as UTF-8"
    )


# A scenario is a page of YAML (the packaged default is 2 kB); a file of more is not one.
MAX_SCENARIO_BYTES = 1 << 20


def _read_bounded(path: Path) -> str:
    """The text of `path` (a file, a pipe or a device), refused past MAX_SCENARIO_BYTES."""
    with open(path, "rb") as f:
        raw = f.read(MAX_SCENARIO_BYTES + 1)
    if len(raw) > MAX_SCENARIO_BYTES:
        raise ScenarioError(f"scenario {path} is larger than {MAX_SCENARIO_BYTES >> 20} MB: not a scenario file")
    return raw.decode("utf-8")


def load_scenario(filename: str | Path | None = None, data: str | None = None) -> Scenario:
    """Load and validate a scenario: the packaged default (`default.yaml`) overridden by the keys
    of `filename` or of the YAML text `data`. A file or text with no keys at all (empty, or only
    comments) overrides nothing, so it means the packaged default. Unknown keys, wrong types and
    impossible values raise ScenarioError (one line naming the key)."""
    import yaml
    from pydrake.common.yaml import yaml_load_typed

    if filename is None and data is None:
        filename = DEFAULT_SCENARIO
    if isinstance(filename, str) and not filename.strip():
        raise ScenarioError("the scenario file name is empty")
    if filename is not None and Path(filename).is_dir():
        raise ScenarioError(f"scenario {filename} is a directory, not a YAML file")
    if filename is not None and (missing := why_missing(filename)) is not None:
        what = f"not found: {filename}" if missing == "not found" else f"{filename} is {missing}"
        raise ScenarioError(f"scenario file {what}")
    if filename is not None and Path(filename).suffix.lower() in (".obj", ".stl", ".ply", ".glb", ".gltf", ".dae"):
        # A researcher's first try with their own object: the mesh given where its scenario goes
        # (before: "'utf-8' codec can't decode byte 0xd2", or "must be a mapping, got 'v -0.047 ...'").
        raise ScenarioError(
            f"{filename} is a mesh, not a scenario: --scenario takes a YAML file, and a mesh goes in its "
            f"end_effector.object, e.g. `end_effector: {{object: {{kind: mesh, mesh: {Path(filename).name}}}}}`"
        )
    where = filename or "<data>"
    try:
        # Not only regular files: `--scenario <(sed ... base.yaml)` is a pipe. Read to a bound, so
        # that /dev/zero is refused instead of filling the memory.
        text = data if data is not None else _read_bounded(Path(filename))
        raw = read_yaml(text)
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"cannot read scenario {filename}: {not_utf8(exc)}") from None
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario {filename}: {exc}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(f"bad scenario {where}: {yaml_problem(exc)}") from None
    if raw is not None:
        check_yaml_types(raw, Scenario)
    try:
        # A scenario file or snippet overrides the packaged default scenario key by key.
        base = yaml_load_typed(schema=Scenario, filename=str(DEFAULT_SCENARIO), defaults=Scenario())
        if raw is None or (filename is not None and Path(filename).resolve() == DEFAULT_SCENARIO.resolve()):
            s = base
        else:
            # The text already read, not the file again: a pipe (`<(...)`) reads only once.
            s = yaml_load_typed(schema=Scenario, data=text, defaults=base)
    except Exception as exc:  # noqa: BLE001 -- yaml_load_typed raises RuntimeError, TypeError... with long text
        msg = " ".join(str(exc).split())
        raise ScenarioError(f"bad scenario {where}: {msg}") from None
    if filename is not None:
        s = _mesh_beside_scenario(s, Path(filename))
    return validate(s)


def _mesh_beside_scenario(s: Scenario, filename: Path) -> Scenario:
    """A relative `end_effector.object.mesh` that is not found from the working directory but is
    found beside the scenario file means that file (a researcher keeps my.yaml and my.obj together
    and runs from elsewhere): it becomes an absolute path, so the resolved scenario written with a
    run (OUT/scenario.yaml) runs again from anywhere."""
    o = s.end_effector.object
    if o.kind != "mesh" or not o.mesh or "://" in o.mesh:
        return s
    mesh = Path(o.mesh).expanduser()
    beside = filename.resolve().parent / mesh
    if mesh.is_absolute() or mesh.is_file() or not beside.is_file():
        return s
    obj = dataclasses.replace(o, mesh=str(beside))
    return dataclasses.replace(s, end_effector=dataclasses.replace(s.end_effector, object=obj))


def with_overrides(s: Scenario, **changes: Any) -> Scenario:
    """A copy of `s` with top-level fields replaced, validated."""
    return validate(dataclasses.replace(s, **changes))


def dump_scenario(s: Scenario) -> str:
    """Every key of `s` as YAML (pydrake's yaml_dump_typed), loadable again by `load_scenario`."""
    from pydrake.common.yaml import yaml_dump_typed

    return yaml_dump_typed(s)


# ----------------------------------------------------------------------------------------------
# The scenario reference, rendered from the fields' metadata
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FieldDoc:
    """One leaf key of the scenario, as the reference shows it."""

    key: str  # dotted path, e.g. camera.distance_m
    type: str  # int, float, str, list[float], list[list[float]]
    doc: str
    unit: str
    allowed: str  # range, choices or shape, in words
    default: Any  # the packaged default scenario's value


def _type_name(t: Any) -> str:
    return t.__name__ if isinstance(t, type) else str(t).replace("typing.", "")


def _allowed(m: dict) -> str:
    text = _shape_and_range(m)
    return f"{text}; {m['also']}" if m.get("also") else text


def _shape_and_range(m: dict) -> str:
    if m.get("choices"):
        return " | ".join(m["choices"])
    if m.get("unit") == "path":
        return "file path or URI"
    if m.get("switch"):
        return "true | false"
    rng = "" if m.get("range") in (None, FINITE) else str(m["range"])
    if m.get("row_length"):
        shape = f"n x {m['row_length']}, n >= {m['min_rows']}"
        return f"{shape}; each {rng}" if rng else f"{shape}; finite"
    if m.get("lengths"):
        shape = " or ".join(str(n) for n in m["lengths"]) + " entries"
        return f"{shape}; each {rng}" if rng else f"{shape}; finite"
    return rng or "finite"


def scenario_fields(schema: type = Scenario, default: Any = None, prefix: str = "") -> list[FieldDoc]:
    """Every leaf key of the scenario with its documentation and its value in `default` (the
    packaged default scenario when None), in declaration order."""
    if default is None:
        default = load_scenario()
    hints = typing.get_type_hints(schema)
    out = []
    for f in dataclasses.fields(schema):
        value, key = getattr(default, f.name), prefix + f.name
        if dataclasses.is_dataclass(hints[f.name]):
            out += scenario_fields(hints[f.name], value, key + ".")
            continue
        m = f.metadata
        out.append(FieldDoc(key, _type_name(hints[f.name]), m.get("doc", ""), m.get("unit", ""), _allowed(m), value))
    return out


def _yaml_value(v: Any) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_yaml_value(x) for x in v) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v)


_REFERENCE_INTRO = """\
Every key of a scenario file, generated from the dataclasses in `tanview_drake/sim/scenario.py`.
A scenario file overrides the packaged default (`tanview_drake/sim/scenarios/default.yaml`) key by
key; the default column is that packaged value, which is what runs without `--scenario`. An empty
file overrides nothing. `tanview scenario --show F` prints the scenario that F resolves to.
Every number must be finite and in its range; a value that is not is refused before anything is
built, with one line naming the key (exit 2)."""


_GENERATED_BY = (
    "<!-- Generated by `tanview scenario --describe --markdown > docs/scenario.md` (make docs); do not edit. -->"
)


def describe_scenario(markdown: bool = False) -> str:
    """The scenario reference: every key with its meaning, unit, range and default, as plain text
    for the terminal or as Markdown (docs/scenario.md is this, with markdown=True)."""
    groups: dict[str, list[FieldDoc]] = {}
    for fd in scenario_fields():
        groups.setdefault(fd.key.split(".")[0] if "." in fd.key else "", []).append(fd)
    hints = typing.get_type_hints(Scenario)
    lines: list[str] = []
    if markdown:
        lines += [_GENERATED_BY, "", "# Scenario reference", "", _REFERENCE_INTRO]
    else:
        lines += ["Scenario reference", "", _REFERENCE_INTRO]
    for group, fields in groups.items():
        title = group if group else "top level"
        intro = " ".join((Scenario.__doc__ if not group else hints[group].__doc__ or "").split())
        lines.append("")
        if markdown:
            lines += [
                f"## {'`' + group + '`' if group else 'Top-level keys'}",
                "",
                intro,
                "",
                "| key | unit | allowed | default | meaning |",
                "|---|---|---|---|---|",
            ]
            for fd in fields:
                cells = [f"`{fd.key}`", fd.unit or "-", fd.allowed, f"`{_yaml_value(fd.default)}`", fd.doc]
                lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        else:
            lines += [f"[{title}]", *textwrap.wrap(intro, 96)]
            for fd in fields:
                unit = f", {fd.unit}" if fd.unit else ""
                lines += [
                    "",
                    f"  {fd.key} = {_yaml_value(fd.default)}   ({fd.type}{unit})",
                    *textwrap.wrap(f"allowed: {fd.allowed}", 96, initial_indent=" " * 6, subsequent_indent=" " * 15),
                    *textwrap.wrap(fd.doc, 96, initial_indent=" " * 6, subsequent_indent=" " * 6),
                ]
    return "\n".join(lines) + "\n"
