"""What a trial simulates, and no more (issue 11, cheaper trials): the run stops at the camera
frame after the strategy's last, and the servo's converged step is blended as fast as Step 8's
moves (its first probe waits for the arm to be still after it) instead of over 0.6 of a control
period, while the run still converges and restores the view."""

import numpy as np
import pytest

from tanview_drake.core import motion
from tanview_drake.experiments import accuracy
from tanview_drake.sim import diagram
from tanview_drake.sim.light_projector import projector_source
from tanview_drake.sim.scenario import load_scenario


@pytest.mark.slow
def test_a_trial_stops_at_its_end_and_blends_its_last_servo_step_fast():
    s = accuracy.recording_scenario(load_scenario(data="camera: {width: 160, height: 120}\n"))
    q_goal, (q_start,) = accuracy.start_poses(s, 1, 0)
    run = diagram.run_reorientation(
        s,
        q0=q_goal,
        run_start=q_start,
        light_source=projector_source(s, 0.05, 0),
        keep_images=False,
        log_names=("phase", "plant_state", "servo_record", "command"),
    )
    assert run["converged"]
    period = 1.0 / s.camera.fps
    done = next(p for p in run["phases"] if p["name"] == "done")
    # The phase is seen at the frame after the update that entered it.
    assert done["start"] <= run["sim_time_s"] <= done["start"] + 2 * period + 1e-9

    # The last servo update's step: commanded at the start of Step 8, reached (the command no
    # longer moving) within the fast blend's duration, not the servo's 0.6 s.
    d = run["_diagram"]
    p = d.supervisor.p
    step8 = next(ph for ph in run["phases"] if ph["name"] == "restore_view")
    t, command = run["_logs"]["command"]
    q = command[:6]
    i0 = int(np.searchsorted(t, step8["start"] - 1e-9))
    dq = np.abs(np.diff(q[:, i0:], axis=1)).max(axis=0)  # the command's change frame to frame
    i_end = i0 + int(np.flatnonzero(dq < 1e-12)[0])
    fast = motion.blend_duration(q[:, max(i0 - 1, 0)], q[:, i_end], p.step8_fast_factor * p.step8_speed)
    assert fast < p.move_fraction * p.control_period
    assert t[i_end] - step8["start"] <= fast + 2 * period
    assert run["step8"]["probes"] >= 2
