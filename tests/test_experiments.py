"""Short versions of `tanview fig4` and `tanview accuracy`: the files appear with their keys and
the numbers mean what they say."""

import contextlib
import io
import json

import numpy as np
import pytest

from tanview_drake.cli import main as cli
from tanview_drake.experiments import accuracy
from tanview_drake.sim.scenario import load_scenario
from tests.test_outputs import undocumented

LOW_RES = "camera: {width: 320, height: 240}\n"


@pytest.fixture(scope="module")
def fig4_out(tmp_path_factory):
    """One `tanview fig4` at 320x240 (a whole rendered strategy run and the grids), read by the
    tests of its figures and of its JSON's documentation."""
    tmp = tmp_path_factory.mktemp("fig4")
    (tmp / "low.yaml").write_text(LOW_RES)
    out = tmp / "out"
    code = cli.main(["fig4", "--scenario", str(tmp / "low.yaml"), "--grid", "5", "--span", "6", "--out", str(out)])
    return code, out


@pytest.mark.slow
def test_fig4_small_grid(fig4_out):
    code, out = fig4_out
    assert code == 0
    key = json.loads((out / "fig4.json").read_text())
    for name in ("fig4_ab.png", "fig4_valleys.png", "fig4_cf.png", "fig4_row_aligned.npz", "fig4_run.npz"):
        assert (out / name).stat().st_size > 1000, name
    # Row-aligned case: the initial pose is the grid's minimum, and C vanishes there (Theorem 1).
    assert key["min_at_joints_deg"] == pytest.approx(key["initial_joints_deg"])
    assert key["norm_at_initial_over_max"] < 1e-3
    g = np.load(out / "fig4_row_aligned.npz")
    assert g["C1"].shape == (3, 5, 5) and g["reachable"].all()
    # The other tangent orientations move the zero away from the initial pose.
    r = np.sqrt(g["C1"] ** 2 + g["C2"] ** 2)
    assert r[1, 2, 2] > 10 * r[0, 2, 2] and r[2, 2, 2] > 10 * r[0, 2, 2]
    assert key["strategy_run"]["converged"]


@pytest.mark.slow
def test_fig4_json_documented_with_verdict(fig4_out):
    """On the module's one fig4 run: a run of its own (grid 3, span 4) repeated the strategy run for
    keys that do not depend on the grid."""
    code, out = fig4_out
    assert code == 0
    data = json.loads((out / "fig4.json").read_text())
    check = data["verdict"]["checks"][0]
    assert check["passed"] == (data["norm_at_initial_over_max"] <= 1e-3)
    assert undocumented(out / "fig4.json") == set()


@pytest.mark.slow
def test_fig4_grid_shows_joint_limits(tmp_path):
    from tanview_drake.experiments import fig4

    s = load_scenario(data=LOW_RES)
    q = accuracy.goal_pose(s)
    q[4] = np.deg2rad(97.0)  # 3 deg from joint 5's limit: part of a +-6 deg grid is unreachable
    g = fig4.compute_grid(s, q, span_deg=6.0, n=5, extra_tangent_deg=())
    assert not g.reachable.all() and g.reachable.any()
    assert np.all(np.isnan(g.C1[0][~g.reachable]))  # shown as unreachable, not evaluated


def test_bad_fig4_arguments_exit_2(tmp_path, capsys):
    assert cli.main(["fig4", "--grid", "4", "--out", str(tmp_path)]) == 2
    assert "odd" in capsys.readouterr().err


@pytest.fixture(scope="module")
def accuracy_runs(tmp_path_factory):
    """`tanview accuracy` twice (2 projected runs, with 1 and with 2 workers): (exit codes, output
    directories, printed output) by number of workers, and the scenario file."""
    tmp = tmp_path_factory.mktemp("accuracy")
    scen = tmp / "low.yaml"
    scen.write_text(LOW_RES)
    codes, outs, printed = {}, {}, {}
    for workers in (1, 2):
        outs[workers] = tmp / f"w{workers}"
        with contextlib.redirect_stdout(io.StringIO()) as stdout:
            codes[workers] = cli.main(_accuracy_args(scen, outs[workers], "--workers", str(workers)))
        printed[workers] = stdout.getvalue()
    return codes, outs, printed, scen


def _accuracy_args(scen, out, *extra):
    return ["accuracy", "--scenario", str(scen), "--runs", "2", "--camera", "projected", "--seed", "3"] + [
        "--out",
        str(out),
        *extra,
    ]


@pytest.mark.slow
def test_accuracy_projected_independent_of_workers(accuracy_runs):
    codes, outs, _, _ = accuracy_runs
    assert codes == {1: 0, 2: 0}
    results = {w: json.loads((out / "accuracy.json").read_text()) for w, out in outs.items()}
    a, b = results[1], results[2]
    for key in (
        "median_joint_error_deg",
        "max_joint_error_deg",
        "median_tangent_plane_error_deg",
        "max_tangent_plane_error_deg",
        "converged_fraction",
        "median_control_updates",
        "wall_time_s",
    ):
        assert key in a["summary"]
    for ra, rb in zip(a["runs"], b["runs"], strict=False):
        assert ra["start_joints_deg"] == rb["start_joints_deg"]
        assert ra["final_joints_deg"] == pytest.approx(rb["final_joints_deg"], abs=1e-9)
    s = a["summary"]
    assert s["converged_fraction"] == 1.0
    assert s["median_joint_error_deg"] < 0.5
    # Starts are about +-45 deg away on joints 5 and 6 and inside the limits.
    for r in a["runs"]:
        d = np.array(r["start_joints_deg"][4:6]) - np.array(a["goal_joints_deg"][4:6])
        assert np.all(np.abs(d) <= 45.0) and np.linalg.norm(d) > 1.0
    assert (outs[1] / "fig4j.png").stat().st_size > 1000


@pytest.mark.slow
def test_accuracy_json_documented_with_verdict(accuracy_runs):
    """On the module's accuracy runs: one of its own repeated a projected run for keys that do not
    depend on the number of runs or the seed."""
    _, outs, _, _ = accuracy_runs
    data = json.loads((outs[1] / "accuracy.json").read_text())
    assert {c["name"] for c in data["verdict"]["checks"]} >= {"median joint error (joints 4-6)", "converged"}
    assert set(data["runs"][0]["path_deg"][0]) == {"q5_deg", "q6_deg"}
    assert data["provenance"]["seed"] == data["seed"]
    assert undocumented(outs[1] / "accuracy.json") == set()


def _without_times(runs):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in runs]


@pytest.mark.slow
def test_resume_keeps_finished_runs_and_gives_the_same_table(accuracy_runs, tmp_path, monkeypatch, capsys):
    """`tanview accuracy --resume` (the sweep's resumable runner under the accuracy experiment):
    runs already recorded are kept, the rest run, and the final table is the uninterrupted one's.
    The uninterrupted experiment is the module's one-worker run (the default number of workers),
    here rather than in tests/test_accuracy_resume.py so it is not run a second time."""
    codes, outs, printed, scen = accuracy_runs
    whole = outs[1]
    assert codes[1] == 0
    table = printed[1].split("verdict")[1].split("outputs in")[0]
    lines = (whole / accuracy.RUNS_NAME).read_text().splitlines(keepends=True)
    assert len(lines) == 2 and all(json.loads(x)["status"] == "ok" for x in lines)

    # A run killed while writing its second record: one whole line, then part of the next.
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / accuracy.RUNS_NAME).write_text(lines[0] + lines[1][: len(lines[1]) // 2])
    ran = []
    one_run = accuracy.one_run
    monkeypatch.setattr(accuracy, "one_run", lambda job, meshcat=None: ran.append(job[1]) or one_run(job, meshcat))
    assert cli.main(_accuracy_args(scen, cut, "--resume")) == 0
    assert ran == [json.loads(lines[1])["run"]]  # only the unfinished run ran again
    assert capsys.readouterr().out.split("verdict")[1].split("outputs in")[0] == table

    a = json.loads((whole / "accuracy.json").read_text())
    b = json.loads((cut / "accuracy.json").read_text())
    assert _without_times(a["runs"]) == _without_times(b["runs"])
    assert {k: v for k, v in a["summary"].items() if k != "wall_time_s"} == {
        k: v for k, v in b["summary"].items() if k != "wall_time_s"
    }
    assert len((cut / accuracy.RUNS_NAME).read_text().splitlines()) == 2

    # Resuming a finished experiment runs nothing; other options are other runs.
    ran.clear()
    assert cli.main(_accuracy_args(scen, cut, "--resume")) == 0
    assert ran == []
