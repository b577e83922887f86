"""A new user's bad inputs, round 4: what each showed before it was fixed, as a test that fails if
it comes back. Nothing here runs the strategy; the Meshcat cases render one start frame at most."""

import socket
from pathlib import Path

import pytest

from tanview_drake.cli import main as cli


def _one_line(stderr: str, *words: str) -> str:
    lines = stderr.strip().splitlines()
    assert "Traceback" not in stderr
    assert len(lines) == 1 and lines[0].startswith("tanview: error: "), stderr
    for w in words:
        assert w in lines[0], f"{w!r} not in {lines[0]!r}"
    return lines[0]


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
