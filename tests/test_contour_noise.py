"""Step 3's chromaticity test on a noisy frame average (issue 10): the noise left in the average
(about 0.9 grey levels after 32 frames of 5, Step 3's cap before it was raised) inflates every
dim limb pixel's distance to the object's chromaticity, so the plain test drops the dim pixels
the clean frame keeps, and the silhouette's edge steps in, and the opening makes the flips' net
step inward (a dropped outline pixel takes its staircase neighbours with it). The test read
along the two-colour model of the outline (object and local exterior: black or the arm's grey),
with the opening supported by it relaxed by the noise, keeps them; on a clean frame the two
tests agree."""

from __future__ import annotations

import numpy as np
import pytest

from tanview_drake.sim.diagram import tangent_spec
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.vision import contour_point
from tanview_drake.vision.contour import object_contour, silhouette_mask
from tanview_drake.vision.image_noise import add_image_noise, frame_seed
from tests.test_contour_step3 import SCENARIOS, _render, _true_tangent_error_deg
from tests.test_contour_unmix import OBJ, _radial_offset
from tests.test_contour_unmix import _render as _render_sphere

AVERAGE_NOISE = 0.9  # grey levels: 5 grey levels of camera noise averaged over 32 frames


@pytest.mark.parametrize("arm_from_deg", [None, -105.0])
def test_a_noisy_average_keeps_the_dim_limb_the_clean_frame_keeps(arm_from_deg):
    """A headlit sphere, anti-aliased, with the arm's grey behind part of its outline or none;
    at a low brightness floor (the limb's dim pixels decide the edge there), under the noise
    of a frame average. With the average's noise given, the edge on the black side and on the
    arm's side stays where the clean frame has it; the plain test, blind to the noise, drops the
    dim pixels at random and the edge steps in by a quarter of a pixel (the noise-aware edge: a
    few hundredths, 0.03 px of scatter)."""
    img = _render_sphere(arm_from_deg=arm_from_deg)
    floor = 12.0
    c_clean = object_contour(silhouette_mask(img, OBJ, min_value=floor), sigma=3.0)
    sides = ((120, 170), (-80, -30))  # on black; on the arm when it is there
    ref = [_radial_offset(c_clean, *side) for side in sides]
    for seed in range(3):
        noisy = add_image_noise(img, AVERAGE_NOISE, seed)
        aware = object_contour(silhouette_mask(noisy, OBJ, min_value=floor, noise_std=AVERAGE_NOISE), sigma=3.0)
        plain = object_contour(silhouette_mask(noisy, OBJ, min_value=floor), sigma=3.0)
        for side, r0 in zip(sides, ref, strict=True):
            assert abs(_radial_offset(aware, *side) - r0) < 0.12
        assert _radial_offset(plain, *sides[0]) - ref[0] < -0.15


@pytest.mark.parametrize("name", ["default", "noise_5_light_hidden"])
def test_on_a_clean_frame_the_noise_aware_test_is_the_plain_one(name):
    """The two tests agree on a noise-free render (where the arm is behind the limb too), so
    Step 3 on a clean frame is unchanged and a frame average's tends to it as its noise goes."""
    s = load_scenario(None if name == "default" else SCENARIOS / "robustness" / f"{name}.yaml")
    _, rgba = _render(s)
    spec = tangent_spec(s)
    for floor in (8.0, 24.0):
        plain = silhouette_mask(rgba, spec.object_rgb, min_value=floor, exclude_rgb=spec.exclude_rgb)
        aware = silhouette_mask(rgba, spec.object_rgb, min_value=floor, exclude_rgb=spec.exclude_rgb, noise_std=1e-3)
        assert np.count_nonzero(plain != aware) <= 1e-3 * np.count_nonzero(plain)


@pytest.fixture(scope="module")
def arm_behind_frame():
    """noise_5_light_hidden's start pose: the arm's wrist behind the head top, p at the
    boundary between its grey and the black background."""
    s = load_scenario(SCENARIOS / "robustness" / "noise_5_light_hidden.yaml")
    cam, rgba = _render(s)
    return s, cam, rgba


def test_step3_with_the_arm_behind_the_limb_under_noise_stays_within_its_uncertainty(arm_behind_frame):
    """Step 3 on four noise draws of 5 grey levels (110 frames each) with the arm behind the
    limb: every tangent within twice its reported uncertainty of the true one and within the
    family's 0.2 deg target on average; its noise sigma is positive."""
    s, cam, clean = arm_behind_frame
    spec = tangent_spec(s)
    errors, sigmas = [], []
    for draw in range(4):

        def frame(k: int, draw: int = draw) -> np.ndarray:
            t = 10.0 + 3.1 * draw + k / 30.0
            return add_image_noise(clean, s.image_noise_std, frame_seed(s.seed + 100 * draw, t))

        m = contour_point.measure_frames(frame, spec)
        assert m.frames == contour_point.frames_needed(m.noise_std, spec) > 32 and m.sigma_frames_deg > 0.0
        errors.append(_true_tangent_error_deg(s, cam, m))
        sigmas.append(m.sigma_deg)
    errors, sigmas = np.array(errors), np.array(sigmas)
    assert np.all(errors < 2.0 * sigmas)
    assert errors.mean() < 0.2
