"""cut_flags' allowance for blobs seen whole before (Step 1, rule 3's hysteresis): the raster's
cap, not twice the frame's median third moment, and nothing else relaxed."""

import numpy as np

from tanview_drake.vision.detection import Blobs, cut_flags


def _blobs(asymmetry: list[float], radius: float = 9.4) -> Blobs:
    m = len(asymmetry)
    areas = np.full(m, int(np.pi * radius**2))
    centroids = np.c_[100.0 + 40.0 * np.arange(m), np.full(m, 100.0)]
    return Blobs(centroids, areas, np.zeros(m, bool), radii=np.full(m, radius), asymmetry=np.asarray(asymmetry))


def test_a_blob_seen_whole_is_judged_by_the_cap_not_the_frames_median() -> None:
    # The exploration run at k = 1117: the others' median 0.005, the rod-touched light 0.074.
    b = _blobs([0.005, 0.004, 0.074, 0.002, 0.029])
    assert cut_flags(b)[2]
    assert not cut_flags(b, whole=np.ones(5, bool))[2]
    # ... only the blobs named whole.
    assert cut_flags(b, whole=np.array([1, 1, 0, 1, 1], bool))[2]


def test_a_blob_seen_whole_past_the_cap_is_flagged() -> None:
    r = 9.4
    cap = 0.6 * 0.1 + 0.4 / r  # a cut's bias of max_bias_px, plus the raster's most
    b = _blobs([0.005, 0.004, 1.2 * cap, 0.002, 0.029], r)
    assert cut_flags(b, whole=np.ones(5, bool))[2]
    # A shape test other than the third moment is not relaxed.
    b.fill = np.where(np.arange(5) == 1, 0.8, 1.0)
    assert cut_flags(b, whole=np.ones(5, bool))[1]
