"""The sampled-data stability statement of the dynamic LMPC at its own sampling period,
and the numerical check of its hypotheses (``docs/theory.md`` §7.3, theorem [T5s]).

Write ``W(t, x) = sqrt(V(t, x))`` (a weighted norm of the error ``z = (e, sigma)``),
``F`` for the OCP's predictor (RK4 over one sample), ``Phi`` for the plant's exact flow
over one sample. At a step where the auxiliary thrust attains the law's force
(``B T_h = tau_h``, recorded per step as ``saturated = 0``) and ``V(t_k, x_k) <= rho``,
the sampled contraction ``V(t_{k+1}, F(x_k, T_k)) <= V(t_{k+1}, F(x_k, T_h)) + tol``
gives

    W_{k+1} <= W(t_{k+1}, F(x_k, T_k)) + eps_F            (H1: predictor error)
            <= W(t_{k+1}, F(x_k, T_h)) + eps_F + eps_c     (the row, tolerance eps_c)
            <= g(W_k) + eps_F + eps_c                      (H2: one auxiliary step)

with ``lam W + mu`` replaced by the monotone envelope ``g(W)`` of the auxiliary law's
one-step ``W`` on the predictor (H2) and ``eps = eps_F + eps_c``: if
``g(sqrt(rho)) + eps <= sqrt(rho)`` the set ``{V <= rho}`` is invariant at such steps;
``V`` cannot rise from one sample to the next while ``W_k > W_no_rise`` (the last
level with ``g(W) + eps >= W``); ``{W <= W_ultimate = g(W_no_rise) + eps}`` is invariant
and attracts every solution, geometrically (factor ``decay_per_sample`` outside twice
the no-rise level) — practical exponential stability with an explicit ultimate bound.

The hypotheses H1 and H2 are *estimated* here, not proven: H1 by sampling the set
``{V <= rho}`` at reference times over the run against the plant's DOP853 integration
(random points and the worst points of H2), H2 on the predictor by random points *and*,
per reference time, the worst point of each level sphere that a maximisation of the
one-step map finds (:mod:`auv_lmpc.one_step`: exact on its linearisation, then refined).
Every value is attained by the map, so the envelope is a lower estimate of the true
``g``; random points alone missed its maximum by far (their no-rise level is reported
next to it as ``V_no_rise_random``). :class:`SampledDataBound` says so in its
``method`` field. ``count_rises`` counts the sample-to-sample rises of ``V`` in a
closed-loop run outside ``V_inf`` at steps with and without an attained ``tau_h``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from auv_lmpc.allocation import ThrustAllocator
from auv_lmpc.backstepping import BacksteppingLaw
from auv_lmpc.controllers.contraction import SampledContraction, sampled_tolerance
from auv_lmpc.level_sets import inertia_factor
from auv_lmpc.one_step import OneStepMap
from auv_lmpc.plant import DynamicPlant, integrate_hold
from auv_lmpc.reference import Reference
from auv_lmpc.roa import BacksteppingLevelSets
from auv_lmpc.simulation import SimulationResult
from auv_lmpc.vehicle import VehicleParams


@dataclass(frozen=True)
class SampledDataBound:
    """The one-step bound ``W_{k+1} <= g(W_k) + eps`` on ``{V <= rho}`` and what follows.

    Attributes
    ----------
    rho : the level the hypotheses were checked on (J)
    delta : sampling period (s)
    eps_predictor : H1, largest sampled ``|W(Phi) - W(F)|`` (plant against predictor) over
        the set and the thrusts the sampled row admits
    eps_tolerance : the answer check's tolerance in ``W`` units
    W_no_rise : largest sampled ``W`` with ``g(W) + eps >= W``: above it ``V`` cannot rise
        from one sample to the next
    W_ultimate, V_ultimate : the ultimate bound ``g(W_no_rise) + eps`` and its square: the
        set ``{V <= V_ultimate}`` is invariant and attracts every solution in ``{V <= rho}``
    invariant : ``g(sqrt(rho)) + eps <= sqrt(rho)`` (``{V <= rho}`` is invariant)
    decay_per_sample : ``max (g(W) + eps) / W`` over sampled ``W >= 2 W_no_rise``: outside
        twice the no-rise level ``W`` contracts at least by this factor per sample
    zoh_floor : ``g(0)``: the largest one-step ``W`` of the auxiliary law started at the
        reference, over the reference times searched (what no piecewise-constant thrust
        can avoid)
    n_samples_h2, n_samples_h1 : number of sampled points (H2: random and optimised)
    V_no_rise_random : the no-rise level from the random points alone (for comparison:
        random points miss the worst direction, so it is smaller)
    level_largest_invariant : the largest level ``rho' <= rho`` at which
        ``g(sqrt(rho')) + eps <= sqrt(rho')`` holds on the estimated envelope (``{V <= rho'}``
        invariant on the estimate; 0 if none)
    method : how the hypotheses were established
    """

    rho: float
    delta: float
    eps_predictor: float
    eps_tolerance: float
    W_no_rise: float
    W_ultimate: float
    V_ultimate: float
    invariant: bool
    decay_per_sample: float
    zoh_floor: float
    n_samples_h2: int
    n_samples_h1: int
    V_no_rise_random: float
    level_largest_invariant: float
    method: str = (
        "estimate: H2 from random points of {V <= rho} and the worst point of each level"
        " sphere found by maximising the one-step map (trust-region steps on its"
        " linearisation), H1 from random and worst points against the plant; every value"
        " is attained, so this is a lower estimate of the suprema, not a proof"
    )

    @property
    def V_no_rise(self) -> float:
        """``W_no_rise^2``."""
        return self.W_no_rise**2

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {**asdict(self), "V_no_rise": self.V_no_rise}


def _points_in_level(
    rng: np.random.Generator, n: int, rho: float, sets: BacksteppingLevelSets
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` points ``(e, sigma)`` of ``{V <= rho}``: directions uniform on the sphere of
    the ``V``-weighted coordinates, levels log-uniform over ``[1e-8 rho, rho]`` (so the
    neighbourhood of the reference, where the ultimate bound is decided, is sampled)."""
    Z = rng.normal(size=(n, 6))
    Z /= np.linalg.norm(Z, axis=1, keepdims=True)
    levels = rho * 10.0 ** rng.uniform(-8.0, 0.0, size=n)
    return [sets.point(z, float(np.sqrt(2.0 * lv))) for z, lv in zip(Z, levels, strict=True)]


def envelope_bound(W0: np.ndarray, W1: np.ndarray, eps: float, W_max: float) -> dict[str, float]:
    """The monotone envelope ``g(W) = max {W1_i : W0_i <= W}`` of sampled one-step pairs
    and the levels it implies (see :class:`SampledDataBound`).

    Examples
    --------
    >>> W0 = np.array([0.01, 0.1, 0.5, 1.0])
    >>> W1 = np.array([0.05, 0.08, 0.45, 0.9])   # floor 0.05, contraction 0.9 far out
    >>> b = envelope_bound(W0, W1, 0.0, 1.0)
    >>> b["W_no_rise"], b["W_ultimate"], bool(b["invariant"])
    (0.01, 0.05, True)
    """
    order = np.argsort(W0)
    w0, g = W0[order], np.maximum.accumulate(W1[order])
    rising = np.nonzero(g + eps >= w0)[0]
    W_nr = float(w0[rising[-1]]) if rising.size else 0.0
    g_nr = float(g[rising[-1]]) if rising.size else 0.0
    far = (w0 >= 2.0 * W_nr) & (w0 > 0.0)
    decay = float(np.max((g[far] + eps) / w0[far])) if np.any(far) else float("nan")
    # the largest sampled level W' <= W_max with g(W') + eps <= W': {W <= W'} invariant
    ok = np.nonzero((g + eps <= w0) & (w0 <= W_max))[0]
    return {
        "W_no_rise": W_nr,
        "W_ultimate": g_nr + eps if rising.size else eps,
        "invariant": float(g[-1] + eps <= W_max) if w0.size else 0.0,
        "decay_per_sample": decay,
        "zoh_floor": float(np.max(W1[w0[0] >= W0])) if w0.size else float("nan"),
        "W_invariant": float(w0[ok[-1]]) if ok.size else 0.0,
    }


def one_step_bound(
    params: VehicleParams,
    law: BacksteppingLaw,
    reference: Reference,
    predictor: SampledContraction,
    *,
    rho: float,
    delta: float,
    thrust_max: float,
    t_end: float,
    n_times: int = 24,
    n_points: int = 150,
    n_predictor: int = 60,
    n_sphere_times: int = 48,
    n_radii: int = 24,
    seed: int = 0,
    eps_predictor_min: float = 0.0,
) -> SampledDataBound:
    """Estimate H1 and H2 on ``{V <= rho}`` and the ultimate bound (see the module docstring).

    Parameters
    ----------
    params, law, reference
        The nominal vehicle, the backstepping law and the reference.
    predictor
        The LMPC's predicted next-sample ``V`` (:class:`SampledContraction`).
    rho
        The level to check (``V`` units, J).
    delta
        Sampling period (s).
    thrust_max
        Per-thruster limit (N): ``T_h`` is the best thrust within it.
    t_end
        Reference times are sampled in ``[0, t_end]`` (s).
    n_times, n_points, n_predictor
        Reference times, random points per time for H2, points in total for H1 (each one
        plant integration; a third of them the worst sphere points of the outer radii).
    n_sphere_times, n_radii
        Reference times and level radii (log-spaced over ``[1e-4, 1] sqrt(rho)``) at which
        the worst point of the sphere is searched (:mod:`auv_lmpc.one_step`).
    seed
        Random seed.
    eps_predictor_min
        A predictor error already observed elsewhere (a closed loop's realised error, an
        attained value too): ``eps_F`` is at least this.
    """
    rng = np.random.default_rng(seed)
    sets = BacksteppingLevelSets(params, law, reference, thrust_max)
    alloc = ThrustAllocator(params.B)
    n_T = params.n_thrusters
    lo, hi = np.full(n_T, -thrust_max), np.full(n_T, thrust_max)
    W0: list[float] = []
    W1: list[float] = []
    row_scales: list[float] = []
    for t in np.linspace(0.0, t_end, n_times, endpoint=False):
        ref = reference.evaluate([t, t + delta])
        for e, sigma in _points_in_level(rng, n_points, rho, sets):
            x = sets.state(e, sigma, ref)
            a = alloc.allocate(law.evaluate(x, ref, 0).tau, lo, hi)
            if not a.attained:
                continue
            V1, grad = predictor.value(x, a.thrust, ref.state[1])
            W0.append(np.sqrt(sets.V(e, sigma)))
            W1.append(np.sqrt(max(V1, 0.0)))
            row_scales.append(float(np.linalg.norm(grad)))
    n_random = len(W0)
    # H2 by maximisation: the worst point of each level sphere per reference time
    zmap = OneStepMap(params, law, predictor.F, thrust_max)
    radii = np.sqrt(rho) * np.logspace(-4.0, 0.0, n_radii)
    sphere_times = np.linspace(0.0, t_end, n_sphere_times, endpoint=False)
    for t in sphere_times:  # from the reference itself (W = 0): the zero-order-hold floor
        W0.append(0.0)
        W1.append(
            float(np.linalg.norm(zmap.evaluate(np.zeros(6), reference.evaluate([t, t + delta]))[0]))
        )
    sphere = zmap.sphere_envelope(reference, delta, sphere_times, radii)
    worst_outer: list[tuple[float, np.ndarray]] = []
    for pt in sphere:
        if not pt.attained:
            continue
        W0.append(pt.W0)
        W1.append(pt.W1)
        if radii[-3] <= pt.W0:
            worst_outer.append((pt.t, pt.w))
    # H1: the predictor against the plant, at random points and at thrusts the sampled row
    # admits there (T_h itself and random admissible thrusts with V_next(T) <= V_next(T_h)).
    plant = DynamicPlant(params)
    eps_F = 0.0
    n_worst = min(len(worst_outer), n_predictor // 3)
    n_rand = n_predictor - n_worst
    chosen = rng.permutation(len(worst_outer))[:n_worst]
    points = [
        (float(t), *zmap.error_from_coordinates(w)) for t, w in (worst_outer[i] for i in chosen)
    ]
    times = rng.uniform(0.0, t_end, size=n_rand)
    points += [
        (float(t), e, sigma)
        for t, (e, sigma) in zip(times, _points_in_level(rng, n_rand, rho, sets), strict=True)
    ]
    for j, (t, e, sigma) in enumerate(points):
        ref = reference.evaluate([t, t + delta])
        x = sets.state(e, sigma, ref)
        T = alloc.allocate(law.evaluate(x, ref, 0).tau, lo, hi).thrust
        V_h, _ = predictor.value(x, T, ref.state[1])
        if j % 2:
            for _ in range(50):
                T_try = rng.uniform(lo, hi)
                if predictor.value(x, T_try, ref.state[1])[0] <= V_h:
                    T = T_try
                    break
        x_plant = integrate_hold(plant, float(t), x, T, delta)
        V_pred, _ = predictor.value(x, T, ref.state[1])
        V_true = float(predictor.value_at_state(x_plant, ref.state[1]))
        eps_F = max(eps_F, abs(np.sqrt(max(V_true, 0.0)) - np.sqrt(max(V_pred, 0.0))))
    # The answer check accepts V_pred <= V_aux + tol: W_pred <= W_aux + sqrt(tol).
    tol = sampled_tolerance(max(row_scales) if row_scales else 0.0)
    eps_c = float(np.sqrt(tol))
    eps_F = max(eps_F, float(eps_predictor_min))
    eps = eps_F + eps_c
    env = envelope_bound(np.asarray(W0), np.asarray(W1), eps, float(np.sqrt(rho)))
    env_random = envelope_bound(
        np.asarray(W0[:n_random]), np.asarray(W1[:n_random]), eps, float(np.sqrt(rho))
    )
    return SampledDataBound(
        rho=float(rho),
        delta=float(delta),
        eps_predictor=float(eps_F),
        eps_tolerance=eps_c,
        W_no_rise=env["W_no_rise"],
        W_ultimate=env["W_ultimate"],
        V_ultimate=env["W_ultimate"] ** 2,
        invariant=bool(env["invariant"]),
        decay_per_sample=env["decay_per_sample"],
        zoh_floor=env["zoh_floor"],
        n_samples_h2=len(W0),
        n_samples_h1=len(points),
        V_no_rise_random=env_random["W_no_rise"] ** 2 if n_random else float("nan"),
        level_largest_invariant=env["W_invariant"] ** 2,
    )


@dataclass(frozen=True)
class RiseCount:
    """Sample-to-sample rises of ``V`` in a closed-loop run, split by the ultimate bound
    and by whether ``tau_h`` was attained (``saturated = 0``) at the step."""

    steps_inside_level: int
    rises_above_bound_attained: int
    rises_above_bound_not_attained: int
    rises_below_bound: int
    rises_outside_level: int
    max_level_after_entering: float
    max_predictor_error: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return asdict(self)


def count_rises(result: SimulationResult, rho: float, V_inf: float) -> RiseCount:
    """Classify the rises ``V(t_{k+1}) > V(t_k)`` of ``result`` (see :class:`RiseCount`);
    ``V_inf`` is the level above which the theorem excludes a rise (``V_no_rise``).

    ``max_predictor_error`` is the largest ``|sqrt(V(t_{k+1})) - sqrt(V_pred(t_{k+1}))|``
    over the steps inside the level: the predictor error [H1] realised along the run
    (``nan`` without a recorded prediction)."""
    V = result.lyapunov
    dV = result.dV_realised
    sat = result.saturated if result.saturated is not None else np.full(V.shape, np.nan)
    ok = np.isfinite(dV)
    inside = ok & (rho >= V)
    rise = ok & (dV > 0.0)
    above = V_inf < V
    entered = np.nonzero(rho >= V)[0]
    after = V[entered[0] :][np.isfinite(V[entered[0] :])] if entered.size else np.array([])
    pred = result.lyapunov_predicted
    gap = np.full(V.shape, np.nan)
    if pred is not None:
        gap[:-1] = np.abs(np.sqrt(np.maximum(V[1:], 0.0)) - np.sqrt(np.maximum(pred[:-1], 0.0)))
    gap = gap[inside & np.isfinite(gap)]
    return RiseCount(
        steps_inside_level=int(np.sum(inside)),
        rises_above_bound_attained=int(np.sum(rise & inside & above & (sat == 0))),
        rises_above_bound_not_attained=int(np.sum(rise & inside & above & (sat != 0))),
        rises_below_bound=int(np.sum(rise & inside & ~above)),
        rises_outside_level=int(np.sum(rise & ~inside)),
        max_level_after_entering=float(np.max(after)) if after.size else float("nan"),
        max_predictor_error=float(np.max(gap)) if gap.size else float("nan"),
    )


def disturbance_force(scenario: Any, result: SimulationResult, rho: float | None = None) -> float:
    """The largest force (Euclidean norm of ``[F_u, F_v, F_r]``; N, N m) by which the
    scenario's plant departs from the nominal model along ``result``:
    ``|M (nu_dot_plant - nu_dot_model)|`` at every sample, with the applied thrust; with
    ``rho``, only at the samples with ``V <= rho``. It is the ``|Delta tau|_max`` of the
    robustness remark (``docs/theory.md`` §9): a current, an external force, mismatched
    hydrodynamics, a thruster lag or fault all show up in it (measurement noise does not:
    it is an error of the state the controller sees).
    """
    from auv_lmpc.vehicle import state_derivative

    params = scenario.vehicle_params
    plant = scenario.build_plant()
    M = np.asarray(params.M, dtype=float)
    worst = 0.0
    n = len(result.commands)  # one command per sample; the last state has none
    V = result.lyapunov[:n]
    for t, x, T, v in zip(result.t[:n], result.states[:n], result.commands, V, strict=True):
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(T))):
            continue
        if rho is not None and not v <= rho:
            continue
        true = np.asarray(plant.derivative(float(t), x, T), dtype=float).reshape(-1)
        model = np.asarray(state_derivative(params, x, params.B @ T), dtype=float).reshape(-1)
        worst = max(worst, float(np.linalg.norm(M @ (true[3:6] - model[3:6]))))
    return worst


def decay_rate(params: VehicleParams, gains: Any) -> float:
    """``gamma`` of ``docs/theory.md`` (3.8): ``V_dot(x, tau_h) <= -2 gamma V``, with
    ``gamma = min(min Lambda, lambda_min(M^-1 (K + D0)))``: ``K = diag(k, k, Kd_psi)``,
    ``k = min(Kd_x, Kd_y)`` (``R^T Kd R >= K`` for every heading) and ``D0`` the symmetric
    part of the linear damping, the smallest generalised eigenvalue of ``(K + D0, M)``.
    For a diagonal ``M`` and ``D0`` this is ``min((K_i + D0_i) / M_i)``; a coupled ``M``
    gets the full matrix (its diagonal would overstate ``gamma``).

    Examples
    --------
    >>> from auv_lmpc.backstepping import BacksteppingGains
    >>> from auv_lmpc.vehicle import load_vehicle
    >>> round(decay_rate(load_vehicle("falcon"), BacksteppingGains()), 3)  # sway
    0.062
    """
    D0 = np.asarray(params.linear_damping.matrix, dtype=float)
    # s^T Kd s = sigma^T R^T Kd R sigma: R mixes surge and sway only, so the horizontal
    # channels get min(Kd_x, Kd_y) and yaw its own Kd_psi.
    kd = np.array([min(gains.Kd[:2]), min(gains.Kd[:2]), gains.Kd[2]])
    # lambda_min(F^-T (K + D0) F^-1), F^T F = M: sigma^T (K + D0) sigma >= it sigma^T M sigma
    F_inv = np.linalg.inv(inertia_factor(params))
    A = F_inv.T @ (np.diag(kd) + 0.5 * (D0 + D0.T)) @ F_inv
    return float(min(min(gains.Lambda), float(np.linalg.eigvalsh(0.5 * (A + A.T)).min())))


def tolerated_force(params: VehicleParams, gamma: float, rho: float) -> float:
    """The constant force disturbance (Euclidean norm; N) under which ``{V <= rho}`` stays
    invariant (``docs/theory.md`` §9): ``gamma sqrt(2 rho lambda_min(M))``.

    On ``V = rho``, ``V_dot <= -2 gamma rho + |sigma| |d|`` and ``|sigma| <= sqrt(2 rho /
    lambda_min(M))`` (equality along ``M``'s softest direction), so ``V_dot < 0`` there for
    ``|d|`` below this force. For a diagonal ``M``, ``lambda_min(M) = min M_ii``; a coupled
    ``M`` has a smaller ``lambda_min`` and tolerates less.

    Examples
    --------
    >>> from auv_lmpc.vehicle import load_vehicle
    >>> round(tolerated_force(load_vehicle("falcon"), 1.0, 0.5), 3)  # sqrt(M_psi = 29.0)
    5.385
    """
    lam_min = float(np.linalg.eigvalsh(np.asarray(params.M, dtype=float)).min())
    return float(gamma) * float(np.sqrt(2.0 * float(rho) * lam_min))


def vdot_time_lipschitz(
    params: VehicleParams,
    law: BacksteppingLaw,
    reference: Reference,
    *,
    rho: float,
    thrust_max: float,
    t_end: float,
    n_samples: int = 600,
    seed: int = 0,
    h: float = 1e-5,
) -> float:
    """Sampled ``L``: the largest ``|d/dt V_dot(t, x(t), B T)|`` on ``{V <= rho}`` over
    constant thrusts at the corners of the box — the constant of the instantaneous
    theorem [T5] (a sampled lower estimate of it; one forward difference along the flow)."""
    from auv_lmpc.vehicle import state_derivative

    rng = np.random.default_rng(seed)
    sets = BacksteppingLevelSets(params, law, reference, thrust_max)
    best = 0.0
    times = rng.uniform(0.0, t_end, size=n_samples)
    for t, (e, sigma) in zip(times, _points_in_level(rng, n_samples, rho, sets), strict=True):
        ref = reference.evaluate([t, t + h])
        x = sets.state(e, sigma, ref)
        tau = params.B @ (thrust_max * rng.choice([-1.0, 1.0], size=params.n_thrusters))
        x_h = x + h * np.asarray(state_derivative(params, x, tau), dtype=float).reshape(-1)
        phi0 = law.evaluate(x, ref, 0).V_dot(tau)
        phi1 = law.evaluate(x_h, ref, 1).V_dot(tau)
        best = max(best, abs(phi1 - phi0) / h)
    return float(best)


__all__ = [
    "RiseCount",
    "SampledDataBound",
    "count_rises",
    "decay_rate",
    "disturbance_force",
    "envelope_bound",
    "one_step_bound",
    "tolerated_force",
    "vdot_time_lipschitz",
]
