"""A new user's bad inputs, round 6: what each showed before it was fixed, as a test that fails if
it comes back. Nothing here runs the strategy; one case renders the start frame."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from tanview_drake.cli import main as cli
from tanview_drake.experiments.sweep import SpecError, expand, load_spec
from tanview_drake.sim.scenario import ScenarioError, load_scenario
from tanview_drake.sim.scenario_checks import check_object_scale
from tests.cli_checks import one_line

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _earlier_run(out: Path) -> dict[str, bytes]:
    out.mkdir()
    files = {"summary.json": b'{"earlier": true}\n', "scenario.yaml": b"seed: 3\n"}
    for name, data in files.items():
        (out / name).write_bytes(data)
    return files


# ---------------------------------------------------------------------------------------------
# YAML a researcher writes: merge keys, a second document


def test_a_merge_key_is_read_as_yaml_and_drake_read_it():
    """Before: "could not determine a constructor for the tag 'tag:yaml.org,2002:merge'", for
    standard YAML that yaml_load_typed reads; the mapping's own keys override the merged ones."""
    s = load_scenario(data="controller:\n  <<: {period_s: 1.5, max_updates: 25}\n  max_updates: 20\n")
    assert s.controller.period_s == 1.5 and s.controller.max_updates == 20


def test_a_key_given_twice_beside_a_merge_key_is_still_refused():
    with pytest.raises(ScenarioError, match="key 'max_updates' given twice"):
        load_scenario(data="controller:\n  <<: {period_s: 1.5}\n  max_updates: 20\n  max_updates: 21\n")


def test_a_sweep_spec_with_a_merge_key_expands_both_grids(tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        "runs_per_cell: 1\ngrids:\n  - name: g\n    axes:\n      - &ax {field: noise_px, values: [0.1]}\n"
        "  - name: h\n    axes:\n      - <<: *ax\n        values: [0.2]\n"
    )
    trials = expand(load_spec(str(spec)))
    assert [dict(t.settings) for t in trials] == [{"noise_px": 0.1}, {"noise_px": 0.2}]


@pytest.mark.parametrize("command", ["render", "sweep"])
def test_a_second_yaml_document_is_named_as_one(tmp_path, capsys, command):
    """Before: "not valid YAML at line 2, column 1: but found another document" (a scenario), and
    "not valid YAML at line 2, column 1" with no reason at all (a sweep spec)."""
    f = tmp_path / "two.yaml"
    f.write_text("seed: 1\n---\nseed: 2\n")
    argv = ["render", "--scenario", str(f), "--out", str(tmp_path / "o")] if command == "render" else ["sweep", str(f)]
    assert cli.main(argv) == 2
    one_line(capsys.readouterr().err, "error", "line 2, column 1", "a second YAML document", "---")


def test_a_sweep_spec_says_which_key_is_given_twice(tmp_path, capsys):
    f = tmp_path / "spec.yaml"
    f.write_text("runs_per_cell: 1\nruns_per_cell: 2\ngrids: []\n")
    assert cli.main(["sweep", str(f)]) == 2
    one_line(capsys.readouterr().err, "error", "line 2", "key 'runs_per_cell' given twice (line 1 and line 2)")


# ---------------------------------------------------------------------------------------------
# Sweep specs


def _spec(tmp_path, axes: str) -> str:
    f = tmp_path / "spec.yaml"
    f.write_text(f"runs_per_cell: 1\ngrids:\n  - name: g\n    axes:\n{axes}")
    return str(f)


def test_a_value_listed_twice_on_an_axis_is_refused(tmp_path):
    """Before: two cells of one setting ran; the table showed one of them with half the runs
    (2 trials finished, the cell's n 1)."""
    with pytest.raises(SpecError, match="axis 'noise_px' lists the value 0.1 twice.*runs_per_cell"):
        expand(load_spec(_spec(tmp_path, "      - {field: noise_px, values: [0.1, 0.2, 0.1]}\n")))


def test_an_axis_given_twice_is_named(tmp_path):
    """Before: "grid 'g' has an axis twice", without saying which."""
    axes = "      - {field: noise_px, values: [0.1]}\n      - {field: noise_px, values: [0.2]}\n"
    with pytest.raises(SpecError, match="grid 'g' has the axis 'noise_px' twice"):
        expand(load_spec(_spec(tmp_path, axes)))


def test_distinct_values_still_expand(tmp_path):
    trials = expand(load_spec(_spec(tmp_path, "      - {field: noise_px, values: [0.1, 0.2]}\n")))
    assert len(trials) == 2


# ---------------------------------------------------------------------------------------------
# Meshes


# A cube 0.5 units on a side, in a file of the test's own (the packaged meshes need pybullet, an
# optional extra that a clean install does not have).
_CUBE_OBJ = "".join(f"v {x} {y} {z}\n" for x in (-0.25, 0.25) for y in (-0.25, 0.25) for z in (-0.25, 0.25)) + (
    "f 1 2 4 3\nf 5 7 8 6\nf 1 5 6 2\nf 3 4 8 7\nf 1 3 7 5\nf 2 6 8 4\n"
)


def _cube_at_scale(tmp_path, scale):
    mesh = tmp_path / "cube.obj"
    mesh.write_text(_CUBE_OBJ)
    return load_scenario(data=f"end_effector: {{object: {{kind: mesh, mesh: {mesh}, scale: {scale}}}}}")


def test_a_mesh_scale_above_one_is_not_asked_about_millimetres_at_a_larger_scale(tmp_path):
    """Before, at scale 1000 (metres from millimetres turned the wrong way): "are the mesh's units
    millimetres (scale 1), ...", a scale that still enlarges the file's units."""
    with pytest.raises(ScenarioError) as info:
        check_object_scale(_cube_at_scale(tmp_path, 1000))
    text = str(info.value)
    assert "1000 enlarges the mesh" in text and "millimetres takes scale 0.001" in text
    assert "(scale 1)" not in text


def test_a_scale_of_ten_is_said_to_enlarge_the_mesh_too(tmp_path):
    with pytest.raises(ScenarioError, match="enlarges"):
        check_object_scale(_cube_at_scale(tmp_path, 10))


@pytest.mark.parametrize(
    ("name", "data", "words"),
    [
        # "mesh empty.obj has no triangles", as for a file with vertices and no faces
        ("empty.obj", b"", ["empty.obj is an empty file (0 bytes)"]),
        # "cannot read mesh bad.ply: list index out of range"
        ("bad.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nthis is garbage\n", ["not a valid PLY file"]),
    ],
)
def test_a_mesh_file_that_is_no_mesh_says_what_it_is(tmp_path, capsys, name, data, words):
    (tmp_path / name).write_bytes(data)
    f = tmp_path / "s.yaml"
    f.write_text(f"end_effector: {{object: {{kind: mesh, mesh: {name}}}}}\n")
    assert cli.main(["render", "--scenario", str(f), "--out", str(tmp_path / "o")]) == 2
    one_line(capsys.readouterr().err, "error", "end_effector.object.mesh", *words)
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------------------------------------
# A start whose lights are cut


def test_lights_cut_at_the_start_are_named_and_not_blamed_on_the_light_intensity(tmp_path, capsys):
    """Joints 4-6 at 30, 60, -30 deg: the head's limb cuts light 2 and light 3 is inside the
    forearm, the three others whole. Before: "2 of the 5 lights are not saturated discs (their
    brightness falls off towards the rim, median fill 1.00 of a disc) under
    camera.light_intensity 3: raise it"."""
    f = tmp_path / "s.yaml"
    f.write_text("initial_joints_deg: [0, 90, -90, 30, 60, -30]\n")
    out = tmp_path / "out"
    files = _earlier_run(out)
    assert cli.main(["reorient", "--scenario", str(f), "--out", str(out), "--force"]) == 2
    err = capsys.readouterr().err
    line = one_line(
        "\n".join(x for x in err.splitlines() if not x.startswith("tanview: warning:")),
        "error",
        "Step 1 measures 0 whole lights",
        "2 of the 5 lights render as part discs",
        "lights[2] at (",
        "lights[3] at (",
        "the other 3 are too few",
        "initial_joints_deg",
    )
    assert "light_intensity" not in line
    assert {p.name: p.read_bytes() for p in out.iterdir()} == files


def test_render_of_a_start_the_run_refuses_says_why(tmp_path, capsys):
    """Before: `tanview render` printed "RMS tracking error nan px over 0/5 lights" and the
    verdict "0/4 tracked", and nothing said why (the frame is still rendered and written)."""
    f = tmp_path / "s.yaml"
    f.write_text("initial_joints_deg: [0, 90, -90, 30, 60, -30]\n")
    assert cli.main(["render", "--scenario", str(f), "--out", str(tmp_path / "o")]) == 0
    captured = capsys.readouterr()
    assert "RMS tracking error nan" not in captured.out and "no light tracked over 0/5 lights" in captured.out
    notes = [x for x in captured.err.splitlines() if x.startswith("tanview: note:")]
    assert len(notes) == 1 and "refuse this start" in notes[0] and "lights[2] at (" in notes[0]
    assert (tmp_path / "o" / "render.png").is_file()


# ---------------------------------------------------------------------------------------------
# The benchmarks' options


def _bench(name: str):
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(BENCHMARKS))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCHMARKS))
    return module


@pytest.mark.parametrize("name", ["bench_robustness", "bench_faults"])
@pytest.mark.parametrize("workers", ["0", "99"])
def test_benchmark_workers_are_bounded_as_tanviews(capsys, name, workers):
    """Before: --workers 99 was accepted (99 rendering processes on 2 cores), where tanview
    refuses more than 4 per core."""
    from tanview_drake.experiments.workers import max_workers

    assert _bench(name).main(["--workers", workers, "--only", "zoom_in" if name == "bench_faults" else "default"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{name}: error: --workers must be a whole number in [1, ")
    assert f"[1, {max_workers()}], got {workers}" in lines[0]
    assert captured.out == ""


@pytest.mark.parametrize("noise", ["300", "-1"])
def test_bench_pipeline_noise_is_bounded_by_the_8_bit_range(noise):
    """Before: --noise 300 ran; --noise -1 exited 1, not 2, as "bench: error: ..."."""
    proc = subprocess.run(
        [sys.executable, str(BENCHMARKS / "bench_pipeline.py"), "--noise", noise],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stdout == "" and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines == [f"bench_pipeline: error: --noise must be a finite number of grey levels in [0, 255], got {noise}"]
