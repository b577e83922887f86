"""Step 3 on a mesh object under image noise (issue 10): a bunny under 5 grey levels of noise
gave a tangent 0.57 deg off with a sigma of 5.7 deg, and the run carried on in silence.

- The edge levels' spread is read robustly (`contour_point.robust_spread`): one level whose conic
  bends into the limb's blended pixels no longer makes the sigma.
- The along test of a noisy frame average's segmentation is raised by as many noise sigmas as
  keep the noise's flips across it balanced (`contour.balanced_allowance_sigmas`), and a black
  exterior is not read as lit from the average's clipping (`contour._chroma_ok_under_noise`).
- A sigma above the run's target is flagged in summary.json and warned about on stderr
  (`public.step3_uncertainty`)."""

from __future__ import annotations

import numpy as np
import pytest

from tanview_drake.vision.contour_point import robust_spread


def test_one_bent_level_does_not_make_the_levels_spread():
    """The bunny's back, clean: five levels within 0.3 deg, the top two bent 1.4 and 14 deg off."""
    levels = np.array([35.048, 34.957, 34.977, 34.969, 35.255, 36.403, 49.493])
    assert np.std(levels, ddof=1) > 5.0
    assert robust_spread(levels) < 0.2
    # levels that scatter evenly keep about their standard deviation
    even = np.random.default_rng(0).normal(0.0, 0.1, 7)
    assert 0.4 * np.std(even, ddof=1) < robust_spread(even) < 2.5 * np.std(even, ddof=1)
    assert robust_spread(np.array([1.0, 2.0])) == pytest.approx(np.std([1.0, 2.0], ddof=1))
