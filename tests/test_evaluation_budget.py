"""Evaluation of a run at the end of Steps 4-7 (before Step 8's joint-4 turn): which plant sample
it reads, and that Step 8's turn tilts T_p(S) by the turn times the angle between joint 4's axis
and T_p(S)'s normal (camera roll), the part of the final error no measurement causes."""

import numpy as np
import pytest

from tanview_drake.evaluation import ground_truth
from tanview_drake.evaluation.reorientation import servo_end_joints
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import camera_model


def test_servo_end_joints_is_where_joint_4_starts_step_8():
    t = np.arange(12) / 30.0
    x = np.zeros((12, 12))
    x[4] = np.minimum(t, 0.2)  # joint 5: the servo's last step, ending after restore_view starts
    x[3, 8:] = np.deg2rad(0.5) * np.arange(1, 5)  # joint 4: Step 8's turn from sample 8 on
    phases = [{"name": "servo", "start": 0.0, "end": 0.15}, {"name": "restore_view", "start": 0.15, "end": 0.4}]
    q = servo_end_joints({"_logs": {"plant_state": (t, x)}, "phases": phases})
    np.testing.assert_array_equal(q, x[:6, 7])
    assert servo_end_joints({"_logs": {"plant_state": (t, x)}, "phases": phases[:1]}) is None
    assert servo_end_joints({"phases": phases}) is None


def test_step8_turn_tilts_the_tangent_plane_by_the_camera_roll():
    """At the goal, turning joint 4 by θ moves T_p(S) off the row plane by about θ·hypot(α, β)
    (ground truth), α the camera's roll about its ray and β the angle of p's line of sight off the
    optical axis: joint 4's axis is normal to T_p(S) only when both are zero. That is what
    camera_roll's final error holds beyond Steps 4-7, and the default's Step 8 part."""
    theta = np.deg2rad(8.0)
    for roll in (0.0, 3.0):
        s = load_scenario(data=f"camera: {{roll_deg: {roll}}}")
        cam = camera_model(s)
        sp = ground_truth.head_apex(s)
        goal = ground_truth.solve_goal(s, cam, s.initial_q(), sp)
        assert ground_truth.tangent_plane_error_deg(s, cam, goal, sp) < 1e-6
        p, _ = ground_truth.world_point_and_normal(s, goal, sp)
        ray = p - cam.X_WC.translation()
        beta = np.arccos(ray @ cam.X_WC.rotation().matrix()[:, 2] / np.linalg.norm(ray))
        expected = np.degrees(theta * np.hypot(np.deg2rad(roll), beta))
        for sign in (-1.0, 1.0):
            turned = goal.copy()
            turned[3] += sign * theta
            err = ground_truth.tangent_plane_error_deg(s, cam, turned, sp)
            assert 0.7 * expected < err < 1.3 * expected, (roll, err, expected)


def _exact_run(s, cam):
    """The strategy's inputs as a perfect tracker and Step 3 would give them (ground truth)."""
    from tanview_drake.core import affine
    from tanview_drake.evaluation.error_budget import true_tangent

    q0 = s.initial_q()
    sweep = np.array([q0 + np.deg2rad(a) * np.eye(6)[3] for a in np.linspace(-20.0, 20.0, 31)])
    points = affine.factorize(np.array([ground_truth.true_light_projections(s, cam, q) for q in sweep])).points
    sp = ground_truth.head_apex(s)
    p, _ = ground_truth.world_point_and_normal(s, q0, sp)
    return dict(
        q_t0=q0,
        point_px=cam.project(p[None])[0],
        sweep_q=sweep,
        points=points,
        uv0=ground_truth.true_light_projections(s, cam, q0),
        tangent=true_tangent(s, cam, q0, ground_truth.rim_point_for_pixel(s, cam, q0, cam.project(p[None])[0])),
    )


def test_error_budget_of_exact_measurements_is_the_affine_model_alone():
    from tanview_drake.evaluation.error_budget import error_budget, model_goal

    s = load_scenario()
    cam = camera_model(s)
    run = _exact_run(s, cam)
    goal = model_goal(s, cam, s.initial_q(), run["points"], run["uv0"], run["tangent"])
    # the tracker's identities need not be the model's numbering
    perm = np.array([2, 0, 4, 1, 3])
    run["points"], run["uv0"] = run["points"][perm], run["uv0"][perm]
    b = error_budget(s, cam, **run, q_servo=goal, q_final=goal)
    for stage in ("affine_frame", "pi0", "step3", "servo", "step8"):
        assert np.abs(b[f"{stage}_deg"]).max() < 1e-3, (stage, b[f"{stage}_deg"])
    # the affine camera fitted to a pinhole camera's lights is off by a fraction of a degree
    assert 1e-3 < b["perspective_tangent_plane_error_deg"] < 0.3
    assert b["step8_tangent_plane_error_deg"] == pytest.approx(b["perspective_tangent_plane_error_deg"], abs=1e-6)


def test_error_budget_charges_a_tangent_error_to_step3():
    from tanview_drake.evaluation.error_budget import error_budget, model_goal

    s = load_scenario()
    cam = camera_model(s)
    run = _exact_run(s, cam)
    d = np.deg2rad(0.2)
    run["tangent"] = np.array([[np.cos(d), -np.sin(d)], [np.sin(d), np.cos(d)]]) @ run["tangent"]
    goal = model_goal(s, cam, s.initial_q(), run["points"], run["uv0"], run["tangent"])
    b = error_budget(s, cam, **run, q_servo=goal, q_final=goal)
    assert abs(b["step3_tangent_error_deg"] - 0.2) < 1e-6
    assert 0.1 < np.linalg.norm(b["step3_deg"]) < 0.3, b["step3_deg"]
    assert np.abs(b["servo_deg"]).max() < 1e-3


def test_error_budget_charges_later_rounds_apart_from_the_first_step8():
    """A first Step 8 that left the model's goal (joint 4 turned 5 deg past it) and later rounds
    that came back: the two increments cancel, and the final figure is the rounds' pose's."""
    from tanview_drake.evaluation.error_budget import STAGES, error_budget, model_goal

    s = load_scenario()
    cam = camera_model(s)
    run = _exact_run(s, cam)
    goal = model_goal(s, cam, s.initial_q(), run["points"], run["uv0"], run["tangent"])
    turned = goal.copy()
    turned[3] += np.deg2rad(5.0)
    b = error_budget(s, cam, **run, q_servo=goal, q_final=goal, q_step8=turned)
    assert STAGES[-1] == "rounds"
    assert np.linalg.norm(b["step8_deg"]) > 0.01  # about the turn times p's angle off the axis
    assert np.allclose(np.add(b["step8_deg"], b["rounds_deg"]), 0.0, atol=1e-9)
    assert b["rounds_tangent_plane_error_deg"] == pytest.approx(b["perspective_tangent_plane_error_deg"], abs=1e-6)
