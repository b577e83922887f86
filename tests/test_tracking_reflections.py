"""Step 1 under reflections and merges (issue 14, fault 4; issue 10's swaps): a blob mis-tracked
for one frame keeps its light in its gate and out of the hidden lights' predictions, a lost light
whose own blob is still seen cut does not take another blob, and two lights lost in one blob
through a stop and a return come apart with their own identities."""

import numpy as np
from test_blobs import PATTERN
from test_blobs import render_discs as render_discs_8
from test_light_tracker import render_discs

from tanview_drake.core import affine
from tanview_drake.vision.assignment import gated_assignment
from tanview_drake.vision.tracking import TrackParams, TrackResult, track_frame

R_PX = 7.0


def run_tracked(frames: list[np.ndarray], n: int, points: np.ndarray | None = None) -> list[TrackResult]:
    """track_frame over a sequence with every piece of state carried, as the LightTracker does."""
    out, r = [], None
    for img in frames:
        if r is None:
            r = track_frame(None, img, n, TrackParams(), None, points)
        else:
            carried = (
                r.velocity,
                r.lost_frames,
                r.velocity_change,
                r.profile,
                r.light_radii,
                r.rest_at,
                r.mistracked_uv,
                r.tracked_frames,
            )
            state = [a if a.size else None for a in carried]
            r = track_frame(r.uv, img, n, TrackParams(), r.last_known, points, *state)
        out.append(r)
    return out


def identity_errors(res: list[TrackResult], truths: list[np.ndarray]) -> list[float]:
    """Each frame's largest distance of a valid identity from the light it was first given."""
    ident = np.argmin(np.linalg.norm(res[0].uv[:, None] - truths[0][None], axis=2), axis=1)
    return [
        float(np.max(np.linalg.norm(r.uv[r.valid] - c[ident][r.valid], axis=1), initial=0.0))
        for r, c in zip(res, truths, strict=True)
    ]


def test_gated_assignment_takes_one_gate_per_row():
    prev = np.array([[0.0, 0.0], [100.0, 0.0]])
    dets = np.array([[15.0, 0.0], [115.0, 0.0]])
    assert gated_assignment(prev, dets, 10.0).tolist() == [-1, -1]
    assert gated_assignment(prev, dets, np.array([10.0, 20.0])).tolist() == [-1, 1]


def moving_pattern(frames: int, step: np.ndarray) -> list[np.ndarray]:
    return [PATTERN + k * step for k in range(frames)]


def test_a_blob_mistracked_for_one_frame_keeps_its_light():
    """Light 2's blob is displaced by 1.8 light radii in one frame of a steady motion: its next
    constant-velocity prediction is then 3.6 radii off, beyond the gate, unless the gate widens
    by the change of velocity. The light stays valid, on its own blob, in every frame."""
    truths = moving_pattern(8, np.array([4.0, 1.0]))
    drawn = [c.copy() for c in truths]
    drawn[4][2] += 1.8 * R_PX * np.array([-1.0, -0.25]) / np.hypot(1.0, 0.25)
    res = run_tracked([render_discs(c, r=R_PX) for c in drawn], 5)
    assert all(r.valid.all() for r in res), [r.status_str for r in res]
    err = identity_errors(res, truths)
    assert max(err[:4] + err[5:]) < 0.2 and err[4] < 1.9 * R_PX


def test_a_mistracked_light_does_not_move_the_hidden_lights_prediction():
    """With one light hidden, four valid lights fit Eq. 1 exactly: a blob mis-tracked among them
    would carry its error to the hidden light's prediction. It is left out of that fit, and
    reported invalid for that frame (withheld, rule 8: the estimator cannot reject it by the fit
    of the other three), then measured again."""
    X = np.array([[-0.08, -0.06, 0.0], [0.08, -0.06, 0.03], [-0.07, 0.07, -0.02], [0.07, 0.07, 0.04], [0.0, 0.0, 0.09]])

    def view(a: float) -> np.ndarray:
        R = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
        return X @ (1500.0 * R[:2]).T + [320.0, 240.0]

    truths = [view(a) for a in np.linspace(-0.1, 0.1, 12)]
    first = track_frame(None, render_discs(truths[0], r=R_PX), 5)
    ident = np.argmin(np.linalg.norm(first.uv[:, None] - truths[0][None], axis=2), axis=1)  # identity -> light
    points = affine.factorize(np.array(truths)[:, ident]).points
    drawn = [c.copy() for c in truths]
    hidden, mistracked, k = 4, 1, 8
    for c in drawn[6:]:
        c[hidden] = [-100.0, -100.0]  # out of the image
    drawn[k][mistracked] += [1.5 * R_PX, 0.0]
    res = run_tracked([render_discs(c, r=R_PX) for c in drawn], 5, points)
    slot = int(np.flatnonzero(ident == hidden)[0])
    light = int(np.flatnonzero(ident == mistracked)[0])
    assert res[k].valid.sum() == 3 and not res[k].valid[light]
    assert res[k + 1].valid[light]
    assert sum(r.predicted[slot] for r in res[6:]) >= 4
    for j in range(6, 12):
        if res[j].predicted[slot]:
            assert np.hypot(*(res[j].last_known[slot] - truths[j][hidden])) < 0.2 * R_PX, j


def test_a_lost_light_whose_blob_is_seen_cut_takes_no_other_blob():
    """Light 0 is lost and its blob is still there, cut; a whole blob (a reflection) lies within
    its re-acquisition gate but outside every tracked light's gate. The light stays lost: the
    cut blob is its own."""
    img = render_discs_8(np.vstack([PATTERN, PATTERN[0] + [0.0, -50.0]]))
    x, y = PATTERN[0]
    img[int(y) - 12 : int(y) + 12, int(x) + 3 : int(x) + 12, :3] = 30
    prev = PATTERN.copy()
    prev[0] = np.nan
    r = track_frame(prev, img, 5, TrackParams(), PATTERN.copy(), None, np.zeros((5, 2)), np.array([2.0, 0, 0, 0, 0]))
    assert not r.valid[0], r.status_str
    assert r.valid[1:].all()


def test_two_lights_merged_through_a_stop_and_return_keep_their_identities():
    """Two lights approach, merge, the motion stops and goes back along the same path (a sweep
    and its return), and they come apart where they met: through the stop the lost lights coast
    along their speed profile (its scale 0 at rest, negative on the way back), not at the others'
    mean motion, so each blob gets its own identity again."""
    start = np.array([[300.0, 200.0], [340.0, 206.0], [250.0, 300.0], [400.0, 320.0], [330.0, 380.0]])
    u = np.array([[1.0, 0.0], [-1.0, 0.0], [0.3, 0.2], [0.25, -0.1], [0.35, 0.15]])
    go = 22.0 * (1.0 - np.cos(np.linspace(0.0, np.pi, 24))) / 2.0
    path = np.r_[go, np.full(4, go[-1]), go[::-1]]
    truths = [start + s * u for s in path]
    res = run_tracked([render_discs(c, r=R_PX) for c in truths], 5)
    lost = "".join("x" if not r.valid[:2].any() else "." for r in res)
    assert "x" * 16 in lost, lost  # both lost for longer than they coast at the start of a loss
    assert res[-1].valid.all(), res[-1].status_str
    assert max(identity_errors(res, truths)) < 0.2


def test_a_jump_of_the_whole_image_is_not_a_mistracked_light():
    """A camera bump moves every light at once, unlike their speed profile: at most a minority is
    doubted in that frame, and from the next frame on every light's motion is measured from its
    blob again (no belief left off its measurement)."""
    truths = moving_pattern(12, np.array([2.0, 0.0]))
    for c in truths[6:]:
        c += [0.0, 0.9 * R_PX]
    res = run_tracked([render_discs(c, r=R_PX) for c in truths], 5)
    assert all(r.valid.all() for r in res), [r.status_str for r in res]
    assert max(identity_errors(res, truths)) < 0.2
    for r in res[8:]:
        np.testing.assert_allclose(r.last_known, r.uv, atol=1e-9)
        assert np.abs(r.velocity - [2.0, 0.0]).max() < 0.2
