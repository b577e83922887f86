"""The station's scene (arm, object, renderer with every mesh parsed) is built once per process and
scene, and each station adds clones of it: a station so built renders, and its arm moves, as one
built afresh; the scene is keyed on exactly the scenario fields it is built from."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

import tanview_drake.sim.station as station_module
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import make_station, set_initial_joints

LOW_RES = "camera: {width: 160, height: 120}"


@pytest.fixture
def scenario():
    return load_scenario(data=LOW_RES)


@pytest.fixture
def no_scenes(monkeypatch):
    """An empty scene cache, so that the first station of a test builds its scene."""
    scenes: dict = {}
    monkeypatch.setattr(station_module, "_scenes", lambda: scenes)
    return scenes


def _images_and_motion(station, q0: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """Images at three poses, then the arm's joints after 0.1 s towards a command 5 deg away."""
    ctx = station.CreateDefaultContext()
    plant = station.GetSubsystemByName("plant")
    images = []
    for k in range(3):
        q = q0.copy()
        q[3:6] += np.deg2rad([7.0, -4.0, 11.0]) * k
        plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), q)
        images.append(np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True))
    set_initial_joints(station, ctx, q0)
    station.GetInputPort("joint_desired_state").FixValue(ctx, np.r_[q0 + np.deg2rad(5.0), np.zeros(6)])
    sim = Simulator(station, ctx)
    sim.AdvanceTo(0.1)
    return images, plant.GetPositions(plant.GetMyContextFromRoot(ctx))


def test_a_station_from_the_cached_scene_renders_and_moves_as_the_first(scenario, no_scenes):
    """The second station shares the first one's parsed scene (one scene built), yet has systems
    of its own; its images are the same bit for bit and its arm follows the same path, also after
    the first station was simulated and rendered (the cached scene is never changed)."""
    q0 = scenario.initial_q()
    first, _ = make_station(scenario)
    images, q_end = _images_and_motion(first, q0)
    assert any(np.count_nonzero(im[:, :, :3]) > 0 for im in images)
    second, _ = make_station(scenario)
    assert len(no_scenes) == 1
    plants = [st.GetSubsystemByName("plant") for st in (first, second)]
    assert plants[0] is not plants[1]
    # The clone keeps the plant's settings: live output ports (no unrestricted update per step).
    assert not any(p.has_sampled_output_ports() for p in plants)
    images2, q_end2 = _images_and_motion(second, q0)
    assert all(np.array_equal(a, b) for a, b in zip(images, images2, strict=True))
    assert np.array_equal(q_end, q_end2)
    assert np.abs(q_end - q0).max() > np.deg2rad(0.1)  # the arm did move


def test_the_scene_is_keyed_on_the_fields_it_is_built_from(scenario, no_scenes):
    """Scenarios that differ only outside the scene (seed, controller, noise) share one; a change
    of the object, the lights, the camera or the plant's step builds another."""
    scene = station_module._scene(scenario)
    same = dataclasses.replace(scenario, seed=7, image_noise_std=2.0)
    same.controller = dataclasses.replace(scenario.controller, residual="paper")
    assert station_module._scene(same) is scene
    for data in (
        "end_effector: {light_radius: 0.012}",
        "camera: {light_intensity: 2.0}",
        "camera: {distance_m: 3.5}",
        "plant_time_step: 0.001",
    ):
        other = load_scenario(data=data)
        other.camera = dataclasses.replace(other.camera, width=160, height=120)
        assert station_module._scene(other) is not scene, data
    assert len(no_scenes) <= station_module._MAX_SCENES
    # The tracker's level of detail (a second renderer, coarser ellipsoids) is another scene.
    assert station_module._scene(scenario, lod=True) is not station_module._scene(scenario)


def test_each_thread_builds_its_own_scene(scenario):
    """Clones of one scene share its parsed meshes (and a GL engine's context), which two threads
    must not render through at once: a station built in another thread gets a scene of its own."""
    import threading

    mine = station_module._scene(scenario)
    assert station_module._scene(scenario) is mine
    theirs = []
    worker = threading.Thread(target=lambda: theirs.append(station_module._scene(scenario)))
    worker.start()
    worker.join()
    assert theirs and theirs[0] is not mine
