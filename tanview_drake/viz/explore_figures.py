"""The figures of the tangential exploration (`tanview explore`), drawn from the data that
`experiments.explore.write_outputs` returns (explore.json's content): `figure_stationarity`
(explore.png) and `figure_curvature` (curvature.png). Each returns a `matplotlib.figure.Figure`
not registered with pyplot, so nothing stays open; the caller saves it."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from . import plots

__all__ = ["figure_stationarity", "figure_curvature"]


def _col(rows: list[dict], key: str) -> np.ndarray:
    return np.array([np.nan if r.get(key) is None else r[key] for r in rows], float)


def figure_stationarity(res: dict) -> Figure:
    """explore.png: rim stationarity (ground truth and image) against the turntable angle, the
    same against the comparison joint, and both against time with the phases shaded."""
    rows = res["samples"]
    tang = [r for r in rows if r["phase"] == "tangential"]
    comp = [r for r in rows if r["phase"] == "comparison"]
    with plots.style():
        # Without a comparison motion (explore --comparison 0) its column would be empty: leave it out.
        panels = [(tang, "turntable_deg", "turntable (joint 4) angle from q4r (deg)", "tangential motion")]
        if comp:
            panels.append(
                (
                    comp,
                    "comparison_deg",
                    "joint 5 angle from its restored value (deg)",
                    "comparison: joint 5 (not normal to T_p(S))",
                )
            )
        fig = Figure(figsize=(6.5 * len(panels) - 1.0, 10.5))
        gs = fig.add_gridspec(3, len(panels), hspace=0.42, wspace=0.42)
        for j, (rs, xkey, xlabel, what) in enumerate(panels):
            x = _col(rs, xkey)
            ax = fig.add_subplot(gs[0, j])
            ax.plot(x, _col(rs, "rim_angle_deg"), ".", ms=3, color=(0.84, 0.15, 0.16))
            ax.set_xlabel(xlabel)
            ax.set_ylabel("rim angle (deg, ground truth)")
            ax.set_title(f"{what}: line of sight vs true T_p(S)")
            if j == 0:
                target = res["summary"]["targets"]["max_rim_angle_deg"]
                ax.axhline(target, color="k", ls=":", lw=0.8, label=f"target {target:g} deg")
                ax.legend(loc="upper center")
            ax2 = fig.add_subplot(gs[1, j])
            d = _col(rs, "silhouette_distance_px")
            exc = np.array([r["excluded"] is not None for r in rs], bool)
            ax2.plot(x[~exc], d[~exc], ".", ms=3, color=(0.05, 0.20, 0.55), label="distance to silhouette")
            ax2.plot(x[exc], d[exc], ".", ms=3, color=(0.6, 0.6, 0.6), label="(excluded: occluded / bad fit)")
            ax2.plot(
                x,
                _col(rs, "true_p_silhouette_distance_px"),
                ".",
                ms=1.5,
                color=(0.55, 0.75, 0.55),
                label="evaluation: p's true projection to the silhouette",
            )
            lost = np.array([r["lights_valid"] < res["n_lights"] for r in rs], bool) if "n_lights" in res else None
            if lost is not None and lost.any():
                ax2.plot(
                    x[lost],
                    np.full(lost.sum(), ax2.get_ylim()[0]),
                    "|",
                    ms=6,
                    color=(0.3, 0.3, 0.3),
                    label="a light hidden: Π(t) from 4 lights",
                )
            ax2.set_xlabel(xlabel)
            ax2.set_ylabel("p's predicted projection (px)")
            ax2.set_title("from the image: Π(t) A_p + o(t) to the silhouette (inside < 0)")
            tw = ax2.twinx()
            tw.plot(x, _col(rs, "contour_tangent_deg"), "-", lw=0.8, color=(0.80, 0.05, 0.55), alpha=0.7)
            tw.set_ylabel("contour tangent angle at it (deg)", color=(0.80, 0.05, 0.55))
            tw.grid(False)
            tw.spines["right"].set_visible(True)
            if j == 0:
                for v in res.get("affine_p", {}).get("views", []):
                    ax2.axvline(v["turntable_deg"], color="k", lw=0.6, ls="--")
                ax2.plot([], [], "k--", lw=0.6, label="views used for A_p")
            ax2.legend(loc="lower left", fontsize=7)
        ax3 = fig.add_subplot(gs[2, :])
        t = _col(rows, "t")
        ax3.plot(t, _col(rows, "rim_angle_deg"), ".", ms=2.5, color=(0.84, 0.15, 0.16), label="rim angle (deg)")
        ax3.plot(
            t,
            np.abs(_col(rows, "silhouette_distance_px")),
            ".",
            ms=2.5,
            color=(0.05, 0.20, 0.55),
            label="|distance to silhouette| (px)",
        )
        ax3.set_yscale("symlog", linthresh=0.1)
        ax3.set_xlabel("time (s)")
        ax3.set_title("both measures over the run (phases shaded)")
        ax3.legend(loc="upper left")
        plots.shade_phases(
            ax3,
            [ph for ph in res["phases"] if ph["name"] in ("tangential", "comparison", "done")],
            legend=True,
            legend_loc="upper right",
        )
        if len(t):
            ax3.set_xlim(np.nanmin(t) - 1, np.nanmax(t) + 1)
        s = res["summary"]
        fmt = lambda v, d: "n/a" if v is None else f"{v:.{d}f}"  # noqa: E731
        quoted = f"max rim angle {fmt(s.get('max_rim_angle_deg'), 3)} deg over the turntable motion"
        if comp:
            quoted += f", {fmt(s.get('comparison_max_rim_angle_deg'), 2)} deg for joint 5"
        fig.suptitle(f"Tangential viewpoint control: rim stationarity of p ({quoted})", fontsize=10.5)
    return fig


def figure_curvature(res: dict) -> Figure:
    """curvature.png: measured and predicted contour curvature at p against the turntable angle,
    in 1/px and normalised by the values at turntable 0."""
    tang = [r for r in res["samples"] if r["phase"] == "tangential"]
    used = [r for r in tang if r["excluded"] is None]
    exc = [r for r in tang if r["excluded"] is not None and r["contour_curvature_per_px"] is not None]
    s = res["summary"]
    # a mesh's prediction and measurement are the arc's mean curvature (evaluation.explore.TruthAt)
    mesh = (res.get("p_object") or {}).get("part") == "mesh"
    with plots.style():
        fig = Figure(figsize=(12.0, 4.8))
        ax, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
        x_all = _col(tang, "turntable_deg")
        o = np.argsort(x_all, kind="stable")
        ax.plot(
            x_all[o],
            _col(tang, "predicted_curvature_per_px")[o],
            "-",
            color="k",
            lw=1.2,
            label="predicted: circle fit on the mesh's ray-cast silhouette, same arc"
            if mesh
            else "predicted: K / κ_n(line of sight) · Z / f",
        )
        ax.plot(
            _col(used, "turntable_deg"),
            _col(used, "contour_curvature_per_px"),
            ".",
            ms=3.5,
            color=(0.84, 0.15, 0.16),
            label="measured (circle fit over the arc at p's predicted projection)"
            if mesh
            else "measured (conic fit at p's predicted projection)",
        )
        if exc:
            ax.plot(
                _col(exc, "turntable_deg"),
                _col(exc, "contour_curvature_per_px"),
                "x",
                ms=3,
                color=(0.6, 0.6, 0.6),
                label="excluded samples",
            )
        pk = s["curvature_peak_turntable_deg"]
        for key, col, lab in (("measured", (0.84, 0.15, 0.16), "measured"), ("predicted", "k", "predicted")):
            v = (pk.get(key) or {}).get("model_max_deg")
            if v is not None:
                ax.axvline(v, color=col, ls="--", lw=0.8, label=f"largest curvature ({lab}): {v:+.1f} deg")
        ax.set_xlabel("turntable (joint 4) angle from q4r (deg)")
        ax.set_ylabel("contour curvature at p (1/px)")
        ce = s["curvature_error"]
        med = ce["median_abs_rel"]
        ax.set_title(
            "occluding-contour curvature at p"
            + (f" (median |error| {100 * med:.1f} %, {ce['samples_used']} samples)" if med is not None else "")
        )
        ax.legend(loc="best", fontsize=7)
        if used:
            th = _col(used, "turntable_deg")
            km, kp = _col(used, "contour_curvature_per_px"), _col(used, "predicted_curvature_per_px")
            near = np.abs(th) <= max(2.0, np.min(np.abs(th)) + 1e-9)
            km0, kp0 = np.median(km[near]), np.median(kp[near])
            kpa = _col(tang, "predicted_curvature_per_px")
            ax2.plot(x_all[o], (kpa / kp0)[o], "-", color="k", lw=1.2, label="predicted / predicted(0)")
            ax2.plot(th, km / km0, ".", ms=3.5, color=(0.84, 0.15, 0.16), label="measured / measured(0)")
        ax2.set_xlabel("turntable (joint 4) angle from q4r (deg)")
        ax2.set_ylabel("curvature / curvature at turntable 0")
        ax2.set_title("normalised (weak perspective: free of the image scale)")
        if ax2.get_legend_handles_labels()[0]:  # no samples used: no curves, and matplotlib warns
            ax2.legend(loc="best", fontsize=7)
        fig.suptitle(
            "The special viewpoint (Figure 1(b),(c)): contour curvature at p along the tangential motion", fontsize=10.5
        )
        fig.tight_layout()
    return fig
