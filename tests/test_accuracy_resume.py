"""`tanview accuracy --resume`: the sweep's resumable runner under the accuracy experiment. Runs
already recorded are kept, the rest run, and the final table is the uninterrupted one's (that
test is in tests/test_experiments.py, on the accuracy run it shares there)."""

import json
from pathlib import Path

import pytest

from tanview_drake.cli import main as cli
from tanview_drake.experiments import accuracy

LOW_RES = "camera: {width: 320, height: 240}\n"


def test_a_recorded_experiment_is_refused_without_resume_and_resume_with_force(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / accuracy.RUNS_NAME).write_text("")
    assert cli.main(["accuracy", "--out", str(out)]) == 2
    assert accuracy.RUNS_NAME in capsys.readouterr().err
    assert cli.main(["accuracy", "--out", str(out), "--resume", "--force"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--resume" in err[0]


def test_trial_keys_depend_on_the_box_and_the_run(tmp_path):
    from tanview_drake.sim.scenario import load_scenario

    s = load_scenario(data=LOW_RES)
    visible = accuracy.accuracy_trials(s, 2, "projected", 0.05, 0, "visible")
    full = accuracy.accuracy_trials(s, 2, "projected", 0.05, 0, "full")
    keys = {t.key for t in visible} | {t.key for t in full}
    assert len(keys) == 4
    assert [t.key for t in visible] == [t.key for t in accuracy.accuracy_trials(s, 2, "projected", 0.05, 0)]


def test_full_box_refuses_only_poses_beyond_the_joint_limits_or_without_four_lights():
    import numpy as np

    from tanview_drake.core import puma
    from tanview_drake.sim.scenario import load_scenario

    s = load_scenario(data=LOW_RES)
    q_goal, visible = accuracy.start_poses(s, 12, 0)
    _, full = accuracy.start_poses(s, 12, 0, box="full")
    redrawn = 0
    for qv, qf in zip(visible, full, strict=True):
        off = np.degrees(qf[4:6] - q_goal[4:6])
        assert np.all(np.abs(off) <= 45.0) and puma.within_limits(qf).all()
        # Each run draws from its own stream: where the visible box took the first draw, so does the full one.
        redrawn += not np.allclose(qv, qf)
    assert redrawn > 0  # some draws hid a light during the sweep: only the visible box redrew them
    with pytest.raises(ValueError, match="box must be one of"):
        accuracy.start_poses(s, 1, 0, box="half")


def test_full_box_redraws_a_start_that_shows_fewer_than_four_lights():
    """robustness/noise_5 at its seed 2: the first draws of runs 3 and 7 show fewer than four
    separate lights at the start pose itself (the run could only fail: "the tracker sees 3 of the 5 lights at the
    start"); the full box draws them again, and every start it gives shows four lights apart."""
    import numpy as np
    from pydrake.math import RigidTransform

    from tanview_drake.core import puma
    from tanview_drake.evaluation import ground_truth
    from tanview_drake.sim.light_projector import visible_light_projections
    from tanview_drake.sim.scenario import load_scenario
    from tanview_drake.sim.station import camera_model

    s = load_scenario(str(Path(accuracy.__file__).parents[1] / "sim/scenarios/robustness/noise_5.yaml"))
    cam = camera_model(s)
    q_goal, starts = accuracy.start_poses(s, 8, s.seed, box="full")

    def seen(q: np.ndarray) -> int:
        return int(visible_light_projections(s, cam, RigidTransform(ground_truth.object_pose(s, q)), q)[1].sum())

    for k, q in enumerate(starts):
        first = np.array(q_goal, float)
        first[4:6] += np.deg2rad(np.random.default_rng([s.seed, k]).uniform(-45.0, 45.0, 2))
        assert seen(q) >= 4
        if k in (3, 7):
            # The first draw is within the limits and (run 3) shows five lights, two of them touching.
            assert puma.within_limits(first).all() and not accuracy._start_ok(s, cam, first, box="full")
            assert not np.allclose(first, q)


@pytest.mark.slow
def test_a_run_that_raises_is_recorded_and_the_others_go_on(tmp_path, monkeypatch):
    from tanview_drake.sim.scenario import load_scenario

    one_run = accuracy.one_run

    def flaky(job, meshcat=None):
        if job[1] == 0:
            raise RuntimeError("simulated\ncrash")
        return one_run(job, meshcat)

    monkeypatch.setattr(accuracy, "one_run", flaky)
    res = accuracy.run_accuracy(load_scenario(data=LOW_RES), n_runs=2, camera="projected", out_dir=tmp_path)
    s = res["summary"]
    assert s["failed_runs"] == [{"run": 0, "reason": "RuntimeError: simulated crash"}]
    assert [r["run"] for r in res["runs"]] == [1]
    assert s["runs"] == 2 and s["converged_fraction"] <= 0.5
    recs = [json.loads(x) for x in (tmp_path / accuracy.RUNS_NAME).read_text().splitlines()]
    assert sorted(r["status"] for r in recs) == ["failed", "ok"]
