"""The camera's image path, built one way from a `Scenario` for every diagram that tracks the
lights (the re-orientation diagram, `tanview render`, Figure 4's kinematic sequence): the
rendered frame goes through `ImageNoise` (the scenario's `image_noise_std`, seeded from its
`seed` and the frame time) and on to the `LightTracker` at the camera's frame rate, so that all
of them see the same noise and track at the same rate with the same settings."""

from __future__ import annotations

from pydrake.systems.framework import DiagramBuilder, OutputPort

from ..systems.image_faults import ImageFaults
from ..systems.image_noise import ImageNoise
from ..systems.light_tracker import LightTracker
from .faults_image import any_image_fault
from .scenario import Scenario, ScenarioError

__all__ = ["make_image_noise", "make_image_faults", "make_light_tracker", "add_light_tracking"]


def make_image_noise(s: Scenario) -> ImageNoise:
    """The scenario's camera noise, named `image_noise`."""
    noise = ImageNoise(std=s.image_noise_std, seed=s.seed)
    noise.set_name("image_noise")
    return noise


def make_image_faults(s: Scenario) -> ImageFaults | None:
    """The scenario's occluder and reflections (issue 14, faults 3 and 4), named `image_faults`, or
    None when it has neither."""
    if not any_image_fault(s.faults.occlusion, s.faults.reflection):
        return None
    n = len(s.end_effector.lights)
    bad = [k for k in s.faults.occlusion.lights if not 0 <= k < n]
    if s.faults.occlusion.active() and bad:
        raise ScenarioError(f"occlusion.lights must name lights 0..{n - 1} (end_effector.lights), got {bad}")
    faults = ImageFaults(n, s.faults.occlusion, s.faults.reflection, seed=s.seed)
    faults.set_name("image_faults")
    return faults


def make_light_tracker(s: Scenario) -> LightTracker:
    """The scenario's light tracker at the camera's frame rate, named `light_tracker`."""
    tracker = LightTracker(
        len(s.end_effector.lights), period=1.0 / s.camera.fps, expected_size=(s.camera.width, s.camera.height)
    )
    tracker.set_name("light_tracker")
    return tracker


def add_light_tracking(
    builder: DiagramBuilder,
    s: Scenario,
    color_image: OutputPort | None,
    tracker: bool = True,
    light_uv_true: OutputPort | None = None,
) -> tuple[ImageNoise, LightTracker | None]:
    """Add the image path to `builder`: `color_image` (the camera's output port; None exports the
    noise system's input as the diagram's `color_image`) -> `ImageNoise` -> [`ImageFaults`] ->
    `LightTracker`. `tracker=False` adds the image path alone, for diagrams whose lights come from
    elsewhere but whose Step 3 still reads the image. Readers of the image connect to
    `image_output(builder, noise)`. The faults are added when the scenario has any; the occluder
    needs `light_uv_true` (the lights' true projections, a simulated world's knowledge)."""
    noise = builder.AddSystem(make_image_noise(s))
    if color_image is None:
        builder.ExportInput(noise.GetInputPort("color_image"), "color_image")
    else:
        builder.Connect(color_image, noise.GetInputPort("color_image"))
    image = noise.GetOutputPort("color_image")
    faults = make_image_faults(s)
    if faults is not None:
        builder.AddSystem(faults)
        builder.Connect(image, faults.GetInputPort("color_image"))
        if light_uv_true is not None:
            builder.Connect(light_uv_true, faults.GetInputPort("light_uv_true"))
        image = faults.GetOutputPort("color_image")
    if not tracker:
        return noise, None
    light_tracker = builder.AddSystem(make_light_tracker(s))
    builder.Connect(image, light_tracker.GetInputPort("color_image"))
    return noise, light_tracker


def image_output(builder: DiagramBuilder, noise: ImageNoise) -> OutputPort:
    """The image the strategy reads: the faults' output when the path has them, else the noise's."""
    for system in builder.GetSystems():
        if isinstance(system, ImageFaults):
            return system.GetOutputPort("color_image")
    return noise.GetOutputPort("color_image")
