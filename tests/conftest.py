"""Fixtures that several test modules share."""

from __future__ import annotations

import numpy as np
import pytest

from tanview_drake.sim.scenario import Scenario, load_scenario


@pytest.fixture(scope="module")
def default_frame() -> tuple[Scenario, object, np.ndarray]:
    """The default scenario, its camera model and its rendered start frame (Step 3's input)."""
    from tests.test_contour_step3 import _render

    s = load_scenario()
    cam, rgba = _render(s)
    return s, cam, rgba
