"""The candidate tube ``controller.candidate_tube`` (``docs/theory.md`` §7.5): every solver
mode keeps the applied thrust within ``c_T`` of the candidate ``T_h``, an answer outside it
falls back, off is the problem without the option, and a malformed value is refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import assert_clean_error, run_scenario_text
from pydantic import ValidationError

from auv_lmpc.controllers.base import StepStatus
from auv_lmpc.controllers.guard import SolveOutcome
from auv_lmpc.controllers.ocp import TrackingOCP
from auv_lmpc.plant import DynamicPlant, integrate_hold
from auv_lmpc.scenario import load_scenario

DATA = Path(__file__).parents[1] / "src/auv_lmpc/data"
CASE1 = (DATA / "scenarios/case1.toml").read_text().replace("duration = 40.0", "duration = 1.0")
TUBE = 20.0


def _closed_loop(name: str, solver: str, tube: float | None, steps: int) -> list:
    """``steps`` samples of the scenario's controller on the nominal plant."""
    sc = load_scenario(name)
    cfg = sc.controller.model_copy(update={"solver": solver, "candidate_tube": tube})
    ref = sc.build_reference()
    ctrl = cfg.build(sc.vehicle_params, ref)
    plant = DynamicPlant(sc.vehicle_params)
    x = sc.initial_state.state
    ctrl.reset(0.0, x, np.zeros(4))
    out = []
    for k in range(steps):
        t = k * cfg.sampling_period
        step = ctrl.step(t, x)
        out.append(step)
        x = integrate_hold(plant, t, x, step.command, cfg.sampling_period)
    return out


@pytest.mark.parametrize("solver", ["ipopt", "sqp", "rti"])
def test_every_mode_keeps_the_thrust_in_the_tube(solver: str) -> None:
    steps = _closed_loop("case1-sampled", solver, TUBE, 6)
    gaps = np.array([s.extras["candidate_gap"] for s in steps])
    assert np.all(gaps <= TUBE + 1e-9)
    assert np.any(gaps > 1.0)  # the tube is not trivially met by falling back everywhere
    assert sum(s.status is StepStatus.OPTIMAL for s in steps) >= 4
    free = _closed_loop("case1-sampled", solver, None, 6)
    assert max(s.extras["candidate_gap"] for s in free) > TUBE  # so the bound did bind


def test_an_answer_outside_the_tube_falls_back() -> None:
    """A first move inside the limits and the contraction row but ``1.5 c_T`` from ``T_h``
    is accepted without the tube and falls back with it."""
    sc = load_scenario("case1")
    x = sc.initial_state.state
    statuses = []
    for tube in (None, TUBE):
        cfg = sc.controller.model_copy(update={"candidate_tube": tube})
        ctrl = cfg.build(sc.vehicle_params, sc.build_reference())
        ctrl.reset(0.0, x, np.zeros(4))
        problem = ctrl.prepare(0.0, x)
        w = ctrl.initial_guess(problem)
        lo, hi = ctrl.limits.box(np.zeros(4))
        move = problem.T_h - 1.5 * TUBE * np.sign(problem.c)
        move = np.where((lo <= move) & (move <= hi), move, problem.T_h)  # keep in the box
        assert np.max(np.abs(move - problem.T_h)) > TUBE
        assert np.all(lo <= move) and np.all(move <= hi) and problem.c @ move <= problem.d
        w[ctrl._u0] = move
        T, status = ctrl.check(problem, SolveOutcome(w, True, "planted", 1, 0.0))
        statuses.append(status)
    assert statuses == [StepStatus.OPTIMAL, StepStatus.FALLBACK_INFEASIBLE]


def test_off_is_the_problem_without_the_option() -> None:
    sc = load_scenario("case1")
    ctrl = sc.build_controller(sc.build_reference())
    assert ctrl.candidate_tube is None and ctrl.ocp.n_tube == 0
    bare = TrackingOCP(
        sc.vehicle_params,
        horizon=ctrl.ocp.N,
        sampling_period=ctrl.sampling_period,
        weights=ctrl.ocp.weights,
        limits=ctrl.limits,
        rk4_substeps=sc.controller.resolved_rk4_substeps(sc.vehicle_params),
    )
    assert ctrl.ocp.p.shape == bare.p.shape and np.array_equal(ctrl.ocp.lbg, bare.lbg)
    assert str(ctrl.ocp.g) == str(bare.g)
    tubed = sc.controller.model_copy(update={"candidate_tube": TUBE})
    tubed_ocp = tubed.build(sc.vehicle_params, sc.build_reference()).ocp
    assert tubed_ocp.lbg.size == bare.lbg.size + 4 and tubed_ocp.p.shape[0] == bare.p.shape[0] + 4


@pytest.mark.parametrize("value", [0.0, -5.0, float("nan"), float("inf"), 250.0])
def test_a_malformed_tube_is_refused_naming_the_field(value: float) -> None:
    data = load_scenario("case1").controller.model_dump()
    data["candidate_tube"] = value
    with pytest.raises(ValidationError, match="candidate_tube"):
        type(load_scenario("case1").controller).model_validate(data)


def test_the_cli_refuses_a_tube_wider_than_the_rate_limit(tmp_path: Path) -> None:
    text = CASE1.replace("[controller]", "[controller]\ncandidate_tube = 500.0", 1)
    assert text != CASE1
    code, output = run_scenario_text(tmp_path, text)
    assert_clean_error(code, output, "candidate_tube")
    assert "thrust_rate_max * sampling_period" in output


def test_rti_c_refuses_the_tube() -> None:
    from auv_lmpc.codegen.generate import CodegenError

    sc = load_scenario("case1")
    cfg = sc.controller.model_copy(update={"solver": "rti-c", "candidate_tube": TUBE})
    with pytest.raises(CodegenError, match="candidate_tube"):
        cfg.build(sc.vehicle_params, sc.build_reference())
