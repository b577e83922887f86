"""`LightProjector`: a stand-in for RgbdSensor + LightTracker in fast studies (`--camera
projected`). It projects the lights' true 3-D positions through the same camera, adds Gaussian
pixel noise and drops lights hidden behind the object or outside the image. It is a simulated
sensor: it reads the plant's body poses as a camera would see them, and the strategy downstream
still sees only light positions. Never used for the results reported as the system's accuracy."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, DiagramBuilder, DiscreteValues, LeafSystem

from ..core import ellipsoid
from ..vision.image_noise import frame_seed
from . import objects
from .station import PlantState, camera_at, joint_angles

if TYPE_CHECKING:
    from collections.abc import Callable

    from numpy.typing import ArrayLike
    from pydrake.systems.framework import Diagram

    from .scenario import Scenario
    from .station import CameraModel

# The noise stream of simulated pixel noise (image noise, `ImageNoise`, is stream 0).
PIXEL_NOISE_STREAM = 1


def ray_hits_ellipsoid(
    origin: np.ndarray, target: np.ndarray, centre: np.ndarray, R: np.ndarray, semi_axes: ArrayLike, margin: float = 1.0
) -> bool:
    """Whether the segment origin→target passes through the ellipsoid (centre, rotation R of its
    axes, semi_axes) before reaching target. margin < 1 shrinks the ellipsoid."""
    origin = np.asarray(origin, float)
    hit = ellipsoid.ray_intersection(
        origin, np.asarray(target, float) - origin, np.asarray(semi_axes, float) * margin, centre, R
    )
    # The entry point only: a light on the ellipsoid's far side is hidden, one in front is not.
    return bool(hit.discriminant > 0 and 1e-9 < hit.t_near < 1.0 - 1e-6)


def _segment_distances(p0: np.ndarray, P1: np.ndarray, A: np.ndarray, B: np.ndarray) -> tuple:
    """Smallest distances between the segments p0→P1[i] (P1: n×3, one per light) and A[j]B[j]
    (m×3 each, one per capsule), and the parameters along p0→P1[i] (both n×m): the closest points
    of two segments, over every light and capsule at once (this runs at every camera frame of a
    projected study)."""
    d1, d2, r = P1 - p0, B - A, p0 - A
    a = np.sum(d1 * d1, axis=1)[:, None]
    e, f = np.sum(d2 * d2, axis=1)[None, :], np.sum(d2 * r, axis=1)[None, :]
    c, b = d1 @ r.T, d1 @ d2.T
    den = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(den > 1e-15, np.clip((b * f - c * e) / den, 0.0, 1.0), 0.0)
        t = np.where(e > 1e-15, (b * s + f) / e, 0.0)
        out = (t < 0.0) | (t > 1.0)
        t = np.clip(t, 0.0, 1.0)
        s = np.where(out, np.where(a > 1e-15, np.clip((b * t - c) / a, 0.0, 1.0), 0.0), s)
    gap = p0 + s[:, :, None] * d1[:, None, :] - (A[None] + t[:, :, None] * d2[None])
    return np.linalg.norm(gap, axis=2), s


def arm_capsules(q: np.ndarray) -> list:
    """The arm's visual geometry near the wrist as capsules (a, b, radius) in the world: the
    elbow, the forearm and the wrist (the parts that can stand between the camera and a light)."""
    from ..core import puma

    frames = [np.eye(4)]  # DH frames 0..4 along the chain, each computed once
    for i in range(4):
        frames.append(frames[-1] @ puma.dh_transform(q[i], puma.DH_D[i], puma.DH_A[i], puma.DH_ALPHA[i]))
    out = []
    for link, (z0, z1, r) in (
        (3, (0.0, puma.DH_D[2], 0.06)),
        (4, (0.04, puma.DH_D[3] - 0.04, 0.04)),
        (5, (0.0, 0.0, 0.04)),
    ):
        T = frames[link - 1]
        c, s_ = np.cos(q[link - 1]), np.sin(q[link - 1])
        R = T[:3, :3] @ np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1.0]])
        out.append((T[:3, 3] + R[:, 2] * z0, T[:3, 3] + R[:, 2] * z1, r))
    return out


def visible_light_projections(
    scenario: Scenario, camera: CameraModel, X_WO: RigidTransform, q: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """True projections of the lights (n×2) and whether each is seen: inside the image and not
    behind the object's body or head, nor (given the joint angles q) behind the arm. The lights'
    own radius is added to every blocker, so a light partly hidden counts as hidden."""
    e = scenario.end_effector
    blockers = [
        (np.zeros(3), np.asarray(e.body_semi_axes, float)),
        (np.array([0.0, 0.0, e.head_center_z]), np.asarray(e.head_semi_axes, float)),
    ]
    R, p = X_WO.rotation().matrix(), X_WO.translation()
    L = np.asarray(e.lights, float) @ R.T + p
    uv = camera.project(L)
    c = camera.X_WC.translation()
    r = e.light_radius / np.linalg.norm(L - c, axis=1) * camera.fx
    valid = (
        (uv[:, 0] - r > 0) & (uv[:, 0] + r < camera.width - 1) & (uv[:, 1] - r > 0) & (uv[:, 1] + r < camera.height - 1)
    )
    capsules = [] if q is None else arm_capsules(np.asarray(q, float))
    pad = e.light_radius
    if objects.is_mesh_object(scenario):
        valid &= ~objects.segments_blocked(scenario, R.T @ (c - p), np.asarray(e.lights, float), pad)
        blockers = []
    for ctr, ax in blockers:
        # The entry point only: a light on the ellipsoid's far side is hidden, one in front is not.
        hit = ellipsoid.ray_intersection(c, L - c, np.asarray(ax) + pad, R @ ctr + p, R)
        valid &= ~((hit.discriminant > 0) & (hit.t_near > 1e-9) & (hit.t_near < 1.0 - 1e-6))
    if capsules:
        A, B, radius = (np.array(x, float) for x in zip(*capsules, strict=True))
        dist, s_ = _segment_distances(c, L, A, B)
        valid &= ~np.any((dist < radius + pad) & (s_ < 1.0 - 1e-6), axis=1)
    return uv, valid


class LightProjector(LeafSystem):
    """Inputs `body_poses` and `plant_state` (`PlantState`; the plant's: where a camera would see
    things). Outputs `light_uv` (2n), `light_valid` (n).

    The pixel noise of each frame is drawn from a seed made of `seed` and the frame time, so a
    re-simulated run, or a clone of its context, sees the same noise (no generator is kept)."""

    def __init__(
        self,
        scenario: Scenario,
        camera: CameraModel,
        object_body_index: int,
        period: float = 1.0 / 30.0,
        noise_px: float = 0.05,
        seed: int = 0,
    ):
        super().__init__()
        self._scenario = scenario
        self._n = len(scenario.end_effector.lights)
        self._cam = camera
        self._index = int(object_body_index)
        self._noise = float(noise_px)
        self._seed = int(seed)
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._q = self.DeclareVectorInputPort("plant_state", len(PlantState.get_fields()))
        self._uv = self.DeclareDiscreteState(np.full(2 * self._n, np.nan))
        self._valid = self.DeclareDiscreteState(np.zeros(self._n))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("light_uv", self._uv)
        self.DeclareStateOutputPort("light_valid", self._valid)

    def _update(self, context: Context, state: DiscreteValues) -> None:
        X_WO = self._poses.Eval(context)[self._index]
        # The camera as it is now: a camera fault (sim/faults_camera.py) moves or zooms it mid-run.
        cam = camera_at(self._scenario, self._cam, context.get_time())
        uv, valid = visible_light_projections(self._scenario, cam, X_WO, joint_angles(self._q.Eval(context)))
        rng = np.random.default_rng(frame_seed(self._seed, context.get_time(), PIXEL_NOISE_STREAM))
        uv = uv + self._noise * rng.standard_normal(uv.shape)
        uv[~valid] = np.nan
        state.get_mutable_vector(self._uv).SetFromVector(uv.ravel())
        state.get_mutable_vector(self._valid).SetFromVector(valid.astype(float))


def projector_source(
    scenario: Scenario, noise_px: float, seed: int
) -> Callable[[DiagramBuilder, Diagram, CameraModel], LightProjector]:
    """A `light_source` for build_reorientation_diagram."""

    def make(builder: DiagramBuilder, station: Diagram, camera: CameraModel) -> LightProjector:
        plant = station.GetSubsystemByName("plant")
        index = int(plant.GetBodyByName("object").index())
        proj = builder.AddSystem(LightProjector(scenario, camera, index, 1.0 / scenario.camera.fps, noise_px, seed))
        builder.Connect(station.GetOutputPort("body_poses"), proj.GetInputPort("body_poses"))
        builder.Connect(station.GetOutputPort("plant_state"), proj.GetInputPort("plant_state"))
        return proj

    return make
