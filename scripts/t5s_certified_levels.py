"""[T5], [T5s] and the rate bound of docs/theory.md §7.3/§7.5/§7.6 on the certified levels,
scenario by scenario.

The level of each scenario is its certified level ``rho_cert``, never typed in: read from
the ``roa.json`` (or ``certify.json``) given with ``--roa`` -- that of ``auv-lmpc roa NAME
--samples 0 --certificate-boxes 12000 --certificate-seconds 3600`` for the tables of
docs/theory.md -- or computed here at ``--certificate-boxes`` (default 12,000, the same
level; ``scripts/_levels.py``). For each scenario this prints, as JSON: the level and its
source, the [T5s] check (``guarantees.one_step_bound``, certify's default effort), the
second-order attempt at [H2] (``one_step.linearised_bound``), [T5]'s constant ``L`` proven
and sampled with the largest sampling period each gives, the tolerated constant force of
[T4]/§9, the proven bound of ``|d tau_h / dt|`` of §7.5 (``rate_bound.rate_bound``), the
rises of ``V`` in the sampled-form closed loop (IPOPT) classified against the no-rise level,
and with ``--delta-search`` the sampling periods at which the [T5s] hypothesis holds
(``certify.delta_window``). As in ``certify``, if the loop's realised predictor error
exceeds the sampled ``eps_F`` (it is attained too), the [T5s] check is redone with ``eps_F``
raised to it.

Run: ``python scripts/t5s_certified_levels.py [NAME ...] [--roa runs/evidence/roa-{name}/roa.json]
[--delta-search] [--json FILE]`` (about a minute per scenario on an idle machine, two to
four under load; ``--delta-search`` adds one to three; computing a level instead of reading
it adds 2.5-12 min under load).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from _levels import add_level_options, certified_level

from auv_lmpc.certify import delta_window
from auv_lmpc.guarantees import (
    count_rises,
    decay_rate,
    one_step_bound,
    tolerated_force,
    vdot_time_lipschitz,
)
from auv_lmpc.level_sets import scenario_level_sets
from auv_lmpc.one_step import OneStepMap, linearised_bound
from auv_lmpc.rate_bound import rate_bound
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import load_scenario
from auv_lmpc.vdot_bound import t5_largest_delta, vdot_lipschitz_bound

CASES = ("case1", "case2", "case1-sampled", "case2-sampled")
"""The scenarios of docs/theory.md §7.3."""


def check(name: str, level: dict[str, Any], *, delta_search: bool = False) -> dict[str, object]:
    """The numbers of one scenario (module docstring) on ``level["rho_cert"]``."""
    sc = load_scenario(name)
    config, sets = scenario_level_sets(sc, "the stability statements are made")
    rho, delta = float(level["rho_cert"]), float(config.sampling_period)
    ctrl = sc.build_controller(sets.reference)

    def t5s(eps_min: float = 0.0) -> Any:
        return one_step_bound(
            sets.params,
            sets.law,
            sets.reference,
            ctrl.next_lyapunov,
            rho=rho,
            delta=delta,
            thrust_max=sets.thrust_max,
            t_end=sc.duration,
            eps_predictor_min=eps_min,
        )

    bound = t5s()
    eps_sampled = float(bound.eps_predictor)
    update = {"contraction": "sampled", "solver": "ipopt"}
    result = run_scenario(sc.model_copy(update={"controller": config.model_copy(update=update)}))
    realised = count_rises(result.result, rho, bound.V_no_rise).max_predictor_error
    if realised > eps_sampled:  # as certify does: the closed loop's error is attained too
        bound = t5s(realised)
    zmap = OneStepMap(sets.params, sets.law, ctrl.next_lyapunov.F, sets.thrust_max)
    expansion = linearised_bound(
        zmap,
        sets.reference,
        delta,
        np.linspace(0.0, sc.duration, 48, endpoint=False),
        W_max=float(np.sqrt(rho)),
        eps=bound.eps_predictor + bound.eps_tolerance,
    )
    gamma = decay_rate(sets.params, sets.law.gains)
    L_proven = vdot_lipschitz_bound(sets, rho=rho, t_end=sc.duration)
    L_sampled = vdot_time_lipschitz(
        sets.params, sets.law, sets.reference, rho=rho, thrust_max=sets.thrust_max,
        t_end=sc.duration,
    )  # fmt: skip
    rate = rate_bound(sets, rho=rho, t_end=sc.duration, sampling_period=delta)
    step = np.asarray(config.limits(sets.params).step, dtype=float)
    rises = count_rises(result.result, rho, bound.V_no_rise)
    out: dict[str, object] = {
        "scenario": name,
        "rho_certified": rho,
        "rho_estimate": level["rho_estimate"],
        "level_source": level["source"],
        "certificate": level["certificate"],
        "sampling_period_s": delta,
        "T5s": bound.as_dict(),
        "eps_predictor_sampled": eps_sampled,
        "eps_predictor_raised_to_closed_loop": bool(realised > eps_sampled),
        "linearised_bound_H2": {
            "A_norm_max": expansion.A_norm_max,
            "floor_max": expansion.floor_max,
            "curvature_sampled": expansion.curvature,
            "curvature_needed": expansion.curvature_needed,
        },
        "T5": {
            "gamma_per_s": gamma,
            "L_proven_W_per_s": L_proven,
            "largest_delta_proven_s": t5_largest_delta(gamma, rho, L_proven, sets.params),
            "L_sampled_W_per_s": L_sampled,
            "largest_delta_sampled_L_s": 2.0 * gamma * rho / L_sampled,
        },
        "tolerated_constant_force_N": tolerated_force(sets.params, gamma, rho),
        "rate_part_A3": {
            **rate.as_dict(step),
            "max_change_per_sample_N": float(np.max(rate.per_sample)),
            "max_change_per_sample_sampled_N": None
            if rate.sampled is None
            else float(np.max(np.abs(sets.params.B_pinv) @ rate.sampled * delta)),
        },
        "closed_loop_sampled_ipopt": {
            **rises.as_dict(),
            "iae_position_m_s": result.metrics.get("iae_position"),
            "max_level_after_entering": rises.max_level_after_entering,
        },
        "steps_tau_h_not_attained": None
        if result.result.saturated is None
        else int(np.nansum(result.result.saturated)),
    }
    if delta_search:
        out["delta_search_T5s"] = delta_window(sc, rho)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", default=list(CASES))
    add_level_options(parser)
    parser.add_argument("--delta-search", action="store_true", help="also the [T5s] delta range")
    parser.add_argument("--json", type=Path, default=None, help="also write the list as JSON")
    args = parser.parse_args()
    rows = []
    for name in args.cases:
        row = check(name, certified_level(name, args), delta_search=args.delta_search)
        print(json.dumps(row, default=float), flush=True)
        rows.append(row)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1, default=float), encoding="utf-8")


if __name__ == "__main__":
    main()
