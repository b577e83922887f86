"""Surface geometry of a centred, axis-aligned ellipsoid sum (x_i / a_i)² = 1 (pure numpy).

The object is two ellipsoids (head and body), so everything ground truth says about the rim point
p, and what the light projector says about a light hidden behind the object, comes from here:
the outward normal and the shape operator (principal, Gaussian and normal curvatures), the
apparent-contour curvature of Koenderink's theorem (the prediction of Figure 1(b),(c)), and one
ray–ellipsoid intersection (silhouette discriminant, entry point, closest approach).

Points and directions are in the ellipsoid's centred frame unless a centre and rotation are given.
Nothing here knows about Drake.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = [
    "implicit",
    "normal",
    "radial_projection",
    "shape_operator",
    "principal_curvatures",
    "gaussian_curvature",
    "normal_curvature",
    "apparent_curvature",
    "image_curvature_px",
    "RayHit",
    "ray_intersection",
    "silhouette_discriminant",
]


def implicit(semi_axes: ArrayLike, x: np.ndarray) -> np.ndarray:
    """F(x) = sum (x_i / a_i)² - 1 over the last axis: < 0 inside, 0 on the surface."""
    return np.sum(np.square(np.asarray(x, float) / np.asarray(semi_axes, float)), axis=-1) - 1.0


def normal(semi_axes: ArrayLike, x: np.ndarray) -> np.ndarray:
    """Outward unit normal ∇F / |∇F| at the surface point x."""
    g = np.asarray(x, float) / np.square(np.asarray(semi_axes, float))
    return g / np.linalg.norm(g)


def radial_projection(semi_axes: ArrayLike, x: np.ndarray) -> np.ndarray:
    """The surface point on the ray from the centre through x (x scaled onto F = 0)."""
    a = np.asarray(semi_axes, float)
    u = np.asarray(x, float) / a
    return u / np.linalg.norm(u) * a


def shape_operator(semi_axes: ArrayLike, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, S): outward unit normal and shape operator at the surface point x.

    With g = D x (D = diag(1/a_i²), half the gradient), n = g / |g| and dn = P D P / |g| dx
    (P = I - n nᵀ): S = P D P / |g| is symmetric, maps the tangent plane to itself and is zero
    along n; its two non-zero eigenvalues are the principal curvatures (> 0: convex), and the
    normal curvature along a unit tangent v is vᵀ S v."""
    a = np.asarray(semi_axes, float)
    D = np.diag(1.0 / a**2)
    g = D @ np.asarray(x, float)
    gn = float(np.linalg.norm(g))
    n = g / gn
    P = np.eye(3) - np.outer(n, n)
    return n, P @ D @ P / gn


def principal_curvatures(semi_axes: ArrayLike, x: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
    """(k1, k2, d1, d2): principal curvatures (k1 >= k2) and their directions at x."""
    _, S = shape_operator(semi_axes, x)
    w, V = np.linalg.eigh(S)
    order = np.argsort(-np.abs(w))[:2]  # the third eigenvalue (along n) is 0
    (k1, d1), (k2, d2) = sorted(((w[i], V[:, i]) for i in order), key=lambda e: -e[0])
    return float(k1), float(k2), d1, d2


def gaussian_curvature(semi_axes: ArrayLike, x: np.ndarray) -> float:
    """K = 1 / (a² b² c² |D x|⁴) for the ellipsoid; equals k1 k2 of the shape operator."""
    a = np.asarray(semi_axes, float)
    g = np.asarray(x, float) / a**2
    return float(1.0 / (np.prod(a) ** 2 * np.dot(g, g) ** 2))


def normal_curvature(semi_axes: ArrayLike, x: np.ndarray, v: np.ndarray) -> float:
    """Normal curvature vᵀ S v along the tangent direction v (projected onto the tangent plane)."""
    n, S = shape_operator(semi_axes, x)
    v = np.asarray(v, float)
    v = v - n * n.dot(v)
    v = v / np.linalg.norm(v)
    return float(v @ S @ v)


def apparent_curvature(semi_axes: ArrayLike, x: np.ndarray, eye: np.ndarray) -> float:
    """Curvature (1/m, > 0 convex) of the apparent contour at the rim point x seen from `eye`:
    K / κ_n(v), v the line of sight (Koenderink). It is the curvature of the contour's image in a
    plane through x perpendicular to the line of sight, at x's distance; multiply by depth /
    focal length for pixels (`image_curvature_px`)."""
    x = np.asarray(x, float)
    return gaussian_curvature(semi_axes, x) / normal_curvature(semi_axes, x, x - np.asarray(eye, float))


def image_curvature_px(kappa_m: float, depth_m: float, focal_px: float) -> float:
    """κ[1/px] = κ[1/m] · Z / f: the image magnification at depth Z is f / Z px per metre."""
    return float(kappa_m) * float(depth_m) / float(focal_px)


@dataclass(frozen=True)
class RayHit:
    """Where the line origin + t·direction meets the ellipsoid (arrays over the rays' batch shape).

    discriminant: > 0 where the line pierces the ellipsoid, 0 where it grazes it (the
    silhouette), < 0 where it misses; t_near, t_far: the entry and exit parameters (NaN when it
    misses); t_closest: the parameter of the closest approach to the centre in the ellipsoid's
    unit-sphere coordinates (the midpoint of the chord; the grazing point when it grazes)."""

    discriminant: np.ndarray
    t_near: np.ndarray
    t_far: np.ndarray
    t_closest: np.ndarray


def ray_intersection(
    origin: np.ndarray,
    direction: np.ndarray,
    semi_axes: ArrayLike,
    centre: ArrayLike | None = None,
    R: np.ndarray | None = None,
) -> RayHit:
    """Intersection of the lines origin + t·direction (direction: (..., 3)) with the ellipsoid of
    `semi_axes` centred at `centre` with axes the columns of R (both optional: the centred,
    axis-aligned frame). In unit-sphere coordinates e = R^T (origin - centre) / a,
    d = R^T direction / a: |e + t d|² = 1, the reduced quadratic A t² + 2 b t + C = 0."""
    a = np.asarray(semi_axes, float)
    o = np.asarray(origin, float) - (0.0 if centre is None else np.asarray(centre, float))
    d = np.asarray(direction, float)
    if R is not None:
        R = np.asarray(R, float)
        o, d = o @ R, d @ R
    e, dd = o / a, d / a
    A = np.sum(dd * dd, axis=-1)
    b = dd @ e
    disc = b * b - A * (e @ e - 1.0)
    root = np.sqrt(np.where(disc > 0, disc, np.nan))
    return RayHit(disc, (-b - root) / A, (-b + root) / A, -b / A)


def silhouette_discriminant(semi_axes: ArrayLike, eye: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Ray–ellipsoid discriminant along rays eye + t d (centred frame): > 0 where the ray pierces
    the ellipsoid, 0 on its silhouette seen from `eye`."""
    return ray_intersection(eye, d, semi_axes).discriminant
