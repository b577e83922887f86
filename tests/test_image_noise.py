"""The scenario's image-noise level reaches the images the tracker and Step 3 see."""
import numpy as np

from tanview_drake.vision.image_noise import add_image_noise
from tanview_drake.experiments.render import render_tracked
from tanview_drake.sim.scenario import load_scenario


def test_add_image_noise_statistics_and_seed():
    img = np.full((60, 80, 4), 100, np.uint8)
    a = add_image_noise(img, 4.0, np.random.default_rng(1))
    b = add_image_noise(img, 4.0, np.random.default_rng(1))
    assert np.array_equal(a, b) and a.dtype == np.uint8
    assert abs(float(a[..., :3].astype(float).std()) - 4.0) < 0.3
    assert np.array_equal(a[..., 3], img[..., 3])  # alpha untouched
    assert add_image_noise(img, 0.0, None) is img


def test_noisy_render_still_tracks_all_lights(tmp_path):
    clean = render_tracked(load_scenario(), tmp_path / "clean")
    noisy = render_tracked(load_scenario(data="image_noise_std: 20.0\nseed: 4"), tmp_path / "noisy")
    assert noisy["valid"].all()
    moved = np.abs(noisy["uv"] - clean["uv"]).max()
    assert 1e-3 < moved < 0.5  # the noise reaches the tracker; centroids stay sub-pixel
    assert noisy["rms_px"] < 0.5
