"""Timing check (not a test): median tanview_drake.vision.tracking.track_frame time on a
synthetic 640x480 RGBA frame with 5 white lights (7-9 px radius) over a dim
coloured ellipse, the lights drifting a few pixels per frame.

    .venv/bin/python benchmarks/bench_tracker.py [--frames 300]
"""

import argparse
import time

import cv2
import numpy as np

from tanview_drake.vision.detection import detect_blobs
from tanview_drake.vision.tracking import TrackParams, track_frame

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


def median_ms(fn, frames):
    ts = []
    for f in frames:
        t0 = time.perf_counter()
        fn(f)
        ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(ts)), 1e3 * float(np.percentile(ts, 95))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    n = ap.parse_args().frames
    offs = [np.array([3.0 * np.sin(0.1 * k), 2.0 * np.cos(0.13 * k)]) for k in range(n)]
    frames = [frame(o) for o in offs]
    params = TrackParams(expected_size=(W, H))

    state = {"uv": None, "lk": None, "valid": 0}

    def step(img):
        r = track_frame(state["uv"], img, 5, params, state["lk"])
        state["uv"], state["lk"] = r.uv, r.last_known
        state["valid"] += int(r.valid.sum())

    track_frame(None, frames[0], 5, params)  # warm-up
    med, p95 = median_ms(step, frames)
    dmed, dp95 = median_ms(lambda f: detect_blobs(f), frames)
    print(
        f"track_frame 640x480, 5 lights: median {med:.3f} ms, p95 {p95:.3f} ms "
        f"({state['valid']}/{5 * n} light-frames valid)"
    )
    print(f"  of which detect_blobs:       median {dmed:.3f} ms, p95 {dp95:.3f} ms")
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

        lmed, lp95 = median_ms(leaf, imgs)
        print(f"LightTracker forced update (incl. FixValue + copy): median {lmed:.3f} ms, p95 {lp95:.3f} ms")
    except ImportError:
        pass


if __name__ == "__main__":
    main()
