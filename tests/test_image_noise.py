"""The scenario's image-noise level reaches the images the tracker and Step 3 see, through one
system on the image path whose output is a pure function of (seed, frame time, image)."""

import numpy as np
import pytest
from pydrake.systems.sensors import ImageRgba8U

from tanview_drake.experiments.render import render_tracked
from tanview_drake.sim.scenario import load_scenario
from tanview_drake.sim.tracking import make_image_noise
from tanview_drake.systems.image_noise import ImageNoise
from tanview_drake.vision import image_noise as noise_math


def test_add_image_noise_statistics_and_seed():
    img = np.full((60, 80, 4), 100, np.uint8)
    a = noise_math.add_image_noise(img, 4.0, noise_math.frame_seed(1, 0.5))
    b = noise_math.add_image_noise(img, 4.0, noise_math.frame_seed(1, 0.5))
    assert np.array_equal(a, b) and a.dtype == np.uint8
    assert abs(float(a[..., :3].astype(float).std()) - 4.0) < 0.3
    assert np.array_equal(a[..., 3], img[..., 3])  # alpha untouched
    assert np.array_equal(img, np.full((60, 80, 4), 100, np.uint8))  # input untouched
    assert noise_math.add_image_noise(img, 0.0, None) is img
    # Another frame time or another source (stream) draws other noise.
    assert not np.array_equal(a, noise_math.add_image_noise(img, 4.0, noise_math.frame_seed(1, 0.5 + 1 / 30)))
    assert not np.array_equal(a, noise_math.add_image_noise(img, 4.0, noise_math.frame_seed(1, 0.5, stream=1)))


def _frame(w=80, h=60, value=120):
    img = ImageRgba8U(w, h)
    img.mutable_data[:] = value
    return img


def _output(system, context):
    return np.array(system.GetOutputPort("color_image").Eval(context).data, copy=True)


def test_image_noise_is_a_function_of_seed_and_frame_time():
    noise = ImageNoise(std=5.0, seed=3)
    ctx = noise.CreateDefaultContext()
    noise.GetInputPort("color_image").FixValue(ctx, _frame())
    ctx.SetTime(1.0)
    a = _output(noise, ctx)
    ctx.SetTime(1.0 + 1 / 30)
    b = _output(noise, ctx)
    # A fresh system and context at the same (seed, time): the same frame, bit for bit.
    other = ImageNoise(std=5.0, seed=3)
    octx = other.CreateDefaultContext()
    other.GetInputPort("color_image").FixValue(octx, _frame())
    octx.SetTime(1.0)
    np.testing.assert_array_equal(_output(other, octx), a)
    clone = ctx.Clone()
    clone.SetTime(1.0)
    np.testing.assert_array_equal(_output(noise, clone), a)
    assert not np.array_equal(a, b)
    assert abs(float(a[..., :3].astype(float).std()) - 5.0) < 0.5
    # Another seed, same time: other noise.
    third = ImageNoise(std=5.0, seed=4)
    tctx = third.CreateDefaultContext()
    third.GetInputPort("color_image").FixValue(tctx, _frame())
    tctx.SetTime(1.0)
    assert not np.array_equal(_output(third, tctx), a)


def test_zero_noise_passes_the_image_through_and_empty_input_gives_an_empty_image():
    noise = make_image_noise(load_scenario())
    assert noise.std == 0.0 and noise.get_name() == "image_noise"
    ctx = noise.CreateDefaultContext()
    assert noise.GetOutputPort("color_image").Eval(ctx).width() == 0  # input not connected
    frame = _frame()
    frame.mutable_data[10, 20] = (255, 1, 2, 3)
    noise.GetInputPort("color_image").FixValue(ctx, frame)
    ctx.SetTime(2.0)
    np.testing.assert_array_equal(_output(noise, ctx), np.asarray(frame.data))
    with pytest.raises(ValueError):
        ImageNoise(std=-1.0)


def test_noisy_render_still_tracks_all_lights(tmp_path):
    clean = render_tracked(load_scenario(), tmp_path / "clean")
    noisy = render_tracked(load_scenario(data="image_noise_std: 20.0\nseed: 4"), tmp_path / "noisy")
    assert noisy["valid"].all()
    moved = np.abs(noisy["uv"] - clean["uv"]).max()
    assert 1e-3 < moved < 0.5  # the noise reaches the tracker; centroids stay sub-pixel
    assert noisy["rms_px"] < 0.5
