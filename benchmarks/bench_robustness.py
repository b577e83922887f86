"""The robustness family (issue 10), rendered, against its targets (a check, not a timed test).

Runs the packaged default and every scenario of tanview_drake/sim/scenarios/robustness/ through
the public run function (`run_reorientation`, the rendered camera and the LightTracker), K at a
time in separate processes, and prints one table:

- converged, and the number of control updates;
- tangent-plane error at the end (ground truth)        target <= 0.2 deg (<= 0.3 deg at 8 grey
                                                       levels of noise; the default <= 0.15 deg);
- the same where Steps 4-7 stopped, before Step 8's joint-4 turn (ground truth), and that turn:
  joint 4 keeps T_p(S) on a row only when its axis is normal to T_p(S), so the difference grows
  with the turn (camera roll, p off the optical axis);
- Step 3's tangent error: the measured contour tangent [u v] at t0 against the image of the true
  tangent plane at p (ground truth), beside the uncertainty Step 3 reports for it
  (`tangent_fit.tangent_sigma_deg`, no ground truth): an error of several sigma is a tangent
  the run trusted more than it should;
- worst valid-light error: over every frame of the run, the largest distance of a light the
  tracker reported valid from the true projection of the light that identity is on (ground
  truth; identity -> light from the first frame each identity is valid)   target <= 0.2 px;
- identity swaps: tracker samples at which a valid identity sits on another light  target 0.

Ground truth is read here, after each run, never fed back. Whole runs are rendered: several
minutes per scenario on one core.

With `--budget`, a second table splits each run's final tangent-plane error into its sources
(evaluation/error_budget.py: the affine model's perspective error, the affine frame, t0's tracked
lights, Step 3's tangent, where Steps 4-7 stopped, Step 8's turn, the later rounds of Steps 4-8),
each as the size of its increment of the two signed goal conditions (deg).

With `--scenario FILE ...`, the scenario files given (your own set-ups, each overriding the
packaged default key by key, as `tanview reorient --scenario FILE`) are run instead of the family,
against the same targets (0.3 deg where the file sets 8 grey levels of noise or more). Each is
loaded and checked before anything runs: a missing or invalid file is refused in one line, exit 2.

Usage: .venv/bin/python benchmarks/bench_robustness.py [--workers 2] [--only noise_8 res_320x240] [--budget]
       .venv/bin/python benchmarks/bench_robustness.py --scenario my_setup.yaml other.yaml [--workers 2]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from concurrent.futures import as_completed
from pathlib import Path

import numpy as np

import tanview_drake.sim.scenario as scenario_module
from tanview_drake.experiments.public import light_arm_note
from tanview_drake.experiments.workers import process_pool

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _options import workers_error  # noqa: E402

FAMILY = Path(scenario_module.__file__).parent / "scenarios" / "robustness"
MAX_VALID_ERR_PX = 0.2


def target_deg(name: str, noise: float) -> float:
    if name == "default":
        return 0.15
    return 0.3 if noise >= 8.0 else 0.2


def step3_tangent_error_deg(s, cam, q0: np.ndarray, fit: dict) -> float:
    """Angle (deg, modulo 180) between Step 3's measured tangent and the true one: the image of the
    tangent plane at the rim point under the measured point (that plane holds the line of sight,
    so its image is a line, the contour tangent), from p along n x (p - eye)."""
    from tanview_drake.evaluation import ground_truth

    if not fit or "point_px" not in fit:
        return float("nan")
    sp = ground_truth.rim_point_for_pixel(s, cam, q0, fit["point_px"])
    p, n = ground_truth.world_point_and_normal(s, q0, sp)
    d = np.cross(n, p - cam.X_WC.translation())
    d *= 1e-3 / np.linalg.norm(d)
    a, b = cam.project(np.array([p - d, p + d]))
    true = (b - a) / np.linalg.norm(b - a)
    t = np.asarray(fit["tangent"], float)
    c = abs(float(true @ t)) / float(np.linalg.norm(t))
    return float(np.degrees(np.arccos(min(1.0, c))))


def worst_valid_light_error_px(
    s, cam, uv_log: np.ndarray, valid_log: np.ndarray, x_log: np.ndarray, t_log: np.ndarray | None = None
) -> tuple[float, int]:
    """Largest error of a valid light over the run. Tracker sample k + 1 holds what the tracker saw
    in the frame rendered at plant sample k (both logs publish at the tracker's update times,
    before its update). Where a step of the discrete plant falls on a frame time (every third
    frame at 30 Hz and 2 ms), the frame may show the state one plant step later than the logged
    one: the error is taken against the nearer of the two, an evaluation artefact otherwise
    worth up to 0.6 px at Step 8's speeds. Also returns the number of identity swaps: samples at
    which a valid identity is on another light's image (nearer to it than to its own, and more
    than 2 px from its own); those samples are left out of the worst error.

    With a camera fault (faults.zoom, faults.camera_bump) the truth is projected through the
    camera the frame was rendered by (station.camera_at at the plant sample's time, `t_log`):
    against the start's camera, a 1.3x zoom read 48 px and 17 swaps, a 5 cm bump 30 px, where
    the tracker followed the lights."""
    from tanview_drake.evaluation import ground_truth
    from tanview_drake.sim.station import camera_at

    n = valid_log.shape[1]
    uv, valid, x = uv_log[1:].reshape(-1, n, 2), valid_log[1:] > 0.5, x_log[:-1]
    q, v = x[:, :6], x[:, 6:12]
    h = s.plant_time_step
    moves = t_log is not None and (s.faults.zooms() or s.faults.bumps())
    cams = [camera_at(s, cam, float(tk)) for tk in t_log[:-1]] if moves else [cam] * len(q)
    truths = np.array(
        [
            [ground_truth.true_light_projections(s, ck, qk + a * h * vk) for a in (0.0, 1.0)]
            for qk, vk, ck in zip(q, v, cams, strict=True)
        ]
    )
    light_of = -np.ones(n, int)
    worst, swaps = 0.0, 0
    for k in range(len(q)):
        for i in np.flatnonzero(valid[k]):
            d = np.linalg.norm(truths[k, 0] - uv[k, i], axis=1)
            if light_of[i] < 0:
                light_of[i] = int(np.argmin(d))
            e = np.linalg.norm(truths[k, :, light_of[i]] - uv[k, i], axis=1).min()
            if e > 2.0 and int(np.argmin(d)) != light_of[i]:
                swaps += 1
                continue
            worst = max(worst, float(e))
    return worst, swaps


def with_renderer(s: object, renderer: str) -> object:
    """The scenario with its camera rendered by `renderer` (the figures agree: bench_trials.py)."""
    import dataclasses

    return dataclasses.replace(s, camera=dataclasses.replace(s.camera, renderer=renderer))


def run_one(name: str, path: str | None, budget: bool = False, renderer: str | None = None) -> dict:
    """One scenario through `run_reorientation`, with the tracker's outputs logged for evaluation."""
    from pydrake.systems.primitives import VectorLogSink

    from tanview_drake.evaluation.error_budget import run_error_budget
    from tanview_drake.evaluation.reorientation import evaluate_run
    from tanview_drake.sim.diagram import run_reorientation
    from tanview_drake.sim.scenario import load_scenario

    s = load_scenario(path) if path else load_scenario()
    if renderer:
        s = with_renderer(s, renderer)
    sinks = {}

    def hook(builder, d) -> None:
        for port in ("light_uv", "light_valid"):
            out = d.tracker.GetOutputPort(port)
            sinks[port] = builder.AddSystem(VectorLogSink(out.size(), 1.0 / s.camera.fps))
            builder.Connect(out, sinks[port].get_input_port())

    t0 = time.perf_counter()
    r = run_reorientation(s, keep_images=False, diagram_hook=hook)
    cam = r["_diagram"].camera
    evaluate_run(s, r, cam)
    ctx = r["_context"]
    uv = sinks["light_uv"].FindLog(ctx).data().T
    valid = sinks["light_valid"].FindLog(ctx).data().T
    t_x, x = r["_logs"]["plant_state"][0], r["_logs"]["plant_state"][1].T
    m = min(len(uv), len(x))
    return {
        "name": name,
        "noise": s.image_noise_std,
        "converged": r["converged"],
        "reason": r["reason"],
        "updates": r["control_updates"],
        "tp_err_deg": r["tangent_plane_error_deg"],
        "servo_tp_err_deg": r["servo_tangent_plane_error_deg"],
        "step8_turn_deg": float(np.degrees(r["step8"]["q4_restored"] - np.radians(r["q0_deg"][3])))
        if "q4_restored" in r["step8"]
        else math.nan,
        "step3_err_deg": step3_tangent_error_deg(s, cam, np.radians(r["q0_deg"]), r["tangent_fit"]),
        "step3_sigma_deg": float((r["tangent_fit"] or {}).get("tangent_sigma_deg", math.nan)),
        **dict(
            zip(
                ("light_err_px", "swaps"),
                worst_valid_light_error_px(s, cam, uv[:m], valid[:m], x[:m], t_x[:m]),
                strict=True,
            )
        ),
        "budget": run_error_budget(s, r, cam) if budget else None,
        "arm_overlap": r.get("light_arm_overlap"),
        "wall_s": time.perf_counter() - t0,
    }


def budget_table(rows: list[dict]) -> str:
    from tanview_drake.evaluation.error_budget import STAGES

    head = f"{'scenario':26s} " + " ".join(f"{st:>12s}" for st in STAGES) + f" {'final':>7s}"
    out = ["Sources of the final tangent-plane error (deg; each stage's increment, then the total):", head]
    out.append("-" * len(head))
    for r in rows:
        b = r.get("budget")
        if not b:
            out.append(f"{r['name']:26s} (no budget: the run did not reach Step 8)")
            continue
        cells = " ".join(f"{np.linalg.norm(b[st + '_deg']):11.3f}°" for st in STAGES)
        out.append(f"{r['name']:26s} {cells} {b[STAGES[-1] + '_tangent_plane_error_deg']:6.3f}°")
    return "\n".join(out)


def table(rows: list[dict]) -> str:
    head = (
        f"{'scenario':26s} {'conv':>4s} {'upd':>4s} {'T_p err':>8s} {'target':>6s} {'servo':>7s} {'Step8 q4':>8s} "
        f"{'Step3 tan':>9s} {'sigma':>6s} {'light px':>8s} {'swaps':>5s} {'wall s':>6s}"
    )
    out = [head, "-" * len(head)]
    for r in rows:
        tgt = target_deg(r["name"], r["noise"])
        ok = r["converged"] and r["tp_err_deg"] <= tgt and r["light_err_px"] <= MAX_VALID_ERR_PX and not r["swaps"]
        out.append(
            f"{r['name']:26s} {'yes' if r['converged'] else 'NO':>4s} {r['updates']:4d} {r['tp_err_deg']:7.3f}° "
            f"{tgt:5.2f}° {r['servo_tp_err_deg']:6.3f}° {r['step8_turn_deg']:7.2f}° "
            f"{r['step3_err_deg']:8.3f}° {r.get('step3_sigma_deg', math.nan):5.3f}° "
            f"{r['light_err_px']:8.3f} {r['swaps']:5d} {r['wall_s']:6.0f}"
            + ("" if ok else "   <- misses a target" + ("" if r["converged"] else f": {r['reason']}"))
        )
    # (Ground truth: the set-up, not the tracker. Its frames still count in the light column.)
    out += [f"{r['name']}: {light_arm_note(r['arm_overlap'])}" for r in rows if r.get("arm_overlap")]
    return "\n".join(out)


class BadInput(ValueError):
    """A command line the benchmark cannot run; the message is one line naming the problem."""


def family_jobs() -> list[tuple[str, str | None]]:
    return [("default", None)] + [(p.stem, str(p)) for p in sorted(FAMILY.glob("*.yaml"))]


def scenario_jobs(files: list[str]) -> list[tuple[str, str | None]]:
    """(name, path) per scenario file, each loaded and checked here so that a bad file is refused
    before minutes of rendering; the name is the file's stem, or its path where stems repeat
    (the table is keyed by name)."""
    from tanview_drake.sim.scenario import ScenarioError, load_scenario
    from tanview_drake.sim.scenario_checks import check_scenario

    stems = [Path(f).stem for f in files]
    jobs = []
    for f, stem in zip(files, stems, strict=True):
        if not Path(f).is_file():
            raise BadInput(f"--scenario: no such file: {f}")
        try:
            check_scenario(load_scenario(f))
        except ScenarioError as exc:
            raise BadInput(f"--scenario {f}: {exc}") from None
        jobs.append((stem if stems.count(stem) == 1 else str(f), str(f)))
    if len({name for name, _ in jobs}) < len(jobs):
        raise BadInput("--scenario: a file is given twice")
    return jobs


def select_jobs(scenarios: list[str] | None, only: list[str] | None) -> list[tuple[str, str | None]]:
    """The runs a command line asks for: the given scenario files, else the family (and the
    default), narrowed by `--only` names, each of which must name one of them."""
    jobs = scenario_jobs(scenarios) if scenarios else family_jobs()
    if only:
        unknown = sorted(set(only) - {name for name, _ in jobs})
        if unknown:
            raise BadInput(f"--only: no scenario named {', '.join(unknown)} (names: {', '.join(n for n, _ in jobs)})")
        jobs = [j for j in jobs if j[0] in set(only)]
    return jobs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=int, default=1, help="scenarios run at once, one process each")
    ap.add_argument("--only", nargs="*", help="scenario names (file stems, or 'default') to run")
    ap.add_argument(
        "--scenario",
        nargs="+",
        metavar="FILE",
        help="scenario files to run instead of the family (each overrides the default key by key)",
    )
    ap.add_argument("--budget", action="store_true", help="also print each run's error budget (ground truth)")
    ap.add_argument(
        "--renderer", choices=("vtk", "gl"), help="camera render engine for every run (gl: under `xvfb-run -a`)"
    )
    args = ap.parse_args(argv)
    try:
        if (why := workers_error(args.workers)) is not None:
            raise BadInput(why)
        jobs = select_jobs(args.scenario, args.only)
    except BadInput as exc:
        print(f"bench_robustness: error: {exc}", file=sys.stderr)
        return 2
    rows = []
    with process_pool(args.workers) as pool:
        futures = {pool.submit(run_one, name, path, args.budget, args.renderer): name for name, path in jobs}
        for f in as_completed(futures):
            try:
                rows.append(f.result())
            except Exception as exc:  # one broken scenario must not hide the others' results
                rows.append(
                    {
                        "name": futures[f],
                        "noise": 0.0,
                        "converged": False,
                        "reason": repr(exc),
                        "updates": 0,
                        "tp_err_deg": math.nan,
                        "servo_tp_err_deg": math.nan,
                        "step8_turn_deg": math.nan,
                        "step3_err_deg": math.nan,
                        "step3_sigma_deg": math.nan,
                        "light_err_px": math.nan,
                        "swaps": 0,
                        "wall_s": 0.0,
                        "budget": None,
                    }
                )
            print(f"done {futures[f]}", file=sys.stderr, flush=True)
    order = {name: i for i, (name, _) in enumerate(jobs)}
    rows = sorted(rows, key=lambda r: order[r["name"]])
    print(table(rows))
    if args.budget:
        print()
        print(budget_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
