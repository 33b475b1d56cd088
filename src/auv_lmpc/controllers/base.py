"""The small interface every controller implements, the record of one step, and the
shared part of the explicit thrust laws (allocate, clip, hold)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol, runtime_checkable

import numpy as np

from auv_lmpc.backstepping import auxiliary_thrust
from auv_lmpc.limits import InputLimits
from auv_lmpc.reference import Reference
from auv_lmpc.vehicle import VehicleParams, disturbance_force


class StepStatus(StrEnum):
    """How a controller produced the input it returned."""

    OPTIMAL = "optimal"
    """The optimiser converged and its answer passed every check."""
    FALLBACK_SOLVER = "fallback-solver"
    """The optimiser failed; the auxiliary (Lyapunov) input was applied instead."""
    FALLBACK_INFEASIBLE = "fallback-infeasible"
    """The optimiser's answer violated a constraint; the auxiliary input was applied."""
    FALLBACK_DEADLINE = "fallback-deadline"
    """The optimiser ran past the controller's deadline; the auxiliary input was applied
    (whatever the optimiser returned)."""
    LAW = "law"
    """An explicit control law (no optimiser) produced the input."""

    @property
    def is_fallback(self) -> bool:
        """Whether this step applied the fallback input."""
        return self in (
            StepStatus.FALLBACK_SOLVER,
            StepStatus.FALLBACK_INFEASIBLE,
            StepStatus.FALLBACK_DEADLINE,
        )


@dataclass(frozen=True)
class ControlStep:
    """What a controller returns for one sampling instant.

    Attributes
    ----------
    command : the input to hold over ``[t_k, t_k + delta)`` (thrusts in N for the dynamic
        vehicle; surge speed and yaw rate for the kinematic one)
    status : how it was obtained
    solve_time_s : wall time of the optimiser call (``nan`` for explicit laws: no optimiser)
    iterations : optimiser iterations (0 for explicit laws)
    contraction_margin : ``(V_dot(x, h(x)) - V_dot(x, u)) / |dV_dot/du|`` at the sampling
        instant, in input units, for controllers with a contraction constraint (must be
        ``>= 0`` up to the solver tolerance), ``None`` otherwise
    solver_message : the optimiser's return status, if any
    deadline_s : the compute-time budget of the optimiser call (s), ``None`` for explicit
        laws
    compute_time_s : the optimiser call's compute time (s of CPU time, the measure held to
        ``deadline_s``: a longer call falls back), ``None`` for explicit laws
    """

    command: np.ndarray
    status: StepStatus
    solve_time_s: float = float("nan")
    iterations: int = 0
    contraction_margin: float | None = None
    solver_message: str = ""
    deadline_s: float | None = None
    compute_time_s: float | None = None
    extras: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Prediction:
    """The horizon an MPC predicted at its last solve (``controller.last_prediction``).

    Attributes
    ----------
    time : ``(N + 1,)`` instants ``t_k + i delta`` (s)
    states : ``(N + 1, nx)`` predicted states (the dynamic LMPC: ``[x, y, psi, u, v, r]``;
        the kinematic LMPC: the pose ``[x, y, psi]``)
    inputs : ``(N, nu)`` planned inputs, ``inputs[i]`` held on ``[time[i], time[i + 1])``
        (thrusts in N; the kinematic LMPC: ``[v, w]`` in m/s, rad/s)
    reference : ``(N + 1, nx)`` the reference the solve tracked at those instants
    accepted : whether the first planned input passed the checks and was applied (else the
        controller applied its fallback and the plan is the solver's rejected answer)
    """

    time: np.ndarray
    states: np.ndarray
    inputs: np.ndarray
    reference: np.ndarray
    accepted: bool


@runtime_checkable
class Controller(Protocol):
    """A sampled-data feedback controller.

    ``reset`` is called once before a run with the initial time and state and the input
    applied before the run (the reference for rate limits); ``step`` is called at each
    sampling instant with the measured state and returns the input to hold.
    """

    name: str
    sampling_period: float
    limits: InputLimits

    def reset(self, t0: float, state0: np.ndarray, command0: np.ndarray) -> None:
        """Prepare a new run starting at ``t0`` from ``state0``."""
        ...

    def step(self, t: float, state: np.ndarray) -> ControlStep:
        """Return the input to hold over ``[t, t + sampling_period)``."""
        ...


DISTURBANCE_NAMES = ("V_x", "V_y", "b_u", "b_v", "b_r")
"""The components of an estimated disturbance, in order (m/s, m/s, N, N, N m)."""


class DisturbanceError(ValueError):
    """An estimated disturbance handed to ``set_disturbance`` is not five finite numbers.

    The controller keeps the disturbance it had; the closed loop
    (:func:`~auv_lmpc.simulation.simulate`) never hands it one: it holds the last finite
    estimate and counts the step in ``disturbance_held``.
    """


def checked_disturbance(disturbance: np.ndarray) -> np.ndarray:
    """``disturbance`` as a float array of the five components, checked.

    Raises
    ------
    DisturbanceError
        If it has not exactly five components or one of them is not finite (the message
        names them).

    Examples
    --------
    >>> checked_disturbance([0.1, 0.2, 0.0, 0.0, 0.0]).tolist()
    [0.1, 0.2, 0.0, 0.0, 0.0]
    >>> try:
    ...     checked_disturbance([0.1, float("nan"), 0.0, 0.0, 0.0])
    ... except DisturbanceError as exc:
    ...     print(str(exc)[:42])
    set_disturbance: V_y = nan is not finite (
    """
    d = np.asarray(disturbance, dtype=float).reshape(-1)
    if d.size != len(DISTURBANCE_NAMES):
        raise DisturbanceError(
            f"set_disturbance: expected the {len(DISTURBANCE_NAMES)} components"
            f" [{', '.join(DISTURBANCE_NAMES)}], got {d.size} numbers"
        )
    bad = [f"{n} = {v}" for n, v in zip(DISTURBANCE_NAMES, d, strict=True) if not np.isfinite(v)]
    if bad:
        raise DisturbanceError(
            f"set_disturbance: {', '.join(bad)} {'is' if len(bad) == 1 else 'are'} not finite"
            " (an estimator that diverged?); the controller keeps its previous disturbance"
        )
    return d.copy()


@runtime_checkable
class DisturbanceAware(Protocol):
    """A controller that can act on an estimated disturbance (offset-free mode).

    When ``offset_free`` is set, the closed loop calls ``set_disturbance`` before each
    ``step`` with the estimator's ``[V_x, V_y, b_u, b_v, b_r]``: the earth-fixed current
    (m/s) and the body-frame force bias (N, N, N m), the arguments ``current`` and
    ``tau_ext`` of :func:`auv_lmpc.vehicle.state_derivative`.
    """

    offset_free: bool

    def set_disturbance(self, disturbance: np.ndarray) -> None:
        """Use ``disturbance`` from the next step on."""
        ...


class AllocatedForceLaw:
    """Base of the explicit laws that compute a force ``tau`` and command thrusts.

    Each step allocates ``tau`` with ``T = B^+ tau``, clips it to the thrust box
    intersected with the rate box around the previous thrust and records whether the
    clip changed it in ``ControlStep.extras["saturated"]`` (1.0 or 0.0). Subclasses
    compute ``tau`` and call :meth:`_hold`.

    Parameters
    ----------
    params
        Nominal vehicle parameters (the allocation ``B^+``).
    reference
        The reference trajectory.
    sampling_period
        ``delta`` (s); the thrust is held over each period.
    limits
        Thrust magnitude (N) and per-sample step (N) limits.
    name
        Label used in results.
    offset_free
        Subtract the force ``w(x, d)`` of an estimated disturbance ``d``
        (:func:`~auv_lmpc.vehicle.disturbance_force`, set by :meth:`set_disturbance`) from
        the law's force before allocating it.
    """

    def __init__(
        self,
        params: VehicleParams,
        reference: Reference,
        *,
        sampling_period: float,
        limits: InputLimits,
        name: str,
        offset_free: bool = False,
    ) -> None:
        self.name = name
        self.params = params
        self.reference = reference
        self.sampling_period = float(sampling_period)
        self.limits = limits
        self.offset_free = offset_free
        self._T_prev = np.zeros(params.n_thrusters)
        self.last_prediction: Prediction | None = None
        """Always ``None``: an explicit law predicts nothing."""
        self._disturbance = np.zeros(5)

    def reset(self, t0: float, state0: np.ndarray, command0: np.ndarray) -> None:
        """Start from the thrust ``command0`` applied before ``t0``."""
        self._T_prev = np.asarray(command0, dtype=float).copy()
        self._disturbance = np.zeros(5)

    def set_disturbance(self, disturbance: np.ndarray) -> None:
        """The estimated ``[V_x, V_y, b_u, b_v, b_r]`` from the next step on.

        Raises
        ------
        DisturbanceError
            If it is not five finite numbers (the previous disturbance is kept).
        """
        self._disturbance = checked_disturbance(disturbance)

    def compensated(self, state: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """``tau - w(x, d)`` when offset-free, else ``tau``."""
        if not self.offset_free:
            return tau
        d = self._disturbance
        return tau - disturbance_force(self.params, state, d[0:2], d[2:5])

    def _hold(self, tau: np.ndarray, extras: dict[str, float]) -> tuple[ControlStep, bool]:
        """Allocate and clip ``tau``, remember the thrust; the step (``extras`` then
        ``saturated``) and whether the clip changed the allocated thrust."""
        T, saturated = auxiliary_thrust(self.params, tau, self._T_prev, self.limits)
        self._T_prev = T.copy()
        step = ControlStep(
            command=T,
            status=StepStatus.LAW,
            extras={**extras, "saturated": 1.0 if saturated else 0.0},
        )
        return step, saturated
