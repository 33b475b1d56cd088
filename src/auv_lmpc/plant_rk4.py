"""A fast plant integrator: fixed-step RK4 of the plant's right-hand side, built once in
CasADi.

The plant's reference integrator is SciPy's adaptive DOP853 at tolerances 1e-10
(:func:`auv_lmpc.plant.integrate_hold`): accurate, but one ``solve_ivp`` per sample costs
most of a closed-loop step. :class:`RK4Hold` traces the same right-hand side (the shared
vehicle model :func:`auv_lmpc.vehicle.state_derivative` plus the plant's disturbances)
symbolically once, takes ``substeps`` classical RK4 steps over each held sample and
evaluates the result as one CasADi function call. With the default 10 substeps per
0.2 s sample (``dt = 0.02 s``) it agrees with DOP853 to better than 1e-6 m in position
over a full closed-loop run of ``case1`` (``tests/plant_rk4_test.py``), at a fraction of
the cost (``auv-lmpc bench --campaign``). It is evaluated on bound buffers
(:class:`~auv_lmpc.casadi_buffer.BufferedFunction`), without a conversion per call.

It is a different discretisation from the predictor's (one RK4 step per sample inside
the OCP): the plant stays the accurate "true" system, the predictor the coarse model.

Examples
--------
>>> import numpy as np
>>> hold = RK4Hold(lambda t, x, u: -x * u[0], n_state=1, n_input=1, substeps=20)
>>> x1 = hold(0.0, np.array([1.0]), np.array([2.0]), 0.5)
>>> bool(abs(x1[0] - np.exp(-1.0)) < 1e-7)
True
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.casadi_buffer import BufferedFunction

DEFAULT_SUBSTEPS = 10
"""RK4 steps per held sample (``dt = delta / substeps``)."""

SymbolicRHS = Callable[[Any, Any, Any], Any]
"""``(t, state, input) -> state_dot`` written with backend-agnostic operations."""


class RK4Hold:
    """``x(t0 + h)`` from ``x(t0)`` under a held input, by ``substeps`` RK4 steps.

    Parameters
    ----------
    rhs
        The right-hand side ``(t, state, input) -> state_dot``; called once with CasADi
        symbols (it must accept them: the vehicle model and the signals of
        :func:`auv_lmpc.plant_config.signal` do).
    n_state, n_input
        Dimensions of the state and of the held input.
    substeps
        RK4 steps per call, evenly splitting ``h``.
    """

    def __init__(self, rhs: SymbolicRHS, *, n_state: int, n_input: int, substeps: int) -> None:
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.substeps = int(substeps)
        x = ca.SX.sym("x", n_state)
        u = ca.SX.sym("u", n_input)
        t = ca.SX.sym("t")
        dt = ca.SX.sym("dt")

        # Trace the right-hand side once (the costly part of the build) and call it four
        # times: each call inlines the same expression graph.
        t_s, x_s = ca.SX.sym("t"), ca.SX.sym("x", n_state)
        rhs_function = ca.Function("plant_rhs", [t_s, x_s, u], [ca.vertcat(rhs(t_s, x_s, u))])

        def f(tk: Any, xk: Any) -> Any:
            return rhs_function(tk, xk, u)

        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        step = ca.Function(
            "plant_rk4_step", [x, u, t, dt], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)]
        )
        xm, um = ca.MX.sym("x", n_state), ca.MX.sym("u", n_input)
        t0, h = ca.MX.sym("t0"), ca.MX.sym("h")
        xk: Any = xm
        for i in range(self.substeps):
            xk = step(xk, um, t0 + i * h / self.substeps, h / self.substeps)
        self._function = ca.Function("plant_rk4_hold", [xm, um, t0, h], [xk]).expand()
        self._call = BufferedFunction(self._function)

    def __call__(self, t0: float, state: np.ndarray, command: np.ndarray, h: float) -> np.ndarray:
        """The state after holding ``command`` over ``[t0, t0 + h]``."""
        return self._call(state, command, t0, h)[0]


__all__ = ["DEFAULT_SUBSTEPS", "RK4Hold"]
