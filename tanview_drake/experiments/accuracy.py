"""The paper's accuracy experiment (§5, Figure 4(g)–(j)): put T_p(S) of a chosen contour point
along the image rows and record that pose as the goal; from random poses about ±π/4 away on
joints 5 and 6, run the strategy and measure how far from the goal it ends, in joint space.

The goal pose comes from ground truth (the true head geometry), so the joint-space error is the
error against the true goal. Each run is one simulation: the arm starts at the goal, the
supervisor records the view there (tracked lights and contour tangent), the arm moves to the
random start while the tracker follows the lights, and the strategy drives back."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform

from ..core import puma
from ..evaluation import ground_truth
from ..evaluation.reorientation import evaluate_run
from ..sim.diagram import public, run_reorientation
from ..sim.light_projector import projector_source, visible_light_projections
from ..sim.station import camera_model
from ..vision import detection
from .workers import process_pool

if TYPE_CHECKING:
    from ..sim.kinematic_camera import KinematicCamera
    from ..sim.scenario import Scenario

START_MARGIN_DEG = 2.0


def goal_pose(s: Scenario) -> np.ndarray:
    """Joint angles where T_p(S) at the top of the head projects to an image row (joints 5, 6
    moved from the scenario's initial pose; ground truth)."""
    cam = camera_model(s)
    return ground_truth.solve_goal(s, cam, s.initial_q(), ground_truth.head_apex(s))


def _start_ok(
    s: Scenario, cam: KinematicCamera, q: np.ndarray, render: Callable[[np.ndarray], np.ndarray] | None = None
) -> bool:
    """Experiment design (not control): the start pose is within the joint limits, and over the
    joint-4 sweep made there every light is seen, apart from the others and hidden neither by the
    object nor by the arm (true geometry; with `render`, also checked on rendered images)."""
    if not np.all(puma.within_limits(q, np.deg2rad(START_MARGIN_DEG))):
        return False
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


def start_poses(s: Scenario, n_runs: int, seed: int, spread_deg: float = 45.0) -> tuple[np.ndarray, list[np.ndarray]]:
    """Seeded start poses: joints 5 and 6 uniform within ±spread of the goal; a draw outside the
    joint limits, or where a light would be hidden during the sweep, is drawn again (from the
    run's own stream, so a run's start depends only on (seed, run index))."""
    cam = camera_model(s)
    qg = goal_pose(s)
    starts = []
    for k in range(n_runs):
        rng = np.random.default_rng([seed, k])
        for _ in range(1000):
            q = qg.copy()
            q[4:6] += np.deg2rad(rng.uniform(-spread_deg, spread_deg, 2))
            if _start_ok(s, cam, q):
                break
        else:
            raise RuntimeError(f"no admissible start pose for run {k}")
        starts.append(q)
    return qg, starts


def _single_threaded() -> None:
    """A worker's initializer: BLAS and OpenMP pools on one thread (set at run time, so it holds
    whether the worker was forked or spawned; environment variables would not reach a forked
    worker's already loaded libraries). OpenCV's pool is left alone: resizing it in a forked
    child whose parent had used it deadlocks."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


def one_run(args: tuple, meshcat: Meshcat | None = None) -> dict:
    s, k, q_goal, q_start, camera, noise_px, seed = args
    light_source = projector_source(s, noise_px, seed * 1000 + k) if camera == "projected" else None
    t0 = time.perf_counter()
    r = evaluate_run(
        s,
        run_reorientation(
            s, meshcat=meshcat, q0=q_goal, run_start=q_start, light_source=light_source, keep_images=False
        ),
    )
    qf = np.asarray(r["final_joints_deg"])
    err = qf[3:6] - np.degrees(q_goal[3:6])
    err = (err + 180.0) % 360.0 - 180.0
    joint_error = float(np.linalg.norm(err))
    rec = {
        "run": k,
        "start_joints_deg": np.degrees(q_start).tolist(),
        "final_joints_deg": qf.tolist(),
        "joint_errors_deg": err.tolist(),  # joints 4, 5, 6
        "joint_error_deg": joint_error,  # Euclidean over joints 4-6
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
        "median_tangent_plane_error_deg": float(np.median(te)),
        "max_tangent_plane_error_deg": float(np.max(te)),
        "converged_fraction": len(ok) / max(1, len(records)),
        "median_control_updates": float(np.median([r["control_updates"] for r in records])),
        "other_solution_runs": [r["run"] for r in records if r["solution"] == "other"],
        "wall_time_s": wall,
    }


def run_accuracy(
    s: Scenario,
    n_runs: int = 20,
    workers: int = 1,
    camera: str = "rendered",
    noise_px: float = 0.05,
    seed: int = 0,
    on_result: Callable[[dict], None] | None = None,
    meshcat: Meshcat | None = None,
) -> dict:
    """All runs; the per-run results depend only on (scenario, seed, run index), not on workers.
    With `meshcat`, the first run is shown in it (run here, before the others)."""
    q_goal, starts = start_poses(s, n_runs, seed)
    jobs = [(s, k, q_goal, q, camera, noise_px, seed) for k, q in enumerate(starts)]
    t0 = time.perf_counter()
    records = []
    if meshcat is not None and jobs:
        records.append(one_run(jobs.pop(0), meshcat=meshcat))
        if on_result:
            on_result(records[-1])
    if workers <= 1:
        for job in jobs:
            records.append(one_run(job))
            if on_result:
                on_result(records[-1])
    else:
        # Each worker builds its own diagrams; one thread each keeps 2 workers on 2 cores.
        with process_pool(workers, initializer=_single_threaded) as pool:
            for rec in pool.map(one_run, jobs):
                records.append(rec)
                if on_result:
                    on_result(rec)
    records.sort(key=lambda r: r["run"])
    summary = summarize(records, time.perf_counter() - t0)
    return {
        "goal_joints_deg": np.degrees(q_goal).tolist(),
        "camera": camera,
        "residual": s.controller.residual,
        "noise_px": noise_px if camera == "projected" else None,
        "seed": seed,
        "summary": summary,
        "runs": records,
    }


__all__ = ["goal_pose", "start_poses", "run_accuracy", "accuracy_experiment", "one_run", "summarize", "public"]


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
) -> dict:
    """`run_accuracy`, its result written to `out_dir`/accuracy.json (the directory is checked
    before anything runs). Returns the result."""
    from . import outputs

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
    )
    outputs.write_json(out / "accuracy.json", res)
    return res
