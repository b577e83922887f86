"""An accuracy trial keeps only the 30 Hz logs its evaluation reads (`sim.diagram.RUN_LOGS`): the
logs observe the run and never steer it, so a trial without the C1, C2 and command logs takes the
same path, sample for sample, and still reports the final C and s (from the evaluator's ports)."""

import numpy as np
import pytest

from tanview_drake.experiments import accuracy
from tanview_drake.sim import diagram
from tanview_drake.sim.light_projector import projector_source
from tanview_drake.sim.scenario import load_scenario

LOW_RES = "camera: {width: 160, height: 120}\n"


def test_unknown_log_is_refused():
    s = load_scenario(data=LOW_RES)
    with pytest.raises(ValueError, match="unknown logs"):
        diagram.build_reorientation_diagram(s, log_names=("phase", "c_function"))


@pytest.mark.slow
def test_a_trial_without_the_c_logs_takes_the_same_path():
    s = accuracy.recording_scenario(load_scenario(data=LOW_RES))
    q_goal, (q_start,) = accuracy.start_poses(s, 1, 0)
    runs = {}
    for name, logs in (("all", diagram.LOG_NAMES), ("trial", diagram.RUN_LOGS)):
        runs[name] = diagram.run_reorientation(
            s,
            q0=q_goal,
            run_start=q_start,
            light_source=projector_source(s, 0.05, 0),
            keep_images=False,
            max_time=9.0,  # the move, Step 2 and the first control updates
            log_names=logs,
        )
    full, trial = runs["all"], runs["trial"]
    assert set(trial["_logs"]) == set(diagram.RUN_LOGS)
    assert set(full["_logs"]) == set(diagram.LOG_NAMES)
    assert len(trial["history"]) >= 2  # the servo made updates, which read the control vector
    assert trial["history"] == full["history"]
    assert trial["final_joints_deg"] == full["final_joints_deg"]
    np.testing.assert_array_equal(trial["_logs"]["plant_state"][1], full["_logs"]["plant_state"][1])
    # Without their logs the final C and s are the evaluator's outputs at the end (C_i = s_i²).
    assert np.all(np.isfinite(trial["final_C"])) and np.all(np.isfinite(trial["final_s"]))
    np.testing.assert_allclose(trial["final_C"], np.square(trial["final_s"]), rtol=1e-12)
