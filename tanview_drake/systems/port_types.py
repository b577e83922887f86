"""The layouts of the strategy's vector ports and the values of its abstract ports, named once so
that every system, test and log reads them by name instead of by index."""

from __future__ import annotations

from dataclasses import dataclass

from pydrake.common.containers import namedview

from ..core.affine import AffineFrame

# Π(t) row-major, then the image offset o(t) (Property 1: q = Π A + o).
Projection = namedview("Projection", ["pi_00", "pi_01", "pi_02", "pi_10", "pi_11", "pi_12", "o_u", "o_v"])

# T_p(S) = span(Ξ(0), Q) (Step 3): the viewing direction at t0, then the tangent's affine vector.
TangentPlane = namedview("TangentPlane", ["xi0_x", "xi0_y", "xi0_z", "q_x", "q_y", "q_z"])

TrackerStats = namedview("TrackerStats", ["n_blobs", "extra_blobs", "frames"])

# The control vector (Theorem 1): (C1, C2), or the signed residuals (s1, s2).
ControlVector = namedview("ControlVector", ["y1", "y2"])

# One control update of Steps 4-7 as the supervisor judged it: the controller's update count, its
# time, the control vector and the (clipped) joint-5/6 command it led to.
ServoRecord = namedview("ServoRecord", ["update", "t", "y1", "y2", "q5", "q6"])


@dataclass(frozen=True)
class AffineFrameValue:
    """The `affine_frame` port: the frame built in Step 2 (None until one is built) and a one-line
    message saying how it was built or why it could not be."""

    frame: AffineFrame | None = None
    message: str = ""
