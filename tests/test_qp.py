"""The QP layouts of the tracking OCP: the same QP, whatever the layout and solver.

Theory: condensing and the stage-wise augmentation are exact reformulations of the
linearised multiple-shooting QP, so all layouts must return the same minimiser (up to
the solvers' tolerances), and that minimiser satisfies the OCP's limits and
contraction row exactly (they are the QP's own constraints).
"""

from __future__ import annotations

import numpy as np
import pytest

from auv_lmpc.controllers.qp import (
    AUTO_CONDENSED_MAX_HORIZON,
    StageQP,
    make_qp,
    resolve_qp_solver,
)
from auv_lmpc.controllers.rti import RealTimeLMPC
from auv_lmpc.scenario import load_scenario


@pytest.fixture(scope="module")
def problem() -> tuple[RealTimeLMPC, np.ndarray, np.ndarray]:
    sc = load_scenario("case1")
    ctrl = sc.controller.model_copy(update={"solver": "rti"}).build(
        sc.vehicle_params, sc.build_reference()
    )
    assert isinstance(ctrl, RealTimeLMPC)
    state = sc.initial_state.state
    ctrl.reset(0.0, state, np.zeros(4))
    prob = ctrl.prepare(0.0, state)
    w_bar = ctrl.initial_guess(prob)  # the auxiliary-law rollout
    return ctrl, w_bar, prob.p


@pytest.mark.parametrize("solver", ["qpoases", "hpipm", "proxqp", "osqp", "qpoases-sparse"])
def test_all_layouts_give_the_same_qp_solution(
    problem: tuple[RealTimeLMPC, np.ndarray, np.ndarray], solver: str
) -> None:
    ctrl, w_bar, p = problem
    reference = make_qp(ctrl.ocp, "daqp")(w_bar, p)
    other = make_qp(ctrl.ocp, solver)(w_bar, p)
    _, U_ref = ctrl.ocp.unpack(reference)
    _, U = ctrl.ocp.unpack(other)
    tol = 0.5 if solver == "osqp" else 1e-3  # N; first-order OSQP is looser
    assert np.max(np.abs(U - U_ref)) < tol


def test_qp_answer_satisfies_limits_and_contraction(
    problem: tuple[RealTimeLMPC, np.ndarray, np.ndarray],
) -> None:
    ctrl, w_bar, p = problem
    w = make_qp(ctrl.ocp, "daqp")(w_bar, p)
    _, U = ctrl.ocp.unpack(w)
    lim = ctrl.limits
    T_prev = p[6:10]
    assert np.all(np.abs(U) <= lim.magnitude + 1e-6)
    steps = np.diff(np.vstack([T_prev, U]), axis=0)
    assert np.all(np.abs(steps) <= lim.step + 1e-6)
    k = 10 + 6 * (ctrl.ocp.N + 1)
    c, d = p[k : k + 4], p[k + 4]
    assert float(c @ U[0]) <= d + 1e-6


def test_qp_states_follow_the_linearised_dynamics(
    problem: tuple[RealTimeLMPC, np.ndarray, np.ndarray],
) -> None:
    """At a fixed point of the SQP the QP's states obey the nonlinear RK4 map."""
    ctrl, w_bar, p = problem
    qp = make_qp(ctrl.ocp, "daqp")
    w = w_bar
    for _ in range(30):
        w = qp(w, p)
    X, U = ctrl.ocp.unpack(w)
    for i in range(ctrl.ocp.N):
        np.testing.assert_allclose(X[i + 1], ctrl.ocp.F(X[i], U[i]).full().ravel(), atol=1e-6)
    np.testing.assert_allclose(X[0], p[:6])


def test_stage_structure_is_declared(problem: tuple[RealTimeLMPC, np.ndarray, np.ndarray]) -> None:
    ctrl, _, _ = problem
    qp = StageQP(ctrl.ocp)
    N = ctrl.ocp.N
    assert qp.structure["N"] == N
    assert qp.structure["nx"] == [0] + [10] * (N - 1) + [6]
    assert qp.structure["nu"] == [4] * N + [0]
    assert qp.structure["ng"] == [1] + [4] * (N - 1) + [0]
    assert qp.n_z == sum(qp.structure["nx"]) + sum(qp.structure["nu"])


def test_auto_choice_and_unknown_solver() -> None:
    assert resolve_qp_solver("auto", AUTO_CONDENSED_MAX_HORIZON) == "daqp"
    assert resolve_qp_solver("auto", AUTO_CONDENSED_MAX_HORIZON + 1) == "hpipm"
    assert resolve_qp_solver("qpoases", 80) == "qpoases"
    with pytest.raises(ValueError, match="unknown QP solver"):
        resolve_qp_solver("cplex", 7)
