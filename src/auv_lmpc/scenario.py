"""Scenario files: validated TOML describing one closed-loop run.

A scenario names the reference curve, the initial state, the vehicle and the
controller. Unknown keys are rejected with the key named; every number is checked
(finite, positive where it must be). Built-in scenarios live in ``data/scenarios``.

Examples
--------
>>> sc = load_scenario("case1")
>>> sc.controller.kind, sc.controller.horizon, sc.controller.thrust_rate_max
('lmpc', 7, 1000.0)
"""

from __future__ import annotations

import tomllib
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import casadi as ca
import numpy as np
import tomli_w
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from auv_lmpc.backstepping import BacksteppingGains, BacksteppingLaw
from auv_lmpc.controllers.base import Controller
from auv_lmpc.controllers.lmpc import DynamicLMPC
from auv_lmpc.controllers.ocp import OCPWeights
from auv_lmpc.controllers.rti import RealTimeLMPC
from auv_lmpc.expressions import parse_expression
from auv_lmpc.limits import InputLimits
from auv_lmpc.plant import DynamicPlant, Plant
from auv_lmpc.reference import Reference
from auv_lmpc.vehicle import BUILTIN_VEHICLES, VehicleParams, load_vehicle

_STRICT = ConfigDict(frozen=True, extra="forbid")
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class ScenarioError(ValueError):
    """A scenario cannot be found, read or built (the message says what to fix)."""


class ReferenceConfig(BaseModel):
    """The reference curve: earth-frame position as expressions in ``t`` (s)."""

    model_config = _STRICT
    x: str = Field(description="x_d(t) in m, e.g. '0.5*t'")
    y: str = Field(description="y_d(t) in m, e.g. 'sin(0.5*t)'")

    @field_validator("x", "y")
    @classmethod
    def _parse(cls, text: str) -> str:
        parse_expression(text, ca.SX.sym("t"))
        return text


class InitialState(BaseModel):
    """Initial pose ``eta = [x, y, psi]`` (m, m, rad) and velocity ``nu = [u, v, r]``."""

    model_config = _STRICT
    eta: tuple[FiniteFloat, FiniteFloat, FiniteFloat]
    nu: tuple[FiniteFloat, FiniteFloat, FiniteFloat] = (0.0, 0.0, 0.0)

    @property
    def state(self) -> np.ndarray:
        """``[x, y, psi, u, v, r]``."""
        return np.array([*self.eta, *self.nu], dtype=float)


class VehicleConfig(BaseModel):
    """Which vehicle: a built-in name or the path of a vehicle TOML file."""

    model_config = _STRICT
    model: str = "falcon"


class IpoptConfig(BaseModel):
    """IPOPT settings for the exact solver mode."""

    model_config = _STRICT
    max_iter: int = Field(default=200, ge=1)
    tol: PositiveFloat = 1e-8


class QPConfig(BaseModel):
    """Settings of the real-time (``"rti"``) and SQP (``"sqp"``) solver modes."""

    model_config = _STRICT
    solver: Literal["auto", "daqp", "qpoases", "hpipm", "proxqp", "osqp",
                    "qpoases-sparse"] = Field(
        default="auto", description="QP solver; auto: condensed DAQP for N <= 20, else HPIPM"
    )
    max_sqp_iterations: int = Field(default=50, ge=1, le=1000)
    sqp_tol: PositiveFloat = Field(default=1e-6, description="scaled step |dX|, |dT|/T_max")
    compile: bool = Field(
        default=False, description="compile the QP data function with the C compiler (cached)"
    )


class LMPCConfig(BaseModel):
    """The dynamic LMPC of seed eq. 9 (``kind = "lmpc"``) or, without the contraction
    constraint 9f, the plain NMPC baseline (``kind = "nmpc"``)."""

    model_config = _STRICT
    kind: Literal["lmpc", "nmpc"] = "lmpc"
    sampling_period: PositiveFloat = 0.2
    horizon: int = Field(default=7, ge=1, le=500)
    Q: tuple[NonNegativeFloat, ...] = (1e5, 1e5, 1e3, 1e2, 1e2, 1e2)
    R: tuple[NonNegativeFloat, ...] = (1e-4, 1e-4, 1e-4, 1e-4)
    P: tuple[NonNegativeFloat, ...] = (1e3, 1e3, 1e2, 10.0, 10.0, 10.0)
    thrust_max: PositiveFloat | None = Field(
        default=None, description="N per thruster; default: the vehicle file's limit"
    )
    thrust_rate_max: PositiveFloat = Field(
        default=1000.0, description="N/s per thruster; per step: rate * sampling_period"
    )
    rk4_substeps: int = Field(default=1, ge=1, le=50)
    gains: BacksteppingGains = BacksteppingGains()
    ipopt: IpoptConfig = IpoptConfig()
    solver: Literal["ipopt", "sqp", "rti"] = Field(
        default="ipopt",
        description="ipopt: exact NLP solve; sqp: converged SQP; rti: one QP per sample",
    )
    qp: QPConfig = QPConfig()

    @field_validator("Q", "P")
    @classmethod
    def _six(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if len(v) != 6:
            raise ValueError(f"needs 6 entries (x, y, psi, u, v, r), got {len(v)}")
        return v

    def build(self, params: VehicleParams, reference: Reference) -> Controller:
        """Instantiate the controller for ``params`` and ``reference``."""
        if len(self.R) != params.n_thrusters:
            raise ScenarioError(
                f"controller.R: needs {params.n_thrusters} entries (one per thruster of "
                f"vehicle {params.name!r}), got {len(self.R)}"
            )
        law = BacksteppingLaw(params, self.gains)
        weights = OCPWeights(np.array(self.Q), np.array(self.R), np.array(self.P))
        if self.solver == "ipopt":
            return DynamicLMPC(
                params,
                reference,
                law,
                sampling_period=self.sampling_period,
                horizon=self.horizon,
                weights=weights,
                limits=self.limits(params),
                contraction=self.kind == "lmpc",
                rk4_substeps=self.rk4_substeps,
                solver_options={"ipopt.max_iter": self.ipopt.max_iter, "ipopt.tol": self.ipopt.tol},
                name=self.kind,
            )
        return RealTimeLMPC(
            params,
            reference,
            law,
            sampling_period=self.sampling_period,
            horizon=self.horizon,
            weights=weights,
            limits=self.limits(params),
            contraction=self.kind == "lmpc",
            rk4_substeps=self.rk4_substeps,
            mode=self.solver,
            qp_solver=self.qp.solver,
            max_sqp_iterations=self.qp.max_sqp_iterations,
            sqp_tol=self.qp.sqp_tol,
            compile_qp_data=self.qp.compile,
            name=self.kind,
        )

    def limits(self, params: VehicleParams) -> InputLimits:
        """Thrust magnitude and per-step limits."""
        t_max = self.thrust_max if self.thrust_max is not None else params.thrust_max
        n = params.n_thrusters
        return InputLimits(np.full(n, t_max), np.full(n, self.thrust_rate_max * self.sampling_period))


ControllerConfig = Annotated[LMPCConfig, Field(discriminator="kind")]


class Scenario(BaseModel):
    """A complete closed-loop scenario (see the README for the file format)."""

    model_config = _STRICT
    name: str = Field(min_length=1)
    description: str = ""
    duration: PositiveFloat
    reference: ReferenceConfig
    initial_state: InitialState
    vehicle: VehicleConfig = VehicleConfig()
    controller: ControllerConfig
    base_dir: Path | None = Field(default=None, exclude=True)

    @model_validator(mode="after")
    def _check_horizon(self) -> Scenario:
        if self.duration < self.controller.sampling_period:
            raise ValueError("duration must be at least one sampling period")
        if self.duration / self.controller.sampling_period > 1_000_000:
            raise ValueError("duration / sampling_period exceeds 1e6 steps")
        return self

    # ------------------------------------------------------------------ building
    @cached_property
    def vehicle_params(self) -> VehicleParams:
        """The vehicle's parameters."""
        model = self.vehicle.model
        if model not in BUILTIN_VEHICLES and self.base_dir is not None:
            path = Path(model)
            if not path.is_absolute():
                model = str(self.base_dir / path)
        return load_vehicle(model)

    def build_reference(self) -> Reference:
        """The reference trajectory, checked to be defined over the whole run."""
        ref = Reference(self.reference.x, self.reference.y)
        horizon = int(getattr(self.controller, "horizon", 0))
        ref.check_speed(self.duration + (horizon + 1) * self.controller.sampling_period)
        return ref

    def build_controller(self, reference: Reference | None = None) -> Controller:
        """The controller described by ``[controller]``."""
        ref = reference if reference is not None else self.build_reference()
        return self.controller.build(self.vehicle_params, ref)

    def build_plant(self) -> Plant:
        """The simulated vehicle."""
        return DynamicPlant(self.vehicle_params)

    def resolved_toml(self) -> str:
        """The fully resolved scenario as TOML (defaults filled in)."""
        data = self.model_dump(mode="json", exclude_none=True)
        vehicle_model = self.vehicle.model
        if vehicle_model not in BUILTIN_VEHICLES and self.base_dir is not None:
            data["vehicle"]["model"] = str((self.base_dir / vehicle_model).resolve())
        if self.controller.thrust_max is None:
            data["controller"]["thrust_max"] = self.vehicle_params.thrust_max
        return tomli_w.dumps(_drop_none(data))


def _drop_none(data: Any) -> Any:
    if isinstance(data, dict):
        return {k: _drop_none(v) for k, v in data.items() if v is not None}
    if isinstance(data, list):
        return [_drop_none(v) for v in data]
    return data


# ---------------------------------------------------------------------------- loading


def builtin_scenarios() -> dict[str, str]:
    """Names and one-line descriptions of the built-in scenarios."""
    folder = resources.files("auv_lmpc") / "data" / "scenarios"
    out: dict[str, str] = {}
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text())
            out[entry.name.removesuffix(".toml")] = str(data.get("description", ""))
    return out


def load_scenario(source: str | Path) -> Scenario:
    """Load a scenario from a built-in name or a TOML file path.

    Raises
    ------
    ScenarioError
        If the file does not exist or is not valid TOML.
    pydantic.ValidationError
        If the content is invalid (each error names its field).
    """
    name = str(source)
    builtins = builtin_scenarios()
    base_dir: Path | None
    if name in builtins:
        text = (resources.files("auv_lmpc") / "data" / "scenarios" / f"{name}.toml").read_text()
        base_dir = None
    else:
        path = Path(name)
        if not path.is_file():
            raise ScenarioError(
                f"scenario {name!r} is neither a built-in ({', '.join(builtins)}) nor a file"
            )
        text = path.read_text()
        base_dir = path.resolve().parent
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{name}: not valid TOML: {exc}") from None
    scenario = Scenario.model_validate({**data, "base_dir": base_dir})
    return scenario


def step_count(scenario: Scenario) -> int:
    """Number of sampling periods in the run."""
    return int(round(scenario.duration / scenario.controller.sampling_period))


__all__ = [
    "LMPCConfig",
    "Scenario",
    "ScenarioError",
    "builtin_scenarios",
    "load_scenario",
    "step_count",
]
