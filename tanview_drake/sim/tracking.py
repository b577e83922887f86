"""The camera's image path, built one way from a `Scenario` for every diagram that tracks the
lights (the re-orientation diagram, `tanview render`, Figure 4's kinematic sequence): the
rendered frame goes through `ImageNoise` (the scenario's `image_noise_std`, seeded from its
`seed` and the frame time) and on to the `LightTracker` at the camera's frame rate, so that all
of them see the same noise and track at the same rate with the same settings."""

from __future__ import annotations

from pydrake.systems.framework import DiagramBuilder, OutputPort

from ..systems.image_noise import ImageNoise
from ..systems.light_tracker import LightTracker
from .scenario import Scenario

__all__ = ["make_image_noise", "make_light_tracker", "add_light_tracking"]


def make_image_noise(s: Scenario) -> ImageNoise:
    """The scenario's camera noise, named `image_noise`."""
    noise = ImageNoise(std=s.image_noise_std, seed=s.seed)
    noise.set_name("image_noise")
    return noise


def make_light_tracker(s: Scenario) -> LightTracker:
    """The scenario's light tracker at the camera's frame rate, named `light_tracker`."""
    tracker = LightTracker(
        len(s.end_effector.lights), period=1.0 / s.camera.fps, expected_size=(s.camera.width, s.camera.height)
    )
    tracker.set_name("light_tracker")
    return tracker


def add_light_tracking(
    builder: DiagramBuilder, s: Scenario, color_image: OutputPort | None, tracker: bool = True
) -> tuple[ImageNoise, LightTracker | None]:
    """Add the image path to `builder`: `color_image` (the camera's output port; None exports the
    noise system's input as the diagram's `color_image`) -> `ImageNoise` -> `LightTracker`.
    `tracker=False` adds the noise alone, for diagrams whose lights come from elsewhere but
    whose Step 3 still reads the image. Readers of the image connect to the noise system's
    `color_image` output."""
    noise = builder.AddSystem(make_image_noise(s))
    if color_image is None:
        builder.ExportInput(noise.GetInputPort("color_image"), "color_image")
    else:
        builder.Connect(color_image, noise.GetInputPort("color_image"))
    if not tracker:
        return noise, None
    light_tracker = builder.AddSystem(make_light_tracker(s))
    builder.Connect(noise.GetOutputPort("color_image"), light_tracker.GetInputPort("color_image"))
    return noise, light_tracker
