"""Scenario loading: bad input raises ScenarioError with one line naming the problem; a valid
override keeps the packaged default's other values."""
import numpy as np
import pytest
import yaml

from tanview_drake.core import puma
from tanview_drake.sim.scenario import DEFAULT_SCENARIO, Scenario, ScenarioError, load_scenario, with_overrides

THREE_LIGHTS = "end_effector: {lights: [[0.1, 0, 0.1], [-0.1, 0, 0.1], [0, 0.1, 0.2]]}"

BAD = [
    # (id, YAML snippet, words that must appear in the message)
    ("unknown_key", "bogus_key: 1", ["bogus_key", "unknown"]),
    ("unknown_nested_key", "camera: {widht: 320}", ["widht", "unknown"]),
    ("wrong_type_float_for_int", "camera: {width: 1.5}", ["width", "int"]),
    ("wrong_type_text_for_int", "camera: {width: abc}", ["abc", "int"]),
    ("wrong_type_list_for_scalar", "seed: [1, 2]", ["seed"]),
    ("width_zero", "camera: {width: 0}", ["resolution", "positive"]),
    ("height_negative", "camera: {height: -5}", ["resolution", "-5"]),
    ("three_lights", THREE_LIGHTS, ["4 lights", "got 3"]),
    ("light_not_xyz", "end_effector: {lights: [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0]]}", ["lights[3]"]),
    ("nominal_joint3_plus_180", "nominal_joints_deg: [0, 90, 180, 0, 90, 0]",
     ["nominal_joints_deg", "joint 3", "limits"]),
    ("initial_joint5_past_limit", "initial_joints_deg: [0, 90, -90, 0, 101, 0]",
     ["initial_joints_deg", "joint 5", "limits"]),
    ("five_joints", "nominal_joints_deg: [0, 90, -90, 0, 90]", ["nominal_joints_deg", "6"]),
    ("residual", "controller: {residual: squared}", ["residual", "squared"]),
    ("negative_noise", "image_noise_std: -1", ["image_noise_std"]),
    ("fov", "camera: {fov_y_deg: 0}", ["fov_y_deg"]),
]


def _assert_one_line(exc, words):
    msg = str(exc)
    assert msg and "\n" not in msg, repr(msg)
    assert "Traceback" not in msg
    for w in words:
        assert w in msg, f"{w!r} not in {msg!r}"


@pytest.mark.parametrize("data,words", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_snippet(data, words):
    with pytest.raises(ScenarioError) as info:
        load_scenario(data=data)
    _assert_one_line(info.value, words)


@pytest.mark.parametrize("data,words", [b[1:] for b in BAD[:10]], ids=[b[0] for b in BAD[:10]])
def test_bad_file(tmp_path, data, words):
    path = tmp_path / "bad.yaml"
    path.write_text(data + "\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    _assert_one_line(info.value, words)


def test_missing_file(tmp_path):
    missing = tmp_path / "nope" / "scenario.yaml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(missing)
    _assert_one_line(info.value, ["not found", "scenario.yaml"])


def test_directory_is_not_a_scenario(tmp_path):
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path)
    _assert_one_line(info.value, ["not found"])


def test_malformed_yaml(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("camera: {width: 320\n  height: [\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    _assert_one_line(info.value, ["bad scenario"])


def test_scenario_error_is_a_value_error():
    assert issubclass(ScenarioError, ValueError)


def test_default_is_the_packaged_yaml():
    s = load_scenario()
    raw = yaml.safe_load(DEFAULT_SCENARIO.read_text())
    assert s.end_effector.mount_xyz == raw["end_effector"]["mount_xyz"]
    assert s.initial_joints_deg == raw["initial_joints_deg"]
    assert len(s.end_effector.lights) == 5
    assert puma.within_limits(s.nominal_q()).all() and puma.within_limits(s.initial_q()).all()
    # the packaged default differs from the dataclass defaults on the mount
    assert s.end_effector.mount_xyz != Scenario().end_effector.mount_xyz


def test_override_snippet_keeps_the_default_values():
    base = load_scenario()
    s = load_scenario(data="seed: 5")
    assert s.seed == 5
    assert s.end_effector.mount_xyz == base.end_effector.mount_xyz == [-0.12234, 0.08891, 0.06605]
    assert s.end_effector.mount_rpy_deg == base.end_effector.mount_rpy_deg
    assert s.initial_joints_deg == base.initial_joints_deg
    assert s.end_effector.lights == base.end_effector.lights


def test_nested_override_keeps_sibling_keys(tmp_path):
    base = load_scenario()
    path = tmp_path / "lowres.yaml"
    path.write_text("camera: {width: 160, height: 120}\n")
    for s in (load_scenario(path), load_scenario(data="camera: {width: 160, height: 120}")):
        assert (s.camera.width, s.camera.height) == (160, 120)
        assert s.camera.fov_y_deg == base.camera.fov_y_deg
        assert s.camera.distance_m == base.camera.distance_m
        assert s.end_effector.mount_xyz == base.end_effector.mount_xyz


def test_initial_pose_defaults_to_nominal():
    s = load_scenario(data="initial_joints_deg: []")
    np.testing.assert_allclose(s.initial_q(), s.nominal_q())


def test_with_overrides_validates():
    s = load_scenario()
    assert with_overrides(s, seed=3).seed == 3
    with pytest.raises(ScenarioError) as info:
        with_overrides(s, nominal_joints_deg=[0, 90, 180, 0, 90, 0])
    _assert_one_line(info.value, ["joint 3"])
