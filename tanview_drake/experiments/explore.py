"""Tangential viewpoint control and what it shows (paper §1–2, Figure 1).

After re-orientation (Steps 1–8) T_p(S) projects to an image row, so rotating joint 4 (the
"turntable") moves the viewpoint on T_p(S) and p stays on the visible rim. `run_explore` runs
Steps 1–8, then the supervisor's `tangential` phase (joint 4: q4r -> q4r - range -> q4r + range
-> q4r) and `comparison` phase (the same on joint 5, which is not normal to T_p(S)), and measures:

* Rim stationarity from ground truth (evaluation only): the angle between the line of sight to p
  and the true tangent plane at p (0 when p is on the rim).
* Rim stationarity from the image alone, through the affine point representation (§3): while
  p stays on the rim its image is the contour point with a row-parallel tangent, followed from
  frame to frame; its affine coordinates A_p come by least squares from a few well-separated
  tangential views (Property 2, uv = Π(t) A_p + o(t), Π(t) from the tracked lights in the run's
  affine frame); at every sample p's projection is then *predicted* as Π(t) A_p + o(t) and its
  signed distance to the silhouette contour (inside negative), the contour tangent angle and the
  contour curvature at the nearest contour point are measured.
* The special viewpoint (Figure 1(b),(c)): the contour curvature at p's projection against the
  turntable angle, compared with the prediction from the object's known geometry (Koenderink:
  apparent curvature = K / κ_n(line of sight), times Z / f in pixels).

The images are not logged during the simulation: each sample's image is re-rendered at the
logged joint angles (`fig4.KinematicCamera`) and its lights are re-tracked by the tracker's own
`blobs.track_frame`, identities carried from the run's tracker log. Pure-numpy helpers (surface
geometry of an ellipsoid, affine triangulation, contour distance) come first; they know nothing of
Drake.
"""
from __future__ import annotations

import dataclasses
import time

import cv2
import numpy as np

from ..core import affine
from ..vision import contour
from ..evaluation import ground_truth
from ..vision import contour_point as tangent
from ..systems.phases import Phase

# ---------------------------------------------------------------------------------------------
# Surface geometry (ground truth for the prediction; pure numpy)
# ---------------------------------------------------------------------------------------------


def ellipsoid_normal(semi_axes, x) -> np.ndarray:
    """Outward unit normal of the centred, axis-aligned ellipsoid sum (x_i / a_i)^2 = 1 at x."""
    g = np.asarray(x, float) / np.square(np.asarray(semi_axes, float))
    return g / np.linalg.norm(g)


def ellipsoid_shape_operator(semi_axes, x):
    """(n, S): outward unit normal and shape operator at the surface point x of the centred,
    axis-aligned ellipsoid F(x) = sum (x_i / a_i)^2 - 1 = 0.

    With g = D x (D = diag(1/a_i^2), half the gradient), n = g / |g| and dn = P D P / |g| dx
    (P = I - n nᵀ): S = P D P / |g| is symmetric, maps the tangent plane to itself and is zero
    along n; its two non-zero eigenvalues are the principal curvatures (> 0: convex), and the
    normal curvature along a unit tangent v is vᵀ S v."""
    a = np.asarray(semi_axes, float)
    x = np.asarray(x, float)
    D = np.diag(1.0 / a ** 2)
    g = D @ x
    gn = float(np.linalg.norm(g))
    n = g / gn
    P = np.eye(3) - np.outer(n, n)
    return n, P @ D @ P / gn


def principal_curvatures(semi_axes, x):
    """(k1, k2, d1, d2): principal curvatures (k1 >= k2) and directions at x."""
    _, S = ellipsoid_shape_operator(semi_axes, x)
    w, V = np.linalg.eigh(S)
    order = np.argsort(-np.abs(w))[:2]          # the third eigenvalue (along n) is 0
    (k1, d1), (k2, d2) = sorted(((w[i], V[:, i]) for i in order), key=lambda e: -e[0])
    return float(k1), float(k2), d1, d2


def gaussian_curvature(semi_axes, x) -> float:
    """K = 1 / (a² b² c² |D x|⁴) for the ellipsoid; equals k1 k2 of the shape operator."""
    a = np.asarray(semi_axes, float)
    g = np.asarray(x, float) / a ** 2
    return float(1.0 / (np.prod(a) ** 2 * np.dot(g, g) ** 2))


def normal_curvature(semi_axes, x, v) -> float:
    """Normal curvature along the tangent direction v (projected onto the tangent plane)."""
    n, S = ellipsoid_shape_operator(semi_axes, x)
    v = np.asarray(v, float)
    v = v - n * n.dot(v)
    v = v / np.linalg.norm(v)
    return float(v @ S @ v)


def apparent_curvature(semi_axes, x, eye) -> float:
    """Curvature (1/m, > 0 convex) of the apparent contour at the rim point x seen from `eye`
    (both in the ellipsoid's centred frame): K / κ_n(v), v the line of sight (Koenderink). It is
    the curvature of the contour's image in a plane through x perpendicular to the line of sight,
    at x's distance; multiply by depth / focal length for pixels (`image_curvature_px`)."""
    return gaussian_curvature(semi_axes, x) / normal_curvature(semi_axes, x, np.asarray(x, float) - np.asarray(eye, float))


def image_curvature_px(kappa_m: float, depth_m: float, focal_px: float) -> float:
    """κ[1/px] = κ[1/m] · Z / f: the image magnification at depth Z is f / Z px per metre."""
    return float(kappa_m) * float(depth_m) / float(focal_px)


# Angle between the line of sight and the tangent plane at p (0 on the rim), as ground truth has it.
rim_angle_deg = ground_truth.sight_angle_deg


def silhouette_discriminant(semi_axes, eye, d) -> np.ndarray:
    """Ray-ellipsoid discriminant along rays eye + t d (d: (..., 3), centred frame): > 0 where
    the ray pierces the ellipsoid, 0 on its silhouette. Used for brute-force checks."""
    a = np.asarray(semi_axes, float)
    e = np.asarray(eye, float) / a
    dd = np.asarray(d, float) / a
    b = dd @ e
    return b * b - np.sum(dd * dd, axis=-1) * (e @ e - 1.0)


# ---------------------------------------------------------------------------------------------
# Affine point representation of p (§3, Property 2)
# ---------------------------------------------------------------------------------------------


def triangulate_affine(Pis, offsets, uvs):
    """Affine coordinates A (3) of a point seen at uvs[k] in views k with uv = Π_k A + o_k.
    Returns (A, residuals (K, 2) px, rms px, singular values of the stacked Π). Needs views
    whose stacked Π has rank 3 (e.g. two views rotated about an axis not along the ray)."""
    H = np.concatenate([np.asarray(P, float) for P in Pis])
    r = np.concatenate([np.asarray(u, float) - np.asarray(o, float) for u, o in zip(uvs, offsets)])
    sv = np.linalg.svd(H, compute_uv=False)
    if len(Pis) < 2 or sv[2] < 1e-6 * sv[0]:
        raise affine.DegenerateFrameError("the views do not determine p's affine coordinates (stacked Π rank < 3)")
    A = np.linalg.lstsq(H, r, rcond=None)[0]
    res = (H @ A - r).reshape(-1, 2)
    return A, res, float(np.sqrt(np.mean(np.sum(res ** 2, axis=1)))), sv


def project_affine(Pi, o, A) -> np.ndarray:
    """Property 1: uv = Π A + o."""
    return np.asarray(Pi, float) @ np.asarray(A, float) + np.asarray(o, float)


# ---------------------------------------------------------------------------------------------
# Contour measurements (image only)
# ---------------------------------------------------------------------------------------------


def signed_contour_distance(c: np.ndarray, point):
    """(d, foot, index): sub-pixel distance from `point` to the closed contour polyline, negative
    inside the silhouette; `foot` is the nearest point on the polyline, `index` the nearest sample."""
    idx, foot = contour.snap_to_contour(c, point)
    d = float(np.linalg.norm(np.asarray(point, float) - foot))
    inside = cv2.pointPolygonTest(np.asarray(c, np.float32).reshape(-1, 1, 2),
                                  (float(point[0]), float(point[1])), False) > 0
    return (-d if inside else d), foot, idx


def conic_point_with_angle(c: np.ndarray, near, angle_deg: float, half_arc: float):
    """The point near `near` where a conic fitted to the contour over ±half_arc around the
    contour sample nearest `near` has tangent angle `angle_deg` (Newton on f = 0 and ∇f ⟂ t).
    Returns (point, converged)."""
    c = np.asarray(c, float)
    idx, foot = contour.snap_to_contour(c, near)
    P = c[tangent.arc_window(c, idx, half_arc)]
    if len(P) < 12:
        return foot, False
    scale = max(half_arc, 1.0)
    A, B, C, D, E, F = tangent.conic_coeffs(P, foot, scale)
    t = np.array([np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))])
    x = np.zeros(2)
    for _ in range(30):
        f = A * x[0] ** 2 + B * x[0] * x[1] + C * x[1] ** 2 + D * x[0] + E * x[1] + F
        fx, fy = 2 * A * x[0] + B * x[1] + D, B * x[0] + 2 * C * x[1] + E
        g = fx * t[0] + fy * t[1]
        J = np.array([[fx, fy], [2 * A * t[0] + B * t[1], B * t[0] + 2 * C * t[1]]])
        try:
            step = np.linalg.solve(J, [f, g])
        except np.linalg.LinAlgError:
            return foot, False
        step = np.clip(step, -0.25, 0.25)
        x = x - step
        if np.max(np.abs(step)) < 1e-10:
            break
    ok = bool(np.all(np.isfinite(x)) and np.linalg.norm(x) <= 1.0)
    return (foot + x * scale if ok else foot), ok


def tangent_angle_points(c: np.ndarray, angle_deg: float, half_window_px: float) -> list:
    """Contour points whose tangent has angle `angle_deg` (mod 180): zero crossings of the
    wrapped chord-angle error along the contour, one point per crossing."""
    c = np.asarray(c, float)
    N = len(c)
    if N < 16:
        return []
    seg = float(np.mean(np.linalg.norm(np.diff(c, axis=0, append=c[:1]), axis=1)))
    k = max(1, min(N // 8, int(round(0.5 * half_window_px / max(seg, 1e-9)))))
    d = np.roll(c, -k, axis=0) - np.roll(c, k, axis=0)
    err = (np.degrees(np.arctan2(d[:, 1], d[:, 0])) - angle_deg + 90.0) % 180.0 - 90.0
    nxt = np.roll(err, -1)
    cross = np.flatnonzero((np.sign(err) != np.sign(nxt)) & (np.abs(err - nxt) < 30.0))
    out = []
    for i in cross:
        w = err[i] / (err[i] - nxt[(i)]) if err[i] != nxt[i] else 0.0
        out.append(c[i] + w * (c[(i + 1) % N] - c[i]))
    return out


def nearest_tangent_point(c: np.ndarray, near, angle_deg: float, half_window_px: float, half_arc: float,
                          gate_px: float):
    """The contour point with tangent angle `angle_deg` nearest `near` (within gate_px), refined
    on a fitted conic; None if there is none."""
    cands = tangent_angle_points(c, angle_deg, half_window_px)
    if not cands:
        return None
    near = np.asarray(near, float)
    cands.sort(key=lambda p: np.linalg.norm(p - near))
    if np.linalg.norm(cands[0] - near) > gate_px:
        return None
    p, ok = conic_point_with_angle(c, cands[0], angle_deg, half_arc)
    if not ok or np.linalg.norm(p - cands[0]) > 0.25 * half_arc:
        p = cands[0]
    return p


def occluder_mask(rgba: np.ndarray, rod_rgb=None, white_level: int = 200) -> np.ndarray:
    """Pixels of things that can hide or dent the object's outline: the lights (white) and the
    reference rod (its colour)."""
    a = np.asarray(rgba)
    occ = np.min(a[:, :, :3], axis=2) >= white_level
    if rod_rgb is not None:
        rod = contour.silhouette_mask(a, rod_rgb, fill_holes=False, open_px=0)
        occ |= rod > 0
    return occ


def occluder_distance(occ: np.ndarray, points=None) -> np.ndarray:
    """Distance (px) of every pixel (or of the given (x, y) points, nearest pixel) to the nearest
    occluder pixel (1e6 where there is none)."""
    if not occ.any():
        dist = np.full(occ.shape, 1e6, np.float32)
    else:
        dist = cv2.distanceTransform((~occ).astype(np.uint8), cv2.DIST_L2, 5)
    if points is None:
        return dist
    ij = np.clip(np.round(np.asarray(points, float)[:, ::-1]).astype(int), 0, np.array(dist.shape) - 1)
    return dist[ij[:, 0], ij[:, 1]]


@dataclasses.dataclass
class ContourAt:
    """What the image says at a point near the contour."""
    distance_px: float
    foot: np.ndarray
    tangent_deg: float
    curvature: float
    conic_residual_px: float
    smooth: bool
    occluder_px: float          # distance from the fitted arc to the nearest light / rod pixel
    border_px: float            # distance from the fitted arc to the image border
    half_arc_px: float = float("nan")
    polyline_distance_px: float = float("nan")


def contour_curvature(c, foot, half_arc_px: float, min_turn_rad: float = 1.2, max_grow: float = 4.0):
    """tangent.fit_conic at `foot`, on an arc long enough to bend: an algebraic conic fitted to a
    nearly straight arc is ill-conditioned (a 120 x 70 px ellipse's flank, ±45 px: 47 % error),
    so while the arc turns by less than `min_turn_rad` (κ · 2 · half_arc) it is lengthened (up
    to `max_grow` times). Returns (ConicFit, half_arc used)."""
    fit = tangent.fit_conic(c, foot, half_arc_px)
    h = half_arc_px
    total = float(np.sum(np.linalg.norm(np.diff(c, axis=0, append=c[:1]), axis=1)))
    for _ in range(3):
        if not np.isfinite(fit.curvature) or fit.curvature * 2 * h >= min_turn_rad:
            break
        h_new = min(max_grow * half_arc_px, 0.5 * min_turn_rad / max(fit.curvature, 1e-9), 0.3 * total)
        if h_new <= 1.05 * h:
            break
        h = h_new
        fit = tangent.fit_conic(c, foot, h)
    return fit, h


def contour_at(c, point, spec: tangent.TangentSpec, occ_at_contour=None, shape=None) -> ContourAt:
    """Signed distance from `point` to the silhouette (negative inside) and the contour's tangent
    angle, curvature and conic residual at the nearest contour point; `occ_at_contour[i]`:
    distance of contour sample i to the nearest occluder pixel (see `occluder_distance`).

    The distance is taken to the conic fitted over ±conic_half_arc_px (`contour_curvature`), not
    to the contour polyline: the renders are not anti-aliased, and where the outline runs along a
    row or a column (p's image is a row-parallel point) the binary staircase has a single step,
    so the polyline there is off by up to half a pixel; the conic is pinned by the whole arc. The
    polyline distance is kept as `polyline_distance_px`."""
    c = np.asarray(c, float)
    d_poly, foot_poly, idx = signed_contour_distance(c, point)
    h = spec.conic_half_arc_px
    d, foot = d_poly, foot_poly
    try:
        fit, h = contour_curvature(c, point, spec.conic_half_arc_px)
        ang, kap, res = fit.angle_deg, fit.curvature, fit.residual_px
        if np.all(np.isfinite(fit.point)) and np.linalg.norm(fit.point - foot_poly) < 2.0 + abs(d_poly):
            N = len(c)
            tdir = c[(idx + 1) % N] - c[(idx - 1) % N]
            n_in = np.array([-tdir[1], tdir[0]]) / max(np.linalg.norm(tdir), 1e-12)   # interior side
            nc = np.array([-fit.tangent[1], fit.tangent[0]])
            nc = nc if nc.dot(n_in) >= 0 else -nc
            foot = fit.point
            d = float(-(np.asarray(point, float) - foot).dot(nc))
    except tangent.ContourError:
        ang, kap, res = float("nan"), float("nan"), float("inf")
    smooth = contour.fit_tangent(c, idx, spec.half_window_px, at=foot_poly).smooth
    win = tangent.arc_window(c, idx, h)
    arc = c[win]
    occ_px = border = float("inf")
    if occ_at_contour is not None and len(arc):
        occ_px = float(np.min(np.asarray(occ_at_contour)[win]))
    if shape is not None and len(arc):
        hh, ww = shape[:2]
        border = float(np.min(np.concatenate([arc[:, 0], arc[:, 1], ww - 1 - arc[:, 0], hh - 1 - arc[:, 1]])))
    return ContourAt(d, foot, ang, kap, res, bool(smooth), occ_px, border, h, d_poly)


# ---------------------------------------------------------------------------------------------
# Ground truth for the chosen point (evaluation only)
# ---------------------------------------------------------------------------------------------


def truth_at(s, cam, q, pt: ground_truth.SurfacePoint) -> dict:
    """Ground truth at joint angles q for the surface point `pt`: rim angle, the true projection,
    and the predicted contour curvature (1/px) K / κ_n(line of sight) · Z / f."""
    T = ground_truth.object_pose(s, q)
    p_W = T[:3, :3] @ pt.p_O + T[:3, 3]
    n_W = T[:3, :3] @ pt.n_O
    eye_W = cam.X_WC.translation()
    eye_O = T[:3, :3].T @ (eye_W - T[:3, 3])
    kappa_m = apparent_curvature(pt.semi_axes, pt.p_O - pt.centre_O, eye_O - pt.centre_O)
    depth = float((cam.X_WC.inverse().multiply(p_W.reshape(3, 1))).ravel()[2])
    return {"rim_angle_deg": rim_angle_deg(p_W, n_W, eye_W), "uv": cam.project(p_W[None])[0],
            "curvature_per_px": image_curvature_px(kappa_m, depth, cam.fx), "curvature_per_m": kappa_m,
            "depth_m": depth}


# ---------------------------------------------------------------------------------------------
# Input check (before any simulation)
# ---------------------------------------------------------------------------------------------


def max_snap_px(s) -> float:
    """How far an --point may be from the silhouette: the smoothness window (15 px at 480 rows)."""
    return float(s.contour_point.half_window_px) * s.camera.height / 480.0


def check_contour_point(s, image=None, camera=None) -> tangent.TangentMeasurement:
    """Measure the contour point in the initial image as Step 3 will, and refuse (ContourError,
    one line) a point the strategy cannot use: no silhouette, a contour that is not smooth there,
    an --point farther than `max_snap_px` from the silhouette, a line point outside the image."""
    from ..sim.diagram import tangent_spec
    if image is None:
        if camera is None:
            from .fig4 import KinematicCamera
            camera = KinematicCamera(s)
        image = camera.render(s.initial_q())
    spec = tangent_spec(s)
    cp = s.contour_point
    if cp.mode in ("image_point", "image_line"):
        x, y = (float(v) for v in cp.point_px)
        if not (0 <= x <= s.camera.width - 1 and 0 <= y <= s.camera.height - 1):
            raise tangent.ContourError(f"point ({x:g}, {y:g}) is outside the {s.camera.width}x{s.camera.height} image")
    if cp.mode == "image_point":
        _, c = tangent.object_silhouette(image, spec)
        d, foot, _ = signed_contour_distance(c, cp.point_px)
        lim = max_snap_px(s)
        if abs(d) > lim:
            raise tangent.ContourError(
                f"point ({cp.point_px[0]:g}, {cp.point_px[1]:g}) is {abs(d):.1f} px from the object's silhouette "
                f"(nearest contour point ({foot[0]:.1f}, {foot[1]:.1f})); give one within {lim:.0f} px")
    # tangent.measure refuses points where the contour is not smooth, on its short window and on
    # the long conic arc that gives the tangent (near a corner such as the neck it is off by degrees).
    m = tangent.measure(image, spec)
    return m


# ---------------------------------------------------------------------------------------------
# The experiment
# ---------------------------------------------------------------------------------------------

TARGETS = {"max_rim_angle_deg": 0.5, "max_abs_silhouette_distance_px": 1.0, "curvature_rel_error": 0.10,
           "comparison_min_max_rim_angle_deg": 5.0}


@dataclasses.dataclass
class ExploreParams:
    view_angle_deg: float = 40.0         # |turntable angle| of the outer views for A_p (capped at 2/3 range)
    view_tolerance_deg: float = 4.0
    first_gate_px: float = 12.0          # p's image after Step 8 vs. the initial one mapped by it (480 rows)
    track_gate_px: float = 6.0           # per sample (480 rows)
    occluder_margin_px: float = 3.0      # a light or the rod this close to the fitted arc: excluded
    border_margin_px: float = 3.0
    max_conic_residual_px: float = 0.3   # at 480 rows


def _phase_code(name: str) -> int:
    """The code a run's `phase` log holds for a phase name ("tangential", ...)."""
    return Phase.from_key(name).code


def _log_hook(s):
    """A diagram hook that also logs the tracker's lights (identities for the re-tracking)."""
    from pydrake.systems.primitives import VectorLogSink

    def hook(builder, d):
        for name in ("light_uv", "light_valid"):
            port = d.tracker.GetOutputPort(name)
            sink = builder.AddSystem(VectorLogSink(port.size(), 1.0 / s.camera.fps))
            sink.set_name(f"log_{name}")
            builder.Connect(port, sink.get_input_port())
            d.logs[name] = sink
    return hook


def _range_info(requested_deg, q_ref, joint, samples_deg):
    from ..core import puma
    lo_lim, hi_lim = np.degrees(puma.LIMITS_RAD[joint]) + np.array([0.5, -0.5])
    ach_lo = float(np.min(samples_deg)) if len(samples_deg) else float("nan")
    ach_hi = float(np.max(samples_deg)) if len(samples_deg) else float("nan")
    clipped = bool(q_ref - requested_deg < lo_lim or q_ref + requested_deg > hi_lim)
    info = {"joint": joint + 1, "requested_deg": float(requested_deg), "restored_deg": float(q_ref),
            "commanded_lo_deg": float(max(-requested_deg, lo_lim - q_ref)),
            "commanded_hi_deg": float(min(requested_deg, hi_lim - q_ref)),
            "measured_lo_deg": ach_lo, "measured_hi_deg": ach_hi, "clipped_by_joint_limits": clipped,
            "joint_limits_deg": [float(lo_lim + 0.5), float(hi_lim - 0.5)]}
    if clipped:
        info["note"] = (f"joint {joint + 1} limits [{lo_lim + 0.5:g}, {hi_lim - 0.5:g}] deg (0.5 deg margin) clip the "
                        f"requested +/-{requested_deg:g} deg about {q_ref:.2f} deg")
    return info


def run_explore(s, range_deg: float = 60.0, comparison_deg: float = 10.0, sample_every: int = 3,
                on_progress=None, meshcat=None, camera=None, params: ExploreParams | None = None,
                replay: bool = True) -> dict:
    """Re-orientation, then the tangential motion and the comparison, then the measurements.
    `on_progress(fraction, note)`; `camera` a fig4.KinematicCamera to reuse. Returns a dict
    (JSON-ready apart from keys starting with "_")."""
    from ..core import motion
    from ..evaluation.reorientation import evaluate_run
    from ..sim.diagram import TANGENTIAL_SPEED, run_reorientation

    p = params or ExploreParams()
    wall0 = time.perf_counter()
    prog = on_progress or (lambda f, n: None)
    # Steps 1-8 take about 28 s of simulated time; each sweep q -> q-r -> q+r -> q is 4 r of travel
    # in quintic blends whose peak speed is the tangential speed.
    expected_sim = 28.5 + motion.blend_time(4 * np.deg2rad(range_deg + comparison_deg), TANGENTIAL_SPEED)
    hooks = [_log_hook(s)]
    recorder = None
    if meshcat is not None or replay:
        from ..viz import meshcat as visualization
        recorder = visualization.Recorder(meshcat, record=replay, scenario=s)
        hooks.append(recorder.hook)

    def hook(builder, d):
        for h in hooks:
            h(builder, d)

    run = run_reorientation(
        s, meshcat=None, tangential_range_deg=range_deg, comparison_range_deg=comparison_deg, comparison_joint=4,
        keep_images=False, diagram_hook=hook,
        on_progress=lambda t, ph: prog(min(0.8, 0.8 * t / expected_sim), f"t={t:.0f}s {ph}"),
        before_run=None if recorder is None else recorder.start,
        realtime_rate=1.0 if meshcat is not None else None)
    evaluate_run(s, run)
    replay_html = None
    if recorder is not None:
        recorder.finish()
        if replay:
            replay_html = recorder.static_html()
    frame = None
    if run["converged"]:
        d = run["_diagram"]
        frame = d.estimator.GetOutputPort("affine_frame").Eval(d.estimator.GetMyContextFromRoot(run["_context"])).frame
    out = analyse(s, run, run["_logs"], frame, range_deg, comparison_deg, sample_every, prog, camera, p)
    out["_run"] = run
    out["_replay_html"] = replay_html
    out["wall_time_s"] = float(time.perf_counter() - wall0)
    prog(1.0, "done")
    return out


def analyse(s, run: dict, logs: dict, frame, range_deg: float, comparison_deg: float, sample_every: int = 3,
            on_progress=None, camera=None, params: ExploreParams | None = None) -> dict:
    """The measurements of `run_explore` on a finished run: `run` (run_reorientation's result),
    `logs` ({name: (times, data)} with light_uv and light_valid) and the run's affine frame."""
    from ..vision import blobs
    from .fig4 import KinematicCamera
    from ..sim.diagram import tangent_spec
    from ..sim.station import camera_model
    p = params or ExploreParams()
    prog = on_progress or (lambda f, n: None)
    k480 = s.camera.height / 480.0
    spec = tangent_spec(s)
    # Re-orientation converged when Step 8 handed over to the tangential phase; the run is
    # complete when the supervisor reached "done" (after the comparison).
    reached = {ph["name"] for ph in run["phases"]}
    converged = bool(run["converged"]) or "tangential" in reached
    out = {"converged": converged, "completed": run["phase"] == "done", "final_phase": run["phase"],
           "reason": run["reason"], "phases": run["phases"],
           "resolution": [s.camera.width, s.camera.height], "contour_point": run["tangent_fit"],
           "contour_point_mode": s.contour_point.mode, "step8": run["step8"],
           "reorientation": {k: run[k] for k in ("tangent_plane_error_deg", "rim_angle_deg", "control_updates",
                                                  "final_joints_deg", "sim_time_s", "wall_time_s")}}
    if not converged or "q4_restored" not in (run["step8"] or {}) or frame is None:
        out["summary"] = {"note": f"re-orientation did not converge (phase {run['phase']}): {run['reason']}"}
        return out
    if not out["completed"]:
        out["note"] = f"the run stopped in phase {run['phase']} at {run['sim_time_s']:.1f} s (time budget)"

    tq, Q = logs["plant_state"]
    _, PH = logs["phase"]
    _, U = logs["light_uv"]
    _, V = logs["light_valid"]
    n_l = len(s.end_effector.lights)
    cam_model = camera_model(s)
    cam = camera or KinematicCamera(s)
    track_params = blobs.TrackParams(expected_size=(s.camera.width, s.camera.height))
    ph = PH[0].astype(int)
    code_t, code_c = _phase_code("tangential"), _phase_code("comparison")
    q4r = float(run["step8"]["q4_restored"])

    def sample_indices(code):
        idx = np.flatnonzero(ph == code)
        return idx[::max(1, int(sample_every))] if len(idx) else idx
    it, ic = sample_indices(code_t), sample_indices(code_c)
    q5r = float(Q[4, ic[0]]) if len(ic) else float("nan")

    # The logged lights at index k come from the image of the pose logged at k - 1 (the sink
    # publishes before the tracker's update at the same tick), so the lights of the pose at k
    # are at k + 1; the re-tracking below gates on them and measures the re-rendered image itself.
    def lights_at(k, image):
        j = min(k + 1, U.shape[1] - 1)
        prev = U[:, j].reshape(n_l, 2).copy()
        prev[V[:, j] < 0.5] = np.nan
        r = blobs.track_frame(prev, image, n_l, track_params, prev)
        uv = r.uv.copy()
        uv[~r.valid] = np.nan
        return uv, r.valid

    # Initial lights and p's initial image (Step 3 at t0) -> p's image after Step 8 (similarity).
    k_meas = int(np.flatnonzero(ph == _phase_code("measure_tangent"))[0]) if np.any(ph == _phase_code("measure_tangent")) else 1
    uv0 = U[:, min(k_meas + 1, U.shape[1] - 1)].reshape(n_l, 2).copy()
    uv0[V[:, min(k_meas + 1, U.shape[1] - 1)] < 0.5] = np.nan
    p0 = np.asarray(run["tangent_fit"]["point_px"], float)

    # Pass 1: every sample's image, lights, Π, contour; p followed along the tangential motion.
    samples = []
    total = len(it) + len(ic)
    prev_p = None
    first_gate, gate = p.first_gate_px * k480, p.track_gate_px * k480
    for m, k in enumerate(np.concatenate([it, ic]).astype(int)):
        phase = "tangential" if ph[k] == code_t else "comparison"
        q = Q[:6, k].copy()
        image = cam.render(q)
        uv, valid = lights_at(k, image)
        rec = {"k": int(k), "t": float(tq[k]), "phase": phase, "q": q,
               "turntable_deg": float(np.degrees(q[3] - q4r)),
               "comparison_deg": float(np.degrees(q[4] - q5r)) if phase == "comparison" else None,
               "lights_valid": int(valid.sum()), "Pi": None, "o": None, "contour": None, "uv": uv, "valid": valid}
        try:
            rec["Pi"], rec["o"] = affine.projection_matrix(frame.points, uv, valid)
        except affine.DegenerateFrameError:
            pass
        try:
            _, c = tangent.object_silhouette(image, spec)
            rec["contour"] = c
        except tangent.ContourError:
            c = None
        rec["occ_c"] = None if c is None else occluder_distance(occluder_mask(image, s.end_effector.rod_rgba[:3]), c)
        rec["shape"] = image.shape
        rec["tracked_px"] = None
        if c is not None:
            # The row-parallel contour point near the previous one: p's image while p stays on
            # the rim (tangential); in the comparison it is where the rim has slid to.
            if prev_p is None and phase == "tangential" and abs(rec["turntable_deg"]) < 3.0:
                try:
                    ang, tr, _ = affine.image_procrustes(uv0, uv)
                    R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
                    guess = R @ p0 + tr
                except ValueError:
                    guess = p0
                rec["p_guess_px"] = guess
                found = nearest_tangent_point(c, guess, 0.0, spec.half_window_px, spec.conic_half_arc_px, first_gate)
            elif prev_p is not None:
                found = nearest_tangent_point(c, prev_p, 0.0, spec.half_window_px, spec.conic_half_arc_px, gate)
            else:
                found = None
            if found is not None:
                prev_p = found
                rec["tracked_px"] = found
        samples.append(rec)
        prog(0.8 + 0.15 * (m + 1) / max(total, 1), f"sample {m + 1}/{total}")

    # Cheap per-sample image measures at the tracked point (for choosing the views).
    def clean(rec, at):
        ca = contour_at(rec["contour"], at, spec, rec["occ_c"], rec["shape"])
        return ca, exclusion(ca, rec)

    def exclusion(ca, rec):
        if rec["contour"] is None:
            return "no silhouette"
        if ca.occluder_px < p.occluder_margin_px * max(k480, 0.5):
            return "light or rod near the contour arc"
        if ca.border_px < p.border_margin_px:
            return "contour arc at the image border"
        if not np.isfinite(ca.curvature) or ca.conic_residual_px > p.max_conic_residual_px * max(k480, 0.5):
            return "conic fit residual too large"
        if not ca.smooth:
            return "contour not smooth there"
        return None

    # Views for A_p: turntable ≈ -a, 0, +a (a = min(40, 2/3 range)), tracked p unoccluded.
    a = min(p.view_angle_deg, 2.0 / 3.0 * range_deg)
    views = []
    tang = [r for r in samples if r["phase"] == "tangential"]
    for target in (0.0, -a, a):
        # Within the tolerance of the target: a view where every light is tracked is preferred (Π
        # from 4 lights has no redundancy and, under perspective, a larger affine error at p),
        # then the nearest angle.
        cands = []
        for r in tang:
            if r["tracked_px"] is None or r["Pi"] is None:
                continue
            th = r["turntable_deg"]
            dth = abs(th - target)
            if dth <= p.view_tolerance_deg:
                cands.append((r["lights_valid"] < n_l, dth, r["t"], id(r), r))
        for *_, r in sorted(cands, key=lambda e: e[:3]):
            if any(r is v for v in views):
                continue
            if clean(r, r["tracked_px"])[1] is None:
                views.append(r)
                break
    affine_p = {"views": [{"turntable_deg": v["turntable_deg"], "t": v["t"], "uv": v["tracked_px"],
                           "lights_valid": v["lights_valid"]} for v in views],
                "rule": f"turntable within {p.view_tolerance_deg:g} deg of 0, -{a:.0f}, +{a:.0f} deg, clean contour, "
                        "every light tracked if possible; p's image there: the contour point with a row-parallel tangent, followed "
                        "from p's initial image mapped by the Step-8 image rotation"}
    A_p = None
    if len(views) >= 2:
        try:
            A_p, res, rms, sv = triangulate_affine([v["Pi"] for v in views], [v["o"] for v in views],
                                                   [v["tracked_px"] for v in views])
            affine_p.update({"A_p": A_p, "residuals_px": res, "triangulation_rms_px": rms,
                             "triangulation_max_px": float(np.max(np.linalg.norm(res, axis=1))),
                             "stacked_pi_singular_values": sv})
        except affine.DegenerateFrameError as exc:
            affine_p["error"] = str(exc)
    else:
        affine_p["error"] = (f"p's image was found in {len(views)} clean view(s) near turntable 0, -{a:.0f}, +{a:.0f} deg "
                             "(a contour point with a row-parallel tangent near p's image after Step 8); need 2")
    out["affine_p"] = affine_p

    # Pass 2: predicted projection, distance, tangent, curvature; ground truth.
    pt = ground_truth.rim_point_for_pixel(s, cam_model, s.initial_q(), p0)
    out["p_object"] = {"part": pt.part, "p_O_m": pt.p_O, "n_O": pt.n_O}
    rows = []
    for r in samples:
        tr = truth_at(s, cam_model, r["q"], pt)
        row = {"phase": r["phase"], "t": r["t"], "turntable_deg": r["turntable_deg"],
               "comparison_deg": r["comparison_deg"], "rim_angle_deg": tr["rim_angle_deg"],
               "predicted_curvature_per_px": tr["curvature_per_px"], "lights_valid": r["lights_valid"],
               "p_true_px": tr["uv"], "tracked_px": r["tracked_px"],
               "silhouette_distance_px": None, "contour_tangent_deg": None, "contour_curvature_per_px": None,
               "conic_residual_px": None, "p_pred_px": None, "p_pred_error_px": None, "excluded": None}
        if A_p is None or r["Pi"] is None:
            row["excluded"] = "no affine prediction of p (fewer than 4 lights or no A_p)"
        elif r["contour"] is None:
            row["excluded"] = "no silhouette"
        else:
            pp = project_affine(r["Pi"], r["o"], A_p)
            ca, why = clean(r, pp)
            ct = contour_at(r["contour"], tr["uv"], spec)
            row["true_p_silhouette_distance_px"] = ct.distance_px      # evaluation: the true projection
            row["true_p_contour_tangent_deg"] = ct.tangent_deg
            if r["tracked_px"] is not None:
                row["offset_to_tracked_px"] = float(np.linalg.norm(pp - r["tracked_px"]))
            row.update({"p_pred_px": pp, "p_pred_error_px": float(np.linalg.norm(pp - tr["uv"])),
                        "silhouette_distance_px": ca.distance_px, "contour_tangent_deg": ca.tangent_deg,
                        "contour_curvature_per_px": ca.curvature, "conic_residual_px": ca.conic_residual_px,
                        "polyline_distance_px": ca.polyline_distance_px,
                        "occluder_px": ca.occluder_px, "excluded": why})
        rows.append(row)
    out["samples"] = rows
    out["evaluation_only_fields"] = ["rim_angle_deg", "predicted_curvature_per_px", "p_true_px", "p_pred_error_px",
                                     "true_p_silhouette_distance_px", "true_p_contour_tangent_deg"]
    out["n_lights"] = n_l
    out["range"] = _range_info(range_deg, np.degrees(q4r), 3, [r["turntable_deg"] for r in rows if r["phase"] == "tangential"])
    out["comparison"] = _range_info(comparison_deg, np.degrees(q5r) if np.isfinite(q5r) else float("nan"), 4,
                                    [r["comparison_deg"] for r in rows if r["phase"] == "comparison"])
    out["summary"] = summarize(out, range_deg)
    out["exclusion_rules"] = {
        "light or rod near the contour arc": f"a light or rod pixel within {p.occluder_margin_px * max(k480, 0.5):.1f} px "
                                             f"of the contour arc (+/-{spec.conic_half_arc_px:.0f} px) used for the fit",
        "contour arc at the image border": f"the arc within {p.border_margin_px:g} px of the image border",
        "conic fit residual too large": f"RMS residual of the conic fit > {p.max_conic_residual_px * max(k480, 0.5):.2f} px",
        "contour not smooth there": "contour.fit_tangent reports a corner / bad local fit",
        "no affine prediction of p (fewer than 4 lights or no A_p)": "Π(t) undefined or A_p not triangulated"}
    return out


def _peak_angle(theta_deg, kappa):
    """Turntable angle of the largest curvature: the sample maximum, and the maximum of the
    model 1/κ = A + B cos 2θ + C sin 2θ (exact for rotation about the normal of a rim point of a
    quadric, where κ_n(θ) = κ1 cos²(θ-θ1) + κ2 sin²(θ-θ1)) fitted to the samples and evaluated
    over their range."""
    th = np.asarray(theta_deg, float)
    k = np.asarray(kappa, float)
    ok = np.isfinite(th) & np.isfinite(k) & (k > 0)
    if ok.sum() < 5:
        return {"sample_max_deg": None, "model_max_deg": None}
    th, k = th[ok], k[ok]
    r = np.radians(2 * th)
    M = np.column_stack([np.ones_like(r), np.cos(r), np.sin(r)])
    coef = np.linalg.lstsq(M, 1.0 / k, rcond=None)[0]
    grid = np.linspace(th.min(), th.max(), 2001)
    g = np.radians(2 * grid)
    inv = coef[0] + coef[1] * np.cos(g) + coef[2] * np.sin(g)
    j = int(np.argmin(inv))
    at_end = j in (0, len(grid) - 1)
    # Over a whole period (180 deg): where the special viewpoint lies, inside the range or not.
    phi = np.degrees(np.arctan2(coef[2], coef[1]))
    full = ((phi + 180.0) / 2.0 + 90.0) % 180.0 - 90.0
    amp = np.hypot(coef[1], coef[2])
    return {"sample_max_deg": float(th[int(np.argmax(k))]), "model_max_deg": float(grid[j]),
            "model_max_at_range_end": bool(at_end), "model_curvature_max_per_px": float(1.0 / inv[j]),
            "model_curvature_min_per_px": float(1.0 / np.max(inv)),
            "model_peak_over_full_turn_deg": float(full),
            "model_peak_curvature_per_px": float(1.0 / (coef[0] - amp)) if coef[0] > amp else None}


def _nanmax_abs(v):
    v = np.array([np.nan if x is None else x for x in v], float)
    return float(np.nanmax(np.abs(v))) if np.isfinite(v).any() else None


def summarize(out: dict, range_deg: float) -> dict:
    rows = out["samples"]
    tang = [r for r in rows if r["phase"] == "tangential"]
    comp = [r for r in rows if r["phase"] == "comparison"]
    used = [r for r in tang if r["excluded"] is None]
    measured_all = [r for r in tang if r["silhouette_distance_px"] is not None]
    excluded = {}
    for r in tang:
        if r["excluded"]:
            excluded[r["excluded"]] = excluded.get(r["excluded"], 0) + 1
    rel = np.array([(r["contour_curvature_per_px"] - r["predicted_curvature_per_px"]) / r["predicted_curvature_per_px"]
                    for r in used], float)

    def norm_at0(key, rs):
        th = np.array([r["turntable_deg"] for r in rs])
        v = np.array([r[key] for r in rs], float)
        if not len(th):
            return v, float("nan")
        near = np.abs(th) <= max(2.0, np.min(np.abs(th)) + 1e-9)
        return v, float(np.median(v[near]))
    km, km0 = norm_at0("contour_curvature_per_px", used)
    kp, kp0 = norm_at0("predicted_curvature_per_px", used)
    rel_norm = (km / km0) / (kp / kp0) - 1.0 if len(used) else np.array([])
    peak_m = _peak_angle([r["turntable_deg"] for r in used], [r["contour_curvature_per_px"] for r in used])
    peak_p = _peak_angle([r["turntable_deg"] for r in tang], [r["predicted_curvature_per_px"] for r in tang])
    summ = {
        "max_rim_angle_deg": max((r["rim_angle_deg"] for r in tang), default=None),
        "max_abs_silhouette_distance_px": _nanmax_abs([r["silhouette_distance_px"] for r in measured_all]),
        "max_abs_silhouette_distance_px_unoccluded": _nanmax_abs([r["silhouette_distance_px"] for r in used]),
        "max_abs_contour_tangent_deg": _nanmax_abs([r["contour_tangent_deg"] for r in measured_all]),
        "max_abs_contour_tangent_deg_unoccluded": _nanmax_abs([r["contour_tangent_deg"] for r in used]),
        "max_p_prediction_error_px": _nanmax_abs([r["p_pred_error_px"] for r in measured_all]),
        "max_offset_to_row_point_px": _nanmax_abs([r.get("offset_to_tracked_px") for r in measured_all]),
        "max_true_p_silhouette_distance_px": _nanmax_abs([r.get("true_p_silhouette_distance_px") for r in measured_all]),
        "triangulation_rms_px": out.get("affine_p", {}).get("triangulation_rms_px"),
        "curvature_error": {
            "definition": "relative error (measured - predicted) / predicted of the contour curvature at p's "
                          "predicted projection, over the tangential samples not excluded (see exclusion_rules)",
            "median_abs_rel": float(np.median(np.abs(rel))) if len(rel) else None,
            "max_abs_rel": float(np.max(np.abs(rel))) if len(rel) else None,
            "median_rel": float(np.median(rel)) if len(rel) else None,
            "normalised_at_turntable_0": {
                "definition": "(measured / measured at 0) / (predicted / predicted at 0) - 1: free of the image scale",
                "median_abs_rel": float(np.median(np.abs(rel_norm))) if len(rel_norm) else None,
                "max_abs_rel": float(np.max(np.abs(rel_norm))) if len(rel_norm) else None},
            "samples_used": len(used), "samples_excluded": int(len(tang) - len(used)), "excluded_by_reason": excluded},
        "curvature_peak_turntable_deg": {"measured": peak_m, "predicted": peak_p},
        "curvature_variation": {
            "measured_min_per_px": float(np.min(km)) if len(km) else None,
            "measured_max_per_px": float(np.max(km)) if len(km) else None,
            "predicted_min_per_px": min((r["predicted_curvature_per_px"] for r in tang), default=None),
            "predicted_max_per_px": max((r["predicted_curvature_per_px"] for r in tang), default=None)},
        "comparison_max_rim_angle_deg": max((r["rim_angle_deg"] for r in comp), default=None),
        "comparison_max_abs_silhouette_distance_px": _nanmax_abs([r["silhouette_distance_px"] for r in comp]),
        "comparison_max_offset_to_row_point_px": _nanmax_abs([r.get("offset_to_tracked_px") for r in comp]),
        "comparison_max_true_p_silhouette_distance_px": _nanmax_abs([r.get("true_p_silhouette_distance_px") for r in comp]),
        "notes": {
            "silhouette_distance": "second order in the rim angle: a surface point a small angle α off the rim "
                                   "projects inside the silhouette by about α²/(2 κ_n) (≈ 0.7 px at 10° for this head "
                                   "at 640x480), so it is small in the comparison too",
            "offset_to_row_point": "image only, first order: distance from p's predicted projection to the contour "
                                   "point with a row-parallel tangent followed from frame to frame (where the rim "
                                   "grazes the T_p(S) direction); ~0 while p stays on the rim",
            "true_p_*": "evaluation only: the same measures at the true projection of p"},
        "samples": {"tangential": len(tang), "comparison": len(comp)},
        "range_clipped": out["range"]["clipped_by_joint_limits"],
        "targets": TARGETS,
    }
    return summ


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------


def _col(rows, key):
    return np.array([np.nan if r.get(key) is None else r[key] for r in rows], float)


def figure_stationarity(res: dict):
    """explore.png: rim stationarity (ground truth and image) against the turntable angle, the
    same against the comparison joint, and both against time with the phases shaded."""
    from matplotlib.figure import Figure
    from ..viz import plots
    rows = res["samples"]
    tang = [r for r in rows if r["phase"] == "tangential"]
    comp = [r for r in rows if r["phase"] == "comparison"]
    with plots.style():
        fig = Figure(figsize=(12.0, 10.5))
        gs = fig.add_gridspec(3, 2, hspace=0.42, wspace=0.42)
        for j, (rs, xkey, xlabel, what) in enumerate(((tang, "turntable_deg", "turntable (joint 4) angle from q4r (deg)",
                                                       "tangential motion"),
                                                      (comp, "comparison_deg", "joint 5 angle from its restored value (deg)",
                                                       "comparison: joint 5 (not normal to T_p(S))"))):
            x = _col(rs, xkey)
            ax = fig.add_subplot(gs[0, j])
            ax.plot(x, _col(rs, "rim_angle_deg"), ".", ms=3, color=(0.84, 0.15, 0.16))
            ax.set_xlabel(xlabel)
            ax.set_ylabel("rim angle (deg, ground truth)")
            ax.set_title(f"{what}: line of sight vs true T_p(S)")
            if j == 0:
                ax.axhline(TARGETS["max_rim_angle_deg"], color="k", ls=":", lw=0.8, label="target 0.5 deg")
                ax.legend(loc="upper center")
            ax2 = fig.add_subplot(gs[1, j])
            d = _col(rs, "silhouette_distance_px")
            exc = np.array([r["excluded"] is not None for r in rs], bool)
            ax2.plot(x[~exc], d[~exc], ".", ms=3, color=(0.05, 0.20, 0.55), label="distance to silhouette")
            ax2.plot(x[exc], d[exc], ".", ms=3, color=(0.6, 0.6, 0.6), label="(excluded: occluded / bad fit)")
            ax2.plot(x, _col(rs, "true_p_silhouette_distance_px"), ".", ms=1.5, color=(0.55, 0.75, 0.55),
                     label="evaluation: p's true projection to the silhouette")
            lost = np.array([r["lights_valid"] < res["n_lights"] for r in rs], bool) if "n_lights" in res else None
            if lost is not None and lost.any():
                ax2.plot(x[lost], np.full(lost.sum(), ax2.get_ylim()[0]), "|", ms=6, color=(0.3, 0.3, 0.3),
                         label="a light hidden: Π(t) from 4 lights")
            ax2.set_xlabel(xlabel)
            ax2.set_ylabel("p's predicted projection (px)")
            ax2.set_title("from the image: Π(t) A_p + o(t) to the silhouette (inside < 0)")
            tw = ax2.twinx()
            tw.plot(x, _col(rs, "contour_tangent_deg"), "-", lw=0.8, color=(0.80, 0.05, 0.55), alpha=0.7)
            tw.set_ylabel("contour tangent angle at it (deg)", color=(0.80, 0.05, 0.55))
            tw.grid(False)
            tw.spines["right"].set_visible(True)
            if j == 0:
                for v in res.get("affine_p", {}).get("views", []):
                    ax2.axvline(v["turntable_deg"], color="k", lw=0.6, ls="--")
                ax2.plot([], [], "k--", lw=0.6, label="views used for A_p")
            ax2.legend(loc="lower left", fontsize=7)
        ax3 = fig.add_subplot(gs[2, :])
        t = _col(rows, "t")
        ax3.plot(t, _col(rows, "rim_angle_deg"), ".", ms=2.5, color=(0.84, 0.15, 0.16), label="rim angle (deg)")
        ax3.plot(t, np.abs(_col(rows, "silhouette_distance_px")), ".", ms=2.5, color=(0.05, 0.20, 0.55),
                 label="|distance to silhouette| (px)")
        ax3.set_yscale("symlog", linthresh=0.1)
        ax3.set_xlabel("time (s)")
        ax3.set_title("both measures over the run (phases shaded)")
        ax3.legend(loc="upper left")
        plots.shade_phases(ax3, [ph for ph in res["phases"] if ph["name"] in ("tangential", "comparison", "done")],
                           legend=True, legend_loc="upper right")
        if len(t):
            ax3.set_xlim(np.nanmin(t) - 1, np.nanmax(t) + 1)
        s = res["summary"]
        fmt = lambda v, d: "n/a" if v is None else f"{v:.{d}f}"  # noqa: E731
        fig.suptitle("Tangential viewpoint control: rim stationarity of p "
                     f"(max rim angle {fmt(s.get('max_rim_angle_deg'), 3)} deg over the turntable motion, "
                     f"{fmt(s.get('comparison_max_rim_angle_deg'), 2)} deg for joint 5)", fontsize=10.5)
    return fig


def figure_curvature(res: dict):
    """curvature.png: measured and predicted contour curvature at p against the turntable angle,
    in 1/px and normalised by the values at turntable 0."""
    from matplotlib.figure import Figure
    from ..viz import plots
    tang = [r for r in res["samples"] if r["phase"] == "tangential"]
    used = [r for r in tang if r["excluded"] is None]
    exc = [r for r in tang if r["excluded"] is not None and r["contour_curvature_per_px"] is not None]
    s = res["summary"]
    with plots.style():
        fig = Figure(figsize=(12.0, 4.8))
        ax, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
        x_all = _col(tang, "turntable_deg")
        o = np.argsort(x_all, kind="stable")
        ax.plot(x_all[o], _col(tang, "predicted_curvature_per_px")[o], "-", color="k", lw=1.2,
                label="predicted: K / κ_n(line of sight) · Z / f")
        ax.plot(_col(used, "turntable_deg"), _col(used, "contour_curvature_per_px"), ".", ms=3.5,
                color=(0.84, 0.15, 0.16), label="measured (conic fit at p's predicted projection)")
        if exc:
            ax.plot(_col(exc, "turntable_deg"), _col(exc, "contour_curvature_per_px"), "x", ms=3,
                    color=(0.6, 0.6, 0.6), label="excluded samples")
        pk = s["curvature_peak_turntable_deg"]
        for key, col, lab in (("measured", (0.84, 0.15, 0.16), "measured"), ("predicted", "k", "predicted")):
            v = (pk.get(key) or {}).get("model_max_deg")
            if v is not None:
                ax.axvline(v, color=col, ls="--", lw=0.8, label=f"largest curvature ({lab}): {v:+.1f} deg")
        ax.set_xlabel("turntable (joint 4) angle from q4r (deg)")
        ax.set_ylabel("contour curvature at p (1/px)")
        ce = s["curvature_error"]
        med = ce["median_abs_rel"]
        ax.set_title("occluding-contour curvature at p" +
                     (f" (median |error| {100 * med:.1f} %, {ce['samples_used']} samples)" if med is not None else ""))
        ax.legend(loc="best", fontsize=7)
        if used:
            th = _col(used, "turntable_deg")
            km, kp = _col(used, "contour_curvature_per_px"), _col(used, "predicted_curvature_per_px")
            near = np.abs(th) <= max(2.0, np.min(np.abs(th)) + 1e-9)
            km0, kp0 = np.median(km[near]), np.median(kp[near])
            kpa = _col(tang, "predicted_curvature_per_px")
            ax2.plot(x_all[o], (kpa / kp0)[o], "-", color="k", lw=1.2, label="predicted / predicted(0)")
            ax2.plot(th, km / km0, ".", ms=3.5, color=(0.84, 0.15, 0.16), label="measured / measured(0)")
        ax2.set_xlabel("turntable (joint 4) angle from q4r (deg)")
        ax2.set_ylabel("curvature / curvature at turntable 0")
        ax2.set_title("normalised (weak perspective: free of the image scale)")
        ax2.legend(loc="best", fontsize=7)
        fig.suptitle("The special viewpoint (Figure 1(b),(c)): contour curvature at p along the tangential motion",
                     fontsize=10.5)
        fig.tight_layout()
    return fig


def public_result(res: dict) -> dict:
    """The JSON part: per-sample rows and the summary (numpy arrays become lists)."""
    keep = {k: v for k, v in res.items() if not k.startswith("_")}
    return keep


def write_outputs(res: dict, out_dir) -> dict:
    from . import outputs
    out = outputs.prepare_dir(out_dir)
    data = public_result(res)
    files = {}
    if res.get("samples"):
        outputs.save_figure(out / "explore.png", figure_stationarity(res))
        outputs.save_figure(out / "curvature.png", figure_curvature(res))
        files = {"stationarity": "explore.png", "curvature": "curvature.png"}
    if res.get("_replay_html"):
        outputs.write_bytes(out / "replay.html", res["_replay_html"].encode())
        files["replay"] = "replay.html"
    data["figures"] = files
    outputs.write_json(out / "explore.json", data)
    return data


__all__ = ["run_explore", "write_outputs", "check_contour_point", "apparent_curvature", "gaussian_curvature",
           "normal_curvature", "ellipsoid_shape_operator", "image_curvature_px", "rim_angle_deg",
           "triangulate_affine", "project_affine", "signed_contour_distance", "nearest_tangent_point"]
