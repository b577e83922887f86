"""Step 3's conic stops short of a concave bend (issue 10's left-over: `tanview explore
--tangent-angle -60` re-oriented 0.725 deg off): the contour point on the head 23 px from the neck
had its conic reach over the neck, which passed the residual gate and tilted the tangent."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from tanview_drake.sim.diagram import tangent_spec
from tanview_drake.vision import contour, contour_measures, contour_point
from tests.test_contour_step3 import _true_tangent_error_deg


def _two_ellipses(neck_gap: float = 0.0) -> np.ndarray:
    """A head on a body: the union of two ellipses (a binary mask, a neck where they meet)."""
    m = np.zeros((400, 400), np.uint8)
    cv2.ellipse(m, (200, 250), (60, 100), 0, 0, 360, 255, -1)
    cv2.ellipse(m, (200, 120 - int(neck_gap)), (45, 40), 0, 0, 360, 255, -1)
    return m


def test_convex_half_arc_ends_before_the_neck_and_not_on_a_single_ellipse():
    c = contour.object_contour(_two_ellipses(), sigma=3.0)
    # the head's leftmost point (155, 120); the neck on its left is near (180, 153)
    k, p = contour.snap_to_contour(c, np.array([155.0, 120.0]))
    half, bend = contour.convex_half_arc(c, k, 90.0, 6.0, 0.25)
    assert bend is not None and 165.0 < bend[0] < 185.0 and 140.0 < bend[1] < 165.0
    idx, _ = contour.arc_window(c, k, half)
    # every sample of the convex arc is on the head's ellipse (the body's are > 1 px off it)
    d = np.abs(np.hypot((c[idx, 0] - 200.0) / 45.5, (c[idx, 1] - 120.0) / 40.5) - 1.0) * 40.0
    assert d.max() < 1.0
    assert 20.0 < half < 60.0
    # a single ellipse has no concave bend anywhere: the arc is the one asked for
    m = np.zeros((400, 400), np.uint8)
    cv2.ellipse(m, (200, 200), (60, 100), 0, 0, 360, 255, -1)
    c1 = contour.object_contour(m, sigma=3.0)
    for j in range(0, len(c1), 97):
        assert contour.convex_half_arc(c1, j, 90.0, 6.0, 0.25) == (90.0, None)


def test_step3_near_the_neck_keeps_its_conic_on_the_head(default_frame):
    """The -60 deg point (the head's upper-left rim, 23 px above the neck along the contour): the
    tangent within 0.2 deg of the true one; its conic over the full 45 px arc, which reaches the
    neck, is more than three times as far off."""
    s, cam, rgba = default_frame
    spec = dataclasses.replace(tangent_spec(s), mode="tangent_angle", tangent_angle_deg=-60.0)
    m = contour_point.measure(rgba, spec)
    err = _true_tangent_error_deg(s, cam, m)
    assert err < 0.2
    mask, _ = contour_point.object_silhouette(rgba, spec)
    _, c = contour_point.object_silhouette(rgba, spec, 0.2 * contour_point.edge_contrast(rgba, mask))
    full = contour_point.fit_conic(c, m.point, spec.conic_half_arc_px)
    assert _true_tangent_error_deg(s, cam, dataclasses.replace(m, tangent=full.tangent)) > 3.0 * err


def test_explore_conic_point_stays_on_the_head_near_the_neck():
    """The tangential exploration follows p's image as the contour point with a given tangent
    (`contour_measures.conic_point_with_angle`); with Step 3's spec its conic stops short of the
    neck too: the head's leftmost point (vertical tangent, 40 px of arc above the neck) is found at
    the head's centre row, where the conic over the full arc, bent by the body, puts it 0.6 px off."""
    c = contour.object_contour(_two_ellipses(), sigma=3.0)
    near = np.array([155.0, 121.0])
    with_spec, ok = contour_measures.conic_point_with_angle(c, near, 90.0, 45.0, contour_point.TangentSpec())
    assert ok and abs(with_spec[1] - 120.0) < 0.2
    plain, _ = contour_measures.conic_point_with_angle(c, near, 90.0, 45.0)
    assert abs(plain[1] - 120.0) > 0.4
