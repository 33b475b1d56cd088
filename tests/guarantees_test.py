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
from auv_lmpc.roa import ROAError, ROASettings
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
        # every rise inside the level, whatever the bound: at least those above it
        rises, every = loop["rises"], loop["rises_inside_level"]
        assert every["attained"] + every["not_attained"] == (
            rises["rises_above_bound_attained"]
            + rises["rises_above_bound_not_attained"]
            + rises["rises_below_bound"]
        )
        assert loop["mean_compute_time_ms"] > 0.0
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
        ({"certificate_cell_seconds": 0.0}, "--certificate-cell-seconds"),
        ({"certificate_cell_seconds": float("inf")}, "--certificate-cell-seconds"),
        ({"certificate_heading_cells": 0}, "--certificate-heading-cells"),
        ({"certificate_heading_cells": 10**6}, "--certificate-heading-cells"),
    ):
        with pytest.raises(ROAError, match=option):
            CertifySettings(**bad)  # type: ignore[arg-type]
        with pytest.raises(ROAError, match=option):
            ROASettings(**bad)  # type: ignore[arg-type]
    for args, option in (
        (["--certificate-boxes", "0"], "--certificate-boxes"),
        (["--certificate-heading-cells", "0"], "--certificate-heading-cells"),
    ):
        for command in ("certify", "roa"):
            res = runner.invoke(app, [command, "case1", *args, "--out", str(tmp_path / "x")])
            assert res.exit_code == 2 and option in res.output, res.output
            assert "Traceback" not in res.output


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


def test_decay_rate_and_tolerated_force_use_the_full_inertia(coupled_bluerov2) -> None:
    """A 2-DOF case with a known answer: on the BlueROV2 with x_g = 3 cm, give sway and yaw
    the same rate a = Kd_i / M_ii (no linear damping there). The coupled pair then decays
    at a / (1 + c), c = |M_vr| / sqrt(M_v M_r) — 11 % below a, which the diagonal formula
    returns. The law's own V_dot(tau_h) attains -2 gamma V along the slow eigenvector (the
    reference at rest, sigma small, so D(nu) = D_0) and never exceeds it at random points;
    the diagonal gamma is violated there. The tolerated force uses lambda_min(M)."""
    from auv_lmpc.backstepping import BacksteppingGains, BacksteppingLaw
    from auv_lmpc.guarantees import tolerated_force
    from auv_lmpc.reference import ReferenceSample

    p = coupled_bluerov2.vehicle_params
    M = p.M
    assert p.linear_damping.Y_v == p.linear_damping.N_r == 0.0
    a = 1.0 / M[1, 1]
    gains = BacksteppingGains(Kd=(1.0, 1.0, a * M[2, 2]))
    c = abs(M[1, 2]) / np.sqrt(M[1, 1] * M[2, 2])
    gamma = decay_rate(p, gains)
    assert gamma == pytest.approx(a / (1.0 + c), rel=1e-9)
    assert c > 0.1 and (1.0 + 13.7) / M[0, 0] > a  # surge and Lambda = 1 are faster
    law = BacksteppingLaw(p, gains)
    z3 = np.zeros((1, 3))
    rest = ReferenceSample(np.zeros(1), z3, z3, z3, z3, z3)
    sigma = 1e-7 * np.array([0.0, np.sqrt(M[2, 2]), np.sign(M[1, 2]) * np.sqrt(M[1, 1])])
    out = law.evaluate(np.concatenate([np.zeros(3), sigma]), rest, 0)
    assert -out.V_dot(out.tau) / (2.0 * out.V) == pytest.approx(gamma, rel=1e-4)
    assert out.V_dot(out.tau) > -2.0 * a * out.V  # the diagonal's gamma = a fails here
    rng = np.random.default_rng(2)
    ref = coupled_bluerov2.build_reference().evaluate([5.0])
    for _ in range(200):
        x = np.concatenate([ref.eta_d[0] + rng.normal(size=3) * 0.2, rng.normal(size=3) * 0.3])
        out = law.evaluate(x, ref, 0)
        assert out.V_dot(out.tau) <= -2.0 * gamma * out.V * (1.0 - 1e-9)
    lam_min = np.linalg.eigvalsh(M).min()
    assert tolerated_force(p, gamma, 2.0) == pytest.approx(gamma * np.sqrt(4.0 * lam_min))
    assert tolerated_force(p, gamma, 2.0) < gamma * np.sqrt(4.0 * min(p.M_diag))
