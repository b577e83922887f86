"""`CEvaluator`: Step 5 of the strategy. From Π(t) and the tangent plane T_p(S) = span(Ξ(0), Q)
evaluates Theorem 1's functions C1, C2 (Eq. 3) and the signed residuals s1, s2 (C_i = s_i²), and
outputs the pair that drives the controller (`residual`: "signed" or "paper")."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, ValueProducer

from ..core import affine
from .port_types import TangentPlane

_XI0 = slice(TangentPlane.get_fields().index("xi0_x"), TangentPlane.get_fields().index("xi0_z") + 1)
_Q = slice(TangentPlane.get_fields().index("q_x"), TangentPlane.get_fields().index("q_z") + 1)


class CEvaluator(LeafSystem):
    """Inputs: `projection` (8), `projection_valid` (1), `tangent_plane` (6: Ξ(0), Q),
    `tangent_plane_valid` (1). Outputs: `c_functions` (2), `signed_residuals` (2),
    `control_vector` (2, NaN when undefined), `control_valid` (1). Stateless: a direct feedthrough
    of sampled inputs, so the controller sees the value of the latest tracked frame."""

    def __init__(self, residual: str = "signed"):
        super().__init__()
        if residual not in ("signed", "paper"):
            raise ValueError(f"residual must be 'signed' or 'paper', got {residual!r}")
        self.residual = residual
        self._pi = self.DeclareVectorInputPort("projection", 8)
        self._pi_valid = self.DeclareVectorInputPort("projection_valid", 1)
        self._plane = self.DeclareVectorInputPort("tangent_plane", len(TangentPlane.get_fields()))
        self._plane_valid = self.DeclareVectorInputPort("tangent_plane_valid", 1)
        # One evaluation per change of the inputs serves all four outputs and every reader.
        self._cache = self.DeclareCacheEntry(
            "c_values",
            ValueProducer(
                allocate=AbstractValue.Make(np.zeros((3, 2))).Clone, calc=lambda c, v: v.set_value(self._compute(c))
            ),
            {self.all_input_ports_ticket()},
        )
        values = lambda c: self._cache.Eval(c)  # noqa: E731
        # The outputs depend on that cache entry alone, not (Drake's default) on time and every
        # state: a plant step (every 2 ms) then does not have to mark them out of date.
        only = {self._cache.ticket()}
        for name, row in (("c_functions", 0), ("signed_residuals", 1), ("control_vector", 2)):
            self.DeclareVectorOutputPort(
                name, 2, lambda c, o, row=row: o.SetFromVector(values(c)[row]), prerequisites_of_calc=only
            )
        self.DeclareVectorOutputPort(
            "control_valid",
            1,
            lambda c, o: o.SetAtIndex(0, float(np.all(np.isfinite(values(c)[2])))),
            prerequisites_of_calc=only,
        )

    def _compute(self, context: Context) -> np.ndarray:
        """Rows: (C1, C2), (s1, s2), the control vector."""
        if self._pi_valid.Eval(context)[0] < 0.5 or self._plane_valid.Eval(context)[0] < 0.5:
            return np.full((3, 2), np.nan)
        Pi, _ = affine.vector_to_pi(self._pi.Eval(context))
        # `TangentPlane`'s order is Ξ(0), then Q: read as slices (this runs at every frame).
        plane = self._plane.Eval(context)
        Xi0, Q = plane[_XI0], plane[_Q]
        s = np.array(affine.signed_residuals(Pi, Xi0, Q), float)
        C = s * s  # C_i = s_i² exactly (affine.signed_residuals); one null-space solve serves both
        return np.array([C, s, s if self.residual == "signed" else C])
