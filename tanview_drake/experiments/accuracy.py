"""The paper's accuracy experiment (§5, Figure 4(g)–(j)): put T_p(S) of a chosen contour point
along the image rows and record that pose as the goal; from random poses about ±π/4 away on
joints 5 and 6, run the strategy and measure how far from the goal it ends, in joint space.

The goal pose comes from ground truth (the true head geometry), so the joint-space error is the
error against the true goal. Each run is one simulation: the arm starts at the goal, the
supervisor records the view there (tracked lights and contour tangent), the arm moves to the
random start while the tracker follows the lights, and the strategy drives back."""

from __future__ import annotations

import copy
import dataclasses
import functools
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform

from ..core import puma
from ..evaluation import ground_truth
from ..evaluation.reorientation import evaluate_run
from ..sim.diagram import RUN_LOGS, public, run_reorientation
from ..sim.light_projector import projector_source, visible_light_projections
from ..sim.scenario_checks import MIN_VISIBLE_LIGHTS
from ..sim.station import camera_model
from ..vision import detection
from . import outputs, sweep

if TYPE_CHECKING:
    from ..sim.kinematic_camera import KinematicCamera
    from ..sim.scenario import Scenario

START_MARGIN_DEG = 2.0
# Where the starts are drawn from: "visible", the ±45° box less the draws that would hide a light
# during Step 2's sweep (about −25…+15° on joint 5); "full" (`tanview accuracy`'s default), the
# paper's whole box less the poses beyond the joint limits and those that show fewer than four
# separate lights at the start itself (where the strategy cannot start).
BOXES = ("visible", "full")
RUNS_NAME = "accuracy_runs.jsonl"


def goal_pose(s: Scenario) -> np.ndarray:
    """Joint angles where T_p(S) at the top of the head projects to an image row (joints 5, 6
    moved from the scenario's initial pose; ground truth)."""
    cam = camera_model(s)
    return ground_truth.solve_goal(s, cam, s.initial_q(), ground_truth.head_apex(s))


def _start_ok(
    s: Scenario,
    cam: KinematicCamera,
    q: np.ndarray,
    render: Callable[[np.ndarray], np.ndarray] | None = None,
    box: str = "visible",
) -> bool:
    """Experiment design (not control): the start pose is within the joint limits, and (box
    "visible") over the joint-4 sweep made there every light is seen, apart from the others and
    hidden neither by the object nor by the arm (true geometry; with `render`, also checked on
    rendered images). Box "full" (the paper's whole ±45° box) asks only for the limits and four
    lights seen apart at the start pose itself."""
    if not np.all(puma.within_limits(q, np.deg2rad(START_MARGIN_DEG))):
        return False
    if box == "full":
        # The strategy starts with four lights in view (Step 1), and the scenario check refuses a
        # start pose with fewer (sim.scenario_checks): a draw that shows fewer, or lets two of them
        # touch, is not a run of the method but a bad start.
        uv, valid = visible_light_projections(s, cam, RigidTransform(ground_truth.object_pose(s, q)), q)
        uv = uv[valid]
        r_px = s.end_effector.light_radius * cam.fx / s.camera.distance_m
        apart = (np.linalg.norm(uv[:, None] - uv[None], axis=2) + np.eye(len(uv)) * 1e9).min(axis=1) >= 2.0 * r_px
        return int(apart.sum()) >= MIN_VISIBLE_LIGHTS
    e = s.end_effector
    amp = np.deg2rad(s.strategy.sweep_amplitude_deg)
    r_px = e.light_radius * cam.fx / s.camera.distance_m
    for d4 in (-amp, -amp / 2, 0.0, amp / 2, amp):
        qs = np.array(q, float)
        qs[3] += d4
        uv, valid = visible_light_projections(s, cam, RigidTransform(ground_truth.object_pose(s, qs)), qs)
        if not valid.all():
            return False
        d = np.linalg.norm(uv[:, None] - uv[None], axis=2) + np.eye(len(uv)) * 1e9
        if d.min() < 4.0 * r_px:
            return False
        if render is not None:
            b = detection.detect_blobs(render(qs))
            if (
                len(b) != len(uv)
                or b.touches_border.any()
                or detection.merged_flags(b.areas).any()
                or detection.partial_flags(b.areas).any()
            ):
                return False
    return True


def start_pose(
    s: Scenario,
    cam: KinematicCamera,
    q_goal: np.ndarray,
    k: int,
    seed: int,
    spread_deg: float = 45.0,
    box: str = "visible",
) -> np.ndarray:
    """Run k's start: joints 5 and 6 uniform within ±spread of the goal; a draw that `_start_ok`
    refuses (box) is drawn again, from the run's own stream, so that a run's start depends only on
    (seed, run index, box)."""
    if box not in BOXES:
        raise ValueError(f"box must be one of {', '.join(BOXES)}, got {box!r}")
    rng = np.random.default_rng([seed, k])
    for _ in range(1000):
        q = np.array(q_goal, float)
        q[4:6] += np.deg2rad(rng.uniform(-spread_deg, spread_deg, 2))
        if _start_ok(s, cam, q, box=box):
            return q
    raise RuntimeError(f"no admissible start pose for run {k}")


def start_poses(
    s: Scenario, n_runs: int, seed: int, spread_deg: float = 45.0, box: str = "visible"
) -> tuple[np.ndarray, list[np.ndarray]]:
    """The goal and the seeded start poses of runs 0..n_runs-1 (`start_pose`)."""
    cam = camera_model(s)
    qg = goal_pose(s)
    return qg, [start_pose(s, cam, qg, k, seed, spread_deg, box) for k in range(n_runs)]


def single_threaded() -> None:
    """A worker's initializer: BLAS and OpenMP pools on one thread (set at run time, so it holds
    whether the worker was forked or spawned; environment variables would not reach a forked
    worker's already loaded libraries). OpenCV's pool is left alone: resizing it in a forked
    child whose parent had used it deadlocks."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


def recording_scenario(s: Scenario) -> Scenario:
    """The scenario an accuracy run records its goal view with (§5): the selected point is the
    one whose tangent plane is aligned with the rows where the view is recorded. At the goal
    that is the head apex's image, the silhouette's topmost point (`uppermost`); the scenario's
    own choice (`head_top`: farthest along the silhouette's axis) lies 0.18 deg of tangent away,
    which would send the strategy to another pose than the recorded one."""
    return dataclasses.replace(s, contour_point=dataclasses.replace(s.contour_point, mode="uppermost"))


def one_run(args: tuple, meshcat: Meshcat | None = None) -> dict:
    s, k, q_goal, q_start, camera, noise_px, seed = args
    s = recording_scenario(s)
    light_source = projector_source(s, noise_px, seed * 1000 + k) if camera == "projected" else None
    t0 = time.perf_counter()
    r = evaluate_run(
        s,
        run_reorientation(
            s,
            meshcat=meshcat,
            q0=q_goal,
            run_start=q_start,
            light_source=light_source,
            keep_images=False,
            log_names=RUN_LOGS,  # no plots of a trial: C1, C2 are not logged at every frame
            step3_outline_sigma=False,  # a trial's record has no Step 3 uncertainty (2-3x Step 3's cost)
        ),
    )
    qf = np.asarray(r["final_joints_deg"])
    # The paper's measure (§5): joint error against the recorded position. Beside it, against the
    # pose where the point Step 3 found in the recorded view has its plane on a row: what
    # separates Step 3's choice of p from the return itself.
    err = _joint_errors_deg(qf, q_goal)
    joint_error = float(np.linalg.norm(err))
    q_back = recorded_point_goal(s, q_goal, r.get("tangent_fit") or {})
    rec = {
        "run": k,
        "start_joints_deg": np.degrees(q_start).tolist(),
        "final_joints_deg": qf.tolist(),
        "joint_errors_deg": err.tolist(),  # joints 4, 5, 6
        "joint_error_deg": joint_error,  # Euclidean over joints 4-6
        "joint_error_recorded_point_deg": float(np.linalg.norm(_joint_errors_deg(qf, q_back))),
        "recorded_point_goal_joints_deg": np.degrees(q_back).tolist(),
        "solution": "goal" if joint_error < 5.0 else "other",
        "tangent_plane_error_deg": r["tangent_plane_error_deg"],
        "rim_angle_deg": r["rim_angle_deg"],
        "control_updates": r["control_updates"],
        "converged": bool(r["converged"]),
        "reason": r["reason"],
        "sim_time_s": r["sim_time_s"],
        "wall_time_s": time.perf_counter() - t0,
        "path_deg": [[np.degrees(h[3]), np.degrees(h[4])] for h in r["history"]],
    }
    return rec


def _joint_errors_deg(q_final_deg: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
    err = np.asarray(q_final_deg, float)[3:6] - np.degrees(q_goal[3:6])
    return (err + 180.0) % 360.0 - 180.0


def recorded_point_goal(s: Scenario, q_goal: np.ndarray, tangent_fit: dict) -> np.ndarray:
    """The pose (joints 5, 6 moved from `q_goal`) where the tangent plane at the rim point under
    the recorded view's contour point projects to a row: what the strategy is asked to return
    to (ground truth). `q_goal` itself when the view recorded no point."""
    if "point_px" not in tangent_fit:
        return np.asarray(q_goal, float)
    cam = camera_model(s)
    sp = ground_truth.rim_point_for_pixel(s, cam, q_goal, np.asarray(tangent_fit["point_px"], float))
    return ground_truth.solve_goal(s, cam, q_goal, sp)


def summarize(records: list, wall: float) -> dict:
    """Errors over every run, converged or not (a run that ran out of its update budget still
    ends somewhere; the paper's residual often does, see the README)."""
    je = np.array([r["joint_error_deg"] for r in records], float)
    te = np.array([r["tangent_plane_error_deg"] for r in records], float)
    ok = [r for r in records if r["converged"]]
    return {
        "runs": len(records),
        "median_joint_error_deg": float(np.median(je)),
        "max_joint_error_deg": float(np.max(je)),
        "median_joint_error_recorded_point_deg": float(
            np.median([r.get("joint_error_recorded_point_deg", np.nan) for r in records])
        ),
        "max_joint_error_recorded_point_deg": float(
            np.max([r.get("joint_error_recorded_point_deg", np.nan) for r in records])
        ),
        "median_tangent_plane_error_deg": float(np.median(te)),
        "max_tangent_plane_error_deg": float(np.max(te)),
        "converged_fraction": len(ok) / max(1, len(records)),
        "median_control_updates": float(np.median([r["control_updates"] for r in records])),
        "other_solution_runs": [r["run"] for r in records if r["solution"] == "other"],
        "wall_time_s": wall,
    }


def _trial(
    trial: sweep.Trial, q_goal: np.ndarray, starts: Sequence[np.ndarray], meshcat: Meshcat | None = None
) -> dict:
    """One accuracy run as a resumable trial (sweep.run_trials): run `trial.run` from its start."""
    exp = trial.experiment
    rec = one_run(
        (trial.scenario, trial.run, q_goal, starts[trial.run], exp.camera_mode, exp.noise_px, trial.seed), meshcat
    )
    return outputs._jsonable(rec)


def accuracy_trials(
    s: Scenario, n_runs: int, camera: str, noise_px: float, seed: int, box: str = "visible", spread_deg: float = 45.0
) -> list[sweep.Trial]:
    """The runs as trials: each keyed by its content (scenario, camera, noise, seed, box, run), so
    that `--resume` skips exactly the runs already recorded for the same experiment."""
    exp = sweep.ExperimentParams(camera_mode=camera, noise_px=noise_px, perturbation_deg=spread_deg)
    extra = {"experiment": "accuracy", "box": box}
    return [
        sweep.Trial(sweep._trial_key(s, exp, k, seed, extra), "accuracy", 0, k, seed, (("box", box),), s, exp)
        for k in range(n_runs)
    ]


def run_accuracy(
    s: Scenario,
    n_runs: int = 20,
    workers: int = 1,
    camera: str = "rendered",
    noise_px: float = 0.05,
    seed: int = 0,
    on_result: Callable[[dict], None] | None = None,
    meshcat: Meshcat | None = None,
    out_dir: str | Path | None = None,
    resume: bool = False,
    box: str = "visible",
) -> dict:
    """All runs; the per-run results depend only on (scenario, seed, run index, box), not on
    workers. Each finished run is appended to `out_dir`/accuracy_runs.jsonl (a temporary directory
    when None) by the sweep's resumable runner; `resume` keeps the runs already there and runs
    the rest. A run that raises is recorded as failed (summary.failed_runs) and the others go on.
    With `meshcat`, the first run is shown in it (run here, before the others)."""
    import tempfile

    q_goal, starts = start_poses(s, n_runs, seed, box=box)
    trials = accuracy_trials(s, n_runs, camera, noise_px, seed, box)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="tanview-accuracy-") as tmp:
        out = Path(tmp if out_dir is None else out_dir)
        wanted = {t.key for t in trials}

        def notify(rec: dict) -> None:
            if on_result is None or rec["key"] not in wanted:
                return
            r = rec["result"] if rec["status"] == "ok" else {"run": rec["run"], "joint_error_deg": float("nan")}
            on_result(r)

        if resume:
            for rec in sweep.read_results(out / RUNS_NAME).values():
                notify(rec)
        common = dict(results_name=RUNS_NAME, progress=False, on_record=notify, desc="accuracy")
        todo = trials
        if meshcat is not None and trials:
            shown = functools.partial(_trial, q_goal=q_goal, starts=starts, meshcat=meshcat)
            sweep.run_trials(trials[:1], out, resume=resume, inline=True, trial_fn=shown, **common)
            resume, todo = True, trials[1:]
        records, _ = sweep.run_trials(
            todo,
            out,
            workers=workers,
            resume=resume,
            inline=workers <= 1,
            trial_fn=functools.partial(_trial, q_goal=q_goal, starts=starts),
            # Each worker builds its own diagrams; one thread each keeps 2 workers on 2 cores.
            initializer=single_threaded,
            **common,
        )
        records.update(sweep.read_results(out / RUNS_NAME))
    done = [records[t.key] for t in trials if t.key in records]
    failed = [{"run": r["run"], "reason": r["reason"]} for r in done if r["status"] != "ok"]
    ok = sorted((r["result"] for r in done if r["status"] == "ok"), key=lambda r: r["run"])
    if not ok:
        raise RuntimeError(f"every accuracy run failed; run {failed[0]['run']}: {failed[0]['reason']}")
    summary = summarize(ok, time.perf_counter() - t0)
    # A failed run counts as a run that did not converge; the errors are over the others.
    summary["runs"] = n_runs
    summary["failed_runs"] = failed
    summary["converged_fraction"] = sum(r["converged"] for r in ok) / n_runs
    return {
        "goal_joints_deg": np.degrees(q_goal).tolist(),
        "camera": camera,
        "residual": s.controller.residual,
        "noise_px": noise_px if camera == "projected" else None,
        "seed": seed,
        "box": box,
        "summary": summary,
        "runs": ok,
    }


__all__ = [
    "BOXES",
    "RUNS_NAME",
    "goal_pose",
    "start_pose",
    "start_poses",
    "accuracy_trials",
    "run_accuracy",
    "accuracy_experiment",
    "one_run",
    "run_trial",
    "summarize",
    "public",
]


def accuracy_experiment(
    s: Scenario,
    out_dir: str | Path,
    n_runs: int = 20,
    workers: int = 1,
    camera: str = "rendered",
    noise_px: float = 0.05,
    seed: int = 0,
    on_result: Callable[[dict], None] | None = None,
    meshcat: Meshcat | None = None,
    resume: bool = False,
    box: str = "visible",
) -> dict:
    """`run_accuracy`, its runs recorded in `out_dir`/accuracy_runs.jsonl as they finish and its
    result written to `out_dir`/accuracy.json (the directory is checked before anything runs).
    `resume`: keep the runs already recorded there. Returns the result."""
    out = outputs.prepare_dir(out_dir)
    res = run_accuracy(
        s,
        n_runs=n_runs,
        workers=workers,
        camera=camera,
        noise_px=noise_px,
        seed=seed,
        on_result=on_result,
        meshcat=meshcat,
        out_dir=out,
        resume=resume,
        box=box,
    )
    outputs.write_json(out / "accuracy.json", res)
    return res


# ---------------------------------------------------------------------------------------------
# One accuracy run as a sweep trial (experiments/sweep.py runs them; this module owns what one is)
RESULT_KEYS = (
    "joint_error_deg",
    "joint_error_recorded_point_deg",
    "joint_errors_deg",
    "solution",
    "tangent_plane_error_deg",
    "rim_angle_deg",
    "control_updates",
    "converged",
    "reason",
    "sim_time_s",
    "start_joints_deg",
    "final_joints_deg",
    "path_deg",
)


def run_trial(trial: sweep.Trial) -> dict:
    """One accuracy run (experiments/accuracy.py): the goal pose of the trial's scenario, one start
    pose drawn from the trial's seed within ±perturbation_deg on joints 5 and 6, the strategy run
    back. Pure: the result depends on (scenario, experiment settings, seed) only."""
    s = copy.deepcopy(trial.scenario)
    s.seed = trial.seed  # the rendered tracker's image noise stream
    exp = trial.experiment
    q_goal, (q_start,) = start_poses(s, 1, trial.seed, spread_deg=exp.perturbation_deg)
    rec = one_run((s, 0, q_goal, q_start, exp.camera_mode, exp.noise_px, trial.seed))
    out = {k: rec[k] for k in RESULT_KEYS if k in rec}
    out["goal_joints_deg"] = np.degrees(q_goal).tolist()
    return outputs._jsonable(out)
