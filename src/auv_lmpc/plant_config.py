"""The ``[plant]`` scenario section: disturbances and model mismatch of the simulated plant.

Everything here acts on the plant only; the controller keeps the nominal vehicle model.
A scenario may set

* ``hydrodynamic_factor``: the plant's added mass and damping are this multiple of the
  nominal ones (:meth:`~auv_lmpc.vehicle.VehicleParams.scaled`; 1.3 = all +30 %, as in
  the MPC4AMVs robustness runs);
* ``current``: the earth-fixed ocean current ``[V_x, V_y]`` (m/s), each component a
  number or an expression of ``t`` (s); it enters through the relative velocity
  ``nu_r = nu - R^T V_c`` (Fossen 2011 §10.3);
* ``tau_ext``: an external body-frame force ``[F_u, F_v, F_r]`` (N, N, N m), numbers or
  expressions of ``t``;
* ``[plant.noise]``: Gaussian measurement noise, one standard deviation per state
  component (m, m, rad, m/s, m/s, rad/s) and a seed;
* ``[plant.fault]``: a thruster fault, ``thruster = 3, effectiveness = 0.3, start = 10.0``
  (from ``start`` s on, thruster ``T3`` delivers 30 % of its command; the controller
  is not told);
* ``integrator``: ``"dop853"`` (adaptive, tolerances 1e-10: the reference, default) or
  ``"rk4"`` (fixed step, ``rk4_substeps`` per sample, traced once in CasADi: several
  times faster and within 1e-6 m of DOP853 over a run; campaigns use it).

Examples
--------
>>> cfg = PlantConfig(current=(0.2, "0.1*sin(0.05*t)"), hydrodynamic_factor=1.3)
>>> from auv_lmpc.vehicle import load_vehicle
>>> plant = cfg.build(load_vehicle("falcon"))
>>> [round(float(v), 3) for v in plant.disturbances.current(0.0)]
[0.2, 0.0]
>>> plant.params.M_diag[0] > load_vehicle("falcon").M_diag[0]
True
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Annotated

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from auv_lmpc.expressions import parse_expression
from auv_lmpc.interval import first_singularity
from auv_lmpc.plant import Disturbances, DynamicPlant, PlantIntegrator, ThrusterFault
from auv_lmpc.plant_rk4 import DEFAULT_SUBSTEPS
from auv_lmpc.simulation import MeasurementNoise
from auv_lmpc.vehicle import VehicleParams

_STRICT = ConfigDict(frozen=True, extra="forbid")
Component = Annotated[float, Field(allow_inf_nan=False)] | str
"""A signal component: a finite number or an expression of ``t`` (s)."""


MAX_CURRENT_SPEED = 10.0
"""Largest accepted current speed |V_c| (m/s); the fastest ocean currents are ~3 m/s."""
MAX_NOISE_STD = (100.0, 100.0, np.pi, 10.0, 10.0, 10.0)
"""Largest accepted noise standard deviations (m, m, rad, m/s, m/s, rad/s)."""
MAX_EXTERNAL_FORCE = 1e5
"""Largest accepted |tau_ext| component (N or N m), far beyond any thruster's reach."""


class PlantSignalError(ValueError):
    """A disturbance signal is not defined (finite) over the run."""


def _check_components(value: tuple[float | str, ...]) -> tuple[float | str, ...]:
    for item in value:
        if isinstance(item, str):
            parse_expression(item, ca.SX.sym("t"))
    return value


class NoiseConfig(BaseModel):
    """Gaussian measurement noise on ``[x, y, psi, u, v, r]``."""

    model_config = _STRICT
    std: tuple[
        Annotated[float, Field(ge=0, le=MAX_NOISE_STD[0], allow_inf_nan=False)],
        Annotated[float, Field(ge=0, le=MAX_NOISE_STD[1], allow_inf_nan=False)],
        Annotated[float, Field(ge=0, le=MAX_NOISE_STD[2], allow_inf_nan=False)],
        Annotated[float, Field(ge=0, le=MAX_NOISE_STD[3], allow_inf_nan=False)],
        Annotated[float, Field(ge=0, le=MAX_NOISE_STD[4], allow_inf_nan=False)],
        Annotated[float, Field(ge=0, le=MAX_NOISE_STD[5], allow_inf_nan=False)],
    ] = Field(description="standard deviations (m, m, rad, m/s, m/s, rad/s)")
    seed: int = Field(default=0, ge=0)

    def build(self) -> MeasurementNoise:
        """The simulator's noise model."""
        return MeasurementNoise(np.asarray(self.std, dtype=float), self.seed)


class FaultConfig(BaseModel):
    """A thruster fault of the plant (the controller keeps the healthy model)."""

    model_config = _STRICT
    thruster: int = Field(ge=1, description="1-based thruster index (T1 ... Tn)")
    effectiveness: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = Field(
        description="fraction of its command the thruster delivers (0 = dead, 1 = healthy)"
    )
    start: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(
        default=0.0, description="time (s) from which the fault acts"
    )

    def build(self) -> ThrusterFault:
        """The plant's fault model."""
        return ThrusterFault(self.thruster, self.effectiveness, self.start)


class PlantConfig(BaseModel):
    """Disturbances and mismatch of the simulated plant (the controller stays nominal)."""

    model_config = _STRICT
    hydrodynamic_factor: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = Field(
        default=1.0, description="plant added mass and damping = factor x nominal"
    )
    current: tuple[Component, Component] | None = Field(
        default=None, description="earth-fixed current [V_x, V_y] (m/s), numbers or f(t)"
    )
    tau_ext: tuple[Component, Component, Component] | None = Field(
        default=None, description="body-frame external force [F_u, F_v, F_r] (N, N, N m)"
    )
    noise: NoiseConfig | None = None
    fault: FaultConfig | None = None
    integrator: PlantIntegrator = Field(
        default="dop853", description="dop853 (adaptive reference) or rk4 (fast, fixed step)"
    )
    rk4_substeps: int = Field(
        default=DEFAULT_SUBSTEPS, ge=1, le=1000, description="RK4 steps per sample (rk4 only)"
    )

    @field_validator("current", "tau_ext")
    @classmethod
    def _parse(cls, value: tuple[float | str, ...] | None) -> tuple[float | str, ...] | None:
        return None if value is None else _check_components(value)

    def check_signals(self, duration: float) -> None:
        """Raise :class:`PlantSignalError` if a signal is not finite on ``[0, duration]``
        or leaves its plausible range (``|V_c| <= MAX_CURRENT_SPEED``, every ``tau_ext``
        component ``<= MAX_EXTERNAL_FORCE``)."""
        grid = np.linspace(0.0, duration, 401)
        bounds = {
            "current": (MAX_CURRENT_SPEED, "|V_c|", "m/s"),
            "tau_ext": (MAX_EXTERNAL_FORCE, "a component", "N or N m"),
        }
        for name in ("current", "tau_ext"):
            comps = getattr(self, name)
            if comps is None:
                continue
            _check_between_samples(name, comps, duration)
            value, rate = signal(comps)
            bound, what, unit = bounds[name]
            for tk in grid:
                val = value(tk)
                if not (np.all(np.isfinite(val)) and np.all(np.isfinite(rate(tk)))):
                    raise PlantSignalError(
                        f"plant.{name}: not finite at t = {tk:g} s; use expressions "
                        "defined over the whole run"
                    )
                size = float(np.hypot(*val)) if name == "current" else float(np.abs(val).max())
                if size > bound:
                    raise PlantSignalError(
                        f"plant.{name}: {what} reaches {size:.3g} {unit} at t = {tk:g} s, above"
                        f" the accepted {bound:g} {unit}; use a bounded signal"
                    )

    @property
    def is_nominal(self) -> bool:
        """Whether the plant equals the controller's model (no disturbance, no noise)."""
        return (
            self.hydrodynamic_factor == 1.0
            and self.current is None
            and self.tau_ext is None
            and self.noise is None
            and self.fault is None
        )

    def plant_params(self, params: VehicleParams) -> VehicleParams:
        """The plant's vehicle parameters (``params`` scaled by the mismatch factor)."""
        return (
            params if self.hydrodynamic_factor == 1.0 else params.scaled(self.hydrodynamic_factor)
        )

    def disturbances(self) -> Disturbances:
        """The plant's disturbance signals."""
        current = rate = tau_ext = None
        if self.current is not None:
            current, rate = signal(self.current)
        if self.tau_ext is not None:
            tau_ext, _ = signal(self.tau_ext)
        return Disturbances(current=current, tau_ext=tau_ext, current_rate=rate)

    def build(self, params: VehicleParams) -> DynamicPlant:
        """The simulated plant for the nominal vehicle ``params``."""
        if self.fault is not None and self.fault.thruster > params.n_thrusters:
            raise PlantSignalError(
                f"plant.fault.thruster: {self.fault.thruster} is not a thruster of vehicle "
                f"{params.name!r} (1 to {params.n_thrusters})"
            )
        plant_params = self.plant_params(params)
        # What the RK4 hold traces: the plant's vehicle and its disturbance signals (the
        # fault and the lag's state are inputs of the traced function).
        key = json.dumps(
            {
                "vehicle": plant_params.model_dump(mode="json"),
                "current": self.current,
                "tau_ext": self.tau_ext,
            },
            sort_keys=True,
        )
        return DynamicPlant(
            plant_params,
            self.disturbances(),
            fault=None if self.fault is None else self.fault.build(),
            integrator=self.integrator,
            substeps=self.rk4_substeps,
            rk4_key=key,
        )

    def build_noise(self) -> MeasurementNoise | None:
        """The measurement noise, or ``None``."""
        return None if self.noise is None else self.noise.build()


def _check_between_samples(name: str, components: tuple[float | str, ...], duration: float) -> None:
    """Interval evaluation of each expression and its rate over the whole run: a pole
    between the check points (``1e-4/(t - 0.5678)``) is refused with its time."""
    t = ca.SX.sym("t")
    for i, comp in enumerate(components):
        if not isinstance(comp, str):
            continue
        expr = parse_expression(comp, t)
        found = first_singularity(
            ca.Function("s", [t], [expr, ca.jacobian(expr, t)]), 0.0, duration
        )
        if found is not None:
            raise PlantSignalError(
                f"plant.{name}.{i}: {comp!r} is not finite (or not differentiable) near"
                f" t = {found[0]:.6g} s; use expressions defined over the whole run"
            )


def signal(
    components: tuple[float | str, ...],
) -> tuple[Callable[[float], np.ndarray], Callable[[float], np.ndarray]]:
    """A vector signal of time and its exact time derivative from numbers/expressions.

    Both accept a number (returning a NumPy vector) or a CasADi symbol (returning an
    expression, so the RK4 plant can trace them).

    Examples
    --------
    >>> f, df = signal((1.0, "2*t"))
    >>> f(3.0).tolist(), df(3.0).tolist()
    ([1.0, 6.0], [0.0, 2.0])
    """
    t = ca.SX.sym("t")
    exprs = [
        ca.SX(float(c)) if not isinstance(c, str) else parse_expression(c, t) for c in components
    ]
    vec = ca.vertcat(*exprs)
    fun = ca.Function("signal", [t], [vec, ca.jacobian(vec, t)])
    n = len(components)
    if all(not isinstance(c, str) for c in components):
        const = np.array([float(c) for c in components])
        zero = np.zeros(n)
        return (lambda _t: const.copy()), (lambda _t: zero.copy())

    def value(time: float) -> np.ndarray:
        if isinstance(time, ca.SX | ca.MX):
            return fun(time)[0]
        return np.asarray(fun(time)[0], dtype=float).reshape(n)

    def rate(time: float) -> np.ndarray:
        if isinstance(time, ca.SX | ca.MX):
            return fun(time)[1]
        return np.asarray(fun(time)[1], dtype=float).reshape(n)

    return value, rate


__all__ = ["FaultConfig", "NoiseConfig", "PlantConfig", "PlantSignalError", "signal"]
