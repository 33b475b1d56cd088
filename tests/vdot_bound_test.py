"""The proven ``L`` of [T5]: the rate of ``V_dot`` along the flow against the law itself, and
the bound against sampled rates (with a planted bug that the comparison catches)."""

from __future__ import annotations

import numpy as np
import pytest

from auv_lmpc.guarantees import vdot_time_lipschitz
from auv_lmpc.level_sets import BacksteppingLevelSets, scenario_level_sets
from auv_lmpc.scenario import load_scenario
from auv_lmpc.vdot_bound import t5_largest_delta, vdot_lipschitz_bound, vdot_rate_function
from auv_lmpc.vehicle import state_derivative


@pytest.fixture(scope="module")
def sets() -> BacksteppingLevelSets:
    return scenario_level_sets(load_scenario("case1-sampled"), "L is bounded")[1]


def test_rate_is_the_derivative_of_the_laws_v_dot_along_the_flow(
    sets: BacksteppingLevelSets,
) -> None:
    fun, abs_args = vdot_rate_function(sets)
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(5):
        t, e3 = rng.uniform(1.0, 30.0), rng.uniform(-0.3, 0.3)
        w = rng.normal(size=5) * np.array([0.05, 0.05, 0.1, 0.1, 0.3])
        T = rng.uniform(-500.0, 500.0, size=4)
        tau = sets.params.B @ T
        x = sets.state(np.array([w[0], w[1], e3]), w[2:], sets.reference.evaluate([t]))
        x_dot = np.asarray(state_derivative(sets.params, x, tau)).ravel()
        ahead, back = (sets.reference.evaluate([t + c * h]) for c in (1.0, -1.0))
        fd = (
            sets.law.evaluate(x + h * x_dot, ahead, 0).V_dot(tau)
            - sets.law.evaluate(x - h * x_dot, back, 0).V_dot(tau)
        ) / (2.0 * h)
        args = [t, e3, *w, *T]
        ells = [float(v) for v in abs_args(*args)]
        rate = float(fun(*args, *np.sign(ells)))
        assert rate == pytest.approx(fd, rel=1e-5, abs=1e-3)


def test_proven_L_dominates_the_sampled_rates_and_a_planted_bug_is_caught(
    sets: BacksteppingLevelSets,
) -> None:
    rho, t_end = 4.0, 2.0
    L = vdot_lipschitz_bound(sets, rho=rho, t_end=t_end, t_cell=0.5, n_e3=4)
    sampled = vdot_time_lipschitz(
        sets.params, sets.law, sets.reference, rho=rho, thrust_max=500.0, t_end=t_end,
        n_samples=200,
    )  # fmt: skip
    assert 0.0 < sampled <= L < np.inf
    # planted bug: a bound over a tenth of the level and 1 % of the thrust box does not
    # cover the rates sampled on the full set (the comparison can fail)
    small = BacksteppingLevelSets(sets.params, sets.law, sets.reference, 5.0)
    assert vdot_lipschitz_bound(small, rho=rho / 10, t_end=t_end, t_cell=0.5, n_e3=4) < sampled
    # [T5]'s largest period from it: 2 gamma rho / L up to the tolerance terms
    d = t5_largest_delta(1.0, rho, L, sets.params)
    assert 0.0 < d <= 2.0 * rho / L
    assert t5_largest_delta(1.0, 1e-12, L, sets.params) == 0.0
