"""A finely tessellated unit sphere for the camera's view of the object's ellipsoids. The renderer
tessellates its Ellipsoid primitive coarsely, and the facets of that polygonal silhouette bent the
measured contour tangents by up to ~0.9° at 640×480; facets of 1.5° bring that far below the
tracker's noise."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike
    from pydrake.geometry import InMemoryMesh, Mesh


@functools.lru_cache(maxsize=4)
def unit_sphere_obj(n_theta: int = 240, n_phi: int = 120) -> str:
    """OBJ text of a UV sphere of radius 1 with per-vertex normals."""
    th = np.linspace(0.0, 2.0 * np.pi, n_theta, endpoint=False)
    ph = np.linspace(0.0, np.pi, n_phi + 1)[1:-1]
    T, P = np.meshgrid(th, ph)
    V = np.column_stack([(np.sin(P) * np.cos(T)).ravel(), (np.sin(P) * np.sin(T)).ravel(), np.cos(P).ravel()])
    V = np.vstack([[0.0, 0.0, 1.0], V, [0.0, 0.0, -1.0]])
    top, bottom = 1, len(V)  # OBJ indices are 1-based
    ring = lambda i, j: 2 + i * n_theta + (j % n_theta)  # noqa: E731
    faces = []
    for j in range(n_theta):
        faces.append((top, ring(0, j), ring(0, j + 1)))
        faces.append((bottom, ring(n_phi - 2, j + 1), ring(n_phi - 2, j)))
    for i in range(n_phi - 2):
        for j in range(n_theta):
            a, b, c, d = ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1)
            faces += [(a, c, b), (b, c, d)]
    lines = ["v {:.7f} {:.7f} {:.7f}".format(*tuple(v)) for v in V]
    lines += ["vn {:.7f} {:.7f} {:.7f}".format(*tuple(v)) for v in V]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


@functools.lru_cache(maxsize=1)
def _unit_sphere_mesh() -> InMemoryMesh:
    """The unit sphere as an in-memory mesh, made once per process: a MemoryFile hashes its 4 MB
    of OBJ text when it is made (0.1 s, a tenth of a projected trial); a Mesh copies it."""
    from pydrake.common import MemoryFile
    from pydrake.geometry import InMemoryMesh

    return InMemoryMesh(mesh_file=MemoryFile(unit_sphere_obj(), ".obj", "unit_sphere.obj"))


def ellipsoid_mesh(semi_axes: ArrayLike) -> Mesh:
    """A Drake Mesh shape: the fine unit sphere scaled to the ellipsoid's semi-axes."""
    from pydrake.geometry import Mesh

    return Mesh(_unit_sphere_mesh(), np.asarray(semi_axes, float))
