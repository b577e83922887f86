"""RenderEngineVtk's FXAA pass as a function of the image before it, and the light centres it
leaves (Step 1 under VTK, issue 10).

Drake's VTK engine always anti-aliases colour with VTK's FXAA filter (vtkOpenGLFXAAFilter,
vtkFXAAOptions' defaults, VTK's own endpoint search): each pixel whose luma differs from its 4
neighbours' by a contrast threshold is resampled towards the neighbour across the edge it lies
on, by an offset set by how far it is from the end of that edge, and blended with its 3 x 3 mean
where it stands out alone. The image before the pass is point-sampled: a light, an opaque
Lambertian sphere lit from the camera, is ``v = min(1, a sqrt(1 - d^2 / R^2))`` at every pixel
centre within R of its centre (:func:`tanview_drake.vision.detection.shaded_sphere_centres`, GL's
frames). Given the sphere, the pass is deterministic; with its decisions (which pixels, towards
which neighbour, by how much) held, it is linear in the image before it. So the sphere is fitted
to the pixels after the pass by Gauss-Newton, the pass's decisions re-taken from the model at
each step (:func:`fxaa_sphere_centres`): the centre the rim's point-sampled shading gives, as in a
GL frame, rather than that of the blended outline, whose roughness FXAA sets (0.05 px RMS at 9 px
of radius, 0.09 px at 4.5 px).

The pass's constants are VTK's (vtkFXAAOptions): they are the renderer's, not the scene's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

__all__ = ["FxaaDecisions", "apply_fxaa", "fxaa_decisions", "fxaa_sphere_centres"]

# vtkFXAAOptions' defaults (Drake sets none): RelativeContrastThreshold, HardContrastThreshold,
# SubpixelBlendLimit, SubpixelContrastThreshold, EndpointSearchIterations; VTK's luminosity.
LUMA = np.array([0.299, 0.587, 0.114])
_RELATIVE_CONTRAST = 1.0 / 8.0
_HARD_CONTRAST = 1.0 / 16.0
_SUBPIXEL_LIMIT = 3.0 / 4.0
_SUBPIXEL_THRESHOLD = 1.0 / 4.0
_SEARCH_STEPS = 12
# The margin (px) every crop is given on each side, edge pixels: the pass reads one pixel across
# the edge, and the walk along a light's rim ends within the light's own crop; a walk along
# another edge (the background's) is clipped to the canvas.
_MARGIN = 3


@dataclass
class FxaaDecisions:
    """The pass's decisions at pixels ``index`` (flat indices into a canvas of width ``width``):
    whether it acts, the flat offset to the neighbour across the edge, the resampling offset
    towards it (0 to 1/2) and the 3 x 3 blend (0 to 3/4). With them held, the pass is linear."""

    index: np.ndarray
    width: int
    active: np.ndarray
    across: np.ndarray
    offset: np.ndarray
    blend: np.ndarray


def fxaa_decisions(luma: np.ndarray, width: int, index: np.ndarray) -> FxaaDecisions:
    """The FXAA pass's decisions at the pixels ``index`` of the flat luma canvas ``luma`` (values
    in [0, 1], ``width`` columns): every pixel read must be in the canvas (a margin of _MARGIN
    around the pixels evaluated). VTK's filter, per pixel C: skip where the range of C and its 4
    neighbours is below max(1/16, 1/8 of their max); the 3 x 3 blend grows with C's contrast to
    the mean of its 4 neighbours; the edge is horizontal where the rows' second differences
    outweigh the columns'; the neighbour across it is the one of higher contrast to C; the search
    walks along the edge, in C's row and in that neighbour's, to the first pixel on either side
    that is nearer the other row's value; C is resampled towards the neighbour by 1/2 less its
    distance to the nearer end over the edge's length, where that end's pixel in C's row is
    nearer the neighbour's value."""
    L = luma
    i_all = np.asarray(index, np.intp)
    W = int(width)
    C, N, S, Wv, E = L[i_all], L[i_all - W], L[i_all + W], L[i_all - 1], L[i_all + 1]
    lo = np.minimum(np.minimum(np.minimum(N, S), np.minimum(Wv, E)), C)
    hi = np.maximum(np.maximum(np.maximum(N, S), np.maximum(Wv, E)), C)
    rng = hi - lo
    active = rng >= np.maximum(_HARD_CONTRAST, _RELATIVE_CONTRAST * hi)
    n_all = i_all.size
    across_all, offset_all, blend_all = np.zeros(n_all, np.intp), np.zeros(n_all), np.zeros(n_all)
    # The rest only where the pass acts.
    k = np.flatnonzero(active)
    i, C, N, S, Wv, E, rng = i_all[k], C[k], N[k], S[k], Wv[k], E[k], rng[k]
    NE, SE, NW, SW = L[i - W + 1], L[i + W + 1], L[i - W - 1], L[i + W - 1]
    blend = np.maximum(0.0, np.abs(0.25 * (N + S + Wv + E) - C) / rng - _SUBPIXEL_THRESHOLD)
    blend = np.minimum(_SUBPIXEL_LIMIT, blend / (1.0 - _SUBPIXEL_THRESHOLD))
    vert = 2.0 * np.abs(Wv + E - 2.0 * C) + np.abs(NW + NE - 2.0 * N) + np.abs(SW + SE - 2.0 * S)
    horz = 2.0 * np.abs(N + S - 2.0 * C) + np.abs(NW + SW - 2.0 * Wv) + np.abs(NE + SE - 2.0 * E)
    horizontal = horz >= vert
    h1, h2 = np.where(horizontal, N, Wv), np.where(horizontal, S, E)
    first = np.abs(C - h1) >= np.abs(C - h2)
    hc = np.where(first, h1, h2)
    step_across = np.where(horizontal, W, 1)
    across = np.where(first, -step_across, step_across)
    along = np.where(horizontal, 1, W)
    # The walk along the edge, both ways at once: each pixel's distance to the first pixel pair
    # that ends its edge (1 when the neighbour itself does; _SEARCH_STEPS + 1 when none is found).
    dist = np.ones((2, i.size), np.intp)
    last = np.zeros((2, i.size))
    done = np.zeros((2, i.size), bool)
    walk = np.array([-1, 1])[:, None] * along
    lo_pos, hi_pos = W + 1, L.size - W - 2
    for _ in range(_SEARCH_STEPS):
        pos = np.clip(i + walk * dist, lo_pos, hi_pos)
        c_row, hc_row = L[pos], L[pos + across]
        last = np.where(done, last, c_row)
        done |= (np.abs(hc_row - hc) > np.abs(hc_row - C)) | (np.abs(c_row - C) > np.abs(c_row - hc))
        if done.all():
            break
        dist += ~done
    near_n = dist[0] < dist[1]
    d = np.where(near_n, dist[0], dist[1])
    l_near = np.where(near_n, last[0], last[1])
    need = np.abs(l_near - hc) < np.abs(l_near - C)
    across_all[k] = across
    offset_all[k] = np.where(need, 0.5 - d / (dist[0] + dist[1]), 0.0)
    blend_all[k] = blend
    i, across, offset, blend = i_all, across_all, offset_all, blend_all
    return FxaaDecisions(i, W, active, across, offset, blend)


def apply_fxaa(dec: FxaaDecisions, values: np.ndarray) -> np.ndarray:
    """The pass with its decisions held, on ``values`` (flat canvas, or k canvases stacked as
    (k, n)): the output at the decisions' pixels. Linear in ``values`` (derivatives pass through)."""
    V = np.asarray(values)
    i, W = dec.index, dec.width
    c = V[..., i]
    edge = c + dec.offset * (V[..., i + dec.across] - c)
    mean9 = sum(V[..., i + dy * W + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)) / 9.0
    out = edge + dec.blend * (mean9 - edge)
    return np.where(dec.active, out, c)


# Gauss-Newton steps; each re-takes the pass's decisions at the last estimate. The outline's
# circle the fit starts from is within ~0.1-0.2 px. The first steps are plain least squares, the
# rest robust: at 9 px of radius (VTK's lights at 640 x 480) 3 + 3 steps put the centre within
# 0.0045 px RMS of the true projection (0.0072 px with 2 + 2, for two thirds of the cost; at
# 4.5 px 0.033 and 0.038 px, the image's own limit there being ~0.1 px at some phases).
_FIT_STEPS = 6
_PLAIN_STEPS = 3
# The rim's pixels the fit reads: within this of the starting circle (px), which covers the
# rim's point-sampled shading (under a pixel wide), what the pass blends with it (one pixel each
# side) and the start's error.
_BAND_PX = 1.5
# The background under the light is the image beyond this (px) from the starting circle, carried
# inwards from the nearest such pixel: the pass reaches a pixel and its 3 x 3 neighbours.
_BACKGROUND_PX = 2.0
# The robust steps' scale: 1.4826 MAD of a light's residuals, at least what a whole light's fit
# leaves (the sphere a mesh, the pass's output rounded to 8 bits: 1-4 grey levels of 255 over the
# band of VTK's lights) plus the image's noise (grey levels); Tukey's constant (95 % efficient).
_RESIDUAL_FLOOR = 2.0
_TUKEY = 4.685
# A light's fit fits the background of its band's pixels where the image beyond cannot give it
# only while this share of the band keeps the carried-in one (an arc of 120 deg, which still holds
# the centre and radius apart); a light ringed by other surfaces keeps the carried-in background
# everywhere, as before.
_MIN_KEPT = 1.0 / 3.0
# Half the base (px) of the secant the model's radial slope is taken over: a quarter pixel,
# finer than the raster, coarser than the start's error.
_SECANT_PX = 0.25


def _group_median(v: np.ndarray, counts: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Median of the kept entries of ``v`` per consecutive group of ``counts`` entries (0 where
    none is kept), every group at once."""
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    group = np.repeat(np.arange(counts.size), counts)
    vv = np.where(keep, v, np.inf)
    srt = vv[np.lexsort((vv, group))]
    k = np.bincount(group[keep], minlength=counts.size)
    lo, hi = starts + np.maximum(k - 1, 0) // 2, starts + np.maximum(k, 1) // 2 - (k == 0)
    med = 0.5 * (srt[np.minimum(lo, v.size - 1)] + srt[np.minimum(np.maximum(hi, lo), v.size - 1)])
    return np.where(k > 0, med, 0.0)


def _background_range(
    image: np.ndarray, far: np.ndarray, iy: np.ndarray, ix: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The range (lowest, highest luma) of the background :func:`fxaa_sphere_centres` carries
    inwards, at every canvas pixel (2-d): over the nearest pixel of the image beyond (``far``;
    ``iy``, ``ix`` its index) and that pixel's 3 x 3 neighbours beyond. Where it is wide (the rod
    or the object's edge between the rim and the ring beyond) the carried-in background is a
    guess, which the pass blends into the rim: a fit reading it is pulled off the light's centre
    (0.2 px at 4.9 px of radius, a VTK light a pixel from the rod at 320 x 240, the rod's level
    carried across the dark gap)."""
    hi = ndimage.maximum_filter(np.where(far, image, -np.inf), size=3, mode="nearest")
    lo = ndimage.minimum_filter(np.where(far, image, np.inf), size=3, mode="nearest")
    return lo[iy, ix], hi[iy, ix]


def _radial(d: np.ndarray, R: np.ndarray, a: np.ndarray, bg: np.ndarray) -> np.ndarray:
    """The point-sampled light at distance d from its centre: its shading within R, the background
    beyond."""
    return np.where(d < R, np.minimum(1.0, a * np.sqrt(np.clip(1.0 - (d / R) ** 2, 0.0, None))), bg)


def fxaa_sphere_centres(
    lumas: list[np.ndarray],
    centres: np.ndarray,
    radii: np.ndarray,
    amplitude: float = 3.0,
    noise: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each light's centre as the point-sampled shaded sphere whose image after the FXAA pass is
    the observed one (module docstring): for the luma crops ``lumas`` (values in [0, 1], one per
    light, each in its own coordinates), starting centres (m, 2, crop coordinates) and radii (m,)
    of the sphere, the fitted centres (m, 2), radii (m,), each fit's RMS residual over the inliers
    of its rim band (grey levels of 255, at the last step's start), amplitudes (m,), the share
    of the band that is inliers (m,) and the share of the band beside another surface (m,: where
    the image beyond is not one level, :func:`_background_range`); ``noise`` is each light's image
    noise (grey levels, raising the robust steps' floor). Parameters (c_x, c_y, R, a) per light;
    ``amplitude`` starts a (a saturated light's shading over its plateau: it only shapes the rim's
    last half pixel). The background is the image beyond _BACKGROUND_PX of the
    starting circle, carried inwards from its nearest pixel; where that is not one level (another
    surface's edge between the rim and the ring beyond, :func:`_background_range`) the background
    of the band's pixels beyond the rim is fitted to them instead. All lights are solved at once: the
    crops stacked on one canvas, each in a margin of _MARGIN edge pixels."""
    m = len(lumas)
    c = np.asarray(centres, float).reshape(m, 2).copy()
    R = np.asarray(radii, float).reshape(m).copy()
    a = np.full(m, float(amplitude))
    if m == 0:
        return c, R, np.zeros(0), a, np.zeros(0), np.zeros(0)
    M = _MARGIN
    hs = np.array([lu.shape[0] for lu in lumas]) + 2 * M
    ws = np.array([lu.shape[1] for lu in lumas])
    Wc = int(ws.max()) + 2 * M
    row0 = np.r_[0, np.cumsum(hs)[:-1]]
    obs = np.concatenate([np.pad(lu, ((M, M), (M, Wc - lu.shape[1] - M)), mode="edge") for lu in lumas]).ravel()
    N = obs.size
    # Every canvas pixel's light and its coordinates in that light's crop.
    G = np.repeat(np.arange(m), hs * Wc)
    flat = np.arange(N)
    Y = (flat // Wc - row0[G] - M).astype(float)
    X = (flat % Wc - M).astype(float)
    d0 = np.hypot(X - c[G, 0], Y - c[G, 1])
    far = (d0 > R[G] + _BACKGROUND_PX).reshape(-1, Wc)
    iy, ix = ndimage.distance_transform_edt(~far, return_distances=False, return_indices=True)
    bg = obs.reshape(-1, Wc)[iy, ix].ravel()
    # The pixels the model can change (the disc and the band around its rim), and those whose
    # residual the fit reads (the band).
    disc = np.flatnonzero(d0 <= R[G] + _BAND_PX)
    Gd, Xd, Yd, bgd = G[disc], X[disc], Y[disc], bg[disc]
    # Only pixels of the crop itself: where a light runs off the image its crop is cut there, and
    # the band beyond lies in the margin, whose neighbours the pass would read off the canvas.
    inside = (X >= 0) & (ws[G] > X) & (Y >= 0) & (hs[G] - 2 * M > Y)
    idx = np.flatnonzero((np.abs(d0 - R[G]) <= _BAND_PX) & inside)
    counts = np.bincount(G[idx], minlength=m)
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    obs_b = obs[idx]
    model = bg.copy()
    J = np.zeros((4, N))
    rms = np.zeros(m)
    Gi = G[idx]
    noise = np.zeros(m) if noise is None else np.asarray(noise, float).reshape(m)
    floor = (_RESIDUAL_FLOOR + noise) / 255.0
    # The band's pixels whose carried-in background is a guess: its range (_background_range) wider
    # than the robust steps would refuse (Tukey's constant times the floor: one level to within
    # the noise) at the pixel or within the pass's reach of it; while a third of the band keeps
    # the carried-in one (_MIN_KEPT).
    bg_lo, bg_hi = (v.ravel() for v in _background_range(obs.reshape(-1, Wc), far, iy, ix))
    wide = (bg_hi - bg_lo > _TUKEY * floor[G]).reshape(-1, Wc)
    guess = ndimage.binary_dilation(wide, structure=np.ones((3, 3), bool)).ravel()[idx]
    beside = np.bincount(Gi, weights=guess, minlength=m) / np.maximum(counts, 1)
    guess &= (np.bincount(Gi, weights=~guess, minlength=m) >= _MIN_KEPT * counts)[Gi]
    unsure = idx[guess]
    lo_u, hi_u = bg_lo[unsure], bg_hi[unsure]
    inliers = np.ones(m)
    for it in range(_FIT_STEPS):
        dx, dy = Xd - c[Gd, 0], Yd - c[Gd, 1]
        Rg, ag = R[Gd], a[Gd]
        d = np.sqrt(dx * dx + dy * dy)
        s = np.sqrt(np.clip(1.0 - (d / Rg) ** 2, 0.0, None))
        model[disc] = np.where(d < Rg, np.minimum(1.0, ag * s), bgd)
        dec = fxaa_decisions(model, Wc, idx)
        resid = apply_fxaa(dec, model) - obs_b
        if unsure.size:
            # Where the image beyond cannot give the background, it is fitted: each such pixel
            # beyond the rim takes the background that makes its own output the observed one, its
            # neighbours held (the pass's weight of a pixel on itself), within the levels the image
            # beyond shows there (no brighter than the surfaces around: a rim the fit has not
            # reached yet is the light's, not a background to absorb it).
            self_w = np.where(
                dec.active[guess], (1.0 - dec.blend[guess]) * (1.0 - dec.offset[guess]) + dec.blend[guess] / 9.0, 1.0
            )
            gu = G[unsure]
            outside = np.hypot(X[unsure] - c[gu, 0], Y[unsure] - c[gu, 1]) > R[gu]
            fitted = np.clip(bg[unsure] - resid[guess] / self_w, lo_u, hi_u)
            bg[unsure] = np.where(outside, fitted, bg[unsure])
            bgd = bg[disc]
        # The model is continuous but not smooth at the rim (sqrt's infinite slope there, the step
        # to the background beyond): its slope along d is the secant over +-_SECANT_PX, which sees
        # the pixels the rim is about to reach; the fit's fixed point is where the residual
        # vanishes, whatever slope led there.
        slope = (_radial(d + _SECANT_PX, Rg, ag, bgd) - _radial(d - _SECANT_PX, Rg, ag, bgd)) / (2.0 * _SECANT_PX)
        u = slope / np.maximum(d, 1e-6)
        J[0, disc], J[1, disc], J[2, disc] = -u * dx, -u * dy, -slope * d / Rg
        J[3, disc] = np.where((d < Rg) & (ag * s < 1.0), s, 0.0)
        Jb = apply_fxaa(dec, J)  # (4, n): d output / d (c_x, c_y, R, a)
        w = np.ones(idx.size)
        if it >= _PLAIN_STEPS:
            # Tukey's biweight after the plain steps (the start's own error is the rim's residual
            # then): another surface's edge within the band, whose pixels the pass has blended in
            # the image but the model holds as the background, weighs nothing. The scale is that
            # of the pixels the model moves (the rest of the band is the background's own).
            r_abs = np.abs(resid)
            moved = np.any(Jb != 0.0, axis=0)
            scale = np.maximum(1.4826 * _group_median(r_abs, counts, moved), floor)[Gi]
            w = np.clip(1.0 - (r_abs / (_TUKEY * scale)) ** 2, 0.0, None) ** 2
        Jw = Jb * w
        A = np.add.reduceat(Jw[:, None, :] * Jb[None, :, :], starts, axis=2).transpose(2, 0, 1)
        rhs = np.add.reduceat(Jw * resid, starts, axis=1).T
        inl = (w > 0.0).astype(float)
        n_in = np.add.reduceat(inl, starts)
        rms = 255.0 * np.sqrt(np.add.reduceat(inl * resid * resid, starts) / np.maximum(n_in, 1.0))
        inliers = n_in / np.maximum(counts, 1)
        A = A + 1e-9 * (np.trace(A, axis1=1, axis2=2)[:, None, None] + 1e-12) * np.eye(4)
        step = -np.linalg.solve(A, rhs[..., None])[..., 0]
        # The amplitude is weakly determined (the rim's last half pixel): its step is bounded so
        # that a saturated light's fit does not wander.
        step[:, 3] = np.clip(step[:, 3], -0.5 * a, 0.5 * a)
        c += step[:, :2]
        R += step[:, 2]
        a = np.maximum(a + step[:, 3], 1.0)
    return c, R, rms, a, inliers, beside
