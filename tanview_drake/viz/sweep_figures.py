"""Figures of a parameter sweep (experiments/sweep.py): per grid, the accuracy experiment's
figures (§5, Figure 4(g)-(i)) against the grid's swept quantity: joint-space and tangent-plane
error (median and 90th percentile over each cell's runs), convergence rate and control updates.
One line per combination of the grid's other axes (e.g. the paper's residual and the signed one).
Built on matplotlib.figure.Figure (no pyplot state), from summary.json's cells alone."""

from matplotlib.figure import Figure

from . import plots

LABELS = {
    "noise_px": "tracking noise (px, projected camera)",
    "camera.distance_m": "camera distance (m), fixed image size",
    "perturbation_deg": "start perturbation (deg, joints 5 and 6)",
}


def _v(x: float | None) -> float:
    """A cell without finished runs has no statistics (None): a gap in the line."""
    return float("nan") if x is None else float(x)


def _x_axis(grid: dict) -> tuple[str | None, list]:
    """The grid's swept quantity: its first numeric axis with several values."""
    for ax in grid["axes"]:
        vals = ax["values"]
        if len(vals) > 1 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            return ax["field"], vals
    return None, []


def grid_figure(summary: dict, grid_name: str) -> Figure:
    """2×2 panels against the grid's x axis: joint-space error, tangent-plane error (median solid,
    90th percentile dashed), converged fraction and median control updates."""
    with plots.style():
        return _grid_figure(summary, grid_name)


def _grid_figure(summary: dict, grid_name: str) -> Figure:
    grid = next(g for g in summary["grids"] if g["name"] == grid_name)
    x_field, _ = _x_axis(grid)
    cells = [c for c in summary["cells"] if c["grid"] == grid_name]
    others = [a["field"] for a in grid["axes"] if a["field"] != x_field]
    series: dict = {}
    for i, c in enumerate(cells):
        label = ", ".join(f"{k}={c['settings'][k]}" for k in others) or "all"
        x = c["settings"][x_field] if x_field else i
        series.setdefault(label, []).append((x, c))
    fig = Figure(figsize=(11, 8), layout="constrained")
    axes = fig.subplots(2, 2)
    panels = (
        (axes[0, 0], "joint_error_deg", "joint-space error (deg, joints 4-6)"),
        (axes[0, 1], "tangent_plane_error_deg", "tangent-plane error (deg)"),
    )
    for n, (label, pts) in enumerate(series.items()):
        pts.sort(key=lambda p: p[0])
        xs = [p[0] for p in pts]
        colour = f"C{n}"
        for ax, key, _ in panels:
            ax.plot(xs, [_v(p[1][f"median_{key}"]) for p in pts], "o-", color=colour, label=f"{label} median")
            ax.plot(xs, [_v(p[1][f"p90_{key}"]) for p in pts], "s--", color=colour, alpha=0.7, label=f"{label} p90")
        axes[1, 0].plot(xs, [_v(p[1]["converged_fraction"]) for p in pts], "o-", color=colour, label=label)
        axes[1, 1].plot(xs, [_v(p[1]["median_control_updates"]) for p in pts], "o-", color=colour, label=label)
    for ax, _, title in panels:
        ax.set_yscale("log")
        ax.set_title(title)
        ax.legend(fontsize=7)
    axes[1, 0].set_title("converged fraction")
    axes[1, 0].set_ylim(-0.05, 1.05)
    axes[1, 1].set_title("control updates (median)")
    axes[1, 0].legend(fontsize=7)
    for ax in axes.ravel():
        ax.set_xlabel(LABELS.get(x_field, x_field or "cell"))
        ax.grid(True, alpha=0.3)
    runs = max((c["planned"] for c in cells), default=0)
    fig.suptitle(f"sweep '{grid_name}': {len(cells)} cells, {runs} runs each")
    return fig


def sweep_figures(summary: dict) -> dict:
    """One figure per grid, by grid name."""
    return {g["name"]: grid_figure(summary, g["name"]) for g in summary["grids"]}
