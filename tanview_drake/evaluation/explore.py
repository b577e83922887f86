"""The measurements of the tangential exploration (paper §1–2, Figure 1) on a finished run.
It reads ground truth (the rim angle, p's true projection, the predicted curvature), so it lives
in evaluation; the image-only measures it makes come from `vision.contour_measures`.

Two passes over the samples of the `tangential` and `comparison` phases:

1. image only (`measure_images`): each sample's image is re-rendered at the logged joint angles,
   its lights re-tracked (`tracking.track_frame`, identities carried from the run's tracker log),
   Π(t) computed in the run's affine frame, the silhouette extracted, and p's image followed as
   the contour point with a row-parallel tangent (while p stays on the rim);
2. `triangulate_p` gives p's affine coordinates A_p from a few clean views (Property 2), and
   `evaluate_sample` predicts p's projection Π(t) A_p + o(t) at every sample, measures the
   contour there and compares with ground truth (`truth_at`).

Every sample ends as a `SampleRecord`; its evaluation-only fields are marked once, in the
dataclass, and a sample left out of the curvature statistics carries one `Exclusion`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..core import affine, ellipsoid
from ..sim import objects
from ..vision import contour_measures as measures
from ..vision import contour_point as tangent
from ..vision import tracking
from ..vision.image_scale import pixel_scale
from . import ground_truth, mesh_truth

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from ..core.affine import AffineFrame
    from ..sim.kinematic_camera import KinematicCamera
    from ..sim.scenario import Scenario
    from ..sim.station import CameraModel

EVALUATION_ONLY = {"evaluation_only": True}


class AnalysisParams(Protocol):
    """The thresholds the analysis reads (experiments.explore.ExploreParams)."""

    view_angle_deg: float
    view_tolerance_deg: float
    first_gate_px: float
    track_gate_px: float
    occluder_margin_px: float
    border_margin_px: float
    max_conic_residual_px: float


@dataclasses.dataclass(frozen=True)
class ExclusionLimits:
    """The thresholds of the exclusion rules, in pixels at the run's resolution."""

    occluder_px: float
    border_px: float
    residual_px: float
    half_arc_px: float

    @classmethod
    def from_params(cls, params: AnalysisParams, k480: float, spec: tangent.TangentSpec) -> ExclusionLimits:
        """Occluder margin and conic residual scale with the image (given at 480 rows, never below
        half of it); the border margin is in pixels of the image itself."""
        k = max(k480, 0.5)
        return cls(
            params.occluder_margin_px * k,
            params.border_margin_px,
            params.max_conic_residual_px * k,
            spec.conic_half_arc_px,
        )


class Exclusion(enum.Enum):
    """Why a sample is left out of the curvature statistics: a label (written to the samples)
    and the rule, filled in with `ExclusionLimits`."""

    NO_PREDICTION = (
        "no affine prediction of p (fewer than 4 lights or no A_p)",
        "Π(t) undefined or A_p not triangulated",
    )
    NO_SILHOUETTE = ("no silhouette", "no object silhouette found in the image")
    OCCLUDED = (
        "light or rod near the contour arc",
        "a light or rod pixel within {occluder_px:.1f} px of the contour arc (+/-{half_arc_px:.0f} px) "
        "used for the fit",
    )
    AT_BORDER = ("contour arc at the image border", "the arc within {border_px:g} px of the image border")
    BAD_FIT = ("conic fit residual too large", "RMS residual of the conic fit > {residual_px:.2f} px")
    NOT_SMOOTH = ("contour not smooth there", "contour.fit_tangent reports a corner / bad local fit")
    MESH_NOT_SMOOTH = (
        "mesh silhouette not smooth over the arc",
        "evaluation: the conic fitted to the mesh's own ray-cast silhouette over the same arc has an "
        "RMS residual > {residual_px:.2f} px (another part crosses the arc): no prediction there",
    )

    def __init__(self, label: str, rule: str):
        self.label = label
        self.rule = rule

    def description(self, limits: ExclusionLimits) -> str:
        return self.rule.format(**dataclasses.asdict(limits))

    @classmethod
    def rules(cls, limits: ExclusionLimits) -> dict[str, str]:
        return {e.label: e.description(limits) for e in cls}


def exclusion(ca: measures.ContourAt, limits: ExclusionLimits) -> Exclusion | None:
    """The first rule the contour measurement at a point breaks, in order of cause."""
    if ca.occluder_px < limits.occluder_px:
        return Exclusion.OCCLUDED
    if ca.border_px < limits.border_px:
        return Exclusion.AT_BORDER
    if not np.isfinite(ca.curvature) or ca.conic_residual_px > limits.residual_px:
        return Exclusion.BAD_FIT
    if not ca.smooth:
        return Exclusion.NOT_SMOOTH
    return None


# ---------------------------------------------------------------------------------------------
# Records
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass
class ImageSample:
    """Pass 1, image only: one re-rendered sample of the tangential or comparison motion."""

    k: int  # index into the run's logs
    t: float
    phase: str
    q: np.ndarray
    turntable_deg: float  # joint 4 from its restored value q4r
    comparison_deg: float | None  # joint 5 from its restored value (comparison phase only)
    uv: np.ndarray  # re-tracked lights (NaN where lost)
    valid: np.ndarray
    shape: tuple
    Pi: np.ndarray | None = None
    o: np.ndarray | None = None
    contour: np.ndarray | None = None
    occ_at_contour: np.ndarray | None = None
    tracked_px: np.ndarray | None = None  # the row-parallel contour point followed from frame to frame
    pi_from: str | None = None  # how Π(t) was fitted: a PiSource value (None: no Π)
    pi_reference_t_s: float | None = None  # the sample whose residuals were carried (PiSource.CARRIED)

    @property
    def lights_valid(self) -> int:
        return int(np.sum(self.valid))


@dataclasses.dataclass
class SampleRecord:
    """One sample of explore.json's "samples" (fields marked EVALUATION_ONLY read ground truth)."""

    phase: str
    t: float
    turntable_deg: float
    comparison_deg: float | None
    lights_valid: int
    tracked_px: np.ndarray | None
    excluded: Exclusion | None = None
    pi_from: str | None = None
    pi_reference_t_s: float | None = None
    p_pred_px: np.ndarray | None = None
    silhouette_distance_px: float | None = None
    contour_tangent_deg: float | None = None
    contour_curvature_per_px: float | None = None
    conic_residual_px: float | None = None
    polyline_distance_px: float | None = None
    occluder_px: float | None = None
    offset_to_tracked_px: float | None = None
    rim_angle_deg: float = dataclasses.field(default=float("nan"), metadata=EVALUATION_ONLY)
    predicted_curvature_per_px: float = dataclasses.field(default=float("nan"), metadata=EVALUATION_ONLY)
    predicted_curvature_at_p_per_px: float = dataclasses.field(default=float("nan"), metadata=EVALUATION_ONLY)
    p_true_px: np.ndarray | None = dataclasses.field(default=None, metadata=EVALUATION_ONLY)
    p_pred_error_px: float | None = dataclasses.field(default=None, metadata=EVALUATION_ONLY)
    true_p_silhouette_distance_px: float | None = dataclasses.field(default=None, metadata=EVALUATION_ONLY)
    true_p_contour_tangent_deg: float | None = dataclasses.field(default=None, metadata=EVALUATION_ONLY)
    # the image contour's curvature (as contour_curvature_per_px) at p's true projection: the
    # measurement without the affine prediction's error along the contour
    true_p_contour_curvature_per_px: float | None = dataclasses.field(default=None, metadata=EVALUATION_ONLY)

    def as_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["excluded"] = None if self.excluded is None else self.excluded.label
        return d


def evaluation_only_fields() -> list[str]:
    return [f.name for f in dataclasses.fields(SampleRecord) if f.metadata.get("evaluation_only")]


# ---------------------------------------------------------------------------------------------
# Ground truth for the chosen point
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class TruthAt:
    rim_angle_deg: float
    uv: np.ndarray  # p's true projection
    curvature_per_px: float  # predicted apparent-contour curvature at p: K / κ_n · Z / f
    curvature_per_m: float
    depth_m: float
    # A mesh's own silhouette around p's true projection (px, relative to it, x along the contour
    # tangent): its contour curvature changes along the arc, so the prediction Step 3's conic is
    # compared with is the same conic fitted to this over the same arc (`arc_curvature_px`).
    contour_px: np.ndarray | None = None

    def arc_fit_px(self, half_arc_px: float) -> tuple[float, float]:
        """(curvature 1/px, conic RMS residual px) predicted at the scale it is measured: K / κ_n
        at p for an ellipsoid (its apparent contour is a conic, so a conic over any arc has it);
        for a mesh, the circle fitted over ±half_arc_px of the mesh's ray-cast silhouette
        (`contour_measures.circle_curvature`, the estimator the measurement uses there), with the
        residual of a conic over that arc (is the silhouette smooth there?)."""
        if self.contour_px is None or not np.isfinite(half_arc_px):
            return self.curvature_per_px, 0.0
        P = self.contour_px
        gaps = np.linalg.norm(np.diff(P[np.abs(P[:, 0]) <= half_arc_px], axis=0), axis=1)
        # A jump between neighbouring probe lines is another part of the object crossing the arc
        # (or no silhouette bracketed there): the arc the conic would take stops at it.
        if len(gaps) < 2 or gaps.max() > 3.0 * np.median(gaps):
            return float("nan"), float("inf")
        try:
            fit = tangent.fit_conic(self.contour_px, np.zeros(2), half_arc_px)
        except tangent.ContourError:
            return float("nan"), float("inf")
        kappa, _ = measures.circle_curvature(measures.arc_around(P, np.zeros(2), half_arc_px, closed=False))
        return float(kappa), float(fit.residual_px)


def truth_at(
    s: Scenario, cam: CameraModel, q: np.ndarray, pt: ground_truth.SurfacePoint, half_arc_px: float | None = None
) -> TruthAt:
    """Ground truth at joint angles q for the surface point `pt`: rim angle, the true projection,
    and the predicted contour curvature (1/px) K / κ_n(line of sight) · Z / f (Koenderink). For a
    mesh and a `half_arc_px`, also the mesh's silhouette over twice that arc (room for Step 3's
    lengthening of a nearly straight arc), ray-cast (`mesh_truth.apparent_contour_points`)."""
    T = ground_truth.object_pose(s, q)
    p_W = T[:3, :3] @ pt.p_O + T[:3, 3]
    n_W = T[:3, :3] @ pt.n_O
    eye_W = cam.X_WC.translation()
    eye_O = T[:3, :3].T @ (eye_W - T[:3, 3])
    defined = bool(np.all(np.isfinite(pt.n_O)))  # a mesh can have no tangent plane at p (pt.note)
    if not defined:
        kappa_m = float("nan")
    elif pt.part == "mesh":  # a mesh object: the curvature from a local fit to the mesh at p
        kappa_m = mesh_truth.apparent_curvature(objects.object_mesh(s), pt.p_O, eye_O, pt.n_O)
    else:
        kappa_m = ellipsoid.apparent_curvature(pt.semi_axes, pt.p_O - pt.centre_O, eye_O - pt.centre_O)
    depth = float((cam.X_WC.inverse().multiply(p_W.reshape(3, 1))).ravel()[2])
    contour_px = None
    if pt.part == "mesh" and half_arc_px is not None and defined:
        px_per_m = cam.fx / depth
        P = mesh_truth.apparent_contour_points(
            objects.object_mesh(s), pt.p_O, pt.n_O, eye_O, 2.0 * half_arc_px / px_per_m, 1.0 / px_per_m
        )
        contour_px = P * px_per_m
    return TruthAt(
        ground_truth.sight_angle_deg(p_W, n_W, eye_W),
        cam.project(p_W[None])[0],
        ellipsoid.image_curvature_px(kappa_m, depth, cam.fx),
        kappa_m,
        depth,
        contour_px,
    )


def ellipsoid_image_curvature_px(s: Scenario, cam: CameraModel, q: np.ndarray, pt: ground_truth.SurfacePoint) -> float:
    """The curvature (1/px) at p's projection of the exact image of p's ellipsoid: the pinhole
    image of a quadric is the conic dual to P Q* Pᵀ (Q* the quadric's dual), so this is the
    image curvature itself, no formula of the surface's curvatures in between. `truth_at`'s
    K / κ_n · Z / f (Koenderink's, on the view sphere) agrees with it to 0.01 % 1 deg off the
    optical axis and 1.6 % 10 deg off (tests/test_explore_truth.py). Ellipsoid parts only."""
    R_WC, c_W = cam.X_WC.rotation().matrix(), cam.X_WC.translation()
    K = np.array([[cam.fx, 0.0, cam.cx - 0.5], [0.0, cam.fy, cam.cy - 0.5], [0.0, 0.0, 1.0]])
    P = K @ np.hstack([R_WC.T, (-R_WC.T @ c_W)[:, None]])
    Tc = np.eye(4)
    Tc[:3, 3] = pt.centre_O
    Q = np.linalg.inv(Tc).T @ np.diag(np.r_[1.0 / np.square(pt.semi_axes), -1.0]) @ np.linalg.inv(Tc)
    T_inv = np.linalg.inv(ground_truth.object_pose(s, q))
    C = np.linalg.inv(P @ np.linalg.inv(T_inv.T @ Q @ T_inv) @ P.T)
    T = ground_truth.object_pose(s, q)
    u = cam.project((T[:3, :3] @ pt.p_O + T[:3, 3])[None])[0]
    g = 2.0 * C @ np.r_[u, 1.0]
    H = 2.0 * C[:2, :2]
    fu, fv = g[0], g[1]
    return float(abs(H[0, 0] * fv**2 - 2 * H[0, 1] * fu * fv + H[1, 1] * fu**2) / (fu**2 + fv**2) ** 1.5)


# ---------------------------------------------------------------------------------------------
# Pass 1: images
# ---------------------------------------------------------------------------------------------


def sample_indices(phase_log: np.ndarray, code: int, every: int) -> np.ndarray:
    idx = np.flatnonzero(phase_log == code)
    return idx[:: max(1, int(every))] if len(idx) else idx


def logged_lights(U: np.ndarray, V: np.ndarray, k: int, n_lights: int) -> np.ndarray:
    """The tracker's lights for the pose logged at k (NaN where invalid). The sink publishes
    before the tracker's update at the same tick, so the lights of the pose at k are at k + 1."""
    j = min(k + 1, U.shape[1] - 1)
    uv = U[:, j].reshape(n_lights, 2).copy()
    uv[V[:, j] < 0.5] = np.nan
    return uv


def retrack_lights(
    prev: np.ndarray, image: np.ndarray, track_params: tracking.TrackParams
) -> tuple[np.ndarray, np.ndarray]:
    """The lights in the re-rendered image, gated on the run's own track (identities kept)."""
    r = tracking.track_frame(prev, image, len(prev), track_params, prev)
    uv = r.uv.copy()
    uv[~r.valid] = np.nan
    return uv, r.valid


def initial_guess(p0: np.ndarray, uv0: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """p's initial image mapped by the image rotation and translation Step 8 left (Procrustes on
    the lights)."""
    try:
        ang, tr, _ = affine.image_procrustes(uv0, uv)
    except ValueError:
        return p0
    R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    return R @ p0 + tr


def measure_images(
    s: Scenario,
    run: dict,
    logs: dict,
    frame: AffineFrame,
    cam: KinematicCamera,
    spec: tangent.TangentSpec,
    params: AnalysisParams,
    phase_code: Callable[[str], int],
    sample_every: int,
    on_progress: Callable[[float, str], None],
) -> list[ImageSample]:
    """Pass 1 (image only): every sample's image, lights, Π, contour, occluders; p followed along
    the tangential motion from p's Step-3 image mapped by Step 8."""
    tq, Q = logs["plant_state"]
    _, PH = logs["phase"]
    _, U = logs["light_uv"]
    _, V = logs["light_valid"]
    n_l = len(s.end_effector.lights)
    k480 = pixel_scale(s.camera.height)
    track_params = tracking.TrackParams(expected_size=(s.camera.width, s.camera.height))
    ph = PH[0].astype(int)
    code_t, code_c, code_m = phase_code("tangential"), phase_code("comparison"), phase_code("measure_tangent")
    q4r = float(run["step8"]["q4_restored"])
    it, ic = sample_indices(ph, code_t, sample_every), sample_indices(ph, code_c, sample_every)
    q5r = float(Q[4, ic[0]]) if len(ic) else float("nan")
    k_meas = int(np.flatnonzero(ph == code_m)[0]) if np.any(ph == code_m) else 1
    uv0 = logged_lights(U, V, k_meas, n_l)
    p0 = np.asarray(run["tangent_fit"]["point_px"], float)
    first_gate, gate = params.first_gate_px * k480, params.track_gate_px * k480
    rod_rgb = s.end_effector.rod_rgba[:3]

    samples, prev_p = [], None
    order = np.concatenate([it, ic]).astype(int)
    for m, k in enumerate(order):
        phase = "tangential" if ph[k] == code_t else "comparison"
        q = Q[:6, k].copy()
        image = cam.render(q)
        uv, valid = retrack_lights(logged_lights(U, V, k, n_l), image, track_params)
        smp = ImageSample(
            int(k),
            float(tq[k]),
            phase,
            q,
            float(np.degrees(q[3] - q4r)),
            float(np.degrees(q[4] - q5r)) if phase == "comparison" else None,
            uv,
            valid,
            image.shape,
        )
        with contextlib.suppress(tangent.ContourError):
            smp.contour = tangent.object_silhouette(image, spec)[1]
        if smp.contour is not None:
            smp.occ_at_contour = measures.occluder_distance(measures.occluder_mask(image, rod_rgb), smp.contour)
            # The row-parallel contour point near the previous one: p's image while p stays on
            # the rim (tangential); in the comparison it is where the rim has slid to.
            if prev_p is None and phase == "tangential" and abs(smp.turntable_deg) < 3.0:
                prev_p = found = measures.nearest_tangent_point(
                    smp.contour,
                    initial_guess(p0, uv0, uv),
                    0.0,
                    spec.half_window_px,
                    spec.conic_half_arc_px,
                    first_gate,
                    spec,
                )
            elif prev_p is not None:
                found = measures.nearest_tangent_point(
                    smp.contour, prev_p, 0.0, spec.half_window_px, spec.conic_half_arc_px, gate, spec
                )
            else:
                found = None
            if found is not None:
                prev_p = smp.tracked_px = found
        samples.append(smp)
        on_progress(0.8 + 0.15 * (m + 1) / max(len(order), 1), f"sample {m + 1}/{len(order)}")
    assign_projections(samples, frame.points)
    return samples


class PiSource(enum.Enum):
    """How a sample's Π(t), o(t) were fitted (Eq. 1), and the rule (explore.json "projection")."""

    ALL = ("all", "least squares over every light with affine coordinates")
    CARRIED = (
        "carried",
        "a light missing: the lights seen, each image less its residual in the sample where every "
        "light was seen whose images of the lights seen now are nearest (RMS px); the whole set's Π "
        "exactly where the residuals have not changed since (core.affine.projection_matrix_carried)",
    )
    SEEN = ("seen", "a light missing and no sample saw every light: least squares over the lights seen")

    def __init__(self, label: str, rule: str):
        self.label = label
        self.rule = rule


def assign_projections(samples: list[ImageSample], points: np.ndarray) -> None:
    """Π(t), o(t) of every sample with >= 4 lights seen (Eq. 1, Step 4), for the whole light set.

    A 4-light Π is exactly determined (8 equations, 8 unknowns): it passes through the four and
    takes up their perspective error whole, which a fifth light's leverage h_jj amplifies by up to
    1 / (1 - h_jj) (`affine.projection_leverages`; 7x for a light at h = 0.86). So one frame that
    loses a light — a flag that flickers where the rod touches it, a light behind the body — would
    move p's predicted image by pixels. Where a light is missing, each seen light's residual is
    carried from the sample that saw every light and whose images of the seen lights are nearest
    (image only: the pose nearest in the image, before or after), which keeps the whole set's
    camera (`affine.projection_matrix_carried`)."""
    A = np.asarray(points, float)
    full = np.all(np.isfinite(A), axis=1)
    refs: list[tuple[ImageSample, np.ndarray]] = []
    for smp in samples:
        seen = np.asarray(smp.valid, bool) & full
        if np.array_equal(seen, full):
            with contextlib.suppress(affine.DegenerateFrameError):
                smp.Pi, smp.o = affine.projection_matrix(A, smp.uv, seen)
                smp.pi_from = PiSource.ALL.label
                refs.append((smp, affine.projection_residuals(A, smp.uv, smp.Pi, smp.o)))
    for smp in samples:
        seen = np.asarray(smp.valid, bool) & full
        if smp.pi_from is not None or seen.sum() < 4:
            continue
        near = [float(np.sqrt(np.mean(np.sum((r.uv[seen] - smp.uv[seen]) ** 2, axis=1)))) for r, _ in refs]
        with contextlib.suppress(affine.DegenerateFrameError):
            if near:
                ref, res = refs[int(np.argmin(near))]
                smp.Pi, smp.o = affine.projection_matrix_carried(A, smp.uv, seen, res)
                smp.pi_from, smp.pi_reference_t_s = PiSource.CARRIED.label, ref.t
            else:
                smp.Pi, smp.o = affine.projection_matrix(A, smp.uv, seen)
                smp.pi_from = PiSource.SEEN.label


def projection_report(samples: list[ImageSample], points: np.ndarray) -> dict:
    """explore.json's "projection": the rules, how many samples each served, and each light's
    leverage in the whole set's Π (the conditioning of leaving it out)."""
    h = affine.projection_leverages(points)
    counts: dict[str, int] = {}
    for smp in samples:
        if smp.pi_from is not None:
            counts[smp.pi_from] = counts.get(smp.pi_from, 0) + 1
    return {
        "rules": {s.label: s.rule for s in PiSource},
        "samples_by_source": counts,
        "leverage": [None if not np.isfinite(v) else float(v) for v in h],
        "leave_one_out_gain": [None if not np.isfinite(v) else float(1.0 / max(1.0 - v, 1e-12)) for v in h],
    }


# ---------------------------------------------------------------------------------------------
# Pass 2: A_p, prediction, comparison with ground truth
# ---------------------------------------------------------------------------------------------


def measure_at(
    smp: ImageSample, at: np.ndarray, spec: tangent.TangentSpec, limits: ExclusionLimits
) -> tuple[measures.ContourAt, Exclusion | None]:
    """The contour measured at `at` in the sample's image, and whether it is clean."""
    ca = measures.contour_at(smp.contour, at, spec, smp.occ_at_contour, smp.shape)
    return ca, exclusion(ca, limits)


def view_angle_deg(params: AnalysisParams, range_deg: float) -> float:
    """|turntable angle| of the outer views for A_p: at most 2/3 of the range."""
    return min(params.view_angle_deg, 2.0 / 3.0 * range_deg)


def choose_views(
    samples: list[ImageSample],
    range_deg: float,
    params: AnalysisParams,
    spec: tangent.TangentSpec,
    limits: ExclusionLimits,
    n_lights: int,
) -> list[ImageSample]:
    """Views for A_p: turntable ≈ 0, -a, +a with p's image tracked and its contour clean. Within
    the tolerance of a target a view where every light is tracked is preferred (Π from 4 lights
    has no redundancy and, under perspective, a larger affine error at p), then the nearest angle."""
    a = view_angle_deg(params, range_deg)
    tang = [r for r in samples if r.phase == "tangential" and r.tracked_px is not None and r.Pi is not None]
    views: list[ImageSample] = []
    for target in (0.0, -a, a):
        cands = [
            r
            for r in tang
            if abs(r.turntable_deg - target) <= params.view_tolerance_deg and not any(r is v for v in views)
        ]
        cands.sort(key=lambda r: (r.lights_valid < n_lights, abs(r.turntable_deg - target), r.t))
        for r in cands:
            if measure_at(r, r.tracked_px, spec, limits)[1] is None:
                views.append(r)
                break
    return views


def triangulate_p(views: list[ImageSample], params: AnalysisParams, range_deg: float) -> tuple[np.ndarray | None, dict]:
    """A_p by least squares from the chosen views (Property 2), and its report."""
    a = view_angle_deg(params, range_deg)
    report = {
        "views": [
            {"turntable_deg": v.turntable_deg, "t": v.t, "uv": v.tracked_px, "lights_valid": v.lights_valid}
            for v in views
        ],
        "rule": f"turntable within {params.view_tolerance_deg:g} deg of 0, -{a:.0f}, +{a:.0f} deg, clean "
        "contour, every light tracked if possible; p's image there: the contour point with a "
        "row-parallel tangent, followed from p's initial image mapped by the Step-8 image rotation",
    }
    if len(views) < 2:
        report["error"] = (
            f"p's image was found in {len(views)} clean view(s) near turntable 0, -{a:.0f}, "
            f"+{a:.0f} deg (a contour point with a row-parallel tangent near p's image after Step 8); "
            "need 2"
        )
        return None, report
    try:
        A_p, res, rms, sv = affine.triangulate_affine(
            [v.Pi for v in views], [v.o for v in views], [v.tracked_px for v in views]
        )
    except affine.DegenerateFrameError as exc:
        report["error"] = str(exc)
        return None, report
    report.update(
        {
            "A_p": A_p,
            "residuals_px": res,
            "triangulation_rms_px": rms,
            "triangulation_max_px": float(np.max(np.linalg.norm(res, axis=1))),
            "stacked_pi_singular_values": sv,
        }
    )
    return A_p, report


def predicted_curvature(truth: TruthAt, half_arc_px: float, limits: ExclusionLimits) -> float:
    """The contour curvature (1/px) predicted over ±half_arc_px, NaN where the true silhouette is
    not smooth over that arc (the conic misses it by more than a measurement may)."""
    kappa, residual = truth.arc_fit_px(half_arc_px)
    return kappa if residual <= limits.residual_px else float("nan")


def evaluate_sample(
    smp: ImageSample, A_p: np.ndarray | None, truth: TruthAt, spec: tangent.TangentSpec, limits: ExclusionLimits
) -> SampleRecord:
    """p's predicted projection Π(t) A_p + o(t), the contour measured there (image only) and at
    p's true projection (evaluation), against the ground truth."""
    rec = SampleRecord(
        smp.phase,
        smp.t,
        smp.turntable_deg,
        smp.comparison_deg,
        smp.lights_valid,
        smp.tracked_px,
        pi_from=smp.pi_from,
        pi_reference_t_s=smp.pi_reference_t_s,
        rim_angle_deg=truth.rim_angle_deg,
        predicted_curvature_per_px=predicted_curvature(truth, spec.conic_half_arc_px, limits),
        predicted_curvature_at_p_per_px=truth.curvature_per_px,
        p_true_px=truth.uv,
    )
    if A_p is None or smp.Pi is None:
        rec.excluded = Exclusion.NO_PREDICTION
        return rec
    if smp.contour is None:
        rec.excluded = Exclusion.NO_SILHOUETTE
        return rec
    pp = affine.project_affine(smp.Pi, smp.o, A_p)
    ca, rec.excluded = measure_at(smp, pp, spec, limits)
    ct = measures.contour_at(smp.contour, truth.uv, spec)
    rec.true_p_silhouette_distance_px, rec.true_p_contour_tangent_deg = ct.distance_px, ct.tangent_deg
    if smp.tracked_px is not None:
        rec.offset_to_tracked_px = float(np.linalg.norm(pp - smp.tracked_px))
    rec.p_pred_px, rec.p_pred_error_px = pp, float(np.linalg.norm(pp - truth.uv))
    rec.silhouette_distance_px, rec.contour_tangent_deg = ca.distance_px, ca.tangent_deg
    # A mesh's contour is not a conic: its prediction and measurement are the arc's mean curvature
    # (`TruthAt.arc_fit_px`); an ellipsoid's are the curvature at p, exact for a conic.
    measured = ca.arc_curvature if truth.contour_px is not None else ca.curvature
    rec.contour_curvature_per_px, rec.conic_residual_px = measured, ca.conic_residual_px
    rec.true_p_contour_curvature_per_px = ct.arc_curvature if truth.contour_px is not None else ct.curvature
    # compared over the arc the measurement used (Step 3 lengthens a nearly straight one)
    rec.predicted_curvature_per_px = predicted_curvature(truth, ca.half_arc_px, limits)
    if rec.excluded is None and not np.isfinite(rec.predicted_curvature_per_px):
        rec.excluded = Exclusion.MESH_NOT_SMOOTH
    rec.polyline_distance_px, rec.occluder_px = ca.polyline_distance_px, ca.occluder_px
    return rec


def range_info(requested_deg: float, q_ref_deg: float, joint: int, samples_deg: ArrayLike) -> dict:
    """The range a joint (0-based) was asked to sweep about q_ref, what the joint limits allowed
    (0.5 deg margin) and what the samples reached."""
    from ..core import puma

    lo_lim, hi_lim = np.degrees(puma.LIMITS_RAD[joint]) + np.array([0.5, -0.5])
    ach_lo = float(np.min(samples_deg)) if len(samples_deg) else float("nan")
    ach_hi = float(np.max(samples_deg)) if len(samples_deg) else float("nan")
    clipped = bool(q_ref_deg - requested_deg < lo_lim or q_ref_deg + requested_deg > hi_lim)
    info = {
        "joint": joint + 1,
        "requested_deg": float(requested_deg),
        "restored_deg": float(q_ref_deg),
        "commanded_lo_deg": float(max(-requested_deg, lo_lim - q_ref_deg)),
        "commanded_hi_deg": float(min(requested_deg, hi_lim - q_ref_deg)),
        "measured_lo_deg": ach_lo,
        "measured_hi_deg": ach_hi,
        "clipped_by_joint_limits": clipped,
        "joint_limits_deg": [float(lo_lim + 0.5), float(hi_lim - 0.5)],
    }
    if clipped:
        info["note"] = (
            f"joint {joint + 1} limits [{lo_lim + 0.5:g}, {hi_lim - 0.5:g}] deg (0.5 deg margin) clip the "
            f"requested +/-{requested_deg:g} deg about {q_ref_deg:.2f} deg"
        )
    return info


def run_header(s: Scenario, run: dict) -> dict:
    """What the run itself reports (re-orientation, Step 8), before any measurement."""
    reached = {ph["name"] for ph in run["phases"]}
    # Re-orientation converged when Step 8 handed over to the tangential phase; the run is
    # complete when the supervisor reached "done" (after the comparison).
    converged = bool(run["converged"]) or "tangential" in reached
    return {
        "converged": converged,
        "completed": run["phase"] == "done",
        "final_phase": run["phase"],
        "reason": run["reason"],
        "phases": run["phases"],
        "resolution": [s.camera.width, s.camera.height],
        "contour_point": run["tangent_fit"],
        "contour_point_mode": s.contour_point.mode,
        "step8": run["step8"],
        "reorientation": {
            k: run[k]
            for k in (
                "tangent_plane_error_deg",
                "rim_angle_deg",
                "control_updates",
                "final_joints_deg",
                "sim_time_s",
                "wall_time_s",
            )
        },
    }


def analyse(
    s: Scenario,
    run: dict,
    logs: dict,
    frame: AffineFrame,
    camera: KinematicCamera,
    range_deg: float,
    comparison_deg: float,
    params: AnalysisParams,
    phase_code: Callable[[str], int],
    sample_every: int = 3,
    on_progress: Callable[[float, str], None] | None = None,
) -> dict:
    """The measurements on a finished run: `run` (run_reorientation's result), `logs` ({name:
    (times, data)} with plant_state, phase, light_uv and light_valid), the run's affine frame, a
    `camera` that renders the scene at joint angles q (`.render(q)`, e.g. sim.kinematic_camera.KinematicCamera)
    and `phase_code(name)`, the supervisor's code of a phase. Returns a dict whose "samples" are
    `SampleRecord`s (no summary: experiments.explore.summarize)."""
    # Drake is needed only here: the pieces above work on plain arrays.
    from ..sim.diagram import tangent_spec
    from ..sim.station import camera_model

    prog = on_progress or (lambda f, n: None)
    out = run_header(s, run)
    if not out["converged"] or "q4_restored" not in (run["step8"] or {}) or frame is None:
        out["summary"] = {"note": f"re-orientation did not converge (phase {run['phase']}): {run['reason']}"}
        return out
    if not out["completed"]:
        out["note"] = f"the run stopped in phase {run['phase']} at {run['sim_time_s']:.1f} s (time budget)"
    spec = tangent_spec(s)
    limits = ExclusionLimits.from_params(params, pixel_scale(s.camera.height), spec)
    n_l = len(s.end_effector.lights)
    samples = measure_images(s, run, logs, frame, camera, spec, params, phase_code, sample_every, prog)
    out["projection"] = projection_report(samples, frame.points)
    views = choose_views(samples, range_deg, params, spec, limits, n_l)
    A_p, out["affine_p"] = triangulate_p(views, params, range_deg)

    cam_model = camera_model(s)
    p0 = np.asarray(run["tangent_fit"]["point_px"], float)
    pt = ground_truth.rim_point_for_pixel(s, cam_model, s.initial_q(), p0)
    out["p_object"] = {
        "part": pt.part,
        "p_O_m": pt.p_O,
        "n_O": pt.n_O,
        "normal_sigma_deg": pt.n_sigma_deg,
        "normal_note": pt.note,
    }
    # The mesh's silhouette is ray-cast where the curvature is compared: the tangential samples.
    h = spec.conic_half_arc_px
    rows = [
        evaluate_sample(r, A_p, truth_at(s, cam_model, r.q, pt, h if r.phase == "tangential" else None), spec, limits)
        for r in samples
    ]
    out["samples"] = rows
    out["evaluation_only_fields"] = evaluation_only_fields()
    out["n_lights"] = n_l
    q4r = float(run["step8"]["q4_restored"])
    comp = [r for r in samples if r.phase == "comparison"]
    q5r = float(comp[0].q[4]) if comp else float("nan")
    out["range"] = range_info(range_deg, np.degrees(q4r), 3, [r.turntable_deg for r in rows if r.phase == "tangential"])
    out["comparison"] = range_info(
        comparison_deg, np.degrees(q5r), 4, [r.comparison_deg for r in rows if r.phase == "comparison"]
    )
    out["exclusion_rules"] = Exclusion.rules(limits)
    return out


__all__ = [
    "Exclusion",
    "ExclusionLimits",
    "SampleRecord",
    "ImageSample",
    "PiSource",
    "assign_projections",
    "projection_report",
    "TruthAt",
    "truth_at",
    "ellipsoid_image_curvature_px",
    "predicted_curvature",
    "analyse",
    "measure_images",
    "choose_views",
    "triangulate_p",
    "evaluate_sample",
    "evaluation_only_fields",
]
