"""`ImageFaults`: image-space faults of issue 14 on the camera's image path, between `ImageNoise`
and its readers (the tracker and Step 3): an occluder that hides one light (fault 3) and
reflections, spurious bright blobs next to the lights, with now and then one light's blob moved,
i.e. mis-tracked for that frame (fault 4).

This is part of the simulated world, like the renderer, not of the strategy: to know which blob is
the occluded light it reads the lights' true projections (`light_uv_true`, from a noise-free
`LightProjector`). The strategy still sees only the image. Reflections need no truth: they copy a
blob found in the image. Every random choice is drawn from (scenario seed, frame time)
(:func:`~tanview_drake.vision.image_noise.frame_seed`, its own stream), so the output is a pure
function of the context.

Ports
-----
input  ``color_image``     abstract ``ImageRgba8U``
input  ``light_uv_true``   vector 2n, the lights' true projections (NaN: hidden); optional
output ``color_image``     abstract ``ImageRgba8U``
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from ..vision.detection import Blobs, detect_blobs
from ..vision.image_noise import frame_seed
from .image_noise import image_to_pass_on

__all__ = ["ImageFaults", "erase_disc", "paste_disc", "occlude_light", "add_reflections"]

# The random stream of image faults (image noise is 0, simulated pixel noise 1).
FAULT_STREAM = 2


def _disc(shape: tuple[int, int], centre: np.ndarray, radius: float) -> tuple[slice, slice, np.ndarray]:
    """The crop around a disc and each crop pixel's squared distance from its centre."""
    H, W = shape
    x, y = float(centre[0]), float(centre[1])
    r = float(radius)
    x0, x1 = max(0, int(np.floor(x - r))), min(W, int(np.ceil(x + r)) + 1)
    y0, y1 = max(0, int(np.floor(y - r))), min(H, int(np.ceil(y + r)) + 1)
    yy, xx = np.mgrid[y0:y1, x0:x1]
    return slice(y0, y1), slice(x0, x1), (xx - x) ** 2 + (yy - y) ** 2


def erase_disc(rgba: np.ndarray, centre: np.ndarray, radius: float) -> None:
    """Paint the disc with the median colour of the ring just outside it (in place): what an
    occluder the colour of the scene behind it leaves, without a new edge for Step 3."""
    r = float(radius)
    ys, xs, d2 = _disc(rgba.shape[:2], centre, 1.5 * r)
    crop = rgba[ys, xs]
    core, ring = d2 <= r * r, (d2 > r * r) & (d2 <= (1.5 * r) ** 2)
    if not ring.any() or not core.any():
        return
    crop[core, :3] = np.median(crop[ring][:, :3], axis=0).astype(np.uint8)


def paste_disc(
    rgba: np.ndarray, source: np.ndarray, centre_from: np.ndarray, centre_to: np.ndarray, radius: float
) -> None:
    """Copy the disc of `source` around `centre_from` to `centre_to` in `rgba`, keeping the brighter
    pixel (a reflection adds light), in place; parts outside the image are dropped."""
    shift = np.rint(np.asarray(centre_to, float) - np.asarray(centre_from, float)).astype(int)
    ys, xs, d2 = _disc(source.shape[:2], centre_from, radius)
    inside = d2 <= float(radius) ** 2
    yy, xx = np.mgrid[ys, xs]
    yy, xx = yy[inside] + shift[1], xx[inside] + shift[0]
    H, W = rgba.shape[:2]
    ok = (yy >= 0) & (yy < H) & (xx >= 0) & (xx < W)
    vals = source[ys, xs][inside][ok]
    rgba[yy[ok], xx[ok], :3] = np.maximum(rgba[yy[ok], xx[ok], :3], vals[:, :3])


def occlude_light(rgba: np.ndarray, blobs: Blobs, uv_true: np.ndarray, radius_radii: float) -> bool:
    """Hide the blob nearest `uv_true` (within a few light radii: the truth may be a frame old)
    under a disc of `radius_radii` blob radii. Returns whether a blob was hidden."""
    if len(blobs) == 0 or not np.all(np.isfinite(uv_true)):
        return False
    d = np.linalg.norm(blobs.centroids - np.asarray(uv_true, float), axis=1)
    k = int(np.argmin(d))
    r = float(blobs.radii[k])
    if d[k] > 4.0 * r:
        return False
    erase_disc(rgba, blobs.centroids[k], radius_radii * r)
    return True


def add_reflections(
    rgba: np.ndarray,
    blobs: Blobs,
    rng: np.random.Generator,
    fraction: float,
    distance_radii: float,
    misplace_fraction: float,
    misplace_radii: float,
) -> str:
    """Fault 4 on one frame (in place): with probability `fraction` a copy of one light's blob
    `distance_radii` radii from it, in a random direction (a specular reflection); with probability
    `misplace_fraction` one light's blob moved by `misplace_radii` radii (mis-tracked). Returns
    what was done ("" for nothing)."""
    done = []
    if len(blobs) == 0:
        return ""
    source = rgba.copy()
    # Both draws are made every frame, so that one fault's setting does not change the other's frames.
    u_refl, u_mis = rng.random(2)
    k_refl, k_mis = rng.integers(len(blobs), size=2)
    a_refl, a_mis = rng.uniform(0.0, 2.0 * np.pi, size=2)
    if u_refl < fraction:
        c, r = blobs.centroids[k_refl], float(blobs.radii[k_refl])
        to = c + distance_radii * r * np.array([np.cos(a_refl), np.sin(a_refl)])
        paste_disc(rgba, source, c, to, 1.6 * r)
        done.append(f"reflection by blob {k_refl}")
    if u_mis < misplace_fraction:
        c, r = blobs.centroids[k_mis], float(blobs.radii[k_mis])
        to = c + misplace_radii * r * np.array([np.cos(a_mis), np.sin(a_mis)])
        erase_disc(rgba, c, 1.6 * r)
        paste_disc(rgba, source, c, to, 1.6 * r)
        done.append(f"blob {k_mis} moved")
    return ", ".join(done)


class ImageFaults(LeafSystem):
    """Occlusion (`occlusion`: a `sim.faults_image.OcclusionFault`) and reflections (`reflection`:
    a `ReflectionFault`) on every frame it passes on; `seed` the scenario's seed. Like
    `ImageNoise` the output is a cache entry, not state."""

    def __init__(self, n_lights: int, occlusion: object, reflection: object, seed: int = 0, threshold: int = 200):
        super().__init__()
        self._n = int(n_lights)
        self._occlusion = occlusion
        self._reflection = reflection
        self._seed = int(seed)
        self._threshold = int(threshold)
        self._input = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        self._truth = self.DeclareVectorInputPort("light_uv_true", 2 * self._n)
        self.DeclareAbstractOutputPort(
            "color_image",
            lambda: AbstractValue.Make(ImageRgba8U()),
            self._calc,
            prerequisites_of_calc={self.all_sources_ticket()},
        )

    def _calc(self, context: Context, output: AbstractValue) -> None:
        out = output.get_mutable_value()
        image = image_to_pass_on(self._input, context, out)
        if image is None:
            return
        rgba = np.array(image.data, copy=True)
        t = context.get_time()
        occ, refl = self._occlusion, self._reflection
        hide = occ.hides_at(t) and self._truth.HasValue(context)
        reflect = refl.active() and t >= refl.t_start_s
        if hide or reflect:
            blobs = detect_blobs(rgba, self._threshold)
            if hide:
                uv = np.asarray(self._truth.Eval(context), float).reshape(self._n, 2)
                for k in occ.lights:
                    occlude_light(rgba, blobs, uv[int(k)], occ.radius_radii)
            if reflect:
                rng = np.random.default_rng(frame_seed(self._seed, t, FAULT_STREAM))
                add_reflections(
                    rgba, blobs, rng, refl.fraction, refl.distance_radii, refl.misplace_fraction, refl.misplace_radii
                )
        out.mutable_data[:] = rgba
