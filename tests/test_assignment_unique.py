"""gated_assignment's Python path for the usual frame (each light one detection in its gate) gives
the solver's result exactly, and leaves every other case (shared or several candidates, a
detection on the gate's edge, NaN) to the solver."""

import numpy as np

from tanview_drake.vision.assignment import _solved, _unique_in_gate, gated_assignment


def _cases(rng, count):
    for _ in range(count):
        k, m = int(rng.integers(1, 7)), int(rng.integers(1, 8))
        prev = rng.uniform(0, 60, (k, 2))
        near = prev[rng.integers(0, k, m // 2)] + rng.normal(0, 2.0, (m // 2, 2))
        dets = np.r_[near, rng.uniform(0, 60, (m - m // 2, 2))]
        prev[rng.uniform(size=k) < 0.15] = np.nan
        dets[rng.uniform(size=m) < 0.05] = np.nan
        gate = rng.choice([4.0, 8.0, 15.0]) if rng.uniform() < 0.5 else rng.uniform(2.0, 15.0, k)
        yield prev, dets, gate


def test_python_path_is_the_solvers_result():
    rng = np.random.default_rng(5)
    taken = 0
    for prev, dets, gate in _cases(rng, 3000):
        got = gated_assignment(prev, dets, gate)
        want = _solved(prev, dets, gate)
        assert got.dtype == want.dtype and got.tolist() == want.tolist()
        taken += _unique_in_gate(prev, dets, gate) is not None
    # (Both paths were exercised.)
    assert 300 < taken < 2900


def test_ambiguous_cases_go_to_the_solver():
    prev = np.array([[0.0, 0.0], [10.0, 0.0]])
    # Two rows, one detection in both gates: the solver gives it to the nearer row.
    dets = np.array([[4.0, 0.0]])
    assert _unique_in_gate(prev, dets, 8.0) is None
    assert gated_assignment(prev, dets, 8.0).tolist() == [0, -1]
    # One row, two detections in its gate.
    assert _unique_in_gate(prev[:1], np.array([[1.0, 0.0], [2.0, 0.0]]), 8.0) is None
    # A detection on the gate's edge costs what leaving the row unassigned does.
    assert _unique_in_gate(prev[:1], np.array([[3.0, 4.0]]), 5.0) is None
    assert _unique_in_gate(prev[:1], np.array([[3.0, 4.0]]), 5.0 + 1e-9).tolist() == [0]
    # A gate that is not a number.
    assert _unique_in_gate(prev, np.array([[1.0, 0.0]]), np.array([np.nan, 1.0])) is None
    # A row with NaN is never assigned.
    assert gated_assignment(np.array([[np.nan, 0.0], [1.0, 0.0]]), dets, 8.0).tolist() == [-1, 0]
