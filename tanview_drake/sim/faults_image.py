"""Image-space faults of a scenario (issue 14, faults 3 and 4): an occluder that hides one light for
a while, and reflections, spurious bright blobs next to the lights, with now and then a light
mis-tracked. The image system that injects them is `systems.image_faults.ImageFaults`.

Kept out of `scenario.py` so that other fault options can be added there independently; the
`Scenario` holds one field of each class (`occlusion`, `reflection`). Each field carries the same
documentation (`scenario_fields.param`: meaning, unit, range) as the scenario's own, so that
`validate` checks it and `tanview scenario --describe` lists it.
"""

# No `from __future__ import annotations`: pydrake's yaml_load_typed reads the field types.
from dataclasses import dataclass

from .scenario_fields import NON_NEGATIVE, Range, param

__all__ = ["OcclusionFault", "ReflectionFault"]


@dataclass
class OcclusionFault:
    """Issue 14, fault 3: an occluder passes in front of one light for a while (its blob is
    masked in the image). Off while `duration_s` is 0."""

    t_start_s: float = param(
        0.0,
        "Simulated time at which the occluder starts hiding the light.",
        "s",
        NON_NEGATIVE,
        also="before the run's end (its time budget)",
    )
    duration_s: float = param(0.0, "How long the light stays hidden; 0: no occlusion.", "s", Range(0.0, 600.0))
    lights: list[int] = param(
        [0],
        """Which lights are hidden (indices into end_effector.lights): one for an occluder passing
        in front of a light, more to take the view below the four lights the affine frame needs
        (the controller then holds still).""",
        "",
        Range(0.0, 63.0),
        also="at least one, each once, each < the number of end_effector.lights, when duration_s > 0",
    )
    radius_radii: float = param(
        2.5,
        """Radius of the occluder's dark disc, in radii of the light's blob (it covers the blob
        and its halo).""",
        "light radii",
        Range(1.0, 20.0),
    )

    def active(self) -> bool:
        return self.duration_s > 0.0

    def hides_at(self, t: float) -> bool:
        """Whether the occluder is in front of the light at time t."""
        return self.active() and self.t_start_s <= t < self.t_start_s + self.duration_s


@dataclass
class ReflectionFault:
    """Issue 14, fault 4: spurious bright blobs (specular reflections) next to a light in a
    fraction of the frames, and in some of those frames a light's blob displaced (mis-tracked).
    Which frames, which light and where are drawn from (scenario seed, frame time). Off while
    `fraction` is 0."""

    fraction: float = param(
        0.0, "Share of the frames that show a reflection next to one light; 0: none.", "", Range(0.0, 1.0)
    )
    distance_radii: float = param(
        3.0,
        """Distance of a reflection from the light's centre, in light radii (beyond 2 radii the two
        blobs stay apart).""",
        "light radii",
        Range(2.5, 20.0),
    )
    misplace_fraction: float = param(
        0.0,
        """Share of the frames in which one light's blob is moved instead (a light mis-tracked for
        that frame, as a reflection on it would make it).""",
        "",
        Range(0.0, 1.0),
    )
    misplace_radii: float = param(
        1.5, "How far a mis-tracked light's blob is moved, in light radii.", "light radii", Range(0.0, 3.0)
    )
    t_start_s: float = param(
        0.0,
        "Reflections start at this simulated time.",
        "s",
        NON_NEGATIVE,
        also="before the run's end (its time budget)",
    )

    def active(self) -> bool:
        return self.fraction > 0.0 or self.misplace_fraction > 0.0


def any_image_fault(occlusion: OcclusionFault, reflection: ReflectionFault) -> bool:
    """Whether the image path needs the fault system at all."""
    return occlusion.active() or reflection.active()
