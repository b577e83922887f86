"""Short versions of `tanview fig4` and `tanview accuracy`: the files appear with their keys and
the numbers mean what they say."""

import json

import numpy as np
import pytest

from tanview_drake.cli import main as cli
from tanview_drake.experiments import accuracy
from tanview_drake.sim.scenario import load_scenario

LOW_RES = "camera: {width: 320, height: 240}\n"


@pytest.mark.slow
def test_fig4_small_grid(tmp_path):
    (tmp_path / "low.yaml").write_text(LOW_RES)
    out = tmp_path / "out"
    assert (
        cli.main(["fig4", "--scenario", str(tmp_path / "low.yaml"), "--grid", "5", "--span", "6", "--out", str(out)])
        == 0
    )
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


@pytest.mark.slow
def test_accuracy_projected_independent_of_workers(tmp_path):
    (tmp_path / "low.yaml").write_text(LOW_RES)
    results = {}
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        code = cli.main(
            [
                "accuracy",
                "--scenario",
                str(tmp_path / "low.yaml"),
                "--runs",
                "2",
                "--workers",
                str(workers),
                "--camera",
                "projected",
                "--seed",
                "3",
                "--out",
                str(out),
            ]
        )
        results[workers] = json.loads((out / "accuracy.json").read_text())
        assert code == 0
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
    assert (tmp_path / "w1" / "fig4j.png").stat().st_size > 1000
