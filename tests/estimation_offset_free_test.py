"""Offset-free control: the law, the contraction row and the predictor on one
disturbance-aware model, fed by the EKF."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import variant
from pydantic import ValidationError

from auv_lmpc.backstepping import BacksteppingLaw
from auv_lmpc.controllers.contraction import SAMPLED_TOL_REL
from auv_lmpc.controllers.ocp import OCPWeights, TrackingOCP
from auv_lmpc.integrators import rk4_step
from auv_lmpc.reference import Reference
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import Scenario, load_scenario
from auv_lmpc.vehicle import load_vehicle, state_derivative

FALCON = load_vehicle("falcon")
X = np.array([0.2, -0.4, 1.2, 0.4, -0.05, 0.1])
D = np.array([0.1, 0.25, 15.0, -20.0, 3.0])  # V_x, V_y (m/s), b_u, b_v (N), b_r (N m)
IDEAL = {"std": 1e-6, "outlier_probability": 0.0}


def _ideal(name: str, **controller: object):
    data = load_scenario(name).model_dump(mode="json", exclude_none=True)
    for sensor in ("position", "heading", "velocity", "yaw_rate"):
        data["sensors"][sensor].update(IDEAL)
        data["sensors"][sensor].pop("bias", None)
    data["controller"].update(controller)
    return data


def test_compensated_law_gives_the_disturbed_vehicle_the_nominal_closed_loop() -> None:
    law = BacksteppingLaw(FALCON)
    ref = Reference("0.5*t", "sin(0.5*t)").evaluate([3.0])
    nominal, aware = law.evaluate(X, ref), law.evaluate(X, ref, 0, D)
    # The same acceleration: the disturbed model under tau_h - w = the nominal under tau_h.
    f_aware = state_derivative(FALCON, X, aware.tau, current=D[:2], tau_ext=D[2:])
    np.testing.assert_allclose(f_aware, state_derivative(FALCON, X, nominal.tau), atol=1e-12)
    # Hence the same Lyapunov decrease, and the same contraction direction sigma.
    assert aware.V_dot(aware.tau) == pytest.approx(nominal.V_dot(nominal.tau), abs=1e-9)
    np.testing.assert_array_equal(aware.sigma, nominal.sigma)
    # V_dot on the aware model is V_dot along that model's own vector field: check by
    # the chain rule with a finite difference of V.
    h = 1e-7
    V = lambda x: law.evaluate(x, ref).V  # noqa: E731 - reference held (t fixed) below
    grad = np.array([(V(X + h * e) - V(X - h * e)) / (2 * h) for e in np.eye(6)])
    # dV/dt also has the reference's explicit time dependence; difference it out.
    ref2 = Reference("0.5*t", "sin(0.5*t)").evaluate([3.0 + 1e-6])
    dVdt = (law.evaluate(X, ref2).V - nominal.V) / 1e-6
    tau = np.array([50.0, -30.0, 5.0])
    expected = grad @ f_aware_at(tau) + dVdt
    assert aware.V_dot(tau) == pytest.approx(expected, rel=1e-4, abs=1e-5)


def f_aware_at(tau: np.ndarray) -> np.ndarray:
    return np.asarray(state_derivative(FALCON, X, tau, current=D[:2], tau_ext=D[2:]))


def test_offset_free_predictor_is_the_model_with_the_disturbance() -> None:
    sc = load_scenario("case1")
    kw = dict(
        horizon=3,
        sampling_period=0.2,
        weights=OCPWeights(np.ones(6), np.ones(4), np.ones(6)),
        limits=sc.controller.limits(FALCON),
    )
    plain, aware = TrackingOCP(FALCON, **kw), TrackingOCP(FALCON, disturbance=True, **kw)
    T = np.array([100.0, -50.0, 80.0, 20.0])
    np.testing.assert_allclose(aware.F(X, T, np.zeros(5)), plain.F(X, T), atol=1e-14)
    expected = rk4_step(
        lambda x, u: np.asarray(
            state_derivative(FALCON, x, FALCON.B @ u, current=D[:2], tau_ext=D[2:])
        ).reshape(-1),
        X,
        T,
        0.2,
    )
    np.testing.assert_allclose(np.asarray(aware.F(X, T, D)).reshape(-1), expected, atol=1e-12)
    assert aware.p.shape[0] == plain.p.shape[0] + 5


@pytest.mark.parametrize("form", ["instantaneous", "sampled"])
def test_exact_and_sqp_modes_agree_with_a_disturbance(form: str) -> None:
    sc = load_scenario("case1")
    ref = sc.build_reference()
    steps = []
    for solver in ("ipopt", "sqp"):
        update = {"solver": solver, "offset_free": True, "contraction": form}
        cfg = sc.controller.model_copy(update=update)
        ctrl = cfg.build(FALCON, ref)
        ctrl.reset(0.0, sc.initial_state.state, np.zeros(4))
        ctrl.set_disturbance(D)
        steps.append(ctrl.step(0.0, sc.initial_state.state))
        # The candidate T_h is feasible for the disturbance-aware row: T_0 = T_h passes.
        problem = ctrl.prepare(0.0, sc.initial_state.state)
        assert ctrl._predicted_next(problem, problem.T_h) == pytest.approx(problem.V_next_aux)
        assert float(problem.c @ problem.T_h) == pytest.approx(problem.d)
    np.testing.assert_allclose(steps[0].command, steps[1].command, atol=0.05)
    for step in steps:
        assert step.status.value == "optimal" and step.contraction_margin >= -1e-4


def test_offset_free_removes_the_current_offset() -> None:
    runs = {}
    for of in (False, True):
        data = _ideal("case1-current-ekf", offset_free=of)
        data["duration"] = 16.0
        runs[of] = run_scenario(Scenario.model_validate(data)).metrics
    off, on = runs[False], runs[True]
    assert on["final_position_error"] < 0.3 * off["final_position_error"]
    assert on["final_position_error"] < 5e-3
    assert on["iae_heading"] < off["iae_heading"]
    for m in (off, on):
        assert m["fallback_count"] == 0 and m["contraction_violations"] == 0
        assert m["thrust_limit_violations"] == 0 and m["rate_limit_violations"] == 0


def test_offset_free_with_the_sampled_contraction() -> None:
    # docs/theory.md §12.1: the sampled row compares V at the next sample on the
    # disturbance-aware predictor, so T_0 = T_h stays feasible: no fallback, no violation,
    # and the offset goes as with the instantaneous row.
    data = _ideal("case1-current-ekf", contraction="sampled", solver="ipopt")
    data["duration"] = 8.0
    run = run_scenario(Scenario.model_validate(data))
    m = run.metrics
    assert m["fallback_count"] == 0 and m["contraction_violations"] == 0
    assert m["thrust_limit_violations"] == 0 and m["rate_limit_violations"] == 0
    # The normalised margin (N) within the answer check's tolerance, at every step.
    assert np.nanmin(run.result.contraction_margin) >= -2 * SAMPLED_TOL_REL
    # Without the offset-free mode this run ends about 15 mm off (docs/estimation.md).
    assert m["final_position_error"] < 5e-3


def test_offset_free_explicit_law() -> None:
    data = _ideal("case1-current-ekf")
    data["duration"] = 12.0
    out = {}
    for of in (False, True):
        data["controller"] = {"kind": "backstepping", "offset_free": of}
        out[of] = run_scenario(Scenario.model_validate(data)).metrics
    assert out[True]["final_position_error"] < 0.5 * out[False]["final_position_error"]


def test_offset_free_needs_an_estimator() -> None:
    with pytest.raises(ValidationError, match="controller.offset_free: needs an estimate"):
        variant("case1-current", controller={"kind": "lmpc", "offset_free": True})


def test_compare_variants_with_and_without_estimator_and_offset_free() -> None:
    from auv_lmpc.compare import (
        ComparisonError,
        controller_variant,
        default_controllers,
        parse_controllers,
    )

    sc = load_scenario("case1-current-ekf")
    kinds = default_controllers(sc)
    assert kinds[-2:] == ("lmpc+offset-free", "lmpc+no-estimator")
    assert parse_controllers("pid+offset-free,lmpc") == ("pid+offset-free", "lmpc")
    of = controller_variant(sc, "lmpc+offset-free")
    plain = controller_variant(sc, "lmpc")
    raw = controller_variant(sc, "lmpc+no-estimator")
    assert of.controller.offset_free and not plain.controller.offset_free
    assert of.estimator == plain.estimator == sc.estimator and raw.estimator is None
    assert raw.sensors == sc.sensors and raw.plant == sc.plant
    with pytest.raises(ComparisonError, match="need a scenario with \\[sensors\\]"):
        controller_variant(load_scenario("case1"), "lmpc+offset-free")
    with pytest.raises(ComparisonError, match="offset-free needs the estimator"):
        controller_variant(sc, "lmpc+offset-free+no-estimator")
    with pytest.raises(ComparisonError, match="unknown modifier"):
        parse_controllers("lmpc+fast")


def test_small_monte_carlo_nees_is_plausible(tmp_path) -> None:
    import json

    from typer.testing import CliRunner

    from auv_lmpc.cli import app
    from auv_lmpc.estimation.consistency import monte_carlo
    from auv_lmpc.estimation.metrics import NEES_BLOCKS, nees_band

    sc = load_scenario("case1-current-ekf").model_copy(update={"duration": 6.0})
    # The scenario's common prior: the drawn one's heavy tail (docs/estimation.md) makes
    # a 3-run average meaningless; the drawn prior is tested in estimation_prior_test.py.
    mc = monte_carlo(sc, seeds=3, settle=2.0, draw_prior=False)
    assert mc.nees.shape == (3, 31) and np.all(np.isfinite(mc.nees))
    assert mc.band == nees_band(3, 8)
    # A consistent filter averages 8 (8 dof); this can fail both ways.
    summary = mc.summary()
    assert 4.0 < summary["nees_time_average"] < 16.0
    # Every block on its own, against its own degrees of freedom (fails both ways too).
    assert set(summary["blocks"]) == set(NEES_BLOCKS)
    for name, block in summary["blocks"].items():
        assert block["dof"] == len(NEES_BLOCKS[name])
        assert 0.25 * block["dof"] < block["time_average"] < 4.0 * block["dof"], name
    out = tmp_path / "c"
    result = CliRunner().invoke(
        app, ["consistency", "case1-current-ekf", "--seeds", "2", "--duration", "1",
              "--settle", "0", "--out", str(out)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "consistency.json").read_text())
    assert summary["runs"] == 2 and (out / "nees.png").is_file()
    assert summary["prior"].startswith("drawn from N(truth, P0)")
    bad = CliRunner().invoke(app, ["consistency", "case1", "--out", str(tmp_path / "d")])
    assert bad.exit_code == 2 and "needs [sensors]" in " ".join(bad.output.split())
