"""The filter's model error against the plant: the process noise the truth has.

Run ``python scripts/model_error_check.py [SCENARIO]`` (default ``case1-current-ekf``).
It runs the scenario, then, at every sampling instant, starts the filter's model (its RK4
steps of at most ``max_step``, :func:`auv_lmpc.estimation.ekf.transition`) from the
*true* state and disturbance (the plant's current, its rate and, for a harmonic current,
its mean, by central differences; the force bias zero) with the applied thrust, and
compares its prediction one sample later with the plant's state (integrated by the
plant's own integrator). The RMS of that one-sample error over the run, divided by
``sqrt(delta)``, is the white acceleration noise intensity (per sqrt(Hz)) that would
explain it: the ``acceleration_std`` the truth calls for. (With model error, as in
``case2-mismatch-ekf``, it measures the mismatch's force, which is no white noise.)
"""

from __future__ import annotations

import argparse

import casadi as ca
import numpy as np

from auv_lmpc.estimation.ekf import transition
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="case1-current-ekf")
    args = parser.parse_args()
    sc = load_scenario(args.scenario)
    assert sc.estimator is not None
    settings = sc.estimator.settings()
    res = run_scenario(sc).result
    sym = transition(sc.vehicle_params, settings)
    step = ca.Function("F", list(sym[:3]), [sym[3]]).expand()
    current = sc.plant.disturbances().current
    harmonic = settings.current_model == "harmonic"
    omega2 = (2.0 * np.pi / settings.current_period) ** 2 if harmonic else 0.0
    nz, h = len(settings.names), 1e-3
    errors = []
    for k in range(len(res.t) - 1):
        t0, t1 = res.t[k], res.t[k + 1]
        z = np.zeros(nz)
        z[0:6] = res.states[k]
        if current is not None:
            c0, cp, cm = (np.asarray(current(t), dtype=float) for t in (t0, t0 + h, t0 - h))
            z[6:8] = c0
            if nz > 12:
                z[12:14] = (cp - cm) / (2.0 * h)
            if harmonic:
                z[14:16] = c0 + (cp - 2.0 * c0 + cm) / h**2 / omega2
        n = max(1, int(np.ceil((t1 - t0) / settings.max_step - 1e-9)))
        for _ in range(n):
            z = np.asarray(step(z, res.commands[k], (t1 - t0) / n)).reshape(-1)
        errors.append(res.states[k + 1] - z[0:6])
    e = np.array(errors)
    delta = float(res.t[1] - res.t[0])
    rms = np.sqrt(np.mean(e**2, axis=0))
    print(f"{sc.name}: one-sample error of the filter's model ({len(e)} samples of {delta:g} s)")
    print("  RMS  x, y, psi, u, v, r:", " ".join(f"{v:.2e}" for v in rms))
    print("  max  x, y, psi, u, v, r:", " ".join(f"{v:.2e}" for v in np.abs(e).max(axis=0)))
    own = ", ".join(f"{v:g}" for v in settings.acceleration_std)
    equivalent = " ".join(f"{v:.2e}" for v in rms[3:6] / np.sqrt(delta))
    print(f"  equivalent acceleration_std on u, v, r (per sqrt(Hz)): {equivalent}"
          f" (the scenario's: {own})")  # fmt: skip


if __name__ == "__main__":
    main()
