"""Timing check (not a test): median tanview_drake.vision.tracking.track_frame time on a
synthetic 640x480 RGBA frame with 5 white lights (7-9 px radius) over a dim
coloured ellipse, the lights drifting a few pixels per frame, and on the default scenario's
rendered first frame (its FXAA state carried from frame to frame, as the LightTracker's: the FXAA
fit on a rest period's first frame only); of which detect_blobs (the rim fit tried, the FXAA fit
not: the tracker's call). With --baseline REV the detector of git revision
REV is timed in the same run, frame by frame alternately, and the ratio printed (the machine's
load changes from run to run, not within one).

    .venv/bin/python benchmarks/bench_tracker.py [--frames 300] [--baseline 2d6eb9c]

The whole LightTracker of a revision against today's: its update's time is
`bench_pipeline.py --baseline REV`, its outputs frame by frame `check_tracker_replay.py --baseline
REV` (this script's --tree did both until 2026-12-17).
"""

import argparse
import inspect
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from baseline import load_detection, tracking_with  # noqa: E402

from tanview_drake.vision import detection  # noqa: E402
from tanview_drake.vision.tracking import (  # noqa: E402
    RIM_FIT_STATE0,
    TrackParams,
    next_rim_fit_state,
    rim_fit_due,
    track_frame,
)

H, W = 480, 640
PATTERN = np.array([[250.3, 180.7], [330.1, 190.2], [290.6, 250.4], [230.9, 300.8], [350.2, 310.5]])


def frame(offset):
    img = np.zeros((H, W, 4), np.uint8)
    img[..., 3] = 255
    cv2.ellipse(img, (320, 260), (150, 90), 15, 0, 360, (90, 50, 25, 255), -1, cv2.LINE_AA)
    shift = 4  # sub-pixel centres
    for k, (x, y) in enumerate(PATTERN + offset):
        cv2.circle(
            img,
            (int(round(x * 16)), int(round(y * 16))),
            (7 + k % 3) * 16,
            (255, 255, 255, 255),
            -1,
            cv2.LINE_AA,
            shift,
        )
    return img


def rendered_frame():
    """The default scenario's first frame (None without Drake's renderer)."""
    try:
        from tanview_drake.sim.kinematic_camera import KinematicCamera
        from tanview_drake.sim.scenario import load_scenario
    except ImportError:
        return None
    s = load_scenario()
    return KinematicCamera(s).render(s.initial_q())


def timed(fns, frames):
    """Per function, the times (s) of one call on each frame; the functions take turns on every
    frame, in alternating order, so that a change of load hits them alike."""
    ts = [[] for _ in fns]
    for k, f in enumerate(frames):
        order = range(len(fns)) if k % 2 == 0 else reversed(range(len(fns)))
        for i in order:
            t0 = time.perf_counter()
            fns[i](f)
            ts[i].append(time.perf_counter() - t0)
    return [(1e3 * float(np.median(t)), 1e3 * float(np.percentile(t, 95))) for t in ts]


def tracker(det):
    """A track_frame loop over consecutive frames, detecting with module `det`, the rim fit tried
    where the LightTracker would (vision.tracking.rim_fit_due; an earlier detector always tries it)."""
    params = TrackParams(expected_size=(W, H))
    state = {"uv": None, "lk": None, "valid": 0, "rim": np.array(RIM_FIT_STATE0), "blobs": 0, "fxaa": {}}
    adaptive = "rim_fit" in inspect.signature(det.detect_blobs).parameters

    def step(img):
        rim_fit = not adaptive or rim_fit_due(state["rim"], state["blobs"])
        with tracking_with(det):
            # (The previous result's FXAA state, as the LightTracker passes it: the fit at rest only.)
            r = track_frame(state["uv"], img, 5, params, state["lk"], rim_fit=rim_fit, **state["fxaa"])
        state["uv"], state["lk"] = r.uv, r.last_known
        state["fxaa"] = {"outline_uv": r.outline_uv, "fxaa_at": r.fxaa_at, "fxaa_correction": r.fxaa_correction}
        state["valid"] += int(r.valid.sum())
        if adaptive:
            state["rim"], state["blobs"] = next_rim_fit_state(state["rim"], rim_fit, r.blobs), r.n_blobs

    return step, state


def detect_as_tracked(det):
    """`det`'s detect_blobs as the tracker calls it on a frame: without the FXAA fit, which runs at
    rest only (an earlier detector without it: as it is)."""
    if "fxaa_fit" in inspect.signature(det.detect_blobs).parameters:
        return lambda f: det.detect_blobs(f, fxaa_fit=False)
    return det.detect_blobs


def fail(message: str) -> None:
    """Bad input: one line, exit 2."""
    print(f"bench: error: {message}", file=sys.stderr)
    sys.exit(2)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--baseline", help="git revision whose vision/detection.py to time alongside")
    args = ap.parse_args()
    n = args.frames
    if n < 1:
        fail(f"--frames must be >= 1, got {n}")
    # As in a run: the LightTracker puts OpenCV on one thread (its thread pool stalls under load).
    cv2.setNumThreads(1)
    dets = [("now", detection)] + ([(args.baseline, load_detection(args.baseline))] if args.baseline else [])
    offs = [np.array([3.0 * np.sin(0.1 * k), 2.0 * np.cos(0.13 * k)]) for k in range(n)]
    frames = [frame(o) for o in offs]
    steps = [tracker(d) for _, d in dets]
    for (step, state), (_, d) in zip(steps, dets, strict=True):
        step(frames[0])  # warm-up
        detect_as_tracked(d)(frames[0])
        state["valid"] = 0
    t_track = timed([s for s, _ in steps], frames)
    t_det = timed([detect_as_tracked(d) for _, d in dets], frames)
    rendered = rendered_frame()
    t_rend = None
    if rendered is not None:
        t_rend = timed([detect_as_tracked(d) for _, d in dets], [rendered] * n)
    print(f"640x480, 5 lights, {n} frames; median / p95 ms")
    for i, (name, _) in enumerate(dets):
        valid = steps[i][1]["valid"]
        print(
            f"[{name}] track_frame {t_track[i][0]:.3f} / {t_track[i][1]:.3f}   detect_blobs {t_det[i][0]:.3f} / "
            f"{t_det[i][1]:.3f}"
            + (f"   detect_blobs on a rendered frame {t_rend[i][0]:.3f} / {t_rend[i][1]:.3f}" if t_rend else "")
            + f"   ({valid}/{5 * n} light-frames valid)"
        )
    if len(dets) == 2:
        ratio = [t_track[1][0] / t_track[0][0], t_det[1][0] / t_det[0][0]]
        if t_rend:
            ratio.append(t_rend[1][0] / t_rend[0][0])
        print(f"speed-up {args.baseline} -> now: " + ", ".join(f"{r:.2f}x" for r in ratio) + " (same order as above)")
    try:
        from pydrake.systems.sensors import ImageRgba8U

        from tanview_drake import LightTracker

        sysm = LightTracker(5, expected_size=(W, H))
        ctx = sysm.CreateDefaultContext()
        imgs = []
        for f in frames[:100]:
            im = ImageRgba8U(W, H)
            im.mutable_data[:] = f
            imgs.append(im)

        def leaf(im):
            sysm.get_input_port(0).FixValue(ctx, im)
            st = ctx.get_discrete_state().Clone()
            sysm.CalcForcedDiscreteVariableUpdate(ctx, st)
            ctx.SetDiscreteState(st)

        ((lmed, lp95),) = timed([leaf], imgs)
        print(f"LightTracker forced update (incl. FixValue): median {lmed:.3f} ms, p95 {lp95:.3f} ms")
    except ImportError:
        pass


if __name__ == "__main__":
    main()
