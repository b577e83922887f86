"""A new user's bad inputs, round 5 (round 4's "noticed and left"): what each showed before it was
fixed, as a test that fails if it comes back. Nothing here runs the strategy."""

import pytest

from tanview_drake.cli import main as cli
from tanview_drake.sim.files import why_missing
from tanview_drake.sim.mesh_source import MeshSourceError, resolve_mesh
from tanview_drake.sim.scenario import ScenarioError, load_scenario
from tanview_drake.sim.scenario_checks import check_run_time, run_time_budget
from tests.cli_checks import one_line


@pytest.fixture
def loop(tmp_path):
    """A symbolic link that leads back to itself through a second one."""
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.symlink_to(b)
    b.symlink_to(a)
    return a


def test_why_missing_tells_a_loop_and_a_dangling_link_from_a_missing_file(tmp_path, loop):
    assert why_missing(tmp_path) is None
    assert why_missing(tmp_path / "none.yaml") == "not found"
    assert "loop" in why_missing(loop)
    dangling = tmp_path / "d.yaml"
    dangling.symlink_to(tmp_path / "gone.yaml")
    assert "gone.yaml" in why_missing(dangling) and "does not exist" in why_missing(dangling)


def test_a_symlink_loop_as_scenario_is_named_a_loop(capsys, loop):
    """Before: "scenario file not found: .../a.yaml", for a file the user can see with ls."""
    assert cli.main(["reorient", "--scenario", str(loop)]) == 2
    one_line(capsys.readouterr().err, "error", str(loop), "symbolic link in a loop")


def test_a_symlink_loop_as_mesh_or_sweep_spec_is_named_a_loop(capsys, loop, tmp_path):
    mesh = tmp_path / "m.obj"
    mesh.symlink_to(tmp_path / "n.obj")
    (tmp_path / "n.obj").symlink_to(mesh)
    with pytest.raises(MeshSourceError, match="symbolic link in a loop"):
        resolve_mesh(str(mesh))
    assert cli.main(["sweep", str(loop)]) == 2
    one_line(capsys.readouterr().err, "error", "sweep spec", "symbolic link in a loop")


def test_a_dangling_symlink_as_scenario_names_its_target(tmp_path):
    link = tmp_path / "s.yaml"
    link.symlink_to(tmp_path / "moved_away.yaml")
    with pytest.raises(ScenarioError, match="moved_away.yaml, which does not exist"):
        load_scenario(link)


def test_a_zoom_that_outlasts_the_run_is_refused():
    """Before: `faults.zoom.duration_s: 1e300` was accepted, and the run saw none of the zoom (its
    blend had not started to move when the run ended) while it was reported as a zoom fault."""
    s = load_scenario(data="faults: {zoom: {t: 8.0, factor: 1.3, duration_s: 1.0e300}}")
    with pytest.raises(ScenarioError, match="faults.zoom ends at .* after the run's end"):
        check_run_time(s)
    end = run_time_budget(s)
    fits = load_scenario(data=f"faults: {{zoom: {{t: 8.0, factor: 1.3, duration_s: {end - 8.0 - 1.0}}}}}")
    check_run_time(fits)  # a zoom that ends before the run does is the zoom asked for
