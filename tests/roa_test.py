"""Region of attraction of the dynamic LMPC (sublevel set of the backstepping V)."""

from __future__ import annotations

import numpy as np
import pytest

from auv_lmpc.allocation import ThrustAllocator
from auv_lmpc.backstepping import BacksteppingLaw
from auv_lmpc.level_sets import inertia_factor, sigma_reach
from auv_lmpc.roa import (
    BacksteppingLevelSets,
    ROAError,
    ROASettings,
    estimate_region,
    initial_level,
    roa_summary,
)
from auv_lmpc.scenario import load_scenario


def _sets(case: str) -> tuple[BacksteppingLevelSets, float]:
    sc = load_scenario(case)
    p = sc.vehicle_params
    return (
        BacksteppingLevelSets(
            p,
            BacksteppingLaw(p, sc.controller.vehicle_gains(p)),
            sc.build_reference(),
            sc.controller.limits(p).magnitude[0],
        ),
        sc.duration,
    )


def test_V_of_the_coordinates_equals_the_law_s_V():
    sets, _ = _sets("case1")
    rng = np.random.default_rng(3)
    ref = sets.reference.evaluate([2.7])
    for _ in range(20):
        e, sigma = rng.normal(size=3) * 0.3, rng.normal(size=3) * 0.2
        out = sets.law.evaluate(sets.state(e, sigma, ref), ref, 0)
        assert np.isclose(out.V, sets.V(e, sigma), rtol=1e-10)
        assert np.allclose(out.e, e, atol=1e-12)
        assert np.allclose(out.sigma, sigma, atol=1e-12)


def test_auxiliary_force_is_attainable_on_fresh_samples_of_the_level_set():
    """The estimate, checked on points the estimator never saw: random directions, radii
    and reference times with V <= rho all have tau_h attainable within T_max (the best
    admissible thrust produces it)."""
    sets, t_end = _sets("case1")
    level = sets.estimate_level(
        t_end=t_end, n_directions=40, n_times=4, n_starts=2, rng=np.random.default_rng(1)
    )
    assert 0.0 < level.rho < level.heading_cap
    assert level.rho <= min(level.rho_sampling, level.rho_optimised)
    rng = np.random.default_rng(12345)
    for _ in range(300):
        z = rng.normal(size=6)
        z /= np.linalg.norm(z)
        r = np.sqrt(2.0 * level.rho) * rng.uniform(0.0, 1.0) ** (1 / 6)
        e, sigma = sets.point(z, r)
        ref = sets.reference.evaluate([rng.uniform(0.0, t_end)])
        assert sets.V(e, sigma) <= level.rho * (1 + 1e-12)
        assert sets.thrust_excess(e, sigma, ref) <= 0.0
        tau = sets.law.evaluate(sets.state(e, sigma, ref), ref, 0).tau
        box = np.full(4, -sets.thrust_max), np.full(4, sets.thrust_max)
        assert ThrustAllocator(sets.params.B).allocate(tau, *box).attained


@pytest.mark.slow
def test_every_sampled_start_inside_the_region_converges():
    sc = load_scenario("case1")
    settings = ROASettings(
        samples=6,
        duration=10.0,
        n_directions=40,
        n_times=4,
        n_starts=2,
        seed=2,
        certificate_seconds=2.0,
    )
    region = estimate_region(sc, settings)
    inside = [o for o in region.outcomes if o.inside]
    assert len(inside) == 3 and len(region.outcomes) == 6
    assert all(o.converged for o in inside)
    assert all(region.level.rho >= o.V0 for o in inside)
    assert all(region.level.rho < o.V0 for o in region.outcomes if not o.inside)
    summary = roa_summary(region, sc.name, settings)
    assert summary["fraction_converged_inside"] == 1.0
    assert summary["slice"]["max_position_error_inside_m"] > 0.1
    # with s = 0 (the default slice) V(0, x0) = 1/2 e^T Kp e
    o = inside[0]
    assert np.isclose(o.V0, 0.5 * (o.e_x**2 + o.e_y**2 + region.heading_error0**2))
    assert np.isclose(
        initial_level(
            region.sets,
            sc.build_reference().evaluate([0.0]),
            o.e_x,
            o.e_y,
            region.heading_error0,
            "sliding",
        ),
        o.V0,
    )


def test_roa_needs_the_dynamic_lmpc():
    with pytest.raises(ROAError, match="controller.kind"):
        estimate_region(load_scenario("case1-kinematic"), ROASettings(samples=0))
    with pytest.raises(ROAError, match="velocity"):
        ROASettings(velocity="fast")


def test_level_sets_use_the_full_inertia_of_a_coupled_vehicle(coupled_bluerov2):
    """A fully actuated vehicle with a coupled M (the BlueROV2 with its centre of gravity
    3 cm forward): V of the coordinates is the law's 1/2 sigma^T M sigma with the full M,
    ``point`` lies on the level it is asked for, and the level's bounding box
    (``sigma_reach``) is reached and never exceeded — the diagonal's ``sqrt(2 rho / M_ii)``
    is exceeded."""
    sc = coupled_bluerov2
    p = sc.vehicle_params
    assert not p.is_diagonal and p.M[1, 2] != 0.0
    sets = BacksteppingLevelSets(
        p, BacksteppingLaw(p, sc.controller.vehicle_gains(p)), sc.build_reference(), 40.0
    )
    rng = np.random.default_rng(4)
    ref = sets.reference.evaluate([3.1])
    for _ in range(10):
        e, sigma = rng.normal(size=3) * 0.3, rng.normal(size=3) * 0.2
        out = sets.law.evaluate(sets.state(e, sigma, ref), ref, 0)
        assert np.isclose(out.V, sets.V(e, sigma), rtol=1e-10)
        z = rng.normal(size=6)
        e, sigma = sets.point(z / np.linalg.norm(z), 0.7)
        assert np.isclose(sets.V(e, sigma), 0.5 * 0.7**2, rtol=1e-10)
    rho = 0.5 * 0.7**2
    reach = sigma_reach(p, rho)
    Z = rng.normal(size=(4000, 3))
    sig = np.linalg.solve(inertia_factor(p), (0.7 * Z / np.linalg.norm(Z, axis=1)[:, None]).T)
    assert np.all(np.abs(sig).max(axis=1) <= reach * (1 + 1e-12))
    # the box is touched: sigma along M^-1 e_i, scaled onto the level
    for i in range(3):
        s_i = p.M_inv[:, i] * np.sqrt(2.0 * rho / p.M_inv[i, i])
        assert 0.5 * s_i @ p.M @ s_i == pytest.approx(rho)
        assert abs(s_i[i]) == pytest.approx(reach[i])
    assert reach[2] > 1.005 * np.sqrt(2.0 * rho / p.M_diag[2])  # the diagonal's box is short


def test_roa_on_the_bluerov2_closed_loop():
    """The region estimate and its simulation check on the BlueROV2 (4 s per start)."""
    sc = load_scenario("bluerov2-case1")
    settings = ROASettings(
        samples=2,
        duration=4.0,
        n_directions=16,
        n_times=2,
        n_starts=1,
        seed=1,
        certificate_seconds=2.0,
    )
    region = estimate_region(sc, settings)
    assert 0.0 < region.level.rho < region.level.heading_cap
    assert len(region.outcomes) == 2
    assert all(o.converged for o in region.outcomes)
    summary = roa_summary(region, sc.name, settings)
    assert summary["scenario"] == "bluerov2-case1"
