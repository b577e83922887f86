"""`ImageNoise`: the camera's intensity noise (the scenario's `image_noise_std`) as one system on the
image path, between the station's camera and everything that reads its frames (the tracker and
Step 3), so that they all see the same noise on the same frame.

The noise of a frame is drawn from a seed made of the scenario's seed and the frame time
(:func:`tanview_drake.vision.image_noise.frame_seed`): the output is a pure function of the context, so
re-simulating a diagram, or simulating a clone of its context, reproduces it. No generator is
kept anywhere.

Ports
-----
input  ``color_image``  abstract ``ImageRgba8U`` (the rendered frame)
output ``color_image``  abstract ``ImageRgba8U`` (a noisy copy; the same image when std is 0)
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, InputPort, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from ..vision.image_noise import add_image_noise, frame_seed

__all__ = ["ImageNoise", "image_to_pass_on"]


class ImageNoise(LeafSystem):
    """Adds Gaussian intensity noise of `std` grey levels to every frame it passes on.

    The output is an output port (a cache entry), not state: it is computed when a reader first
    asks for it at a given time and shared by all readers at that time, and the upstream render
    is still done only when someone reads the frame."""

    def __init__(self, std: float = 0.0, seed: int = 0):
        super().__init__()
        if std < 0:
            raise ValueError("image noise std must be >= 0")
        if int(seed) < 0:
            raise ValueError("the noise seed must be >= 0")
        self._std = float(std)
        self._seed = int(seed)
        self._input = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        # Noise-free frames do not depend on time: no recomputation as time advances.
        prerequisites = {self.input_port_ticket(self._input.get_index())}
        if self._std > 0:
            prerequisites.add(self.time_ticket())
        self.DeclareAbstractOutputPort(
            "color_image", lambda: AbstractValue.Make(ImageRgba8U()), self._calc, prerequisites_of_calc=prerequisites
        )

    @property
    def std(self) -> float:
        return self._std

    @property
    def seed(self) -> int:
        return self._seed

    def _calc(self, context: Context, output: AbstractValue) -> None:
        out = output.get_mutable_value()
        image = image_to_pass_on(self._input, context, out)
        if image is None:
            return
        out.mutable_data[:] = add_image_noise(
            np.asarray(image.data), self._std, frame_seed(self._seed, context.get_time())
        )


def image_to_pass_on(port: InputPort, context: Context, out: ImageRgba8U) -> ImageRgba8U | None:
    """The image on `port` for a system that passes the camera's image on, altered (image noise,
    image faults): `out` resized to it; None (with `out` empty or left as is) when there is no
    image or it has no pixels, so the caller has nothing to do."""
    if not port.HasValue(context):
        out.resize(0, 0)
        return None
    image = port.Eval(context)
    if out.width() != image.width() or out.height() != image.height():
        out.resize(image.width(), image.height())
    if image.width() <= 0 or image.height() <= 0:
        return None
    return image
