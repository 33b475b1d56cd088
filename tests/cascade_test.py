"""The inner velocity loop of the cascade: feed-forward equilibrium and anti-windup."""

from __future__ import annotations

import numpy as np

from auv_lmpc.controllers.cascade import VelocityController, VelocityGains
from auv_lmpc.limits import InputLimits
from auv_lmpc.vehicle import load_vehicle, state_derivative

PARAMS = load_vehicle("falcon")


def _controller(step: float = 1e9) -> VelocityController:
    return VelocityController(
        PARAMS, VelocityGains(), InputLimits(np.full(4, 500.0), np.full(4, step)), 0.2
    )


def test_feedforward_holds_the_commanded_velocity():
    """At nu = nu_c = (u, 0, r) the thrust is the steady-state force: nu_dot = 0."""
    vc = _controller()
    for u, r in ((0.5, 0.0), (0.7, 0.3), (0.3, -0.8)):
        nu_c = np.array([u, 0.0, r])
        out = vc.step(nu_c, nu_c, np.zeros(4))
        assert not out.saturated
        xdot = state_derivative(PARAMS, np.concatenate([np.zeros(3), nu_c]), PARAMS.B @ out.thrust)
        assert np.allclose(xdot[3:], 0.0, atol=1e-9)
        vc.reset()


def test_anti_windup_freezes_the_integrator_while_clipped():
    vc = _controller(step=10.0)
    prev = np.zeros(4)
    for _ in range(20):
        out = vc.step(np.zeros(3), np.array([1.0, 0.0, 0.0]), prev)
        assert out.saturated
        assert np.all(np.abs(out.thrust - prev) <= 10.0 + 1e-12)
        prev = out.thrust
    assert np.allclose(vc._z, 0.0)


def test_integrator_removes_a_constant_force_bias():
    """A constant external surge force is rejected by the PI loop (closed loop on the
    true dynamics, ZOH at 0.2 s)."""
    from auv_lmpc.plant import Disturbances, DynamicPlant, integrate_hold

    vc = _controller(step=200.0)
    plant = DynamicPlant(PARAMS, Disturbances(tau_ext=lambda t: np.array([-40.0, 0.0, 0.0])))
    x = np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    T = np.zeros(4)
    nu_c = np.array([0.5, 0.0, 0.0])
    for k in range(150):
        T = vc.step(x[3:], nu_c, T).thrust
        x = integrate_hold(plant, 0.2 * k, x, T, 0.2)
    assert abs(x[3] - 0.5) < 1e-3
