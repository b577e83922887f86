"""Two lights merged into one blob as a measurement (issue 14): the blob's centroid is the image of
the point (1 - t) X_i + t X_j (the midpoint for equal discs), one more point for Π(t) when only
three lights are valid; refused when the blob is not two whole lights; identities kept through
the split."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from tanview_drake.core import affine
from tanview_drake.systems.affine_estimator import FRAME_READY, AffineEstimator
from tanview_drake.systems.port_types import merged_pairs, pair_ports
from tanview_drake.vision.detection import detect_blobs, merged_pair_fraction
from tanview_drake.vision.tracking import track_frame

RNG = np.random.default_rng(7)
POINTS = RNG.uniform(-1, 1, (5, 3))


def disc_image(discs: list[tuple[float, float, float]], size: tuple[int, int] = (160, 120), ss: int = 6, cut=None):
    """White discs (x, y, radius; px) on black, anti-aliased by supersampling; `cut` (a, b, c, w)
    blacks out the band c < a x + b y < c + w (a rod in front)."""
    W, H = size
    y, x = np.mgrid[0 : H * ss, 0 : W * ss]
    x, y = (x + 0.5) / ss - 0.5, (y + 0.5) / ss - 0.5
    m = np.zeros(x.shape, bool)
    for cx, cy, r in discs:
        m |= (x - cx) ** 2 + (y - cy) ** 2 <= r * r
    if cut is not None:
        band = cut[0] * x + cut[1] * y
        m &= ~((band > cut[2]) & (band < cut[2] + cut[3]))
    return (m.reshape(H, ss, W, ss).mean(axis=(1, 3)) * 255).round().astype(np.uint8)


def projection(theta: float) -> tuple[np.ndarray, np.ndarray]:
    """An orthographic camera turned by theta about the image's y axis (exact Eq. 1)."""
    c, s = np.cos(theta), np.sin(theta)
    return 100.0 * np.array([[c, 0.0, s], [0.0, 1.0, 0.0]]), np.array([80.0, 60.0])


# --- Eq. 1 with merged pairs ------------------------------------------------------------------
@pytest.mark.parametrize("t", [0.5, 0.3])
def test_three_lights_and_a_pair_give_the_five_light_projection(t):
    Pi, o = np.array([[90.0, -20.0, 35.0], [15.0, 80.0, -40.0]]), np.array([320.0, 240.0])
    uv = POINTS @ Pi.T + o
    Pi5, o5 = affine.projection_matrix(POINTS, uv)
    valid = np.array([True, False, True, True, False])
    with pytest.raises(affine.DegenerateFrameError):
        affine.projection_matrix(POINTS, uv, valid)
    blob = (1 - t) * uv[1] + t * uv[4]  # the centroid of lights 1 and 4 merged
    Pi3, o3 = affine.projection_matrix_merged(POINTS, uv, valid, np.array([[1, 4]]), blob[None], np.array([t]))
    np.testing.assert_allclose(Pi3, Pi5, atol=1e-9)
    np.testing.assert_allclose(o3, o5, atol=1e-9)
    # A merged blob is never one light's position: a pair with a valid light is left out.
    with pytest.raises(affine.DegenerateFrameError):
        affine.projection_matrix_merged(POINTS, uv, valid, np.array([[0, 4]]), blob[None], np.array([t]))


def test_pair_ports_round_trip():
    partner, uv, w = pair_ports(5, np.array([[3, 1]]), np.array([[10.0, 20.0]]), np.array([0.4]))
    assert partner.tolist() == [-1, 3, -1, 1, -1]
    P, Q, t = merged_pairs(partner, uv, w)
    assert P.tolist() == [[1, 3]]  # i < j: t is the weight of the second light
    np.testing.assert_allclose(Q, [[10.0, 20.0]])
    np.testing.assert_allclose(t, [0.6])


def test_estimator_fits_pi_to_three_lights_and_a_merged_pair():
    est = AffineEstimator(5, period=1.0)
    sim = Simulator(est)
    ctx = sim.get_mutable_context()
    t = 0.0
    for theta, rec in [(a, True) for a in np.linspace(-0.5, 0.5, 21)] + [(0.2, False)]:
        Pi, o = projection(theta)
        est.GetInputPort("light_uv").FixValue(ctx, (POINTS @ Pi.T + o).ravel())
        est.GetInputPort("light_valid").FixValue(ctx, np.ones(5))
        est.GetInputPort("recording").FixValue(ctx, [float(rec)])
        t += 1.0
        sim.AdvanceTo(t - 0.5)
    assert est.GetOutputPort("frame_status").Eval(ctx)[0] == FRAME_READY

    def fitted(uv: np.ndarray, valid: np.ndarray, pairs=None, pair_uv=None, pair_t=None) -> np.ndarray:
        nonlocal t
        est.GetInputPort("light_uv").FixValue(ctx, np.where(valid[:, None], uv, np.nan).ravel())
        est.GetInputPort("light_valid").FixValue(ctx, valid.astype(float))
        est.GetInputPort("recording").FixValue(ctx, [0.0])
        if pairs is not None:
            partner, puv, w = pair_ports(5, pairs, pair_uv, pair_t)
            est.GetInputPort("light_partner").FixValue(ctx, partner)
            est.GetInputPort("light_pair_uv").FixValue(ctx, puv)
            est.GetInputPort("light_pair_weight").FixValue(ctx, w)
        t += 1.0
        sim.AdvanceTo(t - 0.5)
        if est.GetOutputPort("projection_valid").Eval(ctx)[0] < 0.5:
            return np.full(8, np.nan)
        return est.GetOutputPort("projection").Eval(ctx).copy()

    Pi, o = projection(0.35)
    uv = POINTS @ Pi.T + o
    five = fitted(uv, np.ones(5, bool))
    three = np.array([True, True, False, True, False])
    assert np.isnan(fitted(uv, three)).all()  # three lights: Π undefined
    pair_t = 0.45
    merged = fitted(uv, three, np.array([[2, 4]]), ((1 - pair_t) * uv[2] + pair_t * uv[4])[None], np.array([pair_t]))
    np.testing.assert_allclose(merged, five, atol=1e-6)


# --- the blob: two whole lights, or not --------------------------------------------------------
def _blob_at(b, uv: np.ndarray) -> int:
    return int(np.argmin(np.hypot(*(b.centroids - uv).T)))


@pytest.mark.parametrize("ratio", [1.0, 1.08])
def test_merged_blob_centroid_is_the_point_the_radii_give(ratio):
    R, c1 = 4.5, np.array([50.3, 40.2])
    c2 = c1 + 5.0 * np.array([0.95, 0.31])
    others = [(120.0, 30.0, R), (30.0, 90.0, R), (125.0, 95.0, R)]
    b = detect_blobs(disc_image([(*c1, R), (*c2, R * ratio), *others]))
    j = _blob_at(b, 0.5 * (c1 + c2))
    whole = [i for i in range(len(b)) if i != j]
    t, sep = merged_pair_fraction(b, j, R, R * ratio, float(np.median(b.fill[whole])))
    assert abs(sep - 5.0) < 0.3
    # The centroid is the image of the point at t, to a tenth of a pixel (the tracker's bias bound),
    # while the midpoint is off by more than that when the lights differ in size.
    assert np.hypot(*(b.centroids[j] - ((1 - t) * c1 + t * c2))) < 0.1
    assert (ratio == 1.0) == (abs(t - 0.5) < 0.01)
    # Read with the wrong sizes (the perspective ignored) the merge is refused, not misread.
    if ratio != 1.0:
        assert np.isnan(merged_pair_fraction(b, j, R * ratio, R * ratio**-1, float(np.median(b.fill[whole])))[0])


@pytest.mark.parametrize("kind", ["cut", "three"])
def test_a_blob_that_is_not_two_whole_lights_is_refused(kind):
    R, c1 = 4.5, np.array([50.3, 40.2])
    c2 = c1 + 5.0 * np.array([0.95, 0.31])
    discs = [(*c1, R), (*c2, R), (120.0, 30.0, R), (30.0, 90.0, R), (125.0, 95.0, R)]
    cut = None
    if kind == "three":
        discs.append((*(c2 + 3.0 * np.array([0.3, -0.95])), R))
    else:
        cut = (1.0, 0.0, c2[0] + 1.5, 2.0)  # a rod across the second light
    b = detect_blobs(disc_image(discs, cut=cut))
    j = _blob_at(b, 0.5 * (c1 + c2))
    whole = [i for i in range(len(b)) if i != j]
    assert np.isnan(merged_pair_fraction(b, j, R, R, float(np.median(b.fill[whole])))[0])


# --- the tracker: report the pair, refuse it when cut, keep the identities through the split ----
# Lights 0 and 1 differ mostly in depth: turning the camera about y carries them through each other
# in the image (they cross, merged for ~30 frames) and out on the other side.
CROSSING = np.array([[-0.05, -0.2, -0.5], [0.05, -0.2, 0.5], [-0.45, 0.3, 0.1], [0.4, 0.25, -0.3], [0.1, 0.4, 0.4]])


def _or_none(a: np.ndarray) -> np.ndarray | None:
    """A previous result's per-light array, None where that frame had none (the first frame)."""
    return a if np.size(a) else None


def test_tracker_reports_a_merged_pair_and_keeps_identities_through_the_crossing():
    R = 4.5
    thetas = np.deg2rad(np.linspace(6.0, -18.0, 81))
    true = [CROSSING @ projection(th)[0].T + projection(th)[1] for th in thetas]
    cut_frame = 40  # mid-merge: a rod across one side of the merged blob, for one frame
    res, ident, seen_pair, refused_cut = None, None, 0, False
    for f, uv_true in enumerate(true):
        cut = None
        if f == cut_frame:
            mid = uv_true[:2].mean(axis=0)
            cut = (1.0, 0.0, mid[0] + 2.0, 2.0)
        img = disc_image([(u, v, R) for u, v in uv_true], cut=cut)
        if res is None:
            res = track_frame(None, img, 5)
            assert res.valid.all()
            # identity k is true light ident[k]
            ident = np.array([int(np.argmin(np.hypot(*(uv_true - q).T))) for q in res.uv])
            continue
        res = track_frame(
            res.uv,
            img,
            5,
            last_known=res.last_known,
            points=CROSSING[ident],
            **{k: _or_none(getattr(res, k)) for k in ("velocity", "velocity_change", "profile", "light_radii")},
            lost_frames=_or_none(res.lost_frames),
        )
        truth = uv_true[ident]
        # A valid light is where its own true light is: never the other one's (no swap).
        np.testing.assert_allclose(res.uv[res.valid], truth[res.valid], atol=0.5)
        a, b = np.flatnonzero(np.isin(ident, [0, 1]))
        if f == cut_frame:
            refused_cut = not res.pairs.size
            continue
        if res.pairs.size:
            assert sorted(res.pairs[0].tolist()) == [a, b]
            assert not res.valid[[a, b]].any()  # never either light's position
            i, j = res.pairs[0]
            point = (1 - res.pair_t[0]) * truth[i] + res.pair_t[0] * truth[j]
            np.testing.assert_allclose(res.pair_uv[0], point, atol=0.1)
            seen_pair += 1
    assert seen_pair >= 10
    assert refused_cut
    assert res.valid.all()  # apart again at the end, each with its own identity


def test_a_pair_needs_both_predictions_inside_the_blob():
    from tanview_drake.vision.tracking import _merged_pairs

    R, c1 = 4.5, np.array([50.3, 40.2])
    c2 = c1 + 5.0 * np.array([0.95, 0.31])
    others = np.array([[120.0, 30.0], [30.0, 90.0], [125.0, 95.0]])
    b = detect_blobs(disc_image([(*c1, R), (*c2, R), *[(u, v, R) for u, v in others]]))
    clean = np.ones(len(b), bool)
    j = _blob_at(b, 0.5 * (c1 + c2))
    clean[j] = False
    taken = {_blob_at(b, q) for q in others}
    radii = np.full(5, R)
    candidate = np.array([True, True, False, False, False])
    predicted = np.vstack([c1, c2, others])
    pairs, blobs_, t, _ = _merged_pairs(b, clean, predicted, candidate, taken, 3 * R, radii, 0.1)
    assert pairs.tolist() == [[0, 1]] and blobs_.tolist() == [j] and abs(t[0] - 0.5) < 0.01
    # A light whose guess lies beyond the blob (a radius past its end), though within the gate
    # and nearer to it than to any other blob, is not half of it.
    away = 0.5 * (c1 + c2) + (2.5 + R + 2.0) * np.array([0.95, 0.31])
    predicted[1] = away
    pairs, _, _, notes = _merged_pairs(b, clean, predicted, candidate, taken, 3 * R, radii, 0.1)
    assert pairs.size == 0 and notes
