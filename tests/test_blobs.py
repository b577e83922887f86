"""Tests for Step 1's tracking (tanview_drake.vision: detection, assignment, tracking) on synthetic,
supersampled light images."""

import itertools

import numpy as np
import pytest

from tanview_drake.vision.assignment import assign_identities, gated_assignment, initial_identities, match_points
from tanview_drake.vision.detection import Blobs, detect_blobs, merged_flags, partial_flags
from tanview_drake.vision.tracking import TrackParams, track_frame

H, W = 480, 640


def render_discs(centres, radii=8.0, shape=(H, W), ss=8, shaded=True, gain=3.0, rgba=True, background=None):
    """Discs rendered by supersampling (ss x ss samples per pixel, box filter).

    Pixel (i, j) covers [j - 0.5, j + 0.5] x [i - 0.5, i + 0.5].  ``shaded``
    mimics a white sphere under a headlight: min(1, gain * cos) * 255.
    """
    img = np.zeros(shape, np.float64) if background is None else background.astype(float)
    radii = np.broadcast_to(np.asarray(radii, float), (len(centres),))
    off = (np.arange(ss) + 0.5) / ss - 0.5
    for (cx, cy), r in zip(centres, radii, strict=True):
        x0, x1 = max(int(np.floor(cx - r - 2)), 0), min(int(np.ceil(cx + r + 3)), shape[1])
        y0, y1 = max(int(np.floor(cy - r - 2)), 0), min(int(np.ceil(cy + r + 3)), shape[0])
        if x1 <= x0 or y1 <= y0:
            continue
        X, Y = np.meshgrid((np.arange(x0, x1)[:, None] + off).ravel(), (np.arange(y0, y1)[:, None] + off).ravel())
        rho2 = ((X - cx) ** 2 + (Y - cy) ** 2) / r**2
        val = np.minimum(1.0, gain * np.sqrt(np.clip(1 - rho2, 0, 1))) * 255.0 if shaded else np.full_like(rho2, 255.0)
        val = np.where(rho2 <= 1.0, val, 0.0)
        blk = val.reshape(y1 - y0, ss, x1 - x0, ss).mean(axis=(1, 3))
        img[y0:y1, x0:x1] = np.maximum(img[y0:y1, x0:x1], blk)
    g = np.clip(np.round(img), 0, 255).astype(np.uint8)
    if not rgba:
        return g
    return np.dstack([g, g, g, np.full(shape, 255, np.uint8)])


PATTERN = np.array([[250.3, 180.7], [330.1, 190.2], [290.6, 250.4], [230.9, 300.8], [350.2, 310.5]])


def run_sequence(frames, n, params=None):
    prev, lk, out = None, None, []
    for img in frames:
        r = track_frame(prev, img, n, params or TrackParams(), lk)
        prev, lk = r.uv, r.last_known
        out.append(r)
    return out


# ---------------------------------------------------------------- detection
@pytest.mark.parametrize("shaded", [True, False])
def test_centroid_subpixel_accuracy(shaded):
    rng = np.random.default_rng(1)
    errs = []
    for _ in range(6):
        c = np.column_stack([rng.uniform(40, W - 40, 5), rng.uniform(40, H - 40, 5)])
        r = rng.uniform(5, 10, 5)
        b = detect_blobs(render_discs(c, r, shaded=shaded))
        assert len(b) == 5
        for cc in c:
            errs.append(np.min(np.hypot(*(b.centroids - cc).T)))
    assert max(errs) <= 0.05


def test_centroid_on_dim_coloured_background():
    # a light in front of a dim coloured object: min-over-RGB + local background
    c = np.array([[300.37, 200.81]])
    img = render_discs(c, 7.0)
    img[150:260, 240:380, 0] = np.maximum(img[150:260, 240:380, 0], 120)  # reddish patch
    img[150:260, 240:380, 1] = np.maximum(img[150:260, 240:380, 1], 40)
    img[150:260, 240:380, 2] = np.maximum(img[150:260, 240:380, 2], 30)
    b = detect_blobs(img)
    assert len(b) == 1
    assert np.hypot(*(b.centroids[0] - c[0])) <= 0.1


def test_centroid_over_shaded_background():
    # a saturated light in front of a shaded object (brightness ramp of about
    # 60..140 across the light): the background is occluded inside the disc
    # and must not pull the centroid towards the brighter side
    c = np.array([300.37, 200.81])
    alpha = render_discs([c], 8.0, shaded=False, rgba=False).astype(float) / 255.0
    yy, xx = np.mgrid[0:H, 0:W]
    bg = np.clip(100 + 2.5 * (xx - 300) + 1.0 * (yy - 200), 0, 190)
    g = alpha * 255 + (1 - alpha) * bg
    img = np.dstack([np.round(g).astype(np.uint8)] * 3 + [np.full((H, W), 255, np.uint8)])
    img[..., 0] = np.maximum(img[..., 0], 200)  # reddish object: min-over-RGB is the ramp
    b = detect_blobs(img)
    assert len(b) == 1
    assert np.hypot(*(b.centroids[0] - c)) <= 0.05


def test_coloured_saturated_pixels_are_not_lights():
    img = np.zeros((H, W, 4), np.uint8)
    img[100:120, 100:140] = (255, 40, 40, 255)  # saturated red
    img[300:310, 300:400] = (30, 255, 30, 255)  # saturated green rod
    assert len(detect_blobs(img)) == 0


def test_gray_input_and_min_area():
    g = render_discs(PATTERN, 6.0, rgba=False)
    g[10, 10] = 255  # single hot pixel < min_area
    b = detect_blobs(g, min_area=4)
    assert len(b) == 5
    assert not b.touches_border.any()


def test_border_flag():
    b = detect_blobs(render_discs([[3.0, 200.0], [320.0, 240.0]], 8.0))
    assert len(b) == 2
    assert b.touches_border[np.argmin(b.centroids[:, 0])]
    assert not b.touches_border[np.argmax(b.centroids[:, 0])]


# ---------------------------------------------------------------- assignment
def _brute_force_gated(prev, dets, gate):
    """Least cost over every one-to-one partial matching: d^2 inside the gate, gate^2 unassigned."""
    best, best_cost = None, np.inf
    choices = [
        [-1] + [j for j in range(len(dets)) if np.sum((prev[i] - dets[j]) ** 2) <= gate**2]
        if np.isfinite(prev[i]).all()
        else [-1]
        for i in range(len(prev))
    ]
    for pick in itertools.product(*choices):
        taken = [j for j in pick if j >= 0]
        if len(taken) != len(set(taken)):
            continue
        cost = sum(np.sum((prev[i] - dets[j]) ** 2) if j >= 0 else gate**2 for i, j in enumerate(pick))
        if cost < best_cost:
            best, best_cost = list(pick), cost
    return best


def test_gated_assignment_matches_brute_force():
    rng = np.random.default_rng(2)
    for _ in range(60):
        k, m = int(rng.integers(1, 6)), int(rng.integers(0, 7))
        prev = rng.uniform(0, 100, (k, 2))
        prev[rng.uniform(size=k) < 0.2] = np.nan
        dets = rng.uniform(0, 100, (m, 2))
        got = gated_assignment(prev, dets, gate=30.0)
        assert got.tolist() == _brute_force_gated(prev, dets, 30.0)


def test_match_points_is_least_total_distance():
    rng = np.random.default_rng(4)
    for _ in range(30):
        n = int(rng.integers(1, 6))
        truth = rng.uniform(0, 100, (n, 2))
        pts = truth[rng.permutation(n)] + rng.normal(0, 20, (n, 2))
        pts[rng.uniform(size=n) < 0.3] = np.nan
        perm = match_points(pts, truth)
        assert sorted(perm.tolist()) == list(range(n))

        seen = np.all(np.isfinite(pts), axis=1)
        costs = [
            np.linalg.norm(pts[seen] - truth[list(p)][seen], axis=1).sum() for p in itertools.permutations(range(n))
        ]
        assert np.linalg.norm(pts[seen] - truth[perm][seen], axis=1).sum() == pytest.approx(min(costs))


def test_gate_never_guesses():
    prev = np.array([[100.0, 100.0], [200.0, 100.0], [np.nan, np.nan]])
    dets = np.array([[103.0, 101.0], [260.0, 100.0]])
    uv, valid = assign_identities(prev, dets, gate_px=25.0)
    assert valid.tolist() == [True, False, False]
    np.testing.assert_allclose(uv[0], dets[0])
    assert np.isnan(uv[1]).all() and np.isnan(uv[2]).all()
    assert gated_assignment(prev, np.zeros((0, 2)), 25.0).tolist() == [-1, -1, -1]


def test_initial_identities_rule():
    c = np.array([[300.0, 105.0], [100.0, 100.0], [200.0, 300.0], [50.0, 298.0]])
    order = initial_identities(c, 4, row_tol_px=10.0)
    # row band y~100: x 100 then 300; band y~300: x 50 then 200
    assert order.tolist() == [1, 0, 3, 2]
    assert initial_identities(c, 5) is None
    assert initial_identities(Blobs(c, np.ones(4), np.zeros(4, bool)), 4).tolist() == order.tolist()


def test_merged_flags():
    assert merged_flags(np.array([50, 52, 48, 200])).tolist() == [False, False, False, True]
    assert merged_flags(np.array([50])).tolist() == [False]


# ---------------------------------------------------------------- track_frame
def test_first_frame_initialises_deterministically():
    img = render_discs(PATTERN)
    r1 = track_frame(None, img, 5)
    r2 = track_frame(None, img.copy(), 5)
    assert r1.valid.all() and r1.status_str.startswith("initialised")
    np.testing.assert_array_equal(r1.uv, r2.uv)
    order = initial_identities(PATTERN, 5)
    np.testing.assert_allclose(r1.uv, PATTERN[order], atol=0.05)


def test_waits_for_four_to_n_clean_blobs():
    # 3 lights: too few for an affine frame; 6 blobs: more than there are lights. Neither starts.
    frames = [render_discs(PATTERN[:3]), render_discs(np.vstack([PATTERN, [[500, 400]]])), render_discs(PATTERN)]
    res = run_sequence(frames, 5)
    assert not res[0].valid.any() and not res[1].valid.any()
    assert res[1].extra_blobs == 1
    assert res[2].valid.all()


@pytest.mark.parametrize("hidden", range(5))
def test_starts_with_four_of_five_and_picks_up_the_fifth(hidden):
    # Light `hidden` is out of sight for the first frames while the object moves; tracking starts
    # on the other four, and when it appears it gets the identity left free and keeps it.
    shift = np.array([1.5, -1.0])
    seq = [PATTERN + k * shift for k in range(8)]
    frames = [render_discs(np.delete(c, hidden, axis=0)) if k < 4 else render_discs(c) for k, c in enumerate(seq)]
    res = run_sequence(frames, 5)
    assert res[0].valid.sum() == 4
    first = res[0].uv[res[0].valid]
    order = initial_identities(np.delete(PATTERN, hidden, axis=0), 4)
    np.testing.assert_allclose(first, np.delete(PATTERN, hidden, axis=0)[order], atol=0.05)
    free = int(np.flatnonzero(~res[0].valid)[0])
    for k in range(1, 4):
        assert res[k].valid.sum() == 4 and not res[k].valid[free]
    for k in range(4, 8):
        assert res[k].valid.all(), (k, res[k].status_str)
        # every identity stays on the same physical light: the fifth on the one that was hidden
        err = np.linalg.norm(res[k].uv - (res[0].uv + k * shift), axis=1)
        assert np.all(err[res[0].valid] < 0.1)
        assert np.linalg.norm(res[k].uv[free] - seq[k][hidden]) < 0.1


def test_a_cut_light_is_not_taken_as_a_new_light():
    # The fifth light appears cut (a third of it behind an occluder): it gets no identity until
    # it is whole.
    frames = [render_discs(PATTERN[:4])]
    cut = render_discs(PATTERN)
    x, y = PATTERN[4]
    cut[int(y) - 12 : int(y) + 12, int(x) + 3 : int(x) + 12, :3] = 30
    frames += [cut, render_discs(PATTERN)]
    res = run_sequence(frames, 5)
    assert res[0].valid.sum() == 4 and res[1].valid.sum() == 4 and res[2].valid.all()


@pytest.mark.parametrize(
    "image",
    [
        None,
        np.zeros((H, W, 4), np.uint8),
        np.zeros((240, 320, 4), np.uint8),
        np.zeros((H, W, 4), np.float32),
        np.zeros((H, W, 2), np.uint8),
        np.zeros((0, 0, 4), np.uint8),
    ],
)
def test_bad_images_all_invalid_no_exception(image):
    p = TrackParams(expected_size=(W, H))
    prev = PATTERN.copy()
    r = track_frame(prev, image, 5, p, prev.copy())
    assert not r.valid.any() and np.isnan(r.uv).all()
    assert isinstance(r.status_str, str) and r.status_str
    # the memory survives a bad frame, so tracking resumes on the next good one
    r2 = track_frame(r.uv, render_discs(PATTERN + 3.0), 5, p, r.last_known)
    assert r2.valid.all()
    np.testing.assert_allclose(r2.uv, PATTERN + 3.0, atol=0.05)


def test_wrong_size_is_invalid():
    p = TrackParams(expected_size=(W, H))
    img = render_discs(PATTERN, shape=(W, H))  # H x W swapped
    r = track_frame(PATTERN, img, 5, p, PATTERN)
    assert not r.valid.any() and "wrong size" in r.status_str


def _identity_ok(res, truth):
    ok = res.valid
    return np.allclose(res.uv[ok], truth[ok], atol=0.1)


def test_identity_kept_under_10px_motion():
    rng = np.random.default_rng(3)
    centre = PATTERN.mean(axis=0)
    truth_seq, frames = [], []
    off = np.zeros(2)
    ang = 0.0
    for _ in range(20):
        step = rng.normal(size=2)
        off = off + 10.0 * step / np.linalg.norm(step)
        ang += 0.03
        R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        t = (PATTERN - centre) @ R.T + centre + off
        truth_seq.append(t)
        frames.append(render_discs(t))
    res = run_sequence(frames, 5)
    order = initial_identities(truth_seq[0], 5)
    for r, t in zip(res, truth_seq, strict=True):
        assert r.valid.all()
        np.testing.assert_allclose(r.uv, t[order], atol=0.05)


def test_identity_kept_when_two_lights_pass_each_other():
    a0, b0 = np.array([200.0, 200.0]), np.array([300.0, 222.0])
    fixed = np.array([[150.0, 350.0], [450.0, 380.0], [500.0, 100.0]])
    frames, truth = [], []
    for k in range(35):
        a = a0 + [3.0 * k, 0.0]
        b = b0 - [3.0 * k, 0.0]
        t = np.vstack([a, b, fixed])
        truth.append(t)
        frames.append(render_discs(t, 6.0))
    assert truth[-1][0, 0] > truth[-1][1, 0]  # they did swap left-right order
    res = run_sequence(frames, 5)
    order = initial_identities(truth[0], 5)
    for r, t in zip(res, truth, strict=True):
        assert r.valid.all(), r.status_str
        np.testing.assert_allclose(r.uv, t[order], atol=0.05)


def test_merged_lights_both_invalid():
    start = np.array([[200.0, 200.0], [260.0, 200.0], [400.0, 300.0], [150.0, 350.0], [500.0, 100.0]])
    frames, truth = [], []
    for k in range(10):
        t = start.copy()
        t[0, 0] += 6.0 * k  # light 0 walks into light 1
        truth.append(t)
        frames.append(render_discs(t, 7.0))
    res = run_sequence(frames, 5)
    order = initial_identities(start, 5)
    inv = np.argsort(order)  # light index of each truth row
    la, lb = inv[0], inv[1]
    merged_frames = [k for k in range(10) if np.hypot(*(truth[k][0] - truth[k][1])) < 14.0]
    assert merged_frames, "test setup: the two lights must touch"
    for k in merged_frames:
        r = res[k]
        assert not r.valid[la] and not r.valid[lb], r.status_str
        others = [i for i in range(5) if i not in (la, lb)]
        assert r.valid[others].all()
    # before they touch, both are tracked
    assert all(res[k].valid.all() for k in range(6))
    # ... and once they separate again both are re-acquired with their identities
    frames2, truth2 = [], []
    for k in range(9, -1, -1):
        t = start.copy()
        t[0, 0] += 6.0 * k
        truth2.append(t)
        frames2.append(render_discs(t, 7.0))
    prev, lk = res[-1].uv, res[-1].last_known
    for img in frames2:
        r = track_frame(prev, img, 5, TrackParams(), lk)
        prev, lk = r.uv, r.last_known
    assert r.valid.all(), r.status_str
    np.testing.assert_allclose(r.uv, truth2[-1][order], atol=0.05)


def test_light_leaving_image_is_invalid():
    start = PATTERN.copy()
    frames, truth = [], []
    for k in range(30):
        t = start.copy()
        t[4, 0] += 10.0 * k  # light moves right, out of the image
        truth.append(t)
        frames.append(render_discs(t, 8.0))
    res = run_sequence(frames, 5)
    order = initial_identities(start, 5)
    L = int(np.argsort(order)[4])
    for r, t in zip(res, truth, strict=True):
        if t[4, 0] + 8.0 >= W - 1.5:  # touching the border or gone
            assert not r.valid[L]
        elif t[4, 0] + 8.0 < W - 4:
            assert r.valid[L]
        others = [i for i in range(5) if i != L]
        assert r.valid[others].all()
        np.testing.assert_allclose(r.uv[others], t[order][others], atol=0.05)


def test_extra_blob_reported_not_assigned():
    frames = [render_discs(PATTERN)]
    spurious = np.array([[560.0, 420.0]])
    for k in range(1, 5):
        frames.append(render_discs(np.vstack([PATTERN + k, spurious])))
    res = run_sequence(frames, 5)
    order = initial_identities(PATTERN, 5)
    for k, r in enumerate(res[1:], start=1):
        assert r.n_blobs == 6 and r.extra_blobs == 1
        assert r.valid.all()
        np.testing.assert_allclose(r.uv, (PATTERN + k)[order], atol=0.05)
        assert "extra" in r.status_str


def test_reacquisition_after_disappearing():
    order = initial_identities(PATTERN, 5)
    L = int(np.argsort(order)[2])  # light index of PATTERN row 2
    frames, truth = [], []
    for k in range(25):
        t = PATTERN + [2.0 * k, 1.0 * k]
        truth.append(t)
        shown = t if not (5 <= k < 15) else np.delete(t, 2, axis=0)
        frames.append(render_discs(shown))
    res = run_sequence(frames, 5)
    for k, (r, t) in enumerate(zip(res, truth, strict=True)):
        if 5 <= k < 15:
            assert not r.valid[L] and np.isnan(r.uv[L]).all()
            assert r.valid[[i for i in range(5) if i != L]].all()
        else:
            assert r.valid.all(), (k, r.status_str)
            np.testing.assert_allclose(r.uv, t[order], atol=0.05)
    assert "re-acquired" in res[15].status_str


def test_reacquisition_rejects_blob_near_a_valid_light():
    # a lost light is not re-acquired from a blob that sits within the gate of
    # a valid light (e.g. a reflection next to it)
    prev = PATTERN.copy()
    lk = PATTERN.copy()
    prev[2] = np.nan
    spurious = PATTERN[0] + [15.0, 0.0]
    img = render_discs(np.vstack([np.delete(PATTERN, 2, axis=0), [spurious]]), 5.0)
    r = track_frame(prev, img, 5, TrackParams(), lk)
    assert not r.valid[2]
    assert r.valid[[0, 1, 3, 4]].all()


def test_area_flags_compare_each_blob_with_the_median_of_the_others():
    rng = np.random.default_rng(6)
    for _ in range(300):
        m = int(rng.integers(1, 8))
        areas = rng.integers(20, 200, m) if rng.uniform() < 0.5 else rng.choice([50, 50, 100, 20], m)
        ratio = areas / np.array([np.median(np.delete(areas, k)) for k in range(m)]) if m > 1 else np.ones(m)
        assert merged_flags(areas).tolist() == (ratio > 1.8).tolist()
        assert partial_flags(areas).tolist() == (ratio < 0.55).tolist()
