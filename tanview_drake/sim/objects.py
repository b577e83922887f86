"""The object on the end-effector as a triangle mesh: a mesh file of your own (OBJ, STL, PLY, a
package:// URI or a mesh of the pybullet package) or the project's doll, smoothed once and
written to a cache OBJ that the camera, Meshcat and the ground truth all read.

Why smoothing: Step 3 fits the occluding contour's tangent and curvature over tens of pixels; the
silhouette of a faceted mesh is a polygon whose corners bend those fits (the ellipsoid object
needed facets finer than the pixels, `meshes.py`). Loop subdivision makes the surface C1 away from extraordinary
vertices and Taubin smoothing removes the ridges of scanned or marched meshes without shrinking
them. The smoothed mesh is expressed in the object frame O (scale and pose applied), so that the
renderer's geometry and the evaluation's ray casting are the same triangles.

The ellipsoid object (kind `ellipsoids`) does not come through here: its ground truth is analytic.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .mesh_source import MeshSourceError, resolve_mesh

if TYPE_CHECKING:
    import trimesh
    from numpy.typing import ArrayLike
    from pydrake.geometry import Mesh
    from pydrake.multibody.tree import SpatialInertia

    from .scenario import Scenario


# Bump when the smoothing or the doll changes, so that stale cache files are not reused.
CACHE_VERSION = "3"
MAX_SUBDIVISIONS = 3
# Loop subdivision quadruples the faces; beyond this the renderer and ray casting get slow.
MAX_FACES = 400_000
# Subdivision never goes past MAX_FACES: a smoothed mesh above it came so from its file, and the
# user is told that the run will be slow (scenario_checks.mesh_warnings).
SLOW_FACES = MAX_FACES


def cache_dir() -> Path:
    """Where smoothed meshes are written: $TANVIEW_CACHE, else the user's cache directory, else
    the system temporary directory."""
    root = os.environ.get("TANVIEW_CACHE") or os.environ.get("XDG_CACHE_HOME")
    base = Path(root) if root else Path.home() / ".cache"
    d = (base if os.environ.get("TANVIEW_CACHE") else base / "tanview_drake") / "objects"
    try:
        d.mkdir(parents=True, exist_ok=True)
        return d
    except OSError:
        d = Path(tempfile.gettempdir()) / "tanview_drake_objects"
        d.mkdir(parents=True, exist_ok=True)
        return d


# ----------------------------------------------------------------------------------------------
# The project's own object: a doll-like figure, an implicit surface
# ----------------------------------------------------------------------------------------------
# Parts of the doll as fractions of the body's semi-axes (a, b, c) = body_semi_axes: capsules
# (start, end, radius) for the neck, arms and legs. Body and head are the scenario's ellipsoids,
# so the head's top (the default p) and the lights placed around it are those of `ellipsoids`.
DOLL_BLEND_M = 0.008  # radius of the smooth union: fillets at the neck, shoulders and hips
DOLL_VOXEL_M = 0.0015  # marching-cubes grid: facets well below Step 3's 15 px windows


def _ellipsoid_sdf(P: np.ndarray, centre: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Approximate signed distance to an ellipsoid (exact zero set; Quilez's k0 (k0 - 1) / k1)."""
    X = P - centre
    k0 = np.linalg.norm(X / axes, axis=-1)
    k1 = np.linalg.norm(X / axes**2, axis=-1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def _capsule_sdf(P: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    ab = b - a
    h = np.clip(((P - a) @ ab) / ab.dot(ab), 0.0, 1.0)
    return np.linalg.norm(P - a - h[..., None] * ab, axis=-1) - r


def _smooth_union(d1: np.ndarray, d2: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum: the union of two solids with a fillet of size about k."""
    h = np.clip(0.5 + 0.5 * (d2 - d1) / k, 0.0, 1.0)
    return d2 * (1 - h) + d1 * h - k * h * (1 - h)


def doll_parts(body_axes: ArrayLike, head_axes: ArrayLike, head_center_z: float) -> tuple[list, list]:
    """(ellipsoids [(centre, axes)], capsules [(a, b, radius)]) of the doll in O, in metres."""
    a, b, c = np.asarray(body_axes, float)
    ells = [(np.zeros(3), np.array([a, b, c])), (np.array([0.0, 0.0, head_center_z]), np.asarray(head_axes, float))]
    caps = [
        (np.array([0.0, 0.0, 0.6 * c]), np.array([0.0, 0.0, head_center_z - 0.5 * head_axes[2]]), 0.35 * b),  # neck
        (np.array([0.7 * a, 0.0, 0.55 * c]), np.array([1.55 * a, 0.1 * b, -0.35 * c]), 0.32 * b),  # arms
        (np.array([-0.7 * a, 0.0, 0.55 * c]), np.array([-1.55 * a, 0.1 * b, -0.35 * c]), 0.32 * b),
        (np.array([0.4 * a, 0.0, -0.6 * c]), np.array([0.5 * a, 0.0, -1.75 * c]), 0.42 * b),  # legs
        (np.array([-0.4 * a, 0.0, -0.6 * c]), np.array([-0.5 * a, 0.0, -1.75 * c]), 0.42 * b),
    ]
    return ells, caps


def doll_sdf(P: np.ndarray, body_axes: ArrayLike, head_axes: ArrayLike, head_center_z: float) -> np.ndarray:
    """Signed distance (approximate, < 0 inside) to the doll at points P (..., 3) in O."""
    ells, caps = doll_parts(body_axes, head_axes, head_center_z)
    d = _ellipsoid_sdf(P, *ells[0])
    for centre, axes in ells[1:]:
        d = _smooth_union(d, _ellipsoid_sdf(P, centre, axes), DOLL_BLEND_M)
    for a, b, r in caps:
        d = _smooth_union(d, _capsule_sdf(P, a, b, r), DOLL_BLEND_M)
    return d


def doll_mesh(
    body_axes: ArrayLike, head_axes: ArrayLike, head_center_z: float, voxel_m: float = DOLL_VOXEL_M
) -> trimesh.Trimesh:
    """The doll's surface by marching cubes (scikit-image) on its signed distance: deterministic,
    a closed, outward-oriented triangle mesh in O."""
    import trimesh
    from skimage.measure import marching_cubes

    ells, caps = doll_parts(body_axes, head_axes, head_center_z)
    pts = [c + s * ax for c, ax in ells for s in (-1, 1)] + [
        p + s * r for a, b, r in caps for p in (a, b) for s in (-1, 1)
    ]
    lo = np.min(pts, axis=0) - 4 * voxel_m - DOLL_BLEND_M
    hi = np.max(pts, axis=0) + 4 * voxel_m + DOLL_BLEND_M
    axes = [np.arange(lo[i], hi[i] + voxel_m, voxel_m) for i in range(3)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    vol = doll_sdf(G, body_axes, head_axes, head_center_z)
    verts, faces, _, _ = marching_cubes(vol, level=0.0, spacing=(voxel_m,) * 3)
    V = verts + lo
    # Marching cubes interpolates the zero crossing linearly along grid edges, which leaves
    # ridges of a few tenths of a degree in the normals; Newton steps along the gradient put
    # every vertex on the implicit surface itself.
    h = 1e-5
    for _ in range(4):
        f = doll_sdf(V, body_axes, head_axes, head_center_z)
        g = np.column_stack(
            [(doll_sdf(V + h * np.eye(3)[i], body_axes, head_axes, head_center_z) - f) / h for i in range(3)]
        )
        V = V - (f / np.maximum(np.sum(g * g, axis=1), 1e-12))[:, None] * g
    mesh = trimesh.Trimesh(V, faces, process=True)
    trimesh.repair.fix_normals(mesh)
    # Normals averaged from marching cubes' irregular triangles are off by ~0.4 deg (more at
    # slivers); the implicit surface's gradient is the exact normal, for shading and ground truth.
    f = doll_sdf(mesh.vertices, body_axes, head_axes, head_center_z)
    g = np.column_stack(
        [(doll_sdf(mesh.vertices + h * np.eye(3)[i], body_axes, head_axes, head_center_z) - f) / h for i in range(3)]
    )
    mesh.vertex_normals = g / np.linalg.norm(g, axis=1, keepdims=True)
    return mesh


# ----------------------------------------------------------------------------------------------
# Loading and smoothing
# ----------------------------------------------------------------------------------------------
def load_raw_mesh(path: Path) -> trimesh.Trimesh:
    """One triangle mesh from a file (all its parts), vertices merged so that subdivision and
    smoothing see a connected surface (OBJ files split vertices at texture seams)."""
    import trimesh

    if path.stat().st_size == 0:
        # Said "has no triangles", as a file with faces but no vertices: a save that failed.
        raise MeshSourceError(f"mesh {path} is an empty file (0 bytes)")
    if path.suffix.lower() == ".obj" and b"\0" in path.read_bytes():
        # trimesh would try to guess a text encoding for it (and fail on a missing module).
        raise MeshSourceError(f"cannot read mesh {path}: binary data in an OBJ file, which is text")
    if path.suffix.lower() == ".stl":
        _check_binary_stl(path)
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 -- trimesh raises many kinds on a bad file
        # trimesh's own words name its parser's failure ("list index out of range" for a PLY
        # header cut short), not the file's: say which format it failed to read.
        kind = path.suffix.lstrip(".").upper() or "mesh"
        raise MeshSourceError(
            f"cannot read mesh {path}: not a valid {kind} file (the reader stopped at: {' '.join(str(exc).split())})"
        ) from None
    if len(getattr(loaded, "faces", ())) == 0:
        raise MeshSourceError(f"mesh {path} has no triangles")
    vertices = np.asarray(loaded.vertices, float)
    if not np.isfinite(vertices).all():
        raise MeshSourceError(f"mesh {path} has vertices that are not finite numbers (NaN or infinity)")
    mesh = trimesh.Trimesh(vertices, np.asarray(loaded.faces), process=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise MeshSourceError(f"mesh {path} has no triangles of non-zero area")
    extent = mesh.extents
    # Exactly flat up to float rounding: a sheet has no occluding contour to re-orient to.
    if extent.min() <= 1e-9 * extent.max():
        raise MeshSourceError(f"mesh {path} is flat (its extents are {np.round(extent, 6).tolist()}): no solid to view")
    trimesh.repair.fix_normals(mesh)
    return mesh


def _check_binary_stl(path: Path) -> None:
    """A binary STL is an 80-byte header, a triangle count n and 50 bytes a triangle: one cut short
    (a copy or a download that stopped) was handed to trimesh's ASCII reader, which failed with
    "No module named 'charset_normalizer'"."""
    data = path.read_bytes()
    if len(data) < 84 or data[:5].lower() == b"solid" and b"\0" not in data[:84]:
        return  # ASCII STL (or too short to be binary: trimesh says what it finds)
    n = int.from_bytes(data[80:84], "little")
    if len(data) < 84 + 50 * n:
        raise MeshSourceError(
            f"cannot read mesh {path}: a binary STL cut short (its header counts {n} triangles, "
            f"{84 + 50 * n} bytes; the file has {len(data)})"
        )


def pose_matrix(scale: float, xyz: ArrayLike, rpy_deg: ArrayLike) -> np.ndarray:
    """4x4 map from the mesh file's coordinates to O: scale, then rotate (RollPitchYaw), then
    translate."""
    from pydrake.math import RollPitchYaw

    T = np.eye(4)
    T[:3, :3] = RollPitchYaw(np.deg2rad(np.asarray(rpy_deg, float))).ToRotationMatrix().matrix() * float(scale)
    T[:3, 3] = np.asarray(xyz, float)
    return T


def smooth_mesh(mesh: trimesh.Trimesh, max_edge_m: float, smoothing_iterations: int) -> trimesh.Trimesh:
    """Loop subdivision until the mean edge is at most max_edge_m (at most MAX_SUBDIVISIONS
    times and MAX_FACES faces), then Taubin smoothing; returns a new mesh."""
    import trimesh

    m = mesh.copy()
    for _ in range(MAX_SUBDIVISIONS):
        if m.edges_unique_length.mean() <= max_edge_m or 4 * len(m.faces) > MAX_FACES:
            break
        m = m.subdivide_loop(iterations=1)
    if smoothing_iterations > 0:
        trimesh.smoothing.filter_taubin(m, iterations=int(smoothing_iterations))
    m.fix_normals()
    return m


def _source(s: Scenario) -> tuple[dict, bytes]:
    """What the smoothed mesh depends on (for the cache key) and the source file's bytes."""
    o, e = s.end_effector.object, s.end_effector
    spec = {
        "version": CACHE_VERSION,
        "kind": o.kind,
        "scale": o.scale,
        "xyz": list(o.xyz),
        "rpy_deg": list(o.rpy_deg),
        "max_edge_m": o.max_edge_m,
        "smoothing_iterations": o.smoothing_iterations,
    }
    if o.kind == "doll":
        spec.update(
            body=list(e.body_semi_axes),
            head=list(e.head_semi_axes),
            head_z=e.head_center_z,
            blend=DOLL_BLEND_M,
            voxel=DOLL_VOXEL_M,
        )
        return spec, b""
    path = resolve_mesh(o.mesh)
    return spec, path.read_bytes()


def is_mesh_object(s: Scenario) -> bool:
    """Whether the scenario's object is a mesh (kind mesh or doll) rather than the ellipsoids."""
    return s.end_effector.object.kind != "ellipsoids"


def _cache_file(s: Scenario) -> Path:
    spec, data = _source(s)
    key = hashlib.sha256(json.dumps(spec, sort_keys=True).encode() + data).hexdigest()[:20]
    return cache_dir() / f"{s.end_effector.object.kind}-{key}.obj"


# A mesh file larger than this takes tens of seconds to smooth the first time (a 48 MB STL of
# 960 000 triangles: 52 s; a 1 MB one: 3 s), which the user is told of before the wait.
SLOW_SOURCE_BYTES = 10 << 20


def first_smoothing_note(s: Scenario) -> str:
    """One line for a large mesh file not yet in the cache ("" otherwise): its first smoothing
    takes a while, and later runs read the cache."""
    if s.end_effector.object.kind != "mesh":
        return ""
    try:
        path = resolve_mesh(s.end_effector.object.mesh)
        if path.stat().st_size <= SLOW_SOURCE_BYTES or _cache_file(s).is_file():
            return ""
    except (MeshSourceError, OSError):
        return ""  # the checks say what is wrong with it
    return (
        f"smoothing {path.name} ({path.stat().st_size >> 20} MB) for the first time, about a second a MB; "
        f"later runs read it from {cache_dir()}"
    )


def object_obj_path(s: Scenario) -> Path:
    """The cache OBJ of the scenario's smoothed object mesh, in O, with vertex normals: written
    once per content hash (atomically, so parallel runs can share the cache)."""
    out = _cache_file(s)
    if out.is_file():
        return out
    o, e = s.end_effector.object, s.end_effector
    if o.kind == "doll":
        raw = doll_mesh(e.body_semi_axes, e.head_semi_axes, e.head_center_z)
    else:
        raw = load_raw_mesh(resolve_mesh(o.mesh))
    raw.apply_transform(pose_matrix(o.scale, o.xyz, o.rpy_deg))
    # The doll's vertices are on its smooth implicit surface already: smoothing would only move them off it.
    mesh = raw if o.kind == "doll" else smooth_mesh(raw, o.max_edge_m, o.smoothing_iterations)
    text = mesh.export(file_type="obj", include_normals=True, include_texture=False, digits=8)
    fd, tmp = tempfile.mkstemp(dir=out.parent, suffix=".obj.tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, out)
    return out


@functools.lru_cache(maxsize=8)
def _load_cached(path: str) -> trimesh.Trimesh:
    import trimesh
    from trimesh.exchange.obj import load_obj

    with open(path) as f:
        (g,) = load_obj(f)["geometry"].values()
    # The file's vertex normals (the renderer shades with them) are the ground truth's normals
    # too; trimesh.load would recompute them from the faces.
    return trimesh.Trimesh(g["vertices"], g["faces"], vertex_normals=g["vertex_normals"], process=False)


def object_mesh(s: Scenario) -> trimesh.Trimesh:
    """The scenario's smoothed object mesh in O (the cache OBJ's triangles), shared in-process."""
    return _load_cached(str(object_obj_path(s)))


def drake_shape(s: Scenario) -> Mesh:
    """The Drake Mesh shape of the smoothed object (its vertices already in O, scale 1)."""
    from pydrake.geometry import Mesh

    return Mesh(str(object_obj_path(s)), 1.0)


def bounding_box(s: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half-extents) in O of the smoothed mesh's axis-aligned bounding box."""
    lo, hi = object_mesh(s).bounds
    return (lo + hi) / 2, (hi - lo) / 2


def contains(s: Scenario, points_O: np.ndarray) -> np.ndarray:
    """Whether each point (n x 3, in O) is inside the closed object mesh."""
    return np.asarray(object_mesh(s).contains(np.atleast_2d(np.asarray(points_O, float))), bool)


def depth_span(
    s: Scenario, R_WO: np.ndarray, p_WO: np.ndarray, eye: np.ndarray, z_W: np.ndarray
) -> tuple[float, float]:
    """Nearest and farthest depth along the optical axis z_W of the mesh's vertices at pose
    (R_WO, p_WO), from the camera at eye."""
    d = (object_mesh(s).vertices @ R_WO.T + p_WO - eye) @ z_W
    return float(d.min()), float(d.max())


def segments_blocked(s: Scenario, origin_O: np.ndarray, targets_O: np.ndarray, pad: float) -> np.ndarray:
    """Whether the mesh stands between origin (in O) and each target (n x 3, in O), or comes
    within `pad` of the line of sight (rays to the target and to eight points `pad` off it):
    lights partly hidden count as hidden, as for the ellipsoids."""
    mesh = object_mesh(s)
    targets_O = np.atleast_2d(np.asarray(targets_O, float))
    out = np.zeros(len(targets_O), bool)
    for i, t in enumerate(targets_O):
        d = t - origin_O
        dist = np.linalg.norm(d)
        d = d / dist
        u = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(d, u)
        ends = [t] + [t + pad * (np.cos(a) * u + np.sin(a) * v) for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)]
        dirs = np.array([(e - origin_O) / np.linalg.norm(e - origin_O) for e in ends])
        locs, rays, _ = mesh.ray.intersects_location(np.tile(origin_O, (len(dirs), 1)), dirs, multiple_hits=False)
        if len(rays):
            reach = np.linalg.norm(locs - origin_O, axis=1)
            out[i] = bool(np.any(reach < dist - pad))
    return out


def spatial_inertia(s: Scenario) -> SpatialInertia:
    """The arm's load for a mesh object: a solid ellipsoid of mass_kg with the bounding box's
    half-extents, at the box's centre (the dynamics need no more than the right size)."""
    from pydrake.multibody.tree import SpatialInertia, UnitInertia

    centre, half = bounding_box(s)
    G = UnitInertia.SolidEllipsoid(*half).ShiftFromCenterOfMass(-centre)
    return SpatialInertia(s.end_effector.mass_kg, centre, G)
