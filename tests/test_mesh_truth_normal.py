"""The true normal at p on a mesh object (evaluation/mesh_truth.surface_normal) does not depend
on how the surface was cut into triangles: on UV spheres (poles where hundreds of slivers meet),
icospheres and a torus it is the analytic normal, at the pole, the equator and between; where the
mesh has no tangent plane (a box's edge or corner, the rim of a hole) it says so instead of giving
a number. The UV sphere is built here, with its poles (trimesh.creation.uv_sphere drops the
triangles under 1e-8 m^2, which leaves holes at the poles of a fine sphere in metres)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from tanview_drake.evaluation import ground_truth, mesh_truth

R = 0.09  # the sphere of the mesh scenarios (m)
TOL_DEG = 0.05


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


def uv_sphere(r: float, n_lon: int, n_bands: int) -> trimesh.Trimesh:
    """A closed UV sphere: n_bands bands of latitude, n_lon meridians, each pole one vertex of
    valence n_lon (its triangles slivers when n_lon is large), quads split on one diagonal."""
    theta = np.linspace(0.0, np.pi, n_bands + 1)[1:-1]
    phi = np.linspace(0.0, 2.0 * np.pi, n_lon, endpoint=False)
    T, P = np.meshgrid(theta, phi, indexing="ij")
    T, P = T.ravel(), P.ravel()
    ring = np.column_stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)])
    V = np.vstack([[0.0, 0.0, 1.0], ring, [0.0, 0.0, -1.0]]) * r
    j = np.arange(n_lon)

    def idx(i: int, k: np.ndarray) -> np.ndarray:
        return 1 + i * n_lon + k % n_lon

    F = [np.column_stack([np.zeros(n_lon, int), idx(0, j), idx(0, j + 1)])]
    for i in range(len(theta) - 1):
        F += [np.column_stack([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)])]
        F += [np.column_stack([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)])]
    F += [np.column_stack([np.full(n_lon, len(V) - 1), idx(len(theta) - 1, j + 1), idx(len(theta) - 1, j)])]
    return trimesh.Trimesh(V, np.vstack(F), process=False)  # wound outward


def on_mesh(mesh: trimesh.Trimesh, directions: np.ndarray) -> np.ndarray:
    """The mesh's points nearest the sphere's points in the given directions."""
    u = np.atleast_2d(directions).astype(float)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return trimesh.proximity.closest_point(mesh, u * R)[0]


# pole, inside the pole's fan of slivers, equator, between (45 deg), and a point off every symmetry
DIRECTIONS = np.array([[0, 0, 1], [0.004, 0.002, 1], [1, 0, 0], [0.3, 1, 0.05], [1, 0.3, 1], [0.2, -0.7, -0.6]])


@pytest.mark.parametrize("n_lon, n_bands", [(64, 32), (128, 64), pytest.param(500, 961, marks=pytest.mark.slow)])
def test_uv_sphere_normal_is_the_sphere_normal(n_lon, n_bands):
    mesh = uv_sphere(R, n_lon, n_bands)
    assert mesh.is_watertight and mesh.volume > 0  # closed, wound outward
    assert len(mesh.vertex_neighbors[0]) == n_lon  # the pole (500: 960 000 triangles, 500 slivers)
    for p in on_mesh(mesh, DIRECTIONS):
        assert angle_deg(mesh_truth.surface_normal(mesh, p), p) < TOL_DEG, p


@pytest.mark.parametrize("subdivisions", [2, 3, 4, 5])
def test_icosphere_normal_is_the_sphere_normal(subdivisions):
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=R)
    rng = np.random.default_rng(subdivisions)
    # points anywhere in triangles: corners, edges and inside, not just vertices
    tri = rng.choice(len(mesh.faces), 30, replace=False)
    P = np.einsum("ij,ijk->ik", rng.dirichlet([1.0, 1.0, 1.0], 30), mesh.triangles[tri])
    for p in np.vstack([P, on_mesh(mesh, DIRECTIONS)]):
        assert angle_deg(mesh_truth.surface_normal(mesh, p), p) < TOL_DEG, p


def test_torus_normal_where_the_tube_is_seven_edges_across():
    """Curvature near the scale of the triangles (the tube's radius is seven edge lengths, its
    facets 7.5 deg): the rings stay on the tube and the normal within 0.1 deg of the analytic one
    (on this regular grid the interpolated vertex normals are nearer still, 0.04 deg: its vertex
    rings are symmetric, which the jets do not need)."""
    major, minor = 0.05, 0.006
    mesh = trimesh.creation.torus(major_radius=major, minor_radius=minor, major_sections=400, minor_sections=48)
    rng = np.random.default_rng(0)
    tri = rng.choice(len(mesh.faces), 30, replace=False)
    P = np.einsum("ij,ijk->ik", rng.dirichlet([2.0, 2.0, 2.0], 30), mesh.triangles[tri])
    for p in P:
        axis = np.array([p[0], p[1], 0.0])
        centre = major * axis / np.linalg.norm(axis)
        assert angle_deg(mesh_truth.surface_normal(mesh, p), p - centre) < 0.1


def test_normal_is_oriented_by_n0_and_outward_by_default():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=R)
    p = on_mesh(mesh, [[1, 0.2, 0.3]])[0]
    assert mesh_truth.surface_normal(mesh, p) @ p > 0
    assert mesh_truth.surface_normal(mesh, p, -p) @ p < 0


@pytest.mark.parametrize("point", [[0.05, 0.05, 0.013], [0.05, 0.05, -0.02], [0.05, 0.05, 0.05]])
def test_box_edge_and_corner_have_no_normal(point):
    box = trimesh.creation.box([0.1, 0.1, 0.1])
    for _ in range(4):  # triangles of 6 mm: the edges stay sharp
        box = box.subdivide()
    with pytest.raises(mesh_truth.UndefinedNormal, match="not smooth"):
        mesh_truth.surface_normal(box, np.asarray(point, float))
    # a face of the same box has its plane's normal where the fit's patch (two of its 9 mm
    # diagonals from p's triangle's corners) does not reach the edge: 20 mm from it
    assert angle_deg(mesh_truth.surface_normal(box, np.array([0.05, 0.03, 0.0])), np.array([1.0, 0, 0])) < 1e-6


def test_a_ridge_of_45_deg_is_a_crease():
    """A closed prism whose roof is a ridge: its faces meet at 45 deg there, no normal on the ridge."""
    a, t = 0.05, np.radians(45.0)
    outline = [(-a, 0.0), (a, 0.0), (a, a), (0.0, a + a * np.tan(t / 2)), (-a, a)]
    prism = trimesh.convex.convex_hull(np.array([(x, y, z) for x, y in outline for z in (0.0, 0.1)]))
    for _ in range(5):
        prism = prism.subdivide()
    with pytest.raises(mesh_truth.UndefinedNormal, match="not smooth"):
        mesh_truth.surface_normal(prism, np.array([0.0, a + a * np.tan(t / 2), 0.05]))


def test_the_rim_of_a_hole_has_no_normal_and_the_rest_of_the_sphere_has():
    """The sphere_500k case: trimesh's uv_sphere(0.09, [500, 500]) has no triangles within 3.4 deg
    of its poles, and the point nearest the pole is on the hole's rim. Here the cap is cut off a
    closed UV sphere: at its rim no normal, away from it the sphere's."""
    mesh = uv_sphere(R, 200, 200)
    keep = mesh.triangles_center[:, 2] < R * np.cos(np.radians(3.4))
    mesh.update_faces(keep)
    mesh.remove_unreferenced_vertices()
    assert not mesh.is_watertight
    rim = mesh.vertices[np.argmax(mesh.vertices[:, 2])]
    with pytest.raises(mesh_truth.UndefinedNormal, match="open"):
        mesh_truth.surface_normal(mesh, rim)
    for p in on_mesh(mesh, [[1, 0, 0], [1, 0.3, 1]]):
        assert angle_deg(mesh_truth.surface_normal(mesh, p), p) < TOL_DEG


def test_an_undefined_normal_gives_nan_angles_and_a_note():
    """ground_truth on such a point: the angles built on the normal are NaN (not the 90 deg that
    min(1, nan) made of the rim angle), and the point says why."""
    box = trimesh.creation.box([0.1, 0.1, 0.1]).subdivide().subdivide().subdivide().subdivide()
    sp = ground_truth.mesh_point(box, np.array([0.05, 0.05, 0.0]), np.array([1.0, 1.0, 0.0]) / np.sqrt(2))
    assert not np.isfinite(sp.n_O).any() and "not smooth" in sp.note and np.isnan(sp.n_sigma_deg)
    assert np.isnan(ground_truth.sight_angle_deg(sp.p_O, sp.n_O, np.array([3.0, 0.0, 0.0])))
    fine = trimesh.creation.icosphere(subdivisions=5, radius=R)
    p = on_mesh(fine, [[1, 0.3, 1]])[0]
    _, n_interp = mesh_truth.interpolated_normals(fine, p[None])
    sp = ground_truth.mesh_point(fine, p, n_interp[0])
    assert sp.note == "" and angle_deg(sp.n_O, p) < TOL_DEG
    assert sp.n_sigma_deg == pytest.approx(angle_deg(sp.n_O, n_interp[0]))


def test_a_run_on_such_a_point_is_not_judged_by_an_undefined_error():
    """The reorient verdict shows the NaN tangent-plane error with why, and does not count it."""
    from tanview_drake.experiments import public

    note = "no true normal at p: the mesh is open 0.007 mm from p"
    v = public.reorient_verdict(
        {"converged": True, "tangent_plane_error_deg": float("nan"), "control_updates": 12, "p_normal_note": note}
    )
    (check,) = [c for c in v["checks"] if c["name"].startswith("tangent-plane error")]
    assert check["passed"] is None and "undefined" in check["target"] and v["passed"]
    v = public.reorient_verdict({"converged": True, "tangent_plane_error_deg": float("nan"), "control_updates": 12})
    assert not v["passed"]  # NaN without a reason still fails
