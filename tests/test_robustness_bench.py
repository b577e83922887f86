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


@pytest.mark.parametrize(
    "faults", ["zoom: {t: 1.0, factor: 1.3, duration_s: 0.5}", "camera_bump: {t: 1.0, shift_m: [0.02, -0.01, 0.05]}"]
)
def test_the_light_error_under_a_camera_fault_is_against_the_camera_that_rendered_the_frame(bench, faults):
    """A tracker that follows the lights through a zoom or a bump exactly is 0 px off. Before, the
    truth was projected through the start's camera: zoom_in with noise 5 read 48 px and 17 swaps,
    camera_shift_bump at 1024x576 30 px."""
    import numpy as np

    from tanview_drake.evaluation import ground_truth
    from tanview_drake.sim.scenario import load_scenario
    from tanview_drake.sim.station import camera_at, camera_model

    s = load_scenario(data=f"faults: {{{faults}}}")
    cam = camera_model(s)
    t = np.arange(0.0, 2.5, 1.0 / s.camera.fps)
    q = s.initial_q()
    x = np.tile(np.concatenate([q, np.zeros(6)]), (len(t), 1))
    seen = [ground_truth.true_light_projections(s, camera_at(s, cam, tk), q).ravel() for tk in t]
    uv = np.vstack([seen[:1], seen[:-1]])  # tracker sample k + 1 holds the frame of plant sample k
    valid = np.ones((len(t), len(s.end_effector.lights)))
    worst, swaps = bench.worst_valid_light_error_px(s, cam, uv, valid, x, t)
    assert worst < 1e-6 and swaps == 0
    worst_then, swaps_then = bench.worst_valid_light_error_px(s, cam, uv, valid, x)
    assert worst_then > 1.0 or swaps_then > 0
