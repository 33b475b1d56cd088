"""``auv-lmpc certify``: the stability statements of the dynamic LMPC and the numbers their
hypotheses take on one scenario (``docs/theory.md`` §7 quotes this output).

For a dynamic-LMPC scenario it reports

* the level on which ``tau_h`` is attainable twice: **certified** (a proof for all of
  ``{V <= rho_cert}`` and every time, :mod:`auv_lmpc.certified_region`) and the sampled
  **estimate** ``rho`` (:mod:`auv_lmpc.level_sets`, never called certified). Every
  statement below is made on the certified level (``level.rho_statements``, source
  ``"certified"``); only where no certificate is available (a spline reference, a zero
  budget or one that proves no level) on the estimate, and the report then says
  ``"estimate"``;
* the rate part of [A3] on the certified set (:mod:`auv_lmpc.rate_bound`): a proven bound
  ``D`` on ``|d tau_h / dt|`` and the per-sample change it allows against the rate limit,
  and per closed loop the steps where condition (R) held and ``tau_h`` was attained; and
  the candidate-tube theorem (:mod:`auv_lmpc.rate_tube`): the widest proven tube per level
  and sampling period, and closed loops with ``candidate_tube`` on against off (steps
  where ``tau_h`` was not attained after entering the augmented set);
* the continuous-time statement [T4]: decay rate ``gamma`` of (3.8), the time constant
  ``1 / gamma`` and the constant force disturbance the set ``{V <= rho}`` tolerates,
  ``gamma sqrt(2 rho lambda_min(M))`` (§9), both with the full inertia matrix, against the
  largest force by which the scenario's plant departs from the model along its run
  (:func:`auv_lmpc.guarantees.disturbance_force`);
* the instantaneous sampled-data theorem [T5]: a sampled ``L`` and the largest
  ``delta = 2 gamma rho / L`` for which its hypothesis ``beta / gamma <= rho`` can hold, and
  the same with a proven ``L`` (:mod:`auv_lmpc.vdot_bound`): a largest ``delta`` that is a proof;
* the sampled-data theorem [T5s] at the scenario's own ``delta``
  (:func:`auv_lmpc.guarantees.one_step_bound`): predictor error, zero-order-hold floor,
  no-rise level, ultimate bound, invariance, decay per sample (estimated hypotheses), and
  the attempt at a bound on [H2] from a second-order expansion of the one-step map
  (:func:`auv_lmpc.one_step.linearised_bound`: its curvature constant against the one it
  would need);
* the closed loop with both contraction forms in each solver mode: IAE, convergence
  time, fallbacks, mean solve time, and the rises of ``V`` classified against the no-rise
  level (mean solve times of one command run compare the forms; machine-dependent);
* optionally (:func:`delta_window`, ``--delta-search``) the smallest and largest sampling
  periods at which the [T5s] hypothesis ``g(sqrt(rho)) + eps <= sqrt(rho)`` holds on the
  estimated envelope, by bisection on ``sampling_period``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from auv_lmpc.backstepping import BacksteppingLaw
from auv_lmpc.certified_region import CERTIFICATE_CELL_SECONDS, CERTIFICATE_HEADING_CELLS
from auv_lmpc.controllers.contraction import SampledContraction
from auv_lmpc.guarantees import (
    count_rises,
    decay_rate,
    disturbance_force,
    one_step_bound,
    tolerated_force,
    vdot_time_lipschitz,
)
from auv_lmpc.level_sets import ROAError, dynamic_lmpc_config, scenario_level_sets
from auv_lmpc.one_step import OneStepMap, linearised_bound
from auv_lmpc.rate_bound import count_rate_condition, rate_bound
from auv_lmpc.rate_tube import TubeSettings, count_tube_steps, tube_certificate
from auv_lmpc.roa import certificate_summary, check_certificate_budget, estimate_and_certify
from auv_lmpc.roa_certificate import CertifiedLevel
from auv_lmpc.vdot_bound import t5_largest_delta, vdot_lipschitz_bound


@dataclass(frozen=True)
class CertifySettings:
    """Effort of the checks (defaults: about a minute per scenario).

    Attributes
    ----------
    n_times, n_points : reference times and points per time sampled for H2
    n_predictor : points for H1 (one plant integration each)
    n_sphere_times, n_radii : reference times and level radii of the worst-point search
        for H2 (:mod:`auv_lmpc.one_step`)
    n_curvature : points for the curvature constant of the linearised bound on H2
    n_lipschitz : points for the constant ``L`` of [T5]
    n_directions : rays per time of the level search
    modes : solver modes whose closed loops are run with both contraction forms
    seed : random seed
    certificate_seconds : budget of the certified level (``0``: not computed)
    certificate_tol : its target gap to the smallest counterexample
    certificate_boxes : its box budget
    certificate_cell_seconds, certificate_heading_cells : its initial grid (cells of that
        many seconds times that many heading-error cells)
    tube_boxes, tube_seconds : budget per bound of the candidate-tube theorem
        (:func:`~auv_lmpc.rate_tube.tube_certificate`; ``tube_boxes = 0``: not computed)
    tube : ``candidate_tube`` (N) of the closed loops run with the tube; ``None``: the
        widest proven at the scenario's period, else a quarter of ``Delta T`` (then not
        proven, and the report says so)
    """

    n_times: int = 24
    n_points: int = 150
    n_predictor: int = 60
    n_sphere_times: int = 48
    n_radii: int = 24
    n_curvature: int = 200
    n_lipschitz: int = 600
    n_directions: int = 150
    modes: tuple[str, ...] = ("ipopt", "sqp", "rti")
    seed: int = 0
    certificate_seconds: float = 120.0
    certificate_tol: float = 0.02
    certificate_boxes: int = 60_000
    certificate_cell_seconds: float = CERTIFICATE_CELL_SECONDS
    certificate_heading_cells: int = CERTIFICATE_HEADING_CELLS
    tube_boxes: int = 20_000
    tube_seconds: float = 20.0
    tube: float | None = None

    def __post_init__(self) -> None:
        names = (
            "n_times",
            "n_points",
            "n_predictor",
            "n_sphere_times",
            "n_radii",
            "n_curvature",
            "n_lipschitz",
            "n_directions",
        )
        for name in names:
            if getattr(self, name) < 1:
                raise ROAError(f"--{name.replace('_', '-')} must be at least 1")
        check_certificate_budget(self)
        if self.tube_boxes < 0 or not self.tube_seconds > 0:
            raise ROAError("--tube-boxes must be >= 0 and --tube-seconds positive")
        if self.tube is not None and not (np.isfinite(self.tube) and self.tube > 0):
            raise ROAError(f"--tube must be a positive number of newtons, got {self.tube!r}")


DELTA_SEARCH_EFFORT = {"n_times": 12, "n_points": 60, "n_sphere_times": 24, "n_radii": 16}
"""Effort of each [T5s] check inside :func:`delta_window` (a fraction of the default)."""


def _t5s_at(scenario: Any, config: Any, rho: float, delta: float, settings: CertifySettings) -> Any:
    """The [T5s] bound of ``scenario`` run at sampling period ``delta`` (s)."""
    sc = scenario.model_copy(
        update={"controller": config.model_copy(update={"sampling_period": delta})}
    )
    ctrl = sc.build_controller(sc.build_reference())
    effort = {k: min(v, getattr(settings, k)) for k, v in DELTA_SEARCH_EFFORT.items()}
    return one_step_bound(
        sc.vehicle_params,
        BacksteppingLaw(sc.vehicle_params, config.vehicle_gains(sc.vehicle_params)),
        sc.build_reference(),
        ctrl.next_lyapunov,
        rho=rho,
        delta=delta,
        thrust_max=float(config.limits(sc.vehicle_params).magnitude.min()),
        t_end=sc.duration,
        n_predictor=min(30, settings.n_predictor),
        seed=settings.seed,
        **effort,
    )


def delta_window(
    scenario: Any,
    rho: float,
    settings: CertifySettings | None = None,
    *,
    lo: float = 1e-3,
    hi: float = 0.5,
    n_grid: int = 8,
    iterations: int = 4,
) -> dict[str, Any]:
    """The sampling periods in ``[lo, hi]`` (s) at which the [T5s] hypothesis holds on
    ``{V <= rho}`` (``{V <= rho}`` invariant on the estimated envelope): ``n_grid``
    log-spaced periods, then a bisection (on ``log delta``, ``iterations`` steps) of the
    first change from failing to holding (the smallest period: below it the answer
    check's tolerance ``eps_c`` outweighs the decrease ``gamma delta W`` of one sample) and
    of the first change back (the largest). The check is an estimate, like [T5s]'s
    hypotheses, and need not be monotone: ``tried`` lists every period and its outcome.

    Raises
    ------
    ROAError
        If ``0 < lo < hi`` fails or the controller is not the dynamic LMPC.
    """
    if not 0.0 < lo < hi:
        raise ROAError(f"delta search: needs 0 < lo < hi, got lo = {lo}, hi = {hi}")
    settings = settings or CertifySettings()
    config = dynamic_lmpc_config(scenario, "the stability statements are made")
    tried: dict[float, dict[str, Any]] = {}

    def holds(delta: float) -> bool:
        if delta not in tried:
            b = _t5s_at(scenario, config, rho, delta, settings)
            tried[delta] = {
                "delta_s": delta,
                "holds": bool(b.invariant),
                "eps_predictor": float(b.eps_predictor),
                "V_ultimate": float(b.V_ultimate) if b.invariant else None,
            }
        return bool(tried[delta]["holds"])

    def bisect(good: float, bad: float) -> tuple[float, float]:
        for _ in range(iterations):
            mid = float(np.sqrt(good * bad))
            if holds(mid):
                good = mid
            else:
                bad = mid
        return good, bad

    grid = [float(d) for d in np.geomspace(lo, hi, n_grid)]
    ok = [holds(d) for d in grid]
    smallest: list[float | None] = [None, None]  # [holds, fails below it]
    largest: list[float | None] = [None, None]  # [holds, fails above it]
    if any(ok):
        i = ok.index(True)
        j = i
        while j + 1 < len(grid) and ok[j + 1]:
            j += 1
        smallest = [grid[i], None] if i == 0 else list(bisect(grid[i], grid[i - 1]))
        largest = [grid[j], None] if j == len(grid) - 1 else list(bisect(grid[j], grid[j + 1]))
    return {
        "smallest_delta_holds_s": smallest[0],
        "smallest_delta_fails_s": smallest[1],
        "largest_delta_holds_s": largest[0],
        "largest_delta_fails_s": largest[1],
        "range_s": [lo, hi],
        "tried": [tried[d] for d in sorted(tried)],
        "method": "log grid and bisection on sampling_period with the [T5s] check"
        " (estimated hypotheses, reduced effort: DELTA_SEARCH_EFFORT)",
    }


def statements_level(
    rho_estimate: float, certified: CertifiedLevel | None, note: str | None
) -> tuple[float, str, str]:
    """The level every statement of ``certify`` is made on: ``(rho, source, note)``.

    The certified level when the certificate proved one (``source = "certified"``), else
    the sampled estimate (``"estimate"``, and the note says why and that it is no proof).

    Examples
    --------
    >>> statements_level(31.9, None, "not computed (budget 0 s)")[:2]
    (31.9, 'estimate')
    """
    if certified is not None and certified.rho_cert > 0.0:
        return (
            float(certified.rho_cert),
            "certified",
            "the certified level: tau_h attainable on all of {V <= rho} at every time"
            " of the run (a proof; docs/theory.md section 7.4)",
        )
    why = note or "the certificate proved no level within its budget"
    return (
        float(rho_estimate),
        "estimate",
        f"no certified level ({why}): the statements use the sampled estimate, not a proof",
    )


def certify_scenario(
    scenario: Any, settings: CertifySettings | None = None, *, delta_search: bool = False
) -> dict[str, Any]:
    """The content of ``certify.json`` for a dynamic-LMPC ``scenario`` (with
    ``delta_search``, also :func:`delta_window`), every statement on the certified level
    (the estimate only without a certificate, and labelled so).

    Raises
    ------
    ROAError
        If the scenario's controller is not the dynamic LMPC.
    """

    settings = settings or CertifySettings()
    config, sets = scenario_level_sets(scenario, "the stability statements are made")
    params, reference, law = sets.params, sets.reference, sets.law
    T_max = sets.thrust_max
    delta = float(config.sampling_period)
    level, certified, note = estimate_and_certify(
        sets,
        settings,
        t_end=scenario.duration,
        n_times=8,
        n_starts=6,
        rng=np.random.default_rng(settings.seed),
    )
    rho_estimate = level.rho
    rho, source, level_note = statements_level(rho_estimate, certified, note)
    proven = source == "certified"
    gamma = decay_rate(params, law.gains)
    force = tolerated_force(params, gamma, rho)
    L = vdot_time_lipschitz(
        params,
        law,
        reference,
        rho=rho,
        thrust_max=T_max,
        t_end=scenario.duration,
        n_samples=settings.n_lipschitz,
        seed=settings.seed,
    )
    L_proven = vdot_lipschitz_bound(sets, rho=rho, t_end=scenario.duration)
    delta_proven = t5_largest_delta(gamma, rho, L_proven, params)
    ctrl = scenario.build_controller(reference)
    predictor = getattr(ctrl, "next_lyapunov", None)
    if not isinstance(predictor, SampledContraction):  # pragma: no cover - LMPC always has it
        raise ROAError("controller.kind: the scenario's controller has no predictor")

    def t5s_bound(eps_min: float = 0.0) -> Any:
        return one_step_bound(
            params,
            law,
            reference,
            predictor,
            rho=rho,
            delta=delta,
            thrust_max=T_max,
            t_end=scenario.duration,
            n_times=settings.n_times,
            n_points=settings.n_points,
            n_predictor=settings.n_predictor,
            n_sphere_times=settings.n_sphere_times,
            n_radii=settings.n_radii,
            seed=settings.seed,
            eps_predictor_min=eps_min,
        )

    bound = t5s_bound()
    eps_sampled = float(bound.eps_predictor)
    zmap = OneStepMap(params, law, predictor.F, T_max)
    expansion = linearised_bound(
        zmap,
        reference,
        delta,
        np.linspace(0.0, scenario.duration, settings.n_sphere_times, endpoint=False),
        W_max=float(np.sqrt(rho)),
        eps=bound.eps_predictor + bound.eps_tolerance,
        n_curvature=settings.n_curvature,
        seed=settings.seed,
    )
    # the rate part of [A3] on the certified set (docs/theory.md section 7.5)
    rate = None
    step_limit = np.asarray(config.limits(params).step, dtype=float)
    if proven and certified is not None:
        rate = rate_bound(
            sets, rho=certified.rho_cert, t_end=scenario.duration, sampling_period=delta
        )
    tube = None
    if certified is not None and certified.rho_cert > 0.0 and settings.tube_boxes > 0:
        tube = tube_certificate(
            sets,
            rho_top=certified.rho_cert,
            delta=delta,
            rate_max=float(config.thrust_rate_max),
            gamma=decay_rate(params, law.gains),
            t_end=scenario.duration,
            settings=TubeSettings(
                screen_boxes=min(1500, settings.tube_boxes),
                full_boxes=settings.tube_boxes,
                full_seconds=settings.tube_seconds,
            ),
        )
    loops: dict[str, Any] = {}
    results: dict[str, Any] = {}
    disturbance: tuple[float, float] | None = None
    for mode in settings.modes:
        for form in ("instantaneous", "sampled"):
            update = {"contraction": form, "solver": mode}
            sc = scenario.model_copy(update={"controller": config.model_copy(update=update)})
            out, loop = closed_loop(sc, rho, bound.V_no_rise)
            r = out.result
            results[f"{mode}/{form}"] = out
            if disturbance is None:
                disturbance = (disturbance_force(sc, r), disturbance_force(sc, r, rho))
            loops[f"{mode}/{form}"] = {
                **loop,
                "rate_condition": None
                if rate is None or certified is None
                else count_rate_condition(r, sets, rate.D, certified.rho_cert, step_limit),
            }
    # [H1] covers the thrusts the sampled row admits: a sampled-form run whose realised
    # predictor error exceeds the estimate refutes it. On the nominal plant ([A2]: the
    # plant's force off the model is 0 along the run) that error is integration error and
    # attained, so the [T5s] check is redone with eps_F raised to it and the rises are
    # classified again; on another plant it includes model mismatch, which [H1] excludes.
    exceeded = [
        name
        for name, loop in loops.items()
        if name.endswith("/sampled") and loop["rises"]["max_predictor_error"] > eps_sampled
    ]
    raised = bool(exceeded) and disturbance is not None and disturbance[0] == 0.0
    if raised:
        realised = max(loops[name]["rises"]["max_predictor_error"] for name in exceeded)
        bound = t5s_bound(realised)
    if raised:
        for name, loop in loops.items():
            loop["rises"] = count_rises(results[name].result, rho, bound.V_no_rise).as_dict()
    tube_loops = _tube_loops(scenario, config, sets, settings, tube, results, certified, rho)
    cost = {
        mode: loops[f"{mode}/sampled"]["mean_solve_time_ms"]
        / loops[f"{mode}/instantaneous"]["mean_solve_time_ms"]
        for mode in settings.modes
    }
    report = {
        "scenario": scenario.name,
        "solver": config.solver,
        "sampling_period_s": delta,
        "rk4_substeps": config.resolved_rk4_substeps(params),
        "auxiliary_gains": config.auxiliary_gains_name,
        "gains": law.gains.model_dump(),
        "level": {
            "rho": rho_estimate,
            "rho_statements": rho,
            "rho_statements_source": source,
            "rho_statements_note": level_note,
            **certificate_summary(certified, note, level),
            "rho_unattainable_found": min(level.rho_sampling, level.rho_optimised),
            "worst_unattainable_point": level.worst,
            "method": "sampled estimate: tau_h attainable at sampled points of {V <= rho}"
            " (ray search + local minimisation, safety factor applied); not a proof",
        },
        "continuous_time": {
            "gamma_per_s": gamma,
            "time_constant_s": 1.0 / gamma,
            "tolerated_constant_force_N": force,
            "tolerated_constant_force_level_source": source,
            "tolerated_constant_force_on_estimate_N": tolerated_force(params, gamma, rho_estimate),
            "disturbance_force_max_N": None if disturbance is None else disturbance[0],
            "disturbance_force_max_inside_level_N": None if disturbance is None else disturbance[1],
            "robustness_remark_applies": disturbance is not None and disturbance[1] <= force,
        },
        "instantaneous_theorem_T5": {
            "L_sampled_W_per_s": L,
            "largest_delta_s": 2.0 * gamma * rho / L if L > 0 else None,
            "holds_at_delta": bool(L > 0 and delta <= 2.0 * gamma * rho / L),
            "note": "L is a sampled lower estimate, so the true largest delta is smaller",
            "L_proven_W_per_s": L_proven,
            "largest_delta_proven_s": delta_proven,
            "holds_at_delta_proven": bool(delta <= delta_proven),
            "proven_method": "L: interval bound of d/dt V_dot along the flow over [0, t_end]"
            " x the bounding box of {V <= rho} x the thrust box (a proof, conservative);"
            " delta: 2 (gamma rho - kappa^2 / (4 gamma) - eps_0) / L"
            + ("" if proven else "; on the sampled estimate, so not a proof"),
            "level_source": source,
        },
        "sampled_theorem_T5s": {
            **bound.as_dict(),
            "level_source": source,
            "eps_predictor_sampled": eps_sampled,
            "eps_predictor_raised_to_closed_loop": raised,
        },
        "rate_part_A3": {
            **({} if rate is None else rate.as_dict(step_limit)),
            "tube_theorem": tube,
            "tube_closed_loop": tube_loops,
        },
        "linearised_bound_H2": asdict(expansion),
        "closed_loop": loops,
        "solve_time_ratio_sampled_over_instantaneous": cost,
        "H1_estimate_exceeded_on": exceeded,
    }
    if delta_search:
        report["delta_search_T5s"] = delta_window(scenario, rho, settings)
    return report


def closed_loop(scenario: Any, rho: float, V_no_rise: float) -> tuple[Any, dict[str, Any]]:
    """Run ``scenario`` and summarise it as ``certify.json``'s ``closed_loop`` entries do:
    ``(run, row)`` with IAE, convergence time, fallbacks, mean solve time (ms, wall), mean
    compute time (ms of the controller thread's CPU time, steadier on a loaded machine), the
    run's wall time, the steps with ``tau_h`` not attained and the rises of ``V``
    (:func:`~auv_lmpc.guarantees.count_rises`) inside ``{V <= rho}`` against the level
    ``V_no_rise`` (``rises``) and against 0 (``rises_inside_level``: every rise inside the
    level, split by whether ``tau_h`` was attained at the step)."""
    from auv_lmpc.runner import run_scenario

    tic = time.perf_counter()
    out = run_scenario(scenario)
    wall = time.perf_counter() - tic
    r, m = out.result, out.metrics
    every = count_rises(r, rho, 0.0)
    return out, {
        "iae_position_m_s": m.get("iae_position"),
        "convergence_time_s": m.get("convergence_time_s"),
        "fallback_count": m.get("fallback_count"),
        "mean_solve_time_ms": float(np.nanmean(r.solve_time_s) * 1e3),
        "mean_compute_time_ms": None
        if r.compute_time_s is None
        else float(np.nanmean(r.compute_time_s) * 1e3),
        "wall_time_s": wall,
        "steps_tau_h_not_attained": None if r.saturated is None else int(np.nansum(r.saturated)),
        "rises": count_rises(r, rho, V_no_rise).as_dict(),
        "rises_inside_level": {
            "attained": every.rises_above_bound_attained,
            "not_attained": every.rises_above_bound_not_attained,
        },
    }


def _tube_loops(
    scenario: Any,
    config: Any,
    sets: Any,
    settings: CertifySettings,
    tube: dict[str, Any] | None,
    results: dict[str, Any],
    certified: Any,
    rho: float,
) -> dict[str, Any]:
    """Closed loops with ``candidate_tube`` on, in each mode and the scenario's contraction
    form, against the same runs with it off (``results``, by ``"mode/form"``;
    :func:`~auv_lmpc.rate_tube.count_tube_steps`)."""
    from auv_lmpc.runner import run_scenario

    step_limit = np.asarray(config.limits(sets.params).step, dtype=float)
    proven = None if tube is None else tube["widest_proven_tube_at_scenario_delta_N"]
    c = settings.tube if settings.tube is not None else proven
    source = "given" if settings.tube is not None else "proven"
    if c is None:
        c, source = 0.25 * float(np.min(step_limit)), "Delta T / 4 (no proven tube)"
    level = certified.rho_cert if certified is not None and certified.rho_cert > 0 else rho
    out: dict[str, Any] = {
        "candidate_tube_N": c,
        "tube_source": source,
        "tube_proven": bool(proven is not None and c <= proven),
        "omega_level": level,
        "omega_level_is": "certified"
        if certified is not None and certified.rho_cert > 0
        else "sampled estimate",
        "runs": {},
    }
    form = config.contraction
    for mode in settings.modes:
        update = {"contraction": form, "solver": mode}
        off = results[f"{mode}/{form}"]
        on = run_scenario(
            scenario.model_copy(
                update={"controller": config.model_copy(update={**update, "candidate_tube": c})}
            )
        )
        out["runs"][f"{mode}/{form}"] = {
            name: {
                "iae_position_m_s": run.metrics.get("iae_position"),
                "convergence_time_s": run.metrics.get("convergence_time_s"),
                "fallback_count": run.metrics.get("fallback_count"),
                "steps_tau_h_not_attained": None
                if run.result.saturated is None
                else int(np.nansum(run.result.saturated)),
                **count_tube_steps(run.result, sets, rho=level, step_limit=step_limit),
            }
            for name, run in (("tube_off", off), ("tube_on", on))
        }
    return out


__all__ = [
    "DELTA_SEARCH_EFFORT",
    "CertifySettings",
    "certify_scenario",
    "closed_loop",
    "delta_window",
    "statements_level",
]
