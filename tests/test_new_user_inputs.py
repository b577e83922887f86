"""A new user's set-ups and bad inputs, round 2 (issue 10): what each one showed before it was
fixed, as a test that fails if it comes back. The cheap ones run in-process through `cli.main`;
nothing here renders a run."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tanview_drake.cli import main as cli
from tanview_drake.experiments import workers
from tanview_drake.sim import scenario_checks
from tanview_drake.sim.scenario import ScenarioError, load_scenario
from tests.cli_checks import one_line as _one_line

# Six lights within +-4 mm of a plane that faces the camera at the start (a new user's layout of
# the first round): it converged 1.1-1.4 deg off with nothing said.
FACING_PLANE = (
    "end_effector: {lights: [[0.10, -0.120, 0.22], [-0.10, -0.116, 0.20], [0.09, -0.124, 0.06], "
    "[-0.09, -0.118, 0.05], [0.0, -0.123, 0.27], [0.02, -0.117, 0.13]]}"
)


# ---------------------------------------------------------------------------------------------
# Start poses in the supervisor's margin inside the joint limits


@pytest.mark.parametrize("q5,limit", [(99.6, "100"), (-99.8, "-100")])
def test_a_start_inside_the_limit_margin_is_refused_naming_the_joint(tmp_path, capsys, q5, limit):
    """Joint 5 at 99.6 deg passed the limit check and failed at t = 0 with "the joint-4 sweep of
    +/-20.0 deg would pass joint 4's limits" (exit 1, joint 4 at 0 deg, far from its limits)."""
    path = tmp_path / "s.yaml"
    path.write_text(f"initial_joints_deg: [0, 90, -90, 0, {q5}, 0]\n")
    out = tmp_path / "out"
    assert cli.main(["reorient", "--scenario", str(path), "--out", str(out)]) == 2
    _one_line(capsys.readouterr().err, "error", "initial_joints_deg", "joint 5", f"its limit {limit} deg", "0.5 deg")
    assert not out.exists()


def test_a_start_just_outside_the_margin_passes():
    s = load_scenario(data="initial_joints_deg: [0, 90, -90, 0, 99.4, 0]")
    scenario_checks.check_start_limits(s)


# ---------------------------------------------------------------------------------------------
# Near-planar light layouts: conditioning of the affine frame


def test_layout_conditioning_predicts_a_worse_frame_for_flatter_layouts():
    """The predicted error grows as the layout flattens (the third axis' image extent shrinks)
    and falls with the image's resolution (the same centroid error on a larger image)."""
    default = load_scenario()
    flat = load_scenario(data=FACING_PLANE)
    L = np.asarray(flat.end_effector.lights, float)
    centre, normal = L.mean(axis=0), np.array([0.0, 1.0, 0.0])
    errors = []
    for gain in (1.0, 2.0, 4.0):  # the lights' offsets from the plane scaled up
        lights = L + np.outer((L - centre) @ normal, normal) * (gain - 1)
        thick = dataclasses.replace(flat.end_effector, lights=lights.tolist())
        errors.append(scenario_checks.light_layout_conditioning(dataclasses.replace(flat, end_effector=thick))[1])
    assert errors[0] > errors[1] > errors[2]
    s3_default, err_default = scenario_checks.light_layout_conditioning(default)
    assert err_default < errors[-1]
    big = load_scenario(data="camera: {width: 1280, height: 960}")
    s3_big, err_big = scenario_checks.light_layout_conditioning(big)
    assert s3_big == pytest.approx(2 * s3_default, rel=0.02) and err_big < err_default


def test_image_noise_raises_the_centroid_error_the_prediction_uses():
    clean, noisy = load_scenario(), load_scenario(data="image_noise_std: 40")
    assert scenario_checks.centroid_error_px(noisy) > scenario_checks.centroid_error_px(clean)
    assert scenario_checks.centroid_error_px(clean) == scenario_checks.TRACKER_CENTROID_ERROR_PX


def test_a_near_planar_layout_is_warned_of_in_one_line(tmp_path, capsys):
    path = tmp_path / "flat.yaml"
    path.write_text(FACING_PLANE + "\n")
    assert cli.main(["scenario", "--show", str(path)]) == 0
    # This layout also puts lights 3 and 5 inside the forearm and the wrist at the start: each is
    # its own warning line (scenario_checks.light_arm_warnings), named apart from the layout's.
    err = capsys.readouterr().err.splitlines()
    arm = [x for x in err if "inside the arm's" in x]
    assert [x.split(" is ")[0] for x in arm] == [f"tanview: warning: end_effector.lights[{i}]" for i in (3, 5)]
    rest = "\n".join(x for x in err if x not in arm) + "\n"
    line = _one_line(rest, "warning", "end_effector.lights", "nearly coplanar", "deg off")
    predicted = scenario_checks.light_layout_conditioning(load_scenario(path))[1]
    assert f"{predicted:.2g} deg off" in line


@pytest.mark.parametrize("text", ["", "camera: {width: 1024, height: 576}", "end_effector: {light_radius: 0.006}"])
def test_an_ordinary_layout_is_not_warned_of(tmp_path, capsys, text):
    path = tmp_path / "s.yaml"
    path.write_text(text + "\n")
    assert cli.main(["scenario", "--show", str(path)]) == 0
    assert capsys.readouterr().err == ""


# ---------------------------------------------------------------------------------------------
# One far-point rule (sim.scenario_checks) before a run and in `tanview explore`


def test_the_far_point_rule_is_one_limit_for_both_checks():
    """Before, the scenario check allowed half_window_px scaled by the image rows and the object's
    size, `tanview explore` by the rows alone: a point could pass one and fail the other."""
    from tanview_drake.experiments import explore
    from tanview_drake.sim.kinematic_camera import KinematicCamera

    s = load_scenario()
    cam = scenario_checks._camera(s)
    mask = scenario_checks.silhouette_mask(s, cam, scenario_checks.object_pose(s, s.initial_q()))
    limit = scenario_checks.max_snap_px(s, float(mask.sum()))
    rows, cols = np.nonzero(mask)
    top = int(np.argmin(rows))
    x, y = float(cols[top]), float(rows[top])
    image = KinematicCamera(s).render(s.initial_q())
    point = dataclasses.replace(s.contour_point, mode="image_point", point_px=[x, y - 3.0 * limit])
    far = dataclasses.replace(s, contour_point=point)
    with pytest.raises(ScenarioError, match="farther than contour_point.half_window_px") as before_run:
        scenario_checks.check_scenario(far)
    with pytest.raises(Exception, match="farther than contour_point.half_window_px") as in_explore:
        explore.check_contour_point(far, image)
    word = f"({limit:.3g} px at 480 rows)"
    assert word in str(before_run.value) and word in str(in_explore.value)
    assert not hasattr(explore, "max_snap_px")


# ---------------------------------------------------------------------------------------------
# --workers


def test_workers_beyond_the_bound_are_refused_saying_why(tmp_path, capsys):
    """`--workers 100000` was accepted (a pool of that many spawned interpreters)."""
    k = workers.max_workers() + 1
    for argv in (["accuracy", "--camera", "projected"], ["sweep", "noise_and_perspective"]):
        out = tmp_path / "out"
        assert cli.main([*argv, "--workers", str(k), "--out", str(out)]) == 2
        _one_line(capsys.readouterr().err, "error", f"<= {workers.max_workers()}", "per core", f"got {k}")
        assert not out.exists()


def test_workers_note_says_when_workers_cannot_all_be_busy():
    cores = workers.cpu_cores()
    assert workers.workers_note(1, 10) == ""
    assert "only 3 to run" in workers.workers_note(5, 3)
    assert f"on {cores} cores" in workers.workers_note(cores + 1)
    assert workers.workers_note(cores) == ""


# ---------------------------------------------------------------------------------------------
# Sweep specs


GOOD_AXIS = "{field: image_noise_std, values: [0.0]}"


@pytest.mark.parametrize(
    "text,words",
    [
        ("grids: [{name: g, axes: [{field: image_noise_std, values: []}]}]", ["image_noise_std", "no values"]),
        (
            "grids: [{name: g, axes: [{field: image_noise_std, values: [1], range: {start: 0, stop: 1, num: 2}}]}]",
            ["both values and a range"],
        ),
        (f"grids: [{{name: a/b, axes: [{GOOD_AXIS}]}}]", ["grids[0].name", "'a/b'", "sweep_<name>.png"]),
        (f"grids: [{{name: .hidden, axes: [{GOOD_AXIS}]}}]", ["grids[0].name", "'.hidden'"]),
    ],
    ids=["empty_values", "values_and_range", "name_with_slash", "name_with_leading_dot"],
)
def test_bad_sweep_spec_round_2(tmp_path, capsys, text, words):
    """The empty list and both-given were "needs either values or a range"; the slash ran every
    trial, then failed to save the figure."""
    spec = tmp_path / "spec.yaml"
    spec.write_text(text + "\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out)]) == 2
    _one_line(capsys.readouterr().err, "error", *words)
    assert not out.exists()


# ---------------------------------------------------------------------------------------------
# What `tanview explore` says when its image measures are n/a


def test_explore_verdict_says_why_its_image_measures_are_na():
    """`tanview explore --tangent-angle -60 --range 30` converged, then printed four n/a rows and
    nothing else: p's affine coordinates need two clean views at turntable 0, +-20 deg."""
    from tanview_drake.experiments import public

    error = "p's image was found in 1 clean view(s) near turntable 0, -20, +20 deg; need 2"
    data = {
        "converged": True,
        "affine_p": {"views": [], "error": error},
        "reorientation": {"tangent_plane_error_deg": 0.725},
        "summary": {
            "max_rim_angle_deg": 0.2,
            "curvature_error": {"samples_used": 0, "excluded_by_reason": {"no affine prediction of p": 226}},
        },
    }
    v = public.explore_verdict(data, 0.0)
    assert "need 2" in v["note"] and "226 no affine prediction of p" in v["note"]
    info = [c for c in v["checks"] if c["name"].startswith("re-orientation tangent-plane error")]
    assert info and info[0]["value"] == 0.725 and info[0]["passed"] is None
    data["affine_p"] = {"views": []}
    data["summary"]["curvature_error"] = {"samples_used": 10, "excluded_by_reason": {}}
    assert public.explore_verdict(data, 0.0)["note"] == "targets measured at 640x480, turntable ±60°"


# ---------------------------------------------------------------------------------------------
# How the lights render: the start frame must give Step 1 four whole lights


@pytest.mark.parametrize(
    "intensity,words",
    [
        (0.3, ["no pixel reaches the tracker's threshold", "raise camera.light_intensity"]),
        (1.0, ["not saturated discs"]),
    ],
)
def test_lights_that_do_not_render_whole_are_refused_before_the_run(tmp_path, capsys, intensity, words):
    """camera.light_intensity 1 (its documented "nominal") passed every check and the run ended
    "the tracker sees 0 of the 5 lights at the start" (exit 1) after building the diagram."""
    path = tmp_path / "s.yaml"
    path.write_text(f"camera: {{light_intensity: {intensity}}}\n")
    out = tmp_path / "out"
    for command in ("reorient", "accuracy"):
        assert cli.main([command, "--scenario", str(path), "--out", str(out)]) == 2
        _one_line(capsys.readouterr().err, "error", "Step 1 measures 0 whole lights", "start frame", *words)
        assert not out.exists()


def test_noise_that_breaks_step_1_is_named_as_the_cause():
    """image_noise_std 40 was blamed on camera.light_intensity."""
    from tanview_drake.sim.kinematic_camera import KinematicCamera

    s = load_scenario(data="image_noise_std: 40")
    with pytest.raises(ScenarioError, match="image_noise_std 40 grey levels breaks Step 1") as info:
        scenario_checks.check_start_frame(s, KinematicCamera(s).render(s.initial_q()))
    assert "light_intensity" not in str(info.value)


def test_the_default_start_frame_passes():
    from tanview_drake.sim.kinematic_camera import KinematicCamera

    s = load_scenario()
    scenario_checks.check_start_frame(s, KinematicCamera(s).render(s.initial_q()))


def test_an_interrupted_accuracy_run_is_pointed_to_resume(tmp_path, capsys):
    """After Ctrl-C, `tanview accuracy` again on the same --out said only "add --force to delete
    them", which would throw the recorded runs away."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "accuracy_runs.jsonl").write_text("")
    (out / "scenario.yaml").write_text("seed: 0\n")
    assert cli.main(["accuracy", "--camera", "projected", "--runs", "1", "--out", str(out)]) == 2
    _one_line(capsys.readouterr().err, "error", "--force", "or --resume to continue its runs")
    assert sorted(p.name for p in out.iterdir()) == ["accuracy_runs.jsonl", "scenario.yaml"]


# ---------------------------------------------------------------------------------------------
# --scenario given something other than a regular file


def test_a_scenario_from_a_pipe_is_read(tmp_path):
    """`--scenario <(sed ... base.yaml)` was "scenario file not found: /dev/fd/63"."""
    import os
    import threading

    fifo = tmp_path / "scenario.fifo"
    os.mkfifo(fifo)
    writer = threading.Thread(target=lambda: fifo.write_text("seed: 3\ncamera: {width: 800, height: 600}\n"))
    writer.start()
    s = load_scenario(fifo)
    writer.join()
    assert (s.seed, s.camera.width, s.camera.height) == (3, 800, 600)


def test_an_endless_scenario_device_is_refused_in_one_line(capsys):
    assert cli.main(["scenario", "--show", "/dev/zero"]) == 2
    _one_line(capsys.readouterr().err, "error", "/dev/zero", "larger than 1 MB")


def test_the_sweep_table_tells_every_cell_apart():
    """A grid over camera.roll_deg and end_effector.light_radius printed both light radii as
    "end_effector.light_radius=" (settings cut at 44 characters, the grid name at 12)."""
    from tanview_drake.experiments import sweep

    cell = dict(n=2, failed=0, converged=2, median_joint_error_deg=0.02, p90_joint_error_deg=0.03)
    cell |= dict(median_tangent_plane_error_deg=0.02, p90_tangent_plane_error_deg=0.03, median_control_updates=10)
    cells = [
        dict(cell, grid="roll_and_size", settings={"camera.roll_deg": 0.0, "end_effector.light_radius": r})
        for r in (0.006, 0.012)
    ]
    table = sweep.format_table(dict(cells=cells, finished=4, trials=4, failed=0, missing=0))
    rows = table.splitlines()[2:4]
    assert rows[0] != rows[1]
    assert "roll_and_size" in rows[0] and "light_radius=0.006" in rows[0] and "light_radius=0.012" in rows[1]


def test_explore_options_replace_the_scenario_point_before_it_is_judged(tmp_path):
    """A scenario file whose image_point misses the contour was refused by `tanview explore
    --tangent-angle 20`, which replaces that point: the scenario was checked before the option."""
    import argparse

    from tanview_drake.cli import commands

    path = tmp_path / "s.yaml"
    path.write_text("contour_point: {mode: image_point, point_px: [20, 20]}\n")
    with pytest.raises(ScenarioError, match="from the object's contour"):
        scenario_checks.check_scenario(load_scenario(path))
    args = argparse.Namespace(scenario=str(path), point=None, line=None, tangent_angle=20.0)
    s = commands.explore_scenario(args)
    assert (s.contour_point.mode, s.contour_point.tangent_angle_deg) == ("tangent_angle", 20.0)


@pytest.mark.parametrize("argv", [["accuracy", "--camera", "projected", "--runs", "1"], ["render"]])
def test_an_output_directory_that_takes_no_file_is_refused_in_one_line(tmp_path, capsys, monkeypatch, argv):
    """`--out /sys/kernel` (a directory whose permission bits root passes, but which takes no file)
    ended in a PermissionError traceback from the first temporary file. Here the directory refuses
    files as such a one does, whoever runs the test."""
    import tempfile

    out = tmp_path / "out"
    out.mkdir()

    def refuse(*args, dir=None, **kwargs):  # noqa: A002 -- tempfile's own keyword
        if dir is not None and Path(dir) == out:
            raise PermissionError(13, "Permission denied")
        return real(*args, dir=dir, **kwargs)

    real = tempfile.TemporaryFile
    monkeypatch.setattr(tempfile, "TemporaryFile", refuse)
    assert cli.main([*argv, "--out", str(out)]) == 2
    _one_line(capsys.readouterr().err, "error", f"--out {out}", "cannot write in", "Permission denied")
    assert list(out.iterdir()) == []


def test_a_rod_across_the_contour_at_p_is_warned_of(tmp_path, capsys):
    """Joint 4 at -89 deg puts the rod, seen lengthwise, on the head top: Step 3's tangent was
    17.7 deg off and the run "converged" with nothing said."""
    path = tmp_path / "s.yaml"
    path.write_text("initial_joints_deg: [0, 90, -90, -89, 75, 0]\n")
    gap, needed = scenario_checks.rod_gap_at_p_px(load_scenario(path))
    assert gap < needed
    assert cli.main(["scenario", "--show", str(path)]) == 0
    _one_line(capsys.readouterr().err, "warning", "reference rod", "near p", "initial_joints_deg")
    gap, needed = scenario_checks.rod_gap_at_p_px(load_scenario())
    assert gap > needed
