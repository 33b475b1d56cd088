"""How well each filter predicts through the quadratic damping under an uncertain current.

Run ``python scripts/ukf_prediction_check.py``. From the prior of ``case1-current-ekf``
(current 0.3 m/s uncertain per axis, velocity 0.01 m/s, surging at 0.4 m/s against a
current of 0.1, 0.2 m/s, 80 N on the two forward thrusters) it predicts for 0.05, 0.5 and
2 s with no reading and no process noise, by the EKF and by the UKF with several
sigma-point settings, and compares the predicted velocity mean and covariance with those
of 20 000 samples of the prior propagated through the same RK4 steps (the reference: the
sampled distribution, not a Gaussian). It also times one filter update cycle of each, and
20 s of the closed loop of ``case1-current-ekf`` against ``case1-current-ukf`` (CPU time,
median of three, alternated in this process).
"""

from __future__ import annotations

import time
from dataclasses import replace

import casadi as ca
import numpy as np

from auv_lmpc.estimation.ekf import ExtendedKalmanFilter, transition
from auv_lmpc.estimation.sensors import Measurement
from auv_lmpc.estimation.ukf import UnscentedKalmanFilter
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import load_scenario

SAMPLES = 20_000


def main() -> None:
    sc = load_scenario("case1-current-ekf")
    params, base = sc.vehicle_params, sc.estimator.settings()
    settings = replace(base, initial_mean=None)
    nz = len(settings.names)
    z = np.zeros(nz)
    z[3], z[6:8] = 0.4, (0.1, 0.2)
    z[14:16] = z[6:8]
    P = np.diag(settings.prior_std() ** 2)
    P[3:6, 3:6] = np.eye(3) * 0.01**2
    T = np.array([80.0, 80.0, 0.0, 0.0])
    sym = transition(params, settings)
    step = ca.Function("f", list(sym[:3]), [sym[3]]).expand().map(SAMPLES)
    n = len(settings.names)
    variants = {
        "EKF": (ExtendedKalmanFilter, settings),
        "UKF alpha=1, beta=2, kappa=0 (default)": (UnscentedKalmanFilter, settings),
        "UKF alpha=0.5": (UnscentedKalmanFilter, replace(settings, sigma_alpha=0.5)),
        "UKF alpha=0.1": (UnscentedKalmanFilter, replace(settings, sigma_alpha=0.1)),
        "UKF alpha=1e-3": (UnscentedKalmanFilter, replace(settings, sigma_alpha=1e-3)),
        f"UKF kappa=3-n={3 - n}, beta=0": (
            UnscentedKalmanFilter,
            replace(settings, sigma_kappa=3.0 - n, sigma_beta=0.0),
        ),
    }
    vel = np.ix_([3, 4], [3, 4])
    print("relative error of the predicted velocity covariance (Frobenius) | error of the")
    print("predicted velocity mean (m/s) | steps whose P needed the eigenvalue fallback")
    for span in (0.05, 0.5, 2.0):
        X = np.random.default_rng(11).multivariate_normal(z, P, SAMPLES).T
        for _ in range(round(span / 0.05)):
            X = np.asarray(step(X, T, 0.05))
        m_mc, P_mc = X.mean(axis=1), np.cov(X)
        print(f"\nprediction over {span:g} s (sampled velocity std {np.sqrt(P_mc[3, 3]):.4f},"
              f" {np.sqrt(P_mc[4, 4]):.4f} m/s)")  # fmt: skip
        for name, (cls, s) in variants.items():
            f = cls(params, s)
            f.z, f.P, f.t = z.copy(), P.copy(), 0.0
            f._q = np.zeros(nz)
            f.predict(span, T)
            err_P = np.linalg.norm(f.P[vel] - P_mc[vel]) / np.linalg.norm(P_mc[vel])
            err_m = np.linalg.norm(f.z[3:5] - m_mc[3:5])
            fixes = getattr(f, "repaired", "-")
            print(f"  {name:40s} {err_P:7.3f} | {err_m:.2e} | {fixes}")
    reading = Measurement("velocity", 0.1, np.array([0.4, 0.0]), np.array([0.005, 0.005]))
    times = {}
    for name in ("EKF", "UKF alpha=1, beta=2, kappa=0 (default)"):
        cls, s = variants[name]
        f = cls(params, s)
        f.reset(0.0, z[:6])
        start = time.perf_counter()
        for k in range(200):  # 0.1 s cycles: two RK4 steps and one reading
            f.predict(0.1 * (k + 1), T)
            f.update(replace(reading, t=f.t))
        times[name] = (time.perf_counter() - start) / 200
    ekf_t, ukf_t = times.values()
    print(f"\none 0.1 s cycle (predict + one reading): EKF {1e3 * ekf_t:.3f} ms, UKF"
          f" {1e3 * ukf_t:.3f} ms, ratio {ukf_t / ekf_t:.1f} (same process)")  # fmt: skip

    loops = {k: load_scenario(f"case1-current-{k}").replace(duration=20.0) for k in ("ekf", "ukf")}
    cpu: dict[str, list[float]] = {k: [] for k in loops}
    for k in loops:
        run_scenario(loops[k])  # build everything once
    for _ in range(3):
        for k, loop in loops.items():
            start = time.process_time()
            run_scenario(loop)
            cpu[k].append(time.process_time() - start)
    ekf_run, ukf_run = (sorted(v)[1] for v in cpu.values())
    print(f"20 s closed loop (CPU): EKF {ekf_run:.2f} s, UKF {ukf_run:.2f} s,"
          f" ratio {ukf_run / ekf_run:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
