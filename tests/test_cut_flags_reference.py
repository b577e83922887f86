"""cut_flags tests each blob in Python floats (the numpy calls' overhead on a few blobs was most
of its cost): its flags must be those of the same tests written on whole arrays, NaN and inf
included, where np.minimum / np.maximum propagate NaN and Python's min / max would not."""

import numpy as np

from tanview_drake.vision import detection as D
from tanview_drake.vision.detection import Blobs, cut_flags


def array_flags(blobs: Blobs, max_bias_px: float, whole: np.ndarray | None) -> np.ndarray:
    """cut_flags' tests on whole arrays, as written before the per-blob form."""
    m = len(blobs)
    r = np.maximum(np.asarray(blobs.radii, float), 0.5)
    r2 = r**2
    max_aniso = D._ANISOTROPY_PER_BIAS * max_bias_px / r + D._RASTER_ANISOTROPY_PX2 / r2
    asym = np.asarray(blobs.asymmetry, float)
    raster = D._RASTER_ASYMMETRY_PX2 / r
    if m >= 3:
        cap = raster
        raster = np.minimum(D._RASTER_ASYMMETRY_SPREAD * np.median(asym), raster)
        if whole is not None:
            raster = np.where(whole, cap, raster)
    max_asym = D._ASYMMETRY_PER_BIAS * max_bias_px + raster
    small = r < D._MIN_RADIUS_VS_OTHERS * D._median_of_others(r) if m >= 2 else np.zeros(m, bool)
    fill = np.asarray(blobs.fill, float)
    fitted = np.asarray(blobs.shaded_fit, bool)
    blur = np.minimum(np.maximum(D._median_of_others((1.0 - fill) * r2), 0.0), D._MAX_BLUR_PX2) if m >= 3 else 0.0
    shifted = blobs.edge_shift > np.maximum(D._EDGE_SHIFT_PER_BIAS * max_bias_px, blobs.edge_spread)
    return (
        (asym > max_asym)
        | (blobs.anisotropy > max_aniso)
        | (fill < 1.0 - D._RASTER_FILL_DEFICIT_PX / r - blur / r2)
        | (blobs.solidity < 1.0 - D._RASTER_SOLIDITY_PX / r)
        | blobs.crowded
        | small
        | (blobs.occluder_edge & ~fitted & (np.count_nonzero(fitted) >= D._POINT_SAMPLED_LIGHTS))
        | (shifted & ~blobs.fxaa_fit)
        | blobs.fxaa_doubt
    )


def test_cut_flags_equal_the_array_tests_with_nan_and_inf() -> None:
    rng = np.random.default_rng(0)
    special = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0])
    differing, flagged, whole_flagged = 0, 0, 0
    with np.errstate(invalid="ignore"):
        for _ in range(3000):
            m = int(rng.integers(1, 8))

            def values(lo: float, hi: float, m: int = m) -> np.ndarray:
                v = rng.uniform(lo, hi, m)
                odd = rng.random(m) < 0.08
                v[odd] = rng.choice(special, int(odd.sum()))
                return v

            blobs = Blobs(
                np.zeros((m, 2)),
                np.ones(m, int),
                np.zeros(m, bool),
                radii=values(3.0, 10.0),
                anisotropy=values(0.0, 0.12),
                fill=values(0.95, 1.01),
                solidity=values(0.85, 1.0),
                crowded=rng.random(m) < 0.02,
                asymmetry=values(0.0, 0.12),
                shaded_fit=rng.random(m) < 0.3,
                occluder_edge=rng.random(m) < 0.1,
                edge_shift=values(0.0, 0.04),
                edge_spread=values(0.0, 0.05),
                fxaa_fit=rng.random(m) < 0.3,
                fxaa_doubt=rng.random(m) < 0.01,
            )
            whole = rng.random(m) < 0.5 if rng.random() < 0.5 else None
            bias = float(rng.choice([0.0, 0.05, 0.1]))
            got, want = cut_flags(blobs, bias, whole), array_flags(blobs, bias, whole)
            differing += not np.array_equal(got, want)
            flagged += int(got.sum())
            whole_flagged += int(got.sum()) if whole is not None else 0
    assert differing == 0
    # (Both kinds of answer, and the whole lights' cap, were asked about.)
    assert 0 < flagged < 3000 * 4
    assert whole_flagged > 0
