"""Checks of a scenario that need its geometry: the lights (Step 1's points must give Step 2 an
affine frame), the camera's clipping range and what the camera sees at the start pose.

This is input checking before anything is built, not the control path: it may read the true
geometry (the station's camera model, the object's pose from the arm's kinematics). The CLI calls
`check_scenario` on every scenario before it builds a diagram, so a scenario that cannot work is
refused with one line naming the key (ScenarioError) instead of failing, or running on, later.
"""

from typing import TYPE_CHECKING

import numpy as np
from pydrake.math import RigidTransform

from ..core import motion, puma
from . import objects
from .light_projector import ARM_PARTS, arm_reach_m, visible_light_projections
from .mesh_source import MeshSourceError
from .scenario import Scenario, ScenarioError, validate
from .station import CameraModel, camera_model, mount_transform

if TYPE_CHECKING:
    from ..vision.detection import Blobs

# The affine frame's third axis is the lights' spread out of their best-fit plane: below 1 % of
# their largest spread, that axis is mostly tracking noise and Step 2's factorisation is not rank 3.
MIN_OUT_OF_PLANE_RATIO = 1e-2
# The supervisor keeps its commands this far inside the joint limits (SupervisorParams.limit_margin).
LIMIT_MARGIN_DEG = 0.5
MIN_VISIBLE_LIGHTS = 4
# Smallest light the tracker finds, radius in px (a pixel-level fact of detection, not of a scene):
# measured with the default scene shrunk, lights of 2.25 px radius (160x120) are all tracked and
# those of 1.7 px (120x90) none; below about 2 px a light's blob fails the whole-light tests
# (vision/detection.py), which were measured on discs of 3 px and more.
MIN_LIGHT_RADIUS_PX = 2.0
# Step 3 fits a local polynomial (3 coefficients) to the contour over +-half_window_px about p: with
# fewer than 2 x 3 + 1 = 7 contour pixels it is fitted to noise.
MIN_HALF_WINDOW_PX = 3.0
# Step 3's conic has 5 coefficients: its arc needs more than 2 x 5 + 1 contour pixels.
MIN_CONIC_HALF_ARC_PX = 5.0
# The most camera frames a run may take: a simulated day at 30 Hz. A rendered frame and its tracking
# cost about 0.1 s (a 30 s run, 900 frames, takes 1-2 min), so this is already days of computing.
MAX_RUN_FRAMES = 86400 * 30
# The tracker's centroid error on a whole, noise-free rendered light: `tanview render` measures
# 0.053 px RMS over the default's five lights (README, Results), and `tanview accuracy --camera
# projected` draws its noise at this level. A pixel-level fact of Step 1, not of a scene.
TRACKER_CENTROID_ERROR_PX = 0.05
# Poses of the Step-2 sweep at which the light layout's conditioning is judged (evenly over +-a).
LAYOUT_SWEEP_POSES = 21


def check_scenario(s: Scenario) -> Scenario:
    """Refuse, with one line naming the key (ScenarioError), a scenario that cannot run: every
    check of `validate`, then the lights' geometry, the Step-2 sweep against joint 4's limits,
    the clipping range and the lights seen at the start pose. Returns `s` unchanged."""
    validate(s)
    check_colours(s)
    check_object_mesh(s)
    check_object_scale(s)
    check_lights(s)
    check_start_limits(s)
    check_sweep_limits(s)
    cam = _camera(s)
    X_WO = object_pose(s, s.initial_q())
    check_clipping_range(s, cam, X_WO)
    check_start_view(s, cam, X_WO)
    check_object_image(s, cam, X_WO)
    check_run_time(s)
    return s


def run_time_budget(s: Scenario) -> float:
    """The simulated time a re-orientation run of `s` is given (sim.diagram.time_budget, for the
    diagram `tanview reorient` builds, without building it)."""
    from ..core.broyden import BroydenParams
    from .diagram import strategy_time_budget, supervisor_params

    return float(strategy_time_budget(supervisor_params(s), BroydenParams.hold_periods, s.initial_q()))


def check_run_time(s: Scenario) -> None:
    """A run that cannot end in hours of computing (more frames than a simulated day at 30 Hz),
    and a fault timed after the run has ended (it would never happen, and the run would look
    like one that coped with it)."""
    t = run_time_budget(s)
    frames = t * s.camera.fps
    if frames > MAX_RUN_FRAMES:
        raise ScenarioError(
            f"a run may take {t:.3g} s of simulated time ({frames:.3g} camera frames at camera.fps), more than "
            f"{MAX_RUN_FRAMES} frames: shorten strategy.sweep_duration_s, strategy.settle_s, "
            "controller.max_updates x controller.period_s or strategy.step8_range_deg / step8_speed_deg_s"
        )
    f = s.faults
    timed = [
        ("faults.zoom.t", f.zoom.t, f.zooms()),
        ("faults.camera_bump.t", f.camera_bump.t, f.bumps()),
        ("faults.occlusion.t_start_s", f.occlusion.t_start_s, f.occlusion.active()),
        ("faults.reflection.t_start_s", f.reflection.t_start_s, f.reflection.active()),
    ]
    for key, when, on in timed:
        if on and when >= t:
            raise ScenarioError(
                f"{key} ({when:g} s) is after the run's end: a run is given at most {t:.4g} s of simulated "
                "time (Step 2's sweep, the update budget, Step 8), so the fault would never happen"
            )
    # A zoom still under way when the run ends is not the zoom asked for (1e300 s: none of it).
    if f.zooms() and f.zoom.t + f.zoom.duration_s > t:
        raise ScenarioError(
            f"faults.zoom ends at {f.zoom.t + f.zoom.duration_s:.4g} s (t + duration_s), after the run's end: a run "
            f"is given at most {t:.4g} s of simulated time, so it would see only part of the zoom; shorten "
            "faults.zoom.duration_s"
        )


def check_colours(s: Scenario) -> None:
    """Step 3 segments the silhouette by its chromaticity rgb / (r + g + b) against a black
    background, and drops pixels closer in chromaticity to the rod's colour than to the object's
    (vision.contour.silhouette_mask): a black or invisible object has no silhouette, and a rod of
    the object's chromaticity takes the whole silhouette with it."""
    import inspect

    from ..vision.contour import silhouette_mask

    e = s.end_effector
    rgb, alpha = np.asarray(e.object_rgba[:3], float), e.object_rgba[3]
    if alpha == 0.0:
        raise ScenarioError("end_effector.object_rgba has alpha 0: the object is invisible and has no silhouette")
    if rgb.max() * 255.0 < 1.0:
        raise ScenarioError(
            f"end_effector.object_rgba {list(e.object_rgba)} is black: the silhouette is segmented by its colour "
            "against the black background, and black has none"
        )
    check_object_not_white(s)
    tol = inspect.signature(silhouette_mask).parameters["tol"].default
    for name, rgba in (("arm", puma.ARM_CAMERA_RGBA), ("pedestal", puma.PEDESTAL_CAMERA_RGBA)):
        # The arm is behind the object in the camera's view: of its chromaticity, the silhouette
        # takes it in (a neutral grey object: 30 235 silhouette pixels against 16 225).
        other = np.asarray(rgba[:3], float)
        if np.linalg.norm(rgb / rgb.sum() - other / other.sum()) <= tol:
            raise ScenarioError(
                f"end_effector.object_rgba {list(e.object_rgba)} has the chromaticity of the {name} behind it "
                f"{list(rgba)} (within {tol:g}): Step 3 tells the object from it by colour; give the object a hue"
            )
    if e.object.kind != "ellipsoids":
        return  # no rod
    rod = np.asarray(e.rod_rgba[:3], float)
    if rod.sum() > 0 and np.linalg.norm(rgb / rgb.sum() - rod / rod.sum()) <= tol:
        raise ScenarioError(
            f"end_effector.rod_rgba {list(e.rod_rgba)} has the chromaticity of end_effector.object_rgba "
            f"{list(e.object_rgba)} (within {tol:g}): Step 3 tells the rod from the object by colour"
        )


def check_object_not_white(s: Scenario) -> None:
    """The lights are found as pixels whose every channel reaches the tracker's threshold (Step
    1), and Step 3 drops such pixels from the silhouette as lights. The renderer's headlight
    makes the object's most lit pixel 255 x rgb x camera.light_intensity (measured on the default
    object: 255, 168, 53 for 0.45, 0.22, 0.07 at 3): where its smallest channel reaches the
    threshold there, the object shows a white patch that the tracker takes for lights and Step 3
    cuts out of its silhouette (a white object was refused only at Step 3, "the contour is not
    smooth")."""
    from ..vision.tracking import TrackParams

    e, c = s.end_effector, s.camera
    peak = 255.0 * float(min(e.object_rgba[:3])) * c.light_intensity
    threshold = TrackParams().threshold
    if peak >= threshold:
        top = threshold / (255.0 * c.light_intensity)
        raise ScenarioError(
            f"end_effector.object_rgba {list(e.object_rgba)} renders white where it faces the camera "
            f"(its darkest channel reaches {min(peak, 255.0):.0f} of 255 under camera.light_intensity "
            f"{c.light_intensity:g}; lights are pixels of {threshold} and more): the tracker and Step 3 "
            f"cannot tell it from the lights; keep one colour channel below {top:.2g} or lower "
            "camera.light_intensity"
        )


def check_object_mesh(s: Scenario) -> None:
    """A mesh object's file must load into a solid (objects.load_raw_mesh says why not); loading
    it here also fills the cache the station reads."""
    if not objects.is_mesh_object(s):
        return
    try:
        objects.object_mesh(s)
    except MeshSourceError as exc:
        raise ScenarioError(f"end_effector.object.mesh: {exc}") from None


def check_object_scale(s: Scenario) -> None:
    """An object larger than the camera's distance from it holds the camera or fills the view: a
    mesh in millimetres read as metres (end_effector.object.scale 1 instead of 0.001)."""
    if not objects.is_mesh_object(s):
        return
    half = objects.bounding_box(s)[1]
    size = float(2.0 * np.linalg.norm(half))
    if size >= s.camera.distance_m:
        o = s.end_effector.object
        if o.scale > 1.0:
            # Scale 1000 (millimetres to metres turned the wrong way) was asked whether the
            # file is in millimetres "(scale 1)", a scale still 1000 times its own units.
            raise ScenarioError(
                f"end_effector.object is {2.0 * half.max():.4g} m across (mesh {o.mesh} at end_effector.object.scale "
                f"{o.scale:g}), not less than camera.distance_m ({s.camera.distance_m:g} m): the scale multiplies "
                f"the file's units into metres, so {o.scale:g} enlarges the mesh ({2.0 * half.max() / o.scale:.4g} "
                "units across in its file); a file in millimetres takes scale 0.001, centimetres 0.01, inches 0.0254"
            )
        raise ScenarioError(
            f"end_effector.object is {2.0 * half.max():.4g} m across ({size:.4g} m on its bounding box's diagonal; "
            f"mesh {o.mesh} at end_effector.object.scale {o.scale:g}), not less than camera.distance_m "
            f"({s.camera.distance_m:g} m): are the mesh's units millimetres (scale {o.scale * 1e-3:g}), "
            f"centimetres (scale {o.scale * 1e-2:g}) or inches (scale {o.scale * 0.0254:g})?"
        )


def _camera(s: Scenario) -> CameraModel:
    try:
        return camera_model(s)
    except ValueError as exc:
        raise ScenarioError(f"nominal_joints_deg: {exc}") from None


def lights_world(s: Scenario, X_WO: RigidTransform) -> np.ndarray:
    """The lights' world positions (n x 3) with the object at X_WO."""
    return np.asarray(s.end_effector.lights, float) @ X_WO.rotation().matrix().T + X_WO.translation()


def object_pose(s: Scenario, q: np.ndarray) -> RigidTransform:
    """Pose of the object frame O in the world at joint angles q (rad), from the DH kinematics
    (which the plant matches, tests/test_puma.py)."""
    return RigidTransform(puma.dh_forward_kinematics(np.asarray(q, float), 6)).multiply(mount_transform(s))


def _ellipsoids(s: Scenario) -> list[tuple[str, np.ndarray, np.ndarray]]:
    e = s.end_effector
    return [
        ("body", np.zeros(3), np.asarray(e.body_semi_axes, float)),
        ("head", np.array([0.0, 0.0, e.head_center_z]), np.asarray(e.head_semi_axes, float)),
    ]


def check_lights(s: Scenario) -> None:
    """Step 2 needs four non-coplanar lights (Property 2), each its own blob, and each outside
    the object that would hide it."""
    e = s.end_effector
    L = np.asarray(e.lights, float)
    d = np.linalg.norm(L[:, None, :] - L[None, :, :], axis=2)
    i, j = np.triu_indices(len(L), 1)
    close = d[i, j] < 2.0 * e.light_radius
    if close.any():
        k = int(np.argmax(close))
        raise ScenarioError(
            f"end_effector.lights[{i[k]}] and lights[{j[k]}] are {d[i[k], j[k]]:.4g} m apart, "
            f"less than 2 end_effector.light_radius ({2 * e.light_radius:g} m): they overlap"
        )
    sigma = np.linalg.svd(L - L.mean(axis=0), compute_uv=False)
    ratio = sigma[2] / sigma[0]
    if ratio < MIN_OUT_OF_PLANE_RATIO:
        raise ScenarioError(
            f"end_effector.lights are coplanar: their spread out of their best plane is {ratio:.2g} "
            f"of their largest spread (need >= {MIN_OUT_OF_PLANE_RATIO:g}); the affine frame needs "
            "four non-coplanar lights"
        )
    if objects.is_mesh_object(s):
        inside = objects.contains(s, L)
        if inside.any():
            k = int(np.argmax(inside))
            raise ScenarioError(f"end_effector.lights[{k}] {L[k].tolist()} is inside the object's mesh")
        return
    for k, p in enumerate(L):
        for name, centre, axes in _ellipsoids(s):
            if np.linalg.norm((p - centre) / axes) < 1.0:
                raise ScenarioError(f"end_effector.lights[{k}] {p.tolist()} is inside the object's {name}")


def check_start_limits(s: Scenario) -> None:
    """The supervisor keeps every command LIMIT_MARGIN_DEG inside the joint limits, the start pose
    included: a start in that band (joint 5 at 99.6 deg, limit 100) passed `validate` and then
    failed at t = 0 with "the joint-4 sweep ... would pass joint 4's limits", blaming joint 4."""
    q = np.degrees(s.initial_q())
    lo, hi = puma.LIMITS_DEG[:, 0], puma.LIMITS_DEG[:, 1]
    near = (q < lo + LIMIT_MARGIN_DEG) | (q > hi - LIMIT_MARGIN_DEG)
    if near.any():
        j = int(np.argmax(near))
        limit = lo[j] if q[j] < lo[j] + LIMIT_MARGIN_DEG else hi[j]
        raise ScenarioError(
            f"initial_joints_deg: joint {j + 1} = {q[j]:g} deg is within {LIMIT_MARGIN_DEG:g} deg of its limit "
            f"{limit:g} deg; the strategy keeps every command {LIMIT_MARGIN_DEG:g} deg inside the limits, so it "
            "cannot start there: start farther inside"
        )


def check_sweep_limits(s: Scenario) -> None:
    """Step 2's joint-4 sweep from the start pose must stay inside joint 4's limits."""
    q4 = float(np.degrees(s.initial_q()[3]))
    a = s.strategy.sweep_amplitude_deg
    lo, hi = puma.LIMITS_DEG[3] + [LIMIT_MARGIN_DEG, -LIMIT_MARGIN_DEG]
    if q4 - a < lo or q4 + a > hi:
        raise ScenarioError(
            f"strategy.sweep_amplitude_deg: the Step-2 sweep of joint 4 over {q4:g} +/- {a:g} deg "
            f"passes joint 4's limits [{puma.LIMITS_DEG[3][0]:g}, {puma.LIMITS_DEG[3][1]:g}] deg"
        )


def sweep_light_tracks(s: Scenario, cam: CameraModel) -> np.ndarray:
    """The lights' true image positions over Step 2's joint-4 sweep (q4 +- strategy.sweep_amplitude_deg
    from the start pose, LAYOUT_SWEEP_POSES poses): the measurement matrix W, 2F x n (u rows, then v
    rows, frame by frame), that Step 2 factorises, without noise, hiding or tracking."""
    q0, a = s.initial_q(), np.radians(s.strategy.sweep_amplitude_deg)
    L = np.asarray(s.end_effector.lights, float)
    rows = []
    for d in np.linspace(-a, a, LAYOUT_SWEEP_POSES):
        q = q0.copy()
        q[3] += d
        X = object_pose(s, q)
        rows.extend(cam.project(L @ X.rotation().matrix().T + X.translation()).T)
    return np.asarray(rows)


def centroid_error_px(s: Scenario) -> float:
    """The tracker's expected centroid error per light: its noise-free floor
    (TRACKER_CENTROID_ERROR_PX) with the image noise's share. A light's centroid over a disc of
    contrast D under pixel noise of std n moves by n / (2 sqrt(pi) D) px whatever its radius (the
    intensity-weighted mean's variance n^2 sum (x - xbar)^2 / (sum I)^2); D is at least the
    tracker's threshold."""
    from ..vision.tracking import TrackParams

    noise = s.image_noise_std / (2.0 * np.sqrt(np.pi) * TrackParams().threshold)
    return float(np.hypot(TRACKER_CENTROID_ERROR_PX, noise))


def light_layout_conditioning(s: Scenario, cam: CameraModel | None = None) -> tuple[float, float]:
    """How well Step 2's affine frame is determined by the light layout, as the camera sees it:
    (sigma3_px, error_deg). sigma3_px is the third singular value of the centred sweep matrix W
    (`sweep_light_tracks`) per image row of it, the rms image extent of the frame's third axis
    (Property 2 needs it: four coplanar lights leave it zero). A least-squares fit of Pi from n
    lights of centroid error e (`centroid_error_px`) determines that axis to about
    e / (sigma3_px sqrt(n)) rad, and T_p(S) = span(Xi(0), Q) inherits it (Step 3c), so error_deg
    is that angle in degrees. On a new user's six lights 2.3 mm out of a plane facing the camera
    it predicts 1.0 deg (the run: 1.1-1.4 deg); on the default 0.04 deg (the run: 0.09 deg)."""
    cam = _camera(s) if cam is None else cam
    W = sweep_light_tracks(s, cam)
    W = W - W.mean(axis=1, keepdims=True)
    sigma = np.linalg.svd(W, compute_uv=False)
    sigma3_px = float(sigma[2] / np.sqrt(W.shape[0])) if len(sigma) > 2 else 0.0
    n = W.shape[1]
    if sigma3_px <= 0.0:
        return 0.0, 90.0
    return sigma3_px, float(np.degrees(np.arctan(centroid_error_px(s) / (sigma3_px * np.sqrt(n)))))


def scenario_warnings(s: Scenario, tangent_target_deg: float) -> list[str]:
    """What a checked scenario can run but should not be trusted for, one line each: the rod on
    the contour near p (`rod_gap_at_p_px`), a light layout whose conditioning
    (`light_layout_conditioning`) alone would put T_p(S) more than `tangent_target_deg` off (the
    reorient verdict's target, given by the caller: sim does not know experiments' targets)."""
    warnings = []
    rod = rod_gap_at_p_px(s)
    if rod is not None and rod[0] < rod[1]:
        warnings.append(
            f"the reference rod's image comes within {rod[0]:.1f} px of the object's contour near p at the start "
            f"pose (Step 3 needs {rod[1]:.1f} px: it drops the rod's pixels, and the notch tilts its tangent, "
            "17.7 deg once); change initial_joints_deg or contour_point, or move the rod "
            "(end_effector.rod_height, rod_length)"
        )
    warnings += mesh_warnings(s)
    warnings += light_arm_warnings(s)
    warnings += servo_rest_warnings(s)
    sigma3_px, err = light_layout_conditioning(s)
    if err <= tangent_target_deg:
        return warnings
    L = np.asarray(s.end_effector.lights, float)
    out_of_plane = np.linalg.svd(L - L.mean(axis=0), compute_uv=False)[2] / np.sqrt(len(L))
    return warnings + [
        f"end_effector.lights are nearly coplanar as the camera sees them in Step 2's sweep: the affine frame's "
        f"third axis spans {sigma3_px:.2g} px rms against the tracker's {centroid_error_px(s):.2g} px centroid "
        f"error, which alone may put T_p(S) {err:.2g} deg off (target {tangent_target_deg:g} deg); spread the "
        f"lights out of their plane ({out_of_plane * 1e3:.2g} mm rms now), add lights, or widen "
        "strategy.sweep_amplitude_deg"
    ]


def servo_rest_warnings(s: Scenario) -> list[str]:
    """A joint servo (kp, kd) too soft for the controller's period: after each servo step's blend
    (strategy.move_fraction of controller.period_s) the lag must decay to 20 % of itself
    (`core.motion.servo_settle_time`) before the next update, or no frame is at rest and every
    update reads C (Eq. 3) of an arm still moving (kp 25, kd 10: 0.209 deg in 16 updates; kp 9,
    kd 6: 0.476 deg, where the default reaches 0.099 deg in 14)."""
    settle = motion.servo_settle_time(s.kp, s.kd)
    at_rest = (1.0 - s.strategy.move_fraction) * s.controller.period_s
    if settle <= at_rest:
        return []
    return [
        f"the joint servo (kp {s.kp:g}, kd {s.kd:g}) needs {settle:.2f} s after a step for its lag to decay to 20 %, "
        f"longer than the {at_rest:.2f} s a servo step leaves at rest before the next update "
        "((1 - strategy.move_fraction) x controller.period_s): each update reads C while the arm still moves; "
        "raise kp and kd, or lengthen controller.period_s"
    ]


def light_arm_warnings(s: Scenario) -> list[str]:
    """A light inside the arm's solids at the start pose (`light_projector.arm_reach_m`): a layout
    a real arm collides with. The run renders what the solid's surface leaves of the light, and
    the run's record says where else the arm went through it (`light_arm_overlap`)."""
    q = s.initial_q()
    X_WO = object_pose(s, q)
    L_W = lights_world(s, X_WO)
    reach = arm_reach_m(L_W, q, s.end_effector.light_radius)
    lines = []
    # One line per light, by the solid it reaches deepest into (the solids overlap at the joints:
    # the flange's disc lies inside the wrist's sphere).
    for i in np.flatnonzero(np.any(reach > 0.0, axis=1)):
        k = int(np.argmax(reach[i]))
        also = [ARM_PARTS[j] for j in np.flatnonzero(reach[i] > 0.0) if j != k]
        lines.append(
            f"end_effector.lights[{i}] is {1e3 * reach[i, k]:.1f} mm inside the arm's {ARM_PARTS[k]}"
            + (f" (and its {', '.join(also)})" if also else "")
            + " at the start pose (initial_joints_deg): a real arm would collide with it, and the camera sees only "
            "what the arm's surface leaves of it; move the light farther from the arm"
        )
    return lines


def mesh_warnings(s: Scenario) -> list[str]:
    """What a researcher's own mesh file holds that the run does not use, or that makes it slow:
    its materials and textures (the renderer draws the smoothed mesh in object_rgba, the colour
    Step 3 segments the silhouette by), and more triangles than the renderer draws quickly."""
    if s.end_effector.object.kind != "mesh":
        return []
    from .mesh_source import resolve_mesh

    out = []
    path = resolve_mesh(s.end_effector.object.mesh)
    if path.suffix.lower() == ".obj":
        with open(path, "rb") as f:
            head = f.read(1 << 20)
        if b"mtllib" in head or b"usemtl" in head:
            out.append(
                f"{path.name}'s materials and textures (its mtllib) are not used: the object is drawn in "
                "end_effector.object_rgba, the colour Step 3 segments its silhouette by"
            )
    faces = len(objects.object_mesh(s).faces)
    if faces > objects.SLOW_FACES:
        out.append(
            f"the object mesh has {faces} triangles, more than the {objects.SLOW_FACES} its smoothing stops at: every "
            "camera frame rasterises them all and the evaluation ray-casts them (a 960 000-triangle sphere took "
            "5 min a run, the same sphere in 80 000 triangles 1.3 min); decimate the mesh below that (e.g. "
            "MeshLab's quadric edge collapse): it is smoothed and subdivided again here"
        )
    return out


def rod_gap_at_p_px(s: Scenario) -> tuple[float, float] | None:
    """How close the reference rod's image comes to the object's contour within Step 3's conic arc
    of p at the start pose, and the gap Step 3 needs: (gap_px, needed_px), or None where there is
    no rod (mesh objects) or p is not known before Step 3 (tangent_angle, image_line). Step 3
    drops the rod's pixels from the silhouette (vision.contour.silhouette_mask), so a rod across
    the contour near p notches it: a start with joint 4 at -89 deg put the rod, seen lengthwise,
    on the head top, and Step 3's tangent was 17.7 deg off (the run "converged", 17.7 deg off). p
    is estimated as Step 3 picks it: head_top the silhouette point farthest up its principal axis,
    uppermost its top row, image_point the given point. needed_px: the rod's radius and two
    widths of Step 3's contour smoothing (diagram.tangent_spec's contour_sigma_px)."""
    from ..vision.image_scale import REFERENCE_OBJECT_PX, object_scale, pixel_scale

    e, cp = s.end_effector, s.contour_point
    if objects.is_mesh_object(s) or cp.mode not in ("head_top", "uppermost", "image_point"):
        return None
    cam = _camera(s)
    X_WO = object_pose(s, s.initial_q())
    mask = silhouette_mask(s, cam, X_WO)
    rows, cols = np.nonzero(mask)
    if len(rows) < 3:
        return None
    xy = np.column_stack([cols, rows]).astype(float)
    if cp.mode == "image_point":
        p = np.asarray(cp.point_px, float)
    elif cp.mode == "uppermost":
        p = xy[int(np.argmin(rows))]
    else:
        c = xy - xy.mean(axis=0)
        axis = np.linalg.eigh(c.T @ c)[1][:, -1]
        axis = axis if axis[1] < 0 else -axis  # up the image
        p = xy[int(np.argmax(c @ axis))]
    k = pixel_scale(cam.height)
    arc = cp.conic_half_arc_px * k * object_scale(float(mask.sum()), REFERENCE_OBJECT_PX * k)
    edge = mask & ~_eroded(mask)
    er, ec = np.nonzero(edge)
    exy = np.column_stack([ec, er]).astype(float)
    near = exy[np.hypot(*(exy - p).T) <= arc]
    if len(near) == 0:
        return None
    rod_z = e.head_center_z + e.head_semi_axes[2] + e.rod_height
    ends_O = np.array([[-e.rod_length / 2, 0.0, rod_z], [e.rod_length / 2, 0.0, rod_z]])
    ends_W = ends_O @ X_WO.rotation().matrix().T + X_WO.translation()
    a, b = cam.project(ends_W)
    depth = float(np.mean((ends_W - cam.X_WC.translation()) @ cam.X_WC.rotation().matrix()[:, 2]))
    ab = b - a
    u = np.clip(((near - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    gap = float(np.min(np.hypot(*(near - (a + u[:, None] * ab)).T)))
    sigma = max(1.0, 3.0 * k)  # diagram.tangent_spec's contour_sigma_px
    return gap, e.rod_radius * cam.fx / depth + 2.0 * sigma


def object_depths(s: Scenario, cam: CameraModel, X_WO: RigidTransform) -> tuple[float, float]:
    """Nearest and farthest depth (along the optical axis) of the object's body, head, rod and
    lights in the camera at object pose X_WO."""
    e = s.end_effector
    R_WO, p_WO = X_WO.rotation().matrix(), X_WO.translation()
    z_W = cam.X_WC.rotation().matrix()[:, 2]
    z_O = R_WO.T @ z_W
    eye = cam.X_WC.translation()

    def depth(p_O: np.ndarray) -> float:
        return float(z_W @ (R_WO @ p_O + p_WO - eye))

    if objects.is_mesh_object(s):  # no rod; the mesh's own vertices
        near, far = objects.depth_span(s, R_WO, p_WO, eye, z_W)
        spans = [((near + far) / 2, (far - near) / 2)]
    else:
        spans = [(depth(c), float(np.linalg.norm(z_O * a))) for _, c, a in _ellipsoids(s)]
        rod_z = e.head_center_z + e.head_semi_axes[2] + e.rod_height
        spans.append((depth(np.array([0.0, 0.0, rod_z])), abs(z_O[0]) * e.rod_length / 2 + e.rod_radius))
    spans += [(depth(np.asarray(p, float)), e.light_radius) for p in e.lights]
    return min(c - h for c, h in spans), max(c + h for c, h in spans)


def check_clipping_range(s: Scenario, cam: CameraModel, X_WO: RigidTransform) -> None:
    """Outside the clipping range nothing is rendered: a black image, not an error."""
    c = s.camera
    near, far = object_depths(s, cam, X_WO)
    if near <= c.near_m or far >= c.far_m:
        key, value = ("camera.near_m", c.near_m) if near <= c.near_m else ("camera.far_m", c.far_m)
        far_mesh = _far_mesh_hint(s)
        raise ScenarioError(
            f"{key} ({value:g} m) cuts the object, which spans depths {near:.3g} to {far:.3g} m from "
            "the camera at the start pose: the clipping range camera.near_m .. camera.far_m must "
            "contain it (or change camera.distance_m)" + (f"; but {far_mesh}" if far_mesh else "")
        )


def check_start_view(s: Scenario, cam: CameraModel, X_WO: RigidTransform) -> None:
    """At least four lights seen at the start pose, as visible_light_projections judges it
    (inside the image, not behind the object or the arm), and no two of them on one blob."""
    uv, valid = visible_light_projections(s, cam, X_WO, s.initial_q())
    eye = cam.X_WC.translation()
    L_W = lights_world(s, X_WO)
    r_px = s.end_effector.light_radius * cam.fx / np.linalg.norm(L_W - eye, axis=1)
    if valid.sum() < MIN_VISIBLE_LIGHTS:
        # Only to word the message: visible_light_projections counts a disc that crosses the border as unseen.
        inside = (
            (uv[:, 0] - r_px > 0)
            & (uv[:, 0] + r_px < cam.width - 1)
            & (uv[:, 1] - r_px > 0)
            & (uv[:, 1] + r_px < cam.height - 1)
        )
        why = [
            f"{', '.join(f'lights[{k}]' for k in np.flatnonzero(sel))} {what}"
            for sel, what in (
                (~valid & ~inside, "not wholly inside the image"),
                (~valid & inside, "hidden by the object or the arm"),
            )
            if sel.any()
        ]
        raise ScenarioError(
            f"only {int(valid.sum())} of {len(valid)} end_effector.lights are visible at the start "
            f"pose (initial_joints_deg), need {MIN_VISIBLE_LIGHTS}: {'; '.join(why)}"
        )
    seen = np.flatnonzero(valid)
    # A zoom out (faults.zoom.factor < 1) shrinks every light by its factor during the run.
    zoom = min(1.0, s.faults.zoom.factor) if s.faults.zooms() else 1.0
    k = seen[int(np.argmin(r_px[seen]))]
    if r_px[k] * zoom < MIN_LIGHT_RADIUS_PX:
        during = f" after the zoom out by faults.zoom.factor {zoom:g}" if zoom < 1.0 else ""
        raise ScenarioError(
            f"end_effector.lights[{k}] is {r_px[k] * zoom:.2g} px in radius in the {cam.width}x{cam.height} "
            f"image{during} (end_effector.light_radius {s.end_effector.light_radius:g} m at the start pose), "
            f"less than the {MIN_LIGHT_RADIUS_PX:g} px the tracker needs: raise camera.width and camera.height "
            "or end_effector.light_radius, or narrow camera.fov_y_deg"
        )
    for a in range(len(seen)):
        for b in range(a + 1, len(seen)):
            i, j = seen[a], seen[b]
            if np.linalg.norm(uv[i] - uv[j]) < r_px[i] + r_px[j]:
                raise ScenarioError(
                    f"end_effector.lights[{i}] and lights[{j}] overlap in the image at the start pose "
                    f"({np.linalg.norm(uv[i] - uv[j]):.1f} px apart): the tracker sees one blob"
                )
    check_start_lights_apart(uv, r_px, seen)


def check_start_lights_apart(uv: np.ndarray, r_px: np.ndarray, seen: np.ndarray) -> None:
    """Step 1 starts with four lights it can measure whole: a light whose rim comes within the
    detector's footprint margin of another light's is `crowded` (vision.detection: its
    anti-aliased rim is shared, so its centroid would be biased) and is not used. Separate blobs
    that are all crowded but two or three passed the overlap test and then failed at run time,
    "the tracker sees 0 of the 5 lights at the start", after the rendering was built."""
    from ..vision.tracking import TrackParams

    # The detector calls a light crowded when another's thresholded pixels lie within twice its
    # footprint dilation of its own (detection._measure's second kernel).
    margin = 2.0 * TrackParams().dilate_px
    gap = np.linalg.norm(uv[seen, None] - uv[None, seen], axis=2) - (r_px[seen, None] + r_px[None, seen])
    np.fill_diagonal(gap, np.inf)
    crowded = (gap < margin).any(axis=1)
    if len(seen) - int(crowded.sum()) >= MIN_VISIBLE_LIGHTS:
        return
    pairs = [
        f"lights[{seen[a]}] and lights[{seen[b]}] ({gap[a, b]:.1f} px)"
        for a in range(len(seen))
        for b in range(a + 1, len(seen))
        if gap[a, b] < margin
    ]
    raise ScenarioError(
        f"only {len(seen) - int(crowded.sum())} of the {len(seen)} end_effector.lights visible at the start pose "
        f"(initial_joints_deg) are clear of the others, need {MIN_VISIBLE_LIGHTS}: the gap between the rims of "
        f"{', '.join(pairs)} is under the {margin:g} px the tracker needs to measure each light whole; "
        "spread the lights out or change the start pose"
    )


def check_start_frame(s: Scenario, image: np.ndarray) -> None:
    """Step 1 must measure at least four whole lights in the rendered start frame (with the
    scenario's noise of frame 0), by the tracker's own first-frame rule (vision.tracking.track_frame).
    The geometric checks cannot see how the lights render: at camera.light_intensity 1 the light
    spheres shade off towards their rims (no saturated disc: every light "cut"), heavy noise breaks
    the whole-light tests, and the run could only end "the tracker sees 0 of the 5 lights at the
    start", after its diagram was built. Needs a rendered image, so the CLI calls it for
    the commands that render (not part of `check_scenario`)."""
    from ..vision import detection
    from ..vision.image_noise import add_image_noise, frame_seed
    from ..vision.tracking import TrackParams, track_frame

    n = len(s.end_effector.lights)
    frame = add_image_noise(image, s.image_noise_std, frame_seed(s.seed, 0.0)) if s.image_noise_std > 0 else image
    valid = int(np.count_nonzero(track_frame(None, frame, n).valid))
    if valid >= MIN_VISIBLE_LIGHTS:
        return
    thr = TrackParams().threshold
    blobs = detection.detect_blobs(frame, threshold=thr)
    head = (
        f"Step 1 measures {valid} whole lights in the rendered start frame (initial_joints_deg), needs "
        f"{MIN_VISIBLE_LIGHTS}"
    )
    if s.image_noise_std > 0:
        clean = int(np.count_nonzero(track_frame(None, image, n).valid))
        if clean >= MIN_VISIBLE_LIGHTS:
            raise ScenarioError(
                f"{head}: image_noise_std {s.image_noise_std:g} grey levels breaks Step 1's whole-light tests "
                f"(the noise-free frame gives {clean}): lower it"
            )
    if len(blobs) == 0:
        peak = int(np.asarray(frame)[..., :3].min(axis=-1).max())
        raise ScenarioError(
            f"{head}: no pixel reaches the tracker's threshold {thr} in every channel (the brightest reaches "
            f"{peak}): raise camera.light_intensity ({s.camera.light_intensity:g})"
        )
    r = np.maximum(np.asarray(blobs.radii, float), 0.5)
    # A light sphere renders as a saturated disc only when its rim is lit past the threshold too;
    # a shaded one weighs less than a disc of its radius (detection.cut_flags' fill test).
    shaded = np.asarray(blobs.fill, float) < 1.0 - detection._RASTER_FILL_DEFICIT_PX / r
    if np.count_nonzero(shaded) > len(blobs) - MIN_VISIBLE_LIGHTS and 2 * np.count_nonzero(shaded) <= len(blobs):
        # Most lights render as full discs, so the light intensity is not the cause: the few
        # that do not are cut by an outline in front of them (a start with joints 4-6 at 30, 60,
        # -30 deg, the head's limb across one light, the forearm through another, was told
        # "raise camera.light_intensity", with the median fill 1.00 in the same line).
        raise ScenarioError(
            f"{head}: {_cut_lights_text(s, blobs, shaded)}; the other {len(blobs) - np.count_nonzero(shaded)} are "
            "too few: change initial_joints_deg or move those lights (`tanview render --scenario F` shows the frame)"
        )
    if np.count_nonzero(shaded) > len(blobs) - MIN_VISIBLE_LIGHTS:
        raise ScenarioError(
            f"{head}: {np.count_nonzero(shaded)} of the {len(blobs)} lights are not saturated discs (their "
            f"brightness falls off towards the rim, median fill {np.median(blobs.fill):.2f} of a disc) under "
            f"camera.light_intensity {s.camera.light_intensity:g}: raise it"
        )
    cut = detection.cut_flags(blobs)
    default = type(s.camera)().light_intensity
    raise ScenarioError(
        f"{head}: Step 1's whole-light tests refuse {np.count_nonzero(cut)} of the {len(blobs)} blobs (outline "
        f"asymmetric or cut, median asymmetry {np.median(blobs.asymmetry):.2g}) under camera.light_intensity "
        f"{s.camera.light_intensity:g}: change it (the default {default:g} renders whole discs) or the start pose; "
        "`tanview render --scenario F` shows the frame"
    )


def _cut_lights_text(s: Scenario, blobs: "Blobs", cut: np.ndarray) -> str:
    """The cut blobs of the start frame as the scenario's lights: each named by the light whose
    true projection is nearest (within two of its radii), with where it is in the image."""
    cam = _camera(s)
    X_WO = object_pose(s, s.initial_q())
    uv, _ = visible_light_projections(s, cam, X_WO, s.initial_q())
    r_px = s.end_effector.light_radius * cam.fx / np.linalg.norm(lights_world(s, X_WO) - cam.X_WC.translation(), axis=1)
    names = []
    for c in np.asarray(blobs.centroids, float)[cut]:
        d = np.linalg.norm(uv - c, axis=1)
        k = int(np.argmin(d))
        light = f"lights[{k}]" if d[k] < 2.0 * r_px[k] else "a blob"
        names.append(f"{light} at ({c[0]:.0f}, {c[1]:.0f}) px")
    n = int(np.count_nonzero(cut))
    return (
        f"{n} of the {len(cut)} lights render as part discs ({', '.join(names)}): cut by the object's or the "
        "arm's outline in front of them, or passing through the arm"
    )


def silhouette_mask(s: Scenario, cam: CameraModel, X_WO: RigidTransform) -> np.ndarray:
    """The object's silhouette (body and head, or the mesh; no rod, lights or arm) in the image at
    object pose X_WO, rasterised from its triangles: a bool height x width mask."""
    import cv2
    import trimesh

    if objects.is_mesh_object(s):
        m = objects.object_mesh(s)
        parts = [(np.asarray(m.vertices, float), np.asarray(m.faces))]
    else:
        sphere = trimesh.creation.icosphere(subdivisions=4)
        parts = [(sphere.vertices * axes + centre, sphere.faces) for _, centre, axes in _ellipsoids(s)]
    mask = np.zeros((cam.height, cam.width), np.uint8)
    R, p = X_WO.rotation().matrix(), X_WO.translation()
    z_W = cam.X_WC.rotation().matrix()[:, 2]
    for V, F in parts:
        P = V @ R.T + p
        if ((P - cam.X_WC.translation()) @ z_W <= 0).any():
            continue  # behind the camera: check_clipping_range refuses it
        uv = cam.project(P)
        # 1/8-pixel fixed point (shift 3): the rasterised outline is within a pixel of the true one.
        tris = np.round(uv[F] * 8).astype(np.int32)
        cv2.fillPoly(mask, list(tris), 1, lineType=cv2.LINE_8, shift=3)
    return mask.astype(bool)


def check_object_image(s: Scenario, cam: CameraModel, X_WO: RigidTransform) -> None:
    """Step 3 needs the object's occluding contour in the image at the start pose, longer than the
    arc its conic is fitted on, and (contour_point.mode image_point) p near that contour: Step 3
    snaps point_px to the nearest silhouette point, and one far from it is a click that missed."""
    from ..vision.image_scale import REFERENCE_OBJECT_PX, object_scale, pixel_scale

    mask = silhouette_mask(s, cam, X_WO)
    if not mask.any():
        raise ScenarioError(
            "end_effector.object is not in the image at the start pose (initial_joints_deg): "
            "the camera does not see it ("
            + (_far_mesh_hint(s) or "check end_effector.mount_xyz, end_effector.object.xyz, camera.*")
            + ")"
        )
    cp, k = s.contour_point, pixel_scale(cam.height)
    # As diagram.tangent_spec: the ellipsoids' windows follow their silhouette's size, a mesh's do not.
    if not objects.is_mesh_object(s):
        k *= object_scale(float(mask.sum()), REFERENCE_OBJECT_PX * pixel_scale(cam.height))
    half = cp.half_window_px * k
    if cp.mode != "image_line" and half < MIN_HALF_WINDOW_PX:
        raise ScenarioError(
            f"Step 3's contour window at p is {half:.2g} px (contour_point.half_window_px {cp.half_window_px:g} "
            f"scaled to a {np.sqrt(mask.sum()):.3g} px object in {cam.height} rows), "
            f"less than {MIN_HALF_WINDOW_PX:g} px: "
            "enlarge the object or the image"
        )
    conic = cp.conic_half_arc_px * k
    if cp.mode != "image_line" and conic < MIN_CONIC_HALF_ARC_PX:
        raise ScenarioError(
            f"Step 3's conic arc at p is +-{conic:.2g} px (contour_point.conic_half_arc_px {cp.conic_half_arc_px:g} "
            f"at {cam.height} rows), less than {MIN_CONIC_HALF_ARC_PX:g} px: a conic fitted to so few contour "
            "pixels is fitted to their noise"
        )
    rows, cols = np.nonzero(mask)
    extent = max(np.ptp(rows), np.ptp(cols)) + 1
    arc = 2.0 * conic
    if cp.mode != "image_line" and extent < arc:
        raise ScenarioError(
            f"end_effector.object is {extent} px across in the {cam.width}x{cam.height} image at the start "
            f"pose, shorter than Step 3's conic arc (2 contour_point.conic_half_arc_px = {arc:.3g} px at "
            f"{cam.height} rows): enlarge the object (end_effector.object.scale) or the image, or shorten the arc"
        )
    if cp.mode != "image_line" and extent < 2.0 * half:
        raise ScenarioError(
            f"end_effector.object is {extent} px across in the {cam.width}x{cam.height} image at the start "
            f"pose, shorter than Step 3's window (2 contour_point.half_window_px = {2.0 * half:.3g} px at "
            f"{cam.height} rows): shorten contour_point.half_window_px or enlarge the object or the image"
        )
    if cp.mode == "image_point":
        edge = mask & ~_eroded(mask)
        er, ec = np.nonzero(edge)
        check_point_near_contour(s, np.column_stack([ec, er]).astype(float), float(mask.sum()))


def _far_mesh_hint(s: Scenario) -> str:
    """For a mesh whose own origin is far from its vertices (a CAD part placed in its assembly's
    frame), the object.xyz that brings its bounding box's centre to O's origin; "" otherwise."""
    if s.end_effector.object.kind != "mesh":
        return ""
    centre, half = objects.bounding_box(s)
    if np.linalg.norm(centre) <= 2.0 * np.linalg.norm(half):
        return ""
    xyz = np.asarray(s.end_effector.object.xyz, float) - centre
    return (
        f"the mesh's bounding box is centred {np.linalg.norm(centre):.3g} m from O's origin, at "
        f"{np.round(centre, 4).tolist()} m in O, {2 * half.max():.3g} m across: its file's origin is far "
        f"from its vertices; end_effector.object.xyz {np.round(xyz, 4).tolist()} puts that centre at O's origin"
    )


def max_snap_px(s: Scenario, object_area_px: float | None = None) -> float:
    """How far contour_point.point_px may lie from the object's contour: Step 3's smoothness
    half-window at p, as Step 3 scales it (diagram.tangent_spec: with the image's rows, and for
    the ellipsoids with their silhouette's size, `object_area_px` pixels of the silhouette at the
    start pose; None: rasterised here). Step 3 snaps the point to the nearest contour point; one
    farther than its own window is a click that missed."""
    from ..vision.image_scale import REFERENCE_OBJECT_PX, object_scale, pixel_scale

    k = pixel_scale(s.camera.height)
    if not objects.is_mesh_object(s):
        if object_area_px is None:
            cam = _camera(s)
            object_area_px = float(silhouette_mask(s, cam, object_pose(s, s.initial_q())).sum())
        k *= object_scale(object_area_px, REFERENCE_OBJECT_PX * pixel_scale(s.camera.height))
    return float(s.contour_point.half_window_px) * k


def check_point_near_contour(
    s: Scenario, contour_xy: np.ndarray, object_area_px: float | None = None, where: str = "at the start pose"
) -> None:
    """contour_point.point_px (image_point mode) within `max_snap_px` of the object's contour,
    given as points (k x 2, x then y: the rasterised silhouette's edge pixels before a run, the
    rendered image's sub-pixel contour in `tanview explore`); ScenarioError naming the nearest
    contour point otherwise. The one far-point rule for every caller: the limit is the scenario's
    (its silhouette at the start pose), whichever contour the distance is measured to."""
    x, y = (float(v) for v in s.contour_point.point_px)
    d = np.hypot(contour_xy[:, 0] - x, contour_xy[:, 1] - y)
    i = int(np.argmin(d))
    limit = max_snap_px(s, object_area_px)
    if d[i] > limit:
        raise ScenarioError(
            f"contour_point.point_px ({x:g}, {y:g}) is {d[i]:.0f} px from the object's contour {where} (the "
            f"nearest contour point is near ({contour_xy[i, 0]:.0f}, {contour_xy[i, 1]:.0f})), farther than "
            f"contour_point.half_window_px ({limit:.3g} px at {s.camera.height} rows): p must be a point on the contour"
        )


def _eroded(mask: np.ndarray) -> np.ndarray:
    from scipy import ndimage

    return ndimage.binary_erosion(mask, border_value=0)
