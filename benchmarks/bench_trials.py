"""What one accuracy trial costs, measured in one run and printed side by side (figures, not timed
tests; issue 11's "cheaper trials"):

- the plant alone: the station (arm, object, camera never read) under a constant command, its
  real-time factor (simulated seconds per CPU second);
- a projected-camera trial (`tanview accuracy --camera projected`) and a rendered one: their
  real-time factors as ratios to the plant's, and their CPU seconds;
- the frame rate of RenderEngineVtk and, where an X display is available, RenderEngineGl, and
  whether their figures agree (tracked light centroids; a rendered trial's tangent-plane error);
- where a tracked frame's CPU time goes with each: the render, the image-noise pass, the tracker.

Each measurement runs in a fresh spawned process (CPU time is that process's own; two render
engines in one process with a display would share GL contexts). On a shared machine CPU time is
the figure to read; wall time is printed beside it.

Usage: .venv/bin/python benchmarks/bench_trials.py [--runs 2] [--frames 60] [--no-rendered]
           [--width 640 --height 480]
       (for gl: `make xvfb`, then `xvfb-run -a .venv/bin/python benchmarks/bench_trials.py`)
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tanview_drake.experiments.workers import process_pool
from tanview_drake.sim.station import gl_display_problem


def _scenario(width: int, height: int, renderer: str = "vtk"):
    from tanview_drake.sim.scenario import load_scenario

    return load_scenario(data=f"camera: {{width: {width}, height: {height}, renderer: {renderer}}}")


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
    build (imports, first render), so that only the trials are counted."""
    import tempfile

    from tanview_drake.experiments import accuracy, render

    s = _scenario(width, height, renderer)
    q_goal, starts = accuracy.start_poses(s, runs, 0)
    with tempfile.TemporaryDirectory() as tmp:
        render.render_tracked(s, tmp)  # the warm-up: imports, the first render
    out = []
    for k, q in enumerate(starts):
        c0, t0 = time.process_time(), time.perf_counter()
        rec = accuracy.one_run((s, k, q_goal, q, camera, 0.05, 0))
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
            }
        )
    return {"runs": out}


def frame_rate(width: int, height: int, renderer: str, frames: int) -> dict:
    """Frames per second of the camera alone (a new pose each frame, so nothing is cached), and
    the tracked lights at the initial pose (in true-light order) for comparing engines."""
    from tanview_drake.experiments import render

    s = _scenario(width, height, renderer)
    diagram, station, tracker, _ = render.tracked_station(s)
    ctx = diagram.CreateDefaultContext()
    plant = station.GetSubsystemByName("plant")
    st_ctx = station.GetMyContextFromRoot(ctx)
    port = station.GetOutputPort("color_image")
    q0 = s.initial_q()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), q0)
    # Warm-up frames at other poses: the first frame builds the renderer's buffers, and Mesa's
    # llvmpipe compiles shader variants over the first few frames (tens of ms each with
    # RenderEngineGl), which a trial's ~600 frames amortise but 60 timed frames would not.
    for i in range(max(5, frames // 6)):
        q = q0.copy()
        q[3] += np.deg2rad(0.05 * (i + 1))
        plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), q)
        port.Eval(st_ctx)
    c0, t0 = time.process_time(), time.perf_counter()
    for i in range(frames):
        q = q0.copy()
        q[3] += np.deg2rad(0.1 * (i + 1))
        plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), q)
        port.Eval(st_ctx)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    # Where a tracked frame's CPU time goes: the render (colour only: nothing reads depth or
    # labels, and RgbdSensor renders an image only when its port is read), the image noise's pass
    # (a copy of the frame; with noise, the noise too) and the tracker's update on it.
    noise = diagram.GetSubsystemByName("image_noise")
    noise_ctx, tracker_ctx = noise.GetMyContextFromRoot(ctx), tracker.GetMyContextFromRoot(ctx)
    tracker_state = tracker_ctx.get_discrete_state().Clone()
    parts = {"render": 0.0, "noise pass": 0.0, "tracker": 0.0}
    for i in range(frames):
        q = q0.copy()
        q[3] -= np.deg2rad(0.1 * (i + 1))
        plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), q)
        c = time.process_time()
        port.Eval(st_ctx)
        c, parts["render"] = time.process_time(), parts["render"] + time.process_time() - c
        noise.GetOutputPort("color_image").Eval(noise_ctx)
        c, parts["noise pass"] = time.process_time(), parts["noise pass"] + time.process_time() - c
        tracker.CalcForcedDiscreteVariableUpdate(tracker_ctx, tracker_state)
        parts["tracker"] += time.process_time() - c
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        rep = render.render_tracked(s, tmp)
    order = np.argsort(render.match_to_truth(rep["uv"], rep["truth"]))
    return {
        "fps_wall": frames / wall,
        "fps_cpu": frames / cpu,
        "frame_ms": {k: 1e3 * v / frames for k, v in parts.items()},
        "uv": rep["uv"][order].tolist(),
        "rms_px": rep["rms_px"],
    }


def _in_fresh_process(fn, *args):
    with process_pool(1) as pool:
        return pool.submit(fn, *args).result()


def _rtf(rows: list[dict]) -> float:
    return sum(r["sim_s"] for r in rows) / sum(r["cpu_s"] for r in rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=2, help="trials per camera mode (default 2)")
    ap.add_argument("--frames", type=int, default=60, help="frames for each renderer's frame rate (default 60)")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--no-rendered", action="store_true", help="skip the rendered trials (minutes each)")
    args = ap.parse_args()
    w, h = args.width, args.height

    plant = _in_fresh_process(plant_alone, w, h, 25.0)
    plant_rtf = plant["sim_s"] / plant["cpu_s"]
    print(f"plant alone: real-time factor {plant_rtf:.1f} (25 s simulated in {plant['cpu_s']:.2f} s CPU)")

    rows = [("projected", "vtk")] + ([] if args.no_rendered else [("rendered", "vtk")])
    no_display = gl_display_problem()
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

    print(f"\nrenderers at {w}x{h}, {args.frames} frames:")
    fr = {"vtk": _in_fresh_process(frame_rate, w, h, "vtk", args.frames)}
    if no_display is None:
        fr["gl"] = _in_fresh_process(frame_rate, w, h, "gl", args.frames)
    for name, f in fr.items():
        print(
            f"  {name}: {f['fps_wall']:.1f} fps wall, {f['fps_cpu']:.1f} fps per CPU second; "
            f"light RMS {f['rms_px']:.3f} px"
        )
        ms = f["frame_ms"]
        print(f"     a tracked frame, CPU ms: {', '.join(f'{k} {v:.2f}' for k, v in ms.items())}")
    if "gl" in fr:
        d = np.abs(np.asarray(fr["gl"]["uv"]) - np.asarray(fr["vtk"]["uv"])).max()
        print(
            f"  gl / vtk frame rate: {fr['gl']['fps_wall'] / fr['vtk']['fps_wall']:.2f}x wall, "
            f"{fr['gl']['fps_cpu'] / fr['vtk']['fps_cpu']:.2f}x CPU; light centroids differ by at most {d:.3f} px"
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
