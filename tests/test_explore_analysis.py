"""The pieces of the explore analysis without a run: the conic point with a given tangent, the
exclusion rules, the per-sample records, the view choice and triangulation of p, the summary and
the figures (drawn from JSON-ready data, never through pyplot)."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from tanview_drake.core import affine
from tanview_drake.evaluation import explore as ev
from tanview_drake.experiments import explore, outputs
from tanview_drake.vision import contour
from tanview_drake.vision import contour_measures as measures
from tanview_drake.vision import contour_point as tangent
from tanview_drake.viz import explore_figures


def ellipse_contour(centre=(200.3, 150.6), a=60.0, b=35.0, rot_deg=20.0, n=1500):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = np.radians(rot_deg)
    x, y = a * np.cos(t), b * np.sin(t)
    return np.column_stack([centre[0] + np.cos(r) * x - np.sin(r) * y, centre[1] + np.sin(r) * x + np.cos(r) * y])


@pytest.mark.parametrize("angle", [0.0, 30.0, -55.0, 89.0])
def test_conic_point_with_angle_is_exact_on_an_exact_conic(angle):
    c = ellipse_contour()
    for guess in contour.tangent_angle_crossings(c, angle, 15.0):
        p, ok = measures.conic_point_with_angle(c, guess, angle, 45.0)
        assert ok and np.linalg.norm(p - guess) < 1.0
        fit = tangent.fit_conic(c, p, 45.0)
        assert np.linalg.norm(fit.point - p) < 1e-6
        assert abs((fit.angle_deg - angle + 90.0) % 180.0 - 90.0) < 1e-6


LIMITS = ev.ExclusionLimits(occluder_px=3.0, border_px=3.0, residual_px=0.3, half_arc_px=45.0)


def _at(**kw):
    base = dict(
        distance_px=0.1,
        foot=np.zeros(2),
        tangent_deg=0.0,
        curvature=0.02,
        conic_residual_px=0.1,
        smooth=True,
        occluder_px=50.0,
        border_px=50.0,
    )
    return measures.ContourAt(**{**base, **kw})


def test_exclusion_rules_in_order_of_cause():
    assert ev.exclusion(_at(), LIMITS) is None
    assert ev.exclusion(_at(occluder_px=2.0, border_px=1.0), LIMITS) is ev.Exclusion.OCCLUDED
    assert ev.exclusion(_at(border_px=1.0, conic_residual_px=1.0), LIMITS) is ev.Exclusion.AT_BORDER
    assert ev.exclusion(_at(curvature=float("nan")), LIMITS) is ev.Exclusion.BAD_FIT
    assert ev.exclusion(_at(conic_residual_px=0.5, smooth=False), LIMITS) is ev.Exclusion.BAD_FIT
    assert ev.exclusion(_at(smooth=False), LIMITS) is ev.Exclusion.NOT_SMOOTH
    rules = ev.Exclusion.rules(LIMITS)
    assert set(rules) == {e.label for e in ev.Exclusion} and len(rules) == len(ev.Exclusion)
    assert "3.0 px" in rules[ev.Exclusion.OCCLUDED.label] and "0.30 px" in rules[ev.Exclusion.BAD_FIT.label]


def _truth(contour_px=None):
    return ev.TruthAt(0.0, np.zeros(2), 0.02, 20.0, 1.0, contour_px)


def _contour_from_curvature(kappa, step=0.5, half=60.0):
    """A plane curve through 0 with tangent along x there, from its curvature κ(s) per arc length."""
    s = np.arange(-half, half + step / 2, step)
    k = kappa(s)
    i0 = int(np.argmin(np.abs(s)))

    def integral(f):
        a = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * step)])
        return a - a[i0]

    th = integral(k)
    return np.column_stack([integral(np.cos(th)), integral(np.sin(th))])


def test_mesh_prediction_is_the_arc_curvature_over_the_measured_arc_and_refused_where_not_smooth():
    """A mesh's predicted curvature is the circle fitted to its silhouette over the arc the
    measurement used: where the contour's curvature drops within the arc on one side of p (the
    bunny's back) that fit is below the curvature at p, to which it tends as the arc shrinks;
    where the silhouette has a step (another part crossing) there is no prediction."""
    k0 = 0.03
    flattening = _contour_from_curvature(lambda s: np.where(s < 0, k0 * (0.4 + 0.6 * np.exp(-((s / 8.0) ** 2))), k0))
    t = _truth(flattening)
    near, far = (ev.predicted_curvature(t, h, LIMITS) for h in (4.0, 40.0))
    assert near == pytest.approx(k0, rel=0.03) and far < 0.9 * k0 and np.isfinite(far)
    assert ev.predicted_curvature(_truth(), 40.0, LIMITS) == 0.02  # an ellipsoid: K / κ_n over any arc
    stepped = flattening.copy()
    stepped[stepped[:, 0] > 10, 1] += 15.0
    assert np.isnan(ev.predicted_curvature(_truth(stepped), 25.0, LIMITS))
    assert "mesh" in ev.Exclusion.rules(LIMITS)[ev.Exclusion.MESH_NOT_SMOOTH.label]


def test_arc_curvature_is_robust_to_sub_pixel_wiggles_of_a_contour_that_is_not_a_conic():
    """On a contour whose curvature changes along the arc (not a conic), an edge wiggle of a
    third of a pixel (a binary edge's staircase) moves the conic's curvature at p by far more than
    the circle's mean curvature over the same arc, which stays within a few per cent of the
    noise-free one: the measurement explore compares with a mesh's prediction."""
    k0 = 0.03
    clean = _contour_from_curvature(lambda s: k0 * (1.0 + 0.5 * np.tanh(s / 10.0)), half=40.0)
    tangent_dir = np.gradient(clean, axis=0)
    normal = np.column_stack([-tangent_dir[:, 1], tangent_dir[:, 0]]) / np.linalg.norm(tangent_dir, axis=1)[:, None]
    ref = measures.circle_curvature(measures.arc_around(clean, np.zeros(2), 25.0, closed=False))[0]
    conic_spread, circle_spread = [], []
    for phase in np.linspace(0.0, 2.0 * np.pi, 6, endpoint=False):
        s = np.arange(len(clean)) * 0.5
        wiggly = clean + (0.33 * np.sin(2.0 * np.pi * s / 14.0 + phase))[:, None] * normal
        arc = measures.arc_around(wiggly, np.zeros(2), 25.0, closed=False)
        circle_spread.append(measures.circle_curvature(arc)[0] / ref - 1.0)
        conic_spread.append(tangent.fit_conic(arc, np.zeros(2), 25.0).curvature / k0 - 1.0)
    assert max(np.abs(circle_spread)) < 0.05
    assert max(np.abs(conic_spread)) > 2.0 * max(np.abs(circle_spread))
    closed = ellipse_contour()
    k_arc, resid = measures.circle_curvature(measures.arc_around(closed, closed[0], 10.0))
    assert resid < 0.05 and np.isfinite(k_arc)


def test_explore_verdict_holds_a_mesh_object_to_20_percent_and_ellipsoids_to_10():
    from tanview_drake.experiments import public

    def check(part):
        data = {
            "converged": True,
            "p_object": {"part": part},
            "summary": {"max_rim_angle_deg": 0.1, "curvature_error": {"max_abs_rel": 0.15, "median_abs_rel": 0.05}},
        }
        v = public.explore_verdict(data, 0.0)
        return next(c for c in v["checks"] if c["name"].startswith("curvature error vs prediction (max)"))

    assert check("mesh")["passed"] is True and "20" in check("mesh")["target"]
    assert check("head")["passed"] is False and "10" in check("head")["target"]


def test_records_mark_their_evaluation_only_fields_once():
    fields = ev.evaluation_only_fields()
    assert {"rim_angle_deg", "predicted_curvature_per_px", "p_true_px", "p_pred_error_px"} <= set(fields)
    assert "silhouette_distance_px" not in fields and "contour_curvature_per_px" not in fields
    rec = ev.SampleRecord("tangential", 1.0, 2.0, None, 5, None, excluded=ev.Exclusion.NOT_SMOOTH)
    d = rec.as_dict()
    assert d["excluded"] == "contour not smooth there" and set(fields) <= set(d)
    json.dumps(outputs._jsonable(d))


def _sample(theta_deg, Pi, o, A, lights=5):
    return ev.ImageSample(
        k=0,
        t=theta_deg,
        phase="tangential",
        q=np.zeros(6),
        turntable_deg=theta_deg,
        comparison_deg=None,
        uv=np.zeros((5, 2)),
        valid=np.arange(5) < lights,
        shape=(240, 320, 4),
        Pi=Pi,
        o=o,
        contour=ellipse_contour(),
        tracked_px=affine.project_affine(Pi, o, A),
    )


def test_views_prefer_every_light_and_triangulate_p(monkeypatch):
    A = np.array([0.2, -0.4, 0.9])
    samples = []
    for th in (-41.0, -40.0, -1.0, 0.5, 39.0, 10.0):
        r = np.radians(th)
        Pi = 100.0 * np.array([[np.cos(r), 0.0, np.sin(r)], [0.0, 1.0, 0.1]])
        samples.append(_sample(th, Pi, np.array([160.0, 120.0]), A, lights=4 if th == -40.0 else 5))
    params = explore.ExploreParams()
    monkeypatch.setattr(ev, "measure_at", lambda r, at, spec, limits: (None, None))  # every contour clean
    views = ev.choose_views(samples, 60.0, params, tangent.TangentSpec(), LIMITS, 5)
    assert [v.turntable_deg for v in views] == [0.5, -41.0, 39.0]  # -40 has a light hidden
    A_hat, report = ev.triangulate_p(views, params, 60.0)
    assert np.allclose(A_hat, A) and report["triangulation_rms_px"] < 1e-9
    A_none, report = ev.triangulate_p(views[:1], params, 60.0)
    assert A_none is None and "need 2" in report["error"]


def _synthetic_result():
    rng = np.random.default_rng(1)
    rows = []
    for k, th in enumerate(np.linspace(-20, 20, 21)):
        kp = 1.0 / (50.0 - 5.0 * np.cos(np.radians(2 * th - 30)))  # the quadric's model, peak at +15 deg
        rows.append(
            ev.SampleRecord(
                "tangential",
                float(k),
                float(th),
                None,
                5,
                None,
                excluded=ev.Exclusion.OCCLUDED if k == 3 else None,
                silhouette_distance_px=float(rng.normal(0, 0.2)),
                contour_tangent_deg=0.1,
                contour_curvature_per_px=kp * 1.02,
                rim_angle_deg=0.1 + 0.01 * k,
                predicted_curvature_per_px=kp,
                p_pred_error_px=0.3,
            )
        )
    for k, th in enumerate(np.linspace(-5, 5, 5)):
        rows.append(
            ev.SampleRecord(
                "comparison",
                30.0 + k,
                0.0,
                float(th),
                4,
                None,
                excluded=ev.Exclusion.NO_PREDICTION,
                rim_angle_deg=abs(th),
                predicted_curvature_per_px=0.02,
            )
        )
    out = {
        "samples": rows,
        "n_lights": 5,
        "range": {"clipped_by_joint_limits": False},
        "affine_p": {"views": [{"turntable_deg": 0.0}], "triangulation_rms_px": 0.1},
        "phases": [
            {"name": "tangential", "start": 0.0, "end": 21.0},
            {"name": "comparison", "start": 21.0, "end": 40.0},
        ],
    }
    out["summary"] = explore.summarize(out)
    return out


def test_summary_of_records():
    s = _synthetic_result()["summary"]
    ce = s["curvature_error"]
    assert ce["samples_used"] == 20 and ce["excluded_by_reason"] == {"light or rod near the contour arc": 1}
    assert np.isclose(ce["median_abs_rel"], 0.02) and abs(ce["normalised_at_turntable_0"]["max_abs_rel"]) < 1e-9
    assert np.isclose(s["max_rim_angle_deg"], 0.3) and np.isclose(s["comparison_max_rim_angle_deg"], 5.0)
    assert s["comparison_max_abs_silhouette_distance_px"] is None
    assert abs(s["curvature_peak_turntable_deg"]["predicted"]["model_max_deg"] - 15.0) < 0.05
    assert abs(s["curvature_peak_turntable_deg"]["measured"]["model_peak_over_full_turn_deg"] - 15.0) < 1e-6


def test_figures_draw_from_the_json_data(tmp_path):
    import matplotlib.pyplot as plt

    res = _synthetic_result()
    data = explore.write_outputs(res, tmp_path)
    assert json.loads((tmp_path / "explore.json").read_text())["samples"][3]["excluded"] == ev.Exclusion.OCCLUDED.label
    assert not list(tmp_path.glob("*.png"))  # the JSON only: the figures are the caller's
    before = plt.get_fignums()
    for draw in (explore_figures.figure_stationarity, explore_figures.figure_curvature):
        fig = draw(data)
        assert isinstance(fig, Figure) and len(fig.axes) >= 2
        outputs.save_figure(tmp_path / "f.png", fig)
        assert (tmp_path / "f.png").stat().st_size > 10_000
    assert plt.get_fignums() == before
    assert dataclasses.is_dataclass(res["samples"][0])


def test_stationarity_figure_without_a_comparison_has_no_empty_column(tmp_path):
    res = _synthetic_result()
    data = explore.write_outputs(res, tmp_path)
    full = explore_figures.figure_stationarity(data)
    data["samples"] = [r for r in data["samples"] if r["phase"] != "comparison"]
    fig = explore_figures.figure_stationarity(data)
    columns = {ax.get_subplotspec().get_geometry()[1] for ax in fig.axes if ax.get_subplotspec() is not None}
    assert columns == {1} and len(fig.axes) < len(full.axes)
    assert "joint 5" not in fig._suptitle.get_text() and "joint 5" in full._suptitle.get_text()


# ---------------------------------------------------------------------------------------------
# Π(t) when a light is missing for a sample
# ---------------------------------------------------------------------------------------------

FIXTURE = Path(__file__).resolve().parent / "data" / "explore_light_drop.json"


def _rot(axis, deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i] = R[j, j] = c
    R[i, j], R[j, i] = -s, s
    return R


def _perspective_views(thetas_deg, seed=3, f=800.0, distance=1.2):
    """Five non-coplanar lights and a point p on a turntable (about the y axis) seen by a pinhole
    camera: images (k, 5, 2), p's images (k, 2) and the lights' affine coordinates from a Step-2
    sweep of small rotations (Property 2 under perspective, as a run has them)."""
    rng = np.random.default_rng(seed)
    X = np.vstack([rng.uniform(-0.12, 0.12, (5, 3)), [0.02, 0.1, 0.05]])

    def image(R):
        P = X @ R.T + [0.0, 0.0, distance]
        return f * P[:, :2] / P[:, 2:] + [320.0, 240.0]

    sweep = [image(_rot(0, a) @ _rot(1, b)) for a in (-8.0, 0.0, 8.0) for b in (-8.0, 0.0, 8.0)]
    frame = affine.factorize(np.array(sweep)[:, :5])
    views = np.array([image(_rot(1, th)) for th in thetas_deg])
    A_p = affine.triangulate_affine(
        *zip(*[affine.projection_matrix(frame.points, v[:5]) for v in sweep], strict=True), [v[5] for v in sweep]
    )[0]
    return views[:, :5], A_p, frame.points


def test_leverages_sum_to_the_parameters_and_a_plain_four_light_fit_amplifies_the_missing_residual():
    uv, _, X = _perspective_views([56.0])
    h = affine.projection_leverages(X)
    assert np.isclose(np.nansum(h), 4.0) and np.all((h > 0) & (h < 1))
    assert np.isnan(affine.projection_leverages(X, np.arange(5) != 2)[2])
    # With 4 lights Π is exactly determined: the fit passes through all four.
    seen = np.arange(5) != int(np.argmax(h))
    Pi, o = affine.projection_matrix(X, uv[0], seen)
    assert np.allclose(affine.projection_residuals(X, uv[0], Pi, o)[seen], 0.0, atol=1e-9)


def test_carried_residuals_keep_the_whole_sets_camera_when_the_highest_leverage_light_drops():
    thetas = [55.0, 55.4, 56.0]
    uv, A_p, X = _perspective_views(thetas)
    full = [affine.projection_matrix(X, q) for q in uv]
    res_ref = affine.projection_residuals(X, uv[1], *full[1])
    assert np.sqrt(np.mean(res_ref**2)) > 0.3  # perspective the affine fit cannot explain
    seen = np.arange(5) != int(np.argmax(affine.projection_leverages(X)))
    want = affine.project_affine(*full[2], A_p)
    plain = affine.project_affine(*affine.projection_matrix(X, uv[2], seen), A_p)
    carried = affine.project_affine(*affine.projection_matrix_carried(X, uv[2], seen, res_ref), A_p)
    # The plain 4-light Π moves p's prediction by pixels; the carried one by the residuals'
    # change over 0.6 deg of turntable.
    assert np.linalg.norm(plain - want) > 1.0
    assert np.linalg.norm(carried - want) < 0.1 * np.linalg.norm(plain - want)
    # Where the residuals have not changed it is the whole set's Π exactly.
    same = affine.projection_residuals(X, uv[2], *full[2])
    Pi, o = affine.projection_matrix_carried(X, uv[2], seen, same)
    assert np.allclose(Pi, full[2][0]) and np.allclose(o, full[2][1])


def _image_samples(uv, valid, times):
    return [
        ev.ImageSample(
            k=i,
            t=float(t),
            phase="tangential",
            q=np.zeros(6),
            turntable_deg=float(t),
            comparison_deg=None,
            uv=np.where(v[:, None], u, np.nan),
            valid=np.asarray(v, bool),
            shape=(480, 640, 4),
        )
        for i, (u, v, t) in enumerate(zip(uv, valid, times, strict=True))
    ]


def test_assign_projections_carries_from_the_sample_nearest_in_the_image():
    thetas = [0.0, 20.0, 50.0, 55.4, 56.0, 30.0]
    uv, _, X = _perspective_views(thetas)
    drop = int(np.argmax(affine.projection_leverages(X)))
    valid = np.ones((len(thetas), 5), bool)
    valid[4, drop] = False
    samples = _image_samples(uv, valid, thetas)
    ev.assign_projections(samples, X)
    assert [s.pi_from for s in samples] == ["all"] * 4 + ["carried", "all"]
    assert samples[4].pi_reference_t_s == 55.4  # not the previous sample in time (30 deg)
    rep = ev.projection_report(samples, X)
    assert rep["samples_by_source"] == {"all": 5, "carried": 1} and set(rep["rules"]) == {"all", "carried", "seen"}
    # No sample saw every light: the lights seen, plainly; fewer than 4: no Π.
    valid = np.ones((2, 5), bool)
    valid[0, drop] = valid[1, drop] = False
    valid[1, (drop + 1) % 5] = False
    samples = _image_samples(uv[3:5], valid, thetas[3:5])
    ev.assign_projections(samples, X)
    assert samples[0].pi_from == "seen" and samples[1].pi_from is None and samples[1].Pi is None


def test_bench_explores_light_drop_no_longer_moves_ps_prediction():
    """bench_explore on main (640x480): at turntable -55.7 and -56.4 deg one light (the one the
    rod touches, flagged cut for one frame) is missing; p's plain 4-light prediction jumped by
    about 3 px from its neighbours', the carried one stays with them."""
    d = json.loads(FIXTURE.read_text())
    X, A_p = np.array(d["points"]), np.array(d["A_p"])
    uv = [np.array([[np.nan if x is None else x for x in row] for row in s["uv"]]) for s in d["samples"]]
    valid = [np.array(s["valid"]) for s in d["samples"]]
    for mid in (i for i, v in enumerate(valid) if v.sum() == 4):
        around = [affine.project_affine(*affine.projection_matrix(X, uv[j], valid[j]), A_p) for j in (mid - 1, mid + 1)]
        ref = 0.5 * (around[0] + around[1])
        plain = affine.project_affine(*affine.projection_matrix(X, uv[mid], valid[mid]), A_p)
        samples = _image_samples(uv, valid, [s["t"] for s in d["samples"]])
        ev.assign_projections(samples, X)
        s = samples[mid]
        assert s.pi_from == "carried" and s.pi_reference_t_s in (d["samples"][mid - 1]["t"], d["samples"][mid + 1]["t"])
        carried = affine.project_affine(s.Pi, s.o, A_p)
        step = np.linalg.norm(around[1] - around[0])
        assert np.linalg.norm(plain - ref) > 2.0
        assert np.linalg.norm(carried - ref) < max(2.0 * step, 0.3)
