"""The FXAA fit beside another surface (issue 10's 0.2 px target at 320 x 240). The fit carries
the background inwards from the nearest pixel beyond the rim; across a thin bright surface with a
dark gap before the rim (the rod a pixel from a light) that guess is the surface, which the pass
blends into the rim's model, and the centre is pulled away from it (0.2 px on a VTK light at
320 x 240). Where the carried-in background is not one level (`vision/fxaa.py`
`_background_range`) the band's pixels beyond the rim have their background fitted, within the
levels the image beyond shows there."""

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage
from test_fxaa_centres import whole_pass

import tanview_drake.sim.scenario as scenario_module
from tanview_drake.evaluation import ground_truth
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.station import make_station, set_initial_joints
from tanview_drake.vision import fxaa
from tanview_drake.vision.detection import cut_flags, detect_blobs

FAMILY = Path(scenario_module.__file__).parent / "scenarios" / "robustness"


def point_sampled(c: np.ndarray, radius: float, rod_from: float | None, size: int = 40) -> np.ndarray:
    """A saturated Lambertian sphere of ``radius`` px at ``c`` on black, point-sampled, and a bright
    band (the rod, luma 0.6, 3 px wide) along the tangent at 45 deg up-right, ``rod_from`` px
    beyond the rim (None: no rod)."""
    yy, xx = np.mgrid[0:size, 0:size].astype(float)
    d2 = (xx - c[0]) ** 2 + (yy - c[1]) ** 2
    img = np.zeros((size, size))
    if rod_from is not None:
        n = np.array([1.0, -1.0]) / np.sqrt(2.0)  # up-right in image coordinates
        s = (xx - c[0]) * n[0] + (yy - c[1]) * n[1]
        img[(s >= radius + rod_from) & (s < radius + rod_from + 3.0)] = 0.6
    return np.where(d2 < radius**2, np.minimum(1.0, 3.0 * np.sqrt(np.clip(1.0 - d2 / radius**2, 0.0, None))), img)


def through_pass(luma: np.ndarray) -> np.ndarray:
    """The modelled pass over the whole image (test_fxaa_centres.whole_pass), rounded to 8 bits."""
    return np.round(whole_pass(luma) * 255.0) / 255.0


def surface_behind(c: np.ndarray, radius: float, edge_from: float, size: int = 40) -> np.ndarray:
    """The sphere in front of a shaded surface (luma 0.3 at its edge, brightening by 0.06 per px)
    whose straight edge is ``edge_from`` px right of the rim (negative: behind the light)."""
    yy, xx = np.mgrid[0:size, 0:size].astype(float)
    d2 = (xx - c[0]) ** 2 + (yy - c[1]) ** 2
    s = xx - c[0] - radius - edge_from
    img = np.where(s >= 0.0, np.clip(0.3 + 0.06 * s, 0.0, 0.7), 0.0)
    return np.where(d2 < radius**2, np.minimum(1.0, 3.0 * np.sqrt(np.clip(1.0 - d2 / radius**2, 0.0, None))), img)


def fit_errors(make: Callable[[np.ndarray], np.ndarray], radius: float, n: int = 24) -> np.ndarray:
    """The fit's centre error (px) on ``n`` sub-pixel phases of the light ``make(c)``, through the
    modelled pass, from a start 0.15 px off."""
    rng = np.random.default_rng(11)
    errs = []
    for _ in range(n):
        c = np.array([20.0, 20.0]) + rng.uniform(-0.5, 0.5, 2)
        obs = through_pass(make(c))
        got, *_ = fxaa.fxaa_sphere_centres([obs], (c + [0.1, -0.11])[None], np.array([radius]), 3.0)
        errs.append(float(np.linalg.norm(got[0] - c)))
    return np.asarray(errs)


def rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e**2)))


def without_the_guess(monkeypatch: pytest.MonkeyPatch) -> None:
    """The fit as before: no share of the band is enough to fit any pixel's background."""
    monkeypatch.setattr(fxaa, "_MIN_KEPT", 2.0)


def test_a_light_on_one_background_is_fitted_as_before(monkeypatch):
    """On black the image beyond is one level all round: no background is fitted, and the fit is
    the one it was, to the bit."""
    c, radius = np.array([20.2, 19.7]), 4.9
    obs = through_pass(point_sampled(c, radius, None))
    yy, xx = np.mgrid[0:40, 0:40]
    far = np.hypot(xx - c[0], yy - c[1]) > radius + fxaa._BACKGROUND_PX
    iy, ix = ndimage.distance_transform_edt(~far, return_distances=False, return_indices=True)
    lo, hi = fxaa._background_range(obs, far, iy, ix)
    assert np.all(hi - lo == 0.0)
    new = fit_errors(lambda c: point_sampled(c, radius, None), radius)
    without_the_guess(monkeypatch)
    assert np.array_equal(new, fit_errors(lambda c: point_sampled(c, radius, None), radius))


def test_the_rod_beyond_a_gap_makes_the_background_a_guess():
    """The rod a pixel beyond the rim, black between: the carried-in background's range is wider
    than the fit's robust scale where the rod's edges cross the ring beyond, and nowhere on the
    far side of the light."""
    c, radius = np.array([20.2, 19.7]), 4.9
    obs = through_pass(point_sampled(c, radius, 1.0))
    yy, xx = np.mgrid[0:40, 0:40]
    d = np.hypot(xx - c[0], yy - c[1])
    far = d > radius + fxaa._BACKGROUND_PX
    iy, ix = ndimage.distance_transform_edt(~far, return_distances=False, return_indices=True)
    lo, hi = fxaa._background_range(obs, far, iy, ix)
    band = np.abs(d - radius) <= fxaa._BAND_PX
    side = (xx - c[0]) - (yy - c[1])  # > 0 towards the rod (up-right)
    wide = hi - lo > fxaa._TUKEY * fxaa._RESIDUAL_FLOOR / 255.0
    assert wide[band & (side > 0.0)].any()
    assert not wide[band & (side < 0.0)].any()


@pytest.mark.parametrize("radius", [4.9, 9.0])
@pytest.mark.parametrize(
    ("make", "arg"), [(point_sampled, 0.6), (point_sampled, 1.3), (surface_behind, -1.0), (surface_behind, 0.5)]
)
def test_beside_another_surface_no_worse_than_the_guess(radius, make, arg, monkeypatch):
    """The rod beyond a gap, or a shaded surface's edge behind or beside the light, at every
    sub-pixel phase: the fitted background leaves the centre's RMS error within 20 % of the
    carried-in one's (synthetic rims: 0.05-0.09 px at 4.9 px of radius, 0.01-0.03 px at 9 px), and
    every centre within 0.2 px."""
    new = fit_errors(lambda c: make(c, radius, arg), radius)
    without_the_guess(monkeypatch)
    old = fit_errors(lambda c: make(c, radius, arg), radius)
    assert rms(new) <= 1.2 * rms(old), (new, old)
    assert new.max() < 0.2, new


@pytest.mark.slow
@pytest.mark.parametrize(
    ("q_deg", "light", "before_px"),
    [
        # res_320x240 under VTK during Step 2's sweep: light 4's rim 1 px from the rod.
        ((-0.0014, 89.9999, -90.0018, 20.6873, 75.1970, -0.2237), 4, 0.195),
        # The same after Step 8, at rest: light 4 in front of the object's silhouette.
        ((0.0, 90.0, -90.0, -0.0013, 77.6041, 35.4653), 4, 0.07),
    ],
)
def test_rendered_light_beside_another_surface_at_320x240(q_deg, light, before_px):
    """Rendered frames of res_320x240 (VTK, the tracker's view) where a light's rim meets the rod
    or the object's edge: the light is whole (not flagged), its centre within 0.12 px of its true
    projection and nearer than with the carried-in background (``before_px``: 0.195 px beside the
    rod, now 0.10 px; 0.07 -> 0.03 px by the silhouette)."""
    s = load_scenario(FAMILY / "res_320x240.yaml")
    s = dataclasses.replace(s, camera=dataclasses.replace(s.camera, renderer="vtk"))
    station, cam = make_station(s, tracker_view=True)
    ctx = station.CreateDefaultContext()
    q = np.radians(np.asarray(q_deg))
    set_initial_joints(station, ctx, q)
    b = detect_blobs(np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True))
    truth = ground_truth.true_light_projections(s, cam, q)[light]
    j = int(np.argmin(np.linalg.norm(b.centroids - truth, axis=1)))
    assert not cut_flags(b)[j] and b.fxaa_fit[j]
    err = float(np.linalg.norm(b.centroids[j] - truth))
    assert err < min(0.12, before_px), (err, before_px)
