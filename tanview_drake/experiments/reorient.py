"""`tanview reorient`: run the strategy, write summary.json, the initial and final images, the
report figure and the replay, and print a short table."""
from pathlib import Path

import numpy as np

from . import outputs
from ..evaluation.reorientation import evaluate_run
from ..sim.diagram import public, run_reorientation

SUMMARY_KEYS = ("converged", "phase", "reason", "phases", "control_updates", "sim_time_s", "wall_time_s",
                "residual", "final_joints_deg", "final_C", "final_s", "tangent_plane_error_deg",
                "rim_angle_deg", "rod_angle_deg", "initial_tangent_plane_error_deg", "tangent_fit", "step8",
                "q0_deg", "p_object_m", "history")


def summary_table(r: dict) -> str:
    phases = " -> ".join(f"{p['name']}@{p['start']:.1f}s" for p in r["phases"])
    rows = [
        f"converged               {r['converged']}" + ("" if r["converged"] else f"  ({r['reason']})"),
        f"phases                  {phases}",
        f"control updates         {r['control_updates']}",
        f"residual                {r['residual']}",
        f"final joints 4-6 (deg)  " + "  ".join(f"{q:8.3f}" for q in r["final_joints_deg"][3:]),
        f"final C1, C2            {r['final_C'][0]:.3e}  {r['final_C'][1]:.3e}",
        f"tangent-plane error     {r['tangent_plane_error_deg']:.3f} deg (ground truth, evaluation only)",
        f"rod angle               {r['rod_angle_deg']:.3f} deg (from the final image)",
        f"sim / wall time         {r['sim_time_s']:.1f} s / {r['wall_time_s']:.1f} s",
    ]
    return "\n".join(rows)


def write_run(r: dict, out: Path, name: str = "summary.json") -> dict:
    summary = {k: r.get(k) for k in SUMMARY_KEYS}
    if r.get("_image0") is not None:
        outputs.write_png(out / "initial.png", r["_image0"])
        summary["initial_image"] = "initial.png"
    if r.get("_image_final") is not None:
        outputs.write_png(out / "final.png", r["_image_final"])
        summary["final_image"] = "final.png"
    from ..viz import plots
    outputs.save_figure(out / "report.png", plots.run_report(r))
    summary["report"] = "report.png"
    outputs.write_json(out / name, summary)
    return summary


def reorient_and_report(s, out_dir, meshcat=None, replay: bool = True, on_progress=None) -> dict:
    """Run, write the outputs and return the summary (with a printable "table"). `meshcat`: watch
    live (the run is then paced at real time); `replay`: write replay.html."""
    out = outputs.prepare_dir(out_dir)
    recorder = None
    if replay or meshcat is not None:
        from ..viz import meshcat as visualization
        recorder = visualization.Recorder(meshcat, record=replay, scenario=s)
    from .progress import Progress
    with Progress(1.0, "reorient") as bar:
        # The recorder's hook adds the MeshcatVisualizer itself, so the station gets no meshcat.
        r = run_reorientation(s, meshcat=None,
                              # a default run takes about 30 s of simulated time
                              on_progress=lambda t, ph: bar.update(min(0.95, t / 30.0), f"t={t:.0f}s {ph}"),
                              diagram_hook=None if recorder is None else recorder.hook,
                              before_run=None if recorder is None else recorder.start,
                              realtime_rate=1.0 if meshcat is not None else None)
        evaluate_run(s, r)
        bar.update(1.0, "done")
    if recorder is not None:
        recorder.finish()
    summary = write_run(r, out)
    if recorder is not None and replay:
        outputs.write_bytes(out / "replay.html", recorder.static_html().encode())
        summary["replay"] = "replay.html"
        outputs.write_json(out / "summary.json", summary)
    summary["table"] = summary_table(public(r)) + f"\noutputs                 {out}"
    return summary
