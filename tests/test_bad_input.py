"""Bad scenarios end cleanly before anything is built: `tanview render --scenario F --out D` exits 2
with one line `tanview: error: ...` naming the key, no traceback, and D is neither created nor
touched (issue 14, "Bad input"). A few go through a real process to prove that no traceback
escapes; the rest run in-process."""

import os
import subprocess
import sys

import pytest

from tanview_drake.cli import main as cli
from tanview_drake.sim.scenario import Scenario, ScenarioError, load_scenario

FLAT = "[[0.1, 0.0, 0.3], [-0.1, 0.0, 0.3], [0.0, 0.1, 0.3], [0.05, -0.1, 0.3], [0.02, 0.03, 0.3]]"
TWINS = "[[0.11, -0.02, 0.155], [0.11, -0.02, 0.155], [0.04, -0.14, 0.225], [-0.12, -0.10, 0.095], [0.08, 0.20, 0.125]]"
BURIED = "[[0.0, 0.0, 0.0], [-0.11, 0.06, 0.175], [0.04, -0.14, 0.225], [-0.12, -0.10, 0.095], [0.08, 0.20, 0.125]]"
# Five separate blobs at the start, three of them crowded or cut: passed the overlap test, then the
# tracker found two clean lights and the run ended "the tracker sees 0 of the 5 lights".
CROWDED = "[[0.11, -0.02, 0.16], [-0.11, 0.06, 0.163], [0.04, -0.14, 0.157], [-0.05, -0.1, 0.165], [0.08, 0.2, 0.158]]"
NAN_LIGHT = (
    "[[0.11, -0.02, 0.155], [-0.11, 0.06, 0.175], [0.04, .nan, 0.225], [-0.12, -0.10, 0.095], [0.08, 0.20, 0.125]]"
)

# (id, scenario file text, words that the one error line must contain: the key and the problem)
BAD = [
    ("distance_nan", "camera: {distance_m: .nan}", ["camera.distance_m", "finite"]),
    ("distance_infinite", "camera: {distance_m: .inf}", ["camera.distance_m", "finite"]),
    ("distance_beyond_far", "camera: {distance_m: 8}", ["camera.distance_m", "camera.far_m"]),
    ("object_beyond_far", "camera: {far_m: 3.02}", ["camera.far_m", "cuts the object"]),
    ("object_before_near", "camera: {near_m: 2.8}", ["camera.near_m", "cuts the object"]),
    ("near_not_below_far", "camera: {near_m: 6, far_m: 5}", ["camera.far_m", "camera.near_m"]),
    ("huge_camera", "camera: {width: 100000, height: 100000}", ["resolution", "8192"]),
    ("fps_zero", "camera: {fps: 0}", ["camera.fps", "got 0"]),
    ("fov_180", "camera: {fov_y_deg: 180}", ["camera.fov_y_deg", "(0, 170)"]),
    ("light_radius_negative", "end_effector: {light_radius: -0.01}", ["end_effector.light_radius", "-0.01"]),
    ("mount_xyz_two_entries", "end_effector: {mount_xyz: [0, 0]}", ["end_effector.mount_xyz", "3 entries"]),
    ("semi_axis_zero", "end_effector: {body_semi_axes: [0.05, 0, 0.08]}", ["end_effector.body_semi_axes[1]"]),
    ("colour_above_one", "end_effector: {object_rgba: [2, 0, 0, 1]}", ["end_effector.object_rgba[0]", "[0, 1]"]),
    ("light_nan", f"end_effector: {{lights: {NAN_LIGHT}}}", ["end_effector.lights[2][1]", "finite"]),
    ("coplanar_lights", f"end_effector: {{lights: {FLAT}}}", ["end_effector.lights", "coplanar"]),
    ("duplicate_lights", f"end_effector: {{lights: {TWINS}}}", ["lights[0]", "lights[1]", "overlap"]),
    (
        "lights_crowded_at_start",
        f"end_effector: {{lights: {CROWDED}}}",
        ["only 3 of the 5", "clear of the others", "lights[0] and lights[4]", "px the tracker needs"],
    ),
    ("light_inside_body", f"end_effector: {{lights: {BURIED}}}", ["end_effector.lights[0]", "inside", "body"]),
    (
        "lights_hidden_at_start",
        "initial_joints_deg: [0, 90, -90, 0, -75, 0]",
        ["only 3 of 5", "lights[2], lights[4] hidden by the object or the arm", "initial_joints_deg"],
    ),
    ("lights_outside_image", "camera: {fov_y_deg: 0.5}", ["only 0 of 5", "not wholly inside the image"]),
    ("seed_negative", "seed: -5", ["seed", "-5"]),
    ("kp_nan", "kp: .nan", ["kp", "finite"]),
    ("kd_zero", "kd: 0", ["kd", "(0, inf)"]),
    ("plant_time_step_zero", "plant_time_step: 0", ["plant_time_step"]),
    ("plant_time_step_above_frame", "plant_time_step: 0.1", ["plant_time_step", "camera.fps"]),
    ("noise_nan", "image_noise_std: .nan", ["image_noise_std", "finite"]),
    ("initial_pose_two_joints", "initial_joints_deg: [0, 90]", ["initial_joints_deg", "0 or 6 entries"]),
    ("max_updates_zero", "controller: {max_updates: 0}", ["controller.max_updates", "got 0"]),
    ("consecutive_negative", "controller: {consecutive: -1}", ["controller.consecutive", "-1"]),
    ("tolerance_zero", "controller: {tolerance: 0}", ["controller.tolerance"]),
    ("period_negative", "controller: {period_s: -1}", ["controller.period_s", "-1"]),
    ("probe_above_max_step", "controller: {probe_deg: 10, max_step_deg: 5}", ["controller.probe_deg", "max_step_deg"]),
    ("max_condition_one", "controller: {max_condition: 1}", ["controller.max_condition"]),
    ("min_update_negative", "controller: {min_update_deg: -0.5}", ["controller.min_update_deg"]),
    ("sweep_duration_zero", "strategy: {sweep_duration_s: 0}", ["strategy.sweep_duration_s"]),
    ("settle_negative", "strategy: {settle_s: -0.5}", ["strategy.settle_s"]),
    ("step8_speed_zero", "strategy: {step8_speed_deg_s: 0}", ["strategy.step8_speed_deg_s"]),
    ("move_fraction_above_one", "strategy: {move_fraction: 1.5}", ["strategy.move_fraction", "(0, 1]"]),
    ("move_fraction_zero", "strategy: {move_fraction: 0}", ["strategy.move_fraction"]),
    ("sweep_past_joint4_limit", "strategy: {sweep_amplitude_deg: 150}", ["strategy.sweep_amplitude_deg", "joint 4"]),
    (
        "point_outside_image",
        "contour_point: {mode: image_point, point_px: [5000, 5000]}",
        ["contour_point.point_px", "outside", "640x480"],
    ),
    ("point_missing", "contour_point: {mode: image_line}", ["contour_point.point_px"]),
    ("unknown_mode", "contour_point: {mode: top}", ["contour_point.mode", "head_top"]),
    ("zoom_factor_nan", "faults: {zoom: {t: 8, factor: .nan}}", ["faults.zoom.factor", "finite"]),
    ("zoom_factor_out_of_range", "faults: {zoom: {t: 8, factor: 5}}", ["faults.zoom.factor", "[0.5, 2]"]),
    ("bump_shift_two_entries", "faults: {camera_bump: {shift_m: [0.02, 0]}}", ["faults.camera_bump.shift_m"]),
    ("bump_time_negative", "faults: {camera_bump: {t: -3, roll_deg: 2}}", ["faults.camera_bump.t", "-3"]),
    ("unknown_joint_limit_policy", "controller: {at_joint_limit: widen}", ["controller.at_joint_limit"]),
    ("scalar_root", "5", ["scenario", "mapping"]),
    ("list_root", "[1, 2]", ["scenario", "mapping"]),
    # Found trying the CLI as a new user (each ran on, or ended in a traceback, before):
    ("duplicate_key", "seed: 1\nseed: 2", ["seed", "given twice", "line 1 and line 2"]),
    ("one_pixel_image", "camera: {width: 1, height: 1}", ["camera.width", "2 to 8192"]),
    ("lights_too_small_to_track", "camera: {width: 120, height: 90}", ["px in radius", "120x90", "2 px"]),
    (
        "zoom_out_shrinks_lights_below_tracking",
        "camera: {width: 200, height: 150}\nfaults: {zoom: {t: 8, factor: 0.5}}",
        ["faults.zoom.factor 0.5", "2 px"],
    ),
    ("unstable_joint_servo", "kp: 1.0e6", ["kp", "kd", "plant_time_step", "unstable"]),
    ("kd_unstable", "kd: 1000", ["kd * plant_time_step < 2"]),
    ("consecutive_above_budget", "controller: {consecutive: 40}", ["controller.consecutive", "max_updates"]),
    ("budget_beyond_int32", "controller: {max_updates: 99999999999999999999}", ["max_updates", "2147483647"]),
    (
        "occlusion_of_a_light_that_is_not_there",
        "faults: {occlusion: {t_start_s: 8, duration_s: 2, lights: [7]}}",
        ["faults.occlusion.lights", "0..4", "[7]"],
    ),
    ("occlusion_of_no_light", "faults: {occlusion: {t_start_s: 8, duration_s: 2, lights: []}}", ["empty"]),
    ("occlusion_light_twice", "faults: {occlusion: {t_start_s: 8, duration_s: 2, lights: [1, 1]}}", ["more than once"]),
    (
        "point_off_the_contour",
        "contour_point: {mode: image_point, point_px: [5, 5]}",
        ["contour_point.point_px", "from the object's contour", "half_window_px"],
    ),
    (
        "object_too_small_for_step3",
        "end_effector: {body_semi_axes: [0.01, 0.01, 0.01], head_semi_axes: [0.01, 0.01, 0.01], head_center_z: 0.015}",
        ["Step 3", "contour_point.half_window_px", "3 px"],
    ),
    ("plant_steps_per_frame", "plant_time_step: 1.0e-12", ["plant_time_step", "plant steps per camera frame"]),
    ("no_frame_per_control_period", "camera: {fps: 1.0e-6}", ["camera.fps", "controller.period_s"]),
    ("control_period_below_a_frame", "controller: {period_s: 1.0e-9}", ["controller.period_s", "same image"]),
    ("contour_window_beyond_the_object", "contour_point: {half_window_px: 1.0e6}", ["half_window_px", "px across"]),
    ("conic_arc_of_no_pixels", "contour_point: {conic_half_arc_px: 1.0e-6}", ["conic_half_arc_px", "5 px"]),
    ("run_of_a_billion_seconds", "strategy: {sweep_duration_s: 1.0e9}", ["simulated time", "frames"]),
    ("step8_at_a_crawl", "strategy: {step8_speed_deg_s: 1.0e-9}", ["step8_speed_deg_s", "frames"]),
    ("zoom_after_the_run", "faults: {zoom: {t: 1.0e9, factor: 1.3}}", ["faults.zoom.t", "after the run's end"]),
    ("bump_after_the_run", "faults: {camera_bump: {t: 1.0e9, roll_deg: 2}}", ["faults.camera_bump.t", "never happen"]),
    (
        "occlusion_after_the_run",
        "faults: {occlusion: {t_start_s: 1.0e9, duration_s: 2}}",
        ["faults.occlusion.t_start_s", "after the run's end"],
    ),
    (
        "reflections_after_the_run",
        "faults: {reflection: {fraction: 0.2, t_start_s: 1.0e9}}",
        ["faults.reflection.t_start_s", "after the run's end"],
    ),
    ("black_object", "end_effector: {object_rgba: [0, 0, 0, 1]}", ["end_effector.object_rgba", "black"]),
    (
        "white_object",
        "end_effector: {object_rgba: [0.95, 0.95, 0.95, 1]}",
        ["end_effector.object_rgba", "renders white", "camera.light_intensity", "lights"],
    ),
    ("grey_object_too_bright", "end_effector: {object_rgba: [0.6, 0.55, 0.5, 1]}", ["object_rgba", "renders white"]),
    ("invisible_object", "end_effector: {object_rgba: [0.45, 0.22, 0.07, 0]}", ["object_rgba", "alpha 0"]),
    (
        "object_of_the_arms_grey",
        "end_effector: {object_rgba: [0.1, 0.1, 0.1, 1]}",
        ["end_effector.object_rgba", "chromaticity of the arm", "hue"],
    ),
    ("rod_of_the_object_colour", "end_effector: {rod_rgba: [0.9, 0.44, 0.14, 1]}", ["rod_rgba", "chromaticity"]),
    (
        "mesh_path_relative_to_elsewhere",
        "end_effector: {object: {kind: mesh, mesh: not_here/my.obj}}",
        ["end_effector.object.mesh", "not found", "from the working directory"],
    ),
    ("object_out_of_view", "end_effector: {object: {kind: doll, xyz: [0.6, 0, 0]}}", ["not in the image"]),
    (
        "object_smaller_than_the_conic_arc",
        "end_effector: {object: {kind: doll, xyz: [0, 0, 0.6]}}",
        ["px across", "contour_point.conic_half_arc_px"],
    ),
]
IDS = [b[0] for b in BAD]
CASES = {b[0]: b[1:] for b in BAD}


def _assert_one_error_line(stderr: str, words: list[str]) -> None:
    assert "Traceback" not in stderr
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("tanview: error: "), stderr
    for w in words:
        assert w in lines[0], f"{w!r} not in {lines[0]!r}"


def _snapshot(d) -> dict:
    return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in d.iterdir()}


def test_at_least_25_kinds():
    assert len(set(IDS)) == len(IDS) >= 25


@pytest.mark.parametrize("case", IDS)
def test_bad_scenario_refused_before_anything_is_built(tmp_path, capsys, case):
    text, words = CASES[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text + "\n")
    out = tmp_path / "out"
    rc = cli.main(["render", "--scenario", str(path), "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 2
    _assert_one_error_line(cap.err, words)
    assert cap.out == ""
    assert not out.exists(), "bad input must not create the output directory"


@pytest.mark.parametrize("case", ["distance_nan", "coplanar_lights", "lights_hidden_at_start", "seed_negative"])
def test_bad_scenario_leaves_an_existing_output_directory_untouched(tmp_path, capsys, case):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"from": "an earlier run"}')
    (out / "frame.png").write_bytes(b"\x89PNG earlier")
    before = _snapshot(out)
    path = tmp_path / "bad.yaml"
    path.write_text(CASES[case][0] + "\n")
    assert cli.main(["render", "--scenario", str(path), "--out", str(out)]) == 2
    _assert_one_error_line(capsys.readouterr().err, CASES[case][1])
    assert _snapshot(out) == before


@pytest.mark.parametrize("case", ["mount_xyz_two_entries", "light_radius_negative", "kp_nan", "huge_camera"])
def test_bad_scenario_in_a_real_process_prints_no_traceback(tmp_path, case):
    """These four ended in a pybind traceback, a Drake assertion, a Drake RuntimeError and a run
    killed for memory before they were checked."""
    path = tmp_path / "bad.yaml"
    path.write_text(CASES[case][0] + "\n")
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "tanview_drake.cli.main", "render", "--scenario", str(path), "--out", str(out)],
        check=False,
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    assert proc.returncode == 2, proc.stderr
    _assert_one_error_line(proc.stderr, CASES[case][1])
    assert proc.stdout == ""
    assert not out.exists()


@pytest.mark.parametrize(
    "argv,words", [(["reorient", "--seed", "-5"], ["seed", "-5"]), (["reorient", "--seed", "4294967296"], ["seed"])]
)
def test_bad_seed_on_the_command_line(tmp_path, capsys, argv, words):
    out = tmp_path / "out"
    assert cli.main([*argv, "--out", str(out)]) == 2
    _assert_one_error_line(capsys.readouterr().err, words)
    assert not out.exists()


@pytest.mark.parametrize("text", ["", "# every key commented out\n# seed: 3\n"])
def test_an_empty_override_file_means_the_packaged_default(tmp_path, capsys, text):
    """An empty file overrides nothing (a file whose keys are all commented out is the same
    thing), so it resolves to the packaged default rather than to an error."""
    path = tmp_path / "empty.yaml"
    path.write_text(text)
    assert load_scenario(path) == load_scenario()
    assert load_scenario(data=text) == load_scenario()
    assert cli.main(["scenario", "--show", str(path)]) == 0
    assert cli.main(["scenario", "--show"]) == 0
    shown_file, shown_default = capsys.readouterr().out.split("# The packaged default scenario")
    assert shown_file.split("\n", 1)[1] == shown_default.split("\n", 1)[1]


def _numeric_keys(schema=Scenario, prefix=""):
    """(dotted key, type) of every numeric scalar field of the dataclasses."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        t = hints[f.name]
        if dataclasses.is_dataclass(t):
            yield from _numeric_keys(t, prefix + f.name + ".")
        elif t in (int, float):
            yield prefix + f.name, t


NUMERIC = dict(_numeric_keys())


@pytest.mark.parametrize("key", sorted(NUMERIC))
def test_every_number_refuses_nan_and_infinity(key):
    """Not a hand-picked list: every numeric key of the dataclasses, so a new field is covered.
    An int field cannot hold NaN: there a non-integer is refused by type."""
    head, _, leaf = key.rpartition(".")
    for bad in (".nan", ".inf", "-.inf") if NUMERIC[key] is float else ("1.5", ".nan"):
        text = f"{leaf}: {bad}"
        for part in reversed(head.split(".") if head else []):  # nested groups: end_effector.object
            text = f"{part}: {{{text}}}"
        with pytest.raises(ScenarioError) as info:
            load_scenario(data=text)
        msg = str(info.value)
        assert leaf in msg and "\n" not in msg, msg


# Bad command-line arguments (issue 14): one line in the user's terms, exit 2, nothing written.
BAD_ARGS = [
    (["accuracy", "--runs", "0"], "--runs must be a whole number >= 1 and <= 1000000, got 0"),
    (["accuracy", "--runs", "-3"], "--runs must be a whole number >= 1 and <= 1000000, got -3"),
    (["accuracy", "--runs", "2.5"], "--runs must be a whole number >= 1 and <= 1000000, got 2.5"),
    (["accuracy", "--runs", "99999999999999999999"], "--runs must be a whole number >= 1 and <= 1000000"),
    (["accuracy", "--workers", "0"], "--workers must be a whole number >= 1 and <= "),
    (["accuracy", "--camera", "pinhole"], "--camera must be one of rendered, projected, got 'pinhole'"),
    (["accuracy", "--noise-px", "nan"], "--noise-px must be a finite number of pixels >= 0, got nan"),
    (["accuracy", "--noise-px", "-0.1"], "--noise-px must be a finite number of pixels >= 0, got -0.1"),
    (["accuracy", "--residual", "squared"], "--residual must be one of signed, paper, got 'squared'"),
    (["fig4", "--grid", "1"], "--grid must be an odd whole number >= 3"),
    (["fig4", "--grid", "4"], "--grid must be an odd whole number >= 3"),
    (["fig4", "--span", "0"], "--span must be a number of degrees in (0, 60], got 0"),
    (["fig4", "--span", "90"], "--span must be a number of degrees in (0, 60], got 90"),
    (["fig4", "--span", "inf"], "--span must be a number of degrees in (0, 60], got inf"),
    (["reorient", "--seed", "abc"], "--seed must be a whole number >= 0, got abc"),
    (["reorient", "--meshcat-port", "70000"], "--meshcat-port must be a whole number >= 1 and <= 65535"),
    (["explore", "--range", "-5"], "--range must be a number of degrees in (0, 180], got -5"),
    (["explore", "--comparison", "60"], "--comparison must be a number of degrees in [0, 45], got 60"),
    (["explore", "--sample-every", "0"], "--sample-every must be a whole number >= 1, got 0"),
    (["explore", "--tangent-angle", "nan"], "--tangent-angle must be a number of degrees in [-180, 180], got nan"),
    (["explore", "--point", "5000,5000"], "--point 5000,5000 is outside the 640x480 image"),
    (["explore", "--point=-1,10"], "--point -1,10 is outside the 640x480 image"),
    (["explore", "--line", "10,900,0"], "--line 10,900 is outside the 640x480 image"),
    (["explore", "--point", "nan,3"], "--point takes 2 comma-separated numbers"),
    (["explore", "--tangent-angle", "1e9"], "--tangent-angle must be a number of degrees in [-180, 180], got 1e9"),
    (["explore", "--line", "300,200,1e9"], "--line's angle must be a number of degrees in [-180, 180]"),
]


@pytest.mark.parametrize("argv,message", BAD_ARGS, ids=[" ".join(a) for a, _ in BAD_ARGS])
def test_bad_command_line_argument(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert cli.main([*argv, "--out", str(out)]) == 2
    cap = capsys.readouterr()
    _assert_one_error_line(cap.err, [message])
    assert "invalid" not in cap.err and "argument" not in cap.err  # argparse's wording, not the user's
    assert cap.out == ""
    assert not out.exists()


def test_bad_argument_leaves_an_earlier_run_untouched(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "accuracy.json").write_text('{"from": "an earlier run"}')
    before = _snapshot(out)
    assert cli.main(["accuracy", "--runs", "0", "--force", "--out", str(out)]) == 2
    _assert_one_error_line(capsys.readouterr().err, ["--runs"])
    assert _snapshot(out) == before


@pytest.mark.parametrize("text,key,value", [("plant_time_step: 1e-3", "plant_time_step", 1e-3), ("kp: 4E2", "kp", 4e2)])
def test_yaml_12_floats_are_numbers(text, key, value):
    """`1e-3` is a float in YAML 1.2, which yaml_load_typed reads; PyYAML's YAML 1.1 made it a
    string, and the type check refused a valid scenario."""
    assert getattr(load_scenario(data=text), key) == value


# Own objects ("Mounting your own object"): a mesh that cannot be an object is refused in one line.
def _mesh_files(d):
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=1, radius=100.0)  # a 0.2 m sphere, in millimetres
    (d / "millimetres.obj").write_text(sphere.export(file_type="obj"))
    (d / "no_faces.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    (d / "empty.obj").write_text("")
    (d / "garbage.obj").write_bytes(bytes(range(256)) * 8)
    (d / "flat.obj").write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0.1 0.1 0\nf 1 2 3\nf 2 4 3\n")
    (d / "nan.obj").write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 2 4\nf 2 3 4\n")
    (d / "degenerate_only.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")


BAD_MESHES = [
    ("millimetres.obj", ["end_effector.object", "millimetres", "scale 0.001"]),
    ("no_faces.obj", ["end_effector.object.mesh", "no triangles"]),
    ("empty.obj", ["end_effector.object.mesh", "empty file (0 bytes)"]),
    ("garbage.obj", ["end_effector.object.mesh", "binary data"]),
    ("flat.obj", ["end_effector.object.mesh", "flat"]),
    ("nan.obj", ["end_effector.object.mesh", "not finite"]),
    ("degenerate_only.obj", ["end_effector.object.mesh", "no triangles"]),
]


@pytest.mark.parametrize("name,words", BAD_MESHES, ids=[m for m, _ in BAD_MESHES])
def test_bad_mesh_refused_in_one_line(tmp_path, capsys, monkeypatch, name, words):
    monkeypatch.setenv("TANVIEW_CACHE", str(tmp_path / "cache"))
    _mesh_files(tmp_path)
    path = tmp_path / "s.yaml"
    path.write_text(f"end_effector: {{object: {{kind: mesh, mesh: {tmp_path / name}, xyz: [0, 0, 0.055]}}}}\n")
    out = tmp_path / "out"
    assert cli.main(["render", "--scenario", str(path), "--out", str(out)]) == 2
    _assert_one_error_line(capsys.readouterr().err, words)
    assert not out.exists()


# Sweep specs (tanview sweep): refused before any trial runs, nothing written.
GRID = "grids: [{name: g, axes: [{field: image_noise_std, values: [0.0]}]}]\n"
BAD_SPECS = [
    ("seed_negative", "seed: -1\n" + GRID, ["seed", "-1"]),
    ("runs_per_cell_huge", "runs_per_cell: 1000000000\n" + GRID, ["1000000000 trials", "more than"]),
    (
        "range_num_huge",
        "grids: [{name: g, axes: [{field: image_noise_std, range: {start: 0, stop: 1, num: 100000000}}]}]\n",
        ["100000000 trials"],
    ),
    ("empty_spec", "", ["no grids"]),
    ("cell_cannot_run", "grids: [{name: g, axes: [{field: camera.far_m, values: [3.02]}]}]\n", ["cell", "far_m"]),
]


@pytest.mark.parametrize("name,text,words", BAD_SPECS, ids=[b[0] for b in BAD_SPECS])
def test_bad_sweep_spec(tmp_path, capsys, name, text, words):
    spec = tmp_path / "spec.yaml"
    spec.write_text(text)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out)]) == 2
    _assert_one_error_line(capsys.readouterr().err, words)
    assert not out.exists()


RESUME_FILES = [
    ("corrupt", "garbage{{{\nnot json\n", ["--resume", "line 1", "not a results file"]),
    (
        "another_spec",
        '{"key": "0123456789abcdef", "grid": "other", "cell": 0, "run": 0, "status": "ok"}\n',
        ["--resume", "none of the 1 records", "another --out"],
    ),
]


@pytest.mark.parametrize("name,text,words", RESUME_FILES, ids=[r[0] for r in RESUME_FILES])
def test_resume_refuses_a_results_file_that_is_not_this_sweeps(tmp_path, capsys, name, text, words):
    spec = tmp_path / "spec.yaml"
    spec.write_text("runs_per_cell: 1\n" + GRID)
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.jsonl").write_text(text)
    before = _snapshot(out)
    assert cli.main(["sweep", str(spec), "--resume", "--out", str(out)]) == 2
    _assert_one_error_line(capsys.readouterr().err, words)
    assert _snapshot(out) == before


def test_sweep_workers_zero_in_the_users_terms(tmp_path, capsys):
    assert cli.main(["sweep", "noise_and_perspective", "--workers", "0", "--out", str(tmp_path / "out")]) == 2
    _assert_one_error_line(capsys.readouterr().err, ["--workers must be a whole number >= 1 and <= ", "got 0"])


@pytest.mark.parametrize("argv", [["render"], ["accuracy"], ["sweep", "noise_and_perspective"]])
def test_empty_out_is_refused(tmp_path, capsys, monkeypatch, argv):
    """`--out ""` wrote the run into the working directory."""
    monkeypatch.chdir(tmp_path)
    assert cli.main([*argv, "--out", ""]) == 2
    _assert_one_error_line(capsys.readouterr().err, ["--out must name a directory"])
    assert list(tmp_path.iterdir()) == []


ACCURACY_RESUME = [
    ("corrupt_runs_file", {"accuracy_runs.jsonl": "garbage\n"}, ["--resume", "line 1", "not a results file"]),
    (
        "another_scenario",
        {"scenario.yaml": "seed: 7\n", "accuracy_runs.jsonl": ""},
        ["--resume", "another scenario", "another --out"],
    ),
]


@pytest.mark.parametrize("name,files,words", ACCURACY_RESUME, ids=[a[0] for a in ACCURACY_RESUME])
def test_accuracy_resume_of_another_run_leaves_it_untouched(tmp_path, capsys, name, files, words):
    out = tmp_path / "out"
    out.mkdir()
    for f, text in files.items():
        (out / f).write_text(text)
    before = _snapshot(out)
    argv = ["accuracy", "--resume", "--runs", "1", "--camera", "projected", "--out", str(out)]
    assert cli.main(argv) == 2
    _assert_one_error_line(capsys.readouterr().err, words)
    assert _snapshot(out) == before
