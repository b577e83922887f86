"""tanview_drake: uncalibrated, invariant-based tangential viewpoint control (Kutulakos and
Jagersand) on Drake's systems framework.

The public API is importable from here, e.g. `from tanview_drake import load_scenario,
run_reorientation`. Names are loaded on first use (PEP 562), so `import tanview_drake` stays
cheap and importing a LeafSystem never loads the simulation or the evaluation code.

Layers, lowest first (a module imports only from its own layer or lower ones):
  core/         plain-numpy math: affine frames and C1, C2 (Theorem 1), Broyden, motion, the PUMA
  vision/       image measurements: lights (blobs), contours, the Step-3 contour point
  systems/      one Drake LeafSystem per module of the strategy (Steps 1-8)
  sim/          scenario, station, the reorientation diagram and its run
  evaluation/   ground truth (the only reader of true geometry; never fed back)
  experiments/  the paper's experiments, their data written through experiments/outputs
  viz/          matplotlib figures and Meshcat
  cli/          the `tanview` command line
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# public name -> module (relative to this package) that defines it
_API = {
    # Steps 1-8 as LeafSystems
    "LightTracker": "systems.light_tracker",
    "AffineEstimator": "systems.affine_estimator",
    "CEvaluator": "systems.c_evaluator",
    "AdaptiveController": "systems.adaptive_controller",
    "ReorientationSupervisor": "systems.reorientation_supervisor",
    # scenario, station, diagram and run
    "Scenario": "sim.scenario",
    "load_scenario": "sim.scenario",
    "make_station": "sim.station",
    "build_reorientation_diagram": "sim.diagram",
    "simulate": "sim.diagram",
    "run_reorientation": "sim.diagram",
    # the affine math (Sections 3-4 of the paper)
    "factorize": "core.affine",
    "projection_matrix": "core.affine",
    "camera_vectors": "core.affine",
    "tangent_vector": "core.affine",
    "c_functions": "core.affine",
    "signed_residuals": "core.affine",
    "image_procrustes": "core.affine",
}

__all__ = sorted(_API) + ["__version__"]


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
