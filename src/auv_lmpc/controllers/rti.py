"""Real-time iterations (``solver = "rti"``) and converged SQP (``solver = "sqp"``) for the
dynamic LMPC.

Both solve the same OCP as :class:`~auv_lmpc.controllers.lmpc.DynamicLMPC` (one
:class:`~auv_lmpc.controllers.ocp.TrackingOCP`) by Gauss–Newton SQP on the QP of
:mod:`auv_lmpc.controllers.qp` (the cost is a sum of squares, so the Gauss–Newton
Hessian is the exact Hessian of the cost):

``"rti"``
    One QP per sample (Diehl's real-time iteration), linearised at the shifted previous
    solution — one CasADi call, a full step. At the first sample (no previous solution)
    it iterates to convergence from the auxiliary-law rollout, as ``"sqp"`` does. With the
    sampled contraction row, a first move that fails the exact row is followed by full
    SQP steps from the answer (at most :data:`ROW_ITERATIONS`).
``"sqp"``
    QPs until the scaled QP step ``max(|ΔX|, |ΔT| / T_max)`` is below ``sqp_tol`` or
    ``max_sqp_iterations`` is reached (then the step reports ``success = False`` and
    falls back), each step globalised by a backtracking line search on the exact ℓ1
    merit function (:mod:`auv_lmpc.controllers.merit`; full Gauss–Newton steps cycle or
    run away from far starts).

Every guarantee of the exact mode is kept by the shared
:meth:`~auv_lmpc.controllers.lmpc_base.LMPCBase.check`: the first move must satisfy the
thrust and rate limits and the contraction constraint, or the admissible auxiliary
thrust is applied and a fallback recorded; a failed QP solve is a fallback too.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from auv_lmpc.controllers.base import StepStatus
from auv_lmpc.controllers.contraction import sampled_tolerance
from auv_lmpc.controllers.guard import DeadlineClock, SolveOutcome, failed
from auv_lmpc.controllers.lmpc_base import LMPCBase, LMPCProblem, StepProblem
from auv_lmpc.controllers.merit import L1MeritLineSearch
from auv_lmpc.controllers.qp import make_qp, resolve_qp_solver

SolverMode = Literal["rti", "sqp"]
ROW_ITERATIONS = 8
"""SQP steps at most added to a real-time iteration whose first move fails the exact
sampled row (:meth:`RealTimeLMPC._row_iterations`)."""


class RealTimeLMPC(LMPCBase):
    """The dynamic LMPC solved by real-time iterations or SQP.

    With ``contraction_form = "sampled"`` each QP carries the sampled row linearised at
    its linearisation point's first move and the row's curvature weighted by its
    multiplier from the previous QP; a real-time iteration whose first move fails the
    exact row continues with SQP steps; the answer check evaluates the row exactly.

    Parameters
    ----------
    problem
        The tracking problem (:class:`~auv_lmpc.controllers.lmpc_base.LMPCProblem`).
    mode
        ``"rti"`` (one QP per sample) or ``"sqp"`` (QPs to convergence).
    qp_solver
        ``"auto"`` or a name from :data:`auv_lmpc.controllers.qp.QP_SOLVERS`.
    qp_options
        Options of the QP solver's CasADi plugin (merged over the defaults).
    max_sqp_iterations
        QP solves per sample at most in ``"sqp"`` mode (and at a cold ``"rti"`` sample); the
        deadline bounds their time. Gauss–Newton converges only linearly from far starts
        (it omits the dynamics' curvature), so 50 QPs left 2 % of the steps of the
        randomized scenarios of ``auv-lmpc fallbacks`` unconverged, 200 leave 0.6 %.
    sqp_tol
        Convergence tolerance on the scaled step.
    compile_qp_data
        Generate C code for the QP data function and compile it with the system C compiler
        at first use (cached in the user cache directory): ``True``, ``False``, or
        ``"auto"`` (compile when a compiler is found, else evaluate in the CasADi VM; the
        scenario default). Whether it was compiled is :attr:`qp_data_compiled`.
    deadline
        Compute-time budget of each step's QPs (s of CPU time, or of wall-clock time with
        ``deadline_clock = "wall"``); ``None``: the sampling period. The SQP loop stops and
        falls back (``fallback-deadline``) once it is exceeded.
    line_search
        Globalise the SQP iterations (``"sqp"``, and the first ``"rti"`` sample) with the
        ℓ1-merit line search of :mod:`auv_lmpc.controllers.merit` (default); ``False``
        takes full steps.
    deadline_clock
        ``"cpu"`` (default) or ``"wall"``: what the deadline measures (see
        :class:`~auv_lmpc.controllers.lmpc_base.LMPCBase`).
    row_curvature
        With the sampled contraction (default ``True``): the QP's ``T_0`` block carries
        the row's curvature weighted by its multiplier (:meth:`QPIteration.solve
        <auv_lmpc.controllers.qp.QPIteration.solve>`), and a real-time iteration whose
        first move fails the exact row continues with SQP steps
        (:meth:`_row_iterations`). ``False``: the row linearised only, as before both were
        built (kept for the comparison of ``scripts/sampled_row_report.py``).

    Examples
    --------
    >>> from auv_lmpc.scenario import load_scenario
    >>> sc = load_scenario("case1")
    >>> ctrl = sc.controller.model_copy(update={"solver": "rti"}).build(
    ...     sc.vehicle_params, sc.build_reference())
    >>> ctrl.mode, ctrl.qp_solver
    ('rti', 'daqp')
    """

    def __init__(
        self,
        problem: LMPCProblem,
        *,
        mode: SolverMode = "rti",
        qp_solver: str = "auto",
        qp_options: dict[str, Any] | None = None,
        max_sqp_iterations: int = 200,
        sqp_tol: float = 1e-6,
        compile_qp_data: bool | str = False,
        deadline: float | None = None,
        line_search: bool = True,
        deadline_clock: DeadlineClock = "cpu",
        row_curvature: bool = True,
    ) -> None:
        if mode not in ("rti", "sqp"):
            raise ValueError(f"mode must be 'rti' or 'sqp', got {mode!r}")
        if max_sqp_iterations < 1:
            raise ValueError("max_sqp_iterations must be at least 1")
        if not sqp_tol > 0:
            raise ValueError("sqp_tol must be positive")
        super().__init__(problem, deadline=deadline, deadline_clock=deadline_clock)
        u_next = self.ocp._u_index[1 if problem.horizon > 1 else 0]
        self._u_shift = slice(int(u_next[0]), int(u_next[-1]) + 1)
        self.mode = mode
        self.qp_solver = resolve_qp_solver(qp_solver, problem.horizon)
        self.max_sqp_iterations = int(max_sqp_iterations)
        self.sqp_tol = float(sqp_tol)
        # the sampled row's curvature in the QP's T_0 block (Lagrangian term, Gauss-Newton)
        self.qp = make_qp(
            self.ocp,
            self.qp_solver,
            qp_options,
            shift=self._shift,
            compile_data=compile_qp_data,
            row_residual=self.next_lyapunov.residual if self.sampled and row_curvature else None,
        )
        self._row_weight = 0.0
        self._curvature = self.qp.row_curvature
        self.row_iterations = ROW_ITERATIONS if self._curvature else 0
        self.qp_data_compiled = bool(self.qp.compiled)
        self.globalise = bool(line_search)
        self.line_search = L1MeritLineSearch(self.ocp)
        scale = np.ones(self.ocp.n_w)
        for idx in self.ocp._u_index:
            scale[idx] = problem.limits.bound
        self._inv_scale = 1.0 / scale

    exact_sampled_row = False

    def _forget(self) -> None:
        """Drop the sampled row's multiplier (the next QP starts without its curvature)."""
        self._row_weight = 0.0

    def _qp(self, w_bar: np.ndarray, p: np.ndarray, shifted: bool = False) -> np.ndarray:
        """One QP; with the sampled row, its curvature weighted by the row's multiplier
        from the previous QP, which the answer's multiplier then replaces."""
        if not self._curvature:
            return self.qp(w_bar, p, shifted=shifted)
        w, self._row_weight = self.qp.solve(w_bar, p, shifted=shifted, row_weight=self._row_weight)
        return w

    def _row_iterations(
        self, problem: StepProblem, w: np.ndarray, tic: float
    ) -> tuple[np.ndarray, int]:
        """Continue a real-time iteration whose first move fails the exact sampled row
        with full SQP steps from its answer (the dynamics and the row re-linearised at
        it), until the row holds within the answer check's tolerance, the step converges
        or :data:`ROW_ITERATIONS` QPs were added (or the deadline passed). The one QP
        satisfies the row linearised at the shifted guess, and ``phi`` is convex, so a
        long first move overshoots the row's true boundary. Returns the answer and the
        QPs added."""
        if not self.sampled or problem.x_ref is None:
            return w, 0
        tol = sampled_tolerance(problem.row_scale)
        for extra in range(self.row_iterations):
            T_0 = w[self._u0]
            if self._predicted_next(problem, T_0) <= problem.V_next_aux + tol:
                return w, extra
            if self.clock() - tic > self.deadline_s:
                return w, extra
            p = self.row_parameters(problem, T_0)
            w_qp = self._qp(w, p)
            converged = float(np.max(np.abs(w_qp - w) * self._inv_scale)) <= self.sqp_tol
            w = w_qp
            if converged:
                return w, extra + 1
        return w, self.row_iterations

    def run_summary(self) -> dict[str, int | float | bool]:
        """Run-level record: whether the QP data ran compiled (``qp.compile``), and the
        integral action's (:meth:`LMPCBase.run_summary`)."""
        return {**super().run_summary(), "qp_data_compiled": self.qp_data_compiled}

    def _solve(self, problem: StepProblem) -> SolveOutcome:
        """One QP at the shifted previous solution (``"rti"``), or QPs to convergence
        (``"sqp"``, and ``"rti"`` whenever there is no previous solution: at the first
        sample and after a fallback, starting from the auxiliary roll-out). An RTI start
        that does not converge within ``max_sqp_iterations`` is still passed on; the answer
        checks and the fallback apply to it as to every answer. Between QPs the loop checks
        the deadline and stops with ``fallback-deadline`` once it is exceeded; a QP failure
        (any exception) is turned into a fallback by the guard around this call."""
        clock = self.clock
        tic = clock()
        if self.mode == "rti" and self._w is not None:
            # The shifted guess's first move is the previous solution's second one.
            p = self.row_parameters(problem, self._w[self._u_shift])
            w = self._qp(self._w, p, shifted=True)
            w, extra = self._row_iterations(problem, w, tic)
            return SolveOutcome(w, True, "rti", 1 + extra, clock() - tic)
        w = self.initial_guess(problem)
        iterations = 0
        converged = False
        mu = 0.0
        while iterations < self.max_sqp_iterations:
            if clock() - tic > self.deadline_s:
                message = f"deadline: stopped after {iterations} QPs"
                return failed(message, StepStatus.FALLBACK_DEADLINE, iterations, clock() - tic)
            p = self.row_parameters(problem, w[self._u0])
            w_qp = self._qp(w, p)
            iterations += 1
            if float(np.max(np.abs(w_qp - w) * self._inv_scale)) <= self.sqp_tol:
                w, converged = w_qp, True
                break
            if self.globalise:
                ls = self.line_search.step(w, w_qp, p, mu)
                if not ls.accepted:
                    message = f"line search failed after {iterations} QPs"
                    return SolveOutcome(w, False, message, iterations, clock() - tic)
                w, mu = ls.w, ls.mu
            else:
                w = w_qp
        message = "converged" if converged else "max_sqp_iterations reached"
        # RTI accepts the unconverged first iterate (the checks still apply); SQP does not.
        success = converged or self.mode == "rti"
        return SolveOutcome(w, success, message, iterations, clock() - tic)


__all__ = ["ROW_ITERATIONS", "RealTimeLMPC", "SolverMode"]
