"""The measured feedback's guard: a non-finite estimate is restarted from the last finite
one with the prior covariance (counted, logged), and an estimator that cannot recover
stops the run with a clear reason instead of running on a frozen estimate."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from auv_lmpc.estimation.ekf import ExtendedKalmanFilter
from auv_lmpc.estimation.feedback import MAX_CONSECUTIVE_RESETS
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import load_scenario


def test_a_nan_in_the_estimate_is_restarted_and_recovers_within_a_few_fixes(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    # One NaN written into the EKF's position at t = 3 s: without the guard the NaN
    # spreads to the whole state and covariance and the run continues on a frozen estimate.
    real = ExtendedKalmanFilter.update
    poisoned = [False]

    def update(self: ExtendedKalmanFilter, measurement):  # type: ignore[no-untyped-def]
        ok = real(self, measurement)
        if self.t >= 3.0 and not poisoned[0]:
            self.z[0] = np.nan
            poisoned[0] = True
        return ok

    monkeypatch.setattr(ExtendedKalmanFilter, "update", update)
    sc = load_scenario("case1-current-ekf").model_copy(update={"duration": 8.0})
    with caplog.at_level(logging.WARNING, logger="auv_lmpc"):
        run = run_scenario(sc)
    m, res = run.metrics, run.result
    assert poisoned[0] and res.completed
    assert m["estimator_resets"] == 1 and "restarted from its last finite" in caplog.text
    assert m["state_held"] == 0 and m["disturbance_held"] == 0
    assert np.all(np.isfinite(res.estimation.values)) and np.all(np.isfinite(res.commands))
    assert m["thrust_limit_violations"] == 0 and m["rate_limit_violations"] == 0
    assert m["fallback_count"] == 0
    # Restarted with the prior covariance, the next fixes count fully; three fixes later
    # the position estimate is back within one USBL standard deviation (0.25 m).
    err = np.linalg.norm(res.estimation.values[:, :2] - res.states[:, :2], axis=1)
    assert err[res.t >= 6.0].max() < 0.25
    # The restart re-ran the period's readings from the last finite estimate (t = 2.8 s).
    assert np.linalg.norm(res.estimation.values[15, :2] - res.estimation.values[14, :2]) < 0.5


@pytest.mark.parametrize(("attr", "size", "key"), [("disturbance", 5, "disturbance_held"),
                                                   ("state", 6, "state_held")])  # fmt: skip
def test_an_estimator_that_cannot_recover_stops_the_run(monkeypatch, attr, size, key) -> None:
    # An estimator whose disturbance (or state) reads NaN from t = 1 s whatever its
    # restarts do: the instants until the guard gives up are held and counted, no NaN or
    # out-of-limit thrust is applied, and the run stops with the reason (never continues
    # on a frozen estimate).
    real = getattr(ExtendedKalmanFilter, attr)

    def flaky(self: ExtendedKalmanFilter) -> np.ndarray:
        d = real.fget(self)
        return np.full(size, np.nan) if self.t >= 1.0 - 1e-9 else d

    monkeypatch.setattr(ExtendedKalmanFilter, attr, property(flaky))
    sc = load_scenario("case1-current-ekf").model_copy(update={"duration": 3.0})
    run = run_scenario(sc)
    m, res = run.metrics, run.result
    assert not res.completed and "cannot recover" in res.stop_reason
    # t = 1.0 ... 1.8 s restarted in vain and held; at 2.0 s the guard gives up.
    assert m[key] == MAX_CONSECUTIVE_RESETS == m["estimator_resets"]
    assert res.t[-1] == pytest.approx(1.8)
    assert np.all(np.isfinite(res.commands)) and np.all(np.isfinite(res.measured))
    assert m["thrust_limit_violations"] == 0 and m["rate_limit_violations"] == 0
    assert m["fallback_count"] == 0
    if attr == "state":  # the controller acted on the last finite estimate (t = 0.8 s)
        np.testing.assert_array_equal(res.measured[4], res.measured[9])
