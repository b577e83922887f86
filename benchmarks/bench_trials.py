"""What one accuracy trial costs, measured in one run and printed side by side (figures, not timed
tests; issue 11's "cheaper trials"):

- the plant alone: the station (arm, object, camera never read) under a constant command, its
  real-time factor (simulated seconds per CPU second);
- a projected-camera trial (`tanview accuracy --camera projected`) and a rendered one: their
  real-time factors as ratios to the plant's, and their CPU seconds; and where a trial's simulated
  seconds go, by phase (each simulated second costs the plant, the dispatch and the camera-rate
  Python alike);
- the frame cost of RenderEngineVtk and, where an X display is available, RenderEngineGl (the
  30 Hz camera's frames, `render.tracked_station`: the station's tracker view, the object at the
  tracker's level of detail; Step 3's fine frames are two a trial): warm renderers, each in its
  own worker process, timed in alternating blocks (vtk, gl, vtk, gl, ...)
  so that the machine's load falls on both alike; the median frame's CPU time, and the gl/vtk
  ratio per round; whether their figures agree (tracked light centroids; a rendered trial's
  tangent-plane error);
- where a tracked frame's CPU time goes with each: the render, the image-noise pass, the tracker.

Each trial measurement runs in a fresh spawned process (CPU time is that process's own; two render
engines in one process with a display would share GL contexts). On a shared machine CPU time is
the figure to read; wall time is printed beside it.

With `--baseline REV`, only the trials instead, of this tree and of git revision REV in
alternating fresh processes (REV's, this tree's, REV's, ... `--ab-rounds` times): each round's CPU
seconds a trial, their ratio, and each run's results side by side (whether the change moved them);
projected trials unless `--ab-trials` names others (rendered-vtk, rendered-gl). REV may be as old
as 2d6eb9c (issue 11's "today"): the trial side imports only the experiment's public trial, which
every tree since has, so both trees run the same trials (seed 0, default scenario, camera mode),
their start poses compared and their simulated seconds and errors printed side by side. `--ab-frames` adds,
first, both trees' frame costs with each engine: a warm long-lived worker per (tree, engine), timed
in alternating blocks (`--frames`, `--rounds`; with `--ab-rounds 0`, frames only).

Usage: .venv/bin/python benchmarks/bench_trials.py [--runs 2] [--frames 40] [--rounds 5] [--no-rendered]
           [--width 640 --height 480] [--baseline REV [--ab-rounds 4] [--ab-trials KINDS] [--ab-frames]]
       (for gl: `make xvfb`, then `xvfb-run -a .venv/bin/python benchmarks/bench_trials.py`)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tanview_drake.experiments.workers import process_pool

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _options import OneLineParser, checked_camera, whole  # noqa: E402

# What the trial side (`trials`, run under another tree's package with --baseline) imports is
# imported inside the functions that need it, and only names every tree since 2d6eb9c (issue 11's
# "today") has: a baseline tree must run the SAME trial as this one, through its own experiment.


def _gl_display_problem() -> str | None:
    """Why RenderEngineGl cannot open a display here (sim.station's check), or None."""
    from tanview_drake.sim import station

    check = getattr(station, "gl_display_problem", None)
    return "this tree has no RenderEngineGl option" if check is None else check()


def _scenario(width: int, height: int, renderer: str = "vtk"):
    """The packaged default scenario at `width` x `height`. The renderer key only when it is not
    the default, so that trees from before `camera.renderer` load the same scenario."""
    from tanview_drake.sim.scenario import load_scenario

    extra = "" if renderer == "vtk" else f", renderer: {renderer}"
    return load_scenario(data=f"camera: {{width: {width}, height: {height}{extra}}}")


def plant_alone(width: int, height: int, seconds: float) -> dict:
    """The station under a constant command for `seconds`: the floor every trial stands on."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from tanview_drake.sim.station import make_station

    s = _scenario(width, height)
    b = DiagramBuilder()
    station, _ = make_station(s)
    b.AddSystem(station)
    q = s.initial_q()
    src = b.AddSystem(ConstantVectorSource(np.r_[q, np.zeros(6)]))
    b.Connect(src.get_output_port(), station.GetInputPort("joint_desired_state"))
    d = b.Build()
    ctx = d.CreateDefaultContext()
    plant = station.GetSubsystemByName("plant")
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), q)
    sim = Simulator(d, ctx)
    sim.Initialize()
    c0, t0 = time.process_time(), time.perf_counter()
    sim.AdvanceTo(seconds)
    return {"sim_s": seconds, "cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0}


def trials(width: int, height: int, camera: str, runs: int, renderer: str = "vtk") -> dict:
    """`runs` accuracy runs (seed 0, runs 0..runs-1) in this process, after one untimed warm-up
    build (imports, first render; the station's scene, which a worker builds once for all its
    trials), so that only the trials are counted. Only the experiment's
    public trial (`start_poses`, `one_run`), which every tree since 2d6eb9c has with the same
    arguments: under --baseline both trees run the same trials (seed, scenario, camera mode,
    noise), each with its own code; the start poses are returned so that a reader can check."""

    from tanview_drake.experiments import accuracy, render
    from tanview_drake.sim.station import make_station

    s = _scenario(width, height, renderer)
    q_goal, starts = accuracy.start_poses(s, runs, 0)
    # A station built twice (untimed for the trials): the first in a process, and one more, as
    # each trial of a worker after its first builds it (trees since the station's scene is
    # cached: its meshes parsed once per process).
    builds = []
    for _ in range(2):
        c0 = time.process_time()
        make_station(s)
        builds.append(time.process_time() - c0)
    with tempfile.TemporaryDirectory() as tmp:
        render.render_tracked(s, tmp)  # the warm-up: imports, the first render
    # The trial's phases are in the run's result, which `one_run` reduces to its record: kept
    # here on the way through (a benchmark's look inside, not the experiment's API).
    results = []
    run = accuracy.run_reorientation

    def keep(*args, **kwargs):
        results.append(run(*args, **kwargs))
        return results[-1]

    accuracy.run_reorientation = keep
    out = []
    for k, q in enumerate(starts):
        c0, t0 = time.process_time(), time.perf_counter()
        rec = accuracy.one_run((s, k, q_goal, q, camera, 0.05, 0))
        phases: dict = {}
        for ph in results[-1].get("phases", []):
            phases[ph["name"]] = phases.get(ph["name"], 0.0) + ph["end"] - ph["start"]
        out.append(
            {
                "run": k,
                "sim_s": rec["sim_time_s"],
                "cpu_s": time.process_time() - c0,
                "wall_s": time.perf_counter() - t0,
                "updates": rec["control_updates"],
                "joint_error_deg": rec["joint_error_deg"],
                "tangent_plane_error_deg": rec["tangent_plane_error_deg"],
                "converged": rec["converged"],
                "start_joints_deg": np.degrees(q).tolist(),
                "final_joints_deg": list(rec["final_joints_deg"]),
                "phases_s": phases,
            }
        )
    accuracy.run_reorientation = run
    return {"runs": out, "station_build_s": builds}


_CAMERAS: dict = {}  # per worker process: the station a renderer's frames are timed on


def _camera(width: int, height: int, renderer: str) -> dict:
    """The tracked station for `renderer`, built once per worker process and kept there, so
    that alternating blocks of frames time warm renderers only."""
    key = (width, height, renderer)
    if key not in _CAMERAS:
        from tanview_drake.experiments import render

        s = _scenario(width, height, renderer)
        diagram, station, tracker, _ = render.tracked_station(s)
        ctx = diagram.CreateDefaultContext()
        plant = station.GetSubsystemByName("plant")
        _CAMERAS[key] = {
            "s": s,
            "diagram": diagram,
            "station": station,
            "tracker": tracker,
            "ctx": ctx,
            "plant": plant,
            "frames": 0,
        }
    return _CAMERAS[key]


def _pose(c: dict, k: int) -> None:
    """The arm at its k-th pose of the frame-rate loop: joints 4 and 6 a little further each
    frame, so that no frame repeats the last (RgbdSensor renders when its port is read)."""
    q = c["s"].initial_q().copy()
    q[3] += np.deg2rad(0.05 * (k % 400))
    q[5] += np.deg2rad(0.1 * (k % 400))
    c["plant"].SetPositions(c["plant"].GetMyMutableContextFromRoot(c["ctx"]), q)


def frame_block(width: int, height: int, renderer: str, frames: int, warmup: int = 0, parts: bool = True) -> dict:
    """One block of `frames` renders of the camera alone (after `warmup` untimed ones: the first
    frame builds the renderer's buffers, and Mesa's llvmpipe compiles shader variants over the
    first frames, tens of ms each with RenderEngineGl), each frame's CPU and wall time; then the
    same number of tracked frames split into the render (colour only: nothing reads depth or
    labels), the image noise's pass (a copy of the frame) and the tracker's update."""
    c = _camera(width, height, renderer)
    station, ctx, tracker = c["station"], c["ctx"], c["tracker"]
    st_ctx = station.GetMyContextFromRoot(ctx)
    port = station.GetOutputPort("color_image")
    for _ in range(warmup):
        _pose(c, c["frames"])
        c["frames"] += 1
        port.Eval(st_ctx)
    cpu, wall = [], []
    for _ in range(frames):
        _pose(c, c["frames"])
        c["frames"] += 1
        c0, t0 = time.process_time(), time.perf_counter()
        port.Eval(st_ctx)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
    if not parts:
        return {"cpu_s": cpu, "wall_s": wall}
    noise = c["diagram"].GetSubsystemByName("image_noise")
    noise_ctx, tracker_ctx = noise.GetMyContextFromRoot(ctx), tracker.GetMyContextFromRoot(ctx)
    tracker_state = tracker_ctx.get_discrete_state().Clone()
    parts = {"render": [], "noise pass": [], "tracker": []}
    for _ in range(frames):
        _pose(c, c["frames"])
        c["frames"] += 1
        t = time.process_time()
        port.Eval(st_ctx)
        t1 = time.process_time()
        noise.GetOutputPort("color_image").Eval(noise_ctx)
        t2 = time.process_time()
        tracker.CalcForcedDiscreteVariableUpdate(tracker_ctx, tracker_state)
        t3 = time.process_time()
        # A running tracker's update (its state carried from frame to frame, as in a trial): with
        # its state left at the default, every update would be a first frame's (the FXAA fit run).
        tracker_ctx.SetDiscreteState(tracker_state)
        for k, v in zip(parts, (t1 - t, t2 - t1, t3 - t2), strict=True):
            parts[k].append(v)
    return {"cpu_s": cpu, "wall_s": wall, "parts_s": parts}


def tracked_lights(width: int, height: int, renderer: str) -> dict:
    """The tracked lights at the initial pose (in true-light order) and their RMS error against
    the true projections, for comparing engines."""

    from tanview_drake.experiments import render

    s = _scenario(width, height, renderer)
    with tempfile.TemporaryDirectory() as tmp:
        rep = render.render_tracked(s, tmp)
    order = np.argsort(render.match_to_truth(rep["uv"], rep["truth"]))
    return {"uv": rep["uv"][order].tolist(), "rms_px": rep["rms_px"]}


def frame_rates(width: int, height: int, engines: list[str], frames: int, rounds: int) -> dict:
    """Each engine's frame cost in its own long-lived worker process (two engines in one process
    with a display would share GL contexts), timed in alternating blocks (engine A's block, then
    B's, `rounds` times), so that a shared machine's load falls on both alike: per engine the
    median frame CPU time over every block, and per round the ratio of the engines' block
    medians (whose spread says how far the load moved the figure)."""
    pools = {e: process_pool(1) for e in engines}
    try:
        warm = max(10, frames // 3)
        for e in engines:  # build and warm up every engine before any timing
            pools[e].submit(frame_block, width, height, e, 0, warm).result()
        blocks: dict = {e: [] for e in engines}
        for _ in range(rounds):
            for e in engines:
                blocks[e].append(pools[e].submit(frame_block, width, height, e, frames).result())
        lights = {e: pools[e].submit(tracked_lights, width, height, e).result() for e in engines}
    finally:
        for p in pools.values():
            p.shutdown()
    out = {}
    for e in engines:
        cpu = np.concatenate([b["cpu_s"] for b in blocks[e]])
        wall = np.concatenate([b["wall_s"] for b in blocks[e]])
        parts = {k: np.concatenate([b["parts_s"][k] for b in blocks[e]]) for k in blocks[e][0]["parts_s"]}
        out[e] = {
            "frame_cpu_ms": 1e3 * float(np.median(cpu)),
            "frame_wall_ms": 1e3 * float(np.median(wall)),
            "block_cpu_ms": [1e3 * float(np.median(b["cpu_s"])) for b in blocks[e]],
            "parts_ms": {k: 1e3 * float(np.median(v)) for k, v in parts.items()},
            **lights[e],
        }
    return out


def _in_fresh_process(fn, *args):
    with process_pool(1) as pool:
        return pool.submit(fn, *args).result()


REPO = Path(__file__).resolve().parents[1]


def _trials_in(tree: Path, width: int, height: int, runs: int, kind: str = "projected") -> list[dict]:
    """The trials of `trials` (`kind`: projected, rendered-vtk or rendered-gl), in a fresh
    interpreter that imports the package from `tree`."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, __file__, "--_trials-json", kind, "--runs", str(runs), "--width", str(width)]
    out = subprocess.run([*cmd, "--height", str(height)], env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        sys.exit(f"bench: error: the trials under {tree} failed: {out.stderr.strip().splitlines()[-1:]}")
    res = json.loads(out.stdout.strip().splitlines()[-1])
    for r in res["runs"]:
        r["station_build_s"] = res["station_build_s"]
    return res["runs"]


def compare_with(
    rev: str,
    width: int,
    height: int,
    runs: int,
    rounds: int,
    frames: tuple[int, int] | None = None,
    kinds: Sequence[str] = ("projected",),
) -> None:
    """Trials of revision `rev` and of this tree in alternating fresh processes, for each of
    `kinds` (projected, rendered-vtk, rendered-gl); first, with `frames` (frames a block,
    rounds), their frame costs (`compare_frames`)."""
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "archive", rev], cwd=REPO, capture_output=True, check=False)
        if archive.returncode != 0:
            sys.exit(f"bench: error: no git revision {rev!r}: {archive.stderr.decode().strip()}")
        subprocess.run(["tar", "-x", "-C", tmp], input=archive.stdout, check=True)
        trees = {rev: Path(tmp), "now": REPO}
        if frames:
            engines = ["vtk"] + (["gl"] if _gl_display_problem() is None else [])
            compare_frames(trees, width, height, engines, *frames)
        for kind in kinds if rounds else ():
            cpu: dict = {k: [] for k in trees}
            last: dict = {}
            for k in range(rounds):
                for name, tree in trees.items():
                    last[name] = _trials_in(tree, width, height, runs, kind)
                    cpu[name].append(float(np.mean([r["cpu_s"] for r in last[name]])))
                print(f"round {k + 1}: {kind}, CPU s a trial {rev} {cpu[rev][-1]:.3f}, now {cpu['now'][-1]:.3f}")
            _print_ab(kind, rev, rounds, cpu, last)


def _print_ab(kind: str, rev: str, rounds: int, cpu: dict, last: dict) -> None:
    a, b = np.asarray(cpu[rev]), np.asarray(cpu["now"])
    print(
        f"{kind} trial, CPU s (median of {rounds} rounds): {rev} {np.median(a):.3f} ({a.min():.3f}-{a.max():.3f}), "
        f"now {np.median(b):.3f} ({b.min():.3f}-{b.max():.3f}); now / {rev} per round "
        + ", ".join(f"{r:.3f}" for r in b / a)
        + f" (median {np.median(b / a):.3f})",
        flush=True,
    )

    # The same trials on both trees: the start poses are drawn by each tree's own experiment from
    # the same (scenario, seed, run), so they must agree (a tree whose draw differs is not timed
    # on the same work, and the ratio above would not say what it seems to).
    def largest_gap(key: str) -> float:
        pairs = [(x[key], y[key]) for x, y in zip(last[rev], last["now"], strict=True) if key in x]
        return max((float(np.max(np.abs(np.subtract(a, b)))) for a, b in pairs), default=float("nan"))

    d = largest_gap("start_joints_deg")
    print(f"  the same trials on both trees (seed 0, default scenario, {kind}): start poses within {d:.2g} deg")
    moved = largest_gap("final_joints_deg")
    print(f"  final joints of the two trees' runs differ by at most {moved:.3g} deg (whether the change moved them)")
    builds = {k: v[0]["station_build_s"] for k, v in last.items() if v and "station_build_s" in v[0]}
    if builds:
        print(
            "  a station's build, CPU s (first in a process / the next, last round): "
            + ", ".join(f"{k} {a:.3f} / {b:.3f}" for k, (a, b) in builds.items())
        )
    for x, y in zip(last[rev], last["now"], strict=True):
        print(
            f"  run {x['run']}: simulated s {x['sim_s']:.2f} -> {y['sim_s']:.2f}, updates {x['updates']} -> "
            f"{y['updates']}, joint error {x['joint_error_deg']:.5f} -> {y['joint_error_deg']:.5f} deg, "
            f"T_p(S) {x['tangent_plane_error_deg']:.5f} -> {y['tangent_plane_error_deg']:.5f} deg",
            flush=True,
        )


def _frame_worker(width: int, height: int, renderer: str) -> None:
    """One side of `compare_frames`: a warm camera in this interpreter; each line on stdin is a
    block's frame count, answered with the block's median frame CPU time (ms) on stdout."""
    frame_block(width, height, renderer, 0, warmup=30, parts=False)
    print("ready", flush=True)
    for line in sys.stdin:
        block = frame_block(width, height, renderer, int(line), parts=False)
        print(f"{1e3 * float(np.median(block['cpu_s'])):.4f}", flush=True)


def compare_frames(trees: dict, width: int, height: int, engines: list[str], frames: int, rounds: int) -> None:
    """A frame's CPU time with each tree's package and each engine: one long-lived worker per
    (tree, engine), all warm before any timing, timed in alternating blocks (every worker's block
    in turn, `rounds` times) so that a shared machine's load falls on all of them alike; per
    engine each round's ratio of the trees, and per tree each round's gl/vtk frame rate."""
    workers = {}
    for name, tree in trees.items():
        for e in engines:
            cmd = [sys.executable, __file__, "--_frame-worker", e, "--width", str(width), "--height", str(height)]
            workers[name, e] = subprocess.Popen(
                cmd,
                env={**os.environ, "PYTHONPATH": str(tree)},
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                text=True,
            )
    try:
        for key, w in workers.items():
            if w.stdout.readline().strip() != "ready":
                sys.exit(f"bench: error: the frame worker for {key} did not start")
        ms: dict = {k: [] for k in workers}
        for _ in range(rounds):
            for key, w in workers.items():
                w.stdin.write(f"{frames}\n")
                w.stdin.flush()
                ms[key].append(float(w.stdout.readline()))
    finally:
        for w in workers.values():
            w.stdin.close()
            w.wait()
    (base, now), f2 = list(trees), lambda v: ", ".join(f"{x:.2f}" for x in v)
    print(f"\nframes at {width}x{height}, {rounds} alternating blocks of {frames} each (block medians, CPU ms):")
    for e in engines:
        a, b = np.asarray(ms[base, e]), np.asarray(ms[now, e])
        print(
            f"  {e}: {base} {np.median(a):.2f} ({a.min():.2f}-{a.max():.2f}), now {np.median(b):.2f} "
            f"({b.min():.2f}-{b.max():.2f}); now / {base} per round {f2(b / a)} (median {np.median(b / a):.3f})"
        )
    if "gl" in engines and "vtk" in engines:
        for name in trees:
            r = np.asarray(ms[name, "vtk"]) / np.asarray(ms[name, "gl"])
            print(f"  gl / vtk frame rate, {name}: median {np.median(r):.2f}x (per round {f2(r)})")


def _rtf(rows: list[dict]) -> float:
    return sum(r["sim_s"] for r in rows) / sum(r["cpu_s"] for r in rows)


def main() -> None:
    ap = OneLineParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=whole("--runs"), default=2, help="trials per camera mode (default 2)")
    ap.add_argument(
        "--frames", type=whole("--frames"), default=40, help="frames in each timed block of a renderer (default 40)"
    )
    ap.add_argument("--rounds", type=whole("--rounds"), default=5, help="alternating blocks per renderer (default 5)")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--no-rendered", action="store_true", help="skip the rendered trials (minutes each)")
    ap.add_argument("--baseline", help="git revision whose projected trials to time against this tree's, alternating")
    ap.add_argument(
        "--ab-rounds", type=whole("--ab-rounds"), default=4, help="alternating rounds with --baseline (default 4)"
    )
    ap.add_argument(
        "--ab-frames",
        action="store_true",
        help="with --baseline, also time both trees' frames (vtk, and gl where a display is), alternating blocks",
    )
    ap.add_argument(
        "--ab-trials",
        default="projected",
        help="with --baseline, the trials to compare, comma-separated: projected, rendered-vtk, rendered-gl "
        "(default projected)",
    )
    ap.add_argument("--_trials-json", help=argparse.SUPPRESS)
    ap.add_argument("--_frame-worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    w, h = args.width, args.height
    if not (args._trials_json or args._frame_worker):
        checked_camera("bench_trials", f"camera: {{width: {w}, height: {h}}}")
    if args._trials_json:  # one side of --baseline, in its own interpreter
        camera, _, renderer = args._trials_json.partition("-")
        print(json.dumps(trials(w, h, camera, args.runs, renderer or "vtk")))
        return
    if args._frame_worker:  # one side of --ab-frames, in its own interpreter
        _frame_worker(w, h, args._frame_worker)
        return
    if args.baseline:
        frames = (args.frames, args.rounds) if args.ab_frames else None
        kinds = [k.strip() for k in args.ab_trials.split(",") if k.strip()]
        bad = [k for k in kinds if k not in ("projected", "rendered-vtk", "rendered-gl")]
        if bad:
            sys.exit(f"bench: error: --ab-trials: unknown trial kind {bad[0]!r} (projected, rendered-vtk, rendered-gl)")
        compare_with(args.baseline, w, h, args.runs, args.ab_rounds, frames, kinds)
        return

    plant = _in_fresh_process(plant_alone, w, h, 25.0)
    plant_rtf = plant["sim_s"] / plant["cpu_s"]
    print(f"plant alone: real-time factor {plant_rtf:.1f} (25 s simulated in {plant['cpu_s']:.2f} s CPU)")

    rows = [("projected", "vtk")] + ([] if args.no_rendered else [("rendered", "vtk")])
    no_display = _gl_display_problem()
    if not args.no_rendered and no_display is None:
        rows.append(("rendered", "gl"))
    results = {}
    head = f"{'trial':18s} {'RTF':>6s} {'/plant':>7s} {'CPU s/trial':>12s} {'wall s':>7s} {'sim s':>6s}"
    print(f"\n{head}  errors (joint, T_p, deg)")
    for camera, renderer in rows:
        res = _in_fresh_process(trials, w, h, camera, args.runs, renderer)["runs"]
        results[(camera, renderer)] = res
        rtf = _rtf(res)
        cpu = np.mean([r["cpu_s"] for r in res])
        errs = ", ".join(f"({r['joint_error_deg']:.3f}, {r['tangent_plane_error_deg']:.3f})" for r in res)
        name = camera if camera == "projected" else f"{camera} ({renderer})"
        print(
            f"{name:18s} {rtf:6.2f} {rtf / plant_rtf:7.3f} {cpu:12.2f} "
            f"{np.mean([r['wall_s'] for r in res]):7.2f} {np.mean([r['sim_s'] for r in res]):6.1f}  {errs}"
        )
        names = list(dict.fromkeys(k for r in res for k in r["phases_s"]))
        mean = {k: np.mean([r["phases_s"].get(k, 0.0) for r in res]) for k in names}
        print(f"{'':18s} simulated s by phase (mean): " + ", ".join(f"{k} {v:.2f}" for k, v in mean.items() if v > 0))

    engines = ["vtk"] + (["gl"] if no_display is None else [])
    print(f"\nrenderers at {w}x{h}: {args.rounds} alternating blocks of {args.frames} frames each, CPU medians:")
    fr = frame_rates(w, h, engines, args.frames, args.rounds)
    for name, f in fr.items():
        print(
            f"  {name}: {1e3 / f['frame_cpu_ms']:.1f} frames per CPU second ({f['frame_cpu_ms']:.1f} ms a frame; "
            f"wall {f['frame_wall_ms']:.1f} ms); blocks {', '.join(f'{b:.1f}' for b in f['block_cpu_ms'])} ms; "
            f"light RMS {f['rms_px']:.3f} px"
        )
        print(f"     a tracked frame, CPU ms: {', '.join(f'{k} {v:.2f}' for k, v in f['parts_ms'].items())}")
    if "gl" in fr:
        g, v = fr["gl"], fr["vtk"]
        d = np.abs(np.asarray(g["uv"]) - np.asarray(v["uv"])).max()
        per_round = np.asarray(v["block_cpu_ms"]) / np.asarray(g["block_cpu_ms"])
        print(
            f"  gl / vtk frame rate (CPU): {v['frame_cpu_ms'] / g['frame_cpu_ms']:.2f}x "
            f"(per round {', '.join(f'{r:.2f}' for r in per_round)}); "
            f"wall {v['frame_wall_ms'] / g['frame_wall_ms']:.2f}x; light centroids differ by at most {d:.3f} px"
        )
        a, b = results.get(("rendered", "vtk")), results.get(("rendered", "gl"))
        if a and b:
            tv = [r["tangent_plane_error_deg"] for r in a]
            tg = [r["tangent_plane_error_deg"] for r in b]
            pairs = ", ".join(f"{x:.3f} vs {y:.3f}" for x, y in zip(tv, tg, strict=True))
            print(f"  tangent-plane error per run, vtk vs gl: {pairs}")
    else:
        print(f"  gl: not measured ({no_display}; `make xvfb`, then run under `xvfb-run -a`)")


if __name__ == "__main__":
    main()
