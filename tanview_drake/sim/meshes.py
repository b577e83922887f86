"""Tessellated unit spheres for the camera's view of the object's ellipsoids. The renderer
tessellates its Ellipsoid primitive coarsely, and the facets of that polygonal silhouette bent the
measured contour tangents by up to ~0.9° at 640×480. A facet of angle Δ on an ellipsoid whose
largest semi-axis images to R px leaves a chord at most R Δ²/8 px inside the true silhouette
(its sagitta); the facets are made that fine and no finer, for the ellipsoid's size in the image
(`facet_count`), because every triangle costs the software rasteriser (0.1–0.3 µs each)
while a silhouette already finer than the pixel grid changes no pixel that matters. The 30 Hz
camera, whose frames only the light tracker reads, sees the ellipsoids coarser
(`tracker_sagitta_px`); Step 3's camera at `MAX_SAGITTA_PX` (sim/station.py, `make_station`)."""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import brentq

if TYPE_CHECKING:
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
# What the object's silhouette in the 30 Hz camera's frames may add to the bias of a cut light's
# centre, as a fraction of the bias the LightTracker accepts from the cut itself (its
# `max_bias_px`, beyond which it flags the light): `tracker_sagitta_px`.
TRACKER_BIAS_FRACTION = 0.1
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


def cut_bias_px(radius_px: float, depth_px: float) -> float:
    """How far a straight edge that hides a segment `depth_px` deep of a disc `radius_px` across
    moves the centroid of what is left: the segment's area A and half-chord a give it as
    (2/3) a³ / (π r² - A)."""
    r, h = float(radius_px), float(depth_px)
    a2 = max(2.0 * r * h - h * h, 0.0)
    area = r * r * math.acos(1.0 - h / r) - (r - h) * math.sqrt(a2)
    return (2.0 / 3.0) * a2**1.5 / (math.pi * r * r - area)


def tracker_sagitta_px(light_radius_px: float, max_bias_px: float, fraction: float = TRACKER_BIAS_FRACTION) -> float:
    """The coarsest facets (their sagitta, px) the 30 Hz camera may see the object with. Its
    chords lie inside the true silhouette, so a coarse polygon hides no more of a light than the
    ellipsoid does: of a light the silhouette cuts, a sliver up to the sagitta deep shows besides.
    The light the tracker still reports whole is cut at most as deep as biases its centre by
    `max_bias_px` (`cut_bias_px`); there the centre moves by d(bias)/d(depth) per pixel of depth.
    The sagitta is the depth that moves it by `fraction` of `max_bias_px`."""
    r = float(light_radius_px)
    depth = brentq(lambda h: cut_bias_px(r, h) - max_bias_px, 1e-9, r)
    dh = 1e-4 * max(depth, 1e-3)
    per_px = (cut_bias_px(r, depth + dh) - cut_bias_px(r, depth - dh)) / (2.0 * dh)
    return fraction * max_bias_px / per_px


def _d2(a: list[float], b: list[float]) -> float:
    return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2


@functools.lru_cache(maxsize=8)
def unit_sphere_obj(n_theta: int = 240) -> str:
    """OBJ text of a sphere of radius 1 with per-vertex normals: n_theta / 2 bands of latitude,
    and on each circle of latitude as many vertices as keep its edges within 2π / n_theta (a UV
    sphere's circles near the poles carry n_theta vertices on a shorter circumference, a third of
    its triangles, and make its silhouette no finer than its edges at the equator)."""
    n_phi = n_theta // 2
    ph = np.pi * np.arange(1, n_phi) / n_phi
    counts = np.maximum(3, np.ceil(n_theta * np.sin(ph) - 1e-9).astype(int))
    starts = 1 + np.concatenate([[0], np.cumsum(counts)[:-1]])  # index of each circle's first vertex
    rings = [
        np.column_stack([np.sin(p) * np.cos(th), np.sin(p) * np.sin(th), np.full(m, np.cos(p))])
        for p, m in zip(ph, counts, strict=True)
        for th in [2.0 * np.pi * np.arange(m) / m]
    ]
    V = np.vstack([[0.0, 0.0, 1.0], *rings, [0.0, 0.0, -1.0]])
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


@functools.lru_cache(maxsize=8)
def _unit_sphere_mesh(n_theta: int) -> InMemoryMesh:
    """The unit sphere as an in-memory mesh, made once per process and size: a MemoryFile hashes
    its OBJ text when it is made (0.1 s for 57 000 triangles); a Mesh copies it."""
    from pydrake.common import MemoryFile
    from pydrake.geometry import InMemoryMesh

    return InMemoryMesh(mesh_file=MemoryFile(unit_sphere_obj(n_theta), ".obj", f"unit_sphere_{n_theta}.obj"))


def ellipsoid_mesh(semi_axes: ArrayLike, radius_px: float, max_sagitta_px: float = MAX_SAGITTA_PX) -> Mesh:
    """A Drake Mesh shape: the unit sphere, with facets for an ellipsoid whose largest semi-axis
    spans `radius_px` in the image (`facet_count`), scaled to `semi_axes`."""
    from pydrake.geometry import Mesh

    return Mesh(_unit_sphere_mesh(facet_count(radius_px, max_sagitta_px)), np.asarray(semi_axes, float))
