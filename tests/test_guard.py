"""Every optimiser fault is a recorded fallback, in every solver mode (issue 8).

Faults are injected at the lowest level each mode calls — the IPOPT ``nlpsol`` of the
exact and kinematic LMPCs, the QP iteration of the RTI/SQP modes — on random steps of
whole (short) closed-loop runs: exceptions of several types, answers of the wrong shape,
non-finite answers, and solves that overrun the deadline (on a fake clock, so the test
does not depend on the machine's speed). Every faulted step must apply the admissible
auxiliary input with the right status; the simulator checks every input against the
limits at every step.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from auv_lmpc.controllers.base import StepStatus
from auv_lmpc.controllers.cascade import CascadeController
from auv_lmpc.controllers.kinematic_lmpc import KinematicLMPC
from auv_lmpc.controllers.lmpc import DynamicLMPC
from auv_lmpc.controllers.lmpc_base import LMPCBase
from auv_lmpc.controllers.qp import QPSolveError
from auv_lmpc.controllers.rti import RealTimeLMPC
from auv_lmpc.scenario import Scenario, load_scenario
from auv_lmpc.simulation import SimulationResult, simulate

KINDS = ("raise", "shape", "nan", "slow")
EXCEPTIONS: tuple[type[Exception], ...] = (
    RuntimeError,
    ValueError,
    ZeroDivisionError,
    KeyError,
    np.linalg.LinAlgError,
    QPSolveError,
)


class FakeClock:
    """The thread's CPU time plus an offset the injected slow solver adds to."""

    def __init__(self) -> None:
        self.offset = 0.0

    def __call__(self) -> float:
        return time.thread_time() + self.offset


class Injector:
    """Decides, per solver call, whether and how to fail; remembers the faulted steps."""

    def __init__(self, seed: int, clock: FakeClock, deadline: float, rate: float = 0.4) -> None:
        self.rng = np.random.default_rng(seed)
        self.clock, self.deadline, self.rate = clock, deadline, rate
        self.t = 0.0
        self.faulted: dict[float, str] = {}  # step time -> first fault kind injected
        self.calls = 0

    def draw(self) -> str | None:
        self.calls += 1
        if self.rng.random() >= self.rate:
            return None
        kind = KINDS[int(self.rng.integers(len(KINDS)))]
        self.faulted.setdefault(self.t, kind)
        if kind == "raise":
            exc = EXCEPTIONS[int(self.rng.integers(len(EXCEPTIONS)))]
            raise exc("injected fault")
        if kind == "slow":
            self.clock.offset += 10 * self.deadline
        return kind

    @staticmethod
    def corrupt(kind: str | None, w: np.ndarray) -> np.ndarray:
        if kind == "shape":
            return w[:-3]
        if kind == "nan":
            bad = w.copy()
            bad[len(bad) // 2] = np.nan
            return bad
        return w


class FaultyIpopt:
    """Stands in for an ``nlpsol``: the real solver, with faults injected."""

    def __init__(self, solver: Any, injector: Injector) -> None:
        self.solver, self.injector = solver, injector

    def __call__(self, **args: Any) -> dict[str, Any]:
        kind = self.injector.draw()
        sol = dict(self.solver(**args))
        sol["x"] = Injector.corrupt(kind, np.asarray(sol["x"]).reshape(-1))
        return sol

    def stats(self) -> dict[str, Any]:
        return dict(self.solver.stats())


class FaultyQP:
    """Stands in for a QP iteration: the real one, with faults injected."""

    def __init__(self, qp: Any, injector: Injector) -> None:
        self.qp, self.injector = qp, injector

    def __call__(self, w_bar: np.ndarray, p: np.ndarray, *, shifted: bool = False) -> np.ndarray:
        kind = self.injector.draw()
        return Injector.corrupt(kind, self.qp(w_bar, p, shifted=shifted))


def _scenario(name: str, solver: str | None = None, duration: float = 3.0) -> Scenario:
    sc = load_scenario(name)
    update: dict[str, Any] = {"duration": duration}
    if solver is not None:
        update["controller"] = sc.controller.model_copy(update={"solver": solver})
    return sc.model_copy(update=update)


def _run(sc: Scenario, ctrl: Any) -> SimulationResult:
    plant = sc.build_plant()
    return simulate(
        plant,
        ctrl,
        sc.build_reference(),
        state0=sc.initial_state.state[: len(plant.state_names)],
        duration=sc.duration,
    )


def _instrument(ctrl: Any, seed: int) -> tuple[Injector, dict[float, np.ndarray], Any]:
    """Inject faults into ``ctrl``'s optimiser; record each step's fallback input."""
    lmpc = ctrl.outer if isinstance(ctrl, CascadeController) else ctrl
    clock = FakeClock()
    injector = Injector(seed, clock, lmpc.deadline_s)
    lmpc.clock = clock
    if isinstance(lmpc, RealTimeLMPC):
        lmpc.qp = FaultyQP(lmpc.qp, injector)  # type: ignore[assignment]
    else:
        lmpc.solver = FaultyIpopt(lmpc.solver, injector)
    fallback: dict[float, np.ndarray] = {}
    prepare: Callable[[float, np.ndarray], Any] = lmpc.prepare

    def recording_prepare(t: float, state: np.ndarray) -> Any:
        injector.t = t
        problem = prepare(t, state)
        fallback[t] = (problem.T_h if isinstance(lmpc, LMPCBase) else problem.U_h).copy()
        return problem

    lmpc.prepare = recording_prepare
    return injector, fallback, lmpc


MODES = [
    ("case1", "ipopt"),
    ("case1", "sqp"),
    ("case1", "rti"),
    ("case1-kinematic", None),
    ("case1-cascade", None),
]


@pytest.mark.parametrize(("case", "solver"), MODES)
def test_injected_faults_fall_back_to_the_auxiliary_input(case: str, solver: str | None) -> None:
    sc = _scenario(case, solver)
    ctrl = sc.build_controller()
    injector, fallback, lmpc = _instrument(ctrl, seed=8)
    res = _run(sc, ctrl)  # the simulator checks every input against the limits
    assert set(injector.faulted.values()) == set(KINDS)  # every kind was exercised
    outer = isinstance(ctrl, CascadeController)
    for k, t in enumerate(res.t[:-1]):
        t = float(t)
        if t not in fallback:
            continue  # an inner-only cascade step
        status = res.status[k]
        if t in injector.faulted:
            expected = (
                StepStatus.FALLBACK_DEADLINE
                if injector.faulted[t] == "slow"
                else StepStatus.FALLBACK_SOLVER
            )
            assert status is expected, (t, injector.faulted[t], status)
            if outer:
                continue  # the cascade's command is the inner loop's thrust (checked below)
            np.testing.assert_array_equal(res.commands[k], fallback[t])
        else:
            assert status is StepStatus.OPTIMAL, (t, status)
    assert np.all(np.isfinite(res.commands))
    assert res.fallback_count == len(injector.faulted)
    assert lmpc.deadline_s == sc.controller.sampling_period


def test_cascade_outer_fallback_commands_the_candidate() -> None:
    """In the cascade the faulted outer step's velocity command is the candidate U_h."""
    sc = _scenario("case1-cascade", duration=2.0)
    ctrl = sc.build_controller()
    assert isinstance(ctrl, CascadeController)
    injector, fallback, _ = _instrument(ctrl, seed=3)
    injector.rate = 1.0
    ctrl.reset(0.0, sc.initial_state.state, np.zeros(4))
    step = ctrl.step(0.0, sc.initial_state.state)
    assert step.status.is_fallback
    np.testing.assert_array_equal([step.extras["u_c"], step.extras["r_c"]], fallback[0.0])


def test_each_fallback_logs_one_debug_line(caplog: pytest.LogCaptureFixture) -> None:
    sc = _scenario("case1", "rti", duration=2.0)
    ctrl = sc.build_controller()
    _instrument(ctrl, seed=1)
    with caplog.at_level(logging.DEBUG, logger="auv_lmpc"):
        res = _run(sc, ctrl)
    lines = [r for r in caplog.records if r.name.startswith("auv_lmpc")]
    assert res.fallback_count > 0
    assert len(lines) == res.fallback_count
    assert all(r.levelno == logging.DEBUG and "fallback-" in r.getMessage() for r in lines)


def test_a_failing_qp_prints_nothing(capfd: pytest.CaptureFixture[str]) -> None:
    """CasADi used to dump the whole QP data to stderr on a failed solve."""
    base = _scenario("case1", "rti", duration=0.4).build_controller()
    assert isinstance(base, RealTimeLMPC)
    ctrl = RealTimeLMPC(base.problem, qp_solver="daqp", qp_options={"daqp": {"iter_limit": 1}})
    capfd.readouterr()
    state = load_scenario("case1").initial_state.state
    ctrl.reset(0.0, state, np.zeros(4))
    step = ctrl.step(0.0, state)
    assert step.status is StepStatus.FALLBACK_SOLVER
    assert "daqp" in step.solver_message
    out, err = capfd.readouterr()
    assert out == "" and err == ""


@pytest.mark.parametrize("solver", ["ipopt", "sqp"])
def test_a_solver_stops_at_a_tiny_deadline(solver: str) -> None:
    """IPOPT's max_cpu_time and the SQP loop's own check both honour the deadline."""
    sc = _scenario("case1", solver, duration=0.4)
    cfg = sc.controller.model_copy(update={"deadline": 1e-7})
    ctrl = cfg.build(sc.vehicle_params, sc.build_reference())
    state = sc.initial_state.state
    ctrl.reset(0.0, state, np.zeros(4))
    problem = ctrl.prepare(0.0, state)
    step = ctrl.step(0.0, state)
    assert step.status is StepStatus.FALLBACK_DEADLINE
    assert step.deadline_s == 1e-7
    assert step.compute_time_s is not None and step.compute_time_s > 1e-7
    np.testing.assert_array_equal(step.command, problem.T_h)
    if isinstance(ctrl, DynamicLMPC):  # IPOPT stopped itself at max_cpu_time
        assert step.solver_message == "Maximum_CpuTime_Exceeded"


def test_deadline_is_recorded_and_counted() -> None:
    from auv_lmpc.results import arrays_from_result, result_metrics

    sc = _scenario("case1", "rti", duration=2.0)
    ctrl = sc.build_controller()
    injector, _, _ = _instrument(ctrl, seed=5)
    res = _run(sc, ctrl)
    assert res.deadline_s is not None and np.all(res.deadline_s == 0.2)
    assert res.compute_time_s is not None and np.all(np.isfinite(res.compute_time_s))
    late = sum(kind == "slow" for kind in injector.faulted.values())
    assert late > 0
    metrics = result_metrics(res, ctrl.limits)
    assert metrics["deadline_misses"] == late
    assert sum(s is StepStatus.FALLBACK_DEADLINE for s in res.status) == late
    assert arrays_from_result(res).deadline_s is res.deadline_s


def test_deadline_field_is_validated_and_resolved() -> None:
    sc = load_scenario("case1")
    assert sc.controller.deadline is None
    assert "deadline = 0.2" in sc.resolved_toml()
    data = sc.controller.model_dump()
    data["deadline"] = -1.0
    with pytest.raises(ValidationError, match="deadline"):
        type(sc.controller).model_validate(data)
    kin = load_scenario("case1-kinematic")
    assert isinstance(kin.build_controller(), KinematicLMPC)
    assert "deadline = 0.2" in kin.resolved_toml()


@pytest.mark.parametrize("clock", ["cpu", "wall"])
def test_deadline_clock_decides_whether_waiting_counts(clock: str) -> None:
    """A solve that waits (sleeps) without computing overruns a wall-clock deadline only."""
    sc = _scenario("case1", "rti", duration=0.4)
    cfg = sc.controller.model_copy(update={"deadline": 0.1, "deadline_clock": clock})
    ctrl = cfg.build(sc.vehicle_params, sc.build_reference())
    assert isinstance(ctrl, RealTimeLMPC) and ctrl.deadline_clock == clock
    state = sc.initial_state.state
    ctrl.reset(0.0, state, np.zeros(4))
    first = ctrl.step(0.0, state)  # cold start, full SQP
    # On the CPU clock the cold start fits its budget; on the wall clock a loaded machine
    # may pre-empt it past 0.1 s, which is exactly what that clock is meant to count.
    allowed = {StepStatus.OPTIMAL} | ({StepStatus.FALLBACK_DEADLINE} if clock == "wall" else set())
    assert first.status in allowed
    real, waited = ctrl.qp, []

    def slow_qp(*args: Any, **kwargs: Any) -> Any:
        if not waited:  # one 0.3 s wait: pre-empted, not computing
            waited.append(True)
            time.sleep(0.3)
        return real(*args, **kwargs)

    ctrl.qp = slow_qp
    step = ctrl.step(0.2, state)
    assert waited and step.solve_time_s >= 0.3
    if clock == "cpu":
        assert step.status is StepStatus.OPTIMAL and step.compute_time_s < 0.1
    else:
        assert step.status is StepStatus.FALLBACK_DEADLINE and step.compute_time_s >= 0.3
        assert "wall-clock time" in step.solver_message


def test_ipopt_stops_at_a_wall_clock_deadline() -> None:
    sc = _scenario("case1", "ipopt", duration=0.4)
    cfg = sc.controller.model_copy(update={"deadline": 1e-7, "deadline_clock": "wall"})
    ctrl = cfg.build(sc.vehicle_params, sc.build_reference())
    assert isinstance(ctrl, DynamicLMPC)
    state = sc.initial_state.state
    ctrl.reset(0.0, state, np.zeros(4))
    step = ctrl.step(0.0, state)
    assert step.status is StepStatus.FALLBACK_DEADLINE
    assert step.solver_message == "Maximum_WallTime_Exceeded"


def test_deadline_clock_is_validated_and_resolved() -> None:
    sc = load_scenario("case1")
    assert 'deadline_clock = "cpu"' in sc.resolved_toml()
    data = sc.controller.model_dump()
    data["deadline_clock"] = "gpu"
    with pytest.raises(ValidationError, match="deadline_clock"):
        type(sc.controller).model_validate(data)
    kin = load_scenario("case1-kinematic")
    kcfg = kin.controller.model_copy(update={"deadline_clock": "wall"})
    outer = kcfg.build(None, kin.build_reference())
    assert isinstance(outer, KinematicLMPC) and outer.clock is time.perf_counter


def test_rti_c_refuses_a_wall_clock_deadline() -> None:
    from auv_lmpc.codegen.generate import CodegenError

    sc = load_scenario("case1")
    cfg = sc.controller.model_copy(update={"solver": "rti-c", "deadline_clock": "wall"})
    with pytest.raises(CodegenError, match="deadline_clock"):
        cfg.build(sc.vehicle_params, sc.build_reference())
