"""Step 3's image measurement: the contour point p's projection and the contour tangent [u v]
there, from the initial images alone (OpenCV segmentation, sub-pixel contour fit).

The arm is at rest at t0 and the camera's noise is independent from frame to frame, so Step 3
reads consecutive frames (`FrameStack`): the noise is measured on the first two
(`noise_std_from_pair`), as many frames are averaged as bring it to `target_noise_grey`
(`frames_needed`), the average is corrected for the sensor's clipping at 0 (`unclipped_mean`: the
black background would otherwise average to a grey that shifts the dim limb) and measured; the
smoothness gates add the edge noise left, and the tangent comes with its standard uncertainty
(`measure_stack`).

On a clean frame or a frame average the tangent is fitted to the edge a little up the limb's shading ramp
(`TangentSpec.clean_floor_of_edge_contrast`) over the longest arc that stays a conic
(`fit_conic_on_longest_conic_arc`): the binary edge's raster staircase otherwise tilts it by
0.1-0.5 deg (issue 10).

The literal "uppermost point" of a smooth silhouette always has a horizontal tangent, which
would make T_p(S) project to a row before any motion; the paper's "top of the head" is the top
along the object's own axis, so `head_top` takes the silhouette point farthest along the
silhouette's principal axis (upwards end)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import cv2
import numpy as np

from . import contour
from .image_scale import object_scale

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence


_SEGMENTATION_FLOOR = 8.0  # contour.silhouette_mask's default brightness floor (grey levels)


class ContourError(ValueError):
    """The contour point cannot be measured (no silhouette, or the contour is not smooth there)."""


@dataclass
class TangentSpec:
    mode: str = "head_top"  # head_top | uppermost | image_point | tangent_angle | image_line
    point_px: list = field(default_factory=list)
    tangent_angle_deg: float = 0.0
    half_window_px: float = 15.0  # local smoothness check (polynomial fit)
    conic_half_arc_px: float = 45.0  # tangent and curvature (conic fit)
    # The object's image size (px, square root of the silhouette's area) the two windows above are
    # given for: they are scaled by the silhouette measured in the image (`object_scale`); 0: as given.
    reference_object_px: float = 0.0
    # p defined by a tangent direction is moved to where the fitted conic has it: exact on an
    # ellipsoid's silhouette, but on a mesh's the conic only approximates the arc, and moving p along
    # it can move p off where the measured contour has that tangent (the bunny's back, rendered by
    # RenderEngineGl: Step 3's tangent error 0.10 deg with the refinement, 0.05 without).
    refine_p_on_conic: bool = True
    contour_sigma_px: float = 3.0
    max_conic_residual_px: float = 0.6  # on a noise-free frame; the image's edge noise is added
    max_local_residual_px: float = 0.25  # the same for the short smoothness fit
    object_rgb: tuple = (0.45, 0.22, 0.07)
    exclude_rgb: tuple = ()  # other colours in the scene (the rod)
    # Frames averaged (the arm is at rest at t0): as many as bring the image noise down to
    # `target_noise_grey`, at most `max_frames`. 0.5 grey levels: with more, the dim limb pixels
    # flip across the segmentation's floor from frame to frame and Step 3's tangent scatters by
    # 0.1-0.5 deg at 2 grey levels of noise (benchmarks/bench_step3.py). The cap is what issue
    # 10's largest noise, 8 grey levels, needs for that target, (8 / 0.5)^2 frames (8.5 s at
    # 30 Hz): 32 frames (one second) left 0.9 grey levels at 5, and where the limb borders the
    # arm's grey (noise_5_light_hidden's point) the tangent scattered 0.15 +- 0.04 deg over six
    # draws against 0.12 +- 0.03 with the 110 frames 5 grey levels need (0.10 on the clean frame).
    target_noise_grey: float = 0.5
    max_frames: int = 256
    groups: int = 4  # disjoint frame groups whose spread gives the tangent's noise uncertainty
    # On a noise-free frame (issue 10) the renders are not anti-aliased and the limb is where the
    # headlit shading falls to 0: the binary edge at the segmentation's floor (8 grey levels)
    # follows the mesh's raster staircase and tilts the tangent by 0.1-0.5 deg. The edge where
    # the shading reaches this fraction of the edge contrast (the brightness one pixel inside the
    # limb, `edge_contrast`) lies on the smooth shading ramp instead: median tangent error along
    # the family's contours 0.24 -> 0.10 deg with `grow_clean_arc` (benchmarks/bench_step3.py
    # --along). Floors of 16, 24, 32, 48 grey levels (edge contrast about 120): median 0.18, 0.10,
    # 0.12, 0.08 deg, but from 0.3 of the contrast on the bunny's fit bends (p90 5 deg).
    clean_floor_of_edge_contrast: float = 0.2
    # ... and not at that one level alone: at each of `clean_floor_levels` levels evenly within
    # +-`clean_floor_spread` of it, the median fit kept (`_median_over_floors`). Which pixels pass a
    # single level is decided by the few dim pixels on the limb, and RenderEngineVtk's FXAA pass
    # brightens those by blending each with its brighter inner neighbour, more along the long
    # raster steps of a near-row or near-column edge: on contour_head_right ten limb pixels of
    # 12-24 grey levels (GL) read 27-37 under VTK and crossed the 25-level floor along the arc's
    # near-row half, so that half's edge stood 0.12 px further out and the tangent tilted 0.17 deg
    # (GL 0.05 deg; the arm's grey behind that stretch plays no part: unmixing the outline against
    # it, as the wt-objects branch does, leaves 0.175 deg). From level to level the pixels that
    # cross change, and the median fit does not follow any one of them: contour_head_right 0.173
    # -> 0.046 deg, its run 0.282 -> 0.121 deg (benchmarks/bench_step3.py, bench_robustness.py).
    clean_floor_spread: float = 0.1
    clean_floor_levels: int = 7
    grow_clean_arc: bool = True  # `fit_conic_on_longest_conic_arc`, clean frames and frame averages
    # Keep the outline pixels that blend the object with a lit background (the arm behind the
    # limb), unmixed (`contour.silhouette_mask(unmix_edge=True)`), on clean frames and frame
    # averages. Off by default: under RenderEngineVtk's FXAA it brings Step 3 near RenderEngineGl's
    # where the arm is behind a researcher's sphere or ellipsoid (median over contour points
    # 0.33 -> 0.04 and 0.18 -> 0.08 deg; GL 0.03, 0.05), but the unmixed limb pixels carry FXAA's
    # blend with their brighter inner neighbours (a share of 29 grey levels where GL renders 11)
    # and the edge moves out where the dropped pixels had offset FXAA's brightened limb: shipped
    # points get worse (the default 0.060 -> 0.139 deg, its run 0.083 -> 0.168; the duck's head
    # top 0.135 -> 0.420, the bunny's back 0.099 -> 0.207, doll_head_right 0.046 -> 0.149).
    unmix_outline: bool = False
    # Where the outline near p is blended with a lit background, read it the other way too and
    # count the tangent's move in its uncertainty (`_outline_reading`: ~2-3x one Step 3). Off only
    # where nothing reads that uncertainty (an accuracy or sweep trial's record has no Step 3 sigma).
    outline_sigma: bool = True


@dataclass
class TangentMeasurement:
    point: np.ndarray  # p's projection (pixels, sub-pixel)
    tangent: np.ndarray  # unit [u v], u >= 0
    angle_deg: float  # of the tangent against the rows
    curvature: float  # 1/px, > 0 convex
    residual_px: float
    mode: str
    sigma_deg: float = float("nan")  # the tangent angle's standard uncertainty (fit and frames)
    sigma_fit_deg: float = float("nan")  # from the fit residuals alone
    sigma_frames_deg: float = 0.0  # from the spread between frame groups (image noise)
    frames: int = 1  # frames averaged
    noise_std: float = 0.0  # image noise measured on the frames (grey levels, one frame)
    residual_limit_px: float = float("nan")  # the conic-residual gate applied
    note: str = ""  # which candidate was taken (tangent_angle mode)
    # The conic's model error where the contour's curvature changes along its arc
    # (`arc_dependence_deg`): the tangent moved this much between the arc used and half of it;
    # joins `sigma_deg`. `curvature_change` when that exceeds the fits' own uncertainty.
    sigma_model_deg: float = 0.0
    curvature_change: bool = False
    # The segmentation's part where the outline near p is blended with a lit background
    # (`_outline_reading`): the tangent's move between the outline unmixed and not; joins
    # `sigma_deg`. `outline_blended` when that move exceeds the tangent's other uncertainty.
    sigma_outline_deg: float = 0.0
    outline_blended: bool = False

    @property
    def warning(self) -> str:
        """A researcher's warning on this measurement ("" when there is none)."""
        parts = []
        if self.curvature_change:
            parts.append(
                f"Step 3: the contour's curvature changes along the conic's arc at ({self.point[0]:.1f}, "
                f"{self.point[1]:.1f}); the tangent depends on the arc length by {self.sigma_model_deg:.2f} deg "
                "(counted in its sigma): choose p in the middle of an evenly curved stretch"
            )
        if self.outline_blended:
            parts.append(
                f"Step 3: the object's outline near ({self.point[0]:.1f}, {self.point[1]:.1f}) is blended with a "
                f"lit background (the arm behind the limb); the tangent moves by {self.sigma_outline_deg:.2f} deg "
                "between the outline unmixed and not (counted in its sigma): choose p where the background "
                "behind the contour is black, or, on an evenly curved contour (a sphere), try "
                "contour_point.unmix_outline: true"
            )
        return "; ".join(parts)

    def as_dict(self) -> dict:
        return {
            "point_px": self.point.tolist(),
            "tangent": self.tangent.tolist(),
            "angle_deg": self.angle_deg,
            "curvature_per_px": self.curvature,
            "fit_residual_px": self.residual_px,
            "mode": self.mode,
            "tangent_sigma_deg": _finite_or_none(self.sigma_deg),
            "tangent_sigma_fit_deg": _finite_or_none(self.sigma_fit_deg),
            "tangent_sigma_frames_deg": _finite_or_none(self.sigma_frames_deg),
            "frames": int(self.frames),
            "image_noise_std": _finite_or_none(self.noise_std),
            "fit_residual_limit_px": _finite_or_none(self.residual_limit_px),
            "note": self.note,
            "tangent_sigma_model_deg": _finite_or_none(self.sigma_model_deg),
            "curvature_change": bool(self.curvature_change),
            "tangent_sigma_outline_deg": _finite_or_none(self.sigma_outline_deg),
            "outline_blended": bool(self.outline_blended),
            "warning": self.warning,
        }


def _finite_or_none(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def major_axis(mask: np.ndarray, what: str = "object silhouette") -> np.ndarray:
    """Unit direction of the major axis of a mask's pixels (second moments)."""
    ys, xs = np.nonzero(mask)
    if len(xs) < 10:
        raise ContourError(f"no {what} in the image")
    P = np.column_stack([xs, ys]).astype(float)
    P -= P.mean(axis=0)
    w, V = np.linalg.eigh(P.T @ P)
    return V[:, np.argmax(w)]


def principal_axis_up(mask: np.ndarray) -> np.ndarray:
    """The silhouette's major axis, pointing up the image (y decreasing)."""
    d = major_axis(mask)
    return d if d[1] < 0 else -d


def object_silhouette(
    rgba: np.ndarray,
    spec: TangentSpec,
    min_value: float = _SEGMENTATION_FLOOR,
    unmix_edge: bool = False,
    noise_std: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The object's silhouette mask and its sub-pixel outer contour; `min_value`: the brightness
    floor of the object's pixels, `unmix_edge`: keep the outline pixels blended with a lit
    background, `noise_std`: the image's noise (grey levels; a frame average's), for the
    chromaticity test (`contour.silhouette_mask`)."""
    mask = contour.silhouette_mask(
        rgba,
        spec.object_rgb,
        exclude_rgb=spec.exclude_rgb,
        min_value=min_value,
        unmix_edge=unmix_edge,
        noise_std=noise_std,
    )
    if mask is None or int(np.count_nonzero(mask)) < 10:
        raise ContourError("no object silhouette in the image")
    return mask, contour.object_contour(mask, sigma=spec.contour_sigma_px)


def edge_contrast(rgba: np.ndarray, mask: np.ndarray) -> float:
    """Grey levels per pixel across the silhouette's edge: the median brightest channel of the
    object's pixels one pixel inside its boundary (the headlit limb rises from 0 there). Image
    noise of std s moves the segmented edge by about s / edge_contrast px."""
    inside = mask > 0
    k3 = np.ones((3, 3), np.uint8)
    e1 = cv2.erode(inside.astype(np.uint8), k3) > 0
    ring = e1 & ~(cv2.erode(e1.astype(np.uint8), k3) > 0)
    if not ring.any():
        return float("nan")
    return float(np.median(np.max(np.asarray(rgba)[..., :3][ring], axis=-1)))


def tangent_sigma_fit_deg(c: np.ndarray, fit: ConicFit, half_arc_px: float, correlation_px: float) -> float:
    """Standard error (deg) of the tangent angle at p from the conic fit's residuals: the residuals'
    RMS, the samples correlated over `correlation_px` of arc, propagated
    through a local cubic w(s) in p's tangent frame (the slope at s = 0 is the tangent's angle)."""
    k = int(np.argmin(np.linalg.norm(c - fit.point, axis=1)))
    idx, _ = contour.arc_window(c, k, half_arc_px)
    P = c[idx] - fit.point
    sv = P @ fit.tangent
    A = np.column_stack([np.ones_like(sv), sv, sv * sv, sv**3])
    if len(sv) < 8:
        return float("nan")
    spacing = float(np.mean(np.linalg.norm(np.diff(c[idx], axis=0), axis=1)))
    per_sample = max(1.0, correlation_px / max(spacing, 1e-9))  # samples per independent one
    cov = np.linalg.pinv(A.T @ A) * fit.residual_px**2 * per_sample
    return float(np.degrees(np.sqrt(max(cov[1, 1], 0.0))))


def measure(rgba: np.ndarray, spec: TangentSpec, noise_std: float = 0.0, frames: int = 1) -> TangentMeasurement:
    """Find p's projection by `spec.mode` and fit the contour tangent there (Step 3). `image_line`
    takes the plane's image line as given (point `point_px`, angle `tangent_angle_deg`): any plane
    whose intersection with the image is known (§1), no contour needed.

    `noise_std`: the image's noise (grey levels; of the frame average when `frames` > 1). Both
    smoothness gates are their noise-free limit plus three times the edge noise it causes
    (noise_std / edge_contrast px): a noisy but smooth contour is not refused as a corner.

    Where the outline near p is blended with a lit background (`_outline_reading`), the tangent
    is also read the other way (outline unmixed or not, `TangentSpec.unmix_outline`) and the move
    joins its uncertainty; the tangent itself is the scenario's reading."""
    m, other = _measure_reading(rgba, spec, noise_std, frames)
    if other is None or not spec.outline_sigma:
        return m
    return _outline_reading(rgba, spec, m, other, noise_std, frames)


def _measure_reading(
    rgba: np.ndarray, spec: TangentSpec, noise_std: float, frames: int
) -> tuple[TangentMeasurement, tuple | None]:
    """`measure` with the outline read as `spec.unmix_outline` says; also (where the other reading
    of the outline is possible) p, the conic's half arc and the two readings' silhouettes."""
    if spec.mode == "image_line":
        a = np.deg2rad(spec.tangent_angle_deg)
        t = np.array([np.cos(a), np.sin(a)])
        t = t if t[0] > 0 or (t[0] == 0 and t[1] > 0) else -t
        return TangentMeasurement(
            np.asarray(spec.point_px, float),
            t,
            float((spec.tangent_angle_deg + 90) % 180 - 90),
            float("nan"),
            0.0,
            spec.mode,
            sigma_deg=0.0,
            sigma_fit_deg=0.0,
            frames=frames,
            noise_std=noise_std,
        ), None
    # Unmixing the outline against the arm (`contour.silhouette_mask`) needs the pixel's colour to
    # a grey level: with noise left in the frame average the object's share is noise near the
    # floor, and the edge's own scatter exceeds the fraction of a pixel it restores (noise_8,
    # averaged to 1.4 grey levels: tangent-plane error 0.079 deg without it, 0.242 deg with it).
    unmix = spec.unmix_outline and 3.0 * noise_std < 1.0
    mask, c = object_silhouette(rgba, spec, unmix_edge=unmix, noise_std=noise_std)
    # The contrast is read without the unmixed outline pixels: they are the outline, not one pixel
    # inside it, and counting them lowered the raised floor and reshuffled the edge's staircase.
    plain = mask if not unmix else object_silhouette(rgba, spec, noise_std=noise_std)[0]
    contrast = edge_contrast(rgba, plain)
    edge_noise = noise_std / contrast if noise_std > 0 else 0.0
    if not math.isfinite(edge_noise):
        edge_noise = 0.0
    # The windows follow the object's image size (`image_scale.object_scale`); the smoothing and
    # the residual gates stay in pixels: they are set by the raster's staircase and the edge noise.
    k_obj = object_scale(float(np.count_nonzero(mask)), spec.reference_object_px)
    h = spec.half_window_px * k_obj
    arc = spec.conic_half_arc_px * k_obj
    note = ""
    wanted_angle = None  # p is where the contour's tangent has this angle (deg), refined on the conic
    if spec.mode == "head_top":
        up = principal_axis_up(mask)
        idx, pt = contour.extreme_point_along(c, up, h)
        wanted_angle = _line_angle_deg(np.array([up[1], -up[0]]))
    elif spec.mode == "uppermost":
        idx, pt = contour.uppermost_point(c, h)
        wanted_angle = 0.0
    elif spec.mode == "image_point":
        idx, pt = contour.snap_to_contour(c, np.asarray(spec.point_px, float))
    elif spec.mode == "tangent_angle":
        info: dict = {}
        idx = contour.point_with_tangent_angle(c, spec.tangent_angle_deg, h, info=info)
        if idx is None:
            raise ContourError(
                f"no smooth contour point has tangent angle {spec.tangent_angle_deg} deg "
                f"({info.get('candidates', 0)} candidates, none smooth)"
            )
        pt = c[idx]
        wanted_angle = float(spec.tangent_angle_deg)
        note = (
            f"the smooth candidate nearest {spec.tangent_angle_deg:g} deg: tangent {info['angle_deg']:.2f} deg "
            f"at ({pt[0]:.1f}, {pt[1]:.1f}), {info['smooth']} smooth of {info['candidates']} candidates"
        )
    else:
        raise ContourError(f"unknown contour point mode {spec.mode!r}")
    base = (c, idx, pt, contrast, edge_noise, h, arc, wanted_angle, note, unmix)
    fractions = clean_floor_fractions(spec)
    if len(fractions) == 1:
        m = _measure_at_floor(rgba, spec, fractions[0], base, noise_std, frames)
    else:
        m = _median_over_floors(rgba, spec, fractions, base, noise_std, frames)
    # The other reading of the outline needs its pixels' colour to a grey level, as the unmixing does.
    other = (pt, arc, mask, plain) if 3.0 * noise_std < 1.0 else None
    return m, other


# Above this many of the tangent's other uncertainties, the move between the two readings of a
# blended outline is reported to the researcher (`TangentMeasurement.warning`).
_OUTLINE_WARNING_SIGMAS = 1.0


def _outline_reading(
    rgba: np.ndarray, spec: TangentSpec, m: TangentMeasurement, other: tuple, noise_std: float, frames: int
) -> TangentMeasurement:
    """Step 3's tangent where a lit background (the arm) lies behind the limb near p, read with the
    outline unmixed and without (`contour.silhouette_mask(unmix_edge=...)`): their gap, the
    segmentation's part of the tangent's uncertainty, joins `sigma_fit_deg`
    (`sigma_outline_deg`). Neither reading is right everywhere under RenderEngineVtk's FXAA
    (issue 10): without unmixing, the limb pixels FXAA blends with the arm lose the object's
    chromaticity and are dropped at every edge level, so the edge there steps inside while
    against black FXAA's brightened limb keeps it out (a researcher's sphere of r 0.09 m, p at
    (319, 214.5): the arm's half of the arc 0.27 px inside the true silhouette at all seven
    levels, the black half 0.00-0.14 px, tangent 0.32 deg off; unmixed 0.01 deg, RenderEngineGl
    0.02 deg); with it the edge is RenderEngineGl's, and where the level edge itself is off the
    silhouette's conic the drop had offset that (the default's head 0.06 -> 0.14 deg, GL 0.12;
    the duck's head top 0.14 -> 0.42, GL 0.40). So the gap is an uncertainty, not a correction.
    Nothing changes where the two readings' silhouettes agree within the conic's arc of p."""
    pt, arc, mask, plain = other
    unmixed = mask if spec.unmix_outline else object_silhouette(rgba, spec, unmix_edge=True, noise_std=noise_std)[0]
    ys, xs = np.nonzero((unmixed > 0) != (plain > 0))
    if not np.any(np.hypot(xs - pt[0], ys - pt[1]) <= arc):
        return m
    try:
        alt, _ = _measure_reading(rgba, replace(spec, unmix_outline=not spec.unmix_outline), noise_std, frames)
    except ContourError:
        return m
    if spec.mode == "image_point":
        gap = abs(_angle_gap_deg(alt.angle_deg, m.angle_deg))
    else:
        # p is defined by its tangent there: the reading moves p along the contour, which turns
        # the true tangent at p by curvature x distance (as the edge levels' spread does).
        kappa = m.curvature if math.isfinite(m.curvature) else 0.0
        gap = float(np.degrees(abs(float((alt.point - m.point) @ m.tangent)) * abs(kappa)))
    fit_part = m.sigma_fit_deg if math.isfinite(m.sigma_fit_deg) else 0.0
    sig = math.hypot(fit_part, gap)
    return replace(
        m,
        sigma_deg=sig,
        sigma_fit_deg=sig,
        sigma_outline_deg=gap,
        outline_blended=bool(gap > _OUTLINE_WARNING_SIGMAS * fit_part),
    )


def _measure_at_floor(
    rgba: np.ndarray,
    spec: TangentSpec,
    fraction: float,
    base: tuple,
    noise_std: float,
    frames: int,
) -> TangentMeasurement:
    """Step 3's fit on the object's edge at `fraction` of the edge contrast, from p as found on
    the segmented silhouette (`base`: contour, p's index and point, edge contrast, edge
    noise, windows, the angle p is refined to, the note and whether the outline is unmixed)."""
    c, idx, pt, contrast, edge_noise, h, arc, wanted_angle, note, unmix = base
    if fraction > 0:
        # The tangent is fitted to the object's edge at a brightness floor up the headlit limb's
        # ramp rather than at its foot (see TangentSpec); p itself is found on the silhouette as
        # segmented, then carried onto that edge. On a frame average this holds as on a clean
        # frame as long as the average's noise cannot lift the background to the floor: at the
        # segmentation's floor of 8 grey levels the edge keeps the raster staircase, which tilted
        # the noisy tangent by up to 0.18 deg at 5 grey levels (issue 10, bench_step3.py).
        floor = fraction * contrast
        if math.isfinite(floor) and floor > _SEGMENTATION_FLOOR + 3.0 * noise_std:
            try:
                _, c_up = object_silhouette(rgba, spec, floor, unmix_edge=unmix, noise_std=noise_std)
            except ContourError:
                c_up = np.zeros((0, 2))
            if len(c_up) >= 16:
                c = c_up
                idx, pt = contour.snap_to_contour(c, pt)
    local_limit = spec.max_local_residual_px + 3.0 * edge_noise
    local = contour.fit_tangent(c, idx, h, at=pt, max_residual_px=local_limit)
    if not local.smooth:
        raise ContourError(
            f"the contour is not smooth at ({local.point[0]:.1f}, {local.point[1]:.1f}) "
            f"(fit residual {local.residual_px:.2f} px, limit {local_limit:.2f}; curvature {local.curvature:.3f}/px)"
        )
    # The bend is read over the contour smoothing's reach (two of its sigmas).
    fit, convex = _conic_short_of_bend(c, local, arc, _min_conic_arc(h, arc), 2.0 * spec.contour_sigma_px, local_limit)
    arc = min(arc, convex)
    limit = spec.max_conic_residual_px + 3.0 * edge_noise
    if fit.residual_px > limit:
        raise ContourError(
            f"the contour is not smooth around ({fit.point[0]:.1f}, {fit.point[1]:.1f}): "
            f"a conic fits it to {fit.residual_px:.2f} px RMS (limit {limit:.2f})"
        )
    h_used = arc
    if not spec.refine_p_on_conic:
        wanted_angle = None
    if wanted_angle is not None:
        fit = point_with_conic_angle(c, fit, wanted_angle, h_used, h)
    if spec.grow_clean_arc:
        # The growth gate is relative to this image's own residual (staircase and edge noise
        # alike), so it applies to a frame average as to a clean frame.
        # A longer arc must give the base arc's tangent to twice the base fit's uncertainty.
        turn = 2.0 * tangent_sigma_fit_deg(c, fit, arc, 8.0 * spec.contour_sigma_px)
        turn = turn if math.isfinite(turn) else math.inf
        fit, h_used = fit_conic_on_longest_conic_arc(c, fit, arc, limit, max_turn_deg=turn, max_half_px=convex)
        if wanted_angle is not None and h_used > arc:
            fit = point_with_conic_angle(c, fit, wanted_angle, h_used, h)
    # The residuals are not independent from sample to sample: the binary edge's staircase repeats
    # over many pixels. Taken as correlated over 8 smoothing lengths, the uncertainty matches the
    # errors against ground truth over the 20 noise-free robustness and mesh scenarios (RMS of
    # error / sigma 1.13, 18 of 20 within 2 sigma; over 2 smoothing lengths it was 2.25, 14 of 20).
    # With the raised floor and the grown arc it still holds: over 11 points around p on each of
    # the 8 noise-free family and mesh contours, RMS 1.23 and 94 % within 2 sigma (bench --along).
    sig = tangent_sigma_fit_deg(c, fit, h_used, 8.0 * spec.contour_sigma_px)
    model, change = arc_dependence_deg(c, fit, h_used, sig, 8.0 * spec.contour_sigma_px)
    sig_all = math.hypot(sig, model) if math.isfinite(sig) else sig
    return TangentMeasurement(
        fit.point,
        fit.tangent,
        fit.angle_deg,
        fit.curvature,
        fit.residual_px,
        spec.mode,
        sigma_deg=sig_all,
        sigma_fit_deg=sig_all,
        frames=frames,
        noise_std=noise_std,
        residual_limit_px=limit,
        note=note,
        sigma_model_deg=model,
        curvature_change=change,
    )


def _conic_short_of_bend(
    c: np.ndarray, local: contour.TangentFit, arc: float, min_arc: float, chord_px: float, bump_px: float
) -> tuple[ConicFit, float]:
    """Step 3's conic at p over ±arc, or over the convex stretch short of a concave bend within it
    (`contour.convex_half_arc`: a bend deeper than the local fit's `bump_px` gate over `chord_px`), when
    the contour past the bend is not the same conic: the full arc's residual above
    `fit_conic_on_longest_conic_arc`'s growth rule (1.5 times the convex arc's). A neck where a head
    meets a body is such a bend: an arc that reaches it passes the residual gate while tilting the
    tangent (the default head at a -60 deg tangent, 40 px of arc from the neck: residual 0.33 px,
    tangent 0.68 deg off at the 45 px arc; 0.07 px, 0.09 deg at the 36 px convex one). A shallow
    notch the conic spans (a mesh's facets, 1.0-1.3 times the residual) keeps the full arc, as does a
    bend nearer p than `min_arc` (`_min_conic_arc`: the stretch short of it is too short for a conic,
    and the full arc's residual gate judges the point as before). Returns (fit, the half arc
    the conic may use, growth included: inf where nothing bounds it)."""
    p = np.asarray(local.point, float)
    fit = fit_conic(c, p, arc)
    convex, _ = contour.convex_half_arc(c, int(local.index), arc, chord_px, bump_px)
    if convex >= arc or convex < min_arc:
        return fit, math.inf
    try:
        short = fit_conic(c, p, convex)
    except ContourError:
        return fit, math.inf
    if fit.residual_px <= _MAX_RESIDUAL_RISE * short.residual_px:
        return fit, math.inf
    return short, convex


def _min_conic_arc(half_window_px: float, conic_half_arc_px: float) -> float:
    """The shortest half arc Step 3's conic is cut to before a concave bend: the local smoothness
    window, and half the conic's own arc (shorter, the staircase tilts it by degrees: the body
    next to the neck at 320x240, 10 of 22 px, sigma 1.8 deg)."""
    return max(half_window_px, 0.5 * conic_half_arc_px)


def half_arc_short_of_bend(c: np.ndarray, point: np.ndarray, half_arc_px: float, spec: TangentSpec) -> float:
    """The half arc (px) a conic at the contour point nearest `point` may use, at most
    `half_arc_px`: Step 3's rule (`_conic_short_of_bend`, with `spec`'s smoothing and local gate)
    for the other conic fits on a contour (the tangential exploration's p and curvature). inf where
    no bend bounds it within `half_arc_px`."""
    c = np.asarray(c, float)
    try:
        k, foot = contour.snap_to_contour(c, np.asarray(point, float))
        local = contour.fit_tangent(c, k, spec.half_window_px, at=foot)
        _, convex = _conic_short_of_bend(
            c,
            local,
            half_arc_px,
            _min_conic_arc(spec.half_window_px, spec.conic_half_arc_px),
            2.0 * spec.contour_sigma_px,
            spec.max_local_residual_px,
        )
    except ContourError:
        return math.inf
    return convex


# The longer arcs `fit_conic_on_longest_conic_arc` tries, as multiples of the conic's arc.
_GROWTH = (1.5, 2.0)
# ... each as long as its residual stays within this factor of the shorter arc's.
_MAX_RESIDUAL_RISE = 1.5

# A tangent that moves by more than this many of its standard uncertainties between the conic's
# arc and half of it is not that of a conic (Step 3's model): the contour's curvature changes there.
_ARC_DEPENDENCE_SIGMAS = 3.0


def arc_dependence_deg(
    c: np.ndarray, fit: ConicFit, half_arc_px: float, sigma_deg: float, correlation_px: float
) -> tuple[float, bool]:
    """Step 3's model check: (model error, curvature change?) of the conic `fit` over
    ±half_arc_px at p. On a conic contour the tangent at p does not depend on how much of the
    contour the conic is fitted to; where the curvature changes along the arc (a capsule's cap
    meeting its side, a rounded box's edge meeting a face) the conic is a compromise whose tangent
    tilts with the arc's length (a rounded box's edge: 1.9 deg at half the arc, 7.2 deg at the
    arc) while its residual stays at the staircase's (0.25 px against the 0.6 px gate). The
    tangent is refitted on half the arc; a move beyond `_ARC_DEPENDENCE_SIGMAS` times the two
    fits' uncertainties (residuals, `tangent_sigma_fit_deg`) is a curvature change, and the move
    is taken as the conic's model error (on the rounded box's edges it was 0.5-0.9 of the error).
    Returns (0, False) where the half arc cannot be fitted."""
    try:
        half = fit_conic(c, fit.point, 0.5 * half_arc_px)
    except ContourError:
        return 0.0, False
    s_half = tangent_sigma_fit_deg(c, half, 0.5 * half_arc_px, correlation_px)
    move = abs(_angle_gap_deg(half.angle_deg, fit.angle_deg))
    noise = math.hypot(sigma_deg, s_half) if math.isfinite(sigma_deg) else s_half
    if not (math.isfinite(move) and math.isfinite(noise)) or move <= _ARC_DEPENDENCE_SIGMAS * noise:
        return 0.0, False
    return move, True


def clean_floor_fractions(spec: TangentSpec) -> list[float]:
    """The edge levels Step 3 fits on, as fractions of the edge contrast: `clean_floor_levels`
    evenly over `clean_floor_of_edge_contrast` +- `clean_floor_spread` (one level: the centre)."""
    f, s, n = spec.clean_floor_of_edge_contrast, spec.clean_floor_spread, int(spec.clean_floor_levels)
    if f <= 0 or s <= 0 or n <= 1:
        return [f]
    return [float(x) for x in np.linspace(max(f - s, 0.0), f + s, n)]


def robust_spread(x: np.ndarray) -> float:
    """The spread of the edge levels' results as a standard deviation, read robustly: 1.4826 times
    their median absolute deviation (the standard deviation of fewer than three). The median fit
    does not follow a level whose edge runs into the limb's blended pixels, and neither may its
    uncertainty: on the bunny's back the top two levels' conics bent 1.4 and 14 deg off the other
    five (within 0.3 deg of each other), and their standard deviation made Step 3's sigma 5.4 deg
    where its tangent was 0.15 deg off (issue 10)."""
    x = np.asarray(x, float)
    if len(x) < 3:
        return float(np.std(x, ddof=1)) if len(x) > 1 else 0.0
    return 1.4826 * float(np.median(np.abs(x - np.median(x))))


def _median_over_floors(
    rgba: np.ndarray, spec: TangentSpec, fractions: list[float], base: tuple, noise_std: float, frames: int
) -> TangentMeasurement:
    """Step 3 at each edge level, the median one kept (TangentSpec.clean_floor_spread): by its
    angle where p is an image point, by p's place along the contour where p is defined by its
    tangent (there the angle is given and p moves). The levels' spread joins the fit's uncertainty.
    Refused where the middle level refuses (with its reason: a point the single level refused is
    refused as before, such as the bunny's chest off its shipped p) or half the levels or more do."""
    middle = min(fractions, key=lambda f: abs(f - spec.clean_floor_of_edge_contrast))
    results = [_measure_at_floor(rgba, spec, middle, base, noise_std, frames)]
    error = None
    for f in fractions:
        if f == middle:
            continue
        try:
            results.append(_measure_at_floor(rgba, spec, f, base, noise_std, frames))
        except ContourError as exc:
            error = exc
    if 2 * len(results) <= len(fractions):
        raise error
    if spec.mode == "image_point":
        key = np.array([m.angle_deg for m in results])
        spread_deg = robust_spread(key)
    else:
        t = np.mean([m.tangent for m in results], axis=0)
        key = np.array([float(m.point @ t) for m in results])
        # p's move along the contour turns the true tangent there by curvature x distance
        kappa = float(np.median([m.curvature for m in results]))
        spread_deg = float(np.degrees(robust_spread(key) * kappa)) if math.isfinite(kappa) else 0.0
    m = results[int(np.argsort(key, kind="stable")[len(key) // 2])]
    sig = math.hypot(m.sigma_fit_deg, spread_deg) if math.isfinite(m.sigma_fit_deg) else spread_deg
    return replace(m, sigma_deg=sig, sigma_fit_deg=sig)


# --------------------------------------------------------------------------------------------
# Several frames at rest (Step 3 at t0): the camera's noise is independent from frame to frame.
def noise_std_from_pair(f0: np.ndarray, f1: np.ndarray) -> float:
    """The image noise (grey levels, one frame) from two frames of a still scene: the robust spread
    (MAD) of their difference over pixels away from the clipping ends (the black background
    clips the noise at 0, which would shrink it), divided by sqrt(2). 0 for identical frames."""
    a = np.asarray(f0, np.float32)[..., :3]
    b = np.asarray(f1, np.float32)[..., :3]
    mean = 0.5 * (a + b)
    sel = (mean >= 32.0) & (mean <= 223.0)
    if np.count_nonzero(sel) < 200:
        sel = (mean >= 8.0) & (mean <= 247.0)
    if np.count_nonzero(sel) < 20:
        return 0.0
    d = (a - b)[sel]
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))


def frames_needed(noise_std: float, spec: TangentSpec) -> int:
    """Frames to average so that the noise falls to spec.target_noise_grey (noise / sqrt(N)), at
    least 1, at most spec.max_frames."""
    if noise_std <= spec.target_noise_grey:
        return 1
    return int(min(spec.max_frames, math.ceil((noise_std / spec.target_noise_grey) ** 2)))


@dataclass(frozen=True)
class FrameStack:
    """Step 3's frames at t0, summed in `groups` interleaved groups (frame k into group k mod G):
    the average of all is measured, the groups' spread gives the tangent's noise uncertainty.
    Immutable: `add` returns a new stack sharing the untouched sums, so a Drake state holding it
    is cloned for nothing."""

    sums: tuple = ()  # per group: float32 (H, W, 3) sum of its frames
    counts: tuple = ()
    first: np.ndarray | None = None  # frame 0, kept to measure the noise against frame 1
    noise_std: float = float("nan")  # measured once two frames are in
    needed: int = 2  # frames wanted (2 until the noise is known)

    @property
    def frames(self) -> int:
        return int(sum(self.counts))

    @property
    def complete(self) -> bool:
        return self.frames >= self.needed

    def add(self, rgba: np.ndarray, spec: TangentSpec) -> FrameStack:
        f = np.asarray(rgba)[..., :3]
        g = max(1, int(spec.groups))
        k = self.frames % g
        sums = list(self.sums) + [None] * (g - len(self.sums))
        counts = list(self.counts) + [0] * (g - len(self.counts))
        sums[k] = f.astype(np.float32) if sums[k] is None else sums[k] + f
        counts[k] += 1
        first, noise, needed = self.first, self.noise_std, self.needed
        if self.frames == 0:
            first = np.array(f, copy=True)
        elif self.frames == 1:
            noise = noise_std_from_pair(first, f)
            needed = max(2, frames_needed(noise, spec))
            first = None
        return FrameStack(tuple(sums), tuple(counts), first, noise, needed)

    def __deepcopy__(self, memo: dict) -> FrameStack:
        return self


def unclipped_mean(mean: np.ndarray, noise_std: float) -> np.ndarray:
    """The noise-free intensity whose frames, with Gaussian noise of `noise_std` clipped to
    [0, 255] by the sensor, average to `mean`. Clipping biases the average of dark pixels up (the
    black background averages to about 0.4 noise_std, not 0, and a dim limb pixel turns grey), which
    would move the silhouette's boundary; E[clip(x + n)] is monotone in x, so it is inverted by
    interpolation."""
    if noise_std <= 0:
        return mean
    from scipy.stats import norm

    x = np.linspace(-4.0 * noise_std, 255.0 + 4.0 * noise_std, 2048)
    lo, hi = (0.0 - x) / noise_std, (255.0 - x) / noise_std
    # E[clip(x + n, 0, 255)] for n ~ N(0, noise_std^2)
    e = x * (norm.cdf(hi) - norm.cdf(lo)) + noise_std * (norm.pdf(lo) - norm.pdf(hi)) + 255.0 * norm.sf(hi)
    return np.interp(mean, e, x).astype(np.float32)


def _as_image(sum_rgb: np.ndarray, count: int, noise_std: float = 0.0) -> np.ndarray:
    mean = sum_rgb / max(count, 1)
    if count > 1:
        mean = unclipped_mean(mean, noise_std)
    rgb = np.clip(np.rint(mean), 0, 255).astype(np.uint8)
    return np.concatenate([rgb, np.full(rgb.shape[:2] + (1,), 255, np.uint8)], axis=-1)


def measure_stack(stack: FrameStack, spec: TangentSpec) -> TangentMeasurement:
    """Step 3 on the average of the stack's frames (noise / sqrt(N)), with the tangent's standard
    uncertainty: the fit's (residuals) and, with noise, the spread of the angle measured on each
    frame group's average (standard error of the mean over the groups), combined in quadrature."""
    used = [k for k, n in enumerate(stack.counts) if n > 0]
    if not used:
        raise ContourError("no camera frame")
    n = stack.frames
    noise = stack.noise_std if math.isfinite(stack.noise_std) else 0.0
    total = sum(stack.sums[k] for k in used)
    m = measure(_as_image(total, n, noise), spec, noise / math.sqrt(n), n)
    m.noise_std = noise
    if noise > 0 and len(used) >= 2 and spec.mode != "image_line":
        angles = []
        for k in used:
            # One edge level is enough for the groups' spread: it measures the noise's scatter, which
            # the level median is not there to remove, at a seventh of the cost.
            sub = replace(spec, mode="image_point", point_px=list(m.point), clean_floor_levels=1)
            try:
                image = _as_image(stack.sums[k], stack.counts[k], noise)
                # the groups' spread is the noise's: the outline's other reading is not re-taken
                angles.append(_measure_reading(image, sub, noise / math.sqrt(stack.counts[k]), 1)[0].angle_deg)
            except ContourError:
                continue
        if len(angles) >= 2:
            a = np.asarray(angles)
            d = (a - m.angle_deg + 90.0) % 180.0 - 90.0
            m.sigma_frames_deg = float(np.std(d, ddof=1) / math.sqrt(len(d)))
    fit_part = m.sigma_fit_deg if math.isfinite(m.sigma_fit_deg) else 0.0
    m.sigma_deg = float(math.hypot(fit_part, m.sigma_frames_deg))
    return m


def measure_frames(frame: Callable[[int], np.ndarray], spec: TangentSpec) -> TangentMeasurement:
    """Step 3 on consecutive frames `frame(0)`, `frame(1)`, ... of a still scene, as many as the
    noise measured on the first two asks for (`FrameStack`, `measure_stack`)."""
    stack = FrameStack()
    while not stack.complete:
        stack = stack.add(frame(stack.frames), spec)
    return measure_stack(stack, spec)


def line_angle_deg(rgba: np.ndarray, rgb: Sequence[float], tol: float = 0.06) -> float:
    """Angle (deg, in (-90, 90]) against the image rows of the line drawn by the pixels of colour
    `rgb` (the reference rod of Figure 4(d)): principal axis of the segmented pixels."""
    # open_px=0: the default speck removal would erase a rod two pixels wide.
    d = major_axis(contour.silhouette_mask(rgba, rgb, tol=tol, fill_holes=False, open_px=0), "reference rod")
    a = float(np.degrees(np.arctan2(d[1], d[0])))
    return (a + 90.0) % 180.0 - 90.0


@dataclass
class ConicFit:
    point: np.ndarray  # foot of the query point on the fitted conic
    tangent: np.ndarray  # unit, tangent[0] >= 0
    angle_deg: float
    curvature: float  # 1/px, > 0 where the silhouette is convex
    residual_px: float  # RMS geometric distance of the window's contour points to the conic


def _conic_eval(a: np.ndarray, x: float | np.ndarray, y: float | np.ndarray):
    A, B, C, D, E, F = a
    f = A * x * x + B * x * y + C * y * y + D * x + E * y + F
    fx, fy = 2 * A * x + B * y + D, B * x + 2 * C * y + E
    return f, fx, fy


def conic_coeffs(P: np.ndarray, centre: np.ndarray, scale: float) -> np.ndarray:
    """Algebraic conic A x² + B xy + C y² + D x + E y + F = 0 through points P (coordinates
    relative to `centre`, divided by `scale`), unit-norm coefficients by SVD."""
    x, y = (P[:, 0] - centre[0]) / scale, (P[:, 1] - centre[1]) / scale
    D = np.column_stack([x * x, x * y, y * y, x, y, np.ones_like(x)])
    return np.linalg.svd(D, full_matrices=False)[2][-1]


def _fit_conic_coeffs(contour_pts: np.ndarray, centre: np.ndarray, half_arc_px: float):
    c = np.asarray(contour_pts, float)
    k = int(np.argmin(np.linalg.norm(c - centre, axis=1)))
    P = c[contour.arc_window(c, k, half_arc_px)[0]]
    if len(P) < 12:
        raise ContourError("too few contour points for a conic fit")
    scale = max(half_arc_px, 1.0)
    x, y = (P[:, 0] - centre[0]) / scale, (P[:, 1] - centre[1]) / scale
    return conic_coeffs(P, centre, scale), scale, x, y


def fit_conic(contour_pts: np.ndarray, centre: np.ndarray, half_arc_px: float = 35.0) -> ConicFit:
    """Tangent and curvature of the contour at `centre` from a conic fitted to the contour over
    ±half_arc_px of arc length. The silhouette of an ellipsoid is exactly a conic, so a long
    window averages the staircase of an unsmoothed rendering without bending the fit: far more
    accurate than a short polynomial window (0.5–0.9° tangent errors at 640×480)."""
    a, scale, x, y = _fit_conic_coeffs(contour_pts, centre, half_arc_px)
    # Foot of the centre on the conic (Newton along the gradient).
    px, py = 0.0, 0.0
    for _ in range(20):
        f, fx, fy = _conic_eval(a, px, py)
        g2 = fx * fx + fy * fy
        if g2 == 0:
            break
        px, py = px - f * fx / g2, py - f * fy / g2
    f, fx, fy = _conic_eval(a, px, py)
    A, B, C = a[0], a[1], a[2]
    grad = np.hypot(fx, fy)
    t = np.array([fy, -fx]) / grad
    if t[0] < 0 or (t[0] == 0 and t[1] < 0):
        t = -t
    kappa = abs(fy * fy * 2 * A - 2 * fx * fy * B + fx * fx * 2 * C) / grad**3 / scale
    fr, gx, gy = _conic_eval(a, x, y)
    resid = float(np.sqrt(np.mean((fr / np.maximum(np.hypot(gx, gy), 1e-12)) ** 2)) * scale)
    angle = float((np.degrees(np.arctan2(t[1], t[0])) + 90.0) % 180.0 - 90.0)
    return ConicFit(np.array([centre[0] + px * scale, centre[1] + py * scale]), t, angle, float(kappa), resid)


def _line_angle_deg(t: np.ndarray) -> float:
    return float((np.degrees(np.arctan2(t[1], t[0])) + 90.0) % 180.0 - 90.0)


def _angle_gap_deg(a: float, b: float) -> float:
    return float((a - b + 90.0) % 180.0 - 90.0)


def point_with_conic_angle(
    contour_pts: np.ndarray, fit: ConicFit, angle_deg: float, half_arc_px: float, max_shift_px: float, steps: int = 6
) -> ConicFit:
    """The conic fit moved along the contour to where its tangent has `angle_deg` (Newton on the
    fitted conic: a step of (angle gap) / curvature along the tangent, refitted there). Step 3's
    p defined by a tangent direction (`head_top`, `uppermost`, `tangent_angle`) is found first on
    the short local fit of the segmented contour, whose slope error moves p along the contour by
    slope error / curvature: at the head top under 5 grey levels of noise, averaged over 32
    frames, p wandered by +-1.2 px and the tangent there by +-1.5 deg from one noise draw to the
    next. The conic over the whole arc holds the slope far better. p moves at most
    `max_shift_px` from where it was found; where Newton does not reduce the gap, it stops."""
    c = np.asarray(contour_pts, float)
    start, best = np.asarray(fit.point, float), fit
    gap = abs(_angle_gap_deg(fit.angle_deg, angle_deg))
    for _ in range(steps):
        if gap < 1e-4 or not (math.isfinite(best.curvature) and best.curvature > 1e-9):
            break
        ds = math.radians(_angle_gap_deg(best.angle_deg, angle_deg)) / best.curvature
        moved = None
        for sign in (1.0, -1.0):
            try:
                trial = fit_conic(c, best.point + sign * ds * best.tangent, half_arc_px)
            except ContourError:
                continue
            g = abs(_angle_gap_deg(trial.angle_deg, angle_deg))
            if g < gap and np.linalg.norm(trial.point - start) <= max_shift_px:
                moved, gap = trial, g
                break
        if moved is None:
            break
        best = moved
    return best


def fit_conic_on_longest_conic_arc(
    contour_pts: np.ndarray,
    fit: ConicFit,
    half_arc_px: float,
    limit_px: float,
    growth: Sequence[float] = _GROWTH,
    max_residual_rise: float = _MAX_RESIDUAL_RISE,
    max_turn_deg: float = math.inf,
    max_half_px: float = math.inf,
) -> tuple[ConicFit, float]:
    """Step 3 on a clean frame or a frame average: the conic `fit` (over ±half_arc_px at p) refitted over longer
    arcs, as long as the contour stays a conic there. The binary edge's staircase bends the
    contour by a fraction of a pixel with a period of tens of pixels, which tilts a short fit by
    0.1-0.5 deg; a longer arc averages more of it. The arc is taken as still a conic while its
    RMS residual stays within `max_residual_rise` times the base arc's (the staircase measured on
    this image; a mesh object's bend or a second rim multiplies it, 3-10x on the bunny and duck),
    under the smoothness gate `limit_px`, within 0.3 of the contour, and while its tangent at p
    stays within `max_turn_deg` of the base arc's (the same conic gives the same tangent, to the
    base fit's uncertainty: on a mesh the staircase can hide a bend from the residual, as on the
    duck's belly, residual x1.35 but tangent 0.61 deg away), and never past `max_half_px` (the
    convex stretch around p, `contour.convex_half_arc`). Returns (ConicFit, half arc used)."""
    c = np.asarray(contour_pts, float)
    total = float(np.sum(np.linalg.norm(np.diff(c, axis=0, append=c[:1]), axis=1)))
    best, h_best = fit, half_arc_px
    for g in growth:
        h = min(g * half_arc_px, max_half_px)
        if h <= h_best:
            break
        if h > 0.3 * total:
            break
        try:
            longer = fit_conic(c, fit.point, h)
        except ContourError:
            break
        if not (longer.residual_px <= max_residual_rise * fit.residual_px and longer.residual_px <= limit_px):
            break
        if abs(_angle_gap_deg(longer.angle_deg, fit.angle_deg)) > max_turn_deg:
            break
        best, h_best = longer, h
    return best, h_best


def fit_conic_on_bending_arc(
    contour_pts: np.ndarray,
    centre: np.ndarray,
    half_arc_px: float,
    min_turn_rad: float = 1.2,
    max_grow: float = 4.0,
    spec: TangentSpec | None = None,
) -> tuple[ConicFit, float]:
    """`fit_conic` at `centre` on an arc long enough to bend: an algebraic conic fitted to a
    nearly straight arc is ill-conditioned (a 120 x 70 px ellipse's flank, ±45 px: 47 % error in
    curvature), so while the arc turns by less than `min_turn_rad` (κ · 2 · half_arc) it is
    lengthened (up to `max_grow` times, and at most 0.3 of the contour). The apparent-contour
    curvature at p of Figure 1(b),(c) is measured this way. With `spec`, never past a concave bend
    where the contour stops being the same conic (`half_arc_short_of_bend`). Returns (ConicFit,
    half arc used)."""
    c = np.asarray(contour_pts, float)
    bound = math.inf
    if spec is not None:
        bound = half_arc_short_of_bend(c, centre, max_grow * half_arc_px, spec)
        half_arc_px = min(half_arc_px, bound)
    fit = fit_conic(c, centre, half_arc_px)
    h = half_arc_px
    total = float(np.sum(np.linalg.norm(np.diff(c, axis=0, append=c[:1]), axis=1)))
    for _ in range(3):
        if not np.isfinite(fit.curvature) or fit.curvature * 2 * h >= min_turn_rad:
            break
        h_new = min(max_grow * half_arc_px, 0.5 * min_turn_rad / max(fit.curvature, 1e-9), 0.3 * total, bound)
        if h_new <= 1.05 * h:
            break
        h = h_new
        fit = fit_conic(c, centre, h)
    return fit, h
