"""The architecture, checked: imports point down the layers (core < vision < systems < sim <
evaluation < experiments < viz < cli); the control path (core, vision, systems) loads no ground
truth; in the assembled diagram, the controller and the supervisor see the plant only through the
camera image; the public API at the package's top level resolves, lazily."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "tanview_drake"
LAYERS = ("core", "vision", "systems", "sim", "evaluation", "experiments", "viz", "cli")
CONTROL_PATH = ("core", "vision", "systems")


def _modules():
    for f in sorted(PACKAGE.rglob("*.py")):
        rel = f.relative_to(PACKAGE).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        yield ".".join(parts), f


def _imports(name: str, path: Path, modules) -> set:
    """The package's modules that `path` imports (module level and inside functions alike), by
    package-relative name: `from ..viz import plots` imports viz.plots, `from .. import x` x."""
    is_pkg = path.name == "__init__.py"
    base = [p for p in (name.split(".") if is_pkg else name.split(".")[:-1]) if p]
    found = set()

    def add(dotted: str) -> None:
        if dotted != "tanview_drake" and not dotted.startswith("tanview_drake."):
            return
        rel = dotted[len("tanview_drake.") :] if dotted != "tanview_drake" else ""
        while rel and rel not in modules:
            rel = rel.rpartition(".")[0]
        found.add(rel)

    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                add(a.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                up = base[: len(base) - node.level + 1]
                mod = ".".join(["tanview_drake", *up] + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:
                sub = f"{mod}.{a.name}"
                rel = sub[len("tanview_drake.") :] if sub.startswith("tanview_drake.") else None
                add(sub if rel in modules else mod)
    found.discard(name)
    return found


def _layer(name: str) -> int | None:
    head = name.split(".")[0]
    return LAYERS.index(head) if head in LAYERS else None


def test_every_module_is_in_a_layer():
    loose = [n for n, _ in _modules() if n and _layer(n) is None]
    assert not loose, f"modules outside the layers {LAYERS}: {loose}"


def test_imports_point_down_the_layers():
    modules = dict(_modules())
    upward = set()
    for name, path in modules.items():
        if not name:
            continue  # the package's lazy facade imports by name (importlib), from every layer
        for target in _imports(name, path, modules):
            if target and _layer(target) is not None and _layer(target) > _layer(name):
                upward.add((name, target))
    assert upward == set(), f"imports from a higher layer: {sorted(upward)}"


def test_control_path_loads_no_ground_truth():
    """In a fresh interpreter (nothing imported before), import every module of core, vision and
    systems: no evaluation module, no light projector (it projects the true geometry), nothing
    from a layer above systems is loaded."""
    names = [f"tanview_drake.{n}" for n, _ in _modules() if n and n.split(".")[0] in CONTROL_PATH]
    assert any(n.startswith("tanview_drake.systems.") for n in names)
    code = (
        "import importlib, json, sys\n"
        f"for n in {names!r}:\n"
        "    importlib.import_module(n)\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('tanview_drake'))))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=PACKAGE.parent)
    assert proc.returncode == 0, proc.stderr
    loaded = json.loads(proc.stdout.strip().splitlines()[-1])
    assert set(names) <= set(loaded)
    assert not [m for m in loaded if m.startswith("tanview_drake.evaluation")]
    assert "tanview_drake.sim.light_projector" not in loaded
    above = [m for m in loaded if m != "tanview_drake" and m.split(".")[1] not in CONTROL_PATH]
    assert not above, f"the control path pulled in {above}"


def test_public_api_resolves_lazily():
    code = (
        "import json, sys\n"
        "import tanview_drake as t\n"
        "cheap = sorted(m for m in sys.modules if m.startswith(('tanview_drake.', 'pydrake')))\n"
        "missing = [n for n in t.__all__ if getattr(t, n, None) is None]\n"
        "listed = [n for n in t.__all__ if n not in dir(t)]\n"
        "print(json.dumps({'cheap': cheap, 'missing': missing, 'listed': listed}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=PACKAGE.parent)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["cheap"] == [], "import tanview_drake must load nothing else"
    assert out["missing"] == [] and out["listed"] == []
    import tanview_drake

    with pytest.raises(AttributeError):
        tanview_drake.no_such_name  # noqa: B018


def test_public_api_names_the_defining_objects():
    import tanview_drake
    from tanview_drake.core import affine
    from tanview_drake.sim import diagram
    from tanview_drake.systems.adaptive_controller import AdaptiveController

    assert tanview_drake.AdaptiveController is AdaptiveController
    assert tanview_drake.c_functions is affine.c_functions
    assert tanview_drake.run_reorientation is diagram.run_reorientation


@pytest.fixture(scope="module")
def diagram():
    from tanview_drake import build_reorientation_diagram, load_scenario

    return build_reorientation_diagram(load_scenario(data="camera: {width: 160, height: 120}"))


def _upstream(d, system, seen=None):
    """Every (system, output port name) that feeds `system`'s inputs, transitively through the
    diagram's connections, stopping at the station (whose outputs are the plant's side)."""
    cm = d.diagram.connection_map()
    seen = set() if seen is None else seen
    found = set()
    for (dst, _), (src, o) in cm.items():
        if dst is not system:
            continue
        found.add((src.get_name(), src.get_output_port(o).get_name()))
        if src is not d.station and src.get_name() not in seen:
            seen.add(src.get_name())
            found |= _upstream(d, src, seen)
    return found


@pytest.mark.parametrize("name", ["controller", "supervisor"])
def test_controller_and_supervisor_see_the_plant_only_through_the_camera(diagram, name):
    system = getattr(diagram, name)
    sources = _upstream(diagram, system)
    from_station = {port for sys_name, port in sources if sys_name == diagram.station.get_name()}
    # The camera's frames: the tracker's, and Step 3's of the same camera with the object finer.
    images = {"color_image", "contour_image"}
    assert "color_image" in from_station <= images, f"{name} reads the station's {from_station - images}"
    # Every input is wired, so none is silently open to a later FixValue of true state; only the
    # recorded reference view of accuracy runs is absent from a plain re-orientation.
    connected = {
        system.get_input_port(int(i)).get_name() for (dst, i) in diagram.diagram.connection_map() if dst is system
    }
    names = {system.get_input_port(i).get_name() for i in range(system.num_input_ports())}
    assert connected == names - {"reference_view"}
    # And the check can fail: the station's state feeds the loggers.
    assert ("station", "plant_state") in _upstream(diagram, diagram.logs["plant_state"])
