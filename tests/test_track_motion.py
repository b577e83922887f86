"""Step 1's tracker against the motion of the other lights (issue 14, faults 3 and 4): a lost light
is found again where the scene puts it once the others are back where they were when it was last
seen at rest (rule 10), and at rest a light cannot jump while the others stay (rule 8), with any
number of lights tracked and no speed profile. Synthetic frames through `track_frame`."""

import numpy as np
import pytest
from test_light_tracker import PATTERN, render_discs

from tanview_drake.vision import tracking
from tanview_drake.vision.tracking import TrackParams, TrackResult, displacement_field, track_frame

R_PX = 7.0


def _next(res: TrackResult, centres: np.ndarray, points: np.ndarray | None = None) -> TrackResult:
    """The tracker's next frame of discs at `centres`, carrying every state it carries (the first
    frame's result carries none but the positions, as in the LightTracker); `points`: Step 2's
    affine coordinates, or None (no frame yet)."""

    def state(x: np.ndarray) -> np.ndarray | None:
        return x if x.size else None

    return track_frame(
        res.uv,
        render_discs(centres, r=R_PX),
        5,
        TrackParams(),
        res.last_known,
        points,
        state(res.velocity),
        state(res.lost_frames),
        state(res.velocity_change),
        state(res.profile),
        state(res.light_radii),
        state(res.rest_at),
        state(res.mistracked_uv),
        state(res.tracked_frames),
    )


def _start() -> TrackResult:
    """Five lights tracked for a few frames at rest (rule 10's snapshots taken)."""
    res = track_frame(None, render_discs(PATTERN, r=R_PX), 5, TrackParams())
    for _ in range(3):
        res = _next(res, PATTERN)
    assert res.valid.all()
    return res


def test_the_displacement_field_is_exact_for_an_affine_motion_and_follows_fewer_lights():
    M, b = np.array([[0.9, -0.2], [0.3, 1.1]]), np.array([12.0, -5.0])
    after = PATTERN @ M.T + b
    np.testing.assert_allclose(displacement_field(PATTERN[:4], after[:4], PATTERN[4]), after[4:], atol=1e-9)
    # two lights: a similarity (a rotation by 90 degrees about the first); one: a translation
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])
    two = (PATTERN[:2] - PATTERN[0]) @ rot.T + PATTERN[0]
    expected = (PATTERN[2] - PATTERN[0]) @ rot.T + PATTERN[0]
    np.testing.assert_allclose(displacement_field(PATTERN[:2], two, PATTERN[2]), [expected], atol=1e-9)
    np.testing.assert_allclose(displacement_field(PATTERN[:1], PATTERN[:1] + 3.0, PATTERN[2]), [PATTERN[2] + 3.0])
    assert np.isnan(displacement_field(np.zeros((0, 2)), np.zeros((0, 2)), PATTERN[2])).all()


def _lost_out_and_back(monkeypatch: pytest.MonkeyPatch, rule_10: bool) -> tuple[TrackResult, list]:
    """Light 2 is hidden while the others go out (a turn with a shear) and come back by another
    path, 60 frames. Its guess is then put 12 radii off, as far as coasting took it in the
    full-box accuracy run 3 (81 px at 9 px radii): rule 10 must not need it. Back at rest light 2
    shows again beside a reflection (an extra blob: no light may take a blob image-wide). Returns
    the last result and every frame's (uv, valid, truth)."""
    if not rule_10:
        monkeypatch.setattr(tracking, "RETURN_RADII", -1.0)
    res = _start()
    c = PATTERN.mean(axis=0)
    frames = []
    for k in range(1, 61):
        s = np.sin(np.pi * k / 60.0)
        a, shear = 0.35 * s, 0.3 * s * (1.0 if k <= 30 else -0.2)
        M = np.array([[np.cos(a), -np.sin(a) + shear], [np.sin(a), np.cos(a)]])
        shown = (PATTERN - c) @ M.T + c + [40.0 * s, 0.0]
        res = _next(res, np.delete(shown, 2, axis=0))
        frames.append((res.uv.copy(), res.valid.copy(), shown))
    assert not res.valid[2]
    res.last_known[2] += [12.0 * R_PX, 0.0]
    reflection = PATTERN[2] + [0.0, 9.0 * R_PX]
    for _ in range(3):
        res = _next(res, np.vstack([PATTERN, reflection]))
        frames.append((res.uv.copy(), res.valid.copy(), PATTERN))
    return res, frames


def test_a_lost_light_is_found_again_when_the_others_are_back_where_they_were(monkeypatch):
    res, frames = _lost_out_and_back(monkeypatch, rule_10=True)
    assert res.valid.all()
    np.testing.assert_allclose(res.uv, PATTERN, atol=0.3)  # light 2 on its own disc
    for uv, valid, truth in frames:  # never on another light's or the reflection's position
        assert np.all(np.linalg.norm(uv[valid] - truth[valid], axis=1) < 1.0)


def test_without_rule_10_a_guess_far_off_finds_nothing(monkeypatch):
    """What rule 10 adds: from a guess that far off, the light was not found again."""
    res, _ = _lost_out_and_back(monkeypatch, rule_10=False)
    assert not res.valid[2]


def test_a_reflection_near_a_lost_light_is_not_taken_for_it_when_the_others_are_back():
    res = _start()
    res = _next(res, np.delete(PATTERN, 2, axis=0))  # light 2 hidden, the others still
    assert not res.valid[2] and res.valid[[0, 1, 3, 4]].all()
    # a blob 2 radii from where light 2 was: a whole light there would overlap its old disc by
    # little; the others are exactly back, so light 2 is where it was, and that blob is not it
    res = _next(res, np.vstack([np.delete(PATTERN, 2, axis=0), PATTERN[2] + [2.2 * R_PX, 0.0]]))
    assert not res.valid[2]
    res = _next(res, PATTERN)
    assert res.valid.all()
    np.testing.assert_allclose(res.uv, PATTERN, atol=0.3)


def test_two_lost_lights_come_back_each_to_its_own_disc():
    res = _start()
    for _ in range(20):
        res = _next(res, PATTERN[[0, 3, 4]] + [5.0, 0.0])  # 1 and 2 hidden, the others moved
    res = _next(res, PATTERN[[0, 2, 3, 4]])  # back: only light 2 shows
    assert res.valid[2] and not res.valid[1]
    np.testing.assert_allclose(res.uv[2], PATTERN[2], atol=0.3)
    res = _next(res, PATTERN)
    assert res.valid.all()
    np.testing.assert_allclose(res.uv, PATTERN, atol=0.3)


def test_three_lights_back_where_they_were_do_not_place_the_lost_ones():
    """doll_head_right after Step 8's turn: lights 1 and 2 were lost while the scene moved, and the
    three others came back to where they were in a snapshot taken at rest before; rule 10 put
    light 1 where it was then, on light 2's blob, and the identities stayed swapped for 7 s.
    Three lights fix Eq. 1's Π on their plane only: here the object turns about the plane of
    lights 0, 3 and 4 (Π gains s u e_z^T) while the image shifts out and back, and lights 1 and 2
    (z = 40) end where light 1 and a free spot were. Lights 1 and 2 hide for the last frames of
    the motion and show again at rest: each must come back on its own disc, never on the other's."""
    z = np.array([0.0, 40.0, 40.0, 0.0, 0.0])
    u = (PATTERN[1] - PATTERN[2]) / z[2]  # light 2 ends where light 1 was at the start
    points = np.column_stack([PATTERN, z])  # Step 2's affine coordinates (after Step 8, they exist)
    res = _start()
    frames, N = [], 60

    def shown_at(s: float) -> np.ndarray:
        b = 40.0 * np.array([np.sin(np.pi * s), 0.5 * np.sin(2.0 * np.pi * s)])  # never still
        return PATTERN + s * np.outer(z, u) + b

    for k in range(1, N + 1):
        truth = shown_at(k / N)
        hide = [1, 2] if k >= 0.9 * N else []
        res = _next(res, np.delete(truth, hide, axis=0), points)
        frames.append((res.uv.copy(), res.valid.copy(), truth))
    truth = shown_at(1.0)
    np.testing.assert_allclose(truth[[0, 3, 4]], PATTERN[[0, 3, 4]], atol=1e-9)  # the three are back
    np.testing.assert_allclose(truth[2], PATTERN[1], atol=1e-9)
    res = _next(res, np.delete(truth, [1, 2], axis=0), points)  # at rest, still hidden
    for _ in range(3):
        res = _next(res, truth, points)
        frames.append((res.uv.copy(), res.valid.copy(), truth))
    for uv, valid, t in frames:
        assert np.all(np.linalg.norm(uv[valid] - t[valid], axis=1) < 1.0)
    assert res.valid.all()


def test_a_field_that_extrapolates_far_past_the_lights_predicts_nothing():
    """Rule 10's field from four lights nearly on one line, each back to within a radius but
    sheared across it, throws a light far off that line by many radii: that is no return to
    the snapshot, and the light is not predicted; the same lights back exactly predict it."""
    snap = np.array([[100.0, 200.0], [140.0, 201.0], [180.0, 199.0], [220.0, 200.5], [160.0, 320.0]])
    tracked = np.array([True, True, True, True, False])
    profile = np.ones((5, 2))
    uv = snap.copy()
    uv[:4, 1] += np.array([-1.0, 1.0, 1.0, -1.0]) * 0.8 * R_PX  # within a radius RMS, not one motion
    assert tracking._return_prediction(4, uv, tracked, snap, profile, R_PX) is None
    back = tracking._return_prediction(4, snap, tracked, snap, profile, R_PX)
    assert back is not None
    np.testing.assert_allclose(back[0], snap[4], atol=1e-6)


def test_at_rest_a_light_that_jumps_while_the_others_stay_is_mis_tracked_with_four_lights():
    """The faulted 320x240 run at 22.03 s (issue 14 fault 4): four lights tracked at rest, one
    hidden, no speed profile; light 4's blob is moved 1.5 radii for a frame (a mis-track), and in
    the next frame a reflection lies where its false velocity would take it. It must stay on its
    own disc: the jump is not learnt as its motion. With four lights the estimator cannot reject
    it (four fit any Π): it is reported invalid for that frame, and tracked on."""
    res = _start()
    res = _next(res, np.delete(PATTERN, 1, axis=0))  # light 1 hidden
    res.profile[:] = 0.0  # the scene has not moved: no speed profile to hold a jump against
    jump = np.array([0.0, -1.5 * R_PX])
    shown = np.delete(PATTERN, 1, axis=0)
    shown[3] = PATTERN[4] + jump
    res = _next(res, shown)
    assert not res.valid[4] and np.isnan(res.uv[4]).all()  # withheld: no measurement for Π...
    assert res.valid[[0, 2, 3]].all()
    np.testing.assert_allclose(res.mistracked_uv[4], shown[3], atol=0.3)  # ...but kept for the next frame
    assert np.isnan(np.delete(res.mistracked_uv, 4, axis=0)).all()
    np.testing.assert_allclose(res.last_known[4], PATTERN[4], atol=0.3)  # where the light is
    np.testing.assert_allclose(res.velocity[4], 0.0, atol=0.3)
    reflection = PATTERN[4] + 2.0 * jump + [-1.0, 0.0]
    res = _next(res, np.vstack([np.delete(PATTERN, 1, axis=0), reflection]))
    assert res.valid[4]
    np.testing.assert_allclose(res.uv[4], PATTERN[4], atol=0.3)
    assert not res.valid[1]  # the reflection is nobody's


def test_a_light_that_jumps_while_the_others_move_is_judged_by_its_speed_profile_only():
    """Without a profile, nothing bounds a light's motion against the others' while they move
    (parallax): two lights moving eight times as fast as the others from the first frame are
    not mis-tracked."""
    res = _start()
    res.profile[:] = 0.0
    moved = PATTERN + [1.0, 0.5]
    moved[[3, 4]] = PATTERN[[3, 4]] + [[8.0, 0.0], [-8.0, 0.0]]
    res = _next(res, moved)
    assert res.valid.all()
    np.testing.assert_allclose(res.last_known, moved, atol=0.3)


def test_at_rest_a_light_that_jumps_with_five_lights_stays_valid_for_the_estimator():
    """Five lights valid: the estimator rejects one mis-tracked light by Eq. 1 fitted to the other
    four, so the tracker reports its measurement (valid), but tracks it on where the others' motion
    puts it, and the next frame finds it on its own disc."""
    res = _start()
    res.profile[:] = 0.0
    shown = PATTERN.copy()
    shown[4] += [0.0, -1.5 * R_PX]
    res = _next(res, shown)
    assert res.valid.all()
    np.testing.assert_allclose(res.uv[4], shown[4], atol=0.3)
    assert np.isnan(res.mistracked_uv).all()
    # doubted all the same: the LightTracker's Property 1 takes the fit's residual for its error
    assert res.mistracked.tolist() == [False, False, False, False, True]
    np.testing.assert_allclose(res.last_known[4], PATTERN[4], atol=0.3)
    res = _next(res, PATTERN)
    assert res.valid.all()
    np.testing.assert_allclose(res.uv, PATTERN, atol=0.3)


def test_five_lights_of_which_one_has_no_affine_coordinates_do_not_let_the_estimator_reject_one():
    """The estimator checks a light only against lights with affine coordinates (Step 2's frame):
    five valid lights, one of them without, are four it can fit, and the mis-tracked light is
    withheld."""
    res = _start()
    res.profile[:] = 0.0
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [np.nan] * 3])
    shown = PATTERN.copy()
    shown[2] += [1.5 * R_PX, 0.0]
    res = _next(res, shown, points)
    assert not res.valid[2] and res.valid[[0, 1, 3, 4]].all()
    res = _next(res, PATTERN, points)
    assert res.valid.all()
    np.testing.assert_allclose(res.uv, PATTERN, atol=0.3)


def test_two_lights_that_start_to_cross_while_the_others_stay_are_followed_and_valid():
    """Not a rigid scene (the crossing tests' synthetic motion): two lights start to move towards
    each other at 0.6 radii a frame while three stay. The first frame doubts them (a light cannot
    move while the others stay, rule 8); their next frames move again by as much, a constant
    velocity no jump has: they are followed, valid in every frame (five lights)."""
    res = _start()
    centres = PATTERN.copy()
    for _ in range(8):
        centres[3] += [0.6 * R_PX, 0.0]
        centres[4] -= [0.6 * R_PX, 0.0]
        res = _next(res, centres)
        assert res.valid.all(), res.status_str
        np.testing.assert_allclose(res.uv, centres, atol=0.3)
    np.testing.assert_allclose(res.last_known, centres, atol=0.3)


def test_in_a_fast_sweep_only_the_light_that_jumps_is_withheld_not_the_fastest():
    """The faulted 320x240 run's sweep at 0.43 s: the lights move along their speed profile, one at
    four times the others' speed; with one light hidden, another's blob jumps 1.5 radii along its
    own motion. Fitted with that light in it, the others' speed ratio makes the fast light look
    off: only the light that jumped is mis-tracked (withheld: four lights), the fast one stays
    valid, and the next frame tracks both on."""
    res = _start()
    profile = np.array([[-0.5, 0.0], [1.2, 0.0], [4.5, 0.0], [1.8, 0.0], [-0.2, 0.0]])
    centres = PATTERN.copy()
    for _ in range(4):  # the sweep: every light at its own speed, light 0 hidden
        centres = centres + profile
        res = _next(res, np.delete(centres, 0, axis=0))
    assert res.valid[1:].all() and not res.valid[0]
    centres = centres + profile
    shown = centres.copy()
    shown[3] += [1.5 * R_PX, 0.0]
    res = _next(res, np.delete(shown, 0, axis=0))
    assert res.valid[[1, 2, 4]].all() and not res.valid[3]
    np.testing.assert_allclose(res.uv[2], centres[2], atol=0.3)
    np.testing.assert_allclose(res.last_known[3], centres[3], atol=0.5)
    centres = centres + profile
    res = _next(res, np.delete(centres, 0, axis=0))
    assert res.valid[1:].all()
    np.testing.assert_allclose(res.uv[1:], centres[1:], atol=0.3)


def test_the_light_tracker_reports_a_withheld_light_as_mis_tracked_then_valid_again():
    """The LightTracker's ports: the withheld light is invalid in `light_valid` and NaN in
    `light_uv`, its `light_status` LIGHT_MISTRACKED and `light_predicted_uv` where the light is;
    the next frame measures it again."""
    from test_light_tracker import step

    from tanview_drake.systems.light_tracker import LIGHT_MISTRACKED, LIGHT_VALID, LightTracker

    tracker = LightTracker(5)
    ctx = tracker.CreateDefaultContext()
    hidden = np.delete(PATTERN, 1, axis=0)
    step(tracker, ctx, render_discs(PATTERN, r=R_PX))
    for _ in range(3):
        step(tracker, ctx, render_discs(hidden, r=R_PX))
    shown = hidden.copy()
    shown[3] = PATTERN[4] + [0.0, -1.5 * R_PX]
    step(tracker, ctx, render_discs(shown, r=R_PX))
    valid = tracker.GetOutputPort("light_valid").Eval(ctx)
    status = tracker.GetOutputPort("light_status").Eval(ctx)
    assert valid[4] == 0.0 and np.isnan(tracker.GetOutputPort("light_uv").Eval(ctx)[8:]).all()
    assert status[4] == LIGHT_MISTRACKED and valid[[0, 2, 3]].all()
    shown_uv = tracker.GetOutputPort("light_predicted_uv").Eval(ctx).reshape(5, 2)
    np.testing.assert_allclose(shown_uv[4], PATTERN[4], atol=0.3)
    step(tracker, ctx, render_discs(hidden, r=R_PX))
    assert tracker.GetOutputPort("light_status").Eval(ctx)[4] == LIGHT_VALID
    np.testing.assert_allclose(tracker.GetOutputPort("light_uv").Eval(ctx)[8:], PATTERN[4], atol=0.3)


def test_a_light_found_again_in_the_previous_frame_is_not_withheld():
    """Its own motion is not measured yet (Step 2's sweep in the full-box accuracy run 3: two lights
    coming apart after a merge, one moving eight pixels a frame against the others' one or two):
    with four lights, a doubt of it does not withhold it; one tracked for two frames more is."""
    res = _start()
    for _ in range(2):
        res = _next(res, np.delete(PATTERN, [1, 2], axis=0))  # lights 1 and 2 hidden
    res = _next(res, np.delete(PATTERN, 1, axis=0))  # light 2 back
    assert res.valid[2] and res.tracked_frames[2] == 1
    res.profile[:] = 0.0
    shown = np.delete(PATTERN, 1, axis=0)
    shown[1] = PATTERN[2] + [1.5 * R_PX, 0.0]
    first = _next(res, shown)
    assert first.mistracked[2] and first.valid[2]  # doubted, but its motion is its first measured
    res = _next(res, np.delete(PATTERN, 1, axis=0))
    assert res.tracked_frames[2] == 2
    res.profile[:] = 0.0
    again = _next(res, shown)
    assert again.mistracked[2] and not again.valid[2]
