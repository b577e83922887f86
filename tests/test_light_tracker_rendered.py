"""The LightTracker on the station's rendered images (320x240): identities survive a wrist motion,
and a light that goes behind the object is reported invalid while hidden and re-acquired, with its
own identity, when it comes back.

Timing of the logs. Both VectorLogSinks publish every 1/30 s, at the tracker's update times t_k,
and a publish at t_k happens before the discrete updates at t_k. So the plant state logged at t_k
is the one the camera renders for the tracker update at t_k, and that update's result is what the
tracker log holds at t_{k+1}: pair tracker sample k+1 with plant sample k.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from tanview_drake.core import puma
from tanview_drake.evaluation import ground_truth
from tanview_drake.experiments import render
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import camera_model, make_station
from tanview_drake.systems.light_tracker import LightTracker

W, H = 320, 240
FPS = 30.0
MAX_ERR_PX = 1.0


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(data=f"camera: {{width: {W}, height: {H}, fps: {FPS}}}")


# ------------------------------------------------------------------------------------------------
# Running the station + tracker along a joint trajectory
# ------------------------------------------------------------------------------------------------
def hermite(q_of_t, t_end, dt=0.02):
    """Desired-state trajectory (q, v) from a function returning (q, qdot) at t."""
    ts = np.arange(0.0, t_end + 0.5 * dt, dt)
    qs, vs = zip(*(q_of_t(t) for t in ts), strict=False)
    return PiecewisePolynomial.CubicHermite(ts, np.array(qs).T, np.array(vs).T)


def run_tracked(s, traj, t_end):
    """Simulate station + tracker (wired as render.tracked_station) following `traj`. Returns
    (q[k], uv[k], valid[k]) with the tracker sample already paired with the plant sample it saw."""
    builder = DiagramBuilder()
    station, cam = make_station(s)
    builder.AddSystem(station)
    n = len(s.end_effector.lights)
    tracker = builder.AddSystem(LightTracker(n, period=1.0 / FPS, expected_size=(W, H)))
    source = builder.AddSystem(TrajectorySource(traj, output_derivative_order=1))
    builder.Connect(source.get_output_port(), station.GetInputPort("joint_desired_state"))
    builder.Connect(station.GetOutputPort("color_image"), tracker.GetInputPort("color_image"))
    logs = {}
    for name, port in (
        ("uv", tracker.GetOutputPort("light_uv")),
        ("valid", tracker.GetOutputPort("light_valid")),
        ("x", station.GetOutputPort("plant_state")),
    ):
        logs[name] = builder.AddSystem(VectorLogSink(port.size(), 1.0 / FPS))
        builder.Connect(port, logs[name].get_input_port())
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    plant = station.GetSubsystemByName("plant")
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    plant.SetPositions(pctx, traj.value(0.0).ravel())
    plant.SetVelocities(pctx, traj.EvalDerivative(0.0, 1).ravel())
    sim = Simulator(diagram, ctx)
    sim.AdvanceTo(t_end + 1.5 / FPS)
    data = {k: v.FindLog(ctx).data().T for k, v in logs.items()}
    times = logs["x"].FindLog(ctx).sample_times()
    np.testing.assert_allclose(times, logs["uv"].FindLog(ctx).sample_times())
    np.testing.assert_allclose(np.diff(times), 1.0 / FPS, atol=1e-9)
    q = data["x"][:-1, :6]
    uv = data["uv"][1:].reshape(-1, n, 2)
    valid = data["valid"][1:] > 0.5
    assert len(q) >= FPS * t_end
    return cam, q, uv, valid


def identity_map(s, cam, q, uv, valid):
    """Tracker identity -> true light, from the first frame with every light valid."""
    first = int(np.argmax(valid.all(axis=1)))
    assert valid[first].all(), "tracker never saw all lights"
    truth = ground_truth.true_light_projections(s, cam, q[first])
    return first, np.array(render.match_to_truth(uv[first], truth))


def errors_vs_truth(s, cam, q, uv, ident):
    """err[k, i]: distance of tracker light i to its true light; nearest[k, i]: index of the true
    light nearest to it (NaN rows for invalid lights give NaN / -1)."""
    err = np.full(uv.shape[:2], np.nan)
    nearest = -np.ones(uv.shape[:2], int)
    for k in range(len(q)):
        truth = ground_truth.true_light_projections(s, cam, q[k])
        err[k] = np.linalg.norm(uv[k] - truth[ident], axis=1)
        ok = np.all(np.isfinite(uv[k]), axis=1)
        d = np.linalg.norm(uv[k][:, None] - truth[None], axis=2)
        nearest[k, ok] = np.argmin(d[ok], axis=1)
    return err, nearest


# ------------------------------------------------------------------------------------------------
# 1. Identities over a 2 s wrist motion
# ------------------------------------------------------------------------------------------------
def test_identities_preserved_over_wrist_motion(scenario):
    s = scenario
    # About joint 5 = 85 deg (the initial pose plus 10 deg): +/-10 deg on joints 5 and 6 over 2 s.
    # Around the initial 75 deg instead, joint 5 below ~70 deg brings true lights 0 and 4 within
    # a few pixels of each other (their blobs merge and the tracker rightly drops both); about
    # 85 deg no two lights come closer than ~18 px at 320x240, so every light must stay valid and
    # on its own true light throughout.
    q_c = s.initial_q()
    q_c[4] += np.deg2rad(10.0)
    amp, w, t_end = np.deg2rad(10.0), np.pi, 2.0

    def q_of_t(t):
        q, v = q_c.copy(), np.zeros(6)
        q[4] += amp * np.sin(w * t)
        v[4] = amp * w * np.cos(w * t)
        q[5] += amp * np.sin(w * t + 0.5)
        v[5] = amp * w * np.cos(w * t + 0.5)
        return q, v

    for t in np.linspace(0, t_end, 50):
        assert puma.within_limits(q_of_t(t)[0]).all()
    cam, q, uv, valid = run_tracked(s, hermite(q_of_t, t_end), t_end)

    # the arm did the motion
    swing = np.degrees(q.max(axis=0) - q.min(axis=0))
    assert swing[4] > 18 and swing[5] > 18 and np.all(swing[:4] < 0.1), swing

    first, ident = identity_map(s, cam, q, uv, valid)
    assert first == 0, "tracker did not initialise on the first frame"
    err, nearest = errors_vs_truth(s, cam, q, uv, ident)
    # every valid light stays on the same true light, within 1 px
    ok = valid
    assert np.all(nearest[ok] == np.broadcast_to(ident, nearest.shape)[ok])
    assert np.nanmax(np.where(ok, err, np.nan)) < MAX_ERR_PX, np.nanmax(np.where(ok, err, np.nan))
    # invalid lights report NaN, valid ones finite
    assert np.all(np.isfinite(uv[ok])) and np.all(np.isnan(uv[~ok]))
    # and with this motion no light is lost for long: the forearm grazes one light's rim for a few
    # frames (its centroid then 0.3-0.4 px off at this resolution), where the tracker rightly
    # drops it (issue 10: a cut light is flagged, never reported with a biased centroid)
    assert valid.mean(axis=0).min() > 0.8, np.argwhere(~valid)[:10]


# ------------------------------------------------------------------------------------------------
# 2. A light hidden by the object
# ------------------------------------------------------------------------------------------------
def ray_hits_ellipsoid(origin, dirs, t_max, centre, R, semi_axes):
    """Rays origin + t dirs[i], 0 < t < t_max[i]: does ray i meet the ellipsoid (world centre,
    world-from-ellipsoid rotation R, semi-axes)? Vectorised over the rays."""
    abc = np.asarray(semi_axes, float)
    o = (R.T @ (origin - centre)) / abc
    d = (dirs @ R) / abc
    a = np.einsum("ij,ij->i", d, d)
    b = 2.0 * (d @ o)
    c = o @ o - 1.0
    disc = b * b - 4.0 * a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    t1, t2 = (-b - root) / (2 * a), (-b + root) / (2 * a)
    return (disc >= 0) & (((t1 > 0) & (t1 < t_max)) | ((t1 <= 0) & (t2 > 0)))


def ray_segment_distance(origin, dirs, t_max, a, b):
    """Distance between each ray segment origin + t dirs[i] (0 <= t <= t_max[i], unit dirs) and the
    segment a-b (closest points of two segments, by alternating clamped projections)."""
    u = b - a
    uu = u @ u
    r = origin - a
    du = dirs @ u
    t = np.zeros(len(dirs))
    s = np.zeros(len(dirs))
    for _ in range(8):
        s = np.clip((r @ u + t * du) / uu, 0.0, 1.0) if uu > 0 else np.zeros(len(dirs))
        t = np.clip(s * du - dirs @ r, 0.0, t_max)
    p = origin + t[:, None] * dirs
    return np.linalg.norm(p - (a + s[:, None] * u), axis=1)


def hidden_fractions(s, cam, q, n_rim=12):
    """Per light: the fraction of rays from the camera (to its centre and to n_rim points of its
    outline) blocked by the object (body and head ellipsoids), and by the arm (the forearm, link 4,
    a cylinder of radius 0.04 along joint 4's axis, and the 0.04 wrist sphere, as capsules of
    radius 0.045). The arm matters: at the initial pose it hides light 3 for most joint-4 angles
    from ~30 to ~120 deg."""
    e = s.end_effector
    c = cam.X_WC.translation()
    T = ground_truth.object_pose(s, q)
    R, p_O = T[:3, :3], T[:3, 3]
    ellipsoids = [(p_O, e.body_semi_axes), (p_O + R @ [0.0, 0.0, e.head_center_z], e.head_semi_axes)]
    T3, T6 = puma.dh_forward_kinematics(q, 3), puma.dh_forward_kinematics(q, 6)
    capsules = [(T3[:3, 3], T3[:3, 3] + puma.DH_D[3] * T3[:3, 2], 0.045), (T6[:3, 3], T6[:3, 3], 0.045)]
    th = np.linspace(0.0, 2 * np.pi, n_rim, endpoint=False)
    by_object, by_arm = [], []
    for L in ground_truth.light_positions(s, q):
        d0 = (L - c) / np.linalg.norm(L - c)
        ex = np.cross(d0, [1.0, 0.0, 0.0])
        ex /= np.linalg.norm(ex)
        ey = np.cross(d0, ex)
        pts = np.vstack([L, L + e.light_radius * (np.outer(np.cos(th), ex) + np.outer(np.sin(th), ey))])
        dirs = pts - c
        t_max = np.linalg.norm(dirs, axis=1)
        dirs /= t_max[:, None]
        hit = np.zeros(len(pts), bool)
        for centre, axes in ellipsoids:
            hit |= ray_hits_ellipsoid(c, dirs, t_max, centre, R, axes)
        arm = np.zeros(len(pts), bool)
        for a, b, rad in capsules:
            arm |= ray_segment_distance(c, dirs, t_max, a, b) < rad
        by_object.append(hit.mean())
        by_arm.append(arm.mean())
    return np.array(by_object), np.array(by_arm)


def test_ray_helpers():
    # unit sphere at 5 m along x, rays from the origin
    dirs = np.array([[1.0, 0, 0], [1.0, 0.3, 0], [-1.0, 0, 0]])
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    hit = ray_hits_ellipsoid(
        np.zeros(3), dirs, np.array([10.0, 10.0, 10.0]), np.array([5.0, 0, 0]), np.eye(3), [1.0, 1.0, 1.0]
    )
    np.testing.assert_array_equal(hit, [True, False, False])
    # a ray that stops before the sphere is not blocked
    assert not ray_hits_ellipsoid(
        np.zeros(3), dirs[:1], np.array([3.9]), np.array([5.0, 0, 0]), np.eye(3), [1.0, 1.0, 1.0]
    )[0]
    # an ellipsoid long along y, turned 90 deg about z, is long along x: t in (2, 8)
    Rz = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    assert ray_hits_ellipsoid(np.zeros(3), dirs[:1], np.array([2.5]), np.array([5.0, 0, 0]), Rz, [0.5, 3.0, 0.5])[0]
    d = ray_segment_distance(
        np.zeros(3), np.array([[1.0, 0, 0]]), np.array([10.0]), np.array([5.0, 2.0, -1.0]), np.array([5.0, 2.0, 1.0])
    )
    np.testing.assert_allclose(d, [2.0], atol=1e-12)
    d = ray_segment_distance(
        np.zeros(3), np.array([[1.0, 0, 0]]), np.array([1.0]), np.array([5.0, 0.0, -1.0]), np.array([5.0, 0.0, 1.0])
    )
    np.testing.assert_allclose(d, [4.0], atol=1e-12)


# Where the search runs: the nominal pose (joint 5 = 90) with joint 6 turned to -100 deg, so the
# object is rotated on the flange. At the default's initial pose (joint 6 = 0) no joint-4 angle
# hides a light cleanly: light 4 is never hidden; light 3 goes behind the object at ~44-64 deg but
# on the way up lights 0 and 2 cross within ~6 px (they merge, so "the others stay valid" cannot
# hold) and above ~54 deg the forearm hides it as well; light 1 goes behind the object at
# ~106-122 deg, where the forearm hides light 3. With joint 6 at -100 deg the search finds light 4
# (the one 0.20 m behind the head) going behind the head for joint 4 from ~150 deg to the limit.
SEARCH_Q5_DEG, SEARCH_Q6_DEG = 90.0, -100.0
STEP_DEG = 2.0


def find_hiding_rotation(s, cam):
    """Search joint 4 (the turntable) within its limits, on the true geometry, for an angle a_h at
    which one light k is fully hidden by the object while the others are fully visible, clear of
    the arm, inside the image and apart, and a start angle a_s from which the whole way to a_h keeps
    the others so, keeps light k clear of the arm (only the object hides it) and, while any of it
    shows, away from every other light. Returns (k, a_s, a_h) in degrees, or None."""
    lo, hi = puma.LIMITS_DEG[3]
    angles = np.arange(lo + STEP_DEG, hi - STEP_DEG + 1e-9, STEP_DEG)
    n = len(s.end_effector.lights)
    rows = []
    for a in angles:
        q = s.nominal_q()
        q[3:6] = np.deg2rad([a, SEARCH_Q5_DEG, SEARCH_Q6_DEG])
        obj, arm = hidden_fractions(s, cam, q)
        uv = ground_truth.true_light_projections(s, cam, q)
        D = np.linalg.norm(uv[:, None] - uv[None], axis=2)
        np.fill_diagonal(D, np.inf)
        inside = (uv[:, 0] > 10) & (uv[:, 0] < W - 10) & (uv[:, 1] > 10) & (uv[:, 1] < H - 10)
        rows.append((obj, arm, D, inside))

    def others_clean(j, k):
        obj, arm, D, inside = rows[j]
        o = np.arange(n) != k
        return (obj[o] == 0).all() and (arm[o] == 0).all() and inside[o].all() and D[np.ix_(o, o)].min() >= 15

    def all_clean(j):
        obj, arm, D, inside = rows[j]
        return (obj == 0).all() and (arm == 0).all() and inside.all() and D.min() >= 20

    def hidden(j, k):
        return rows[j][0][k] == 1.0 and others_clean(j, k)

    best = None
    for k in range(n):
        runs, j = [], 0
        while j < len(rows):
            if hidden(j, k):
                j0 = j
                while j < len(rows) and hidden(j, k):
                    j += 1
                runs.append((j0, j - 1))
            j += 1
        for j0, j1 in runs:
            if j1 - j0 < 4:  # want >= 4 deg of hidden margin either side
                continue
            jh = (j0 + j1) // 2
            for step in (-1, 1):
                j = jh
                while 0 <= j + step < len(rows):
                    j += step
                    obj, arm, D, inside = rows[j]
                    if not (others_clean(j, k) and arm[k] == 0 and (obj[k] == 1.0 or (inside[k] and D[k].min() >= 30))):
                        break
                    if obj[k] == 0:
                        js = j + 3 * step  # 6 deg past the first fully visible angle
                        if 0 <= js < len(rows) and all(all_clean(i) for i in range(j, js + step, step)):
                            cand = (abs(js - jh), k, angles[js], angles[jh])
                            best = cand if best is None or cand < best else best
                        break
    return None if best is None else best[1:]


def test_hidden_light_flagged_invalid_and_recovered(scenario):
    s = scenario
    cam = camera_model(s)
    found = find_hiding_rotation(s, cam)
    assert found is not None, "no joint-4 angle hides a light cleanly"
    k, a_s, a_h = found
    assert abs(a_h - a_s) >= 10.0

    q_base = s.nominal_q()
    q_base[4:6] = np.deg2rad([SEARCH_Q5_DEG, SEARCH_Q6_DEG])
    hold, speed = 0.3, 25.0  # s; deg/s on average while moving
    move = abs(a_h - a_s) / speed
    segments = [(hold, a_s, a_s), (move, a_s, a_h), (hold, a_h, a_h), (move, a_h, a_s), (hold, a_s, a_s)]
    t_end = sum(seg[0] for seg in segments)

    def q_of_t(t):
        q, v = q_base.copy(), np.zeros(6)
        t0 = 0.0
        for dur, x0, x1 in segments:  # cosine blends between the angles
            if t <= t0 + dur:
                u = (t - t0) / dur
                q[3] = np.deg2rad(x0 + (x1 - x0) * (1 - np.cos(np.pi * u)) / 2)
                v[3] = np.deg2rad((x1 - x0) * np.pi / 2 * np.sin(np.pi * u) / dur)
                return q, v
            t0 += dur
        q[3] = np.deg2rad(a_s)
        return q, v

    cam2, q, uv, valid = run_tracked(s, hermite(q_of_t, t_end), t_end)
    np.testing.assert_allclose(cam2.X_WC.GetAsMatrix4(), cam.X_WC.GetAsMatrix4())
    assert np.min(np.abs(np.degrees(q[:, 3]) - a_h)) < 1.0, "the arm did not reach the hiding angle"

    fractions = [hidden_fractions(s, cam, qk) for qk in q]
    by_obj = np.array([f[0] for f in fractions])
    by_arm = np.array([f[1] for f in fractions])
    first, ident = identity_map(s, cam, q, uv, valid)
    assert first == 0
    err, nearest = errors_vs_truth(s, cam, q, uv, ident)
    me = int(np.flatnonzero(ident == k)[0])  # the tracker's identity of light k
    others = np.arange(len(ident)) != me  # tracker identities of the other lights
    others_true = ident[others]  # ... and the true lights they are on

    hidden = by_obj[:, k] == 1.0
    visible = (by_obj[:, k] == 0) & (by_arm[:, k] == 0)
    first_hidden = int(np.argmax(hidden))
    last_hidden = len(hidden) - 1 - int(np.argmax(hidden[::-1]))
    after = np.zeros(len(q), bool)
    after[last_hidden + 1 :] = True
    assert hidden.sum() >= 10, "the light was not hidden long enough to test anything"
    assert (visible & after).sum() >= 10, "the light did not come back into view long enough"
    assert not (visible[first_hidden : last_hidden + 1]).any(), "hidden twice: the test assumes one occlusion"

    # the others stay fully visible, valid, on their own true light, within 1 px
    assert (by_obj[:, others_true] == 0).all() and (by_arm[:, others_true] == 0).all()
    # ... except for a few frames where the reference rod (not in hidden_fractions) crosses one's
    # rim: its centroid is biased by ~0.2 px there, and it is flagged cut (issue 10)
    assert valid[:, others].mean() > 0.95, np.argwhere(~valid[:, others])[:10]
    assert np.all((nearest[:, others] == ident[others]) | ~valid[:, others])
    assert np.nanmax(err[:, others]) < MAX_ERR_PX

    # light k: invalid (NaN) in every frame where it is hidden ...
    assert not valid[hidden, me].any(), np.flatnonzero(hidden & valid[:, me])
    assert np.all(np.isnan(uv[hidden, me]))
    # ... valid, with its own identity and within 1 px, whenever it is fully in view
    assert valid[visible, me].all(), np.flatnonzero(visible & ~valid[:, me])
    assert np.all(nearest[visible, me] == k)
    assert np.nanmax(err[visible, me]) < MAX_ERR_PX
    # and in particular it was re-acquired after the occlusion and kept to the end
    assert valid[after & visible, me].all() and valid[-1, me]
