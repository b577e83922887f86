"""Step 1 off the default scenario (issue 10): a light cut by the arm or the object is flagged
invalid on the station's rendered frames, never reported with a biased centroid; centroids stay
sub-pixel under intensity noise up to 8 grey levels; the scale of every gate follows the image.

The cut poses are found on the true geometry (ray casting against the object's ellipsoids and
the arm's capsules, as in test_light_tracker_rendered.py), then rendered by the station."""

import itertools
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.sensors import ImageRgba8U
from test_blobs import PATTERN, H, W, render_discs
from test_light_tracker_rendered import hidden_fractions

from tanview_drake.core import puma
from tanview_drake.evaluation import ground_truth
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import make_station, set_initial_joints
from tanview_drake.systems.light_tracker import LightTracker
from tanview_drake.vision.detection import (
    Blobs,
    cut_flags,
    detect_blobs,
    expected_light_radius,
    merged_flags,
    partial_flags,
)
from tanview_drake.vision.tracking import TrackParams, track_frame

# Issue 10's target: no valid light farther than this from its true projection.
MAX_VALID_ERR_PX = 0.2


@pytest.fixture(scope="module")
def scene():
    """(scenario, camera, render(q) -> RGBA, cover(q) -> per-light covered fraction).

    The covered fraction is read from the station's own depth image, so it holds for whatever the
    arm, the object or the rod look like: of the pixels inside a light's true image disc (shrunk
    by a pixel, off the anti-aliased rim), the share whose depth is in front of the light."""
    s = load_scenario()
    station, cam = make_station(s)
    ctx = station.CreateDefaultContext()
    sensor = station.GetSubsystemByName("camera")
    sensor_ctx = sensor.GetMyContextFromRoot(ctx)
    rows, cols = np.mgrid[0 : cam.height, 0 : cam.width]

    def render(q: np.ndarray) -> np.ndarray:
        set_initial_joints(station, ctx, q)
        return np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True)

    def cover(q: np.ndarray) -> np.ndarray:
        set_initial_joints(station, ctx, q)
        depth = np.array(sensor.depth_image_32F_output_port().Eval(sensor_ctx).data, copy=True)[..., 0]
        uv = ground_truth.true_light_projections(s, cam, q)
        p_C = cam.X_WC.inverse().multiply(ground_truth.light_positions(s, q).T).T
        R = s.end_effector.light_radius
        out = []
        for (u, v), z in zip(uv, p_C[:, 2], strict=True):
            disc = np.hypot(cols - u, rows - v) < cam.fy * R / z - 1.0
            if not disc.any():
                out.append(1.0)
                continue
            out.append(float((depth[disc] < z - R - 0.002).mean()))
        return np.array(out)

    return s, cam, render, cover


def pose(s, a4: float, a5: float, a6: float) -> np.ndarray:
    q = s.nominal_q()
    q[3:6] = np.deg2rad([a4, a5, a6])
    return q


def rod_fractions(s, cam, q, n_rim=24) -> np.ndarray:
    """Per light, the fraction of rays from the camera (to its centre and n_rim points of its
    outline) that the reference rod blocks (hidden_fractions leaves the rod out)."""
    e = s.end_effector
    T = ground_truth.object_pose(s, q)
    z = e.head_center_z + e.head_semi_axes[2] + e.rod_height
    a, b = (T[:3, :3] @ [sx * e.rod_length / 2, 0.0, z] + T[:3, 3] for sx in (-1.0, 1.0))
    c = cam.X_WC.translation()
    th = np.linspace(0.0, 2 * np.pi, n_rim, endpoint=False)
    out = []
    for L in ground_truth.light_positions(s, q):
        d0 = (L - c) / np.linalg.norm(L - c)
        ex = np.cross(d0, [1.0, 0.0, 0.0])
        ex /= np.linalg.norm(ex)
        ey = np.cross(d0, ex)
        pts = np.vstack([L, L + e.light_radius * (np.outer(np.cos(th), ex) + np.outer(np.sin(th), ey))])
        dirs = pts - c
        t_max = np.linalg.norm(dirs, axis=1)
        dirs /= t_max[:, None]
        # the rod's axis densely sampled (0.4 mm apart); each sample's distance to each ray segment
        axis = a + np.outer(np.linspace(0.0, 1.0, 401), b - a) - c
        t = np.clip(axis @ dirs.T, 0.0, t_max)
        gap = np.linalg.norm(axis[:, None, :] - t[:, :, None] * dirs[None], axis=2)
        out.append(float((gap.min(axis=0) < e.rod_radius).mean()))
    return np.array(out)


def find_cut(scene, by: str, lo: float = 0.35, hi: float = 0.65):
    """A wrist pose (joints 4-6 on a 10-degree grid) at which one light is covered by `by`
    ('arm' or 'object') over a fraction in [lo, hi] of its image, while every other light is
    uncovered, inside the image and far from the others. Candidates come from the rough geometric
    model (the object's ellipsoids are exact, the arm's capsules and the rod approximate); the
    depth image decides. Returns (q, k) or None."""
    s, cam, render, cover = scene
    W, H = s.camera.width, s.camera.height
    for a4, a5, a6 in itertools.product(range(110, 171, 10), range(60, 101, 10), range(-140, 41, 20)):
        q = pose(s, a4, a5, a6)
        if not puma.within_limits(q).all():
            continue
        obj, arm = hidden_fractions(s, cam, q, n_rim=24)
        rod = rod_fractions(s, cam, q)
        uv = ground_truth.true_light_projections(s, cam, q)
        D = np.linalg.norm(uv[:, None] - uv[None], axis=2)
        np.fill_diagonal(D, np.inf)
        inside = (uv[:, 0] > 20) & (uv[:, 0] < W - 20) & (uv[:, 1] > 20) & (uv[:, 1] < H - 20)
        if not (inside.all() and D.min() > 40):
            continue
        for k in range(len(uv)):
            o = np.arange(len(uv)) != k
            by_it, by_other = (arm[k], obj[k] + rod[k]) if by == "arm" else (obj[k], rod[k])
            if by_it < 0.2 or by_other > 0 or (obj + rod)[o].max() > 0:
                continue
            c = cover(q)
            if lo <= c[k] <= hi and c[o].max() == 0:
                return q, k
    return None


def arm_sweep(scene):
    """Joint 5 turned in 1.5-degree steps about a pose where the arm covers part of light k
    (joint 5, not 4: joint 4 turns the forearm with the wrist, so the arm would stay on the
    light). Returns k and per frame (blobs, truth, j, covered): the blob j nearest light k's true
    projection (None when it shows no blob) and the covered fraction of light k (depth image)."""
    s, cam, render, cover = scene
    found = find_cut(scene, "arm", 0.2, 0.8)
    assert found is not None, "no pose where the arm covers part of a light"
    q_cut, k = found
    frames = []
    for da in np.arange(-18.0, 18.1, 1.5):
        q = q_cut.copy()
        q[4] += np.deg2rad(da)
        if not puma.within_limits(q).all():
            continue
        b = detect_blobs(render(q))
        truth = ground_truth.true_light_projections(s, cam, q)
        if not len(b):
            continue
        d = np.linalg.norm(b.centroids - truth[k], axis=1)
        # light k's blob, if any: all of a light's blob lies within its radius of its projection
        j = int(np.argmin(d)) if d.min() < expected_light_radius(b) else None
        frames.append((b, truth, j, float(cover(q)[k])))
    return k, frames


def to_image(arr: np.ndarray) -> ImageRgba8U:
    img = ImageRgba8U(arr.shape[1], arr.shape[0])
    img.mutable_data[:] = arr
    return img


def tracker_on(s, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One forced update of a fresh LightTracker with `image` fixed on its input."""
    tracker = LightTracker(5, expected_size=(s.camera.width, s.camera.height))
    ctx = tracker.CreateDefaultContext()
    tracker.GetInputPort("color_image").FixValue(ctx, to_image(image))
    state = ctx.get_discrete_state().Clone()
    tracker.CalcForcedDiscreteVariableUpdate(ctx, state)
    ctx.SetDiscreteState(state)
    uv = tracker.GetOutputPort("light_uv").Eval(ctx).reshape(5, 2)
    return uv, tracker.GetOutputPort("light_valid").Eval(ctx) > 0.5


def assert_cut_light_untracked(uv, valid, truth, k):
    # the four whole lights start the tracks, each on its own true light; the cut one has none
    assert valid.sum() == 4
    d = np.linalg.norm(uv[valid][:, None] - truth[None], axis=2)
    nearest = np.argmin(d, axis=1)
    assert k not in nearest and len(set(nearest)) == 4
    assert d.min(axis=1).max() < MAX_VALID_ERR_PX


def test_light_half_behind_the_object_is_invalid_in_the_tracker(scene):
    s, cam, render, _ = scene
    found = find_cut(scene, "object")
    assert found is not None, "no pose where the object covers about half a light"
    q, k = found
    uv, valid = tracker_on(s, render(q))
    assert_cut_light_untracked(uv, valid, ground_truth.true_light_projections(s, cam, q), k)


def test_light_half_under_the_arm_is_invalid_in_the_tracker(scene):
    s, cam, render, _ = scene
    found = find_cut(scene, "arm")
    assert found is not None, "no pose where the arm covers about half a light"
    q, k = found
    uv, valid = tracker_on(s, render(q))
    assert_cut_light_untracked(uv, valid, ground_truth.true_light_projections(s, cam, q), k)


@pytest.mark.slow
def test_no_valid_light_biased_while_the_arm_crosses_it(scene):
    """Issue 10's target over the arm sweep: in every frame each blob that counts as a whole
    light is within 0.2 px of a true projection; the crossed light is flagged whenever a tenth or
    more of it is covered, and whole once uncovered."""
    k, frames = arm_sweep(scene)
    worst = 0.0
    for b, truth, j, covered in frames:
        whole = ~cut_flags(b) & ~b.touches_border
        d = np.linalg.norm(b.centroids[:, None] - truth[None], axis=2).min(axis=1)
        worst = max(worst, float(d[whole].max()) if whole.any() else 0.0)
        if j is not None and covered >= 0.1:
            assert not whole[j], (covered, d[j])
        if covered == 0:
            assert j is not None and whole[j], (b.anisotropy[j], b.fill[j], b.solidity[j])
    covers = [f[3] for f in frames if f[2] is not None]
    assert min(covers) == 0 and max(covers) >= 0.3, covers
    assert worst < MAX_VALID_ERR_PX, worst


# ------------------------------------------------------------------------------------------------
# Noise
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("noise", [4.0, 8.0])
def test_centroids_under_intensity_noise(noise):
    """Target: with Gaussian intensity noise up to 8 grey levels on every channel, over a dim
    shaded object, every light of radius 5-10 px is whole and within 0.1 px of its centre."""
    rng = np.random.default_rng(int(noise))
    errs = []
    for _ in range(6):
        c = PATTERN + rng.uniform(-20, 20, PATTERN.shape)
        # lights in one image differ in radius by their depth only (a few percent)
        r = rng.uniform(5, 10) * rng.uniform(0.93, 1.07, 5)
        img = render_discs(c, r, shaded=False).astype(float)
        yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
        dim = np.clip(40 + 0.1 * (xx - 300) + 0.05 * yy, 0, 120)[..., None]
        img[..., :3] = np.maximum(img[..., :3], dim)
        img[..., :3] += rng.normal(0.0, noise, img[..., :3].shape)
        b = detect_blobs(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        assert len(b) == 5
        assert not cut_flags(b).any(), (b.anisotropy, b.fill, b.solidity)
        # the noise is measured, not assumed: min over R, G, B of three noisy channels has a
        # std of about 0.70 of each channel's
        assert np.all(np.abs(b.noise - 0.70 * noise) < 0.25 * noise), b.noise
        errs += list(np.linalg.norm(b.centroids[:, None] - c[None], axis=2).min(axis=1))
    assert max(errs) < 0.1, max(errs)


def test_noisy_rendered_frame_within_target(scene):
    s, cam, render, cover = scene
    q = s.initial_q()
    clean = render(q)
    truth = ground_truth.true_light_projections(s, cam, q)
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(5):
        img = clean.astype(float)
        img[..., :3] += rng.normal(0.0, 8.0, img[..., :3].shape)
        r = track_frame(None, np.clip(np.rint(img), 0, 255).astype(np.uint8), 5, TrackParams())
        assert r.valid.all(), r.status_str
        worst = max(worst, float(np.linalg.norm(r.uv[:, None] - truth[None], axis=2).min(axis=1).max()))
    assert worst < MAX_VALID_ERR_PX, worst


# ------------------------------------------------------------------------------------------------
# Scale
# ------------------------------------------------------------------------------------------------
def test_gates_follow_the_light_size():
    """The same motion at twice the resolution (lights twice as large, moving twice as many
    pixels) is tracked the same way: a jump of 2.5 radii is followed, one of 4 radii is not."""
    for k in (1.0, 2.0):
        shape = (int(480 * k), int(640 * k))
        start = PATTERN * k
        r0 = track_frame(None, render_discs(start, 7.0 * k, shape=shape), 5)
        assert r0.valid.all()
        assert abs(expected_light_radius(r0.blobs) - 7.0 * k) < 0.3 * k
        for jump, followed in ((2.5, True), (4.0, False)):
            moved = start + [jump * 7.0 * k, 0.0]
            r1 = track_frame(r0.uv, render_discs(moved, 7.0 * k, shape=shape), 5, None, r0.last_known)
            assert r1.valid.all() == followed, (k, jump, r1.status_str)


# ------------------------------------------------------------------------------------------------
# Starting with four lights
# ------------------------------------------------------------------------------------------------
def test_affine_frame_from_a_sweep_that_never_sees_one_light():
    """Step 2 with light 2 hidden for the whole sweep: the frame is built from the other four
    (its row NaN), and Π of a later view that sees all five is fitted on those four."""
    from tanview_drake.core import affine

    rng = np.random.default_rng(2)
    X = rng.normal(0.0, 0.1, (5, 3))
    tracks = []
    for a in np.linspace(-0.4, 0.4, 15):
        R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        Pi = 2000.0 * np.array([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]]) @ R
        tracks.append(X @ Pi.T + [320.0, 240.0])
    tracks = np.array(tracks)
    tracks[:, 2] = np.nan
    frame = affine.factorize(tracks)
    assert np.isnan(frame.points[2]).all() and np.isfinite(np.delete(frame.points, 2, axis=0)).all()
    assert affine.affine_residual(frame.points, tracks[7]) < 1e-6
    later = tracks[7].copy()
    later[2] = [100.0, 100.0]  # the fifth light, now seen: no coordinates yet, so not used
    assert affine.affine_residual(frame.points, later) < 1e-6


def test_lost_light_is_looked_for_where_the_affine_frame_puts_it():
    """Two of six lights merge while one of them, deeper, moves unlike the others; when they part,
    the mean motion of the others hands each blob to the wrong identity. With Step 2's affine
    coordinates each lost light is predicted by Eq. 1 fitted to the four still valid instead."""
    from tanview_drake.core import affine

    X = np.array(
        [
            [-0.08, -0.06, 0.0],
            [0.08, -0.06, 0.02],
            [-0.07, 0.07, -0.02],
            [0.07, 0.07, 0.03],
            [0.0, 0.0, 0.0],
            [0.0, 0.004, 0.12],
        ]
    )

    def view(a):
        R = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
        return X @ (1500.0 * R[:2]).T + [320.0 + 300.0 * a, 240.0]

    seq = [view(a) for a in np.linspace(-0.25, 0.25, 26)]
    first = track_frame(None, render_discs(seq[0], 7.0), 6)
    assert first.valid.all()
    ident = np.argmin(np.linalg.norm(first.uv[:, None] - seq[0][None], axis=2), axis=1)  # identity -> light
    frame = affine.factorize(np.array(seq)[:, ident])
    wrong, lost = {}, {}
    for name, points in (("mean motion", None), ("affine frame", frame.points)):
        prev, lk, wrong[name], lost[name] = None, None, 0, 0
        for c in seq:
            r = track_frame(prev, render_discs(c, 7.0), 6, None, lk, points)
            prev, lk = r.uv, r.last_known
            wrong[name] += int(np.sum(np.linalg.norm(r.uv[r.valid] - c[ident][r.valid], axis=1) > 1.0))
            lost[name] += int((~r.valid).sum())
    assert lost["affine frame"] > 0, "the lights never merged: nothing tested"
    assert wrong["mean motion"] > 0, "the sequence does not fool the mean motion: nothing tested"
    assert wrong["affine frame"] == 0, wrong


# ------------------------------------------------------------------------------------------------
# Cuts at other scales (issue 10: no 480-row constants)
# ------------------------------------------------------------------------------------------------
FAMILY = Path(__file__).resolve().parents[1] / "tanview_drake" / "sim" / "scenarios" / "robustness"


def rod_cut_sweep(name: str) -> list[tuple[Blobs, np.ndarray]]:
    """Step 2's sweep of joint 4 at joint 5 = 75.14 deg, in 0.25 deg steps across 17-21 deg: in
    the robustness scenario `name` the reference rod slides over the bottom of one light there
    (the frames of distance_6m where a rod-cut light was once reported 0.25 px off). Per pose,
    the blobs and the true projections."""
    s = load_scenario(FAMILY / f"{name}.yaml")
    station, cam = make_station(s)
    ctx = station.CreateDefaultContext()
    out = []
    for a4 in np.arange(17.0, 21.01, 0.25):
        q = s.initial_q()
        q[3:6] = np.deg2rad([a4, 75.14, -0.16])
        set_initial_joints(station, ctx, q)
        image = np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True)
        out.append((detect_blobs(image), ground_truth.true_light_projections(s, cam, q)))
    return out


def whole_lights(b: Blobs) -> np.ndarray:
    """The blobs the tracker takes for whole lights (vision.tracking's `clean`)."""
    return ~cut_flags(b) & ~merged_flags(b.areas) & ~partial_flags(b.areas) & ~b.touches_border


@pytest.mark.slow
def test_light_under_the_rod_flagged_at_6m():
    """At 6 m every blob taken for a whole light is within 0.2 px of its true projection while the
    rod crosses one light's rim, and the crossing is seen (some light is flagged)."""
    worst, flagged = 0.0, 0
    for b, truth in rod_cut_sweep("distance_6m"):
        whole = whole_lights(b)
        d = np.linalg.norm(b.centroids[:, None] - truth[None], axis=2).min(axis=1)
        worst = max(worst, float(d[whole].max()))
        flagged += int((~whole).sum())
        # where the rod biases a light, its third moment reads that bias to within a half
        biased = d > MAX_VALID_ERR_PX
        assert np.all(np.abs(b.asymmetry[biased] - d[biased]) < 0.5 * d[biased]), (d, b.asymmetry)
    assert flagged > 0, "the rod never cut a light: nothing tested"
    assert worst < MAX_VALID_ERR_PX, worst


@pytest.mark.slow
def test_light_under_the_rod_flagged_at_320x240():
    """The same sweep at 320 x 240 (lights of ~4.5 px radius): a light whose coverage centroid the
    rod biases by more than 0.25 px is flagged (the centre of its outline's robust circle, which
    the tracker reports, is less biased: edge_circle_centres), and the lights the rod leaves alone
    mostly stay whole (at this size the renderer's own raster makes a whole light look cut now and
    then)."""
    seen, kept, alone = 0, 0, 0
    for b, truth in rod_cut_sweep("res_320x240"):
        whole = whole_lights(b)
        d = np.linalg.norm(b.coverage_centroids[:, None] - truth[None], axis=2).min(axis=1)
        biased = d > 0.25
        seen += int(biased.sum())
        assert not (whole & biased).any(), (d, b.fill, b.asymmetry, b.edge_shift)
        kept, alone = kept + int((whole & (d < 0.1)).sum()), alone + int((d < 0.1).sum())
    assert seen > 0, "no light was biased by the rod: nothing tested"
    assert kept >= 0.9 * alone, (kept, alone)


def cut_light_frame(rng: np.random.Generator, radius: float, depth: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Five shaded lights of about `radius` near PATTERN (a float image), light k cut by a straight
    occluder, dark or grey like the rod, beyond a random chord `depth` inside its rim (none at 0):
    (image, centres, k)."""
    yy, xx = np.mgrid[0:H, 0:W]
    c = PATTERN + rng.uniform(-0.5, 0.5, PATTERN.shape)
    r = radius * rng.uniform(0.97, 1.03, len(c))
    img = render_discs(c, r, shaded=True).astype(float)
    k = int(rng.integers(len(c)))
    n = np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a)])
    beyond = (xx - c[k, 0]) * n[0] + (yy - c[k, 1]) * n[1] > r[k] - depth
    near = np.hypot(xx - c[k, 0], yy - c[k, 1]) < 2.5 * r[k]  # a bar, not over the others
    if depth > 0:
        img[beyond & near, :3] = rng.choice([0.0, 70.0])
    return img, c, k


@pytest.mark.parametrize("radius", [4.5, 6.0, 9.0])
def test_a_cut_never_biases_a_whole_light(radius):
    """Five synthetic lights of 4.5-9 px radius (320 x 240 to 640 x 480), one of them cut by a
    straight occluder (dark, or grey like the rod) at every depth and angle: a blob taken for a
    whole light is within 0.2 px of its light's centre, the cut is flagged at some depth, and
    uncut lights are whole."""
    rng = np.random.default_rng(int(radius * 10))
    flagged = 0
    for depth in np.linspace(0.0, 0.6, 13) * radius:
        for _ in range(4):
            img, c, k = cut_light_frame(rng, radius, depth)
            b = detect_blobs(np.clip(img, 0, 255).astype(np.uint8))
            d = np.linalg.norm(b.centroids[:, None] - c[None], axis=2)
            err, light = d.min(axis=1), d.argmin(axis=1)
            whole = ~cut_flags(b)
            assert err[whole].max() < MAX_VALID_ERR_PX, (radius, depth, err, b.asymmetry, b.fill)
            assert whole[light != k].all(), (b.asymmetry, b.fill, b.anisotropy)
            if depth == 0:
                assert whole.all() and err.max() < 0.05, (err, b.asymmetry, b.fill, b.anisotropy)
            flagged += int((~whole[light == k]).sum())
    assert flagged > 0


@pytest.mark.parametrize("noise", [4.0, 8.0])
def test_small_lights_under_intensity_noise(noise):
    """Lights of 3-5 px radius (a 320 x 240 image, or 6 m away) on black and on a dim shaded
    object, with Gaussian intensity noise up to 8 grey levels: each is whole and within 0.2 px
    of its centre."""
    rng = np.random.default_rng(100 + int(noise))
    errs = []
    for trial in range(8):
        c = PATTERN + rng.uniform(-20, 20, PATTERN.shape)
        r = rng.uniform(3, 5) * rng.uniform(0.95, 1.05, 5)
        img = render_discs(c, r, shaded=True).astype(float)
        if trial % 2:
            yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
            img[..., :3] = np.maximum(img[..., :3], np.clip(40 + 0.1 * (xx - 300) + 0.05 * yy, 0, 120)[..., None])
        img[..., :3] += rng.normal(0.0, noise, img[..., :3].shape)
        b = detect_blobs(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        assert len(b) == 5
        assert not cut_flags(b).any(), (b.asymmetry, b.fill, b.anisotropy, b.solidity)
        errs += list(np.linalg.norm(b.centroids[:, None] - c[None], axis=2).min(axis=1))
    assert max(errs) < MAX_VALID_ERR_PX, max(errs)
