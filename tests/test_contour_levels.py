"""Step 3 under RenderEngineVtk's FXAA pass (issue 10): the contour tangent is the median fit over
edge levels, not the fit at one level, whose edge FXAA's brightened limb pixels decide."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tanview_drake.evaluation import error_budget, ground_truth
from tanview_drake.sim.diagram import tangent_spec
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import make_station, set_initial_joints
from tanview_drake.vision import contour_point

ROBUSTNESS = Path(__file__).resolve().parents[1] / "tanview_drake" / "sim" / "scenarios" / "robustness"


def _true_tangent_error_deg(s, cam, m: contour_point.TangentMeasurement) -> float:
    """Angle between the measured tangent and the image of the true tangent plane at the rim point
    under the measured point (ground truth, as benchmarks/bench_robustness.py)."""
    q0 = s.initial_q()
    true = error_budget.true_tangent(s, cam, q0, ground_truth.rim_point_for_pixel(s, cam, q0, m.point))
    return float(np.degrees(np.arccos(min(1.0, abs(float(true @ m.tangent))))))


@pytest.fixture(scope="module")
def head_right_vtk():
    s = load_scenario(str(ROBUSTNESS / "contour_head_right.yaml"))
    assert s.camera.renderer == "vtk"  # the default renderer, whose FXAA pass this is about
    station, cam = make_station(s)
    ctx = station.CreateDefaultContext()
    set_initial_joints(station, ctx, s.initial_q())
    return s, cam, np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True)


def test_median_over_edge_levels_holds_the_tangent_where_one_level_tilts(head_right_vtk):
    """contour_head_right's start frame under VTK: at the one level 0.2 of the edge contrast the
    FXAA-brightened limb pixels along the arc's near-row half pull that half's edge out and tilt
    the tangent (0.17 deg); the median fit over the levels 0.1-0.3 is within 0.1 deg of the true
    tangent, as GL's point-sampled frame is at one level (0.05 deg)."""
    s, cam, rgba = head_right_vtk
    spec = tangent_spec(s)
    one = contour_point.measure(rgba, replace(spec, clean_floor_levels=1))
    median = contour_point.measure(rgba, spec)
    assert _true_tangent_error_deg(s, cam, one) > 0.12
    assert _true_tangent_error_deg(s, cam, median) < 0.1
    # the levels' spread is part of the reported uncertainty, which holds the error
    assert median.sigma_deg >= median.sigma_fit_deg - 1e-12
    assert _true_tangent_error_deg(s, cam, median) < 2.0 * median.sigma_deg


def test_edge_levels_follow_the_spec():
    spec = contour_point.TangentSpec()
    f = contour_point.clean_floor_fractions(spec)
    assert len(f) == spec.clean_floor_levels and f[len(f) // 2] == pytest.approx(spec.clean_floor_of_edge_contrast)
    assert min(f) == pytest.approx(0.1) and max(f) == pytest.approx(0.3)
    assert contour_point.clean_floor_fractions(replace(spec, clean_floor_levels=1)) == [0.2]
    assert contour_point.clean_floor_fractions(replace(spec, clean_floor_of_edge_contrast=0.0)) == [0.0]


def test_refused_where_most_levels_refuse(head_right_vtk):
    """A point the conic does not fit at most levels is refused with the middle level's reason, as
    before (here: a residual gate no level can pass)."""
    s, _, rgba = head_right_vtk
    spec = replace(tangent_spec(s), max_conic_residual_px=1e-4)
    with pytest.raises(contour_point.ContourError, match="not smooth"):
        contour_point.measure(rgba, spec)


def test_the_level_median_is_for_vtk_only():
    s = load_scenario(ROBUSTNESS.parent / "default.yaml")
    vtk = tangent_spec(s)
    gl = tangent_spec(replace(s, camera=replace(s.camera, renderer="gl")))
    assert len(contour_point.clean_floor_fractions(vtk)) > 1
    assert contour_point.clean_floor_fractions(gl) == [vtk.clean_floor_of_edge_contrast]
