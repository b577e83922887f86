"""How far the tracked light centroids are from the lights' true projections on one rendered frame,
and what the rendered pixels hold beyond the centroid (issue 10, res_320x240's worst light).

Renders the scenario's start pose, detects the lights (vision/detection.py) and prints per light,
against the true projection (ground truth): the error of the coverage-weighted centroid; of the
detector's estimate (the tracker's: the linear rim fit of detection.shaded_sphere_centres where
the rim is a point-sampled shaded sphere, `fit` = rim; in an anti-aliased frame, VTK's, the
robust circle through the half-coverage outline of detection.edge_circle_centres, `fit` = edge,
with the distance its robust fit moved from the plain one, `shift`, which cut_flags reads; else
the coverage centroid, `fit` = -); and of a
nonlinear least-squares fit of the whole model, v = bg + min(peak - bg, a sqrt(1 - d^2/R^2)) for
d < R, to every pixel around the light (an analysis here, too slow for the tracker: ~10 ms a
light). A renderer without anti-aliasing (GL) samples each pixel's shading at its centre; such a
disc's centroid is off by its raster (synthetic: about 0.05 px RMS, 0.1 px worst at 4.5 px
radius), while a fit of what was sampled finds the centre; VTK's anti-aliased rims are not that
model: FXAA blends each rim across its edge, and the half-coverage outline keeps the least of the
raster's error of the estimators tried (VTK, 640x480 and 320x240 runs of the robustness family:
0.05 and 0.09 px RMS, against the coverage centroid's 0.053 and 0.10 px). Also the detector's
median time on the frame.

Usage: xvfb-run -a .venv/bin/python benchmarks/bench_light_centroid.py [--scenario F] [--renderer gl]
       [--size 320x240]
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
from scipy import optimize

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _options import OneLineParser, image_size  # noqa: E402


def shaded_sphere_fit(gray: np.ndarray, centre: np.ndarray, radius: float) -> tuple[np.ndarray, float]:
    """Centre (x, y) of a point-sampled Lambertian sphere (lit from the eye) fitted to `gray`
    around `centre`, and the fit's rms residual (grey levels)."""
    h = int(np.ceil(radius + 3))
    x0, y0 = int(round(centre[0])) - h, int(round(centre[1])) - h
    crop = gray[max(y0, 0) : y0 + 2 * h + 1, max(x0, 0) : x0 + 2 * h + 1].astype(float)
    Y, X = np.mgrid[0 : crop.shape[0], 0 : crop.shape[1]]
    X, Y = X + max(x0, 0), Y + max(y0, 0)
    bg, peak = float(np.median(np.r_[crop[0], crop[-1], crop[:, 0], crop[:, -1]])), float(crop.max())

    def residual(p: np.ndarray) -> np.ndarray:
        cx, cy, R, a = p
        u = 1.0 - ((X - cx) ** 2 + (Y - cy) ** 2) / R**2
        return (bg + np.minimum(peak - bg, a * np.sqrt(np.clip(u, 0.0, None))) - crop).ravel()

    best = None
    for k in (1.5, 3.0, 6.0):  # the plateau's saturation is unknown: a few starts
        sol = optimize.least_squares(
            residual, [centre[0], centre[1], radius, k * (peak - bg)], x_scale=[0.1, 0.1, 0.1, 50]
        )
        if best is None or sol.cost < best.cost:
            best = sol
    return best.x[:2], float(np.sqrt(2.0 * best.cost / crop.size))


def main(argv: list[str] | None = None) -> int:
    from tanview_drake.evaluation import ground_truth
    from tanview_drake.experiments.render import tracked_station
    from tanview_drake.sim.scenario import ScenarioError, load_scenario
    from tanview_drake.sim.scenario_checks import check_scenario
    from tanview_drake.vision.detection import brightness_image, detect_blobs

    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", help="scenario YAML (default: the packaged default)")
    ap.add_argument("--renderer", choices=("vtk", "gl"), default="gl")
    ap.add_argument("--size", type=image_size, default=None, help="WxH, e.g. 320x240 (default: the scenario's)")
    args = ap.parse_args(argv)
    try:
        s = load_scenario(args.scenario) if args.scenario else load_scenario()
        cam_kw = {"renderer": args.renderer}
        if args.size:
            cam_kw.update(width=args.size[0], height=args.size[1])
        s = check_scenario(dataclasses.replace(s, camera=dataclasses.replace(s.camera, **cam_kw)))
    except ScenarioError as exc:
        print(f"bench_light_centroid: error: {exc}", file=sys.stderr)
        return 2
    diagram, station, _, cam = tracked_station(s)
    ctx = diagram.CreateDefaultContext()
    plant = station.GetSubsystemByName("plant")
    q = s.initial_q()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), q)
    image = np.array(diagram.GetOutputPort("color_image").Eval(ctx).data, copy=True)
    truth = ground_truth.true_light_projections(s, cam, q)
    blobs = detect_blobs(image)
    gray = brightness_image(image)
    ts = []
    for _ in range(50):
        t0 = time.perf_counter()
        detect_blobs(image)
        ts.append(time.perf_counter() - t0)
    print(
        f"{s.camera.width}x{s.camera.height}, {args.renderer}: light  radius px  centroid err px  detector err px"
        "   fit  shift px  nonlinear fit err px  its rms (grey)  its ms"
    )
    errs = []
    for i, t in enumerate(truth):
        j = int(np.argmin(np.linalg.norm(blobs.coverage_centroids - t, axis=1)))
        t0 = time.perf_counter()
        c, rms = shaded_sphere_fit(gray, blobs.coverage_centroids[j], float(blobs.radii[j]))
        ms = 1e3 * (time.perf_counter() - t0)
        e = (
            float(np.linalg.norm(blobs.coverage_centroids[j] - t)),
            float(np.linalg.norm(blobs.centroids[j] - t)),
            float(np.linalg.norm(c - t)),
        )
        errs.append(e)
        fit = "rim" if blobs.shaded_fit[j] else "edge" if blobs.edge_fit[j] else "-"
        print(
            f"{'':>22s}{i:5d}  {blobs.radii[j]:9.2f}  {e[0]:15.3f}  {e[1]:15.3f}  {fit:>4s}  {blobs.edge_shift[j]:8.3f}"
            f"  {e[2]:20.3f}  {rms:14.2f}  {ms:6.1f}"
        )
    e = np.array(errs)
    rms_of = np.sqrt(np.mean(e**2, axis=0))
    print(
        f"RMS (worst): centroid {rms_of[0]:.3f} ({e[:, 0].max():.3f}) px, detector {rms_of[1]:.3f} "
        f"({e[:, 1].max():.3f}) px, nonlinear fit {rms_of[2]:.3f} ({e[:, 2].max():.3f}) px; "
        f"detect_blobs {1e3 * float(np.median(ts)):.2f} ms median"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
