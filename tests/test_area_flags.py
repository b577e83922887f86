"""detection.area_flags: the merged and partial flags from one leave-one-out median, the same as
merged_flags and partial_flags each (the tracker takes both every frame); pair_ports without a
pair gives the ports' empty values."""

import numpy as np
import pytest

from tanview_drake.systems.port_types import pair_ports
from tanview_drake.vision.detection import area_flags, merged_flags, partial_flags


@pytest.mark.parametrize("m", [0, 1, 2, 3, 5, 8, 13])
def test_area_flags_are_merged_and_partial_flags(m):
    rng = np.random.default_rng(m)
    for _ in range(50):
        areas = rng.integers(1, 400, m).astype(float)
        if m and rng.random() < 0.3:
            areas[rng.integers(m)] *= 2.5  # a merged blob
        if m and rng.random() < 0.3:
            areas[rng.integers(m)] *= 0.3  # a partly hidden one
        merged, partial = area_flags(areas, 1.8, 0.55)
        assert np.array_equal(merged, merged_flags(areas, 1.8))
        assert np.array_equal(partial, partial_flags(areas, 0.55))
        assert merged.dtype == bool and partial.dtype == bool


def test_area_flags_flag_the_outliers():
    merged, partial = area_flags(np.array([100.0, 102.0, 240.0, 98.0, 40.0]))
    assert merged.tolist() == [False, False, True, False, False]
    assert partial.tolist() == [False, False, False, False, True]


def test_pair_ports_without_pairs():
    partner, uv, weight = pair_ports(5, np.zeros((0, 2), int), np.zeros((0, 2)), np.zeros(0))
    assert partner.tolist() == [-1.0] * 5
    assert uv.shape == (10,) and np.isnan(uv).all()
    assert weight.shape == (5,) and np.isnan(weight).all()
    partner, uv, weight = pair_ports(4, np.array([[1, 3]]), np.array([[10.0, 20.0]]), np.array([0.25]))
    assert partner.tolist() == [-1.0, 3.0, -1.0, 1.0]
    assert uv.reshape(4, 2)[[1, 3]].tolist() == [[10.0, 20.0]] * 2 and np.isnan(uv.reshape(4, 2)[[0, 2]]).all()
    assert weight[[1, 3]].tolist() == [0.75, 0.25]
