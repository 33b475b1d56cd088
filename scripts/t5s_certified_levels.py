"""[T5] and [T5s] on the certified levels of docs/theory.md §7.4, scenario by scenario.

The levels are the ones ``auv-lmpc roa NAME --samples 0 --certificate-boxes 12000
--certificate-seconds 3600`` certifies (``roa.json``: ``rho_certified``); ``auv-lmpc certify``
computes the same quantities on the level its own certificate reaches within its budget
(smaller at the default budget). For each scenario this prints, as JSON: the [T5s] check
(``guarantees.one_step_bound``, certify's default effort), the second-order attempt at [H2]
(``one_step.linearised_bound``), [T5]'s constant ``L`` proven and sampled with the largest
sampling period each gives, and the rises of ``V`` in the sampled-form closed loop (IPOPT)
classified against the no-rise level. As in ``certify``, if the loop's realised predictor
error exceeds the sampled ``eps_F`` (it is attained too), the [T5s] check is redone with
``eps_F`` raised to it.

Run: ``python scripts/t5s_certified_levels.py [NAME ...]`` (about a minute per scenario on
an idle machine).
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np

from auv_lmpc.guarantees import (
    count_rises,
    decay_rate,
    one_step_bound,
    tolerated_force,
    vdot_time_lipschitz,
)
from auv_lmpc.level_sets import scenario_level_sets
from auv_lmpc.one_step import OneStepMap, linearised_bound
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import load_scenario
from auv_lmpc.vdot_bound import t5_largest_delta, vdot_lipschitz_bound

CERTIFIED = {"case1": 0.1937, "case2": 0.2341, "case1-sampled": 25.24, "case2-sampled": 20.85}
"""``rho_certified`` of docs/theory.md §7.4 (12,000 boxes)."""


def check(name: str) -> dict[str, object]:
    """The numbers of one scenario (module docstring)."""
    sc = load_scenario(name)
    config, sets = scenario_level_sets(sc, "the stability statements are made")
    rho, delta = CERTIFIED[name], float(config.sampling_period)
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
    rises = count_rises(result.result, rho, bound.V_no_rise)
    return {
        "scenario": name,
        "rho_certified": rho,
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
        "closed_loop_sampled_ipopt": rises.as_dict(),
        "steps_tau_h_not_attained": None
        if result.result.saturated is None
        else int(np.nansum(result.result.saturated)),
    }


if __name__ == "__main__":
    for scenario in sys.argv[1:] or list(CERTIFIED):
        print(json.dumps(check(scenario), default=float), flush=True)
