"""Shared LMPC machinery: the reference window and the warm-start shift."""

from __future__ import annotations

import numpy as np

from auv_lmpc.controllers.lmpc_base import ReferenceWindow
from auv_lmpc.reference import Reference
from auv_lmpc.scenario import load_scenario


def test_reference_window_matches_direct_evaluation() -> None:
    ref = Reference("0.5*t", "sin(0.5*t)")
    win = ReferenceWindow(ref, 0.2, 7)
    for t in (0.0, 0.2 * 300, 0.2 * 1500, 0.31):  # on the grid (growing table) and off it
        sample, x_ref = win.window(t)
        direct = ref.evaluate(t + 0.2 * np.arange(8))
        np.testing.assert_allclose(sample.t, direct.t, atol=1e-9)
        np.testing.assert_allclose(x_ref, direct.state, atol=1e-9)
        np.testing.assert_allclose(sample.eta_d_ddot, direct.eta_d_ddot, atol=1e-9)
    _, x_ref = win.window(0.0)
    x_ref[:] = 0.0  # the returned state is a copy
    assert win.window(0.0)[1][0, 0] == ref.evaluate([0.0]).state[0, 0]


def test_shift_moves_the_solution_one_sample_ahead() -> None:
    ctrl = load_scenario("case1").build_controller()
    ocp = ctrl.ocp  # type: ignore[attr-defined]
    rng = np.random.default_rng(1)
    X = rng.normal(size=(ocp.N + 1, 6))
    U = rng.normal(size=(ocp.N, 4))
    x0 = rng.normal(size=6)
    Xs, Us = ocp.unpack(ocp.shift_function()(ocp.pack(X, U), x0).full().ravel())
    np.testing.assert_allclose(Xs[0], x0)
    np.testing.assert_allclose(Xs[1:-1], X[2:])
    np.testing.assert_allclose(Xs[-1], ocp.F(X[-1], U[-1]).full().ravel())
    np.testing.assert_allclose(Us[:-1], U[1:])
    np.testing.assert_allclose(Us[-1], U[-1])
