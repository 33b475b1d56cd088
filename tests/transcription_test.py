"""The shared multiple-shooting transcription, IPOPT solve and answer check."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_lmpc.controllers.base import StepStatus
from auv_lmpc.controllers.ipopt import solve_ipopt
from auv_lmpc.controllers.kinematic_lmpc import KinematicOCP
from auv_lmpc.controllers.lmpc_base import accept_or_fall_back
from auv_lmpc.controllers.ocp import OCPWeights
from auv_lmpc.controllers.transcription import MultipleShootingOCP
from auv_lmpc.limits import InputLimits

LIMITS = InputLimits(np.array([1.0, 2.0]), np.array([0.2, 0.5]))


def _kinematic(N: int = 4) -> KinematicOCP:
    w = OCPWeights(np.ones(3), np.ones(2), np.ones(3))
    return KinematicOCP(horizon=N, sampling_period=0.2, weights=w, limits=LIMITS)


@settings(max_examples=20, deadline=None)
@given(N=st.integers(1, 6), seed=st.integers(0, 2**16))
def test_pack_unpack_round_trip_and_row_count(N: int, seed: int) -> None:
    ocp = _kinematic(N)
    rng = np.random.default_rng(seed)
    X, U = rng.normal(size=(N + 1, 3)), rng.normal(size=(N, 2))
    X2, U2 = ocp.unpack(ocp.pack(X, U))
    np.testing.assert_array_equal(X2, X)
    np.testing.assert_array_equal(U2, U)
    # initial state, N rate rows, one contraction row, N shooting gaps
    assert ocp.lbg.size == 3 + N * 2 + 1 + N * 3
    assert ocp.p.shape[0] == 3 + 2 + 3 * (N + 1) + 2 * N + 2 + 1  # ..., v_d, w_d, c, d


def test_parameters_follow_the_declared_layout() -> None:
    ocp = _kinematic(2)
    p = ocp.parameters(
        np.full(3, 1.0), np.full(2, 2.0), np.full((3, 3), 3.0), np.arange(5), -np.arange(5),
        np.full(2, 4.0), 5.0,
    )  # fmt: skip
    np.testing.assert_array_equal(p, [1] * 3 + [2] * 2 + [3] * 9 + [0, 1, 0, -1] + [4, 4, 5])
    with pytest.raises(ValueError, match="extra parameters"):
        ocp.stack_parameters(np.zeros(3), np.zeros(2), np.zeros((3, 3)), np.zeros(2), 0.0)


def test_shift_matches_the_python_shift() -> None:
    ocp = _kinematic(5)
    rng = np.random.default_rng(3)
    X, U = rng.normal(size=(6, 3)), rng.normal(size=(5, 2))
    eta = rng.normal(size=3)
    Xs, Us = ocp.unpack(ocp.shift_function()(ocp.pack(X, U), eta).full().ravel())
    np.testing.assert_array_equal(Xs[0], eta)
    np.testing.assert_array_equal(Xs[1:-1], X[2:])
    np.testing.assert_allclose(Xs[-1], ocp.step_pose(X[-1], U[-1]), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(Us, np.vstack([U[1:], U[-1:]]))


def test_ipopt_solve_satisfies_the_constraints_and_returns_multipliers() -> None:
    # x+ = x + u from x0 = 1 to 0 with |u| <= 1, |du| <= 0.5 and the contraction u_0 <= -0.3.
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    ocp = MultipleShootingOCP(
        ca.Function("F", [x, u], [x + u]), nx=1, nu=1, horizon=3,
        limits=InputLimits(np.array([1.0]), np.array([0.5])),
        stage_cost=lambda i, X, U, ref, extra: (X - ref) ** 2 + 1e-2 * U**2,
        terminal_cost=lambda X, ref: 10 * (X - ref) ** 2,
    )  # fmt: skip
    solver = ca.nlpsol("t", "ipopt", ocp.nlp(), {"ipopt.print_level": 0, "print_time": False})
    p = ocp.stack_parameters([1.0], [0.0], np.zeros((4, 1)), [1.0], -0.3)
    answer = solve_ipopt(solver, ocp, np.zeros(ocp.n_w), p)
    assert answer.success and answer.multipliers is not None
    g = ca.Function("g", [ocp.w, ocp.p], [ocp.g])(answer.w, p).full().ravel()
    assert np.all(g >= ocp.lbg - 1e-7) and np.all(g <= ocp.ubg + 1e-7)
    _, U = ocp.unpack(answer.w)
    assert U[0, 0] <= -0.3 + 1e-7 and abs(U[0, 0]) <= 0.5 + 1e-7
    warm = solve_ipopt(solver, ocp, answer.w, p, answer.multipliers)
    assert warm.success and warm.iterations <= answer.iterations


@pytest.mark.parametrize(
    ("move", "ok", "status"),
    [
        ([0.1, 0.1], True, StepStatus.OPTIMAL),
        ([0.1, 0.1], False, StepStatus.FALLBACK_SOLVER),
        ([np.nan, 0.1], True, StepStatus.FALLBACK_SOLVER),
        (None, True, StepStatus.FALLBACK_SOLVER),
        ([0.3, 0.0], True, StepStatus.FALLBACK_INFEASIBLE),  # rate limit 0.2
        ([0.0, 0.0], True, StepStatus.FALLBACK_INFEASIBLE),  # c^T u = 0 > d = -0.1
    ],
)
def test_accept_or_fall_back(move: list[float] | None, ok: bool, status: StepStatus) -> None:
    fallback = np.array([-0.1, 0.0])
    c, d = np.array([1.0, 0.0]), -0.1 if move == [0.0, 0.0] else 0.5
    u, got = accept_or_fall_back(
        None if move is None else np.array(move), fallback, np.zeros(2), LIMITS, c, d,
        solver_ok=ok, contraction=True, limit_tol=1e-6, contraction_tol=1e-6,
    )  # fmt: skip
    assert got is status
    if status is StepStatus.OPTIMAL:
        assert LIMITS.admissible(u, np.zeros(2), tol=0.0)
    else:
        assert u is fallback
