"""The baselines behind the Controller protocol: backstepping, PID and NMPC."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import variant

from auv_lmpc.backstepping import BacksteppingLaw
from auv_lmpc.controllers.backstepping import BacksteppingController
from auv_lmpc.controllers.base import Controller, StepStatus
from auv_lmpc.controllers.pid import PIDController, PIDGains
from auv_lmpc.limits import InputLimits
from auv_lmpc.runner import run_scenario


@pytest.mark.parametrize("kind", ["backstepping", "pid", "nmpc"])
def test_baseline_tracks_case1_within_10cm_after_20s(kind: str) -> None:
    # Issue 4: each baseline tracks case1 to within 10 cm after 20 s on the nominal plant.
    sc = variant("case1", duration=24.0, controller={"kind": kind})
    out = run_scenario(sc)
    res = out.result
    assert isinstance(sc.build_controller(), Controller)
    assert res.controller == kind
    late = res.position_error[res.t >= 20.0]
    assert late.size > 0 and float(late.max()) < 0.10
    # never an out-of-limit or non-finite input
    assert np.all(np.isfinite(res.commands))
    prev = np.zeros(4)
    for cmd in res.commands:
        assert out.limits.admissible(cmd, prev, tol=1e-9)
        prev = cmd
    assert out.metrics["thrust_limit_violations"] == 0
    assert out.metrics["rate_limit_violations"] == 0


def test_backstepping_controller_is_the_clipped_auxiliary_law(case1) -> None:
    p = case1.vehicle_params
    ref = case1.build_reference()
    law = BacksteppingLaw(p)
    wide = InputLimits(np.full(4, 1e6), np.full(4, np.inf))
    tight = InputLimits(np.full(4, 500.0), np.full(4, 1.0))
    x = np.array([0.1, -0.3, 1.0, 0.2, 0.05, -0.1])
    tau_h = law.evaluate(x, ref.evaluate([2.0]), 0).tau
    free = BacksteppingController(p, ref, law, sampling_period=0.2, limits=wide)
    free.reset(0.0, x, np.zeros(4))
    step = free.step(2.0, x)
    np.testing.assert_allclose(p.B @ step.command, tau_h, rtol=1e-10, atol=1e-8)
    assert step.status is StepStatus.LAW and step.extras["saturated"] == 0.0
    clipped = BacksteppingController(p, ref, law, sampling_period=0.2, limits=tight)
    clipped.reset(0.0, x, np.zeros(4))
    step = clipped.step(2.0, x)
    assert np.all(np.abs(step.command) <= 1.0 + 1e-12)
    assert step.extras["saturated"] == 1.0


def test_pid_on_reference_applies_the_feedforward(case1) -> None:
    # On the reference with zero integral the PID force is exactly tau_R.
    from auv_lmpc.reference import feedforward_tau

    p = case1.vehicle_params
    ref = case1.build_reference()
    ctrl = PIDController(
        p,
        ref,
        PIDGains(),
        sampling_period=0.2,
        limits=InputLimits(np.full(4, 1e6), np.full(4, np.inf)),
    )
    ctrl.reset(0.0, np.zeros(6), np.zeros(4))
    sample = ref.evaluate([3.0])
    x = sample.state[0]
    np.testing.assert_allclose(ctrl.force(3.0, x), feedforward_tau(p, sample)[0], atol=1e-9)


def test_pid_anti_windup_freezes_integrator_when_saturated(case1) -> None:
    p = case1.vehicle_params
    ref = case1.build_reference()
    ctrl = PIDController(
        p,
        ref,
        PIDGains(),
        sampling_period=0.2,
        limits=InputLimits(np.full(4, 500.0), np.full(4, 5.0)),
    )
    far = np.array([5.0, 5.0, 0.0, 0.0, 0.0, 0.0])
    ctrl.reset(0.0, far, np.zeros(4))
    for k in range(20):
        step = ctrl.step(0.2 * k, far)
        assert step.extras["saturated"] == 1.0
    np.testing.assert_array_equal(ctrl._z, np.zeros(3))


def test_pid_gains_reject_negative_values() -> None:
    with pytest.raises(ValueError, match="non-negative"):
        PIDGains(Kp=(-1.0, 1.0, 1.0))


def test_pid_integral_action_rejects_a_constant_force():
    """A constant body force leaves a steady error under PD + feed-forward; the integral
    term removes most of it (a wrong sign or a dead integrator would not)."""
    from auv_lmpc.plant import Disturbances, DynamicPlant
    from auv_lmpc.scenario import PIDConfig, load_scenario
    from auv_lmpc.simulation import simulate

    sc = load_scenario("case1")
    ref = sc.build_reference()
    late = {}
    for label, gains in (("pid", PIDGains()), ("pd", PIDGains(Ki=(0.0, 0.0, 0.0)))):
        ctrl = PIDConfig(gains=gains).build(sc.vehicle_params, ref)
        plant = DynamicPlant(
            sc.vehicle_params, Disturbances(tau_ext=lambda t: np.array([40.0, -40.0, 5.0]))
        )
        res = simulate(plant, ctrl, ref, state0=sc.initial_state.state, duration=40.0)
        late[label] = (res.position_error[res.t >= 30.0].max(), res.position_error[-1])
    assert late["pd"][0] > 0.015  # the bias is visible without integral action
    assert late["pid"][0] < 0.85 * late["pd"][0]
    assert late["pid"][1] < 0.4 * late["pd"][1]
