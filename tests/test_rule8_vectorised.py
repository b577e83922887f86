"""Rule 8 (mis-tracked lights) computed for every light at once gives what the per-light rule gives:
the leave-one-out speed ratio and medians of each light against the others not yet doubted, on
scenes with a reflection on one light, at rest and along a speed profile."""

import numpy as np
import pytest

from tanview_drake.vision.tracking import (
    MISTRACK_RADII,
    PROFILE_FIT,
    REST_RADII_PER_FRAME,
    _mistracked,
    _none_beyond,
    _others_medians,
)


def mistracked_per_light(
    v: np.ndarray, profile: np.ndarray, radius_px: float, still_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """The rule as it was written before (one light at a time, np.median of the others)."""
    k = v.shape[0]
    out, expected = np.zeros(k, bool), v.copy()
    if k < 3 or not np.isfinite(radius_px):
        return out, expected

    def others(i: int) -> np.ndarray:
        return ~out & (np.arange(k) != i)

    def motion_without(i: int) -> np.ndarray:
        o = others(i)
        den = float(np.sum(profile[o] ** 2))
        if den >= o.sum() * (REST_RADII_PER_FRAME * radius_px) ** 2:
            return float(np.clip(np.sum(v[o] * profile[o]) / den, -3.0, 3.0)) * profile[i]
        if float(np.median(np.hypot(*v[o].T))) > still_px:
            return np.full(2, np.nan)
        return np.median(v[o], axis=0)

    def deviation(i: int) -> float:
        e_i = motion_without(i)
        if not np.all(np.isfinite(e_i)):
            return 0.0
        return float(np.hypot(*(v[i] - e_i))) / max(MISTRACK_RADII * radius_px, PROFILE_FIT * float(np.hypot(*v[i])))

    while out.sum() < (k - 1) // 2:
        dev = np.array([deviation(i) if not out[i] else 0.0 for i in range(k)])
        beyond = np.flatnonzero(dev > 1.0)
        if not beyond.size:
            break
        spread = np.zeros(beyond.size)
        for a, i in enumerate(beyond):
            out[i] = True
            spread[a] = max((deviation(j) for j in np.flatnonzero(~out)), default=0.0)
            out[i] = False
        out[beyond[int(np.argmin(spread))]] = True
    for i in np.flatnonzero(out):
        expected[i] = np.nan_to_num(motion_without(i))
    return out, expected


def scenes() -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, velocities, profiles) of k tracked lights: a reflection on light 2 at rest (no
    profile), along a profile, two reflections among seven, and a camera bump (all move)."""
    rng = np.random.default_rng(3)
    out = []
    for k in (3, 4, 5, 6, 7):
        jitter = rng.normal(scale=0.02, size=(k, 2))
        rest = jitter.copy()
        rest[2] += (2.5, -1.0)
        out.append((f"rest_{k}", rest, np.zeros((k, 2))))
        prof = rng.normal(scale=3.0, size=(k, 2))
        moving = 0.8 * prof + jitter
        moving[2] += (3.0, 2.0)
        out.append((f"profile_{k}", moving, prof))
        bump = jitter + (6.0, -4.0)
        out.append((f"bump_{k}", bump, np.zeros((k, 2))))
        # At rest after a motion (a profile known, the lights still), with and without a jump.
        out.append((f"still_{k}", jitter.copy(), prof))
        jump = jitter.copy()
        jump[1] += (2.5, 1.5)
        out.append((f"still_jump_{k}", jump, prof))
    two = rng.normal(scale=0.02, size=(7, 2))
    two[[1, 5]] += [(3.0, 0.0), (0.0, -4.0)]
    out.append(("two_of_7", two, np.zeros((7, 2))))
    return out


@pytest.mark.parametrize("name,v,profile", scenes(), ids=[s[0] for s in scenes()])
def test_vectorised_rule8_equals_per_light(name: str, v: np.ndarray, profile: np.ndarray) -> None:
    radius, still = 4.5, 0.05 * 4.5
    out, expected = _mistracked(v, profile, radius, still)
    out_ref, expected_ref = mistracked_per_light(v, profile, radius, still)
    np.testing.assert_array_equal(out, out_ref)
    np.testing.assert_allclose(expected, expected_ref, rtol=0, atol=1e-12)


def test_reflection_doubted() -> None:
    """The outlier of the scenes is the light doubted (so the equality above is not of two
    rules that doubt nothing)."""
    s = {name: (v, prof) for name, v, prof in scenes()}
    for name in ("rest_5", "profile_5", "rest_3"):
        out, _ = _mistracked(*s[name], 4.5, 0.05 * 4.5)
        assert np.flatnonzero(out).tolist() == [2], name
    out, _ = _mistracked(*s["two_of_7"], 4.5, 0.05 * 4.5)
    assert np.flatnonzero(out).tolist() == [1, 5]
    out, _ = _mistracked(*s["bump_5"], 4.5, 0.05 * 4.5)
    assert not out.any()
    out, _ = _mistracked(*s["still_jump_5"], 4.5, 0.05 * 4.5)
    assert np.flatnonzero(out).tolist() == [1]
    assert not _mistracked(*s["still_5"], 4.5, 0.05 * 4.5)[0].any()


def test_others_medians_equal_np_median() -> None:
    rng = np.random.default_rng(0)
    for k in range(1, 8):
        a = rng.normal(size=(k, 2))
        mask = rng.random((k, k)) < 0.6
        med = _others_medians(a, mask)
        for i in range(k):
            if mask[i].any():
                np.testing.assert_array_equal(med[i], np.median(a[mask[i]], axis=0))
            else:
                assert np.isnan(med[i]).all()


def test_shortcut_only_where_nothing_is_doubted() -> None:
    """The bound that skips the leave-one-out fits (_none_beyond) holds only where the per-light
    rule doubts no light, over random scenes of every scale from rest to fast motion."""
    rng = np.random.default_rng(7)
    skipped = 0
    for _ in range(600):
        k = int(rng.integers(3, 8))
        radius = float(rng.uniform(2.0, 12.0))
        prof = rng.normal(scale=10 ** rng.uniform(-3, 1), size=(k, 2)) * (rng.random() < 0.7)
        v = rng.uniform(-0.5, 1.0) * prof + rng.normal(scale=10 ** rng.uniform(-3, 0.5), size=(k, 2))
        if _none_beyond(v, prof, radius):
            skipped += 1
            assert not mistracked_per_light(v, prof, radius, 0.05 * radius)[0].any()
    assert skipped > 50
