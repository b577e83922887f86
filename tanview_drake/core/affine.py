"""Affine point and camera representations and the re-orientation functions of Theorem 1.

Kutulakos & Jagersand, "Exploring Objects By Invariant-Based Tangential Viewpoint Control":

* Section 3, Eq. (1) / Properties 1-2: under weak perspective a tracked light projects as
  ``q_i(t) = Pi(t) A_i + o(t)`` with a 2x3 projection matrix ``Pi(t)``; the affine coordinates
  ``A_i`` are recovered from >= 2 views of >= 4 non-coplanar lights (Step 2 of the Object
  Re-Orientation Strategy). Here they come from a rank-3 (Tomasi-Kanade, affine only)
  factorisation of the whole sweep, with missing observations handled by alternating least squares.
* Definition 1: ``pinv(Pi) = [R C]`` and ``Xi = R x C`` (row, column and viewing vectors).
* Section 3 / Step 3c: ``Q = u R(0) + v C(0)``; the tangent plane is ``T_p(S) = span(Xi(0), Q)``.
* Theorem 1, Eqs. (2)-(3): the functions C1, C2, read as in docs/math-notes.md (the second row of
  the system is C(t) in both cases), plus a signed residual s_i with C_i = s_i**2 and a regular root.
* Step 8: a 2-D Procrustes fit (image rotation + translation) between two point sets.

Pure numpy; nothing here knows about Drake.
"""

from __future__ import annotations

import contextlib
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DegenerateFrameError",
    "AffineFrame",
    "factorize",
    "projection_matrix",
    "projection_matrix_merged",
    "projection_residuals",
    "projection_matrix_carried",
    "projection_leverages",
    "merged_points",
    "merged_rows",
    "camera_vectors",
    "tangent_vector",
    "c_functions",
    "signed_residuals",
    "common_lights",
    "common_signed_residuals",
    "image_procrustes",
    "project_affine",
    "triangulate_affine",
    "pi_to_vector",
    "vector_to_pi",
]

# Below this sigma3/sigma1 of the centred visible lights, Pi is not determined in one direction:
# the lights seen in that frame are (nearly) coplanar.
PROJECTION_MIN_SIGMA_RATIO = 1e-3
# Theorem 1 null vector: the 3x4 system is treated as rank < 3 (null vector not unique) below this
# sigma3/sigma1, and kappa^2 + lambda^2 as zero below this (null vector of unit norm).
NULL_RANK_RTOL = 1e-10
NULL_KL_ATOL = 1e-12

_ALS_MAX_ITER = 500
_ALS_RTOL = 1e-12


class DegenerateFrameError(ValueError):
    """The data cannot define an affine frame or a projection matrix (Property 2 fails)."""


@dataclass(frozen=True)
class AffineFrame:
    """Result of Step 2b: affine coordinates of the tracked lights.

    points: (n, 3) affine coordinates A_i, origin at their centroid (mean zero).
    singular_values: singular values (descending) of the centred 2F x n measurement matrix used
        (missing entries filled by the fitted rank-3 model).
    n_frames_used: number of frames (each seeing >= 4 lights) that entered the factorisation.
    """

    points: np.ndarray
    singular_values: np.ndarray
    n_frames_used: int

    @property
    def sigma_ratio_43(self) -> float:
        """sigma4 / sigma3: how far the sweep is from rank 3 (0 if fewer than 4 values)."""
        s = self.singular_values
        if len(s) < 4 or s[2] <= 0:
            return 0.0
        return float(s[3] / s[2])


# --------------------------------------------------------------------------------------------
# Step 2: factorisation of the sweep
# --------------------------------------------------------------------------------------------


def _centred_svd(W: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """SVD of a complete 2F x n measurement matrix after removing each row's mean (per-frame o)."""
    Wc = W - W.mean(axis=1, keepdims=True)
    U, s, Vt = np.linalg.svd(Wc, full_matrices=False)
    return Wc, U, s, Vt


def _motion_rms(Wc: np.ndarray) -> float:
    """RMS (px) of centred image points about the mean frame: ~0 means the lights never moved."""
    F2, n = Wc.shape
    frames = Wc.reshape(F2 // 2, 2, n)
    return float(np.sqrt(np.mean((frames - frames.mean(axis=0)) ** 2)))


def _check_rank3(s: np.ndarray, Wc: np.ndarray, min_sigma3_ratio: float, max_sigma43_ratio: float) -> None:
    if s[0] <= 0:
        raise DegenerateFrameError("all tracked lights project to a single image point: no affine frame can be built")
    r3 = s[2] / s[0] if len(s) > 2 else 0.0
    if r3 < min_sigma3_ratio:
        raise DegenerateFrameError(
            f"lights coplanar or sweep too small: sigma3/sigma1 = {r3:.3g} < {min_sigma3_ratio:g} "
            f"(image motion rms about the mean frame = {_motion_rms(Wc):.3g} px). The measurement "
            "matrix is rank 2: use >= 4 lights that are not in one plane, and sweep the object "
            "about an axis that is not the viewing direction, by a larger angle."
        )
    r43 = s[3] / s[2] if len(s) > 3 else 0.0
    if r43 > max_sigma43_ratio:
        raise DegenerateFrameError(
            f"sweep is not rank 3: sigma4/sigma3 = {r43:.3g} > {max_sigma43_ratio:g} "
            f"(sigma3/sigma1 = {r3:.3g}). The weak-perspective model does not explain the tracks: "
            "strong perspective (object too close / too deep for its distance), light identities "
            "swapped between frames, outlier detections, or tracking noise comparable to the "
            "3-D signal of the sweep (nearly coplanar lights or too small a sweep)."
        )


def _solve_frames(A: np.ndarray, uv: np.ndarray, vis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame least squares for [Pi_f | o_f] from the lights visible in frame f (Eq. 1)."""
    Ah = np.concatenate([A, np.ones((A.shape[0], 1))], axis=1)  # n x 4
    w = vis.astype(float)  # F x n
    G = np.einsum("fi,ij,ik->fjk", w, Ah, Ah)  # F x 4 x 4
    b = np.einsum("fi,ij,fik->fjk", w, Ah, np.where(vis[..., None], uv, 0.0))  # F x 4 x 2
    X = np.linalg.pinv(G, hermitian=True) @ b  # F x 4 x 2
    Pi = np.transpose(X[:, :3, :], (0, 2, 1))  # F x 2 x 3
    o = X[:, 3, :]  # F x 2
    return Pi, o


def _solve_points(Pi: np.ndarray, o: np.ndarray, uv: np.ndarray, vis: np.ndarray) -> np.ndarray:
    """Per-light least squares for A_i from the frames that see light i (Eq. 1)."""
    w = vis.astype(float)
    H = np.einsum("fi,fja,fjb->iab", w, Pi, Pi)  # n x 3 x 3
    r = np.where(vis[..., None], uv - o[:, None, :], 0.0)  # F x n x 2
    g = np.einsum("fi,fja,fij->ia", w, Pi, r)  # n x 3
    return (np.linalg.pinv(H, hermitian=True) @ g[..., None])[..., 0]


def _observed_rms(A: np.ndarray, Pi: np.ndarray, o: np.ndarray, uv: np.ndarray, vis: np.ndarray) -> float:
    pred = np.einsum("fab,ib->fia", Pi, A) + o[:, None, :]
    d = (pred - uv)[vis]
    return float(np.sqrt(np.mean(d**2)))


def _to_W(x: np.ndarray) -> np.ndarray:
    """F x n x 2 -> 2F x n measurement matrix, rows u_1, v_1, u_2, v_2, ..."""
    return np.transpose(x, (0, 2, 1)).reshape(2 * x.shape[0], x.shape[1])


def _candidate_blocks(vis: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Complete sub-blocks (lights S, frames seeing all of S) to start the factorisation from.

    Greedy: from all lights, repeatedly drop the light whose removal leaves the most complete
    frames. Blocks with >= 4 lights and >= 2 frames are returned, most observations first; the
    frames that see every light form the first candidate when there are two of them.
    """
    n = vis.shape[1]
    S = list(range(n))
    out = []
    while True:
        fr = np.all(vis[:, S], axis=1)
        if fr.sum() >= 2:
            out.append((np.array(S), fr))
        if len(S) == 4:
            break
        counts = [np.all(vis[:, [k for k in S if k != j]], axis=1).sum() for j in S]
        S.remove(S[int(np.argmax(counts))])
    out.sort(key=lambda b: -len(b[0]) * int(b[1].sum()))
    return out


def _grow(A: np.ndarray, uv: np.ndarray, vis: np.ndarray) -> np.ndarray | None:
    """Extend affine coordinates known for some lights to all (resection / intersection, Eq. 1).

    Frames seeing >= 4 known, non-coplanar lights get Pi_f, o_f; an unknown light seen by solved
    frames whose stacked Pi's have rank 3 gets A_i. Repeats until nothing changes; returns None if
    some light stays unknown.
    """
    A = A.copy()
    while True:
        known = np.isfinite(A[:, 0])
        if known.all():
            return A
        solved = {}
        for f in range(len(uv)):
            m = vis[f] & known
            if m.sum() >= 4:
                with contextlib.suppress(DegenerateFrameError):
                    solved[f] = projection_matrix(A, uv[f], m)
        grew = False
        for i in np.flatnonzero(~known):
            fs = [f for f in solved if vis[f, i]]
            if len(fs) < 2:
                continue
            H = np.concatenate([solved[f][0] for f in fs])
            r = np.concatenate([uv[f, i] - solved[f][1] for f in fs])
            sv = np.linalg.svd(H, compute_uv=False)
            if sv[2] < 1e-4 * sv[0]:
                continue
            A[i] = np.linalg.lstsq(H, r, rcond=None)[0]
            grew = True
        if not grew:
            return None


def _initial_points(uv: np.ndarray, vis: np.ndarray, min_sigma3_ratio: float) -> np.ndarray:
    """Starting affine coordinates for the alternation, from a complete block of the data.

    Fails early (DegenerateFrameError) on rank-2 data, before the alternation works on an
    ill-posed problem; the error is the one of the largest block.
    """
    first_err = None
    for S, fr in _candidate_blocks(vis):
        W0 = _to_W(uv[fr][:, S])
        Wc0, _, s0, Vt0 = _centred_svd(W0)
        try:
            _check_rank3(s0, Wc0, min_sigma3_ratio, np.inf)
        except DegenerateFrameError as e:
            first_err = first_err or e
            continue
        A = np.full((uv.shape[1], 3), np.nan)
        A[S] = (Vt0[:3].T * s0[:3]) / np.sqrt(fr.sum())
        A = _grow(A, uv, vis)
        if A is not None:
            return A
    if first_err is not None:
        raise first_err
    raise DegenerateFrameError(
        "no set of >= 4 lights is seen together in >= 2 frames with enough 3-D motion to start "
        "the factorisation: too many lights were lost during the sweep"
    )


def factorize(tracks: np.ndarray, min_sigma3_ratio: float = 1e-3, max_sigma43_ratio: float = 0.2) -> AffineFrame:
    """Affine coordinates of the tracked lights from a sweep (Step 2, Property 2).

    ``tracks`` is F x n x 2 pixel positions, NaN where a light was not seen. The model is Eq. (1),
    ``q_fi = Pi_f A_i + o_f``, fitted in the least-squares sense over the observed entries only:
    a rank-3 affine (Tomasi-Kanade without metric upgrade) factorisation of the centred 2F x n
    measurement matrix. Frames seeing fewer than 4 lights are dropped.

    Missing entries are not filled by centring on the visible subset (that biases the centroid).
    Instead a complete block (the frames that see every light, or the largest set of >= 4 lights
    seen together in >= 2 frames) is factorised, extended to all lights by resection and
    intersection, and refined by alternating least squares over every usable frame: per frame
    solve Pi_f, o_f from its visible lights, per light solve A_i from the frames that see it.
    The final model completes the matrix, whose centred SVD fixes the gauge (points =
    V3 S3 / sqrt(F), so coordinates are in pixel units and Pi has entries of order one) and gives
    the singular values that are reported and tested.

    Raises DegenerateFrameError for fewer than 4 lights, fewer than 2 usable frames, a light seen in
    too few frames, sigma3/sigma1 < min_sigma3_ratio (no 3-D motion or coplanar lights: rank 2),
    or sigma4/sigma3 > max_sigma43_ratio (not rank 3). The sigma4 test is a coarse screen: a
    single pair of swapped identities over part of a sweep can stay below 0.2 (it adds a large
    rank-one term that inflates sigma3 as well), and with exactly 4 lights the centred matrix has
    rank <= 3 by construction, so the test cannot detect model errors at all.
    """
    tracks = np.asarray(tracks, dtype=float)
    if tracks.ndim != 3 or tracks.shape[2] != 2:
        raise ValueError(f"tracks must be F x n x 2, got shape {tracks.shape}")
    F, n, _ = tracks.shape
    if n < 4:
        raise DegenerateFrameError(f"need at least 4 tracked lights (not all coplanar) for an affine frame, got {n}")

    seen = np.all(np.isfinite(tracks), axis=2)  # F x n
    usable = seen.sum(axis=1) >= 4
    if usable.sum() < 2:
        raise DegenerateFrameError(
            f"need at least 2 frames that each see >= 4 lights, got {int(usable.sum())} of {F}: "
            "the sweep was too short or the lights were mostly lost"
        )
    uv = tracks[usable]
    vis = seen[usable]
    Fu = uv.shape[0]
    per_light = vis.sum(axis=0)
    kept = per_light >= 2
    if not kept.all():
        # A light hidden for the whole sweep has no affine coordinates (Property 2 needs two
        # views); the frame is built from the others, its row NaN (issue 10: >= 4 lights suffice).
        if kept.sum() < 4:
            bad = np.flatnonzero(~kept).tolist()
            raise DegenerateFrameError(
                f"lights {bad} are seen in fewer than 2 usable frames: their affine coordinates "
                "cannot be recovered (Property 2 needs two views), and fewer than 4 others are"
            )
        frame = factorize(tracks[:, kept], min_sigma3_ratio, max_sigma43_ratio)
        points = np.full((n, 3), np.nan)
        points[kept] = frame.points
        return AffineFrame(points=points, singular_values=frame.singular_values, n_frames_used=frame.n_frames_used)

    A = _initial_points(uv, vis, min_sigma3_ratio)

    if not np.all(vis):
        prev = np.inf
        for _ in range(_ALS_MAX_ITER):
            Pi, o = _solve_frames(A, uv, vis)
            A = _solve_points(Pi, o, uv, vis)
            rms = _observed_rms(A, Pi, o, uv, vis)
            if rms == 0.0 or (np.isfinite(prev) and prev - rms <= _ALS_RTOL * prev):
                break
            prev = rms
        Pi, o = _solve_frames(A, uv, vis)
        model = np.einsum("fab,ib->fia", Pi, A) + o[:, None, :]
        filled = np.where(vis[..., None], uv, model)
    else:
        filled = uv

    W = _to_W(filled)
    Wc, _, s, Vt = _centred_svd(W)
    _check_rank3(s, Wc, min_sigma3_ratio, max_sigma43_ratio)
    V3 = Vt[:3].T.copy()
    # Deterministic signs (SVD signs are arbitrary): the largest-magnitude entry of each axis > 0.
    flip = np.sign(V3[np.argmax(np.abs(V3), axis=0), np.arange(3)])
    V3 *= np.where(flip == 0, 1.0, flip)
    points = V3 * s[:3] / np.sqrt(Fu)
    points = points - points.mean(axis=0)
    return AffineFrame(points=points, singular_values=s, n_frames_used=int(Fu))


# --------------------------------------------------------------------------------------------
# Steps 3b / 4: projection matrix of one frame; Definition 1
# --------------------------------------------------------------------------------------------


def projection_matrix(
    points: np.ndarray, uv: np.ndarray, valid: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares Pi (2x3), o (2,) with uv ~ Pi A + o over the valid lights (Eq. 1, Step 4).

    ``valid`` is an optional boolean mask over the n lights; rows of ``uv`` (or ``points``) that
    contain NaN are invalid too. Needs >= 4 valid, non-coplanar lights, else DegenerateFrameError.
    """
    A = np.asarray(points, dtype=float)
    q = np.asarray(uv, dtype=float)
    if A.ndim != 2 or A.shape[1] != 3 or q.shape != (A.shape[0], 2):
        raise ValueError(f"points must be n x 3 and uv n x 2, got {A.shape} and {q.shape}")
    ok = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(A), axis=1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool).reshape(-1)
    k = int(ok.sum())
    if k < 4:
        raise DegenerateFrameError(f"projection matrix needs >= 4 visible lights with affine coordinates, got {k}")
    A, q = A[ok], q[ok]
    Am, qm = A.mean(axis=0), q.mean(axis=0)
    Ac = A - Am
    sv = np.linalg.svd(Ac, compute_uv=False)
    if sv[0] <= 0 or sv[2] / sv[0] < PROJECTION_MIN_SIGMA_RATIO:
        ratio = sv[2] / sv[0] if sv[0] > 0 else 0.0
        raise DegenerateFrameError(
            f"the {k} visible lights are (nearly) coplanar in the affine frame "
            f"(sigma3/sigma1 = {ratio:.3g} < {PROJECTION_MIN_SIGMA_RATIO:g}): Pi is undetermined"
        )
    # Centring separates o from Pi, so lstsq only solves the well-conditioned 3-column part.
    PiT, *_ = np.linalg.lstsq(Ac, q - qm, rcond=None)
    Pi = PiT.T
    o = qm - Pi @ Am
    return Pi, o


def projection_residuals(points: np.ndarray, uv: np.ndarray, Pi: np.ndarray, o: np.ndarray) -> np.ndarray:
    """Each light's image less its affine projection, uv - (Π A + o) (n, 2) px, NaN where the image
    or the coordinates are unknown: the part of the image Eq. 1 does not explain (perspective,
    measurement noise)."""
    A = np.asarray(points, dtype=float)
    q = np.asarray(uv, dtype=float)
    return q - (A @ np.asarray(Pi, float).T + np.asarray(o, float))


def projection_leverages(points: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """The leverage h_jj of each valid light in the least-squares Π, o of Eq. 1 (n,; NaN for the
    others): the diagonal of the hat matrix of the design [A_j - mean, 1]. Σ h_jj = 4 (three Π
    columns and o per image axis); with 5 lights the residual has one degree of freedom per axis,
    and leaving light j out moves Π's prediction at a point by its residual amplified up to
    1 / (1 - h_jj): a 4-light Π is exactly determined (8 equations, 8 unknowns) and absorbs the
    others' perspective error whole."""
    A = np.asarray(points, dtype=float)
    ok = np.all(np.isfinite(A), axis=1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool).reshape(-1)
    h = np.full(len(A), np.nan)
    if ok.sum() >= 4:
        X = np.column_stack([A[ok] - A[ok].mean(axis=0), np.ones(int(ok.sum()))])
        h[ok] = np.sum(X * np.linalg.pinv(X).T, axis=1)
    return h


def projection_matrix_carried(
    points: np.ndarray, uv: np.ndarray, valid: np.ndarray | None, residuals: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Π(t), o(t) of a light set from a subset of it (Eq. 1, Step 4): the lights seen now, each image
    less its ``residuals`` row (:func:`projection_residuals` of the whole set's fit in a reference
    frame where every light of it was seen).

    Under perspective the least-squares Π of a set is the camera linearised near the set's
    centroid, and each light keeps a residual e_j, smooth in the pose. With a light missing, the
    plain fit of the others is another camera (linearised elsewhere; with 4 lights it passes
    through them exactly and moves the prediction at a point by the missing light's residual
    times up to 1 / (1 - h_jj), :func:`projection_leverages`). Carrying e_j from the reference
    keeps the set's camera: where the residuals have not changed since, this returns the whole
    set's least-squares Π exactly; otherwise it errs by their change, not by the amplified
    residual. Lights without a residual are left out; DegenerateFrameError as
    :func:`projection_matrix`."""
    q = np.asarray(uv, dtype=float) - np.asarray(residuals, dtype=float)
    return projection_matrix(points, q, valid)


def merged_points(points: np.ndarray, pairs: np.ndarray, pair_t: np.ndarray | None = None) -> np.ndarray:
    """Affine coordinates (k, 3) of the points merged pairs are images of (Eq. 1 is affine): a
    blob that is lights i and j merged has its centroid on the line through their images at the
    fraction t from i's (1/2 for two equal discs, by central symmetry), the image of
    (1 - t) X_i + t X_j. ``points`` may be any per-light rows (affine coordinates, or a view's
    images of the lights: the same weights apply)."""
    A = np.asarray(points, dtype=float)
    P = np.asarray(pairs, dtype=int).reshape(-1, 2)
    t = np.full(len(P), 0.5) if pair_t is None else np.asarray(pair_t, dtype=float).reshape(-1)
    if not P.size:
        return np.zeros((0, A.shape[1]))
    return (1.0 - t[:, None]) * A[P[:, 0]] + t[:, None] * A[P[:, 1]]


def projection_matrix_merged(
    points: np.ndarray,
    uv: np.ndarray,
    valid: np.ndarray | None,
    pairs: np.ndarray,
    pair_uv: np.ndarray,
    pair_t: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Π (2x3), o (2,) by :func:`projection_matrix` over the valid lights and the merged pairs
    (Eq. 1, Step 4; :func:`merged_points`). ``pairs`` (k, 2) are light indices, ``pair_uv`` (k, 2)
    the merged blobs' centroids, ``pair_t`` (k,) the fractions (None: 1/2). A pair one of whose
    lights is valid, or without coordinates for both, is left out: a light is never counted
    twice, and a merged blob is never one light's position."""
    A = np.asarray(points, dtype=float)
    q = np.asarray(uv, dtype=float)
    ok = np.all(np.isfinite(q), axis=1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool).reshape(-1)
    A_mid, Q, use = merged_rows(A, ok, pairs, pair_uv, pair_t)
    return projection_matrix(np.vstack([A, A_mid]), np.vstack([q, Q]), np.r_[ok, use])


def merged_rows(
    points: np.ndarray, used: np.ndarray, pairs: np.ndarray, pair_uv: np.ndarray, pair_t: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The merged pairs as extra measurement rows: their points' affine coordinates (k, 3), the
    blobs' centroids (k, 2) and which rows to use (k,): neither light already ``used`` (a light is
    never counted twice), both lights' coordinates and the centroid known."""
    A = np.asarray(points, dtype=float)
    P = np.asarray(pairs, dtype=int).reshape(-1, 2)
    Q = np.asarray(pair_uv, dtype=float).reshape(-1, 2)
    t = np.full(len(P), 0.5) if pair_t is None else np.asarray(pair_t, dtype=float).reshape(-1)
    if not P.size:
        return np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0, bool)
    ok = np.asarray(used, dtype=bool).reshape(-1)
    use = ~ok[P].any(axis=1) & np.all(np.isfinite(A[P]), axis=(1, 2)) & np.all(np.isfinite(Q), axis=1)
    use &= np.isfinite(t)
    return merged_points(A, P, t), Q, use


def project_affine(Pi: np.ndarray, o: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Property 1: the image uv = Π A + o of the point with affine coordinates A."""
    return np.asarray(Pi, float) @ np.asarray(A, float) + np.asarray(o, float)


def triangulate_affine(
    Pis: Sequence[np.ndarray], offsets: Sequence[np.ndarray], uvs: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Affine coordinates A (3) of a point seen at uvs[k] in views k with uv = Π_k A + o_k
    (Property 2, least squares). Returns (A, residuals (K, 2) px, rms px, singular values of the
    stacked Π). Needs views whose stacked Π has rank 3 (e.g. two views rotated about an axis not
    along the ray), else DegenerateFrameError."""
    H = np.concatenate([np.asarray(P, float) for P in Pis])
    r = np.concatenate([np.asarray(u, float) - np.asarray(o, float) for u, o in zip(uvs, offsets, strict=True)])
    sv = np.linalg.svd(H, compute_uv=False)
    if len(Pis) < 2 or sv[2] < 1e-6 * sv[0]:
        raise DegenerateFrameError("the views do not determine the point's affine coordinates (stacked Π rank < 3)")
    A = np.linalg.lstsq(H, r, rcond=None)[0]
    res = (H @ A - r).reshape(-1, 2)
    return A, res, float(np.sqrt(np.mean(np.sum(res**2, axis=1)))), sv


try:  # np.linalg.svd's own gufuncs (the same LAPACK call, the same numbers), if this numpy has them
    from numpy.linalg._umath_linalg import svd_f as _svd_full
    from numpy.linalg._umath_linalg import svd_s as _svd_reduced
except ImportError:  # pragma: no cover
    _svd_full = _svd_reduced = None


def _svd(a: np.ndarray, full_matrices: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """np.linalg.svd(a, full_matrices) of a finite float64 matrix, its gufunc called directly: the
    wrapper's checks and its error-state context cost more than the SVD of Theorem 1's 2 x 3 and
    3 x 4 matrices, three of which run at every camera frame (CEvaluator). A result that is not
    finite (LAPACK did not converge) goes through np.linalg.svd, which raises as before."""
    gufunc = _svd_full if full_matrices else _svd_reduced
    if gufunc is not None:
        with np.errstate(all="ignore"):
            u, s, vt = gufunc(a, signature="d->ddd")
        if np.logical_and.reduce(np.isfinite(s)):
            return u, s, vt
    return np.linalg.svd(a, full_matrices=full_matrices)


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors with np.cross's own products and differences (the same numbers):
    np.cross spends ~50 µs on its general broadcasting, more than Theorem 1's two SVDs."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def camera_vectors(Pi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Definition 1: ``pinv(Pi) = [R C]`` (3x2 Moore-Penrose), ``Xi = R x C``.

    R maps to the image row direction (Pi R = [1, 0]), C to the column direction (Pi C = [0, 1]);
    both lie in the row space of Pi, so their cross product spans its null space: Pi Xi = 0, i.e.
    Xi is the viewing direction in the affine frame. Raises DegenerateFrameError when Pi is not
    finite or not of rank 2.
    """
    Pi = np.asarray(Pi, dtype=float).reshape(2, 3)
    if not np.logical_and.reduce(np.isfinite(Pi), axis=None):
        raise DegenerateFrameError("projection matrix contains NaN/inf")
    # One SVD for the rank test and the pseudo-inverse (np.linalg.pinv's own arithmetic on it: the
    # same P), not two: this runs at every camera frame (Theorem 1, CEvaluator).
    u, sv, vt = _svd(Pi, full_matrices=False)
    if sv[0] <= 0 or sv[1] / sv[0] < 1e-12:
        raise DegenerateFrameError("projection matrix has rank < 2: no viewing direction")
    P = vt.T @ ((1.0 / sv)[:, None] * u.T)
    R, C = P[:, 0].copy(), P[:, 1].copy()
    return R, C, _cross3(R, C)


def tangent_vector(Pi0: np.ndarray, uv_tangent: np.ndarray) -> np.ndarray:
    """Step 3c: ``Q = u R(0) + v C(0)``, the affine vector imaging to the contour tangent [u v]."""
    R0, C0, _ = camera_vectors(Pi0)
    u, v = np.asarray(uv_tangent, dtype=float).reshape(2)
    return u * R0 + v * C0


# --------------------------------------------------------------------------------------------
# Theorem 1
# --------------------------------------------------------------------------------------------


def _unit_kappa_lambda(X: np.ndarray, Cvec: np.ndarray, Xi0: np.ndarray, Q: np.ndarray) -> tuple[float, float] | None:
    """Null vector [kappa lambda mu nu] of the 3x4 matrix [X C(t) Xi(0) Q] (Eq. 2, columns).

    Returns (kappa, lambda) scaled to unit length with the sign fixed so kappa >= 0 (lambda >= 0 if
    kappa == 0), or None when Eq. (3) is undefined: a zero/non-finite column, rank < 3 (the null
    vector, hence C_i, is not unique), or kappa^2 + lambda^2 ~ 0 (span(X, C(t)) lies in T_p(S)).

    The SVD is taken of the column-normalised matrix M D^-1: its null vector n gives M's null
    vector D^-1 n exactly, but the rank and kappa^2+lambda^2 tests then do not depend on the
    arbitrary scales of R, C (~1/|Pi|) and Xi (~1/|Pi|^2). kappa and lambda themselves are
    those of the unnormalised system, as Eq. (3) prescribes.
    """
    # (np.column_stack's, np.linalg.norm's and np.all's values, without their wrappers: this runs
    # twice at every camera frame)
    M = np.array([X, Cvec, Xi0, Q], dtype=float).T
    if not np.logical_and.reduce(np.isfinite(M), axis=None):
        return None
    d = np.sqrt(np.add.reduce(M * M, axis=0))
    if np.logical_or.reduce(d == 0):
        return None
    _, sv, Vt = _svd(M / d, full_matrices=True)
    if sv[2] < NULL_RANK_RTOL * sv[0]:
        return None
    nvec = Vt[-1]
    if nvec[0] ** 2 + nvec[1] ** 2 < NULL_KL_ATOL:
        return None
    k, lam = nvec[0] / d[0], nvec[1] / d[1]
    h = np.hypot(k, lam)
    k, lam = k / h, lam / h
    if k < 0 or (k == 0 and lam < 0):
        k, lam = -k, -lam
    return float(k), float(lam)


def _theorem1_unit(
    Pi_t: np.ndarray, Xi0: np.ndarray, Q: np.ndarray
) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
    """(kappa_i, lambda_i) for i = 1 (X = R(t)) and i = 2 (X = Xi(t)); None where undefined."""
    try:
        R, C, Xi = camera_vectors(Pi_t)
    except DegenerateFrameError:
        return None, None
    Xi0 = np.asarray(Xi0, dtype=float).reshape(3)
    Q = np.asarray(Q, dtype=float).reshape(3)
    # The second row of Eq. (2) is C(t) for both i; the printed "C_i(t)" is a typo
    # (docs/math-notes.md, "Theorem 1, Eq. (2): a typo").
    return _unit_kappa_lambda(R, C, Xi0, Q), _unit_kappa_lambda(Xi, C, Xi0, Q)


def signed_residuals(Pi_t: np.ndarray, Xi0: np.ndarray, Q: np.ndarray) -> tuple[float, float]:
    """Signed Theorem-1 residuals ``s_i = lambda_i / sqrt(kappa_i^2 + lambda_i^2)``, kappa_i >= 0.

    Same zero set as C_i (C_i = s_i**2 exactly) but a regular root: |s_i| grows linearly with the
    orientation error where C_i grows quadratically, so a Newton/Broyden step on (s1, s2) does not
    face a vanishing Jacobian at the goal (docs/math-notes.md, "the signed residual"). NaN where
    Eq. (3) is undefined. The sign is a convention of the affine frame (it flips with the frame's
    handedness, and jumps where kappa = 0, i.e. at |s_i| = 1, far from the goal).
    """
    out = []
    for kl in _theorem1_unit(Pi_t, Xi0, Q):
        out.append(np.nan if kl is None else float(kl[1]))
    return out[0], out[1]


def c_functions(Pi_t: np.ndarray, Xi0: np.ndarray, Q: np.ndarray) -> tuple[float, float]:
    """Theorem 1, Eq. (3): ``C_i = 1 - kappa_i^2/(kappa_i^2 + lambda_i^2) = lambda_i^2/(...)``.

    [kappa lambda mu nu] is the null vector of Eq. (2) with rows X_i(t), C(t), Xi(0), Q, where
    X_1 = R(t) and X_2 = Xi(t) (Definition 1 applied to Pi_t). C_1 = 0 iff R(t) lies in
    T_p(S) = span(Xi(0), Q); C_2 = 0 iff Xi(t) does. Evaluated in the equivalent form
    lambda^2/(kappa^2+lambda^2), which keeps full relative precision near the goal. NaN (never an
    exception) where undefined: rank < 3 or kappa^2 + lambda^2 ~ 0.

    As in the paper, X_i and C(t) are not normalised, so the values (not the zero sets) depend on
    the relative scale of R(t), C(t), Xi(t), i.e. on the affine frame; the joint zero
    (C1 = C2 = 0) and the zero set of C2 are affinely invariant, the zero set of C1 alone is not.
    """
    s1, s2 = signed_residuals(Pi_t, Xi0, Q)
    return s1 * s1, s2 * s2


def common_lights(
    points: np.ndarray, uv0: np.ndarray, uv_t: np.ndarray, used_t: np.ndarray | None = None
) -> np.ndarray:
    """The lights both views can use: affine coordinates known, seen at t0 (finite `uv0`) and
    seen now (finite `uv_t`, and `used_t` where given: the lights the estimator kept)."""
    ok = np.all(np.isfinite(np.asarray(points, float)), axis=1)
    ok &= np.all(np.isfinite(np.asarray(uv0, float)), axis=1) & np.all(np.isfinite(np.asarray(uv_t, float)), axis=1)
    if used_t is not None:
        ok &= np.asarray(used_t, dtype=bool).reshape(-1)
    return ok


def common_signed_residuals(
    points: np.ndarray, uv0: np.ndarray, uv_tangent: np.ndarray, uv_t: np.ndarray, used_t: np.ndarray | None = None
) -> tuple[float, float]:
    """Theorem 1's signed residuals with Π(0) and Π(t) both fitted to the lights seen in both
    views (`common_lights`); NaN with fewer than 4 of them.

    Under perspective the least-squares Π of a set of lights is the camera linearised near that
    set's centroid: Ξ is the line of sight through it (Definition 1). A light seen at t0 but not
    now (hidden by the arm at the goal), or the other way round, moves that point by a quarter of
    the light's offset, and Ξ(t) with it, a few tenths of a degree at 3 m that C reads as an
    orientation error. On one set of lights Ξ(0) and Ξ(t) are the lines of sight through the same
    point of the object, and at a view that is t0's turned in the image Π(t) is Π(0) turned, so
    C = 0 exactly where the turn takes the tangent [u v] to a row (Step 8's restored view)."""
    use = common_lights(points, uv0, uv_t, used_t)
    if use.sum() < 4:
        return float("nan"), float("nan")
    try:
        Pi0, _ = projection_matrix(points, uv0, use)
        Pi_t, _ = projection_matrix(points, uv_t, use)
        _, _, Xi0 = camera_vectors(Pi0)
        Q = tangent_vector(Pi0, uv_tangent)
    except DegenerateFrameError:
        return float("nan"), float("nan")
    return signed_residuals(Pi_t, Xi0, Q)


# --------------------------------------------------------------------------------------------
# Step 8
# --------------------------------------------------------------------------------------------


def image_procrustes(
    uv_a: np.ndarray, uv_b: np.ndarray, valid: np.ndarray | None = None
) -> tuple[float, np.ndarray, float]:
    """Step 8: rotation angle (rad) and translation with ``b ~ Rot(angle) a + t``, and its rms (px).

    Least squares over lights valid in both sets (NaN rows dropped). Rigid in the image (no scale):
    Step 8 asks for identity "up to a rotation and/or translation"; the rms is what Step 8 drives
    to a minimum. Raises ValueError with fewer than 2 common lights.
    """
    a = np.asarray(uv_a, dtype=float)
    b = np.asarray(uv_b, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"point sets must both be n x 2, got {a.shape} and {b.shape}")
    ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool).reshape(-1)
    if ok.sum() < 2:
        raise ValueError(f"image_procrustes needs >= 2 common points, got {int(ok.sum())}")
    a, b = a[ok], b[ok]
    am, bm = a.mean(axis=0), b.mean(axis=0)
    ac, bc = a - am, b - bm
    # Closed-form 2-D Procrustes: the best angle aligns the summed dot and cross products.
    dot = np.sum(ac * bc)
    cross = np.sum(ac[:, 0] * bc[:, 1] - ac[:, 1] * bc[:, 0])
    angle = float(np.arctan2(cross, dot))
    c, s = np.cos(angle), np.sin(angle)
    Rot = np.array([[c, -s], [s, c]])
    t = bm - Rot @ am
    res = b - (a @ Rot.T + t)
    rms = float(np.sqrt(np.mean(np.sum(res**2, axis=1))))
    return angle, t, rms


# --------------------------------------------------------------------------------------------
# Port helpers
# --------------------------------------------------------------------------------------------


def pi_to_vector(Pi: np.ndarray, o: np.ndarray) -> np.ndarray:
    """Pack (Pi, o) as an 8-vector: Pi row-major, then o (for Drake vector ports)."""
    return np.concatenate([np.asarray(Pi, dtype=float).reshape(6), np.asarray(o, dtype=float).reshape(2)])


def vector_to_pi(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of pi_to_vector: 8-vector -> (Pi 2x3, o 2)."""
    v = np.asarray(v, dtype=float).reshape(8)
    return v[:6].reshape(2, 3).copy(), v[6:].copy()


def affine_residual(points: np.ndarray, uv: np.ndarray) -> float:
    """RMS (px) of the least-squares affine projection of the visible lights (Eq. 1): sub-pixel
    for a rigid set seen in weak perspective with the right identities; inf when undetermined."""
    A = np.asarray(points, float)
    q = np.asarray(uv, float)
    ok = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(A), axis=1)
    try:
        Pi, o = projection_matrix(A, q, ok)
    except DegenerateFrameError:
        return float("inf")
    return float(np.sqrt(np.mean(np.sum((A[ok] @ Pi.T + o - q[ok]) ** 2, axis=1))))


def consistent_identities(points: np.ndarray, uv: np.ndarray, uncertain: Sequence[int]) -> tuple[list[int], float]:
    """Order of the lights in `uncertain` that best agrees with the affine frame.

    When two lights have merged or been hidden together and reappear, their blobs can be taken
    by either identity. Property 1 decides: with the right identities one Π explains every light,
    with a swap it does not. Returns a permutation `perm` of `uncertain` (uv[uncertain] should be
    replaced by uv[perm]) and the residual (px RMS) of the best fit; the identity permutation when
    fewer than two are uncertain or fewer than 5 lights are visible (4 lights fit any Π)."""
    # A search over permutations, not a linear assignment (scipy's linear_sum_assignment): the cost
    # of giving a blob to a light is the residual of one Π fitted to all lights, so it depends on
    # the whole permutation; with 5 lights and two or more uncertain, the certain ones (<= 3) are
    # too few to fix Π first and score each pair alone. At most 5! = 120 small fits, only on the
    # rare frames after a merge or a joint occlusion.
    A = np.asarray(points, float)
    q = np.asarray(uv, float)
    unc = [int(i) for i in uncertain]
    ok = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(A), axis=1)
    if len(unc) < 2 or ok.sum() < 5 or not ok[unc].all():
        return list(unc), float("nan")
    best, best_r = list(unc), np.inf
    for perm in itertools.permutations(unc):
        trial = q.copy()
        trial[unc] = q[list(perm)]
        r = affine_residual(A, np.where(ok[:, None], trial, np.nan))
        if r < best_r - 1e-9:
            best, best_r = list(perm), r
    return best, best_r
