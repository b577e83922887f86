"""Ground truth, for evaluation only: true light positions and projections, the true rim point p,
its surface normal, and the angles that say how well T_p(S) projects to an image row.

Nothing in the control path imports this module; the controllers see only images.
Poses come from the DH product (which the plant's kinematics match to 1e-9, tests/test_puma.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import optimize

from ..core import ellipsoid, puma
from ..sim import objects
from . import mesh_truth

if TYPE_CHECKING:
    from collections.abc import Sequence

    import trimesh

    from ..sim.scenario import Scenario
    from ..sim.station import CameraModel


def _mount_matrix(scenario: Scenario) -> np.ndarray:
    from ..sim.station import mount_transform

    return mount_transform(scenario).GetAsMatrix4()


def object_pose(scenario: Scenario, q: np.ndarray) -> np.ndarray:
    """4×4 pose of the object frame O in the world at joint angles q (rad)."""
    return puma.dh_forward_kinematics(np.asarray(q, float), 6) @ _mount_matrix(scenario)


def light_positions(scenario: Scenario, q: np.ndarray) -> np.ndarray:
    T = object_pose(scenario, q)
    L = np.asarray(scenario.end_effector.lights, float)
    return L @ T[:3, :3].T + T[:3, 3]


def true_light_projections(scenario: Scenario, camera: CameraModel, q: np.ndarray) -> np.ndarray:
    """n×2 pixel projections of the lights (Drake's half-pixel convention, see CameraModel)."""
    return camera.project(light_positions(scenario, q))


def light_arm_depth_m(scenario: Scenario, q: np.ndarray) -> np.ndarray:
    """(n, parts): how far each light's sphere reaches into each of the arm's rendered solids
    (`sim.light_projector.ARM_PARTS`) at joint angles q (m; 0 or less where it is clear of it):
    `sim.light_projector.arm_reach_m` at the lights' true positions."""
    from ..sim.light_projector import arm_reach_m

    return arm_reach_m(light_positions(scenario, q), q, float(scenario.end_effector.light_radius))


@dataclass(frozen=True)
class SurfacePoint:
    """A point of the object's surface in the object frame, with its outward unit normal and the
    ellipsoid it lies on (part name, centre in O, semi-axes). On a mesh with no tangent plane at
    p (a hole, a crease: `mesh_truth.UndefinedNormal`) n_O is NaN and `note` says why, so the
    angles that need it are NaN rather than a number the mesh does not define."""

    p_O: np.ndarray
    n_O: np.ndarray
    part: str = "head"
    centre_O: np.ndarray = None
    semi_axes: np.ndarray = None
    note: str = ""
    n_sigma_deg: float = 0.0


def object_ellipsoids(scenario: Scenario) -> tuple[tuple[str, np.ndarray, np.ndarray], ...]:
    """(name, centre in O, semi-axes) of the object's two ellipsoids."""
    e = scenario.end_effector
    return (
        ("head", np.array([0.0, 0.0, e.head_center_z]), np.asarray(e.head_semi_axes, float)),
        ("body", np.zeros(3), np.asarray(e.body_semi_axes, float)),
    )


def _is_mesh(scenario: Scenario) -> bool:
    """A mesh object (kind mesh or doll): its ground truth comes from the mesh (mesh_truth)."""
    return scenario.end_effector.object.kind != "ellipsoids"


def mesh_point(mesh: trimesh.Trimesh, p_O: np.ndarray, n_interpolated: np.ndarray) -> SurfacePoint:
    """The mesh's point p with the normal of the surface its vertices lie on
    (`mesh_truth.surface_normal`), NaN and a note where the mesh defines none. `n_sigma_deg` is
    its angle to the renderer's interpolated vertex normal there: two estimates of one normal from
    the same mesh (vertex positions, face corner angles), within 0.11 deg of each other on
    icospheres of 5 120 triangles and more; where they differ by more the mesh does not fix T_p(S)
    any better than that (a bumpy scan, facets as large as its features), nor any figure built on
    it."""
    try:
        n = mesh_truth.surface_normal(mesh, p_O, n_interpolated)
    except mesh_truth.UndefinedNormal as exc:
        return SurfacePoint(p_O, np.full(3, np.nan), "mesh", note=f"no true normal at p: {exc}", n_sigma_deg=np.nan)
    m = np.asarray(n_interpolated, float)
    sigma = float(np.degrees(np.arccos(np.clip(n @ m / np.linalg.norm(m), -1.0, 1.0))))
    return SurfacePoint(p_O, n, "mesh", n_sigma_deg=sigma)


def head_apex(scenario: Scenario) -> SurfacePoint:
    if _is_mesh(scenario):
        # The mesh's default p: the surface point nearest the lights' centroid. Lights are placed
        # around p (their centroid at p makes the affine camera the perspective one linearised at
        # p), so this is the doll's top of the head and the point the mesh scenarios are built around.
        centroid = np.mean(np.asarray(scenario.end_effector.lights, float), axis=0)
        mesh = objects.object_mesh(scenario)
        p, n = mesh_truth.interpolated_normals(mesh, centroid[None])
        return mesh_point(mesh, p[0], n[0])
    e = scenario.end_effector
    return SurfacePoint(
        np.array([0.0, 0.0, e.head_center_z + e.head_semi_axes[2]]),
        np.array([0.0, 0.0, 1.0]),
        "head",
        np.array([0.0, 0.0, e.head_center_z]),
        np.asarray(e.head_semi_axes, float),
    )


def rim_point_for_pixel(scenario: Scenario, camera: CameraModel, q: np.ndarray, uv: np.ndarray) -> SurfacePoint:
    """The surface point where the line of sight through image point `uv` grazes the object: for
    each ellipsoid (head, body) the ray's closest approach in its unit-sphere coordinates,
    projected onto it; the one the ray grazes most nearly, among points not inside the other,
    wins. A mesh object: the visible point of the mesh's rim on that ray (mesh_truth)."""
    T = object_pose(scenario, q)
    ray = np.array([(uv[0] + 0.5 - camera.cx) / camera.fx, (uv[1] + 0.5 - camera.cy) / camera.fy, 1.0])
    R_OW = T[:3, :3].T
    eye_O = R_OW @ (camera.X_WC.translation() - T[:3, 3])
    d_O = R_OW @ (camera.X_WC.rotation().matrix() @ ray)
    if _is_mesh(scenario):
        mesh = objects.object_mesh(scenario)
        p, n = mesh_truth.rim_point_on_ray(mesh, eye_O, d_O)
        return mesh_point(mesh, p, n)
    best = None
    ells = object_ellipsoids(scenario)
    for name, ctr, abc in ells:
        x = eye_O - ctr + float(ellipsoid.ray_intersection(eye_O, d_O, abc, ctr).t_closest) * d_O
        miss = abs(float(np.linalg.norm(x / abc)) - 1.0)
        p_O = ctr + ellipsoid.radial_projection(abc, x)
        hidden = any(ellipsoid.implicit(a2, p_O - c2) < -1e-9 for n2, c2, a2 in ells if n2 != name)
        if best is None or (hidden, miss) < best[0]:
            best = ((hidden, miss), name, p_O, ctr, abc)
    _, name, p_O, ctr, abc = best
    return SurfacePoint(p_O, ellipsoid.normal(abc, p_O - ctr), name, ctr, abc)


def world_point_and_normal(scenario: Scenario, q: np.ndarray, sp: SurfacePoint) -> tuple[np.ndarray, np.ndarray]:
    T = object_pose(scenario, q)
    return T[:3, :3] @ sp.p_O + T[:3, 3], T[:3, :3] @ sp.n_O


def sight_angle_deg(p: np.ndarray, n: np.ndarray, eye: np.ndarray) -> float:
    """Angle between the line of sight eye -> p and the plane with normal n at p."""
    ray = np.asarray(p, float) - np.asarray(eye, float)
    n = np.asarray(n, float)
    # np.minimum keeps an undefined normal's NaN (min(1.0, nan) is 1.0: 90 deg)
    return float(np.degrees(np.arcsin(np.minimum(1.0, abs(n.dot(ray)) / (np.linalg.norm(ray) * np.linalg.norm(n))))))


def rim_angle_deg(scenario: Scenario, camera: CameraModel, q: np.ndarray, sp: SurfacePoint) -> float:
    """Angle between the line of sight to p and T_p(S): 0 when p is on the rim."""
    p, n = world_point_and_normal(scenario, q, sp)
    return sight_angle_deg(p, n, camera.X_WC.translation())


def tangent_plane_error_deg(scenario: Scenario, camera: CameraModel, q: np.ndarray, sp: SurfacePoint) -> float:
    """Angle between the true normal at p and the normal r1 × (p − c) of the plane holding the line
    of sight to p and the image-row direction: 0 when T_p(S) projects exactly to a row and p is on
    the rim (the re-orientation goal, §4.1)."""
    p, n = world_point_and_normal(scenario, q, sp)
    r1 = camera.X_WC.rotation().matrix()[:, 0]
    m = np.cross(r1, p - camera.X_WC.translation())
    c = abs(n.dot(m)) / np.linalg.norm(m)
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def goal_residual(scenario: Scenario, camera: CameraModel, q: np.ndarray, sp: SurfacePoint) -> np.ndarray:
    """Two signed conditions that vanish at the goal: n·(p−c)/|p−c| (p on the rim) and n·r1 (T_p(S)
    contains the row direction)."""
    p, n = world_point_and_normal(scenario, q, sp)
    ray = p - camera.X_WC.translation()
    r1 = camera.X_WC.rotation().matrix()[:, 0]
    return np.array([n.dot(ray) / np.linalg.norm(ray), n.dot(r1)])


def solve_goal(
    scenario: Scenario,
    camera: CameraModel,
    q_start: np.ndarray,
    sp: SurfacePoint,
    joints: Sequence[int] = (4, 5),
    tol: float = 1e-13,
) -> np.ndarray:
    """Joint angles (moving only `joints`, 0-based: 4, 5 = joints 5 and 6) where T_p(S) projects to
    a row (`goal_residual` = 0), by a Powell hybrid root solve (MINPACK) from q_start on the true
    geometry. The root is regular (§4.1), so the solver's finite-difference Jacobian suffices.
    Evaluation only."""
    q0 = np.array(q_start, float)
    idx = list(joints)

    def residual(x: np.ndarray) -> np.ndarray:
        q = q0.copy()
        q[idx] = x
        return goal_residual(scenario, camera, q, sp)

    sol = optimize.root(residual, q0[idx], method="hybr", options={"xtol": tol})
    q = q0.copy()
    q[idx] = sol.x
    return q
