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

import tests.test_contour_unmix as sphere
from tanview_drake.experiments import public
from tanview_drake.vision import contour
from tanview_drake.vision.contour import object_contour, silhouette_mask
from tanview_drake.vision.contour_point import robust_spread
from tanview_drake.vision.image_noise import add_image_noise


def test_one_bent_level_does_not_make_the_levels_spread():
    """The bunny's back, clean: five levels within 0.3 deg, the top two bent 1.4 and 14 deg off."""
    levels = np.array([35.048, 34.957, 34.977, 34.969, 35.255, 36.403, 49.493])
    assert np.std(levels, ddof=1) > 5.0
    assert robust_spread(levels) < 0.2
    # levels that scatter evenly keep about their standard deviation
    even = np.random.default_rng(0).normal(0.0, 0.1, 7)
    assert 0.4 * np.std(even, ddof=1) < robust_spread(even) < 2.5 * np.std(even, ddof=1)
    assert robust_spread(np.array([1.0, 2.0])) == pytest.approx(np.std([1.0, 2.0], ddof=1))


def test_the_allowance_balances_the_flips_across_the_tolerance():
    """The outline's noise-free margins u (in noise sigmas) drawn from a step density, measured
    with unit noise: no allowance where the step is even or there are too few pixels, enough
    where nothing lies above the tolerance, and for a thin tail the d that balances the flips,
    f+ G(d) = f- G(-d)."""
    rng = np.random.default_rng(1)

    def measured(n_below: int, n_above: int) -> np.ndarray:
        u = np.r_[rng.uniform(-8.0, 0.0, n_below), rng.uniform(0.0, 8.0, n_above)]
        return u + rng.normal(0.0, 1.0, len(u))

    G = contour._expected_overshoot
    assert contour.balanced_allowance_sigmas(measured(2000, 2000)) == pytest.approx(0.0, abs=0.2)
    assert contour.balanced_allowance_sigmas(measured(4, 0)) == 0.0
    # nothing above: the flips out that are left are under a tenth of those at the plain tolerance
    for _ in range(4):
        d = contour.balanced_allowance_sigmas(measured(2000, 0))
        assert G(-d) < 0.1 * G(0.0) and d <= contour._MAX_ALLOWANCE_SIGMAS
    d = contour.balanced_allowance_sigmas(measured(4000, 400))
    assert 0.1 * G(d) == pytest.approx(G(-d), rel=0.3)


def test_a_point_sampled_outline_against_the_arm_keeps_its_place_under_noise(monkeypatch):
    """A headlit sphere rendered as this project's renderers do, one sample a pixel, with the arm's
    grey behind part of its outline: each outline pixel is the object's colour or the arm's, so
    the noise of a frame average can only drop the dim object pixels across the along test.
    Over eight draws the edge against the arm stays where the clean frame has it (a hundredth
    of a pixel); at the plain tolerance it stepped in by 0.05 px at the segmentation's floor."""
    monkeypatch.setattr(sphere, "SS", 1)
    img, floor = sphere._render(arm_from_deg=-105.0), 8.0
    c0 = object_contour(silhouette_mask(img, sphere.OBJ, min_value=floor), sigma=3.0)
    ref = sphere._radial_offset(c0, -80, -30)
    moves = []
    for seed in range(8):
        noisy = add_image_noise(img, 0.9, seed)
        c = object_contour(silhouette_mask(noisy, sphere.OBJ, min_value=floor, noise_std=0.9), sigma=3.0)
        moves.append(sphere._radial_offset(c, -80, -30) - ref)
    assert abs(np.mean(moves)) < 0.025


def test_an_uncertain_tangent_is_flagged_and_warned():
    fit = {"point_px": [319.0, 214.5], "tangent_sigma_deg": 5.71, "warning": "Step 3: earlier"}
    out = public.step3_uncertainty(fit, 0.3)
    assert out["tangent_uncertain"] is True
    parts = out["warning"].split("; ")
    assert parts[0] == "Step 3: earlier" and "5.71 deg" in parts[1] and "carried on" in parts[1]
    assert "tangent_uncertain" not in fit  # the run's own record is not changed
    # a sigma of 0.5 deg predicts an error of about 0.25 deg (Step 3's sigma is conservative)
    sure = public.step3_uncertainty({"tangent_sigma_deg": 0.5, "warning": ""}, 0.3)
    assert sure["tangent_uncertain"] is False and sure["warning"] == ""
    assert public.step3_uncertainty({"tangent_sigma_deg": 0.7, "point_px": [0, 0]}, 0.3)["tangent_uncertain"]
    assert public.step3_uncertainty({"tangent_sigma_deg": None}, 0.3)["tangent_uncertain"] is False
    assert public.step3_uncertainty(None, 0.3) is None


def test_the_verdict_shows_steps_3_sigma_and_says_when_it_exceeds_the_target():
    base = {"converged": True, "tangent_plane_error_deg": 0.6, "control_updates": 14}
    v = public.reorient_verdict({**base, "tangent_fit": {"tangent_sigma_deg": 5.71, "tangent_uncertain": True}})
    row = [c for c in v["checks"] if c["name"].startswith("Step 3")]
    assert len(row) == 1 and row[0]["value"] == 5.71 and row[0]["passed"] is None
    assert "Step 3" in v["note"]
    v = public.reorient_verdict({**base, "tangent_fit": {"tangent_sigma_deg": 0.2, "tangent_uncertain": False}})
    assert v["note"] == ""


def test_the_warning_reaches_the_terminal_as_one_line(capsys):
    from tanview_drake.cli import commands

    fit = public.step3_uncertainty({"point_px": [1.0, 2.0], "tangent_sigma_deg": 2.0, "warning": ""}, 0.3)
    commands.print_step3_warnings(fit)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("tanview: warning: Step 3 cannot tell")


def test_explore_json_and_its_verdict_carry_the_uncertain_tangent():
    """`tanview explore` turns about the T_p(S) the re-orientation measured, so a tangent Step 3
    could not tell is flagged there too (the bunny's chest: sigma 2.3 deg, explore.json silent)."""
    data = {"converged": True, "summary": {}, "contour_point": {"point_px": [300.0, 200.0], "tangent_sigma_deg": 2.3}}
    out = public.explore_json(data)
    assert out["contour_point"]["tangent_uncertain"] is True
    assert "2.30 deg" in out["contour_point"]["warning"]
    assert "Step 3" in public.explore_verdict(out, 10.0)["note"]
    sure = public.explore_json({**data, "contour_point": {"point_px": [300.0, 200.0], "tangent_sigma_deg": 0.1}})
    assert sure["contour_point"]["tangent_uncertain"] is False
    assert "Step 3" not in public.explore_verdict(sure, 10.0)["note"]
