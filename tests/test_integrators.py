"""The predictor's RK4 shows its order; the OCP roll-out is the RK4 map."""

from __future__ import annotations

import numpy as np

from auv_lmpc.controllers.ocp import OCPWeights, TrackingOCP
from auv_lmpc.integrators import rk4_step
from auv_lmpc.limits import InputLimits
from auv_lmpc.plant import DynamicPlant, integrate_hold


def test_rk4_is_fourth_order(falcon):
    plant = DynamicPlant(falcon)
    x0 = np.array([0.0, 0.0, 0.5, 0.8, -0.2, 0.4])
    T = np.array([120.0, -40.0, 80.0, 10.0])
    exact = integrate_hold(plant, 0.0, x0, T, 0.4)
    errors = []
    for n in (2, 4, 8):
        x = x0
        for _ in range(n):
            x = rk4_step(lambda xx, uu: plant.derivative(0.0, xx, uu), x, T, 0.4 / n)
        errors.append(np.linalg.norm(x - exact))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.5), orders


def test_ocp_rollout_uses_the_shared_model(falcon):
    lim = InputLimits(np.full(4, 500.0), np.full(4, 200.0))
    w = OCPWeights(np.ones(6), np.ones(4), np.ones(6))
    ocp = TrackingOCP(falcon, horizon=5, sampling_period=0.2, weights=w, limits=lim)
    x0 = np.array([0.0, -0.5, 1.0, 0.3, 0.0, 0.1])
    U = np.tile([100.0, 50.0, -30.0, 20.0], (5, 1))
    X = ocp.rollout(x0, U)
    plant = DynamicPlant(falcon)
    x = x0
    for i in range(5):
        x = rk4_step(lambda xx, uu: plant.derivative(0.0, xx, uu), x, U[i], 0.2)
        np.testing.assert_allclose(X[i + 1], x, rtol=1e-12, atol=1e-12)
    w_vec = ocp.pack(X, U)
    X2, U2 = ocp.unpack(w_vec)
    np.testing.assert_array_equal(X2, X)
    np.testing.assert_array_equal(U2, U)
