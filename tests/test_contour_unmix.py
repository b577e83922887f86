"""The silhouette's outline pixels that blend the object with a background that is not black (the
arm behind the limb): unmixed, they keep the edge where it is against black, so Step 3's tangent
is not tilted where the arm passes behind p (issue 10, a sphere with the arm behind p: 0.43 deg
of Step 3 tangent error from a 0.3 px dent in the segmented edge)."""

from __future__ import annotations

import numpy as np
import pytest

from tanview_drake.vision import contour_point
from tanview_drake.vision.contour import object_contour, silhouette_mask

OBJ = (0.45, 0.22, 0.07)
ARM = (18.0, 18.0, 21.0)  # the arm's dark grey, as rendered behind the objects
SIZE, CENTRE, RADIUS, SS = 320, np.array([160.0, 170.0]), 100.0, 4


def _render(arm_from_deg: float | None, light_at: np.ndarray | None = None) -> np.ndarray:
    """A headlit sphere's image, anti-aliased by 4x4 supersampling: the object's colour shaded by
    cos(incidence) inside the disc, black outside, and, from `arm_from_deg` (angle of the
    outline point, image y down) on, the arm's grey behind the limb; `light_at`: a white light
    disc in front, centred there."""
    g = (np.arange(SIZE * SS) + 0.5) / SS - 0.5
    X, Y = np.meshgrid(g, g)
    r2 = ((X - CENTRE[0]) ** 2 + (Y - CENTRE[1]) ** 2) / RADIUS**2
    shade = np.sqrt(np.clip(1.0 - r2, 0.0, 1.0)) * 400.0  # saturates inside: a bright limb ramp
    img = np.clip(shade[..., None] * np.array(OBJ), 0, 255)
    if arm_from_deg is not None:
        ang = np.degrees(np.arctan2(Y - CENTRE[1], X - CENTRE[0]))
        behind = (r2 > 1.0) & (ang > arm_from_deg) & (ang < arm_from_deg + 100.0)
        img[behind] = ARM
    if light_at is not None:
        lit = (X - light_at[0]) ** 2 + (Y - light_at[1]) ** 2 < 7.0**2
        img[lit] = 255.0
    img = img.reshape(SIZE, SS, SIZE, SS, 3).mean(axis=(1, 3))
    out = np.zeros((SIZE, SIZE, 4), np.uint8)
    out[..., :3] = np.round(img)
    out[..., 3] = 255
    return out


def _radial_offset(c: np.ndarray, from_deg: float, to_deg: float) -> float:
    """Mean radius of the contour points between two outline angles, minus the disc's."""
    ang = np.degrees(np.arctan2(c[:, 1] - CENTRE[1], c[:, 0] - CENTRE[0]))
    sel = (ang > from_deg) & (ang < to_deg)
    return float(np.mean(np.linalg.norm(c[sel] - CENTRE, axis=1)) - RADIUS)


def test_outline_against_the_arm_stays_where_it_is_against_black():
    img = _render(arm_from_deg=-105.0)
    # the arm behind -105..-5 deg of the outline, black behind the rest
    c = object_contour(silhouette_mask(img, OBJ, unmix_edge=True), sigma=3.0)
    c_old = object_contour(silhouette_mask(img, OBJ, unmix_edge=False), sigma=3.0)
    on_black, on_arm = _radial_offset(c, 120, 170), _radial_offset(c, -80, -30)
    assert abs(on_arm - on_black) < 0.1
    # without unmixing the chromaticity test drops the blended outline pixels: the edge dents in
    assert _radial_offset(c_old, -80, -30) < _radial_offset(c_old, 120, 170) - 0.2


@pytest.mark.parametrize("deg", [-105.0, -5.0])
def test_step3_tangent_where_the_arm_ends_behind_p_is_the_one_against_black(deg, monkeypatch):
    """p where the arm's grey behind the limb begins or ends: Step 3's arc straddles it. The
    tangent is the one measured with no arm at all; without unmixing the blended outline pixels
    against the arm are dropped, the edge steps in along part of the arc and the tangent tilts."""
    from tanview_drake.vision import contour

    p = CENTRE + RADIUS * np.array([np.cos(np.radians(deg)), np.sin(np.radians(deg))])
    spec = contour_point.TangentSpec(mode="image_point", point_px=p.tolist(), object_rgb=OBJ, unmix_outline=True)
    on_black = contour_point.measure(_render(arm_from_deg=None), spec).angle_deg
    with_arm = _render(arm_from_deg=-105.0)
    assert abs(contour_point.measure(with_arm, spec).angle_deg - on_black) < 0.02
    plain = contour.silhouette_mask
    monkeypatch.setattr(contour, "silhouette_mask", lambda *a, **k: plain(*a, **{**k, "unmix_edge": False}))
    assert abs(contour_point.measure(with_arm, spec).angle_deg - on_black) > 0.1


def test_black_background_and_a_light_on_the_outline_are_left_as_they_were():
    """Against black the outline pixels keep the object's chromaticity: nothing to unmix. A light
    in front of the limb is an occluder, not background: its blended rim is not added (the
    silhouette keeps the dent that Step 3's smoothness test refuses)."""
    plain = _render(arm_from_deg=None)
    np.testing.assert_array_equal(
        silhouette_mask(plain, OBJ, unmix_edge=True), silhouette_mask(plain, OBJ, unmix_edge=False)
    )
    on_outline = CENTRE + RADIUS * np.array([np.cos(np.radians(-40.0)), np.sin(np.radians(-40.0))])
    lit = _render(arm_from_deg=-105.0, light_at=on_outline)
    a, b = silhouette_mask(lit, OBJ, unmix_edge=True) > 0, silhouette_mask(lit, OBJ, unmix_edge=False) > 0
    y, x = np.ogrid[:SIZE, :SIZE]
    near_light = (x - on_outline[0]) ** 2 + (y - on_outline[1]) ** 2 < 10.0**2
    np.testing.assert_array_equal(a[near_light], b[near_light])


def _fxaa_like(img: np.ndarray, is_obj: np.ndarray, f: float) -> np.ndarray:
    """A crude FXAA: every pixel on the object/background boundary is blended with its neighbour
    across it (the 4-neighbour of the other kind), keeping 1 - f of itself."""
    x = img[..., :3].astype(float)
    out = x.copy()
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        nb = np.roll(np.roll(x, dy, 0), dx, 1)
        other = np.roll(np.roll(is_obj, dy, 0), dx, 1) != is_obj
        todo = other & (out == x).all(-1)
        out[todo] = (1 - f) * x[todo] + f * nb[todo]
    res = img.copy()
    res[..., :3] = np.round(out)
    return res


@pytest.mark.parametrize("f", [0.25, 0.4])
def test_arm_pixels_an_edge_blend_tinted_with_the_object_are_not_kept(f):
    """Point-sampled (as RenderEngineGl), then blended across the object's outline as FXAA does:
    the object's limb pixels are greyed by the arm, the arm's pixels beside them tinted by the
    object, both off the object's chromaticity. The unmixed silhouette keeps the object's
    (mostly itself) and not the arm's (mostly arm): against the arm it is the point-sampled
    object's."""
    global SS
    ss, SS = SS, 1
    try:
        sharp = _render(arm_from_deg=-105.0)
    finally:
        SS = ss
    y, x = np.mgrid[:SIZE, :SIZE]
    on_disc = (x - CENTRE[0]) ** 2 + (y - CENTRE[1]) ** 2 < RADIUS**2
    blended = _fxaa_like(sharp, on_disc, f)
    ang = np.degrees(np.arctan2(y - CENTRE[1], x - CENTRE[0]))
    against_arm = (ang > -95.0) & (ang < -15.0)
    arm_px = (
        against_arm & ~on_disc & (sharp[..., 2] == ARM[2])
    )  # the arm (not the black rim the render leaves at r = R)
    kept = silhouette_mask(blended, OBJ, unmix_edge=True) > 0
    assert not np.any(kept & arm_px)  # no tinted arm pixel
    # the greyed limb pixels bright enough against black are kept
    limb = against_arm & on_disc & (np.max(sharp[..., :3], -1) * (1 - f) >= 12)
    assert np.mean(kept[limb]) > 0.95
    plain = silhouette_mask(blended, OBJ) > 0
    assert np.mean(plain[limb]) < np.mean(kept[limb])


def test_the_scenario_switch_reaches_step_3() -> None:
    """contour_point.unmix_outline (off by default) is the TangentSpec's, so a researcher can turn
    the unmixing on from a scenario file; a non-boolean is refused in one line."""
    from tanview_drake import load_scenario
    from tanview_drake.sim.diagram import tangent_spec
    from tanview_drake.sim.scenario import ScenarioError

    assert tangent_spec(load_scenario()).unmix_outline is False
    assert tangent_spec(load_scenario(data="contour_point: {unmix_outline: true}")).unmix_outline is True
    with pytest.raises(ScenarioError, match="unmix_outline"):
        load_scenario(data="contour_point: {unmix_outline: 3}")


def _spec_at(deg: float, unmix: bool = False) -> contour_point.TangentSpec:
    p = CENTRE + RADIUS * np.array([np.cos(np.radians(deg)), np.sin(np.radians(deg))])
    return contour_point.TangentSpec(mode="image_point", point_px=p.tolist(), object_rgb=OBJ, unmix_outline=unmix)


def test_a_blended_outline_at_p_widens_the_tangents_uncertainty_not_its_angle(monkeypatch):
    """Where the arm begins behind the limb within the conic's arc, the two readings of the outline
    (unmixed and not) give different tangents: their gap joins the reported uncertainty and
    warns the researcher; the tangent is still the scenario's reading (issue 10: a researcher's
    sphere under VTK measured 0.32 deg off with a reported sigma of 0.19 deg)."""
    img = _render(arm_from_deg=-105.0)
    m = contour_point.measure(img, _spec_at(-105.0))
    unmixed = contour_point.measure(img, _spec_at(-105.0, unmix=True))
    gap = abs((unmixed.angle_deg - m.angle_deg + 90.0) % 180.0 - 90.0)
    assert gap > 0.1  # the plain reading tilts where the arm's half of the arc dents in
    assert m.sigma_outline_deg == pytest.approx(gap, abs=1e-9)
    assert unmixed.sigma_outline_deg == pytest.approx(gap, abs=1e-9)  # the same gap, read the other way
    assert m.sigma_deg >= gap
    assert m.outline_blended and "lit background" in m.warning
    assert m.as_dict()["tangent_sigma_outline_deg"] == pytest.approx(gap)
    # the angle is the one measured without this check
    monkeypatch.setattr(contour_point, "_outline_reading", lambda rgba, spec, m, *a: m)
    alone = contour_point.measure(img, _spec_at(-105.0))
    assert alone.angle_deg == m.angle_deg
    assert alone.sigma_deg < m.sigma_deg


def test_an_outline_against_black_has_no_segmentation_uncertainty():
    m = contour_point.measure(_render(arm_from_deg=None), _spec_at(-105.0))
    assert m.sigma_outline_deg == 0.0
    assert not m.outline_blended and m.warning == ""


def test_a_trial_that_reads_no_step3_uncertainty_skips_the_outline_reading():
    """`TangentSpec.outline_sigma` off (the accuracy experiment's trials, whose records have no
    Step 3 sigma): the outline is read once, the angle the same, no outline uncertainty."""
    from dataclasses import replace

    img = _render(arm_from_deg=-105.0)
    full = contour_point.measure(img, _spec_at(-105.0))
    once = contour_point.measure(img, replace(_spec_at(-105.0), outline_sigma=False))
    assert full.sigma_outline_deg > 0.1 and once.sigma_outline_deg == 0.0 and not once.outline_blended
    assert once.angle_deg == full.angle_deg and once.sigma_deg < full.sigma_deg
