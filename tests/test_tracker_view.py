"""The 30 Hz camera's level of detail (sim/station.py `make_station(tracker_view=True)`): Step 3's
`contour_image` is the image a station without it renders, bit for bit; the tracker's
`color_image` sees the object's ellipsoids coarser, inscribed (hiding no more than the fine
ones), with the lights where they were; the sagitta bound follows from the light's image size and
the tracker's cut bias (sim/meshes.py); the re-orientation diagram wires Step 3 to the fine camera
through the same noise, and a projected-camera diagram builds one renderer."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from tanview_drake.sim import meshes
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import (
    has_tracker_view,
    make_station,
    set_initial_joints,
    tracker_sagitta_px,
)
from tanview_drake.vision import detection
from tanview_drake.vision.tracking import TrackParams

SMALL = "camera: {width: 320, height: 240}"


def _images(station, q: np.ndarray, ports=("color_image", "contour_image")) -> list[np.ndarray]:
    ctx = station.CreateDefaultContext()
    set_initial_joints(station, ctx, q)
    station.GetInputPort("joint_desired_state").FixValue(ctx, np.r_[q, np.zeros(6)])
    return [np.array(station.GetOutputPort(p).Eval(ctx).data, copy=True) for p in ports]


@pytest.fixture(scope="module")
def views():
    s = load_scenario(data=SMALL)
    lod, _ = make_station(s, tracker_view=True)
    one, _ = make_station(s)
    q = s.initial_q().copy()
    q[3:6] += np.deg2rad([4.0, -7.0, 9.0])
    tracked, contour = _images(lod, q)
    (plain,) = _images(one, q, ("color_image",))
    return s, tracked, contour, plain


def test_step3_sees_what_a_station_without_a_tracker_view_renders(views):
    _, tracked, contour, plain = views
    assert np.array_equal(contour, plain)
    assert not np.array_equal(tracked, contour)  # the tracker's frame is its own render


def test_the_coarse_object_is_inscribed_and_differs_only_at_its_silhouette(views):
    s, tracked, contour, _ = views
    lit = lambda im: im[:, :, :3].max(axis=2) > 8  # noqa: E731  (the background is black)
    # Inscribed: nothing is lit in the tracker's frame that is dark in Step 3's, beyond a
    # pixel's blend at the silhouette.
    outside = lit(tracked) & ~ndimage.binary_dilation(lit(contour), iterations=1)
    assert np.count_nonzero(outside) == 0
    # Pixels off by more than 8 grey levels lie at an edge of Step 3's image (within 2 px of a
    # step of more than 60 grey levels across 3 px: the silhouette against the background or the
    # arm), not inside the object's shading.
    grey = contour[:, :, :3].max(axis=2).astype(int)
    edge = ndimage.maximum_filter(grey, 3) - ndimage.minimum_filter(grey, 3) > 60
    diff = np.abs(tracked[:, :, :3].astype(int) - contour[:, :, :3].astype(int)).max(axis=2) > 8
    assert np.count_nonzero(diff) > 0
    assert np.count_nonzero(diff & ~ndimage.binary_dilation(edge, iterations=2)) == 0
    assert np.count_nonzero(edge) < 0.1 * edge.size  # an edge, not the whole image


def test_the_lights_are_where_they_were(views):
    s, tracked, contour, _ = views
    a, b = detection.detect_blobs(contour), detection.detect_blobs(tracked)
    assert len(a.centroids) == len(b.centroids) == len(s.end_effector.lights)
    d = np.hypot(*(a.centroids[:, None, :] - b.centroids[None, :, :]).transpose(2, 0, 1)).min(axis=1)
    # Within the bound the sagitta was chosen for: a tenth of the cut bias the tracker accepts.
    assert d.max() <= meshes.TRACKER_BIAS_FRACTION * TrackParams().max_bias_px


def test_cut_bias_is_the_centroid_shift_of_a_disc_less_a_segment():
    r, h = 6.0, 1.3
    x, y = np.meshgrid(np.linspace(-r, r, 3001), np.linspace(-r, r, 3001))
    left = (x**2 + y**2 <= r * r) & (y <= r - h)  # the disc less the segment above y = r - h
    assert abs(-y[left].mean() - meshes.cut_bias_px(r, h)) < 2e-3


@pytest.mark.parametrize("radius_px", [3.0, 10.0, 30.0])
def test_the_sagitta_moves_the_most_cut_whole_light_by_the_fraction_asked(radius_px: float):
    bias = TrackParams().max_bias_px
    s = meshes.tracker_sagitta_px(radius_px, bias)
    depth = next(h for h in np.linspace(1e-3, radius_px, 200001) if meshes.cut_bias_px(radius_px, h) >= bias)
    moved = meshes.cut_bias_px(radius_px, depth) - meshes.cut_bias_px(radius_px, depth - s)
    assert moved == pytest.approx(meshes.TRACKER_BIAS_FRACTION * bias, rel=0.05)
    # Coarser than Step 3's facets, so that the tracker's frames have fewer triangles.
    assert s > meshes.MAX_SAGITTA_PX


def test_a_zoom_out_or_a_larger_image_changes_the_bound_as_the_lights_image_does():
    s = load_scenario(data=SMALL)
    big = load_scenario(data="camera: {width: 1280, height: 960}")
    assert tracker_sagitta_px(big) > tracker_sagitta_px(s)  # larger lights: a cut moves them less
    out = load_scenario(data=SMALL + "\nfaults: {zoom: {t: 1.0, factor: 0.8, duration_s: 1.0}}")
    assert tracker_sagitta_px(out) < tracker_sagitta_px(s)


def test_a_mesh_object_and_a_projected_diagram_keep_one_renderer():
    import dataclasses

    from tanview_drake.sim.diagram import build_reorientation_diagram
    from tanview_drake.sim.light_projector import projector_source

    s = load_scenario(data=SMALL)
    assert has_tracker_view(s) and not has_tracker_view(s, tracker_view=False)
    e = s.end_effector
    mesh = dataclasses.replace(
        s, end_effector=dataclasses.replace(e, object=dataclasses.replace(e.object, kind="mesh"))
    )
    assert not has_tracker_view(mesh)  # the user's own mesh is the same mesh for every camera
    d = build_reorientation_diagram(s, light_source=projector_source(s, 0.05, 0))
    names = {system.get_name() for system in d.station.GetSystems()}
    assert "camera" in names and "contour_camera" not in names
    # Rendered: Step 3 reads the fine camera through its own noise pass, with the tracker's noise.
    d = build_reorientation_diagram(s)
    names = {system.get_name() for system in d.station.GetSystems()}
    assert {"camera", "contour_camera"} <= names
    noise = d.diagram.GetSubsystemByName("contour_image_noise")
    assert (noise.std, noise.seed) == (d.image_noise.std, d.image_noise.seed)


def test_facets_of_the_tracker_view_are_fewer(views):
    s = views[0]
    e = s.end_effector
    from tanview_drake.sim.station import image_radius_px

    r = image_radius_px(s, np.zeros(3), e.body_semi_axes)
    fine, coarse = meshes.facet_count(r), meshes.facet_count(r, tracker_sagitta_px(s))
    assert coarse < fine
    # The sagitta bound holds for the coarse count.
    assert r * (2 * math.pi / coarse) ** 2 / 8 <= tracker_sagitta_px(s) * 1.0001
