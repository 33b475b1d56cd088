"""The sampled-data stability statement's hypotheses (``auv-lmpc certify``) and the
classification of the closed loop's V rises."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from auv_lmpc.certify import (
    CertifySettings,
    _t5s_at,
    certify_scenario,
    delta_window,
    statements_level,
)
from auv_lmpc.cli import app
from auv_lmpc.guarantees import (
    count_rises,
    decay_rate,
    disturbance_force,
    envelope_bound,
)
from auv_lmpc.roa import ROAError
from auv_lmpc.runner import run_scenario
from tests.conftest import small_t5s_bound, variant

SMALL = CertifySettings(
    n_times=4,
    n_points=40,
    n_predictor=8,
    n_sphere_times=4,
    n_radii=8,
    n_curvature=10,
    n_lipschitz=60,
    n_directions=20,
    modes=("rti",),
    seed=1,
    certificate_seconds=120.0,
    certificate_boxes=150,  # a box budget (reproducible) that proves a level on 1 s
    tube_boxes=0,
)


def test_envelope_bound_levels() -> None:
    # A floor of 0.05 near the reference, contraction by 0.9 far from it.
    W0 = np.array([1e-3, 0.02, 0.04, 0.2, 0.5, 1.0])
    W1 = np.array([0.05, 0.05, 0.06, 0.18, 0.45, 0.9])
    b = envelope_bound(W0, W1, 0.01, 1.0)
    assert b["W_no_rise"] == 0.04  # g(0.04) + eps = 0.07 >= 0.04; g(0.2) + eps < 0.2
    assert b["W_ultimate"] == pytest.approx(0.07)
    assert b["invariant"] == 1.0
    assert b["decay_per_sample"] == pytest.approx(max(0.19 / 0.2, 0.46 / 0.5, 0.91))
    assert envelope_bound(W0, 2 * W1, 0.0, 1.0)["invariant"] == 0.0


def test_certificate_gains_make_the_sampled_statement_non_vacuous() -> None:
    """With the certificate gains the level set is invariant and the rises of V above the
    no-rise level are absent at steps with tau_h attained (both forms); with the MPC4AMVs
    gains the hypothesis fails (no invariance at delta = 0.2 s)."""
    scenario = variant("case1-sampled", duration=1.0)
    certified = certify_scenario(scenario, SMALL)
    t5s = certified["sampled_theorem_T5s"]
    # every statement is made on the certified level, which lies below every verified
    # point with tau_h unattainable and below the sampled estimate's search
    lv = certified["level"]
    assert lv["rho_statements_source"] == "certified" == t5s["level_source"]
    rho_cert = lv["rho_certified"]
    assert 0.0 < rho_cert == lv["rho_statements"] == t5s["rho"]
    assert rho_cert <= lv["certificate"]["rho_upper_counterexample"]
    assert rho_cert <= lv["rho_unattainable_found"]
    ct = certified["continuous_time"]
    assert ct["tolerated_constant_force_N"] == pytest.approx(
        ct["gamma_per_s"] * np.sqrt(2.0 * rho_cert * min(scenario.vehicle_params.M_diag))
    )
    assert t5s["invariant"] is True
    assert 0.0 < t5s["V_no_rise"] < t5s["rho"]
    assert 0.0 < t5s["decay_per_sample"] < 1.0
    assert "not a proof" in t5s["method"] and "not a proof" in certified["level"]["method"]
    # the expansion bound on H2 is recorded with the curvature it would need (here: none
    # suffices, the sampled curvature exceeds it)
    lb = certified["linearised_bound_H2"]
    assert 0.0 < lb["A_norm_max"] < 1.0 and lb["floor_max"] > 0.0
    assert lb["curvature"] > lb["curvature_needed"] and lb["W_invariant"] == 0.0
    assert "sampled" in lb["method"]
    assert certified["instantaneous_theorem_T5"]["holds_at_delta"] is False
    for name, loop in certified["closed_loop"].items():
        assert loop["rises"]["rises_above_bound_attained"] == 0
        if name.endswith("/sampled"):  # [H1] covers what the closed loop realised (nan:
            # no step inside the level on this short run)
            assert not loop["rises"]["max_predictor_error"] > t5s["eps_predictor"]
    assert t5s["eps_predictor"] >= t5s["eps_predictor_sampled"]
    raised = bool(certified["H1_estimate_exceeded_on"])  # the nominal plant: raised if exceeded
    assert t5s["eps_predictor_raised_to_closed_loop"] == raised
    # a hypothesis broken on purpose: held for 0.6 s instead of 0.2 s, the auxiliary law's
    # one step no longer keeps the same certified level invariant
    config = scenario.controller
    assert _t5s_at(scenario, config, rho_cert, 0.2, SMALL).invariant is True
    assert _t5s_at(scenario, config, rho_cert, 0.6, SMALL).invariant is False
    sc = variant("case1")
    ctrl = sc.build_controller()
    bound = small_t5s_bound(sc, 0.7, n_times=6, n_points=60, n_predictor=4, n_sphere_times=3)
    assert bound.invariant is False
    assert decay_rate(ctrl.params, ctrl.law.gains) == pytest.approx(0.062, abs=1e-3)
    # The certificate gains: the slowest channel is then Lambda = 1 (surge and yaw ~2.9).
    assert certified["continuous_time"]["gamma_per_s"] == pytest.approx(1.0)  # type: ignore[attr-defined]


def test_statements_fall_back_to_the_estimate_only_when_nothing_is_certified() -> None:
    from auv_lmpc.roa_certificate import CertifiedLevel

    level = CertifiedLevel(
        rho_cert=2.0, rho_upper=3.0, status="budget", n_boxes=1, n_leaves=1, seconds=0, tol=0.02
    )
    assert statements_level(5.0, level, None)[:2] == (2.0, "certified")
    none = replace(level, rho_cert=0.0)
    for certified, note in ((None, "not computed (budget 0 s)"), (none, None)):
        rho, source, text = statements_level(5.0, certified, note)
        assert (rho, source) == (5.0, "estimate") and "not a proof" in text


def test_count_rises_classifies_by_level_and_attainment() -> None:
    r = run_scenario(variant("case1", duration=3.0)).result
    V, dV = r.lyapunov, r.dV_realised
    c = count_rises(r, rho=1.0, V_inf=1e-3)
    ok = np.isfinite(dV)
    assert c.steps_inside_level == int(np.sum(ok & (V <= 1.0)))
    total = (
        c.rises_above_bound_attained
        + c.rises_above_bound_not_attained
        + c.rises_below_bound
        + c.rises_outside_level
    )
    assert total == int(np.sum(ok & (dV > 0)))


def test_certify_command_writes_the_report_and_rejects_other_controllers(tmp_path) -> None:  # type: ignore[no-untyped-def]
    runner = CliRunner()
    res = runner.invoke(app, ["certify", "case1-kinematic", "--out", str(tmp_path / "k")])
    assert res.exit_code == 2 and "controller.kind" in res.output
    with pytest.raises(ROAError, match="--n-points"):
        CertifySettings(n_points=0)
    # the certificate's budget is refused as roa refuses it (one check serves both)
    for bad, option in (
        ({"certificate_boxes": 0}, "--certificate-boxes"),
        ({"certificate_seconds": -1.0}, "--certificate-seconds"),
        ({"certificate_seconds": float("nan")}, "--certificate-seconds"),
        ({"certificate_tol": 1.0}, "--certificate-tol"),
    ):
        with pytest.raises(ROAError, match=option):
            CertifySettings(**bad)  # type: ignore[arg-type]
    res = runner.invoke(app, ["certify", "case1", "--certificate-boxes", "0"])
    assert res.exit_code == 2 and "--certificate-boxes" in res.output


def test_disturbance_force_is_the_plants_departure_from_the_model() -> None:
    """Zero on the nominal plant; exactly |tau_ext| for a constant external force."""
    sc = variant("case1", duration=1.0)
    r = run_scenario(sc).result
    assert disturbance_force(sc, r) == 0.0
    data = sc.model_dump(mode="json", exclude_none=True)
    data["plant"] = {"tau_ext": [30.0, -40.0, 0.0]}
    pushed = type(sc).model_validate(data)
    assert disturbance_force(pushed, run_scenario(pushed).result) == pytest.approx(50.0)


def test_delta_window_brackets_where_the_sampled_statement_holds() -> None:
    """With the MPC4AMVs gains [T5s] fails at the seed's 0.2 s and holds at a shorter
    period; the window's ends are brackets of checked periods with the stated outcome."""
    tiny = CertifySettings(n_times=3, n_points=20, n_predictor=6, n_sphere_times=4, n_radii=6)
    w = delta_window(variant("case1"), 0.7, tiny, lo=0.01, hi=0.2, n_grid=3, iterations=1)
    outcome = {row["delta_s"]: row["holds"] for row in w["tried"]}
    assert outcome[0.2] is False
    assert w["largest_delta_holds_s"] is not None and w["largest_delta_holds_s"] < 0.2
    assert outcome[w["largest_delta_holds_s"]] is True
    assert outcome[w["largest_delta_fails_s"]] is False
    with pytest.raises(ROAError, match="0 < lo < hi"):
        delta_window(variant("case1"), 0.7, tiny, lo=0.3, hi=0.2)
