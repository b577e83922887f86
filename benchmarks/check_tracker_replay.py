"""Replay check: today's LightTracker against git revision REV's (its whole vision package and its
systems/light_tracker.py, benchmarks/baseline.load_tracker), frame by frame on the same rendered
sequences, every discrete state group (so every output port) compared with np.array_equal, NaN
equal to NaN. A speed change that is meant to leave the results bit for bit the same must leave
this at zero mismatches.

The sequences: each scenario's start pose, held, then joints 4 and 5 stepped along a path of rest
periods and motions (slow, fast, back), VTK frames with the scenario's own image noise drawn per
frame time. The second half of each sequence also feeds the tracker an affine frame (the
scenario's lights, centred: any affine transform of them is one), so the re-acquisition by Eq. 1
and the identity check run too. Frames are rendered once and kept under --cache (both trackers
read the same kept frames, so a cache older than today's renderer still compares like with like).

Usage: .venv/bin/python benchmarks/check_tracker_replay.py [--baseline 4b83597] [--frames 150]
       [--scenarios default noise_5 ...] [--cache DIR (default: the system's temporary folder)]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _options import OneLineParser, whole  # noqa: E402
from baseline import load_tracker  # noqa: E402

ROBUSTNESS = Path(__file__).resolve().parents[1] / "tanview_drake/sim/scenarios/robustness"
SCENARIOS = (
    "default",
    "noise_5",
    "noise_8",
    "res_320x240",
    "res_1280x960",
    "start_light_hidden",
    "start_light_cut",
    "lights_offset",
)


def joint_path(n: int) -> np.ndarray:
    """(n, 2) offsets (rad) of joints 4 and 5 from the start pose: rest, slow motion, rest, fast
    motion, rest, a sinusoid back, rest, in proportions of n."""
    deg = np.deg2rad
    # (frames as a fraction of n, per-frame step of joint 4 and joint 5 in degrees)
    segments = (
        (0.10, 0.0, 0.0),
        (0.15, 0.08, 0.0),
        (0.10, 0.0, 0.0),
        (0.10, 0.0, -0.12),
        (0.08, 0.0, 0.0),
        (0.05, 0.6, 0.4),
        (0.10, 0.0, 0.0),
        (0.05, -0.6, -0.4),
        (0.07, 0.0, 0.0),
    )
    steps = []
    for frac, d4, d5 in segments:
        steps += [(d4, d5)] * max(1, round(frac * n))
    k = n - len(steps)
    if k > 0:  # the rest: a sinusoid of both joints, then held
        m = max(1, k // 2)
        phase = np.linspace(0.0, 2.0 * np.pi, m, endpoint=False)
        steps += [(0.15 * np.sin(p), 0.1 * np.cos(p)) for p in phase] + [(0.0, 0.0)] * (k - m)
    return np.cumsum(deg(np.asarray(steps[:n], float)), axis=0)


def scenario_of(name: str):
    from tanview_drake import load_scenario

    return load_scenario() if name == "default" else load_scenario(ROBUSTNESS / f"{name}.yaml")


def frames_of(name: str, n: int, cache: Path) -> np.ndarray:
    """(n, H, W, 4) uint8: the scenario's noisy frames along joint_path(n), rendered once."""
    path = cache / f"{name}_{n}.npy"
    if path.exists():
        return np.load(path, mmap_mode="r")
    from tanview_drake.sim.kinematic_camera import KinematicCamera
    from tanview_drake.vision.image_noise import add_image_noise, frame_seed

    s = scenario_of(name)
    cam = KinematicCamera(s)
    q0 = s.initial_q()
    offsets = joint_path(n)
    out = np.empty((n, s.camera.height, s.camera.width, 4), np.uint8)
    for k in range(n):
        q = q0.copy()
        q[3:5] += offsets[k]
        out[k] = add_image_noise(cam.render(q), s.image_noise_std, frame_seed(s.seed, k / s.camera.fps))
    cache.mkdir(parents=True, exist_ok=True)
    np.save(path, out)
    return out


def state_groups(tracker) -> dict[str, int]:
    """Every discrete state group of the tracker, by the name of the attribute holding its index
    (a group no attribute names is compared under its number)."""
    names = {int(v): k for k, v in vars(tracker).items() if k.endswith("_index") and hasattr(v, "__int__")}
    count = tracker.CreateDefaultContext().num_discrete_state_groups()
    return {names.get(i, f"group {i}"): i for i in range(count)}


def replay(name: str, n: int, cache: Path, old_module) -> tuple[int, list[str]]:
    """Frames compared and the mismatches (one line each) of scenario `name`."""
    from pydrake.systems.sensors import ImageRgba8U

    from tanview_drake.core.affine import AffineFrame
    from tanview_drake.sim.tracking import make_light_tracker
    from tanview_drake.systems.port_types import AffineFrameValue

    s = scenario_of(name)
    frames = frames_of(name, n, cache)
    lights = np.asarray(s.end_effector.lights, float)
    affine = AffineFrameValue(AffineFrame(lights - lights.mean(axis=0), np.ones(3), 0), "replay")
    new = make_light_tracker(s)
    old = old_module.LightTracker(
        new.n_lights, period=new.period, expected_size=new.params.expected_size, params=new.params
    )
    groups = state_groups(new)
    if not groups or groups != state_groups(old):
        return 0, [f"{name}: the state groups differ: {sorted(groups)} vs {sorted(state_groups(old))}"]
    runs = []
    for tracker in (new, old):
        ctx = tracker.CreateDefaultContext()
        runs.append((tracker, ctx, ctx.get_discrete_state().Clone()))
    image = ImageRgba8U(s.camera.width, s.camera.height)
    mismatches = []
    valid = np.zeros(n)
    for k in range(n):
        image.mutable_data[:] = frames[k]
        for tracker, ctx, scratch in runs:
            tracker.GetInputPort("color_image").FixValue(ctx, image)
            if k == n // 2:
                tracker.GetInputPort("affine_frame").FixValue(ctx, affine)
            tracker.CalcForcedDiscreteVariableUpdate(ctx, scratch)
            ctx.SetDiscreteState(scratch)
        a, b = (ctx.get_discrete_state() for _, ctx, _ in runs)
        valid[k] = a.get_vector(groups["_valid_index"]).value().sum()
        for group, i in groups.items():
            va, vb = a.get_vector(i).value(), b.get_vector(i).value()
            if not np.array_equal(va, vb, equal_nan=True):
                diff = np.abs(va - vb)
                mismatches.append(
                    f"{name} frame {k}: {group.removeprefix('_').removesuffix('_index')} differs "
                    f"(max |diff| {np.nanmax(diff) if np.isfinite(diff).any() else float('nan'):.3g}): "
                    f"{np.array2string(va, precision=17)} vs {np.array2string(vb, precision=17)}"
                )
    # What the sequence exercised: a replay in which nothing is tracked compares little.
    print(f"  {name}: valid lights per frame min {valid.min():.0f} mean {valid.mean():.2f} of {new.n_lights}")
    return n, mismatches


def main() -> None:
    ap = OneLineParser()
    ap.add_argument("--baseline", default="4b83597", help="git revision whose tracker to compare with")
    ap.add_argument("--frames", type=whole("--frames"), default=150, help="frames per scenario")
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), help=f"from {', '.join(SCENARIOS)}")
    ap.add_argument(
        "--cache",
        type=Path,
        default=Path(tempfile.gettempdir()) / "tanview_replay_frames",
        help="rendered frames kept here",
    )
    args = ap.parse_args()
    unknown = [x for x in args.scenarios if x != "default" and not (ROBUSTNESS / f"{x}.yaml").exists()]
    if unknown:
        sys.exit(f"replay: error: no scenario {', '.join(unknown)} (default or a robustness/ file's name)")
    old = load_tracker(args.baseline)
    total, first, count = 0, None, 0
    for name in args.scenarios:
        n, bad = replay(name, args.frames, args.cache, old)
        total += n
        count += len(bad)
        first = first or (bad[0] if bad else None)
        print(f"{name:20s} {n:4d} frames, {len(bad)} mismatching entries")
    print(f"frames compared {total}, mismatching entries {count}")
    if first is not None:
        print(f"first mismatch: {first}")
        sys.exit(1)


if __name__ == "__main__":
    main()
