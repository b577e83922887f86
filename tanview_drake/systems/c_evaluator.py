"""`CEvaluator`: Step 5 of the strategy. From Π(t) and the tangent plane T_p(S) = span(Ξ(0), Q)
evaluates Theorem 1's functions C1, C2 (Eq. 3) and the signed residuals s1, s2 (C_i = s_i²), and
outputs the pair that drives the controller (`residual`: "signed" or "paper").

Built with `n_lights`, it also reads the lights themselves, the affine frame and t0's view, and
fits Π(0) and Π(t) to the same lights whenever the lights seen now are not those of t0 (a light
hidden at t0 that appeared since, or one the arm hides near the goal): Π of a set of lights is the
camera linearised near that set's centroid (core/affine.py `common_signed_residuals`). When fewer
than four lights are common to both views, two lights merged into one blob now (the tracker's pair
ports) are one more common point: the blob's centroid is the image of (1 - t) X_i + t X_j, and its
image at t0 is the same blend of the two lights' images there (Eq. 1 is affine)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Context, LeafSystem, ValueProducer

from ..core import affine
from .port_types import AffineFrameValue, TangentPlane, merged_pairs

_XI0 = slice(TangentPlane.get_fields().index("xi0_x"), TangentPlane.get_fields().index("xi0_z") + 1)
_Q = slice(TangentPlane.get_fields().index("q_x"), TangentPlane.get_fields().index("q_z") + 1)


@dataclass(frozen=True)
class InitialView:
    """The `initial_view` port (Step 3): t0's tracked lights (n, 2; NaN where not seen) and the
    contour tangent [u v] measured there; None before Step 3."""

    uv: np.ndarray | None = None
    tangent: np.ndarray | None = None


class CEvaluator(LeafSystem):
    """Inputs: `projection` (8), `projection_valid` (1), `tangent_plane` (6: Ξ(0), Q),
    `tangent_plane_valid` (1); with `n_lights`, also `light_uv` (2n), `light_valid` (n),
    `rejected_lights` (n: the estimator's outliers this frame), `affine_frame` (abstract
    AffineFrameValue) and `initial_view` (abstract InitialView), each optional: left unconnected,
    C comes from `projection` and `tangent_plane` alone. Outputs: `c_functions` (2),
    `signed_residuals` (2), `control_vector` (2, NaN when undefined), `control_valid` (1).
    Stateless: a direct feedthrough of sampled inputs, so the controller sees the value of the
    latest tracked frame."""

    def __init__(self, residual: str = "signed", n_lights: int | None = None):
        super().__init__()
        if residual not in ("signed", "paper"):
            raise ValueError(f"residual must be 'signed' or 'paper', got {residual!r}")
        self.residual = residual
        self._pi = self.DeclareVectorInputPort("projection", 8)
        self._pi_valid = self.DeclareVectorInputPort("projection_valid", 1)
        self._plane = self.DeclareVectorInputPort("tangent_plane", len(TangentPlane.get_fields()))
        self._plane_valid = self.DeclareVectorInputPort("tangent_plane_valid", 1)
        self._n = n_lights
        if n_lights is not None:
            self._uv = self.DeclareVectorInputPort("light_uv", 2 * n_lights)
            self._valid = self.DeclareVectorInputPort("light_valid", n_lights)
            self._rejected = self.DeclareVectorInputPort("rejected_lights", n_lights)
            self._frame = self.DeclareAbstractInputPort("affine_frame", AbstractValue.Make(AffineFrameValue()))
            self._view0 = self.DeclareAbstractInputPort("initial_view", AbstractValue.Make(InitialView()))
            self._partner = self.DeclareVectorInputPort("light_partner", n_lights)
            self._pair_uv = self.DeclareVectorInputPort("light_pair_uv", 2 * n_lights)
            self._pair_weight = self.DeclareVectorInputPort("light_pair_weight", n_lights)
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

    def _common_view(self, context: Context) -> tuple | None:
        """(points, uv0, tangent, uv_t, used_t) when the lights used now are not t0's, else None
        (the estimator's Π(t) and the supervisor's plane are then already on one set of lights)."""
        if self._n is None or not all(p.HasValue(context) for p in (self._uv, self._valid, self._frame, self._view0)):
            return None
        frame, view0 = self._frame.Eval(context).frame, self._view0.Eval(context)
        if frame is None or view0.uv is None or view0.tangent is None:
            return None
        known = np.all(np.isfinite(frame.points), axis=1)
        used = self._valid.Eval(context) > 0.5
        if self._rejected.HasValue(context):
            used &= self._rejected.Eval(context) < 0.5
        seen0 = np.all(np.isfinite(view0.uv), axis=1)
        if np.array_equal(used & known, seen0 & known):
            return None
        uv = self._uv.Eval(context).reshape(self._n, 2).copy()
        uv[~used] = np.nan
        points, uv0 = frame.points, view0.uv
        pair_ports = (self._partner, self._pair_uv, self._pair_weight)
        if affine.common_lights(points, uv0, uv, used).sum() < 4 and all(p.HasValue(context) for p in pair_ports):
            pairs, pair_uv, pair_t = merged_pairs(*(p.Eval(context) for p in pair_ports))
            A_mid, Q, use = affine.merged_rows(points, used, pairs, pair_uv, pair_t)
            points = np.vstack([points, A_mid])
            uv0 = np.vstack([uv0, affine.merged_points(uv0, pairs, pair_t)])
            uv, used = np.vstack([uv, Q]), np.r_[used, use]
        return points, uv0, view0.tangent, uv, used

    def _compute(self, context: Context) -> np.ndarray:
        """Rows: (C1, C2), (s1, s2), the control vector."""
        if self._pi_valid.Eval(context)[0] < 0.5 or self._plane_valid.Eval(context)[0] < 0.5:
            return np.full((3, 2), np.nan)
        common = self._common_view(context)
        if common is not None:
            s = np.array(affine.common_signed_residuals(*common), float)
        else:
            Pi, _ = affine.vector_to_pi(self._pi.Eval(context))
            # `TangentPlane`'s order is Ξ(0), then Q: read as slices (this runs at every frame).
            plane = self._plane.Eval(context)
            s = np.array(affine.signed_residuals(Pi, plane[_XI0], plane[_Q]), float)
        C = s * s  # C_i = s_i² exactly (affine.signed_residuals); one null-space solve serves both
        return np.array([C, s, s if self.residual == "signed" else C])
