"""Step 1's centroid from the rim of a point-sampled shaded sphere (vision/detection.py,
``shaded_sphere_centres``; issue 10's res_320x240 row): on synthetic lights rendered as
RenderEngineGl renders them (each pixel the shading at its centre), the rim's centre beats the
coverage centroid; where the image is not that model (anti-aliased or flat discs, two lights
merged, a rim on one side) the coverage centroid is kept."""

import numpy as np
import pytest

from tanview_drake.vision.detection import detect_blobs, shaded_sphere_centres
from tanview_drake.vision.image_noise import add_image_noise

H, W = 240, 320


def point_sampled(centres, radii, gains, shape=(H, W), background=None) -> np.ndarray:
    """RGBA lights as a renderer without anti-aliasing draws an opaque Lambertian sphere lit from
    the camera: each pixel within it is min(255, gain * 255 * sqrt(1 - d^2 / R^2)) at its centre,
    the background elsewhere."""
    img = np.zeros(shape) if background is None else background.astype(float)
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
    for (cx, cy), r, a in zip(centres, radii, gains, strict=True):
        rho2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / r**2
        img = np.where(rho2 < 1.0, np.minimum(255.0, a * 255.0 * np.sqrt(np.clip(1.0 - rho2, 0.0, 1.0))), img)
    g = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return np.dstack([g, g, g, np.full(shape, 255, np.uint8)])


def scatter(rng: np.random.Generator, k: int, r_max: float) -> np.ndarray:
    """k random sub-pixel centres on a grid far enough apart that no two lights touch."""
    step = 2.0 * r_max + 8.0
    cols, rows = int((W - 2 * step) // step), int((H - 2 * step) // step)
    cells = rng.choice(cols * rows, size=k, replace=False)
    return np.column_stack([step + step * (cells % cols), step + step * (cells // cols)]) + rng.uniform(
        -2.0, 2.0, (k, 2)
    )


def errors(blobs, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per true light: the blob's centroid error, its coverage centroid's error, and whether fitted."""
    j = np.linalg.norm(blobs.coverage_centroids[:, None] - truth[None], axis=2).argmin(axis=0)
    return (
        np.linalg.norm(blobs.centroids[j] - truth, axis=1),
        np.linalg.norm(blobs.coverage_centroids[j] - truth, axis=1),
        blobs.shaded_fit[j],
    )


@pytest.mark.parametrize("noise", [0.0, 5.0, 8.0])
def test_point_sampled_lights_are_found_at_the_rim_centre(noise):
    """Lights of 3-10 px radius at random sub-pixel centres, saturating by 1.5-4x (a GL frame's
    lights saturate by ~3x): the centre is within a few hundredths of a pixel of the truth wherever
    it was fitted; lights of 6 px and more, whose saturated rim is wide enough, are nearly all
    fitted (noise of 4 stds at both ends thins the rim of the most saturated) and their error is a
    fraction of the coverage centroid's raster error; a small light
    whose rim falls between too few pixels keeps its centroid, so no light does worse."""
    rng = np.random.default_rng(int(noise) + 11)
    new, old, fitted, radius, edge = [], [], [], [], []
    for _ in range(16):
        radii = rng.uniform(3.0, 10.0) * rng.uniform(0.95, 1.05, 5)
        truth = scatter(rng, 5, radii.max())
        img = add_image_noise(point_sampled(truth, radii, rng.uniform(1.5, 4.0, 5)), noise, int(rng.integers(1 << 30)))
        b = detect_blobs(img)
        assert len(b) == 5
        e_new, e_old, f = errors(b, truth)
        new += list(e_new)
        old += list(e_old)
        fitted += list(f)
        radius += list(radii)
        edge += list(b.edge_fit[np.linalg.norm(b.coverage_centroids[:, None] - truth[None], axis=2).argmin(axis=0)])
    new, old, fitted, radius = map(np.asarray, (new, old, fitted, radius))
    bound = 0.01 if noise == 0 else 0.05
    assert fitted.any() and new[fitted].max() < bound, new[fitted].max()
    # Not fitted: the coverage centroid itself, or in a frame with fewer than two rim fits (taken
    # for anti-aliased) the centre of the blob's half-coverage circle, never far off.
    edge = np.asarray(edge)
    assert np.all(new[~fitted & ~edge] == old[~fitted & ~edge])
    assert not (edge & fitted).any() and (new[edge].max() if edge.any() else 0.0) < 0.2
    large = radius >= 6.0
    assert large.sum() >= 20 and fitted[large].mean() >= (0.9 if noise == 0 else 0.8), fitted[large].mean()
    assert np.sqrt(np.mean(new[large] ** 2)) < (0.3 if noise == 0 else 0.6) * np.sqrt(np.mean(old[large] ** 2))
    assert np.sqrt(np.mean(new**2)) < 0.8 * np.sqrt(np.mean(old**2))


def test_point_sampled_light_over_a_shaded_background():
    """The rim is read above the background under it (a light in front of the dim object)."""
    rng = np.random.default_rng(3)
    yy, xx = np.mgrid[0:H, 0:W]
    bg = np.clip(30 + 0.2 * (xx - 100) + 0.1 * yy, 0, 90)
    truth = scatter(rng, 5, 7.0)
    b = detect_blobs(point_sampled(truth, rng.uniform(5.0, 7.0, 5), rng.uniform(2.0, 3.5, 5), background=bg))
    e_new, e_old, f = errors(b, truth)
    assert f.sum() >= 4, f
    assert e_new[f].max() < 0.03 and e_new.max() <= e_old.max(), (e_new, e_old)


def supersampled(centres, radii, shaded: bool, ss: int = 8) -> np.ndarray:
    """Lights whose pixels integrate their area (anti-aliased, as VTK's and a real sensor's)."""
    img = np.zeros((H * ss, W * ss))
    yy, xx = (np.mgrid[0 : H * ss, 0 : W * ss] + 0.5) / ss - 0.5
    for (cx, cy), r in zip(centres, radii, strict=True):
        rho2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / r**2
        val = np.minimum(255.0, 3.0 * 255.0 * np.sqrt(np.clip(1 - rho2, 0, 1))) if shaded else np.full_like(rho2, 255.0)
        img = np.maximum(img, np.where(rho2 < 1.0, val, 0.0))
    g = np.clip(np.rint(img.reshape(H, ss, W, ss).mean(axis=(1, 3))), 0, 255).astype(np.uint8)
    return np.dstack([g, g, g, np.full((H, W), 255, np.uint8)])


@pytest.mark.parametrize("shaded", [True, False])
def test_anti_aliased_lights_are_found_at_their_outline_centre(shaded):
    """Not the model (each pixel's value is its covered area, not its centre's shading): no rim
    fit; the frame is anti-aliased, and the centre is that of the circle through the half-coverage
    contour, as exact there as the coverage centroid (both within 0.02 px), one circle."""
    rng = np.random.default_rng(7 + shaded)
    truth = scatter(rng, 5, 9.0)
    b = detect_blobs(supersampled(truth, rng.uniform(4.0, 9.0, 5), shaded))
    assert len(b) == 5
    assert not b.shaded_fit.any() and b.edge_fit.all()
    new, old, _ = errors(b, truth)
    assert new.max() < 0.02 and old.max() < 0.02, (new, old)
    # A whole outline is one circle: the robust fit does not move off the plain one (the cut test).
    assert np.all(b.edge_shift <= np.maximum(0.02, b.edge_spread)), (b.edge_shift, b.edge_spread)


def test_two_merged_lights_are_not_fitted_as_one():
    """Two point-sampled lights merged into one blob: one sphere's rim cannot explain it, and the
    merged-pair measurement (tracking rule 9) needs the union's coverage centroid."""
    truth = np.array([[150.3, 120.6], [157.1, 122.2], [60.4, 60.7]])
    b = detect_blobs(point_sampled(truth, [5.0, 5.1, 5.0], [3.0, 3.0, 3.0]))
    assert len(b) == 2
    merged = int(np.argmax(b.areas))
    assert not b.shaded_fit[merged]
    assert b.shaded_fit[1 - merged]


def test_a_rim_seen_on_one_side_only_is_not_fitted():
    """Rim pixels along one short arc leave the centre undetermined across it: refused by the
    fit's standard error, whatever its residual."""
    c, R, a = np.array([0.3, -0.2]), 6.0, 3.0 * 255.0
    th = np.linspace(-0.3, 0.3, 8)
    x, y = c[0] + (R - 0.1) * np.cos(th), c[1] + (R - 0.1) * np.sin(th)
    v = a * np.sqrt(1.0 - ((x - c[0]) ** 2 + (y - c[1]) ** 2) / R**2)
    centres, fitted = shaded_sphere_centres(x, y, v, np.zeros(8, int), np.zeros((1, 2)), np.array([R]), np.zeros(1))
    assert not fitted[0] and np.array_equal(centres, np.zeros((1, 2)))
    # The same rim all round is fitted, to its centre.
    th = np.linspace(0.0, 2.0 * np.pi, 9)[:-1] + 0.1
    x, y = c[0] + (R - 0.1 * (1 + np.sin(3 * th))) * np.cos(th), c[1] + (R - 0.1 * (1 + np.sin(3 * th))) * np.sin(th)
    v = a * np.sqrt(1.0 - ((x - c[0]) ** 2 + (y - c[1]) ** 2) / R**2)
    centres, fitted = shaded_sphere_centres(x, y, v, np.zeros(8, int), np.zeros((1, 2)), np.array([R]), np.zeros(1))
    assert fitted[0] and np.linalg.norm(centres[0] - c) < 1e-6


@pytest.mark.parametrize("bite_px", [0.8, 1.2, 1.6, 2.0])
def test_a_light_the_rod_bites_into_is_cut_or_fitted(bite_px):
    """A green occluder in front of a point-sampled light, over its edge at full brightness (the
    rod across light 2 in Step 2's sweep at 320x240): the coverage centroid is biased by the bite,
    so the light is either fitted from the rim it still shows (then within a few hundredths of a
    pixel) or flagged cut; no other light has an occluder's edge."""
    from tanview_drake.vision.detection import cut_flags

    rng = np.random.default_rng(int(10 * bite_px))
    for _ in range(8):
        radii = rng.uniform(4.2, 5.0, 5)
        truth = scatter(rng, 5, radii.max())
        img = point_sampled(truth, radii, np.full(5, 3.0))
        yy, xx = np.mgrid[0:H, 0:W]
        cx, cy = truth[2]
        # a tilted band over the light's left edge, wide enough to leave no sliver beyond it
        s = (xx - (cx - radii[2] + bite_px)) + 0.4 * (yy - cy)
        band = (s < 0.0) & (s > -radii[2]) & (np.abs(yy - cy) < 2.0 * radii[2])
        img[band] = (20, 200, 20, 255)
        b = detect_blobs(img)
        e_new, e_old, f = errors(b, truth)
        near = np.linalg.norm(b.coverage_centroids[:, None] - truth[None], axis=2).argmin(axis=0)
        cut = cut_flags(b)
        assert cut[near[2]] or (f[2] and e_new[2] < 0.03), (cut, f, e_new, e_old)
        assert not b.occluder_edge[near[[0, 1, 3, 4]]].any()  # the others' edges are their own
