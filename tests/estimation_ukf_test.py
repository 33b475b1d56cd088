"""The UKF: the Kalman filter on a linear model, the unscented transform against sampling,
its settings, and the filter in the loop."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest
from conftest import variant
from pydantic import ValidationError
from typer.testing import CliRunner

from auv_lmpc.cli import app
from auv_lmpc.estimation.config import EstimatorConfig
from auv_lmpc.estimation.ekf import NZ, EKFSettings, ExtendedKalmanFilter, transition
from auv_lmpc.estimation.sensors import Measurement
from auv_lmpc.estimation.ukf import UnscentedKalmanFilter
from auv_lmpc.runner import run_scenario
from auv_lmpc.vehicle import load_vehicle

FALCON = load_vehicle("falcon")
_RNG = np.random.default_rng(7)
A_C = -np.eye(NZ) * 0.3 + 0.2 * _RNG.standard_normal((NZ, NZ))
"""A linear model ``z' = A_C z + G T`` of the filter's size (a test model, not a vehicle)."""
G = _RNG.standard_normal((NZ, 4)) * 0.01


def _linear(z: Any, T: Any, h: Any) -> Any:
    return z + h * (ca.DM(A_C) @ z + ca.DM(G) @ T)  # explicit Euler: linear in z


class _LinearUKF(UnscentedKalmanFilter):
    def _build(self, z: Any, T: Any, h: Any, z_next: Any) -> None:
        self._step = ca.Function("lin", [z, T, h], [_linear(z, T, h)]).map(2 * NZ + 1)


def _kalman_reference(
    z: np.ndarray, P: np.ndarray, q: np.ndarray, steps: list[tuple[float, Measurement]]
) -> tuple[np.ndarray, np.ndarray]:
    """The textbook Kalman filter (Bar-Shalom et al. 2001 §5.2): predict with
    ``Phi = I + h A_C``, update with ``K = P H^T S^-1``, ``P = (I - K H) P``."""
    rows = {"position": [0, 1], "heading": [2], "velocity": [3, 4], "yaw_rate": [5]}
    T = np.array([10.0, -5.0, 3.0, 1.0])
    for h, m in steps:
        Phi = np.eye(NZ) + h * A_C
        z = Phi @ z + h * G @ T
        P = Phi @ P @ Phi.T + np.diag(q * h)
        H = np.zeros((len(rows[m.sensor]), NZ))
        H[np.arange(H.shape[0]), rows[m.sensor]] = 1.0
        if m.sensor == "yaw_rate":
            H[0, 11] = 1.0  # the gyro's bias
        S = H @ P @ H.T + np.diag(m.std**2)
        K = P @ H.T @ np.linalg.inv(S)
        z = z + K @ (m.value - H @ z)
        P = (np.eye(NZ) - K @ H) @ P
    return z, P


def test_ukf_on_a_linear_model_is_the_kalman_filter() -> None:
    # The unscented transform of a linear map is exact (Julier & Uhlmann 2004): the UKF's
    # predicted mean and covariance are the Kalman filter's, to rounding, for any weights.
    settings = EKFSettings(max_step=0.05, gate_probability=0.999999999)
    rng = np.random.default_rng(3)
    sensors = [("position", 2), ("heading", 1), ("velocity", 2), ("yaw_rate", 1)]
    steps = []
    for k in range(40):
        name, m = sensors[k % 4]
        steps.append(
            (0.05, Measurement(name, 0.05 * (k + 1), rng.normal(0, 0.1, m), np.full(m, 0.1)))
        )
    for alpha, beta in ((1.0, 2.0), (0.1, 2.0), (1.0, 0.0)):
        ukf = _LinearUKF(FALCON, replace(settings, sigma_alpha=alpha, sigma_beta=beta))
        ukf.reset(0.0, np.zeros(6))
        for _, meas in steps:
            ukf.predict(meas.t, np.array([10.0, -5.0, 3.0, 1.0]))
            assert ukf.update(meas)
        z_ref, P_ref = _kalman_reference(
            np.zeros(NZ), np.diag(settings.prior_std() ** 2), settings.process_intensity(), steps
        )
        np.testing.assert_allclose(ukf.z, z_ref, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ukf.P, P_ref, rtol=1e-7, atol=1e-12)
        assert ukf.repaired == 0


def test_unscented_prediction_covers_the_damping_nonlinearity_the_ekf_drops() -> None:
    # A current 0.3 m/s uncertain (the scenarios' prior) enters the quadratic damping
    # through nu_r = nu - R^T V_c, whose curvature jumps at nu_r = 0. Over 0.5 s of
    # prediction the UKF's velocity mean and covariance agree with 20 000 samples
    # propagated through the same RK4 steps; the EKF, exact to first order only, misses
    # the mean's shift and a fifth of the covariance.
    settings = EKFSettings(max_step=0.05)
    z = np.zeros(NZ)
    z[3], z[6:8] = 0.4, (0.1, 0.2)
    P = np.diag(settings.prior_std() ** 2)
    P[3:6, 3:6] = np.eye(3) * 0.01**2
    P[6:8, 6:8] = np.eye(2) * 0.3**2
    T = np.array([80.0, 80.0, 0.0, 0.0])
    sym = transition(FALCON, settings)
    step = ca.Function("f", list(sym[:3]), [sym[3]]).expand().map(20_000)
    X = np.random.default_rng(11).multivariate_normal(z, P, 20_000).T
    for _ in range(10):
        X = np.asarray(step(X, T, 0.05))
    m_mc, P_mc = X.mean(axis=1), np.cov(X)
    filters = {}
    for cls in (ExtendedKalmanFilter, UnscentedKalmanFilter):
        f = cls(FALCON, settings)
        f.z, f.P, f.t = z.copy(), P.copy(), 0.0
        f._q = np.zeros(NZ)  # the model alone, as the samples
        f.predict(0.5, T)
        filters[cls.__name__] = f
    ekf, ukf = filters["ExtendedKalmanFilter"], filters["UnscentedKalmanFilter"]
    vel = np.ix_([3, 4], [3, 4])
    err_ukf = np.linalg.norm(ukf.P[vel] - P_mc[vel]) / np.linalg.norm(P_mc[vel])
    err_ekf = np.linalg.norm(ekf.P[vel] - P_mc[vel]) / np.linalg.norm(P_mc[vel])
    assert err_ukf < 0.1 < err_ekf, (err_ukf, err_ekf)
    mean_ukf, mean_ekf = (np.linalg.norm(f.z[3:5] - m_mc[3:5]) for f in (ukf, ekf))
    assert mean_ukf < 0.25 * mean_ekf, (mean_ukf, mean_ekf)


def test_sqrt_falls_back_on_an_indefinite_covariance_and_counts_it() -> None:
    ukf = UnscentedKalmanFilter(FALCON, EKFSettings())
    ukf.reset(0.0, np.zeros(6))
    ukf.P[0, 1] = ukf.P[1, 0] = 2.0 * ukf.P[0, 0]  # not positive definite
    ukf.predict(0.05, np.zeros(4))
    assert ukf.repaired == 1 and np.all(np.isfinite(ukf.P)) and np.all(np.isfinite(ukf.z))
    ukf.reset(0.0, np.zeros(6))
    assert ukf.repaired == 0


def test_ukf_settings_are_checked_on_load() -> None:
    assert isinstance(EstimatorConfig(kind="ukf").build(FALCON), UnscentedKalmanFilter)
    assert type(EstimatorConfig().build(FALCON)) is ExtendedKalmanFilter
    cfg = EstimatorConfig(kind="ukf", sigma_alpha=0.5, sigma_beta=0.0, sigma_kappa=1.0)
    s = cfg.settings()
    assert (s.sigma_alpha, s.sigma_beta, s.sigma_kappa) == (0.5, 0.0, 1.0)
    with pytest.raises(ValidationError, match="estimator.sigma_alpha: only the unscented"):
        EstimatorConfig(sigma_alpha=0.5)
    with pytest.raises(ValidationError, match="estimator.sigma_kappa: -12 leaves"):
        EstimatorConfig(kind="ukf", sigma_kappa=-12.0)
    with pytest.raises(ValidationError, match="sigma_alpha"):
        EstimatorConfig(kind="ukf", sigma_alpha=0.0)
    # far outside the transform's usual ranges the prediction was not finite (a traceback)
    for name, value in (("sigma_alpha", 100.0), ("sigma_beta", 1e6), ("sigma_kappa", 1e6)):
        with pytest.raises(ValidationError, match=f"{name}\n.*less than or equal"):
            EstimatorConfig.model_validate({"kind": "ukf", name: value})
    with pytest.raises(ValueError, match="alpha\\^2 \\(n \\+ kappa\\) > 0"):
        UnscentedKalmanFilter(FALCON, EKFSettings(sigma_kappa=-12.0))


def test_ukf_in_the_loop_and_its_consistency_command(tmp_path: Path) -> None:
    sc = variant("case1-current-ekf", duration=4.0)
    run = run_scenario(sc.replace(**{"estimator.kind": "ukf"}))
    est, m = run.result.estimation, run.metrics
    assert est is not None and est.covariance is not None
    assert est.names == sc.estimator.settings().names
    assert np.all(np.isfinite(est.values)) and np.all(np.linalg.eigvalsh(est.covariance) > 0)
    assert 0.0 < m["estimate_rmse_position"] < 0.25
    assert m["fallback_count"] == 0 and m["thrust_limit_violations"] == 0
    result = CliRunner().invoke(app, [
        "consistency", "case1-current-ekf", "--seeds", "2", "--duration", "1",
        "--settle", "0", "--set", "estimator.kind=ukf", "--out", str(tmp_path / "c"),
    ])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "UKF consistency" in result.output
    bad = CliRunner().invoke(app, [
        "consistency", "case1-current-ekf", "--seeds", "2", "--set", "estimator.kind=pf",
        "--out", str(tmp_path / "d"),
    ])  # fmt: skip
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    assert "estimator.kind" in " ".join(bad.output.split())


def test_case1_current_ukf_is_case1_current_ekf_with_the_ukf() -> None:
    from auv_lmpc.scenario import load_scenario

    ekf, ukf = (load_scenario(n).model_dump() for n in ("case1-current-ekf", "case1-current-ukf"))
    for d in (ekf, ukf):
        d.pop("name"), d.pop("description")
    assert ukf["estimator"].pop("kind") == "ukf" and ekf["estimator"].pop("kind") == "ekf"
    assert ukf == ekf
