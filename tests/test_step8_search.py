"""Step 8's joint-4 search (core/restore_view.py) on synthetic Procrustes residual curves."""

import numpy as np
import pytest

from tanview_drake.core.restore_view import SearchParams, next_probe, parabola_vertex, rms_spread

D = np.deg2rad
LO, HI = D(-109.5), D(169.5)  # the PUMA's joint-4 limits less the supervisor's margin
P = SearchParams(first_step=D(5.0), max_step=D(40.0), growth=3.0, rms_tolerance=0.05, max_probes=12)


def hyperbola(q_star, slope_px_per_deg=1.5, floor_px=0.2):
    """rms of a residual vector linear in the joint-4 error with a floor: rms² is a parabola."""
    return lambda q: float(np.hypot(slope_px_per_deg * np.degrees(q - q_star), floor_px))


def search(residual, q_start=0.0, lo=LO, hi=HI, params=P):
    probes = [(q_start, residual(q_start))]
    for _ in range(params.max_probes + 1):
        step = next_probe(probes, lo, hi, params)
        if step.kind != "probe":
            return step, probes
        assert lo <= step.q4 <= hi  # never past a limit
        probes.append((step.q4, residual(step.q4)))
    raise AssertionError("the search neither finished nor failed")


def travel(probes, final):
    path = [q for q, _ in probes] + [final]
    return float(np.sum(np.abs(np.diff(path))))


@pytest.mark.parametrize("q_star_deg", [-8.8, 3.0, 17.0, -33.0])
def test_minimum_inside_is_found_with_little_motion(q_star_deg):
    q_star = D(q_star_deg)
    step, probes = search(hyperbola(q_star))
    assert step.kind == "done", step.reason
    rms = hyperbola(q_star)
    assert rms(step.q4) - rms(q_star) < P.rms_tolerance  # the restored view as good as the minimum's
    assert len(probes) <= 6
    # a sweep over +/-40 deg and back moves joint 4 160 deg; the search a small multiple of |q*|
    assert travel(probes, step.q4) < 3 * abs(q_star) + 4 * P.first_step


def test_minimum_beyond_the_initial_bracket_is_reached_by_expanding():
    """Where the old fixed +/-40 deg sweep found its minimum at the edge (doll side, bunny head)."""
    q_star = D(63.0)
    rms = hyperbola(q_star)
    step, probes = search(rms)
    assert step.kind == "done", step.reason
    assert step.q4 == pytest.approx(q_star, abs=D(0.1))
    steps = np.abs(np.diff([q for q, _ in probes]))
    assert np.all(steps <= P.max_step + 1e-12)  # no single move longer than step8_range


def test_a_residual_that_is_not_a_parabola_far_out():
    """rms that saturates away from the minimum (lights' motion is a sine of joint 4): the search
    still converges where the residual is least."""
    q_star = D(-21.0)

    def rms(q):
        return 0.15 + 60.0 * np.sin(min(abs(q - q_star), 1.2) / 2) ** 2 + 20 * abs(np.sin((q - q_star) / 2))

    step, probes = search(rms)
    assert step.kind == "done", step.reason
    assert step.q4 == pytest.approx(q_star, abs=D(0.2))


def test_minimum_beyond_the_limit_fails_with_the_reason():
    q_star = D(185.0)  # past joint 4's upper limit: rms still falls there
    step, probes = search(hyperbola(q_star), q_start=D(150.0))
    assert step.kind == "failed"
    assert "joint 4's limit" in step.reason and "no minimum inside the joint-4 limits" in step.reason
    assert max(q for q, _ in probes) == pytest.approx(HI)  # it went to the limit, not past it


def test_minimum_close_inside_the_limit_is_not_a_failure():
    q_star = HI - D(1.0)
    step, _ = search(hyperbola(q_star), q_start=HI - D(20.0))
    assert step.kind == "done", step.reason
    assert step.q4 == pytest.approx(q_star, abs=D(0.1))


def test_start_at_the_limit_probes_the_other_way():
    step = next_probe([(LO, 3.0)], LO, HI, P, direction=-1.0)
    assert step.kind == "probe" and step.q4 == pytest.approx(LO + P.first_step)


def test_lights_lost_past_a_probe_bound_the_search():
    """+inf marks a pose where t0's lights were not all tracked: the search stays on the near side
    and fails, naming why, when the residual still falls there."""
    q_star, q_lost = D(30.0), D(12.0)
    base = hyperbola(q_star)

    def rms(q):
        return float("inf") if q >= q_lost else base(q)

    step, probes = search(rms)
    assert step.kind == "failed"
    assert "t0's lights are all tracked" in step.reason
    assert sum(np.isinf(r) for _, r in probes) >= 1


def test_noise_does_not_stop_the_search_short():
    rng = np.random.default_rng(5)
    q_star = D(-8.8)
    base = hyperbola(q_star)
    step, _ = search(lambda q: base(q) + rng.normal(0.0, 0.005))
    assert step.kind == "done"
    assert step.q4 == pytest.approx(q_star, abs=D(0.1))


def test_parabola_vertex():
    q = np.array([1.0, 2.0, 4.0])
    v = parabola_vertex(q, 3.0 * (q - 2.5) ** 2 + 0.7)
    assert v == pytest.approx((2.5, 0.7))
    assert parabola_vertex(q, -((q - 2.5) ** 2)) is None  # a maximum says nothing
    assert parabola_vertex(q, 2 * q) is None  # nor does a line


# x02_small_lights (lights of 2.7 px radius, VTK): the probes as measured, (q4 deg, rms px); at
# -8.748 deg two of the lights were flagged at rest, though tracked 0.2 deg either side of it.
X02_PROBES = [(0.0, 11.8548), (5.0, 18.0877), (-8.9600, 0.3253), (-10.0800, 2.0327), (-8.5797, 0.2749)]
X02_LOST = -8.7482


def test_a_pose_lost_between_two_tracked_probes_bounds_nothing():
    """x02_small_lights failed here: the lost pose between the two best probes was taken for the
    edge of a region where the lights are lost, the best probe next to it for a residual still
    falling there. Lights tracked on both sides of it: the search goes on, and never probes the
    lost pose again."""
    probes = [(D(q), r) for q, r in X02_PROBES] + [(D(X02_LOST), float("inf"))]
    step = next_probe(probes, LO, HI, P, n_lights=5)
    assert step.kind != "failed", step.reason
    assert abs(step.q4 - D(X02_LOST)) > D(0.05)  # not the pose where the lights were lost
    assert D(-8.96) < step.q4 < D(-8.5)  # inside the bracket of the tracked probes


def test_the_stopping_rule_follows_the_residuals_floor():
    """Small lights leave a higher floor, with raster error that changes from pose to pose: the
    search stops where a probe can no longer tell the rms apart from its own spread, within
    that spread of the minimum's rms, and in no more probes than on a clean floor."""
    q_star = D(-8.7)
    for floor in (0.05, 0.3, 1.0):
        base = hyperbola(q_star, floor_px=floor)
        ripple = 0.15 * floor  # raster error, a fraction of the floor it makes, 0.15 deg across

        def rms(q, base=base, ripple=ripple):
            return base(q) + ripple * np.sin(np.degrees(q) / 0.05)

        probes = [(0.0, rms(0.0))]
        for _ in range(P.max_probes + 1):
            step = next_probe(probes, LO, HI, P, n_lights=5)
            if step.kind != "probe":
                break
            probes.append((step.q4, rms(step.q4)))
        assert step.kind == "done", step.reason
        assert base(step.q4) - floor <= rms_spread(floor, 5) + ripple
        assert len(probes) <= 7


def test_rms_spread_of_the_procrustes_residual():
    rng = np.random.default_rng(0)
    n, sigma = 5, 0.2
    from tanview_drake.core.affine import image_procrustes

    uv = rng.uniform(0, 300, (n, 2))
    rms = np.array([image_procrustes(uv + rng.normal(0, sigma, (n, 2)), uv)[2] for _ in range(4000)])
    assert np.std(rms) == pytest.approx(rms_spread(np.mean(rms), n), rel=0.15)


def test_a_floor_flatter_than_the_lights_can_tell_ends_the_search():
    """s21_lights_facing_plane (six lights nearly in a plane facing the camera, turned by joint 4
    nearly as an image rotation): the rms falls from 0.51 px to 0.11 px over 5.7 deg, then by
    thousandths. From its probes as measured, the search ends at the best one, where the last
    step gained less than the rms's spread, instead of creeping on by hundredths of a degree
    until its probe budget failed (12 probes, "no Procrustes minimum bracketed")."""
    s21 = [(0.0, 0.5127), (5.0, 1.5147), (-2.5585, 0.2445), (-2.8783, 0.2183), (-3.8377, 0.1646)]
    s21 += [(-4.2667, 0.1394), (-5.5537, 0.1105), (-5.7145, 0.1102)]
    probes = [(D(q), r) for q, r in s21]
    step = next_probe(probes, LO, HI, P, n_lights=6)
    assert step.kind == "done", step.reason
    assert step.q4 == pytest.approx(D(-5.7145))
    # Still falling by more than the spread: the search steps on.
    step = next_probe(probes[:6], LO, HI, P, n_lights=6)
    assert step.kind == "probe" and step.q4 < D(-4.2667)
