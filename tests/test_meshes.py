"""The tessellated spheres the camera sees the ellipsoids through (sim/meshes.py): a closed,
outward-facing surface whose edges are all within the facet angle asked for, and facets made
finer exactly as the ellipsoid grows in the image."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest

from tanview_drake.sim import meshes
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import image_radius_px

trimesh = pytest.importorskip("trimesh")


def _sphere(n: int) -> trimesh.Trimesh:
    return trimesh.load(io.StringIO(meshes.unit_sphere_obj(n)), file_type="obj", process=True)


@pytest.mark.parametrize("n", [24, 90, 136, 214])
def test_unit_sphere_is_closed_outward_and_its_edges_within_the_facet_angle(n: int) -> None:
    m = _sphere(n)
    assert m.is_watertight
    assert m.is_winding_consistent
    # Outward: positive volume, each face's normal along its centroid.
    assert 0.95 * 4 / 3 * math.pi < m.volume < 4 / 3 * math.pi
    assert np.all(np.einsum("ij,ij->i", m.face_normals, m.triangles_center) > 0)
    assert np.allclose(np.linalg.norm(m.vertices, axis=1), 1.0, atol=1e-6)
    # Every edge spans at most the facet angle 2π/n (the diagonals of a band a little more).
    a, b = m.vertices[m.edges_unique[:, 0]], m.vertices[m.edges_unique[:, 1]]
    angles = np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0))
    assert angles.max() <= math.sqrt(2.0) * 2.0 * math.pi / n * 1.01


def test_fewer_triangles_than_a_uv_sphere_of_the_same_facet_angle() -> None:
    n = 240
    uv = 2 * n * (n // 2 - 1)  # a UV sphere: n triangles a band at every latitude
    assert len(_sphere(n).faces) < 0.7 * uv


@pytest.mark.parametrize("radius_px", [5.0, 40.0, 80.0, 160.0, 400.0])
def test_facet_count_is_the_fewest_whose_sagitta_stays_within_the_bound(radius_px: float) -> None:
    n = meshes.facet_count(radius_px)
    sagitta = lambda k: radius_px * (2 * math.pi / k) ** 2 / 8  # noqa: E731
    assert n % 2 == 0 and meshes.MIN_FACETS <= n <= meshes.MAX_FACETS
    if meshes.MIN_FACETS < n < meshes.MAX_FACETS:
        assert sagitta(n) <= meshes.MAX_SAGITTA_PX < sagitta(n - 4)


def test_facets_follow_the_image_size_of_each_ellipsoid() -> None:
    """Twice the resolution (or a nearer camera) asks for finer facets; the head, smaller than the
    body, for coarser ones than the body's."""
    small, large = load_scenario(), load_scenario(data="camera: {width: 1280, height: 960}")
    e = small.end_effector
    body = lambda s: image_radius_px(s, np.zeros(3), s.end_effector.body_semi_axes)  # noqa: E731
    head = image_radius_px(small, np.array([0.0, 0.0, e.head_center_z]), e.head_semi_axes)
    assert body(large) == pytest.approx(2.0 * body(small))
    assert meshes.facet_count(body(large)) > meshes.facet_count(body(small)) > meshes.facet_count(head)
    near = load_scenario(data="camera: {distance_m: 2.0}")
    assert body(near) > body(small)


def test_lights_take_fewer_triangles_than_the_renderers_sphere_at_their_image_size() -> None:
    """Each light's sphere is as fine as its image size asks with the lights' own bound: at the
    default scenario fewer triangles than the renderers' 50-band sphere (~4 900), finer with the
    image, and its sagitta within the bound."""
    small, large = load_scenario(), load_scenario(data="camera: {width: 1280, height: 960}")
    r = lambda s, p: image_radius_px(s, np.asarray(p), [s.end_effector.light_radius] * 3)  # noqa: E731
    for p in small.end_effector.lights:
        n = meshes.facet_count(r(small, p), meshes.LIGHT_MAX_SAGITTA_PX)
        assert r(small, p) * (2 * math.pi / n) ** 2 / 8 <= meshes.LIGHT_MAX_SAGITTA_PX
        assert len(_sphere(n).faces) < 4000
        assert meshes.facet_count(r(large, p), meshes.LIGHT_MAX_SAGITTA_PX) > n
