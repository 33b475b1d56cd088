"""The closed-loop simulator: a sampled controller in feedback with a plant.

At each sampling instant ``t_k = k delta`` the controller receives the (optionally
noisy) measured state and returns an input, which the plant holds over
``[t_k, t_k+1)``. The result is a :class:`SimulationResult` with named arrays.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from auv_lmpc.controllers.base import Controller, DisturbanceAware, StepStatus
from auv_lmpc.estimation.feedback import Estimate, EstimatorError, SensorFeedback
from auv_lmpc.plant import Plant, PlantIntegrationError, integrate_hold
from auv_lmpc.reference import Reference, ReferenceSample

OUTER_COMMANDS = ("u_c", "r_c")
"""The ``ControlStep.extras`` keys of a cascade's outer-loop commands (surge speed, m/s;
yaw rate, rad/s), recorded as :attr:`SimulationResult.outer_commands`."""
ADMISSIBLE_TOL = 1e-9
"""Tolerance with which the simulator checks every command against its limits."""


class ControllerContractError(RuntimeError):
    """A controller broke the interface's promise: a non-finite or inadmissible input."""


@dataclass(frozen=True)
class MeasurementNoise:
    """Gaussian measurement noise, reproducible from ``seed``.

    ``std`` holds one standard deviation per state component (state units).
    """

    std: np.ndarray
    seed: int = 0

    def generator(self) -> np.random.Generator:
        """A fresh generator for one run."""
        return np.random.default_rng(self.seed)


@dataclass(frozen=True)
class EstimationRecord:
    """The estimator's output at every sampling instant of a run.

    Attributes
    ----------
    names : the estimated components (e.g. :data:`auv_lmpc.estimation.EKF_NAMES`)
    values : ``(n + 1, len(names))`` estimates at ``t``
    std : ``(n + 1, len(names))`` their standard deviations (``nan`` where none is kept)
    counts : run-level counts (readings used, rejected by the gate, outliers injected)
    covariance : ``(n + 1, m, m)`` the full covariance at ``t``, or ``None`` (no filter)
    """

    names: tuple[str, ...]
    values: np.ndarray
    std: np.ndarray
    counts: dict[str, int]
    covariance: np.ndarray | None = None


@dataclass(frozen=True)
class SimulationResult:
    """A closed-loop run, sampled at the controller's instants.

    Attributes
    ----------
    t : ``(n + 1,)`` sampling instants (s)
    states : ``(n + 1, nx)`` true plant state at ``t``
    measured : ``(n + 1, nx)`` state the controller saw (equal to ``states`` without noise)
    commands : ``(n, nu)`` input held over ``[t_k, t_k+1)``
    tau : ``(n, 3)`` generalised force of the commands, or ``None``
    reference : the reference evaluated at ``t``
    status : ``(n,)`` :class:`StepStatus` values
    solve_time_s, iterations, contraction_margin, lyapunov : ``(n,)`` per-step records
        (``nan`` where a controller reports none)
    saturated : ``(n,)`` 1.0 where a law's input had to be clipped to the limits (for an
        explicit law or a cascade's inner loop: the applied input; for an LMPC: its
        auxiliary thrust ``T_h``, i.e. outside the region where the Lyapunov decrease is
        guaranteed), 0.0 where it was not, ``nan`` where the controller does not report it
    deadline_s, compute_time_s : ``(n,)`` the compute-time budget of each step's solve
        and its compute time (s of CPU time; a step whose ``compute_time_s`` exceeds
        ``deadline_s`` fell back with ``fallback-deadline``), ``nan`` for explicit laws and
        a cascade's inner-only steps
    lyapunov_predicted : ``(n,)`` the LMPC's predicted ``V(t_{k+1})`` under the applied
        input (its predictor), ``nan`` elsewhere; with ``lyapunov`` it gives the
        predicted and realised one-step changes :attr:`dV_predicted`, :attr:`dV_realised`
    estimation : the estimator's record when the loop was closed through sensors
        (``measured`` is then its state estimate), else ``None``
    controller, state_names, input_names : labels
    completed : ``False`` if the plant could not be integrated to the end: the arrays then
        hold the steps simulated before ``t[-1]``, where it stopped
    stop_reason : why the run stopped early (empty if ``completed``)
    outer_commands : ``(n, 2)`` a cascade's outer-loop commands ``[u_c, r_c]`` (m/s,
        rad/s) that its inner velocity loop tracked at each step, else ``None``
    """

    t: np.ndarray
    states: np.ndarray
    measured: np.ndarray
    commands: np.ndarray
    tau: np.ndarray | None
    reference: ReferenceSample
    status: tuple[StepStatus, ...]
    solve_time_s: np.ndarray
    solver_time_s: np.ndarray
    iterations: np.ndarray
    contraction_margin: np.ndarray
    lyapunov: np.ndarray
    controller: str
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    sampling_period: float
    saturated: np.ndarray | None = None
    deadline_s: np.ndarray | None = None
    compute_time_s: np.ndarray | None = None
    estimation: EstimationRecord | None = None
    completed: bool = True
    stop_reason: str = ""
    lyapunov_predicted: np.ndarray | None = None
    outer_commands: np.ndarray | None = None

    @property
    def dV_predicted(self) -> np.ndarray:
        """``V_pred(t_{k+1}) - V(t_k)`` per step (``nan`` where not reported)."""
        if self.lyapunov_predicted is None:
            return np.full(self.lyapunov.shape, np.nan)
        return self.lyapunov_predicted - self.lyapunov

    @property
    def dV_realised(self) -> np.ndarray:
        """``V(t_{k+1}) - V(t_k)`` per step, from the recorded ``V`` (``nan`` at the last
        step, where ``V(t_n)`` is not evaluated)."""
        out = np.full(self.lyapunov.shape, np.nan)
        out[:-1] = np.diff(self.lyapunov)
        return out

    @property
    def position_error(self) -> np.ndarray:
        """``||p - p_ref||`` (m) at each instant."""
        return np.linalg.norm(self.states[:, :2] - self.reference.eta_d[:, :2], axis=1)

    @property
    def heading_error(self) -> np.ndarray:
        """``psi - psi_ref`` wrapped to ``(-pi, pi]`` (rad)."""
        d = self.states[:, 2] - self.reference.eta_d[:, 2]
        return np.pi - np.mod(np.pi - d, 2 * np.pi)

    @property
    def fallback_count(self) -> int:
        """Number of steps that applied the fallback input."""
        return sum(s.is_fallback for s in self.status)


def simulate(
    plant: Plant,
    controller: Controller,
    reference: Reference,
    *,
    state0: np.ndarray,
    duration: float,
    command0: np.ndarray | None = None,
    noise: MeasurementNoise | None = None,
    feedback: SensorFeedback | None = None,
    on_step: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Run ``controller`` against ``plant`` for ``duration`` seconds.

    Parameters
    ----------
    plant
        The simulated vehicle.
    controller
        Any object implementing :class:`~auv_lmpc.controllers.base.Controller`.
    reference
        The reference trajectory (for the recorded errors).
    state0
        Initial plant state.
    duration
        Simulated time (s); rounded to a whole number of sampling periods.
    command0
        Input applied before ``t = 0`` (the rate limit's starting point); zeros if ``None``.
    noise
        Measurement noise added to the state the controller sees.
    feedback
        Sensors and an estimator: the controller then sees the estimate (the plant is
        integrated to every sensor instant; ``noise`` must be ``None``). A controller
        with ``offset_free`` set also receives the estimated disturbance; at an instant
        where it is not finite the controller keeps the last finite one, and the run
        counts it in ``estimation.counts["disturbance_held"]`` (``metrics.json``). Likewise
        at an instant where the estimated *state* is not finite the controller acts on the
        last finite one (at ``t = 0``: ``state0``), counted in ``state_held``. A
        non-finite estimate is first restarted by ``feedback`` (counted in
        ``estimator_resets``, :class:`~auv_lmpc.estimation.feedback.SensorFeedback`); an
        estimator that cannot recover stops the run like a plant that cannot be
        integrated (below).
    on_step
        Called as ``on_step(k, n)`` after each step (progress reporting).

    Returns
    -------
    SimulationResult
        The whole run; or, if the plant cannot be integrated over a step (its state or a
        disturbance diverges), the steps before it with ``completed = False``, ``t[-1]``
        the instant it stopped at and ``stop_reason`` the integrator's message; likewise
        if the estimator's output stays non-finite after its restarts
        (:class:`~auv_lmpc.estimation.feedback.EstimatorError`).

    Raises
    ------
    PlantIntegrationError, EstimatorError
        If the plant cannot be integrated, or the estimator not recovered, over the very
        first step (nothing to keep).
    """
    delta = controller.sampling_period
    n = int(round(duration / delta))
    nx = len(plant.state_names)
    nu = len(plant.input_names)
    state = np.asarray(state0, dtype=float).copy()
    cmd0 = np.zeros(nu) if command0 is None else np.asarray(command0, dtype=float)
    t = delta * np.arange(n + 1)
    states = np.empty((n + 1, nx))
    measured = np.empty((n + 1, nx))
    commands = np.empty((n, nu))
    tau_list: list[np.ndarray] = []
    status: list[StepStatus] = []
    solve_time = np.full(n, np.nan)
    solver_time = np.full(n, np.nan)
    iterations = np.zeros(n, dtype=int)
    margin = np.full(n, np.nan)
    lyap = np.full(n, np.nan)
    saturated = np.full(n, np.nan)
    deadline = np.full(n, np.nan)
    compute_time = np.full(n, np.nan)
    lyap_pred = np.full(n, np.nan)
    outer = np.full((n, len(OUTER_COMMANDS)), np.nan)
    rng = noise.generator() if noise is not None else None
    if feedback is not None and noise is not None:
        raise ValueError("give either noise (full-state) or feedback (sensors), not both")
    record_z: np.ndarray | None = None
    record_std: np.ndarray | None = None
    record_P: list[np.ndarray] = []
    if feedback is not None:
        record_z = np.empty((n + 1, len(feedback.names)))
        record_std = np.empty((n + 1, len(feedback.names)))
    offset_free = isinstance(controller, DisturbanceAware) and bool(controller.offset_free)
    held = [0]  # sampling instants whose disturbance estimate was not finite
    state_held = [0]  # sampling instants whose state estimate was not finite
    last_state = [state.copy()]

    def measure(x: np.ndarray) -> np.ndarray:
        if rng is None or noise is None:
            return x.copy()
        return x + rng.normal(0.0, 1.0, size=x.shape) * noise.std

    def seen(k: int, est: Estimate) -> np.ndarray:
        if record_z is not None and record_std is not None:
            record_z[k] = est.z
            record_std[k] = est.std
            if est.covariance is not None:
                record_P.append(est.covariance)
        if offset_free and est.disturbance is not None:
            if np.all(np.isfinite(est.disturbance)):
                controller.set_disturbance(est.disturbance)  # type: ignore[attr-defined]
            else:  # the controller keeps the last finite estimate; recorded, never raised
                held[0] += 1
        if not np.all(np.isfinite(est.state)):  # never a NaN to the controller; recorded
            state_held[0] += 1
            return last_state[0].copy()
        last_state[0] = np.asarray(est.state, dtype=float).copy()
        return est.state

    if feedback is not None:
        feedback.reset(0.0, state)
        feedback.measure(0.0, state)
        measured[0] = seen(0, feedback.estimate(0.0, cmd0))
    else:
        measured[0] = measure(state)
    controller.reset(0.0, measured[0], cmd0)
    for k in range(n):
        states[k] = state
        if k > 0 and feedback is None:
            measured[k] = measure(state)
        step = controller.step(float(t[k]), measured[k])
        cmd = np.asarray(step.command, dtype=float)
        previous = commands[k - 1] if k > 0 else cmd0
        if not controller.limits.admissible(cmd, previous, tol=ADMISSIBLE_TOL):
            raise ControllerContractError(
                f"controller {controller.name!r} returned {cmd.tolist()} at t = {t[k]:g} s, "
                "outside its own limits (or not finite); nothing was applied"
            )
        commands[k] = cmd
        force = plant.generalised_force(cmd)
        if force is not None:
            tau_list.append(force)
        status.append(step.status)
        solve_time[k] = step.solve_time_s
        solver_time[k] = step.extras.get("solver_time_s", step.solve_time_s)
        iterations[k] = step.iterations
        if step.contraction_margin is not None:
            margin[k] = step.contraction_margin
        lyap[k] = step.extras.get("V", np.nan)
        saturated[k] = step.extras.get("saturated", np.nan)
        if step.deadline_s is not None:
            deadline[k] = step.deadline_s
        if step.compute_time_s is not None:
            compute_time[k] = step.compute_time_s
        lyap_pred[k] = step.extras.get("V_next_pred", np.nan)
        outer[k] = [step.extras.get(name, np.nan) for name in OUTER_COMMANDS]
        try:
            if feedback is None:
                state = integrate_hold(plant, float(t[k]), state, cmd, delta)
            else:
                # Integrate to every sensor instant inside the period, then to t_{k+1}.
                t_now = float(t[k])
                for tau_s in feedback.times(t_now, float(t[k + 1])):
                    if tau_s > t_now:
                        state = integrate_hold(plant, t_now, state, cmd, float(tau_s) - t_now)
                        t_now = float(tau_s)
                    feedback.measure(t_now, state)
                if t_now < t[k + 1] - 1e-12:
                    state = integrate_hold(plant, t_now, state, cmd, float(t[k + 1]) - t_now)
                measured[k + 1] = seen(k + 1, feedback.estimate(float(t[k + 1]), cmd))
        except (PlantIntegrationError, EstimatorError) as exc:
            if k == 0:
                raise
            # Keep the k steps simulated so far; step k's command was never completed.
            n_done, stop_reason = k, str(exc)
            break
        if on_step is not None:
            on_step(k + 1, n)
    else:
        n_done, stop_reason = n, ""
        states[n] = state
        if feedback is None:
            measured[n] = measure(state)
    m = n_done  # steps kept; states and measurements up to t[m]
    steps = slice(0, m)
    return SimulationResult(
        t=t[: m + 1],
        states=states[: m + 1],
        measured=measured[: m + 1],
        commands=commands[steps],
        tau=np.array(tau_list[:m]) if tau_list else None,
        reference=reference.evaluate(t[: m + 1]),
        status=tuple(status[:m]),
        solve_time_s=solve_time[steps],
        solver_time_s=solver_time[steps],
        iterations=iterations[steps],
        contraction_margin=margin[steps],
        lyapunov=lyap[steps],
        controller=controller.name,
        state_names=tuple(plant.state_names),
        input_names=tuple(plant.input_names),
        sampling_period=delta,
        saturated=saturated[steps],
        deadline_s=deadline[steps],
        compute_time_s=compute_time[steps],
        lyapunov_predicted=lyap_pred[steps],
        estimation=None
        if feedback is None or record_z is None or record_std is None
        else EstimationRecord(
            feedback.names,
            record_z[: m + 1],
            record_std[: m + 1],
            {**feedback.summary(), "disturbance_held": held[0], "state_held": state_held[0]},
            np.array(record_P[: m + 1]) if len(record_P) >= m + 1 else None,
        ),
        completed=m == n,
        stop_reason=stop_reason,
        outer_commands=outer[steps] if np.any(np.isfinite(outer[steps])) else None,
    )
