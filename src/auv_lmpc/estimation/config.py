"""The ``[estimator]`` scenario section and the measured feedback it builds.

Examples
--------
>>> from auv_lmpc.estimation.sensors import SensorsConfig, PositionSensor
>>> from auv_lmpc.vehicle import load_vehicle
>>> sensors = SensorsConfig(position=PositionSensor(std=0.3, rate=1.0))
>>> fb = build_feedback(sensors, EstimatorConfig(), load_vehicle("falcon"))
>>> fb.names[6:8]
('Vc_x', 'Vc_y')
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from auv_lmpc.estimation.ekf import (
    EKF_NAMES,
    CurrentModel,
    EKFSettings,
    ExtendedKalmanFilter,
    MultirateKalmanFilter,
)
from auv_lmpc.estimation.feedback import LatestReadings, SensorFeedback, StateEstimator
from auv_lmpc.estimation.sensors import SensorsConfig
from auv_lmpc.estimation.ukf import UnscentedKalmanFilter
from auv_lmpc.vehicle import VehicleParams

_STRICT = ConfigDict(frozen=True, extra="forbid")
MAX_FILTER_STD = 1e6
"""Largest accepted magnitude of an ``[estimator]`` number (a noise or prior standard
deviation, a prior mean component, ``current_period`` in s): a plausibility bound far above
any vehicle's, whose square cannot overflow."""
PositiveFloat = Annotated[float, Field(gt=0, le=MAX_FILTER_STD, allow_inf_nan=False)]
_DEFAULTS = EKFSettings()


class EstimatorConfig(BaseModel):
    """The state and disturbance estimator: ``kind = "ekf"``
    (:mod:`auv_lmpc.estimation.ekf`) or ``"ukf"`` (:mod:`auv_lmpc.estimation.ukf`: the same
    state, model, noise, gate and update, the prediction by sigma points).

    Without an ``[estimator]`` section, a scenario with ``[sensors]`` feeds the controller
    the latest reading of each component (no filter).
    """

    model_config = _STRICT
    kind: Literal["ekf", "ukf"] = Field(
        default="ekf",
        description="ekf (covariance through the AD Jacobian) or ukf (through sigma points)",
    )
    acceleration_std: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = Field(
        default=_DEFAULTS.acceleration_std,
        description="white acceleration noise on u, v, r (m/s^2, m/s^2, rad/s^2 per sqrt(Hz))",
    )
    current_model: CurrentModel = Field(
        default=_DEFAULTS.current_model,
        description="the current's model: random-walk, or integrated-random-walk (its rate"
        " is estimated too)",
    )
    current_period: PositiveFloat | None = Field(
        default=None,
        description="harmonic current: the period of its oscillation (s)",
    )
    current_mean_rate_std: PositiveFloat = Field(
        default=_DEFAULTS.current_mean_rate_std,
        description="harmonic current: random walk of its mean (m/s per sqrt(s))",
    )
    current_rate_std: PositiveFloat = Field(
        default=_DEFAULTS.current_rate_std,
        description="white noise on the current's rate (m/s per sqrt(s))",
    )
    current_jerk_std: PositiveFloat = Field(
        default=_DEFAULTS.current_jerk_std,
        description="integrated random walk: white noise on the rate's rate (m/s^2 per sqrt(s))",
    )
    current_rate_initial_std: PositiveFloat = Field(
        default=_DEFAULTS.current_rate_initial_std,
        description="integrated random walk: prior std of the current's rate (m/s^2)",
    )
    force_bias_rate_std: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = Field(
        default=_DEFAULTS.force_bias_rate_std,
        description="force-bias random walk (N, N, N m per sqrt(s))",
    )
    gyro_bias_rate_std: PositiveFloat = Field(
        default=_DEFAULTS.gyro_bias_rate_std, description="gyro-bias random walk (rad/s/sqrt(s))"
    )
    initial_std: tuple[PositiveFloat, ...] = Field(
        default=_DEFAULTS.initial_std,
        description="prior standard deviations of " + ", ".join(EKF_NAMES),
    )
    gate_probability: Annotated[float, Field(gt=0.5, lt=1.0, allow_inf_nan=False)] = Field(
        default=_DEFAULTS.gate_probability,
        description="chi-square gate: readings beyond this quantile are rejected",
    )

    max_rejections: int = Field(
        default=_DEFAULTS.max_rejections,
        ge=0,
        le=1000,
        description="after this many gated-out readings in a row, take the next one",
    )

    initial_mean: (
        tuple[
            Annotated[float, Field(ge=-MAX_FILTER_STD, le=MAX_FILTER_STD, allow_inf_nan=False)], ...
        ]
        | None
    ) = Field(
        default=None,
        description="prior mean of every component of the filter's state (12, 14 with an"
        " integrated random walk, 16 with a harmonic current); default: the scenario's"
        " initial state and zero disturbance",
    )

    # The bounds are the scaled unscented transform's usual ranges (Wan & van der Merwe
    # 2000: 1e-4 <= alpha <= 1, beta = 2 for a Gaussian, kappa = 0 or 3 - n): far outside
    # them the sigma points leave the vehicle model's range (alpha = 100 puts them 100
    # standard deviations out) and the prediction is not finite.
    sigma_alpha: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] | None = Field(
        default=None,
        description="ukf: spread of the sigma points, in (0, 1] (scaled unscented transform;"
        " default 1)",
    )
    sigma_beta: Annotated[float, Field(ge=0, le=10, allow_inf_nan=False)] | None = Field(
        default=None,
        description="ukf: prior knowledge of the distribution, in [0, 10] (2 for a Gaussian,"
        " the default)",
    )
    sigma_kappa: Annotated[float, Field(le=10, allow_inf_nan=False)] | None = Field(
        default=None,
        description="ukf: secondary scaling of the sigma points, at most 10 (default 0)",
    )

    @field_validator("initial_std")
    @classmethod
    def _twelve(cls, value: tuple[float, ...]) -> tuple[float, ...]:
        if len(value) != len(EKF_NAMES):
            raise ValueError(
                f"needs {len(EKF_NAMES)} entries ({', '.join(EKF_NAMES)}), got {len(value)}"
            )
        return value

    @model_validator(mode="after")
    def _period(self) -> EstimatorConfig:
        if self.current_model == "harmonic" and self.current_period is None:
            raise ValueError(
                "estimator.current_period: current_model = 'harmonic' needs the period of"
                " the current's oscillation in seconds (e.g. 44700 for a semidiurnal tide)"
            )
        if self.current_model != "harmonic" and self.current_period is not None:
            raise ValueError(
                "estimator.current_period: only the 'harmonic' current model has a period;"
                f" remove it or set current_model = 'harmonic' (got {self.current_model!r})"
            )
        sigma = [k for k in ("sigma_alpha", "sigma_beta", "sigma_kappa") if getattr(self, k)
                 is not None]  # fmt: skip
        if self.kind != "ukf" and sigma:
            raise ValueError(
                f"estimator.{sigma[0]}: only the unscented filter has sigma points; remove it"
                f" or set kind = 'ukf' (got kind = {self.kind!r})"
            )
        names = EKFSettings(current_model=self.current_model).names
        if self.sigma_kappa is not None and len(names) + self.sigma_kappa <= 0:
            raise ValueError(
                f"estimator.sigma_kappa: {self.sigma_kappa:g} leaves the sigma points no spread"
                f" (n + kappa must be > 0, n = {len(names)} states); give kappa > {-len(names)}"
                " (0 is the default)"
            )
        if self.initial_mean is not None and len(self.initial_mean) != len(names):
            raise ValueError(
                f"estimator.initial_mean: current_model = {self.current_model!r} needs"
                f" {len(names)} entries ({', '.join(names)}), got {len(self.initial_mean)}"
            )
        return self

    def settings(self) -> EKFSettings:
        """The filter's tuning."""
        return EKFSettings(
            acceleration_std=self.acceleration_std,
            current_model=self.current_model,
            current_period=self.current_period or 0.0,
            current_mean_rate_std=self.current_mean_rate_std,
            current_rate_std=self.current_rate_std,
            current_jerk_std=self.current_jerk_std,
            current_rate_initial_std=self.current_rate_initial_std,
            force_bias_rate_std=self.force_bias_rate_std,
            gyro_bias_rate_std=self.gyro_bias_rate_std,
            initial_std=self.initial_std,
            gate_probability=self.gate_probability,
            max_rejections=self.max_rejections,
            initial_mean=self.initial_mean,
            sigma_alpha=_DEFAULTS.sigma_alpha if self.sigma_alpha is None else self.sigma_alpha,
            sigma_beta=_DEFAULTS.sigma_beta if self.sigma_beta is None else self.sigma_beta,
            sigma_kappa=_DEFAULTS.sigma_kappa if self.sigma_kappa is None else self.sigma_kappa,
        )

    def build(self, params: VehicleParams) -> MultirateKalmanFilter:
        """The filter (:attr:`kind`) on the nominal model ``params``."""
        if self.kind == "ukf":
            return UnscentedKalmanFilter(params, self.settings())
        return ExtendedKalmanFilter(params, self.settings())


def build_feedback(
    sensors: SensorsConfig, estimator: EstimatorConfig | None, params: VehicleParams
) -> SensorFeedback:
    """The measured feedback of one run: fresh sensors and a fresh estimator."""
    est: StateEstimator = LatestReadings() if estimator is None else estimator.build(params)
    return SensorFeedback(sensors.build(), est)


__all__ = ["EstimatorConfig", "build_feedback"]
