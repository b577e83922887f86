"""Each strategy LeafSystem alone, through Drake contexts with FixValue (no station, no render)."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator

from tanview_drake.core import affine, puma
from tanview_drake.systems.adaptive_controller import AdaptiveController
from tanview_drake.systems.affine_estimator import FRAME_FAILED, FRAME_NONE, FRAME_READY, AffineEstimator
from tanview_drake.systems.c_evaluator import CEvaluator
from tanview_drake.systems.contour_point_measurer import ContourMeasurement
from tanview_drake.systems.phases import Phase
from tanview_drake.systems.port_types import AffineFrameValue, Projection, ServoRecord
from tanview_drake.systems.reference_view import ReferenceView
from tanview_drake.systems.reorientation_supervisor import ReorientationSupervisor, SupervisorParams
from tanview_drake.vision.contour_point import TangentMeasurement


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


RNG = np.random.default_rng(3)
POINTS = RNG.uniform(-1, 1, (5, 3))


def ortho_uv(R, scale=100.0, offset=(320.0, 240.0)):
    """Scaled orthographic camera looking along +z at points rotated by R."""
    P = POINTS @ R.T
    return scale * P[:, :2] + np.asarray(offset)


# --- AffineEstimator ------------------------------------------------------------------------
def test_affine_estimator_records_builds_and_outputs_projection():
    sweep = [(ortho_uv(rot_x(0.3) @ rot_z(a)), True) for a in np.linspace(-0.4, 0.4, 25)]
    est = AffineEstimator(5, period=1.0)
    sim = Simulator(est)
    ctx = sim.get_mutable_context()
    t = 0.0
    for uv, rec in sweep + [(ortho_uv(rot_x(0.3)), False)]:
        est.GetInputPort("light_uv").FixValue(ctx, uv.ravel())
        est.GetInputPort("light_valid").FixValue(ctx, np.ones(5))
        est.GetInputPort("recording").FixValue(ctx, [float(rec)])
        status = est.GetOutputPort("frame_status").Eval(ctx)[0]
        if rec:
            assert status == FRAME_NONE
        t += 1.0
        sim.AdvanceTo(t - 0.5)
    # One more update after recording dropped: the frame is built and Π(t) is output.
    sim.AdvanceTo(t + 0.5)
    assert est.GetOutputPort("frame_status").Eval(ctx)[0] == FRAME_READY
    assert est.GetOutputPort("projection_valid").Eval(ctx)[0] == 1.0
    p = Projection(est.GetOutputPort("projection").Eval(ctx))
    Pi = np.array([[p.pi_00, p.pi_01, p.pi_02], [p.pi_10, p.pi_11, p.pi_12]])
    o = np.array([p.o_u, p.o_v])
    np.testing.assert_array_equal(affine.pi_to_vector(Pi, o), est.GetOutputPort("projection").Eval(ctx))
    value = est.GetOutputPort("affine_frame").Eval(ctx)
    frame, msg = value.frame, value.message
    uv = ortho_uv(rot_x(0.3))
    assert np.allclose(frame.points @ Pi.T + o, uv, atol=1e-6)
    assert "sigma4/sigma3" in msg


def test_affine_estimator_reports_degenerate_sweep():
    still = ortho_uv(rot_x(0.3))
    est = AffineEstimator(5, period=1.0)
    sim = Simulator(est)
    ctx = sim.get_mutable_context()
    est.GetInputPort("light_uv").FixValue(ctx, still.ravel())
    est.GetInputPort("light_valid").FixValue(ctx, np.ones(5))
    est.GetInputPort("recording").FixValue(ctx, [1.0])
    sim.AdvanceTo(10.5)  # a "sweep" that never moved
    est.GetInputPort("recording").FixValue(ctx, [0.0])
    sim.AdvanceTo(11.5)
    assert est.GetOutputPort("frame_status").Eval(ctx)[0] == FRAME_FAILED
    assert est.GetOutputPort("projection_valid").Eval(ctx)[0] == 0.0
    msg = est.GetOutputPort("affine_frame").Eval(ctx).message
    assert "sweep" in msg or "coplanar" in msg


# --- CEvaluator -----------------------------------------------------------------------------
def _plane_at(R0, u_tangent):
    Pi0 = R0[:2, :]
    _, _, Xi0 = affine.camera_vectors(Pi0)
    return np.concatenate([Xi0, affine.tangent_vector(Pi0, u_tangent)])


@pytest.mark.parametrize("residual", ["signed", "paper"])
def test_c_evaluator_zero_at_goal_and_switches_residual(residual):
    ev = CEvaluator(residual)
    ctx = ev.CreateDefaultContext()
    R0 = rot_x(0.2)
    ev.GetInputPort("tangent_plane").FixValue(ctx, _plane_at(R0, [1.0, 0.0]))
    ev.GetInputPort("tangent_plane_valid").FixValue(ctx, [1.0])
    ev.GetInputPort("projection_valid").FixValue(ctx, [1.0])
    # At the initial view with a row-aligned tangent both functions vanish (Theorem 1).
    ev.GetInputPort("projection").FixValue(ctx, affine.pi_to_vector(R0[:2, :], np.zeros(2)))
    assert np.allclose(ev.GetOutputPort("c_functions").Eval(ctx), 0.0, atol=1e-12)
    # Elsewhere they do not, and control_vector is the configured pair.
    R = rot_z(0.3) @ rot_x(0.5) @ R0
    ev.GetInputPort("projection").FixValue(ctx, affine.pi_to_vector(R[:2, :], np.zeros(2)))
    C = ev.GetOutputPort("c_functions").Eval(ctx)
    s = ev.GetOutputPort("signed_residuals").Eval(ctx)
    assert np.all(C > 1e-4)
    assert np.allclose(C, s**2)
    y = ev.GetOutputPort("control_vector").Eval(ctx)
    assert np.allclose(y, s if residual == "signed" else C)
    assert ev.GetOutputPort("control_valid").Eval(ctx)[0] == 1.0


def test_c_evaluator_invalid_inputs_give_nan_not_zero():
    ev = CEvaluator("signed")
    ctx = ev.CreateDefaultContext()
    ev.GetInputPort("tangent_plane").FixValue(ctx, np.full(6, np.nan))
    ev.GetInputPort("tangent_plane_valid").FixValue(ctx, [0.0])
    ev.GetInputPort("projection_valid").FixValue(ctx, [0.0])
    ev.GetInputPort("projection").FixValue(ctx, np.zeros(8))
    assert np.all(np.isnan(ev.GetOutputPort("control_vector").Eval(ctx)))
    assert ev.GetOutputPort("control_valid").Eval(ctx)[0] == 0.0


# --- AdaptiveController ---------------------------------------------------------------------
def test_controller_sees_only_the_control_vector_enable_and_its_own_joint_limits():
    ctrl = AdaptiveController()
    names = sorted(ctrl.get_input_port(i).get_name() for i in range(ctrl.num_input_ports()))
    assert names == ["control_vector", "enable", "initial_jacobian", "offset_limits"]


def test_controller_converges_on_a_plant_it_does_not_know():
    """A 1 Hz loop closed through a fake 'camera': y = f(q) with a Jacobian unknown to it."""
    A = np.array([[1.2, 0.5], [-0.4, 0.9]])
    goal = np.deg2rad([3.0, -7.0])
    f = lambda q: A @ (q - goal) + 0.2 * np.sin(q - goal) ** 2  # noqa: E731
    ctrl = AdaptiveController(period=1.0)
    sim = Simulator(ctrl)
    ctx = sim.get_mutable_context()
    ctrl.GetInputPort("enable").FixValue(ctx, [1.0])
    q = np.zeros(2)
    for k in range(15):
        ctrl.GetInputPort("control_vector").FixValue(ctx, f(q))
        sim.AdvanceTo(k + 0.5)
        q = ctrl.GetOutputPort("joint_offsets").Eval(ctx).copy()
        step = ctrl.GetOutputPort("step").Eval(ctx)
        assert np.linalg.norm(step) <= np.deg2rad(8.0) + 1e-12
    assert np.linalg.norm(f(q)) < 1e-6
    assert ctrl.GetOutputPort("controller_updates").Eval(ctx)[0] == 15
    J = ctrl.GetOutputPort("jacobian").Eval(ctx).reshape(2, 2)
    assert np.allclose(J, A, atol=0.15)
    assert ctrl.GetOutputPort("condition_number").Eval(ctx)[0] < 10


def test_controller_restarts_with_no_prior_jacobian_on_enable():
    ctrl = AdaptiveController(period=1.0)
    sim = Simulator(ctrl)
    ctx = sim.get_mutable_context()
    ctrl.GetInputPort("control_vector").FixValue(ctx, [0.1, 0.2])
    ctrl.GetInputPort("enable").FixValue(ctx, [1.0])
    sim.AdvanceTo(2.5)
    assert ctrl.GetOutputPort("controller_updates").Eval(ctx)[0] == 3
    ctrl.GetInputPort("enable").FixValue(ctx, [0.0])
    sim.AdvanceTo(4.5)
    # Disabled: no updates, and the count is 0, so a new run's first update is told from the old
    # run's count (a warm round of Steps 4-8 may end at its first update).
    assert ctrl.GetOutputPort("controller_updates").Eval(ctx)[0] == 0
    ctrl.GetInputPort("enable").FixValue(ctx, [1.0])
    sim.AdvanceTo(5.5)
    assert ctrl.GetOutputPort("controller_updates").Eval(ctx)[0] == 1
    assert np.all(np.isnan(ctrl.GetOutputPort("jacobian").Eval(ctx)))  # probing again


# --- ReorientationSupervisor ----------------------------------------------------------------
Q_HOME = np.deg2rad([0, 90, -90, 0, 75, 0])


def _supervisor(**kw):
    params = SupervisorParams(q_home=Q_HOME, n_lights=5, joint_limits=puma.LIMITS_RAD.copy(), settle=0.1, **kw)
    sup = ReorientationSupervisor(params)
    sim = Simulator(sup)
    ctx = sim.get_mutable_context()
    fix = sup.GetInputPort
    fix("start").FixValue(ctx, [1.0])
    fix("light_uv").FixValue(ctx, ortho_uv(np.eye(3)).ravel())
    fix("light_valid").FixValue(ctx, np.ones(5))
    fix("projection").FixValue(ctx, np.zeros(8))
    fix("projection_valid").FixValue(ctx, [0.0])
    fix("frame_status").FixValue(ctx, [FRAME_NONE])
    fix("affine_frame").FixValue(ctx, AbstractValue.Make(AffineFrameValue()))
    fix("control_vector").FixValue(ctx, [np.nan, np.nan])
    fix("joint_offsets").FixValue(ctx, np.zeros(2))
    fix("controller_updates").FixValue(ctx, [0.0])
    fix("contour_measurement").FixValue(ctx, AbstractValue.Make(ContourMeasurement()))
    fix("reference_view").FixValue(ctx, AbstractValue.Make(ReferenceView()))
    return sup, sim, ctx


def _phase(sup, ctx) -> Phase:
    return Phase.from_code(sup.GetOutputPort("phase").Eval(ctx)[0])


def _step(sim, dt=1.0 / 30.0):
    sim.AdvanceTo(sim.get_context().get_time() + dt)


def test_supervisor_sweeps_joint4_smoothly_while_recording_then_builds_the_frame():
    sup, sim, ctx = _supervisor()
    q4, rec, phases = [], [], []
    for k in range(100):
        sim.AdvanceTo(k / 30.0)
        q4.append(sup.GetOutputPort("joint_desired_state").Eval(ctx)[3])
        rec.append(sup.GetOutputPort("recording").Eval(ctx)[0])
        if not phases or phases[-1] is not _phase(sup, ctx):
            phases.append(_phase(sup, ctx))
    q4 = np.degrees(q4)
    assert q4.max() == pytest.approx(20.0, abs=0.5) and q4.min() == pytest.approx(-20.0, abs=0.5)
    assert np.max(np.abs(np.diff(q4))) < 3.0  # blended, not jumping
    assert max(rec) == 1.0 and rec[-1] == 0.0
    assert phases == [Phase.SWEEP, Phase.SETTLE, Phase.BUILD_FRAME]  # lights held from the first frame
    sup.GetInputPort("frame_status").FixValue(ctx, [FRAME_FAILED])
    sup.GetInputPort("affine_frame").FixValue(ctx, AbstractValue.Make(AffineFrameValue(None, "lights coplanar")))
    sim.AdvanceTo(sim.get_context().get_time() + 0.1)
    state = sup.state(ctx)
    assert state.phase is Phase.FAILED and "coplanar" in state.reason


def test_supervisor_waits_for_start_and_gives_up_after_its_timeout():
    sup, sim, ctx = _supervisor(start_timeout=1.0)
    sup.GetInputPort("start").FixValue(ctx, [0.0])
    sim.AdvanceTo(0.9)
    assert _phase(sup, ctx) is Phase.INIT
    assert sup.GetOutputPort("joint_desired_state").Eval(ctx)[:6] == pytest.approx(Q_HOME)
    sim.AdvanceTo(1.2)
    assert _phase(sup, ctx) is Phase.FAILED and "no start" in sup.state(ctx).reason


def test_supervisor_starts_the_sweep_only_after_start():
    sup, sim, ctx = _supervisor()
    sup.GetInputPort("start").FixValue(ctx, [0.0])
    sim.AdvanceTo(0.5)
    assert _phase(sup, ctx) is Phase.INIT
    sup.GetInputPort("start").FixValue(ctx, [1.0])
    sim.AdvanceTo(0.6)
    assert _phase(sup, ctx) is Phase.SWEEP


def test_supervisor_refuses_a_sweep_past_the_joint_limits():
    sup, sim, ctx = _supervisor(sweep_amplitude=np.deg2rad(150.0))
    sim.AdvanceTo(0.2)
    state = sup.state(ctx)
    assert state.phase is Phase.FAILED and "limit" in state.reason


def test_supervisor_has_no_ground_truth_or_image_inputs():
    sup, _, _ = _supervisor()
    names = {sup.get_input_port(i).get_name() for i in range(sup.num_input_ports())}
    assert not names & {"plant_state", "body_poses", "query_object", "color_image"}


def _tangent_measurement(tangent=(1.0, 0.0)):
    t = np.asarray(tangent, float)
    return ContourMeasurement(
        TangentMeasurement(np.array([320.0, 200.0]), t / np.linalg.norm(t), 0.0, 0.01, 0.1, "head_top")
    )


def _to_servo(sup, sim, ctx):
    """Steps 1-3 with FixValue: a frame, an ideal orthographic Π(t0) and a measured tangent."""
    for _ in range(400):
        ph = _phase(sup, ctx)
        if ph is Phase.BUILD_FRAME:
            sup.GetInputPort("frame_status").FixValue(ctx, [FRAME_READY])
        if ph is Phase.MEASURE_TANGENT:
            assert sup.GetOutputPort("measure_request").Eval(ctx)[0] == 1.0
            sup.GetInputPort("projection").FixValue(ctx, affine.pi_to_vector(rot_x(0.3)[:2, :], np.zeros(2)))
            sup.GetInputPort("projection_valid").FixValue(ctx, [1.0])
            sup.GetInputPort("contour_measurement").FixValue(ctx, AbstractValue.Make(_tangent_measurement((1, 0.5))))
        if ph is Phase.SERVO:
            return
        _step(sim)
    raise AssertionError(f"never reached servo (phase {_phase(sup, ctx)})")


def _control_update(sup, sim, ctx, n, y, offsets=(0.0, 0.0)):
    sup.GetInputPort("control_vector").FixValue(ctx, np.asarray(y, float))
    sup.GetInputPort("joint_offsets").FixValue(ctx, np.asarray(offsets, float))
    sup.GetInputPort("controller_updates").FixValue(ctx, [float(n)])
    _step(sim)


def test_supervisor_step3_sets_the_tangent_plane_from_the_measurement():
    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    plane = sup.GetOutputPort("tangent_plane").Eval(ctx)
    Pi0 = rot_x(0.3)[:2, :]
    assert plane[3:] == pytest.approx(affine.tangent_vector(Pi0, np.array([1, 0.5]) / np.hypot(1, 0.5)))
    assert sup.GetOutputPort("tangent_plane_valid").Eval(ctx)[0] == 1.0
    assert sup.GetOutputPort("servo_enable").Eval(ctx)[0] == 1.0
    assert sup.GetOutputPort("measure_request").Eval(ctx)[0] == 0.0
    assert sup.GetOutputPort("tangent_fit").Eval(ctx)["point_px"] == [320.0, 200.0]


def test_supervisor_step3_fails_with_the_measurers_reason():
    sup, sim, ctx = _supervisor()
    for _ in range(200):
        if _phase(sup, ctx) is Phase.BUILD_FRAME:
            sup.GetInputPort("frame_status").FixValue(ctx, [FRAME_READY])
            sup.GetInputPort("contour_measurement").FixValue(
                ctx, AbstractValue.Make(ContourMeasurement(failure="contour tangent: no object silhouette"))
            )
        if _phase(sup, ctx) is Phase.FAILED:
            break
        _step(sim)
    assert "no object silhouette" in sup.state(ctx).reason


def _until_servo_ends(sup, sim, ctx, seconds=10.0):
    """A failing servo first returns to its best pose (issue 14): step until it has left SERVO."""
    for _ in range(int(30 * seconds)):
        if _phase(sup, ctx) is not Phase.SERVO:
            return
        _step(sim)


def test_servo_fails_when_the_controller_keeps_commanding_past_a_joint_limit():
    sup, sim, ctx = _supervisor(at_joint_limit="fail")
    _to_servo(sup, sim, ctx)
    past = puma.LIMITS_RAD[4, 1] - Q_HOME[4] + 0.2  # joint 5 beyond its upper limit
    hits = sup.p.max_limit_updates
    for n in range(1, hits):
        _control_update(sup, sim, ctx, n, [0.1, 0.1], [past, 0.0])
        assert _phase(sup, ctx) is Phase.SERVO
        # The command is clipped inside the limit, not sent past it.
        assert sup.GetOutputPort("servo_record").Eval(ctx)[4] <= puma.LIMITS_RAD[4, 1]
    _control_update(sup, sim, ctx, hits, [0.1, 0.1], [past, 0.0])
    _until_servo_ends(sup, sim, ctx)
    assert _phase(sup, ctx) is Phase.FAILED and "goal beyond joint 5's limit" in sup.state(ctx).reason


def test_servo_limit_counter_restarts_when_a_command_is_inside_the_limits():
    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    past = puma.LIMITS_RAD[4, 1] - Q_HOME[4] + 0.2
    n = 0
    for _ in range(2):
        for off in [past] * (sup.p.max_limit_updates - 1) + [0.0]:
            n += 1
            _control_update(sup, sim, ctx, n, [0.1, 0.1], [off, 0.0])
    assert _phase(sup, ctx) is Phase.SERVO


def test_servo_fails_when_the_control_vector_stays_undefined():
    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    for n in range(1, sup.p.max_undefined_updates):
        _control_update(sup, sim, ctx, n, [np.nan, np.nan])
        assert _phase(sup, ctx) is Phase.SERVO
    _control_update(sup, sim, ctx, sup.p.max_undefined_updates, [np.nan, np.nan])
    assert _phase(sup, ctx) is Phase.FAILED and "undefined" in sup.state(ctx).reason


def test_servo_fails_when_the_update_budget_is_used_up():
    sup, sim, ctx = _supervisor(max_updates=4)
    _to_servo(sup, sim, ctx)
    for n in range(1, 4):
        _control_update(sup, sim, ctx, n, [0.1, -0.1])
        assert _phase(sup, ctx) is Phase.SERVO
    _control_update(sup, sim, ctx, 4, [0.1, -0.1])
    _until_servo_ends(sup, sim, ctx)
    assert _phase(sup, ctx) is Phase.FAILED and "within 4 control updates" in sup.state(ctx).reason


def test_servo_records_each_control_update_once():
    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    _control_update(sup, sim, ctx, 1, [0.2, -0.1], [0.01, 0.02])
    rec = ServoRecord(sup.GetOutputPort("servo_record").Eval(ctx).copy())
    assert (rec.update, rec.y1, rec.y2) == (1.0, 0.2, -0.1)
    assert (rec.q5, rec.q6) == pytest.approx((Q_HOME[4] + 0.01, Q_HOME[5] + 0.02))
    _step(sim)  # no new update: the record stays
    assert sup.GetOutputPort("servo_record").Eval(ctx)[0] == 1.0


def test_step8_restores_the_view_probes_then_final():
    """Step 8 on a synthetic Procrustes residual: the lights deform (not rigidly in the image) in
    proportion to the joint-4 command's distance from q4*, so the residual's minimum is at q4*."""
    sup, sim, ctx = _supervisor()
    _to_servo(sup, sim, ctx)
    uv0 = ortho_uv(np.eye(3))
    q4_star = np.deg2rad(-7.3)
    _control_update(sup, sim, ctx, 1, [1e-4, 1e-4])
    _control_update(sup, sim, ctx, 2, [1e-4, 1e-4])
    assert _phase(sup, ctx) is Phase.RESTORE_VIEW
    tags = []
    for _ in range(30 * 40):
        q4 = sup.GetOutputPort("joint_desired_state").Eval(ctx)[3]
        uv = uv0.copy()
        uv[:, 0] = 320.0 + (uv0[:, 0] - 320.0) * (1.0 + 0.5 * abs(q4 - q4_star))  # stretch along u only
        sup.GetInputPort("light_uv").FixValue(ctx, uv.ravel())
        _step(sim)
        tag = sup.state(ctx).tag
        if not tags or tags[-1] != tag:
            tags.append(tag)
        if _phase(sup, ctx) is not Phase.RESTORE_VIEW:
            break
    assert _phase(sup, ctx) is Phase.DONE, sup.state(ctx).reason
    # The step commanded by the converging update is kept, not dropped: it is the first probe's
    # move (measured once it has ended), so Step 8 shows probes, then the final move.
    assert tags == ["probe", "final"]
    step8 = sup.state(ctx).step8
    assert 3 <= step8["probes"] <= 6
    assert step8["q4"] == pytest.approx(q4_star, abs=np.deg2rad(0.3))
    assert step8["q4_restored"] == pytest.approx(step8["q4"])
    assert sup.GetOutputPort("done").Eval(ctx)[0] == 1.0


def test_accuracy_runs_take_t0_from_the_reference_view():
    sup, sim, ctx = _supervisor(use_reference_view=True)
    ref_uv = ortho_uv(rot_x(0.2))
    sup.GetInputPort("reference_view").FixValue(
        ctx, AbstractValue.Make(ReferenceView(ref_uv, _tangent_measurement((1.0, 0.0))))
    )
    est = AffineEstimator(5, period=1.0)
    value = _built_frame(est, est.CreateDefaultContext())
    sup.GetInputPort("affine_frame").FixValue(ctx, AbstractValue.Make(value))
    for _ in range(400):
        if _phase(sup, ctx) is Phase.BUILD_FRAME:
            sup.GetInputPort("frame_status").FixValue(ctx, [FRAME_READY])
        assert sup.GetOutputPort("measure_request").Eval(ctx)[0] == 0.0  # Step 3 does not measure
        if _phase(sup, ctx) is Phase.SERVO:
            break
        _step(sim)
    assert _phase(sup, ctx) is Phase.SERVO
    assert sup.state(ctx).uv0 == pytest.approx(ref_uv)
    Pi0, _ = affine.projection_matrix(value.frame.points, ref_uv, np.ones(5, bool))
    assert sup.GetOutputPort("tangent_plane").Eval(ctx)[3:] == pytest.approx(affine.tangent_vector(Pi0, [1.0, 0.0]))


def test_accuracy_runs_fail_when_the_reference_view_could_not_be_measured():
    sup, sim, ctx = _supervisor(use_reference_view=True)
    sup.GetInputPort("start").FixValue(ctx, [0.0])
    sup.GetInputPort("reference_view").FixValue(
        ctx, AbstractValue.Make(ReferenceView(None, ContourMeasurement(failure="contour tangent: not smooth")))
    )
    sim.AdvanceTo(0.1)
    assert _phase(sup, ctx) is Phase.FAILED and "not smooth" in sup.state(ctx).reason


def _built_frame(est, ctx):
    """An affine frame from a synthetic joint-4 sweep (as in the estimator's own test)."""
    sim = Simulator(est, ctx)
    ctx = sim.get_mutable_context()
    est.GetInputPort("light_valid").FixValue(ctx, np.ones(5))
    t = 0.0
    for a in np.linspace(-0.4, 0.4, 25):
        est.GetInputPort("light_uv").FixValue(ctx, ortho_uv(rot_x(0.3) @ rot_z(a)).ravel())
        est.GetInputPort("recording").FixValue(ctx, [1.0])
        t += 1.0
        sim.AdvanceTo(t - 0.5)
    est.GetInputPort("recording").FixValue(ctx, [0.0])
    sim.AdvanceTo(t + 1.5)
    value = est.GetOutputPort("affine_frame").Eval(ctx)
    assert value.frame is not None, value.message
    return value


def test_controller_given_a_jacobian_servos_at_once_without_it_probes():
    """`initial_jacobian` (a later round of Steps 4-8): the first update is the Newton step on
    it; NaN (or ill-conditioned), the first update is an exploratory probe of one joint."""
    J = np.array([[1.2, 0.5], [-0.4, 0.9]])
    y = np.array([0.02, -0.01])

    def first_update(given):
        ctrl = AdaptiveController()
        sim = Simulator(ctrl)
        ctx = sim.get_mutable_context()
        ctrl.GetInputPort("enable").FixValue(ctx, [1.0])
        ctrl.GetInputPort("control_vector").FixValue(ctx, y)
        ctrl.GetInputPort("initial_jacobian").FixValue(ctx, np.asarray(given, float))
        sim.AdvanceTo(0.5)
        return ctrl, ctx

    ctrl, ctx = first_update(J.ravel())
    assert ctrl.GetOutputPort("joint_offsets").Eval(ctx) == pytest.approx(-np.linalg.solve(J, y))
    assert ctrl.GetOutputPort("jacobian").Eval(ctx) == pytest.approx(J.ravel())
    for given in (np.full(4, np.nan), [1.0, 1.0, 1.0, 1.0 + 1e-9]):
        ctrl, ctx = first_update(given)
        q = ctrl.GetOutputPort("joint_offsets").Eval(ctx)
        assert np.count_nonzero(np.abs(q) > 1e-12) == 1
        assert np.abs(q).max() == pytest.approx(ctrl.params.probe_step)
