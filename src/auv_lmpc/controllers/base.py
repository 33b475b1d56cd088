"""The small interface every controller implements, and the record of one step."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol, runtime_checkable

import numpy as np

from auv_lmpc.limits import InputLimits


class StepStatus(StrEnum):
    """How a controller produced the input it returned."""

    OPTIMAL = "optimal"
    """The optimiser converged and its answer passed every check."""
    FALLBACK_SOLVER = "fallback-solver"
    """The optimiser failed; the auxiliary (Lyapunov) input was applied instead."""
    FALLBACK_INFEASIBLE = "fallback-infeasible"
    """The optimiser's answer violated a constraint; the auxiliary input was applied."""
    LAW = "law"
    """An explicit control law (no optimiser) produced the input."""

    @property
    def is_fallback(self) -> bool:
        """Whether this step applied the fallback input."""
        return self in (StepStatus.FALLBACK_SOLVER, StepStatus.FALLBACK_INFEASIBLE)


@dataclass(frozen=True)
class ControlStep:
    """What a controller returns for one sampling instant.

    Attributes
    ----------
    command : the input to hold over ``[t_k, t_k + delta)`` (thrusts in N for the dynamic
        vehicle; surge speed and yaw rate for the kinematic one)
    status : how it was obtained
    solve_time_s : wall time of the optimiser call (0 for explicit laws)
    iterations : optimiser iterations (0 for explicit laws)
    contraction_margin : ``(V_dot(x, h(x)) - V_dot(x, u)) / |dV_dot/du|`` at the sampling
        instant, in input units, for controllers with a contraction constraint (must be
        ``>= 0`` up to the solver tolerance), ``None`` otherwise
    solver_message : the optimiser's return status, if any
    """

    command: np.ndarray
    status: StepStatus
    solve_time_s: float = 0.0
    iterations: int = 0
    contraction_margin: float | None = None
    solver_message: str = ""
    extras: dict[str, float] = field(default_factory=dict)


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
