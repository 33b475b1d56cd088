"""The certified attainable level: the trust-region bound, synthetic families with a known
answer, the backstepping family against the law, and soundness against sampled points."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from auv_lmpc.certified_region import backstepping_family, certify_region
from auv_lmpc.feasibility import zonotope_normals
from auv_lmpc.level_sets import scenario_level_sets
from auv_lmpc.roa_certificate import (
    _AFFINE,
    _BLOCK,
    _UPPER,
    cell_data,
    cells_proven,
    certify_level,
    family_from_expressions,
    trust_region_bound,
)
from auv_lmpc.scenario import load_scenario


@pytest.fixture(scope="module")
def case1():
    _, sets = scenario_level_sets(load_scenario("case1"), "the level is certified")
    return sets, backstepping_family(sets, t_end=4.0)


def _ball(rng: np.random.Generator, n: int, dim: int, r: float) -> np.ndarray:
    y = rng.normal(size=(n, dim))
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    return r * y * rng.uniform(0.0, 1.0, size=(n, 1)) ** (1.0 / dim)


def test_trust_region_bound_is_the_maximum_over_the_ball():
    """An upper bound at every sampled point; within 1 % of the densest 2-D sample (the
    S-lemma makes the dual exact), indefinite and hard cases included."""
    rng = np.random.default_rng(3)
    for _ in range(30):
        A = rng.normal(size=(2, 2))
        A = A + A.T
        b = rng.normal(size=2) * rng.choice([0.0, 1.0])  # b = 0: the hard case
        r = rng.uniform(0.2, 2.0)
        mu, Q = np.linalg.eigh(A)
        bound = float(trust_region_bound(mu[None], (Q.T @ b)[None], np.array([r]))[0])
        ang = np.linspace(0.0, 2 * np.pi, 4001)
        y = np.concatenate(
            [r * np.column_stack([np.cos(ang), np.sin(ang)]), _ball(rng, 4000, 2, r)]
        )
        vals = np.einsum("ni,ij,nj->n", y, A, y) + y @ b
        assert bound >= vals.max() - 1e-9
        assert bound <= vals.max() + 0.01 * (1.0 + abs(vals.max()))


def _family(functionals, *, t, e3, w, h, p=None, args=None, margin=None, t_end=1.0):
    return family_from_expressions(
        functionals,
        t=t,
        e3=e3,
        w=w,
        bounds=np.array(h),
        scale=np.ones(5),
        k3=1.0,
        t_end=t_end,
        cap=4.0,
        p=p,
        abs_args=args,
        margin=margin,
    )


def test_a_time_varying_linear_family_matches_the_hand_solution():
    """``f = 0.5 sin t + 2 y_1``, ``|f| <= 3`` for all ``t`` in ``[0, 2 pi]``: ``0.5 + 2 r = 3``,
    ``r = 1.25``, ``rho = r^2 / 2 = 0.78125`` (heading error 0 is the worst slice)."""
    t, e3, w = ca.SX.sym("t"), ca.SX.sym("e3"), ca.SX.sym("w", 5)
    fam = _family(
        [0.5 * ca.sin(t) + 2 * w[0]],
        t=t,
        e3=e3,
        w=w,
        h=[3.0],
        t_end=2 * np.pi,
        margin=lambda tt, ee, ww: abs(0.5 * np.sin(tt) + 2 * ww[0]) - 3.0,
    )
    lv = certify_level(fam, tol=0.01, max_seconds=20.0)
    assert lv.status == "converged"
    assert 0.99 * 0.78125 <= lv.rho_cert <= 0.78125 <= lv.rho_upper
    # a box budget spent on the initial grid (8 cells x 16): no level of the schedule is
    # completed, yet the final bisection on the partition certifies one below the answer,
    # up to the first level tried (0.25 of the goal)
    short = certify_level(fam, tol=0.01, max_seconds=20.0, max_boxes=10, t_cell=np.pi / 4, n_e3=2)
    goal = 0.25 * 0.99 * short.rho_upper
    assert short.status == "budget" and 0.99 * goal <= short.rho_cert <= goal
    assert short.as_dict()["initial_grid"] == {"cell_seconds": np.pi / 4, "heading_cells": 2}


def test_an_absolute_value_family_matches_the_hand_solution():
    """``f = 3 y_1 |y_1| + y_2``: on the ball of radius ``r`` its maximum is
    ``3 r^2 + 1/12`` (``y_2 = 1/6``), so ``|f| <= 3 + 1/12`` holds exactly up to
    ``r = 1``, ``rho = 1/2`` — the sign split of ``|y_1|`` has to be exact for this."""
    t, e3, w = ca.SX.sym("t"), ca.SX.sym("e3"), ca.SX.sym("w", 5)
    p = ca.SX.sym("p")
    fam = _family(
        [3 * p * w[0] + w[1]],
        t=t,
        e3=e3,
        w=w,
        h=[3.0 + 1.0 / 12.0],
        p=[p],
        args=[w[0]],
        margin=lambda tt, ee, ww: abs(3 * ww[0] * abs(ww[0]) + ww[1]) - 3.0 - 1.0 / 12.0,
    )
    lv = certify_level(fam, tol=0.01, max_seconds=20.0)
    assert 0.97 * 0.5 <= lv.rho_cert <= 0.5 <= lv.rho_upper * (1 + 1e-9)


def test_the_backstepping_family_reproduces_the_law(case1):
    """Each facet functional rebuilt from the family's coefficients (the quadratic of the
    sign pattern of ``(u, v, r)`` at the point) equals ``n_j^T tau_h`` of the law."""
    sets, fam = case1
    normals = zonotope_normals(sets.params.B)[:6]
    J, K = fam.n_functionals, fam.n_abs
    rng = np.random.default_rng(0)
    for _ in range(20):
        t, e3 = rng.uniform(0.0, 4.0), rng.uniform(-1.0, 1.0)
        w = rng.normal(size=5) * np.array([0.5, 0.5, 0.05, 0.05, 0.1])
        coef = np.asarray(fam.coefficients(t, e3), dtype=float).ravel()
        base_l = J * 2**K * _BLOCK + J * K * _AFFINE
        ell = [
            coef[base_l + k * _AFFINE] + coef[base_l + k * _AFFINE + 1 :][:5] @ w for k in range(K)
        ]
        pattern = sum(1 << (K - 1 - k) for k in range(K) if ell[k] < 0.0)
        ref = sets.reference.evaluate([t])
        e, sigma = np.array([w[0], w[1], e3]), w[2:]
        tau = sets.law.evaluate(sets.state(e, sigma, ref), ref, 0).tau
        for j in range(J):
            blk = coef[(j * 2**K + pattern) * _BLOCK :][:_BLOCK]
            A = np.zeros((5, 5))
            for m, (a, b) in enumerate(_UPPER):
                A[a, b] = A[b, a] = blk[m]
            f = w @ A @ w + blk[len(_UPPER) : len(_UPPER) + 5] @ w + blk[-1]
            assert f == pytest.approx(normals[j] @ tau, rel=1e-9, abs=1e-7)


def test_no_cell_is_proven_at_a_level_holding_an_unattainable_point(case1):
    """Soundness at a sampled unattainable point (the estimate's search): the cell around it
    is never proven at its level — while a planted bug, ``T_max`` inflated by 50 %, proves
    it, so the check can fail."""
    sets, fam = case1
    est = sets.estimate_level(t_end=4.0, n_directions=30, n_times=2, n_starts=1)
    worst = est.worst
    e, sigma, t = np.asarray(worst["e"]), np.asarray(worst["sigma"]), float(worst["t"])
    assert sets.thrust_excess(e, sigma, sets.reference.evaluate([t])) > 0.0
    V = sets.V(e, sigma)
    a = np.array
    cell = (a([t - 0.01]), a([t + 0.01]), a([e[2] - 0.01]), a([e[2] + 0.01]))
    assert not cells_proven(fam, V * 1.001, cell_data(fam, *cell), cell[2], cell[3])[0]
    wrong = backstepping_family(sets, t_end=4.0, thrust_max=1.5 * sets.thrust_max)
    assert cells_proven(wrong, V * 1.001, cell_data(wrong, *cell), cell[2], cell[3])[0]


def test_the_certified_level_lies_below_every_unattainable_point_found(case1):
    """Case 1 over its first 2 s with a short budget: a positive certified level, below the
    certificate's own verified counterexample and below every unattainable point the
    sampled estimate finds."""
    sets, _ = case1
    lv = certify_region(sets, t_end=2.0, tol=0.05, max_boxes=1200, max_seconds=120.0)
    assert lv.rho_cert > 0.05
    assert lv.counterexample is not None and lv.counterexample.margin > 0.0
    assert lv.rho_cert <= lv.rho_upper
    est = sets.estimate_level(t_end=2.0, n_directions=30, n_times=3, n_starts=2)
    assert lv.rho_cert <= min(est.rho_sampling, est.rho_optimised)
    assert dataclasses.asdict(lv)["n_boxes"] == lv.n_boxes > 0


def test_the_rate_function_is_the_derivative_along_the_flow_and_bounded(case1):
    """``d tau_h / dt`` of :func:`tau_rate_function` equals a central difference of the law
    along the plant's flow; the interval bound ``D`` exceeds every sampled rate."""
    from auv_lmpc.rate_bound import rate_bound, tau_rate_function
    from auv_lmpc.vehicle import state_derivative

    sets, _ = case1
    fun = tau_rate_function(sets)
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(4):
        t = rng.uniform(0.0, 30.0)
        e = rng.normal(size=3) * [0.3, 0.3, 0.3]
        sigma = rng.normal(size=3) * 0.03
        T = rng.uniform(-400.0, 400.0, size=4)
        x = sets.state(e, sigma, sets.reference.evaluate([t]))
        x_dot = np.asarray(state_derivative(sets.params, x, sets.params.B @ T)).ravel()
        ahead, back = sets.reference.evaluate([t + h]), sets.reference.evaluate([t - h])
        fd = (
            sets.law.evaluate(x + h * x_dot, ahead, 0).tau
            - sets.law.evaluate(x - h * x_dot, back, 0).tau
        ) / (2 * h)
        sym = np.array(fun(t, e[2], e[0], e[1], *sigma, *T, *np.sign(x[3:6])), dtype=float)
        assert sym.ravel() == pytest.approx(fd, rel=1e-5, abs=1e-3)
    rb = rate_bound(sets, rho=0.3, t_end=2.0, t_cell=0.5, n_e3=4, n_samples=60)
    assert np.all(rb.sampled <= rb.D) and np.all(rb.sampled > 0.0)


def test_a_coupled_inertia_is_certified_in_its_own_coordinates(coupled_bluerov2):
    """The BlueROV2 with x_g = 3 cm (coupled M) over its first second: the family in the
    coordinates xi = F sigma (F^T F = M) reproduces the law, the certified level is
    positive and below its verified counterexample (reported in sigma, on its level), and
    every sampled point of the certified ellipsoid is attainable by the law itself."""
    _, sets = scenario_level_sets(coupled_bluerov2, "the level is certified")
    assert not sets.params.is_diagonal
    fam = backstepping_family(sets, t_end=1.0)
    assert np.all(fam.scale[2:] == 1.0)
    lv = certify_region(
        sets, t_end=1.0, tol=0.5, max_boxes=200, max_seconds=60.0, t_cell=0.25, n_e3=32
    )
    assert 0.0 < lv.rho_cert <= lv.rho_upper
    cex = lv.counterexample
    assert cex is not None
    d = cex.as_dict()
    e, sigma = np.asarray(d["e"]), np.asarray(d["sigma"])
    assert sets.V(e, sigma) == pytest.approx(cex.V, rel=1e-9)
    assert sets.thrust_excess(e, sigma, sets.reference.evaluate([cex.t])) > 0.0
    rng = np.random.default_rng(5)
    for _ in range(150):
        z = rng.normal(size=6)
        e, sigma = sets.point(z / np.linalg.norm(z), np.sqrt(2.0 * lv.rho_cert))
        t = rng.uniform(0.0, 1.0)
        assert sets.thrust_excess(e, sigma, sets.reference.evaluate([t])) <= 0.0
