"""CasADi functions on bound buffers give the same bits as ordinary calls."""

from __future__ import annotations

import pickle
from typing import Any

import casadi as ca
import numpy as np
import pytest

from auv_lmpc.campaign.bench import _case
from auv_lmpc.casadi_buffer import BufferedFunction
from auv_lmpc.simulation import SimulationResult, simulate


def _plain_evaluate(self: BufferedFunction) -> list[np.ndarray]:
    """The conversion path the buffers replace: one ordinary ``Function`` call."""
    out: Any = self.function(*self.inputs)
    out = out if isinstance(out, (list, tuple)) else [out]
    return [np.asarray(v, dtype=float).reshape(-1) for v in out]


def _loop(name: str, duration: float) -> SimulationResult:
    scenario = _case(name, "rti", "rk4")
    reference = scenario.build_reference()
    return simulate(
        scenario.plant.build(scenario.vehicle_params),
        scenario.build_controller(reference),
        reference,
        state0=scenario.initial_state.state,
        duration=duration,
    )


@pytest.mark.parametrize(("name", "duration"), [("case1", 4.0), ("case1-sampled", 2.0)])
def test_rti_loop_on_buffers_equals_the_loop_with_ordinary_calls(
    name: str, duration: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    # RTI controller (law, sampled row, fused QP) and RK4 plant all evaluate on buffers;
    # the same loop with every evaluation an ordinary CasADi call must give the same run.
    fast = _loop(name, duration)
    monkeypatch.setattr(BufferedFunction, "evaluate", _plain_evaluate)
    plain = _loop(name, duration)
    assert fast.status == plain.status
    assert np.max(np.abs(fast.commands - plain.commands)) <= 1e-9
    assert np.max(np.abs(fast.states - plain.states)) <= 1e-12
    np.testing.assert_array_equal(fast.lyapunov_predicted, plain.lyapunov_predicted)


def test_outputs_are_copies_and_a_pickled_function_rebinds() -> None:
    x = ca.SX.sym("x", 2)
    f = BufferedFunction(ca.Function("f", [x], [3 * x]))
    first = f(np.array([1.0, 2.0]))[0]
    second = f(np.array([5.0, 6.0]))[0]
    assert first.tolist() == [3.0, 6.0] and second.tolist() == [15.0, 18.0]
    again = pickle.loads(pickle.dumps(f))
    assert again(np.array([1.0, -1.0]))[0].tolist() == [3.0, -3.0]


def test_a_failing_evaluation_raises_as_an_ordinary_call_does() -> None:
    qp = ca.conic(
        "q",
        "daqp",
        {"h": ca.Sparsity.dense(1, 1), "a": ca.Sparsity.dense(1, 1)},
        {"error_on_fail": True},
    )
    z = ca.MX.sym("z", 2)
    sol = qp(h=1.0, g=0.0, a=1.0, lba=z[0], uba=z[1], lbx=-10.0, ubx=10.0)
    f = BufferedFunction(ca.Function("f", [z], [sol["x"]]))
    assert f(np.array([0.5, 1.0]))[0].tolist() == pytest.approx([0.5])
    with pytest.raises(RuntimeError):
        f(np.array([2.0, 1.0]))  # lba > uba: the conic refuses the problem


def test_non_vector_arguments_are_refused() -> None:
    M = ca.SX.sym("M", 2, 2)
    with pytest.raises(ValueError, match="input 0 must be a dense column vector"):
        BufferedFunction(ca.Function("g", [M], [ca.trace(M)]))
    x = ca.SX.sym("x", 2)
    f = BufferedFunction(ca.Function("h", [x], [x]))
    with pytest.raises(ValueError, match="takes 1 arguments, got 2"):
        f(np.zeros(2), np.zeros(2))
