"""The controller tables of a scenario (``[controller]``, ``kind = ...``): one frozen,
validated config class per controller kind, each able to build its controller.

``kind`` selects the class (a pydantic discriminated union, :data:`ControllerConfig`);
:func:`controller_config_classes` is the registry the error messages and templates read.
:mod:`auv_lmpc.scenario` re-exports every public name.

Examples
--------
>>> cfg = LMPCConfig(horizon=5)
>>> cfg.kind, cfg.horizon, cfg.thrust_rate_max
('lmpc', 5, 1000.0)
>>> sorted(controller_config_classes())
['backstepping', 'lmpc', 'lmpc-kinematic', 'los-pid', 'nmpc', 'pid']
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Any, Literal, cast, get_args

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from auv_lmpc.backstepping import BacksteppingGains, BacksteppingLaw
from auv_lmpc.controllers.backstepping import BacksteppingController
from auv_lmpc.controllers.base import Controller
from auv_lmpc.controllers.cascade import CascadeController, VelocityController, VelocityGains
from auv_lmpc.controllers.kinematic_lmpc import KinematicLMPC
from auv_lmpc.controllers.lmpc import DynamicLMPC
from auv_lmpc.controllers.lmpc_base import LMPCProblem, check_candidate_tube
from auv_lmpc.controllers.los import LOSGains, LOSGuidance
from auv_lmpc.controllers.ocp import OCPWeights
from auv_lmpc.controllers.pid import PIDController, PIDGains
from auv_lmpc.controllers.rti import RealTimeLMPC
from auv_lmpc.kinematic import KinematicGains, KinematicLaw
from auv_lmpc.limits import InputLimits
from auv_lmpc.reference import Reference
from auv_lmpc.scenario_bounds import (
    MAX_SPEED,
    MAX_YAW_RATE,
    Acceleration,
    SamplingPeriod,
    ScenarioError,
    ThrustRate,
    Weight,
    YawAcceleration,
)
from auv_lmpc.step_size import check_rk4_substeps, fastest_damping_rate, rk4_substeps_for
from auv_lmpc.tuning import scaled_backstepping_gains, scaled_pid_gains
from auv_lmpc.vehicle import VehicleParams

_STRICT = ConfigDict(frozen=True, extra="forbid")
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
MAX_RK4_SUBSTEPS = 50
"""Most RK4 substeps per sample of a predictor (``rk4_substeps``, set or automatic)."""
CommandSpeed = Annotated[float, Field(gt=0, le=MAX_SPEED, allow_inf_nan=False)]
CommandYawRate = Annotated[float, Field(gt=0, le=MAX_YAW_RATE, allow_inf_nan=False)]
Deadline = Annotated[
    PositiveFloat | None,
    Field(
        description=(
            "s (of CPU time, or of wall-clock time with deadline_clock = 'wall'): a solve"
            " that takes longer falls back (status fallback-deadline); default: the"
            " sampling period"
        ),
    ),
]
DeadlineClockSetting = Annotated[
    Literal["cpu", "wall"],
    Field(
        description=(
            "what the deadline measures: cpu = the solver thread's CPU time (reproducible"
            " on a loaded machine: simulations, campaigns); wall = elapsed time (what a"
            " vehicle's real-time loop needs)"
        ),
    ),
]


AuxiliaryGainsName = Literal["mpc4amvs", "certificate", "custom"]
AUXILIARY_GAINS_NAMES: tuple[str, ...] = get_args(AuxiliaryGainsName)
"""Accepted values of ``controller.auxiliary_gains`` of the dynamic LMPC."""
MPC4AMVS_GAINS = BacksteppingGains()
"""The auxiliary law's gains of Shen et al. (2018) / MPC4AMVs: ``Lambda = Kp = Kd = I``."""


def auxiliary_gains_preset(name: str, params: VehicleParams) -> BacksteppingGains:
    """The gains a named ``auxiliary_gains`` preset gives on ``params``: ``"mpc4amvs"`` the
    paper's ones (unscaled, as published), ``"certificate"`` the stand-alone backstepping
    baseline's tuned gains with ``Kp``, ``Kd`` scaled by the inertia ratio ``M_i /
    M_i,Falcon`` (:func:`auv_lmpc.tuning.scaled_backstepping_gains`; unchanged on the
    Falcon), which make the certificates useful (``docs/theory.md`` §7.6).

    Examples
    --------
    >>> from auv_lmpc.vehicle import load_vehicle
    >>> auxiliary_gains_preset("certificate", load_vehicle("falcon")).Kp
    (800.0, 800.0, 80.0)
    >>> [round(k, 1) for k in auxiliary_gains_preset("certificate", load_vehicle("bluerov2")).Kd]
    [56.0, 27.8, 1.6]
    """
    if name == "mpc4amvs":
        return MPC4AMVS_GAINS
    if name == "certificate":
        return scaled_backstepping_gains(TUNED_BACKSTEPPING_GAINS, params)
    raise ValueError(f"no gains preset {name!r}; use 'mpc4amvs' or 'certificate'")


def _gains_text(g: BacksteppingGains) -> str:
    def fmt(v: tuple[float, ...]) -> str:
        return "(" + ", ".join(f"{x:.6g}" for x in v) + ")"

    return f"Lambda = {fmt(g.Lambda)}, Kp = {fmt(g.Kp)}, Kd = {fmt(g.Kd)}"


class IpoptConfig(BaseModel):
    """IPOPT settings for the exact solver mode."""

    model_config = _STRICT
    max_iter: int = Field(default=200, ge=1)
    tol: PositiveFloat = 1e-8


class QPConfig(BaseModel):
    """Settings of the real-time (``"rti"``) and SQP (``"sqp"``) solver modes."""

    model_config = _STRICT
    solver: Literal["auto", "daqp", "qpoases", "hpipm", "proxqp", "osqp", "qpoases-sparse"] = Field(
        default="auto", description="QP solver; auto: condensed DAQP for N <= 20, else HPIPM"
    )
    max_sqp_iterations: int = Field(
        default=200,
        ge=1,
        le=1000,
        description="QPs per sample at most (the deadline bounds their time)",
    )
    sqp_tol: PositiveFloat = Field(default=1e-6, description="scaled step |dX|, |dT|/T_max")
    line_search: bool = Field(
        default=True,
        description="globalise the SQP steps by a line search on the l1 merit; false: full steps",
    )
    compile: bool | Literal["auto"] = Field(
        default="auto",
        description=(
            "compile the QP data function with the C compiler (cached); auto: when a compiler"
            " is found, else the CasADi VM (metrics.json: qp_data_compiled)"
        ),
    )


class LMPCConfig(BaseModel):
    """The dynamic LMPC of seed eq. 9 (``kind = "lmpc"``) or, without the contraction
    constraint 9f, the plain NMPC baseline (``kind = "nmpc"``)."""

    model_config = _STRICT
    kind: Literal["lmpc", "nmpc"] = "lmpc"
    sampling_period: SamplingPeriod = 0.2
    horizon: int = Field(default=7, ge=1, le=500)
    Q: tuple[Weight, ...] = (1e5, 1e5, 1e3, 1e2, 1e2, 1e2)
    R: tuple[Weight, ...] = (1e-4, 1e-4, 1e-4, 1e-4)
    P: tuple[Weight, ...] = (1e3, 1e3, 1e2, 10.0, 10.0, 10.0)
    thrust_max: PositiveFloat | None = Field(
        default=None, description="N per thruster; default: the vehicle file's limit"
    )
    thrust_rate_max: ThrustRate = Field(
        default=1000.0, description="N/s per thruster; per step: rate * sampling_period"
    )
    rk4_substeps: Annotated[int, Field(ge=1, le=MAX_RK4_SUBSTEPS)] | Literal["auto"] = Field(
        default="auto",
        description=(
            "RK4 steps per sample in the predictor; auto: from the vehicle's fastest time"
            " constant (auv_lmpc.step_size)"
        ),
    )
    deadline: Deadline = None
    deadline_clock: DeadlineClockSetting = "cpu"
    auxiliary_gains: AuxiliaryGainsName | None = Field(
        default=None,
        description=(
            "gains of the auxiliary backstepping law h: mpc4amvs = all ones (Shen et al."
            " 2018, the paper's cases); certificate = Kp = Kd = (800, 800, 80), Lambda = 1"
            " scaled by the vehicle's inertia M_i / M_i,Falcon (docs/theory.md section 7.6);"
            " custom = [controller.gains]; default: custom if [controller.gains] is set,"
            " else mpc4amvs"
        ),
    )
    gains: BacksteppingGains | None = Field(
        default=None,
        description="[controller.gains] of the auxiliary law (auxiliary_gains = 'custom')",
    )
    contraction: Literal["sampled", "instantaneous"] = Field(
        default="instantaneous",
        description=(
            "instantaneous: V_dot(x_k, T_0) <= V_dot(x_k, T_h) at t_k (seed eq. 9f);"
            " sampled: V(t_k+1, F(x_k, T_0)) <= V(t_k+1, F(x_k, T_h)) on the predictor"
        ),
    )
    ipopt: IpoptConfig = IpoptConfig()
    solver: Literal["ipopt", "sqp", "rti", "rti-c"] = Field(
        default="ipopt",
        description=(
            "ipopt: exact NLP solve; sqp: converged SQP; rti: one QP per sample; rti-c: the"
            " rti step as generated C (auv-lmpc codegen), built once with the C compiler"
        ),
    )
    qp: QPConfig = QPConfig()
    offset_free: bool = Field(
        default=False,
        description="predict and compensate with the estimator's current and force bias",
    )
    candidate_tube: PositiveFloat | None = Field(
        default=None,
        description=(
            "N per thruster: keep the first move within this of the candidate T_h"
            " (|T_0 - T_h| <= candidate_tube; docs/theory.md section 7.5), at most"
            " thrust_rate_max * sampling_period; default: no such bound"
        ),
    )

    @field_validator("candidate_tube")
    @classmethod
    def _tube_within_rate(cls, v: float | None, info: ValidationInfo) -> float | None:
        rate, delta = info.data.get("thrust_rate_max"), info.data.get("sampling_period")
        if v is not None and rate is not None and delta is not None:
            check_candidate_tube(v, rate * delta)
        return v

    @field_validator("Q", "P")
    @classmethod
    def _six(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if len(v) != 6:
            raise ValueError(f"needs 6 entries (x, y, psi, u, v, r), got {len(v)}")
        return v

    @property
    def auxiliary_gains_name(self) -> AuxiliaryGainsName:
        """``auxiliary_gains`` with its default resolved (``"custom"`` when
        ``[controller.gains]`` is set, else ``"mpc4amvs"``)."""
        if self.auxiliary_gains is not None:
            return self.auxiliary_gains
        return "custom" if self.gains is not None else "mpc4amvs"

    def vehicle_gains(self, params: VehicleParams) -> BacksteppingGains:
        """The auxiliary law's gains on ``params`` (see ``auxiliary_gains``).

        Raises
        ------
        ScenarioError
            If ``auxiliary_gains`` names a preset and ``[controller.gains]`` sets other
            gains (the two would conflict), or ``"custom"`` is asked for without
            ``[controller.gains]``.
        """
        name = self.auxiliary_gains_name
        if name == "custom":
            if self.gains is None:
                raise ScenarioError(
                    "controller.auxiliary_gains = 'custom' needs a [controller.gains] table;"
                    " add it, or name a preset: 'mpc4amvs' or 'certificate'"
                )
            return self.gains
        preset = auxiliary_gains_preset(name, params)
        if self.gains is not None and self.gains != preset:
            raise ScenarioError(
                f"controller.auxiliary_gains = {name!r} defines the gains ({_gains_text(preset)}"
                f" on vehicle {params.name!r}), but [controller.gains] sets"
                f" {_gains_text(self.gains)}; remove one of them, or set auxiliary_gains ="
                " 'custom' to use [controller.gains]"
            )
        return preset

    def problem(self, params: VehicleParams, reference: Reference) -> LMPCProblem:
        """The tracking problem these settings describe (independent of the solver)."""
        if len(self.R) != params.n_thrusters:
            raise ScenarioError(
                f"controller.R: needs {params.n_thrusters} entries (one per thruster of "
                f"vehicle {params.name!r}), got {len(self.R)}"
            )
        return LMPCProblem(
            params=params,
            reference=reference,
            law=BacksteppingLaw(params, self.vehicle_gains(params)),
            sampling_period=self.sampling_period,
            horizon=self.horizon,
            weights=OCPWeights(np.array(self.Q), np.array(self.R), np.array(self.P)),
            limits=self.limits(params),
            contraction=self.kind == "lmpc",
            contraction_form=self.contraction,
            rk4_substeps=self.resolved_rk4_substeps(params),
            name=self.kind,
            offset_free=self.offset_free,
            candidate_tube=self.candidate_tube,
        )

    def resolved_rk4_substeps(self, params: VehicleParams) -> int:
        """``rk4_substeps``, or for ``"auto"`` the fewest that keep RK4 well inside its
        stability region on ``params`` (:func:`auv_lmpc.step_size.rk4_substeps_for`).

        Raises
        ------
        ScenarioError
            If an explicit value is too few (RK4 unstable at the vehicle's fastest rate).
        """
        t_max = self.thrust_max if self.thrust_max is not None else params.thrust_max
        if self.rk4_substeps == "auto":
            rate = fastest_damping_rate(params, t_max)
            need = (
                rk4_substeps_for(params, self.sampling_period, t_max)
                if math.isfinite(self.sampling_period * rate)
                else None
            )
            if need is None or need > MAX_RK4_SUBSTEPS:
                raise ScenarioError(
                    f"controller.rk4_substeps: vehicle {params.name!r} has a fastest time"
                    f" constant of {1 / rate:.3g} s, which needs more than {MAX_RK4_SUBSTEPS}"
                    f" RK4 substeps per sampling_period = {self.sampling_period:g} s: lower"
                    " the sampling period, or check the vehicle file's damping and inertia"
                )
            return need
        problem = check_rk4_substeps(params, self.sampling_period, t_max, self.rk4_substeps)
        if problem is not None:
            raise ScenarioError(f"controller.rk4_substeps: {problem}")
        return int(self.rk4_substeps)

    def build(self, params: VehicleParams, reference: Reference) -> Controller:
        """Instantiate the controller for ``params`` and ``reference``."""
        problem = self.problem(params, reference)
        if self.solver == "rti-c":
            return self.build_compiled(problem)
        if self.solver == "ipopt":
            return DynamicLMPC(
                problem,
                solver_options={"ipopt.max_iter": self.ipopt.max_iter, "ipopt.tol": self.ipopt.tol},
                deadline=self.deadline,
                deadline_clock=self.deadline_clock,
            )
        return RealTimeLMPC(
            problem,
            mode=self.solver,
            qp_solver=self.qp.solver,
            max_sqp_iterations=self.qp.max_sqp_iterations,
            sqp_tol=self.qp.sqp_tol,
            compile_qp_data=self.qp.compile,
            deadline=self.deadline,
            line_search=self.qp.line_search,
            deadline_clock=self.deadline_clock,
        )

    def build_compiled(self, problem: LMPCProblem) -> Controller:
        """The ``rti-c`` controller: the generated C of the ``rti`` step (built once, cached).

        Raises
        ------
        ScenarioError
            (a :class:`~auv_lmpc.codegen.CodegenError`) without a C compiler or for a setting
            the generated C does not implement.
        """
        from auv_lmpc.codegen.controller import CompiledLMPC, check_config
        from auv_lmpc.codegen.generate import CodegenOptions

        check_config(self)
        options = CodegenOptions(
            self.qp.max_sqp_iterations, self.qp.sqp_tol, self.deadline, self.qp.line_search
        )
        return CompiledLMPC(problem, options=options)

    def limits(self, params: VehicleParams) -> InputLimits:
        """Thrust magnitude and per-step limits."""
        return _thrust_limits(params, self.thrust_max, self.thrust_rate_max, self.sampling_period)


def _thrust_limits(
    params: VehicleParams,
    thrust_max: float | None,
    rate_max: float,
    sampling_period: float,
    field: str = "controller.thrust_max",
) -> InputLimits:
    """Thrust limits of a thrust-commanding controller, checked against the vehicle's.

    The vehicle's per-thruster forward and reverse limits, capped at ``±thrust_max`` when
    the scenario sets one (it may not exceed the vehicle's largest forward limit).
    """
    upper, lower = params.thrust_upper, params.thrust_lower
    if thrust_max is not None:
        if thrust_max > params.thrust_max:
            raise ScenarioError(
                f"{field} ({thrust_max:g} N) exceeds the thruster limit of vehicle "
                f"{params.name!r} ({params.thrust_max:g} N); lower it or edit the vehicle file"
            )
        upper, lower = np.minimum(upper, thrust_max), np.maximum(lower, -thrust_max)
    n = params.n_thrusters
    return InputLimits(upper, np.full(n, rate_max * sampling_period), lower=lower)


TUNED_BACKSTEPPING_GAINS = BacksteppingGains(
    Lambda=(1.0, 1.0, 1.0), Kp=(800.0, 800.0, 80.0), Kd=(800.0, 800.0, 80.0)
)
"""Gains of the stand-alone backstepping baseline, tuned on Case 1 and Case 2 (sweep of
``Kp = Kd`` over 1-1000 in x, y and 10-100 in yaw): position IAE 0.68 / 1.16 m s. The
MPC4AMVs gains (all ones), which the LMPC uses as its auxiliary law, give 28.8 / 5.9 m s
because ``Kp = 1 N/m`` is a negligible spring for a 284 kg vehicle."""


class _ForceLawConfig(BaseModel):
    """Settings shared by the explicit thrust laws (backstepping, PID): sampling period
    and thrust limits."""

    model_config = _STRICT
    kind: str
    sampling_period: SamplingPeriod = 0.2
    thrust_max: PositiveFloat | None = Field(
        default=None, description="N per thruster; default: the vehicle file's limit"
    )
    thrust_rate_max: ThrustRate = Field(default=1000.0, description="N/s per thruster")
    offset_free: bool = Field(
        default=False, description="subtract the force of the estimated current and bias"
    )

    def limits(self, params: VehicleParams) -> InputLimits:
        """Thrust magnitude and per-step limits."""
        return _thrust_limits(params, self.thrust_max, self.thrust_rate_max, self.sampling_period)


class BacksteppingConfig(_ForceLawConfig):
    """The backstepping law alone, allocated with ``B^+`` and clipped to the thrust and
    rate limits (``kind = "backstepping"``)."""

    kind: Literal["backstepping"] = "backstepping"
    gains: BacksteppingGains = TUNED_BACKSTEPPING_GAINS

    def vehicle_gains(self, params: VehicleParams) -> BacksteppingGains:
        """The gains used on ``params``: the scenario's if it sets them, else the tuned
        Falcon gains with ``Kp``, ``Kd`` scaled by the vehicle's inertia ``M_i / M_i,Falcon``
        (the same closed-loop frequencies; unchanged on the Falcon)."""
        if "gains" in self.model_fields_set:
            return self.gains
        return scaled_backstepping_gains(self.gains, params)

    def build(self, params: VehicleParams, reference: Reference) -> Controller:
        """Instantiate the controller for ``params`` and ``reference``."""
        return BacksteppingController(
            params,
            reference,
            BacksteppingLaw(params, self.vehicle_gains(params)),
            sampling_period=self.sampling_period,
            limits=self.limits(params),
            name=self.kind,
            offset_free=self.offset_free,
        )


class PIDConfig(_ForceLawConfig):
    """Nonlinear PID + reference feed-forward with anti-windup (``kind = "pid"``)."""

    kind: Literal["pid"] = "pid"
    gains: PIDGains = PIDGains()

    def vehicle_gains(self, params: VehicleParams) -> PIDGains:
        """The gains used on ``params``: the scenario's if it sets them, else the default
        pole placement (:class:`PIDGains`) redone for the vehicle's inertia (gains times
        ``M_i / M_i,Falcon``) with the integral bound scaled by its thrust limit
        (unchanged on the Falcon)."""
        if "gains" in self.model_fields_set:
            return self.gains
        return scaled_pid_gains(self.gains, params)

    def build(self, params: VehicleParams, reference: Reference) -> Controller:
        """Instantiate the controller for ``params`` and ``reference``."""
        return PIDController(
            params,
            reference,
            self.vehicle_gains(params),
            sampling_period=self.sampling_period,
            limits=self.limits(params),
            name=self.kind,
            offset_free=self.offset_free,
        )


class InnerLoopConfig(BaseModel):
    """The inner velocity loop of the cascade (used when the vehicle is dynamic)."""

    model_config = _STRICT
    inner_steps: int = Field(
        default=1,
        ge=1,
        le=100,
        description="inner samples per outer sample (default 1: the LMPC's rate)",
    )
    gains: VelocityGains = VelocityGains()
    thrust_max: PositiveFloat | None = Field(
        default=None, description="N per thruster; default: the vehicle file's limit"
    )
    thrust_rate_max: ThrustRate = Field(
        default=1000.0, description="N/s per thruster; per inner step: rate * inner period"
    )


class _VelocityCommands:
    """The part shared by the controllers that command surge speed and yaw rate (the
    kinematic LMPC, the LOS baseline): their command limits and, on a dynamic vehicle,
    the velocity loop ``[controller.inner]`` under them."""

    if TYPE_CHECKING:
        kind: str
        sampling_period: float
        speed_max: float
        yaw_rate_max: float
        acceleration_max: float
        yaw_acceleration_max: float
        inner: InnerLoopConfig

    def command_limits(self) -> InputLimits:
        """Limits of the command ``[v, w]``: magnitude and per-step change."""
        return InputLimits(
            np.array([self.speed_max, self.yaw_rate_max]),
            np.array([self.acceleration_max, self.yaw_acceleration_max]) * self.sampling_period,
        )

    def thrust_limits(self, params: VehicleParams) -> InputLimits:
        """Thrust limits of the cascade, per inner step."""
        inner = self.inner
        period = self.sampling_period / inner.inner_steps
        return _thrust_limits(
            params, inner.thrust_max, inner.thrust_rate_max, period, "controller.inner.thrust_max"
        )

    def limits(self, params: VehicleParams | None) -> InputLimits:
        """The limits of what the controller returns: the command limits on the kinematic
        vehicle (``params is None``), the thrust limits in the cascade."""
        return self.command_limits() if params is None else self.thrust_limits(params)

    def _cascade(self, outer: Any, params: VehicleParams | None) -> Controller:
        """``outer`` alone on the kinematic vehicle, else over the velocity loop."""
        if params is None:
            return cast(Controller, outer)
        period = self.sampling_period / self.inner.inner_steps
        inner = VelocityController(params, self.inner.gains, self.thrust_limits(params), period)
        return CascadeController(
            outer, inner, inner_steps=self.inner.inner_steps, name=f"{self.kind} (cascade)"
        )


class KinematicLMPCConfig(_VelocityCommands, BaseModel):
    """The seed's kinematic LMPC (eqs. 10–14), ``kind = "lmpc-kinematic"``.

    On ``[vehicle] model = "kinematic"`` it commands the unicycle directly; on a dynamic
    vehicle (``"falcon"``) it is the outer loop of a cascade over the velocity loop
    ``[controller.inner]``.
    """

    model_config = _STRICT
    kind: Literal["lmpc-kinematic"] = "lmpc-kinematic"
    sampling_period: SamplingPeriod = 0.2
    horizon: int = Field(default=7, ge=1, le=500)
    Q: tuple[Weight, Weight, Weight] = Field(
        default=(100.0, 100.0, 10.0), description="weights on x_e (m), y_e (m), th_e (rad)"
    )
    R: tuple[Weight, Weight] = Field(
        default=(1.0, 1.0), description="weights on u_e1 (m/s), u_e2 (rad/s)"
    )
    P: tuple[Weight, Weight, Weight] = (100.0, 100.0, 10.0)
    speed_max: CommandSpeed = Field(default=1.5, description="|v| limit, m/s")
    yaw_rate_max: CommandYawRate = Field(default=2.0, description="|w| limit, rad/s")
    acceleration_max: Acceleration = Field(
        default=1.0, description="|dv/dt| limit, m/s^2; per step: value * sampling_period"
    )
    yaw_acceleration_max: YawAcceleration = Field(
        default=2.5, description="|dw/dt| limit, rad/s^2; per step: value * sampling_period"
    )
    rk4_substeps: int = Field(default=1, ge=1, le=MAX_RK4_SUBSTEPS)
    deadline: Deadline = None
    deadline_clock: DeadlineClockSetting = "cpu"
    gains: KinematicGains = KinematicGains()
    ipopt: IpoptConfig = IpoptConfig()
    inner: InnerLoopConfig = InnerLoopConfig()

    def build(self, params: VehicleParams | None, reference: Reference) -> Controller:
        """The kinematic LMPC (``params is None``: kinematic vehicle) or the cascade."""
        outer = KinematicLMPC(
            reference,
            KinematicLaw(self.gains),
            sampling_period=self.sampling_period,
            horizon=self.horizon,
            weights=OCPWeights(np.array(self.Q), np.array(self.R), np.array(self.P)),
            limits=self.command_limits(),
            rk4_substeps=self.rk4_substeps,
            solver_options={"ipopt.max_iter": self.ipopt.max_iter, "ipopt.tol": self.ipopt.tol},
            deadline=self.deadline,
            deadline_clock=self.deadline_clock,
            name=self.kind,
        )
        return self._cascade(outer, params)


class LOSConfig(_VelocityCommands, BaseModel):
    """LOS guidance with a PI heading and surge-speed law (``kind = "los-pid"``,
    :mod:`auv_lmpc.controllers.los`): the classical baseline of an underactuated craft.

    It commands surge speed and yaw rate like the kinematic LMPC, within the same command
    limits (defaults equal), over the same velocity loop ``[controller.inner]`` on a
    dynamic vehicle; on the kinematic vehicle it drives the unicycle directly.
    """

    model_config = _STRICT
    kind: Literal["los-pid"] = "los-pid"
    sampling_period: SamplingPeriod = 0.2
    gains: LOSGains = LOSGains()
    speed_max: CommandSpeed = Field(default=1.5, description="|u_c| limit, m/s")
    yaw_rate_max: CommandYawRate = Field(default=2.0, description="|r_c| limit, rad/s")
    acceleration_max: Acceleration = Field(
        default=1.0, description="|du_c/dt| limit, m/s^2; per step: value * sampling_period"
    )
    yaw_acceleration_max: YawAcceleration = Field(
        default=2.5, description="|dr_c/dt| limit, rad/s^2; per step: value * sampling_period"
    )
    inner: InnerLoopConfig = InnerLoopConfig()

    def build(self, params: VehicleParams | None, reference: Reference) -> Controller:
        """The guidance alone (``params is None``: kinematic vehicle) or over the
        velocity loop."""
        outer = LOSGuidance(
            reference, self.gains, self.sampling_period, self.command_limits(), name=self.kind
        )
        return self._cascade(outer, params)


VELOCITY_COMMAND_CONFIGS = (KinematicLMPCConfig, LOSConfig)
"""Controllers that command surge speed and yaw rate (over the velocity loop on a
dynamic vehicle): they apply to the kinematic and to underactuated vehicles."""

ControllerConfig = Annotated[
    LMPCConfig | BacksteppingConfig | PIDConfig | KinematicLMPCConfig | LOSConfig,
    Field(discriminator="kind"),
]


def controller_config_classes() -> dict[str, type[BaseModel]]:
    """The registry of controller ``kind`` -> scenario config class."""
    union = get_args(ControllerConfig)[0]
    members = get_args(union) or (union,)
    out: dict[str, type[BaseModel]] = {}
    for member in members:
        for kind in get_args(member.model_fields["kind"].annotation):
            out[str(kind)] = member
    return out


__all__ = [
    "BacksteppingConfig",
    "ControllerConfig",
    "InnerLoopConfig",
    "IpoptConfig",
    "KinematicLMPCConfig",
    "LMPCConfig",
    "LOSConfig",
    "PIDConfig",
    "QPConfig",
    "TUNED_BACKSTEPPING_GAINS",
    "VELOCITY_COMMAND_CONFIGS",
    "controller_config_classes",
]
