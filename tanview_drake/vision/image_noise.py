"""The camera's intensity noise on an RGBA frame (the scenario's ``image_noise_std``).

Plain numpy; the image path applies it once per frame so that every consumer (the light tracker
and Step 3) sees the same noisy frame.
"""

from __future__ import annotations

import numpy as np

__all__ = ["add_image_noise"]


def add_image_noise(rgba: np.ndarray, std: float, rng: np.random.Generator | None) -> np.ndarray:
    """The scenario's camera noise: Gaussian intensity noise (grey levels) on the colour channels,
    rounded and clipped to uint8 like a sensor's output. Returns a new image."""
    if std <= 0:
        return rgba
    out = rgba.copy()
    noisy = out[..., :3].astype(np.float32) + rng.normal(0.0, std, out[..., :3].shape).astype(np.float32)
    out[..., :3] = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    return out
