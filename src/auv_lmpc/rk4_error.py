"""A proven bound of the predictor's integration error: hypothesis [H1] of theorem [T5s]
(``docs/theory.md`` §7.3), by interval arithmetic on a second-order Taylor comparison.

The predictor ``F`` is one classical RK4 step of length ``h = delta`` (``rk4_substeps = 1``)
of the model ``x' = f(x, T)`` with the thrust held; ``Phi`` is the exact flow of the same
model (the plant under [A2]). The damping ``|u| u``, ``|v| v``, ``|r| r`` makes ``f`` only
``C^{1,1}``: ``Df`` is Lipschitz, its derivative ``D^2 f`` exists almost everywhere and is
bracketed (``d/dv (2 |v|) = 2 sign(v)``, in ``[-2, 2]`` on a box that holds ``v = 0``). That
is enough for an ``O(h^3)`` bound. Compare both with the Taylor polynomial
``P = x + h f + h^2/2 Df f`` (``f``, ``Df`` at the start point):

* exact flow: ``x(h) - P = int_0^h (h - s)^2 / 2 x'''(s) ds`` (``x'' = Df f`` is absolutely
  continuous), so ``|x(h) - P| <= h^3 / 6 sup |x'''|`` with ``x''' = D^2 f[f, f] + Df Df f``;
* RK4: with ``k_2 = f + h/2 Df k_1 + r_2`` (``|r_2,i| <= 1/2 (h/2)^2 sum_jk |D^2 f_i,jk| |f_j|
  |f_k|``), likewise ``k_3`` and ``k_4``, the four stages sum to
  ``x_RK - P = h^2/6 Df [(k_2 - f) + (k_3 - f)] + h/6 (2 r_2 + 2 r_3 + r_4)``, and
  ``|k_j - f| <= h/2 |Df| |f|``: ``|x_RK - P| <= h^3/6 (Q + |Df|^2 |f|)`` with
  ``Q_i = sum_jk |D^2 f_i,jk| |f_j| |f_k|``.

Every supremum is taken over a box ``B`` that holds the exact solution *and* every RK4
stage point: an a-priori (Picard) enclosure ``X_0 + [0, h] f(B, T) ⊆ B`` of the start box
``X_0`` (only the heading and the body velocity matter; ``f`` does not depend on the
position). The error in the state is turned into one in ``W = |w|``,
``w = (sqrt(K_p/2) e, F sigma / sqrt 2)`` at ``t + delta`` (``sigma = nu - R^T (eta_d_dot -
Lambda e)``), by ``|W(x_1) - W(x_2)| <= |w(x_1) - w(x_2)|`` and the Lipschitz bounds of
``w`` in ``x`` (``|R(a) - R(b)| <= |a - b|``).

:func:`predictor_error_bound` takes the supremum of this bound over the level set
``[0, t_end] x E_rho`` and every thrust of the magnitude box by the interval branch and
bound of :mod:`auv_lmpc.box_search` (start boxes in the coordinates
``(t, e3, e_1, e_2, sigma)``): ``eps_F`` of [H1], a proof (with the round-to-nearest caveat
and widening of :mod:`auv_lmpc.roa_certificate`). It also bounds the row scale
``|d V_next / d T|`` that sets the answer check's tolerance ([H3]).

Examples
--------
>>> from auv_lmpc.scenario import load_scenario
>>> from auv_lmpc.level_sets import scenario_level_sets
>>> _, sets = scenario_level_sets(load_scenario("case1-sampled"), "H1 is bounded")
>>> b = predictor_error_bound(sets, rho=1.0, delta=0.01, t_end=2.0, max_boxes=200)
>>> bool(0.0 < b.eps_predictor < 1e-2), b.substeps
(True, 1)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.box_search import N_X, BoxBound, bound_over_level
from auv_lmpc.certified_region import parametrised_tau_h
from auv_lmpc.interval import enclose
from auv_lmpc.level_sets import BacksteppingLevelSets, inertia_factor, sigma_reach
from auv_lmpc.rate_tube import _level_boxes as level_boxes
from auv_lmpc.roa_certificate import EPS_ABS, EPS_REL
from auv_lmpc.vehicle import coriolis_damping_force

PICARD_ITERATIONS = 30
"""Tries of the a-priori enclosure before a box counts as unbounded."""


class PredictorErrorError(ValueError):
    """The predictor is outside what :mod:`auv_lmpc.rk4_error` covers."""


@dataclass(frozen=True)
class FieldFunctions:
    """SX functions of ``(c_0, s_0, phi, u, v, r, T_1..T_n)``: the heading is
    ``psi_0 + phi`` with ``(c_0, s_0) = (cos psi_0, sin psi_0)``, so derivatives in the
    heading are derivatives in ``phi``.

    Attributes
    ----------
    rates : ``(phi', u', v', r')``: the part of ``f`` the enclosure needs
    taylor : ``f`` (6), ``Df`` (6 x 4, columns ``psi, u, v, r``), ``D^2 f`` (6 x 4 x 4) and
        ``x'''`` (6), flattened (the order of :func:`local_error`)
    """

    rates: ca.Function
    taylor: ca.Function


def field_functions(params: Any) -> FieldFunctions:
    """The vehicle model's right-hand side and its derivatives (:class:`FieldFunctions`)."""
    if params.cross_flow_drag is not None:
        raise PredictorErrorError(
            "vehicle: cross-flow drag makes the damping only Lipschitz, not C^{1,1}; the"
            " predictor error bound needs a Lipschitz Df"
        )
    c0, s0, phi = ca.SX.sym("c0"), ca.SX.sym("s0"), ca.SX.sym("phi")
    nu = ca.SX.sym("nu", 3)
    n_T = params.B.shape[1]
    T = ca.SX.sym("T", n_T)
    c = c0 * ca.cos(phi) - s0 * ca.sin(phi)
    s = s0 * ca.cos(phi) + c0 * ca.sin(phi)
    R = ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
    nu_dot = ca.DM(params.M_inv) @ (ca.DM(params.B) @ T - coriolis_damping_force(params, nu))
    f = ca.vertcat(R @ nu, nu_dot)
    q = ca.vertcat(phi, nu)  # the coordinates f depends on (heading, body velocity)
    f_q = f[2:6]  # q' = (r, nu_dot)
    J = ca.jacobian(f, q)
    H = [ca.jacobian(J[i, :].T, q) for i in range(6)]
    x3 = ca.jacobian(J @ f_q, q) @ f_q
    inputs = [c0, s0, phi, nu[0], nu[1], nu[2]] + [T[i] for i in range(n_T)]
    flat = [f[i] for i in range(6)]
    flat += [J[i, j] for i in range(6) for j in range(4)]
    flat += [H[i][j, k] for i in range(6) for j in range(4) for k in range(4)]
    flat += [x3[i] for i in range(6)]
    return FieldFunctions(
        rates=ca.Function("rates", inputs, [f_q[i] for i in range(4)]),
        taylor=ca.Function("taylor", inputs, flat),
    )


def _mag(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    out = np.maximum(np.abs(lo), np.abs(hi))
    return np.where(np.isnan(out), np.inf, out)


def picard_box(
    rates: ca.Function,
    cs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    nu: tuple[np.ndarray, np.ndarray],
    T_max: float,
    n_T: int,
    h: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An a-priori enclosure over ``[0, h]`` of the solutions from the start boxes.

    ``cs = (c_lo, c_hi, s_lo, s_hi)`` bracket the start heading's cosine and sine, ``nu =
    (lo, hi)`` (3, n) its body velocity. Returns ``(q_lo, q_hi, ok)``: rows ``phi, u, v, r``
    (``phi`` the heading change) with ``X_0 + [0, h] f(B) ⊆ B`` verified where ``ok``;
    where not (after :data:`PICARD_ITERATIONS` widenings) the box is unbounded.
    """
    n = nu[0].shape[1]
    x0_lo = np.vstack([np.zeros((1, n)), nu[0]])
    x0_hi = np.vstack([np.zeros((1, n)), nu[1]])
    T_lo, T_hi = np.full((n_T, n), -T_max), np.full((n_T, n), T_max)

    def image(b_lo: np.ndarray, b_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        f_lo, f_hi = enclose(
            rates,
            np.vstack([cs[0], cs[2], b_lo, T_lo]),
            np.vstack([cs[1], cs[3], b_hi, T_hi]),
        )
        return x0_lo + h * np.minimum(f_lo, 0.0), x0_hi + h * np.maximum(f_hi, 0.0)

    lo, hi = image(x0_lo, x0_hi)
    ok = np.zeros(n, dtype=bool)
    for _ in range(PICARD_ITERATIONS):
        with np.errstate(all="ignore"):  # a diverging box turns infinite: never accepted
            pad = 0.1 * (hi - lo) + 1e-9
            b_lo, b_hi = lo - pad, hi + pad
            n_lo, n_hi = image(b_lo, b_hi)
        finite = np.all(np.isfinite(b_lo) & np.isfinite(b_hi), axis=0)
        inside = finite & np.all((n_lo >= b_lo) & (n_hi <= b_hi), axis=0)
        new = inside & ~ok
        lo = np.where(new, b_lo, np.where(ok, lo, n_lo))
        hi = np.where(new, b_hi, np.where(ok, hi, n_hi))
        ok |= inside
        if ok.all():
            break
    lo = np.where(ok, lo, -np.inf)
    hi = np.where(ok, hi, np.inf)
    return lo, hi, ok


def local_error(taylor_lo: np.ndarray, taylor_hi: np.ndarray, h: float) -> np.ndarray:
    """The componentwise bound ``h^3/6 (sup|x'''| + Q + |Df|^2 |f|)`` on ``|Phi_h - F_h|``
    (module docstring) from the brackets of :attr:`FieldFunctions.taylor` over the
    enclosure, shape ``(6, n)`` (rows ``x, y, psi, u, v, r``)."""
    m = _mag(taylor_lo, taylor_hi)
    n = m.shape[1]
    f = m[0:6]
    J = m[6:30].reshape(6, 4, n)
    H = m[30:126].reshape(6, 4, 4, n)
    x3 = m[126:132]
    fq = f[2:6]  # |q'| = |(r, u', v', r')|
    Q = np.einsum("ijkn,jn,kn->in", H, fq, fq)
    JJf = np.einsum("ijn,jn->in", J, np.einsum("ijn,jn->in", J[2:6], fq))
    return h**3 / 6.0 * (x3 + Q + JJf)


@dataclass(frozen=True)
class PredictorErrorBound:
    """[H1] proven on ``{V <= rho}``.

    Attributes
    ----------
    eps_predictor : proven ``sup |W(t + delta, Phi_delta(x, T)) - W(t + delta, F_delta(x, T))|``
        over ``[0, t_end] x E_rho`` and the thrust box (W units)
    rho, delta, substeps : the level, the sampling period and the predictor's RK4 substeps
    row_scale : proven bound of ``|d V_next / d T|`` at every thrust of the box with
        ``W(t + delta, F) <= sqrt(rho)`` (the answer check's tolerance uses it)
    bound : the branch and bound of ``eps_F``
    method : what it is
    """

    eps_predictor: float
    rho: float
    delta: float
    substeps: int
    row_scale: float
    bound: BoxBound
    method: str = (
        "proof: RK4 and the exact flow both compared with the second-order Taylor"
        " polynomial, remainders from interval enclosures of f, Df, D^2f (a.e.) and x'''"
        " over an a-priori (Picard) enclosure, interval branch and bound over the level set"
        " and the thrust box"
    )

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "eps_F_proven": self.eps_predictor,
            "rho": self.rho,
            "delta_s": self.delta,
            "rk4_substeps": self.substeps,
            "row_scale_proven": self.row_scale,
            "bound": self.bound.as_dict(),
            "method": self.method,
        }


class _StartBoxes:
    """Heading and body velocity brackets of the start boxes ``(t, e3, e_1, e_2, sigma)``."""

    def __init__(self, sets: BacksteppingLevelSets) -> None:
        t, e3, w, _, R, nu, _ = parametrised_tau_h(sets)
        x = [t, e3] + [w[i] for i in range(5)]
        self.fun = ca.Function("start", x, [R[0, 0], R[1, 0], nu[0], nu[1], nu[2]])

    def __call__(
        self, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[
        tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]
    ]:
        b_lo, b_hi = enclose(self.fun, lo, hi)
        cs = (
            np.maximum(b_lo[0:1], -1.0),
            np.minimum(b_hi[0:1], 1.0),
            np.maximum(b_lo[1:2], -1.0),
            np.minimum(b_hi[1:2], 1.0),
        )
        return cs, (b_lo[2:5], b_hi[2:5])


def _reference_speed(sets: BacksteppingLevelSets, t_end: float, cell: float = 0.05) -> float:
    """Proven ``max |(x_d', y_d')|`` over ``[0, t_end]`` (interval cells of ``cell`` s)."""
    t = ca.SX.sym("t")
    ex = sets.reference.expressions(t)
    fun = ca.Function("speed", [t], [ex["x_dot"], ex["y_dot"]])
    edges = np.linspace(0.0, t_end, max(2, int(np.ceil(t_end / cell)) + 1))
    lo, hi = enclose(fun, edges[:-1], edges[1:])
    m = _mag(lo, hi)
    return float(np.sqrt(np.max(m[0] ** 2 + m[1] ** 2)))


def w_error(sets: BacksteppingLevelSets, dx: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Bound of ``|w(t, x_1) - w(t, x_2)|`` per column of the componentwise state
    difference ``dx`` (6, n), rows ``x, y, psi, u, v, r``, where ``A`` (n) bounds
    ``|eta_d_dot - Lambda e|`` in the plane at either state (module docstring):
    ``de = d eta``, ``|dsigma_i| <= |dnu_i| + A |dpsi| + lambda_xy (|de_x| + |de_y|)`` for
    ``i = u, v`` and ``|dsigma_r| <= |dr| + lambda_3 |dpsi|``, then
    ``|dw|^2 = sum_i K_p,i / 2 de_i^2 + 1/2 |F dsigma|^2 <= ... + 1/2 | |F| |dsigma| |^2``."""
    lam = np.asarray(sets.law.gains.Lambda, dtype=float)
    kp = np.asarray(sets.law.gains.Kp, dtype=float)
    Fabs = np.abs(inertia_factor(sets.params))
    lxy = float(lam[:2].max())
    de_xy = dx[0] + dx[1]
    ds = np.vstack(
        [
            dx[3] + A * dx[2] + lxy * de_xy,
            dx[4] + A * dx[2] + lxy * de_xy,
            dx[5] + lam[2] * dx[2],
        ]
    )
    return np.sqrt(
        0.5 * (kp[:, None] * dx[0:3] ** 2).sum(axis=0) + 0.5 * ((Fabs @ ds) ** 2).sum(axis=0)
    )


def _plane_offset(
    sets: BacksteppingLevelSets, e_xy: np.ndarray, nu_xy: np.ndarray, speed: float, h: float
) -> np.ndarray:
    """``A >= |eta_d_dot - Lambda e|_xy`` at ``t`` and at ``t + h`` for a start error of
    planar size ``e_xy`` and planar body speeds up to ``nu_xy`` over the sample."""
    lxy = float(np.max(np.asarray(sets.law.gains.Lambda, dtype=float)[:2]))
    return speed + lxy * (e_xy + h * (nu_xy + speed))


def predictor_error_bound(
    sets: BacksteppingLevelSets,
    *,
    rho: float,
    delta: float,
    t_end: float,
    substeps: int = 1,
    t_cells: int = 16,
    max_boxes: int = 20_000,
    max_seconds: float = 30.0,
    tol: float = 0.02,
) -> PredictorErrorBound:
    """[H1] on ``[0, t_end] x E_rho`` for the RK4 predictor of ``delta`` (module docstring).

    Raises
    ------
    PredictorErrorError
        If ``substeps`` is not 1 (the bound is derived for one RK4 step per sample), or the
        vehicle has cross-flow drag.
    """
    if substeps != 1:
        raise PredictorErrorError(
            f"rk4_substeps = {substeps}: the proven predictor error covers one RK4 step per"
            " sample only (rk4_substeps = 1, the automatic choice up to 0.26 s on the Falcon)"
        )
    params = sets.params
    funcs = field_functions(params)
    start = _StartBoxes(sets)
    n_T = params.B.shape[1]
    T_max = float(sets.thrust_max)
    h = float(delta)
    speed = _reference_speed(sets, t_end + h)

    def error(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cs, nu = start(lo, hi)
        q_lo, q_hi, _ = picard_box(funcs.rates, cs, nu, T_max, n_T, h)
        n = lo.shape[1]
        T_lo, T_hi = np.full((n_T, n), -T_max), np.full((n_T, n), T_max)
        t_lo, t_hi = enclose(
            funcs.taylor,
            np.vstack([cs[0], cs[2], q_lo, T_lo]),
            np.vstack([cs[1], cs[3], q_hi, T_hi]),
        )
        dx = local_error(t_lo, t_hi, h)
        e_xy = np.hypot(
            np.maximum(np.abs(lo[2]), np.abs(hi[2])), np.maximum(np.abs(lo[3]), np.abs(hi[3]))
        )
        nu_xy = np.hypot(
            np.maximum(np.abs(q_lo[1]), np.abs(q_hi[1])),
            np.maximum(np.abs(q_lo[2]), np.abs(q_hi[2])),
        )
        A = _plane_offset(sets, e_xy, nu_xy, speed, h)
        return w_error(sets, dx, A), dx

    def objective(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        val, _ = error(lo, hi)
        val = val * (1.0 + EPS_REL) + EPS_ABS
        smear = (hi - lo) / np.maximum(hi0 - lo0, 1e-300)[:, :1]
        return np.where(np.isfinite(val), val, np.inf), smear

    def point(x: np.ndarray) -> np.ndarray:
        return error(x, x)[0]

    lo0, hi0, scale = level_boxes(sets, rho, t_end, t_cells)
    bound = bound_over_level(
        objective,
        point,
        lo0,
        hi0,
        scale=scale,
        rho=rho,
        tol=tol,
        max_boxes=max_boxes,
        max_seconds=max_seconds,
    )
    row = row_scale_bound(sets, funcs, rho=rho, delta=h, t_end=t_end)
    return PredictorErrorBound(
        eps_predictor=float(bound.upper),
        rho=float(rho),
        delta=h,
        substeps=int(substeps),
        row_scale=row,
        bound=bound,
    )


def row_scale_bound(
    sets: BacksteppingLevelSets, funcs: FieldFunctions, *, rho: float, delta: float, t_end: float
) -> float:
    """A proven bound of ``|d V_next / d T|`` over ``E_rho``, the thrust box and predicted
    states with ``W <= sqrt(rho)``: ``V_next = |w_1|^2`` so the gradient is
    ``2 (dw/dx dF/dT)^T w_1``, with ``|dF/dT| <= h/6 (K_1 + 2 K_2 + 2 K_3 + K_4)``, ``K_1 =
    |f_T|``, ``K_2 = |f_T| + h/2 |Df| K_1`` and so on, over one enclosure of the whole
    bounding box of the level (heading unrestricted). Crude, but it only sets the answer
    check's tolerance ``1e-7 + 1e-5 |grad|``."""
    params = sets.params
    n_T = params.B.shape[1]
    h = float(delta)
    half = sigma_reach(params, rho)
    lam = np.asarray(sets.law.gains.Lambda, dtype=float)
    kp = np.asarray(sets.law.gains.Kp, dtype=float)
    e_max = np.sqrt(2.0 * rho / kp)
    speed = _reference_speed(sets, t_end)
    nu_max = (
        half
        + speed
        + lam.max() * np.sqrt((e_max**2).sum())
        + np.array([0, 0, 1]) * (_reference_yaw_rate(sets, t_end))
    )
    one = np.ones((1, 1))
    cs = (-one, one, -one, one)
    nu = (-nu_max[:, None], nu_max[:, None])
    q_lo, q_hi, ok = picard_box(funcs.rates, cs, nu, float(sets.thrust_max), n_T, h)
    if not ok.all():
        return float("inf")
    T_lo = np.full((n_T, 1), -float(sets.thrust_max))
    t_lo, t_hi = enclose(
        funcs.taylor, np.vstack([cs[0], cs[2], q_lo, T_lo]), np.vstack([cs[1], cs[3], q_hi, -T_lo])
    )
    m = _mag(t_lo, t_hi)[:, 0]
    J = np.zeros((6, 6))
    J[:, 2:6] = m[6:30].reshape(6, 4)
    fT = np.zeros((6, n_T))
    fT[3:6] = np.abs(params.M_inv @ params.B)
    K1 = fT
    K2 = fT + h / 2 * J @ K1
    K3 = fT + h / 2 * J @ K2
    K4 = fT + h * J @ K3
    dF = h / 6 * (K1 + 2 * K2 + 2 * K3 + K4)
    A = float(
        _plane_offset(
            sets,
            np.sqrt((e_max[:2] ** 2).sum()),
            np.hypot(*_mag(q_lo[1:3], q_hi[1:3])[:, 0]),
            speed,
            h,
        )
    )
    dw = np.vstack([w_error(sets, dF[:, [j]], np.array([A])) for j in range(n_T)]).T
    # |grad| = 2 |w_1 . dw/dT| <= 2 |w_1| |dw/dT e| summed over the thrusters (|.|_2 <= |.|_1)
    return float(2.0 * np.sqrt(rho) * dw.sum() * (1.0 + EPS_REL) + EPS_ABS)


def _reference_yaw_rate(sets: BacksteppingLevelSets, t_end: float, cell: float = 0.05) -> float:
    """Proven ``max |r_d|`` over ``[0, t_end]``."""
    t = ca.SX.sym("t")
    fun = ca.Function("r_d", [t], [sets.reference.expressions(t)["r_d"]])
    edges = np.linspace(0.0, t_end, max(2, int(np.ceil(t_end / cell)) + 1))
    lo, hi = enclose(fun, edges[:-1], edges[1:])
    return float(np.max(_mag(lo, hi)))


__all__ = [
    "N_X",
    "PICARD_ITERATIONS",
    "FieldFunctions",
    "PredictorErrorBound",
    "PredictorErrorError",
    "field_functions",
    "local_error",
    "picard_box",
    "predictor_error_bound",
    "row_scale_bound",
    "w_error",
]
