"""The station diagram: it builds, holds and moves the arm under position control, renders the five
lights as saturated blobs, its camera is aligned as the paper requires, and its ground truth agrees
with what it renders."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from tanview_drake.core import puma
from tanview_drake.evaluation import ground_truth
from tanview_drake.experiments import render
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import (
    PlantState,
    camera_model,
    joint_angles,
    keep_heap_between_frames,
    make_station,
    set_initial_joints,
)
from tanview_drake.vision import detection

LOW_RES = "camera: {width: 160, height: 120}"
HOLD_TOL_DEG = 0.1


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(data=LOW_RES)


@pytest.fixture(scope="module")
def built(scenario):
    station, cam = make_station(scenario)
    return station, cam


def _fresh(station, q):
    ctx = station.CreateDefaultContext()
    set_initial_joints(station, ctx, q)
    station.GetInputPort("joint_desired_state").FixValue(ctx, np.r_[q, np.zeros(6)])
    return ctx


def test_ports(built):
    station, _ = built
    for name in ("color_image", "plant_state", "body_poses", "query_object"):
        station.GetOutputPort(name)
    assert station.GetInputPort("joint_desired_state").size() == 12
    assert station.GetOutputPort("plant_state").size() == len(PlantState.get_fields())


def test_plant_state_is_laid_out_as_PlantState(built):
    """q1..q6 then v1..v6, in the arm's joint order (joint 1 at the base)."""
    station, _ = built
    q = np.deg2rad([1.0, 80.0, -95.0, 4.0, 70.0, 6.0])
    v = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6])
    ctx = _fresh(station, q)
    plant = station.GetSubsystemByName("plant")
    plant.SetVelocities(plant.GetMyMutableContextFromRoot(ctx), v)
    x = PlantState(station.GetOutputPort("plant_state").Eval(ctx))
    assert (x.q1, x.q5, x.q6) == pytest.approx((q[0], q[4], q[5]))
    assert (x.v2, x.v4) == pytest.approx((v[1], v[3]))
    np.testing.assert_allclose(joint_angles(station.GetOutputPort("plant_state").Eval(ctx)), q)
    # The view's names follow the plant's own state names, joint by joint.
    names = plant.GetStateNames(add_model_instance_prefix=False)
    assert [n.split("_")[0] for n in names] == [f"joint{j}" for j in range(1, 7)] * 2
    assert [f[0] for f in PlantState.get_fields()] == ["q"] * 6 + ["v"] * 6


def test_holds_the_initial_pose_and_reaches_a_nearby_command(scenario, built):
    station, _ = built
    q0 = scenario.initial_q()
    ctx = _fresh(station, q0)
    sim = Simulator(station, ctx)
    sim.Initialize()
    # sample the state along the hold, not only at its end
    for t in np.linspace(0.1, 1.0, 10):
        sim.AdvanceTo(t)
        q = joint_angles(station.GetOutputPort("plant_state").Eval(ctx))
        assert np.all(np.abs(np.degrees(q - q0)) < HOLD_TOL_DEG), (t, np.degrees(q - q0))

    q1 = q0.copy()
    q1[3:6] += np.deg2rad(5.0)  # joints 4-6
    assert puma.within_limits(q1).all()
    station.GetInputPort("joint_desired_state").FixValue(ctx, np.r_[q1, np.zeros(6)])
    sim.AdvanceTo(1.0 + 1.5)
    x = station.GetOutputPort("plant_state").Eval(ctx)
    err_deg = np.degrees(x[:6] - q1)
    assert np.all(np.abs(err_deg) < HOLD_TOL_DEG), err_deg
    assert np.all(np.abs(np.degrees(x[6:])) < 0.5), "arm still moving after 1.5 s"


def test_station_is_discrete_only(built):
    """No continuous state: the Simulator only steps the plant, never integrates between steps
    (each integrator stage would evaluate the commanded trajectory again)."""
    station, _ = built
    assert station.CreateDefaultContext().num_continuous_states() == 0


def test_joint_controller_matches_drakes_inverse_dynamics_controller(scenario, built):
    """The station's servo gives the torques of Drake's InverseDynamicsController with ki = 0 (the
    controller it replaces) at an arbitrary state and command."""
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.systems.controllers import InverseDynamicsController

    from tanview_drake.sim.station import add_object, add_puma

    station, _ = built
    rng = np.random.default_rng(3)
    q, v = scenario.initial_q() + rng.uniform(-0.2, 0.2, 6), rng.uniform(-0.5, 0.5, 6)
    xd = np.r_[q + rng.uniform(-0.1, 0.1, 6), rng.uniform(-0.5, 0.5, 6)]
    ctx = _fresh(station, q)
    plant = station.GetSubsystemByName("plant")
    plant.SetVelocities(plant.GetMyMutableContextFromRoot(ctx), v)
    station.GetInputPort("joint_desired_state").FixValue(ctx, xd)
    servo = station.GetSubsystemByName("joint_controller")
    tau = servo.get_output_port_generalized_force().Eval(servo.GetMyContextFromRoot(ctx))

    model = MultibodyPlant(0.0)
    add_object(model, scenario, add_puma(model), visual=False)
    model.Finalize()
    n = model.num_positions()
    ref = InverseDynamicsController(
        model, kp=[scenario.kp] * n, ki=[0.0] * n, kd=[scenario.kd] * n, has_reference_acceleration=False
    )
    rctx = ref.CreateDefaultContext()
    ref.get_input_port_estimated_state().FixValue(rctx, np.r_[q, v])
    ref.get_input_port_desired_state().FixValue(rctx, xd)
    np.testing.assert_allclose(tau, ref.get_output_port_control().Eval(rctx), rtol=1e-9, atol=1e-9)


def test_color_image_shows_five_saturated_lights(scenario, built):
    station, cam = built
    ctx = _fresh(station, scenario.initial_q())
    img = station.GetOutputPort("color_image").Eval(ctx)
    assert (img.width(), img.height()) == (scenario.camera.width, scenario.camera.height)
    rgba = np.array(img.data, copy=True)
    assert rgba.shape == (scenario.camera.height, scenario.camera.width, 4)
    assert rgba.dtype == np.uint8
    found = detection.detect_blobs(rgba)
    assert len(found) == len(scenario.end_effector.lights) == 5
    assert not found.touches_border.any()
    g = detection.brightness_image(rgba)
    for x, y, w, h in found.bboxes:
        assert g[y : y + h, x : x + w].max() == 255, "light not saturated"
    # the background is black and nothing else is that bright
    assert np.count_nonzero(g >= 200) == found.areas.sum()
    # each blob is near a true projection (the full accuracy check runs at 640x480 below)
    truth = ground_truth.true_light_projections(scenario, cam, scenario.initial_q())
    d = np.linalg.norm(found.centroids[:, None] - truth[None], axis=2)
    assert np.all(d.min(axis=1) < 0.5)


def test_the_camera_sees_meshes_of_the_lights_and_meshcat_their_spheres(built):
    """Each light: a Mesh for the camera (facets for its image size, sim/meshes.py), Drake's Sphere
    for Meshcat, and nothing the camera sees twice."""
    from pydrake.geometry import Mesh, Sphere

    station, _ = built
    plant = station.GetSubsystemByName("plant")
    scene_graph = station.GetSubsystemByName("scene_graph")
    inspector = scene_graph.model_inspector()
    lights = {}
    for g in plant.GetVisualGeometriesForBody(plant.GetBodyByName("object")):
        name = inspector.GetName(g).split("::")[-1]
        if name.startswith("light"):
            perception = inspector.GetPerceptionProperties(g) is not None
            illustration = inspector.GetIllustrationProperties(g) is not None
            lights[name] = (type(inspector.GetShape(g)), (perception, illustration))
    for i in range(5):
        assert lights[f"light{i}"] == (Sphere, (False, True))
        assert lights[f"light{i}_fine"] == (Mesh, (True, False))


def test_the_arm_is_drawn_after_the_object_with_the_same_geometry(built):
    """The arm's camera geometry is registered again after the object's (the engines draw in
    registration order, so the depth test rejects the arm behind the object before it is shaded):
    the same shapes, poses and materials as the URDF's, each seen by the camera once."""
    from pydrake.geometry import Role

    station, _ = built
    plant = station.GetSubsystemByName("plant")
    inspector = station.GetSubsystemByName("scene_graph").model_inspector()
    object_ids = [g.get_value() for g in plant.GetVisualGeometriesForBody(plant.GetBodyByName("object"))]
    seen = {}
    for link in ["base"] + [f"link{i}" for i in range(1, 7)]:
        for g in plant.GetVisualGeometriesForBody(plant.GetBodyByName(link)):
            name = inspector.GetName(g).split("::")[-1]
            if name.endswith("_camera"):
                roles = inspector.GetPerceptionProperties(g) is not None, inspector.GetIllustrationProperties(g)
                assert roles[1] is None
                if roles[0]:
                    assert name not in seen
                    seen[name] = g
                    assert g.get_value() > max(object_ids)
                    rgba = inspector.GetPerceptionProperties(g).GetProperty("phong", "diffuse")
                    assert rgba.r() == pytest.approx(0.03) or link == "base"
    assert sorted(seen) == sorted(["base_camera"] + [f"link{i}_camera" for i in range(1, 7)])
    assert inspector.NumGeometriesWithRole(Role.kPerception) == len(seen) + 2 + 1 + 5  # body, head, rod, lights


def test_drawing_the_arm_last_leaves_the_image_as_it_was(scenario, monkeypatch):
    """The order of registration changes what the rasteriser shades, not what it shows."""
    import tanview_drake.sim.station as station_module

    def image(station):
        ctx = _fresh(station, scenario.initial_q())
        return np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True)

    reordered = image(make_station(scenario)[0])
    monkeypatch.setattr(station_module, "draw_arm_last", lambda *args: None)
    monkeypatch.setattr(station_module, "_scenes", dict)  # a scene built without it, not the cached one
    as_parsed = image(make_station(scenario)[0])
    assert np.count_nonzero(as_parsed[:, :, :3].max(axis=2) > 0) > 0.01 * as_parsed.shape[0] * as_parsed.shape[1]
    assert np.array_equal(reordered, as_parsed)


def test_the_heap_is_kept_between_frames_on_glibc():
    """The renderers' per-frame memory stays in the process (no page faults every frame): the
    setting takes on Linux with glibc, the machines this runs on."""
    import platform

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("not glibc")
    assert keep_heap_between_frames()


def test_camera_model_alignment():
    s = load_scenario(data=LOW_RES)
    cam = camera_model(s)
    q = s.nominal_q()
    T6 = puma.dh_forward_kinematics(q, 6)
    T3 = puma.dh_forward_kinematics(q, 3)
    wrist, z6, z4_axis = T6[:3, 3], T6[:3, 2], T3[:3, 2]
    # the wrist centre (DH frames 4-6 share their origin) sits on joint 4's axis
    np.testing.assert_allclose(T3[:3, 3] + puma.DH_D[3] * z4_axis, wrist, atol=1e-12)
    centre = np.array([cam.cx - 0.5, cam.cy - 0.5])
    np.testing.assert_allclose(cam.project(wrist)[0], centre, atol=1e-6)
    # optical ray along joint 6: every point of joint 6's axis images at the centre
    np.testing.assert_allclose(cam.project(np.array([wrist + 0.2 * z6, wrist - 0.2 * z6])), [centre, centre], atol=1e-6)
    # the camera looks back at the wrist from distance_m along +z6
    np.testing.assert_allclose(cam.X_WC.translation(), wrist + s.camera.distance_m * z6, atol=1e-12)
    # joint 4's axis images to a column
    uv = cam.project(np.array([wrist - 0.1 * z4_axis, wrist, wrist + 0.15 * z4_axis]))
    np.testing.assert_allclose(uv[:, 0], uv[1, 0], atol=1e-6)
    assert abs(uv[0, 1] - uv[2, 1]) > 10.0
    # a roll of the camera turns that column away from the image columns
    rolled = camera_model(load_scenario(data="camera: {width: 160, height: 120, roll_deg: 30}"))
    uv = rolled.project(np.array([wrist, wrist + 0.15 * z4_axis]))
    assert abs(uv[1, 0] - uv[0, 0]) > 5.0


def test_ground_truth_matches_rendering_at_640x480(tmp_path):
    """Issue target: the tracked centroids agree with the true projections to <= 0.15 px RMS."""
    s = load_scenario()
    assert (s.camera.width, s.camera.height) == (640, 480)
    rep = render.render_tracked(s, tmp_path / "out")
    assert rep["valid"].all()
    assert sorted(render.match_to_truth(rep["uv"], rep["truth"])) == list(range(5))
    assert rep["rms_px"] <= 0.15, rep["table"]
    assert np.nanmax(rep["error_px"]) < 0.3, rep["table"]
    assert (tmp_path / "out" / "render.png").stat().st_size > 0
