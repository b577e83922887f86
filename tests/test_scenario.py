"""Scenario loading: bad input raises ScenarioError with one line naming the problem; a valid
override keeps the packaged default's other values. The scenario reference: every field
documented, `tanview scenario --describe/--show`, and docs/scenario.md generated from the code."""

import dataclasses
import typing
from pathlib import Path

import numpy as np
import pytest
import yaml

from tanview_drake.cli import main as cli
from tanview_drake.core import puma
from tanview_drake.sim.scenario import (
    DEFAULT_SCENARIO,
    Range,
    Scenario,
    ScenarioError,
    describe_scenario,
    dump_scenario,
    load_scenario,
    scenario_fields,
    with_overrides,
)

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
    ("three_lights", THREE_LIGHTS, ["4 lights", "end_effector.lights", "got 3"]),
    ("light_not_xyz", "end_effector: {lights: [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0]]}", ["lights[3]"]),
    (
        "nominal_joint3_plus_180",
        "nominal_joints_deg: [0, 90, 180, 0, 90, 0]",
        ["nominal_joints_deg", "joint 3", "limits"],
    ),
    (
        "initial_joint5_past_limit",
        "initial_joints_deg: [0, 90, -90, 0, 101, 0]",
        ["initial_joints_deg", "joint 5", "limits"],
    ),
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
    """It was refused as "not found", which sends a user looking for a file that is there."""
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path)
    _assert_one_line(info.value, ["is a directory", str(tmp_path)])


def test_empty_scenario_name_is_refused_as_empty():
    """`--scenario ''` is the working directory to pathlib, which is no scenario either."""
    with pytest.raises(ScenarioError) as info:
        load_scenario("")
    _assert_one_line(info.value, ["scenario file name is empty"])


def test_mesh_beside_the_scenario_file_is_found_from_another_working_directory(tmp_path, monkeypatch):
    """A researcher keeps my.yaml and my.obj in one folder and runs from elsewhere: the relative
    mesh path was refused as not found from the working directory."""
    import trimesh

    folder = tmp_path / "setup"
    folder.mkdir()
    trimesh.creation.icosphere(subdivisions=2, radius=0.08).export(folder / "my.obj")
    path = folder / "my.yaml"
    path.write_text("end_effector:\n  object: {kind: mesh, mesh: my.obj}\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    s = load_scenario(path)
    assert Path(s.end_effector.object.mesh) == folder.resolve() / "my.obj"
    assert load_scenario(data=dump_scenario(s)) == s  # the resolved scenario runs from anywhere
    # The working directory still comes first: a file of that name there is the one meant.
    (elsewhere / "my.obj").write_bytes((folder / "my.obj").read_bytes())
    assert load_scenario(path).end_effector.object.mesh == "my.obj"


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


# ----------------------------------------------------------------------------------------------
# The scenario reference (issue 13): every field documented, rendered, and docs/scenario.md fresh
# ----------------------------------------------------------------------------------------------
DOCS = Path(__file__).resolve().parents[1] / "docs" / "scenario.md"


def _leaf_fields(schema=Scenario, prefix=""):
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        if dataclasses.is_dataclass(hints[f.name]):
            group = hints[f.name]
            # without a docstring, dataclass makes one of its signature: "CameraParams(distance_m: ..."
            assert not group.__doc__.startswith(group.__name__ + "("), f"{prefix}{f.name}: no docstring"
            yield from _leaf_fields(hints[f.name], prefix + f.name + ".")
        else:
            yield prefix + f.name, hints[f.name], f


LEAVES = list(_leaf_fields())


@pytest.mark.parametrize("key,type_,f", LEAVES, ids=[k for k, _, _ in LEAVES])
def test_every_field_is_documented(key, type_, f):
    """A field added without param(...) (meaning, unit, range) fails here."""
    m = f.metadata
    assert len(m.get("doc", "")) >= 20, f"{key} has no documentation"
    assert "unit" in m, f"{key} states no unit ('' for a pure number)"
    numeric = type_ in (int, float) or type_ in (list[int], list[float], list[list[float]])
    if numeric:
        assert isinstance(m.get("range"), Range), f"{key} states no range"
    elif type_ is bool:
        assert m.get("switch") and m.get("unit") == "", f"{key} (true/false) is not a param switch"
    else:
        # text is a choice among words, or a file (unit "path": checked where it is read)
        assert m.get("choices") or m.get("unit") == "path", f"{key} (text) lists no choices"


def test_reference_lists_every_key_with_its_packaged_default():
    text, md = describe_scenario(), describe_scenario(markdown=True)
    keys = [k for k, _, _ in LEAVES]
    assert [fd.key for fd in scenario_fields()] == keys
    for key in keys:
        assert f"  {key} = " in text, key
        assert f"| `{key}` |" in md, key
    # the default shown is the packaged default.yaml's, not the dataclass's
    assert "end_effector.mount_xyz = [-0.12234, 0.08891, 0.06605]" in text
    assert "initial_joints_deg = [0, 90, -90, 0, 75, 0]" in text
    for mode in ("head_top", "uppermost", "image_point", "tangent_angle", "image_line"):
        assert mode in md
    assert "grey levels (0-255)" in md


def test_docs_scenario_md_is_generated_from_the_code():
    """Regenerate with `tanview scenario --describe --markdown > docs/scenario.md` (make docs)."""
    assert DOCS.read_text() == describe_scenario(markdown=True), (
        "docs/scenario.md is stale: run `tanview scenario --describe --markdown > docs/scenario.md`"
    )


def test_cli_describe_prints_the_reference(capsys):
    assert cli.main(["scenario", "--describe"]) == 0
    assert capsys.readouterr().out == describe_scenario()
    assert cli.main(["scenario", "--describe", "--markdown"]) == 0
    assert capsys.readouterr().out == describe_scenario(markdown=True)


def test_cli_show_prints_the_resolved_scenario_loadable_again(tmp_path, capsys):
    f = tmp_path / "mine.yaml"
    f.write_text("camera: {width: 320, height: 240}\ncontroller: {max_updates: 12}\n")
    assert cli.main(["scenario", "--show", str(f)]) == 0
    shown = capsys.readouterr().out
    again = tmp_path / "shown.yaml"
    again.write_text(shown)
    s = load_scenario(again)
    assert s == load_scenario(f)
    assert (s.camera.width, s.controller.max_updates) == (320, 12)
    # every key is written out, the packaged default's included
    assert "mount_xyz: [-0.12234, 0.08891, 0.06605]" in shown and "kd: 40.0" in shown
    assert yaml.safe_load(shown)["camera"]["fov_y_deg"] == load_scenario().camera.fov_y_deg


def test_dump_round_trips_a_changed_scenario():
    s = load_scenario(data="seed: 7\nimage_noise_std: 2.5\nend_effector: {light_radius: 0.012}")
    assert load_scenario(data=dump_scenario(s)) == s


@pytest.mark.parametrize(
    "argv,word",
    [
        (["scenario"], "--describe"),
        (["scenario", "--show", "--markdown"], "--markdown"),
        (["scenario", "--describe", "--show"], "not allowed"),
    ],
)
def test_cli_scenario_usage_errors(capsys, argv, word):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("tanview: error:") and word in err, err


def test_cli_show_refuses_a_bad_scenario(tmp_path, capsys):
    f = tmp_path / "bad.yaml"
    f.write_text("camera: {distance_m: .nan}\n")
    assert cli.main(["scenario", "--show", str(f)]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and "camera.distance_m" in cap.err and cap.err.count("\n") == 1


def test_range_ends():
    r = Range(0.0, 1.0, lo_open=True)
    assert 1.0 in r and 0.5 in r and 0.0 not in r and 1.5 not in r
    for not_finite in (np.nan, np.inf, -np.inf):
        assert not_finite not in Range()
    assert str(r) == "(0, 1]" and str(Range(0.0)) == "[0, inf)"
