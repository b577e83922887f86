"""Tangential exploration at full resolution, against its targets (a check, not a timed test):
re-orientation, the turntable (joint 4) over ±60 deg and the joint-5 comparison over ±10 deg, then

- max rim-stationarity angle over the turntable motion (ground truth)         target <= 0.5 deg
- max |distance from p's predicted projection to the silhouette| (image only)  target <= 1 px
- contour-curvature error at p where p is not near an occlusion               target <= 10 %
- max rim angle in the comparison (joint 5 is not normal to T_p(S))           target > 5 deg

A sample missing a light has Π(t) of every light from the lights seen, their residuals carried
from the nearest sample that saw every light (evaluation.explore.assign_projections); the counts
and each light's leave-one-out gain (what a plain fit without it would amplify) are printed.

Writes explore.json to --out (default out/bench_explore); `tanview explore` draws the figures.
Takes a few minutes (the simulation runs at about real time at 640x480).

Then where the curvature error comes from (ground truth, evaluation only): the truth itself against
the exact image of the ellipsoid (its outline is the conic dual to P Q* P^T), and the error of the
image contour's curvature at p's true projection, which leaves out the affine prediction's error
along the contour.

Usage: .venv/bin/python benchmarks/bench_explore.py [--width 640 --height 480 --range 60 --comparison 10]
       [--tangent-angle DEG]  (p where the contour's tangent is at DEG to the rows; default the head top)
"""

import sys
import time
from pathlib import Path

import numpy as np

from tanview_drake.evaluation import explore as truth
from tanview_drake.evaluation import ground_truth
from tanview_drake.experiments import explore
from tanview_drake.sim.station import camera_model

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _options import OneLineParser, checked_camera, number  # noqa: E402


def curvature_sources(s, res: dict, data: dict) -> None:
    """Print the truth's agreement with the exact image curvature (ellipsoids) and the curvature
    error at p's true projection, over the samples the summary's curvature error uses."""
    used = [
        r
        for r in res["samples"]
        if r.phase == "tangential" and r.excluded is None and r.contour_curvature_per_px is not None
    ]
    if not used:
        return
    pred = np.array([r.predicted_curvature_per_px for r in used])
    at_true = np.array([r.true_p_contour_curvature_per_px or np.nan for r in used])
    err_true = np.abs(at_true / pred - 1)
    print(
        f"  curvature error at p's true projection        median {100 * np.nanmedian(err_true):.2f} % / "
        f"max {100 * np.nanmax(err_true):.2f} %  (p's prediction {np.median([r.p_pred_error_px for r in used]):.2f} px "
        "off it, median)"
    )
    po = data["p_object"]
    if po["part"] == "mesh":
        return
    (name, centre, axes), *_ = [e for e in ground_truth.object_ellipsoids(s) if e[0] == po["part"]]
    pt = ground_truth.SurfacePoint(np.asarray(po["p_O_m"]), np.asarray(po["n_O"]), name, centre, axes)
    t, x = res["_run"]["_logs"]["plant_state"]
    cam = camera_model(s)
    exact = np.array([truth.ellipsoid_image_curvature_px(s, cam, x[:6, np.searchsorted(t, r.t)], pt) for r in used])
    at_p = np.array([r.predicted_curvature_at_p_per_px for r in used])
    print(
        f"  truth K/kn*Z/f against the exact image conic  max {100 * np.max(np.abs(at_p / exact - 1)):.3f} % "
        f"({len(used)} samples)"
    )


def main():
    ap = OneLineParser()
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    # The bounds of `tanview explore`'s own options.
    ap.add_argument("--range", type=number("--range", 0.0, 180.0, lo_open=True, unit="of degrees"), default=60.0)
    ap.add_argument("--comparison", type=number("--comparison", 0.0, 45.0, unit="of degrees"), default=10.0)
    ap.add_argument("--tangent-angle", type=number("--tangent-angle", -180.0, 180.0, unit="of degrees"), default=None)
    ap.add_argument("--out", default="out/bench_explore")
    args = ap.parse_args()
    data = f"camera: {{width: {args.width}, height: {args.height}}}"
    if args.tangent_angle is not None:
        data += f"\ncontour_point: {{mode: tangent_angle, tangent_angle_deg: {args.tangent_angle}}}"
    s = checked_camera("bench_explore", data)
    t0 = time.perf_counter()
    res = explore.run_explore(s, range_deg=args.range, comparison_deg=args.comparison)
    data = explore.write_outputs(res, args.out)
    wall = time.perf_counter() - t0
    if not data["converged"]:
        print(f"re-orientation failed: {data['reason']}")
        return 1
    sm = data["summary"]
    ce = sm["curvature_error"]
    T = explore.TARGETS
    rows = [
        (
            f"max rim angle, turntable +/-{args.range:g} deg",
            sm["max_rim_angle_deg"],
            "deg",
            sm["max_rim_angle_deg"] <= T["max_rim_angle_deg"],
            "<= {:g}".format(T["max_rim_angle_deg"]),
        ),
        (
            "max |p's projection to silhouette|",
            sm["max_abs_silhouette_distance_px"],
            "px",
            sm["max_abs_silhouette_distance_px"] <= T["max_abs_silhouette_distance_px"],
            "<= {:g}".format(T["max_abs_silhouette_distance_px"]),
        ),
        (
            "curvature error, median",
            100 * ce["median_abs_rel"],
            "%",
            ce["median_abs_rel"] <= T["curvature_rel_error"],
            "<= %g" % (100 * T["curvature_rel_error"]),
        ),
        (
            "curvature error, max",
            100 * ce["max_abs_rel"],
            "%",
            ce["max_abs_rel"] <= T["curvature_rel_error"],
            "<= %g" % (100 * T["curvature_rel_error"]),
        ),
        (
            f"comparison max rim angle, joint 5 +/-{args.comparison:g} deg",
            sm["comparison_max_rim_angle_deg"],
            "deg",
            sm["comparison_max_rim_angle_deg"] > T["comparison_min_max_rim_angle_deg"],
            "> {:g}".format(T["comparison_min_max_rim_angle_deg"]),
        ),
    ]
    print(f"tangential exploration at {args.width}x{args.height} ({wall:.0f} s wall)")
    for name, v, unit, ok, target in rows:
        print(f"  {name:<44s} {v:8.3f} {unit:<3s} target {target:<6s} {'ok' if ok else 'MISSED'}")
    pk = sm["curvature_peak_turntable_deg"]
    print(
        f"  curvature samples used / excluded             {ce['samples_used']} / {ce['samples_excluded']} "
        f"{ce['excluded_by_reason']}"
    )
    norm = ce["normalised_at_turntable_0"]
    print(
        f"  normalised curvature error, median / max     {100 * norm['median_abs_rel']:.2f} % / "
        f"{100 * norm['max_abs_rel']:.2f} %"
    )
    print(
        f"  largest curvature in range, measured / predicted  {pk['measured']['model_max_deg']:+.1f} / "
        f"{pk['predicted']['model_max_deg']:+.1f} deg (model peak over a full turn: "
        f"{pk['measured']['model_peak_over_full_turn_deg']:+.1f} / "
        f"{pk['predicted']['model_peak_over_full_turn_deg']:+.1f} deg)"
    )
    print(f"  p's affine triangulation residual             {sm['triangulation_rms_px']:.3f} px rms")
    pr = data.get("projection") or {}
    if pr:
        gains = ", ".join("-" if g is None else f"{g:.1f}" for g in pr["leave_one_out_gain"])
        print(f"  samples' Π(t) by source (projection.rules)     {pr['samples_by_source']}")
        print(f"  lights' leave-one-out gain 1/(1-h_jj)         {gains}")
    print(f"  max |contour tangent angle at p| (unoccluded) {sm['max_abs_contour_tangent_deg_unoccluded']:.2f} deg")
    print(f"  range clipped by joint limits                 {sm['range_clipped']}")
    curvature_sources(s, res, data)
    print(f"outputs in {args.out}")
    return 0 if all(r[3] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
