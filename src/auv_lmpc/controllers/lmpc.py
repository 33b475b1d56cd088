"""The dynamic Lyapunov-based MPC of seed eq. 9 solved exactly with IPOPT (and, without
eq. 9f, a plain NMPC).

The shared steps (auxiliary law, contraction row, answer checks, fallback, warm start)
are in :mod:`auv_lmpc.controllers.lmpc_base`; this module adds the IPOPT solve: the OCP
of :mod:`auv_lmpc.controllers.ocp` as one ``nlpsol`` built once (``expand``), warm
started from the shifted previous solution and multipliers.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.backstepping import BacksteppingLaw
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

DEFAULT_IPOPT_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-8,
    "ipopt.max_iter": 200,
    "ipopt.mu_strategy": "adaptive",
    "print_time": False,
}


class DynamicLMPC(LMPCBase):
    """Lyapunov-based MPC on the full 3-DOF model with thrust and thrust-rate limits.

    Parameters
    ----------
    params
        Nominal vehicle parameters (predictor model).
    reference
        The reference trajectory.
    law
        The auxiliary Lyapunov-based law ``h`` (backstepping).
    sampling_period
        ``delta`` (s).
    horizon
        ``N`` (steps).
    weights
        Cost weights ``Q``, ``R``, ``P``.
    limits
        Thrust limits: magnitude (N) and per-sample step (N).
    contraction
        Impose the contraction constraint (LMPC). ``False`` gives the plain NMPC baseline.
    rk4_substeps
        RK4 steps per shooting interval of the predictor.
    solver_options
        Extra CasADi/IPOPT options, merged over :data:`DEFAULT_IPOPT_OPTIONS`.
    name
        Label used in results.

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
        opts = {**DEFAULT_IPOPT_OPTIONS, **(solver_options or {})}
        opts["expand"] = True
        self.solver = ca.nlpsol("lmpc", "ipopt", self.ocp.nlp(), opts)
        self._lam_g: np.ndarray | None = None
        self._lam_x: np.ndarray | None = None

    def _forget(self) -> None:
        self._lam_g = self._lam_x = None

    def _solve(self, problem: StepProblem) -> SolveOutcome:
        ocp = self.ocp
        args: dict[str, Any] = {
            "x0": self.initial_guess(problem),
            "p": problem.p,
            "lbx": ocp.lbx,
            "ubx": ocp.ubx,
            "lbg": ocp.lbg,
            "ubg": ocp.ubg,
        }
        if self._lam_g is not None:
            args["lam_g0"], args["lam_x0"] = self._lam_g, self._lam_x
        tic = time.perf_counter()
        sol = self.solver(**args)
        wall = time.perf_counter() - tic
        stats = self.solver.stats()
        success = bool(stats.get("success", False))
        if success:
            self._lam_g = np.asarray(sol["lam_g"]).reshape(-1)
            self._lam_x = np.asarray(sol["lam_x"]).reshape(-1)
        return SolveOutcome(
            w=np.asarray(sol["x"]).reshape(-1),
            success=success,
            message=str(stats.get("return_status", "")),
            iterations=int(stats.get("iter_count", 0)),
            solver_time_s=float(stats.get("t_wall_total", wall)),
        )
