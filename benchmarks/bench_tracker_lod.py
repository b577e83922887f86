"""The 30 Hz camera's level of detail (`sim/station.py` `make_station(tracker_view=True)`): what
the object's coarser ellipsoids change in what the LightTracker reads (a check, not a timed test).

For each scenario and each sagitta bound (px) the object's ellipsoids are drawn at (0: the one
`station.tracker_sagitta_px` derives for the scenario), the same
poses (the scenario's start, Step 2-like offsets of joints 4-6 and the accuracy box's starts) are
rendered with the fine meshes (`contour_image`) and the coarse ones (`color_image`), and the
detector's blobs (`vision.detection.detect_blobs`, the tracker's settings) compared: the largest
and median change of a light's centre, the lights whose cut flag (`cut_flags`) changed, the
pixels off by more than 8 grey levels within 3 px of a light and in the whole image; and the
triangles the coarse scene's object has. Prints one table a renderer.

Usage: .venv/bin/python benchmarks/bench_tracker_lod.py [--renderer vtk|gl] [--poses 24]
           [--sagitta 0 0.1 0.2] [--only default start_light_cut]
       (gl under `xvfb-run -a`)
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

import tanview_drake.sim.scenario as scenario_module
from tanview_drake.sim import meshes, station
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.vision import detection

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _options import OneLineParser, whole  # noqa: E402

FAMILY = Path(scenario_module.__file__).parent / "scenarios" / "robustness"
DEFAULT_SCENARIOS = ("default", "start_light_cut", "start_light_cut_b", "contour_head_right", "res_320x240")


def _scenario(name: str, renderer: str):
    s = load_scenario(None if name == "default" else str(FAMILY / f"{name}.yaml"))
    return dataclasses.replace(s, camera=dataclasses.replace(s.camera, renderer=renderer))


def poses(s, n: int, seed: int = 0) -> list[np.ndarray]:
    """The start pose, then offsets of joints 4-6 of up to +-25 deg (Step 2's sweep and the
    servo's range) drawn from `seed`."""
    rng = np.random.default_rng(seed)
    q0 = s.initial_q()
    out = [q0]
    for _ in range(n - 1):
        q = q0.copy()
        q[3:6] += np.deg2rad(rng.uniform(-25.0, 25.0, 3))
        out.append(q)
    return out


def _image(st, ctx, port: str) -> np.ndarray:
    return np.array(st.GetOutputPort(port).Eval(st.GetMyContextFromRoot(ctx)).data, copy=True)


def compare(fine: np.ndarray, coarse: np.ndarray) -> dict:
    a, b = detection.detect_blobs(fine), detection.detect_blobs(coarse)
    shifts, whole, cut_changed = [], [], 0
    ca, cb = detection.cut_flags(a), detection.cut_flags(b)
    for i, c in enumerate(a.centroids):
        if len(b.centroids) == 0:
            break
        d = np.hypot(*(b.centroids - c).T)
        j = int(np.argmin(d))
        if d[j] < 3.0:
            shifts.append(float(d[j]))
            if not ca[i]:
                whole.append(float(d[j]))
            cut_changed += int(ca[i] != cb[j])
    diff = np.abs(fine[..., :3].astype(int) - coarse[..., :3].astype(int)).max(axis=2)
    lights = ndimage.binary_dilation(detection.brightness_image(fine) >= 200, iterations=3)
    return {
        "shifts": shifts,
        "whole": whole,
        "cut_changed": cut_changed,
        "blobs": (len(a.centroids), len(b.centroids)),
        "near_lights": int(np.count_nonzero((diff > 8) & lights)),
        "flipped": int(np.count_nonzero(diff > 8)),
    }


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--renderer", choices=("vtk", "gl"), default="vtk")
    ap.add_argument("--poses", type=whole("--poses"), default=24)
    ap.add_argument(
        "--sagitta",
        type=float,
        nargs="*",
        default=[0.0, 0.1, 0.2],
        help="sagitta bounds (px) to draw the 30 Hz camera's ellipsoids at; 0: the station's own (derived)",
    )
    ap.add_argument("--only", nargs="*", default=list(DEFAULT_SCENARIOS))
    args = ap.parse_args(argv)
    if args.renderer == "gl" and station.gl_display_problem():
        print(f"bench_tracker_lod: error: --renderer gl needs an X display ({station.gl_display_problem()})")
        return 2
    print(f"renderer {args.renderer}, {args.poses} poses a scenario; light centre change (px): max / median over")
    print("all lights / max over lights not cut; cut flags changed; pixels off by > 8 near lights / in the image")
    print(
        f"{'scenario':20s} {'sagitta':>7s} {'tri':>6s} {'max':>7s} {'median':>8s} {'whole':>7s} {'cut':>4s} "
        f"{'near':>5s} {'image':>6s}"
    )
    for name in args.only:
        for sag in args.sagitta:
            s = _scenario(name, args.renderer)
            derived = station.tracker_sagitta_px
            sag = derived(s) if sag <= 0 else sag
            station.tracker_sagitta_px = lambda _s, v=sag: v
            try:
                st, _ = station.make_station(s, tracker_view=True)
            finally:
                station.tracker_sagitta_px = derived
            e = s.end_effector
            tri = 0
            for X, axes in ((np.zeros(3), e.body_semi_axes), ((0, 0, e.head_center_z), e.head_semi_axes)):
                n = meshes.facet_count(station.image_radius_px(s, np.asarray(X, float), axes), sag)
                tri += len(meshes.unit_sphere_obj(n).split("\nf ")) - 1
            ctx = st.CreateDefaultContext()
            st.GetInputPort("joint_desired_state").FixValue(ctx, np.zeros(12))
            rows = []
            for q in poses(s, args.poses):
                station.set_initial_joints(st, ctx, q)
                rows.append(compare(_image(st, ctx, "contour_image"), _image(st, ctx, "color_image")))
            sh = np.concatenate([r["shifts"] for r in rows]) if rows else np.zeros(0)
            wh = np.concatenate([r["whole"] for r in rows]) if rows else np.zeros(0)
            print(
                f"{name:20s} {sag:7.3f} {tri:6d} {sh.max(initial=0):7.4f} {np.median(sh) if sh.size else 0:8.5f} "
                f"{wh.max(initial=0):7.4f} {sum(r['cut_changed'] for r in rows):4d} "
                f"{np.mean([r['near_lights'] for r in rows]):5.1f} {np.mean([r['flipped'] for r in rows]):6.1f}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
