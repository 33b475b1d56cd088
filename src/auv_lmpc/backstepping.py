"""The auxiliary Lyapunov-based law ``h(x)``: nonlinear backstepping (Shen et al. 2018).

With ``e = eta - eta_d`` (heading component wrapped to ``(-pi, pi]``)::

    eta_r_dot = eta_d_dot - Lambda e
    nu_r      = R^T eta_r_dot
    s         = R nu - eta_r_dot
    nu_r_dot  = -r R^T Pi eta_r_dot + R^T (eta_d_ddot - Lambda (R nu - eta_d_dot))
    tau_h     = M nu_r_dot + C(nu) nu_r + D(nu) nu_r - R^T Kp e - R^T Kd s

Lyapunov function ``V = 1/2 e^T Kp e + 1/2 s^T R M R^T s``. Its derivative along the
dynamics is affine in the force (see ``docs/theory.md``)::

    V_dot(x, tau) = sigma^T tau + b(x),   sigma = R^T s,
    b(x) = -sigma^T (M nu_r_dot + C nu_r + D nu_r - R^T Kp e) - sigma^T D sigma - e^T Kp Lambda e

and ``V_dot(x, tau_h) = -e^T Kp Lambda e - s^T (Kd + R D R^T) s <= 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from auv_lmpc.limits import InputLimits
from auv_lmpc.reference import ReferenceSample
from auv_lmpc.vehicle import VehicleParams, coriolis, damping

_PI = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap an angle (rad) to ``(-pi, pi]``."""
    a = np.asarray(angle, dtype=float)
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


class BacksteppingGains(BaseModel):
    """Diagonal gains of the backstepping law (MPC4AMVs: all ones)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    Lambda: tuple[float, float, float] = Field(default=(1.0, 1.0, 1.0))
    Kp: tuple[float, float, float] = Field(default=(1.0, 1.0, 1.0))
    Kd: tuple[float, float, float] = Field(default=(1.0, 1.0, 1.0))

    @field_validator("Lambda", "Kp", "Kd")
    @classmethod
    def _positive(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        vals = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(vals)) or np.any(vals <= 0):
            raise ValueError("backstepping gains must be positive and finite")
        return value


@dataclass(frozen=True)
class BacksteppingOutput:
    """The auxiliary law and its Lyapunov data at one state.

    Attributes
    ----------
    tau : auxiliary force ``tau_h`` (N, N, N m)
    V : Lyapunov function value
    sigma : ``R^T s``, the coefficient of ``tau`` in ``V_dot``
    offset : ``b(x)``, the part of ``V_dot`` independent of ``tau``
    e : tracking error ``eta - eta_d`` (heading wrapped)
    s : sliding variable ``R nu - eta_r_dot``
    """

    tau: np.ndarray
    V: float
    sigma: np.ndarray
    offset: float
    e: np.ndarray
    s: np.ndarray

    def V_dot(self, tau: np.ndarray) -> float:
        """``V_dot(x, tau)`` for a generalised force ``tau``."""
        return float(self.sigma @ np.asarray(tau, dtype=float) + self.offset)


class BacksteppingLaw:
    """Backstepping tracking law ``h(x)`` with its Lyapunov function (FALCON.md §4).

    Parameters
    ----------
    params
        Vehicle parameters (the nominal model).
    gains
        Diagonal gains ``Lambda``, ``Kp``, ``Kd``.
    """

    def __init__(self, params: VehicleParams, gains: BacksteppingGains | None = None) -> None:
        self.params = params
        self.gains = gains or BacksteppingGains()
        self._Lambda = np.diag(self.gains.Lambda)
        self._Kp = np.diag(self.gains.Kp)
        self._Kd = np.diag(self.gains.Kd)

    def evaluate(self, state: np.ndarray, ref: ReferenceSample, i: int = 0) -> BacksteppingOutput:
        """Evaluate the law at ``state`` against the ``i``-th entry of ``ref``."""
        state = np.asarray(state, dtype=float)
        eta, nu = state[:3], state[3:]
        eta_d, eta_d_dot, eta_d_ddot = ref.eta_d[i], ref.eta_d_dot[i], ref.eta_d_ddot[i]
        c, s_ = np.cos(eta[2]), np.sin(eta[2])
        R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        e = eta - eta_d
        e[2] = float(wrap_angle(e[2]))
        L, Kp, Kd = self._Lambda, self._Kp, self._Kd
        eta_r_dot = eta_d_dot - L @ e
        nu_r = R.T @ eta_r_dot
        Rnu = R @ nu
        s = Rnu - eta_r_dot
        nu_r_dot = -nu[2] * R.T @ (_PI @ eta_r_dot) + R.T @ (eta_d_ddot - L @ (Rnu - eta_d_dot))
        M = self.params.M
        C = coriolis(self.params, nu)
        D = damping(self.params, nu)
        model_part = M @ nu_r_dot + C @ nu_r + D @ nu_r
        tau = model_part - R.T @ (Kp @ e) - R.T @ (Kd @ s)
        sigma = R.T @ s
        offset = float(
            -sigma @ (model_part - R.T @ (Kp @ e)) - sigma @ (D @ sigma) - e @ (Kp @ (L @ e))
        )
        V = float(0.5 * e @ (Kp @ e) + 0.5 * sigma @ (M @ sigma))
        return BacksteppingOutput(tau=tau, V=V, sigma=sigma, offset=offset, e=e, s=s)


def auxiliary_thrust(
    params: VehicleParams, tau_h: np.ndarray, previous: np.ndarray, limits: InputLimits
) -> tuple[np.ndarray, bool]:
    """Allocate ``tau_h`` with ``B^+`` and clip it to the thrust and rate boxes.

    Returns
    -------
    T_h
        The admissible auxiliary thrust (N).
    saturated
        Whether the clipping changed the allocated thrust.
    """
    T_raw = params.B_pinv @ np.asarray(tau_h, dtype=float)
    return limits.clip(T_raw, previous)
