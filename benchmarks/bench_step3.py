"""Step 3 alone (a check, not a timed test): the contour tangent measured at the scenario's start
pose against the true one, without running the servo.

For each scenario: render the clean frame at the initial pose once, add the scenario's camera
noise for the consecutive frames Step 3 reads (the same `frame_seed` as `ImageNoise`), run
`vision.contour_point.measure_frames` on them and print the measured angle, its reported
uncertainty, the frames used and the error against the image of the true tangent plane
(`bench_robustness.step3_tangent_error_deg`, ground truth, read here only).

`--noise STD` puts that much camera noise on a noise-free scenario too (the robustness family's
contour points, resolutions and distances under noise), and `--vary-seed` draws each trial from its
own seed (the scenario's + trial) rather than from the scenario's at other start times; the
summary line gives the mean and the largest error over the draws.

With `--along`, also on the clean frame at 11 contour points around p (every 4 px of arc, image_point
mode): the median, 90th percentile and largest error there, and over all scenarios the RMS of
error / reported sigma and the share within two sigma (is the uncertainty honest?).

Usage: .venv/bin/python benchmarks/bench_step3.py [--only default noise_8 bunny my.yaml] [--trials 3] [--along]
       [--renderer vtk|gl] [--noise 5] [--vary-seed]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

import tanview_drake.sim.scenario as scenario_module

sys.path.insert(0, str(Path(__file__).parent))
from bench_robustness import step3_tangent_error_deg, with_renderer  # noqa: E402

SCEN = Path(scenario_module.__file__).parent / "scenarios"
DEFAULT = [
    "default",
    "noise_2",
    "noise_5",
    "noise_8",
    "res_320x240",
    "distance_4p5m",
    "start_light_cut",
    "start_light_cut_b",
    "contour_body",
    "bunny",
    "duck",
]


def scenario_path(name: str) -> str | None:
    """A shipped scenario's file by name (robustness family or mesh objects), or a YAML path as given
    (a researcher's own object)."""
    if name == "default":
        return None
    if name.endswith((".yaml", ".yml")) and Path(name).exists():
        return name
    for p in (SCEN / f"{name}.yaml", SCEN / "robustness" / f"{name}.yaml"):
        if p.exists():
            return str(p)
    raise FileNotFoundError(f"no shipped scenario or YAML file named {name}")


def clean_frame(s) -> tuple[np.ndarray, object, np.ndarray]:
    from pydrake.systems.framework import DiagramBuilder

    from tanview_drake.sim.station import make_station

    builder = DiagramBuilder()
    station, cam = make_station(s)
    builder.AddSystem(station)
    builder.ExportInput(station.GetInputPort("joint_desired_state"), "q")
    builder.ExportOutput(station.GetOutputPort("color_image"), "image")
    d = builder.Build()
    ctx = d.CreateDefaultContext()
    q = s.initial_q()
    plant = station.GetSubsystemByName("plant")
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), q)
    d.GetInputPort("q").FixValue(ctx, np.r_[q, np.zeros(6)])
    img = np.array(d.GetOutputPort("image").Eval(ctx).data, copy=True)
    return img, cam, q


def main(argv: list[str] | None = None) -> int:
    from tanview_drake.sim.diagram import tangent_spec
    from tanview_drake.sim.scenario import ScenarioError, load_scenario
    from tanview_drake.sim.scenario_checks import check_scenario
    from tanview_drake.vision import contour_point
    from tanview_drake.vision.image_noise import add_image_noise, frame_seed

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="*", default=DEFAULT)
    ap.add_argument("--trials", type=int, default=3, help="noise draws (start times) per noisy scenario")
    ap.add_argument("--along", action="store_true", help="also along the contour around p (clean frame)")
    ap.add_argument(
        "--renderer", choices=("vtk", "gl"), help="camera render engine (default: the scenario's; gl: xvfb-run -a)"
    )
    ap.add_argument("--noise", type=float, help="camera noise (grey levels) instead of the scenario's")
    ap.add_argument("--vary-seed", action="store_true", help="each trial from its own seed (scenario seed + trial)")
    args = ap.parse_args(argv)
    if args.noise is not None and not (0.0 <= args.noise <= 64.0):
        ap.error(f"--noise must be within [0, 64] grey levels, got {args.noise}")
    if args.trials < 1:
        ap.error(f"--trials must be a whole number >= 1, got {args.trials}")
    # Every scenario is loaded and checked before anything renders: a bad file is one line, exit 2.
    scenarios = []
    for name in args.only:
        try:
            path = scenario_path(name)
            scenarios.append((name, check_scenario(load_scenario(path) if path else load_scenario())))
        except (ScenarioError, FileNotFoundError) as exc:
            ap.error(f"{name}: {exc}")
    ratios: list[float] = []
    cols = ("trial", 5), ("angle", 8), ("sigma", 7), ("frames", 6), ("noise", 6), ("error", 7), ("ms", 5)
    print(f"{'scenario':20s} " + " ".join(f"{c:>{w}s}" for c, w in cols))
    for name, s in scenarios:
        if args.renderer:
            s = with_renderer(s, args.renderer)
        if args.noise is not None:
            s = dataclasses.replace(s, image_noise_std=float(args.noise))
        name = Path(name).stem
        img, cam, q0 = clean_frame(s)
        spec = tangent_spec(s)
        period = 1.0 / s.camera.fps
        trials = args.trials if s.image_noise_std > 0 else 1
        errs = []
        for trial in range(trials):
            t0 = 10.0 + 3.1 * trial
            seed = s.seed + trial if args.vary_seed else s.seed

            def frame(
                k: int, t0: float = t0, img: np.ndarray = img, seed: int = seed, s=s, period: float = period
            ) -> np.ndarray:
                return add_image_noise(img, s.image_noise_std, frame_seed(seed, t0 + k * period))

            tic = time.perf_counter()
            try:
                m = contour_point.measure_frames(frame, spec)
            except contour_point.ContourError as exc:
                print(f"{name:20s} {trial:5d}  refused: {exc}")
                continue
            ms = 1e3 * (time.perf_counter() - tic)
            d = m.as_dict()
            e = step3_tangent_error_deg(s, cam, q0, d)
            errs.append(e)
            print(
                f"{name:20s} {trial:5d} {m.angle_deg:8.3f} {m.sigma_deg:7.3f} {m.frames:6d} "
                f"{m.noise_std:6.2f} {e:7.3f} {ms:5.0f}",
                flush=True,
            )
        if errs:
            print(
                f"{name:20s}   mean error {np.mean(errs):.3f}, max {max(errs):.3f} deg over {len(errs)} draws",
                flush=True,
            )
        if args.along:
            along_contour(name, s, cam, q0, img, spec, ratios)
    if ratios:
        r = np.asarray(ratios)
        rms, within = np.sqrt(np.mean(r * r)), np.mean(r < 2)
        print(f"error / sigma along the contours: RMS {rms:.2f}, {within:.0%} within 2 sigma")
    return 0


def along_contour(name: str, s, cam, q0: np.ndarray, img: np.ndarray, spec, ratios: list[float]) -> None:
    from dataclasses import replace

    from tanview_drake.vision import contour_point

    try:
        p = contour_point.measure(img, spec).point
    except contour_point.ContourError as exc:
        print(f"{name:20s}   along: refused at p: {exc}")
        return
    _, c = contour_point.object_silhouette(img, spec)
    k = int(np.argmin(np.linalg.norm(c - p, axis=1)))
    step = max(1, int(round(4.0 / float(np.mean(np.linalg.norm(np.diff(c, axis=0), axis=1))))))
    errs = []
    for j in range(-5, 6):
        sub = replace(spec, mode="image_point", point_px=c[(k + j * step) % len(c)].tolist())
        try:
            m = contour_point.measure(img, sub)
        except contour_point.ContourError:
            continue
        e = step3_tangent_error_deg(s, cam, q0, m.as_dict())
        errs.append(e)
        ratios.append(e / m.sigma_deg)
    if errs:
        e = np.asarray(errs)
        print(
            f"{name:20s}   along {len(e):2d} points: median {np.median(e):.3f} p90 {np.percentile(e, 90):.3f} "
            f"max {e.max():.3f} deg",
            flush=True,
        )


if __name__ == "__main__":
    sys.exit(main())
