"""A proven Lipschitz constant of ``V_dot`` along the flow: the ``L`` of theorem [T5]
(``docs/theory.md`` §7.3), so that its largest sampling period is a proof, not a sample.

[T5] needs ``L >= |d/dt V_dot(t, x(t), B T)|`` along solutions that stay in the level set,
uniformly over constant admissible thrusts ``T``. With the state parametrised by
``(t, e_3, w)`` as in :mod:`auv_lmpc.certified_region` (``w = (e_1, e_2, sigma)``), and
``B T`` in place of ``tau``, (3.6) reads

    V_dot = sigma . (B T - tau_h) - sigma^T R^T K_d R sigma - sigma^T D(nu) sigma
            - e^T K_p Lambda e,

and its derivative along the flow is ``d_t + d_e3 e3_dot + d_w12 e12_dot + d_sigma sigma_dot``
with ``e_dot = R sigma - Lambda e`` and ``sigma_dot = M^-1 (B T - C(nu) nu - D(nu) nu) -
nu_r_dot``; each ``|l_k|`` (``l_k`` = ``u``, ``v``, ``r``) contributes ``sign(l_k) dl_k/dt``
with the sign bracketed by ``[-1, 1]``. :func:`vdot_lipschitz_bound` brackets this by interval
arithmetic (:func:`auv_lmpc.interval.enclose`) over cells of ``[0, t_end]`` times heading-error
cells times the bounding box of the rest of ``E_rho`` times the thrust box: a proof
(conservative: the bounding box and the natural interval extension over-estimate), with the
same round-to-nearest caveat and widening as :mod:`auv_lmpc.roa_certificate`.

Examples
--------
>>> from auv_lmpc.scenario import load_scenario
>>> from auv_lmpc.level_sets import scenario_level_sets
>>> _, sets = scenario_level_sets(load_scenario("case1-sampled"), "L is bounded")
>>> L = vdot_lipschitz_bound(sets, rho=1.0, t_end=1.0, t_cell=0.5, n_e3=2)
>>> bool(np.isfinite(L) and L > 0)
True
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from auv_lmpc.controllers.lmpc_base import CONTRACTION_TOL, LIMIT_TOL
from auv_lmpc.interval import enclose
from auv_lmpc.level_sets import BacksteppingLevelSets
from auv_lmpc.rate_bound import level_cells, rate_along_flow
from auv_lmpc.roa_certificate import EPS_ABS, EPS_REL
from auv_lmpc.vehicle import VehicleParams, damping


def vdot_rate_function(sets: BacksteppingLevelSets) -> tuple[ca.Function, ca.Function]:
    """``d/dt V_dot(t, x(t), B T)`` along the flow under a constant ``T``, as an SX function
    of the scalars ``(t, e_3, w_1..w_5, T_1..T_n, q_1..q_K)``, ``q_k`` standing for
    ``sign(l_k)`` (module docstring), and the function giving the ``l_k``
    (:func:`auv_lmpc.rate_bound.rate_along_flow`)."""
    params, gains = sets.params, sets.law.gains
    Kd, Kp, Lam = (ca.DM(np.diag(g)) for g in (gains.Kd, gains.Kp, gains.Lambda))

    def v_dot(T: ca.SX, tau_h: ca.SX, R: ca.SX, nu: ca.SX, e: ca.SX, w: ca.SX) -> ca.SX:
        sigma = w[2:5]
        return (
            ca.dot(sigma, ca.DM(params.B) @ T - tau_h)
            - ca.dot(R @ sigma, Kd @ (R @ sigma))
            - ca.dot(sigma, damping(params, nu) @ sigma)
            - ca.dot(e, Kp @ (Lam @ e))
        )

    return rate_along_flow(sets, v_dot, "v_dot_rate")


def vdot_lipschitz_bound(
    sets: BacksteppingLevelSets,
    *,
    rho: float,
    t_end: float,
    t_cell: float = 0.25,
    n_e3: int = 16,
) -> float:
    """``L >= sup |d/dt V_dot|`` on ``[0, t_end] x E_rho`` over every constant admissible
    thrust (W/s; module docstring), on cells of ``t_cell`` seconds times ``n_e3``
    heading-error cells; ``inf`` if a bracket is unbounded."""
    fun = vdot_rate_function(sets)[0]
    n_q = fun.n_in() - 7 - sets.params.B.shape[1]
    cells = level_cells(sets, rho=rho, t_end=t_end, t_cell=t_cell, n_e3=n_e3, n_q=n_q)
    lo, hi = enclose(fun, *cells)
    bound = np.maximum(np.abs(lo), np.abs(hi))
    if not np.all(np.isfinite(bound)):
        return float("inf")
    return float(bound.max() * (1.0 + EPS_REL) + EPS_ABS)


DROPPED_ROW_TERM = 2e-9
"""``epsilon_0`` of [T5]: the dropped-row term of ``docs/theory.md`` §5.1 (W)."""


def t5_largest_delta(gamma: float, rho: float, L: float, params: VehicleParams) -> float:
    """The largest ``delta`` (s) with the hypothesis ``beta / gamma <= rho`` of [T5],
    ``beta = kappa^2 / (4 gamma) + L delta / 2 + epsilon_0``: ``2 (gamma rho - kappa^2 / (4 gamma)
    - epsilon_0) / L`` (0 if negative), with ``kappa = eps_c |B| sqrt(2 / lambda_min(M))`` and
    the accepted move's tolerance ``eps_c = CONTRACTION_TOL + LIMIT_TOL sqrt(n)`` ([T3](iii)).

    Examples
    --------
    >>> from auv_lmpc.vehicle import load_vehicle
    >>> d = t5_largest_delta(1.0, 25.0, 4e5, load_vehicle("falcon"))
    >>> bool(abs(d - 2 * 25.0 / 4e5) < 1e-9)
    True
    """
    eps_c = CONTRACTION_TOL + LIMIT_TOL * np.sqrt(params.B.shape[1])
    lam_min = float(np.linalg.eigvalsh(np.asarray(params.M, dtype=float)).min())
    kappa = eps_c * float(np.linalg.norm(params.B, 2)) * np.sqrt(2.0 / lam_min)
    room = gamma * rho - kappa**2 / (4.0 * gamma) - DROPPED_ROW_TERM
    return float(max(0.0, 2.0 * room / L)) if L > 0 else float("inf")


__all__ = [
    "DROPPED_ROW_TERM",
    "t5_largest_delta",
    "vdot_lipschitz_bound",
    "vdot_rate_function",
]
