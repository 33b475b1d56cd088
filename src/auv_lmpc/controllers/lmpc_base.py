"""What every solver mode of the dynamic LMPC shares (seed eq. 9).

At each sampling instant ``t_k`` with measured state ``x_k`` and previous thrust
``T_{k-1}`` the LMPC

1. evaluates the backstepping law ``tau_h(x_k)`` and the Lyapunov data ``sigma``;
2. forms the admissible auxiliary thrust ``T_h``: the thrust in the thrust box
   intersected with the rate box around ``T_{k-1}`` that comes closest to producing
   ``tau_h`` (:mod:`auv_lmpc.allocation`; ``B^+ tau_h`` wherever that is admissible),
   recording whether ``B T_h = tau_h``;
3. solves the OCP (:mod:`auv_lmpc.controllers.ocp`) with the contraction constraint —
   ``"instantaneous"`` (the seed's): ``c^T T_0 <= c^T T_h``, ``c = B^T sigma / |B^T sigma|``;
   ``"sampled"``: ``V(t_{k+1}, F(x_k, T_0)) <= V(t_{k+1}, F(x_k, T_h))`` on the predictor
   (:mod:`auv_lmpc.controllers.contraction`) — ``T_i = T_h`` is always feasible
   (recursive feasibility by construction, ``docs/theory.md``);
4. checks the answer (limits and contraction within tolerance; the sampled form is
   evaluated exactly, whatever the solver mode) and applies ``T_0`` projected exactly
   onto the limits, or applies ``T_h`` and records a fallback.

With a candidate tube (``candidate_tube = c_T``, N) step 3 also bounds the first move,
``|T_0 - T_h|_inf <= c_T`` (box bounds on ``T_0``; ``T_0 = T_h`` satisfies them), and step 4
checks it and projects onto it: the thrust applied stays within ``c_T`` of the candidate,
the hypothesis of the rate theorem of ``docs/theory.md`` §7.5.

Offset-free (``offset_free = True``): the closed loop hands the controller an estimated
disturbance ``d = [V_x, V_y, b_u, b_v, b_r]`` before each step
(:meth:`LMPCBase.set_disturbance`). The law of step 1 and its ``T_h`` then compensate it
and the OCP of step 3 predicts with it — one disturbance-aware model for the law, the
contraction row and the predictor — so ``T_0 = T_h`` stays feasible by construction.

Step 3 runs inside :func:`~auv_lmpc.controllers.guard.guarded_solve`: whatever the solver
does — raise any exception, return the wrong shape or non-finite numbers, overrun the
deadline (CPU time, or wall-clock time with ``deadline_clock = "wall"``; default: the
sampling period) — the step records a fallback and
applies ``T_h``.

Steps 1, 2 and 4, the reference window, the warm start and the first guess live here
in :class:`LMPCBase`; a solver mode implements only :meth:`LMPCBase._solve` (step 3):
IPOPT in :class:`~auv_lmpc.controllers.lmpc.DynamicLMPC`, real-time iterations and SQP in
:class:`~auv_lmpc.controllers.rti.RealTimeLMPC`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from auv_lmpc._backend import dot, matvec
from auv_lmpc.allocation import ThrustAllocator
from auv_lmpc.backstepping import BacksteppingLaw, BacksteppingOutput, lyapunov_value
from auv_lmpc.casadi_buffer import BufferedFunction
from auv_lmpc.controllers.base import ControlStep, Prediction, StepStatus, checked_disturbance
from auv_lmpc.controllers.contraction import (
    CONTRACTION_FORMS,
    ContractionForm,
    SampledContraction,
    normalised_row,
    sampled_tolerance,
)
from auv_lmpc.controllers.guard import (
    Clock,
    DeadlineClock,
    SolveOutcome,
    guarded_solve,
    log_fallback,
)
from auv_lmpc.controllers.guard import deadline_clock as _deadline_clock
from auv_lmpc.controllers.integral import PositionIntegral, check_integral_time
from auv_lmpc.controllers.ocp import N_DISTURBANCE, NX, OCPWeights, TrackingOCP
from auv_lmpc.limits import InputLimits
from auv_lmpc.reference import Reference, ReferenceSample
from auv_lmpc.vehicle import VehicleParams

CONTRACTION_TOL = 1e-4
"""Tolerance (N) on the normalised contraction constraint ``c^T T_0 <= d`` when checking a
solver's answer."""
LIMIT_TOL = 1e-4
"""Absolute tolerance (N) on thrust and rate limits when checking a solver's answer; an
accepted answer is then projected exactly onto the limits."""


@dataclass(frozen=True)
class StepProblem:
    """The data of one sampling instant's OCP (steps 1–2 above).

    Attributes
    ----------
    state : measured state ``x_k``
    ref : the reference over the horizon (``N + 1`` samples)
    aux : the backstepping law and Lyapunov data at ``x_k``
    T_h : admissible auxiliary thrust (N)
    c, d : the normalised contraction row ``c^T T_0 <= d`` (sampled form in the RTI/SQP
        modes: linearised at ``T_h``)
    p : the OCP parameter vector
    aux_clipped : whether ``tau_h`` is *not* attained, ``B T_h != tau_h`` (no admissible
        thrust produces it); where it is attained the contraction gives the Lyapunov
        decrease of docs/theory.md §7 (recorded per step as ``saturated``)
    x_ref : the reference state over the horizon ``(N + 1, 6)``
    V_next_aux : predicted ``V(t_{k+1}, F(x_k, T_h))``, the bound of the sampled row
    row_scale : ``|d V_next / d T|`` at ``T_h`` (converts the sampled row to N)
    position_shift : the integral action's shift ``s`` (m) added to the measured position
        (``state`` includes it; :mod:`auv_lmpc.controllers.integral`), ``None`` without it
    """

    state: np.ndarray
    ref: ReferenceSample
    aux: BacksteppingOutput
    T_h: np.ndarray
    c: np.ndarray
    d: float
    p: np.ndarray
    aux_clipped: bool = False
    x_ref: np.ndarray | None = None
    V_next_aux: float = float("nan")
    row_scale: float = 0.0
    position_shift: np.ndarray | None = None


REFERENCE_CHUNK = 512
"""Samples of the reference evaluated at once by :class:`ReferenceWindow`."""


class ReferenceWindow:
    """The reference sampled on the controller's grid, evaluated once and sliced per step.

    ``window(t)`` returns the ``N + 1`` samples at ``t + i delta``. Instants on the grid
    ``k delta`` are served from a table of :data:`REFERENCE_CHUNK` samples (or ``N + 1``
    if more) starting at the first instant it must hold; when a window runs past it, the
    next chunk is evaluated from there. Each extension evaluates the same number of
    samples, whatever the run's length (no step pays for a doubling table). Other instants
    are evaluated directly.
    """

    def __init__(self, reference: Reference, sampling_period: float, horizon: int) -> None:
        self.reference = reference
        self.delta = float(sampling_period)
        self.N = int(horizon)
        self._table: ReferenceSample | None = None
        self._state = np.zeros((0, NX))
        self._start = 0
        self._size = 0

    def _extend(self, k: int) -> None:
        """Evaluate the chunk of grid instants ``k, k + 1, ...`` (constant size)."""
        size = max(REFERENCE_CHUNK, self.N + 1)
        self._table = self.reference.evaluate(self.delta * (k + np.arange(size)))
        self._state = self._table.state
        self._start, self._size = k, size

    def window(self, t: float) -> tuple[ReferenceSample, np.ndarray]:
        """Reference samples over the horizon from ``t`` and their stacked state (a copy)."""
        k = int(round(t / self.delta))
        if abs(t - k * self.delta) > 1e-9 * max(1.0, abs(t)) or k < 0:
            ref = self.reference.evaluate(t + self.delta * np.arange(self.N + 1))
            return ref, ref.state
        if k < self._start or k + self.N + 1 > self._start + self._size:
            self._extend(k)
        tab = self._table
        if tab is None:  # pragma: no cover - _extend always sets it
            raise RuntimeError("reference table missing")
        sl = slice(k - self._start, k - self._start + self.N + 1)
        ref = ReferenceSample(
            tab.t[sl],
            tab.eta_d[sl],
            tab.nu_d[sl],
            tab.eta_d_dot[sl],
            tab.eta_d_ddot[sl],
            tab.nu_d_dot[sl],
        )
        return ref, self._state[sl].copy()


def accept_or_fall_back(
    move: np.ndarray | None,
    fallback: np.ndarray,
    previous: np.ndarray,
    limits: InputLimits,
    c: np.ndarray,
    d: float,
    *,
    solver_ok: bool,
    contraction: bool,
    limit_tol: float,
    contraction_tol: float,
) -> tuple[np.ndarray, StepStatus]:
    """The input to apply and how it was obtained (step 4).

    ``move`` (a solver's first move) is accepted only if ``solver_ok``, it is finite, it
    lies within the magnitude and rate limits around ``previous`` up to ``limit_tol`` and,
    if ``contraction``, satisfies ``c^T move <= d + contraction_tol``; it is then
    projected exactly onto the limits. Otherwise ``fallback`` is returned with
    :attr:`StepStatus.FALLBACK_SOLVER` (solver failed or non-finite answer) or
    :attr:`StepStatus.FALLBACK_INFEASIBLE` (a check failed). A ``move`` of the wrong
    shape counts as a failed solve.

    Examples
    --------
    >>> lim = InputLimits(np.array([1.0]), np.array([0.5]))
    >>> kw = dict(solver_ok=True, contraction=True, limit_tol=1e-6, contraction_tol=1e-6)
    >>> u, status = accept_or_fall_back(np.array([0.5 + 1e-9]), np.zeros(1), np.zeros(1),
    ...                                 lim, np.array([1.0]), 1.0, **kw)
    >>> u.tolist(), status.value
    ([0.5], 'optimal')
    >>> accept_or_fall_back(np.array([0.4]), np.zeros(1), np.zeros(1),
    ...                     lim, np.array([1.0]), 0.0, **kw)[1].value
    'fallback-infeasible'
    """
    if not solver_ok or move is None or np.shape(move) != np.shape(fallback):
        return fallback, StepStatus.FALLBACK_SOLVER
    values = np.asarray(move, dtype=float).reshape(-1).tolist()
    if not all(math.isfinite(v) for v in values):
        return fallback, StepStatus.FALLBACK_SOLVER
    # InputLimits.admissible and .project with the box computed once, on Python floats
    # (the same comparisons and the same min(max(move, lo), hi) as NumPy's, elementwise).
    lo, hi = limits.box(previous)
    box = list(zip(values, lo.reshape(-1).tolist(), hi.reshape(-1).tolist(), strict=True))
    ok_limits = all(l_i - limit_tol <= v <= h_i + limit_tol for v, l_i, h_i in box)
    ok_contraction = (not contraction) or dot(c, move) <= d + contraction_tol
    if ok_limits and ok_contraction:
        projected = np.array([min(max(v, l_i), h_i) for v, l_i, h_i in box])
        return projected.reshape(np.shape(move)), StepStatus.OPTIMAL
    return fallback, StepStatus.FALLBACK_INFEASIBLE


@dataclass(frozen=True)
class LMPCProblem:
    """The tracking problem an LMPC solves, declared apart from the solver that solves it
    (every solver mode takes one).

    Attributes
    ----------
    params : nominal vehicle parameters (predictor model)
    reference : the reference trajectory
    law : the auxiliary Lyapunov-based law ``h`` (backstepping)
    sampling_period : ``delta`` (s)
    horizon : ``N`` (steps)
    weights : cost weights ``Q``, ``R``, ``P``
    limits : thrust limits: magnitude (N) and per-sample step (N)
    contraction : impose the contraction constraint (LMPC); ``False`` gives the plain NMPC
    contraction_form : ``"instantaneous"`` (seed eq. 9f) or ``"sampled"`` (the decrease of
        ``V`` at the next sample on the predictor; :mod:`auv_lmpc.controllers.contraction`)
    rk4_substeps : RK4 steps per shooting interval of the predictor
    name : label used in results
    offset_free : predict and compensate with an estimated disturbance (set per step by
        :meth:`LMPCBase.set_disturbance`)
    candidate_tube : ``c_T`` (N): keep the first move within ``c_T`` of the candidate
        ``T_h`` per thruster (``docs/theory.md`` §7.5); ``None`` (default): no such bound
    integral_time : ``T_i`` (s) of the integral action on the estimated position error
        (:mod:`auv_lmpc.controllers.integral`); ``None`` (default): none
    integral_band : (m) the integrator runs only while the estimated position error is
        within it, and its shift never leaves it
    """

    params: VehicleParams
    reference: Reference
    law: BacksteppingLaw
    sampling_period: float
    horizon: int
    weights: OCPWeights
    limits: InputLimits
    contraction: bool = True
    contraction_form: ContractionForm = "instantaneous"
    rk4_substeps: int = 1
    name: str = "lmpc"
    offset_free: bool = False
    candidate_tube: float | None = None
    integral_time: float | None = None
    integral_band: float = 0.05

    def __post_init__(self) -> None:
        if self.contraction_form not in CONTRACTION_FORMS:
            raise ValueError(
                f"contraction must be one of {', '.join(CONTRACTION_FORMS)},"
                f" got {self.contraction_form!r}"
            )
        if self.candidate_tube is not None:
            check_candidate_tube(self.candidate_tube, float(np.min(self.limits.step)))
        if self.integral_time is not None:
            check_integral_time(self.integral_time, self.sampling_period)


def check_candidate_tube(value: float, delta_T: float, field: str = "candidate_tube") -> None:
    """Refuse a tube width that is not a finite number in ``(0, delta_T]``, ``delta_T`` the
    per-sample rate limit (N; ``thrust_rate_max * sampling_period``). The one check of the
    option, for :class:`LMPCProblem` and the scenario's ``[controller]`` alike.

    Raises
    ------
    ValueError
        Naming ``field``, the value and the admissible range.

    Examples
    --------
    >>> check_candidate_tube(50.0, 200.0)
    >>> check_candidate_tube(250.0, 200.0)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: candidate_tube = 250 N exceeds ... Delta T = 200 N ... (0, 200] or remove it
    """
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{field} must be a positive finite number of newtons, got {value!r}")
    if value > delta_T:
        raise ValueError(
            f"{field} = {value:g} N exceeds the per-sample rate limit Delta T = {delta_T:g} N"
            f" (thrust_rate_max * sampling_period); choose a value in (0, {delta_T:g}]"
            " or remove it"
        )


def resolve_deadline(deadline: float | None, sampling_period: float) -> float:
    """The solve deadline (s): ``deadline``, or the sampling period if ``None``.

    Raises
    ------
    ValueError
        If ``deadline`` is not a positive finite number.

    Examples
    --------
    >>> resolve_deadline(None, 0.2), resolve_deadline(0.05, 0.2)
    (0.2, 0.05)
    """
    if deadline is None:
        return float(sampling_period)
    value = float(deadline)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"deadline must be a positive number of seconds, got {deadline!r}")
    return value


class LMPCBase:
    """Shared machinery of the LMPC solver modes; subclasses implement :meth:`_solve`.

    Parameters
    ----------
    problem
        The tracking problem (model, reference, auxiliary law, horizon, weights, limits).
    deadline
        Compute-time budget of each solve (s); a solve that takes longer falls back with
        :attr:`StepStatus.FALLBACK_DEADLINE`. ``None``: the sampling period.
    deadline_clock
        What the deadline measures: ``"cpu"`` (the solver thread's CPU time, the default:
        reproducible on a loaded machine) or ``"wall"`` (elapsed time, what a vehicle's
        real-time loop needs); :func:`~auv_lmpc.controllers.guard.deadline_clock`.

    Attributes
    ----------
    deadline_s : the deadline in use (s)
    deadline_clock : ``"cpu"`` or ``"wall"``
    clock : the clock the compute time is measured on (:func:`time.thread_time` or
        :func:`time.perf_counter`, see :mod:`auv_lmpc.controllers.guard`; tests substitute
        a fake one to exercise the deadline deterministically)
    """

    exact_sampled_row: bool = True
    """Whether the OCP carries the sampled row exactly (nonlinear, IPOPT) or as the linear
    row ``c^T T_0 <= d`` that :meth:`row_parameters` re-linearises (RTI/SQP)."""

    def __init__(
        self,
        problem: LMPCProblem,
        *,
        deadline: float | None = None,
        deadline_clock: DeadlineClock = "cpu",
    ) -> None:
        self.deadline_s = resolve_deadline(deadline, problem.sampling_period)
        self.deadline_clock = deadline_clock
        self.clock: Clock
        self.clock, self._clock_name = _deadline_clock(deadline_clock)
        self.problem = problem
        self.name = problem.name
        self.params = params = problem.params
        self.reference = problem.reference
        self.law = problem.law
        self.sampling_period = float(problem.sampling_period)
        self.limits = problem.limits
        self.contraction = problem.contraction
        self.contraction_form = problem.contraction_form
        self.sampled = problem.contraction and problem.contraction_form == "sampled"
        gains = problem.law.gains

        def next_value(X1: Any, x_ref1: Any) -> Any:
            return lyapunov_value(params, gains, X1, x_ref1)

        self.ocp = TrackingOCP(
            params,
            horizon=problem.horizon,
            sampling_period=problem.sampling_period,
            weights=problem.weights,
            limits=problem.limits,
            contraction=problem.contraction,
            contraction_row=next_value if self.sampled and self.exact_sampled_row else None,
            rk4_substeps=problem.rk4_substeps,
            disturbance=problem.offset_free,
            candidate_tube=problem.candidate_tube,
        )
        self.offset_free = problem.offset_free
        self.candidate_tube = problem.candidate_tube
        self._disturbance = np.zeros(N_DISTURBANCE)
        self.next_lyapunov = SampledContraction(self.ocp.F, params, gains)
        self.allocator = ThrustAllocator(params.B)
        # c and d sit just before the tube centre and the model parameters at the end of p.
        end = self.ocp.p.shape[0] - self.ocp.n_theta - self.ocp.n_tube
        self._cd = slice(end - params.n_thrusters - 1, end)
        self._window = ReferenceWindow(problem.reference, problem.sampling_period, problem.horizon)
        self._shift = self.ocp.shift_function()
        # the predictor and the shift, called from Python on bound buffers
        self._F_call = BufferedFunction(self.ocp.F)
        self._shift_call = BufferedFunction(self._shift)
        self._B_T = np.ascontiguousarray(params.B.T)
        self._u0 = slice(int(self.ocp._u_index[0][0]), int(self.ocp._u_index[0][-1]) + 1)
        self._w: np.ndarray | None = None
        self._T_prev = np.zeros(params.n_thrusters)
        self._last: tuple[StepProblem, np.ndarray | None, StepStatus] | None = None
        self._last_prediction: Prediction | None = None
        self.integral = PositionIntegral.of(problem)

    # ------------------------------------------------------------------ interface
    def reset(self, t0: float, state0: np.ndarray, command0: np.ndarray) -> None:
        """Forget the warm start; ``command0`` is the thrust applied before ``t0``."""
        self._w = None
        self._T_prev = np.asarray(command0, dtype=float).copy()
        self.last_prediction = None
        self._disturbance = np.zeros(N_DISTURBANCE)
        if self.integral is not None:
            self.integral.reset()
        self._forget()

    def run_summary(self) -> dict[str, int | float | bool]:
        """Run-level record: with ``integral_time``, the integral action's largest shift
        (m) and the steps it held outside its band."""
        return {} if self.integral is None else dict(self.integral.summary())

    @property
    def last_prediction(self) -> Prediction | None:
        """The horizon predicted at the last solve (``None`` before it, or if the solver
        returned no answer); built from the last step's answer when first read (a closed
        loop that never reads it does not pay for it)."""
        if self._last is not None:
            self._last_prediction = self._prediction(*self._last)
            self._last = None
        return self._last_prediction

    @last_prediction.setter
    def last_prediction(self, value: Prediction | None) -> None:
        self._last, self._last_prediction = None, value

    def set_disturbance(self, disturbance: np.ndarray) -> None:
        """The estimated ``[V_x, V_y, b_u, b_v, b_r]`` used from the next step on (ignored
        unless ``offset_free``).

        Raises
        ------
        DisturbanceError
            If it is not five finite numbers (the previous disturbance is kept).
        """
        self._disturbance = checked_disturbance(disturbance)

    @property
    def disturbance(self) -> np.ndarray | None:
        """The disturbance the law and the predictor use (``None`` unless offset-free)."""
        return self._disturbance.copy() if self.offset_free else None

    def step(self, t: float, state: np.ndarray) -> ControlStep:
        """Solve the LMPC at ``(t, state)`` and return the thrust to hold (with
        ``integral_time``, at the state shifted by the integral action)."""
        if self.integral is None:
            problem = self.prepare(t, state)
        else:
            problem = self.prepare(t, self.integral.shifted(t, state))
            problem = replace(problem, position_shift=self.integral.shift.copy())
        outcome, compute_time, solve_time = guarded_solve(
            lambda: self._solve(problem),
            n_w=self.ocp.n_w,
            deadline_s=self.deadline_s,
            clock=self.clock,
            clock_name=self._clock_name,
        )
        return self._finish(t, problem, outcome, solve_time, compute_time)

    # ------------------------------------------------------------------ steps 1-2, 4
    def prepare(self, t: float, state: np.ndarray) -> StepProblem:
        """Reference window, auxiliary thrust, contraction row and parameter vector."""
        state = np.asarray(state, dtype=float)
        ref, x_ref = self._window.window(t)
        # Bring the reference heading within pi of the vehicle's (the error is wrapped).
        x_ref[:, 2] += 2 * np.pi * np.round((state[2] - x_ref[0, 2]) / (2 * np.pi))
        dist = self.disturbance
        aux = self.law.evaluate(state, ref, 0, dist)
        alloc = self.allocator.allocate(aux.tau, *self.limits.box(self._T_prev))
        T_h = alloc.thrust
        V_h, grad_h = self.next_lyapunov.value(state, T_h, x_ref[1], dist)
        if self.sampled:
            c, _ = normalised_row(grad_h, 0.0)
            d = dot(c, T_h)
            p_d = V_h if self.exact_sampled_row else d
        else:
            # Sums in a fixed order (no BLAS): the generated C (rti-c) computes the same bits.
            c, _ = normalised_row(matvec(self._B_T, aux.sigma), 0.0)
            d = p_d = dot(c, T_h)
        centre = T_h if self.candidate_tube is not None else None
        p = self.ocp.parameters(state, self._T_prev, x_ref, c, p_d, dist, centre)
        return StepProblem(
            state,
            ref,
            aux,
            T_h,
            c,
            d,
            p,
            not alloc.attained,
            x_ref,
            V_h,
            float(np.sqrt(dot(grad_h, grad_h))),
        )

    def row_parameters(self, problem: StepProblem, T_bar: np.ndarray) -> np.ndarray:
        """The parameter vector with the sampled row linearised at ``T_bar`` (the
        linearisation point of a QP's first move); ``problem.p`` unchanged otherwise."""
        if not self.sampled or self.exact_sampled_row or problem.x_ref is None:
            return problem.p
        c, d = self.next_lyapunov.linearised_row(
            problem.state, T_bar, problem.x_ref[1], problem.V_next_aux, self.disturbance
        )
        p = problem.p.copy()
        p[self._cd] = np.concatenate([c, [d]])
        return p

    def _finish(
        self,
        t: float,
        problem: StepProblem,
        outcome: SolveOutcome,
        solve_time: float,
        compute_time: float,
    ) -> ControlStep:
        """Check the answer, apply ``T_0`` or fall back to ``T_h``, and record the step."""
        T_apply, status = self.check(problem, outcome)
        self._last = (problem, outcome.w, status)  # last_prediction, built when read
        if status is StepStatus.OPTIMAL:
            self._w = outcome.w
        else:
            self._w = None
            self._forget()
            log_fallback(self.name, t, status, outcome.message)
        V_next = self._predicted_next(problem, T_apply)
        if self.sampled:
            # Normalised margin (N): (V(t+, F(x, T_h)) - V(t+, F(x, T))) / |dV(t+)/dT|.
            scale = problem.row_scale
            margin = (problem.V_next_aux - V_next) / scale if scale > 1e-12 else 0.0
        else:
            # Normalised margin (N): (c / |c|)^T (T_h - T) = (V_dot(h) - V_dot(T)) / |B^T sigma|.
            margin = dot(problem.c, problem.T_h - T_apply)
        self._T_prev = T_apply
        return ControlStep(
            command=T_apply,
            status=status,
            solve_time_s=solve_time,
            iterations=outcome.iterations,
            contraction_margin=margin,
            solver_message=outcome.message,
            deadline_s=self.deadline_s,
            compute_time_s=compute_time,
            extras={
                "V": problem.aux.V,
                "V_next_pred": V_next,
                "V_next_aux": problem.V_next_aux,
                "solver_time_s": outcome.solver_time_s,
                "saturated": float(problem.aux_clipped),
                "candidate_gap": float(np.max(np.abs(T_apply - problem.T_h))),
            },
        )

    def _prediction(
        self, problem: StepProblem, w: np.ndarray | None, status: StepStatus
    ) -> Prediction | None:
        if w is None or problem.x_ref is None or w.size != self.ocp.n_w:
            return None
        if not np.all(np.isfinite(w)):
            return None
        X, U = self.ocp.unpack(w)
        x_ref = problem.x_ref.copy()
        if problem.position_shift is not None:  # back to the measured position's frame
            X = X.copy()
            X[:, :2] -= problem.position_shift
            x_ref[:, :2] -= problem.position_shift
        return Prediction(
            time=problem.ref.t.copy(),
            states=X,
            inputs=U,
            reference=x_ref,
            accepted=status is StepStatus.OPTIMAL,
        )

    def check(self, problem: StepProblem, outcome: SolveOutcome) -> tuple[np.ndarray, StepStatus]:
        """The thrust to apply and how it was obtained (step 4).

        An answer is accepted only if the solver succeeded, it is finite, its first move
        is within the limits (``LIMIT_TOL``) and satisfies the contraction constraint
        (``CONTRACTION_TOL``) and, with a candidate tube, lies within ``c_T + LIMIT_TOL`` of
        ``T_h``; it is then projected exactly onto the limits (and the tube). The sampled
        form is checked on the projected move, exactly (the predictor evaluated at it),
        with tolerance ``SAMPLED_TOL_ABS + SAMPLED_TOL_REL |d V_next / d T|`` (J). Otherwise the
        admissible auxiliary thrust ``T_h`` is returned (with the fault's status if the solve
        itself failed: exception, wrong shape, non-finite, deadline).
        """
        if outcome.fault is not None:
            return problem.T_h, outcome.fault
        w = outcome.w
        if w is not None and np.shape(w) != (self.ocp.n_w,):
            return problem.T_h, StepStatus.FALLBACK_SOLVER
        T_apply, status = accept_or_fall_back(
            None if w is None else w[self._u0],
            problem.T_h,
            self._T_prev,
            self.limits,
            problem.c,
            problem.d,
            solver_ok=outcome.success,
            contraction=self.contraction and not self.sampled,
            limit_tol=LIMIT_TOL,
            contraction_tol=CONTRACTION_TOL,
        )
        if self.candidate_tube is not None and status is StepStatus.OPTIMAL:
            # The tube |T_0 - T_h| <= c_T, checked up to LIMIT_TOL, then projected onto
            # exactly (T_h is in the limits box, so the result stays in both boxes).
            c_T = self.candidate_tube
            if np.max(np.abs(T_apply - problem.T_h)) > c_T + LIMIT_TOL:
                return problem.T_h, StepStatus.FALLBACK_INFEASIBLE
            T_apply = np.minimum(np.maximum(T_apply, problem.T_h - c_T), problem.T_h + c_T)
        if self.sampled and status is StepStatus.OPTIMAL:
            tol = sampled_tolerance(problem.row_scale)
            if self._predicted_next(problem, T_apply) > problem.V_next_aux + tol:
                return problem.T_h, StepStatus.FALLBACK_INFEASIBLE
        return T_apply, status

    def _predicted_next(self, problem: StepProblem, T: np.ndarray) -> float:
        """``V(t_{k+1}, F(x_k, T))`` on the predictor."""
        if problem.x_ref is None:
            return float("nan")
        return self.next_lyapunov.value(problem.state, T, problem.x_ref[1], self.disturbance)[0]

    # ------------------------------------------------------------------ step 3
    def _solve(self, problem: StepProblem) -> SolveOutcome:  # pragma: no cover - abstract
        raise NotImplementedError

    def _forget(self) -> None:
        """Drop solver-specific warm-start data (multipliers etc.)."""

    # ------------------------------------------------------------------ warm start
    def initial_guess(self, problem: StepProblem) -> np.ndarray:
        """The shifted previous solution, or the auxiliary-law rollout if there is none."""
        if self._w is not None:
            args = self.ocp.shift_arguments(problem.p)
            return self._shift_call(self._w, *args)[0]
        return self.ocp.pack(*self.auxiliary_rollout(problem.state, problem.ref, problem.T_h))

    def auxiliary_rollout(
        self, state: np.ndarray, ref: ReferenceSample, T_h: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Roll the predictor out under the admissible auxiliary law over the horizon.

        The first move is ``T_h``; later moves re-evaluate ``h`` on the predicted state
        and clip to the limits around the previous move, so the sequence is feasible. If
        the RK4 predictor leaves the finite numbers (a far start, where the fixed step is
        unstable), the rest of the guess holds the last finite state and move.
        """
        ocp = self.ocp
        X = np.empty((ocp.N + 1, NX))
        U = np.empty((ocp.N, self.params.n_thrusters))
        X[0] = state
        prev = T_h
        dist = self.disturbance
        theta = [] if dist is None else [dist]
        with np.errstate(over="ignore", invalid="ignore"):
            for i in range(ocp.N):
                if i == 0:
                    U[0] = T_h
                else:
                    aux = self.law.evaluate(X[i], ref, i, dist)
                    box = self.limits.box(prev)
                    U[i] = self.allocator.allocate(aux.tau, *box).thrust
                prev = U[i]
                X[i + 1] = self._F_call(X[i], U[i], *theta)[0]
                if not np.all(np.isfinite(X[i + 1])):
                    X[i + 1 :] = X[i]
                    U[i + 1 :] = U[i]
                    break
        return X, U
