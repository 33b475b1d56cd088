"""The dynamic LMPC in closed loop on the seed's two cases (seed §IV; independent reference
numbers in the README)."""

from __future__ import annotations

import numpy as np
import pytest

from auv_lmpc.controllers.base import StepStatus
from auv_lmpc.metrics import CONTRACTION_TOL
from auv_lmpc.plant import DynamicPlant
from auv_lmpc.scenario import load_scenario
from auv_lmpc.simulation import simulate

CASES = ("case1", "case2")


@pytest.mark.parametrize("case", CASES)
def test_thrusts_within_limits(case_runs, case):
    run = case_runs[case]
    U = run.result.commands
    assert np.all(np.isfinite(U))
    assert np.abs(U).max() <= 500.0
    steps = np.diff(np.vstack([np.zeros(4), U]), axis=0)
    assert np.abs(steps).max() <= 200.0 + 1e-9  # 1000 N/s * 0.2 s, from rest


@pytest.mark.parametrize("case", CASES)
def test_contraction_holds_where_the_solver_succeeded(case_runs, case):
    res = case_runs[case].result
    ok = np.array([s is StepStatus.OPTIMAL for s in res.status])
    assert ok.sum() >= 0.95 * ok.size
    assert np.all(res.contraction_margin[ok] >= -CONTRACTION_TOL)


@pytest.mark.parametrize("case", CASES)
def test_tracking_converges(case_runs, case):
    res = case_runs[case].result
    err = res.position_error
    assert err[-1] < 0.01
    assert err[res.t >= 5.0].max() < 0.05


@pytest.mark.parametrize(("case", "iae"), [("case1", 0.447), ("case2", 0.860)])
def test_iae_near_reference(case_runs, case, iae):
    # Measured here (README); an independent implementation measured 0.50 / 0.96 m s
    # (IAE on a finer grid). No step may fall back on the nominal cases.
    assert case_runs[case].metrics["iae_position"] == pytest.approx(iae, rel=0.03)
    assert case_runs[case].metrics["fallback_count"] == 0


def test_lmpc_beats_its_own_auxiliary_law(case_runs):
    """The auxiliary law alone (clipped, same limits) tracks far worse: the LMPC's first
    move is at least as contractive and it plans with the limits."""
    from auv_lmpc.scenario import BacksteppingConfig

    sc = load_scenario("case1")
    law_cfg = BacksteppingConfig(gains=sc.controller.vehicle_gains(sc.vehicle_params))
    ref = sc.build_reference()
    res = simulate(
        DynamicPlant(sc.vehicle_params),
        law_cfg.build(sc.vehicle_params, ref),
        ref,
        state0=sc.initial_state.state,
        duration=sc.duration,
    )
    iae_law = float(np.trapezoid(res.position_error, res.t))
    assert iae_law == pytest.approx(
        28.7, rel=0.05
    )  # the independent implementation's number (README)
    assert case_runs["case1"].metrics["iae_position"] < 0.05 * iae_law


@pytest.mark.parametrize("solver", ["ipopt", "rti"])
def test_heading_offset_by_full_turns_changes_nothing(solver):
    """A start heading 2 pi (or -4 pi) away is the same pose: the reference heading is
    shifted to the vehicle's and the errors are wrapped, so the closed loop is the same."""
    sc = load_scenario("case1")
    sc = sc.model_copy(
        update={"duration": 6.0, "controller": sc.controller.model_copy(update={"solver": solver})}
    )
    ref = sc.build_reference()
    runs = []
    for turns in (0, 1, -2):
        state0 = sc.initial_state.state + np.array([0, 0, 2 * np.pi * turns, 0, 0, 0])
        res = simulate(
            DynamicPlant(sc.vehicle_params),
            sc.build_controller(ref),
            ref,
            state0=state0,
            duration=sc.duration,
        )
        runs.append(res)
    for res in runs[1:]:
        np.testing.assert_allclose(res.position_error, runs[0].position_error, atol=1e-8)
        np.testing.assert_allclose(res.commands, runs[0].commands, atol=1e-5)


def test_forced_solver_failure_falls_back_to_admissible_thrust():
    sc = load_scenario("case1")
    sc = sc.model_copy(
        update={
            "controller": sc.controller.model_copy(
                update={"ipopt": sc.controller.ipopt.model_copy(update={"max_iter": 1})}
            )
        }
    )
    ref = sc.build_reference()
    ctrl = sc.build_controller(ref)
    res = simulate(
        DynamicPlant(sc.vehicle_params), ctrl, ref, state0=sc.initial_state.state, duration=4.0
    )
    assert all(s is StepStatus.FALLBACK_SOLVER for s in res.status)
    assert res.fallback_count == len(res.status)
    U = res.commands
    assert np.abs(U).max() <= 500.0
    assert np.abs(np.diff(np.vstack([np.zeros(4), U]), axis=0)).max() <= 200.0 + 1e-9
    np.testing.assert_allclose(res.contraction_margin, 0.0, atol=1e-12)


def test_answer_violating_contraction_is_rejected(falcon):
    """If the optimiser returned a first move breaking eq. 9f, the controller falls back."""
    sc = load_scenario("case1")
    ref = sc.build_reference()
    ctrl = sc.build_controller(ref)
    ctrl.reset(0.0, sc.initial_state.state, np.zeros(4))
    real_solver = ctrl.solver

    class Tampered:
        def __call__(self, **args):
            sol = real_solver(**args)
            w = np.asarray(sol["x"]).ravel().copy()
            X, U = ctrl.ocp.unpack(w)
            p = np.asarray(args["p"]).ravel()
            c, d = p[-5:-1], p[-1]
            U[0] = 200.0 * np.sign(c)  # inside the thrust and rate boxes, maximal c^T T0
            assert c @ U[0] > d + 1.0  # precondition: this move breaks eq. 9f
            return {**sol, "x": ctrl.ocp.pack(X, U)}

        def stats(self):
            return real_solver.stats()

    ctrl.solver = Tampered()
    step = ctrl.step(0.0, sc.initial_state.state)
    assert step.status is StepStatus.FALLBACK_INFEASIBLE
    assert ctrl.limits.admissible(step.command, np.zeros(4), tol=0.0)


def test_simulator_refuses_an_inadmissible_command(falcon):
    """The controller interface promises admissible inputs; the simulator checks it."""
    from auv_lmpc.controllers.base import ControlStep
    from auv_lmpc.limits import InputLimits
    from auv_lmpc.reference import Reference
    from auv_lmpc.simulation import ControllerContractError

    class Broken:
        name = "broken"
        sampling_period = 0.2
        limits = InputLimits(np.full(4, 500.0), np.full(4, 200.0))

        def reset(self, t0, state0, command0):
            pass

        def step(self, t, state):
            return ControlStep(command=np.array([0.0, 0.0, 0.0, 250.0]), status=StepStatus.LAW)

    with pytest.raises(ControllerContractError, match="outside its own limits"):
        simulate(
            DynamicPlant(falcon),
            Broken(),
            Reference("0.5*t", "0*t+0.1*t"),
            state0=np.zeros(6),
            duration=1.0,
        )


@pytest.mark.parametrize("case", CASES)
def test_auxiliary_clipping_is_recorded(case_runs, case):
    """Each step records whether T_h was clipped; where it was not, B T_h = tau_h."""
    run = case_runs[case]
    sat = run.result.saturated
    assert sat is not None and np.all(np.isin(sat, (0.0, 1.0)))
    assert sat[:10].sum() > 0  # the seed's starts are outside the unsaturated region
    assert sat[-50:].sum() == 0  # converged: the auxiliary thrust is admissible as is
    assert run.metrics["saturated_steps"] == int(sat.sum())


def test_auxiliary_rollout_stays_finite_from_a_far_start(falcon):
    sc = load_scenario("case1")
    ref = sc.build_reference()
    ctrl = sc.build_controller(ref)
    ctrl.reset(0.0, sc.initial_state.state, np.zeros(4))
    far = np.array([3.0, -3.0, 2.0, 3.5, -3.0, 25.0])  # fast spin: RK4 at 0.2 s is unstable
    problem = ctrl.prepare(0.0, far)
    X, U = ctrl.auxiliary_rollout(problem.state, problem.ref, problem.T_h)
    assert np.all(np.isfinite(X)) and np.all(np.isfinite(U))
    step = ctrl.step(0.0, far)
    assert ctrl.limits.admissible(step.command, np.zeros(4), tol=0.0)
