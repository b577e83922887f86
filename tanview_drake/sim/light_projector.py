"""`LightProjector`: a stand-in for RgbdSensor + LightTracker in fast studies (`--camera
projected`). It projects the lights' true 3-D positions through the same camera, adds Gaussian
pixel noise and drops lights hidden behind the object or outside the image. It is a simulated
sensor: it reads the plant's body poses as a camera would see them, and the strategy downstream
still sees only light positions. Never used for the results reported as the system's accuracy."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, DiagramBuilder, DiscreteValues, LeafSystem

from ..core import ellipsoid, puma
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
    projected study). Degenerate segments (a capsule that is a sphere) are guarded by safe
    denominators rather than `np.errstate`, whose context manager costs more than the arithmetic."""
    d1, d2, r = P1 - p0, B - A, p0 - A
    a = np.einsum("ij,ij->i", d1, d1)[:, None]
    e, f = np.einsum("ij,ij->i", d2, d2)[None, :], np.einsum("ij,ij->i", d2, r)[None, :]
    c, b = d1 @ r.T, d1 @ d2.T
    den = a * e - b * b
    ok_den, ok_e, ok_a = den > 1e-15, e > 1e-15, a > 1e-15
    s = np.where(ok_den, np.clip((b * f - c * e) / np.where(ok_den, den, 1.0), 0.0, 1.0), 0.0)
    t = np.where(ok_e, (b * s + f) / np.where(ok_e, e, 1.0), 0.0)
    out = (t < 0.0) | (t > 1.0)
    t = np.clip(t, 0.0, 1.0)
    s = np.where(out, np.where(ok_a, np.clip((b * t - c) / np.where(ok_a, a, 1.0), 0.0, 1.0), 0.0), s)
    gap = p0 + s[:, :, None] * d1[:, None, :] - (A[None] + t[:, :, None] * d2[None])
    return np.sqrt(np.einsum("ijk,ijk->ij", gap, gap)), s


# The parts of the arm that can stand between the camera and a light, the elbow, the forearm and
# the wrist (`core.puma.CAMERA_SOLIDS`), as capsules along their links' z axes.
_VIEW_BLOCKERS = tuple(s for s in puma.CAMERA_SOLIDS if s.name in ("elbow", "forearm", "wrist"))
_CAPSULE_RADII = np.array([s.radius for s in _VIEW_BLOCKERS])


def _dh_frames(q: np.ndarray, upto: int) -> list[np.ndarray]:
    """DH frames 0..upto (4 x 4, the world's) at joint angles q."""
    T = np.eye(4)
    frames = [T]
    for i in range(upto):
        T = T @ puma.dh_transform(q[i], puma.DH_D[i], puma.DH_A[i], puma.DH_ALPHA[i])
        frames.append(T)
    return frames


def link_frames(q: np.ndarray) -> np.ndarray:
    """(7, 4, 4) the poses of the base and of links 1..6 in the world at joint angles q (link i's
    frame is DH frame i - 1 turned by q_i about its z axis, `core.puma.urdf_text`)."""
    dh = _dh_frames(q, 5)
    frames = np.empty((7, 4, 4))
    frames[0] = dh[0]
    for i in range(6):
        turn = np.eye(4)
        turn[:2, :2] = [[np.cos(q[i]), -np.sin(q[i])], [np.sin(q[i]), np.cos(q[i])]]
        frames[i + 1] = dh[i] @ turn
    return frames


def arm_capsules(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The capsules of the parts that can hide a light (`_VIEW_BLOCKERS`) in the world: end points
    A, B (m×3 each) and radii (m). A capsule lies along its link's z axis, which the turn by q_L
    leaves unchanged, so DH frames 0..4 are all it needs."""
    frames = _dh_frames(q, 4)
    F = np.array([frames[s.link - 1] for s in _VIEW_BLOCKERS])  # m×4×4
    z = np.array([s.span for s in _VIEW_BLOCKERS])  # m×2
    origin, axis = F[:, :3, 3], F[:, :3, 2]
    return origin + axis * z[:, :1], origin + axis * z[:, 1:], _CAPSULE_RADII


# The arm's rendered solids by name (`core.puma.CAMERA_SOLIDS`), in `arm_reach_m`'s order.
ARM_PARTS = tuple(s.name for s in puma.CAMERA_SOLIDS)


def _solid_distance(p: np.ndarray, solid: puma.CameraSolid) -> np.ndarray:
    """Signed distance (m) of points p (n x 3, the solid's link frame) to `solid`'s surface:
    negative inside."""
    lo, hi = solid.span
    if solid.shape == "sphere":
        return np.linalg.norm(p, axis=1) - solid.radius
    if solid.shape == "box":  # along x, a square section
        q = np.abs(p - [0.5 * (lo + hi), 0.0, 0.0]) - [0.5 * (hi - lo), solid.radius, solid.radius]
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    # A flat-ended cylinder along z: outside, to the nearer of its side and its end discs; inside,
    # minus that to its surface.
    dz = np.maximum(lo - p[:, 2], p[:, 2] - hi)
    dr = np.hypot(p[:, 0], p[:, 1]) - solid.radius
    return np.hypot(np.maximum(dz, 0.0), np.maximum(dr, 0.0)) + np.minimum(np.maximum(dz, dr), 0.0)


def arm_reach_m(lights_W: np.ndarray, q: np.ndarray, light_radius: float) -> np.ndarray:
    """(n, parts): how far each light's sphere (world positions n x 3) reaches into each of the
    arm's rendered solids (`ARM_PARTS`, the pedestal's to the flange's) at joint angles q (m; 0 or
    less where it is clear of it). A light the arm passes through is a collision no real arm makes:
    the camera sees what the solid's surface leaves of it, as of a light an occluder in front cuts,
    but the hardware does not allow the set-up. (The capsules of the visibility test would count
    their round caps.)"""
    frames = link_frames(np.asarray(q, float))
    L = np.asarray(lights_W, float).reshape(-1, 3)
    dist = np.empty((len(L), len(puma.CAMERA_SOLIDS)))
    for k, solid in enumerate(puma.CAMERA_SOLIDS):
        T = frames[solid.link]
        dist[:, k] = _solid_distance((L - T[:3, 3]) @ T[:3, :3], solid)
    return float(light_radius) - dist


@dataclass(frozen=True)
class LightGeometry:
    """What the occlusion tests need of the scenario, gathered once: the lights (n×3, object
    frame), their radius, and the ellipsoids that can hide them (centres and semi-axes, k×3,
    already grown by the light radius so that a light partly hidden counts as hidden; none for a
    mesh object, which is ray cast)."""

    lights: np.ndarray
    light_radius: float
    centres: np.ndarray
    padded_axes: np.ndarray
    mesh: bool

    @classmethod
    def of(cls, scenario: Scenario) -> LightGeometry:
        e = scenario.end_effector
        mesh = objects.is_mesh_object(scenario)
        centres = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, e.head_center_z]])
        axes = np.array([e.body_semi_axes, e.head_semi_axes], float) + e.light_radius
        if mesh:
            centres, axes = np.zeros((0, 3)), np.zeros((0, 3))
        return cls(np.asarray(e.lights, float), float(e.light_radius), centres, axes, mesh)


def _hidden_by_ellipsoids(o: np.ndarray, D: np.ndarray, centres: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Whether each segment o → o + D[i] (object frame) enters one of the ellipsoids (centres,
    axis-aligned semi-axes: k×3) before its end: `core.ellipsoid.ray_intersection`'s reduced
    quadratic, over every light and ellipsoid at once. The entry point only: a light on an
    ellipsoid's far side is hidden, one in front of it is not."""
    e = (o - centres) / axes  # k×3
    dd = D[None] / axes[:, None]  # k×n×3
    A = np.einsum("kij,kij->ki", dd, dd)
    b = np.einsum("kij,kj->ki", dd, e)
    disc = b * b - A * (np.einsum("kj,kj->k", e, e)[:, None] - 1.0)
    pierced = disc > 0
    t_near = (-b - np.sqrt(np.where(pierced, disc, 0.0))) / A
    return np.any(pierced & (t_near > 1e-9) & (t_near < 1.0 - 1e-6), axis=0)


def visible_light_projections(
    scenario: Scenario,
    camera: CameraModel,
    X_WO: RigidTransform,
    q: np.ndarray | None = None,
    geometry: LightGeometry | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """True projections of the lights (n×2) and whether each is seen: inside the image and not
    behind the object's body or head, nor (given the joint angles q) behind the arm. The lights'
    own radius is added to every blocker, so a light partly hidden counts as hidden. `geometry`:
    `LightGeometry.of(scenario)`, when the caller keeps it (the projector, at every frame)."""
    g = LightGeometry.of(scenario) if geometry is None else geometry
    R, p = X_WO.rotation().matrix(), X_WO.translation()
    L = g.lights @ R.T + p
    uv = camera.project(L)
    c = camera.X_WC.translation()
    D = L - c
    r = g.light_radius / np.sqrt(np.einsum("ij,ij->i", D, D)) * camera.fx
    valid = (
        (uv[:, 0] - r > 0) & (uv[:, 0] + r < camera.width - 1) & (uv[:, 1] - r > 0) & (uv[:, 1] + r < camera.height - 1)
    )
    if g.mesh:
        valid &= ~objects.segments_blocked(scenario, R.T @ (c - p), g.lights, g.light_radius)
    elif len(g.centres):
        valid &= ~_hidden_by_ellipsoids(R.T @ (c - p), D @ R, g.centres, g.padded_axes)
    if q is not None:
        A, B, radius = arm_capsules(np.asarray(q, float))
        dist, s_ = _segment_distances(c, L, A, B)
        valid &= ~np.any((dist < radius + g.light_radius) & (s_ < 1.0 - 1e-6), axis=1)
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
        self._geometry = LightGeometry.of(scenario)
        self._n = len(scenario.end_effector.lights)
        self._cam = camera
        # Without a camera fault the camera never moves: no need to ask where it is at each frame.
        self._camera_moves = scenario.faults.bumps() or scenario.faults.zooms()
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
        cam = camera_at(self._scenario, self._cam, context.get_time()) if self._camera_moves else self._cam
        q = joint_angles(self._q.Eval(context))
        uv, valid = visible_light_projections(self._scenario, cam, X_WO, q, self._geometry)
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
