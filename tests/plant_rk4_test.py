"""The fast RK4 plant against the DOP853 reference, and the thruster fault model."""

from __future__ import annotations

import numpy as np
import pytest

from auv_lmpc.plant import DynamicPlant, PlantIntegrationError, ThrusterFault, integrate_hold
from auv_lmpc.plant_config import PlantConfig
from auv_lmpc.plant_rk4 import RK4Hold
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import Scenario, load_scenario


def _case1(plant: dict, duration: float = 40.0) -> Scenario:
    data = load_scenario("case1").model_dump(mode="json", exclude_none=True)
    data["controller"]["solver"] = "rti"
    data.update(duration=duration, plant=plant)
    return Scenario.model_validate(data)


def test_rk4_plant_agrees_with_dop853_over_a_full_closed_loop_run() -> None:
    # Full 40 s case-1 run, closed loop (the controller reacts to each plant's own state),
    # with a time-varying current and a thruster fault starting inside a sample.
    plant = {
        "current": ["0.1*sin(0.2*t)", 0.1],
        "fault": {"thruster": 2, "effectiveness": 0.5, "start": 10.1},
    }
    ref = run_scenario(_case1({**plant, "integrator": "dop853"})).result
    fast = run_scenario(_case1({**plant, "integrator": "rk4"})).result
    gap = np.max(np.abs(ref.states[:, :2] - fast.states[:, :2]))
    assert gap < 1e-6, gap
    assert gap > 0.0  # two different integrators, not one called twice


def test_rk4_hold_shows_fourth_order(falcon) -> None:
    plant = DynamicPlant(falcon)
    x0 = np.array([0.0, 0.0, 0.5, 0.8, -0.2, 0.4])
    T = np.array([120.0, -40.0, 80.0, 10.0])
    exact = integrate_hold(plant, 0.0, x0, T, 0.4)
    errors = []
    for n in (2, 4, 8):
        hold = RK4Hold(plant.symbolic_derivative, n_state=6, n_input=4, substeps=n)
        errors.append(np.linalg.norm(hold(0.0, x0, T, 0.4) - exact))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.5), orders


@pytest.mark.parametrize("integrator", ["dop853", "rk4"])
def test_full_effectiveness_equals_no_fault(falcon, integrator) -> None:
    x0 = np.array([0.0, 0.0, 0.3, 0.2, 0.0, 0.1])
    T = np.array([150.0, -80.0, 60.0, 30.0])
    healthy = DynamicPlant(falcon, integrator=integrator)
    faulty = DynamicPlant(falcon, fault=ThrusterFault(3, 1.0, 0.1), integrator=integrator)
    np.testing.assert_array_equal(
        integrate_hold(healthy, 0.0, x0, T, 0.2), integrate_hold(faulty, 0.0, x0, T, 0.2)
    )


@pytest.mark.parametrize("integrator", ["dop853", "rk4"])
def test_dead_thruster_delivers_no_force(falcon, integrator) -> None:
    # Thruster 2 dead from t = 0.05 s: the plant moves as if its command were zero there.
    x0 = np.array([0.0, 0.0, 0.3, 0.2, 0.0, 0.1])
    T = np.array([150.0, -80.0, 60.0, 30.0])
    dead = DynamicPlant(falcon, fault=ThrusterFault(2, 0.0, 0.05), integrator=integrator)
    zeroed = DynamicPlant(falcon, integrator=integrator)
    before = integrate_hold(zeroed, 0.0, x0, T, 0.05)
    T0 = T.copy()
    T0[1] = 0.0
    expected = integrate_hold(zeroed, 0.05, before, T0, 0.15)
    np.testing.assert_allclose(integrate_hold(dead, 0.0, x0, T, 0.2), expected, atol=1e-12)
    np.testing.assert_array_equal(dead.derivative(1.0, x0, T), zeroed.derivative(1.0, x0, T0))
    # Before the start the fault does nothing, and the controller's record is the command.
    np.testing.assert_array_equal(dead.derivative(0.0, x0, T), zeroed.derivative(0.0, x0, T))
    np.testing.assert_array_equal(dead.generalised_force(T), falcon.B @ T)


def test_fault_changes_a_closed_loop_run_but_only_after_it_starts() -> None:
    healthy = run_scenario(_case1({"integrator": "rk4"}, duration=4.0)).result
    fault = {"thruster": 1, "effectiveness": 0.0, "start": 2.0}
    faulty = run_scenario(_case1({"integrator": "rk4", "fault": fault}, duration=4.0)).result
    k = int(round(2.0 / 0.2))
    np.testing.assert_array_equal(healthy.states[: k + 1], faulty.states[: k + 1])
    assert np.max(np.abs(healthy.states[k + 2 :] - faulty.states[k + 2 :])) > 1e-4


def test_fault_config_checks_the_thruster_index(falcon) -> None:
    with pytest.raises(ValueError, match="plant.fault.thruster"):
        PlantConfig(fault={"thruster": 5, "effectiveness": 0.5}).build(falcon)
    with pytest.raises(ValueError, match="effectiveness"):
        PlantConfig(fault={"thruster": 1, "effectiveness": 1.5})
    with pytest.raises(ValueError, match="integrator"):
        PlantConfig(integrator="euler")


def test_rk4_plant_reports_a_diverging_state(falcon) -> None:
    plant = DynamicPlant(falcon, integrator="rk4")
    with pytest.raises(PlantIntegrationError, match="not finite"):
        integrate_hold(plant, 0.0, np.array([0, 0, 0, np.nan, 0, 0.0]), np.zeros(4), 0.2)
    huge = np.array([0.0, 0.0, 0.0, 1e200, 1e200, 0.0])
    with pytest.raises(PlantIntegrationError, match="could not be integrated"):
        integrate_hold(plant, 0.0, huge, np.zeros(4), 0.2)


def test_rk4_plant_follows_the_thruster_lag_and_fault_like_dop853() -> None:
    # Otter: first-order thruster lag (0.1 s) evaluated exactly inside each hold.
    from auv_lmpc.vehicle import load_vehicle

    params = load_vehicle("otter")
    assert params.thrusters.time_constant > 0.0
    fault = ThrusterFault(1, 0.4, 0.3)
    plants = [DynamicPlant(params, fault=fault, integrator=i) for i in ("dop853", "rk4")]
    states = [np.zeros(6), np.zeros(6)]
    rng = np.random.default_rng(0)
    for k in range(10):
        T = rng.uniform(-0.5, 0.5, params.n_thrusters) * params.thrust_max
        for i, plant in enumerate(plants):
            states[i] = integrate_hold(plant, 0.1 * k, states[i], T, 0.1)
    np.testing.assert_allclose(states[1], states[0], atol=1e-8)
    assert np.max(np.abs(states[0])) > 1e-3


def test_plants_of_one_configuration_share_one_rk4_function(falcon) -> None:
    # A campaign builds a plant per run; runs with the same plant configuration (the
    # controllers of one draw) share the traced RK4 function, others do not.
    base = {"integrator": "rk4", "current": (0.1, "0.05*sin(t)")}
    a, b = (PlantConfig.model_validate(base).build(falcon) for _ in range(2))
    faulty = PlantConfig.model_validate(
        {**base, "fault": {"thruster": 2, "effectiveness": 0.3, "start": 0.1}}
    ).build(falcon)
    other = PlantConfig.model_validate({**base, "current": (0.2, "0.05*sin(t)")}).build(falcon)
    heavier = PlantConfig.model_validate({**base, "hydrodynamic_factor": 1.2}).build(falcon)
    x0 = np.array([0.1, -0.2, 0.3, 0.4, 0.0, 0.1])
    T = np.array([100.0, -50.0, 30.0, 0.0])
    runs = [p.advance(0.0, x0, T, 0.2) for p in (a, b, faulty, other, heavier)]
    assert a._rk4 is b._rk4 is faulty._rk4
    assert other._rk4 is not a._rk4 and heavier._rk4 is not a._rk4
    np.testing.assert_array_equal(runs[0], runs[1])
    # the shared function gives what a plant tracing its own gives
    own = DynamicPlant(
        faulty.params, faulty.disturbances, fault=faulty.fault, integrator="rk4"
    ).advance(0.0, x0, T, 0.2)
    np.testing.assert_array_equal(runs[2], own)
    assert not np.array_equal(runs[0], runs[2]) and not np.array_equal(runs[0], runs[3])
