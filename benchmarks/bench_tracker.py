"""Timing check (not a test): median tanview_drake.vision.tracking.track_frame time on a
synthetic 640x480 RGBA frame with 5 white lights (7-9 px radius) over a dim
coloured ellipse, the lights drifting a few pixels per frame, and on the default scenario's
rendered first frame (its FXAA state carried from frame to frame, as the LightTracker's: the FXAA
fit on a rest period's first frame only); of which detect_blobs (the rim fit tried, the FXAA fit
not: the tracker's call). With --baseline REV the detector of git revision
REV is timed in the same run, frame by frame alternately, and the ratio printed (the machine's
load changes from run to run, not within one).

    .venv/bin/python benchmarks/bench_tracker.py [--frames 300] [--baseline 2d6eb9c]

With --tree REV, instead: the running LightTracker update of git revision REV (its whole package:
detection, tracking and the system, exported from git) and today's, timed in turns on the default
scenario's rendered 640x480 frame as bench_pipeline times it, wall and CPU time (a loaded machine
inflates the first far more), and whether the two updates left the same state.

    .venv/bin/python benchmarks/bench_tracker.py --tree 388e3c4 [--frames 300]

With --tree, also (unless --replay 0): both trees' LightTrackers replay the same rendered frames,
frame by frame from one start, on the default scenario and on robustness scenarios that stress
other paths (noise, a small image, a light cut at the start, six lights), along a joint path of
rests, sweeps and stops; printed per scenario: the largest difference of the lights' centres
(px) and whether every light's validity and status were the same on every frame. A change that is
meant to leave the outputs as they were must show 0 (or rounding, <= 1e-9 px) and the same flags.
``--replay-cache FILE.npz`` keeps the rendered frames between runs (the rendering is most of the
cost).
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


# The replay's scenarios (None: the packaged default) and its joint path: rests (the FXAA fit's
# first frame and its reuse), a joint-4 sweep out and back (Step 2's), a wrist move on joints 5 and
# 6 (a servo step's), each followed by a stop.
REPLAY_SCENARIOS = (None, "noise_8", "res_320x240", "start_light_cut", "lights_six")
REPLAY_MOVES_DEG = ((0.0, 0.0, 0.0), (3.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 1.5, -1.0), (0.0, 0.0, 0.0))


def replay_path(q0: np.ndarray, frames: int) -> list[np.ndarray]:
    """`frames` joint vectors from q0: each move of REPLAY_MOVES_DEG (joints 4-6) blended in over a
    third of its segment (cosine), then held (a rest period)."""
    seg = max(frames // len(REPLAY_MOVES_DEG), 3)
    out, at = [], np.zeros(3)
    for move in REPLAY_MOVES_DEG:
        start, goal = at, np.radians(move)
        for k in range(seg):
            s = min(1.0, k / (seg / 3.0))
            at = start + 0.5 * (1.0 - np.cos(np.pi * s)) * (goal - start)
            q = np.array(q0, float)
            q[3:6] += at
            out.append(q)
    return out[:frames]


def replay_frames(frames: int, cache: str | None) -> dict[str, tuple[object, list[np.ndarray]]]:
    """Per replay scenario, (scenario, rendered frames with its camera noise), from `cache` when it
    holds them (same scenarios, same number of frames), else rendered (and saved there)."""
    from tanview_drake.sim.kinematic_camera import KinematicCamera
    from tanview_drake.sim.scenario import load_scenario
    from tanview_drake.vision.image_noise import add_image_noise, frame_seed

    family = Path(load_scenario.__code__.co_filename).parent / "scenarios" / "robustness"
    scenarios = {
        name or "default": load_scenario(family / f"{name}.yaml") if name else load_scenario()
        for name in REPLAY_SCENARIOS
    }
    stored = {}
    if cache and Path(cache).exists():
        with np.load(cache) as z:
            stored = {k: z[k] for k in z.files}
    out, changed = {}, False
    for name, s in scenarios.items():
        if name in stored and len(stored[name]) == frames:
            out[name] = (s, list(stored[name]))
            continue
        cam = KinematicCamera(s)
        imgs = []
        for k, q in enumerate(replay_path(s.initial_q(), frames)):
            img = cam.render(q)
            imgs.append(add_image_noise(img, s.image_noise_std, frame_seed(s.seed, k / s.camera.fps)))
        out[name], changed = (s, imgs), True
    if cache and changed:
        np.savez_compressed(cache, **{k: np.stack(v[1]) for k, v in out.items()})
    return out


def replay_trees(then: object, frames: int, cache: str | None) -> None:
    """--tree's replay (see the docstring): REV's and today's LightTrackers on the same frames."""
    from pydrake.systems.sensors import ImageRgba8U

    from tanview_drake.sim import tracking as today

    print(f"replay: {frames} frames per scenario, REV's and today's tracker from one start")
    head = ("scenario", "max centre diff px", "flags same", "max state diff", "valid light-frames")
    print(f"{head[0]:18s} {head[1]:>18s} {head[2]:>10s} {head[3]:>14s} {head[4]:>18s}")
    for name, (s, imgs) in replay_frames(frames, cache).items():
        h, w = imgs[0].shape[:2]
        runs = []
        for module in (today, then):
            tracker = module.make_light_tracker(s)
            ctx = tracker.CreateDefaultContext()
            runs.append((tracker, ctx, ctx.get_discrete_state().Clone()))
        image = ImageRgba8U(w, h)
        centre, state_diff, same, n_valid = 0.0, 0.0, True, 0
        for img in imgs:
            image.mutable_data[:] = img
            groups = []
            for tracker, ctx, st in runs:
                tracker.GetInputPort("color_image").FixValue(ctx, image)
                tracker.CalcForcedDiscreteVariableUpdate(ctx, st)
                ctx.SetDiscreteState(st)
                groups.append([np.asarray(st.get_vector(g).value(), float).copy() for g in range(st.num_groups())])
            a, b = groups
            # Group 0 is light_uv, 1 light_valid, 4 light_status (LightTracker's declaration order).
            same &= all(np.array_equal(a[g], b[g]) for g in (1, 4))
            same &= np.array_equal(np.isnan(a[0]), np.isnan(b[0]))
            ok = np.isfinite(a[0]) & np.isfinite(b[0])
            centre = max(centre, float(np.max(np.abs(a[0][ok] - b[0][ok]), initial=0.0)))
            n_valid += int(a[1].sum())
            for x, y in zip(a[: len(b)], b, strict=False):
                if x.shape != y.shape or not np.array_equal(np.isnan(x), np.isnan(y)):
                    same = False
                    continue
                f = np.isfinite(x)
                state_diff = max(state_diff, float(np.max(np.abs(x[f] - y[f]), initial=0.0)))
        print(f"{name:18s} {centre:18.3g} {str(same):>10s} {state_diff:14.3g} {n_valid:>18d}")


def compare_trees(rev: str, n: int, replay: int = 0, cache: str | None = None) -> None:
    """--tree: REV's running LightTracker update against today's, in turns, and the replay of
    `replay` frames per scenario through both (see the docstring)."""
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
    if replay:
        replay_trees(then, replay, cache)


def fail(message: str) -> None:
    """Bad input: one line, exit 2."""
    print(f"bench: error: {message}", file=sys.stderr)
    sys.exit(2)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--baseline", help="git revision whose vision/detection.py to time alongside")
    ap.add_argument("--tree", help="git revision whose whole LightTracker to time against today's (only that)")
    ap.add_argument("--replay", type=int, default=120, help="with --tree: frames per scenario replayed (0: none)")
    ap.add_argument("--replay-cache", help="with --tree: an .npz file that keeps the replay's rendered frames")
    args = ap.parse_args()
    n = args.frames
    if n < 1:
        fail(f"--frames must be >= 1, got {n}")
    # As in a run: the LightTracker puts OpenCV on one thread (its thread pool stalls under load).
    cv2.setNumThreads(1)
    if args.tree:
        if args.replay < 0:
            fail(f"--replay must be >= 0, got {args.replay}")
        compare_trees(args.tree, n, args.replay, args.replay_cache)
        return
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
