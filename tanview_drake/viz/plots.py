"""Matplotlib figures with one look for every experiment: `style()`, the phase colours shared with
the Meshcat scene (carried by systems.phases.Phase), `shade_phases`, the run report figure `run_report(result)` and
`joint_path_over_contours` for the joint-space figures (paper, Figure 4(j)).

Figures are `matplotlib.figure.Figure` objects, never pyplot's: importing this module leaves
matplotlib's backend alone, and a figure is freed when its last reference goes (no display needed).
Nothing here feeds back into a simulation."""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from ..systems.phases import Phase  # noqa: E402

if TYPE_CHECKING:
    from collections.abc import Sequence
    from typing import Any

    from matplotlib.axes import Axes
    from matplotlib.legend import Legend

# Colours of the two components of the control vector (C1 / s1 and C2 / s2).
COMPONENT_COLORS = ((0.05, 0.20, 0.55), (0.80, 0.05, 0.55))
JOINT_COLORS = {4: (0.12, 0.47, 0.71), 5: (0.84, 0.15, 0.16), 6: (0.17, 0.63, 0.17)}

RC = {
    "figure.dpi": 110,
    "figure.facecolor": "white",
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "axes.labelsize": 9.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.fontsize": 8.0,
    "legend.frameon": False,
    "lines.linewidth": 1.4,
    "image.interpolation": "nearest",
}


def style() -> contextlib.AbstractContextManager:
    """The common look, as a context manager: `with plots.style(): fig = ...`."""
    return matplotlib.rc_context(RC)


def phase_color(name: str) -> tuple[float, float, float]:
    """The colour of a phase (by name) in every figure and in the Meshcat scene."""
    return Phase.from_key(name).color


def phase_label(name: str) -> str:
    return Phase.from_key(name).label


def shade_phases(
    ax: Axes,
    phases: list[dict],
    alpha: float = 0.13,
    legend: bool = True,
    legend_loc: str = "upper right",
    skip: Sequence[str] = (Phase.DONE.key, Phase.FAILED.key),
    bbox_to_anchor: tuple[float, float] | None = None,
) -> Legend | None:
    """Shade the time axis of `ax` by phase. `phases`: [{name, start, end}] (a result's "phases").
    Zero-length phases get a thin line; one legend entry per phase name, in order of appearance.
    The phase legend becomes the axes' legend and is returned; a legend the axes already had is
    kept beside it."""
    seen = []
    for p in phases or []:
        name, a, b = p["name"], float(p["start"]), float(p["end"])
        if name in skip:
            ax.axvline(a, color=phase_color(name), lw=0.8, ls=":")
            continue
        if b > a:
            ax.axvspan(a, b, color=phase_color(name), alpha=alpha, lw=0)
        else:
            ax.axvline(a, color=phase_color(name), lw=0.8, alpha=0.6)
        if name not in seen:
            seen.append(name)
    if legend and seen:
        old = ax.get_legend()
        handles = [Patch(facecolor=phase_color(n), alpha=min(1.0, 3 * alpha), label=phase_label(n)) for n in seen]
        leg = ax.legend(
            handles=handles,
            loc=legend_loc,
            fontsize=7,
            ncol=1,
            frameon=bbox_to_anchor is None,
            framealpha=0.85,
            bbox_to_anchor=bbox_to_anchor,
            title="phases",
            title_fontsize=7.5,
        )
        if old is not None:  # an axes has one legend_: keep the earlier one as a plain artist
            ax.add_artist(old)
            old.set_clip_on(False)
        return leg
    return None


def _log_series(ax: Axes, t: np.ndarray, v: np.ndarray, **kw: Any):
    v = np.abs(np.asarray(v, float))
    v = np.where(v > 0, v, np.nan)
    ax.semilogy(t, v, **kw)


def content_box(
    images: Sequence[np.ndarray], threshold: int = 40, pad: float = 0.25, aspect: float = 4.0 / 3.0
) -> tuple[float, float, float, float] | None:
    """(x0, x1, y0, y1) pixel window around the non-black content of `images` (same size), padded
    and widened to `aspect`; the whole image when there is no content."""
    imgs = [np.asarray(i) for i in images if i is not None]
    if not imgs:
        return None
    h, w = imgs[0].shape[:2]
    mask = np.zeros((h, w), bool)
    for i in imgs:
        if i.shape[:2] == (h, w):
            mask |= i[:, :, :3].max(axis=2) > threshold
    ys, xs = np.nonzero(mask)
    if len(xs) < 10:
        return (-0.5, w - 0.5, -0.5, h - 0.5)
    cx, cy = (xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2
    bw, bh = (xs.max() - xs.min() + 1) * (1 + 2 * pad), (ys.max() - ys.min() + 1) * (1 + 2 * pad)
    bw, bh = max(bw, bh * aspect), max(bh, bw / aspect)
    bw, bh = min(bw, w), min(bh, h)
    x0 = float(np.clip(cx - bw / 2, -0.5, w - 0.5 - bw))
    y0 = float(np.clip(cy - bh / 2, -0.5, h - 0.5 - bh))
    return (x0, x0 + bw, y0, y0 + bh)


def _show_image(
    ax: Axes,
    img: np.ndarray,
    title: str,
    point: np.ndarray | None = None,
    tangent: np.ndarray | None = None,
    row_line: bool = False,
    box: tuple[float, float, float, float] | None = None,
):
    if img is None:
        ax.text(0.5, 0.5, "no image", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return
    img = np.asarray(img)[:, :, :3]
    ax.imshow(img)
    h, w = img.shape[:2]
    x0, x1, y0, y1 = box or (-0.5, w - 0.5, -0.5, h - 0.5)
    if point is not None and np.all(np.isfinite(point)):
        u, v = float(point[0]), float(point[1])
        ax.plot([u], [v], marker="o", ms=10, mfc="none", mec=(1.0, 0.9, 0.1), mew=1.6)
        if tangent is not None and np.all(np.isfinite(tangent)):
            d = np.asarray(tangent, float)
            d = d / (np.linalg.norm(d) or 1.0)
            L = 0.25 * (x1 - x0)
            ax.plot([u - L * d[0], u + L * d[0]], [v - L * d[1], v + L * d[1]], color=(1.0, 0.9, 0.1), lw=1.2)
        if row_line:
            ax.axhline(v, color=(0.4, 0.9, 1.0), lw=0.8, ls="--")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y1, y0)
    ax.set_title(title)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.grid(False)
    if (x1 - x0) < w - 1:
        ax.text(0.01, 0.01, f"crop of the {w}x{h} image", color="0.75", fontsize=7, transform=ax.transAxes)


def report_title(result: dict, width: int = 110) -> str:
    """The run report's title: the outcome (a failure's reason as its first sentence, wrapped to
    `width` characters so that the figure keeps its width) and the key numbers; the rod angle only
    when the contour point is the head top, where the rod is a 3-D marker of T_p(S)."""
    import textwrap

    err = result.get("tangent_plane_error_deg")
    err = float("nan") if err is None else err
    if result.get("converged"):
        status = "converged"
    else:
        reason = " ".join(str(result.get("reason") or "").split()).split(". ")[0].rstrip(".")
        status = "not converged" + (f" ({textwrap.shorten(reason, 3 * width, placeholder=' ...')})" if reason else "")
    numbers = f"tangent-plane error {err:.2f} deg (ground truth)"
    rod = result.get("rod_angle_deg")
    if rod is not None and (result.get("tangent_fit") or {}).get("mode", "head_top") == "head_top":
        numbers += f", rod marker angle {rod:.2f} deg"
    t_sim = float(result.get("sim_time_s", 0.0))
    numbers += f", {result.get('control_updates', 0)} control updates, {t_sim:.1f} s simulated"
    lines = textwrap.wrap(f"Object re-orientation: {status}", width) + textwrap.wrap(numbers, width)
    return "\n".join(lines)


def run_report(result: dict) -> Figure:
    """One run on one figure: the initial and final camera images with the contour point, the
    control vector (C1, C2 and |s1|, |s2|, log axis) and joints 4-6 against time, phases shaded."""
    logs = result.get("_logs", {})
    phases = result.get("phases", [])
    fit = result.get("tangent_fit") or {}
    point = fit.get("point_px")
    with style():
        fig = Figure(figsize=(11.0, 9.5))
        gs = fig.add_gridspec(
            3, 2, height_ratios=[1.25, 1.0, 1.0], hspace=0.32, wspace=0.06, left=0.07, right=0.82, top=0.91, bottom=0.05
        )
        ax0 = fig.add_subplot(gs[0, 0])
        ax1 = fig.add_subplot(gs[0, 1])
        box = content_box([result.get("_image0"), result.get("_image_final")])
        _show_image(
            ax0,
            result.get("_image0"),
            "initial image: contour point and its tangent",
            point,
            fit.get("tangent"),
            box=box,
        )
        _show_image(
            ax1,
            result.get("_image_final"),
            "final image: the initial point and its row (dashed)",
            point,
            row_line=True,
            box=box,
        )

        axc = fig.add_subplot(gs[1, :])
        t_end = float(result.get("sim_time_s", 0.0))
        for key, label, ls in (("c_functions", "C", "-"), ("signed_residuals", "|s", "--")):
            if key not in logs:
                continue
            t, data = logs[key]
            for i in range(min(2, data.shape[0])):
                name = f"C{i + 1}" if label == "C" else f"|s{i + 1}|"
                _log_series(axc, t, data[i], color=COMPONENT_COLORS[i], ls=ls, label=name)
        axc.set_ylabel("control vector (log |.|)")
        axc.set_xlabel("time (s)")
        resid = result.get("residual", "signed")
        driven = "signed residuals s" if resid == "signed" else "paper C functions"
        axc.set_title(f"control vector (the controller drives the {driven})")
        if axc.get_lines():
            lo, hi = axc.get_ylim()
            axc.set_ylim(max(lo, 1e-9), min(max(hi, 1.0), 10.0))
            axc.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        else:
            axc.text(0.5, 0.5, "control vector never defined", ha="center", va="center", transform=axc.transAxes)
        shade_phases(axc, phases, legend=False)

        axq = fig.add_subplot(gs[2, :], sharex=axc)
        if "plant_state" in logs:
            t, data = logs["plant_state"]
            for j in (4, 5, 6):
                axq.plot(t, np.degrees(data[j - 1]), color=JOINT_COLORS[j], label=f"joint {j}")
        if "command" in logs:
            t, data = logs["command"]
            for j in (4, 5, 6):
                axq.plot(t, np.degrees(data[j - 1]), color=JOINT_COLORS[j], lw=0.8, ls=":")
        axq.set_ylabel("joint angle (deg)")
        axq.set_xlabel("time (s)")
        axq.set_title("joints 4-6 (solid: measured; dotted: commanded)")
        if axq.get_lines():
            axq.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        shade_phases(axq, phases, legend=True, legend_loc="lower left", bbox_to_anchor=(1.01, -0.05))
        if t_end > 0:
            axc.set_xlim(0.0, t_end)

        fig.suptitle(report_title(result), fontsize=10.5)
    return fig


def joint_path_over_contours(
    ax: Axes,
    q5_grid_deg: np.ndarray,
    q6_grid_deg: np.ndarray,
    Z: np.ndarray,
    path_q5_deg: np.ndarray,
    path_q6_deg: np.ndarray,
    title: str = "",
    levels: int | Sequence[float] = 12,
    log: bool = True,
    cmap: str = "viridis",
) -> Axes:
    """Contours of Z over (joint 5, joint 6) with a joint-space path on top (paper, Figure 4(j)).
    `Z` has shape (len(q6_grid_deg), len(q5_grid_deg)) (rows: joint 6), e.g. sqrt(C1^2 + C2^2);
    or a list of such arrays (e.g. [C1, C2] or [s1, s2]) whose zero sets are drawn in turn.
    The path starts at a circle and ends at a star. Returns `ax`."""
    q5 = np.asarray(q5_grid_deg, float)
    q6 = np.asarray(q6_grid_deg, float)
    with style():
        if isinstance(Z, (list, tuple)) or np.ndim(Z) == 3:
            for i, Zi in enumerate(Z):
                Zi = np.asarray(Zi, float)
                col = COMPONENT_COLORS[i % len(COMPONENT_COLORS)]
                if np.nanmin(Zi) < 0 < np.nanmax(Zi):
                    ax.contour(q5, q6, Zi, levels=[0.0], colors=[col], linewidths=1.8)
                ax.contour(q5, q6, np.abs(Zi), levels=6, colors=[col], linewidths=0.5, alpha=0.5)
                ax.plot([], [], color=col, label=f"component {i + 1}")
        else:
            Zp = np.asarray(Z, float)
            if log:
                Zp = np.log10(np.maximum(np.abs(Zp), 1e-12))
            if np.isscalar(levels) and np.any(np.isfinite(Zp)):
                # Levels over the informative range: not down to an exact zero at one grid point.
                hi = float(np.nanmax(Zp))
                lo = max(float(np.nanpercentile(Zp, 1.0)), hi - (6.0 if log else np.inf))
                levels = np.linspace(lo, hi, int(levels) + 1) if hi > lo else int(levels)
            cf = ax.contourf(q5, q6, Zp, levels=levels, cmap=cmap, extend="min")
            ax.contour(q5, q6, Zp, levels=levels, colors="k", linewidths=0.3, alpha=0.5)
            cb = ax.figure.colorbar(cf, ax=ax, shrink=0.9, format="%.2g")
            cb.set_label("log10 |Z|" if log else "Z")
        p5 = np.asarray(path_q5_deg, float)
        p6 = np.asarray(path_q6_deg, float)
        if p5.size:
            ax.plot(p5, p6, "-", color="white", lw=2.6, alpha=0.8)
            ax.plot(p5, p6, ".-", color=(0.84, 0.15, 0.16), lw=1.3, ms=5, label="joint path")
            ax.plot(p5[0], p6[0], "o", ms=8, mfc="white", mec="k", label="start")
            ax.plot(p5[-1], p6[-1], "*", ms=13, mfc=(1.0, 0.85, 0.1), mec="k", label="end")
        ax.set_xlabel("joint 5 (deg)")
        ax.set_ylabel("joint 6 (deg)")
        ax.set_title(title)
        ax.set_xlim(q5.min(), q5.max())
        ax.set_ylim(q6.min(), q6.max())
        ax.grid(False)
        ax.legend(loc="upper right", frameon=True, framealpha=0.85)
    return ax


__all__ = ["style", "shade_phases", "content_box", "run_report", "joint_path_over_contours"]
