"""Drake LeafSystem wrapper around :func:`tanview_drake.vision.tracking.track_frame`.

Wire ``RgbdSensor.color_image_output_port()`` into ``color_image`` through
``ImageNoise`` (an output port, no state: :func:`tanview_drake.sim.tracking.
add_light_tracking` does both): the frame is rendered only when this system
reads it, which happens only in its own periodic discrete update (default
30 Hz).  The outputs are computed from the discrete state, so they are
sampled-and-held between updates.

Ports
-----
input  ``color_image``   abstract ``ImageRgba8U`` (from :class:`~tanview_drake.systems.image_noise.
                         ImageNoise`, which carries the camera's noise)
input  ``affine_frame``  abstract ``AffineFrameValue`` (optional)
output ``light_uv``      vector 2n, [x0, y0, x1, y1, ...] (OpenCV pixel-index
                         convention), NaN for invalid lights
output ``light_valid``   vector n, 1.0 / 0.0
output ``tracker_stats`` vector 3, laid out as :data:`~tanview_drake.systems.port_types.TrackerStats`
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, DiscreteValues, EventStatus, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from ..core import affine
from ..vision.image_scale import REFERENCE_ROWS, pixel_scale
from ..vision.tracking import TrackParams, TrackResult, track_frame
from .port_types import AffineFrameValue, TrackerStats

__all__ = ["LightTracker"]


class LightTracker(LeafSystem):
    """Tracks ``n_lights`` white blobs in the camera image at a fixed period.

    Discrete state groups: ``uv`` (2n, NaN = invalid), ``valid`` (n, 0/1),
    ``last_known`` (2n, last known / predicted position used for
    re-acquisition; all NaN until the first successful initialisation) and
    ``stats`` (:data:`~tanview_drake.systems.port_types.TrackerStats`: n_blobs, extra_blobs,
    frames processed).

    Until a frame shows exactly ``n_lights`` clean blobs every light stays
    invalid and each new frame is tried again; then identities are assigned
    by :func:`tanview_drake.vision.assignment.initial_identities` and kept by gated
    assignment (see :mod:`tanview_drake.vision.tracking`).  A missing, empty,
    wrongly-sized or all-black image yields all-invalid outputs for that frame
    and never raises.

    ``params`` (a :class:`~tanview_drake.vision.tracking.TrackParams`) overrides
    ``threshold``, ``min_area`` and ``gate_px`` when given; ``expected_size``
    is ``(W, H)`` or None (any size accepted). The camera's noise is not the tracker's
    business: it is added upstream, by ``ImageNoise``, on the image that Step 3 reads too.
    """

    def __init__(
        self,
        n_lights: int,
        period: float = 1.0 / 30.0,
        threshold: int = 200,
        min_area: int = 4,
        gate_px: float | None = None,
        expected_size: tuple[int, int] | None = None,
        params: TrackParams | None = None,
    ):
        super().__init__()
        n = int(n_lights)
        if n < 1:
            raise ValueError("n_lights must be >= 1")
        self._n = n
        self._period = float(period)
        if params is None:
            params = TrackParams(
                threshold=int(threshold), min_area=int(min_area), gate_px=None if gate_px is None else float(gate_px)
            )
        if expected_size is not None:
            params = dataclasses.replace(params, expected_size=(int(expected_size[0]), int(expected_size[1])))
        self._params = params

        self._image_port = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        # Optional: the affine estimator's frame, (AffineFrame or None, message). With it, lights
        # re-acquired after a merge or an occlusion get the identities the frame agrees with.
        self._frame_port = self.DeclareAbstractInputPort("affine_frame", AbstractValue.Make(AffineFrameValue()))

        nan2 = np.full(2 * n, np.nan)
        self._uv_index = self.DeclareDiscreteState(nan2.copy())
        self._valid_index = self.DeclareDiscreteState(np.zeros(n))
        self._last_known_index = self.DeclareDiscreteState(nan2.copy())
        self._stats_index = self.DeclareDiscreteState(np.zeros(len(TrackerStats.get_fields())))
        self._since_index = self.DeclareDiscreteState(np.full(n, 1e9))  # frames since re-acquired

        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        # Lets tests / callers run one tracking step on demand.
        self.DeclareForcedDiscreteUpdateEvent(self._update)

        self.DeclareStateOutputPort("light_uv", self._uv_index)
        self.DeclareStateOutputPort("light_valid", self._valid_index)
        self.DeclareStateOutputPort("tracker_stats", self._stats_index)

    # ------------------------------------------------------------------
    @property
    def n_lights(self) -> int:
        return self._n

    @property
    def period(self) -> float:
        return self._period

    @property
    def params(self) -> TrackParams:
        return self._params

    # ------------------------------------------------------------------
    def _read_image(self, context: Context) -> np.ndarray | None:
        """Copy of the input image as (H, W, 4) uint8, or None."""
        if not self._image_port.HasValue(context):
            return None
        img = self._image_port.Eval(context)
        if img is None or img.width() <= 0 or img.height() <= 0:
            return None
        # img.data is a read-only view into a cache entry: copy it.
        return np.array(img.data, dtype=np.uint8, copy=True)

    RECENT_FRAMES = 15

    # An affine fit of 5+ correctly identified lights leaves sub-pixel residuals (perspective);
    # a swap leaves tens of pixels. Above this (px, at 480 rows) every identity is put in doubt.
    SWAP_RESIDUAL_PX = 3.0

    def _resolve_identities(self, context: Context, res: TrackResult, since: np.ndarray) -> None:
        if not self._frame_port.HasValue(context):
            return
        frame = self._frame_port.Eval(context).frame
        if frame is None:
            return
        uncertain = np.flatnonzero(res.valid & (since < self.RECENT_FRAMES))
        if len(uncertain) and res.valid.sum() >= 5:
            # A re-acquired light may have taken a neighbour's blob: doubt every identity.
            uncertain = np.flatnonzero(res.valid)
        elif res.valid.sum() >= 5:
            limit = self.SWAP_RESIDUAL_PX * max(1.0, pixel_scale(self._params_height()))
            if affine.affine_residual(frame.points, res.uv) > limit:
                uncertain = np.flatnonzero(res.valid)
        if len(uncertain) < 2:
            return
        perm, _ = affine.consistent_identities(frame.points, res.uv, uncertain)
        if list(perm) != list(uncertain):
            res.uv[uncertain] = res.uv[perm]
            res.last_known[uncertain] = res.last_known[perm]

    def _params_height(self) -> float:
        size = getattr(self._params, "expected_size", None)
        return float(size[1]) if size else float(REFERENCE_ROWS)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        n = self._n
        prev_uv = np.asarray(context.get_discrete_state(self._uv_index).value(), float)
        last_known = np.asarray(context.get_discrete_state(self._last_known_index).value(), float)
        frames = TrackerStats(context.get_discrete_state(self._stats_index).value()).frames
        try:
            image = self._read_image(context)
        except Exception:  # e.g. a render failure: report all invalid
            image = None
        frame = self._frame_port.Eval(context).frame if self._frame_port.HasValue(context) else None
        res = track_frame(
            prev_uv.reshape(n, 2),
            image,
            n,
            self._params,
            last_known.reshape(n, 2),
            None if frame is None else frame.points,
        )
        since = np.asarray(context.get_discrete_state(self._since_index).value(), float).copy()
        was_valid = np.isfinite(prev_uv.reshape(n, 2)).all(axis=1)
        since = np.where(res.valid & ~was_valid, 0.0, since + 1.0)
        self._resolve_identities(context, res, since)
        discrete_state.get_mutable_vector(self._since_index).SetFromVector(since)
        discrete_state.get_mutable_vector(self._uv_index).SetFromVector(res.uv.reshape(-1))
        discrete_state.get_mutable_vector(self._valid_index).SetFromVector(res.valid.astype(float))
        discrete_state.get_mutable_vector(self._last_known_index).SetFromVector(res.last_known.reshape(-1))
        stats = TrackerStats(discrete_state.get_mutable_value(self._stats_index))
        stats.n_blobs, stats.extra_blobs, stats.frames = res.n_blobs, res.extra_blobs, frames + 1.0
        return EventStatus.Succeeded()
