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
output ``light_status``  vector n: :data:`LIGHT_VALID` (measured), :data:`LIGHT_PREDICTED` (hidden,
                         its image predicted by the affine frame from the valid lights, Eq. 1),
                         :data:`LIGHT_MISTRACKED` (its blob moved unlike the rigid scene with too few
                         lights for the estimator to reject it: withheld, invalid in ``light_uv``,
                         shown where Eq. 1 or the others' motion puts it; tracking rule 8) or
                         :data:`LIGHT_LOST`
output ``light_predicted_uv`` vector 2n: the measured position of valid lights, the predicted one of
                         predicted lights, NaN for lost ones. For display only: a prediction is never
                         a measurement (the estimator and the controller read ``light_uv``)
output ``light_radius_px`` vector 1: the radius of a whole light in the last frame (rule 0), the
                         unit of every gate and residual threshold downstream
output ``light_partner`` vector n: for a light merged with another into one blob of two whole
                         lights (rule 9), the other's index, else -1; laid out by
                         :func:`~tanview_drake.systems.port_types.pair_ports`
output ``light_pair_uv`` vector 2n: that blob's centroid, for both lights, NaN else: the image of the
                         point (1 - t) X_i + t X_j (Eq. 1: affine coordinates (1 - t) A_i + t A_j; t = 1/2
                         for equal discs). Never either light's position: both are invalid in ``light_uv``
output ``light_pair_weight`` vector n: each merged light's weight in that point (1 - t, t), NaN else
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, DiscreteValues, EventStatus, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from ..core import affine
from ..vision.tracking import (
    RIM_FIT_STATE0,
    TrackParams,
    TrackResult,
    next_rim_fit_state,
    rim_fit_due,
    track_frame,
)
from .port_types import AffineFrameValue, TrackerStats, pair_ports

__all__ = ["LightTracker", "LIGHT_LOST", "LIGHT_VALID", "LIGHT_PREDICTED", "LIGHT_MISTRACKED"]

# `light_status` values.
LIGHT_LOST, LIGHT_VALID, LIGHT_PREDICTED, LIGHT_MISTRACKED = 0.0, 1.0, 2.0, 3.0


class LightTracker(LeafSystem):
    """Tracks ``n_lights`` white blobs in the camera image at a fixed period.

    Discrete state groups: ``uv`` (2n, NaN = invalid), ``valid`` (n, 0/1),
    ``last_known`` (2n, last known / predicted position used for
    re-acquisition; all NaN until the first successful initialisation),
    ``stats`` (:data:`~tanview_drake.systems.port_types.TrackerStats`: n_blobs, extra_blobs,
    frames processed), ``status`` and ``predicted`` (the two display outputs), ``radius`` (px),
    ``velocity`` (2n, px per frame: each light's constant-velocity prediction, rule 2),
    ``velocity_change`` (n, px per frame: how much that velocity last changed, which widens the
    light's gate), ``profile`` (2n, px per frame: each light's velocity in the last frame the scene
    moved, which lost lights coast along, rule 5), ``lost_for`` (n, frames since each light was
    valid), the merged pairs' three outputs, ``light_radii`` (n, px: each light's radius when
    last whole, rule 9), ``rest_at`` (2n², px: for each light, every light's position in the
    last frame at rest it was tracked in, rule 10), ``mistracked_uv`` (2n, px: the measurement
    of a light withheld as mis-tracked, NaN else, rule 8: tracked on in the next frame) and
    ``tracked_frames`` (n: frames in a row each light has been tracked, rule 8) and ``rim_fit``
    (whether the frames are anti-aliased, so that Step 1's point-sampled rim fit is not tried on
    each: :func:`~tanview_drake.vision.tracking.rim_fit_due`), ``outline_uv``, ``fxaa_at`` and
    ``fxaa_correction`` (2n each: Step 1's FXAA fit run at rest only, its correction reused while
    the lights stay where it was fitted: :func:`~tanview_drake.vision.tracking.fxaa_at_rest`).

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
        # OpenCV's thread pool costs more than it gives on the tracker's crops of a few hundred
        # pixels (the process's OpenCV calls run on one thread from here on): 2.05 -> 1.90 ms an
        # update on an idle machine, and under load its threaded calls stall for milliseconds
        # (p90 10 ms with 2 threads against 0.7 ms with 1: README, "Tracking and speed").
        cv2.setNumThreads(1)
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
        # light_status when every light is valid (set_value copies it into the state)
        self._all_valid = np.full(n, LIGHT_VALID)
        self._all_valid.flags.writeable = False

        self._image_port = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        # Optional: the affine estimator's frame, (AffineFrame or None, message). With it, lights
        # re-acquired after a merge or an occlusion get the identities the frame agrees with.
        self._frame_port = self.DeclareAbstractInputPort("affine_frame", AbstractValue.Make(AffineFrameValue()))

        nan2 = np.full(2 * n, np.nan)
        self._uv_index = self.DeclareDiscreteState(nan2.copy())
        self._valid_index = self.DeclareDiscreteState(np.zeros(n))
        self._last_known_index = self.DeclareDiscreteState(nan2.copy())
        self._stats_index = self.DeclareDiscreteState(np.zeros(len(TrackerStats.get_fields())))
        self._status_index = self.DeclareDiscreteState(np.full(n, LIGHT_LOST))
        self._predicted_index = self.DeclareDiscreteState(nan2.copy())
        self._radius_index = self.DeclareDiscreteState(np.full(1, np.nan))
        self._velocity_index = self.DeclareDiscreteState(np.zeros(2 * n))  # px per frame (rule 2)
        self._lost_for_index = self.DeclareDiscreteState(np.zeros(n))  # frames since valid
        # px per frame: each light's last change of velocity, the uncertainty of its prediction
        self._velocity_change_index = self.DeclareDiscreteState(np.zeros(n))
        self._profile_index = self.DeclareDiscreteState(np.zeros(2 * n))  # px per frame (rule 5)
        self._partner_index = self.DeclareDiscreteState(np.full(n, -1.0))  # rule 9's pairs
        self._pair_uv_index = self.DeclareDiscreteState(nan2.copy())
        self._pair_weight_index = self.DeclareDiscreteState(np.full(n, np.nan))
        self._light_radii_index = self.DeclareDiscreteState(np.full(n, np.nan))  # px, when last whole
        # rule 10: for each light, every light's position when it was last seen at rest
        self._rest_at_index = self.DeclareDiscreteState(np.full(2 * n * n, np.nan))
        # rule 8: a withheld light's measurement, which the next frame tracks it on from
        self._mistracked_uv_index = self.DeclareDiscreteState(nan2.copy())
        self._tracked_frames_index = self.DeclareDiscreteState(np.zeros(n))  # frames in a row tracked
        # The renderer does not change within a run: what the frames before showed of it.
        self._rim_fit_index = self.DeclareDiscreteState(np.array(RIM_FIT_STATE0))
        # Step 1's FXAA fit at rest only (vision.tracking.fxaa_at_rest): the valid lights' outline
        # centres in the last frame, where each one's correction was fitted in this rest period
        # and the correction (px), which the frames at rest after it reuse.
        self._outline_uv_index = self.DeclareDiscreteState(nan2.copy())
        self._fxaa_at_index = self.DeclareDiscreteState(nan2.copy())
        self._fxaa_correction_index = self.DeclareDiscreteState(np.zeros(2 * n))

        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        # Lets tests / callers run one tracking step on demand.
        self.DeclareForcedDiscreteUpdateEvent(self._update)

        self.DeclareStateOutputPort("light_uv", self._uv_index)
        self.DeclareStateOutputPort("light_valid", self._valid_index)
        self.DeclareStateOutputPort("tracker_stats", self._stats_index)
        self.DeclareStateOutputPort("light_status", self._status_index)
        self.DeclareStateOutputPort("light_predicted_uv", self._predicted_index)
        self.DeclareStateOutputPort("light_radius_px", self._radius_index)
        self.DeclareStateOutputPort("light_partner", self._partner_index)
        self.DeclareStateOutputPort("light_pair_uv", self._pair_uv_index)
        self.DeclareStateOutputPort("light_pair_weight", self._pair_weight_index)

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
        """The input image as (H, W, 4) uint8 (read-only), or None."""
        if not self._image_port.HasValue(context):
            return None
        img = self._image_port.Eval(context)
        if img is None or img.width() <= 0 or img.height() <= 0:
            return None
        # img.data is a read-only view into a cache entry, valid through this update, which only
        # reads it (a copy of a 640 x 480 frame is 3 % of the update).
        return np.asarray(img.data, dtype=np.uint8)

    # An affine fit of 5+ correctly identified lights leaves sub-pixel residuals (weak perspective)
    # and a swap residuals of the order of the lights' spacing, many light radii: above this many
    # light radii (RMS; the former 3 px at 480 rows, where a light is 9 px across) every identity
    # is put in doubt.
    SWAP_RESIDUAL_RADII = 0.35
    # A permutation replaces the tracked identities only when it explains the frame clearly better:
    # its residual below this fraction of theirs, and lower by at least SWAP_MARGIN_RADII radii.
    SWAP_RATIO = 0.5
    SWAP_MARGIN_RADII = 0.25

    def _resolve_identities(self, context: Context, res: TrackResult) -> None:
        """Identities by Property 1 (one Π explains every light, a swap does not): a new order of
        the valid lights replaces the tracked one only when the tracked one leaves a residual of
        more than SWAP_RESIDUAL_RADII light radii and the new one is clearly better."""
        if not self._frame_port.HasValue(context):
            return
        frame = self._frame_port.Eval(context).frame
        if frame is None or res.valid.sum() < 5 or not np.isfinite(res.radius_px):
            return
        if res.mistracked.shape == (self._n,) and res.mistracked.any():
            # A light whose blob moved unlike the rigid scene (rule 8) leaves the fit a residual of
            # its error, which some order of the others may fit better by chance (the faulted
            # 320x240 run at 30.40 s, at rest: four identities permuted for seconds).
            return
        radius = float(res.radius_px)
        residual = affine.affine_residual(frame.points, res.uv)
        # Identities one Π explains are kept, even just after a re-acquisition: with five lights
        # only two equations are redundant, so among the 120 orders of a nearly symmetric set one
        # may fit a little better by chance (lights_offset took one for a frame in Step 8).
        if residual <= self.SWAP_RESIDUAL_RADII * radius:
            return
        # A re-acquired light may have taken a neighbour's blob: doubt every identity.
        uncertain = np.flatnonzero(res.valid)
        perm, best = affine.consistent_identities(frame.points, res.uv, uncertain)
        if list(perm) == list(uncertain) or not np.isfinite(best):
            return
        if best > self.SWAP_RATIO * residual or residual - best < self.SWAP_MARGIN_RADII * radius:
            return
        res.uv[uncertain] = res.uv[perm]
        res.last_known[uncertain] = res.last_known[perm]
        # Rule 10's snapshots were taken under the identities now undone: none is kept.
        res.rest_at[...] = np.nan
        moved = uncertain[np.asarray(perm) != uncertain]
        # Their velocities were measured against the wrong previous positions: take the others'.
        still = res.valid.copy()
        still[moved] = False
        if res.velocity.shape == (self._n, 2) and still.any():
            res.velocity[moved] = res.velocity[still].mean(axis=0)
            if res.profile.shape == (self._n, 2):
                res.profile[moved] = res.profile[still].mean(axis=0)
            if res.velocity_change.shape == (self._n,):
                # ... so their next predictions are as uncertain as a gate.
                res.velocity_change[moved] = self._params.gate(radius)

    def _update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        n = self._n
        state = context.get_discrete_state()
        prev_uv = np.asarray(state.value(self._uv_index), float)
        last_known = np.asarray(state.value(self._last_known_index), float)
        # (The stats by position, laid out as TrackerStats: its view costs more than the reads.)
        n_blobs_before, _, frames = state.value(self._stats_index).tolist()
        try:
            image = self._read_image(context)
        except Exception:  # e.g. a render failure: report all invalid
            image = None
        frame = self._frame_port.Eval(context).frame if self._frame_port.HasValue(context) else None
        prev_velocity = np.asarray(state.value(self._velocity_index), float).reshape(n, 2)
        prev_lost_for = np.asarray(state.value(self._lost_for_index), float)
        prev_dv = np.asarray(state.value(self._velocity_change_index), float)
        prev_profile = np.asarray(state.value(self._profile_index), float).reshape(n, 2)
        prev_radii = np.asarray(state.value(self._light_radii_index), float)
        prev_rest = np.asarray(state.value(self._rest_at_index), float)
        prev_withheld = np.asarray(state.value(self._mistracked_uv_index), float)
        prev_runs = np.asarray(state.value(self._tracked_frames_index), float)
        rim_state = np.asarray(state.value(self._rim_fit_index), float)
        rim_fit = rim_fit_due(rim_state, n_blobs_before)
        res = track_frame(
            prev_uv.reshape(n, 2),
            image,
            n,
            self._params,
            last_known.reshape(n, 2),
            None if frame is None else frame.points,
            prev_velocity,
            prev_lost_for,
            prev_dv,
            prev_profile,
            prev_radii,
            prev_rest,
            prev_withheld,
            prev_runs,
            rim_fit,
            np.asarray(state.value(self._outline_uv_index), float).reshape(n, 2),
            np.asarray(state.value(self._fxaa_at_index), float).reshape(n, 2),
            np.asarray(state.value(self._fxaa_correction_index), float).reshape(n, 2),
        )
        self._resolve_identities(context, res)
        discrete_state.set_value(self._uv_index, res.uv.reshape(-1))
        discrete_state.set_value(self._valid_index, res.valid.astype(float))
        discrete_state.set_value(self._last_known_index, res.last_known.reshape(-1))
        if res.valid.shape == (n,) and np.logical_and.reduce(res.valid):
            # (Every light valid, as in most frames: none predicted or withheld, each shown at its
            # measurement; the values of the selections below, without them.)
            shown, status = res.uv, self._all_valid
        else:
            invalid = ~res.valid
            predicted = res.predicted if res.predicted.shape == (n,) else np.zeros(n, bool)
            predicted = predicted & invalid
            withheld = np.zeros(n, bool)
            if res.mistracked_uv.shape == (n, 2):
                withheld = np.logical_and.reduce(np.isfinite(res.mistracked_uv), axis=1) & invalid
            shown = np.where(
                res.valid[:, None], res.uv, np.where((predicted | withheld)[:, None], res.last_known, np.nan)
            )
            status = np.where(res.valid, LIGHT_VALID, np.where(predicted, LIGHT_PREDICTED, LIGHT_LOST))
            if np.logical_or.reduce(withheld):
                status[withheld] = LIGHT_MISTRACKED
        discrete_state.set_value(self._status_index, status)
        discrete_state.set_value(self._predicted_index, shown.reshape(-1))
        # A frame that could not be tracked at all (no image, nothing detected) changes no velocity:
        # the lights go on moving while the image is missing.
        velocity = res.velocity if res.velocity.shape == (n, 2) else prev_velocity
        lost_for = res.lost_frames if res.lost_frames.shape == (n,) else np.where(res.valid, 0.0, prev_lost_for + 1.0)
        discrete_state.set_value(self._velocity_index, velocity.reshape(-1))
        discrete_state.set_value(self._lost_for_index, lost_for)
        dv = res.velocity_change if res.velocity_change.shape == (n,) else prev_dv
        discrete_state.set_value(self._velocity_change_index, dv)
        profile = res.profile if res.profile.shape == (n, 2) else prev_profile
        discrete_state.set_value(self._profile_index, profile.reshape(-1))
        partner, pair_uv, weight = pair_ports(n, res.pairs, res.pair_uv, res.pair_t)
        discrete_state.set_value(self._partner_index, partner)
        discrete_state.set_value(self._pair_uv_index, pair_uv)
        discrete_state.set_value(self._pair_weight_index, weight)
        if res.light_radii.shape == (n,):
            discrete_state.set_value(self._light_radii_index, res.light_radii)
        held_uv = res.mistracked_uv if res.mistracked_uv.shape == (n, 2) else np.full((n, 2), np.nan)
        discrete_state.set_value(self._mistracked_uv_index, held_uv.reshape(-1))
        runs = res.tracked_frames if res.tracked_frames.shape == (n,) else np.zeros(n)
        discrete_state.set_value(self._tracked_frames_index, runs)
        if res.rest_at.shape == (n, n, 2):
            discrete_state.set_value(self._rest_at_index, res.rest_at.reshape(-1))
        if np.isfinite(res.radius_px):
            discrete_state.get_mutable_vector(self._radius_index).SetAtIndex(0, res.radius_px)
        discrete_state.set_value(self._rim_fit_index, next_rim_fit_state(rim_state, rim_fit, res.blobs))
        # (A frame without them, nothing tracked, ends the rest period: the next one fits again.)
        if res.outline_uv.shape == (n, 2):
            discrete_state.set_value(self._outline_uv_index, res.outline_uv.reshape(-1))
            discrete_state.set_value(self._fxaa_at_index, res.fxaa_at.reshape(-1))
            discrete_state.set_value(self._fxaa_correction_index, res.fxaa_correction.reshape(-1))
        else:
            none = np.full(2 * n, np.nan)
            discrete_state.set_value(self._outline_uv_index, none)
            discrete_state.set_value(self._fxaa_at_index, none)
            discrete_state.set_value(self._fxaa_correction_index, np.zeros(2 * n))
        discrete_state.set_value(self._stats_index, np.array([res.n_blobs, res.extra_blobs, frames + 1.0], float))
        return EventStatus.Succeeded()
