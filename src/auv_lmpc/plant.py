"""Simulated plants: the true vehicle, integrated independently of the predictor.

A plant integrates its model under a zero-order hold of the commanded input over each
sample, so the plant never shares the predictor's one-step RK4 discretisation. Two
integrators are offered for the dynamic vehicle: SciPy's adaptive DOP853 at tolerances
1e-10 (``"dop853"``, the reference and the default) and a fixed-step RK4 with
``substeps`` steps per sample traced once in CasADi (``"rk4"``,
:mod:`auv_lmpc.plant_rk4`; several times faster, within 1e-6 m of DOP853 over a run).
Disturbances and a thruster fault act on the plant only.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, Literal, Protocol

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from auv_lmpc._backend import components
from auv_lmpc.plant_rk4 import DEFAULT_SUBSTEPS, RK4Hold
from auv_lmpc.vehicle import VehicleParams, state_derivative, thrust_to_tau

PLANT_RTOL = 1e-10
PLANT_ATOL = 1e-10

VectorOfTime = Callable[[float], np.ndarray]
PlantIntegrator = Literal["dop853", "rk4"]
PLANT_INTEGRATORS: tuple[PlantIntegrator, ...] = ("dop853", "rk4")
RK4_CACHE_SIZE = 32
"""RK4 hold functions a process keeps, by plant configuration (least recently used
dropped first): the runs of a campaign that share a plant share its function."""
_RK4_HOLDS: OrderedDict[str, RK4Hold] = OrderedDict()

_HINT = (
    "check the [plant] signals (current, tau_ext: they must stay bounded over the run) "
    "and initial_state"
)


class PlantIntegrationError(RuntimeError):
    """The simulated vehicle cannot be integrated (its state or a disturbance diverges)."""


class Plant(Protocol):
    """A continuous-time system driven by a piecewise-constant input."""

    state_names: tuple[str, ...]
    input_names: tuple[str, ...]

    def derivative(self, t: float, state: np.ndarray, command: np.ndarray) -> np.ndarray:
        """``x_dot`` at time ``t`` under ``command``."""
        ...

    def generalised_force(self, command: np.ndarray) -> np.ndarray | None:
        """``tau`` produced by ``command`` (``None`` if the input is not a force)."""
        ...


@dataclass(frozen=True)
class Disturbances:
    """Plant-only disturbances.

    Attributes
    ----------
    current : earth-fixed current velocity ``[V_x, V_y]`` (m/s) as a function of time,
        or ``None``
    tau_ext : body-frame external force ``[F_u, F_v, F_r]`` (N, N, N m) as a function of
        time, or ``None``
    current_rate : ``dV_c/dt`` (m/s^2) for a time-varying current, or ``None`` (constant).
        With ``nu = nu_r + R^T V_c`` it adds ``R^T dV_c/dt`` to ``nu_dot``. Fossen (2011)
        §10.3 treats a constant current; for a slowly varying, spatially uniform one the
        relative-velocity model used here (the whole inertia ``M`` acting on ``nu_r``) also
        contains the Froude–Krylov force ``M_RB R^T dV_c/dt`` of the accelerating water on a
        neutrally buoyant body (about 1 N in ``case1-current``).
    """

    current: VectorOfTime | None = None
    tau_ext: VectorOfTime | None = None
    current_rate: VectorOfTime | None = None


@dataclass(frozen=True)
class ThrusterFault:
    """A weak or dead thruster: from ``start`` on, thruster ``thruster`` (1-based, as in
    ``T1 ... Tn``) delivers ``effectiveness`` times its command. The controller is not told.

    Examples
    --------
    >>> fault = ThrusterFault(thruster=3, effectiveness=0.3, start=10.0)
    >>> fault.delivered(np.array([100.0, 100.0, 100.0, 100.0]), 12.0).tolist()
    [100.0, 100.0, 30.0, 100.0]
    >>> fault.delivered(np.array([100.0, 100.0, 100.0, 100.0]), 9.0).tolist()
    [100.0, 100.0, 100.0, 100.0]
    """

    thruster: int
    effectiveness: float
    start: float = 0.0

    def active(self, t: float) -> bool:
        """Whether the fault acts at time ``t`` (s)."""
        return t >= self.start

    def delivered(self, command: np.ndarray, t: float) -> np.ndarray:
        """The thrusts the thrusters deliver at ``t`` for ``command`` (N)."""
        if not self.active(t):
            return command
        out = np.array(command, dtype=float)
        out[self.thruster - 1] *= self.effectiveness
        return out


class DynamicPlant:
    """The 3-DOF vehicle driven by thrusts ``T`` (N), with optional disturbances and a
    thruster fault, integrated by ``integrator`` (``"dop853"`` or ``"rk4"`` with
    ``substeps`` RK4 steps per sample; the RK4 function is built once, on first use).

    With a thruster lag (``[thrusters] time_constant = tau_T > 0`` in the vehicle file)
    the thrust acting on the vehicle follows the commanded one through
    ``T_dot = (T_cmd - T) / tau_T``; under the zero-order hold this has the exact
    solution ``T(t) = T_cmd + (T(t_k) - T_cmd) exp(-(t - t_k) / tau_T)``, which the plant
    evaluates inside the integrator (the actual thrust is zero at ``t = 0``). A fault
    scales what the faulty thruster delivers (after the lag). The recorded ``tau`` is the
    commanded ``B T_cmd``; the controllers model neither the lag nor the fault.
    """

    state_names: tuple[str, ...] = ("x", "y", "psi", "u", "v", "r")

    def __init__(
        self,
        params: VehicleParams,
        disturbances: Disturbances | None = None,
        *,
        fault: ThrusterFault | None = None,
        integrator: PlantIntegrator = "dop853",
        substeps: int = DEFAULT_SUBSTEPS,
        rk4_key: str | None = None,
    ) -> None:
        if integrator not in PLANT_INTEGRATORS:
            raise ValueError(
                f"plant.integrator: {integrator!r} is not one of {', '.join(PLANT_INTEGRATORS)}"
            )
        if fault is not None and not 1 <= fault.thruster <= params.n_thrusters:
            raise ValueError(
                f"plant.fault.thruster: {fault.thruster} is not a thruster of vehicle "
                f"{params.name!r} (1 to {params.n_thrusters})"
            )
        self.params = params
        self.disturbances = disturbances or Disturbances()
        self.fault = fault
        self.integrator: PlantIntegrator = integrator
        self.substeps = int(substeps)
        self.input_names: tuple[str, ...] = tuple(f"T{i + 1}" for i in range(params.n_thrusters))
        self._rk4: RK4Hold | None = None
        self._rk4_key = None if rk4_key is None else f"{rk4_key}|{self.substeps}"
        self.time_constant = float(params.thrusters.time_constant)
        self._thrust = np.zeros(params.n_thrusters)  # actual thrust at the hold's start
        self._hold_start = 0.0
        self._last_command = np.zeros(params.n_thrusters)

    def start_hold(self, t0: float, command: np.ndarray, duration: float) -> None:
        """Begin a zero-order hold of ``command`` at ``t0`` (the thruster lag's state)."""
        if self.time_constant <= 0.0:
            return
        if t0 <= 0.0:
            self._thrust = np.zeros(self.params.n_thrusters)
        else:
            self._thrust = self._actual_thrust(t0, self._last_command)
        self._hold_start = float(t0)
        self._last_command = np.asarray(command, dtype=float).copy()

    def _actual_thrust(self, t: float, command: np.ndarray) -> np.ndarray:
        decay = np.exp(-(t - self._hold_start) / self.time_constant)
        return command + (self._thrust - command) * decay

    def _lagged(self, t: float, command: np.ndarray) -> np.ndarray:
        return command if self.time_constant <= 0.0 else self._actual_thrust(t, command)

    def generalised_force(self, command: np.ndarray) -> np.ndarray:
        """``tau = B T`` of the commanded thrusts."""
        return self.params.B @ np.asarray(command, dtype=float)

    def derivative(self, t: float, state: np.ndarray, command: np.ndarray) -> np.ndarray:
        """Seed eq. 4 with the plant's disturbances, thruster lag and fault."""
        thrust = self._lagged(t, command)
        delivered = thrust if self.fault is None else self.fault.delivered(thrust, t)
        return self._derivative(t, state, delivered)

    def _derivative(self, t: float, state: np.ndarray, thrust: np.ndarray) -> np.ndarray:
        d = self.disturbances
        xdot = np.asarray(
            state_derivative(
                self.params,
                state,
                self.params.B @ thrust,
                current=None if d.current is None else d.current(t),
                tau_ext=None if d.tau_ext is None else d.tau_ext(t),
            ),
            dtype=float,
        ).reshape(-1)
        if d.current is not None and d.current_rate is not None:
            # nu_c_dot = R^T V_c_dot + (d R^T/dt) V_c; state_derivative has the second term.
            ax, ay = d.current_rate(t)
            c, s = np.cos(state[2]), np.sin(state[2])
            xdot[3] += c * ax + s * ay
            xdot[4] += -s * ax + c * ay
        return xdot

    def symbolic_derivative(self, t: Any, state: Any, thrust: Any) -> Any:
        """The right-hand side of :meth:`derivative` on CasADi symbols, for the delivered
        ``thrust`` (the fault is applied by :meth:`advance`, piecewise in time)."""
        d = self.disturbances
        try:
            current = None if d.current is None else d.current(t)
            tau_ext = None if d.tau_ext is None else d.tau_ext(t)
            rate = None if d.current is None or d.current_rate is None else d.current_rate(t)
        except (TypeError, ValueError) as exc:
            raise PlantIntegrationError(
                "plant.integrator = 'rk4' traces the disturbance signals symbolically; build"
                f" them with auv_lmpc.plant_config.signal ({exc})"
            ) from None
        xdot = state_derivative(
            self.params, state, thrust_to_tau(self.params, thrust), current, tau_ext
        )
        if rate is not None:
            ax, ay = components(rate, 2)
            c, s = ca.cos(state[2]), ca.sin(state[2])
            xdot = xdot + ca.vertcat(0.0, 0.0, 0.0, c * ax + s * ay, -s * ax + c * ay, 0.0)
        return xdot

    def advance(
        self, t0: float, state: np.ndarray, command: np.ndarray, duration: float
    ) -> np.ndarray:
        """Integrate from ``(t0, state)`` over ``duration`` holding ``command``; the sample
        is split where the fault starts, so that within each piece the fault is constant.

        Raises
        ------
        PlantIntegrationError
            If the state is not finite or cannot be integrated.
        """
        x = np.asarray(state, dtype=float)
        if not np.all(np.isfinite(x)):
            raise PlantIntegrationError(
                f"the simulated vehicle's state is not finite at t = {t0:g} s"
            )
        command = np.asarray(command, dtype=float)
        self.start_hold(t0, command, duration)
        t1 = t0 + duration
        fault = self.fault if self.fault is not None and self.fault.effectiveness != 1.0 else None
        cuts = [t0, fault.start, t1] if fault is not None and t0 < fault.start < t1 else [t0, t1]
        n = self.params.n_thrusters
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            factor = np.ones(n)
            if fault is not None and fault.active(a):
                factor[fault.thruster - 1] = fault.effectiveness
            if self.integrator == "rk4":
                x = self._advance_rk4(a, x, command, factor, b - a)
            elif fault is None:
                x = dop853_hold(partial(self.derivative, command=command), a, x, b - a)
            else:
                rhs = partial(self._faulty_derivative, command, factor)
                x = dop853_hold(rhs, a, x, b - a)
        return x

    def _faulty_derivative(
        self, command: np.ndarray, factor: np.ndarray, t: float, state: np.ndarray
    ) -> np.ndarray:
        return self._derivative(t, state, self._lagged(t, command) * factor)

    def _hold_rhs(self, t: Any, state: Any, u: Any) -> Any:
        """Symbolic right-hand side of one hold: ``u = [T_cmd, T(t_k), factor, t_k]``."""
        n = self.params.n_thrusters
        command, start, factor, t_k = u[:n], u[n : 2 * n], u[2 * n : 3 * n], u[3 * n]
        thrust = command
        if self.time_constant > 0.0:
            thrust = command + (start - command) * ca.exp(-(t - t_k) / self.time_constant)
        return self.symbolic_derivative(t, state, thrust * factor)

    def _rk4_hold(self) -> RK4Hold:
        """The RK4 hold function: built here, or shared with an earlier plant of the same
        ``rk4_key`` in this process."""
        key = self._rk4_key
        if key is not None and key in _RK4_HOLDS:
            _RK4_HOLDS.move_to_end(key)
            return _RK4_HOLDS[key]
        hold = RK4Hold(
            self._hold_rhs,
            n_state=len(self.state_names),
            n_input=3 * self.params.n_thrusters + 1,
            substeps=self.substeps,
        )
        if key is not None:
            _RK4_HOLDS[key] = hold
            while len(_RK4_HOLDS) > RK4_CACHE_SIZE:
                _RK4_HOLDS.popitem(last=False)
        return hold

    def _advance_rk4(
        self, t0: float, state: np.ndarray, command: np.ndarray, factor: np.ndarray, h: float
    ) -> np.ndarray:
        if self._rk4 is None:
            self._rk4 = self._rk4_hold()
        u = np.concatenate([command, self._thrust, factor, [self._hold_start]])
        x = self._rk4(t0, state, u, h)
        if not np.all(np.isfinite(x)):
            raise PlantIntegrationError(
                f"the simulated vehicle could not be integrated over [{t0:g}, {t0 + h:g}] s"
                " (the state became non-finite); " + _HINT
            )
        return x


def integrate_hold(
    plant: Plant, t0: float, state: np.ndarray, command: np.ndarray, duration: float
) -> np.ndarray:
    """Integrate ``plant`` from ``(t0, state)`` over ``duration`` holding ``command``
    (with the plant's own integrator if it has one, DOP853 otherwise).

    Raises
    ------
    PlantIntegrationError
        If the state derivative is not finite or the integrator fails (a disturbance
        signal or the state diverges); the message names the scenario fields to check.
    """
    advance = getattr(plant, "advance", None)
    if callable(advance):
        return np.asarray(advance(t0, state, command, duration), dtype=float)
    start_hold = getattr(plant, "start_hold", None)
    if callable(start_hold):
        start_hold(t0, command, duration)
    return dop853_hold(lambda t, x: plant.derivative(t, x, command), t0, state, duration)


def dop853_hold(
    rhs: Callable[[float, np.ndarray], np.ndarray], t0: float, state: np.ndarray, duration: float
) -> np.ndarray:
    """``x(t0 + duration)`` of ``x' = rhs(t, x)`` by DOP853 at the plant tolerances.

    Raises
    ------
    PlantIntegrationError
        If the state derivative is not finite or the integrator fails.
    """

    def checked(t: float, x: np.ndarray) -> np.ndarray:
        xdot = rhs(t, x)
        if not np.all(np.isfinite(xdot)):
            raise PlantIntegrationError(
                f"the simulated vehicle's state derivative is not finite at t = {t:.6g} s; " + _HINT
            )
        return xdot

    if not np.all(np.isfinite(state)):
        raise PlantIntegrationError(f"the simulated vehicle's state is not finite at t = {t0:g} s")
    with np.errstate(over="ignore", invalid="ignore"):
        sol = solve_ivp(
            checked,
            (t0, t0 + duration),
            np.asarray(state, dtype=float),
            method="DOP853",
            rtol=PLANT_RTOL,
            atol=PLANT_ATOL,
        )
    if not sol.success or not np.all(np.isfinite(sol.y[:, -1])):
        raise PlantIntegrationError(
            f"the simulated vehicle could not be integrated over [{t0:g}, {t0 + duration:g}] s"
            f" ({sol.message}); " + _HINT
        )
    return sol.y[:, -1]
