"""The NEES Monte-Carlo's prior, drawn from the filter's ``P_0`` around the truth (the
guard on a non-finite state estimate is tested with the disturbance's, in
``estimation_disturbance_test.py``)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from auv_lmpc.estimation import consistency
from auv_lmpc.estimation.config import EstimatorConfig
from auv_lmpc.estimation.consistency import drawn_prior, monte_carlo, true_initial
from auv_lmpc.estimation.ekf import EKFSettings, ExtendedKalmanFilter
from auv_lmpc.scenario import load_scenario
from auv_lmpc.vehicle import load_vehicle

SC = load_scenario("case1-current-ekf")


def test_true_initial_knows_the_harmonic_current_and_the_gyro_bias() -> None:
    # current [0.1, 0.2 + 0.05 sin(0.2 t)]: V_c(0) = [0.1, 0.2], a_c(0) = [0, 0.01],
    # V_m = V_c + V_c'' / omega^2 = [0.1, 0.2]; gyro bias 0.0005 rad/s; force bias 0.
    z = true_initial(SC)
    expected = [0.0, -0.5, np.pi / 2, 0, 0, 0, 0.1, 0.2, 0, 0, 0, 5e-4, 0, 0.01, 0.1, 0.2]
    np.testing.assert_allclose(z, expected, atol=1e-6)


def test_drawn_prior_is_a_draw_from_p0_around_the_truth() -> None:
    std = SC.estimator.settings().prior_std()  # type: ignore[union-attr]
    w = np.array([(drawn_prior(SC, s) - true_initial(SC)) / std for s in range(400)])
    # Standardised draws: zero mean, unit variance, uncorrelated (fails if P0 is misused).
    assert np.all(np.abs(w.mean(axis=0)) < 0.2)
    assert np.all(np.abs(w.std(axis=0) - 1.0) < 0.12)
    # The initial NEES of the 8 judged components averages 8 over the runs.
    assert 7.2 < float(np.mean(np.sum(w[:, :8] ** 2, axis=1))) < 8.8
    np.testing.assert_array_equal(drawn_prior(SC, 7), drawn_prior(SC, 7))


def test_initial_mean_is_the_filters_prior_and_is_checked() -> None:
    mean = tuple(drawn_prior(SC, 2))
    cfg = SC.estimator.model_copy(update={"initial_mean": mean})  # type: ignore[union-attr]
    ekf = cfg.build(SC.vehicle_params)
    ekf.reset(0.0, np.zeros(6))
    np.testing.assert_array_equal(ekf.z, mean)
    with pytest.raises(ValidationError, match=r"initial_mean: current_model = 'harmonic' needs 16"):
        EstimatorConfig.model_validate(
            {**SC.estimator.model_dump(), "initial_mean": [0.0] * 12}  # type: ignore[union-attr]
        )
    with pytest.raises(ValueError, match="initial_mean: needs 12 finite entries"):
        ExtendedKalmanFilter(load_vehicle("falcon"), EKFSettings(initial_mean=(np.nan,) * 12))


def test_monte_carlo_starts_each_run_from_its_drawn_prior(monkeypatch) -> None:
    seen: list[tuple[float, ...] | None] = []
    real = consistency.run_scenario

    def spy(sc, **kw):  # type: ignore[no-untyped-def]
        seen.append(sc.estimator.initial_mean)
        return real(sc, **kw)

    monkeypatch.setattr(consistency, "run_scenario", spy)
    sc = SC.model_copy(update={"duration": 0.4})
    mc = monte_carlo(sc, seeds=2, first_seed=5, settle=0.0)
    np.testing.assert_array_equal(seen, [drawn_prior(SC, 5), drawn_prior(SC, 6)])
    assert mc.summary()["prior"].startswith("drawn")
    common = monte_carlo(sc, seeds=2, settle=0.0, draw_prior=False)
    assert seen[2:] == [None, None]
    assert "common to all runs" in common.summary()["prior"]


def test_monte_carlo_refuses_a_settle_that_leaves_no_instant() -> None:
    # from Python as from the CLI: a NaN or too long settle gave NaN verdicts, no error
    from auv_lmpc.scenario import ScenarioError

    sc = load_scenario("case1-current-ekf")
    for settle in (float("nan"), sc.duration, -1.0):
        with pytest.raises(ScenarioError, match=r"--settle \(settle\) must be .* got"):
            monte_carlo(sc, seeds=2, settle=settle)
