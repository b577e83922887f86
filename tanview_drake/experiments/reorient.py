"""`tanview reorient`: run the strategy (Steps 1-8), write summary.json and the initial and final
images, and make the short table the CLI prints (the report figure and the replay are viz's)."""

from collections.abc import Callable
from pathlib import Path

from ..evaluation.reorientation import evaluate_run
from ..sim.diagram import public, run_reorientation
from ..sim.scenario import Scenario
from . import outputs

SUMMARY_KEYS = (
    "converged",
    "phase",
    "reason",
    "phases",
    "control_updates",
    "sim_time_s",
    "wall_time_s",
    "residual",
    "final_joints_deg",
    "final_C",
    "final_s",
    "tangent_plane_error_deg",
    "rim_angle_deg",
    "rod_angle_deg",
    "initial_tangent_plane_error_deg",
    "tangent_fit",
    "step8",
    "q0_deg",
    "p_object_m",
    "history",
)


def summary_table(r: dict) -> str:
    phases = " -> ".join(f"{p['name']}@{p['start']:.1f}s" for p in r["phases"])
    rows = [
        f"converged               {r['converged']}" + ("" if r["converged"] else f"  ({r['reason']})"),
        f"phases                  {phases}",
        f"control updates         {r['control_updates']}",
        f"residual                {r['residual']}",
        "final joints 4-6 (deg)  " + "  ".join(f"{q:8.3f}" for q in r["final_joints_deg"][3:]),
        f"final C1, C2            {r['final_C'][0]:.3e}  {r['final_C'][1]:.3e}",
        f"tangent-plane error     {r['tangent_plane_error_deg']:.3f} deg (ground truth, evaluation only)",
        f"rod angle               {r['rod_angle_deg']:.3f} deg (from the final image)",
        f"sim / wall time         {r['sim_time_s']:.1f} s / {r['wall_time_s']:.1f} s",
    ]
    return "\n".join(rows)


def write_run(r: dict, out: Path, files: dict[str, str] | None = None, name: str = "summary.json") -> dict:
    """Write the run's initial and final images and its summary (JSON) to `out`; `files` names the
    other files already written there for this run (e.g. {"report": "report.png"}), listed in the
    summary. Returns the summary."""
    summary = {k: r.get(k) for k in SUMMARY_KEYS}
    if r.get("_image0") is not None:
        outputs.write_png(out / "initial.png", r["_image0"])
        summary["initial_image"] = "initial.png"
    if r.get("_image_final") is not None:
        outputs.write_png(out / "final.png", r["_image_final"])
        summary["final_image"] = "final.png"
    summary.update(files or {})
    outputs.write_json(out / name, summary)
    return summary


def reorient(
    s: Scenario,
    diagram_hook: Callable | None = None,
    before_run: Callable | None = None,
    after_run: Callable | None = None,
    realtime_rate: float | None = None,
    on_progress: Callable[[float, str], None] | None = None,
) -> dict:
    """Run Steps 1-8 from the scenario's initial pose and return run_reorientation's result.
    `diagram_hook`, `before_run(d)`, `after_run(d, context)` attach a viewer or recorder (e.g.
    viz.meshcat.Recorder's; the station itself gets no Meshcat); `on_progress(fraction, note)`."""
    prog = on_progress or (lambda f, note: None)
    r = run_reorientation(
        s,
        meshcat=None,
        # a default run takes about 30 s of simulated time
        on_progress=lambda t, ph: prog(min(0.95, t / 30.0), f"t={t:.0f}s {ph}"),
        diagram_hook=diagram_hook,
        before_run=before_run,
        after_run=after_run,
        realtime_rate=realtime_rate,
    )
    evaluate_run(s, r)
    prog(1.0, "done")
    return r


def table(summary: dict, out: Path) -> str:
    """The printable table of a run's summary and where its outputs are."""
    return summary_table(public(summary)) + f"\noutputs                 {out}"
