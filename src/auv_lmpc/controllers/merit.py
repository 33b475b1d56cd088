"""Globalisation of the SQP mode: a backtracking line search on the exact ℓ1 merit function.

Full Gauss–Newton steps on the tracking OCP can cycle (the same step back and forth) or
run away from far starts. Following Nocedal & Wright, *Numerical Optimization* (2006),
§18.3 and Algorithm 18.3, each QP answer ``w_qp`` at the iterate ``w`` gives the direction
``d = w_qp - w``, and the step ``w + alpha d`` is accepted when it decreases the merit

    phi_mu(w) = J(w) + mu h(w),    h(w) = ||g(w) - proj_[lbg, ubg] g(w)||_1 + (same for w)

enough (Armijo): ``phi_mu(w + alpha d) <= phi_mu(w) + eta alpha D`` (plus a round-off
slack, :data:`ROUNDOFF`), with
``D = grad J^T d - mu h(w)`` the directional derivative of ``phi_mu`` along a step that
satisfies the linearised constraints (N&W eq. 18.29), halving ``alpha`` from 1 until it
holds. The penalty ``mu`` is raised when needed so that ``d`` is a descent direction
(N&W eq. 18.36, with ``sigma = 1``, ``rho = 1/2``):
``mu >= (grad J^T d + 1/2 d^T H d) / ((1 - rho) h(w))``. The cost is quadratic in ``w``,
so ``d^T H d = 2 (J(w + d) - J(w) - grad J^T d)`` exactly, without the Hessian.

Only the shooting gaps ``F(X_i, T_i) - X_{i+1}`` and ``X_0 - x0`` can be violated in
practice: the bounds and the rate and contraction rows are linear, so every QP answer
satisfies them and so does every point between two such answers.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from auv_lmpc._backend import dot
from auv_lmpc.casadi_buffer import BufferedFunction
from auv_lmpc.controllers.transcription import MultipleShootingOCP

ARMIJO = 1e-4
"""Sufficient-decrease constant ``eta`` of the Armijo test."""
MAX_HALVINGS = 12
"""Backtracking halvings at most (smallest step ``2**-12``)."""
ROUNDOFF = 1e-12
"""Relative slack of the Armijo test: near a solution the merit changes by less than its
round-off (the cost is ~1e6 with weights 1e5), and a test without slack would reject
every step there (as IPOPT relaxes its own test by a multiple of ``eps |phi|``)."""


@dataclass(frozen=True)
class LineSearchStep:
    """One globalised SQP step.

    Attributes
    ----------
    w : the new iterate ``w + alpha d``
    alpha : the accepted step length (0 if none passed the test)
    mu : the penalty parameter after the step
    accepted : whether the Armijo test passed (if not, ``w`` is the old iterate: the QP
        direction is not a descent direction of the merit, and the SQP stops)
    """

    w: np.ndarray
    alpha: float
    mu: float
    accepted: bool


class L1MeritLineSearch:
    """Backtracking Armijo line search on the ℓ1 merit of ``ocp`` (module docstring).

    Parameters
    ----------
    ocp
        The multiple-shooting OCP whose cost and constraints define the merit.

    Examples
    --------
    >>> from auv_lmpc.scenario import load_scenario
    >>> ctrl = load_scenario("case1").build_controller()
    >>> search = L1MeritLineSearch(ctrl.ocp)
    >>> problem = ctrl.prepare(0.0, np.zeros(6))
    >>> w = ctrl.initial_guess(problem)  # the auxiliary roll-out: feasible
    >>> J, h = search.merit_terms(w, problem.p)
    >>> bool(J > 0), bool(h < 1e-9)
    (True, True)
    """

    def __init__(self, ocp: MultipleShootingOCP) -> None:
        nlp = ocp.nlp()
        w, p, J, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        lbg, ubg = ca.DM(ocp.lbg), ca.DM(ocp.ubg)
        lbx, ubx = ca.DM(ocp.lbx), ca.DM(ocp.ubx)
        viol = ca.sum1(ca.fmax(0, g - ubg) + ca.fmax(0, lbg - g)) + ca.sum1(
            ca.fmax(0, w - ubx) + ca.fmax(0, lbx - w)
        )
        self._terms = ca.Function("l1_merit", [w, p], [J, viol])
        self._with_gradient = ca.Function("l1_merit_grad", [w, p], [J, ca.gradient(J, w), viol])
        # evaluated on bound buffers (no conversion per call; the same bits)
        self._terms_call = BufferedFunction(self._terms)
        self._gradient_call = BufferedFunction(self._with_gradient)

    def merit_terms(self, w: np.ndarray, p: np.ndarray) -> tuple[float, float]:
        """The cost ``J(w)`` and the ℓ1 constraint violation ``h(w)``."""
        J, h = self._terms_call(w, p)
        return float(J[0]), float(h[0])

    def step(self, w: np.ndarray, w_qp: np.ndarray, p: np.ndarray, mu: float) -> LineSearchStep:
        """Move from ``w`` towards the QP answer ``w_qp`` (module docstring)."""
        d = w_qp - w
        J0_, grad, h0_ = self._gradient_call(w, p)
        J0, h0 = float(J0_[0]), float(h0_[0])
        gd = dot(grad, d)  # fixed order: the generated C gives the same bits
        J_full, h_full = self.merit_terms(w_qp, p)
        dHd = max(0.0, 2.0 * (J_full - J0 - gd))
        if h0 > 0:
            mu = max(mu, 1.1 * (gd + 0.5 * dHd) / (0.5 * h0))
        phi0 = J0 + mu * h0
        slack = ROUNDOFF * max(1.0, abs(phi0))
        slope = gd - mu * h0
        alpha = 1.0
        J1, h1 = J_full, h_full
        for i in range(MAX_HALVINGS + 1):
            if i:
                alpha *= 0.5
                J1, h1 = self.merit_terms(w + alpha * d, p)
            ok = np.isfinite(J1) and np.isfinite(h1)
            if ok and J1 + mu * h1 <= phi0 + ARMIJO * alpha * slope + slack:
                return LineSearchStep(w_qp if i == 0 else w + alpha * d, alpha, mu, True)
        return LineSearchStep(w, 0.0, mu, False)


__all__ = ["ARMIJO", "MAX_HALVINGS", "L1MeritLineSearch", "LineSearchStep"]
