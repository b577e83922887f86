"""The paper's Section-5 experiments as `tanview` sub-commands: `fig4` (the predicted variation of
the control vector and one run over it), `accuracy` (re-orientation accuracy from random
starts) and `explore` (tangential viewpoint control after re-orientation, §1-2: rim stationarity
and contour curvature, see explore.py). Each writes its data and figures to --out and prints its key numbers."""
import json

import numpy as np

from . import outputs
from ..viz import plots
from .progress import Progress


# ---------------------------------------------------------------------------------------------
# Figures
def _limit_overlay(ax, g):
    """Hatch the grid poses the arm cannot reach (joint limits) and, differently, those where
    fewer than 4 lights were tracked (C undefined): shown, not silently clipped."""
    notes = []
    blocked = (~g.reachable).T.astype(float)
    if blocked.any():
        ax.contourf(g.q5_deg, g.q6_deg, blocked, levels=[0.5, 1.5], colors="none", hatches=["////"])
        ax.contour(g.q5_deg, g.q6_deg, blocked, levels=[0.5], colors="k", linewidths=1.0)
        notes.append("//// beyond joint limits")
    lost = (g.reachable & ~np.isfinite(g.C1[0])).T.astype(float)
    if lost.any():
        ax.contourf(g.q5_deg, g.q6_deg, lost, levels=[0.5, 1.5], colors=[(0.6, 0.6, 0.6, 0.5)])
        notes.append("grey: < 4 lights tracked")
    if notes:
        ax.text(0.02, 0.02, "; ".join(notes), transform=ax.transAxes, fontsize=7,
                bbox=dict(facecolor="white", alpha=0.8, lw=0))


def figure_surfaces(g, title_prefix=""):
    """Figure 4(a),(b): C1 and C2 over joints 5 and 6 (surface and contour plot each)."""
    import matplotlib.pyplot as plt
    with plots.style():
        fig = plt.figure(figsize=(12, 8.5))
        X, Y = np.meshgrid(g.q5_deg, g.q6_deg)
        for k, (name, Z) in enumerate((("C1", g.C1[0].T), ("C2", g.C2[0].T))):
            ax = fig.add_subplot(2, 2, 1 + 2 * k, projection="3d")
            ax.plot_surface(X, Y, np.where(np.isfinite(Z), Z, np.nan), cmap="viridis", linewidth=0, antialiased=True)
            ax.set_xlabel("joint 5 (deg)")
            ax.set_ylabel("joint 6 (deg)")
            ax.set_zlabel(name)
            ax.set_title(f"{title_prefix}({'ab'[k]}) {name}")
            ax2 = fig.add_subplot(2, 2, 2 + 2 * k)
            cs = ax2.contour(g.q5_deg, g.q6_deg, Z, levels=14, cmap="viridis")
            ax2.clabel(cs, fontsize=6, fmt="%.2f")
            c = len(g.q5_deg) // 2
            ax2.plot(g.q5_deg[c], g.q6_deg[c], "k+", ms=12, label="initial pose")
            _limit_overlay(ax2, g)
            ax2.set_xlabel("joint 5 (deg)")
            ax2.set_ylabel("joint 6 (deg)")
            ax2.set_title(f"{name} contours (T_p(S) along a row at the initial pose)")
            ax2.legend(loc="upper right")
        fig.tight_layout()
    return fig


def figure_valleys(g):
    """The valleys of C1 and C2 'shift' when [u v] is not along the rows at the initial pose."""
    import matplotlib.pyplot as plt
    m = len(g.tangent_angles_deg)
    with plots.style():
        fig, axes = plt.subplots(2, m, figsize=(4.2 * m, 7.5), squeeze=False)
        for j in range(m):
            for k, (name, A) in enumerate((("C1", g.C1), ("C2", g.C2))):
                ax = axes[k, j]
                ax.contour(g.q5_deg, g.q6_deg, A[j].T, levels=12, cmap="viridis")
                ax.contour(g.q5_deg, g.q6_deg, A[j].T, levels=[0.01], colors="r", linewidths=1.5)
                _limit_overlay(ax, g)
                ax.set_title(f"{name}, tangent {g.tangent_angles_deg[j]:+.1f} deg")
                ax.set_xlabel("joint 5 (deg)")
                ax.set_ylabel("joint 6 (deg)")
        fig.suptitle("Valleys (red: C = 0.01) for three orientations of [u v]")
        fig.tight_layout()
    return fig


def figure_run(g, run):
    """Figure 4(c)–(f): the strategy's joint path over the contours of C1 and of C2, and the
    initial and final images (the rod shows the tangent plane)."""
    import matplotlib.pyplot as plt
    path = np.degrees(np.array([[h[3], h[4]] for h in run["history"]])) if run["history"] else np.zeros((0, 2))
    q0 = np.asarray(run["q0_deg"])
    path = np.vstack([q0[4:6], path]) if len(path) else q0[None, 4:6]
    with plots.style():
        fig, axes = plt.subplots(2, 2, figsize=(11, 9))
        for ax, (name, A) in zip(axes[0], (("C1", g.C1), ("C2", g.C2))):
            plots.joint_path_over_contours(ax, g.q5_deg, g.q6_deg, A[0].T, path[:, 0], path[:, 1],
                                           title=f"joint path over {name}", log=True)
            _limit_overlay(ax, g)
        for ax, key, title in ((axes[1, 0], "_image0", "(c) initial image"), (axes[1, 1], "_image_final", "(d) final image")):
            img = run.get(key)
            if img is not None:
                ax.imshow(img[:, :, :3])
            ax.set_title(title + (f", rod {run['rod_angle_deg']:.2f} deg off the rows" if key == "_image_final" else ""))
            ax.axis("off")
        fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------------
def fig4_experiment(s, out_dir, n: int = 41, span_deg: float = 20.0, meshcat=None) -> dict:
    from . import accuracy
    from . import fig4
    from ..evaluation.reorientation import evaluate_run
    from ..sim.diagram import run_reorientation
    out = outputs.prepare_dir(out_dir)
    total = 2 * n * n
    done = [0]
    with Progress(total, "fig4") as bar:
        def tick(k, _):
            bar.update(done[0] + k)
        q_goal = accuracy.goal_pose(s)
        g_row = fig4.compute_grid(s, q_goal, span_deg=span_deg, n=n, on_progress=tick)
        done[0] = n * n
        run = evaluate_run(s, run_reorientation(s, meshcat=meshcat))
        # The run's grid covers its path: centred between start and end, wide enough for both.
        d = np.asarray(run["final_joints_deg"][4:6]) - np.degrees(s.initial_q()[4:6])
        g_run = fig4.compute_grid(s, s.initial_q(), span_deg=max(span_deg, abs(d[0]) / 2 + 8), n=n,
                                  extra_tangent_deg=(), on_progress=tick, grid_offset_deg=d / 2,
                                  span6_deg=max(span_deg, abs(d[1]) / 2 + 8))
        bar.update(total)
    key = fig4.key_numbers(g_row)
    key["strategy_run"] = {k: run[k] for k in ("converged", "control_updates", "tangent_plane_error_deg",
                                               "rod_angle_deg", "final_joints_deg")}
    key["grid"] = {"n": n, "span_deg": span_deg, "resolution": [s.camera.width, s.camera.height]}
    for name, g in (("row_aligned", g_row), ("run", g_run)):
        outputs.write_npz(out / f"fig4_{name}.npz", q5_deg=g.q5_deg, q6_deg=g.q6_deg, C1=g.C1, C2=g.C2, s1=g.s1,
                          s2=g.s2, reachable=g.reachable, tangent_angles_deg=g.tangent_angles_deg)
    outputs.save_figure(out / "fig4_ab.png", figure_surfaces(g_row))
    outputs.save_figure(out / "fig4_valleys.png", figure_valleys(g_row))
    outputs.save_figure(out / "fig4_cf.png", figure_run(g_run, run))
    outputs.write_json(out / "fig4.json", key)
    return key


def accuracy_experiment(s, out_dir, runs: int, workers: int, camera: str, noise_px: float, seed: int,
                        meshcat=None) -> dict:
    from . import accuracy
    from . import fig4
    out = outputs.prepare_dir(out_dir)
    with Progress(runs, f"accuracy ({camera})") as bar:
        done = []

        def on_result(rec):
            done.append(rec)
            bar.update(len(done), f"run {rec['run']}: {rec['joint_error_deg']:.3f} deg")
        res = accuracy.run_accuracy(s, n_runs=runs, workers=workers, camera=camera, noise_px=noise_px,
                                    seed=seed, on_result=on_result, meshcat=meshcat)
    outputs.write_json(out / "accuracy.json", res)
    # Figure 4(j): one run's path over √(C1² + C2²) around the goal, from the recorded goal view.
    # The background is computed from the lights' true projections (a view of the function, not
    # a measurement), which takes seconds instead of rendering ~1000 frames.
    try:
        q_goal = np.deg2rad(res["goal_joints_deg"])
        g = fig4.compute_grid(s, q_goal, span_deg=45.0, n=31, extra_tangent_deg=(), projected=True)
        rec = res["runs"][0]
        path = np.array([rec["start_joints_deg"][4:6]] + rec["path_deg"])
        import matplotlib.pyplot as plt
        with plots.style():
            fig, ax = plt.subplots(figsize=(6.5, 5.5))
            plots.joint_path_over_contours(ax, g.q5_deg, g.q6_deg, np.sqrt(g.C1[0] ** 2 + g.C2[0] ** 2).T,
                                           path[:, 0], path[:, 1], title="(j) run 0 over sqrt(C1^2 + C2^2) (from projected lights)")
            _limit_overlay(ax, g)
            ax.plot(np.degrees(q_goal[4]), np.degrees(q_goal[5]), "kx", ms=10)
        outputs.save_figure(out / "fig4j.png", fig)
    except Exception as exc:  # the figure is a view of the data; the data is already written
        print(f"tanview: warning: Figure 4(j) not drawn: {exc}")
    return res


# ---------------------------------------------------------------------------------------------
def _positive_int(text):
    v = int(text)
    if v < 1:
        raise ValueError(text)
    return v


def add_commands(sub, add_common, add_meshcat):
    p = sub.add_parser("fig4", help="Figure 4(a)-(f): C1, C2 over joints 5 and 6, and one run over them")
    add_common(p, "out/fig4")
    p.add_argument("--grid", type=_positive_int, default=41, help="grid points per joint (default 41)")
    p.add_argument("--span", type=float, default=20.0, help="grid half-width in degrees (default 20)")
    add_meshcat(p)
    p.set_defaults(func=cmd_fig4)

    p = sub.add_parser("accuracy", help="re-orientation accuracy from random starts (Figure 4(g)-(j))")
    add_common(p, "out/accuracy")
    p.add_argument("--runs", type=_positive_int, default=20)
    p.add_argument("--workers", type=_positive_int, default=1)
    p.add_argument("--residual", choices=("paper", "signed"), default=None)
    p.add_argument("--camera", choices=("rendered", "projected"), default="rendered")
    p.add_argument("--noise-px", type=float, default=0.05,
                   help="pixel noise of --camera projected (default: the rendered tracker's measured error)")
    p.add_argument("--seed", type=int, default=None)
    add_meshcat(p)
    p.set_defaults(func=cmd_accuracy)

    p = sub.add_parser("explore", help="re-orientation, then tangential viewpoint control by the turntable "
                                       "(joint 4) and a comparison on joint 5: rim stationarity and contour curvature")
    add_common(p, "out/explore")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--point", metavar="X,Y", default=None,
                   help="p: the contour point nearest this image location (pixels; snapped to the silhouette)")
    g.add_argument("--tangent-angle", metavar="DEG", type=float, default=None,
                   help="p: the smooth contour point whose tangent has this angle (deg, 0 = image row, + down-right)")
    g.add_argument("--line", metavar="X,Y,DEG", default=None,
                   help="the plane whose image is the line through (X, Y) at DEG (no contour needed)")
    p.add_argument("--range", type=float, default=60.0, metavar="DEG",
                   help="turntable (joint 4) range either side of its restored value (default 60; clipped by the limits)")
    p.add_argument("--comparison", type=float, default=10.0, metavar="DEG",
                   help="joint 5 range either side for the comparison (default 10; 0 = none)")
    p.add_argument("--no-replay", action="store_true", help="do not write replay.html")
    p.add_argument("--sample-every", type=_positive_int, default=3, metavar="N",
                   help="analyse every N-th camera frame (default 3)")
    add_meshcat(p)
    p.set_defaults(func=cmd_explore)


def cmd_fig4(args) -> int:
    from ..cli.main import UsageError, _meshcat, _scenario
    if args.grid < 3 or args.grid % 2 == 0:
        raise UsageError("--grid must be an odd number >= 3 (the initial pose is the centre)")
    if not 0 < args.span <= 60:
        raise UsageError("--span must be in (0, 60] degrees")
    s = _scenario(args)
    key = fig4_experiment(s, args.out, n=args.grid, span_deg=args.span, meshcat=_meshcat(args))
    print(json.dumps({k: key[k] for k in ("norm_at_initial_pose", "norm_at_initial_over_max", "min_at_joints_deg",
                                          "initial_joints_deg")}, indent=1))
    print(f"outputs in {args.out}")
    return 0


def cmd_accuracy(args) -> int:
    from ..cli.main import UsageError, _meshcat, _scenario
    if args.noise_px < 0:
        raise UsageError("--noise-px must be >= 0")
    s = _scenario(args)
    res = accuracy_experiment(s, args.out, args.runs, args.workers, args.camera, args.noise_px,
                              s.seed if args.seed is None else args.seed, meshcat=_meshcat(args))
    print(json.dumps(res["summary"], indent=1))
    print(f"outputs in {args.out}")
    return 0 if res["summary"]["converged_fraction"] == 1.0 else 1


def _numbers(text, n, option):
    from ..cli.main import UsageError
    parts = [v.strip() for v in str(text).split(",")]
    try:
        vals = [float(v) for v in parts]
    except ValueError:
        vals = []
    if len(vals) != n or not all(np.isfinite(vals)):
        raise UsageError(f"{option} takes {n} comma-separated numbers, got {text!r}")
    return vals


def explore_scenario(args):
    """The scenario with --point / --tangent-angle / --line applied (they override contour_point)."""
    from ..cli.main import UsageError, _scenario
    from ..sim.scenario import validate
    if not 0 < args.range <= 180:
        raise UsageError("--range must be in (0, 180] degrees")
    if not 0 <= args.comparison <= 45:
        raise UsageError("--comparison must be in [0, 45] degrees")
    s = _scenario(args)
    cp = s.contour_point
    if args.point is not None:
        cp.mode, cp.point_px = "image_point", _numbers(args.point, 2, "--point")
    elif args.tangent_angle is not None:
        if not np.isfinite(args.tangent_angle):
            raise UsageError("--tangent-angle must be a finite angle in degrees")
        cp.mode, cp.tangent_angle_deg = "tangent_angle", float(args.tangent_angle)
    elif args.line is not None:
        x, y, a = _numbers(args.line, 3, "--line")
        cp.mode, cp.point_px, cp.tangent_angle_deg = "image_line", [x, y], a
    return validate(s)


def explore_experiment(s, out_dir, range_deg=60.0, comparison_deg=10.0, sample_every=3, meshcat=None,
                       camera=None, replay=True) -> dict:
    from . import explore
    out = outputs.prepare_dir(out_dir)
    with Progress(1.0, "explore") as bar:
        res = explore.run_explore(s, range_deg=range_deg, comparison_deg=comparison_deg, sample_every=sample_every,
                                  on_progress=lambda f, note: bar.update(f, note), meshcat=meshcat, camera=camera,
                                  replay=replay)
    return explore.write_outputs(res, out)


def cmd_explore(args) -> int:
    from ..cli.main import UsageError, _meshcat
    from . import explore
    from ..vision import contour_point as tangent
    from .fig4 import KinematicCamera
    s = explore_scenario(args)
    # Check the initial image before anything runs: the point must be usable by Step 3.
    cam = KinematicCamera(s)
    try:
        explore.check_contour_point(s, camera=cam)
    except tangent.ContourError as exc:
        raise UsageError(f"contour point: {exc}") from None
    data = explore_experiment(s, args.out, args.range, args.comparison, args.sample_every, _meshcat(args), cam,
                              replay=not args.no_replay)
    summ = data.get("summary", {})
    if not data.get("converged"):
        print(f"re-orientation failed: {data.get('reason', '')}")
        print(f"outputs in {args.out}")
        return 1
    keys = ("max_rim_angle_deg", "max_abs_silhouette_distance_px", "triangulation_rms_px",
            "comparison_max_rim_angle_deg", "range_clipped")
    shown = {k: summ.get(k) for k in keys}
    ce = summ.get("curvature_error", {})
    shown["curvature_error_median_max"] = [ce.get("median_abs_rel"), ce.get("max_abs_rel")]
    pk = summ.get("curvature_peak_turntable_deg", {})
    shown["curvature_peak_in_range_deg_measured_predicted"] = [(pk.get("measured") or {}).get("model_max_deg"),
                                                               (pk.get("predicted") or {}).get("model_max_deg")]
    shown["curvature_peak_full_turn_deg_measured_predicted"] = [
        (pk.get("measured") or {}).get("model_peak_over_full_turn_deg"),
        (pk.get("predicted") or {}).get("model_peak_over_full_turn_deg")]
    print(json.dumps(outputs._jsonable(shown), indent=1))
    print(f"outputs in {args.out}")
    return 0
