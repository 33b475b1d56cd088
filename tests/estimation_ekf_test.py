"""The EKF: AD Jacobians, Joseph update, chi-square gate, and the filter in the loop."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import variant
from typer.testing import CliRunner

from auv_lmpc.cli import app
from auv_lmpc.estimation.ekf import (
    CURRENT_RATE_NAMES,
    EKF_NAMES,
    NZ,
    EKFSettings,
    ExtendedKalmanFilter,
)
from auv_lmpc.estimation.sensors import Measurement
from auv_lmpc.results import read_trajectory_csv
from auv_lmpc.runner import run_scenario, write_run
from auv_lmpc.vehicle import load_vehicle, state_derivative

FALCON = load_vehicle("falcon")
Z = np.array([0.3, -0.2, 0.7, 0.5, 0.1, 0.05, 0.1, 0.2, 5.0, -10.0, 1.0, 1e-3])
T = np.array([100.0, -50.0, 80.0, 20.0])


@pytest.fixture(scope="module")
def ekf() -> ExtendedKalmanFilter:
    return ExtendedKalmanFilter(FALCON, EKFSettings())


def test_transition_jacobian_matches_finite_differences(ekf: ExtendedKalmanFilter) -> None:
    def F(z: np.ndarray) -> np.ndarray:
        return np.asarray(ekf._step(z, T, 0.05)[0]).reshape(-1)

    A = np.asarray(ekf._step(Z, T, 0.05)[1])
    h = 1e-6
    fd = np.column_stack([(F(Z + h * e) - F(Z - h * e)) / (2 * h) for e in np.eye(NZ)])
    np.testing.assert_allclose(A, fd, rtol=1e-6, atol=1e-8)
    # The disturbances are random walks: their rows are the identity.
    np.testing.assert_array_equal(A[6:, 6:], np.eye(NZ - 6))


def test_integrated_random_walk_transition() -> None:
    ekf = ExtendedKalmanFilter(FALCON, EKFSettings(current_model="integrated-random-walk"))
    assert ekf.names == (*EKF_NAMES, *CURRENT_RATE_NAMES) and ekf.nz == NZ + 2
    z = np.concatenate([Z, [0.01, -0.02]])

    def F(zz: np.ndarray) -> np.ndarray:
        return np.asarray(ekf._step(zz, T, 0.05)[0]).reshape(-1)

    A = np.asarray(ekf._step(z, T, 0.05)[1])
    h = 1e-6
    fd = np.column_stack([(F(z + h * e) - F(z - h * e)) / (2 * h) for e in np.eye(ekf.nz)])
    np.testing.assert_allclose(A, fd, rtol=1e-6, atol=1e-8)
    # V_c integrates a_c exactly over the step; a_c is a random walk.
    np.testing.assert_allclose(F(z)[6:8], z[6:8] + 0.05 * z[12:14], atol=1e-15)
    np.testing.assert_array_equal(A[12:, 12:], np.eye(2))
    # The vehicle part carries R^T a_c, as the plant does (plant.Disturbances.current_rate).
    still = z.copy()
    still[12:] = 0.0
    c, s_ = np.cos(z[2]), np.sin(z[2])
    a_body = np.array([c * z[12] + s_ * z[13], -s_ * z[12] + c * z[13]])
    np.testing.assert_allclose(F(z)[3:5] - F(still)[3:5], 0.05 * a_body, rtol=0.05)


def _current_error(settings: EKFSettings, current: Any, rate: Any) -> float:
    """Current error after 20 s of exact readings of a vehicle in ``current(t)`` (m/s),
    whose rate is ``rate(t)`` (m/s^2)."""
    ekf = ExtendedKalmanFilter(FALCON, settings)
    x = np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.0])
    ekf.reset(0.0, x)
    thrust = np.array([60.0, 60.0, 10.0, -10.0])

    def f(xx: np.ndarray, tt: float) -> np.ndarray:
        xdot = np.asarray(
            state_derivative(FALCON, xx, FALCON.B @ thrust, current=current(tt))
        ).reshape(-1)
        a = rate(tt)
        c, s_ = np.cos(xx[2]), np.sin(xx[2])
        return xdot + np.array([0, 0, 0, c * a[0] + s_ * a[1], -s_ * a[0] + c * a[1], 0])

    dt, std = 0.02, np.array([1e-3, 1e-3])
    for k in range(1000):
        t = k * dt
        k1 = f(x, t)
        k2 = f(x + dt / 2 * k1, t + dt / 2)
        k3 = f(x + dt / 2 * k2, t + dt / 2)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + f(x + dt * k3, t + dt))
        if (k + 1) % 5 == 0:  # 10 Hz position, heading and velocity
            ekf.predict(t + dt, thrust)
            ekf.update(Measurement("position", ekf.t, x[0:2], std))
            ekf.update(Measurement("heading", ekf.t, x[2:3], std[:1]))
            ekf.update(Measurement("velocity", ekf.t, x[3:5], std))
    return float(np.linalg.norm(ekf.z[6:8] - current(20.0)))


def _ramp_current_error(model: str) -> float:
    """Current error after 20 s while the current ramps at 0.01 m/s^2."""
    settings = EKFSettings(current_model=model, current_rate_std=0.005, current_jerk_std=1e-3)
    rate = np.array([0.0, 0.01])
    return _current_error(settings, lambda t: np.array([0.1, 0.0]) + rate * t, lambda t: rate)


def test_integrated_random_walk_follows_a_ramping_current_without_lag() -> None:
    # A random walk lags a ramp by rate / gain (Bar-Shalom et al. 2001 ch. 6); the
    # integrated random walk has the ramp in its model class and no steady-state lag.
    lag_rw, lag_irw = (
        _ramp_current_error("random-walk"),
        _ramp_current_error("integrated-random-walk"),
    )
    assert lag_irw < 0.1 * lag_rw and lag_irw < 5e-3


def test_harmonic_current_follows_an_oscillating_current() -> None:
    # An oscillation of a known period is in the harmonic model's class (a_c' = -w^2 (V_c
    # - V_m)): no lag once its phase and amplitude are learnt; the integrated random walk,
    # whose model has a constant rate, lags it. Period 8 s, amplitude 0.1 m/s.
    w = 2.0 * np.pi / 8.0

    def current(t: float) -> np.ndarray:
        return np.array([0.1, 0.2 + 0.1 * np.sin(w * t)])

    def rate(t: float) -> np.ndarray:
        return np.array([0.0, 0.1 * w * np.cos(w * t)])

    kw: dict[str, Any] = dict(
        current_rate_std=1e-3, current_jerk_std=1e-3, current_mean_rate_std=1e-3,
        force_bias_rate_std=(0.1, 0.1, 0.01),
    )  # fmt: skip
    irw = _current_error(EKFSettings(current_model="integrated-random-walk", **kw), current, rate)
    harmonic = _current_error(
        EKFSettings(current_model="harmonic", current_period=8.0, **kw), current, rate
    )
    assert harmonic < 0.2 * irw and harmonic < 0.01
    with pytest.raises(ValueError, match="needs current_period > 0 s"):
        ExtendedKalmanFilter(FALCON, EKFSettings(current_model="harmonic"))


def test_joseph_update_keeps_the_covariance_symmetric_positive_definite(
    ekf: ExtendedKalmanFilter,
) -> None:
    rng = np.random.default_rng(0)
    ekf.reset(0.0, Z[:6])
    stds = {"position": 1e-4, "heading": 1e-5, "velocity": 1e-5, "yaw_rate": 1e-6}
    rows = {"position": [0, 1], "heading": [2], "velocity": [3, 4], "yaw_rate": [5]}
    for k in range(400):
        ekf.predict(0.02 * (k + 1), T * 0.1)
        sensor = list(stds)[k % 4]
        value = ekf.z[rows[sensor]] + rng.normal(0.0, stds[sensor], len(rows[sensor]))
        P_before = ekf.P.copy()
        ekf.update(Measurement(sensor, ekf.t, value, np.full(len(rows[sensor]), stds[sensor])))
        np.testing.assert_array_equal(ekf.P, ekf.P.T)
        assert np.linalg.eigvalsh(ekf.P).min() > 0.0
        # A reading never increases the uncertainty of any component.
        assert np.all(np.diag(ekf.P) <= np.diag(P_before) * (1 + 1e-9) + 1e-18)


def test_gate_rejects_an_outlier_and_accepts_a_plausible_reading(
    ekf: ExtendedKalmanFilter,
) -> None:
    ekf.reset(0.0, np.zeros(6))
    std = np.array([0.1, 0.1])
    ekf.update(Measurement("position", 0.0, np.array([0.05, -0.05]), std))
    z_before = ekf.z.copy()
    assert not ekf.update(Measurement("position", 0.0, np.array([5.0, 0.0]), std))
    np.testing.assert_array_equal(ekf.z, z_before)
    assert ekf.rejected == 1
    assert ekf.update(Measurement("position", 0.0, np.array([0.1, 0.0]), std))


def test_heading_innovation_is_wrapped(ekf: ExtendedKalmanFilter) -> None:
    ekf.reset(0.0, np.array([0.0, 0.0, np.pi - 0.01, 0.0, 0.0, 0.0]))
    assert ekf.update(Measurement("heading", 0.0, np.array([-np.pi + 0.01]), np.array([0.01])))
    # Across the +-pi seam the estimate moves by < 0.02 rad, not by 2 pi.
    assert abs(ekf.z[2] - np.pi) < 0.02


@pytest.fixture(scope="module")
def ekf_run():
    return run_scenario(variant("case1-current-ekf", duration=8.0))


def test_ekf_in_the_loop_estimates_state_and_current(ekf_run, tmp_path: Path) -> None:
    res, m = ekf_run.result, ekf_run.metrics
    est = res.estimation
    assert est is not None and est.names == ekf_run.scenario.estimator.settings().names
    assert est.names[:NZ] == EKF_NAMES
    nz = len(est.names)
    assert est.covariance is not None and est.covariance.shape == (res.t.size, nz, nz)
    # The controller acted on the estimate, not on the true state.
    np.testing.assert_array_equal(res.measured, est.values[:, :6])
    assert 0.0 < m["estimate_rmse_position"] < 0.25  # below the USBL's 0.25 m per axis
    # The current (0.1, 0.2 + 0.05 sin(0.2 t)) m/s is found within 0.1 m/s by 8 s.
    truth = np.array([0.1, 0.2 + 0.05 * np.sin(0.2 * 8.0)])
    assert np.linalg.norm(est.values[-1, 6:8] - truth) < 0.1
    assert m["fallback_count"] == 0 and m["thrust_limit_violations"] == 0
    assert m["estimator_updates"] > 150
    write_run(ekf_run, tmp_path)
    cols = read_trajectory_csv(tmp_path / "trajectory.csv")
    np.testing.assert_array_equal(cols["Vc_x_hat"], est.values[:, 6])
    np.testing.assert_array_equal(cols["b_u_std"], est.std[:, 8])


def test_latest_readings_without_an_estimator() -> None:
    data = variant("case1-current-ekf", duration=2.0).model_dump(mode="json", exclude_none=True)
    data.pop("estimator")
    data["controller"]["offset_free"] = False
    sc = type(variant("case1", duration=2.0)).model_validate(data)
    run = run_scenario(sc)
    assert run.result.estimation is not None
    assert run.result.estimation.names == ("x", "y", "psi", "u", "v", "r")
    assert "estimate_nees_mean" not in run.metrics
    assert run.metrics["fallback_count"] == 0


def test_cli_names_a_misspelt_sensor_key(tmp_path: Path) -> None:
    text = (
        Path(__file__).parents[1] / "src/auv_lmpc/data/scenarios/case1-current-ekf.toml"
    ).read_text()
    path = tmp_path / "sc.toml"
    path.write_text(text.replace("std = 0.25", "sdt = 0.25"))
    result = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    flat = " ".join(result.output.split())
    assert "sensors.position.sdt" in flat and "sensors.position.std" in flat


def test_gate_takes_a_reading_after_too_many_rejections() -> None:
    ekf = ExtendedKalmanFilter(FALCON, EKFSettings(max_rejections=2))
    ekf.reset(0.0, np.zeros(6))
    far = Measurement("position", 0.0, np.array([50.0, 0.0]), np.array([0.1, 0.1]))
    assert [ekf.update(far) for _ in range(3)] == [False, False, True]
    assert (ekf.rejected, ekf.forced) == (2, 1)
    assert ekf.z[0] > 1.0  # the filter moved towards the persistent readings


def test_position_dropout_is_reported_and_bridged() -> None:
    data = variant("case1-dropout-ekf", duration=16.0).model_dump(mode="json", exclude_none=True)
    data["sensors"]["position"]["dropouts"] = [[8.0, 14.0]]
    run = run_scenario(type(variant("case1", duration=1.0)).model_validate(data))
    m, est = run.metrics, run.result.estimation
    assert est is not None
    t = run.result.t
    pos_std = np.linalg.norm(est.std[:, :2], axis=1)
    # Dead reckoning: the position uncertainty grows through the dropout, falls after it.
    window = (t >= 8.0) & (t < 14.0)
    assert np.all(np.diff(pos_std[window]) > 0)
    assert pos_std[-1] < pos_std[np.searchsorted(t, 13.8)]
    assert m["dropout_max_position_std"] == pytest.approx(pos_std[(t >= 8) & (t <= 14)].max())
    assert m["dropout_max_estimate_error"] < 0.5
    assert m["fallback_count"] == 0 and m["thrust_limit_violations"] == 0


def test_harmonic_current_period_is_checked_on_load() -> None:
    from pydantic import ValidationError

    from auv_lmpc.estimation.config import EstimatorConfig

    with pytest.raises(ValidationError, match="estimator.current_period: current_model"):
        EstimatorConfig(current_model="harmonic")
    with pytest.raises(ValidationError, match="only the 'harmonic' current model has a period"):
        EstimatorConfig(current_period=30.0)
    cfg = EstimatorConfig(current_model="harmonic", current_period=30.0)
    assert cfg.build(FALCON).names[-4:] == ("Vc_rate_x", "Vc_rate_y", "Vc_mean_x", "Vc_mean_y")
