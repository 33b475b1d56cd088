"""The rate part of [A3] with the previous thrust in the state: the candidate tube
(``docs/theory.md`` §7.5).

Write ``T* = B^+ tau_h(t, z)`` (the minimum-norm allocation of the law's force, unclipped)
and ``dtau = B T - tau_h`` for the thrust ``T`` held over a sample. The closed loop is the
law's own plus ``dtau``, exactly (the law's ``M nu_r_dot + C nu_r + D nu_r`` cancels the
plant's terms):

    e_dot = R sigma - Lambda e,
    M sigma_dot = -(C(nu) + D(nu) + R^T K_d R) sigma - R^T K_p e + dtau,

so ``d tau_h / dt = r(t, z) + K(t, z) dtau`` is affine in ``dtau`` (:func:`tube_functions`).
With ``T = T*_k + d_0`` held from ``t_k`` and ``y(s) = tau_h(s) - tau_h(t_k)``,
``dtau = B d_0 - y`` and ``y' = r + K B d_0 - K y``: in the weighted norm
``|y|_s = max_i s_i |y_i|`` the logarithmic norm ``mu`` of ``-K`` gives (Gronwall)
``|y(delta)|_s <= (F0 + |d_0| F1) growth(mu, delta)``, with ``F0 >= |r|_s``,
``F1 >= max_i s_i sum_l |(K B)_il|`` and ``mu`` bounded over ``[0, t_end] x E_rhobar`` by
interval branch and bound (:mod:`auv_lmpc.box_search`). The candidate then moves by at most
``m(c) = beta growth(mu, delta) (F0 + c F1)`` per sample (``beta = max_i sum_j |B^+_ij| / s_j``)
for a tube ``|d_0| <= c``. Over the sample ``V_dot <= -2 gamma V + sqrt(2 V) W g`` while
``|T - T*| <= W`` (:func:`tube_force_gain`), which gives the level ``rhobar`` the sample stays
in (:func:`level_over_sample`).

:func:`tube_row` evaluates the theorem at one level and width, :func:`tube_certificate`
over levels and sampling periods, :func:`count_tube_steps` checks closed loops.

Examples
--------
>>> from auv_lmpc.scenario import load_scenario
>>> from auv_lmpc.level_sets import scenario_level_sets
>>> _, sets = scenario_level_sets(load_scenario("case1"), "the tube is certified")
>>> funcs = tube_functions(sets)
>>> b = sup_over_level(funcs, sets, "F0", rho=0.01, t_end=1.0, max_boxes=400)
>>> bool(0.0 < b.lower <= b.upper < np.inf)
True
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.box_search import N_X, BoxBound, Enclosure, bound_over_level, points
from auv_lmpc.certified_region import parametrised_tau_h
from auv_lmpc.interval import enclose
from auv_lmpc.level_sets import BacksteppingLevelSets, sigma_reach
from auv_lmpc.roa_certificate import replace_fabs
from auv_lmpc.vehicle import coriolis, damping


@dataclass(frozen=True)
class TubeFunctions:
    """The functions of :func:`tube_functions`, all of ``x = (t, e3, e_1, e_2, sigma)``.

    With ``q_k`` standing for ``sign(l_k)`` (bracketed by ``[-1, 1]`` unless a box fixes
    it) and weights ``s`` (the norm ``|y|_s = max_i s_i |y_i|`` on force space):

    Attributes
    ----------
    F0 : ``(x, q) -> s_i |r_i|``: the weighted rate of ``tau_h`` with the thrust on ``T*``
    F1 : ``(x, q) -> s_i sum_l |(K B)_il|``: its gain from a thrust offset ``d``
    mu : ``(x, q) -> -K_ii + sum_{j != i} (s_i / s_j) |K_ij|``: the logarithmic norm of
        ``-K`` (row ``i``)
    allocation : ``x -> T* = B^+ tau_h``
    ells : ``x -> (l_1..l_K)``, the arguments of the ``|.|`` in ``tau_h``
    point : ``(x, dtau) -> d tau_h / dt`` at a point with ``B T - tau_h = dtau``
    enclosures : mean-value enclosures of ``F0``, ``F1``, ``mu`` and ``allocation``
    weights : ``s``
    """

    F0: ca.Function
    F1: ca.Function
    mu: ca.Function
    allocation: ca.Function
    ells: ca.Function
    point: ca.Function
    enclosures: dict[str, Enclosure]
    weights: np.ndarray


def tube_functions(sets: BacksteppingLevelSets, weights: np.ndarray | None = None) -> TubeFunctions:
    """``d tau_h / dt = r + K (B T - tau_h)`` along the closed-loop flow of the module
    docstring, split into the quantities of :class:`TubeFunctions`."""
    params, gains = sets.params, sets.law.gains
    s_w = np.ones(3) if weights is None else np.asarray(weights, dtype=float)
    t, e3, w, tau, R, nu, e = parametrised_tau_h(sets)
    raw = ca.Function("tau_h", [t, e3, w], [tau])
    (tau_p,), p, ells = replace_fabs(raw, [t, e3, w])
    dtau = ca.SX.sym("dtau", 3)
    q = ca.SX.sym("q", len(p))
    sigma = w[2:5]
    Lam, Kp, Kd = (ca.DM(np.diag(g)) for g in (gains.Lambda, gains.Kp, gains.Kd))
    e_dot = R @ sigma - Lam @ e
    force = -(coriolis(params, nu) + damping(params, nu) + R.T @ Kd @ R) @ sigma
    sigma_dot = ca.DM(np.linalg.inv(params.M)) @ (force - R.T @ (Kp @ e) + dtau)

    def total(expr: ca.SX) -> ca.SX:
        """Time derivative along the flow (``|l_k|`` frozen as ``p_k``)."""
        out = ca.jacobian(expr, t) + ca.jacobian(expr, e3) * e_dot[2]
        out = out + ca.jacobian(expr, w[0:2]) @ e_dot[0:2]
        return out + ca.jacobian(expr, sigma) @ sigma_dot

    rate = total(tau_p)
    for pk, lk, qk in zip(p, ells, [q[i] for i in range(len(p))], strict=True):
        rate = rate + ca.jacobian(tau_p, pk) * qk * total(lk)
    rate = ca.substitute(rate, ca.vertcat(*p), ca.vertcat(*[ca.fabs(lk) for lk in ells]))
    r0 = ca.substitute(rate, dtau, ca.DM.zeros(3))
    K = ca.jacobian(rate, dtau)  # the rate is affine in dtau
    KB = K @ ca.DM(params.B)
    n_T = params.B.shape[1]
    F0 = [s_w[i] * ca.fabs(r0[i]) for i in range(3)]
    F1 = [s_w[i] * sum(ca.fabs(KB[i, j]) for j in range(n_T)) for i in range(3)]
    mu = [
        -K[i, i] + sum(s_w[i] / s_w[j] * ca.fabs(K[i, j]) for j in range(3) if j != i)
        for i in range(3)
    ]
    x = [t, e3] + [w[i] for i in range(5)]
    qs = [q[i] for i in range(len(p))]
    point = ca.substitute(rate, q, ca.vertcat(*[ca.sign(lk) for lk in ells]))
    T_star = ca.DM(params.B_pinv) @ tau
    alloc = [T_star[i] for i in range(n_T)]
    return TubeFunctions(
        F0=ca.Function("F0", x + qs, F0),
        F1=ca.Function("F1", x + qs, F1),
        mu=ca.Function("mu", x + qs, mu),
        allocation=ca.Function("T_star", x, alloc),
        ells=ca.Function("ells", x, list(ells)),
        point=ca.Function("tau_rate", x + [dtau[i] for i in range(3)], [point]),
        enclosures={
            "F0": Enclosure.of(F0, x, qs, "F0_x"),
            "F1": Enclosure.of(F1, x, qs, "F1_x"),
            "mu": Enclosure.of(mu, x, qs, "mu_x"),
            "allocation": Enclosure.of(alloc, x, [], "T_star_x"),
        },
        weights=s_w,
    )


def tube_force_gain(params: Any) -> float:
    """``max_{|d|_inf <= 1} sqrt(d^T B^T M^-1 B d)`` (at a corner of the cube: the form is
    convex), so that ``|sigma^T B d| <= sqrt(2 V) W`` times it for ``|d|_inf <= W``.

    Examples
    --------
    >>> from auv_lmpc.vehicle import load_vehicle
    >>> round(tube_force_gain(load_vehicle("falcon")), 4)
    0.234
    """
    B = np.asarray(params.B, dtype=float)
    Q = B.T @ np.linalg.inv(params.M) @ B
    corners = np.array(list(product((-1.0, 1.0), repeat=B.shape[1])))
    return float(np.sqrt(np.max(np.einsum("ij,jk,ik->i", corners, Q, corners))))


def _level_boxes(
    sets: BacksteppingLevelSets, rho: float, t_end: float, t_cells: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``t_cells`` boxes covering ``[0, t_end] x`` the bounding box of ``E_rho`` over
    :data:`N_X` coordinates, and the scales of ``V = 1/2 sum scale_j x_j^2`` on ``(e3, w)``."""
    params = sets.params
    kp = np.asarray(sets.law.gains.Kp, dtype=float)
    if params.is_diagonal:
        m = np.asarray(params.M_diag, dtype=float)
    else:  # a coupled M: 1/2 lambda_min(M) |sigma|^2 <= 1/2 sigma^T M sigma, so the diagonal
        # form bounds V from below and its level set contains E_rho (boxes are dropped only
        # outside it; a point it calls inside can only refute, never prove)
        m = np.full(3, float(np.linalg.eigvalsh(np.asarray(params.M, dtype=float)).min()))
    scale = np.concatenate([[kp[2]], kp[:2], m])
    half = np.sqrt(2.0 * rho / scale)
    if not params.is_diagonal:
        half[3:] = np.minimum(half[3:], sigma_reach(params, rho))  # the ellipsoid's own box
    half[0] = min(half[0], np.pi)
    edges = np.linspace(0.0, t_end, t_cells + 1)
    lo = np.repeat(np.concatenate([[0.0], -half])[:, None], t_cells, axis=1)
    hi = np.repeat(np.concatenate([[t_end], half])[:, None], t_cells, axis=1)
    lo[0], hi[0] = edges[:-1], edges[1:]
    return lo, hi, scale


def _signs(funcs: TubeFunctions, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Brackets of ``sign(l_k)`` over each box (fixed where ``l_k`` keeps its sign)."""
    l_lo, l_hi = enclose(funcs.ells, lo, hi)
    return np.where(l_lo > 0, 1.0, -1.0), np.where(l_hi < 0, -1.0, 1.0)


def sup_over_level(
    funcs: TubeFunctions,
    sets: BacksteppingLevelSets,
    name: str,
    *,
    rho: float,
    t_end: float,
    t_cells: int = 16,
    **search: Any,
) -> BoxBound:
    """A proven upper bound of ``max_i name_i`` (``name`` one of ``"F0"``, ``"F1"``,
    ``"mu"``) over ``[0, t_end] x E_rho``; ``search`` goes to :func:`bound_over_level`."""
    enc = funcs.enclosures[name]
    fun = getattr(funcs, name)
    lo0, hi0, scale = _level_boxes(sets, rho, t_end, t_cells)

    def objective(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q_lo, q_hi = _signs(funcs, lo, hi)
        b_lo, b_hi, smear = enc.bracket(lo, hi, q_lo, q_hi)
        out = b_hi.max(axis=0)
        return np.where(np.isnan(out), np.inf, out), smear

    def point(x: np.ndarray) -> np.ndarray:
        q = np.sign(points(funcs.ells, x))
        return points(fun, np.vstack([x, q])).max(axis=0)

    return bound_over_level(objective, point, lo0, hi0, scale=scale, rho=rho, **search)


def magnitude_in_level(
    funcs: TubeFunctions,
    sets: BacksteppingLevelSets,
    *,
    rho: float,
    t_end: float,
    upper: np.ndarray,
    lower: np.ndarray,
    t_cells: int = 16,
    **search: Any,
) -> BoxBound:
    """A bound of ``max_i max(T*_i / upper_i, -T*_i / |lower_i|)`` over ``[0, t_end] x
    E_rho``: at most 1 means ``T*`` is inside the magnitude box there."""
    lo0, hi0, scale = _level_boxes(sets, rho, t_end, t_cells)
    up = np.asarray(upper, dtype=float)[:, None]
    low = np.abs(np.asarray(lower, dtype=float))[:, None]
    empty = np.zeros((0, 1))

    def objective(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        none = np.broadcast_to(empty, (0, lo.shape[1]))
        a_lo, a_hi, smear = funcs.enclosures["allocation"].bracket(lo, hi, none, none)
        out = np.maximum(a_hi / up, -a_lo / low).max(axis=0)
        return np.where(np.isnan(out), np.inf, out), smear

    def point(x: np.ndarray) -> np.ndarray:
        vals = points(funcs.allocation, x)
        return np.maximum(vals / up, -vals / low).max(axis=0)

    return bound_over_level(objective, point, lo0, hi0, scale=scale, rho=rho, **search)


def _rates_at(funcs: TubeFunctions, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``r`` (3, n) and ``K`` (n, 3, 3) at the columns of ``x`` (true values)."""
    zero = np.zeros((3, x.shape[1]))
    r = points(funcs.point, np.vstack([x, zero]))
    K = np.empty((x.shape[1], 3, 3))
    for j in range(3):
        unit = zero.copy()
        unit[j] = 1.0
        K[:, :, j] = (points(funcs.point, np.vstack([x, unit])) - r).T
    return r, K


def choose_weights(
    sets: BacksteppingLevelSets, *, t_end: float, delta: float, step: float, n_times: int = 64
) -> np.ndarray:
    """Force-space weights ``s`` (``s_1 = 1``) that maximise the tube width the theorem
    allows at the reference itself (``z = 0`` at ``n_times`` instants). Any positive
    weights give a valid bound; these only make it less conservative."""
    from scipy.optimize import minimize

    funcs = tube_functions(sets)
    x = np.zeros((N_X, n_times))
    x[0] = np.linspace(0.0, t_end, n_times, endpoint=False)
    r, K = _rates_at(funcs, x)
    B, Bp = np.asarray(sets.params.B), np.abs(np.asarray(sets.params.B_pinv))
    KB = np.abs(K @ B)

    def width(logs: np.ndarray) -> float:
        s = np.exp(np.concatenate([[0.0], logs]))
        F0 = float(np.max(s[:, None] * np.abs(r)))
        F1 = float(np.max(s[None, :] * KB.sum(axis=2)))
        ratio = s[:, None] / s[None, :]
        off = (ratio[None] * np.abs(K)).sum(axis=2) - np.abs(np.diagonal(K, axis1=1, axis2=2))
        mu = float(np.max(off - np.diagonal(K, axis1=1, axis2=2)))
        beta = float(np.max(Bp @ (1.0 / s)))
        gain = beta * growth(mu, delta)
        return (step - gain * F0) / (1.0 + gain * F1)

    starts = [np.zeros(2), np.array([0.0, 2.0]), np.array([0.0, -2.0]), np.array([1.0, 1.0])]
    best = max(
        (minimize(lambda v: -width(v), x0, method="Nelder-Mead") for x0 in starts),
        key=lambda res: -res.fun,
    )
    return np.exp(np.concatenate([[0.0], np.clip(best.x, -8.0, 8.0)]))


def growth(mu: float, delta: float) -> float:
    """``int_0^delta e^{mu s} ds``: the Gronwall factor of the logarithmic norm ``mu``.

    Examples
    --------
    >>> growth(0.0, 0.2), round(growth(-5.0, 0.2), 4), round(growth(5.0, 0.2), 4)
    (0.2, 0.1264, 0.3437)
    """
    if abs(mu * delta) < 1e-12:
        return float(delta)
    with np.errstate(over="ignore"):  # an unbounded mu gives an infinite factor
        return float(np.expm1(mu * delta) / mu)


def level_over_sample(rho: float, W: float, gamma: float, g: float, delta: float) -> float:
    """``rhobar``: ``V`` over a sample that starts in ``{V <= rho}`` with the thrust within
    ``W`` of ``T*`` throughout (module docstring: ``d sqrt(V)/dt <= -gamma sqrt(V) + b``,
    ``b = W g / sqrt 2``).

    Examples
    --------
    >>> level_over_sample(1.0, 0.0, 1.0, 0.2, 0.2)  # no offset: the law decreases V
    1.0
    >>> round(level_over_sample(0.0, 10.0, 1.0, 0.2, 0.2), 4)
    0.0657
    """
    b = W * g / np.sqrt(2.0)
    root = np.sqrt(rho)
    end = np.exp(-gamma * delta) * root + (b / gamma) * (1.0 - np.exp(-gamma * delta))
    return float(max(root, end) ** 2)


@dataclass(frozen=True)
class TubeRow:
    """The theorem's numbers at one level ``rho`` and sample width ``W`` (§7.5).

    Attributes
    ----------
    rho, W : the level at the sampling instants and the bound on ``|T - T*|`` over a sample
    rho_bar : the level the sample stays in
    F0, F1, mu : proven bounds on ``[0, t_end] x E_rhobar`` (:class:`TubeFunctions`)
    beta : ``max_i sum_j |B^+_ij| / s_j``
    move_c0 : ``m(0) = beta growth(mu) F0`` (N): the candidate's move with the thrust on ``T*``
    gain : ``beta growth(mu) F1``: the move per newton of tube
    c_max : the widest tube with ``c + m(c) <= W`` (N; ``< 0``: none)
    invariant : ``sqrt(rho) >= W g / (sqrt 2 gamma)``: ``{V <= rho}`` is invariant
    bounds : the three branch-and-bound results
    """

    rho: float
    W: float
    rho_bar: float
    F0: float
    F1: float
    mu: float
    beta: float
    move_c0: float
    gain: float
    c_max: float
    invariant: bool
    bounds: dict[str, BoxBound]

    def move(self, c: float) -> float:
        """``m(c)`` (N): the proven bound on ``|T*_{k+1} - T*_k + ...|`` of the theorem."""
        return self.move_c0 + self.gain * c

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        out = {k: getattr(self, k) for k in ("rho", "W", "rho_bar", "F0", "F1", "mu", "beta")}
        out.update(
            move_c0_N=self.move_c0,
            move_per_N_of_tube=self.gain,
            c_max_N=self.c_max,
            closes=bool(self.c_max >= 0.0),
            level_invariant=self.invariant,
            bounds={k: b.as_dict() for k, b in self.bounds.items()},
        )
        return out


def tube_row(
    funcs: TubeFunctions,
    sets: BacksteppingLevelSets,
    *,
    rho: float,
    W: float,
    gamma: float,
    delta: float,
    t_end: float,
    **search: Any,
) -> TubeRow:
    """:class:`TubeRow` at ``(rho, W)``: the three bounds by branch and bound on ``E_rhobar``."""
    g = tube_force_gain(sets.params)
    rho_bar = level_over_sample(rho, W, gamma, g, delta)
    bounds = {
        name: sup_over_level(funcs, sets, name, rho=rho_bar, t_end=t_end, **search)
        for name in ("F0", "F1", "mu")
    }
    F0, F1, mu = (bounds[k].upper for k in ("F0", "F1", "mu"))
    beta = float(np.max(np.abs(np.asarray(sets.params.B_pinv)) @ (1.0 / funcs.weights)))
    factor = beta * growth(mu, delta)
    move_c0, gain = factor * F0, factor * F1
    c_max = (W - move_c0) / (1.0 + gain)
    invariant = bool(np.sqrt(rho) >= W * g / (np.sqrt(2.0) * gamma))
    return TubeRow(rho, W, rho_bar, F0, F1, mu, beta, move_c0, gain, c_max, invariant, bounds)


LEVEL_FRACTIONS = (1.0, 0.01, 0.001)
"""Levels tried, as fractions of the top level (the certified one)."""
WIDTH_FRACTIONS = (1.0, 0.3, 0.1)
"""Sample widths ``W`` tried, as fractions of ``Delta T``."""
DELTA_FRACTIONS = (1.0, 0.5, 0.2, 0.1, 0.05)
"""Sampling periods tried, as fractions of the scenario's (``Delta T`` scales with it)."""


@dataclass(frozen=True)
class TubeSettings:
    """Effort of :func:`tube_certificate`: a screening budget for every row, a full one for
    rows whose sampled values leave room for a tube.

    Attributes
    ----------
    screen_boxes, full_boxes, full_seconds : branch-and-bound budgets per bound
    levels, widths, deltas : the fractions tried (of the top level, of ``Delta T``, of the
        scenario's sampling period)
    """

    screen_boxes: int = 1500
    full_boxes: int = 20_000
    full_seconds: float = 20.0
    levels: tuple[float, ...] = LEVEL_FRACTIONS
    widths: tuple[float, ...] = WIDTH_FRACTIONS
    deltas: tuple[float, ...] = DELTA_FRACTIONS


def tube_certificate(
    sets: BacksteppingLevelSets,
    *,
    rho_top: float,
    delta: float,
    rate_max: float,
    gamma: float,
    t_end: float,
    settings: TubeSettings | None = None,
) -> dict[str, Any]:
    """The rate theorem of §7.5 on ``sets``: per sampling period (the scenario's and
    :data:`DELTA_FRACTIONS` of it, ``Delta T = rate_max delta``) and level
    (:data:`LEVEL_FRACTIONS` of ``rho_top``) the widest proven tube over the widths
    :data:`WIDTH_FRACTIONS`, and whether ``T*`` is proven inside the magnitude box there.

    A row is first bounded with the screening budget; where even the values found at
    points of the set leave no tube (``c_max < 0`` from the lower estimates), this proof
    cannot close there and the row is not refined (``"screened_out"``).
    """
    settings = settings or TubeSettings()
    step0 = rate_max * delta
    weights = choose_weights(sets, t_end=t_end, delta=delta, step=step0)
    funcs = tube_functions(sets, weights)
    limits_hi = np.full(sets.params.B.shape[1], sets.thrust_max)
    levels = [rho_top * f for f in settings.levels]
    magnitude = {
        rho: magnitude_in_level(
            funcs,
            sets,
            rho=rho,
            t_end=t_end,
            upper=limits_hi,
            lower=-limits_hi,
            target=1.0,
            max_boxes=settings.full_boxes,
            max_seconds=settings.full_seconds,
        )
        for rho in levels
    }
    g = tube_force_gain(sets.params)
    beta = float(np.max(np.abs(np.asarray(sets.params.B_pinv)) @ (1.0 / weights)))
    rows: list[dict[str, Any]] = []
    for frac in settings.deltas:
        d = delta * frac
        step = rate_max * d
        for rho in levels:
            best: dict[str, Any] | None = None
            for wf in settings.widths:
                W = wf * step
                common = dict(rho=rho, W=W, gamma=gamma, delta=d, t_end=t_end)
                row = tube_row(funcs, sets, **common, max_boxes=settings.screen_boxes)
                F0, F1, mu = (row.bounds[k].lower for k in ("F0", "F1", "mu"))
                factor = beta * growth(mu, d)
                c_points = (W - factor * F0) / (1.0 + factor * F1)
                status = "screened_out"
                if c_points >= 0.0:
                    row = tube_row(
                        funcs,
                        sets,
                        **common,
                        max_boxes=settings.full_boxes,
                        max_seconds=settings.full_seconds,
                    )
                    status = "bounded"
                entry = {
                    "delta_s": d,
                    "delta_T_N": step,
                    "status": status,
                    "c_max_sampled_values_N": c_points,
                    "magnitude_proven": magnitude[rho].status == "target",
                    **row.as_dict(),
                }
                entry["proven"] = bool(
                    status == "bounded" and row.c_max >= 0.0 and entry["magnitude_proven"]
                )
                if best is None or entry["c_max_N"] > best["c_max_N"]:
                    best = entry
            assert best is not None
            rows.append(best)
    at_delta = [r for r in rows if r["delta_s"] == delta]
    closing = [r for r in rows if r["proven"]]
    return {
        "theorem": "docs/theory.md section 7.5: with |T_k - T_h(k)| <= c, V(t_k) <= rho and"
        " |T_{k-1} - T*_k| <= Delta T, tau_h is attained at step k and |T_k - T*_{k+1}| <="
        " c + m(c) <= W <= Delta T, the sample staying in {V <= rho_bar}",
        "weights": weights.tolist(),
        "force_gain_g": g,
        "gamma_per_s": gamma,
        "magnitude": {str(rho): b.as_dict() for rho, b in magnitude.items()},
        "rows": rows,
        "closes_at_scenario_delta": any(r["proven"] for r in at_delta),
        "widest_proven_tube_at_scenario_delta_N": max(
            (r["c_max_N"] for r in at_delta if r["proven"]), default=None
        ),
        "largest_delta_that_closes_s": max((r["delta_s"] for r in closing), default=None),
        "method": "interval branch and bound (mean-value form) of the rate of tau_h in the"
        " closed-loop form, logarithmic-norm Gronwall bound over one sample; a proof,"
        " conservative",
    }


def count_tube_steps(
    result: Any, sets: BacksteppingLevelSets, *, rho: float, step_limit: np.ndarray
) -> dict[str, Any]:
    """Per closed loop: the steps in the augmented set ``Omega`` (``V(t_k) <= rho``,
    ``|T_{k-1} - T*_k| <= Delta T``, ``T*_k`` in the magnitude box), the first of them,
    and after it the steps where ``tau_h`` was not attained (``saturated``) or ``T*_k``
    was outside the rate box around ``T_{k-1}`` (the candidate rate-clipped), with the
    largest ``|T_k - T*_k|`` and ``|T*_{k+1} - T*_k|`` seen there."""
    P = sets.params
    n = min(len(result.commands), len(result.states) - 1)
    T_star = np.empty((n, P.B.shape[1]))
    V = np.empty(n)
    for k in range(n):
        law = sets.law.evaluate(result.states[k], result.reference.at(k), 0)
        T_star[k] = P.B_pinv @ law.tau
        V[k] = law.V
    C = np.asarray(result.commands[:n], dtype=float)
    sat = np.asarray(result.saturated[:n], dtype=float) if result.saturated is not None else None
    gap_prev = np.full(n, np.inf)
    gap_prev[1:] = np.max(np.abs(C[:-1] - T_star[1:]), axis=1)
    in_box = np.max(np.abs(T_star), axis=1) <= sets.thrust_max
    clipped = gap_prev > float(np.min(step_limit))
    omega = np.less_equal(V, rho) & ~clipped & in_box
    first = int(np.argmax(omega)) if np.any(omega) else None
    out: dict[str, Any] = {"steps": n, "steps_in_omega": int(omega.sum()), "first_in_omega": first}
    if first is None:
        return out
    tail = slice(first, n)
    out.update(
        steps_after_entry=n - first,
        left_omega_after_entry=int((~omega[tail]).sum()),
        rate_clipped_after_entry=int(clipped[tail].sum()),
        not_attained_after_entry=None if sat is None else int(np.nansum(sat[tail])),
        max_thrust_to_T_star_after_entry_N=float(np.max(np.abs(C[tail] - T_star[tail]))),
        max_T_star_move_after_entry_N=float(np.max(np.abs(np.diff(T_star[tail], axis=0))))
        if n - first > 1
        else 0.0,
    )
    return out


__all__ = [
    "TubeFunctions",
    "TubeRow",
    "TubeSettings",
    "choose_weights",
    "count_tube_steps",
    "growth",
    "level_over_sample",
    "magnitude_in_level",
    "sup_over_level",
    "tube_certificate",
    "tube_force_gain",
    "tube_functions",
    "tube_row",
]
