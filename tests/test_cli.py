"""The `tanview` command line: bad input exits 2 with one line on stderr (in-process and as a real
process), `tanview render` writes a loadable image and prints the per-light error table, and an
--out that is a regular file is refused without touching it."""

import io
import re
import subprocess
import sys

import cv2
import pytest

from tanview_drake.cli import main as cli

LOW_RES = "camera: {width: 160, height: 120}\n"

BAD_SCENARIOS = {
    "unknown_key": "bogus_key: 1\n",
    "wrong_type": "camera: {width: 1.5}\n",
    "width_zero": "camera: {width: 0, height: 120}\n",
    "three_lights": "end_effector: {lights: [[0.1, 0, 0.1], [-0.1, 0, 0.1], [0, 0.1, 0.2]]}\n",
    "joint_outside_limits": "nominal_joints_deg: [0, 90, 180, 0, 90, 0]\n",
}
KEYWORD = {
    "unknown_key": "bogus_key",
    "wrong_type": "width",
    "width_zero": "resolution",
    "three_lights": "lights",
    "joint_outside_limits": "joint 3",
}

ROW = re.compile(r"^\s*(\d+)\s+(\d+)\s+(-?\d+\.\d+)\s+(-?\d+\.\d+)\s+(\d+\.\d+|invalid)\s*$")


def _assert_one_error_line(stderr, keyword=None):
    assert "Traceback" not in stderr
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("tanview: error:"), stderr
    if keyword:
        assert keyword in lines[0], stderr


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("case", sorted(BAD_SCENARIOS))
def test_bad_scenario_in_process(tmp_path, capsys, case):
    path = _write(tmp_path, f"{case}.yaml", BAD_SCENARIOS[case])
    out = tmp_path / "out"
    rc = cli.main(["render", "--scenario", str(path), "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 2
    _assert_one_error_line(cap.err, KEYWORD[case])
    assert cap.out == ""
    assert not out.exists(), "bad input must not create the output directory"


@pytest.mark.parametrize("case", sorted(BAD_SCENARIOS))
def test_bad_scenario_subprocess(tmp_path, case):
    path = _write(tmp_path, f"{case}.yaml", BAD_SCENARIOS[case])
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "tanview_drake.cli.main", "render", "--scenario", str(path), "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    _assert_one_error_line(proc.stderr, KEYWORD[case])
    assert not out.exists()


def test_missing_scenario_file(tmp_path, capsys):
    rc = cli.main(["render", "--scenario", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "out")])
    assert rc == 2
    _assert_one_error_line(capsys.readouterr().err, "not found")


def test_usage_errors_exit_2(capsys):
    assert cli.main(["render", "--no-such-option"]) == 2
    _assert_one_error_line(capsys.readouterr().err, "--no-such-option")
    assert cli.main(["no-such-command"]) == 2
    _assert_one_error_line(capsys.readouterr().err)


def test_render_writes_image_and_table(tmp_path, capsys):
    scenario = _write(tmp_path, "lowres.yaml", LOW_RES)
    out = tmp_path / "out"
    rc = cli.main(["render", "--scenario", str(scenario), "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    png = out / "render.png"
    assert png.is_file() and png.stat().st_size > 0
    img = cv2.imread(str(png))
    assert img is not None and img.shape == (120, 160, 3)
    assert img.max() == 255  # the lights are there
    assert sorted(p.name for p in out.iterdir()) == ["render.json", "render.png", "scenario.yaml"], (
        "no temporary files left behind"
    )

    lines = cap.out.splitlines()
    assert lines[0].split() == ["light", "model#", "u", "(px)", "v", "(px)", "error", "(px)"]
    rows = [ROW.match(line) for line in lines[1:6]]
    assert all(rows), cap.out
    assert [int(r.group(1)) for r in rows] == list(range(5))
    assert sorted(int(r.group(2)) for r in rows) == list(range(5))
    errors = [float(r.group(5)) for r in rows]  # all five valid: no "invalid"
    assert max(errors) < 0.5, cap.out
    assert re.search(r"RMS tracking error \d+\.\d+ px over 5/5 lights", lines[6]), cap.out
    assert str(png) in lines[6]


def test_render_refuses_a_regular_file_as_out(tmp_path, capsys):
    scenario = _write(tmp_path, "lowres.yaml", LOW_RES)
    target = tmp_path / "results"
    original = b"precious earlier results\n"
    target.write_bytes(original)
    before = sorted(p.name for p in tmp_path.iterdir())
    rc = cli.main(["render", "--scenario", str(scenario), "--out", str(target)])
    cap = capsys.readouterr()
    assert rc == 2
    _assert_one_error_line(cap.err, "not a directory")
    assert target.read_bytes() == original
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "nothing half-written"


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_draws_on_a_terminal_only(monkeypatch):
    from tanview_drake.cli import commands

    for stream, drawn in ((io.StringIO(), False), (_Terminal(), True)):
        monkeypatch.setattr(sys, "stderr", stream)
        with commands.progress_bar(4, "runs") as update:
            for k in range(1, 5):
                update(k, f"run {k}")
        text = stream.getvalue()
        assert bool(text) == drawn, text
        if drawn:
            assert "runs" in text and "100.0%" in text and "run 4" in text


def test_help_lists_every_command(capsys):
    assert cli.main([]) == 2
    out = capsys.readouterr().out
    for name in ("render", "reorient", "fig4", "accuracy", "explore"):
        assert name in out


def _subparsers():
    import argparse

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_help_of_every_command_explains_every_option(capsys):
    """Every option of every command has a help text, shown by `tanview CMD --help`; one with a
    default states it."""
    import argparse

    for name, p in _subparsers().items():
        with pytest.raises(SystemExit) as info:
            cli.main([name, "--help"])
        assert info.value.code == 0
        text = " ".join(capsys.readouterr().out.split())
        for action in p._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            assert action.help and action.help != argparse.SUPPRESS, f"{name} {action.option_strings}: no help"
            assert " ".join(action.help.split()) in text, f"{name} {action.option_strings}: help not shown"
            if action.default not in (None, False) and action.option_strings:
                assert "default" in action.help, f"{name} {action.option_strings}: default not stated"


def test_run_commands_say_what_force_clears(capsys):
    from tanview_drake.experiments import outputs

    for name in ("render", "reorient", "fig4", "accuracy", "explore"):
        with pytest.raises(SystemExit):
            cli.main([name, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "--force" in text and "refused" in text and "nothing else" in text
        assert all(f in text for f in outputs.RUN_FILES)


def test_accuracy_draws_from_the_papers_whole_box_by_default():
    """Issue 14 fault 3: with occlusion handled, `tanview accuracy` draws its starts from the
    paper's whole +-45 deg box (refusing only poses beyond the joint limits); 'visible' is asked for."""
    from tanview_drake.cli.main import build_parser

    assert build_parser().parse_args(["accuracy"]).box == "full"
    assert build_parser().parse_args(["accuracy", "--box", "visible"]).box == "visible"


def test_step3_warnings_reach_the_terminal(capsys):
    """Step 3's warnings were only in summary.json's tangent_fit.warning: each is now a line on
    stderr after the table (a researcher reads the terminal first)."""
    from tanview_drake.cli import commands

    commands.print_step3_warnings({"warning": "Step 3: one; Step 3: two"})
    commands.print_step3_warnings({"warning": ""})
    commands.print_step3_warnings(None)
    assert capsys.readouterr().err.splitlines() == ["tanview: warning: Step 3: one", "tanview: warning: Step 3: two"]
