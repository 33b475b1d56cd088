"""Closed loops of the kinematic LMPC on the unicycle and in the cascade on the Falcon."""

from __future__ import annotations

import numpy as np
import pytest

from auv_lmpc.controllers.base import StepStatus
from auv_lmpc.controllers.cascade import CascadeController
from auv_lmpc.controllers.kinematic_lmpc import KinematicLMPC
from auv_lmpc.kinematic import tracking_error
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import load_scenario

CONTRACTION_TOL = 1e-6


def _check_commands(commands: np.ndarray, limits, command0: np.ndarray) -> None:
    prev = command0
    for k, cmd in enumerate(commands):
        assert np.all(np.isfinite(cmd)), f"non-finite command at step {k}"
        assert limits.admissible(cmd, prev, tol=1e-9), f"command outside limits at step {k}"
        prev = cmd


@pytest.mark.slow
@pytest.mark.parametrize("case", ["case1-kinematic", "case2-kinematic"])
def test_kinematic_vehicle_tracks_below_one_centimetre(case):
    run = run_scenario(load_scenario(case))
    res = run.result
    assert res.position_error[-1] < 0.01
    _check_commands(res.commands, run.limits, np.zeros(2))
    optimal = np.array([s is StepStatus.OPTIMAL for s in res.status])
    assert optimal.mean() > 0.9
    assert np.all(res.contraction_margin[optimal] >= -CONTRACTION_TOL)
    # the built-in limits satisfy the bounded law's global bounds (docs/theory.md §6), so
    # the candidate command never leaves the magnitude box
    assert run.metrics["bounded_law_within_magnitude_limits"] is True
    # the per-step record of the candidate's clip is in trajectory.csv's saturated column
    assert res.saturated is not None
    assert int(np.sum(res.saturated)) == run.metrics["candidate_clipped_steps"]
    ref = res.reference
    bounds = (
        load_scenario(case)
        .build_controller()
        .law.command_bounds(np.abs(ref.nu_d[:, 0]).max(), np.abs(ref.nu_d[:, 2]).max())
    )
    assert np.all(bounds <= run.limits.magnitude)
    assert run.metrics["bounded_law_speed_bound"] >= bounds[0] - 1e-9
    # the recorded V is the seed's eq. 14 at each sampling instant
    ctrl = load_scenario(case).build_controller()
    assert isinstance(ctrl, KinematicLMPC)
    lam = ctrl.law.gains.lambda1
    for k in (0, 10, 50):
        x_e = tracking_error(res.states[k], res.reference.eta_d[k])
        V = 0.5 * lam * np.log1p(x_e[0] ** 2 + x_e[1] ** 2) + 0.5 * x_e[2] ** 2
        assert np.isclose(res.lyapunov[k], V, rtol=1e-9, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("case", ["case1-cascade", "case2-cascade"])
def test_cascade_on_falcon_tracks_below_five_centimetres(case):
    scenario = load_scenario(case)
    run = run_scenario(scenario)
    res = run.result
    assert res.position_error[-1] < 0.05
    _check_commands(res.commands, run.limits, np.zeros(4))
    ctrl = scenario.build_controller()
    assert isinstance(ctrl, CascadeController)
    outer = np.isfinite(res.solve_time_s)
    assert outer.sum() == int(round(scenario.duration / scenario.controller.sampling_period))
    optimal = np.array([s is StepStatus.OPTIMAL for s in res.status])
    assert np.all(res.contraction_margin[optimal] >= -CONTRACTION_TOL)
    assert run.metrics["thrust_limit_violations"] == 0
    assert run.metrics["rate_limit_violations"] == 0
    # clipping of the inner loop is recorded per step and counted
    assert np.all(np.isin(res.saturated, (0.0, 1.0)))
    assert run.metrics["saturated_steps"] == int(np.sum(res.saturated))
    assert "candidate_clipped_steps" in run.metrics


def test_candidate_is_always_feasible_so_a_failed_solve_falls_back_within_limits():
    """With a one-iteration IPOPT the answer is rarely accepted: every fallback must still
    be the admissible candidate (limits hold, contraction margin zero)."""
    scenario = load_scenario("case2-kinematic")
    cfg = scenario.controller.model_copy(
        update={"ipopt": scenario.controller.ipopt.model_copy(update={"max_iter": 1})}
    )
    scenario = scenario.model_copy(update={"controller": cfg, "duration": 4.0})
    run = run_scenario(scenario)
    res = run.result
    fallback = np.array([s.is_fallback for s in res.status])
    assert fallback.any()
    _check_commands(res.commands, run.limits, np.zeros(2))
    assert np.allclose(res.contraction_margin[fallback], 0.0, atol=1e-12)
    assert run.metrics["fallback_count"] == int(fallback.sum())
