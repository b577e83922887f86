"""End to end, at low resolution: `tanview reorient` runs Steps 1–8 on rendered images and
converges; Step 8 restores the initial image up to a rotation."""

import json

import pytest

from tanview_drake.cli import main as cli

LOW_RES = "camera: {width: 320, height: 240}\n"


@pytest.fixture(scope="module")
def reoriented(tmp_path_factory):
    d = tmp_path_factory.mktemp("reorient")
    (d / "low.yaml").write_text(LOW_RES)
    code = cli.main(["reorient", "--scenario", str(d / "low.yaml"), "--out", str(d / "out"), "--no-replay"])
    summary = json.loads((d / "out" / "summary.json").read_text())
    return code, summary, d / "out"


@pytest.mark.slow
def test_reorient_converges_on_rendered_images(reoriented):
    code, r, out = reoriented
    assert code == 0 and r["converged"], r["reason"]
    names = [p["name"] for p in r["phases"]]
    assert names[:7] == ["init", "sweep", "settle", "build_frame", "measure_tangent", "servo", "restore_view"]
    assert names[-1] == "done"
    assert r["control_updates"] <= 20
    assert r["residual"] == "signed"
    # Ground truth, for evaluation: T_p(S) now projects (nearly) to a row; it started 35 deg off.
    assert r["initial_tangent_plane_error_deg"] > 20
    assert r["tangent_plane_error_deg"] < 0.6
    assert r["rod_angle_deg"] < 1.0
    for key in ("final_joints_deg", "final_C", "sim_time_s", "wall_time_s"):
        assert key in r
    assert max(abs(c) for c in r["final_C"]) < 1e-3
    assert (out / "initial.png").stat().st_size > 0 and (out / "final.png").stat().st_size > 0


@pytest.mark.slow
def test_step8_restores_the_initial_image_up_to_a_rotation(reoriented):
    _, r, _ = reoriented
    step8 = r["step8"]
    assert step8["final_rms_px"] < 1.0
    # The view was re-oriented by about the tangent's initial angle (35 deg in the image).
    assert abs(abs(step8["final_image_rotation_deg"]) - abs(r["tangent_fit"]["angle_deg"])) < 3.0
    # Joint 4 had to turn to restore it (z1 is not the viewing axis).
    assert abs(r["final_joints_deg"][3]) > 2.0
