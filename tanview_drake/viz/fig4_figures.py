"""Figure 4 of the paper from the experiments' results: (a),(b) C1 and C2 over joints 5 and 6,
the valleys for other orientations of [u v], (c)-(f) the strategy's path and its images, and (j)
one accuracy run's path over √(C1² + C2²). Each function returns a `matplotlib.figure.Figure`
(no pyplot: nothing global, nothing left open)."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..experiments.fig4 import Fig4Grid
from . import plots


def _limit_overlay(ax: Axes, g: Fig4Grid) -> None:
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
        ax.text(
            0.02,
            0.02,
            "; ".join(notes),
            transform=ax.transAxes,
            fontsize=7,
            bbox=dict(facecolor="white", alpha=0.8, lw=0),
        )


def figure_surfaces(g: Fig4Grid, title_prefix: str = "") -> Figure:
    """Figure 4(a),(b): C1 and C2 over joints 5 and 6 (surface and contour plot each)."""
    with plots.style():
        fig = Figure(figsize=(12, 8.5))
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


def figure_valleys(g: Fig4Grid) -> Figure:
    """The valleys of C1 and C2 'shift' when [u v] is not along the rows at the initial pose."""
    m = len(g.tangent_angles_deg)
    with plots.style():
        fig = Figure(figsize=(4.2 * m, 7.5))
        axes = fig.subplots(2, m, squeeze=False)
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


def figure_run(g: Fig4Grid, run: dict) -> Figure:
    """Figure 4(c)–(f): the strategy's joint path over the contours of C1 and of C2, and the
    initial and final images (the rod shows the tangent plane)."""
    path = np.degrees(np.array([[h[3], h[4]] for h in run["history"]])) if run["history"] else np.zeros((0, 2))
    q0 = np.asarray(run["q0_deg"])
    path = np.vstack([q0[4:6], path]) if len(path) else q0[None, 4:6]
    with plots.style():
        fig = Figure(figsize=(11, 9))
        axes = fig.subplots(2, 2)
        for ax, (name, A) in zip(axes[0], (("C1", g.C1), ("C2", g.C2)), strict=True):
            plots.joint_path_over_contours(
                ax, g.q5_deg, g.q6_deg, A[0].T, path[:, 0], path[:, 1], title=f"joint path over {name}", log=True
            )
            _limit_overlay(ax, g)
        for ax, key, title in (
            (axes[1, 0], "_image0", "(c) initial image"),
            (axes[1, 1], "_image_final", "(d) final image"),
        ):
            img = run.get(key)
            if img is not None:
                ax.imshow(img[:, :, :3])
            rod = f", rod {run['rod_angle_deg']:.2f} deg off the rows" if key == "_image_final" else ""
            ax.set_title(title + rod)
            ax.axis("off")
        fig.tight_layout()
    return fig


def figure_4j(g: Fig4Grid, accuracy_result: dict, run: int = 0) -> Figure:
    """Figure 4(j): one accuracy run's joint path over √(C1² + C2²) around the goal (`g` from
    experiments.fig4.goal_grid), the goal marked with a cross."""
    q_goal = np.asarray(accuracy_result["goal_joints_deg"], float)
    rec = accuracy_result["runs"][run]
    path = np.array([rec["start_joints_deg"][4:6]] + rec["path_deg"])
    with plots.style():
        fig = Figure(figsize=(6.5, 5.5))
        ax = fig.add_subplot(1, 1, 1)
        plots.joint_path_over_contours(
            ax,
            g.q5_deg,
            g.q6_deg,
            np.sqrt(g.C1[0] ** 2 + g.C2[0] ** 2).T,
            path[:, 0],
            path[:, 1],
            title=f"(j) run {rec['run']} over sqrt(C1^2 + C2^2) (from projected lights)",
        )
        _limit_overlay(ax, g)
        ax.plot(q_goal[4], q_goal[5], "kx", ms=10)
    return fig


__all__ = ["figure_surfaces", "figure_valleys", "figure_run", "figure_4j"]
