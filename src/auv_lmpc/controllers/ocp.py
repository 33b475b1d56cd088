"""The tracking optimal-control problem of seed eq. 9, transcribed by multiple shooting.

Decision vector ``w = [X_0, T_0, X_1, T_1, ..., T_{N-1}, X_N]`` (stage-interleaved, so
structure-exploiting solvers can see the stages), parameters
``p = [x0, T_prev, x_ref(0..N), c, d]``:

* cost  ``sum_i ||X_i - x_ref,i||_Q^2 + ||T_i||_R^2 + ||X_N - x_ref,N||_P^2``  (9a)
* ``X_0 = x0`` (9c) and ``X_{i+1} = F_RK4(X_i, T_i)`` (9b)
* ``|T_i| <= T_max`` as variable bounds (9d)
* ``|T_i - T_{i-1}| <= dT_max`` with ``T_{-1} = T_prev`` (9e)
* ``c^T T_0 <= d`` — the contraction constraint (9f), linear in ``T_0`` because
  ``V_dot`` is affine in ``tau`` (``c = B^T R^T s`` normalised, ``d = c^T T_h``).

The problem is built once; per step only ``p`` and the initial guess change.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from auv_lmpc.integrators import rk4_step
from auv_lmpc.limits import InputLimits
from auv_lmpc.vehicle import VehicleParams, state_derivative

NX = 6


@dataclass(frozen=True)
class OCPWeights:
    """Diagonal weights of the cost (9a): state ``Q``, input ``R``, terminal ``P``."""

    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray


class TrackingOCP:
    """Multiple-shooting transcription of the (L)MPC tracking problem.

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
    rk4_substeps
        RK4 steps per shooting interval.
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
        rk4_substeps: int = 1,
    ) -> None:
        self.params = params
        self.N = N = int(horizon)
        self.delta = float(sampling_period)
        self.nu = nu = params.n_thrusters
        self.limits = limits
        self.contraction = contraction
        self.weights = weights

        x = ca.SX.sym("x", NX)
        T = ca.SX.sym("T", nu)
        B = ca.DM(params.B)
        xdot = state_derivative(params, x, B @ T)
        self.f_cont = ca.Function("f", [x, T], [xdot])
        x_next = rk4_step(lambda xx, uu: self.f_cont(xx, uu), x, T, self.delta, rk4_substeps)
        self.F = ca.Function("F_rk4", [x, T], [x_next]).expand()

        # ---- parameters
        p_x0 = ca.SX.sym("x0", NX)
        p_Tprev = ca.SX.sym("T_prev", nu)
        p_ref = ca.SX.sym("x_ref", NX, N + 1)
        p_c = ca.SX.sym("c", nu)
        p_d = ca.SX.sym("d", 1)
        p = ca.vertcat(p_x0, p_Tprev, ca.vec(p_ref), p_c, p_d)

        Xs = [ca.SX.sym(f"X{i}", NX) for i in range(N + 1)]
        Us = [ca.SX.sym(f"T{i}", nu) for i in range(N)]
        w: list[ca.SX] = []
        g: list[ca.SX] = []
        lbg: list[np.ndarray] = []
        ubg: list[np.ndarray] = []
        Q, R, P = (ca.DM(np.asarray(v, dtype=float)) for v in (weights.Q, weights.R, weights.P))
        J = ca.SX(0)
        self._x_index: list[np.ndarray] = []
        self._u_index: list[np.ndarray] = []
        offset = 0
        step = limits.step
        for i in range(N):
            w += [Xs[i], Us[i]]
            self._x_index.append(np.arange(offset, offset + NX))
            self._u_index.append(np.arange(offset + NX, offset + NX + nu))
            offset += NX + nu
            if i == 0:
                g.append(Xs[0] - p_x0)
                lbg.append(np.zeros(NX))
                ubg.append(np.zeros(NX))
            prev = p_Tprev if i == 0 else Us[i - 1]
            g.append(Us[i] - prev)
            lbg.append(-step)
            ubg.append(step)
            if i == 0 and contraction:
                g.append(ca.dot(p_c, Us[0]) - p_d)
                lbg.append(np.array([-np.inf]))
                ubg.append(np.array([0.0]))
            g.append(self.F(Xs[i], Us[i]) - Xs[i + 1])
            lbg.append(np.zeros(NX))
            ubg.append(np.zeros(NX))
            err = Xs[i] - p_ref[:, i]
            J += ca.sum1(Q * err**2) + ca.sum1(R * Us[i] ** 2)
        w.append(Xs[N])
        self._x_index.append(np.arange(offset, offset + NX))
        errN = Xs[N] - p_ref[:, N]
        J += ca.sum1(P * errN**2)

        self.w = ca.vertcat(*w)
        self.p = p
        self.J = J
        self.g = ca.vertcat(*g)
        self.lbg = np.concatenate(lbg)
        self.ubg = np.concatenate(ubg)
        self.n_w = int(self.w.numel())
        lbx = np.full(self.n_w, -np.inf)
        ubx = np.full(self.n_w, np.inf)
        for idx in self._u_index:
            lbx[idx] = -limits.magnitude
            ubx[idx] = limits.magnitude
        self.lbx, self.ubx = lbx, ubx

    # ------------------------------------------------------------------ packing
    def nlp(self) -> dict[str, ca.SX]:
        """The NLP as a dict for :func:`casadi.nlpsol`."""
        return {"x": self.w, "p": self.p, "f": self.J, "g": self.g}

    def parameters(
        self,
        x0: np.ndarray,
        T_prev: np.ndarray,
        x_ref: np.ndarray,
        c: np.ndarray,
        d: float,
    ) -> np.ndarray:
        """Stack the parameter vector; ``x_ref`` has shape ``(N + 1, 6)``."""
        return np.concatenate(
            [
                np.asarray(x0, float),
                np.asarray(T_prev, float),
                np.asarray(x_ref, float).reshape(-1),
                np.asarray(c, float),
                [float(d)],
            ]
        )

    def pack(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Decision vector from states ``(N + 1, 6)`` and thrusts ``(N, nu)``."""
        w = np.empty(self.n_w)
        for i, idx in enumerate(self._x_index):
            w[idx] = X[i]
        for i, idx in enumerate(self._u_index):
            w[idx] = U[i]
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States ``(N + 1, 6)`` and thrusts ``(N, nu)`` from a decision vector."""
        w = np.asarray(w, dtype=float).reshape(-1)
        X = np.stack([w[idx] for idx in self._x_index])
        U = np.stack([w[idx] for idx in self._u_index])
        return X, U

    def rollout(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Predicted states ``(N + 1, 6)`` under thrusts ``U`` (RK4 predictor)."""
        X = np.empty((U.shape[0] + 1, NX))
        X[0] = x0
        for i in range(U.shape[0]):
            X[i + 1] = np.asarray(self.F(X[i], U[i])).reshape(-1)
        return X
