"""Faults during a run (issue 14, faults 1, 2, 5 and 6): the zoom lens and the camera bump on the
image path, their ground-truth camera, the scenario options, the controller at a joint limit and
the servo that runs out of updates."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageRgba8U

from tanview_drake.core import broyden, puma
from tanview_drake.sim import faults_camera as fc
from tanview_drake.sim.scenario import ScenarioError, ZoomFault, load_scenario
from tanview_drake.sim.scenario_checks import check_scenario
from tanview_drake.sim.station import camera_at
from tanview_drake.systems.adaptive_controller import AdaptiveController
from tanview_drake.systems.phases import Phase

FAULTS_DIR = Path(__file__).resolve().parents[1] / "tanview_drake" / "sim" / "scenarios" / "faults"
SHIPPED = (
    "zoom_in",
    "zoom_out",
    "camera_roll_bump",
    "camera_shift_bump",
    "joint_limit_other_solution",
    "joint_limit_fail",
    "no_convergence",
)


# --- the scenario options -------------------------------------------------------------------
def test_no_faults_by_default():
    f = load_scenario().faults
    assert not f.zooms() and not f.bumps()


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_fault_scenarios_load_and_pass_the_checks(name):
    check_scenario(load_scenario(FAULTS_DIR / f"{name}.yaml"))


@pytest.mark.parametrize(
    "text,words",
    [
        ("faults: {zoom: {factor: .nan}}", ["faults.zoom.factor", "finite"]),
        ("faults: {zoom: {factor: 3}}", ["faults.zoom.factor", "[0.5, 2]"]),
        ("faults: {zoom: {t: -1, factor: 1.3}}", ["faults.zoom.t", "-1"]),
        ("faults: {zoom: {duration_s: .inf}}", ["faults.zoom.duration_s", "finite"]),
        ("faults: {camera_bump: {roll_deg: 90}}", ["faults.camera_bump.roll_deg"]),
        ("faults: {camera_bump: {shift_m: [0.01, 0]}}", ["faults.camera_bump.shift_m", "3 entries"]),
        ("faults: {camera_bump: {shift_m: [0.01, .nan, 0]}}", ["faults.camera_bump.shift_m[1]", "finite"]),
        ("faults: {camera_bump: {t: .nan}}", ["faults.camera_bump.t", "finite"]),
        ("camera: {width: 5000, height: 3000}\nfaults: {zoom: {factor: 1.5}}", ["faults.zoom.factor", "8192"]),
        ("controller: {at_joint_limit: ignore}", ["controller.at_joint_limit", "other_solution, fail"]),
        ("faults: {zoom: {speed: 2}}", ["faults.zoom.speed"]),
    ],
)
def test_bad_fault_values_are_refused_naming_the_key(text, words):
    with pytest.raises(ScenarioError) as info:
        load_scenario(data=text)
    for w in words:
        assert w in str(info.value)


# --- the zoom ---------------------------------------------------------------------------------
def test_zoom_blends_from_one_to_the_factor_over_its_duration():
    z = ZoomFault(t=2.0, factor=1.3, duration_s=1.0)
    assert fc.zoom_at(z, 1.99) == 1.0
    assert fc.zoom_at(z, 2.5) == pytest.approx(1.15)
    assert fc.zoom_at(z, 3.0) == fc.zoom_at(z, 9.0) == pytest.approx(1.3)
    zs = [fc.zoom_at(z, t) for t in np.linspace(2.0, 3.0, 31)]
    assert np.all(np.diff(zs) >= 0) and np.max(np.diff(zs)) < 0.3 / 10  # no jump between frames
    assert fc.zoom_at(dataclasses.replace(z, duration_s=0.0), 2.0) == 1.3
    assert fc.fine_scale(z) == 2 and fc.fine_scale(ZoomFault(factor=0.7)) == 1


def _disc_image(w, h, centres, radius):
    """RGBA, white discs on black, anti-aliased by 4x4 supersampling (a rendered light)."""
    k = 4
    yy, xx = np.mgrid[0 : h * k, 0 : w * k]
    x, y = (xx + 0.5) / k - 0.5, (yy + 0.5) / k - 0.5
    inside = np.zeros((h * k, w * k), bool)
    for cx, cy in centres:
        inside |= (x - cx) ** 2 + (y - cy) ** 2 <= radius**2
    g = inside.reshape(h, k, w, k).mean(axis=(1, 3))
    img = np.zeros((h, w, 4), np.uint8)
    img[..., :3] = np.round(255 * g)[..., None]
    img[..., 3] = 255
    return img


def _centroid(img, near, r):
    g = img[..., 0].astype(float)
    yy, xx = np.mgrid[0 : g.shape[0], 0 : g.shape[1]]
    m = (xx - near[0]) ** 2 + (yy - near[1]) ** 2 <= (2 * r) ** 2
    w = g * m
    return np.array([np.sum(w * xx), np.sum(w * yy)]) / np.sum(w)


@pytest.mark.parametrize("factor,fine", [(1.3, 2), (0.7, 1)])
def test_zoom_image_scales_about_the_principal_point(factor, fine):
    w, h, axis = 160, 120, (79.0, 59.0)  # Drake's optical-axis pixel: (cx - 0.5, cy - 0.5)
    points = np.array([[110.0, 40.0], [50.3, 80.6]])
    r = 4.0
    axis_src = ((fine * w) / 2 - 1.0, (fine * h) / 2 - 1.0)
    src_pts = axis_src + fine * (points - axis)  # the same scene rendered at `fine` x resolution
    src = _disc_image(fine * w, fine * h, src_pts, fine * r)
    out = fc.zoom_image(src, (w, h), factor / fine, axis_src, axis)
    assert out.shape == (h, w, 4)
    for p in points:
        want = np.asarray(axis) + factor * (p - axis)
        assert _centroid(out, want, factor * r) == pytest.approx(want, abs=0.05)
    if factor < 1:
        assert (out[0, 0] == fc.BACKGROUND_RGBA).all()  # beyond the old field of view: background


def _image_value(arr):
    img = ImageRgba8U(arr.shape[1], arr.shape[0])
    img.mutable_data[:] = arr
    return AbstractValue.Make(img)


def test_zoom_lens_passes_frames_unchanged_before_the_zoom_and_reads_the_fine_render_only_after():
    w, h = 160, 120
    lens = fc.ZoomLens(ZoomFault(t=1.0, factor=1.3, duration_s=0.0), w, h, cx=79.5, cy=59.5, fine=2)
    ctx = lens.CreateDefaultContext()
    ordinary = _disc_image(w, h, [(100.0, 40.0)], 4.0)
    lens.GetInputPort("color_image").FixValue(ctx, _image_value(ordinary))
    # The fine camera is not connected: before the zoom it must not be read (not rendered).
    out = lens.GetOutputPort("color_image").Eval(ctx)
    assert np.array_equal(out.data, ordinary)
    fine = _disc_image(2 * w, 2 * h, [(159.0 + 2 * 21.0, 119.0 - 2 * 19.0)], 8.0)
    lens.GetInputPort("color_image_fine").FixValue(ctx, _image_value(fine))
    ctx.SetTime(1.5)
    out = np.array(lens.GetOutputPort("color_image").Eval(ctx).data)
    want = np.array([79.0, 59.0]) + 1.3 * np.array([21.0, -19.0])
    assert _centroid(out, want, 5.2) == pytest.approx(want, abs=0.05)


def test_camera_switch_shows_the_bumped_camera_from_the_bump_on_and_reads_only_it():
    sw = fc.CameraSwitch([2.0])
    ctx = sw.CreateDefaultContext()
    before = _disc_image(32, 24, [(10.0, 10.0)], 3.0)
    after = _disc_image(32, 24, [(20.0, 12.0)], 3.0)
    sw.GetInputPort("color_image_0").FixValue(ctx, _image_value(before))
    assert np.array_equal(sw.GetOutputPort("color_image").Eval(ctx).data, before)  # input 1 unread
    sw.GetInputPort("color_image_1").FixValue(ctx, _image_value(after))
    ctx.SetTime(2.0)
    assert np.array_equal(sw.GetOutputPort("color_image").Eval(ctx).data, after)
    assert sw.selected(1.99) == 0 and sw.selected(5.0) == 1


def test_camera_at_moves_and_zooms_the_ground_truth_camera():
    s = load_scenario(
        data="faults: {zoom: {t: 1, factor: 1.3, duration_s: 0},\n"
        "  camera_bump: {t: 2, roll_deg: 3, shift_m: [0.02, 0, 0]}}"
    )
    from tanview_drake.sim.station import camera_model

    cam = camera_model(s)
    assert camera_at(s, cam, 0.5) == cam
    zoomed = camera_at(s, cam, 1.5)
    p = cam.X_WC.multiply(np.array([0.05, -0.03, 3.0]))
    axis = np.array([cam.cx - 0.5, cam.cy - 0.5])
    assert zoomed.project(p)[0] == pytest.approx(axis + 1.3 * (cam.project(p)[0] - axis))
    bumped = camera_at(s, cam, 2.0)
    X_CC = cam.X_WC.inverse().multiply(bumped.X_WC)
    assert X_CC.translation() == pytest.approx([0.02, 0, 0])
    assert np.degrees(X_CC.rotation().ToAngleAxis().angle()) == pytest.approx(3.0)
    assert X_CC.rotation().ToAngleAxis().axis() == pytest.approx([0, 0, 1])


@pytest.mark.slow
def test_station_renders_the_faults_where_the_ground_truth_camera_projects():
    """The station's image after a zoom in and a bump: the lights' blobs sit where `camera_at`
    projects them (the ground truth the evaluation uses)."""
    from scipy import ndimage

    from tanview_drake.evaluation import ground_truth
    from tanview_drake.sim.station import make_station, set_initial_joints

    s = load_scenario(
        data="camera: {width: 320, height: 240}\n"
        "faults: {zoom: {t: 1, factor: 1.3, duration_s: 0}, camera_bump: {t: 2, roll_deg: 3, shift_m: [0.01, 0, 0]}}"
    )
    station, cam = make_station(s)
    names = {station.GetSystems()[i].get_name() for i in range(len(station.GetSystems()))}
    assert {"camera", "camera_bumped", "camera_x2", "camera_bumped_x2", "zoom_lens", "camera_bump"} <= names
    ctx = station.CreateDefaultContext()
    station.GetInputPort("joint_desired_state").FixValue(ctx, np.zeros(12))
    set_initial_joints(station, ctx, s.initial_q())
    for t in (0.0, 1.5, 2.5):
        ctx.SetTime(t)
        img = np.array(station.GetOutputPort("color_image").Eval(ctx).data)
        g = img[..., :3].mean(axis=2)
        labels, n = ndimage.label(g > 200)
        blobs = np.array(ndimage.center_of_mass(g, labels, range(1, n + 1)))[:, ::-1]
        uv = ground_truth.true_light_projections(s, camera_at(s, cam, t), s.initial_q())
        err = [np.min(np.linalg.norm(blobs - u, axis=1)) for u in uv]
        assert n == 5 and max(err) < 0.3, (t, err)


# --- the controller at a joint limit (fault 5) -----------------------------------------------
def test_broyden_never_commands_past_its_bounds_and_says_which_joint_was_cut():
    """A linear plant whose zero lies past the upper bound of joint a: every command stays in the
    box, the probe that would leave it goes the other way, and the cut joint is flagged."""
    J = np.array([[1.0, 0.3], [-0.2, 0.8]])
    q_star = np.array([0.3, -0.1])
    bounds = (np.array([-0.5, -0.5]), np.array([0.2, 0.5]))
    params = broyden.BroydenParams()
    state = broyden.BroydenState.initial(params)
    q = np.zeros(2)
    state = dataclasses.replace(state, q=np.array([0.19, 0.0]))  # next to the bound: the probe turns back
    q = state.q.copy()
    pressed = []
    for _ in range(20):
        state, q = broyden.broyden_step(state, J @ (q - q_star), params, bounds)
        assert np.all(q >= bounds[0]) and np.all(q <= bounds[1])
        pressed.append(state.pressed.copy())
    assert state.q[0] == pytest.approx(0.2)  # held at the face of the box
    assert pressed[-1][0] == 1.0 and pressed[-1][1] == 0.0
    assert pressed[0][0] == 0.0  # the first probe was reversed, not cut


def test_adaptive_controller_takes_the_offset_limits_from_its_input():
    ctrl = AdaptiveController(period=1.0, probe_step=np.deg2rad(2.0), max_step=np.deg2rad(8.0))
    sim = Simulator(ctrl)
    ctx = sim.get_mutable_context()
    ctrl.GetInputPort("enable").FixValue(ctx, [1.0])
    ctrl.GetInputPort("offset_limits").FixValue(ctx, [-1.0, -1.0, 0.01, 1.0])
    ctrl.GetInputPort("control_vector").FixValue(ctx, [0.1, 0.1])
    sim.AdvanceTo(0.5)
    q = ctrl.GetOutputPort("joint_offsets").Eval(ctx)
    assert q[0] == pytest.approx(-np.deg2rad(2.0))  # the probe would pass 0.01 rad: it goes the other way
    assert ctrl.GetOutputPort("at_limit").Eval(ctx) == pytest.approx([0.0, 0.0])


def _servo_supervisor(**kw):
    from test_strategy_systems import _supervisor, _to_servo

    sup, sim, ctx = _supervisor(**kw)
    _to_servo(sup, sim, ctx)
    return sup, sim, ctx


def _update(sup, sim, ctx, n, y, offsets, at_limit=(0.0, 0.0)):
    sup.GetInputPort("at_limit").FixValue(ctx, np.asarray(at_limit, float))
    sup.GetInputPort("control_vector").FixValue(ctx, np.asarray(y, float))
    sup.GetInputPort("joint_offsets").FixValue(ctx, np.asarray(offsets, float))
    sup.GetInputPort("controller_updates").FixValue(ctx, [float(n)])
    sim.AdvanceTo(sim.get_context().get_time() + 1.0 / 30.0)


def _run_until_not(sup, sim, ctx, phase_ok, seconds):
    for _ in range(int(seconds * 30)):
        sim.AdvanceTo(sim.get_context().get_time() + 1.0 / 30.0)
        if not phase_ok(sup.state(ctx)):
            return
    raise AssertionError("still waiting")


def _pinned_at_joint5(sup, sim, ctx, first=1):
    """The controller held at joint 5's upper limit for max_limit_updates updates, after a first
    update whose |y| (0.05) is the best one."""
    lim = sup._offset_limits(sup.state(ctx))
    _update(sup, sim, ctx, first, [0.05, 0.0], [0.0, 0.0])
    for n in range(first + 1, first + 1 + sup.p.max_limit_updates):
        _update(sup, sim, ctx, n, [0.2, 0.1], [lim[2], 0.1], at_limit=(1.0, 0.0))
    return lim


def test_supervisor_at_joint5s_limit_turns_joint6_half_a_turn_and_servos_again():
    sup, sim, ctx = _servo_supervisor()
    q0 = sup.state(ctx).q_servo0.copy()
    lim = _pinned_at_joint5(sup, sim, ctx)
    s = sup.state(ctx)
    assert s.servo_move == "flip" and s.phase is Phase.SERVO
    assert sup.GetOutputPort("servo_enable").Eval(ctx)[0] == 0.0  # the controller restarts afterwards
    _run_until_not(sup, sim, ctx, lambda st: st.servo_move == "flip", 15.0)
    s = sup.state(ctx)
    q = sup.GetOutputPort("joint_desired_state").Eval(ctx)[:6]
    # Half a turn about the optical ray: joint 6 half a turn, joint 5 mirrored about the pose the
    # camera was aligned at (from its limit to as far on the other side).
    at_limit = q0[4] + lim[2]
    assert q[5] == pytest.approx(q0[5] + 0.1 - np.pi) and q[4] == pytest.approx(2 * sup.p.aligned_joint5 - at_limit)
    assert puma.LIMITS_RAD[4, 0] <= q[4] < at_limit
    assert sup.GetOutputPort("servo_enable").Eval(ctx)[0] == 1.0
    new_lim = sup.GetOutputPort("offset_limits").Eval(ctx)
    assert new_lim[2] == pytest.approx(at_limit - q[4]) and new_lim[1] == pytest.approx(lim[1] - (q[5] - q0[5]))
    # The old run's count is ignored; the new run's first update (1) is taken, counted after the old.
    _update(sup, sim, ctx, 1 + sup.p.max_limit_updates, [0.3, 0.3], [0.5, 0.5])
    assert sup.GetOutputPort("joint_desired_state").Eval(ctx)[5] == pytest.approx(q[5])
    _update(sup, sim, ctx, 1, [0.01, 0.02], [-0.02, 0.01])
    rec = sup.GetOutputPort("servo_record").Eval(ctx)
    assert rec[0] == 2 + sup.p.max_limit_updates
    # Pinned again after the flip: no second flip, failed with the reason at the best pose.
    for n in range(2, 2 + sup.p.max_limit_updates):
        _update(sup, sim, ctx, n, [0.2, 0.1], [0.0, 0.0], at_limit=(1.0, 0.0))
    _run_until_not(sup, sim, ctx, lambda st: st.phase is Phase.SERVO, 15.0)
    s = sup.state(ctx)
    assert s.phase is Phase.FAILED and "goal beyond joint 5's limit" in s.reason and "other solution" in s.reason


def test_supervisor_at_joint5s_limit_fails_when_told_to():
    sup, sim, ctx = _servo_supervisor(at_joint_limit="fail")
    q_best = sup.state(ctx).move.q_to.copy()
    _pinned_at_joint5(sup, sim, ctx)
    assert sup.state(ctx).servo_move == "return"
    _run_until_not(sup, sim, ctx, lambda st: st.phase is Phase.SERVO, 15.0)
    s = sup.state(ctx)
    assert s.phase is Phase.FAILED and "goal beyond joint 5's limit" in s.reason
    assert "best |y| = 0.05" in s.reason
    # It returned to the best pose (where |y| = 0.05 was measured), inside the limits.
    assert sup.GetOutputPort("joint_desired_state").Eval(ctx)[:6] == pytest.approx(q_best)


# --- no convergence (fault 6) ------------------------------------------------------------------
def test_supervisor_out_of_updates_returns_to_the_best_pose_and_fails_with_it():
    sup, sim, ctx = _servo_supervisor(max_updates=4)
    ys = [[0.3, 0.1], [0.02, -0.01], [0.2, 0.2], [0.1, 0.1]]
    offsets = [[0.01, 0.0], [0.02, 0.03], [0.05, 0.06], [0.07, 0.08]]
    q0 = sup.state(ctx).q_servo0.copy()
    for n, (y, off) in enumerate(zip(ys, offsets, strict=True), start=1):
        _update(sup, sim, ctx, n, y, off)
    s = sup.state(ctx)
    assert s.phase is Phase.SERVO and s.servo_move == "return"
    _run_until_not(sup, sim, ctx, lambda st: st.phase is Phase.SERVO, 10.0)
    s = sup.state(ctx)
    assert s.phase is Phase.FAILED and "within 4 control updates" in s.reason
    # |y| was least (0.022) at update 2, measured at the command of update 1.
    assert s.best[0] == pytest.approx(np.hypot(0.02, 0.01))
    want = q0.copy()
    want[4:6] += offsets[0]
    assert sup.GetOutputPort("joint_desired_state").Eval(ctx)[:6] == pytest.approx(want)
    assert f"{np.degrees(want[4]):.2f}" in s.reason


def test_supervisor_budget_does_not_count_a_backtracks_measurements_again():
    """Updates that only measured again at the last defined command (the controller's
    `remeasured_updates`) are not Broyden iterations: the budget of 4 is spent at update 6 when 2
    of them were such measurements, and the reason says so."""
    sup, sim, ctx = _servo_supervisor(max_updates=4)
    sup.GetInputPort("controller_remeasured").FixValue(ctx, [0.0])
    for n in range(1, 5):
        if n == 3:
            sup.GetInputPort("controller_remeasured").FixValue(ctx, [2.0])
        _update(sup, sim, ctx, n, [0.3, 0.1], [0.01 * n, 0.0])
        assert sup.state(ctx).servo_move != "return"
    _update(sup, sim, ctx, 5, [0.3, 0.1], [0.05, 0.0])
    assert sup.state(ctx).servo_move != "return"
    _update(sup, sim, ctx, 6, [0.3, 0.1], [0.06, 0.0])
    assert sup.state(ctx).servo_move == "return"
    _run_until_not(sup, sim, ctx, lambda st: st.phase is Phase.SERVO, 10.0)
    s = sup.state(ctx)
    assert s.phase is Phase.FAILED and "within 4 control updates (2 more measured again" in s.reason


# --- whole rendered runs, at low resolution --------------------------------------------------
def _low_res_run(tmp_path, name):
    import json

    from tanview_drake.cli import main as cli

    text = (FAULTS_DIR / f"{name}.yaml").read_text() + "\n# low resolution for the test\n"
    path = tmp_path / f"{name}.yaml"
    path.write_text(text.replace("camera:\n", "camera:\n  width: 320\n  height: 240\n", 1))
    if "camera:" not in text:
        path.write_text(text + "camera: {width: 320, height: 240}\n")
    out = tmp_path / "out"
    code = cli.main(["reorient", "--scenario", str(path), "--out", str(out), "--no-replay"])
    return code, json.loads((out / "summary.json").read_text()), out


@pytest.mark.slow
def test_a_run_out_of_updates_fails_with_its_best_pose_and_writes_every_output(tmp_path):
    code, r, out = _low_res_run(tmp_path, "no_convergence")
    assert code == 1 and not r["converged"] and r["phase"] == "failed"
    assert "not converged within 5 control updates" in r["reason"] and "best |y|" in r["reason"]
    best = r["best_servo"]
    assert best is not None and np.isfinite(best["error"])
    # The arm went back to the best pose: the last command is it.
    assert np.allclose(np.asarray(best["joints_deg"])[4:6], np.asarray(r["final_joints_deg"])[4:6], atol=0.3)
    for f in ("summary.json", "initial.png", "final.png", "report.png", "scenario.yaml"):
        assert (out / f).stat().st_size > 0


def test_supervisor_turns_joint6_the_other_way_when_the_half_turn_loses_the_lights():
    sup, sim, ctx = _servo_supervisor()
    _pinned_at_joint5(sup, sim, ctx)
    q6_start = sup.state(ctx).q_servo0[5] + 0.1  # where the controller was pinned
    first = sup.state(ctx).move.q_to[5]
    sim.AdvanceTo(sim.get_context().get_time() + 0.5)
    sup.GetInputPort("light_valid").FixValue(ctx, [1.0, 1.0, 1.0, 0.0, 0.0])  # two lights lost mid-turn
    sim.AdvanceTo(sim.get_context().get_time() + 0.1)
    s = sup.state(ctx)
    assert s.servo_move == "flip" and s.move.q_to[5] == pytest.approx(2 * q6_start - first)  # the other way
    sup.GetInputPort("light_valid").FixValue(ctx, np.ones(5))  # they come back on the way
    _run_until_not(sup, sim, ctx, lambda st: st.servo_move == "flip", 20.0)
    assert sup.state(ctx).phase is Phase.SERVO and sup.GetOutputPort("servo_enable").Eval(ctx)[0] == 1.0
