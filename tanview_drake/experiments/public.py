"""What the CLI writes and prints: each command's result turned into its public JSON (degrees, or
keys that name their unit; named fields instead of bare rows; documented in docs/outputs.md), and
its verdict against the README's targets (a short table, ✓/✗ with the number and unit).

The conversion is done here, at the JSON boundary, so that the run code keeps its own units
(radians inside the supervisor and the controller)."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pathlib import Path
    from typing import Any

# The README's Results targets (the figures there are measured at 640x480).
REORIENT_TARGETS = {"tangent_plane_error_deg": 0.3, "control_updates": 15, "rod_angle_deg": 0.5}
ACCURACY_TARGETS = {"median_joint_error_deg": 0.1, "max_joint_error_deg": 0.5}
# Issue 10: with image noise (up to 5 grey levels) the accuracy targets are 0.15 and 0.6 deg.
ACCURACY_TARGETS_NOISY = {"median_joint_error_deg": 0.15, "max_joint_error_deg": 0.6}
EXPLORE_TARGETS = {
    "max_rim_angle_deg": 0.5,
    "max_abs_silhouette_distance_px": 1.0,
    "curvature_error_percent": 10.0,
    # issue 12: on a mesh, against the conic fitted to its own silhouette over the measured arc
    "curvature_error_percent_mesh": 20.0,
    "comparison_max_rim_angle_deg": 5.0,
}
FIG4_TARGETS = {"norm_at_initial_over_max": 1e-3}
RENDER_TARGETS = {"rms_px": 0.15, "worst_px": 0.2}

# Step 8's record (the supervisor's, in radians): the joint-4 angles it holds, and what becomes of
# them in the JSON. Its other keys (rms_px, final_rms_px, final_image_rotation_deg) already name
# their unit and pass through.
STEP8_RADIANS = {
    "q4_start": "q4_start_deg",
    "q4_lo": "q4_lo_deg",
    "q4_hi": "q4_hi_deg",
    "coarse_q4": "coarse_q4_deg",
    "q4": "q4_deg",
    "q4_restored": "q4_restored_deg",
    "minima": "minima_q4_deg",
}


def short_reason(reason: str | None, width: int = 100) -> str:
    """A failure reason as one short line (its first sentence, cut at `width` characters); the full
    text stays in the JSON's `reason`."""
    text = " ".join(str(reason or "").split())
    first = text.split(". ")[0].rstrip(".")
    return textwrap.shorten(first, width=width, placeholder=" ...") if first else ""


# ---------------------------------------------------------------------------------------------
# Verdicts
@dataclass(frozen=True)
class Check:
    """One line of a verdict: `name` measured `value` (in `unit`) against `target` (text such as
    "<= 0.3"); `passed` None marks a line shown for information, not part of the verdict."""

    name: str
    value: float | bool | str | None
    unit: str
    target: str
    passed: bool | None


def _le(name: str, value: float | None, limit: float, unit: str) -> Check:
    ok = value is not None and math.isfinite(float(value)) and float(value) <= limit
    return Check(name, value, unit, f"<= {_fmt(limit, unit)}", bool(ok))


def _gt(name: str, value: float | None, limit: float, unit: str) -> Check:
    ok = value is not None and math.isfinite(float(value)) and float(value) > limit
    return Check(name, value, unit, f"> {_fmt(limit, unit)}", bool(ok))


def verdict(checks: Iterable[Check], note: str = "") -> dict:
    """The `verdict` block of a JSON: `passed` (every counted check met) and one entry per check."""
    checks = list(checks)
    counted = [c for c in checks if c.passed is not None]
    return {
        "passed": bool(counted) and all(c.passed for c in counted),
        "checks": [
            {"name": c.name, "value": c.value, "unit": c.unit, "target": c.target, "passed": c.passed} for c in checks
        ],
        "note": note,
    }


def _fmt(value: Any, unit: str) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, str):
        return value
    v = float(value)
    if not math.isfinite(v):
        return "n/a"
    text = f"{v:.3g}" if (abs(v) < 1e-2 and v != 0) or abs(v) >= 1e4 else f"{v:.3f}".rstrip("0").rstrip(".")
    if float(value).is_integer() and unit in ("", "updates", "runs"):
        text = str(int(v))
    return f"{text}{'°' if unit == 'deg' else (' ' + unit if unit else '')}"


def verdict_table(v: dict, title: str = "verdict") -> str:
    """The printable verdict: one row per check (✓ met, ✗ missed, · for information)."""
    marks = {True: "✓", False: "✗", None: "·"}
    rows = [(c["name"], _fmt(c["value"], c["unit"]), c["target"] or "-", marks[c["passed"]]) for c in v["checks"]]
    w0 = max([len(r[0]) for r in rows] + [5])
    w1 = max([len(r[1]) for r in rows] + [8])
    lines = [f"{title}: {'all targets met' if v['passed'] else 'targets missed'}"]
    lines += [f"  {mark} {name:<{w0}}  {val:>{w1}}   target {target}" for name, val, target, mark in rows]
    if v.get("note"):
        lines += textwrap.wrap(v["note"], width=100, initial_indent="  ", subsequent_indent="  ")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# reorient: summary.json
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
    "best_servo",
    "p_object_m",
    "p_normal_sigma_deg",
    "p_normal_note",
    "light_arm_overlap",
    "history",
)


def measures_rod(r: dict) -> bool:
    """The rod is a 3-D marker in the tangent plane at the very top of the head: its angle in the
    final image measures something only when the contour point is the head top."""
    return (r.get("tangent_fit") or {}).get("mode", "head_top") == "head_top"


def _deg(x: float | None):
    if isinstance(x, dict):
        return {k: _deg(v) for k, v in x.items()}
    return None if x is None else float(np.degrees(x))


def step8_public(step8: dict | None) -> dict:
    """Step 8's record with its joint-4 angles in degrees (keys renamed *_deg)."""
    return {STEP8_RADIANS.get(k, k): (_deg(v) if k in STEP8_RADIANS else v) for k, v in (step8 or {}).items()}


def history_public(history: Sequence[Sequence[float]]) -> list[dict]:
    """The supervisor's control-update rows (t, y1, y2, q5, q6 in s and rad) as named fields in
    seconds and degrees: y is the control vector the controller drove (s or C, see `residual`)."""
    return [
        {
            "t_s": float(h[0]),
            "y1": float(h[1]),
            "y2": float(h[2]),
            "q5_deg": float(np.degrees(h[3])),
            "q6_deg": float(np.degrees(h[4])),
        }
        for h in history or []
    ]


def phases_public(phases: Sequence[dict]) -> list[dict]:
    return [{"name": p["name"], "start_s": p.get("start"), "end_s": p.get("end")} for p in phases or []]


def reorient_json(r: dict, files: dict[str, str] | None = None) -> dict:
    """summary.json: a run_reorientation result in degrees and seconds with named fields (see
    docs/outputs.md), `files` (e.g. {"report": "report.png"}) listing the files written beside it."""
    out = {k: r.get(k) for k in SUMMARY_KEYS}
    out["tangent_fit"] = step3_uncertainty(r.get("tangent_fit"), REORIENT_TARGETS["tangent_plane_error_deg"])
    out["reason_short"] = short_reason(r.get("reason"))
    out["phases"] = phases_public(r.get("phases"))
    out["history"] = history_public(r.get("history"))
    out["step8"] = step8_public(r.get("step8"))
    if not measures_rod(r):
        out["rod_angle_deg"] = None
    out.update(files or {})
    return out


# Step 3's sigma is conservative: over the family's and the meshes' contours its error is 0.57-0.66
# of it in RMS (97-98 % within two sigmas, benchmarks/bench_step3.py --along), so the mean error a
# sigma predicts is sqrt(2 / pi) x 0.6, about half of it.
STEP3_ERROR_PER_SIGMA = 0.5


def step3_uncertainty(tangent_fit: dict | None, target_deg: float) -> dict | None:
    """Step 3's record (`tangent_fit`) with `tangent_uncertain`: the error its own sigma on the
    tangent predicts (`tangent_sigma_deg` x `STEP3_ERROR_PER_SIGMA`) exceeds `target_deg`, the
    tangent-plane error the run is judged by. Steps 4-7 turn the measured tangent's plane onto a
    row, so the final T_p(S) inherits Step 3's error one to one, and the run cannot be expected to
    meet its target, whatever else goes right (the bunny's chest: sigma 2.3 deg, the conic over a
    contour bending into the foot). The run carries on, and `warning` says so: the sigma is an
    estimate, and a refusal would also stop the runs it overstates (the bunny's back under 5 grey
    levels of noise before issue 10's fix: sigma 5.7 deg, Step 3 0.15 deg off on a clean frame)."""
    if not tangent_fit:
        return tangent_fit
    fit = dict(tangent_fit)
    sigma = fit.get("tangent_sigma_deg")
    uncertain = sigma is not None and math.isfinite(float(sigma)) and STEP3_ERROR_PER_SIGMA * float(sigma) > target_deg
    fit["tangent_uncertain"] = bool(uncertain)
    if uncertain:
        p = fit.get("point_px") or [math.nan, math.nan]
        line = (
            f"Step 3 cannot tell the contour tangent at ({p[0]:.1f}, {p[1]:.1f}) to the run's target: its own "
            f"uncertainty is {float(sigma):.2f} deg (an error of about {STEP3_ERROR_PER_SIGMA * float(sigma):.2f} deg, "
            f"target {target_deg:g} deg on the tangent plane), and the "
            "re-orientation that follows is no better than that (the run carried on): choose p where the contour is "
            "smooth and evenly curved over Step 3's arc (contour_point), or lower the image noise"
        )
        fit["warning"] = "; ".join(filter(None, [fit.get("warning") or "", line]))
    return fit


def reorient_verdict(summary: dict) -> dict:
    tpe = _le(
        "tangent-plane error (ground truth)",
        summary.get("tangent_plane_error_deg"),
        REORIENT_TARGETS["tangent_plane_error_deg"],
        "deg",
    )
    if summary.get("p_normal_note"):  # a mesh with no tangent plane at p: nothing to judge the run by
        tpe = Check(tpe.name, tpe.value, tpe.unit, "undefined on this mesh (p_normal_note): not counted", None)
    checks = [
        Check("converged", bool(summary.get("converged")), "", "yes", bool(summary.get("converged"))),
        tpe,
        _le("control updates", summary.get("control_updates"), REORIENT_TARGETS["control_updates"], "updates"),
    ]
    sigma = (summary.get("tangent_fit") or {}).get("tangent_sigma_deg")
    if sigma is not None:
        checks.append(
            Check(
                "Step 3's tangent sigma (its own)",
                sigma,
                "deg",
                f"<= {REORIENT_TARGETS['tangent_plane_error_deg'] / STEP3_ERROR_PER_SIGMA:g}° "
                "(Step 3's estimate: not counted)",
                None,
            )
        )
    if summary.get("rod_angle_deg") is not None:
        rod = summary["rod_angle_deg"]
        checks.append(
            Check(
                "rod angle (3-D marker at the head top)",
                rod,
                "deg",
                f"<= {REORIENT_TARGETS['rod_angle_deg']:g}° (a marker: not counted)",
                None,
            )
        )
    notes = [] if summary.get("converged") else [f"reason: {short_reason(summary.get('reason'))}"]
    if (summary.get("tangent_fit") or {}).get("tangent_uncertain"):
        notes.append(
            "Step 3's own uncertainty on the contour tangent exceeds the tangent-plane target, so meeting it is "
            "not to be expected (tangent_fit.warning)"
        )
    if summary.get("light_arm_overlap"):
        notes.append(light_arm_note(summary["light_arm_overlap"]))
    return verdict(checks, note="; ".join(notes))


def light_arm_note(overlap: dict) -> str:
    """A sentence on `light_arm_overlap` (evaluation.reorientation): the arm passed through a light."""
    lights, parts = ", ".join(str(i) for i in overlap["lights"]), " and ".join(overlap["parts"])
    return (
        f"the arm's {parts} passed through light {lights} (up to {overlap['max_depth_mm']:.1f} mm, "
        f"t = {overlap['from_s']:.2f}-{overlap['to_s']:.2f} s): a real arm would collide with it there; move the "
        "light farther from the wrist (light_arm_overlap)"
    )


def reorient_table(summary: dict, out: str | Path) -> str:
    """What `tanview reorient` prints: the run in a few lines, then its verdict."""
    phases = " -> ".join(f"{p['name']}@{p['start_s']:.1f}s" for p in summary["phases"])
    fj = summary.get("final_joints_deg") or [math.nan] * 6
    fc = summary.get("final_C") or [math.nan, math.nan]
    rows = [
        f"converged               {summary['converged']}"
        + ("" if summary["converged"] else f"  ({summary['reason_short']})"),
        f"phases                  {phases}",
        f"control updates         {summary['control_updates']}",
    ]
    if summary["converged"] and summary.get("reason"):
        # A converged run has a reason only when the view it ends at leaves C off the servo's
        # tolerance after Step 8 (a later round abandoned, or the rounds spent): say so by the flag.
        rows.append(f"note                    {summary['reason']}")
    rows += [
        f"residual                {summary['residual']}",
        "final joints 4-6 (deg)  " + "  ".join(f"{q:8.3f}" for q in fj[3:]),
        f"final C1, C2            {fc[0]:.3e}  {fc[1]:.3e}",
        f"tangent-plane error     {summary['tangent_plane_error_deg']:.3f} deg (ground truth, evaluation only)",
    ]
    if summary.get("p_normal_note"):
        rows.append(f"                        {summary['p_normal_note']}")
    elif (summary.get("p_normal_sigma_deg") or 0.0) > 0.0:
        rows[-1] += f", the mesh fixes the normal at p to {summary['p_normal_sigma_deg']:.2f} deg"
    if summary.get("rod_angle_deg") is not None:
        rows.append(
            f"rod angle               {summary['rod_angle_deg']:.3f} deg "
            "(3-D marker at the head top, from the final image)"
        )
    rows += [
        f"sim / wall time         {summary['sim_time_s']:.1f} s / {summary['wall_time_s']:.1f} s",
        f"outputs                 {out}",
        verdict_table(summary["verdict"]),
    ]
    return "\n".join(rows)


# ---------------------------------------------------------------------------------------------
# render: render.json
def render_json(report: dict, model_index: Sequence[int]) -> dict:
    """render.json: the `render` table as named fields, one entry per tracked light."""
    uv, valid, err = np.asarray(report["uv"]), np.asarray(report["valid"]), np.asarray(report["error_px"])
    visible = np.asarray(report["visible"], bool)
    lights = [
        {
            "light": i,
            "model_light": int(model_index[i]),
            "u_px": float(uv[i, 0]),
            "v_px": float(uv[i, 1]),
            "valid": bool(valid[i]),
            "visible": bool(visible[i]),
            "error_px": float(err[i]) if valid[i] else None,
        }
        for i in range(len(uv))
    ]
    return {
        "lights": lights,
        "lights_tracked": int(valid.sum()),
        "lights_visible": int(visible.sum()),
        "visible_lights_tracked": int((valid & visible).sum()),
        "n_lights": len(uv),
        "rms_error_px": report["rms_px"],
        "worst_error_px": float(np.nanmax(err)) if valid.any() else None,
        "image": "render.png",
    }


def render_verdict(data: dict) -> dict:
    """Every light a camera could see whole at this pose tracked (a light hidden by the object or
    the arm, or outside the image, is no miss: tracking starts with any four, issue 10), and the
    tracked ones near their true projections: RMS, and the worst one within issue 10's 0.2 px."""
    v, k = data["lights_visible"], data["visible_lights_tracked"]
    return verdict(
        [
            Check("visible lights tracked", f"{k}/{v}", "", f"{v}/{v}", k == v),
            _le("RMS tracking error vs true projection", data["rms_error_px"], RENDER_TARGETS["rms_px"], "px"),
            _le("worst tracked light vs true projection", data["worst_error_px"], RENDER_TARGETS["worst_px"], "px"),
        ],
        note="target measured at 640x480",
    )


# ---------------------------------------------------------------------------------------------
# accuracy: accuracy.json
def accuracy_json(res: dict) -> dict:
    """accuracy.json: run_accuracy's result with each run's joint path as named fields."""
    out = {k: v for k, v in res.items() if not str(k).startswith("_")}
    runs = []
    for rec in res.get("runs", []):
        rec = dict(rec)
        rec["reason_short"] = short_reason(rec.get("reason"))
        rec["path_deg"] = [{"q5_deg": float(p[0]), "q6_deg": float(p[1])} for p in rec.get("path_deg", [])]
        runs.append(rec)
    out["runs"] = runs
    return out


def accuracy_verdict(res: dict, image_noise_std: float = 0.0) -> dict:
    """The accuracy targets: the noise-free ones, or issue 10's with image noise."""
    s = res["summary"]
    n = s["runs"]
    conv = round(s["converged_fraction"] * n)
    targets = ACCURACY_TARGETS_NOISY if image_noise_std > 0 else ACCURACY_TARGETS
    note = "targets for the rendered camera and the signed residual"
    if image_noise_std > 0:
        note += f", with image noise ({image_noise_std:g} grey levels)"
    return verdict(
        [
            _le(
                "median joint error (joints 4-6)", s["median_joint_error_deg"], targets["median_joint_error_deg"], "deg"
            ),
            _le("max joint error (joints 4-6)", s["max_joint_error_deg"], targets["max_joint_error_deg"], "deg"),
            Check("converged", f"{conv}/{n}", "runs", f"{n}/{n}", conv == n),
        ],
        note=note,
    )


# ---------------------------------------------------------------------------------------------
# fig4: fig4.json
def fig4_verdict(key: dict) -> dict:
    checks = [
        _le(
            "|C| at the initial pose / grid max",
            key.get("norm_at_initial_over_max"),
            FIG4_TARGETS["norm_at_initial_over_max"],
            "",
        ),
        Check(
            "grid minimum at the initial pose",
            bool(np.allclose(key.get("min_at_joints_deg", [np.nan]), key.get("initial_joints_deg", [0.0]))),
            "",
            "yes",
            None,
        ),
    ]
    run = key.get("strategy_run") or {}
    if run:
        ok = bool(run.get("converged"))
        checks.append(Check("strategy run converged", ok, "", "yes", ok))
    return verdict(checks)


# ---------------------------------------------------------------------------------------------
# explore: explore.json
def explore_json(data: dict) -> dict:
    """explore.json: explore's result with its times named in seconds (`t` -> `t_s`, phases'
    `start_s`/`end_s`), Step 8's joint-4 angles in degrees, and Step 3's record (`contour_point`)
    with `tangent_uncertain` (`step3_uncertainty`, judged by reorient's target: the tangential
    motion turns about the T_p(S) the re-orientation measured, so it inherits Step 3's error)."""
    out = dict(data)
    if data.get("contour_point"):
        out["contour_point"] = step3_uncertainty(data["contour_point"], REORIENT_TARGETS["tangent_plane_error_deg"])
    out["phases"] = phases_public(data.get("phases"))
    if "step8" in data:
        out["step8"] = step8_public(data.get("step8"))
    out["samples"] = [_renamed(r, {"t": "t_s"}) for r in data.get("samples") or []]
    if isinstance(data.get("affine_p"), dict) and "views" in data["affine_p"]:
        out["affine_p"] = dict(data["affine_p"], views=[_renamed(v, {"t": "t_s"}) for v in data["affine_p"]["views"]])
    out["reason_short"] = short_reason(data.get("reason"))
    return out


def _renamed(row: dict, names: dict[str, str]) -> dict:
    return {names.get(k, k): v for k, v in row.items()}


def explore_verdict(data: dict, comparison_deg: float) -> dict:
    """Rim stationarity, silhouette distance and curvature (percent) against the README's targets
    (the curvature's: 10 % on ellipsoids, issue 12's 20 % on a mesh object, where the prediction
    is a fit to the mesh's silhouette); the comparison only when it ran (`comparison_deg` > 0)."""
    if not data.get("converged"):
        return verdict(
            [Check("re-orientation converged", False, "", "yes", False)],
            note=f"reason: {short_reason(data.get('reason'))}",
        )
    summ = data.get("summary", {})
    ce = summ.get("curvature_error") or {}
    pct = None if ce.get("max_abs_rel") is None else 100.0 * ce["max_abs_rel"]
    med = None if ce.get("median_abs_rel") is None else 100.0 * ce["median_abs_rel"]
    mesh = (data.get("p_object") or {}).get("part") == "mesh"
    curvature_key = "curvature_error_percent_mesh" if mesh else "curvature_error_percent"
    checks = [
        _le(
            "rim angle, tangential motion (max, ground truth)",
            summ.get("max_rim_angle_deg"),
            EXPLORE_TARGETS["max_rim_angle_deg"],
            "deg",
        ),
        _le(
            "p's projection to the silhouette (max)",
            summ.get("max_abs_silhouette_distance_px"),
            EXPLORE_TARGETS["max_abs_silhouette_distance_px"],
            "px",
        ),
        _le("curvature error vs prediction (max)", pct, EXPLORE_TARGETS[curvature_key], "%"),
        Check("curvature error vs prediction (median)", med, "%", "", None),
    ]
    if comparison_deg > 0:
        checks.append(
            _gt(
                "rim angle, comparison on joint 5 (max)",
                summ.get("comparison_max_rim_angle_deg"),
                EXPLORE_TARGETS["comparison_max_rim_angle_deg"],
                "deg",
            )
        )
    reo = (data.get("reorientation") or {}).get("tangent_plane_error_deg")
    if reo is not None:
        # For information: how far the T_p(S) that the tangential motion moves on is from the true one.
        limit = REORIENT_TARGETS["tangent_plane_error_deg"]
        target = f"<= {_fmt(limit, 'deg')} (reorient's)"
        checks.append(Check("re-orientation tangent-plane error (ground truth)", reo, "deg", target, None))
    notes = ["targets measured at 640x480, turntable ±60°", *explore_why_na(data)]
    if (data.get("contour_point") or {}).get("tangent_uncertain"):
        notes.append(
            "Step 3's own uncertainty on the contour tangent exceeds the tangent-plane target: the turntable turns "
            "about a T_p(S) no better than it (contour_point.warning)"
        )
    return verdict(checks, note="; ".join(notes))


def explore_why_na(data: dict) -> list[str]:
    """Why explore's image measures are n/a, in the user's terms: p's affine coordinates were not
    found (`affine_p.error`), or every tangential sample was excluded (by which rules). A run of
    `--tangent-angle -60 --range 30` printed four n/a rows and nothing else."""
    why = []
    err = (data.get("affine_p") or {}).get("error") if isinstance(data.get("affine_p"), dict) else None
    if err:
        why.append(f"p's image measures n/a: {short_reason(err, 160)}")
    ce = (data.get("summary") or {}).get("curvature_error") or {}
    if ce.get("samples_used") == 0 and ce.get("excluded_by_reason"):
        reasons = ", ".join(f"{n} {r}" for r, n in ce["excluded_by_reason"].items())
        why.append(f"no tangential sample analysed ({reasons})")
    return why


# ---------------------------------------------------------------------------------------------
def key_paths(obj: Any, prefix: str = "") -> set[str]:
    """Every key of a JSON document as a dotted path, list items as `[]` (e.g. `history[].t_s`);
    the keys of a mapping whose keys are data (run indices, names of reasons) are `*`."""
    paths = set()
    if isinstance(obj, dict):
        for k, v in obj.items():
            name = "*" if (str(k).lstrip("-").isdigit() or " " in str(k)) else str(k)
            p = f"{prefix}.{name}" if prefix else name
            paths.add(p)
            paths |= key_paths(v, p)
    elif isinstance(obj, list):
        for v in obj:
            paths |= key_paths(v, prefix + "[]")
    return paths


__all__ = [
    "Check",
    "verdict",
    "verdict_table",
    "short_reason",
    "reorient_json",
    "reorient_verdict",
    "reorient_table",
    "render_json",
    "render_verdict",
    "accuracy_json",
    "accuracy_verdict",
    "fig4_verdict",
    "explore_json",
    "explore_verdict",
    "key_paths",
    "history_public",
    "step8_public",
]
