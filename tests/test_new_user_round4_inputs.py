"""A new user's bad inputs, round 4: what each showed before it was fixed, as a test that fails if
it comes back. Nothing here runs the strategy; the Meshcat cases render one start frame at most."""

import errno
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tanview_drake.cli import main as cli
from tests.cli_checks import one_line


def _one_line(stderr: str, *words: str) -> str:
    return one_line(stderr, "error", *words)


def _earlier_run(out: Path) -> dict[str, bytes]:
    """An earlier run's files in `out` (names `--force` would clear), and their bytes."""
    out.mkdir()
    files = {"render.json": b'{"earlier": true}\n', "render.png": b"not really a png", "scenario.yaml": b"seed: 3\n"}
    for name, data in files.items():
        (out / name).write_bytes(data)
    return files


def _unchanged(out: Path, files: dict[str, bytes]) -> None:
    assert sorted(p.name for p in out.iterdir()) == sorted(files)
    for name, data in files.items():
        assert (out / name).read_bytes() == data


# ---------------------------------------------------------------------------------------------
# --meshcat where Meshcat cannot listen


@pytest.fixture
def busy_port():
    """A local port something else is listening on."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        yield sock.getsockname()[1]


def test_meshcat_on_a_busy_port_is_refused_before_out_is_touched(tmp_path, capsys, busy_port):
    """Before: a RuntimeError traceback ("Meshcat failed to open a websocket port"), exit 1, after
    --out had been prepared: with --force the earlier run's files were gone, without it a stray
    scenario.yaml blocked the next run."""
    out = tmp_path / "out"
    files = _earlier_run(out)
    argv = ["accuracy", "--camera", "projected", "--runs", "1", "--out", str(out), "--force"]
    assert cli.main([*argv, "--meshcat", "--meshcat-port", str(busy_port)]) == 2
    _one_line(capsys.readouterr().err, "--meshcat", f"port {busy_port}", "the port free")
    _unchanged(out, files)
    fresh = tmp_path / "fresh"
    assert cli.main([*argv[:-3], "--out", str(fresh), "--meshcat", "--meshcat-port", str(busy_port)]) == 2
    assert not fresh.exists()


def test_meshcat_on_a_host_that_is_no_interface_is_refused_before_out_is_touched(tmp_path, capsys):
    out = tmp_path / "out"
    files = _earlier_run(out)
    argv = ["reorient", "--out", str(out), "--force", "--no-replay", "--meshcat", "--meshcat-host", "no such host"]
    assert cli.main(argv) == 2
    _one_line(capsys.readouterr().err, "--meshcat", "'no such host'", "interface of this machine")
    _unchanged(out, files)


# ---------------------------------------------------------------------------------------------
# Files that are not UTF-8, and a directory given as a sweep spec


@pytest.mark.parametrize(
    ("data", "where"),
    [
        ("camera: {width: 800, height: 600}  # café\n".encode("latin-1"), "byte 0xe9 at line 1, column 41"),
        (b"seed: 3\n# r\xe9sum\xe9\n", "byte 0xe9 at line 2, column 4"),
        ("seed: 3\n".encode("utf-16"), "byte 0xff at line 1, column 1"),
    ],
)
def test_a_scenario_not_in_utf8_names_the_line_and_column(tmp_path, capsys, data, where):
    """Before: "'utf-8' codec can't decode byte 0xe9 in position 39: invalid continuation byte",
    a byte offset no editor shows and no word of what to do."""
    path = tmp_path / "s.yaml"
    path.write_bytes(data)
    assert cli.main(["scenario", "--show", str(path)]) == 2
    _one_line(capsys.readouterr().err, "s.yaml", "not UTF-8", where, "save it as UTF-8")


def test_a_sweep_spec_not_in_utf8_names_the_line_and_column(tmp_path, capsys):
    spec = tmp_path / "spec.yaml"
    text = "runs_per_cell: 1  # première\ngrids:\n  - name: n\n    axes:\n      - {field: noise_px, values: [0.1]}\n"
    spec.write_bytes(text.encode("latin-1"))
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out)]) == 2
    _one_line(capsys.readouterr().err, "spec.yaml", "not UTF-8", "byte 0xe8 at line 1, column 26")
    assert not out.exists()


def test_a_utf8_scenario_with_accents_still_loads(tmp_path, capsys):
    path = tmp_path / "s.yaml"
    path.write_text("# caméra à 4 m\ncamera: {distance_m: 4.0, far_m: 7.0}\n", encoding="utf-8")
    assert cli.main(["scenario", "--show", str(path)]) == 0
    assert "distance_m: 4.0" in capsys.readouterr().out


def test_a_directory_as_the_sweep_spec_is_not_said_to_be_missing(tmp_path, capsys):
    """Before: "sweep spec not found: DIR" for a directory that is there (a sweep's --out given in
    the spec's place)."""
    assert cli.main(["sweep", str(tmp_path)]) == 2
    _one_line(capsys.readouterr().err, str(tmp_path), "is a directory, not a YAML file")


# ---------------------------------------------------------------------------------------------
# The benchmarks' options

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.mark.parametrize(
    ("script", "argv", "words"),
    [
        # ZeroDivisionError after the plant's timing
        ("bench_trials.py", ["--runs", "0", "--no-rendered"], ["--runs", "whole number >= 1"]),
        # a ScenarioError traceback from a worker process
        ("bench_trials.py", ["--width", "0", "--no-rendered"], ["camera.width"]),
        # a whole exploration run, then a TypeError
        ("bench_explore.py", ["--range", "-5"], ["--range", "(0, 180]"]),
        ("bench_explore.py", ["--width", "3", "--height", "3"], ["visible at the start pose"]),
        # Drake's "condition 'boundary_time >= context_->get_time()' failed"
        ("bench_pipeline.py", ["--seconds", "-1"], ["--seconds", "> 0"]),
        # ValueError / ZeroDivisionError tracebacks
        ("bench_light_centroid.py", ["--size", "abc"], ["--size", "WIDTHxHEIGHT"]),
        ("bench_light_centroid.py", ["--size", "0x0", "--renderer", "vtk"], ["camera.width"]),
        # exit 0 with a table of zeros
        ("bench_tracker_lod.py", ["--poses", "0"], ["--poses"]),
        # the unknown name dropped in silence, the known one run
        ("bench_faults.py", ["--only", "zoom_in", "no_such_fault"], ["no_such_fault", "zoom_in"]),
    ],
)
def test_a_benchmark_refuses_a_bad_option_in_one_line(script, argv, words):
    proc = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), *argv], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert "Traceback" not in proc.stderr and len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"{script.removesuffix('.py')}: error: ")
    for w in words:
        assert w in lines[0], f"{w!r} not in {lines[0]!r}"


# ---------------------------------------------------------------------------------------------
# A full disk


def test_a_result_file_on_a_full_disk_is_one_line_naming_it(tmp_path):
    """Before: `tanview render --out` on a full tmpfs ended in an OSError traceback (exit 1)."""
    from tanview_drake.experiments import outputs

    earlier = outputs.write_json(tmp_path / "render.json", {"earlier": True})

    def full(f):
        f.write(b"{")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(outputs.OutputError, match=r"cannot write .*render\.json: No space left on device"):
        outputs._atomic(tmp_path / "render.json", full)
    assert earlier.read_text().startswith("{\n") and '"earlier": true' in earlier.read_text()
    assert [p.name for p in tmp_path.iterdir()] == ["render.json"]  # no temporary left


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_stdout_on_a_full_disk_is_one_line():
    """Before: `tanview scenario --describe > /dev/full` (`make docs` on a full disk) was a
    traceback."""
    code = "import sys; from tanview_drake.cli.main import main; sys.exit(main(sys.argv[1:]))"
    with open("/dev/full", "w") as full:
        proc = subprocess.run(
            [sys.executable, "-c", code, "scenario", "--describe"], stdout=full, stderr=subprocess.PIPE, text=True
        )
    assert proc.returncode == 2
    assert proc.stderr.strip() == "tanview: error: cannot write the standard output: No space left on device"


@pytest.mark.parametrize("uri", ["http://example.com/x.obj", "https://example.com/dir/bunny.stl", "file:///tmp/x.obj"])
def test_a_mesh_given_as_a_url_is_named_as_one(tmp_path, capsys, uri):
    """Before: "mesh file not found: http:/example.com/x.obj" (Path() collapsed the scheme's "//"),
    as if the file were missing rather than the kind of source unsupported."""
    path = tmp_path / "s.yaml"
    path.write_text(f"end_effector:\n  object: {{kind: mesh, mesh: '{uri}'}}\n")
    assert cli.main(["scenario", "--show", str(path)]) == 2
    _one_line(capsys.readouterr().err, uri, "is not a mesh source", "download the file and give its path")
