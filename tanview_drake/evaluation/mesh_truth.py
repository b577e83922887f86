"""Ground truth on a mesh object (evaluation only): the rim point seen at a contour pixel, its
surface normal, the principal curvatures at p, and the silhouette itself around p (ray-cast: what
Step 3's conic is fitted to, for the curvature prediction at the measured scale), from the same
smoothed triangles the camera renders (`sim/objects.py`). `ground_truth` uses it for kind mesh and doll; the
tangent-plane error and the rim angle then follow from (p, n) as for the ellipsoids.

The surface is the piecewise-linear mesh with smooth vertex normals interpolated barycentrically
(Phong normals), the same normals the renderer shades with. Its rim (the contour generator, paper
§2) is where that normal field is perpendicular to the line of sight: on each edge the quadratic
n(t)·(x(t) − c) = 0 is solved exactly, so the rim is a polyline with one segment per crossed
triangle, and the normal on it is exactly perpendicular to the line of sight.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import trimesh
    from numpy.typing import ArrayLike


# A line of sight that grazes the rim runs along the facets beside it; hits this many mean edge
# lengths around the rim point are that surface itself, not an occluder.
GRAZE_EDGES = 5.0
# Rim candidates, nearest the line of sight first, are tested for occlusion this many at a time.
CANDIDATE_BATCH = 64


def interpolated_normals(mesh: trimesh.Trimesh, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(closest points on the mesh, unit normals there): the vertex normals interpolated
    barycentrically in the triangle nearest each point (n x 3)."""
    import trimesh

    P = np.atleast_2d(np.asarray(points, float))
    closest, _, tri = trimesh.proximity.closest_point(mesh, P)
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[tri], closest)
    N = np.einsum("ij,ijk->ik", bary, mesh.vertex_normals[mesh.faces[tri]])
    return closest, N / np.linalg.norm(N, axis=1, keepdims=True)


# ----------------------------------------------------------------------------------------------
# The surface normal at p, independent of how the surface was cut into triangles
# ----------------------------------------------------------------------------------------------
# Each corner's jet is fitted to its vertex rings up to this one: the first ring and the second,
# a neighbourhood that follows the triangles' own size in each direction (long thin triangles along
# a cylinder, a pole's fan of slivers) where a ball wide enough for the longest edge wraps round
# the short way.
JET_RINGS = 2
# A height function is fitted to at least this many vertices (a quadric has 6 coefficients, a
# cubic 10: twice as many points as unknowns keeps the fit determined on an irregular ring).
JET_MIN_VERTICES = 12
JET_CUBIC_VERTICES = 20
# A smooth surface's jet misses the vertices it is fitted to by terms of higher order in their
# distance, a crease by a fixed fraction of it, about 1.3e-3 a degree of the crease's angle (a jet
# cannot bend as sharply). Over the first ring's median distance from the corner, the RMS miss is
# at most 5e-3 on spheres from a 320-triangle icosphere (facets of 14 deg) to a 960 000-triangle UV
# sphere and 0.2 or more at a box's edges and corners (tests/test_mesh_truth_normal.py); on the
# smoothed pybullet bunny and duck it is 5e-3 and 3e-3 at the median point, 3e-2 at the 99th
# percentile. Above this fraction the rings are not one smooth sheet: a crease of 15 deg or more.
JET_CREASE_RESIDUAL = 2e-2


class UndefinedNormal(ValueError):
    """The mesh has no tangent plane at p: it is open near p (a hole, a sheet's edge) or p is on a
    crease or a corner. The message says which, in one line."""


def surface_normal(mesh: trimesh.Trimesh, p: ArrayLike, n0: ArrayLike | None = None) -> np.ndarray:
    """The unit outward normal at the mesh's point p of the surface its vertices lie on (T_p(S) of
    Theorem 1 on a mesh object): at each corner of p's triangle the normal of a weighted
    least-squares osculating jet (a quadric, or a cubic where the vertices determine one; Cazals
    and Pouget 2005) fitted to the positions of its `JET_RINGS` rings of vertices, interpolated
    barycentrically to p as the renderer's normals are.

    A corner's jet is centred on it, so its neighbours surround it and the fit's odd-order errors
    cancel; it reads vertex positions only, where vertex normals weighted by face area or by
    corner angle (Thuermer and Wuethrich 1998, trimesh's) follow how the triangles cut the surface
    around an irregular vertex. `n0` orients the result (default: the mesh's vertex normals).

    Raises UndefinedNormal where there is no tangent plane: a boundary edge in the rings (a hole,
    e.g. the caps trimesh.creation.uv_sphere drops at fine counts) or rings a jet cannot follow
    (JET_CREASE_RESIDUAL: a crease, a corner)."""
    import trimesh

    p = np.asarray(p, float).reshape(3)
    closest, _, tri = trimesh.proximity.closest_point(mesh, p[None])
    tri = int(tri[0])
    V, F = np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
    corners = F[tri]
    bary = trimesh.triangles.points_to_barycentric(mesh.triangles[[tri]], closest)[0]
    orient = np.asarray(mesh.vertex_normals, float)[corners]
    normals = []
    for c, n in zip(corners, orient, strict=True):
        ids, faces, rings = np.array([c]), np.zeros(0, int), []
        for _ in range(JET_RINGS):
            faces = np.flatnonzero(np.isin(F, ids).any(axis=1))
            ids = np.unique(F[faces])
            rings.append(ids)
        _check_closed(mesh, faces, p)
        L = V[ids] - V[c]
        if len(L) < JET_MIN_VERTICES:
            raise UndefinedNormal(f"too few vertices ({len(L)}) around p for a tangent plane")
        # the first ring's size: it carries the fit, the second keeps it determined
        first = np.linalg.norm(V[rings[0]] - V[c], axis=1)
        scale = float(np.median(first[first > 0]))
        for _ in range(2):  # the second fit in the frame of the first one's normal
            n, residual = _jet_normal(L, n, scale)
        if residual > JET_CREASE_RESIDUAL * scale:
            raise UndefinedNormal(
                f"the surface is not smooth at p: a jet over {scale * 1e3:.2g} mm around it misses it by "
                f"{residual / scale:.1e} of that (a crease or a corner)"
            )
        normals.append(n)
    n = bary @ np.array(normals)
    n /= np.linalg.norm(n)
    if n0 is not None and n @ np.asarray(n0, float) < 0:
        n = -n
    return n


def _check_closed(mesh: trimesh.Trimesh, faces: np.ndarray, p: np.ndarray) -> None:
    """Raise UndefinedNormal when an edge of these faces is a boundary edge of the mesh."""
    open_edges = _boundary_edges(mesh)
    if not len(open_edges):
        return
    F = np.asarray(mesh.faces)[faces]
    edges = np.sort(np.column_stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]).reshape(-1, 2), axis=1)
    pairs = np.ascontiguousarray(edges).view([("", edges.dtype)] * 2).ravel()
    opens = np.ascontiguousarray(open_edges).view([("", open_edges.dtype)] * 2).ravel()
    hit = np.isin(pairs, opens)
    if hit.any():
        mid = np.asarray(mesh.vertices, float)[edges[hit]].mean(axis=1)
        nearest = float(np.min(np.linalg.norm(mid - p, axis=1)))
        raise UndefinedNormal(
            f"the mesh is open {nearest * 1e3:.2g} mm from p (a hole or a sheet's edge within "
            f"{JET_RINGS} rings of vertices): no tangent plane there"
        )


def _jet_normal(L: np.ndarray, n: np.ndarray, radius: float) -> tuple[np.ndarray, float]:
    """(normal at the origin, weighted RMS residual) of the height function z(x, y) over the
    plane normal to n fitted to the points L (the corner at the origin), Gaussian weights of sigma
    `radius`."""
    e1, e2 = _tangent_frame(n)
    x, y, z = L @ e1, L @ e2, L @ n
    w = np.exp(-0.5 * (np.hypot(x, y) / radius) ** 2)
    c, fitted = _height_fit(x, y, z, np.sqrt(w), cubic=len(L) >= JET_CUBIC_VERTICES)
    residual = float(np.sqrt(np.sum(w * (fitted - z) ** 2) / np.sum(w)))
    m = n - c[1] * e1 - c[2] * e2  # the graph's normal (-h_x, -h_y, 1) at the origin
    return m / np.linalg.norm(m), residual


def _tangent_frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing the unit normal n to a right-handed orthonormal frame."""
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def _height_fit(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, row_weights: np.ndarray, cubic: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of the height function z = c0 + c1 x + c2 y + c3 x^2 + c4 xy + c5 y^2 (+ the
    four cubic terms), each row scaled by `row_weights`: (coefficients, fitted heights)."""
    cols = [np.ones_like(x), x, y, x * x, x * y, y * y]
    if cubic:
        cols += [x**3, x * x * y, x * y * y, y**3]
    M = np.column_stack(cols)
    c = np.linalg.lstsq(M * row_weights[:, None], z * row_weights, rcond=None)[0]
    return c, M @ c


def _boundary_edges(mesh: trimesh.Trimesh) -> np.ndarray:
    """(k, 2) sorted vertex pairs of the edges only one face uses (none on a closed mesh)."""
    count = np.bincount(np.asarray(mesh.faces_unique_edges).ravel(), minlength=len(mesh.edges_unique))
    return np.sort(np.asarray(mesh.edges_unique)[count == 1], axis=1)


def rim_segments(mesh: trimesh.Trimesh, eye: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rim seen from `eye` (all in the mesh's frame) as segments: (S, 2, 3) end points and
    (S, 2, 3) unit normals there, one segment per triangle the rim crosses."""
    V, N = np.asarray(mesh.vertices, float), np.asarray(mesh.vertex_normals, float)
    E = mesh.edges_unique
    A, B = V[E[:, 0]] - eye, V[E[:, 1]] - eye
    Na, Nb = N[E[:, 0]], N[E[:, 1]]
    g0, g2 = np.sum(Na * A, 1), np.sum(Nb * B, 1)
    g1 = np.sum(Na * B, 1) + np.sum(Nb * A, 1)
    crossed = g0 * g2 < 0
    # g(t) = g0 (1-t)^2 + g1 t (1-t) + g2 t^2, with x(t) and n(t) both linear along the edge.
    a2, a1, a0 = g0 - g1 + g2, g1 - 2 * g0, g0
    t = np.where(crossed, g0 / np.where(crossed, g0 - g2, 1.0), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        disc = np.sqrt(np.maximum(a1 * a1 - 4 * a2 * a0, 0.0))
        for r in ((-a1 - disc) / (2 * a2), (-a1 + disc) / (2 * a2)):
            ok = crossed & (np.abs(a2) > 1e-15) & (r >= 0) & (r <= 1)
            t = np.where(ok, r, t)
    X = V[E[:, 0]] + t[:, None] * (V[E[:, 1]] - V[E[:, 0]])
    Nx = Na + t[:, None] * (Nb - Na)
    fe = mesh.faces_unique_edges
    hit = crossed[fe]
    faces = np.flatnonzero(hit.sum(1) == 2)
    pair = fe[faces][hit[faces]].reshape(-1, 2)  # row-major: each row's two crossed edges
    Nx = Nx / np.linalg.norm(Nx, axis=1, keepdims=True)
    return X[pair], Nx[pair]


def _closest_on_segments(P0: np.ndarray, P1: np.ndarray, eye: np.ndarray, d: np.ndarray):
    """Per segment P0P1: the parameter s in [0, 1] of its point nearest the line eye + λ d (unit d)
    and the angle (rad) of that point off the line, seen from eye."""
    u = P1 - P0
    w = P0 - eye
    ud, wd = u @ d, w @ d
    uu, uw = np.sum(u * u, 1), np.sum(u * w, 1)
    # minimise |w + s u - ((w + s u)·d) d|^2 over s
    den = uu - ud * ud
    s = np.clip(np.where(den > 1e-20, -(uw - ud * wd) / np.where(den > 1e-20, den, 1.0), 0.0), 0.0, 1.0)
    X = P0 + s[:, None] * u
    R = X - eye
    along = R @ d
    off = np.linalg.norm(R - along[:, None] * d, axis=1)
    return s, np.arctan2(off, along)


def occluded(mesh: trimesh.Trimesh, eye: np.ndarray, X: np.ndarray, tol: float) -> np.ndarray:
    """Whether the mesh hides each point of X (n x 3) from eye; hits within `tol` of the point
    (the grazing surface itself) do not count."""
    X = np.atleast_2d(X)
    D = X - eye
    dist = np.linalg.norm(D, axis=1)
    locs, rays, _ = mesh.ray.intersects_location(np.tile(eye, (len(X), 1)), D / dist[:, None], multiple_hits=True)
    out = np.zeros(len(X), bool)
    if len(locs):
        reach = np.linalg.norm(locs - eye, axis=1)
        block = (reach < dist[rays] - tol) & (np.linalg.norm(locs - X[rays], axis=1) > tol)
        out[rays[block]] = True
    return out


def rim_point_on_ray(mesh: trimesh.Trimesh, eye: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(p, n): the visible rim point nearest the line of sight eye + λ d (mesh frame) and its
    interpolated unit normal, perpendicular to the line of sight to p. The rim point seen at a
    contour pixel (Step 3's p) is the one whose line of sight passes through that pixel."""
    d = np.asarray(d, float) / np.linalg.norm(d)
    eye = np.asarray(eye, float)
    seg, nrm = rim_segments(mesh, eye)
    if len(seg) == 0:
        raise ValueError("the mesh has no rim seen from this eye point")
    s, ang = _closest_on_segments(seg[:, 0], seg[:, 1], eye, d)
    tol = GRAZE_EDGES * float(mesh.edges_unique_length.mean())
    X = seg[:, 0] + s[:, None] * (seg[:, 1] - seg[:, 0])
    order = np.argsort(ang)
    k = order[0]  # all hidden (cannot happen on a closed mesh): the nearest by angle
    for start in range(0, len(order), CANDIDATE_BATCH):
        batch = order[start : start + CANDIDATE_BATCH]
        seen = ~occluded(mesh, eye, X[batch], tol)
        if seen.any():
            k = batch[int(np.argmax(seen))]
            break
    x = X[k]
    n = (1 - s[k]) * nrm[k, 0] + s[k] * nrm[k, 1]
    return x, n / np.linalg.norm(n)


def apex(mesh: trimesh.Trimesh, up: ArrayLike = (0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """(p, n) at the mesh's highest point along `up` (the doll's top of the head), the mesh
    counterpart of ground_truth.head_apex."""
    up = np.asarray(up, float)
    i = int(np.argmax(mesh.vertices @ up))
    p, n = interpolated_normals(mesh, mesh.vertices[i][None])
    return p[0], n[0]


# ----------------------------------------------------------------------------------------------
# Curvature at p: a local fit of a height function over the tangent plane
# ----------------------------------------------------------------------------------------------
def shape_operator(
    mesh: trimesh.Trimesh, p: np.ndarray, n: np.ndarray | None = None, radius: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(n, S): unit outward normal at p and the 3x3 shape operator (> 0 convex, as
    explore.ellipsoid_shape_operator) from a weighted least-squares fit of a cubic height
    function z(x, y) over the tangent plane to the vertices within `radius` of p (default 6 mean
    edge lengths, at least 4 mm). The cubic terms keep the fit's curvature at p unbiased where
    the curvature changes across the patch."""
    p = np.asarray(p, float)
    if n is None:
        _, nn = interpolated_normals(mesh, p[None])
        n = nn[0]
    n = np.asarray(n, float) / np.linalg.norm(n)
    if radius is None:
        radius = max(6.0 * float(mesh.edges_unique_length.mean()), 0.004)
    V, VN = np.asarray(mesh.vertices, float), np.asarray(mesh.vertex_normals, float)
    near = (np.linalg.norm(V - p, axis=1) < radius) & (VN @ n > 0.3)  # not the far side of a thin part
    if near.sum() < 12:
        raise ValueError(f"too few vertices ({int(near.sum())}) within {radius:g} m of p for a curvature fit")
    e1, e2 = _tangent_frame(n)
    L = V[near] - p
    x, y, z = L @ e1, L @ e2, L @ n
    c, _ = _height_fit(x, y, z, np.exp(-0.5 * (np.hypot(x, y) / (0.5 * radius)) ** 2), cubic=True)
    hx, hy = c[1], c[2]
    H = np.array([[2 * c[3], c[4]], [c[4], 2 * c[5]]])
    # Weingarten map of the graph z = h(x, y) at 0: I^-1 II, with II = -H / sqrt(1 + |grad h|^2)
    # for the normal along +z (convex: h curves away from n, H < 0).
    I1 = np.array([[1 + hx * hx, hx * hy], [hx * hy, 1 + hy * hy]])
    S2 = -np.linalg.solve(I1, H) / np.sqrt(1 + hx * hx + hy * hy)
    S2 = 0.5 * (S2 + S2.T)  # symmetric in the (nearly orthonormal, |grad h| ~ 0) tangent basis
    Bt = np.column_stack([e1, e2])
    return n, Bt @ S2 @ Bt.T


def principal_curvatures(
    mesh: trimesh.Trimesh, p: np.ndarray, n: np.ndarray | None = None, radius: float | None = None
) -> tuple[float, float, np.ndarray, np.ndarray]:
    """(k1, k2, d1, d2): principal curvatures (k1 >= k2, 1/m, > 0 convex) and directions at p,
    as explore.principal_curvatures gives them for an ellipsoid."""
    _, S = shape_operator(mesh, p, n, radius)
    w, V = np.linalg.eigh(S)
    order = np.argsort(-np.abs(w))[:2]
    (k1, d1), (k2, d2) = sorted(((w[i], V[:, i]) for i in order), key=lambda e: -e[0])
    return float(k1), float(k2), d1, d2


def apparent_curvature(
    mesh: trimesh.Trimesh, p: np.ndarray, eye: np.ndarray, n: np.ndarray | None = None, radius: float | None = None
) -> float:
    """Curvature (1/m, > 0 convex) of the apparent contour at the rim point p seen from eye:
    K / κ_n(line of sight) (Koenderink), as explore.apparent_curvature for an ellipsoid, for
    explore's curvature prediction."""
    nn, S = shape_operator(mesh, p, n, radius)
    w = np.linalg.eigvalsh(S)
    k = sorted(w, key=abs)[1:]  # the eigenvalue along n is 0
    v = np.asarray(p, float) - np.asarray(eye, float)
    v = v - nn * nn.dot(v)
    v /= np.linalg.norm(v)
    return float(k[0] * k[1] / (v @ S @ v))


# ----------------------------------------------------------------------------------------------
# The apparent contour itself near p, at the scale Step 3's conic sees it
# ----------------------------------------------------------------------------------------------
# Bisection steps locating the silhouette on each probe line: the bracket halves each step.
SILHOUETTE_BISECTIONS = 18


def apparent_contour_points(
    mesh: trimesh.Trimesh, p: np.ndarray, n: np.ndarray, eye: np.ndarray, half_width: float, step: float
) -> np.ndarray:
    """The mesh's own silhouette near the rim point p seen from eye, by ray casting: (k, 2)
    points (m) in the plane through p perpendicular to the line of sight, x along the contour
    tangent (n × line of sight), y along n (outward), for x in [-half_width, half_width].

    This is the central projection of the occluding contour onto that plane, i.e. the image
    curve of §2 at p's depth (multiply by f / Z for pixels), with no smoothness assumed: on a
    mesh the contour's curvature changes along the arc, so its fit over an arc differs from
    K / κ_n at p (`apparent_curvature`), which is its limit for a vanishing arc. Probe lines
    where the silhouette is not bracketed within ±half_width of p along n are dropped."""
    p, eye = np.asarray(p, float), np.asarray(eye, float)
    v = p - eye
    v /= np.linalg.norm(v)
    nn = np.asarray(n, float) - v * float(np.dot(n, v))
    nn /= np.linalg.norm(nn)
    t = np.cross(nn, v)
    xs = np.arange(-half_width, half_width + 0.5 * step, step)
    lo, hi = np.full(len(xs), -half_width), np.full(len(xs), half_width)

    def hits(y: np.ndarray) -> np.ndarray:
        X = p + xs[:, None] * t + y[:, None] * nn
        d = X - eye
        return mesh.ray.intersects_any(np.tile(eye, (len(xs), 1)), d / np.linalg.norm(d, axis=1, keepdims=True))

    ok = hits(lo) & ~hits(hi)
    for _ in range(SILHOUETTE_BISECTIONS):
        mid = 0.5 * (lo + hi)
        h = hits(mid)
        lo, hi = np.where(h, mid, lo), np.where(h, hi, mid)
    return np.column_stack([xs, 0.5 * (lo + hi)])[ok]
