"""Step 1 in a still scene (the doll at 320x240 in Steps 4-7): a whole light's shape verdict
flickering at the threshold of cut_flags does not lose it, and lights lost without the affine
frame are found again where they stopped, not where a coasted guess went."""

import numpy as np
import pytest
from test_light_tracker import PATTERN, render_discs

from tanview_drake.vision import tracking
from tanview_drake.vision.tracking import TrackParams, track_frame

R_PX = 7.0


def _flag_blob_near(monkeypatch: pytest.MonkeyPatch, uv: np.ndarray) -> None:
    """cut_flags flags the blob at ``uv`` as cut (a whole light at the raster's threshold)."""
    original = tracking.cut_flags

    def flagged(blobs, max_bias_px=0.1, whole=None):  # noqa: ANN001, ANN202
        out = original(blobs, max_bias_px, whole).copy()
        out[np.argmin(np.hypot(*(blobs.centroids - uv).T))] = True
        return out

    monkeypatch.setattr(tracking, "cut_flags", flagged)


@pytest.mark.parametrize("shift_px", [0.0, 3.0])
def test_a_whole_light_flagged_cut_in_a_still_scene_stays_valid(monkeypatch, shift_px):
    first = track_frame(None, render_discs(PATTERN, r=R_PX), 5, TrackParams())
    assert first.valid.all()
    moved = PATTERN + [shift_px, 0.0]
    _flag_blob_near(monkeypatch, moved[2])
    res = track_frame(first.uv, render_discs(moved, r=R_PX), 5, TrackParams(), first.last_known)
    # Still: the centroid is where an unbiased one was, so the light stays; moving: it may be cut.
    assert bool(res.valid[2]) == (shift_px == 0.0)
    assert res.valid[[0, 1, 3, 4]].all()


def _lost_with_stale_guesses(centres: np.ndarray, extra: np.ndarray | None = None) -> tracking.TrackResult:
    """Lights 1 and 2 lost for 20 frames, their guesses 100 px off (beyond the re-acquisition
    gate), no affine frame; the other three valid where they were."""
    prev = PATTERN.copy()
    prev[[1, 2]] = np.nan
    last_known = PATTERN.copy()
    last_known[[1, 2]] += [[100.0, 0.0], [100.0, 10.0]]
    drawn = centres if extra is None else np.vstack([centres, extra])
    return track_frame(
        prev,
        render_discs(drawn, r=R_PX),
        5,
        TrackParams(),
        last_known,
        velocity=np.zeros((5, 2)),
        lost_frames=np.array([0.0, 20.0, 20.0, 0.0, 0.0]),
    )


def test_lost_lights_are_found_again_where_they_stopped_in_a_still_scene():
    res = _lost_with_stale_guesses(PATTERN)
    assert res.valid.all()
    np.testing.assert_allclose(res.uv, PATTERN, atol=0.2)


def test_stale_guesses_find_nothing_while_the_scene_moves_or_with_an_extra_blob():
    moving = _lost_with_stale_guesses(PATTERN + [4.0, 0.0])
    assert not moving.valid[[1, 2]].any() and moving.valid[[0, 3, 4]].all()
    # A third leftover blob (a reflection) could be any of them: nothing is taken beyond the gate.
    extra = _lost_with_stale_guesses(PATTERN, extra=np.array([[150.0, 400.0]]))
    assert not extra.valid[[1, 2]].any()
