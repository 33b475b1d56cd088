"""The candidate-tube theorem's ingredients against the plant (``docs/theory.md`` §7.5):
the closed-loop rate of ``tau_h`` against a central difference of the law along the
flow, the branch-and-bound bounds against points of the set, and the proven per-sample
move of the candidate against one-sample flows of the plant with the thrust in the tube."""

from __future__ import annotations

import numpy as np
import pytest

from auv_lmpc.guarantees import decay_rate
from auv_lmpc.level_sets import scenario_level_sets
from auv_lmpc.plant import DynamicPlant, integrate_hold
from auv_lmpc.rate_tube import (
    count_tube_steps,
    growth,
    level_over_sample,
    sup_over_level,
    tube_force_gain,
    tube_functions,
    tube_row,
)
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import load_scenario
from auv_lmpc.vehicle import state_derivative
from tests.conftest import variant


@pytest.fixture(scope="module")
def tube_setup():  # type: ignore[no-untyped-def]
    sc = load_scenario("case1-sampled")
    _, sets = scenario_level_sets(sc, "the tube is checked")
    return sc, sets, tube_functions(sets, np.array([1.0, 0.6, 2.2]))


def _random_points(sets, rho, n, rng):  # type: ignore[no-untyped-def]
    """``(t, e3, w)`` columns uniformly in ``[0, 20] x E_rho``."""
    k = np.concatenate([np.asarray(sets.law.gains.Kp[:2]), np.asarray(sets.params.M_diag)])
    scale = np.concatenate([[float(sets.law.gains.Kp[2])], k])
    z = rng.normal(size=(6, n))
    z *= np.sqrt(2 * rho) * rng.uniform(size=n) ** (1 / 6) / np.linalg.norm(z, axis=0)
    return np.vstack([rng.uniform(0.0, 20.0, n), z / np.sqrt(scale)[:, None]])


def _state(sets, x):  # type: ignore[no-untyped-def]
    ref = sets.reference.evaluate([x[0]])
    return sets.state(np.array([x[2], x[3], x[1]]), x[4:7], ref), ref


def test_closed_loop_rate_matches_the_law_along_the_flow(tube_setup) -> None:  # type: ignore[no-untyped-def]
    """``r + K dtau`` is ``d tau_h / dt`` along the plant under ``T = T* + d``; dropping the
    offset (``dtau = 0``, the rate of a thrust exactly on ``T*``) is caught."""
    sc, sets, funcs = tube_setup
    P, rng, h = sets.params, np.random.default_rng(3), 1e-6
    dropped = []
    for x in _random_points(sets, 2.0, 6, rng).T:
        state, ref = _state(sets, x)
        d = rng.uniform(-80.0, 80.0, 4)
        T = P.B_pinv @ sets.law.evaluate(state, ref, 0).tau + d
        x_dot = np.asarray(state_derivative(P, state, P.B @ T)).ravel()
        ahead, back = (sets.reference.evaluate([x[0] + c * h]) for c in (1.0, -1.0))
        fd = (
            sets.law.evaluate(state + h * x_dot, ahead, 0).tau
            - sets.law.evaluate(state - h * x_dot, back, 0).tau
        ) / (2 * h)
        val = np.asarray(funcs.point(*x, *(P.B @ d))).ravel()
        assert val == pytest.approx(fd, rel=1e-5, abs=1e-4)
        wrong = np.asarray(funcs.point(*x, 0.0, 0.0, 0.0)).ravel()
        dropped.append(np.max(np.abs(wrong - fd)))
    assert min(dropped) > 1.0  # N/s: the offset's effect is far above the tolerance


def test_bounds_hold_at_points_of_the_set(tube_setup) -> None:  # type: ignore[no-untyped-def]
    sc, sets, funcs = tube_setup
    rng = np.random.default_rng(4)
    x = _random_points(sets, 0.5, 200, rng)
    x[0] = rng.uniform(0.0, sc.duration, x.shape[1])
    q = np.sign(np.vstack([np.asarray(funcs.ells(*c)).ravel() for c in x.T]).T)
    for name in ("F0", "F1", "mu"):
        b = sup_over_level(funcs, sets, name, rho=0.5, t_end=sc.duration, max_boxes=600)
        fun = getattr(funcs, name)
        values = [float(np.max(np.asarray(fun(*c, *qq)))) for c, qq in zip(x.T, q.T, strict=True)]
        assert max(values) <= b.upper and b.lower <= b.upper


def _sample_move(sets, plant, t, state, T, delta, rho_bar):  # type: ignore[no-untyped-def]
    """``|T - T*(t + delta)|_inf`` after holding ``T`` for a sample, or ``None`` if the flow
    leaves ``E_rhobar`` at one of five points of the sample."""
    for _ in range(5):
        state = integrate_hold(plant, t, state, T, delta / 5)
        t += delta / 5
        out = sets.law.evaluate(state, sets.reference.evaluate([t]), 0)
        if rho_bar < out.V:
            return None
    return float(np.max(np.abs(T - sets.params.B_pinv @ out.tau)))


def test_proven_move_bounds_one_sample_flows(tube_setup) -> None:  # type: ignore[no-untyped-def]
    """From states in ``E_rho`` with ``T = T*_k + d_0``, ``|d_0| <= c``, held for a sample —
    random ones, and the steps of a closed loop with the tube — wherever the flow stays in
    ``E_rhobar``, ``|T_k - T*_{k+1}| <= c + m(c)``; and the move is at least about the tube's
    own ``c`` (the offset is not undone within a sample)."""
    sc, sets, funcs = tube_setup
    P = sets.params
    delta, rho, W, c = 0.05, 2.0, 20.0, 8.0
    gamma = decay_rate(P, sets.law.gains)
    row = tube_row(
        funcs, sets, rho=rho, W=W, gamma=gamma, delta=delta, t_end=sc.duration, max_boxes=1500
    )
    assert row.rho_bar == pytest.approx(level_over_sample(rho, W, gamma, tube_force_gain(P), delta))
    assert row.move(c) > row.move(0.0) == pytest.approx(row.beta * growth(row.mu, delta) * row.F0)
    plant = DynamicPlant(P)
    rng = np.random.default_rng(5)
    moves = []
    for x in _random_points(sets, rho, 12, rng).T:
        state, ref = _state(sets, x)
        T = P.B_pinv @ sets.law.evaluate(state, ref, 0).tau + c * rng.choice([-1.0, 1.0], size=4)
        moves.append(_sample_move(sets, plant, float(x[0]), state, T, delta, row.rho_bar))
    kept = [m for m in moves if m is not None]
    assert len(kept) >= 10 and max(kept) <= c + row.move(c) and min(kept) >= 0.5 * c
    # the steps of a closed loop with the tube, at delta = 0.05 s, once inside E_rho
    loop = variant("case1-sampled", duration=4.0)
    loop = loop.model_copy(
        update={
            "controller": loop.controller.model_copy(
                update={"sampling_period": delta, "candidate_tube": c, "solver": "rti"}
            )
        }
    )
    r = run_scenario(loop).result
    checked = 0
    for k in range(len(r.commands) - 1):
        law = sets.law.evaluate(r.states[k], r.reference.at(k), 0)
        T = np.asarray(r.commands[k], dtype=float)
        if rho < law.V or np.max(np.abs(T - P.B_pinv @ law.tau)) > c + 1e-6:
            continue
        move = _sample_move(sets, plant, float(r.t[k]), r.states[k], T, delta, row.rho_bar)
        if move is not None:
            checked += 1
            assert move <= c + row.move(c)
    assert checked >= 10


def test_tube_steps_are_counted_after_entering_the_set() -> None:
    sc = variant("case1-sampled", duration=3.0)
    _, sets = scenario_level_sets(sc, "the loop is counted")
    r = run_scenario(sc).result
    step = sc.controller.limits(sets.params).step
    counts = count_tube_steps(r, sets, rho=25.0, step_limit=step)
    assert counts["first_in_omega"] is not None and counts["steps_after_entry"] > 0
    assert 0 <= counts["not_attained_after_entry"] <= int(np.nansum(r.saturated))
    assert counts["steps_in_omega"] <= counts["steps"]
    never = count_tube_steps(r, sets, rho=1e-12, step_limit=step)
    assert never["first_in_omega"] is None


def test_tube_certificate_reports_rows_and_refuses_nothing_silently() -> None:
    from auv_lmpc.rate_tube import TubeSettings, tube_certificate

    sc = load_scenario("case1-sampled")
    _, sets = scenario_level_sets(sc, "the tube is certified")
    tiny = TubeSettings(
        screen_boxes=150,
        full_boxes=300,
        full_seconds=2.0,
        levels=(0.01,),
        widths=(0.1,),
        deltas=(1.0, 0.1),
    )
    out = tube_certificate(
        sets, rho_top=1.0, delta=0.2, rate_max=1000.0, gamma=1.0, t_end=4.0, settings=tiny
    )
    assert [r["delta_s"] for r in out["rows"]] == pytest.approx([0.2, 0.02])
    for r in out["rows"]:
        assert r["status"] in ("screened_out", "bounded")
        assert r["proven"] is (
            r["status"] == "bounded" and r["c_max_N"] >= 0 and r["magnitude_proven"]
        )
        assert r["c_max_N"] <= r["c_max_sampled_values_N"] + 1e-9  # proof below the estimate
    # at 0.2 s even the values at points leave no tube: the proof cannot close there
    assert out["rows"][0]["status"] == "screened_out" and out["closes_at_scenario_delta"] is False
    assert "a proof" in out["method"]
    from auv_lmpc.certify import CertifySettings
    from auv_lmpc.cli_certify import _tube_rows
    from auv_lmpc.roa import ROAError

    rows = dict(_tube_rows({"tube_theorem": out, "tube_closed_loop": None}))
    assert rows["rate: tube theorem closes at delta (proof)"] == "no"
    for bad in ({"tube": -1.0}, {"tube": float("nan")}, {"tube_boxes": -1}):
        with pytest.raises(ROAError, match="--tube"):
            CertifySettings(**bad)  # type: ignore[arg-type]
