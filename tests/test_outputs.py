"""What the commands leave in --out (issue 13): the resolved scenario and a provenance block beside
every result, one run per directory (refused without --force, which clears only this package's
files), a verdict in every JSON, every key documented in docs/outputs.md, and a reorient run
reproduced from its own scenario.yaml."""

import json
import logging
import re
from pathlib import Path

import pytest

from tanview_drake.cli import main as cli
from tanview_drake.experiments import outputs, public
from tanview_drake.sim.scenario import load_scenario

DOC = Path(__file__).resolve().parents[1] / "docs" / "outputs.md"
TINY = "camera: {width: 160, height: 120}\n"
LOW = "camera: {width: 320, height: 240}\n"
COMMON = "Every JSON: provenance and verdict"


def documented() -> dict[str, set[str]]:
    """The keys docs/outputs.md documents, by section: the backticked names in the first column
    of each table row."""
    sections: dict[str, set[str]] = {}
    current = None
    for line in DOC.read_text().splitlines():
        if line.startswith("## "):
            current = line[3:].strip()
            sections[current] = set()
        elif current and line.startswith("| `"):
            first = re.split(r"(?<!\\)\|", line)[1]
            sections[current] |= set(re.findall(r"`([^`]+)`", first))
    return sections


def undocumented(path: Path) -> set[str]:
    docs = documented()
    written = public.key_paths(json.loads(path.read_text()))
    return written - docs.get(path.name, set()) - docs[COMMON]


def _one_error_line(err: str, *words: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("tanview: error:"), err
    for w in words:
        assert w in lines[0], err


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY)
    return path


def test_docs_have_a_section_per_json():
    docs = documented()
    for name in (COMMON, "render.json", "summary.json", "accuracy.json", "fig4.json", "explore.json"):
        assert len(docs.get(name, ())) >= 10, name
    assert {"provenance.command_line", "provenance.versions.drake", "verdict.checks[].passed"} <= docs[COMMON]


def test_render_writes_scenario_provenance_and_verdict(tmp_path, tiny, capsys):
    out = tmp_path / "out"
    argv = ["render", "--scenario", str(tiny), "--out", str(out)]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    data = json.loads((out / "render.json").read_text())
    # The resolved scenario loads back to the scenario of the run.
    assert load_scenario(out / "scenario.yaml") == load_scenario(tiny)
    prov = data["provenance"]
    assert prov["argv"] == argv and prov["command_line"].startswith("tanview render --scenario")
    assert prov["versions"]["drake"] and prov["versions"]["python"] and prov["versions"]["numpy"]
    assert prov["seed"] == load_scenario(tiny).seed and re.match(r"\d{4}-\d\d-\d\dT", prov["started_utc"])
    # The verdict is in the JSON and on the terminal, number and target on each line.
    names = [c["name"] for c in data["verdict"]["checks"]]
    assert "visible lights tracked" in names and "worst tracked light vs true projection" in names
    assert data["verdict"]["passed"] == all(c["passed"] for c in data["verdict"]["checks"])
    assert "verdict:" in printed and "target <= 0.15 px" in printed
    assert [lt["model_light"] for lt in sorted(data["lights"], key=lambda x: x["model_light"])] == list(range(5))
    assert undocumented(out / "render.json") == set()


def test_a_directory_with_another_runs_files_is_refused_without_force(tmp_path, tiny, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"from": "an earlier reorient"}')
    (out / "replay.html").write_text("<html>earlier</html>")
    (out / "notes.txt").write_text("mine")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert cli.main(["render", "--scenario", str(tiny), "--out", str(out)]) == 2
    cap = capsys.readouterr()
    _one_error_line(cap.err, "another run's files", "summary.json", "--force")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before

    assert cli.main(["render", "--scenario", str(tiny), "--out", str(out), "--force"]) == 0
    left = sorted(p.name for p in out.iterdir())
    assert left == ["notes.txt", "render.json", "render.png", "scenario.yaml"], "stale files cleared, others kept"
    assert (out / "notes.txt").read_text() == "mine"


def test_a_directory_of_foreign_files_is_used_as_it_is(tmp_path, tiny):
    out = tmp_path / "out"
    out.mkdir()
    (out / "README").write_text("not a run")
    assert cli.main(["render", "--scenario", str(tiny), "--out", str(out)]) == 0
    assert (out / "README").read_text() == "not a run" and (out / "render.json").is_file()


def test_force_clears_only_the_packages_files(tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    ours = ["summary.json", "fig4_run.npz", "fig4_ab.png", ".accuracy.json.x1y2"]
    theirs = ["summary.json.bak", "my_fig4.png", "data.npz", "sub"]
    for name in ours + theirs[:3]:
        (d / name).write_text("x")
    (d / "sub").mkdir()
    (d / "sub" / "summary.json").write_text("x")
    assert sorted(p.name for p in outputs.run_files(d)) == sorted(ours)
    outputs.prepare_run_dir(d, force=True)
    assert sorted(p.name for p in d.iterdir()) == sorted(theirs)
    assert (d / "sub" / "summary.json").exists()


def test_verdict_table_marks_and_units():
    v = public.verdict(
        [
            public._le("tangent-plane error", 0.42, 0.3, "deg"),
            public._le("control updates", 12, 15, "updates"),
            public.Check("rod angle", 0.5, "deg", "<= 0.5°", None),
        ]
    )
    assert v["passed"] is False
    lines = public.verdict_table(v).splitlines()
    assert lines[0] == "verdict: targets missed"
    assert "✗" in lines[1] and "0.42°" in lines[1] and "<= 0.3°" in lines[1]
    assert "✓" in lines[2] and "12 updates" in lines[2]
    assert "·" in lines[3]
    assert public.verdict([public._le("x", float("nan"), 1.0, "px")])["passed"] is False


def test_short_reason_is_one_line_of_the_first_sentence():
    long = (
        "sweep is not rank 3: sigma4/sigma3 = 0.2 > 0.05. Possible causes: a light hidden by the arm, "
        "two lights merged, " + "the sweep too short, " * 20
    )
    short = public.short_reason(long)
    assert short == "sweep is not rank 3: sigma4/sigma3 = 0.2 > 0.05"
    assert len(public.short_reason("x" * 50 + " word" * 60)) <= 100
    assert "\n" not in public.short_reason("a\nb")


def test_report_title_wraps_and_shows_the_rod_only_at_the_head_top():
    from tanview_drake.viz import plots

    failed = {
        "converged": False,
        "reason": "sweep is not rank 3 " + "because of something long " * 12 + ". More.",
        "tangent_plane_error_deg": 3.0,
        "rod_angle_deg": 21.6,
        "control_updates": 4,
        "sim_time_s": 9.0,
        "tangent_fit": {"mode": "image_point"},
    }
    title = plots.report_title(failed)
    assert all(len(line) <= 110 for line in title.splitlines()) and len(title.splitlines()) >= 3
    assert "rod" not in title and "More" not in title
    ok = dict(failed, converged=True, tangent_fit={"mode": "head_top"})
    assert "rod marker angle 21.60 deg" in plots.report_title(ok)


def test_history_and_step8_in_degrees_with_named_fields():
    import numpy as np

    rows = public.history_public([(4.0, 0.5, -0.1, np.deg2rad(77.0), np.deg2rad(-2.0))])
    assert rows == [{"t_s": 4.0, "y1": 0.5, "y2": -0.1, "q5_deg": pytest.approx(77.0), "q6_deg": pytest.approx(-2.0)}]
    s8 = public.step8_public(
        {"q4": np.deg2rad(-8.8), "minima": {"up": np.deg2rad(1.0)}, "rms_px": 0.2, "final_image_rotation_deg": 3.0}
    )
    assert s8 == {
        "q4_deg": pytest.approx(-8.8),
        "minima_q4_deg": {"up": pytest.approx(1.0)},
        "rms_px": 0.2,
        "final_image_rotation_deg": 3.0,
    }


@pytest.mark.slow
def test_reorient_is_reproduced_from_its_scenario_yaml(tmp_path, caplog):
    """A run, then `tanview reorient --scenario A/scenario.yaml`: the same summary figures. The
    replay's Meshcat (nobody watches it) prints no "Meshcat listening" line."""
    scen = tmp_path / "low.yaml"
    scen.write_text(LOW + "image_noise_std: 2.0\n")
    a, b = tmp_path / "a", tmp_path / "b"
    with caplog.at_level(logging.INFO, logger="drake"):
        assert (
            cli.main(["reorient", "--scenario", str(scen), "--seed", "7", "--residual", "signed", "--out", str(a)]) == 0
        )
    assert not [r for r in caplog.records if "Meshcat listening" in r.getMessage()]
    assert (a / "replay.html").is_file()
    assert cli.main(["reorient", "--scenario", str(a / "scenario.yaml"), "--no-replay", "--out", str(b)]) == 0
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert sa["provenance"]["seed"] == sb["provenance"]["seed"] == 7
    for volatile in ("wall_time_s", "provenance", "replay"):
        sa.pop(volatile, None)
        sb.pop(volatile, None)
    assert sa == sb
    # the public form: named rows, degrees, a verdict; and every key documented
    assert set(sa["history"][0]) == {"t_s", "y1", "y2", "q5_deg", "q6_deg"}
    assert sa["step8"]["q4_deg"] == pytest.approx(sa["final_joints_deg"][3], abs=1.0)  # degrees, not radians
    assert [c["name"] for c in sa["verdict"]["checks"]][:3] == [
        "converged",
        "tangent-plane error (ground truth)",
        "control updates",
    ]
    assert undocumented(a / "summary.json") == set()


@pytest.mark.slow
def test_explore_without_comparison(tmp_path, capsys):
    scen = tmp_path / "low.yaml"
    scen.write_text(LOW)
    out = tmp_path / "out"
    rc = cli.main(
        [
            "explore",
            "--scenario",
            str(scen),
            "--range",
            "15",
            "--comparison",
            "0",
            "--sample-every",
            "8",
            "--no-replay",
            "--out",
            str(out),
        ]
    )
    printed = capsys.readouterr().out
    assert rc == 0, printed
    data = json.loads((out / "explore.json").read_text())
    names = [c["name"] for c in data["verdict"]["checks"]]
    assert names and not any("comparison" in n for n in names)
    assert "curvature error vs prediction (max)" in printed and "%" in printed
    assert (out / "explore.png").stat().st_size > 10_000
    assert all("t_s" in r for r in data["samples"])
    assert undocumented(out / "explore.json") == set()


def test_accuracy_verdict_takes_issue_10s_targets_with_image_noise():
    res = {
        "summary": {"runs": 2, "converged_fraction": 1.0, "median_joint_error_deg": 0.12, "max_joint_error_deg": 0.55}
    }
    clean, noisy = public.accuracy_verdict(res), public.accuracy_verdict(res, image_noise_std=5.0)
    assert [c["passed"] for c in clean["checks"]] == [False, False, True]
    assert [c["passed"] for c in noisy["checks"]] == [True, True, True]
    assert "5 grey levels" in noisy["note"]


def test_reorient_table_says_why_a_converged_run_is_off_its_tolerance():
    summary = {
        "converged": True,
        "reason_short": "",
        "phases": [{"name": "done", "start_s": 0.0, "end_s": 0.0}],
        "control_updates": 53,
        "residual": "signed",
        "final_joints_deg": [0.0] * 6,
        "final_C": [1e-3, 7e-3],
        "tangent_plane_error_deg": 1.44,
        "sim_time_s": 65.5,
        "wall_time_s": 1.0,
        "verdict": public.verdict([public._le("tangent-plane error", 1.44, 0.3, "deg")]),
        "reason": "round 2 of Steps 4-8 abandoned (not converged); back at round 1's view",
    }
    table = public.reorient_table(summary, "out")
    assert "note                    round 2 of Steps 4-8 abandoned" in table
    summary["reason"] = ""
    assert "abandoned" not in public.reorient_table(summary, "out")
