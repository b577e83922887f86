"""The camera's intensity noise on an RGBA frame (the scenario's ``image_noise_std``).

Plain numpy. The image path (`systems.image_noise.ImageNoise`) applies it once per frame so that
every consumer (the light tracker and Step 3) sees the same noisy frame, drawn from a seed that is
a pure function of (scenario seed, frame time): no generator is kept anywhere.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["add_image_noise", "frame_seed"]


def frame_seed(seed: int, t: float, stream: int = 0) -> np.random.SeedSequence:
    """The seed of one frame's noise: a pure function of the scenario's seed, the frame time
    (microseconds; frames are tens of milliseconds apart) and the noise source (`stream`: image
    noise and simulated pixel noise draw independent numbers from the same seed and time), so
    that re-simulating a run, or a clone of its context, draws the same noise on the same frame."""
    return np.random.SeedSequence([int(seed), int(round(float(t) * 1e6)), int(stream)])


def add_image_noise(
    rgba: np.ndarray, std: float, seed: np.random.SeedSequence | int | Sequence[int] | None
) -> np.ndarray:
    """The scenario's camera noise: Gaussian intensity noise (grey levels) on the colour channels,
    rounded and clipped to uint8 like a sensor's output. The noise is drawn from a generator made
    from `seed` here and dropped, so equal seeds give equal images. Returns a new image, or
    `rgba` itself when std <= 0."""
    if std <= 0:
        return rgba
    rng = np.random.default_rng(seed)
    out = rgba.copy()
    noise = rng.standard_normal(out[..., :3].shape, dtype=np.float32) * np.float32(std)
    out[..., :3] = np.clip(np.rint(out[..., :3] + noise), 0, 255).astype(np.uint8)
    return out
