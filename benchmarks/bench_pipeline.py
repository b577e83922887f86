"""Speed of the pipeline, measured in one run and printed side by side (ratios, not timed tests):

- median render time of one 640×480 colour frame, and of the LightTracker's update on it (a
  running tracker's: initialised on that frame, past the frames that tell it the renderer);
- real-time factor of the station with the 30 Hz tracker, against the render-only bound
  1 / (30 × render time);
- cost of one AdaptiveController update and of one CEvaluator evaluation.

- with --baseline REV, the update of git revision REV's LightTracker (its systems/light_tracker.py
  on its whole vision package: benchmarks/baseline.load_tracker), a running tracker's on the same
  frame, timed in turns with today's (the machine's load changes between runs, not within one);
- with --noise S, the tracker's frames carry the camera's intensity noise of S grey levels
  (ImageNoise's, one fixed draw): its rings are read through the censored normal on black.

Usage: .venv/bin/python benchmarks/bench_pipeline.py [--width 640 --height 480 --seconds 5]
       [--baseline 2d6eb9c] [--noise 8]
"""

import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _options import OneLineParser, checked_camera, number  # noqa: E402
from baseline import load_tracker  # noqa: E402

from tanview_drake import AdaptiveController, CEvaluator
from tanview_drake.core import affine
from tanview_drake.experiments.render import tracked_station
from tanview_drake.sim.kinematic_camera import KinematicCamera


def median_time(fn, n):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main():
    ap = OneLineParser()
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument(
        "--seconds",
        type=number("--seconds", 0.0, lo_open=True, unit="of seconds"),
        default=5.0,
        help="simulated seconds for the real-time factor",
    )
    ap.add_argument("--baseline", help="git revision whose LightTracker (and vision package) is also timed")
    ap.add_argument(
        "--noise",
        # The scenario's image_noise_std bounds: 300 ran, a noise wider than the 8-bit range.
        type=number("--noise", 0.0, 255.0, unit="of grey levels"),
        default=0.0,
        help="intensity noise (grey levels) on the tracker's frames",
    )
    args = ap.parse_args()
    baseline = load_tracker(args.baseline) if args.baseline else None
    s = checked_camera("bench_pipeline", f"camera: {{width: {args.width}, height: {args.height}}}")

    # Render: a new pose each frame so nothing is cached.
    cam = KinematicCamera(s)
    q0 = s.initial_q()
    k = [0]

    def render():
        q = q0.copy()
        q[3] += 1e-4 * k[0]
        k[0] += 1
        cam.render(q)

    render()
    t_render = median_time(render, 60)

    # Tracker update on a rendered frame (forced update on its own context).
    from pydrake.systems.sensors import ImageRgba8U

    from tanview_drake.sim.tracking import make_light_tracker
    from tanview_drake.vision.image_noise import add_image_noise
    from tanview_drake.vision.tracking import RIM_FIT_EVIDENCE_FRAMES

    def noisy(rgba: np.ndarray, draw: int) -> np.ndarray:
        return add_image_noise(rgba, args.noise, draw)

    tracker = make_light_tracker(s)
    tracker_ctx = tracker.CreateDefaultContext()
    frame = ImageRgba8U(args.width, args.height)
    frame.mutable_data[:] = noisy(cam.render(q0), 0)
    tracker.GetInputPort("color_image").FixValue(tracker_ctx, frame)
    tracker_state = tracker_ctx.get_discrete_state().Clone()
    # The update of a running tracker: initialised on the frame, and past the frames in which it
    # learns whether the renderer anti-aliases (vision.tracking.rim_fit_due; an anti-aliased run
    # then tries the rim fit on one frame in RIM_FIT_RETRY_FRAMES, a point-sampled run on each).
    for _ in range(RIM_FIT_EVIDENCE_FRAMES + 1):
        tracker.CalcForcedDiscreteVariableUpdate(tracker_ctx, tracker_state)
        tracker_ctx.SetDiscreteState(tracker_state)
    if baseline is not None:
        # The old tracker brought to the same running state the same way, on its own context.
        old_tracker = baseline.LightTracker(
            tracker.n_lights, period=tracker.period, expected_size=tracker.params.expected_size, params=tracker.params
        )
        old_ctx = old_tracker.CreateDefaultContext()
        old_tracker.GetInputPort("color_image").FixValue(old_ctx, frame)
        old_state = old_ctx.get_discrete_state().Clone()
        for _ in range(RIM_FIT_EVIDENCE_FRAMES + 1):
            old_tracker.CalcForcedDiscreteVariableUpdate(old_ctx, old_state)
            old_ctx.SetDiscreteState(old_state)

    # The first frame's update (uninitialised, the rim fit tried), as this benchmark timed it before.
    first_ctx = tracker.CreateDefaultContext()
    tracker.GetInputPort("color_image").FixValue(first_ctx, frame)

    # Step 1's FXAA fit runs on the first frame at rest only (vision.tracking.fxaa_at_rest): the
    # running update above reuses its correction. Also timed: a frame in motion (the lights moved
    # beyond the rest bound: the outline circles) and the first frame of a rest period (the fit).
    moved_q = q0.copy()
    moved_q[3] += 2e-3
    moved = ImageRgba8U(args.width, args.height)
    moved.mutable_data[:] = noisy(cam.render(moved_q), 1)
    motion_ctx = tracker_ctx.Clone()
    tracker.GetInputPort("color_image").FixValue(motion_ctx, moved)
    rest_ctx = motion_ctx.Clone()
    tracker.CalcForcedDiscreteVariableUpdate(rest_ctx, tracker_state)
    rest_ctx.SetDiscreteState(tracker_state)

    def track():
        tracker.CalcForcedDiscreteVariableUpdate(tracker_ctx, tracker_state)

    def track_motion():
        tracker.CalcForcedDiscreteVariableUpdate(motion_ctx, tracker_state)

    def track_rest_start():
        tracker.CalcForcedDiscreteVariableUpdate(rest_ctx, tracker_state)

    def track_first():
        tracker.CalcForcedDiscreteVariableUpdate(first_ctx, tracker_state)

    def track_baseline():
        old_tracker.CalcForcedDiscreteVariableUpdate(old_ctx, old_state)

    # Wall time, and the process's own CPU time (thread_time: OpenCV runs on one thread here),
    # which a loaded machine inflates far less than the wall time its waits add to. In alternating
    # blocks of BLOCK updates of each kind (the load falls on every kind alike): one at a time, a
    # running update timed right after a 13 ms FXAA fit ran on caches that fit had filled
    # (2.85 ms against 1.9 ms in blocks, the same code); in a trial a tracker update follows a
    # render, whose cost the render figure above carries.
    BLOCK = 10
    t_track, t_track_base, t_first, t_motion, t_rest = [], [], [], [], []
    c_track, c_track_base = [], []
    for _ in range(20):
        for fn, ts, cs in (
            (track, t_track, c_track),
            (track_first, t_first, []),
            (track_motion, t_motion, []),
            (track_rest_start, t_rest, []),
        ) + (((track_baseline, t_track_base, c_track_base),) if baseline else ()):
            for _ in range(BLOCK):
                c0 = time.thread_time()
                t0 = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t0)
                cs.append(time.thread_time() - c0)
    t_track, t_first = float(np.median(t_track)), float(np.median(t_first))
    t_render_again = median_time(render, 30)  # the load may have changed while tracking

    # Station + 30 Hz tracker, arm moving (joint 4 sinusoid) so frames differ.
    diagram, station, tracker, _ = tracked_station(s)
    ctx = diagram.CreateDefaultContext()
    plant = station.GetSubsystemByName("plant")
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), q0)
    diagram.GetInputPort("joint_desired_state").FixValue(ctx, np.r_[q0, np.zeros(6)])
    sim = Simulator(diagram, ctx)
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(args.seconds)
    rtf = args.seconds / (time.perf_counter() - t0)
    bound = 1.0 / (30.0 * t_render)

    # Controller and evaluator costs.
    # A lone controller in a Simulator: one AdvanceTo per 1 Hz update (includes the small
    # Simulator overhead, so it bounds the update cost from above).
    ctrl = AdaptiveController(period=1.0)
    csim = Simulator(ctrl)
    cctx = csim.get_mutable_context()
    ctrl.GetInputPort("enable").FixValue(cctx, [1.0])
    kk = [0]

    def control():
        q = ctrl.GetOutputPort("joint_offsets").Eval(cctx)
        ctrl.GetInputPort("control_vector").FixValue(cctx, np.array([[1.2, 0.3], [-0.4, 0.9]]) @ (q - 0.05))
        csim.AdvanceTo(kk[0] + 0.5)
        kk[0] += 1

    t_ctrl = median_time(control, 300)

    ev = CEvaluator("signed")
    ectx = ev.CreateDefaultContext()
    R = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    Pi0 = R[:2]
    _, _, Xi0 = affine.camera_vectors(Pi0)
    ev.GetInputPort("tangent_plane").FixValue(ectx, np.r_[Xi0, affine.tangent_vector(Pi0, [0.8, 0.6])])
    ev.GetInputPort("tangent_plane_valid").FixValue(ectx, [1.0])
    ev.GetInputPort("projection_valid").FixValue(ectx, [1.0])
    j = [0]

    def evaluate():
        j[0] += 1
        ev.GetInputPort("projection").FixValue(ectx, affine.pi_to_vector(Pi0 + 1e-3 * j[0], np.zeros(2)))
        ev.GetOutputPort("control_vector").Eval(ectx)

    t_eval = median_time(evaluate, 500)

    print(f"resolution                         {args.width}x{args.height}")
    print(f"intensity noise on tracker frames  {args.noise:7.2f} grey levels")
    print(f"render per frame (median)          {1e3 * t_render:7.2f} ms")
    print(f"tracker update per frame (median)  {1e3 * t_track:7.2f} ms   (goal <= 2 ms at 640x480)")
    print(f"tracker update CPU time (median)   {1e3 * float(np.median(c_track)):7.2f} ms   (its own thread's)")
    print(f"tracker first-frame update (median) {1e3 * t_first:6.2f} ms   (uninitialised, the rim fit tried)")
    print(f"tracker update, a frame in motion   {1e3 * float(np.median(t_motion)):6.2f} ms   (the outline circles)")
    print(f"tracker update, a rest period's first {1e3 * float(np.median(t_rest)):4.2f} ms   (Step 1's FXAA fit)")
    print(
        f"tracker update / render              {100 * t_track / np.mean([t_render, t_render_again]):5.1f} %"
        "   (the same run's render, before and after: a figure the machine's load cancels from)"
    )
    if baseline is not None:
        t_base = float(np.median(t_track_base))
        print(
            f"tracker update with {args.baseline} tracker {1e3 * t_base:7.2f} ms   "
            f"({t_base / t_track:.2f}x today's, timed in turns; today / {args.baseline} {t_track / t_base:.2f})"
        )
        c_base = float(np.median(c_track_base))
        print(
            f"  ... its CPU time                 {1e3 * c_base:7.2f} ms   "
            f"({c_base / float(np.median(c_track)):.2f}x today's)"
        )
    print(f"render-only real-time bound        {bound:7.2f} x   (1 / (30 x render))")
    print(
        f"station + 30 Hz tracker            {rtf:7.2f} x real time = {100 * rtf / bound:5.1f} % of the bound"
        "   (goal >= 90 %)"
    )
    print(f"AdaptiveController update          {1e3 * t_ctrl:7.3f} ms   (goal <= 1 ms)")
    print(f"CEvaluator evaluation              {1e3 * t_eval:7.3f} ms   (goal <= 0.2 ms)")


if __name__ == "__main__":
    main()
