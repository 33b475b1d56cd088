"""The sampled contraction row's curvature in the QP (``controllers/qp.py``,
``controllers/rti.py``, ``contraction.row_curvature``).

Theory: an SQP step on the row ``phi(T_0) = V(t+, F(x, T_0)) <= V_h`` has the Lagrangian
term ``lambda/2 (T_0 - T_bar)^T d^2phi (T_0 - T_bar)`` in its QP; with
``V = 1/2 |r|^2`` its Gauss–Newton form ``lambda J^T J`` (``J = d r(F(x, T)) / dT``) is
positive semidefinite. Every QP layout must add exactly that to its ``T_0`` block (and
``-lambda J^T J T_bar`` to its linear term), nothing elsewhere; the same QP in every layout
has the same row multiplier; the instantaneous row is linear in ``T_0``, so nothing is
added there. On ``case1-sampled`` the linearised row alone falls back in the first
second (7 of 200 steps in 40 s, all before t = 2.2 s); with the curvature and the SQP
steps after a failing real-time iteration, none does.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import pytest

from auv_lmpc.backstepping import lyapunov_residual
from auv_lmpc.controllers.base import StepStatus
from auv_lmpc.controllers.qp import make_qp
from auv_lmpc.controllers.rti import RealTimeLMPC
from auv_lmpc.scenario import Scenario, load_scenario
from auv_lmpc.simulation import simulate

LAYOUTS = ("daqp", "hpipm", "osqp")  # condensed, stage-wise, sparse


def _rti(sc: Scenario, solver: str = "rti", **kw: Any) -> RealTimeLMPC:
    ref = sc.build_reference()
    ctrl = sc.replace(**{"controller.solver": solver}).build_controller(ref)
    assert isinstance(ctrl, RealTimeLMPC)
    if kw:
        ctrl = RealTimeLMPC(ctrl.problem, mode=ctrl.mode, qp_solver="daqp", **kw)
    return ctrl


@pytest.fixture(scope="module")
def transient() -> dict[str, Any]:
    """``case1-sampled`` under ``rti`` at t = 0.6 s, where the row is active: the
    controller, the step's problem and the row's parameters at the shifted guess."""
    sc = load_scenario("case1-sampled").replace(duration=0.6)
    ref = sc.build_reference()
    ctrl = _rti(sc)
    res = simulate(sc.build_plant(), ctrl, ref, state0=sc.initial_state.state, duration=0.6)
    problem = ctrl.prepare(0.6, res.states[-1])
    w_prev = ctrl._w
    assert w_prev is not None
    p = ctrl.row_parameters(problem, w_prev[ctrl._u_shift])
    w_bar = ctrl._shift_call(w_prev, *ctrl.ocp.shift_arguments(p))[0]
    return {"ctrl": ctrl, "problem": problem, "w_prev": w_prev, "w_bar": w_bar, "p": p}


def _gauss_newton(ctrl: RealTimeLMPC, state: np.ndarray, T_bar: np.ndarray, x_ref1: np.ndarray):
    """``J^T J`` and the exact ``d^2 phi / dT^2`` by CasADi's AD, independently of the QP."""
    T = ca.SX.sym("T", ctrl.params.n_thrusters)
    r = lyapunov_residual(ctrl.params, ctrl.law.gains, ctrl.ocp.F(state, T), x_ref1)
    J = ca.jacobian(r, T)
    f = ca.Function("f", [T], [J.T @ J, ca.hessian(0.5 * ca.dot(r, r), T)[0]])
    G, H = f(T_bar)
    return np.array(G), np.array(H)


def _u0(ctrl: RealTimeLMPC, layout: str) -> slice:
    """Where ``T_0`` sits in the layout's QP variables."""
    if layout == "osqp":  # the sparse layout's variables are the OCP's w
        return ctrl._u0
    return slice(0, ctrl.params.n_thrusters)  # condensed and stage-wise: T_0 first


@pytest.mark.parametrize("layout", LAYOUTS)
def test_T0_block_is_the_cost_hessian_plus_the_weighted_row_curvature(
    transient: dict[str, Any], layout: str
) -> None:
    ctrl, problem, w_bar, p = (transient[k] for k in ("ctrl", "problem", "w_bar", "p"))
    qp = make_qp(ctrl.ocp, layout, row_residual=ctrl.next_lyapunov.residual)
    plain = make_qp(ctrl.ocp, layout)  # the QP without the row's curvature
    mu = 3.7
    H0, q0 = (np.array(ca.DM(v).full()) for v in plain.data(w_bar, p)[:2])
    H1, q1 = (np.array(ca.DM(v).full()) for v in qp.data(w_bar, p, mu)[:2])
    T_bar = w_bar[ctrl._u0]
    G, H_exact = _gauss_newton(ctrl, problem.state, T_bar, problem.x_ref[1])
    u0 = _u0(ctrl, layout)
    expected_H, expected_q = H0.copy(), q0.copy().reshape(-1)
    expected_H[u0, u0] += mu * G
    expected_q[u0] -= mu * G @ T_bar
    scale = np.max(np.abs(H1))
    np.testing.assert_allclose(H1, expected_H, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(q1.reshape(-1), expected_q, rtol=1e-12, atol=1e-9)
    # J^T J is positive semidefinite (the exact Hessian of phi need not be: it adds
    # sum_i r_i d^2 r_i / dT^2, 35 % of its norm at this transient point) and has the
    # exact Hessian's null space, B's (phi depends on T through tau = B T only)
    assert np.min(np.linalg.eigvalsh(G)) >= -1e-12 * np.max(np.abs(G))
    null = np.linalg.svd(ctrl.params.B)[2][-1]
    assert np.linalg.norm(G @ null) <= 1e-9 * np.linalg.norm(G)
    assert np.linalg.norm(H_exact @ null) <= 1e-9 * np.linalg.norm(H_exact)


def test_every_layout_returns_the_same_answer_and_row_multiplier(
    transient: dict[str, Any],
) -> None:
    ctrl, w_prev, p = transient["ctrl"], transient["w_prev"], transient["p"]
    mu = ctrl._row_weight
    assert mu > 0  # the row was active at the previous QP
    answers = {}
    for layout in LAYOUTS:
        qp = make_qp(ctrl.ocp, layout, shift=ctrl._shift, row_residual=ctrl.next_lyapunov.residual)
        answers[layout] = qp.solve(w_prev, p, shifted=True, row_weight=mu)
    w_ref, lam_ref = answers["daqp"]
    assert lam_ref > 0  # the row is active in this QP too
    for layout, (w, lam) in answers.items():
        tol = 0.5 if layout == "osqp" else 1e-3  # N; first-order OSQP is looser
        assert np.max(np.abs(w[ctrl._u0] - w_ref[ctrl._u0])) < tol
        assert lam == pytest.approx(lam_ref, rel=5e-2 if layout == "osqp" else 1e-4)


def test_instantaneous_form_carries_no_row_term() -> None:
    ctrl = _rti(load_scenario("case1"))
    assert not ctrl.qp.row_curvature and ctrl.row_iterations == 0
    assert ctrl.qp.iterate.n_in() == 2 and ctrl.qp.iterate.n_out() == 1
    sampled = _rti(load_scenario("case1-sampled"))
    assert sampled.qp.row_curvature and sampled.row_iterations > 0
    assert sampled.qp.iterate.n_in() == 3 and sampled.qp.iterate.n_out() == 2


@pytest.mark.parametrize("solver", ["rti", "sqp"])
def test_transient_of_case1_sampled_no_longer_falls_back(solver: str) -> None:
    """The first 2.4 s of ``case1-sampled``: the linearised row alone falls back (the
    previous treatment, ``row_curvature=False``); with the curvature no step does, and
    every applied move satisfies the exact row (the answer check is unchanged)."""
    sc = load_scenario("case1-sampled").replace(duration=2.4)
    ref = sc.build_reference()
    runs = {}
    for curvature in (True, False):
        ctrl = _rti(sc, solver, row_curvature=curvature)
        runs[curvature] = simulate(
            sc.build_plant(), ctrl, ref, state0=sc.initial_state.state, duration=sc.duration
        )
    before = sum(s is not StepStatus.OPTIMAL for s in runs[False].status)
    after = sum(s is not StepStatus.OPTIMAL for s in runs[True].status)
    assert before >= 3 and after == 0
    margin = runs[True].contraction_margin  # (V_h - V(t+, F(x, T))) / |grad| >= -tol
    assert float(np.min(margin)) >= -1e-4
    if solver == "rti":  # some steps needed the SQP steps after the real-time iteration
        assert int(np.max(runs[True].iterations[1:])) > 1


def test_sqp_steps_after_the_real_time_iteration_stop_at_the_deadline() -> None:
    """At t = 0.4 s of ``case1-sampled`` the real-time iteration's first move fails the
    exact row (that step takes 5 QPs on time). A clock that jumps past the deadline during
    the first QP stops the SQP steps before a second one, and the step falls back with
    ``fallback-deadline`` to ``T_h``."""
    sc = load_scenario("case1-sampled").replace(duration=0.4)
    ref = sc.build_reference()
    ctrl = _rti(sc)
    res = simulate(sc.build_plant(), ctrl, ref, state0=sc.initial_state.state, duration=0.4)
    offset = [0.0]
    ctrl.clock = lambda: offset[0]
    solve = ctrl.qp.solve
    calls = []

    def late_solve(*args: Any, **kw: Any) -> Any:
        calls.append(1)
        offset[0] += 2 * ctrl.deadline_s  # this QP overran the deadline
        return solve(*args, **kw)

    ctrl.qp.solve = late_solve  # type: ignore[method-assign]
    step = ctrl.step(0.4, res.states[-1])
    assert len(calls) == 1
    assert step.status is StepStatus.FALLBACK_DEADLINE
    assert step.extras["candidate_gap"] == 0.0  # T_h applied
