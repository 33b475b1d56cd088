"""The auxiliary law's one-step map and the worst point of its level spheres ([H2] of
docs/theory.md §7.3), checked against brute force and against the LMPC's own predictor."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_lmpc.allocation import ThrustAllocator
from auv_lmpc.guarantees import count_rises
from auv_lmpc.one_step import OneStepMap, trust_region_max
from auv_lmpc.runner import run_scenario
from tests.conftest import small_t5s_bound, variant


@pytest.fixture(scope="module")
def certificate_case() -> tuple[object, object, OneStepMap]:
    sc = variant("case1-sampled", duration=6.0)
    ctrl = sc.build_controller()
    zmap = OneStepMap(ctrl.params, ctrl.law, ctrl.ocp.F, 500.0)  # type: ignore[attr-defined]
    return sc, ctrl, zmap


@pytest.fixture(scope="module")
def coupled_case(coupled_bluerov2: object) -> tuple[object, object, OneStepMap]:
    """The coupled-inertia BlueROV2 (x_g = 3 cm): its coordinates need the full M."""
    ctrl = coupled_bluerov2.build_controller()  # type: ignore[attr-defined]
    zmap = OneStepMap(ctrl.params, ctrl.law, ctrl.ocp.F, 40.0)
    return coupled_bluerov2, ctrl, zmap


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), radius=st.floats(0.01, 10.0))
def test_trust_region_max_is_the_maximum_on_the_circle(seed: int, radius: float) -> None:
    """Exact: no point of a dense circle exceeds it, and the densest point comes within
    the grid's resolution of it (so half of it, or any visibly smaller value, fails)."""
    rng = np.random.default_rng(seed)
    c, A = rng.normal(size=2), rng.normal(size=(2, 2))
    best, w = trust_region_max(c, A, radius)
    assert np.linalg.norm(w) == pytest.approx(radius)
    assert np.linalg.norm(c + A @ w) == pytest.approx(best)
    theta = np.linspace(0.0, 2.0 * np.pi, 20_001)
    ring = radius * np.column_stack([np.cos(theta), np.sin(theta)])
    values = np.linalg.norm(c + ring @ A.T, axis=1)
    resolution = np.linalg.norm(A, 2) * radius * (theta[1] - theta[0])
    assert values.max() <= best * (1.0 + 1e-9) + 1e-12
    assert values.max() >= best - resolution


@pytest.mark.parametrize(("case", "scale"), [("certificate_case", 3.0), ("coupled_case", 0.1)])
def test_one_step_map_is_the_lmpc_predictor_under_the_auxiliary_thrust(
    case: str, scale: float, request: pytest.FixtureRequest
) -> None:
    """|Z_t(w)|^2 is the sampled row's V(t + delta, F(x, T_h)) wherever tau_h is
    attained: the map and the controller share one predictor and one V — also for a
    coupled inertia, whose coordinates use the full M (its diagonal would fail)."""
    sc, ctrl, zmap = request.getfixturevalue(case)
    reference = sc.build_reference()
    alloc = ThrustAllocator(ctrl.params.B)
    lo, hi = np.full(4, -zmap.thrust_max), np.full(4, zmap.thrust_max)
    rng = np.random.default_rng(3)
    checked = 0
    for t in (0.7, 2.9, 4.4):
        ref = reference.evaluate([t, t + 0.2])
        for _ in range(4):
            w = rng.normal(size=6)
            w *= rng.uniform(0.01, scale) / np.linalg.norm(w)
            e, sigma = zmap.error_from_coordinates(w)
            eta = ref.eta_d[0] + e
            c, s = np.cos(eta[2]), np.sin(eta[2])
            R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            lam = np.asarray(ctrl.law.gains.Lambda)  # type: ignore[attr-defined]
            x = np.concatenate([eta, sigma + R.T @ (ref.eta_d_dot[0] - lam * e)])
            a = alloc.allocate(ctrl.law.evaluate(x, ref, 0).tau, lo, hi)  # type: ignore[attr-defined]
            assert a.attained == zmap.attained(w, ref)
            if not a.attained:
                continue
            V1, _ = ctrl.next_lyapunov.value(x, a.thrust, ref.state[1])  # type: ignore[attr-defined]
            w1, _ = zmap.evaluate(w, ref)
            assert float(w1 @ w1) == pytest.approx(V1, rel=1e-9, abs=1e-12)
            assert float(w @ w) == pytest.approx(  # V(t, x) = |w|^2
                ctrl.law.evaluate(x, ref, 0).V,  # type: ignore[attr-defined]
                rel=1e-9,
            )
            checked += 1
    assert checked >= 8


def test_worst_sphere_point_beats_random_points(
    certificate_case: tuple[object, object, OneStepMap],
) -> None:
    """At t = 18.3 s, W = 0.2 on case1-sampled, W rises over the sample under the
    auxiliary law; the maximisation finds a point with a larger rise than the best of
    3000 random points of the sphere, which miss more than half of it."""
    _, _, zmap = certificate_case
    ref = variant("case1-sampled").build_reference().evaluate([18.3, 18.5])
    radius = 0.2
    worst = zmap.worst_on_sphere(ref, radius)
    assert worst.attained
    assert np.linalg.norm(worst.w) == pytest.approx(radius)
    assert np.linalg.norm(zmap.evaluate(worst.w, ref)[0]) == pytest.approx(worst.W1)
    rng = np.random.default_rng(0)
    sampled = 0.0
    for _ in range(3000):
        w = rng.normal(size=6)
        w *= radius / np.linalg.norm(w)
        sampled = max(sampled, float(np.linalg.norm(zmap.evaluate(w, ref)[0])))
    assert radius < worst.W1
    assert worst.W1 - sampled > 0.5 * (worst.W1 - radius)


def test_predictor_error_estimate_holds_on_the_run_and_fails_on_a_mismatched_plant() -> None:
    """[H1] checked on closed loops: the realised |W(plant) - W(predictor)| stays below
    the estimated eps_F with the nominal plant, and exceeds it when the hypothesis [A2]
    (plant = model) is broken with 30 % more added mass and damping."""
    sc = variant("case1-sampled", duration=5.0)
    bound = small_t5s_bound(sc, 30.0, n_times=3, n_points=20, n_predictor=12, n_sphere_times=4)
    nominal = count_rises(run_scenario(sc).result, 30.0, bound.V_no_rise)
    assert 0.0 < nominal.max_predictor_error <= bound.eps_predictor
    data = sc.model_dump(mode="json", exclude_none=True)
    data["plant"] = {"hydrodynamic_factor": 1.3}
    mismatched = count_rises(run_scenario(type(sc).model_validate(data)).result, 30.0, 0.0)
    assert mismatched.max_predictor_error > bound.eps_predictor
