"""Mesh ground truth on a faceted sphere (a researcher's trimesh icosphere): the rim point's
interpolated (Phong) normal is the sphere's own, to a small fraction of the facet angle, where
the facet's normal is off by about half of it. T_p(S) of a faceted mesh is taken as the smooth
surface the facets approximate (the renderer shades with the same normals), not the facet."""

from __future__ import annotations

import numpy as np
import pytest

from tanview_drake.evaluation import mesh_truth


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


@pytest.mark.parametrize("subdivisions", [3, 4, 5])
def test_rim_normal_of_an_icosphere_is_the_sphere_normal(subdivisions):
    import trimesh

    r = 0.1
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=r)
    facet_deg = float(np.degrees(mesh.edges_unique_length.mean() / r))
    eye = np.array([0.0, -3.0, 0.3])
    d0 = -eye / np.linalg.norm(eye)
    u = np.cross(d0, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(d0, u)
    smooth, facet = [], []
    for a in np.linspace(0.0, 2.0 * np.pi, 7)[:-1] + 0.3:
        # a line of sight grazing the sphere (the sphere's angular radius seen from eye)
        d = d0 + np.tan(np.arcsin(r / np.linalg.norm(eye))) * (np.cos(a) * u + np.sin(a) * v)
        p, n = mesh_truth.rim_point_on_ray(mesh, eye, d / np.linalg.norm(d))
        rim_deg = np.degrees(np.arcsin(abs(n @ (p - eye)) / np.linalg.norm(p - eye)))
        assert rim_deg < 0.01 * facet_deg  # on the rim of its normal field
        assert abs(np.linalg.norm(p) - r) < r * np.radians(facet_deg) ** 2 / 4  # within a facet's sagitta
        _, _, tri = trimesh.proximity.closest_point(mesh, p[None])
        smooth.append(_angle_deg(n, p))
        facet.append(_angle_deg(mesh.face_normals[tri[0]], p))
    assert max(smooth) < 0.04 * facet_deg  # the sphere's own normal
    # the facets' normals: off by a good part of the facet angle, not what T_p(S) of a sphere is
    assert max(facet) > 5.0 * max(smooth)
