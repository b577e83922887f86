"""Issue 14, faults 3 and 4, end to end on rendered images (slow): an occluder hides a light for
two seconds mid-servo while reflections and a mis-tracked light appear in other frames. The run
converges, no identity swaps, the hidden light is shown at its affine prediction close to its true
projection (ground truth, read here only), and the estimator rejected the displaced lights."""

import numpy as np
import pytest
from pydrake.systems.primitives import VectorLogSink

from tanview_drake.evaluation import ground_truth
from tanview_drake.evaluation.reorientation import evaluate_run
from tanview_drake.sim.diagram import run_reorientation
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.systems.light_tracker import LIGHT_PREDICTED

OCCLUSION = """
camera: {width: 320, height: 240}
faults:
  occlusion: {t_start_s: 6.0, duration_s: 2.0, lights: [1]}
"""
FAULTS = (
    OCCLUSION
    + """  reflection: {fraction: 0.2, misplace_fraction: 0.05, misplace_radii: 1.5}
"""
)


def _run(text: str):
    s = load_scenario(data=text)
    sinks = {}

    def hook(builder, d) -> None:
        for system, port in (
            (d.tracker, "light_uv"),
            (d.tracker, "light_valid"),
            (d.tracker, "light_status"),
            (d.tracker, "light_predicted_uv"),
            (d.estimator, "rejected_lights"),
        ):
            out = system.GetOutputPort(port)
            sinks[port] = builder.AddSystem(VectorLogSink(out.size(), 1.0 / s.camera.fps))
            builder.Connect(out, sinks[port].get_input_port())

    r = run_reorientation(s, keep_images=True, diagram_hook=hook)
    evaluate_run(s, r)
    logs = {k: v.FindLog(r["_context"]).data().T for k, v in sinks.items()}
    t = sinks["light_uv"].FindLog(r["_context"]).sample_times()
    return s, r, logs, t


@pytest.fixture(scope="module")
def occluded_run():
    return _run(OCCLUSION)


@pytest.fixture(scope="module")
def faulted_run():
    return _run(FAULTS)


@pytest.mark.slow
def test_faulted_run_converges(faulted_run):
    """Issue 14, faults 3 and 4 together: the occluder, reflections in a fifth of the frames and a
    light mis-tracked in one frame in twenty; the run still converges."""
    s, r, logs, t = faulted_run
    assert r["converged"], r["reason"]
    assert r["tangent_plane_error_deg"] < 0.6  # the end-to-end test's bound at this resolution


def _check_identities_and_prediction(run) -> None:
    s, r, logs, t = run
    # Tracker sample k + 1 holds what it saw in the frame rendered at plant sample k.
    x = r["_logs"]["plant_state"][1].T
    m = min(len(x), len(t)) - 1
    n = len(s.end_effector.lights)
    uv = logs["light_uv"][1 : m + 1].reshape(-1, n, 2)
    valid = logs["light_valid"][1 : m + 1] > 0.5
    status = logs["light_status"][1 : m + 1]
    shown = logs["light_predicted_uv"][1 : m + 1].reshape(-1, n, 2)
    cam = r["_diagram"].camera
    truths = np.array([ground_truth.true_light_projections(s, cam, xk[:6]) for xk in x[:m]])
    light_of = -np.ones(n, int)
    worst_valid, predicted_err = 0.0, []
    for k in range(m):
        for i in range(n):
            if valid[k, i]:
                d = np.linalg.norm(truths[k] - uv[k, i], axis=1)
                if light_of[i] < 0:
                    light_of[i] = int(np.argmin(d))
                # never on another light's image (a swap), at most a few px off its own
                assert int(np.argmin(d)) == light_of[i] or d[light_of[i]] < 3.0, f"swap at t={t[k + 1]:.2f}"
                worst_valid = max(worst_valid, float(d[light_of[i]]))
            elif status[k, i] == LIGHT_PREDICTED and light_of[i] >= 0:
                predicted_err.append(float(np.linalg.norm(shown[k, i] - truths[k, light_of[i]])))
    # The occluded light was predicted through its occlusion, within a few px of its true image.
    occluded = (t[1 : m + 1] >= 6.1) & (t[1 : m + 1] < 7.9)
    hidden_id = int(np.flatnonzero(light_of == 1)[0])
    assert (status[occluded, hidden_id] == LIGHT_PREDICTED).mean() > 0.9
    assert predicted_err and max(predicted_err) < 3.0, max(predicted_err or [np.nan])
    # ... and measured again after it (identity kept: checked above for every valid sample).
    assert valid[t[1 : m + 1] > 8.5, hidden_id].mean() > 0.8


@pytest.mark.slow
def test_occluded_run_converges_keeps_identities_and_predicts_the_hidden_light(occluded_run):
    """Issue 14, fault 3: a light hidden for 2 s mid-servo is shown as predicted by the affine
    frame, keeps its identity when it reappears, and the run converges."""
    s, r, logs, t = occluded_run
    assert r["converged"], r["reason"]
    assert r["tangent_plane_error_deg"] < 0.6  # the end-to-end test's bound at this resolution
    _check_identities_and_prediction(occluded_run)


@pytest.mark.slow
def test_faulted_run_keeps_identities_and_predicts_the_hidden_light(faulted_run):
    """Issue 14, faults 3 and 4: with reflections and mis-tracked blobs no identity swaps (a
    blob mis-tracked for a frame once threw a light out of its gate and a lost light, its own
    blob cut, took that one's blob), the hidden light is predicted, and the estimator rejected
    the displaced lights."""
    _check_identities_and_prediction(faulted_run)
    # Mis-tracked blobs reached the estimator and were rejected there.
    assert faulted_run[2]["rejected_lights"].sum() > 0
