"""Step 1's leave-one-out medians of a few blobs (vision/detection.py) are taken in Python floats
where numpy's overhead on five values was most of their cost (the tracker's update, issue 10):
they must give exactly what the array path gives, on ties and with one or two blobs; the outline
circle's solver must be np.linalg.solve's bit for bit."""

import numpy as np
import pytest

from tanview_drake.vision import detection


def array_path(monkeypatch: pytest.MonkeyPatch, fn: object, *args: object) -> np.ndarray:
    """``fn(*args)`` with the few-blob paths turned off (every size takes the arrays)."""
    with monkeypatch.context() as m:
        m.setattr(detection, "_FEW_BLOBS", 0)
        return fn(*args)


def test_median_of_others_matches_the_array_path(monkeypatch: pytest.MonkeyPatch):
    rng = np.random.default_rng(1)
    for _ in range(500):
        m = int(rng.integers(1, 12))
        # Ties (small integers) as often as distinct values.
        a = rng.integers(0, 4, m).astype(float) if rng.random() < 0.5 else rng.normal(size=m)
        few = detection._median_of_others(a)
        assert np.array_equal(few, array_path(monkeypatch, detection._median_of_others, a))


def test_outline_circle_by_the_lu_gufunc_is_np_linalg_solve_bit_for_bit(monkeypatch: pytest.MonkeyPatch):
    """edge_circle_centres calls np.linalg.solve's own gufunc: the FXAA fit started from the outline
    circle turns a rounding-level change of it into up to 1e-6 px, so its values must be the
    wrapper's exactly; a singular system (points on a line) still goes through the regulariser."""
    rng = np.random.default_rng(4)
    t = np.sort(rng.uniform(0.0, 2.0 * np.pi, 70))
    ring = np.column_stack([40.3 + 8.0 * np.cos(t), 30.7 + 8.0 * np.sin(t)]) + rng.normal(0.0, 0.1, (70, 2))
    line = np.column_stack([np.linspace(70.0, 80.0, 12), np.full(12, 50.0)])
    xy = np.concatenate([ring, line])
    args = (
        xy[:, 0],
        xy[:, 1],
        np.r_[np.zeros(70, int), np.ones(12, int)],
        [[40.3, 30.7], [75.0, 50.0]],
        [8.0, 5.0],
        [0.0, 0.0],
    )
    with np.errstate(all="raise"):  # (no warning escapes either path)
        fast = detection.edge_circle_centres(*args)
    monkeypatch.setattr(detection, "_lu_solve", None)
    wrapped = detection.edge_circle_centres(*args)
    for a, b in zip(fast, wrapped, strict=True):
        assert np.array_equal(a, b)
    assert fast[1].tolist() == [True, False]
