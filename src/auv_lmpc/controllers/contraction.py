"""The two forms of the LMPC's contraction constraint (seed eq. 9f and its sampled-data
counterpart).

``"instantaneous"`` (the seed's form)
    ``V_dot(t_k, x_k, B T_0) <= V_dot(t_k, x_k, B T_h)`` at the sampling instant: one
    linear row ``c^T T_0 <= c^T T_h`` with ``c = B^T sigma / |B^T sigma|``
    (``docs/theory.md`` §5.1). It says nothing about ``V`` at the next sample.
``"sampled"``
    ``V(t_{k+1}, F(x_k, T_0)) <= V(t_{k+1}, F(x_k, T_h))`` on the OCP's own predictor
    ``F`` (RK4 over one sample): the predicted Lyapunov value at the next sample is no
    larger under the applied thrust than under the auxiliary one. ``T_0 = T_h``
    satisfies it with equality, so the OCP stays feasible by construction, and it bounds
    ``V`` from sample to sample up to the predictor's error (``docs/theory.md`` §7.3).

:class:`SampledContraction` holds, as CasADi functions built once, the predicted value
``phi(T) = V(t_{k+1}, F(x_k, T))`` with its gradient in ``T`` (for the answer check and
for the linearised row of the real-time iteration and SQP modes,
``grad(T_bar)^T (T_0 - T_bar) <= phi(T_h) - phi(T_bar)``), the residual ``r`` of
``V = 1/2 |r|^2`` with its Jacobian (for the row's Gauss–Newton curvature in those modes'
QPs, :func:`row_curvature`), and the symbolic row on the OCP's ``X_1`` for the exact
(IPOPT) mode.

Examples
--------
>>> import numpy as np
>>> from auv_lmpc.scenario import load_scenario
>>> sc = load_scenario("case1")
>>> ctrl = sc.build_controller()
>>> row = SampledContraction(ctrl.ocp.F, ctrl.params, ctrl.law.gains)
>>> x_ref = sc.build_reference().evaluate([0.0, 0.2]).state
>>> V_h, grad = row.value(x_ref[0], np.zeros(4), x_ref[1])
>>> V_h > 0.0, grad.shape
(True, (4,))
"""

from __future__ import annotations

from typing import Any, Literal

import casadi as ca
import numpy as np

from auv_lmpc._backend import dot
from auv_lmpc.backstepping import BacksteppingGains, lyapunov_residual, lyapunov_value
from auv_lmpc.casadi_buffer import BufferedFunction
from auv_lmpc.vehicle import VehicleParams

SAMPLED_TOL_ABS = 1e-7
"""Absolute tolerance (J) of the answer check on the sampled row."""
SAMPLED_TOL_REL = 1e-5
"""Tolerance (N) on the sampled row normalised by ``|d V_next / d T|`` at ``T_h``: an answer
passes if ``V_next(T_0) <= V_next(T_h) + SAMPLED_TOL_ABS + SAMPLED_TOL_REL |grad|``."""


def sampled_tolerance(row_scale: float) -> float:
    """The answer check's tolerance (J) on the sampled row at the row scale
    ``|d V_next / d T|``: ``SAMPLED_TOL_ABS + SAMPLED_TOL_REL * row_scale``; the one
    formula for the controllers' checks and the guarantees that quote it.

    >>> sampled_tolerance(0.0) == SAMPLED_TOL_ABS
    True
    """
    return SAMPLED_TOL_ABS + SAMPLED_TOL_REL * row_scale


ContractionForm = Literal["sampled", "instantaneous"]
CONTRACTION_FORMS: tuple[str, ...] = ("sampled", "instantaneous")
"""Accepted values of ``contraction``."""


def normalised_row(c_raw: np.ndarray, d_raw: float) -> tuple[np.ndarray, float]:
    """``(c, d) / |c|`` (unit-scale row ``c^T T <= d`` in N); ``(0, 0)`` if ``|c| <= 1e-12``
    (the row then reads ``0 <= 0``)."""
    scale = float(np.sqrt(dot(c_raw, c_raw)))  # fixed order: the generated C gives the same bits
    if scale <= 1e-12:
        return np.zeros_like(c_raw), 0.0
    return c_raw / scale, float(d_raw) / scale


def row_curvature(
    residual: ca.Function, x1_bar: Any, B_0: Any, T_bar: Any, x_ref1: Any, weight: Any
) -> tuple[Any, Any, Any]:
    """The sampled row's curvature term of an SQP step in the first thrust, on CasADi
    symbols: ``weight/2 (T_0 - T_bar)^T G (T_0 - T_bar)`` as the Hessian ``weight G`` and
    the linear term ``-weight G T_bar`` of the QP in absolute variables, and ``|grad phi|``.

    ``G = J^T J`` with ``J = (dr/dx1)(x1_bar) B_0`` the Jacobian of the residual
    ``r(F(x_0, T))`` of ``V = 1/2 |r|^2`` at the linearisation point ``T_bar``
    (``B_0 = dF/dT``, ``x1_bar = F(x_0, T_bar)``), so ``grad phi = J^T r``. ``G`` is
    positive semidefinite by construction; it is the exact Hessian of ``phi`` up to the
    terms ``r_i d^2 r_i / dT^2`` (zero where ``r = 0``), as the cost's Hessian is its own
    Gauss–Newton Hessian. The QP layouts of :mod:`auv_lmpc.controllers.qp` add both terms
    to their ``T_0`` block."""
    r, J_x = residual(x1_bar, x_ref1)
    J = ca.mtimes(J_x, B_0)
    H = weight * ca.mtimes(J.T, J)
    return H, -ca.mtimes(H, T_bar), ca.norm_2(ca.mtimes(J.T, r))


class SampledContraction:
    """The predicted next-sample Lyapunov value and its gradient in the first thrust.

    Parameters
    ----------
    F
        The OCP's one-sample predictor ``X_{k+1} = F(X_k, T_k)`` (CasADi function), or
        ``F(X_k, T_k, theta)`` with model parameters (the offset-free OCP's disturbance);
        ``theta`` is then the last argument of :meth:`value` and :meth:`linearised_row`.
    params
        Nominal vehicle parameters (the inertia in ``V``).
    gains
        Backstepping gains (``V`` depends on ``Kp`` and ``Lambda``).
    """

    def __init__(self, F: ca.Function, params: VehicleParams, gains: BacksteppingGains) -> None:
        self.params = params
        self.gains = gains
        self.F = F
        nu = F.size1_in(1)
        x0 = ca.SX.sym("x0", 6)
        T = ca.SX.sym("T", nu)
        x_ref1 = ca.SX.sym("x_ref1", 6)
        theta = [ca.SX.sym("theta", F.size1_in(2))] if F.n_in() > 2 else []
        V_next = lyapunov_value(params, gains, F(x0, T, *theta), x_ref1)
        self.function = ca.Function(
            "sampled_contraction",
            [x0, T, x_ref1, *theta],
            [V_next, ca.gradient(V_next, T)],
            ["x0", "T", "x_ref1", *(["theta"] if theta else [])],
            ["V_next", "dV_next_dT"],
        ).expand()
        self._n_theta = F.size1_in(2) if theta else 0
        self._call = BufferedFunction(self.function)
        # V = 1/2 |r|^2: the residual and its Jacobian in the next state, for the
        # Gauss-Newton curvature of the row in the QP (row_curvature)
        x1 = ca.SX.sym("x1", 6)
        r = lyapunov_residual(params, gains, x1, x_ref1)
        self.residual = ca.Function(
            "lyapunov_residual",
            [x1, x_ref1],
            [r, ca.jacobian(r, x1)],
            ["x1", "x_ref1"],
            ["r", "dr_dx1"],
        ).expand()

    def value(
        self, x0: np.ndarray, T: np.ndarray, x_ref1: np.ndarray, theta: Any = None
    ) -> tuple[float, np.ndarray]:
        """``phi(T) = V(t_{k+1}, F(x0, T[, theta]))`` and ``d phi / d T``."""
        extra = [np.zeros(self._n_theta) if theta is None else theta] if self._n_theta else []
        V, g = self._call(x0, T, x_ref1, *extra)
        return float(V[0]), g

    def value_at_state(self, x1: np.ndarray, x_ref1: np.ndarray) -> float:
        """``V(t_{k+1}, x1)`` for a state ``x1`` at the next sample (e.g. the plant's)."""
        return float(lyapunov_value(self.params, self.gains, np.asarray(x1, float), x_ref1))

    def linearised_row(
        self,
        x0: np.ndarray,
        T_bar: np.ndarray,
        x_ref1: np.ndarray,
        V_h: float,
        theta: Any = None,
    ) -> tuple[np.ndarray, float]:
        """The row ``phi(T_bar) + grad^T (T_0 - T_bar) <= V_h``, normalised: ``(c, d)``
        with ``c^T T_0 <= d``."""
        V_bar, g = self.value(x0, T_bar, x_ref1, theta)
        # sums in a fixed order (no BLAS): the generated C computes the same bits
        return normalised_row(g, V_h - V_bar + dot(g, T_bar))

    def symbolic(self, X1: Any, x_ref1: Any) -> Any:
        """``V(t_{k+1}, X_1)`` on CasADi symbols (the exact row of the IPOPT mode)."""
        return lyapunov_value(self.params, self.gains, X1, x_ref1)


__all__ = [
    "SAMPLED_TOL_ABS",
    "SAMPLED_TOL_REL",
    "sampled_tolerance",
    "CONTRACTION_FORMS",
    "ContractionForm",
    "SampledContraction",
    "normalised_row",
    "row_curvature",
]
