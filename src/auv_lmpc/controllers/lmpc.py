"""The dynamic Lyapunov-based MPC of seed eq. 9 (and, without eq. 9f, a plain NMPC).

At each sampling instant ``t_k`` with measured state ``x_k`` and previous thrust
``T_{k-1}``:

1. evaluate the backstepping law ``tau_h(x_k)`` and the Lyapunov data ``sigma``;
2. form the admissible auxiliary thrust ``T_h = clip(B^+ tau_h)`` to the thrust box
   intersected with the rate box around ``T_{k-1}``;
3. solve the OCP (:mod:`auv_lmpc.controllers.ocp`) with the contraction constraint
   ``c^T T_0 <= c^T T_h``, ``c = B^T sigma``: then ``T_0 = T_h``, ``T_i = T_h`` is always
   feasible (recursive feasibility by construction, ``docs/theory.md``);
4. check the answer (limits and contraction within tolerance) and apply ``T_0``, or
   apply ``T_h`` and record a fallback.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.backstepping import BacksteppingLaw, auxiliary_thrust
from auv_lmpc.controllers.base import ControlStep, StepStatus
from auv_lmpc.controllers.ocp import OCPWeights, TrackingOCP
from auv_lmpc.limits import InputLimits
from auv_lmpc.reference import Reference
from auv_lmpc.vehicle import VehicleParams

CONTRACTION_TOL = 1e-4
"""Tolerance (N) on the normalised contraction constraint ``c^T T_0 <= d`` when checking a
solver's answer."""
LIMIT_TOL = 1e-4
"""Absolute tolerance (N) on thrust and rate limits when checking a solver's answer; an
accepted answer is then projected exactly onto the limits."""

DEFAULT_IPOPT_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-8,
    "ipopt.max_iter": 200,
    "ipopt.mu_strategy": "adaptive",
    "print_time": False,
}


class DynamicLMPC:
    """Lyapunov-based MPC on the full 3-DOF model with thrust and thrust-rate limits.

    Parameters
    ----------
    params
        Nominal vehicle parameters (predictor model).
    reference
        The reference trajectory.
    law
        The auxiliary Lyapunov-based law ``h`` (backstepping).
    sampling_period
        ``delta`` (s).
    horizon
        ``N`` (steps).
    weights
        Cost weights ``Q``, ``R``, ``P``.
    limits
        Thrust limits: magnitude (N) and per-sample step (N).
    contraction
        Impose the contraction constraint (LMPC). ``False`` gives the plain NMPC baseline.
    solver_options
        Extra CasADi/IPOPT options, merged over :data:`DEFAULT_IPOPT_OPTIONS`.
    name
        Label used in results.

    Examples
    --------
    >>> from auv_lmpc.scenario import load_scenario
    >>> ctrl = load_scenario("case1").build_controller()
    >>> ctrl.name
    'lmpc'
    """

    def __init__(
        self,
        params: VehicleParams,
        reference: Reference,
        law: BacksteppingLaw,
        *,
        sampling_period: float,
        horizon: int,
        weights: OCPWeights,
        limits: InputLimits,
        contraction: bool = True,
        rk4_substeps: int = 1,
        solver_options: dict[str, Any] | None = None,
        name: str = "lmpc",
    ) -> None:
        self.name = name
        self.params = params
        self.reference = reference
        self.law = law
        self.sampling_period = float(sampling_period)
        self.limits = limits
        self.contraction = contraction
        self.ocp = TrackingOCP(
            params,
            horizon=horizon,
            sampling_period=sampling_period,
            weights=weights,
            limits=limits,
            contraction=contraction,
            rk4_substeps=rk4_substeps,
        )
        opts = {**DEFAULT_IPOPT_OPTIONS, **(solver_options or {})}
        opts["expand"] = True
        self.solver = ca.nlpsol("lmpc", "ipopt", self.ocp.nlp(), opts)
        self._w: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None
        self._lam_x: np.ndarray | None = None
        self._T_prev = np.zeros(params.n_thrusters)

    # ------------------------------------------------------------------ interface
    def reset(self, t0: float, state0: np.ndarray, command0: np.ndarray) -> None:
        """Forget the warm start; ``command0`` is the thrust applied before ``t0``."""
        self._w = None
        self._lam_g = self._lam_x = None
        self._T_prev = np.asarray(command0, dtype=float).copy()

    def step(self, t: float, state: np.ndarray) -> ControlStep:
        """Solve the LMPC at ``(t, state)`` and return the thrust to hold."""
        ocp, N = self.ocp, self.ocp.N
        state = np.asarray(state, dtype=float)
        ref = self.reference.evaluate(t + self.sampling_period * np.arange(N + 1))
        x_ref = ref.state
        # Bring the reference heading within pi of the vehicle's (the error is wrapped).
        x_ref[:, 2] += 2 * np.pi * np.round((state[2] - x_ref[0, 2]) / (2 * np.pi))

        aux = self.law.evaluate(state, ref, 0)
        T_h, _ = auxiliary_thrust(self.params, aux.tau, self._T_prev, self.limits)
        c_raw = self.params.B.T @ aux.sigma
        scale = float(np.linalg.norm(c_raw))
        c = c_raw / scale if scale > 1e-12 else np.zeros_like(c_raw)
        d = float(c @ T_h)
        p = ocp.parameters(state, self._T_prev, x_ref, c, d)

        w0 = self._initial_guess(state, ref, T_h)
        args: dict[str, Any] = {
            "x0": w0,
            "p": p,
            "lbx": ocp.lbx,
            "ubx": ocp.ubx,
            "lbg": ocp.lbg,
            "ubg": ocp.ubg,
        }
        if self._lam_g is not None:
            args["lam_g0"], args["lam_x0"] = self._lam_g, self._lam_x
        tic = time.perf_counter()
        sol = self.solver(**args)
        solve_time = time.perf_counter() - tic
        stats = self.solver.stats()
        message = str(stats.get("return_status", ""))
        iterations = int(stats.get("iter_count", 0))

        w_opt = np.asarray(sol["x"]).reshape(-1)
        _, U = ocp.unpack(w_opt)
        T0 = U[0]
        ok_solver = bool(stats.get("success", False)) and np.all(np.isfinite(w_opt))
        ok_limits = self.limits.admissible(T0, self._T_prev, tol=LIMIT_TOL)
        ok_contraction = (not self.contraction) or float(c @ T0) <= d + CONTRACTION_TOL
        if ok_solver and ok_limits and ok_contraction:
            T_apply = self.limits.project(T0, self._T_prev)
            status = StepStatus.OPTIMAL
            self._w = w_opt
            self._lam_g = np.asarray(sol["lam_g"]).reshape(-1)
            self._lam_x = np.asarray(sol["lam_x"]).reshape(-1)
        else:
            T_apply = T_h
            status = StepStatus.FALLBACK_SOLVER if not ok_solver else StepStatus.FALLBACK_INFEASIBLE
            self._w = self._lam_g = self._lam_x = None
        # Normalised margin (N): (c / |c|)^T (T_h - T) = (V_dot(h) - V_dot(T)) / |B^T sigma|.
        margin = float(c @ (T_h - T_apply))
        self._T_prev = T_apply.copy()
        return ControlStep(
            command=T_apply,
            status=status,
            solve_time_s=solve_time,
            iterations=iterations,
            contraction_margin=float(margin),
            solver_message=message,
            extras={"V": aux.V, "solver_time_s": float(stats.get("t_wall_total", solve_time))},
        )

    # ------------------------------------------------------------------ warm start
    def _initial_guess(self, state: np.ndarray, ref: Any, T_h: np.ndarray) -> np.ndarray:
        ocp = self.ocp
        if self._w is not None:
            X, U = ocp.unpack(self._w)
            U = np.vstack([U[1:], U[-1:]])
            X = np.vstack([X[1:], ocp.F(X[-1], U[-1]).full().reshape(1, -1)])
            X[0] = state
            return ocp.pack(X, U)
        return ocp.pack(*self.auxiliary_rollout(state, ref, T_h))

    def auxiliary_rollout(
        self, state: np.ndarray, ref: Any, T_h: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Roll the predictor out under the admissible auxiliary law over the horizon.

        The first move is ``T_h``; later moves re-evaluate ``h`` on the predicted state
        and clip to the limits around the previous move, so the sequence is feasible.
        """
        ocp = self.ocp
        X = np.empty((ocp.N + 1, 6))
        U = np.empty((ocp.N, self.params.n_thrusters))
        X[0] = state
        prev = T_h
        for i in range(ocp.N):
            if i == 0:
                U[0] = T_h
            else:
                aux = self.law.evaluate(X[i], ref, i)
                U[i], _ = auxiliary_thrust(self.params, aux.tau, prev, self.limits)
            prev = U[i]
            X[i + 1] = ocp.F(X[i], U[i]).full().reshape(-1)
        return X, U
