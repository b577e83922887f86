"""Step 3's conic arc grows only while it is the same conic: its tangent at p stays within twice
the base arc's uncertainty of the base arc's (the duck's belly, a bend hidden from the residual by
the edge's staircase, grew to 67.5 px and tilted the tangent by 0.61 deg)."""

from __future__ import annotations

import numpy as np

from tanview_drake.vision import contour_point


def _bending_contour(r_near: float, r_far: float, bend_at: float, saw_px: float, period: float) -> np.ndarray:
    """A C1 curve through the origin (tangent along x there): radius r_near up to arc length
    bend_at, r_far beyond it, with a sawtooth of saw_px along its normal (a raster staircase)."""
    ds = 0.5
    s = np.arange(-200.0, 200.0, ds)
    k = np.where(s < bend_at, 1.0 / r_near, 1.0 / r_far)
    th = np.concatenate([[0.0], np.cumsum(k[:-1] * ds)])
    th -= th[np.argmin(np.abs(s))]
    P = np.column_stack([np.cumsum(np.cos(th)) * ds, np.cumsum(np.sin(th)) * ds])
    P -= P[np.argmin(np.abs(s))]
    saw = saw_px * (2.0 * ((s / period) % 1.0) - 1.0)
    return P + saw[:, None] * np.column_stack([-np.sin(th), np.cos(th)])


def test_the_arc_stops_growing_where_its_tangent_leaves_the_base_arcs():
    c = _bending_contour(100.0, 60.0, 45.0, 0.2, 9.0)
    base = contour_point.fit_conic(c, np.zeros(2), 45.0)
    sigma = contour_point.tangent_sigma_fit_deg(c, base, 45.0, 9.0)
    free, h_free = contour_point.fit_conic_on_longest_conic_arc(c, base, 45.0, 0.6)
    gated, _ = contour_point.fit_conic_on_longest_conic_arc(c, base, 45.0, 0.6, max_turn_deg=2.0 * sigma)
    # the residual alone lets the arc grow onto the bend, and the tangent leaves the base arc's
    assert h_free > 45.0 and abs(free.angle_deg - base.angle_deg) > 2.0 * sigma
    assert abs(gated.angle_deg - base.angle_deg) <= 2.0 * sigma
