"""benchmarks/bench_robustness.py runs a user's own scenario files against issue 10's targets
(`--scenario FILE ...`): the files it is given are the runs, each named by its stem, and a
missing or invalid file, an unknown `--only` name or no worker is refused in one line, exit 2,
before anything renders."""

import importlib.util
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_robustness.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_robustness", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def write(path: Path, text: str) -> str:
    path.write_text(text)
    return str(path)


def test_scenario_files_are_the_runs(bench, tmp_path):
    a = write(tmp_path / "noisy_small.yaml", "camera: {width: 320, height: 240}\nimage_noise_std: 8.0\n")
    b = write(tmp_path / "roll.yaml", "camera: {roll_deg: 4.0}\n")
    jobs = bench.select_jobs([a, b], None)
    assert jobs == [("noisy_small", a), ("roll", b)]
    assert bench.select_jobs([a, b], ["roll"]) == [("roll", b)]
    # without files, the family and the default, as before
    family = bench.select_jobs(None, None)
    assert family[0] == ("default", None) and len(family) == 1 + len(list(bench.FAMILY.glob("*.yaml")))


def test_repeated_stems_are_named_by_path(bench, tmp_path):
    (tmp_path / "x").mkdir()
    a = write(tmp_path / "s.yaml", "seed: 3\n")
    b = write(tmp_path / "x" / "s.yaml", "seed: 4\n")
    names = [name for name, _ in bench.select_jobs([a, b], None)]
    assert names == [a, b]


def test_a_users_noise_8_scenario_gets_the_noise_target(bench):
    assert bench.target_deg("my_setup", 8.0) == 0.3
    assert bench.target_deg("my_setup", 5.0) == 0.2


@pytest.mark.parametrize(
    ("text", "args", "says"),
    [
        (None, ["--scenario", "/nonexistent/setup.yaml"], "no such file"),
        ("camera: {width: -5}\n", ["--scenario", "{f}"], "camera.width"),
        ("camera: {widht: 640}\n", ["--scenario", "{f}"], "widht"),
        ("seed: 1\n", ["--scenario", "{f}", "--only", "nothere"], "nothere"),
        (None, ["--only", "noise_88"], "noise_88"),
        (None, ["--workers", "0"], "--workers"),
    ],
)
def test_bad_input_is_one_line_exit_2(bench, tmp_path, capsys, text, args, says):
    f = write(tmp_path / "setup.yaml", text) if text is not None else ""
    assert bench.main([a.format(f=f) for a in args]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("bench_robustness: error:") and says in lines[0], captured.err
    assert captured.out == ""


def row(name: str, noise: float, tp: float, light: float, converged: bool = True) -> dict:
    return {
        "name": name,
        "noise": noise,
        "converged": converged,
        "reason": "" if converged else "Steps 4-7 did not converge",
        "updates": 14,
        "tp_err_deg": tp,
        "servo_tp_err_deg": tp,
        "step8_turn_deg": -8.7,
        "step3_err_deg": 0.05,
        "step3_sigma_deg": 0.04,
        "light_err_px": light,
        "swaps": 0,
        "wall_s": 30.0,
    }


def test_table_flags_each_target(bench):
    lines = bench.table(
        [
            row("within", 0.0, 0.19, 0.19),
            row("noisy_within", 8.0, 0.25, 0.1),
            row("tangent_plane", 5.0, 0.25, 0.1),
            row("light", 0.0, 0.1, 0.21),
            row("stopped", 0.0, 0.1, 0.1, converged=False),
        ]
    ).splitlines()[2:]
    missed = {line.split()[0] for line in lines if "misses a target" in line}
    assert missed == {"tangent_plane", "light", "stopped"}
    assert "did not converge" in next(line for line in lines if line.startswith("stopped"))
