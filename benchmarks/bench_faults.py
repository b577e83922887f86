"""Faults during a run (issue 14), rendered, against their targets (a check, not a timed test).

Runs each fault scenario of tanview_drake/sim/scenarios/faults/ through the public run function
(`run_reorientation`, the rendered camera and the LightTracker, then `evaluate_run`), and the same
scenario without its `faults` block (the no-fault baseline; one run per distinct baseline), K at
a time in separate processes, and prints one table:

- converged, control updates, and the outcome (the reason of a failed run);
- tangent-plane error (ground truth, in the camera as it is then: moved by a bump, zoomed) at
  convergence of Steps 4-7, the baseline's, and their ratio   target <= 2x (faults 1-4);
  and at the end, after Step 8. Step 8 turns joint 4, which keeps T_p(S) on a row only while
  joint 4 projects to an image column (the paper's set-up, §5): a camera rolled by a bump, or
  rolled on purpose (the joint-limit scenarios), breaks that, so the end figure grows with the
  roll whatever the servo did;
- joint 5's largest command over the run against its limit (100 deg; never past it);
- fault 5 (joint limits): converged at the other solution (joint 6 half a turn from the
  nearer zero) or failed with "goal beyond joint 5's limit", as the scenario asks;
- fault 6 (no convergence): failed with the reason and the best pose reached.

Rows are a list of scenario files (FAULT_FILES, in order), then any other file in the folder:
a row whose file does not exist yet is skipped, so the occlusion and reflection faults (3, 4)
appear as soon as their scenario files are shipped.

Ground truth is read here, after each run, never fed back. Whole runs are rendered: a few
minutes per scenario on one loaded core.

Usage: .venv/bin/python benchmarks/bench_faults.py [--workers 2] [--only zoom_in camera_roll_bump]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from concurrent.futures import as_completed
from pathlib import Path

import numpy as np

import tanview_drake.sim.scenario as scenario_module
from tanview_drake.core import puma
from tanview_drake.experiments.workers import process_pool

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _options import workers_error  # noqa: E402

FAULTS_DIR = Path(scenario_module.__file__).parent / "scenarios" / "faults"
# (file stem, issue 14's fault number, what the row must show)
FAULT_FILES = [
    ("zoom_in", 1, "converge"),
    ("zoom_out", 1, "converge"),
    ("camera_roll_bump", 2, "converge"),
    ("camera_shift_bump", 2, "converge"),
    ("occlusion", 3, "converge"),
    ("occlusion_passing", 3, "converge"),
    ("reflections", 4, "converge"),
    ("reflection_mistrack", 4, "converge"),
    ("joint_limit_other_solution", 5, "other_solution"),
    ("joint_limit_fail", 5, "limit_failure"),
    ("no_convergence", 6, "budget_failure"),
]
MAX_RATIO = 2.0
Q5_LIMIT_DEG = float(puma.LIMITS_DEG[4][1])


def jobs_for(only: list[str] | None) -> list[tuple[str, int, str, str]]:
    """(name, fault, expectation, path) of every existing fault file, FAULT_FILES first."""
    listed = {name for name, _, _ in FAULT_FILES}
    rows = [(n, f, e, str(FAULTS_DIR / f"{n}.yaml")) for n, f, e in FAULT_FILES if (FAULTS_DIR / f"{n}.yaml").is_file()]
    rows += [(p.stem, 0, "converge", str(p)) for p in sorted(FAULTS_DIR.glob("*.yaml")) if p.stem not in listed]
    if only:
        rows = [r for r in rows if r[0] in set(only)]
    return rows


def baseline_of(path: str) -> tuple[str | None, object]:
    """The scenario without its faults (None when it has none: faults 5 and 6 are in the start
    pose and the budget, not in the `faults` block), as (key, scenario)."""
    from tanview_drake.sim.scenario import Faults, dump_scenario, load_scenario

    s = load_scenario(path)
    if s.faults == Faults():
        return None, None
    base = dataclasses.replace(s, faults=Faults())
    return dump_scenario(base), base


def run_one(name: str, s: object) -> dict:
    """One scenario through `run_reorientation` and `evaluate_run`."""
    from tanview_drake.evaluation.reorientation import evaluate_run
    from tanview_drake.sim.diagram import run_reorientation

    t0 = time.perf_counter()
    r = run_reorientation(s, keep_images=False)
    evaluate_run(s, r)
    q5_cmd = np.degrees(r["_logs"]["command"][1][4])
    servo_err = servo_error_deg(s, r)
    return {
        "name": name,
        "converged": bool(r["converged"]),
        "reason": r["reason"],
        "updates": int(r["control_updates"]),
        "tp_err_deg": servo_err,
        "end_err_deg": float(r["tangent_plane_error_deg"]),
        "max_q5_cmd_deg": float(np.max(q5_cmd)) if q5_cmd.size else math.nan,
        "q0_deg": r["q0_deg"],
        "final_joints_deg": r["final_joints_deg"],
        "best_servo": r.get("best_servo"),
        "wall_s": time.perf_counter() - t0,
    }


def servo_error_deg(s: object, r: dict) -> float:
    """Tangent-plane error (ground truth) where Steps 4-7 ended: at the start of Step 8, or at
    the end of a run that never got there."""
    from tanview_drake.evaluation import ground_truth
    from tanview_drake.sim.station import camera_at

    t_end = next((p["start"] for p in r["phases"] if p["name"] == "restore_view"), r["sim_time_s"])
    t, x = r["_logs"]["plant_state"]
    q = x[:6, min(int(np.searchsorted(t, t_end)), x.shape[1] - 1)]
    cam = r["_diagram"].camera
    fit = r.get("tangent_fit") or {}
    q0 = np.radians(r["q0_deg"])
    sp = ground_truth.rim_point_for_pixel(s, cam, q0, fit["point_px"]) if "point_px" in fit else None
    sp = sp or ground_truth.head_apex(s)
    return float(ground_truth.tangent_plane_error_deg(s, camera_at(s, cam, t_end), q, sp))


def _failed_row(name: str, exc: BaseException) -> dict:
    return {
        "name": name,
        "converged": False,
        "reason": repr(exc),
        "updates": 0,
        "tp_err_deg": math.nan,
        "end_err_deg": math.nan,
        "max_q5_cmd_deg": math.nan,
        "q0_deg": [math.nan] * 6,
        "final_joints_deg": [math.nan] * 6,
        "best_servo": None,
        "wall_s": 0.0,
    }


def verdict(row: dict, expect: str, base: dict | None) -> tuple[bool, str]:
    """Whether the row meets its target, and the outcome in words."""
    within = row["max_q5_cmd_deg"] <= Q5_LIMIT_DEG
    limit_note = "" if within else f"; joint 5 commanded to {row['max_q5_cmd_deg']:.1f} deg, past its limit"
    if expect == "converge":
        ratio = row["tp_err_deg"] / base["tp_err_deg"] if base and base["converged"] else math.nan
        ok = row["converged"] and ratio <= MAX_RATIO and within
        return ok, ("converged" if row["converged"] else row["reason"]) + limit_note
    if expect == "other_solution":
        turn = abs(row["final_joints_deg"][5] - row["q0_deg"][5])
        ok = row["converged"] and abs(turn - 180.0) < 90.0 and within
        what = f"converged at joints 5, 6 = {row['final_joints_deg'][4]:.1f}, {row['final_joints_deg'][5]:.1f} deg"
        return ok, (what if row["converged"] else row["reason"]) + limit_note
    if expect == "limit_failure":
        ok = not row["converged"] and "goal beyond joint 5's limit" in row["reason"] and within
        return ok, row["reason"] + limit_note
    ok = not row["converged"] and "not converged within" in row["reason"] and row["best_servo"] is not None
    return ok, row["reason"]


def table(jobs: list, rows: dict, baselines: dict, base_of: dict) -> str:
    head = (
        f"{'scenario':28s} {'fault':>5s} {'conv':>4s} {'upd':>4s} {'T_p err':>8s} {'no fault':>8s} "
        f"{'ratio':>6s} {'at end':>7s} {'max q5':>7s} {'wall s':>6s}  outcome"
    )
    out = [head, "-" * len(head)]
    for name, fault, expect, _ in jobs:
        r = rows[name]
        base = baselines.get(base_of.get(name))
        base_err = base["tp_err_deg"] if base else math.nan
        ratio = r["tp_err_deg"] / base_err if base and base["converged"] else math.nan
        ok, outcome = verdict(r, expect, base)
        out.append(
            f"{name:28s} {fault or '?':>5} {'yes' if r['converged'] else 'no':>4s} {r['updates']:4d} "
            f"{r['tp_err_deg']:7.3f}° {base_err:7.3f}° {ratio:6.2f} {r['end_err_deg']:6.3f}° "
            f"{r['max_q5_cmd_deg']:6.1f}° {r['wall_s']:6.0f}  "
            f"{'ok' if ok else 'MISSES'}: {outcome}"
        )
    for key, b in baselines.items():
        names = [n for n, k in base_of.items() if k == key]
        out.append(
            f"  baseline of {', '.join(names)}: {'converged' if b['converged'] else b['reason']}, "
            f"{b['updates']} updates, {b['tp_err_deg']:.3f}° at convergence, {b['end_err_deg']:.3f}° at the end, "
            f"{b['wall_s']:.0f} s"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=int, default=1, help="runs at once, one process each")
    ap.add_argument("--only", nargs="*", help="fault scenario names (file stems) to run")
    ap.add_argument(
        "--renderer", choices=("vtk", "gl"), help="camera render engine for every run (gl: under `xvfb-run -a`)"
    )
    args = ap.parse_args(argv)
    if (why := workers_error(args.workers)) is not None:
        print(f"bench_faults: error: {why}", file=sys.stderr)
        return 2
    from bench_robustness import with_renderer

    from tanview_drake.sim.scenario import load_scenario

    jobs = jobs_for(args.only)
    names = [name for name, _, _, _ in jobs_for(None)]
    unknown = [n for n in args.only or [] if n not in names]
    if unknown:
        # Before, an unknown name was dropped in silence (with a known one beside it, that one ran).
        print(
            f"bench_faults: error: --only: no fault scenario named {', '.join(unknown)} (names: {', '.join(names)})",
            file=sys.stderr,
        )
        return 2
    if not jobs:
        print("bench_faults: error: no fault scenario to run", file=sys.stderr)
        return 2
    runs, base_of = {}, {}
    for name, _, _, path in jobs:
        key, base = baseline_of(path)
        runs[name] = load_scenario(path)
        if args.renderer:
            runs[name] = with_renderer(runs[name], args.renderer)
            base = None if base is None else with_renderer(base, args.renderer)
        if key is not None:
            base_of[name] = key
            runs.setdefault(("baseline", key), base)
    rows, baselines = {}, {}
    with process_pool(args.workers) as pool:
        futures = {pool.submit(run_one, str(k[0] if isinstance(k, tuple) else k), s): k for k, s in runs.items()}
        for f in as_completed(futures):
            k = futures[f]
            try:
                row = f.result()
            except Exception as exc:  # one broken run must not hide the others' results
                row = _failed_row(str(k), exc)
            if isinstance(k, tuple):
                baselines[k[1]] = row
            else:
                rows[k] = row
            print(f"done {k[0] if isinstance(k, tuple) else k}", file=sys.stderr, flush=True)
    print(table(jobs, rows, baselines, base_of))
    return 0


if __name__ == "__main__":
    sys.exit(main())
