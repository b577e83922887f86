"""A light lost for a frame or two where Eq. 1 from the four others is off (Step 1, rule 5; the
exploration run at turntable -56 deg): its own constant-velocity prediction finds it again, and no
velocity is learnt from the jump between its measurement and that prediction (which threw it out
of its gate every third frame and swapped it with a neighbour 36 px away)."""

import numpy as np
import pytest
from test_light_tracker import render_discs

from tanview_drake.vision.tracking import TrackParams, TrackResult, track_frame

R_PX = 6.0
# Image positions of five lights, drifting right and down at constant velocity (px per frame).
UV0 = np.array([[200.0, 150.0], [236.0, 150.0], [300.0, 260.0], [380.0, 170.0], [250.0, 330.0]])
VEL = np.array([0.8, 0.3])
# Affine coordinates the tracker is given: Eq. 1 fitted to any four explains them exactly, and
# puts light 1 (of the row's pair) where the image does not have it (the perspective error
# Eq. 1 of four lights takes up whole far from Step 2's sweep).
A = np.array([[-60.0, -40.0, 10.0], [55.0, -35.0, -20.0], [0.0, 10.0, 45.0], [-45.0, 50.0, -25.0], [50.0, 30.0, 0.0]])
OFF_RADII = 1.8  # light 1's Eq. 1 error from the other four, in light radii (inside the gate)


def _points() -> np.ndarray:
    """Affine coordinates under which Eq. 1 of lights 0, 2, 3, 4 misses light 1 by OFF_RADII."""
    others = [0, 2, 3, 4]
    X = np.c_[A[others], np.ones(4)]
    # The affine map (image from affine coordinates) that takes the four to their images.
    M, *_ = np.linalg.lstsq(X, UV0[others], rcond=None)
    pts = A.copy()
    # Light 1's coordinates moved so that the map puts it OFF_RADII radii up-left of its image.
    target = UV0[1] + OFF_RADII * R_PX * np.array([-0.8, -0.6])
    step, *_ = np.linalg.lstsq(M[:3].T, target - np.r_[A[1], 1.0] @ M, rcond=None)
    pts[1] = A[1] + step
    return pts


def _run(hidden: dict[int, list[int]], frames: int = 40) -> list[TrackResult]:
    """Track the scene with the lights ``hidden[k]`` left out of frame k; every result."""
    p, points = TrackParams(expected_size=(640, 480)), _points()
    res = track_frame(None, render_discs(UV0, r=R_PX), 5, p)
    assert res.valid.all()
    order = [int(np.argmin(np.linalg.norm(UV0 - u, axis=1))) for u in res.uv]
    out = []
    for k in range(1, frames):
        uv = UV0 + k * VEL
        shown = [i for i in range(5) if i not in hidden.get(k, [])]
        res = track_frame(
            res.uv,
            render_discs(uv[shown], r=R_PX),
            5,
            p,
            res.last_known,
            points[order],
            *(
                None if np.size(v) == 0 else v  # (the first frame's result has none yet)
                for v in (
                    res.velocity,
                    res.lost_frames,
                    res.velocity_change,
                    res.profile,
                    res.light_radii,
                    res.rest_at,
                    res.mistracked_uv,
                    res.tracked_frames,
                )
            ),
        )
        res.order, res.truth, res.shown = order, uv, shown
        out.append(res)
    return out


def _check(results: list[TrackResult]) -> None:
    for k, res in enumerate(results, start=1):
        for ident, light in enumerate(res.order):
            if light in res.shown:
                # Every light in view is found, on its own blob (no swap, no drop)...
                assert res.valid[ident], (k, light, res.status_str)
                assert np.linalg.norm(res.uv[ident] - res.truth[light]) < 0.5, (k, light)
            # ... and moves as the scene does, seen or not.
            assert np.linalg.norm(res.velocity[ident] - VEL) < 0.2 * R_PX, (k, light, res.velocity[ident])


def test_a_light_lost_for_one_frame_every_third_keeps_its_motion() -> None:
    """Light 1 hidden one frame in three (a cut flag flickering): Eq. 1 of the four others is
    1.8 radii off it, yet it is back in every frame it is seen, with the scene's velocity."""
    _check(_run({k: [1] for k in range(8, 38, 3)}))


def test_two_neighbours_lost_together_come_back_with_their_identities() -> None:
    """Light 1 hidden for a frame, then it and its neighbour 36 px away for one frame (no Eq. 1
    with three lights): both come back to their own blobs (the 46-frame swap at k = 1086)."""
    _check(_run({8: [1], 10: [1], 11: [0, 1], 14: [1], 15: [0, 1], 16: [1]}))


def _cut_frame(uv: np.ndarray, light: int, depth_radii: float) -> np.ndarray:
    """The discs at ``uv`` with light ``light``'s right-hand cap beyond ``depth_radii`` radii of
    its centre cut off (a straight occluder's edge)."""
    img = render_discs(uv, r=R_PX)
    cx, cy = uv[light]
    x0 = int(np.ceil(cx + depth_radii * R_PX))
    img[int(cy - R_PX - 3) : int(cy + R_PX + 4), x0 : int(cx + R_PX + 4), :3] = 0
    return img


@pytest.mark.parametrize("depth_radii", [0.6, 0.8, 0.9])
def test_a_light_cut_in_motion_is_flagged_or_within_issue_10s_bound(depth_radii: float) -> None:
    """The hysteresis of rule 3 (a light whole before keeps the raster's full allowance) keeps no
    light more than issue 10's 0.2 px from its image, and a deep cut (a cap of 0.2-0.4 radii) is
    flagged at once."""
    p = TrackParams(expected_size=(640, 480))
    res = track_frame(None, render_discs(UV0, r=R_PX), 5, p)
    who = [int(np.argmin(np.linalg.norm(UV0 - u, axis=1))) for u in res.uv].index(2)
    for k in range(1, 6):
        uv = UV0 + k * VEL
        image = _cut_frame(uv, 2, depth_radii) if k == 5 else render_discs(uv, r=R_PX)
        res = track_frame(res.uv, image, 5, p, res.last_known, None, None if k == 1 else res.velocity)
        assert res.valid.sum() >= 4, (k, res.status_str)
    if depth_radii <= 0.8:
        assert not res.valid[who], res.status_str
    if res.valid[who]:
        assert np.linalg.norm(res.uv[who] - uv[2]) <= 0.2
