"""Step 1's light centres on RenderEngineVtk's frames, the default renderer (issue 10): VTK always
runs an FXAA pass, so no rim is the point-sampled sphere `shaded_sphere_centres` fits and every
light's centre is the robust circle through its half-coverage outline (`edge_circle_centres`).
On rendered frames of the robustness family: that centre is nearer the true projection than the
coverage centroid, and a light the object cuts is flagged by the circle's shift or, where not,
reported from the arc that is its own."""

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import tanview_drake.sim.scenario as scenario_module
from tanview_drake.evaluation import ground_truth
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import make_station, set_initial_joints
from tanview_drake.vision.detection import Blobs, cut_flags, detect_blobs

FAMILY = Path(scenario_module.__file__).parent / "scenarios" / "robustness"
# Issue 10's target: no valid light farther than this from its true projection.
MAX_VALID_ERR_PX = 0.2


def vtk_frames(name: str, joint4_offsets_deg: np.ndarray) -> Iterator[tuple[Blobs, np.ndarray]]:
    """The robustness scenario `name` rendered by VTK at its start pose with joint 4 turned by
    each offset: per frame the blobs and the lights' true projections (ground truth)."""
    s = load_scenario(FAMILY / f"{name}.yaml")
    s = dataclasses.replace(s, camera=dataclasses.replace(s.camera, renderer="vtk"))
    station, cam = make_station(s)
    ctx = station.CreateDefaultContext()
    for a in joint4_offsets_deg:
        q = s.initial_q()
        q[3] += np.deg2rad(a)
        set_initial_joints(station, ctx, q)
        image = np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True)
        yield detect_blobs(image), ground_truth.true_light_projections(s, cam, q)


def per_light(b: Blobs, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per true light: the reported centre's error, the coverage centroid's, whether its blob is
    taken for a whole light, and whether its centre is the outline's circle."""
    j = np.linalg.norm(b.coverage_centroids[:, None] - truth[None], axis=2).argmin(axis=0)
    whole = ~cut_flags(b) & ~b.touches_border
    return (
        np.linalg.norm(b.centroids[j] - truth, axis=1),
        np.linalg.norm(b.coverage_centroids[j] - truth, axis=1),
        whole[j],
        b.edge_fit[j],
    )


@pytest.mark.slow
def test_vtk_lights_at_320x240_are_nearer_than_their_coverage_centroid():
    """Lights of ~4.5 px radius (res_320x240), 13 poses: every whole light's centre is the
    outline's circle, and its error is below the coverage centroid's, in RMS and at worst."""
    new, old = [], []
    for b, truth in vtk_frames("res_320x240", np.arange(-3.0, 3.01, 0.5)):
        e_new, e_old, whole, edge = per_light(b, truth)
        assert edge[whole].all(), edge
        new += list(e_new[whole])
        old += list(e_old[whole])
    new, old = np.asarray(new), np.asarray(old)
    assert new.size >= 50, new.size
    assert np.sqrt(np.mean(new**2)) < 0.95 * np.sqrt(np.mean(old**2)), (new, old)
    assert new.max() < old.max(), (new.max(), old.max())


@pytest.mark.slow
def test_a_light_the_object_cuts_is_flagged_or_unbiased():
    """lights_offset's light 3 sits on the object's outline at the start pose, a sliver of it
    hidden (the run's worst light under VTK, 0.237 px, before this model): over joint 4 turned by
    -9..2 deg, every blob taken for a whole light is within 0.2 px, the cut light is flagged
    where its coverage centroid is more than 0.2 px off, and its reported centre, from the arc of
    its outline the object leaves, is within 0.2 px there."""
    cut_seen = 0
    for b, truth in vtk_frames("lights_offset", np.linspace(-9.0, 2.0, 23)):
        e_new, e_old, whole, _ = per_light(b, truth)
        assert e_new[whole].max() < MAX_VALID_ERR_PX, (e_new, whole)
        biased = e_old > MAX_VALID_ERR_PX
        assert not (whole & biased).any(), (e_old, whole, b.edge_shift)
        assert np.all(e_new[biased] < MAX_VALID_ERR_PX), (e_new, e_old)
        cut_seen += int(biased.sum())
    assert cut_seen >= 2, "the object never biased a light's coverage centroid: nothing tested"


@pytest.mark.slow
def test_a_lone_rim_fit_in_a_vtk_frame_is_not_taken():
    """A pose of a res_320x240 run (Step 8's turn back) where one VTK light over the object's edge
    passed the point-sampled rim fit, 0.29 px off, while the other four did not: the frame is
    anti-aliased, so that light's centre is its outline's circle too, and every light is within
    0.2 px."""
    s = load_scenario(FAMILY / "res_320x240.yaml")
    s = dataclasses.replace(s, camera=dataclasses.replace(s.camera, renderer="vtk"))
    station, cam = make_station(s)
    ctx = station.CreateDefaultContext()
    q = np.deg2rad([-0.0015, 89.9999, -90.0, 5.6652, 77.5688, 35.4531])
    set_initial_joints(station, ctx, q)
    b = detect_blobs(np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True))
    e_new, e_old, _, edge = per_light(b, ground_truth.true_light_projections(s, cam, q))
    assert not b.shaded_fit.any() and edge.all(), (b.shaded_fit, b.edge_fit)
    assert e_new.max() < MAX_VALID_ERR_PX, e_new
