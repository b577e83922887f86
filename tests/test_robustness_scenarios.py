"""The robustness family shipped with the package (issue 10): every scenario loads and passes the
set-up checks, the family spans what the issue asks for, and at the hidden- or cut-light start
poses the tracker starts on the rendered first frame with four lights, none of them biased."""

from pathlib import Path

import numpy as np
import pytest

import tanview_drake.sim.scenario as scenario_module
from tanview_drake.evaluation import ground_truth
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.scenario_checks import check_scenario
from tanview_drake.sim.station import make_station, set_initial_joints
from tanview_drake.vision.tracking import track_frame

FAMILY = Path(scenario_module.__file__).parent / "scenarios" / "robustness"
FILES = sorted(FAMILY.glob("*.yaml"))


def test_family_is_shipped():
    assert len(FILES) >= 20, FILES


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_scenario_loads_and_passes_checks(path):
    s = check_scenario(load_scenario(path))
    # every file changes something: the family holds no copy of the default
    assert s != load_scenario(), path.stem


def test_family_spans_the_issue():
    default = load_scenario()
    family = {p.stem: load_scenario(p) for p in FILES}
    noise = sorted({s.image_noise_std for s in family.values()} - {0.0})
    assert len(noise) >= 3 and max(noise) == 8.0
    sizes = {(s.camera.width, s.camera.height) for s in family.values()} - {(640, 480)}
    assert len(sizes) >= 3 and (320, 240) in sizes and (1280, 960) in sizes
    dist = {s.camera.distance_m: s.camera.fov_y_deg for s in family.values() if s.camera.distance_m != 3.0}
    assert min(dist) == 2.0 and max(dist) == 6.0 and len(dist) >= 3
    # the field of view that keeps the object's image size: d * tan(fov / 2) as at the default
    keep = default.camera.distance_m * np.tan(np.deg2rad(default.camera.fov_y_deg) / 2)
    for d, fov in dist.items():
        assert abs(d * np.tan(np.deg2rad(fov) / 2) / keep - 1) < 1e-3, (d, fov)
    contours = {
        (s.contour_point.mode, tuple(s.contour_point.point_px), s.contour_point.tangent_angle_deg)
        for s in family.values()
    } - {("head_top", (), 0.0)}
    assert len(contours) >= 4
    starts = {tuple(s.initial_joints_deg) for s in family.values()} - {tuple(default.initial_joints_deg)}
    assert len(starts) >= 4
    layouts = {tuple(map(tuple, s.end_effector.lights)) for s in family.values()}
    assert len(layouts - {tuple(map(tuple, default.end_effector.lights))}) >= 2
    assert any(1.0 <= abs(s.camera.roll_deg) <= 5.0 for s in family.values())


@pytest.mark.parametrize("name", [p.stem for p in FILES if p.stem.startswith("start_light_")])
def test_tracker_starts_with_four_at_a_hidden_or_cut_start(name):
    s = load_scenario(FAMILY / f"{name}.yaml")
    station, cam = make_station(s)
    ctx = station.CreateDefaultContext()
    q = s.initial_q()
    set_initial_joints(station, ctx, q)
    image = np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True)
    r = track_frame(None, image, len(s.end_effector.lights))
    truth = ground_truth.true_light_projections(s, cam, q)
    assert r.valid.sum() == 4, r.status_str
    d = np.linalg.norm(r.uv[r.valid][:, None] - truth[None], axis=2)
    assert len(set(np.argmin(d, axis=1))) == 4
    assert d.min(axis=1).max() < 0.2


IMAGE_POINT_FILES = [p for p in FILES if load_scenario(p).contour_point.mode == "image_point"]
# The accuracy experiment validates the strategy from starts within +/-45 deg of the goal on
# joints 5 and 6 (experiments/accuracy.py): a scenario's goal must lie inside that box's reach.
VALIDATED_TURN_DEG = 45.0 * np.sqrt(2.0)


@pytest.mark.parametrize("path", IMAGE_POINT_FILES, ids=[p.stem for p in IMAGE_POINT_FILES])
def test_contour_point_goal_is_in_reach(path):
    """Ground truth only (no rendering): the scenario's image point lies on the rim at the start,
    and the pose where its T_p(S) projects to a row is reached by joints 5 and 6 within their
    limits and within the turn the accuracy experiment validates."""
    from tanview_drake.core import puma
    from tanview_drake.sim.diagram import supervisor_params

    s = load_scenario(path)
    cam = ground_truth_camera(s)
    q0 = s.initial_q()
    sp = ground_truth.rim_point_for_pixel(s, cam, q0, np.array(s.contour_point.point_px))
    assert ground_truth.rim_angle_deg(s, cam, q0, sp) < 0.5
    goal = ground_truth.solve_goal(s, cam, q0, sp)
    assert np.abs(ground_truth.goal_residual(s, cam, goal, sp)).max() < 1e-9
    assert puma.within_limits(goal, supervisor_params(s).limit_margin).all(), np.degrees(goal)
    assert np.degrees(np.linalg.norm(goal[4:6] - q0[4:6])) <= VALIDATED_TURN_DEG


def ground_truth_camera(s):
    from tanview_drake.sim.station import camera_model

    return camera_model(s)
