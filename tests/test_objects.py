"""Mesh objects on the end-effector (issue 12): the scenario's `end_effector.object`, the doll,
smoothing and the cache, and mesh ground truth checked against the analytic ellipsoid on a finely
tessellated ellipsoid mesh."""

import numpy as np
import pytest
import trimesh

from tanview_drake.evaluation import ground_truth, mesh_truth
from tanview_drake.sim import objects
from tanview_drake.sim.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario
from tanview_drake.sim.station import camera_model

SCENARIOS = DEFAULT_SCENARIO.parent
HEAD = np.array([0.045, 0.035, 0.04])


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("TANVIEW_CACHE", str(tmp_path_factory.getbasetemp() / "tanview_cache"))


def ellipsoid_mesh(axes, subdivisions: int = 6) -> "trimesh.Trimesh":
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    m.apply_scale(axes)
    return m


def analytic_normal(axes, x):
    g = np.asarray(x) / np.square(axes)
    return g / np.linalg.norm(g, axis=-1, keepdims=True)


def angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


@pytest.fixture(scope="module")
def ellipsoid_scenario(tmp_path_factory):
    """The same ellipsoid twice: as the analytic head (the body shrunk inside it) and as a mesh
    object (an icosphere of 82k faces scaled to the head's semi-axes, not smoothed)."""
    path = tmp_path_factory.mktemp("mesh") / "ellipsoid.obj"
    ellipsoid_mesh(HEAD).export(str(path))
    common = f"  head_semi_axes: {HEAD.tolist()}\n  head_center_z: 0.0\n  body_semi_axes: [0.01, 0.01, 0.01]\n"
    analytic = load_scenario(data="end_effector:\n" + common)
    mesh = load_scenario(
        data="end_effector:\n" + common + f"  object: {{kind: mesh, mesh: '{path}', "
        "max_edge_m: 1.0, smoothing_iterations: 0}\n"
    )
    return analytic, mesh


def test_default_object_is_the_ellipsoids_and_mesh_kinds_are_mesh_objects():
    s = load_scenario()
    assert s.end_effector.object.kind == "ellipsoids" and not objects.is_mesh_object(s)
    assert objects.is_mesh_object(load_scenario(SCENARIOS / "doll.yaml"))


@pytest.mark.parametrize(
    "data,words",
    [
        ("end_effector: {object: {kind: mesh}}", ["end_effector.object.mesh", "kind is mesh"]),
        ("end_effector: {object: {kind: mesh, mesh: /nonexistent/x.obj}}", ["end_effector.object.mesh", "not found"]),
        ("end_effector: {object: {kind: mesh, mesh: model.dae}}", ["end_effector.object.mesh", ".obj"]),
        ("end_effector: {object: {kind: cube}}", ["end_effector.object.kind", "cube"]),
        ("end_effector: {object: {scale: 0}}", ["end_effector.object.scale"]),
    ],
)
def test_bad_object_is_refused_in_one_line(data, words):
    with pytest.raises(ScenarioError) as info:
        load_scenario(data=data)
    msg = str(info.value)
    assert "\n" not in msg and all(w in msg for w in words), msg


def test_pybullet_mesh_without_the_extra_names_what_to_install(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pybullet_data", None)  # import fails as if not installed
    with pytest.raises(ScenarioError) as info:
        load_scenario(data="end_effector: {object: {kind: mesh, mesh: 'pybullet_data://bunny.obj'}}")
    msg = str(info.value)
    assert "\n" not in msg and "tanview_drake[objects]" in msg and "3.11" in msg, msg


def test_doll_is_a_closed_smooth_figure_around_the_default_head_and_clear_of_the_lights():
    s = load_scenario(SCENARIOS / "doll.yaml")
    m = objects.object_mesh(s)
    assert m.is_watertight and m.volume > 0
    # the head's top is the default object's (the lights' centroid): p = (0, 0, 0.155)
    e = s.end_effector
    p, n = mesh_truth.apex(m)
    top = e.head_center_z + e.head_semi_axes[2]
    assert abs(p[2] - top) < 5e-4 and angle_deg(n, np.array([0, 0, 1.0])) < 2.0
    assert np.linalg.norm(np.mean(e.lights, axis=0) - p) < 0.01
    sp = ground_truth.head_apex(s)  # p without a contour pixel: nearest the lights' centroid
    assert sp.part == "mesh" and np.linalg.norm(sp.p_O - p) < 2e-3 and angle_deg(sp.n_O, n) < 2.0
    # arms and legs: wider and taller than the body alone
    lo, hi = m.bounds
    assert hi[0] - lo[0] > 3 * e.body_semi_axes[0] and lo[2] < -1.5 * e.body_semi_axes[2]
    assert not objects.contains(s, e.lights).any()
    # the head above its equator is the scenario's ellipsoid: marched and smoothed, its normals
    # are its gradient: the analytic normals (no marching-cubes ridges)
    ctr = np.array([0, 0, e.head_center_z])
    top_v = m.vertices[m.vertices[:, 2] > e.head_center_z + 0.01]
    n_true = analytic_normal(np.asarray(e.head_semi_axes), top_v - ctr)
    assert np.percentile(angle_deg(m.vertex_normals[m.vertices[:, 2] > e.head_center_z + 0.01], n_true), 99) < 0.1
    assert np.max(np.abs(np.linalg.norm((top_v - ctr) / e.head_semi_axes, axis=1) - 1)) < 0.01


def test_smoothed_mesh_is_cached_by_content_and_shared(tmp_path):
    path = tmp_path / "blob.obj"
    ellipsoid_mesh([0.05, 0.04, 0.03], subdivisions=2).export(str(path))  # coarse: 320 faces
    s = load_scenario(data=f"end_effector: {{object: {{kind: mesh, mesh: '{path}', max_edge_m: 0.004}}}}")
    out = objects.object_obj_path(s)
    assert out.is_file() and objects.object_obj_path(s) == out
    m = objects.object_mesh(s)
    assert len(m.faces) >= 320 * 16 and m.edges_unique_length.mean() <= 0.004 * 1.5  # Loop-subdivided
    assert "vn " in out.read_text()  # the renderer shades with the same normals
    ellipsoid_mesh([0.05, 0.04, 0.031], subdivisions=2).export(str(path))  # new content, new file
    assert objects.object_obj_path(s) != out


def test_mesh_scale_and_pose_place_the_file_in_O(tmp_path):
    path = tmp_path / "box.stl"
    trimesh.creation.box([2.0, 1.0, 1.0]).export(str(path))
    s = load_scenario(
        data=f"end_effector: {{object: {{kind: mesh, mesh: '{path}', scale: 0.05, "
        "xyz: [0, 0, 0.1], rpy_deg: [0, 0, 90], max_edge_m: 1.0, smoothing_iterations: 0}}"
    )
    centre, half = objects.bounding_box(s)
    np.testing.assert_allclose(centre, [0, 0, 0.1], atol=1e-9)
    np.testing.assert_allclose(half, [0.025, 0.05, 0.025], atol=1e-9)  # the long side turned onto y


def test_interpolated_normals_match_the_ellipsoid():
    m = ellipsoid_mesh(HEAD)
    rng = np.random.default_rng(1)
    u = rng.normal(size=(300, 3))
    x = u / np.linalg.norm(u, axis=1, keepdims=True) * HEAD
    p, n = mesh_truth.interpolated_normals(m, x)
    assert np.max(np.linalg.norm(p - x, axis=1)) < 2e-4
    assert np.max(angle_deg(n, analytic_normal(HEAD, p))) < 0.3


def _analytic_rim_pixels(s, cam, q, k=12):
    """Image points of the ellipsoid's true rim (its circle of tangency in unit-sphere coords)."""
    T = ground_truth.object_pose(s, q)
    eye = T[:3, :3].T @ (cam.X_WC.translation() - T[:3, 3])
    o = eye / HEAD
    c = o / o.dot(o)
    r = np.sqrt(1 - 1 / o.dot(o))
    a = np.cross(o, [1.0, 0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(o / np.linalg.norm(o), a)
    th = np.linspace(0, 2 * np.pi, k, endpoint=False)
    X_O = (c + r * (np.cos(th)[:, None] * a + np.sin(th)[:, None] * b)) * HEAD
    X_W = X_O @ T[:3, :3].T + T[:3, 3]
    return X_O, cam.project(X_W)


def test_mesh_rim_point_and_normal_match_the_analytic_ellipsoid(ellipsoid_scenario):
    analytic, mesh = ellipsoid_scenario
    cam, q = camera_model(analytic), analytic.initial_q()
    X_O, uv = _analytic_rim_pixels(analytic, cam, q)
    for x, px in zip(X_O, uv, strict=False):
        a = ground_truth.rim_point_for_pixel(analytic, cam, q, px)
        b = ground_truth.rim_point_for_pixel(mesh, cam, q, px)
        assert b.part == "mesh" and a.part == "head"
        assert np.linalg.norm(a.p_O - x) < 1e-6
        assert np.linalg.norm(b.p_O - a.p_O) < 3e-4  # 0.3 mm (edges are 1.2 mm long)
        assert angle_deg(a.n_O, b.n_O) < 0.3
        # the true normal (a jet of the vertices) is the ellipsoid's at that point of the mesh
        # (0.003 deg; the interpolated vertex normals: up to 0.017), and the point is on the rim of
        # the interpolated normals: its rim angle is at most their difference, n_sigma_deg
        assert angle_deg(b.n_O, analytic_normal(HEAD, b.p_O)) < 0.01
        assert ground_truth.rim_angle_deg(mesh, cam, q, b) < b.n_sigma_deg + 1e-6
        # and the evaluation's figures agree
        e_a = ground_truth.tangent_plane_error_deg(analytic, cam, q, a)
        e_b = ground_truth.tangent_plane_error_deg(mesh, cam, q, b)
        assert abs(e_a - e_b) < 0.3


def test_hidden_rim_is_not_the_one_seen(tmp_path):
    """Two spheres one behind the other: at a pixel on the back sphere's rim that the front
    sphere covers, the visible rim point is the front sphere's, not the nearer-by-angle back rim."""
    front = trimesh.creation.icosphere(subdivisions=5, radius=0.05)
    back = trimesh.creation.icosphere(subdivisions=5, radius=0.05)
    back.apply_translation([0.03, 1.0, 0.0])
    m = trimesh.util.concatenate([front, back])
    eye = np.array([0.0, -3.0, 0.0])
    # the line of sight that grazes the back sphere's rim at its left side passes through the front sphere
    target = np.array([0.03 - 0.05, 1.0, 0.0])
    p, n = mesh_truth.rim_point_on_ray(m, eye, target - eye)
    assert p[1] < 0.5  # on the front sphere
    assert abs(n @ (p - eye)) < 1e-4 * np.linalg.norm(p - eye)  # on its rim


@pytest.mark.parametrize("x_dir", [[0, 0, 1.0], [1.0, 0.3, 0.5], [0.2, -1.0, 0.1]])
def test_mesh_curvatures_match_the_ellipsoid(x_dir):
    m = ellipsoid_mesh(HEAD)
    u = np.asarray(x_dir) / np.linalg.norm(x_dir)
    x = u / np.linalg.norm(u / HEAD)  # on the ellipsoid
    n = analytic_normal(HEAD, x)
    # analytic shape operator (explore.ellipsoid_shape_operator's formula)
    D = np.diag(1 / HEAD**2)
    g = D @ x
    P = np.eye(3) - np.outer(n, n)
    S = P @ D @ P / np.linalg.norm(g)
    w = sorted(np.linalg.eigvalsh(S), key=abs)[1:]
    k1, k2, d1, _ = mesh_truth.principal_curvatures(m, x)
    np.testing.assert_allclose([k1, k2], sorted(w, reverse=True), rtol=0.05)
    # direction of largest curvature agrees (where the two differ by more than the tolerance)
    wv, V = np.linalg.eigh(S)
    d_true = V[:, int(np.argmax(wv))]
    assert abs(d1 @ d_true) > 0.95
    eye = x + 3.0 * np.cross(n, d_true)  # a line of sight tangent at x
    kappa = mesh_truth.apparent_curvature(m, x, eye)
    K = k1 * k2
    kn = np.cross(n, d_true) @ S @ np.cross(n, d_true)
    np.testing.assert_allclose(kappa, np.prod(w) / kn, rtol=0.08)
    assert K > 0


@pytest.mark.parametrize("x_dir", [[0, 0, 1.0], [1.0, 0.3, 0.5], [0.2, -1.0, 0.1]])
def test_ray_cast_silhouette_of_the_ellipsoid_mesh_has_its_analytic_contour_curvature(x_dir):
    """The mesh's own silhouette near a rim point, ray-cast, and the conic fitted to it over short
    and long arcs: an ellipsoid's apparent contour is a conic (also in perspective), so every arc
    gives Koenderink's K / κ_n at x, the value explore's mesh prediction is checked against."""
    from tanview_drake.core import ellipsoid
    from tanview_drake.vision.contour_point import fit_conic

    m = ellipsoid_mesh(HEAD)
    u = np.asarray(x_dir) / np.linalg.norm(x_dir)
    x = u / np.linalg.norm(u / HEAD)
    n = analytic_normal(HEAD, x)
    side = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    eye = x + 0.5 * side / np.linalg.norm(side)  # 0.5 m off, in the tangent plane: x on the rim
    kappa = ellipsoid.apparent_curvature(HEAD, x, eye)
    r = 1.0 / kappa  # the contour's radius of curvature at x (m)
    px_per_m = 2000.0
    P = mesh_truth.apparent_contour_points(m, x, n, eye, 0.8 * r, 0.02 * r) * px_per_m
    assert len(P) > 60 and np.abs(P[np.argmin(np.abs(P[:, 0])), 1]) < 1e-3 * r * px_per_m  # x itself
    for arc in (0.3 * r, 0.6 * r):
        fit = fit_conic(P, np.zeros(2), arc * px_per_m)
        assert abs(fit.curvature) * px_per_m == pytest.approx(kappa, rel=0.03)


def test_mesh_curvature_prediction_is_taken_over_the_measured_arc(ellipsoid_scenario):
    """explore's truth for a mesh carries the ray-cast silhouette and predicts the curvature over
    the arc Step 3 measured; the ellipsoid's is K / κ_n for any arc. On the ellipsoid mesh the two
    agree with each other and with K / κ_n at p."""
    from tanview_drake.evaluation import explore as ev

    analytic, mesh = ellipsoid_scenario
    cam = camera_model(analytic)
    p_a, p_m = ground_truth.head_apex(analytic), ground_truth.head_apex(mesh)
    q = ground_truth.solve_goal(analytic, cam, analytic.initial_q(), p_a)  # p on the rim
    t_a, t_m = ev.truth_at(analytic, cam, q, p_a, 25.0), ev.truth_at(mesh, cam, q, p_m, 25.0)
    assert t_a.contour_px is None and t_a.arc_fit_px(10.0) == (t_a.curvature_per_px, 0.0)
    assert t_m.contour_px is not None and len(t_m.contour_px) > 40
    for h in (10.0, 25.0):
        kappa, residual = t_m.arc_fit_px(h)
        assert kappa == pytest.approx(t_a.curvature_per_px, rel=0.05) and residual < 0.05
    assert ev.truth_at(mesh, cam, q, p_m).contour_px is None  # no arc asked: no ray casting


# ----------------------------------------------------------------------------------------------
# The doll in the camera: Step 3 on a real silhouette, and the whole strategy end to end
# ----------------------------------------------------------------------------------------------
DOLL_LOW_RES = "end_effector: {object: {kind: doll}}\ncamera: {width: 320, height: 240}\n"


@pytest.fixture(scope="module")
def doll_image():
    from tanview_drake.sim.station import make_station, set_initial_joints

    s = load_scenario(data=DOLL_LOW_RES)
    station, cam = make_station(s)
    ctx = station.CreateDefaultContext()
    set_initial_joints(station, ctx, s.initial_q())
    return s, cam, np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True)


def _turning(c: np.ndarray, k: int) -> np.ndarray:
    """Signed turning angle of the closed contour over +-k samples (> 0 convex)."""
    a, b = c - np.roll(c, k, axis=0), np.roll(c, -k, axis=0) - c
    return np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.sum(a * b, axis=1))


def test_step3_refuses_the_concave_corners_of_the_doll_silhouette_and_takes_its_head(doll_image):
    """Where an arm's rim ends against the body's (a T-junction of the rims, a concave corner
    of the silhouette) Step 3 refuses the point, with its reason; the top of the head is taken,
    and its tangent is the true rim's."""
    from tanview_drake.sim.diagram import tangent_spec
    from tanview_drake.vision import contour_point

    s, cam, rgba = doll_image
    spec = tangent_spec(s)
    _, c = contour_point.object_silhouette(rgba, spec)
    turn = _turning(c, 4)
    corners = np.flatnonzero((turn < np.roll(turn, 1)) & (turn <= np.roll(turn, -1)) & (turn < -0.5))
    assert len(corners) >= 2, "the doll's silhouette has concave corners (armpits, crotch)"
    refused = 0
    for i in corners:
        spec.mode, spec.point_px = "image_point", c[i].tolist()
        with pytest.raises(contour_point.ContourError) as info:
            contour_point.measure(rgba, spec)
        assert "not smooth" in str(info.value)
        refused += 1
    assert refused == len(corners)
    spec.mode, spec.point_px = "head_top", []
    m = contour_point.measure(rgba, spec)
    truth = ground_truth.rim_point_for_pixel(s, cam, s.initial_q(), m.point)
    assert np.linalg.norm(truth.p_O - [0, 0, 0.155]) < 0.01  # the doll's top of the head
    # the measured tangent is the projection of the true rim's tangent there (T_p(S) ∩ image)
    assert ground_truth.rim_angle_deg(s, cam, s.initial_q(), truth) < 0.01
    # explore's curvature prediction from the mesh (Koenderink, scaled by depth / focal length)
    # agrees with the contour curvature Step 3 measures there
    q = s.initial_q()
    T = ground_truth.object_pose(s, q)
    eye_O = T[:3, :3].T @ (cam.X_WC.translation() - T[:3, 3])
    kappa_m = mesh_truth.apparent_curvature(objects.object_mesh(s), truth.p_O, eye_O, truth.n_O)
    p_W, _ = ground_truth.world_point_and_normal(s, q, truth)
    depth = (p_W - cam.X_WC.translation()) @ cam.X_WC.rotation().matrix()[:, 2]
    assert kappa_m * depth / cam.fx == pytest.approx(m.curvature, rel=0.15)


@pytest.mark.slow
def test_reorient_converges_on_the_doll(tmp_path):
    """Steps 1-8 on rendered images of the project's own mesh object at 320x240; the ground
    truth comes from the mesh."""
    import json

    from tanview_drake.cli import main as cli

    (tmp_path / "doll.yaml").write_text(DOLL_LOW_RES)
    code = cli.main(
        ["reorient", "--scenario", str(tmp_path / "doll.yaml"), "--out", str(tmp_path / "out"), "--no-replay"]
    )
    r = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert code == 0 and r["converged"], r["reason"]
    assert r["initial_tangent_plane_error_deg"] > 20
    assert r["tangent_plane_error_deg"] < 0.6
    assert r["rim_angle_deg"] < 0.6
    assert np.linalg.norm(np.array(r["p_object_m"]) - [0, 0, 0.155]) < 0.01


def test_camera_and_meshcat_get_the_same_smoothed_mesh():
    """One geometry with both roles (perception for the camera, illustration for Meshcat), the
    cache OBJ; no reference rod for a mesh object."""

    from tanview_drake.sim.station import make_station

    s = load_scenario(SCENARIOS / "doll.yaml")
    station, _ = make_station(s)
    sg = station.GetSubsystemByName("scene_graph")
    inspector = sg.model_inspector()
    ids = {inspector.GetName(g).split("::")[-1]: g for g in inspector.GetAllGeometryIds()}
    assert "object_mesh" in ids and not any(n.startswith("rod") for n in ids)
    g = ids["object_mesh"]
    assert inspector.GetPerceptionProperties(g) is not None
    assert inspector.GetIllustrationProperties(g) is not None
    assert str(inspector.GetShape(g).source().path()) == str(objects.object_obj_path(s))


@pytest.mark.parametrize("name", ["bunny", "duck", "mug"])
def test_pybullet_scenarios_load_and_pass_the_checks(name):
    pytest.importorskip("pybullet_data")
    from tanview_drake.sim.scenario_checks import check_scenario

    s = check_scenario(load_scenario(SCENARIOS / f"{name}.yaml"))
    m = objects.object_mesh(s)
    # smoothed to the requested edge length; p = (0, 0, 0.155) is on the surface, normal +z
    assert m.edges_unique_length.mean() <= 2 * s.end_effector.object.max_edge_m
    p, n = mesh_truth.interpolated_normals(m, np.array([[0, 0, 0.155]]))
    assert np.linalg.norm(p[0] - [0, 0, 0.155]) < 1e-3 and n[0][2] > 0.99
    assert np.linalg.norm(np.mean(s.end_effector.lights, axis=0) - p[0]) < 0.01


def _start_frame(name: str, needs_pybullet: bool) -> tuple:
    """The shipped scenario `name`, its camera model and its rendered frame at the start pose."""
    from tanview_drake.sim.station import make_station, set_initial_joints

    if needs_pybullet:
        pytest.importorskip("pybullet_data")
    s = load_scenario(SCENARIOS / f"{name}.yaml")
    station, cam = make_station(s)
    ctx = station.CreateDefaultContext()
    set_initial_joints(station, ctx, s.initial_q())
    return s, cam, np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True)


@pytest.mark.parametrize("name", ["doll", "bunny", "duck", "mug"])
def test_step3_segments_the_whole_object(name):
    """The colour segmentation keeps the whole silhouette: a colour that saturates under the
    camera's light is dropped from it (the default orange on the bunny's flank kept 40 %)."""
    import cv2
    from scipy.ndimage import binary_fill_holes

    from tanview_drake.sim.diagram import tangent_spec
    from tanview_drake.vision import contour_point

    s, cam, rgba = _start_frame(name, needs_pybullet=name != "doll")
    mask, _ = contour_point.object_silhouette(rgba, tangent_spec(s))
    # the mesh's own projection, triangle by triangle
    T = ground_truth.object_pose(s, s.initial_q())
    m = objects.object_mesh(s)
    uv = cam.project(m.vertices @ T[:3, :3].T + T[:3, 3])
    truth = np.zeros(mask.shape, np.uint8)
    cv2.fillPoly(truth, list(np.round(uv[m.faces]).astype(np.int32)), 255)
    truth = binary_fill_holes(truth > 0)  # as the mask: the mug's handle encloses background
    lights = rgba[..., :3].min(axis=-1) > 200  # lights in front of the object are not its colour
    inter = np.count_nonzero((mask > 0) & truth & ~lights)
    union = np.count_nonzero(((mask > 0) | truth) & ~lights)
    assert inter / union > 0.97


def test_explore_truth_on_a_mesh_object_uses_the_mesh_curvature():
    """explore's ground truth at p on the doll (whose head is the default ellipsoid) predicts the
    same rim angle and apparent curvature as the analytic head: the mesh path, not the ellipsoid's."""
    from tanview_drake.evaluation import explore as ev

    doll, plain = load_scenario(SCENARIOS / "doll.yaml"), load_scenario()
    q = plain.initial_q()
    p_mesh, p_head = ground_truth.head_apex(doll), ground_truth.head_apex(plain)
    assert p_mesh.part == "mesh" and p_mesh.semi_axes is None
    t_mesh, t_head = (
        ev.truth_at(doll, camera_model(doll), q, p_mesh),
        ev.truth_at(plain, camera_model(plain), q, p_head),
    )
    assert t_mesh.rim_angle_deg == pytest.approx(t_head.rim_angle_deg, abs=0.3)
    assert t_mesh.curvature_per_m == pytest.approx(t_head.curvature_per_m, rel=0.06)


# Issue 12's three contour points per object (README, mesh objects): the scenarios' p at 640x480.
THREE_POINTS = {
    "doll": ["doll", "doll_head_50", "doll_head_right"],
    "bunny": ["bunny", "bunny_chest", "bunny_foot"],
    "duck": ["duck", "duck_head_right", "duck_belly"],
}


# The bunny's hind foot with the arm behind it: Step 3's tangent there is 0.09-0.32 deg off at the
# seven edge levels from 0.1 to 0.3 of the edge contrast under VTK (0.20-0.32 under GL) and Step 3
# reports a 1.4 deg uncertainty; the single 0.2 level gave 0.223, the median over the levels gives
# 0.262 (the run: 0.275 deg, within issue 12's 0.3; 0.294 before). The conic's model error on the
# foot, as GL shows, not the render: the point needs moving where the contour's curvature is even.
BUNNY_FOOT_XFAIL = pytest.mark.xfail(strict=True, reason="the bunny's foot is not a conic over Step 3's arc")


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=BUNNY_FOOT_XFAIL) if n == "bunny_foot" else n
        for names in THREE_POINTS.values()
        for n in names
    ],
)
def test_step3_takes_each_shipped_contour_point_with_the_true_tangent(name):
    """Step 3 accepts every shipped contour point as smooth at the start pose, and its tangent is
    the image of the true tangent plane there within 0.25 deg (the tangent-plane target is 0.3
    deg, and Step 3's error passes into it) by one of the mesh's two estimates of the truth: the
    points are ones a conic fits, not a corner, a T-junction or a stretch whose curvature changes
    along Step 3's arc."""
    from tanview_drake.evaluation.error_budget import true_tangent
    from tanview_drake.sim.diagram import tangent_spec
    from tanview_drake.vision import contour_point

    # the scenario itself needs pybullet_data to load
    s, cam, rgba = _start_frame(name, needs_pybullet=name not in THREE_POINTS["doll"])
    m = contour_point.measure(rgba, tangent_spec(s))
    q0 = s.initial_q()
    sp = ground_truth.rim_point_for_pixel(s, cam, q0, m.point)
    # The truth as far as the mesh fixes it: its normal from the vertices' jets (sp) and the
    # interpolated vertex normal, 0.31 deg apart on the bunny's chest (Step 3 is 0.41 and 0.10 deg
    # from them) and 0.19 deg on its foot (0.37 and 0.26: off by both); NaN fails.
    _, n_interpolated = mesh_truth.interpolated_normals(objects.object_mesh(s), sp.p_O[None])
    errors = [
        np.degrees(np.arccos(np.minimum(1.0, abs(float(true_tangent(s, cam, q0, p) @ m.tangent)))))
        for p in (sp, ground_truth.SurfacePoint(sp.p_O, n_interpolated[0], "mesh"))
    ]
    assert min(errors) < 0.25


@pytest.mark.slow
def test_own_icosphere_with_the_arm_behind_p_is_measured_with_the_outline_unmixed(tmp_path):
    """A researcher's trimesh icosphere (subdivision 4, r 0.1 m, its top at O's (0, 0, 0.155), p
    picked at (319, 214.5) as *Mounting your own object* says) with the arm's grey behind its
    outline from p on. Under RenderEngineVtk's FXAA the outline pixels there blend the limb
    with the arm, the chromaticity test drops them and the edge steps in along Step 3's arc
    (0.43 deg off); kept and unmixed (`TangentSpec.unmix_outline`) they restore the tangent."""
    from dataclasses import replace

    from tanview_drake.evaluation.error_budget import true_tangent
    from tanview_drake.sim.diagram import tangent_spec
    from tanview_drake.sim.station import make_station, set_initial_joints
    from tanview_drake.vision import contour_point

    path = tmp_path / "ico4.obj"
    trimesh.creation.icosphere(subdivisions=4, radius=0.1).export(str(path))
    s = load_scenario(
        data=f"end_effector:\n  object: {{kind: mesh, mesh: '{path}', xyz: [0, 0, 0.055]}}\n"
        "contour_point: {mode: image_point, point_px: [319, 214.5]}\n"
    )
    assert s.camera.renderer == "vtk"
    station, cam = make_station(s)
    ctx = station.CreateDefaultContext()
    q0 = s.initial_q()
    set_initial_joints(station, ctx, q0)
    rgba = np.array(station.GetOutputPort("color_image").Eval(ctx).data, copy=True)

    def error_deg(spec: contour_point.TangentSpec) -> float:
        m = contour_point.measure(rgba, spec)
        truth = true_tangent(s, cam, q0, ground_truth.rim_point_for_pixel(s, cam, q0, m.point))
        return float(np.degrees(np.arccos(min(1.0, abs(float(truth @ m.tangent))))))

    plain, unmixed = error_deg(tangent_spec(s)), error_deg(replace(tangent_spec(s), unmix_outline=True))
    assert unmixed < 0.2 and unmixed < 0.5 * plain
