"""Tessellated unit spheres for the camera's view of the object's ellipsoids. The renderer
tessellates its Ellipsoid primitive coarsely, and the facets of that polygonal silhouette bent the
measured contour tangents by up to ~0.9° at 640×480. A facet of angle Δ on an ellipsoid whose
largest semi-axis images to R px leaves a chord at most R Δ²/8 px inside the true silhouette
(its sagitta); the facets are made that fine and no finer, for the ellipsoid's size in the image
(`facet_count`), because every triangle costs the software rasteriser (0.1–0.3 µs each)
while a silhouette already finer than the pixel grid changes no pixel that matters."""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

import numpy as np
from scipy import integrate, ndimage

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike
    from pydrake.geometry import InMemoryMesh, Mesh

# Largest sagitta of a facet's chord, px: the bound that flips no more silhouette pixels (against a
# 720-facet reference, over 9 poses) than the former 240-facet UV sphere did at either 640×480
# (2.2 vs 2.3 a frame) or 1280×960 (4.4 vs 8.0); 0.008 px flipped 3.3 at 640×480 (README, "Trial cost").
MAX_SAGITTA_PX = 0.005
# The same bound for a light's sphere, px. The renderers' own sphere has 50 bands of longitude
# and 50 of latitude whatever its size: ~4 900 triangles for a light 10.7 px in radius at 640×480
# (default scenario), each ~0.1 px² and each costing the rasteriser about as much as a large one.
# As the equal-edge sphere, 0.01 px (74 facets a turn, 3 524 triangles) moves the tracked
# centroids and flips pixels against a 325-facet reference no more than that sphere did (VTK:
# 0.0051 vs 0.0054 px median, 24.8 vs 23.1 pixels a frame; GL: 0.0012 vs 0.0020 px, 16.1 vs
# 16.6; 12 poses); 0.02 px (1 744 triangles) flipped 2.6-3.5x as many (README, "Trial cost").
LIGHT_MAX_SAGITTA_PX = 0.01
# Bounds of a turn's facet count: a polygon below 24 is no ellipsoid; above 720 (0.5°) a frame
# would rasterise over a million triangles.
MIN_FACETS, MAX_FACETS = 24, 720


def facet_count(radius_px: float, max_sagitta_px: float = MAX_SAGITTA_PX) -> int:
    """Facets a full turn (even) so that a facet's sagitta R Δ²/8 stays within `max_sagitta_px`
    on an ellipsoid whose largest semi-axis spans `radius_px` in the image."""
    if not radius_px > 0:
        return MIN_FACETS
    n = math.ceil(2.0 * math.pi / math.sqrt(8.0 * max_sagitta_px / radius_px))
    return int(min(MAX_FACETS, max(MIN_FACETS, n + n % 2)))


def _d2(a: list[float], b: list[float]) -> float:
    return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2


def relative_support(u: np.ndarray, semi_axes: Sequence[float]) -> np.ndarray:
    """h(u) / max(semi_axes) at unit directions u (n×3): h is the distance from the centre to the
    tangent plane of the ellipsoid at the image A u of u (A = diag(semi_axes)). A chord of the
    unit sphere whose sagitta is s maps to one whose gap to the ellipsoid, along its normal, is
    s h(u): where h is smaller than the largest semi-axis the facets may be coarser."""
    axes = np.asarray(semi_axes, float)
    return 1.0 / np.linalg.norm(np.atleast_2d(u) / axes, axis=1) / axes.max()


def _ring_latitudes(n_theta: int, c: float, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Latitudes of the circles (about the axis of semi-axis c, the longest; r the larger of the
    other two) and each circle's largest relative support, so that every band and every circle's
    edge spans at most 2π / n_theta / sqrt(w): the sagitta bound where the support is w of the
    largest. w is taken as its largest within one facet of each latitude (a band never spans
    more), and the bands are spaced evenly in ∫ sqrt(w) dφ."""
    w = lambda ph: 1.0 / np.sqrt((np.sin(ph) / r) ** 2 + (np.cos(ph) / c) ** 2) / max(c, r)  # noqa: E731
    step = 2.0 * np.pi / n_theta
    grid = np.linspace(0.0, np.pi, 8193)
    half = int(np.ceil(step / (grid[1] - grid[0])))
    s = np.sqrt(ndimage.maximum_filter1d(w(grid), 2 * half + 1, mode="nearest"))
    bands = integrate.cumulative_trapezoid(s, grid, initial=0.0) / step
    n_bands = max(2, int(np.ceil(bands[-1] - 1e-9)))
    ph = np.interp(np.arange(1, n_bands) * bands[-1] / n_bands, bands, grid)
    return ph, np.interp(ph, grid, s**2)


@functools.lru_cache(maxsize=16)
def unit_sphere_obj(n_theta: int = 240, semi_axes: tuple[float, float, float] | None = None) -> str:
    """OBJ text of a sphere of radius 1 with per-vertex normals: n_theta / 2 bands of latitude,
    and on each circle of latitude as many vertices as keep its edges within 2π / n_theta (a UV
    sphere's circles near the poles carry n_theta vertices on a shorter circumference, a third of
    its triangles, and make its silhouette no finer than its edges at the equator).

    With `semi_axes` (an ellipsoid's, which the sphere is to be scaled to), the facets keep the
    sagitta bound of the largest semi-axis everywhere, not finer: the circles go about the longest
    axis, and bands and edges are longer by 1 / sqrt(w) where the relative support w
    (`relative_support`) is below 1. An ellipsoid twice as long as wide takes about a third fewer
    triangles; a sphere's mesh is unchanged."""
    axes = None if semi_axes is None or max(semi_axes) == min(semi_axes) else np.asarray(semi_axes, float)
    if axes is None:
        n_phi = n_theta // 2
        ph = np.pi * np.arange(1, n_phi) / n_phi
        counts = np.maximum(3, np.ceil(n_theta * np.sin(ph) - 1e-9).astype(int))
    else:
        k = int(np.argmax(axes))
        others = np.delete(axes, k)
        ph, w = _ring_latitudes(n_theta, axes[k], others.max())
        counts = np.maximum(3, np.ceil(n_theta * np.sin(ph) * np.sqrt(w) - 1e-9).astype(int))
    starts = 1 + np.concatenate([[0], np.cumsum(counts)[:-1]])  # index of each circle's first vertex
    rings = [
        np.column_stack([np.sin(p) * np.cos(th), np.sin(p) * np.sin(th), np.full(m, np.cos(p))])
        for p, m in zip(ph, counts, strict=True)
        for th in [2.0 * np.pi * np.arange(m) / m]
    ]
    V = np.vstack([[0.0, 0.0, 1.0], *rings, [0.0, 0.0, -1.0]])
    if axes is not None:  # the circles' axis (z above) onto the longest semi-axis k
        V = V[:, {0: [2, 0, 1], 1: [0, 2, 1], 2: [0, 1, 2]}[k]]
    bottom = len(V) - 1
    P = V.tolist()  # plain floats: the zip below runs once a vertex, cheaper than numpy on 3-vectors
    faces = [(0, starts[0] + j, starts[0] + (j + 1) % counts[0]) for j in range(counts[0])]
    faces += [(bottom, starts[-1] + (j + 1) % counts[-1], starts[-1] + j) for j in range(counts[-1])]
    for sa, ma, sb, mb in zip(starts[:-1], counts[:-1], starts[1:], counts[1:], strict=True):
        # Zip two circles together: each triangle advances along the circle whose next vertex
        # makes the shorter new edge (the shortest diagonals, the flattest facets).
        i = j = 0
        while i < ma or j < mb:
            shorter_a = _d2(P[sa + (i + 1) % ma], P[sb + j % mb]) <= _d2(P[sb + (j + 1) % mb], P[sa + i % ma])
            if j >= mb or (i < ma and shorter_a):
                faces.append((sa + i % ma, sb + j % mb, sa + (i + 1) % ma))
                i += 1
            else:
                faces.append((sa + i % ma, sb + j % mb, sb + (j + 1) % mb))
                j += 1
    F = np.asarray(faces)
    # Outward winding: flip the faces whose normal points into the sphere.
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    inward = np.einsum("ij,ij->i", n, V[F].sum(axis=1)) < 0
    F[inward] = F[inward][:, ::-1]
    F += 1  # OBJ indices are 1-based
    # One %-format over the whole array: a third of the time of formatting line by line.
    xyz = tuple(V.ravel().tolist())
    abc = tuple(np.repeat(F, 2, axis=1).ravel().tolist())
    return (
        ("v %.7f %.7f %.7f\n" * len(V)) % xyz
        + ("vn %.7f %.7f %.7f\n" * len(V)) % xyz
        + ("f %d//%d %d//%d %d//%d\n" * len(F)) % abc
    )


@functools.lru_cache(maxsize=16)
def _unit_sphere_mesh(n_theta: int, semi_axes: tuple[float, float, float] | None = None) -> InMemoryMesh:
    """The unit sphere as an in-memory mesh, made once per process and size: a MemoryFile hashes
    its OBJ text when it is made (0.1 s for 57 000 triangles); a Mesh copies it."""
    from pydrake.common import MemoryFile
    from pydrake.geometry import InMemoryMesh

    name = f"unit_sphere_{n_theta}" + ("" if semi_axes is None else "_" + "_".join(f"{a:.6g}" for a in semi_axes))
    return InMemoryMesh(mesh_file=MemoryFile(unit_sphere_obj(n_theta, semi_axes), ".obj", name + ".obj"))


def ellipsoid_mesh(semi_axes: ArrayLike, radius_px: float, max_sagitta_px: float = MAX_SAGITTA_PX) -> Mesh:
    """A Drake Mesh shape: the unit sphere, with facets for an ellipsoid whose largest semi-axis
    spans `radius_px` in the image (`facet_count`), scaled to `semi_axes`."""
    from pydrake.geometry import Mesh

    axes = np.asarray(semi_axes, float)
    shape = tuple(float(a) for a in np.round(axes / axes.max(), 9))  # the proportions only: a cache key
    return Mesh(_unit_sphere_mesh(facet_count(radius_px, max_sagitta_px), shape), axes)
