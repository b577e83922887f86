"""`--renderer gl` (camera.renderer: gl): RenderEngineGl where an X display is available, refused
in one line (exit 2) where it is not; both engines see the same lights and the same contour."""

import numpy as np
import pytest

from tanview_drake.cli import main as cli
from tanview_drake.sim.scenario import ScenarioError, load_scenario
from tanview_drake.sim.station import check_renderer, gl_display_problem


def test_display_problems_are_named(tmp_path):
    assert gl_display_problem("") == "DISPLAY is not set"
    assert "no X server" in gl_display_problem(":98765")
    assert gl_display_problem("somehost:0") is None  # a remote display cannot be checked without connecting


def test_gl_without_a_display_is_refused_in_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    out = tmp_path / "out"
    assert cli.main(["render", "--renderer", "gl", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "X display" in err[0] and "vtk" in err[0]
    assert not out.exists() or not any(out.iterdir())  # nothing written
    s = load_scenario(data="camera: {renderer: gl}")
    with pytest.raises(ScenarioError, match="X display"):
        check_renderer(s)
    check_renderer(load_scenario())  # vtk needs nothing


def test_unknown_renderer_is_refused():
    with pytest.raises(ScenarioError, match="camera.renderer must be one of vtk, gl"):
        load_scenario(data="camera: {renderer: ospray}")


def _lights_and_contour(engine: str, out: str) -> tuple:
    """The tracked lights (in true-light order), their RMS error and Step 3's p and tangent angle,
    rendered by `engine` (run in a process of its own: with a display, VTK renders through GLX
    too, and one process's two engines' GL contexts clash)."""
    from tanview_drake.experiments import render
    from tanview_drake.sim.diagram import tangent_spec
    from tanview_drake.vision import contour_point

    s = load_scenario(data=f"camera: {{width: 320, height: 240, renderer: {engine}}}\n")
    rep = render.render_tracked(s, out)
    image = render_image(s)
    m = contour_point.measure(image, tangent_spec(s))
    order = np.argsort(render.match_to_truth(rep["uv"], rep["truth"]))
    return rep["uv"][order], bool(rep["valid"].all()), rep["rms_px"], m.point, m.angle_deg


def render_image(s) -> np.ndarray:
    from tanview_drake.experiments import render

    diagram, station, _, _ = render.tracked_station(s)
    ctx = diagram.CreateDefaultContext()
    plant = station.GetSubsystemByName("plant")
    plant.SetPositions(plant.GetMyMutableContextFromRoot(ctx), s.initial_q())
    # Step 3's image: the same camera with the object as fine as its contour needs.
    return np.array(station.GetOutputPort("contour_image").Eval(station.GetMyContextFromRoot(ctx)).data, copy=True)


@pytest.mark.skipif(
    gl_display_problem() is not None, reason=f"RenderEngineGl needs an X display: {gl_display_problem()}"
)
def test_gl_and_vtk_see_the_same_lights_and_contour(tmp_path):
    from tanview_drake.experiments.workers import process_pool

    seen = {}
    for engine in ("vtk", "gl"):
        with process_pool(1) as pool:
            seen[engine] = pool.submit(_lights_and_contour, engine, str(tmp_path / engine)).result(timeout=300)
    (uv_v, ok_v, _, p_v, a_v), (uv_g, ok_g, rms_g, p_g, a_g) = seen["vtk"], seen["gl"]
    assert ok_v and ok_g
    # The same lights within Step 1's 0.2 px target of each other: GL's point-sampled rims are fitted
    # to the shaded sphere (detection.shaded_sphere_centres) to a few thousandths of a pixel, while
    # VTK's anti-aliased ones keep their coverage centroid, up to ~0.18 px off at 320x240.
    assert np.abs(uv_v - uv_g).max() < 0.2
    assert rms_g < 0.05
    # Step 3 measures the same contour point and tangent.
    assert np.linalg.norm(np.asarray(p_v) - np.asarray(p_g)) < 0.5
    assert abs(a_v - a_g) < 0.5
