"""Timing check (not a test): median tanview_drake.vision.tracking.track_frame time on a
synthetic 640x480 RGBA frame with 5 white lights (7-9 px radius) over a dim
coloured ellipse, the lights drifting a few pixels per frame, and on the default scenario's
rendered first frame; of which detect_blobs (the rim fit tried). With --baseline REV the detector of git revision
REV is timed in the same run, frame by frame alternately, and the ratio printed (the machine's
load changes from run to run, not within one).

    .venv/bin/python benchmarks/bench_tracker.py [--frames 300] [--baseline 2d6eb9c]

With --tree REV, instead: the running LightTracker update of git revision REV (its whole package:
detection, tracking and the system, exported from git) and today's, timed in turns on the default
scenario's rendered 640x480 frame as bench_pipeline times it, wall and CPU time (a loaded machine
inflates the first far more), and whether the two updates left the same state.

    .venv/bin/python benchmarks/bench_tracker.py --tree 388e3c4 [--frames 300]
"""

import argparse
import atexit
import importlib
import inspect
import re
import shutil
import subprocess
import sys
import tempfile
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
    state = {"uv": None, "lk": None, "valid": 0, "rim": np.array(RIM_FIT_STATE0), "blobs": 0}
    adaptive = "rim_fit" in inspect.signature(det.detect_blobs).parameters

    def step(img):
        rim_fit = not adaptive or rim_fit_due(state["rim"], state["blobs"])
        with tracking_with(det):
            r = track_frame(state["uv"], img, 5, params, state["lk"], rim_fit=rim_fit)
        state["uv"], state["lk"] = r.uv, r.last_known
        state["valid"] += int(r.valid.sum())
        if adaptive:
            state["rim"], state["blobs"] = next_rim_fit_state(state["rim"], rim_fit, r.blobs), r.n_blobs

    return step, state


def load_tree(rev: str):
    """sim.tracking of the tanview_drake package at git revision `rev`, exported to a temporary
    directory under a name of its own (its imports of tanview_drake rewritten to that name)."""
    repo = Path(__file__).resolve().parents[1]
    archive = subprocess.run(["git", "archive", rev, "tanview_drake"], cwd=repo, capture_output=True, check=False)
    if archive.returncode != 0:
        print(f"bench: error: no tanview_drake at revision {rev!r}: {archive.stderr.decode().strip()}", file=sys.stderr)
        sys.exit(2)
    tmp = Path(tempfile.mkdtemp(prefix="bench_tree_"))
    atexit.register(shutil.rmtree, tmp, ignore_errors=True)
    subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive.stdout, check=True)
    name = "tanview_drake_" + re.sub(r"\W", "_", rev)
    (tmp / "tanview_drake").rename(tmp / name)
    for f in (tmp / name).rglob("*.py"):
        f.write_text(f.read_text().replace("tanview_drake", name))
    sys.path.insert(0, str(tmp))
    return importlib.import_module(f"{name}.sim.tracking")


def compare_trees(rev: str, n: int) -> None:
    """--tree: REV's running LightTracker update against today's, in turns (see the docstring)."""
    from pydrake.systems.sensors import ImageRgba8U

    from tanview_drake.sim import tracking as today
    from tanview_drake.sim.kinematic_camera import KinematicCamera
    from tanview_drake.sim.scenario import load_scenario
    from tanview_drake.vision.tracking import RIM_FIT_EVIDENCE_FRAMES

    then = load_tree(rev)
    s = load_scenario(data=f"camera: {{width: {W}, height: {H}}}")
    image = ImageRgba8U(W, H)
    image.mutable_data[:] = KinematicCamera(s).render(s.initial_q())

    def running(module):
        tracker = module.make_light_tracker(s)
        ctx = tracker.CreateDefaultContext()
        tracker.GetInputPort("color_image").FixValue(ctx, image)
        state = ctx.get_discrete_state().Clone()
        for _ in range(RIM_FIT_EVIDENCE_FRAMES + 1):
            tracker.CalcForcedDiscreteVariableUpdate(ctx, state)
            ctx.SetDiscreteState(state)
        return (lambda: tracker.CalcForcedDiscreteVariableUpdate(ctx, state)), state

    runs = [running(today), running(then)]
    wall, cpu = [[], []], [[], []]
    for k in range(n):
        for i in (0, 1) if k % 2 == 0 else (1, 0):
            c0, t0 = time.thread_time(), time.perf_counter()
            runs[i][0]()
            wall[i].append(time.perf_counter() - t0)
            cpu[i].append(time.thread_time() - c0)
    a, b = (r[1] for r in runs)
    # (State groups one tree declares and the other does not are left out: their first common ones.)
    common = min(a.num_groups(), b.num_groups())
    same = all(
        np.array_equal(np.asarray(a.get_vector(g).value()), np.asarray(b.get_vector(g).value()), equal_nan=True)
        for g in range(common)
    )
    med = [[1e3 * float(np.median(t)) for t in x] for x in (wall, cpu)]
    print(f"running LightTracker update, {W}x{H} rendered frame, {n} in turns; median ms")
    print(f"wall  now {med[0][0]:.3f}   {rev} {med[0][1]:.3f}   now / {rev} {med[0][0] / med[0][1]:.3f}")
    print(f"CPU   now {med[1][0]:.3f}   {rev} {med[1][1]:.3f}   now / {rev} {med[1][0] / med[1][1]:.3f}")
    print(f"same state after the last update: {same} ({common} state groups compared of {a.num_groups()})")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--baseline", help="git revision whose vision/detection.py to time alongside")
    ap.add_argument("--tree", help="git revision whose whole LightTracker to time against today's (only that)")
    args = ap.parse_args()
    n = args.frames
    if n < 1:
        sys.exit(f"bench: error: --frames must be >= 1, got {n}")
    # As in a run: the LightTracker puts OpenCV on one thread (its thread pool stalls under load).
    cv2.setNumThreads(1)
    if args.tree:
        compare_trees(args.tree, n)
        return
    dets = [("now", detection)] + ([(args.baseline, load_detection(args.baseline))] if args.baseline else [])
    offs = [np.array([3.0 * np.sin(0.1 * k), 2.0 * np.cos(0.13 * k)]) for k in range(n)]
    frames = [frame(o) for o in offs]
    steps = [tracker(d) for _, d in dets]
    for (step, state), (_, d) in zip(steps, dets, strict=True):
        step(frames[0])  # warm-up
        d.detect_blobs(frames[0])
        state["valid"] = 0
    t_track = timed([s for s, _ in steps], frames)
    t_det = timed([lambda f, d=d: d.detect_blobs(f) for _, d in dets], frames)
    rendered = rendered_frame()
    t_rend = None
    if rendered is not None:
        t_rend = timed([lambda f, d=d: d.detect_blobs(f) for _, d in dets], [rendered] * n)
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
