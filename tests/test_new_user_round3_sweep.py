"""A new user's sweeps, round 3 (issue 11's CLI driven as a researcher would): what each showed
before it was fixed, as a test that fails if it comes back. Stand-in trials (module level, so the
spawned workers can unpickle them); nothing here simulates."""

import json
import shutil
from pathlib import Path

import pytest

from tanview_drake.cli import main as cli
from tanview_drake.experiments import sweep
from tests.cli_checks import one_line

BASE = """\
experiment: {camera_mode: projected}
runs_per_cell: 2
seed: 5
"""


def _one_error(err: str, *words: str) -> str:
    return one_line(err, "error", *words)


def _spec(tmp_path: Path, grids: str, name: str = "spec.yaml", head: str = BASE) -> Path:
    path = tmp_path / name
    path.write_text(head + "grids:\n" + grids)
    return path


def _fake_result(trial) -> dict:
    if trial.scenario.camera.width < 2:
        raise AssertionError("a cell that cannot run was run")
    return {"joint_error_deg": 0.01, "tangent_plane_error_deg": 0.02, "control_updates": 3, "converged": True}


# ---------------------------------------------------------------------------------------------
# Axis fields and ranges


@pytest.mark.parametrize(
    "field,words",
    [
        ("camera.distnace_m", ["camera has no key 'distnace_m'", "did you mean 'camera.distance_m'"]),
        ("end_effector.objct.scale", ["end_effector has no key 'objct'", "'end_effector.object'"]),
        ("noise_pxx", ["'noise_pxx'", "did you mean 'noise_px'"]),
        ("camera.width.px", ["camera.width is a value"]),
    ],
)
def test_a_typo_in_a_nested_axis_field_names_the_part_and_the_near_key(tmp_path, capsys, field, words):
    """Before: "axis field 'camera.distnace_m' is neither a scenario field nor one of residual,
    camera_mode, ...", which did not say which part was wrong."""
    spec = _spec(tmp_path, f"  - axes: [{{field: {field}, values: [2.0]}}]\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out)]) == 2
    _one_error(capsys.readouterr().err, *words)
    assert not out.exists()


def test_a_range_by_step_includes_its_stop():
    axis = sweep.Axis(field="noise_px", range=sweep.ValueRange(start=0.0, stop=0.3, step=0.1))
    assert sweep.axis_values(axis) == [0.0, 0.1, 0.2, 0.3]
    down = sweep.Axis(field="noise_px", range=sweep.ValueRange(start=0.3, stop=0.0, step=-0.15))
    assert sweep.axis_values(down) == [0.3, 0.15, 0.0]
    # Without num or step a range is its two ends, as before step existed.
    assert sweep.axis_values(sweep.Axis(field="noise_px", range=sweep.ValueRange(0.0, 0.4))) == [0.0, 0.4]


@pytest.mark.parametrize(
    "rng,words",
    [
        ("{start: 0.0, stop: 0.5, step: 0}", ["step must be a finite non-zero number"]),
        ("{start: 0.0, stop: 0.5, step: -0.1}", ["away from stop 0.5", "use step 0.1"]),
        ("{start: 0.0, stop: 0.5, num: -3}", ["num must be >= 1", "got -3"]),
        ("{start: 0.0, stop: 0.5, num: 3, step: 0.1}", ["both num and step"]),
        (
            "{start: 0.0, stop: 0.5, steps: 0.1}",
            ["unknown key 'grids[0].axes[0].range.steps'", "did you mean 'grids[0].axes[0].range.step'"],
        ),
        ("{start: 0.0, stop: 1.0, step: 1.0e-9}", ["trials"]),
    ],
)
def test_a_range_that_gives_no_values_or_never_ends_is_refused(tmp_path, capsys, rng, words):
    """Before: `step: 0` (a key ranges did not have) said "grids[0].axes[0].range must be
    ValueRange, got {...}"; `num: -3` "range needs finite start, stop and num >= 1"."""
    spec = _spec(tmp_path, f"  - axes: [{{field: noise_px, range: {rng}}}]\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out)]) == 2
    _one_error(capsys.readouterr().err, *words)
    assert not out.exists()


@pytest.mark.parametrize(
    "head,words",
    [
        ("width: 320\n", ["unknown key 'width'", "it is 'scenario.camera.width'"]),
        ("scenario: {camera: {tolerance: 1}}\n", ["it is 'scenario.controller.tolerance'"]),
        ("runs_per_cel: 2\n", ["did you mean 'runs_per_cell'"]),
    ],
)
def test_a_spec_key_at_the_wrong_level_says_where_it_goes(tmp_path, capsys, head, words):
    spec = _spec(tmp_path, "  - axes: [{field: noise_px, values: [0.1]}]\n", head=head)
    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "out")]) == 2
    _one_error(capsys.readouterr().err, *words)


def test_a_word_axis_with_a_value_that_is_no_choice_is_refused_not_recorded(tmp_path, capsys):
    spec = _spec(tmp_path, "  - axes: [{field: residual, values: [signed, papr]}]\n")
    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "out")]) == 2
    _one_error(capsys.readouterr().err, "'residual'", "'papr'")


# ---------------------------------------------------------------------------------------------
# Cells that cannot run


def test_cells_that_cannot_run_are_recorded_as_failed_and_the_others_run(tmp_path, capsys):
    """Before: one resolution the camera refuses (camera.width 1) refused the whole sweep, the
    valid cells with it."""
    spec = _spec(tmp_path, "  - name: res\n    axes: [{field: camera.width, values: [640, 1]}]\n")
    trials = sweep.expand(sweep.load_spec(str(spec)))
    assert [bool(t.invalid) for t in trials] == [False, False, True, True]
    assert "camera.width" in trials[-1].invalid
    summary = sweep.run_sweep(trials, tmp_path / "out", workers=1, trial_fn=_fake_result)
    records = sweep.read_results(tmp_path / "out" / sweep.RESULTS_NAME)
    assert len(records) == 4
    failed = [r for r in records.values() if r["status"] == "failed"]
    assert sorted(r["cell"] for r in failed) == [1, 1]
    assert all(r["reason"].startswith("not run: ") and "1x480" in r["reason"] for r in failed)
    assert [c["failed"] for c in summary["cells"]] == [0, 2] and summary["finished"] == 2
    table = sweep.format_table(summary)
    assert "failed: res camera.width=1: not run:" in table


def test_the_cli_notes_the_cells_it_will_not_run(tmp_path, capsys, monkeypatch):
    from tanview_drake.experiments import accuracy

    monkeypatch.setattr(accuracy, "run_trial", _fake_result)
    spec = _spec(tmp_path, "  - axes: [{field: camera.width, values: [640, 1]}]\n")
    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "out")]) == 1  # some trials failed
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "tanview: note: cell camera.width=1: " in err and "1 of 2 cells run" in err


def test_a_spec_whose_every_cell_cannot_run_is_refused(tmp_path, capsys):
    spec = _spec(tmp_path, "  - axes: [{field: camera.width, values: [1, 0]}]\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out)]) == 2
    _one_error(capsys.readouterr().err, "no cell of the spec can run", "camera.width=1")
    assert not out.exists()


# ---------------------------------------------------------------------------------------------
# --resume with another spec; two sweeps into one --out


@pytest.fixture(scope="module")
def finished_once(tmp_path_factory) -> Path:
    """A finished sweep of stand-in trials, written once for the module (its summary figure costs
    about a second); `finished` gives each test its own copy to change."""
    tmp = tmp_path_factory.mktemp("finished")
    spec = _spec(tmp, "  - axes: [{field: noise_px, values: [0.05]}]\n")
    sweep.run_sweep(
        sweep.expand(sweep.load_spec(str(spec))),
        tmp / "out",
        workers=1,
        trial_fn=_fake_result,
        spec=sweep.load_spec(str(spec)),
    )
    return tmp


@pytest.fixture
def finished(finished_once, tmp_path) -> tuple[Path, Path]:
    shutil.copytree(finished_once, tmp_path, dirs_exist_ok=True)
    return tmp_path / "spec.yaml", tmp_path / "out"


@pytest.mark.parametrize(
    "change,words",
    [
        (("runs_per_cell: 2", "runs_per_cell: 3"), ["runs_per_cell 2 -> 3"]),
        (("values: [0.05]", "values: [0.05, 0.1]"), ["grids[0].axes[0].values [0.05] -> [0.05, 0.1]"]),
        (("seed: 5", "seed: 5\nscenario: {controller: {max_updates: 25}}"), ["controller.max_updates 30 -> 25"]),
    ],
)
def test_resume_with_a_changed_spec_is_refused_naming_the_change(finished, capsys, change, words):
    """Before: accepted whenever one trial key was shared (a changed runs_per_cell or one more
    axis value kept most), mixing two specs' trials in one results file."""
    spec, out = finished
    changed = spec.with_name("changed.yaml")
    changed.write_text(spec.read_text().replace(*change))
    before = (out / sweep.RESULTS_NAME).read_bytes()
    assert cli.main(["sweep", str(changed), "--out", str(out), "--resume"]) == 2
    _one_error(capsys.readouterr().err, "--resume: the spec differs", *words)
    assert (out / sweep.RESULTS_NAME).read_bytes() == before
    assert json.loads((out / sweep.SPEC_NAME).read_text()) == sweep.spec_record(sweep.load_spec(str(spec)))


def test_resume_with_the_same_spec_runs_nothing_again(finished, monkeypatch, capsys):
    from tanview_drake.experiments import accuracy

    spec, out = finished
    monkeypatch.setattr(accuracy, "run_trial", _fake_result)
    before = (out / sweep.RESULTS_NAME).read_bytes()
    assert cli.main(["sweep", str(spec), "--out", str(out), "--resume"]) == 0
    assert (out / sweep.RESULTS_NAME).read_bytes() == before


def test_a_second_sweep_into_an_out_being_written_is_refused(finished, capsys):
    """Before: two sweeps appended to one results file at once, each resuming the other's trials."""
    spec, out = finished
    held = sweep.ResultsFile(out / sweep.RESULTS_NAME)  # the first sweep, still running
    try:
        before = (out / sweep.RESULTS_NAME).read_bytes()
        assert cli.main(["sweep", str(spec), "--out", str(out), "--resume"]) == 2
        _one_error(capsys.readouterr().err, "being written by another run", "--out")
        assert (out / sweep.RESULTS_NAME).read_bytes() == before
    finally:
        held.close()


def test_accuracy_resume_with_other_options_names_them(tmp_path):
    """Before: "(another spec, seed or scenario wrote them)" for `tanview accuracy --resume
    --noise-px 0.1`, which has no spec and whose scenario was the same."""
    runs = tmp_path / "accuracy_runs.jsonl"
    runs.write_text(json.dumps({"key": "0123456789abcdef", "status": "ok"}) + "\n")
    trial = sweep.Trial("fedcba9876543210", "accuracy", 0, 0, 1, (), None, sweep.ExperimentParams())
    with pytest.raises(sweep.SpecError, match="--camera, --noise-px or --box"):
        sweep.check_resume(runs, [trial])
    results = tmp_path / sweep.RESULTS_NAME
    results.write_text(runs.read_text())
    with pytest.raises(sweep.SpecError, match="another spec, seed or scenario"):
        sweep.check_resume(results, [trial])


def test_resume_with_another_spec_where_no_trial_finished_starts_it(finished, monkeypatch, capsys):
    from tanview_drake.experiments import accuracy

    spec, out = finished
    (out / sweep.RESULTS_NAME).write_text("")  # the first sweep stopped before its first trial
    changed = spec.with_name("changed.yaml")
    changed.write_text(spec.read_text().replace("runs_per_cell: 2", "runs_per_cell: 3"))
    monkeypatch.setattr(accuracy, "run_trial", _fake_result)
    assert cli.main(["sweep", str(changed), "--out", str(out), "--resume"]) == 0
    assert len(sweep.read_results(out / sweep.RESULTS_NAME)) == 3
    assert json.loads((out / sweep.SPEC_NAME).read_text()) == sweep.spec_record(sweep.load_spec(str(changed)))


def test_a_sweep_into_another_commands_run_is_refused(tmp_path, capsys):
    """Before: `tanview sweep SPEC --out out/reorient` overwrote that run's summary.json with the
    sweep's table and left its images beside it."""
    spec = _spec(tmp_path, "  - axes: [{field: noise_px, values: [0.05]}]\n")
    out = tmp_path / "reorient"
    out.mkdir()
    (out / "summary.json").write_text('{"converged": true}')
    (out / "scenario.yaml").write_text("seed: 0\n")
    for resume in ([], ["--resume"]):
        assert cli.main(["sweep", str(spec), "--out", str(out), *resume]) == 2
        _one_error(capsys.readouterr().err, "holds another command's run", "scenario.yaml, summary.json")
    assert (out / "summary.json").read_text() == '{"converged": true}'
    assert sorted(p.name for p in out.iterdir()) == ["scenario.yaml", "summary.json"]


def test_force_does_not_delete_the_runs_of_an_accuracy_run_still_writing_them(tmp_path, capsys):
    """Before: a second `tanview accuracy --force` into the --out of one still running deleted its
    accuracy_runs.jsonl from under it, and both went on."""
    out = tmp_path / "acc"
    out.mkdir()
    runs = out / "accuracy_runs.jsonl"
    runs.write_text(json.dumps({"key": "0123456789abcdef", "status": "ok"}) + "\n")
    (out / "scenario.yaml").write_text("seed: 0\n")
    held = sweep.ResultsFile(runs)  # the first run, still appending
    try:
        argv = ["accuracy", "--camera", "projected", "--runs", "1", "--out", str(out), "--force"]
        assert cli.main(argv) == 2
        _one_error(capsys.readouterr().err, "being written by another run")
        assert runs.is_file() and (out / "scenario.yaml").is_file()
    finally:
        held.close()


def test_a_sweep_logged_to_a_file_prints_plain_progress_lines(tmp_path, capsys, monkeypatch):
    """Before: with stderr piped to a file or `tee`, tqdm's bar turned itself off and a long
    sweep printed nothing until its table."""
    spec = _spec(tmp_path, "  - name: res\n    axes: [{field: camera.width, values: [640, 1]}]\n")
    trials = sweep.expand(sweep.load_spec(str(spec)))
    monkeypatch.setattr(sweep, "PROGRESS_LINE_S", 0.0)  # a line for every trial
    sweep.run_sweep(trials, tmp_path / "out", workers=1, trial_fn=_fake_result)
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("sweep: ")]
    assert lines[-1].startswith("sweep: 4/4 trials, 2 failed") and lines[-1].endswith("done")
    # The cells that cannot run are recorded first, instantly: no rate until a trial has run.
    assert len(lines) == 4 and "time left unknown" in lines[0] and "min left" in lines[2]


def test_progress_line_counts_only_the_trials_run_now():
    line = sweep.progress_line(done=30, total=40, failed=1, run_now=10, elapsed_s=60.0)
    assert line == "sweep: 30/40 trials, 1 failed, 10.0 trials/min, 1.0 min left"


def test_a_run_pointed_at_a_sweeps_folder_is_refused_and_force_clears_the_whole_sweep(tmp_path, capsys):
    """Before: `tanview render --out SWEEP --force` deleted the sweep's summary.json and left its
    results.jsonl and spec, a half sweep that --resume would then take for its own."""
    spec = _spec(tmp_path, "  - name: res\n    axes: [{field: camera.width, values: [640, 1]}]\n")
    out = tmp_path / "out"
    sweep.run_sweep(sweep.expand(sweep.load_spec(str(spec))), out, workers=1, trial_fn=_fake_result)
    assert (out / sweep.RESULTS_NAME).exists()
    capsys.readouterr()  # the sweep's own progress lines
    assert cli.main(["render", "--out", str(out)]) == 2
    _one_error(capsys.readouterr().err, "results.jsonl", "--force")
    assert (out / sweep.RESULTS_NAME).exists()
    from tanview_drake.experiments import outputs

    outputs.prepare_run_dir(out, force=True)  # what --force does before the run writes
    assert not (out / sweep.RESULTS_NAME).exists() and not (out / sweep.SUMMARY_NAME).exists()
