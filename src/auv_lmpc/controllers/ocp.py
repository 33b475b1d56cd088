"""The tracking optimal-control problem of seed eq. 9, transcribed by multiple shooting.

Decision vector ``w = [X_0, T_0, X_1, T_1, ..., T_{N-1}, X_N]`` (stage-interleaved, so
structure-exploiting solvers can see the stages), parameters
``p = [x0, T_prev, x_ref(0..N), c, d]`` (then ``T_c``, with the candidate tube):

* cost  ``sum_i ||X_i - x_ref,i||_Q^2 + ||T_i - T_w||_R^2 + ||X_N - x_ref,N||_P^2``  (9a),
  ``T_w = 0`` unless offset-free
* ``X_0 = x0`` (9c) and ``X_{i+1} = F_RK4(X_i, T_i)`` (9b)
* ``|T_i| <= T_max`` as variable bounds (9d)
* ``|T_i - T_{i-1}| <= dT_max`` with ``T_{-1} = T_prev`` (9e)
* ``c^T T_0 <= d`` — the contraction constraint (9f), linear in ``T_0`` because
  ``V_dot`` is affine in ``tau`` (``c = B^T R^T s`` normalised, ``d = c^T T_h``); or, in
  its sampled-data form, ``V(t_1, X_1) <= d`` with ``d = V(t_1, F(x0, T_h))``
  (:mod:`auv_lmpc.controllers.contraction`);
* with ``candidate_tube = c_T``: ``|T_0 - T_c|_inf <= c_T``, ``T_c = T_h`` the candidate
  (``docs/theory.md`` §7.5; feasible by construction, ``T_0 = T_h``).

Offset-free (``disturbance=True``): the predictor is the same model function with the
estimated disturbance ``theta = [V_x, V_y, b_u, b_v, b_r]`` as its ``current`` and
``tau_ext``; ``theta`` is the last entry of ``p``. The input cost is then taken from the thrust
``T_w = B^+ (-w(x0, theta))`` that cancels the disturbance's force at ``x0``
(:func:`~auv_lmpc.vehicle.disturbance_force`): the offset-free input target of Pannocchia
& Rawlings (2003), so that holding the vehicle against a current costs nothing more than
on the nominal model (with ``||T_i||_R^2`` the optimum trades a tracking offset for the
thrust the current needs).

The problem is built once; per step only ``p`` and the initial guess change.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.controllers.transcription import MultipleShootingOCP, NextStateRow
from auv_lmpc.integrators import rk4_step
from auv_lmpc.limits import InputLimits
from auv_lmpc.vehicle import VehicleParams, disturbance_force, state_derivative

NX = 6
N_DISTURBANCE = 5
"""Size of the estimated disturbance ``[V_x, V_y, b_u, b_v, b_r]`` of the offset-free OCP."""


@dataclass(frozen=True)
class OCPWeights:
    """Diagonal weights of the cost (9a): state ``Q``, input ``R``, terminal ``P``."""

    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray


class TrackingOCP(MultipleShootingOCP):
    """Multiple-shooting transcription of the (L)MPC tracking problem.

    The layout of ``w``, ``p`` and ``g`` is that of
    :class:`~auv_lmpc.controllers.transcription.MultipleShootingOCP` with ``U_i = T_i``,
    ``ref = x_ref`` and no extra parameters; ``pack``, ``unpack``, ``rollout`` and
    ``shift_function`` come from there.

    Parameters
    ----------
    params
        Nominal vehicle parameters used by the predictor.
    horizon
        Number of shooting intervals ``N``.
    sampling_period
        ``delta`` (s); also the shooting interval.
    weights
        Cost weights.
    limits
        Thrust magnitude and per-step limits.
    contraction
        Include the contraction constraint (LMPC) or not (plain NMPC).
    contraction_row
        ``V(t_1, X_1)`` as a function of ``(X_1, x_ref_1)`` for the sampled-data row
        ``V(t_1, X_1) <= d`` (exact mode); ``None``: the linear row ``c^T T_0 <= d``.
    rk4_substeps
        RK4 steps per shooting interval.
    disturbance
        Predict with an estimated disturbance ``theta`` (offset-free MPC): ``F(x, T, theta)``
        integrates :func:`~auv_lmpc.vehicle.state_derivative` with ``current = theta[0:2]``
        and ``tau_ext = theta[2:5]``.
    candidate_tube
        ``c_T`` (N): the first move within ``c_T`` of the parameter ``T_c`` per thruster;
        ``None``: no such row.
    """

    def __init__(
        self,
        params: VehicleParams,
        *,
        horizon: int,
        sampling_period: float,
        weights: OCPWeights,
        limits: InputLimits,
        contraction: bool = True,
        contraction_row: NextStateRow | None = None,
        rk4_substeps: int = 1,
        disturbance: bool = False,
        candidate_tube: float | None = None,
    ) -> None:
        self.params = params
        self.disturbance = disturbance
        self.delta = float(sampling_period)
        self.weights = weights
        nu = params.n_thrusters

        x = ca.SX.sym("x", NX)
        T = ca.SX.sym("T", nu)
        B = ca.DM(params.B)
        theta = [ca.SX.sym("theta", N_DISTURBANCE)] if disturbance else []
        dist = {"current": theta[0][0:2], "tau_ext": theta[0][2:5]} if disturbance else {}
        xdot = state_derivative(params, x, B @ T, **dist)
        self.f_cont = ca.Function("f", [x, T, *theta], [xdot])
        x_next = rk4_step(
            lambda xx, uu: self.f_cont(xx, uu, *theta), x, T, self.delta, rk4_substeps
        )
        F = ca.Function("F_rk4", [x, T, *theta], [x_next]).expand()

        Q, R, P = (ca.DM(np.asarray(v, dtype=float)) for v in (weights.Q, weights.R, weights.P))
        # Offset-free: the thrust that cancels the disturbance's force at x0 is not charged.
        self.input_target: ca.Function | None = None
        if disturbance:
            w = disturbance_force(params, x, theta[0][0:2], theta[0][2:5])
            T_w = ca.DM(params.B_pinv) @ (-w)
            self.input_target = ca.Function("T_w", [x, theta[0]], [T_w]).expand()

        def stage_cost(i: int, X: Any, U: Any, x_ref: Any, extra: dict[str, Any]) -> Any:
            err = X - x_ref
            if self.input_target is not None:
                U = U - self.input_target(extra["x0"], extra["theta"])
            return ca.sum1(Q * err**2) + ca.sum1(R * U**2)

        def terminal_cost(X: Any, x_ref: Any) -> Any:
            return ca.sum1(P * (X - x_ref) ** 2)

        super().__init__(
            F,
            nx=NX,
            nu=nu,
            horizon=horizon,
            limits=limits,
            stage_cost=stage_cost,
            terminal_cost=terminal_cost,
            contraction=contraction,
            model_parameters=N_DISTURBANCE if disturbance else 0,
            contraction_row=contraction_row,
            first_move_tube=candidate_tube,
            state_name="x",
            input_name="T",
            reference_name="x_ref",
        )

    def parameters(
        self,
        x0: np.ndarray,
        T_prev: np.ndarray,
        x_ref: np.ndarray,
        c: np.ndarray,
        d: float,
        disturbance: np.ndarray | None = None,
        centre: np.ndarray | None = None,
    ) -> np.ndarray:
        """Stack the parameter vector; ``x_ref`` has shape ``(N + 1, 6)``; ``disturbance``
        (offset-free OCP only) is ``[V_x, V_y, b_u, b_v, b_r]``; ``centre`` (with
        ``candidate_tube`` only) the tube's centre ``T_c``."""
        return self.stack_parameters(x0, T_prev, x_ref, c, d, theta=disturbance, centre=centre)
