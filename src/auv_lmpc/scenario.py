"""Scenario files: validated TOML describing one closed-loop run.

A scenario names the reference curve, the initial state, the vehicle and the
controller (the controller tables are in :mod:`auv_lmpc.controller_config`, re-exported
here). Unknown keys are rejected with the key named; every number is checked (finite,
positive where it must be). Built-in scenarios live in ``data/scenarios``.

Examples
--------
>>> sc = load_scenario("case1")
>>> sc.controller.kind, sc.controller.horizon, sc.controller.thrust_rate_max
('lmpc', 7, 1000.0)
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Mapping
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import tomli_w
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from auv_lmpc.controller_config import (
    TUNED_BACKSTEPPING_GAINS,
    VELOCITY_COMMAND_CONFIGS,
    BacksteppingConfig,
    ControllerConfig,
    InnerLoopConfig,
    IpoptConfig,
    KinematicLMPCConfig,
    LMPCConfig,
    LOSConfig,
    PIDConfig,
    QPConfig,
    controller_config_classes,
)
from auv_lmpc.controllers.base import Controller
from auv_lmpc.estimation.config import EstimatorConfig, build_feedback
from auv_lmpc.estimation.feedback import SensorFeedback
from auv_lmpc.estimation.sensors import SENSOR_NAMES, SensorsConfig
from auv_lmpc.feasibility import require_full_actuation
from auv_lmpc.input_files import describe_validation_error, read_toml
from auv_lmpc.kinematic_plant import KINEMATIC_VEHICLE, KinematicPlant
from auv_lmpc.limits import InputLimits
from auv_lmpc.plant import Plant
from auv_lmpc.plant_config import PlantConfig
from auv_lmpc.reference import Reference
from auv_lmpc.reference_config import ReferenceConfig
from auv_lmpc.scenario_bounds import (
    MAX_DURATION,
    MAX_NAME_LENGTH,
    MAX_STEPS,
    NAME_PATTERN,
    Heading,
    Position,
    ScenarioError,
    Speed,
    YawRate,
)
from auv_lmpc.vehicle import BUILTIN_VEHICLES, VehicleFileError, VehicleParams, load_vehicle

_STRICT = ConfigDict(frozen=True, extra="forbid")
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class InitialState(BaseModel):
    """Initial pose ``eta = [x, y, psi]`` (m, m, rad) and velocity ``nu = [u, v, r]``."""

    model_config = _STRICT
    eta: tuple[Position, Position, Heading]
    nu: tuple[Speed, Speed, YawRate] = (0.0, 0.0, 0.0)

    @property
    def state(self) -> np.ndarray:
        """``[x, y, psi, u, v, r]``."""
        return np.array([*self.eta, *self.nu], dtype=float)


class VehicleConfig(BaseModel):
    """Which vehicle: a built-in name, the path of a vehicle TOML file, or ``"kinematic"``
    (the unicycle of seed eqs. 10–14, :mod:`auv_lmpc.kinematic_plant`)."""

    model_config = _STRICT
    model: str = "falcon"


class Scenario(BaseModel):
    """A complete closed-loop scenario (see the README for the file format)."""

    model_config = _STRICT
    name: str = Field(min_length=1)
    description: str = ""
    duration: Annotated[float, Field(gt=0, le=MAX_DURATION, allow_inf_nan=False)]
    reference: ReferenceConfig
    initial_state: InitialState
    vehicle: VehicleConfig = VehicleConfig()
    controller: ControllerConfig
    plant: PlantConfig = PlantConfig()
    sensors: SensorsConfig | None = None
    estimator: EstimatorConfig | None = None
    base_dir: Path | None = Field(default=None, exclude=True)

    @field_validator("name")
    @classmethod
    def _plain_name(cls, name: str) -> str:
        # The name becomes the default output folder runs/<name>-<time>.
        if not NAME_PATTERN.fullmatch(name):
            raise ValueError(
                f"{name[:40]!r}{'...' if len(name) > 40 else ''} is used as a folder name: use"
                f" 1 to {MAX_NAME_LENGTH} letters, digits, '-', '_' or '.', starting with a"
                " letter or digit (no spaces, path separators or other characters),"
                " e.g. 'case1-fast'"
            )
        return name

    @model_validator(mode="after")
    def _check_duration(self) -> Scenario:
        delta = self.controller.sampling_period
        steps = self.duration / delta
        if steps < 1.0 - 1e-9:
            raise ValueError(
                f"duration ({self.duration:g} s) must be at least one"
                f" controller.sampling_period ({delta:g} s)"
            )
        if steps > MAX_STEPS:
            raise ValueError(
                f"duration / controller.sampling_period is {steps:.0f} steps, above the"
                f" {MAX_STEPS:,} a run may take; shorten the run or lengthen the period"
            )
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(
                f"duration ({self.duration:g} s) must be a whole number of "
                f"controller.sampling_period ({delta:g} s); e.g. {round(steps) * delta:g}"
            )
        if self.is_kinematic and not isinstance(self.controller, VELOCITY_COMMAND_CONFIGS):
            raise ValueError(
                f"vehicle.model = {KINEMATIC_VEHICLE!r} has no thrusters: it needs"
                " controller.kind = 'lmpc-kinematic' (or the LOS baseline 'los-pid')"
            )
        if self.is_kinematic and any(v != 0.0 for v in self.initial_state.nu):
            raise ValueError(
                "initial_state.nu: the kinematic vehicle's velocity is its command (zero before"
                " t = 0); leave nu out"
            )
        self.check_feedback()
        if self.is_kinematic and not self.plant.is_nominal:
            raise ValueError(
                "plant: disturbances, mismatch and noise act on a dynamic vehicle; the"
                f" {KINEMATIC_VEHICLE!r} vehicle takes none"
            )
        return self

    def check_feedback(self) -> None:
        """Raise ``ValueError`` unless ``[sensors]``, ``[estimator]`` and
        ``controller.offset_free`` fit together and with the rest."""
        if getattr(self.controller, "offset_free", False) and self.estimator is None:
            raise ValueError(
                "controller.offset_free: needs an estimate of the current and force bias;"
                " add [sensors] and an [estimator] section (kind = 'ekf'), or set it false"
            )
        if self.sensors is None:
            if self.estimator is not None:
                raise ValueError(
                    "estimator: needs readings to estimate from; add a [sensors] section"
                )
            return
        if self.is_kinematic:
            raise ValueError(
                f"sensors: the {KINEMATIC_VEHICLE!r} vehicle takes its true state; remove [sensors]"
            )
        if self.plant.noise is not None:
            raise ValueError(
                "sensors: [sensors] replaces the full-state [plant.noise]; remove one of them"
            )
        missing = [n for n in SENSOR_NAMES if getattr(self.sensors, n) is None]
        if self.estimator is None and missing:
            raise ValueError(
                f"sensors: without an [estimator] every state component needs a sensor; add"
                f" sensors.{missing[0]} or an [estimator] section (kind = 'ekf')"
            )

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some settings changed, validated exactly like a scenario file.

        Keys are dotted paths into the file's tables (pass them with ``**{...}``); values
        are what the file would hold (numbers, strings, lists, tables as dicts).

        Raises
        ------
        pydantic.ValidationError
            If a key is unknown or a value invalid (the error names the field).

        Examples
        --------
        >>> sc = load_scenario("case1").replace(**{"controller.horizon": 10, "duration": 4.0})
        >>> sc.controller.horizon, sc.duration
        (10, 4.0)
        """
        data = self.model_dump(mode="json", exclude_none=True)
        for key, value in changes.items():
            set_dotted(data, key, json.loads(json.dumps(value, default=_json_value)))
        return scenario_from_data(data, self.base_dir)

    @property
    def is_kinematic(self) -> bool:
        """Whether the vehicle is the kinematic unicycle (no dynamic parameters)."""
        return self.vehicle.model == KINEMATIC_VEHICLE

    # ------------------------------------------------------------------ building
    @cached_property
    def vehicle_params(self) -> VehicleParams:
        """The vehicle's parameters (a dynamic vehicle only)."""
        model = self.vehicle.model
        if model == KINEMATIC_VEHICLE:
            raise ScenarioError("vehicle.model: the kinematic vehicle has no dynamic parameters")
        if model not in BUILTIN_VEHICLES and self.base_dir is not None:
            path = Path(model)
            if not path.is_absolute():
                model = str(self.base_dir / path)
        try:
            return load_vehicle(model)
        except ValidationError as exc:
            lines = [f"invalid vehicle file {model!r} (vehicle.model):"]
            lines += describe_validation_error(exc, VehicleParams)
            raise VehicleFileError("\n".join(lines)) from None

    def build_reference(self) -> Reference:
        """The reference trajectory, checked to be defined over the whole run."""
        ref = self.reference.build(self.base_dir)
        horizon = int(getattr(self.controller, "horizon", 0))
        ref.check_speed(self.duration + (horizon + 1) * self.controller.sampling_period)
        return ref

    def controller_limits(self) -> InputLimits:
        """The limits of the controller's output (builds the vehicle; raises on a bad one
        or on a controller that the vehicle's actuation cannot serve)."""
        if isinstance(self.controller, VELOCITY_COMMAND_CONFIGS):
            return self.controller.limits(None if self.is_kinematic else self.vehicle_params)
        require_full_actuation(self.vehicle_params, self.controller.kind)
        return self.controller.limits(self.vehicle_params)

    def build_controller(self, reference: Reference | None = None) -> Controller:
        """The controller described by ``[controller]``."""
        ref = reference if reference is not None else self.build_reference()
        if isinstance(self.controller, VELOCITY_COMMAND_CONFIGS):
            params = None if self.is_kinematic else self.vehicle_params
            return self.controller.build(params, ref)
        require_full_actuation(self.vehicle_params, self.controller.kind)
        return self.controller.build(self.vehicle_params, ref)

    def build_plant(self) -> Plant:
        """The simulated vehicle, with the ``[plant]`` disturbances and mismatch."""
        if self.is_kinematic:
            return KinematicPlant()
        self.plant.check_signals(self.duration)
        return self.plant.build(self.vehicle_params)

    def position_dropouts(self) -> tuple[tuple[float, float], ...]:
        """The position sensor's dropout windows ``[start, end)`` (s), if any."""
        if self.sensors is None or self.sensors.position is None:
            return ()
        return self.sensors.position.dropouts

    def build_feedback(self) -> SensorFeedback | None:
        """The measured feedback (fresh sensors and estimator), or ``None`` (true state)."""
        if self.sensors is None:
            return None
        return build_feedback(self.sensors, self.estimator, self.vehicle_params)

    def resolved_toml(self) -> str:
        """The fully resolved scenario as TOML (defaults filled in)."""
        data = self.model_dump(mode="json", exclude_none=True)
        vehicle_model = self.vehicle.model
        builtin = (*BUILTIN_VEHICLES, KINEMATIC_VEHICLE)
        if vehicle_model not in builtin and self.base_dir is not None:
            data["vehicle"]["model"] = str((self.base_dir / vehicle_model).resolve())
        if self.reference.file is not None and self.base_dir is not None:
            data["reference"]["file"] = str((self.base_dir / self.reference.file).resolve())
        if isinstance(self.controller, (BacksteppingConfig, PIDConfig)):
            gains = self.controller.vehicle_gains(self.vehicle_params)
            data["controller"]["gains"] = gains.model_dump(mode="json")
        if isinstance(self.controller, LMPCConfig):
            gains = self.controller.vehicle_gains(self.vehicle_params)
            data["controller"]["auxiliary_gains"] = self.controller.auxiliary_gains_name
            data["controller"]["gains"] = gains.model_dump(mode="json")
        if isinstance(self.controller, LMPCConfig) and self.controller.thrust_max is None:
            data["controller"]["thrust_max"] = self.vehicle_params.thrust_max
        if isinstance(self.controller, LMPCConfig):
            data["controller"]["rk4_substeps"] = self.controller.resolved_rk4_substeps(
                self.vehicle_params
            )
        lmpc = isinstance(self.controller, LMPCConfig | KinematicLMPCConfig)
        if lmpc and getattr(self.controller, "deadline", 0.0) is None:
            data["controller"]["deadline"] = self.controller.sampling_period
        if isinstance(self.controller, VELOCITY_COMMAND_CONFIGS):
            if self.is_kinematic:
                data["controller"].pop("inner", None)
            elif self.controller.inner.thrust_max is None:
                data["controller"]["inner"]["thrust_max"] = self.vehicle_params.thrust_max
        return tomli_w.dumps(_drop_none(data))


def set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    """Set ``data["a"]["b"] = value`` for ``key = "a.b"`` (missing tables are created).

    Examples
    --------
    >>> d = {"controller": {"horizon": 7}}
    >>> set_dotted(d, "controller.horizon", 10); d
    {'controller': {'horizon': 10}}
    """
    *tables, last = key.split(".")
    node = data
    for i, part in enumerate(tables):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ScenarioError(
                f"{key}: {'.'.join(tables[: i + 1])!r} is a value, not a table; set it directly"
            )
        node = child
    node[last] = value


def _json_value(value: Any) -> Any:
    """JSON form of NumPy values and paths (``tolist`` / ``str``)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)


def _drop_none(data: Any) -> Any:
    if isinstance(data, dict):
        return {k: _drop_none(v) for k, v in data.items() if v is not None}
    if isinstance(data, list):
        return [_drop_none(v) for v in data]
    return data


# ---------------------------------------------------------------------------- loading


PAPER_CASES = ("case1", "case2")
"""The seed paper's two cases, listed first."""


def builtin_scenarios() -> dict[str, str]:
    """Names and one-line descriptions of the built-in scenarios: the paper's cases first,
    then their variants, then the rest (each group sorted).

    Examples
    --------
    >>> list(builtin_scenarios())[:3]
    ['case1', 'case2', 'case1-cascade']
    """
    folder = resources.files("auv_lmpc") / "data" / "scenarios"
    out: dict[str, str] = {}

    def order(entry: Any) -> tuple[bool, bool, str]:
        # The paper's cases, then their variants (case1-*, case2-*), then the others.
        name = entry.name.removesuffix(".toml")
        return name not in PAPER_CASES, not name.startswith(PAPER_CASES), name

    for entry in sorted(folder.iterdir(), key=order):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text())
            out[entry.name.removesuffix(".toml")] = str(data.get("description", ""))
    return out


def load_scenario(source: str | Path | Mapping[str, Any]) -> Scenario:
    """Load a scenario from a built-in name, a TOML file path, TOML text or a dict.

    Every source is validated the same way (strict types, unknown keys rejected).

    Parameters
    ----------
    source
        A built-in name (``auv-lmpc scenarios``), the path of a TOML file (relative
        vehicle paths are resolved against its folder), TOML text (a string with a
        newline or ``=``), or a dict with the file's tables.

    Raises
    ------
    ScenarioError
        If the file does not exist or is not valid TOML.
    pydantic.ValidationError
        If the content is invalid (each error names its field).
    TypeError
        If ``source`` is none of the above (e.g. a number).

    Examples
    --------
    >>> load_scenario("case1").duration
    40.0
    >>> text = load_scenario("case1").resolved_toml().replace("duration = 40.0", "duration = 2.0")
    >>> load_scenario(text).duration
    2.0
    """
    if isinstance(source, Mapping):
        return scenario_from_data(dict(source), None)
    if not isinstance(source, str | Path):
        raise TypeError(
            f"load_scenario: source must be a built-in name, a path, TOML text or a dict,"
            f" not {type(source).__name__} ({source!r})"
        )
    name = str(source)
    builtins = builtin_scenarios()
    base_dir: Path | None
    if isinstance(source, str) and name in builtins:
        raw = (resources.files("auv_lmpc") / "data" / "scenarios" / f"{name}.toml").read_bytes()
        base_dir = None
    elif isinstance(source, str) and ("\n" in name or "=" in name):
        raw, name, base_dir = name.encode("utf-8"), "<TOML text>", None
    else:
        path = Path(name)
        if not path.is_file():
            raise ScenarioError(
                f"scenario {name!r} is neither a built-in ({', '.join(builtins)}) nor a file"
            )
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise ScenarioError(f"{name}: cannot be read: {exc.strerror or exc}") from None
        base_dir = path.resolve().parent
    data = read_toml(raw, name, ScenarioError)
    return scenario_from_data(data, base_dir, name)


def scenario_from_data(
    data: dict[str, Any], base_dir: Path | None, source: str = "scenario"
) -> Scenario:
    """Validate the tables of a scenario file (``base_dir``: the file's folder)."""
    if "base_dir" in data:
        raise ScenarioError(
            f"{source}: base_dir is not a scenario key; a relative vehicle.model path is read"
            " from the scenario file's own folder: remove base_dir"
        )
    # Strict JSON-mode validation: a boolean or a quoted number is not silently taken
    # for a number (``duration = true`` would otherwise become 1 s), and a float is not
    # truncated to an integer. TOML dates have no JSON form; they fail as strings.
    payload = json.dumps(
        {**data, "base_dir": None if base_dir is None else str(base_dir)}, default=str
    )
    return Scenario.model_validate_json(payload, strict=True)


def step_count(scenario: Scenario) -> int:
    """Number of sampling periods in the run."""
    return int(round(scenario.duration / scenario.controller.sampling_period))


__all__ = [
    "TUNED_BACKSTEPPING_GAINS",
    "BacksteppingConfig",
    "ControllerConfig",
    "InnerLoopConfig",
    "IpoptConfig",
    "KinematicLMPCConfig",
    "LMPCConfig",
    "LOSConfig",
    "PIDConfig",
    "QPConfig",
    "Scenario",
    "ScenarioError",
    "builtin_scenarios",
    "controller_config_classes",
    "load_scenario",
    "step_count",
]
