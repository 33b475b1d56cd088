"""Metrics against values computed by hand (docs: README, metrics.json)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_lmpc.limits import InputLimits
from auv_lmpc.metrics import TrajectoryArrays, compute_metrics, convergence_time


def _arrays(pos_err, heading_err=None, commands=None, margin=None, fallback=None):
    n = len(pos_err)
    t = np.arange(n, dtype=float)  # 1 s samples
    eta_ref = np.zeros((n, 3))
    eta = np.zeros((n, 3))
    eta[:, 0] = pos_err  # the error along x only
    if heading_err is not None:
        eta[:, 2] = heading_err
    U = np.zeros((n - 1, 2)) if commands is None else np.asarray(commands, dtype=float)
    return TrajectoryArrays(
        t=t,
        eta=eta,
        eta_ref=eta_ref,
        commands=U,
        fallback=np.zeros(n - 1, bool) if fallback is None else np.asarray(fallback),
        solve_time_s=np.array([1e-3, 2e-3, 3e-3][: n - 1]),
        contraction_margin=np.zeros(n - 1) if margin is None else np.asarray(margin),
    )


LIMITS = InputLimits(np.array([10.0, 10.0]), np.array([4.0, 4.0]))


def test_integrals_are_trapezoidal_on_the_sample_grid():
    m = compute_metrics(_arrays([0.3, 0.1, 0.02, 0.01]), LIMITS)
    assert m["iae_position"] == pytest.approx(0.2 + 0.06 + 0.015)
    assert m["rmse_position"] == pytest.approx(math.sqrt((0.05 + 0.0052 + 0.00025) / 3.0))
    assert m["final_position_error"] == pytest.approx(0.01)
    assert m["convergence_time_s"] == 2.0  # last sample at or above 5 cm is t = 1 s


def test_effort_and_variation_hold_the_input_over_each_sample():
    U = [[1.0, 2.0], [3.0, -1.0], [3.0, 3.0]]
    m = compute_metrics(_arrays([0.0] * 4, commands=U), LIMITS, command0=np.array([0.0, 1.0]))
    assert m["control_effort"] == pytest.approx(5.0 + 10.0 + 18.0)  # sum |T_k|^2 * 1 s
    # steps from command0: (1, 1), (2, -3), (0, 4)
    assert m["total_input_variation"] == pytest.approx(11.0)
    assert m["max_abs_thrust_step"] == pytest.approx(4.0)
    assert m["max_abs_thrust"] == pytest.approx(3.0)
    assert m["rate_limit_violations"] == 0 and m["rate_limit_active_steps"] == 1
    m = compute_metrics(_arrays([0.0] * 4, commands=U), LIMITS)  # from rest: first step 2
    assert m["total_input_variation"] == pytest.approx(12.0)


def test_limit_and_contraction_counts():
    U = [[11.0, 0.0], [6.0, 0.0], [6.0, 0.0]]  # magnitude violated once, rate once (11 -> 6)
    m = compute_metrics(
        _arrays([0.0] * 4, commands=U, margin=[0.0, -0.01, 5.0], fallback=[False, True, False]),
        LIMITS,
    )
    assert m["thrust_limit_violations"] == 1
    assert m["rate_limit_violations"] == 2  # 0 -> 11 and 11 -> 6
    assert m["contraction_violations"] == 1
    assert m["contraction_active_steps"] == 1
    assert m["fallback_count"] == 1
    assert m["solve_time_median_s"] == pytest.approx(2e-3)


def test_heading_error_is_wrapped():
    m = compute_metrics(_arrays([0.0] * 3, heading_err=[2 * np.pi + 0.1, -2 * np.pi, 0.1]), LIMITS)
    assert m["iae_heading"] == pytest.approx((0.1 + 0.0) / 2 + (0.0 + 0.1) / 2)
    assert m["final_heading_error"] == pytest.approx(0.1)


def test_convergence_time_edge_cases():
    t = np.array([0.0, 1.0, 2.0])
    assert convergence_time(t, np.array([0.01, 0.02, 0.03])) == 0.0
    assert math.isnan(convergence_time(t, np.array([0.01, 0.02, 0.06])))
    assert convergence_time(t, np.array([0.05, 0.049, 0.0])) == 1.0  # 5 cm itself is not in
