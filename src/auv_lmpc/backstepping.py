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

Offset-free: with an estimated current and force bias ``d`` the model's acceleration
changes by ``M^-1 w(x, d)`` (:func:`~auv_lmpc.vehicle.disturbance_force`), so the law
applies ``tau_h - w`` and ``V_dot(x, tau) = sigma^T (tau + w) + b(x)``: the same decrease
on the disturbance-aware model, and the same ``sigma``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from auv_lmpc._backend import components, matvec, ops_for
from auv_lmpc.casadi_buffer import BufferedFunction
from auv_lmpc.limits import InputLimits
from auv_lmpc.reference import ReferenceSample
from auv_lmpc.vehicle import VehicleParams, coriolis, damping, disturbance_force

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
    """Backstepping tracking law ``h(x)`` with its Lyapunov function (Shen et al. 2018).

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
        z = ca.SX.sym("z", 15)
        terms = backstepping_terms(params, self.gains, z[0:6], z[6:9], z[9:12], z[12:15])
        # Evaluating the expanded CasADi graph from one stacked vector is about twice as fast
        # as the same expressions on NumPy scalars (one call, one conversion each way).
        self._packed = ca.Function("backstepping_packed", [z], [ca.vertcat(*terms)]).expand()
        self._packed_call = BufferedFunction(self._packed)
        # The offset-free law (module docstring) in the same graph: tau_h - w(x, d) and the
        # offset + sigma^T w, w = disturbance_force(x, d); one CasADi function, so the
        # generated C (rti-c) computes the same bits.
        d = ca.SX.sym("d", 5)
        w = disturbance_force(params, z[0:6], d[0:2], d[2:5])
        tau, V, sigma, offset, e, s = terms
        self._packed_disturbed = ca.Function(
            "backstepping_packed_disturbed",
            [z, d],
            [ca.vertcat(tau - w, V, sigma, offset + ca.dot(sigma, w), e, s)],
        ).expand()
        self._packed_disturbed_call = BufferedFunction(self._packed_disturbed)

    def evaluate(
        self,
        state: np.ndarray,
        ref: ReferenceSample,
        i: int = 0,
        disturbance: np.ndarray | None = None,
    ) -> BacksteppingOutput:
        """Evaluate the law at ``state`` against the ``i``-th entry of ``ref``; with a
        ``disturbance`` ``[V_x, V_y, b_u, b_v, b_r]`` on the disturbance-aware model
        (``tau_h - w`` and ``V_dot`` offset ``+ sigma^T w``, module docstring)."""
        state = np.asarray(state, dtype=float)
        call = self._packed_call if disturbance is None else self._packed_disturbed_call
        z = call.inputs[0]
        z[0:6] = state
        z[6:9] = ref.eta_d[i]
        z[9:12] = ref.eta_d_dot[i]
        z[12:15] = ref.eta_d_ddot[i]
        if disturbance is not None:
            call.inputs[1][:] = disturbance
        out = call.evaluate()[0]
        tau, sigma, offset = out[0:3], out[4:7], float(out[7])
        return BacksteppingOutput(
            tau=tau,
            V=float(out[3]),
            sigma=sigma,
            offset=offset,
            e=out[8:11],
            s=out[11:14],
        )

    def function(self) -> ca.Function:
        """The law as a CasADi function of ``(x, eta_d, eta_d_dot, eta_d_ddot)`` with
        outputs ``(tau, V, sigma, offset, e, s)``, for use inside other CasADi graphs."""
        names = ("x", "eta_d", "eta_d_dot", "eta_d_ddot")
        syms = [ca.SX.sym(n, k) for n, k in zip(names, (6, 3, 3, 3), strict=True)]
        out = backstepping_terms(self.params, self.gains, *syms)
        return ca.Function(
            "backstepping", syms, list(out), list(names), ["tau", "V", "sigma", "offset", "e", "s"]
        )


def backstepping_terms(
    params: VehicleParams,
    gains: BacksteppingGains,
    x: Any,
    eta_d: Any,
    eta_d_dot: Any,
    eta_d_ddot: Any,
) -> tuple[Any, Any, Any, Any, Any, Any]:
    """The backstepping law and its Lyapunov data (Shen et al. 2018), written once for NumPy
    arrays and CasADi symbols.

    Returns ``(tau_h, V, sigma, offset, e, s)`` with ``V_dot(x, tau) = sigma^T tau + offset``
    (docs/theory.md §3). The heading error is wrapped to ``(-pi, pi]`` with ``atan2``.
    """
    R, nu, e, _, _ = _errors(gains, x, eta_d, eta_d_dot)
    return law_terms(params, gains, R, nu, e, eta_d_dot, eta_d_ddot)


def law_terms(
    params: VehicleParams,
    gains: BacksteppingGains,
    R: Any,
    nu: Any,
    e: Any,
    eta_d_dot: Any,
    eta_d_ddot: Any,
) -> tuple[Any, Any, Any, Any, Any, Any]:
    """:func:`backstepping_terms` from the rotation ``R = R(psi)``, the body velocity
    ``nu`` and the error ``e`` (heading already wrapped): the same equations, for callers
    that parametrise the state by the error coordinates (:mod:`auv_lmpc.roa_certificate`
    builds ``R`` from the reference heading and ``e_3`` without a wrap)."""
    o = ops_for(nu, eta_d_dot)
    r = components(nu, 3)[2]
    L, Kp, Kd = (o.const(np.diag(g)) for g in (gains.Lambda, gains.Kp, gains.Kd))
    eta_r_dot = eta_d_dot - L @ e
    s = R @ nu - eta_r_dot
    nu_r = R.T @ eta_r_dot
    Rnu = R @ nu
    nu_r_dot = -r * (R.T @ (o.const(_PI) @ eta_r_dot)) + R.T @ (eta_d_ddot - L @ (Rnu - eta_d_dot))
    M = o.const(params.M)
    D = damping(params, nu)
    model_part = M @ nu_r_dot + coriolis(params, nu) @ nu_r + D @ nu_r
    tau = model_part - R.T @ (Kp @ e) - R.T @ (Kd @ s)
    sigma = R.T @ s
    offset = (
        -o.dot(sigma, model_part - R.T @ (Kp @ e))
        - o.dot(sigma, D @ sigma)
        - o.dot(e, Kp @ (L @ e))
    )
    V = 0.5 * o.dot(e, Kp @ e) + 0.5 * o.dot(sigma, M @ sigma)
    return tau, V, sigma, offset, e, s


def _errors(gains: BacksteppingGains, x: Any, eta_d: Any, eta_d_dot: Any) -> tuple[Any, ...]:
    """``(R(psi), nu, e, eta_r_dot, s)`` of docs/theory.md §3.1 (heading error wrapped)."""
    o = ops_for(x, eta_d, eta_d_dot)
    X = components(x, 6)
    c, s_ = o.cos(X[2]), o.sin(X[2])
    R = o.matrix([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    nu = o.stack(X[3:6])
    d = components(o.stack(X[0:3]) - eta_d, 3)
    e = o.stack([d[0], d[1], o.atan2(o.sin(d[2]), o.cos(d[2]))])
    eta_r_dot = eta_d_dot - o.const(np.diag(gains.Lambda)) @ e
    return R, nu, e, eta_r_dot, R @ nu - eta_r_dot


def _state_errors(gains: BacksteppingGains, x: Any, x_ref: Any) -> tuple[Any, Any, Any]:
    """``(ops, e, sigma)`` at ``x`` from the reference *state* ``x_ref = [eta_d, nu_d]``
    (``eta_d_dot = R(psi_d) nu_d``): the two errors of ``V``."""
    o = ops_for(x, x_ref)
    ref = components(x_ref, 6)
    cd, sd = o.cos(ref[2]), o.sin(ref[2])
    eta_d = o.stack(ref[0:3])
    eta_d_dot = o.stack([cd * ref[3] - sd * ref[4], sd * ref[3] + cd * ref[4], ref[5]])
    R, _, e, _, s = _errors(gains, x, eta_d, eta_d_dot)
    return o, e, R.T @ s


def lyapunov_value(params: VehicleParams, gains: BacksteppingGains, x: Any, x_ref: Any) -> Any:
    """``V(t, x) = 1/2 e^T Kp e + 1/2 sigma^T M sigma`` from the reference *state*
    ``x_ref = [eta_d, nu_d]`` at ``t`` (``eta_d_dot = R(psi_d) nu_d``), for NumPy arrays
    and CasADi symbols alike; equal to the ``V`` of :func:`backstepping_terms`.

    Examples
    --------
    >>> from auv_lmpc.vehicle import load_vehicle
    >>> p = load_vehicle("falcon")
    >>> x_ref = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])  # moving at 1 m/s along x
    >>> round(lyapunov_value(p, BacksteppingGains(), np.zeros(6), x_ref), 2)  # 1/2 M_x 1^2
    141.8
    """
    o, e, sigma = _state_errors(gains, x, x_ref)
    Kp, M = o.const(np.diag(gains.Kp)), o.const(params.M)
    return 0.5 * o.dot(e, Kp @ e) + 0.5 * o.dot(sigma, M @ sigma)


def lyapunov_residual(params: VehicleParams, gains: BacksteppingGains, x: Any, x_ref: Any) -> Any:
    """The residual ``r = [Kp^(1/2) e; L^T sigma]`` (``M = L L^T``, Cholesky) whose half
    squared norm is :func:`lyapunov_value`: ``V = 1/2 r^T r``. Its Jacobian gives the
    Gauss–Newton curvature of ``V`` (positive semidefinite by construction) that the
    real-time iteration's QP adds for the sampled contraction row
    (:mod:`auv_lmpc.controllers.contraction`). NumPy arrays and CasADi symbols alike.

    Examples
    --------
    >>> from auv_lmpc.vehicle import load_vehicle
    >>> p, g = load_vehicle("falcon"), BacksteppingGains()
    >>> x, x_ref = np.array([0.1, -0.2, 0.3, 0.2, 0.0, 0.1]), np.array([0, 0, 0, 1.0, 0, 0])
    >>> r = lyapunov_residual(p, g, x, x_ref)
    >>> bool(np.isclose(0.5 * r @ r, lyapunov_value(p, g, x, x_ref)))
    True
    """
    o, e, sigma = _state_errors(gains, x, x_ref)
    M = np.asarray(params.M, dtype=float)
    L_T = o.const(np.linalg.cholesky(0.5 * (M + M.T)).T)
    r_e = o.const(np.diag(np.sqrt(gains.Kp))) @ e
    return o.stack([*components(r_e, 3), *components(L_T @ sigma, 3)])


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
    T_raw = matvec(params.B_pinv, tau_h)  # fixed order: the generated C gives the same bits
    return limits.clip(T_raw, previous)
