"""The proven [H1] and [H2] of [T5s] (``docs/theory.md`` §7.3) against the plant: the RK4
error bound against DOP853 at tight tolerances, the held step's bound against one-sample
flows of the plant under ``T_h``, and the theorem's arithmetic against a brute-force
evaluation of its piecewise affine ``g``; each with a deliberately broken variant caught."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from auv_lmpc.guarantees import decay_rate
from auv_lmpc.integrators import rk4_step
from auv_lmpc.interval import enclose
from auv_lmpc.level_sets import scenario_level_sets
from auv_lmpc.rk4_error import (
    PredictorErrorError,
    field_functions,
    local_error,
    picard_box,
    predictor_error_bound,
)
from auv_lmpc.sampled_proof import (
    LevelRates,
    force_weights,
    level_rates,
    proven_statement,
    weighted_force_gain,
    zoh_integral,
)
from auv_lmpc.vehicle import state_derivative
from tests.conftest import variant

DELTA = 0.01
RHO = 1.0
T_END = 10.0


@pytest.fixture(scope="module")
def proof_setup():  # type: ignore[no-untyped-def]
    """``case1-sampled`` at ``delta = 0.01`` s (its predictor: one RK4 step of 0.01 s)."""
    from auv_lmpc.scenario import load_scenario

    ctrl = dict(load_scenario("case1-sampled").model_dump(mode="json")["controller"])
    ctrl["sampling_period"] = DELTA
    sc = variant("case1-sampled", controller=ctrl)
    _, sets = scenario_level_sets(sc, "the proof is checked")
    return sets, sc.build_controller(sets.reference).next_lyapunov


def _flow(P, x, T, h):  # type: ignore[no-untyped-def]
    rhs = lambda t, y: np.asarray(state_derivative(P, y, P.B @ T), dtype=float).ravel()  # noqa: E731
    return solve_ivp(rhs, (0.0, h), x, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]


def _points(sets, rng, n):  # type: ignore[no-untyped-def]
    out = []
    for _ in range(n):
        t = float(rng.uniform(0.0, T_END - DELTA))
        ref = sets.reference.evaluate([t, t + DELTA])
        z = rng.normal(size=6)
        e, sigma = sets.point(z / np.linalg.norm(z), np.sqrt(2 * RHO) * rng.uniform() ** (1 / 6))
        out.append((ref, sets.state(e, sigma, ref)))
    return out


def _point_taylor(funcs, x, T, h):  # type: ignore[no-untyped-def]
    """The Taylor quantities at one state, over the a-priori enclosure of one step."""
    c, s = np.array([[np.cos(x[2])]]), np.array([[np.sin(x[2])]])
    nu = (x[3:, None], x[3:, None])
    q_lo, q_hi, ok = picard_box(funcs.rates, (c, c, s, s), nu, 500.0, 4, h)
    assert ok.all()
    Tc = np.asarray(T, dtype=float)[:, None]
    at_lo, at_hi = enclose(funcs.taylor, np.vstack([c, s, q_lo, Tc]), np.vstack([c, s, q_hi, Tc]))
    zero = np.zeros((1, 1))
    x0 = np.vstack([c, s, zero, x[3:, None], Tc])
    exact = enclose(funcs.taylor, x0, x0)[0][:, 0]
    return at_lo, at_hi, exact


def test_rk4_error_bound_holds_and_the_flow_remainder_needs_its_curvature(proof_setup) -> None:  # type: ignore[no-untyped-def]
    """Componentwise ``|Phi_h - RK4_h| <=`` :func:`local_error` at random states and
    corner thrusts; the exact flow's own remainder ``|x(h) - P|`` is within
    ``h^3/6 sup |x'''|``, and dropping the ``D^2 f [f, f]`` part of ``x'''`` (the damping's
    curvature) is caught."""
    sets, _ = proof_setup
    P, rng, h = sets.params, np.random.default_rng(5), 0.02
    funcs = field_functions(P)
    f = lambda y, T: np.asarray(state_derivative(P, y, P.B @ T), dtype=float).ravel()  # noqa: E731
    broken_caught = False
    for _, x in _points(sets, rng, 12):
        T = 500.0 * rng.choice([-1.0, 1.0], size=4)
        xe = _flow(P, x, T, h)
        lo, hi, at = _point_taylor(funcs, x, T, h)
        bound = local_error(lo, hi, h)[:, 0]
        assert np.all(np.abs(xe - rk4_step(f, x, T, h)) <= bound)
        fq, J = at[2:6], at[6:30].reshape(6, 4)
        P2 = x + h * at[0:6] + h**2 / 2 * (J @ fq)
        mag = np.maximum(np.abs(lo), np.abs(hi))[:, 0]
        assert np.all(np.abs(xe - P2) <= h**3 / 6 * mag[126:132] + 1e-12)
        jjf = J @ (J[2:6] @ fq)  # x''' at the start without D^2 f [f, f]
        broken_caught |= bool(np.any(np.abs(xe - P2) > 2.0 * h**3 / 6 * np.abs(jjf)))
    assert broken_caught


def test_predictor_error_bound_covers_the_realised_error(proof_setup) -> None:  # type: ignore[no-untyped-def]
    """``eps_F`` (a small budget) is at least ``|W(Phi) - W(F)|`` at random points of the
    set with ``T_h`` and with corner thrusts; ``substeps != 1`` is refused."""
    sets, pred = proof_setup
    P, rng = sets.params, np.random.default_rng(7)
    b = predictor_error_bound(sets, rho=RHO, delta=DELTA, t_end=T_END, max_boxes=1500)
    realised = 0.0
    for k, (ref, x) in enumerate(_points(sets, rng, 16)):
        if k % 2:
            T = P.B_pinv @ sets.law.evaluate(x, ref, 0).tau
        else:
            T = 500.0 * rng.choice([-1.0, 1.0], size=4)
        W_plant = np.sqrt(pred.value_at_state(_flow(P, x, T, DELTA), ref.state[1]))
        W_pred = np.sqrt(max(pred.value(x, T, ref.state[1])[0], 0.0))
        realised = max(realised, abs(W_plant - W_pred))
    assert 0.0 < realised <= b.eps_predictor
    assert b.row_scale > 0.0 and np.isfinite(b.row_scale)
    with pytest.raises(PredictorErrorError, match="rk4_substeps = 2"):
        predictor_error_bound(sets, rho=RHO, delta=DELTA, t_end=T_END, substeps=2)


def test_held_step_bound_holds_and_needs_its_zoh_term(proof_setup) -> None:  # type: ignore[no-untyped-def]
    """``W(t + delta, Phi(x, T_h)) <= e^{-gamma delta} W + c_s F0 I / sqrt 2`` at random
    points of the set and at the reference itself, and the predictor's one-step map
    ``|Z_t(w)| = W(t + delta, F(x, T_h))`` within that plus ``eps_F`` ([H2] as [T5s] uses it);
    without the zero-order-hold term the bound fails at the reference (where ``W = 0`` but
    the held step leaves an error)."""
    sets, pred = proof_setup
    P, rng = sets.params, np.random.default_rng(11)
    gamma = decay_rate(P, sets.law.gains)
    s = force_weights(P)
    c_s = weighted_force_gain(P, s)
    rates = level_rates(
        sets, rho_top=RHO, t_end=T_END, weights=s, fractions=(1.0,), max_boxes=3000
    )[0]
    assert rates.F0_found <= rates.F0 and rates.mu_found <= rates.mu
    offset = c_s * rates.F0 * zoh_integral(gamma, rates.mu, DELTA) / np.sqrt(2.0)
    points = _points(sets, rng, 12)
    for t in np.linspace(0.5, T_END - 0.5, 6):
        ref = sets.reference.evaluate([t, t + DELTA])
        points.append((ref, sets.state(np.zeros(3), np.zeros(3), ref)))
    eps_F = predictor_error_bound(
        sets, rho=RHO, delta=DELTA, t_end=T_END, max_boxes=1500
    ).eps_predictor
    broken = 0
    for ref, x in points:
        law = sets.law.evaluate(x, ref, 0)
        W0 = np.sqrt(law.V)
        T_h = P.B_pinv @ law.tau
        W1 = np.sqrt(pred.value_at_state(_flow(P, x, T_h, DELTA), ref.state[1]))
        Z = np.sqrt(max(pred.value(x, T_h, ref.state[1])[0], 0.0))
        lam = np.exp(-gamma * DELTA)
        assert lam * W0 + offset >= W1
        assert lam * W0 + offset + eps_F >= Z
        broken += int(lam * W0 < W1)
    assert broken >= 6  # every reference point at least


def test_statement_arithmetic_matches_a_brute_force_g() -> None:
    """No-rise level, ultimate bound, invariant level and decay of
    :func:`proven_statement` against ``G(W) = e^{-gamma delta} W + a_j`` on a fine grid."""
    rates = [
        LevelRates(rho=0.01, rho_bar=0.011, F0=40.0, mu=7.0),
        LevelRates(rho=0.1, rho_bar=0.11, F0=90.0, mu=7.2),
        LevelRates(rho=1.0, rho_bar=1.1, F0=400.0, mu=8.0),
    ]
    gamma, c_s, delta, eps_F, eps_c = 1.0, 0.1, 0.01, 1e-4, 2e-5
    st = proven_statement(rates, gamma=gamma, c_s=c_s, delta=delta, eps_F=eps_F, eps_c=eps_c)
    W = np.linspace(1e-6, 1.0, 200_001)
    G = np.array([st.g(w) for w in W[::100]]) + eps_F + eps_c
    Wc = W[::100]
    rising = Wc[Wc <= G]
    assert st.closes and st.V_invariant == 1.0
    assert abs(st.W_no_rise - rising.max()) <= 1e-3 * max(1.0, rising.max())
    assert st.W_ultimate >= st.g(st.W_no_rise) + eps_F + eps_c - 1e-12
    far = Wc >= 2 * st.W_no_rise
    assert st.decay_per_sample >= np.max(G[far] / Wc[far]) - 1e-9
    # a bigger hold term makes the top level fail: the largest invariant level drops
    worse = [LevelRates(r.rho, r.rho_bar, r.F0 * 30.0, r.mu) for r in rates]
    st2 = proven_statement(worse, gamma=gamma, c_s=c_s, delta=delta, eps_F=eps_F, eps_c=eps_c)
    assert st2.V_invariant < 1.0
