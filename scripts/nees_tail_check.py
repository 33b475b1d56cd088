"""Why the runs whose drawn current prior is 2-4 sigma off carry the NEES average.

Run ``python scripts/nees_tail_check.py [SCENARIO] [--seeds 39 37 ...] [--trace SEED]``
(default ``case1-current-ukf``, the worst seeds of the 50-seed Monte-Carlo, trace seed 39).

1. For each seed: its drawn prior's current error in prior standard deviations, the
   relative speed ``|nu_r| = |nu - R^T V_c|`` at ``t = 0`` under the truth and under the
   prior, and the singular values of the sensitivity ``d nu(t + 0.2 s) / d V_c`` of the
   filter's model (its RK4 step, by CasADi AD) at both: the information a velocity reading
   carries about the current scales with them (quadratic damping: ``d(|v| v)/dv = 2 |v|``).
2. For ``--trace``: that run (the consistency command's protocol: sensor seed and drawn
   prior), the current's and velocity's error against the standard deviation the filter
   reports, the force-bias estimate, and the readings the gate rejected.
"""

from __future__ import annotations

import argparse

import numpy as np

from auv_lmpc.estimation.consistency import drawn_prior, true_initial
from auv_lmpc.estimation.ekf import EKFSettings, ExtendedKalmanFilter
from auv_lmpc.estimation.metrics import estimation_error, nees
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="case1-current-ukf")
    parser.add_argument("--seeds", type=int, nargs="*", default=[39, 37, 19, 30, 20, 0, 2])
    parser.add_argument("--trace", type=int, default=39)
    args = parser.parse_args()
    sc = load_scenario(args.scenario)
    assert sc.estimator is not None
    settings: EKFSettings = sc.estimator.settings()
    model = ExtendedKalmanFilter(sc.vehicle_params, settings)  # its AD Jacobian
    truth, std = true_initial(sc), settings.prior_std()
    T = np.zeros(sc.vehicle_params.n_thrusters)

    def sensitivity(z: np.ndarray) -> np.ndarray:
        A = np.asarray(model._step(z, T, 0.2)[1])
        return np.linalg.svd(A[3:5, 6:8], compute_uv=False)

    def speed(z: np.ndarray) -> float:
        c, s = np.cos(z[2]), np.sin(z[2])
        v_c = np.array([c * z[6] + s * z[7], -s * z[6] + c * z[7]])
        return float(np.linalg.norm(z[3:5] - v_c))

    print("seed | current prior error (sigma) | |nu_r| truth / prior (m/s) |"
          " sensitivity singular values truth / prior (1 per 0.2 s)")  # fmt: skip
    for seed in args.seeds:
        z0 = drawn_prior(sc, seed)
        w = (z0 - truth)[6:8] / std[6:8]
        st, sp = sensitivity(truth), sensitivity(z0)
        print(f"{seed:4d} | {w[0]:+.2f} {w[1]:+.2f} | {speed(truth):.2f} / {speed(z0):.2f} |"
              f" {st[0]:.3f} {st[1]:.3f} / {sp[0]:.3f} {sp[1]:.3f}"
              f" ({sp[0] / st[0]:.1f}x, {sp[1] / st[1]:.1f}x)")  # fmt: skip
    seed = args.trace
    mean = [float(v) for v in drawn_prior(sc, seed)]
    run = run_scenario(sc.replace(**{"sensors.seed": seed, "estimator.initial_mean": mean}))
    res, est = run.result, run.result.estimation
    assert est is not None and est.covariance is not None
    err = estimation_error(res, sc.plant.disturbances().current)
    print(f"\nseed {seed} ({sc.estimator.kind}): error (standard deviation the filter reports)")
    print("   t | V_x, V_y error (std) m/s | u, v error (std) m/s | b_u, b_v estimate N")
    for t in (0.0, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0, 39.8):
        k = int(np.searchsorted(res.t, t))
        e, s, v = err[k], est.std[k], est.values[k]
        print(
            f"{res.t[k]:4.1f} | {e[6]:+.3f} ({s[6]:.3f}) {e[7]:+.3f} ({s[7]:.3f}) |"
            f" {e[3]:+.4f} ({s[3]:.4f}) {e[4]:+.4f} ({s[4]:.4f}) | {v[8]:+6.1f} {v[9]:+6.1f}"
        )
    full = nees(err[:, :8], est.covariance[:, :8, :8])
    m = run.metrics
    print(
        f"time average of the NEES after 5 s: {full[res.t >= 5.0].mean():.1f} (8 dof);"
        f" readings rejected by the gate {m['estimator_rejected']},"
        f" taken after {settings.max_rejections} rejections {m['estimator_forced']}"
    )


if __name__ == "__main__":
    main()
