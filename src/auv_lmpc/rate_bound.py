"""A proven bound on how fast ``tau_h`` moves inside the certified level set, and the
condition under which the thrust-rate box cannot stop ``T_h`` from attaining it
(``docs/theory.md`` §7.5).

Along any solution of the plant under a constant admissible thrust ``T``,

    d/dt tau_h = d_t tau_h + d_z tau_h . z_dot,   z = (e, sigma),
    e_dot = R sigma - Lambda e,   sigma_dot = M^-1 (B T - C(nu) nu - D(nu) nu) - nu_r_dot,

with ``tau_h`` parametrised as in :mod:`auv_lmpc.certified_region`. :func:`rate_bound`
brackets each component over boxes covering ``[0, t_end] x E_rho x [-T_max, T_max]^n``
by interval arithmetic (the slice of the ellipsoid by its bounding box, the derivative of
``|l_k|`` by ``[-1, 1]`` times that of ``l_k``): ``D_i >= sup |d tau_h,i / dt|``, so over one
sample spent in ``E_rho``, ``|tau_h(k) - tau_h(k-1)| <= D delta`` componentwise.

**Rate condition (R).** At step ``k`` let ``m = tau_h(k-1) - B T_{k-1}`` (how far the thrust
applied over the last sample was from producing the previous demand). If the sample
stayed in ``E_rho`` and, per thruster, ``|B^+| (D delta + |m|) <= Delta T`` and
``|T_{k-1}| + |B^+| (D delta + |m|) <= T_max``, then ``T_{k-1} + B^+ (tau_h(k) - B T_{k-1})``
is in both boxes and produces ``tau_h(k)``: the allocator attains it (its least-squares
optimum is zero). :func:`count_rate_condition` checks (R) at every step of a closed loop
and counts whether ``tau_h`` was attained where it held (it must be, always).

Examples
--------
>>> from auv_lmpc.scenario import load_scenario
>>> from auv_lmpc.level_sets import scenario_level_sets
>>> _, sets = scenario_level_sets(load_scenario("case1"), "the rate is bounded")
>>> rb = rate_bound(sets, rho=0.1, t_end=1.0, t_cell=0.5, n_e3=2)
>>> bool(np.all(rb.D > 0) and np.all(np.isfinite(rb.D)))
True
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.certified_region import parametrised_tau_h
from auv_lmpc.interval import enclose
from auv_lmpc.level_sets import BacksteppingLevelSets, inertia_factor, sigma_reach
from auv_lmpc.roa_certificate import EPS_ABS, EPS_REL, replace_fabs
from auv_lmpc.vehicle import coriolis_damping_force, state_derivative


@dataclass(frozen=True)
class RateBound:
    """``D`` and what it means per sample.

    Attributes
    ----------
    D : bound on ``|d tau_h / dt|`` per component (N/s, N/s, N m/s) on ``E_rho``
    rho : the level
    per_sample : ``|B^+| D delta`` per thruster (N): the candidate's change bound in one
        sample when the previous thrust attained ``tau_h`` (``m = 0``)
    boxes : boxes bracketed
    sampled : the largest ``|d tau_h / dt|`` per component at sampled points, states and
        box-corner thrusts (a lower estimate of the true supremum, to judge ``D``)
    """

    D: np.ndarray
    rho: float
    per_sample: np.ndarray
    boxes: int
    sampled: np.ndarray | None = None

    def as_dict(self, rate_limit: np.ndarray | None = None) -> dict[str, Any]:
        """JSON-ready form, with the comparison to ``Delta T`` where given."""
        out: dict[str, Any] = {
            "rho": self.rho,
            "D_tau_dot_bound": self.D.tolist(),
            "candidate_change_per_sample_N": self.per_sample.tolist(),
            "boxes": self.boxes,
            "sampled_lower_estimate": None if self.sampled is None else self.sampled.tolist(),
            "method": "interval bound of d tau_h/dt along the flow over [0, t_end] x the"
            " bounding box of E_rho x the thrust box; a proof, conservative",
        }
        if rate_limit is not None:
            out["rate_limit_N"] = np.asarray(rate_limit, dtype=float).tolist()
            out["rate_box_never_binds_from_attained"] = bool(
                np.all(self.per_sample <= np.asarray(rate_limit))
            )
        return out


def tau_rate_function(sets: BacksteppingLevelSets) -> ca.Function:
    """``d tau_h / dt`` along the flow as an SX function of the scalars
    ``(t, e_3, w_1..w_5, T_1..T_n, q_1..q_K)``, ``q_k`` standing for ``sign(l_k)``."""
    return rate_along_flow(sets, lambda T, tau, R, nu, e, w: tau, "tau_h_rate")[0]


def rate_along_flow(
    sets: BacksteppingLevelSets,
    expression: Callable[[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX, ca.SX], ca.SX],
    name: str,
) -> tuple[ca.Function, ca.Function]:
    """The time derivative along the flow, under a constant thrust ``T``, of
    ``expression(T, tau_h, R, nu, e, w)`` (an SX expression of the parametrisation of
    :func:`auv_lmpc.certified_region.parametrised_tau_h`, ``|.|`` allowed): an SX function of
    ``(t, e_3, w_1..w_5, T_1..T_n, q_1..q_K)`` with ``q_k`` standing for ``sign(l_k)`` of the
    ``k``-th ``|l_k|``, and the function ``(t, e_3, w_1..w_5, T_1..T_n) -> (l_1..l_K)``."""
    params, gains = sets.params, sets.law.gains
    t, e3, w, tau, R, nu, e = parametrised_tau_h(sets)
    n_T = params.B.shape[1]
    T = ca.SX.sym("T", n_T)
    raw = ca.Function("expression", [t, e3, w, T], [expression(T, tau, R, nu, e, w)])
    (expr_p,), p, ells = replace_fabs(raw, [t, e3, w, T])
    q = ca.SX.sym("q", len(p))
    Lam = ca.DM(np.diag(gains.Lambda))
    e_dot = R @ w[2:5] - Lam @ e
    nu_r = nu - w[2:5]  # R^T (eta_d_dot - Lambda e), free of sigma
    nu_dot = ca.DM(params.M_inv) @ (ca.DM(params.B) @ T - coriolis_damping_force(params, nu))

    def total(expr: ca.SX, sigma_dot: ca.SX | None) -> ca.SX:
        """Time derivative along the flow (``sigma_dot`` None: ``expr`` has no sigma)."""
        d = ca.jacobian(expr, t) + ca.jacobian(expr, e3) * e_dot[2]
        d = d + ca.jacobian(expr, w[0:2]) @ e_dot[0:2]
        if sigma_dot is not None:
            d = d + ca.jacobian(expr, w[2:5]) @ sigma_dot
        return d

    sigma_dot = nu_dot - total(nu_r, None)
    rate = total(expr_p, sigma_dot)
    for pk, lk, qk in zip(p, ells, [q[i] for i in range(len(p))], strict=True):
        rate = rate + ca.jacobian(expr_p, pk) * qk * total(lk, sigma_dot)
    rate = ca.substitute(rate, ca.vertcat(*p), ca.vertcat(*[ca.fabs(lk) for lk in ells]))
    inputs = [t, e3] + [w[i] for i in range(5)] + [T[i] for i in range(n_T)]
    rate_fun = ca.Function(
        name, inputs + [q[i] for i in range(len(p))], [rate[i] for i in range(rate.numel())]
    )
    return rate_fun, ca.Function(f"{name}_abs_args", inputs, list(ells))


def level_cells(
    sets: BacksteppingLevelSets, *, rho: float, t_end: float, t_cell: float, n_e3: int, n_q: int
) -> tuple[np.ndarray, np.ndarray]:
    """Boxes covering ``[0, t_end] x E_rho x [-T_max, T_max]^n x [-1, 1]^n_q`` for the
    functions of :func:`rate_along_flow`: cells of ``t_cell`` seconds times ``n_e3``
    heading-error cells, the rest of ``E_rho`` by its bounding box. Returns ``(lo, hi)``,
    one row per input, one column per box."""
    kp = np.asarray(sets.law.gains.Kp[:2], dtype=float)
    k3 = float(sets.law.gains.Kp[2])
    e3_max = min(np.pi, float(np.sqrt(2.0 * rho / k3)))
    # the bounding box of E_rho: sigma_i reaches sqrt(2 rho (M^-1)_ii) with the full M
    w_max = np.concatenate([np.sqrt(2.0 * rho / kp), sigma_reach(sets.params, rho)])
    n_t = max(1, int(np.ceil(t_end / t_cell)))
    te = np.linspace(0.0, t_end, n_t + 1)
    ee = np.linspace(-e3_max, e3_max, n_e3 + 1)
    T0, E0 = np.meshgrid(np.arange(n_t), np.arange(n_e3), indexing="ij")
    n = T0.size
    n_T = sets.params.B.shape[1]
    lo_rows = [te[T0.ravel()], ee[E0.ravel()]] + [np.full(n, -v) for v in w_max]
    hi_rows = [te[T0.ravel() + 1], ee[E0.ravel() + 1]] + [np.full(n, v) for v in w_max]
    lo_rows += [np.full(n, -sets.thrust_max)] * n_T + [np.full(n, -1.0)] * n_q
    hi_rows += [np.full(n, sets.thrust_max)] * n_T + [np.full(n, 1.0)] * n_q
    return np.vstack(lo_rows), np.vstack(hi_rows)


def rate_bound(
    sets: BacksteppingLevelSets,
    *,
    rho: float,
    t_end: float,
    t_cell: float = 0.25,
    n_e3: int = 8,
    sampling_period: float = 0.2,
    n_samples: int = 400,
) -> RateBound:
    """``D >= sup |d tau_h / dt|`` on ``[0, t_end] x E_rho`` over every admissible thrust
    (module docstring); cells of ``t_cell`` seconds times ``n_e3`` heading-error cells."""
    fun = tau_rate_function(sets)
    kp = np.asarray(sets.law.gains.Kp[:2], dtype=float)
    k3 = float(sets.law.gains.Kp[2])
    F = inertia_factor(sets.params)
    n_T = sets.params.B.shape[1]
    cells = level_cells(
        sets, rho=rho, t_end=t_end, t_cell=t_cell, n_e3=n_e3, n_q=fun.n_in() - 7 - n_T
    )
    n = cells[0].shape[1]
    lo, hi = enclose(fun, *cells)
    D = np.maximum(np.abs(lo), np.abs(hi)).max(axis=1)
    D = D * (1.0 + EPS_REL) + EPS_ABS
    per_sample = np.abs(sets.params.B_pinv) @ D * sampling_period
    # a lower estimate of the supremum at sampled points (box-corner thrusts)
    rng = np.random.default_rng(0)
    sampled = np.zeros(3)
    h = 1e-6
    for _ in range(n_samples):
        z = rng.normal(size=6)
        z *= np.sqrt(2.0 * rho) * rng.uniform() ** (1 / 6) / np.linalg.norm(z)
        e3 = z[2] / np.sqrt(k3)
        if abs(e3) >= np.pi:
            continue
        w = np.concatenate([z[:2] / np.sqrt(kp), np.linalg.solve(F, z[3:])])
        T = sets.thrust_max * rng.choice([-1.0, 1.0], size=n_T)
        tt = float(rng.uniform(h, t_end))
        x = sets.state(np.array([w[0], w[1], e3]), w[2:], sets.reference.evaluate([tt]))
        x_dot = np.asarray(state_derivative(sets.params, x, sets.params.B @ T)).ravel()
        # central difference of the law itself along the flow (independent of ``fun``)
        ahead, back = (sets.reference.evaluate([tt + c * h]) for c in (1.0, -1.0))
        val = (
            sets.law.evaluate(x + h * x_dot, ahead, 0).tau
            - sets.law.evaluate(x - h * x_dot, back, 0).tau
        ) / (2.0 * h)
        sampled = np.maximum(sampled, np.abs(val))
    return RateBound(D=D, rho=float(rho), per_sample=per_sample, boxes=int(n), sampled=sampled)


def count_rate_condition(
    result: Any, sets: BacksteppingLevelSets, D: np.ndarray, rho: float, rate_limit: np.ndarray
) -> dict[str, int]:
    """Check condition (R) at every step of a closed loop (module docstring) with both
    samples' states in ``E_rho``; count where it held and whether ``tau_h`` was attained
    there (the allocator on the magnitude and rate boxes), and where it failed."""
    from auv_lmpc.allocation import ThrustAllocator

    alloc = ThrustAllocator(sets.params.B)
    Bp = np.abs(sets.params.B_pinv)
    T_max = sets.thrust_max
    delta = float(result.sampling_period)
    n = min(len(result.commands), len(result.states) - 1)
    counts = {"steps_in_set": 0, "condition_held": 0, "attained_where_held": 0}
    taus: list[np.ndarray] = []
    Vs: list[float] = []
    for k in range(n):
        ref = result.reference.at(k)
        out = sets.law.evaluate(result.states[k], ref, 0)
        taus.append(out.tau)
        Vs.append(out.V)
    for k in range(1, n):
        if Vs[k] > rho or Vs[k - 1] > rho:
            continue
        counts["steps_in_set"] += 1
        T_prev = np.asarray(result.commands[k - 1], dtype=float)
        m = taus[k - 1] - sets.params.B @ T_prev
        need = Bp @ (D * delta + np.abs(m))
        if np.all(need <= rate_limit) and np.all(np.abs(T_prev) + need <= T_max):
            counts["condition_held"] += 1
            lo = np.maximum(-T_max, T_prev - rate_limit)
            hi = np.minimum(T_max, T_prev + rate_limit)
            counts["attained_where_held"] += int(alloc.allocate(taus[k], lo, hi).attained)
    return counts


__all__ = [
    "RateBound",
    "count_rate_condition",
    "level_cells",
    "rate_along_flow",
    "rate_bound",
    "tau_rate_function",
]
