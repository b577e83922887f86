"""Faults of the camera during a run (issue 14, faults 1 and 2): a zoom and a camera bump.

Both are simulated in the station, between the RgbdSensors and everything that reads the camera
(`ImageNoise`, the tracker, Step 3, the final image), so the control path sees only a changed
image and is never told:

- **Zoom** (`ZoomLens`): the focal length changes by `faults.zoom.factor` about the principal
  point, blended over `duration_s` from time `t`. Each frame is resampled from a render whose
  focal length is at least the zoomed one, so no frame is magnified: a zoom in reads a second
  sensor at ceil(factor) times the resolution (same pose, same field of view), rendered only while
  the zoom is in; a zoom out shrinks the ordinary render. Shrinking is cv2.resize's INTER_AREA
  (an area average, as a lens integrates light over a pixel) to the nearest whole size, then a
  near-identity affine warp (bilinear) for the exact scale and the exact principal point. What
  lies outside the ordinary field of view after a zoom out is the renderer's black background.
  Before `t` the ordinary frame passes unchanged, so a run is the unfaulted run until the zoom.
- **Camera bump** (`CameraSwitch`): a second RgbdSensor at the knocked pose (turned by `roll_deg`
  about the optical ray and moved by `shift_m`, in the camera's own frame); from time `t` its
  frames replace the first sensor's. Only the sensor whose frame is read renders.

`station.camera_at` is the ground-truth camera at a time (evaluation only): the moved pose after the
bump, the focal length scaled by the zoom.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import Context, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

if TYPE_CHECKING:
    from .scenario import CameraBumpFault, ZoomFault

__all__ = [
    "CameraSwitch",
    "ZoomLens",
    "bump_transform",
    "fine_scale",
    "zoom_at",
    "zoom_image",
]

# The renderer's clear colour (station: default_clear_color black), opaque: what a zoom out shows
# beyond the ordinary field of view.
BACKGROUND_RGBA = (0, 0, 0, 255)


def zoom_at(z: ZoomFault, t: float) -> float:
    """Focal length at time t over the focal length at the start (1 before the zoom): a
    smoothstep blend from 1 to `z.factor` over [z.t, z.t + z.duration_s]."""
    if z.factor == 1.0 or t < z.t:
        return 1.0
    if z.duration_s <= 0.0 or t >= z.t + z.duration_s:
        return float(z.factor)
    u = (t - z.t) / z.duration_s
    return float(1.0 + (z.factor - 1.0) * u * u * (3.0 - 2.0 * u))


def fine_scale(z: ZoomFault) -> int:
    """Resolution factor of the render a zoom in is resampled from: ceil(factor), 1 for no zoom
    or a zoom out (shrinking the ordinary frame loses no detail)."""
    return max(1, math.ceil(z.factor)) if z.factor > 1.0 else 1


def bump_transform(b: CameraBumpFault) -> RigidTransform:
    """X_CC': the knocked camera C' in the camera's frame C before the bump (roll about the
    optical ray z, then the shift, both in C)."""
    return RigidTransform(RotationMatrix.MakeZRotation(np.deg2rad(b.roll_deg)), np.asarray(b.shift_m, float))


def zoom_image(
    src: np.ndarray,
    size: tuple[int, int],
    scale: float,
    axis_src: tuple[float, float],
    axis_dst: tuple[float, float],
    border: tuple[int, ...] = BACKGROUND_RGBA,
) -> np.ndarray:
    """Resample `src` (h x w x c) to `size` (width, height) by `scale` about the optical axis:
    output pixel u shows src at axis_src + (u - axis_dst) / scale (pixel-index coordinates).
    Shrinking (scale < 1) averages areas first (INTER_AREA), so fine detail is integrated, not
    aliased; the rest is one bilinear warp. Pixels from outside `src` are `border`."""
    if scale <= 0:
        raise ValueError(f"zoom scale must be > 0, got {scale}")
    src = np.ascontiguousarray(src)
    h, w = src.shape[:2]
    sx = sy = 1.0
    if scale < 1.0:
        w1, h1 = max(1, round(w * scale)), max(1, round(h * scale))
        src = cv2.resize(src, (w1, h1), interpolation=cv2.INTER_AREA)
        sx, sy = w1 / w, h1 / h
    # cv2.resize puts src pixel x at (x + 0.5) * s - 0.5 in the shrunk image.
    ax, ay = (axis_src[0] + 0.5) * sx - 0.5, (axis_src[1] + 0.5) * sy - 0.5
    rx, ry = scale / sx, scale / sy  # what is left of the scale after the area average
    M = np.array([[1.0 / rx, 0.0, ax - axis_dst[0] / rx], [0.0, 1.0 / ry, ay - axis_dst[1] / ry]])
    channels = src.shape[2] if src.ndim == 3 else 1
    return cv2.warpAffine(
        src,
        M,
        (int(size[0]), int(size[1])),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=tuple(border[:channels]) if channels > 1 else border[0],
    )


def _image_port_value() -> AbstractValue:
    return AbstractValue.Make(ImageRgba8U())


def _copy_into(out: ImageRgba8U, data: np.ndarray) -> None:
    h, w = data.shape[:2]
    if out.width() != w or out.height() != h:
        out.resize(w, h)
    out.mutable_data[:] = data


class ZoomLens(LeafSystem):
    """Fault 1: the zoom of `zoom` (a ZoomFault) between the camera and its readers.

    Inputs ``color_image`` (ImageRgba8U, the ordinary render: width x height, principal point
    (cx, cy)) and, when `fine` > 1, ``color_image_fine`` (the same camera at fine x the
    resolution). Output ``color_image`` (width x height): the frame at the focal length of time t.
    A pure function of the context (time and inputs): no state."""

    def __init__(self, zoom: ZoomFault, width: int, height: int, cx: float, cy: float, fine: int = 1):
        super().__init__()
        self._zoom = dataclasses.replace(zoom)
        self._size = (int(width), int(height))
        # Drake's images sit half a pixel up-left of the pinhole model (CameraModel.project).
        self._axis = (cx - 0.5, cy - 0.5)
        self._fine = int(fine)
        self._ordinary = self.DeclareAbstractInputPort("color_image", _image_port_value())
        self._fine_port = (
            self.DeclareAbstractInputPort("color_image_fine", _image_port_value()) if self._fine > 1 else None
        )
        prerequisites = {self.time_ticket(), self.input_port_ticket(self._ordinary.get_index())}
        if self._fine_port is not None:
            prerequisites.add(self.input_port_ticket(self._fine_port.get_index()))
        self.DeclareAbstractOutputPort(
            "color_image", _image_port_value, self._calc, prerequisites_of_calc=prerequisites
        )

    def _fine_axis(self) -> tuple[float, float]:
        # The fine camera's own principal point (cx = width / 2 - 0.5 at every resolution).
        k = self._fine
        w, h = self._size
        return ((k * w) / 2 - 1.0, (k * h) / 2 - 1.0)

    def _calc(self, context: Context, output: AbstractValue) -> None:
        out = output.get_mutable_value()
        z = zoom_at(self._zoom, context.get_time())
        if z == 1.0:
            _copy_into(out, np.asarray(self._ordinary.Eval(context).data))
            return
        if z > 1.0 and self._fine_port is not None:
            src, scale, axis = np.asarray(self._fine_port.Eval(context).data), z / self._fine, self._fine_axis()
        else:
            src, scale, axis = np.asarray(self._ordinary.Eval(context).data), z, self._axis
        _copy_into(out, zoom_image(src, self._size, scale, axis, self._axis))


class CameraSwitch(LeafSystem):
    """Fault 2: the frames of camera i from switch_times[i - 1] on (camera 0 before the first).

    Inputs ``color_image_0`` ... ``color_image_{n-1}`` (ImageRgba8U), output ``color_image``:
    only the selected input is evaluated, so only that camera renders."""

    def __init__(self, switch_times: list[float]):
        super().__init__()
        self._times = [float(t) for t in switch_times]
        self._inputs = [
            self.DeclareAbstractInputPort(f"color_image_{i}", _image_port_value()) for i in range(len(self._times) + 1)
        ]
        prerequisites = {self.time_ticket(), *(self.input_port_ticket(p.get_index()) for p in self._inputs)}
        self.DeclareAbstractOutputPort(
            "color_image", _image_port_value, self._calc, prerequisites_of_calc=prerequisites
        )

    def selected(self, t: float) -> int:
        """Index of the camera whose frame is shown at time t."""
        return sum(t >= ts for ts in self._times)

    def _calc(self, context: Context, output: AbstractValue) -> None:
        image = self._inputs[self.selected(context.get_time())].Eval(context)
        _copy_into(output.get_mutable_value(), np.asarray(image.data))
