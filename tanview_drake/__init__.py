"""tanview_drake: uncalibrated, invariant-based tangential viewpoint control (Kutulakos and
Jagersand) on Drake's systems framework.

The math is in plain numpy modules (`affine`, `broyden`, `blobs`, `contour`, `tangent`); each
strategy LeafSystem has its own module (`light_tracker`, `affine_estimator`, `c_evaluator`,
`adaptive_controller`, `reorientation_supervisor`); `station.make_station` builds the station
from a `scenario.Scenario`, and `reorientation` wires and runs the whole diagram.
"""
__version__ = "0.1.0"
