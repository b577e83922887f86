"""The accuracy experiment's comparison (issue 10): the strategy returns to the tangent plane of
the contour point Step 3 found in the recorded view, so the errors are taken against the pose
where that point's plane projects to a row, not against the head apex's goal."""

from __future__ import annotations

import numpy as np

from tanview_drake.evaluation import ground_truth
from tanview_drake.experiments.accuracy import goal_pose, recorded_point_goal
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import camera_model


def test_the_recorded_points_goal_puts_its_plane_on_a_row_and_is_the_apex_goal_at_the_apex():
    s = load_scenario()
    cam = camera_model(s)
    qg = goal_pose(s)
    apex = ground_truth.head_apex(s)
    p, _ = ground_truth.world_point_and_normal(s, qg, apex)
    at_apex = cam.project(p[None])[0]  # in the rendered images' pixel convention
    assert np.degrees(np.abs(recorded_point_goal(s, qg, {"point_px": at_apex.tolist()}) - qg)).max() < 0.01
    # Two pixels along the contour the tangent turns by about a degree: another goal, on which
    # that point's plane holds both the line of sight and the rows.
    off = at_apex + np.array([2.0, 0.0])
    q_off = recorded_point_goal(s, qg, {"point_px": off.tolist()})
    sp = ground_truth.rim_point_for_pixel(s, cam, qg, off)
    assert np.abs(ground_truth.goal_residual(s, cam, q_off, sp)).max() < 1e-9
    assert np.degrees(np.abs(q_off - qg)).max() > 0.2
    assert np.all(q_off[[0, 1, 2, 3]] == qg[[0, 1, 2, 3]])  # joints 5 and 6 only
    assert recorded_point_goal(s, qg, {}) is not None and np.all(recorded_point_goal(s, qg, {}) == qg)
