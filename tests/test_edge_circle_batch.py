"""Step 1's robust circle through each light's half-coverage outline (vision/detection.py,
``edge_circle_centres``, issue 10) is fitted for every light of a frame at once: each light's
result must be the one it gets fitted alone, whatever the other lights are (their number of
points, a cut, too few points to fit)."""

import numpy as np

from tanview_drake.vision.detection import edge_circle_centres


def outline(rng: np.random.Generator, centre: np.ndarray, radius: float, n: int, cut: float) -> np.ndarray:
    """n points of a circle, rough by 0.1 px, an arc of ``cut`` radians pulled a pixel inside."""
    t = np.sort(rng.uniform(0.0, 2.0 * np.pi, n))
    r = radius + rng.normal(0.0, 0.1, n) - np.where(t < cut, 1.0, 0.0)
    return centre + np.column_stack([r * np.cos(t), r * np.sin(t)])


def test_batched_fit_equals_each_light_fitted_alone():
    rng = np.random.default_rng(3)
    for _ in range(20):
        m = int(rng.integers(1, 8))
        radii = rng.uniform(3.0, 12.0, m)
        centres = rng.uniform(20.0, 300.0, (m, 2))
        # Point counts from too few to fit (a light with fewer than eight) to a large light's.
        counts = [int(rng.integers(3, 12)) if rng.random() < 0.15 else int(8 * r) for r in radii]
        cuts = np.where(rng.random(m) < 0.3, rng.uniform(0.3, 2.5, m), 0.0)
        pts = [outline(rng, c, r, k, cut) for c, r, k, cut in zip(centres, radii, counts, cuts, strict=True)]
        coverage = centres + rng.normal(0.0, 0.1, (m, 2))
        noise = np.where(rng.random(m) < 0.5, rng.uniform(0.0, 0.1, m), 0.0)
        xy = np.concatenate(pts)
        blob = np.repeat(np.arange(m), counts)
        batch = edge_circle_centres(xy[:, 0], xy[:, 1], blob, coverage, radii, noise)
        assert batch[0].shape == (m, 2) and all(a.shape == (m,) for a in batch[1:])
        for j in range(m):
            one = slice(j, j + 1)
            alone = edge_circle_centres(
                pts[j][:, 0], pts[j][:, 1], np.zeros(counts[j], int), coverage[one], radii[one], noise[one]
            )
            assert batch[1][j] == alone[1][0]
            np.testing.assert_allclose(batch[0][j], alone[0][0], rtol=0.0, atol=1e-7)
            np.testing.assert_allclose([batch[2][j], batch[3][j]], [alone[2][0], alone[3][0]], rtol=0.0, atol=1e-7)


def test_a_whole_light_is_fitted_and_a_cut_one_shifted():
    """The batch is not vacuous: a whole outline is fitted at its centre with no shift, a cut one
    is fitted off the plain fit by the cut (what cut_flags reads)."""
    rng = np.random.default_rng(4)
    c = np.array([[50.3, 60.7], [120.2, 80.9]])
    pts = [outline(rng, c[0], 8.0, 64, 0.0), outline(rng, c[1], 8.0, 64, 1.5)]
    xy = np.concatenate(pts)
    centres, fitted, shift, _ = edge_circle_centres(
        xy[:, 0], xy[:, 1], np.repeat([0, 1], 64), c, np.array([8.0, 8.0]), np.zeros(2)
    )
    assert fitted.all()
    assert np.linalg.norm(centres[0] - c[0]) < 0.05 and shift[0] < 0.05
    assert shift[1] > 0.1
