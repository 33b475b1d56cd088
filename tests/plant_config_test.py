"""The [plant] section: disturbances and mismatch act on the plant only."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import variant
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from auv_lmpc.plant import DynamicPlant, integrate_hold
from auv_lmpc.plant_config import PlantConfig, PlantSignalError, signal
from auv_lmpc.runner import run_scenario
from auv_lmpc.vehicle import coriolis_damping_force, load_vehicle

FALCON = load_vehicle("falcon")
DISTURBED = {
    "hydrodynamic_factor": 1.3,
    "current": [0.2, "0.1*sin(0.3*t)"],
    "tau_ext": [10.0, -20.0, "2*cos(t)"],
}


def test_disturbance_changes_the_plant_not_the_predictor() -> None:
    nominal = variant("case1", duration=2.0)
    disturbed = variant("case1", duration=2.0, plant=DISTURBED)
    c_nom, c_dis = nominal.build_controller(), disturbed.build_controller()
    # The predictor (RK4 map inside the OCP) and the whole NLP are the same functions.
    assert c_nom.ocp.F.serialize() == c_dis.ocp.F.serialize()
    assert c_nom.solver.serialize() == c_dis.solver.serialize()
    assert c_nom.params.model_dump() == c_dis.params.model_dump() == FALCON.model_dump()
    # ... and give the same input for the same measured state.
    x0 = nominal.initial_state.state
    c_nom.reset(0.0, x0, np.zeros(4))
    c_dis.reset(0.0, x0, np.zeros(4))
    np.testing.assert_array_equal(c_nom.step(0.0, x0).command, c_dis.step(0.0, x0).command)
    # The plants differ: derivative at the same (t, x, T), and the closed loop.
    p_nom, p_dis = nominal.build_plant(), disturbed.build_plant()
    x, T = np.array([0.0, 0.0, 0.3, 0.4, 0.1, 0.05]), np.full(4, 50.0)
    assert not np.allclose(p_nom.derivative(1.0, x, T), p_dis.derivative(1.0, x, T))
    assert p_dis.params.M_diag[0] > p_nom.params.M_diag[0]
    r_nom, r_dis = run_scenario(nominal).result, run_scenario(disturbed).result
    assert np.max(np.abs(r_nom.states - r_dis.states)) > 1e-3


@settings(max_examples=25, deadline=None)
@given(
    psi=st.floats(-np.pi, np.pi),
    vx=st.floats(-0.5, 0.5),
    vy=st.floats(-0.5, 0.5),
)
def test_current_enters_as_relative_velocity(psi: float, vx: float, vy: float) -> None:
    # Fossen 2011 §10.3: a vehicle moving with the water (nu = nu_c = R^T V_c) feels no
    # hydrodynamic force, so with zero thrust it drifts with the current: eta_dot = V_c.
    cfg = PlantConfig(current=(vx, vy))
    plant = cfg.build(FALCON)
    c, s = np.cos(psi), np.sin(psi)
    nu_c = np.array([c * vx + s * vy, -s * vx + c * vy, 0.0])
    x = np.array([1.0, -2.0, psi, *nu_c])
    xdot = plant.derivative(0.0, x, np.zeros(4))
    np.testing.assert_allclose(xdot[:3], [vx, vy, 0.0], atol=1e-12)
    np.testing.assert_allclose(xdot[3:], 0.0, atol=1e-12)
    np.testing.assert_allclose(coriolis_damping_force(FALCON, nu_c - nu_c), 0.0, atol=1e-15)


def test_vehicle_at_rest_is_carried_to_the_current_velocity() -> None:
    plant = PlantConfig(current=(0.3, -0.2)).build(FALCON)
    x = np.array([0.0, 0.0, 0.7, 0.0, 0.0, 0.0])
    x = integrate_hold(plant, 0.0, x, np.zeros(4), 300.0)
    eta_dot = plant.derivative(300.0, x, np.zeros(4))[:2]
    np.testing.assert_allclose(eta_dot, [0.3, -0.2], atol=1e-3)


def test_time_varying_current_is_followed_exactly_by_a_drifting_vehicle() -> None:
    # With dV_c/dt in the plant, nu(t) = R^T V_c(t) stays an exact solution at zero thrust.
    cfg = PlantConfig(current=("0.2*sin(0.5*t)", "0.1 + 0.05*t"))
    plant = cfg.build(FALCON)
    Vc, _ = signal(cfg.current)
    psi = 0.4
    c, s = np.cos(psi), np.sin(psi)
    R_T = np.array([[c, s], [-s, c]])
    x = np.array([0.0, 0.0, psi, *(R_T @ Vc(0.0)), 0.0])
    x = integrate_hold(plant, 0.0, x, np.zeros(4), 6.0)
    np.testing.assert_allclose(x[3:5], R_T @ Vc(6.0), atol=1e-7)
    assert abs(x[5]) < 1e-9


def test_noise_is_reproducible_with_a_seed() -> None:
    std = [0.02, 0.02, 0.01, 0.01, 0.01, 0.005]

    def run(seed: int):
        sc = variant(
            "case1",
            duration=4.0,
            controller={"kind": "pid"},
            plant={"noise": {"std": std, "seed": seed}},
        )
        return run_scenario(sc).result

    a, b, c = run(3), run(3), run(4)
    np.testing.assert_array_equal(a.measured, b.measured)
    np.testing.assert_array_equal(a.states, b.states)
    assert not np.allclose(a.measured, c.measured)
    noise = a.measured - a.states
    assert np.all(np.abs(noise.std(axis=0) / np.array(std) - 1.0) < 0.35)


def test_nominal_plant_config_is_the_nominal_vehicle(case1) -> None:
    assert case1.plant.is_nominal
    plant = case1.build_plant()
    assert isinstance(plant, DynamicPlant)
    assert plant.params.model_dump() == FALCON.model_dump()


@pytest.mark.parametrize(
    ("plant", "field"),
    [
        ({"windage": 1.0}, "plant.windage"),
        ({"hydrodynamic_factor": 0.0}, "plant.hydrodynamic_factor"),
        ({"current": [0.1]}, "plant.current"),
        ({"current": [0.1, "import os"]}, "plant.current"),
        ({"noise": {"std": [0.1] * 6, "seed": -1}}, "plant.noise.seed"),
        ({"noise": {"std": [-0.1] * 6}}, "plant.noise.std"),
    ],
)
def test_bad_plant_section_names_the_field(plant: dict, field: str) -> None:
    with pytest.raises(ValidationError) as err:
        variant("case1", plant=plant)
    locs = [".".join(str(p) for p in e["loc"]) for e in err.value.errors()]
    assert any(loc.startswith(field) for loc in locs), locs


def test_signal_that_is_not_finite_over_the_run_is_rejected() -> None:
    sc = variant("case1", plant={"tau_ext": [0.0, 0.0, "log(t - 1)"]})
    with pytest.raises(PlantSignalError, match="plant.tau_ext"):
        sc.build_plant()


def test_builtin_disturbance_scenarios() -> None:
    from auv_lmpc.scenario import load_scenario

    cur = load_scenario("case1-current")
    assert cur.plant.current == (0.1, "0.2 + 0.05*sin(0.2*t)")
    mis = load_scenario("case2-mismatch")
    assert mis.plant.hydrodynamic_factor == 1.3 and mis.plant.noise is not None
    assert mis.build_controller().params.model_dump() == FALCON.model_dump()
