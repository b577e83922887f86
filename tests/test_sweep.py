"""`tanview sweep` (experiments/sweep.py): a 2×2 sweep, 2 runs per cell, projected camera, gives
the same per-trial results on the local pool and on a Dask LocalCluster; a sweep interrupted
part-way and resumed gives the same table as an uninterrupted one; a trial that raises or whose
worker dies is recorded as failed and the sweep goes on; bad specs exit 2 with one line and
write nothing. The trials are cut short (4 control updates, short sweeps) to keep this fast: the
engine is under test here, not the strategy."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tanview_drake.cli import main as cli
from tanview_drake.experiments import sweep
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import camera_model

SMALL = """\
scenario:
  controller: {max_updates: 4}
  strategy: {sweep_duration_s: 1.0, settle_s: 0.2}
experiment: {camera_mode: projected, perturbation_deg: 10.0}
runs_per_cell: 2
seed: 3
grids:
  - name: g
    axes:
      - {field: noise_px, values: [0.0, 0.2]}
      - {field: residual, values: [signed, paper]}
"""
ROOT = Path(__file__).resolve().parents[1]


def _cells(summary: dict) -> list:
    return summary["cells"]


def _results(out: Path) -> dict:
    return {k: r["result"] for k, r in sweep.read_results(out / sweep.RESULTS_NAME).items()}


@pytest.fixture(scope="module")
def small_spec(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "small.yaml"
    path.write_text(SMALL)
    return path


@pytest.fixture(scope="module")
def reference(small_spec, tmp_path_factory):
    """The uninterrupted sweep on a local pool of 2 workers, through the command line."""
    out = tmp_path_factory.mktemp("reference")
    assert cli.main(["sweep", str(small_spec), "--workers", "2", "--out", str(out)]) == 0
    return out, json.loads((out / sweep.SUMMARY_NAME).read_text())


def test_local_sweep_records_every_trial_and_draws_figures(reference, small_spec):
    out, summary = reference
    trials = sweep.expand(sweep.load_spec(str(small_spec)))
    records = sweep.read_results(out / sweep.RESULTS_NAME)
    assert len(trials) == 8 and set(records) == {t.key for t in trials}
    assert all(r["status"] == "ok" for r in records.values())
    assert [c["n"] for c in summary["cells"]] == [2, 2, 2, 2]
    # The summary is the records' statistics, cell by cell.
    for c in summary["cells"]:
        je = [r["result"]["joint_error_deg"] for r in records.values() if r["cell"] == c["cell"]]
        assert c["median_joint_error_deg"] == pytest.approx(float(np.median(je)))
    # Each trial's own seed: different runs of a cell start from different poses.
    starts = {tuple(r["result"]["start_joints_deg"]) for r in records.values()}
    assert len(starts) == 8
    assert (out / "sweep_g.png").stat().st_size > 10_000


def test_dask_cluster_gives_the_same_per_trial_results(reference, small_spec, tmp_path):
    distributed = pytest.importorskip("distributed", reason="Dask distributed not installed (tanview_drake[cluster])")
    out_ref, _ = reference
    with distributed.LocalCluster(
        host="127.0.0.1", n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        rc = cli.main(["sweep", str(small_spec), "--scheduler", cluster.scheduler_address, "--out", str(tmp_path)])
    assert rc == 0
    assert _results(tmp_path) == _results(out_ref)
    workers = {r["worker"] for r in sweep.read_results(tmp_path / sweep.RESULTS_NAME).values()}
    assert len(workers) == 1 and not workers & {
        r["worker"] for r in sweep.read_results(out_ref / sweep.RESULTS_NAME).values()
    }


def test_resume_after_ctrl_c_gives_the_uninterrupted_table(reference, small_spec, tmp_path):
    _, ref_summary = reference
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [
        sys.executable,
        "-m",
        "tanview_drake.cli.main",
        "sweep",
        str(small_spec),
        "--workers",
        "1",
        "--out",
        str(tmp_path),
    ]
    # As a terminal's Ctrl-C reaches it: a job started in the background by a non-interactive shell
    # (`make test &`, CI runners) inherits SIGINT ignored, and Python then never raises
    # KeyboardInterrupt, so the sweep would run to its end.
    proc = subprocess.Popen(
        cmd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    results = tmp_path / sweep.RESULTS_NAME
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if results.exists() and results.read_text().count("\n") >= 2:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    text = results.read_text()
    k = text.count("\n")
    assert 2 <= k < 8 and text.endswith("\n")
    assert all(json.loads(line)["status"] == "ok" for line in text.splitlines())
    # A crash in the middle of writing a record leaves a partial last line: ignored on resume.
    with open(results, "a") as f:
        f.write('{"key": "0123456789abcdef", "status": "o')
    assert cli.main(["sweep", str(small_spec), "--resume", "--workers", "2", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / sweep.SUMMARY_NAME).read_text())
    assert summary["sweep"]["trials_run_now"] == 8 - k
    assert _cells(summary) == _cells(ref_summary)
    lines = results.read_text().splitlines()
    assert len(lines) == 8 and len({json.loads(line)["key"] for line in lines}) == 8


# ---------------------------------------------------------------------------------------------
# Failures, with stand-in trials (module-level, so the forked workers can unpickle them)
def _fake_result(trial) -> dict:
    return {
        "joint_error_deg": float(trial.seed % 97),
        "tangent_plane_error_deg": 1.0,
        "control_updates": 3,
        "converged": True,
    }


def _raises_in_cell_1(trial) -> dict:
    if trial.cell == 1:
        raise ValueError(f"no admissible start pose for cell {trial.cell}")
    return _fake_result(trial)


def _worker_dies_in_cell_2_run_0(trial) -> dict:
    if trial.cell == 2 and trial.run == 0:
        os._exit(3)  # as a worker killed by the OOM killer or a segfault in the renderer
    return _fake_result(trial)


def test_a_trial_that_raises_is_recorded_and_the_sweep_goes_on(small_spec, tmp_path):
    trials = sweep.expand(sweep.load_spec(str(small_spec)))
    summary = sweep.run_sweep(trials, tmp_path, workers=2, trial_fn=_raises_in_cell_1)
    records = sweep.read_results(tmp_path / sweep.RESULTS_NAME)
    failed = [r for r in records.values() if r["status"] == "failed"]
    assert sorted(r["cell"] for r in failed) == [1, 1]
    assert all("ValueError: no admissible start pose" in r["reason"] for r in failed)
    assert len(records) == 8 and summary["failed"] == 2 and summary["finished"] == 6
    assert [c["failed"] for c in summary["cells"]] == [0, 2, 0, 0]


def test_a_lost_worker_costs_only_its_own_trial(small_spec, tmp_path):
    trials = sweep.expand(sweep.load_spec(str(small_spec)))
    sweep.run_sweep(trials, tmp_path, workers=2, trial_fn=_worker_dies_in_cell_2_run_0, max_lost=2)
    records = sweep.read_results(tmp_path / sweep.RESULTS_NAME)
    assert len(records) == 8
    lost = [r for r in records.values() if r["status"] != "ok"]
    assert [(r["cell"], r["run"]) for r in lost] == [(2, 0)]
    assert lost[0]["attempts"] == 3 and "worker lost 3 times" in lost[0]["reason"]
    # The trials that shared the broken pool were re-run, not charged.
    assert all(r["attempts"] == 1 for r in records.values() if r["status"] == "ok")


# ---------------------------------------------------------------------------------------------
# The spec
def test_trials_are_seeded_by_spec_seed_cell_and_run(small_spec):
    trials = sweep.expand(sweep.load_spec(str(small_spec)))
    again = sweep.expand(sweep.load_spec(str(small_spec)))
    assert [(t.key, t.seed) for t in trials] == [(t.key, t.seed) for t in again]
    assert len({t.seed for t in trials}) == len({t.key for t in trials}) == 8
    assert all(t.seed == sweep.trial_seed(3, t.cell, t.run) for t in trials)
    assert [t.scenario.controller.residual for t in trials[:4]] == ["signed", "signed", "paper", "paper"]
    assert all(t.scenario.controller.max_updates == 4 for t in trials)


def test_fixed_image_size_keeps_the_object_image_size(tmp_path):
    spec = tmp_path / "d.yaml"
    spec.write_text(
        "fixed_image_size: true\ngrids:\n  - axes: [{field: camera.distance_m, "
        "range: {start: 2.0, stop: 6.0, num: 3}}]\n"
    )
    trials = sweep.expand(sweep.load_spec(str(spec)))
    base = load_scenario()
    size0 = camera_model(base).fx / base.camera.distance_m
    for t in trials:
        c = t.scenario.camera
        assert camera_model(t.scenario).fx / c.distance_m == pytest.approx(size0, rel=1e-9)
        assert c.near_m < c.distance_m - 0.5 and c.far_m > c.distance_m + 0.5
    assert [t.scenario.camera.distance_m for t in trials] == [2.0, 4.0, 6.0]


def test_shipped_study_is_package_data_and_expands():
    spec = sweep.load_spec("noise_and_perspective")
    trials = sweep.expand(spec)
    grids = {t.grid for t in trials}
    assert grids == {"noise", "distance", "perturbation"}
    noise = sorted({dict(t.settings)["noise_px"] for t in trials if t.grid == "noise"})
    assert noise[0] == 0.0 and noise[-1] == pytest.approx(0.5)
    assert {t.experiment.camera_mode for t in trials} == {"projected"}


BAD_SPECS = {
    "unknown_key": ("bogus: 1\n", "bogus"),
    "unknown_axis": ("grids: [{axes: [{field: camera.zoom, values: [1]}]}]\n", "camera.zoom"),
    "wrong_type": ("runs_per_cell: two\n", "runs_per_cell"),
    "no_values": ("grids: [{axes: [{field: noise_px}]}]\n", "no values"),
    "impossible_cell": ("grids: [{axes: [{field: camera.width, values: [0]}]}]\n", "camera.width=0"),
    "bad_camera_mode": ("grids: [{axes: [{field: camera_mode, values: [stereo]}]}]\n", "camera_mode"),
    "no_grids": ("seed: 1\n", "no grids"),
    "bad_scenario_override": ("scenario: {camera: {width: 1.5}}\n", "width"),
}


@pytest.mark.parametrize("name", sorted(BAD_SPECS))
def test_bad_spec_exits_2_with_one_line_and_writes_nothing(name, tmp_path, capsys):
    text, keyword = BAD_SPECS[name]
    spec = tmp_path / "bad.yaml"
    spec.write_text(text)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out)]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("tanview: error:") and keyword in lines[0], lines
    assert not out.exists()


def test_bad_arguments_exit_2(small_spec, tmp_path, capsys, monkeypatch):
    assert cli.main(["sweep", str(tmp_path / "missing.yaml")]) == 2
    assert "noise_and_perspective" in capsys.readouterr().err
    assert cli.main(["sweep", str(small_spec), "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    capsys.readouterr()
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if Dask were not installed
    assert cli.main(["sweep", str(small_spec), "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "pip install 'tanview_drake[cluster]'" in err[0]
    assert not (tmp_path / "o").exists()
    # The same as a real `python -m tanview_drake.cli.main` process (cli.main is __main__ there).
    code = (
        "import runpy, sys; sys.modules['distributed'] = None; sys.argv = ['tanview', 'sweep', sys.argv[1], "
        "'--scheduler', 'tcp://127.0.0.1:1', '--out', sys.argv[2]]; runpy.run_module('tanview_drake.cli.main', "
        "run_name='__main__')"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, str(small_spec), str(tmp_path / "o")],
        check=False,
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "[cluster]" in proc.stderr, proc.stderr
    assert not (tmp_path / "o").exists()
    # An earlier sweep's results are not mixed with a new one unless --resume says so.
    (tmp_path / "done").mkdir()
    (tmp_path / "done" / sweep.RESULTS_NAME).write_text('{"key": "x"}\n')
    assert cli.main(["sweep", str(small_spec), "--out", str(tmp_path / "done")]) == 2
    assert "--resume" in capsys.readouterr().err
