"""Each strategy LeafSystem alone, through Drake contexts with FixValue (no station, no render)."""
import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageRgba8U

from tanview_drake.core import affine
from tanview_drake.systems.adaptive_controller import AdaptiveController
from tanview_drake.systems.affine_estimator import FRAME_FAILED, FRAME_NONE, FRAME_READY, AffineEstimator
from tanview_drake.systems.c_evaluator import CEvaluator
from tanview_drake.systems.port_types import AffineFrameValue, Projection
from tanview_drake.systems.reorientation_supervisor import (PHASE_CODE, ReorientationSupervisor, SupervisorParams,
                                                    procrustes_minimum)
from tanview_drake.core import puma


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
    assert np.allclose(C, s ** 2)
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
def test_controller_sees_only_the_control_vector_and_enable():
    ctrl = AdaptiveController()
    names = sorted(ctrl.get_input_port(i).get_name() for i in range(ctrl.num_input_ports()))
    assert names == ["control_vector", "enable"]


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
    assert ctrl.GetOutputPort("controller_updates").Eval(ctx)[0] == 3  # disabled: no updates
    ctrl.GetInputPort("enable").FixValue(ctx, [1.0])
    sim.AdvanceTo(5.5)
    assert ctrl.GetOutputPort("controller_updates").Eval(ctx)[0] == 1
    assert np.all(np.isnan(ctrl.GetOutputPort("jacobian").Eval(ctx)))  # probing again


# --- ReorientationSupervisor ----------------------------------------------------------------
def _supervisor(**kw):
    params = SupervisorParams(q_home=np.deg2rad([0, 90, -90, 0, 75, 0]), n_lights=5,
                              joint_limits=puma.LIMITS_RAD.copy(), settle=0.1, **kw)
    sup = ReorientationSupervisor(params)
    sim = Simulator(sup)
    ctx = sim.get_mutable_context()
    fix = sup.GetInputPort
    fix("light_uv").FixValue(ctx, ortho_uv(np.eye(3)).ravel())
    fix("light_valid").FixValue(ctx, np.ones(5))
    fix("projection").FixValue(ctx, np.zeros(8))
    fix("projection_valid").FixValue(ctx, [0.0])
    fix("frame_status").FixValue(ctx, [FRAME_NONE])
    fix("affine_frame").FixValue(ctx, AbstractValue.Make(AffineFrameValue()))
    fix("control_vector").FixValue(ctx, [np.nan, np.nan])
    fix("joint_offsets").FixValue(ctx, np.zeros(2))
    fix("controller_updates").FixValue(ctx, [0.0])
    fix("color_image").FixValue(ctx, ImageRgba8U(64, 48))
    return sup, sim, ctx


def test_supervisor_sweeps_joint4_smoothly_while_recording_then_builds_the_frame():
    sup, sim, ctx = _supervisor()
    q4, rec = [], []
    for k in range(100):
        sim.AdvanceTo(k / 30.0)
        q4.append(sup.GetOutputPort("joint_desired_state").Eval(ctx)[3])
        rec.append(sup.GetOutputPort("recording").Eval(ctx)[0])
    q4 = np.degrees(q4)
    assert q4.max() == pytest.approx(20.0, abs=0.5) and q4.min() == pytest.approx(-20.0, abs=0.5)
    assert np.max(np.abs(np.diff(q4))) < 3.0  # blended, not jumping
    assert max(rec) == 1.0 and rec[-1] == 0.0
    assert sup.GetOutputPort("phase").Eval(ctx)[0] == PHASE_CODE["build_frame"]
    sup.GetInputPort("frame_status").FixValue(ctx, [FRAME_FAILED])
    sup.GetInputPort("affine_frame").FixValue(ctx, AbstractValue.Make(AffineFrameValue(None, "lights coplanar")))
    sim.AdvanceTo(sim.get_context().get_time() + 0.1)
    state = sup.GetOutputPort("supervisor_state").Eval(ctx)
    assert state.phase == "failed" and "coplanar" in state.reason
    assert [p[0] for p in state.log][:4] == ["init", "sweep", "settle", "build_frame"]


def test_supervisor_refuses_a_sweep_past_the_joint_limits():
    sup, sim, ctx = _supervisor(sweep_amplitude=np.deg2rad(150.0))
    sim.AdvanceTo(0.2)
    state = sup.GetOutputPort("supervisor_state").Eval(ctx)
    assert state.phase == "failed" and "limit" in state.reason


def test_procrustes_minimum_cancels_direction_lag():
    q = np.linspace(-0.5, 0.5, 61)
    lag = 0.03
    up = [("up", qi, abs(qi - lag - 0.1) + 0.01) for qi in q]
    down = [("down", qi, abs(qi + lag - 0.1) + 0.01) for qi in q[::-1]]
    best = procrustes_minimum(up + down)
    assert best["q4"] == pytest.approx(0.1, abs=0.01)
    assert procrustes_minimum([("up", qi, qi) for qi in q]) is None  # minimum at the range end
