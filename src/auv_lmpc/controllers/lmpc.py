"""The dynamic Lyapunov-based MPC of seed eq. 9 solved exactly with IPOPT (and, without
eq. 9f, a plain NMPC).

The shared steps (auxiliary law, contraction row, answer checks, fallback, warm start)
are in :mod:`auv_lmpc.controllers.lmpc_base`; this module adds the IPOPT solve: the OCP
of :mod:`auv_lmpc.controllers.ocp` as one ``nlpsol`` built once (``expand``), warm
started from the shifted previous solution and multipliers.
"""

from __future__ import annotations

from typing import Any

from auv_lmpc.backstepping import BacksteppingLaw
from auv_lmpc.controllers.ipopt import (
    DEFAULT_IPOPT_OPTIONS,
    Multipliers,
    ipopt_solver,
    solve_ipopt,
)
from auv_lmpc.controllers.lmpc_base import (
    CONTRACTION_TOL,
    LIMIT_TOL,
    LMPCBase,
    SolveOutcome,
    StepProblem,
)
from auv_lmpc.controllers.ocp import OCPWeights
from auv_lmpc.limits import InputLimits
from auv_lmpc.reference import Reference
from auv_lmpc.vehicle import VehicleParams

__all__ = ["CONTRACTION_TOL", "DEFAULT_IPOPT_OPTIONS", "LIMIT_TOL", "DynamicLMPC"]


class DynamicLMPC(LMPCBase):
    """Lyapunov-based MPC on the full 3-DOF model with thrust and thrust-rate limits.

    Parameters
    ----------
    params, reference, law, sampling_period, horizon, weights, limits, contraction,
    rk4_substeps, name
        As for :class:`~auv_lmpc.controllers.lmpc_base.LMPCBase` (``contraction=False``
        gives the plain NMPC baseline).
    solver_options
        Extra CasADi/IPOPT options, merged over :data:`DEFAULT_IPOPT_OPTIONS`.

    Examples
    --------
    >>> from auv_lmpc.scenario import load_scenario
    >>> ctrl = load_scenario("case1").build_controller()
    >>> ctrl.name
    'lmpc'
    """

    def __init__(
        self,
        params: VehicleParams,
        reference: Reference,
        law: BacksteppingLaw,
        *,
        sampling_period: float,
        horizon: int,
        weights: OCPWeights,
        limits: InputLimits,
        contraction: bool = True,
        rk4_substeps: int = 1,
        solver_options: dict[str, Any] | None = None,
        name: str = "lmpc",
    ) -> None:
        super().__init__(
            params,
            reference,
            law,
            sampling_period=sampling_period,
            horizon=horizon,
            weights=weights,
            limits=limits,
            contraction=contraction,
            rk4_substeps=rk4_substeps,
            name=name,
        )
        self.solver = ipopt_solver("lmpc", self.ocp, solver_options)
        self._warm: Multipliers | None = None

    def _forget(self) -> None:
        self._warm = None

    def _solve(self, problem: StepProblem) -> SolveOutcome:
        answer = solve_ipopt(
            self.solver, self.ocp, self.initial_guess(problem), problem.p, self._warm
        )
        if answer.success:
            self._warm = answer.multipliers
        return SolveOutcome(
            w=answer.w,
            success=answer.success,
            message=answer.message,
            iterations=answer.iterations,
            solver_time_s=answer.solver_time_s,
        )
