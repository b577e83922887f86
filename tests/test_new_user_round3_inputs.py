"""A new user's objects, old scenarios and help, round 3: what each showed before it was fixed, as
a test that fails if it comes back. Meshes are made here with trimesh (small icospheres: their
smoothing takes a second); nothing here renders a run."""

from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from tanview_drake.cli import main as cli
from tanview_drake.sim import objects, scenario_checks
from tanview_drake.sim.scenario import RENAMED_KEYS, ScenarioError, load_scenario
from tests.cli_checks import one_line as _one_line

POINT = "contour_point: {mode: image_point, point_px: [319, 214.5]}\n"


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TANVIEW_CACHE", str(tmp_path / "cache"))


def _sphere(offset=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    """A 0.09 m sphere whose top is at p = (0, 0, 0.155), as *Mounting your own object* places one."""
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.09)
    m.apply_translation(np.array([0.0, 0.0, 0.065]) + np.asarray(offset))
    return m


def _scenario(tmp_path, mesh: str, extra: str = "") -> str:
    path = tmp_path / "s.yaml"
    path.write_text(f'end_effector:\n  object: {{kind: mesh, mesh: "{mesh}"}}\n' + POINT + extra)
    return str(path)


# ---------------------------------------------------------------------------------------------
# A mesh whose file's origin is far from its vertices


@pytest.mark.parametrize("offset", [(5.0, -3.0, 2.0), (0.0, -4.0, 0.0)])
def test_a_mesh_far_from_its_origin_is_refused_with_the_xyz_that_centres_it(tmp_path, capsys, offset):
    """Before: "not in the image ... (check end_effector.mount_xyz, end_effector.object.xyz,
    camera.*)", or, displaced along the optical ray, "camera.far_m cuts the object", with no word
    of the mesh's own origin."""
    _sphere(offset).export(tmp_path / "far.obj")
    assert cli.main(["scenario", "--show", _scenario(tmp_path, str(tmp_path / "far.obj"))]) == 2
    line = _one_line(capsys.readouterr().err, "error", "from O's origin", "end_effector.object.xyz")
    want = [-o for o in offset]
    xyz = [float(v) for v in line.split("end_effector.object.xyz [")[1].split("]")[0].split(",")]
    assert np.allclose(xyz, np.array(want) - [0, 0, 0.065], atol=2e-3)


def test_the_mesh_placed_back_by_object_xyz_passes(tmp_path):
    _sphere((5.0, -3.0, 2.0)).export(tmp_path / "far.obj")
    far = Path(_scenario(tmp_path, str(tmp_path / "far.obj")))
    with pytest.raises(ScenarioError, match="object.xyz"):
        scenario_checks.check_scenario(load_scenario(far))
    path = tmp_path / "placed.yaml"
    path.write_text(far.read_text().replace("kind: mesh,", "kind: mesh, xyz: [-5.0, 3.0, -2.0],"))
    s = scenario_checks.check_scenario(load_scenario(path))
    assert scenario_checks._far_mesh_hint(s) == ""


def test_a_mesh_near_its_origin_gets_no_hint(tmp_path):
    _sphere().export(tmp_path / "near.obj")
    s = load_scenario(_scenario(tmp_path, str(tmp_path / "near.obj")))
    assert scenario_checks._far_mesh_hint(s) == ""


# ---------------------------------------------------------------------------------------------
# Inverted normals and degenerate faces load as the clean mesh


def test_inverted_normals_and_degenerate_faces_give_the_clean_mesh(tmp_path):
    """Both converged as the clean sphere did (0.311 deg, the same run to the digit): kept so."""
    clean = _sphere()
    inverted = clean.copy()
    inverted.invert()
    inverted.export(tmp_path / "inverted.stl")
    faces = np.vstack([clean.faces, [[0, 0, 1], [2, 2, 2]], clean.faces[:5]])
    trimesh.Trimesh(clean.vertices, faces, process=False).export(tmp_path / "degenerate.obj")
    for name in ("inverted.stl", "degenerate.obj"):
        m = objects.load_raw_mesh(tmp_path / name)
        assert len(m.faces) == len(clean.faces)
        assert m.is_winding_consistent and m.volume > 0  # outward normals
        assert m.volume == pytest.approx(clean.volume, rel=1e-6)


# ---------------------------------------------------------------------------------------------
# What a mesh file holds that the run does not use, or that makes it slow


def test_an_obj_with_materials_says_they_are_not_used(tmp_path):
    """Before: a textured OBJ (mtllib, map_Kd) ran in object_rgba with nothing said."""
    m = _sphere()
    m.visual = trimesh.visual.TextureVisuals(
        uv=np.random.default_rng(0).random((len(m.vertices), 2)),
        image=Image.new("RGB", (8, 8), (200, 30, 30)),
    )
    m.export(tmp_path / "tex.obj")
    assert "mtllib" in (tmp_path / "tex.obj").read_text()
    s = load_scenario(_scenario(tmp_path, str(tmp_path / "tex.obj")))
    (line,) = scenario_checks.mesh_warnings(s)
    assert "tex.obj" in line and "object_rgba" in line
    _sphere().export(tmp_path / "plain.obj")
    assert scenario_checks.mesh_warnings(load_scenario(_scenario(tmp_path, str(tmp_path / "plain.obj")))) == []


def test_a_mesh_beyond_the_subdivision_bound_is_said_to_be_slow(tmp_path, monkeypatch):
    _sphere().export(tmp_path / "plain.obj")
    s = load_scenario(_scenario(tmp_path, str(tmp_path / "plain.obj")))
    faces = len(objects.object_mesh(s).faces)
    assert scenario_checks.mesh_warnings(s) == []
    monkeypatch.setattr(objects, "SLOW_FACES", faces - 1)
    (line,) = scenario_checks.mesh_warnings(s)
    assert f"{faces} triangles" in line and "decimate" in line


# ---------------------------------------------------------------------------------------------
# A scenario from an older version, and typos


@pytest.mark.parametrize(
    "text,words",
    [
        ("occlusion: {duration_s: 1.0}\n", ["unknown key 'occlusion'", "renamed to faults.occlusion"]),
        ("faults: {occlusion: {light: 2}}\n", ["'faults.occlusion.light'", "faults.occlusion.lights", "[2]"]),
        ("camera: {distnace_m: 3.0}\n", ["unknown key 'camera.distnace_m'", "did you mean 'camera.distance_m'"]),
        ("camra: {width: 320}\n", ["did you mean 'camera'"]),
        ("camera: {zoom: 2}\n", ["unknown key 'camera.zoom'", "(camera keys:", "fov_y_deg"]),
        ("end_effector: {mesh: my.obj}\n", ["unknown key 'end_effector.mesh'", "it is 'end_effector.object.mesh'"]),
        ("camera: {tolerance: 0.001}\n", ["it is 'controller.tolerance'"]),
        ("renderer: gl\n", ["it is 'camera.renderer'"]),
        ("end_effector: {object: my.stl}\n", ["must be a mapping of keys (kind, mesh,", "{kind: mesh, mesh: my.stl}"]),
        ("end_effector: {object: {mesh: my.stl}}\n", ["kind is ellipsoids, which ignores it", "add `kind: mesh`"]),
    ],
)
def test_an_old_or_misspelt_key_names_its_new_or_nearest_name(tmp_path, capsys, text, words):
    """Before: "unknown key 'occlusion'" and nothing else: the user of a scenario from an older
    version had to find the new name in the reference."""
    path = tmp_path / "old.yaml"
    path.write_text(text)
    out = tmp_path / "out"
    assert cli.main(["reorient", "--scenario", str(path), "--out", str(out)]) == 2
    _one_line(capsys.readouterr().err, "error", *words)
    assert not out.exists()


def test_every_renamed_key_names_a_key_that_exists():
    from tanview_drake.sim.scenario import describe_scenario

    reference = describe_scenario(markdown=True)
    for new in RENAMED_KEYS.values():
        assert f"`{new.split()[0].rstrip(',')}" in reference, new


# ---------------------------------------------------------------------------------------------
# --help


@pytest.mark.parametrize("command", ["render", "reorient", "fig4", "accuracy", "explore", "sweep"])
def test_each_command_help_says_what_it_does_writes_and_returns(capsys, command):
    """Before: `tanview reorient --help` listed the options and nothing else: not what the run
    does, how long it takes, what it writes or what its exit code means."""
    with pytest.raises(SystemExit) as done:
        cli.main([command, "--help"])
    assert done.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "Exit 0" in text and "2 bad input" in text
    assert ".json" in text  # what it writes
    assert "min" in text.lower() or "seconds" in text  # how long it takes


def test_sweep_help_shows_the_spec_format(capsys):
    with pytest.raises(SystemExit):
        cli.main(["sweep", "--help"])
    text = capsys.readouterr().out
    for word in ("runs_per_cell", "grids:", "range: {start", "step", "tanview scenario --describe"):
        assert word in text


# ---------------------------------------------------------------------------------------------
# A truncated STL; a mesh given as the scenario


def test_a_binary_stl_cut_short_says_so(tmp_path, capsys):
    """Before: "cannot read mesh ...: No module named 'charset_normalizer'" (trimesh's ASCII reader)."""
    _sphere().export(tmp_path / "whole.stl")
    data = (tmp_path / "whole.stl").read_bytes()
    (tmp_path / "cut.stl").write_bytes(data[:3000])
    assert cli.main(["scenario", "--show", _scenario(tmp_path, str(tmp_path / "cut.stl"))]) == 2
    _one_line(capsys.readouterr().err, "error", "binary STL cut short", f"{len(data)} bytes", "has 3000")
    assert len(objects.load_raw_mesh(tmp_path / "whole.stl").faces) == len(_sphere().faces)


@pytest.mark.parametrize("name", ["my object.stl", "my object.obj"])
def test_a_mesh_given_as_the_scenario_says_where_it_goes(tmp_path, capsys, name):
    """Before: "'utf-8' codec can't decode byte 0xd2 ..." (STL), "the scenario (its YAML root) must be
    a mapping of keys, got 'v -0.047 ...'" (OBJ)."""
    _sphere().export(tmp_path / name)
    out = tmp_path / "out"
    assert cli.main(["reorient", "--scenario", str(tmp_path / name), "--out", str(out)]) == 2
    _one_line(capsys.readouterr().err, "error", "is a mesh, not a scenario", "end_effector", f"mesh: {name}")
    assert not out.exists()


# ---------------------------------------------------------------------------------------------
# Ctrl-C in a single run


def test_ctrl_c_in_a_run_says_what_it_left_and_how_to_start_again(tmp_path, capsys, monkeypatch):
    """Before: "tanview: interrupted", then the same command was refused for "another run's files
    (scenario.yaml)" with no word that they were the interrupted run's."""
    from tanview_drake.cli import commands

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(commands, "start_frame_checked", lambda s, camera=None: None)
    monkeypatch.setattr(commands, "reorient_and_report", interrupted)
    out = tmp_path / "out"
    assert cli.main(["reorient", "--out", str(out), "--no-replay"]) == 130
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("tanview: interrupted; ") and str(out) in line
    assert "scenario.yaml" in line and "--force" in line
    # --force then replaces them, as the note says.
    assert cli.main(["reorient", "--out", str(out), "--no-replay", "--force"]) == 130


# ---------------------------------------------------------------------------------------------
# Numbers written as a researcher types them


@pytest.mark.parametrize(
    "text,words",
    [
        ("camera: {distance_m: 3000 mm}\n", ["camera.distance_m", "'3000 mm'", "write the number alone, in m"]),
        ("camera: {fov_y_deg: 10°}\n", ["'10°'", "in deg (the key's unit)"]),
        ('camera: {distance_m: "3"}\n', ["write it without quotes (3)"]),
        ("camera:\n\twidth: 320\n", ["line 2, column 1", "never tabs"]),
    ],
)
def test_a_number_with_its_unit_quotes_or_tabs_says_how_to_write_it(tmp_path, capsys, text, words):
    """Before: "must be float, got '3000 mm'" (a hint to write 3000 would have meant 3 km) and
    "found character '\\t' that cannot start any token"."""
    path = tmp_path / "s.yaml"
    path.write_text(text)
    assert cli.main(["scenario", "--show", str(path)]) == 2
    _one_line(capsys.readouterr().err, "error", *words)


def test_a_mesh_in_inches_suggests_the_inch_scale_and_says_its_size(tmp_path, capsys):
    """Before: "is 12.3 m across" (its box's diagonal) and only millimetres or centimetres."""
    m = trimesh.creation.icosphere(subdivisions=3, radius=3.54)  # a 0.18 m sphere, in inches
    m.export(tmp_path / "inches.stl")
    assert cli.main(["scenario", "--show", _scenario(tmp_path, str(tmp_path / "inches.stl"))]) == 2
    line = _one_line(capsys.readouterr().err, "error", "inches (scale 0.0254)", "diagonal")
    across = float(line.split("end_effector.object is ")[1].split(" m across")[0])
    assert across == pytest.approx(2 * 3.54, rel=0.05)  # Loop subdivision shrinks a coarse mesh a little


def test_a_large_mesh_says_before_its_first_smoothing_that_it_takes_a_while(tmp_path, capsys, monkeypatch):
    """Before: a 48 MB STL (960 000 triangles) kept `tanview scenario --show` silent for 52 s."""
    _sphere().export(tmp_path / "big.stl")
    monkeypatch.setattr(objects, "SLOW_SOURCE_BYTES", (tmp_path / "big.stl").stat().st_size - 1)
    path = _scenario(tmp_path, str(tmp_path / "big.stl"))
    assert cli.main(["scenario", "--show", path]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("tanview: note: smoothing big.stl")
    assert "for the first time" in err[0]
    assert cli.main(["scenario", "--show", path]) == 0  # now cached: nothing to say
    assert capsys.readouterr().err == ""
