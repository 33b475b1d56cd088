"""The seed's kinematic tracking-error model and bounded auxiliary law (eqs. 10, 13, 14).

The vehicle is a unicycle ``eta_dot = [v cos psi, v sin psi, w]`` commanded by its surge
speed ``v`` (m/s) and yaw rate ``w`` (rad/s); the reference is the virtual vehicle of
seed eq. 7 with speed ``v_d = u_d`` and yaw rate ``w_d = r_d``. The tracking error in the
vehicle frame (Kanayama et al. 1990; seed eqs. 10–14) is

    [x_e, y_e, th_e] = [[cos psi, sin psi, 0], [-sin psi, cos psi, 0], [0, 0, 1]] (eta_d - eta)

(``th_e`` wrapped to ``(-pi, pi]``), and with ``u_e = [v_d cos th_e - v, w_d - w]``

    x_e' =  w y_e + u_e1,     y_e' = -w x_e + v_d sin th_e,     th_e' = u_e2.      (10)

The bounded law (13) and Lyapunov function (14) are

    h(x_e) = [ -xi2 tanh(x_e),
               -lambda1 v_d y_e sinc(th_e) / (1 + x_e^2 + y_e^2) - xi1 tanh(th_e) ]
    V(x_e) = lambda1 / 2 log(1 + x_e^2 + y_e^2) + th_e^2 / 2

with ``sinc(th) = sin(th) / th`` (``= 1`` at ``0``). Along (10) the terms in ``w`` cancel
(``x_e w y_e - y_e w x_e = 0``), so ``V_dot`` is affine in ``u_e``::

    V_dot(x_e, u_e) = lambda1 (x_e u_e1 + y_e v_d sin th_e) / (1 + x_e^2 + y_e^2) + th_e u_e2

and under ``u_e = h(x_e)``::

    V_dot = -lambda1 xi2 x_e tanh(x_e) / (1 + x_e^2 + y_e^2) - xi1 th_e tanh(th_e) <= 0.

The law is globally bounded: ``|h1| <= xi2`` and ``|h2| <= lambda1 |v_d| / 2 + xi1``
(because ``|y| / (1 + y^2) <= 1/2`` and ``|sinc| <= 1``).

Examples
--------
>>> law = KinematicLaw(KinematicGains())
>>> out = law.evaluate(np.array([0.3, -0.2, 0.1]), v_d=0.5, w_d=0.1)
>>> out.V_dot_h <= 0.0
True
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from auv_lmpc.backstepping import wrap_angle

_SINC_SERIES_BELOW = 1e-4
"""Below this ``|th|`` (rad) the CasADi :func:`sinc` uses ``1 - th^2 / 6`` (error < 1e-17)."""


def sinc(theta: Any) -> Any:
    """``sin(theta) / theta`` with the removable singularity filled (``sinc(0) = 1``).

    Works on NumPy values (``np.sinc(theta / pi)``) and CasADi symbols (a branch that
    is smooth and exact to machine precision on both sides).

    Examples
    --------
    >>> float(sinc(0.0)), round(float(sinc(np.pi / 2)), 6)
    (1.0, 0.63662)
    """
    if isinstance(theta, (ca.SX, ca.MX, ca.DM)):
        th: Any = theta
        small: Any = ca.fabs(th) < _SINC_SERIES_BELOW
        safe: Any = ca.if_else(small, 1.0, th)
        series: Any = 1.0 - th**2 / 6.0
        return ca.if_else(small, series, ca.sin(safe) / safe)
    return np.sinc(np.asarray(theta, dtype=float) / np.pi)


MAX_KINEMATIC_GAIN = 1e4
"""Largest accepted gain of the bounded law (a plausibility bound: the defaults are 0.8–2;
far larger gains overflow the law's products)."""
KinematicGain = Annotated[float, Field(gt=0, le=MAX_KINEMATIC_GAIN, allow_inf_nan=False)]


class KinematicGains(BaseModel):
    """Positive gains of the bounded law (13).

    Defaults (chosen here; the seed gives none): near ``x_e = 0`` the law decouples into
    ``x_e' = -xi2 x_e`` and ``y_e'' + xi1 y_e' + lambda1 v_d^2 y_e = 0``; with
    ``lambda1 = 2`` and ``xi1 = 1.5`` rad/s that is well damped for the seed's speeds
    ``v_d`` in ``[0.17, 0.71]`` m/s, and ``xi2 = 0.8`` m/s keeps the candidate speed
    ``v_d cos th_e + xi2 tanh(x_e)`` below 1.51 m/s; the kinematic scenarios' limits
    (1.6 m/s, 3.6 rad/s) contain the candidate for every error (docs/theory.md (4.7)).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")
    lambda1: KinematicGain = Field(default=2.0, description="weight of the position term of V")
    xi1: KinematicGain = Field(default=1.5, description="heading gain, rad/s")
    xi2: KinematicGain = Field(default=0.8, description="along-track gain, m/s")


def tracking_error(eta: np.ndarray, eta_d: np.ndarray) -> np.ndarray:
    """Vehicle-frame error ``x_e = Rot(psi) (eta_d - eta)``, heading wrapped (rad).

    Examples
    --------
    >>> x_e = tracking_error(np.array([0.0, 0.0, np.pi / 2]), np.array([0.0, 1.0, np.pi / 2]))
    >>> [round(float(v), 12) for v in x_e]
    [1.0, 0.0, 0.0]
    """
    eta = np.asarray(eta, dtype=float)
    d = np.asarray(eta_d, dtype=float) - eta
    c, s = np.cos(eta[2]), np.sin(eta[2])
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], float(wrap_angle(d[2]))])


def error_dynamics(x_e: np.ndarray, command: np.ndarray, v_d: float, w_d: float) -> np.ndarray:
    """Right-hand side of (10) for the command ``[v, w]`` (NumPy)."""
    xe, ye, th = np.asarray(x_e, dtype=float)
    v, w = np.asarray(command, dtype=float)
    return np.array([w * ye + v_d * np.cos(th) - v, -w * xe + v_d * np.sin(th), w_d - w])


def lyapunov(x_e: np.ndarray, lambda1: float) -> float:
    """``V(x_e)`` of eq. 14."""
    xe, ye, th = np.asarray(x_e, dtype=float)
    return float(0.5 * lambda1 * np.log1p(xe**2 + ye**2) + 0.5 * th**2)


@dataclass(frozen=True)
class KinematicLawOutput:
    """The bounded law and the Lyapunov data at one error.

    Attributes
    ----------
    x_e : the error ``[x_e, y_e, th_e]`` (m, m, rad)
    h : ``u_e = h(x_e)`` (m/s, rad/s)
    command : the candidate command ``[v_h, w_h] = [v_d cos th_e - h1, w_d - h2]``
    V : ``V(x_e)``
    gradient : ``dV_dot/d[v, w] = [-lambda1 x_e / (1 + x_e^2 + y_e^2), -th_e]``
    offset : the part of ``V_dot`` independent of the command
    V_dot_h : ``V_dot(x_e, h(x_e))`` (``<= 0``)
    """

    x_e: np.ndarray
    h: np.ndarray
    command: np.ndarray
    V: float
    gradient: np.ndarray
    offset: float
    V_dot_h: float

    def V_dot(self, command: np.ndarray) -> float:
        """``V_dot`` along (10) under the command ``[v, w]``."""
        return float(self.gradient @ np.asarray(command, dtype=float) + self.offset)


class KinematicLaw:
    """The seed's bounded tracking law (13) with its Lyapunov function (14).

    Parameters
    ----------
    gains
        ``lambda1``, ``xi1``, ``xi2``.
    """

    def __init__(self, gains: KinematicGains | None = None) -> None:
        self.gains = gains or KinematicGains()

    def h(self, x_e: np.ndarray, v_d: float) -> np.ndarray:
        """``u_e = h(x_e)`` of eq. 13."""
        g = self.gains
        xe, ye, th = np.asarray(x_e, dtype=float)
        h2 = -g.lambda1 * v_d * ye * sinc(th) / (1.0 + xe**2 + ye**2) - g.xi1 * np.tanh(th)
        return np.array([-g.xi2 * np.tanh(xe), float(h2)])

    def bounds(self, v_d: float) -> np.ndarray:
        """Global bounds ``[xi2, lambda1 |v_d| / 2 + xi1]`` on ``|h|``."""
        g = self.gains
        return np.array([g.xi2, 0.5 * g.lambda1 * abs(v_d) + g.xi1])

    def command_bounds(self, v_d_max: float, w_d_max: float) -> np.ndarray:
        """Bounds on the candidate command ``|[v_h, w_h]|`` over a reference with
        ``|v_d| <= v_d_max`` and ``|w_d| <= w_d_max``: ``[v_d_max + xi2,
        w_d_max + lambda1 v_d_max / 2 + xi1]``. If the magnitude limits are at least these,
        the magnitude clip never binds (the seed's global feasibility, docs/theory.md §6).

        Examples
        --------
        >>> KinematicLaw().command_bounds(0.5, 0.2).round(3).tolist()
        [1.3, 2.2]
        """
        g = self.gains
        return np.array([v_d_max + g.xi2, w_d_max + 0.5 * g.lambda1 * v_d_max + g.xi1])

    def V_dot(self, x_e: np.ndarray, u_e: np.ndarray, v_d: float) -> float:
        """``V_dot(x_e, u_e)``, affine in ``u_e`` (the ``w`` terms cancel)."""
        lam = self.gains.lambda1
        xe, ye, th = np.asarray(x_e, dtype=float)
        u1, u2 = np.asarray(u_e, dtype=float)
        return float(lam * (xe * u1 + ye * v_d * np.sin(th)) / (1.0 + xe**2 + ye**2) + th * u2)

    def evaluate(self, x_e: np.ndarray, *, v_d: float, w_d: float) -> KinematicLawOutput:
        """Law, candidate command and Lyapunov data at ``x_e`` for reference ``(v_d, w_d)``."""
        x_e = np.asarray(x_e, dtype=float)
        xe, ye, th = x_e
        lam = self.gains.lambda1
        h = self.h(x_e, v_d)
        command = np.array([v_d * np.cos(th) - h[0], w_d - h[1]])
        den = 1.0 + xe**2 + ye**2
        # V_dot = lam (x_e (v_d cos th - v) + y_e v_d sin th) / den + th (w_d - w)
        gradient = np.array([-lam * xe / den, -th])
        offset = float(lam * (xe * v_d * np.cos(th) + ye * v_d * np.sin(th)) / den + th * w_d)
        return KinematicLawOutput(
            x_e=x_e,
            h=h,
            command=command,
            V=lyapunov(x_e, lam),
            gradient=gradient,
            offset=offset,
            V_dot_h=self.V_dot(x_e, h, v_d),
        )


__all__ = [
    "KinematicGains",
    "KinematicLaw",
    "KinematicLawOutput",
    "error_dynamics",
    "lyapunov",
    "sinc",
    "tracking_error",
]
