"""The `Scenario`: everything a run depends on, loaded from YAML with pydrake's `yaml_load_typed`
(the pattern of `manipulation/station.py`). Bad values raise `ScenarioError` with one line."""

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import broyden, puma

DEFAULT_SCENARIO = Path(__file__).parent / "scenarios" / "default.yaml"


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message is one line naming the problem."""


@dataclass
class CameraParams:
    # The camera looks along -z6 of the arm at the nominal pose, from this far off the wrist.
    distance_m: float = 3.0
    width: int = 640
    height: int = 480
    fov_y_deg: float = 10.0
    fps: float = 30.0
    near_m: float = 1.0
    far_m: float = 6.0
    light_intensity: float = 3.0
    # Extra roll of the camera about its optical ray (deg). 0 puts the image columns along the
    # projection of joint 4's axis, as the paper's set-up requires.
    roll_deg: float = 0.0


@dataclass
class EndEffectorParams:
    """The curved object standing in for the paper's doll: an ellipsoid body and an ellipsoid head
    (distinct principal curvatures at the top, so the curvature experiments test something), a
    thin reference rod above the head, and the lights. Object frame O: origin at the body centre,
    +z from body to head, +x along the rod. Lengths in metres."""
    body_semi_axes: list[float] = field(default_factory=lambda: [0.05, 0.04, 0.08])
    head_semi_axes: list[float] = field(default_factory=lambda: [0.045, 0.035, 0.04])
    head_center_z: float = 0.115
    object_rgba: list[float] = field(default_factory=lambda: [0.45, 0.22, 0.07, 1.0])
    rod_rgba: list[float] = field(default_factory=lambda: [0.1, 0.35, 0.1, 1.0])
    rod_length: float = 0.16
    rod_radius: float = 0.0025
    rod_height: float = 0.03   # rod axis height above the top of the head, parallel to T_p(S) there
    light_radius: float = 0.01
    lights: list[list[float]] = field(default_factory=lambda: [
        [0.11, -0.02, 0.155], [-0.11, 0.06, 0.175], [0.04, -0.14, 0.225],
        [-0.12, -0.10, 0.095], [0.08, 0.20, 0.125]])
    # Pose of O in the flange frame.
    mount_xyz: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.15])
    mount_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    mass_kg: float = 0.3


@dataclass
class ContourPointParams:
    # head_top: the head's silhouette point farthest along the object's image axis (body -> head);
    # image_point: `point_px` snapped to the silhouette; tangent_angle: the contour point whose
    # tangent has angle `tangent_angle_deg` in the image; image_line: the plane whose image is the
    # line through `point_px` at `tangent_angle_deg` (no contour involved).
    mode: str = "head_top"
    point_px: list[float] = field(default_factory=list)
    tangent_angle_deg: float = 0.0
    half_window_px: float = 15.0       # for 480 image rows; scaled with the resolution
    conic_half_arc_px: float = 45.0    # arc of contour fitted by a conic for tangent and curvature


@dataclass
class ControllerParams:
    period_s: float = 1.0
    residual: str = "signed"  # signed | paper
    # The servo's own defaults (core/broyden.py), stated once.
    probe_deg: float = broyden.PROBE_STEP_DEG
    max_step_deg: float = broyden.MAX_STEP_DEG
    min_update_deg: float = broyden.MIN_UPDATE_STEP_DEG
    max_condition: float = broyden.MAX_CONDITION
    tolerance: float = 2e-3
    consecutive: int = 2
    max_updates: int = 30


@dataclass
class StrategyParams:
    sweep_amplitude_deg: float = 20.0
    sweep_duration_s: float = 3.0
    settle_s: float = 0.5
    step8_range_deg: float = 40.0
    step8_speed_deg_s: float = 20.0
    # Fraction of each control period spent moving to the new command (smooth interpolation);
    # the rest lets the arm settle before the next sample of the control vector.
    move_fraction: float = 0.6


@dataclass
class Scenario:
    seed: int = 0
    # The pose at which the camera is aligned: joint 4 along the image columns, joint 6 on the
    # optical ray (a 90 deg wrist bend on joint 5).
    nominal_joints_deg: list[float] = field(default_factory=lambda: [0.0, 90.0, -90.0, 0.0, 90.0, 0.0])
    # Where runs start; empty means the nominal pose.
    initial_joints_deg: list[float] = field(default_factory=list)
    camera: CameraParams = field(default_factory=CameraParams)
    end_effector: EndEffectorParams = field(default_factory=EndEffectorParams)
    contour_point: ContourPointParams = field(default_factory=ContourPointParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    strategy: StrategyParams = field(default_factory=StrategyParams)
    # Gaussian intensity noise (grey levels, 0-255 scale) added to each rendered frame.
    image_noise_std: float = 0.0
    plant_time_step: float = 0.002
    # Inverse-dynamics joint controller (gains in 1/s^2 and 1/s).
    kp: float = 400.0
    kd: float = 40.0

    def initial_q(self) -> np.ndarray:
        q = self.initial_joints_deg or self.nominal_joints_deg
        return np.deg2rad(np.asarray(q, float))

    def nominal_q(self) -> np.ndarray:
        return np.deg2rad(np.asarray(self.nominal_joints_deg, float))


def validate(s: Scenario) -> Scenario:
    c = s.camera
    if c.width <= 0 or c.height <= 0:
        raise ScenarioError(f"camera resolution must be positive, got {c.width}x{c.height}")
    if not 0.0 < c.fov_y_deg < 170.0:
        raise ScenarioError(f"camera.fov_y_deg must be in (0, 170), got {c.fov_y_deg}")
    if c.fps <= 0:
        raise ScenarioError(f"camera.fps must be positive, got {c.fps}")
    if c.distance_m <= c.near_m:
        raise ScenarioError(f"camera.distance_m ({c.distance_m}) must exceed camera.near_m ({c.near_m})")
    e = s.end_effector
    if len(e.lights) < 4:
        raise ScenarioError(f"need at least 4 lights for an affine frame, got {len(e.lights)}")
    for i, p in enumerate(e.lights):
        if len(p) != 3:
            raise ScenarioError(f"end_effector.lights[{i}] must be [x, y, z], got {p}")
    for name in ("body_semi_axes", "head_semi_axes"):
        v = getattr(e, name)
        if len(v) != 3 or min(v) <= 0:
            raise ScenarioError(f"end_effector.{name} must be three positive lengths, got {v}")
    for name in ("nominal_joints_deg", "initial_joints_deg"):
        q = getattr(s, name)
        if name == "initial_joints_deg" and not q:
            continue
        if len(q) != 6:
            raise ScenarioError(f"{name} must have 6 entries, got {len(q)}")
        bad = ~puma.within_limits(np.deg2rad(q))
        if bad.any():
            j = int(np.argmax(bad))
            lo, hi = puma.LIMITS_DEG[j]
            raise ScenarioError(f"{name}: joint {j + 1} = {q[j]} deg is outside its limits [{lo:g}, {hi:g}] deg")
    if s.controller.residual not in ("signed", "paper"):
        raise ScenarioError(f"controller.residual must be 'signed' or 'paper', got {s.controller.residual!r}")
    if s.controller.period_s <= 0:
        raise ScenarioError(f"controller.period_s must be positive, got {s.controller.period_s}")
    modes = ("head_top", "uppermost", "image_point", "tangent_angle", "image_line")
    if s.contour_point.mode not in modes:
        raise ScenarioError(f"contour_point.mode must be one of {', '.join(modes)}, got {s.contour_point.mode!r}")
    if s.contour_point.mode in ("image_point", "image_line") and len(s.contour_point.point_px) != 2:
        raise ScenarioError(f"contour_point.point_px must be [x, y] when mode is {s.contour_point.mode}")
    if s.image_noise_std < 0:
        raise ScenarioError(f"image_noise_std must be >= 0, got {s.image_noise_std}")
    if s.plant_time_step <= 0:
        raise ScenarioError(f"plant_time_step must be positive, got {s.plant_time_step}")
    return s


def _check_types(value, schema, path: str) -> None:
    """Name the offending key: yaml_load_typed's own errors ("invalid literal for int()") do not."""
    import typing
    if dataclasses.is_dataclass(schema):
        if not isinstance(value, dict):
            raise ScenarioError(f"{path or 'scenario'} must be a mapping of keys, got {value!r}")
        hints = typing.get_type_hints(schema)
        for key, v in value.items():
            where = f"{path}.{key}" if path else str(key)
            if key not in hints:
                raise ScenarioError(f"unknown key {where!r}")
            _check_types(v, hints[key], where)
        return
    origin = typing.get_origin(schema)
    if origin is list:
        if not isinstance(value, list):
            raise ScenarioError(f"{path} must be a list, got {value!r}")
        (item,) = typing.get_args(schema) or (None,)
        for i, v in enumerate(value):
            if item is not None:
                _check_types(v, item, f"{path}[{i}]")
        return
    ok = {int: lambda v: isinstance(v, int) and not isinstance(v, bool),
          float: lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
          str: lambda v: isinstance(v, str), bool: lambda v: isinstance(v, bool)}.get(schema)
    if ok is not None and not ok(value):
        raise ScenarioError(f"{path} must be {schema.__name__}, got {value!r}")


def load_scenario(filename=None, data: str | None = None) -> Scenario:
    """Load and validate a scenario: the packaged default (`default.yaml`) overridden by the keys
    of `filename` or of the YAML text `data`.
    Unknown keys, wrong types and impossible values raise ScenarioError (one line)."""
    from pydrake.common.yaml import yaml_load_typed

    if filename is None and data is None:
        filename = DEFAULT_SCENARIO
    if filename is not None and not Path(filename).is_file():
        raise ScenarioError(f"scenario file not found: {filename}")
    import yaml
    try:
        text = data if data is not None else Path(filename).read_text()
        raw = yaml.safe_load(text)
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read scenario {filename}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ScenarioError(f"bad scenario {filename or '<data>'}: not valid YAML{where}: "
                            f"{getattr(exc, 'problem', None) or 'parse error'}") from None
    _check_types({} if raw is None else raw, Scenario, "")
    try:
        # A scenario file or snippet overrides the packaged default scenario key by key.
        base = yaml_load_typed(schema=Scenario, filename=str(DEFAULT_SCENARIO), defaults=Scenario())
        if data is not None:
            s = yaml_load_typed(schema=Scenario, data=data, defaults=base)
        elif Path(filename).resolve() == DEFAULT_SCENARIO.resolve():
            s = base
        else:
            s = yaml_load_typed(schema=Scenario, filename=str(filename), defaults=base)
    except Exception as exc:  # yaml_load_typed raises RuntimeError/TypeError with long text
        msg = " ".join(str(exc).split())
        raise ScenarioError(f"bad scenario {filename or '<data>'}: {msg}") from None
    return validate(s)


def with_overrides(s: Scenario, **changes) -> Scenario:
    return validate(dataclasses.replace(s, **changes))
