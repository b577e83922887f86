"""Ground truth (evaluation only): a light the arm passes through. A light mounted where the forearm
passes is hidden in part by the solid it sinks into; the run record and the verdict say so."""

import numpy as np

from tanview_drake.core import puma
from tanview_drake.evaluation import ground_truth
from tanview_drake.evaluation.reorientation import light_arm_overlap
from tanview_drake.experiments.public import reorient_verdict
from tanview_drake.sim.light_projector import ARM_PARTS, link_frames
from tanview_drake.sim.scenario import load_scenario


def _light_at(s, q, world_point):
    """The scenario with its light 0 moved (in the object frame) to `world_point` at joints q."""
    T = ground_truth.object_pose(s, q)
    p_O = T[:3, :3].T @ (np.asarray(world_point, float) - T[:3, 3])
    lights = [list(map(float, p_O))] + [list(p) for p in s.end_effector.lights[1:]]
    return load_scenario(data=f"end_effector: {{lights: {lights}}}")


def _axis(q, part):
    """The end points (world) of a solid's axis (`core.puma.CAMERA_SOLIDS`) and its radius."""
    solid = puma.CAMERA_SOLIDS[ARM_PARTS.index(part)]
    T = link_frames(q)[solid.link]
    direction = T[:3, 0] if solid.shape == "box" else T[:3, 2]
    return T[:3, 3] + solid.span[0] * direction, T[:3, 3] + solid.span[1] * direction, solid.radius


def test_the_default_lights_are_clear_of_the_arm():
    s = load_scenario()
    assert ground_truth.light_arm_depth_m(s, s.initial_q()).max() < 0.0


def test_a_light_on_the_forearms_axis_reaches_in_by_its_radius_and_the_cylinder_s():
    s = load_scenario()
    q = s.initial_q()
    A, B, R = _axis(q, "forearm")
    forearm = ARM_PARTS.index("forearm")
    middle = 0.5 * (A + B)
    depth = ground_truth.light_arm_depth_m(_light_at(s, q, middle), q)
    assert np.isclose(depth[0, forearm], R + s.end_effector.light_radius)
    # Just past the flat end, along the axis: the end disc is nearer than the side.
    axis = (B - A) / np.linalg.norm(B - A)
    beyond = B + 0.003 * axis
    depth = ground_truth.light_arm_depth_m(_light_at(s, q, beyond), q)
    assert np.isclose(depth[0, forearm], s.end_effector.light_radius - 0.003)


def test_every_solid_the_camera_renders_is_tested_the_upper_arm_s_box_and_the_flange_too():
    """The upper arm (link 2's box) and the flange (link 6's disc) were not modelled before: a
    light mounted into them went unreported. Each solid's depth is read at its own centre and just
    off a box's corner, where the distance is to the corner (not to either face)."""
    s = load_scenario()
    q = s.initial_q() + np.deg2rad([10.0, -20.0, 15.0, 30.0, -25.0, 40.0])
    r = s.end_effector.light_radius
    assert set(ARM_PARTS) >= {"pedestal", "upper arm", "elbow", "forearm", "wrist", "flange"}
    for part in ARM_PARTS:
        A, B, R = _axis(q, part)
        depth = ground_truth.light_arm_depth_m(_light_at(s, q, 0.5 * (A + B)), q)
        k = ARM_PARTS.index(part)
        # At the centre the nearest surface is the side, or an end where the solid is shorter.
        inner = R if A is B or np.allclose(A, B) else min(R, 0.5 * np.linalg.norm(B - A))
        assert np.isclose(depth[0, k], inner + r), part
    # 3 mm beyond the upper arm's box corner along its diagonal: sqrt(3) x 3 mm from the corner.
    T = link_frames(q)[puma.CAMERA_SOLIDS[ARM_PARTS.index("upper arm")].link]
    solid = puma.CAMERA_SOLIDS[ARM_PARTS.index("upper arm")]
    corner_L = np.array([solid.span[1], solid.radius, solid.radius]) + 0.003
    depth = ground_truth.light_arm_depth_m(_light_at(s, q, T[:3, :3] @ corner_L + T[:3, 3]), q)
    assert np.isclose(depth[0, ARM_PARTS.index("upper arm")], r - np.sqrt(3.0) * 0.003)
    # A light pressed 2 mm into the flange's face, on its axis.
    A, B, R = _axis(q, "flange")
    depth = ground_truth.light_arm_depth_m(_light_at(s, q, B + (r - 0.002) * (B - A) / np.linalg.norm(B - A)), q)
    assert np.isclose(depth[0, ARM_PARTS.index("flange")], 0.002)


def test_the_run_record_and_the_verdict_name_the_overlap():
    s = load_scenario()
    q = s.initial_q()
    A, B, R = _axis(q, "forearm")
    axis = (B - A) / np.linalg.norm(B - A)
    side = np.cross(axis, np.eye(3)[int(np.argmin(np.abs(axis)))])
    side /= np.linalg.norm(side)
    touching = _light_at(s, q, 0.5 * (A + B) + (R + 0.004) * side)
    t = np.array([0.0, 1.0, 2.0])
    x = np.zeros((12, 3))
    x[:6] = q[:, None]
    record = light_arm_overlap(touching, {"_logs": {"plant_state": (t, x)}})
    assert record["lights"] == [0] and record["parts"] == ["forearm"]
    assert np.isclose(record["max_depth_mm"], 1e3 * touching.end_effector.light_radius - 4.0)
    assert (record["from_s"], record["to_s"]) == (0.0, 2.0)
    assert light_arm_overlap(s, {"_logs": {"plant_state": (t, x)}}) is None
    summary = {"converged": True, "tangent_plane_error_deg": 0.1, "control_updates": 10, "light_arm_overlap": record}
    note = reorient_verdict(summary)["note"]
    assert "forearm passed through light 0" in note and "collide" in note


def test_a_light_inside_the_forearm_at_the_start_is_warned_of():
    """The 7 mm lights of a new user's layout (round 4), the lights_offset set-up's light 3: inside
    the forearm from the first frame. `tanview reorient` prints the warning before the run."""
    from tanview_drake.sim.scenario_checks import light_arm_warnings, scenario_warnings

    assert light_arm_warnings(load_scenario()) == []
    s = load_scenario(
        data="end_effector: {light_radius: 0.007, lights: [[0.13, 0.01, 0.135], [-0.09, 0.09, 0.155], "
        "[0.06, -0.11, 0.205], [-0.10, -0.07, 0.075], [0.10, 0.23, 0.105]]}"
    )
    (line,) = light_arm_warnings(s)
    assert "lights[3] is 2.9 mm inside the arm's forearm" in line and "collide" in line
    assert line in scenario_warnings(s, 0.3)


def test_a_light_in_two_solids_at_once_is_one_warning_naming_both():
    """The flange's disc lies inside the wrist's sphere: a light there reaches into both, and the
    start's warning is one line for it, by the deeper solid, the other named beside it."""
    from tanview_drake.sim.scenario_checks import light_arm_warnings

    s = load_scenario()
    q = s.initial_q()
    A, B, _ = _axis(q, "flange")
    lines = light_arm_warnings(_light_at(s, q, 0.5 * (A + B)))
    (line,) = [x for x in lines if x.startswith("end_effector.lights[0]")]
    assert "inside the arm's wrist (and its flange)" in line


def test_the_solids_frames_are_the_plant_s_links():
    """The light-arm test places each camera solid in its link's frame (`link_frames`): those are
    MultibodyPlant's poses of the URDF's links, at any joint angles."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(puma.urdf_text(), "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    q = np.deg2rad([30.0, -20.0, 25.0, 60.0, -35.0, 70.0])
    plant.SetPositions(context, q)
    frames = link_frames(q)
    for i in range(7):
        X = plant.GetFrameByName("base" if i == 0 else f"link{i}").CalcPoseInWorld(context).GetAsMatrix4()
        assert np.allclose(X, frames[i], atol=1e-12), i
