"""The auxiliary backstepping law against its Lyapunov theory (Shen et al. 2018)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_lmpc.backstepping import BacksteppingGains, BacksteppingLaw, auxiliary_thrust, wrap_angle
from auv_lmpc.limits import InputLimits
from auv_lmpc.reference import Reference, feedforward_tau
from auv_lmpc.vehicle import state_derivative

REF = Reference("sin(0.5*t)", "sin(0.25*t)")
small = st.floats(-1.0, 1.0, allow_nan=False)
states = st.tuples(small, small, st.floats(-3.1, 3.1), small, small, small).map(np.array)
times = st.floats(0.0, 40.0, allow_nan=False)
gains = st.tuples(st.floats(0.2, 5.0), st.floats(0.2, 5.0), st.floats(0.2, 5.0))


def _lyapunov(law, state, t):
    return law.evaluate(state, REF.evaluate([t]), 0).V


@settings(max_examples=100, deadline=None)
@given(offset=states, t=times, lam=gains, kp=gains, kd=gains)
def test_vdot_under_tau_h_is_negative(falcon, offset, t, lam, kp, kd):
    law = BacksteppingLaw(falcon, BacksteppingGains(Lambda=lam, Kp=kp, Kd=kd))
    ref = REF.evaluate([t])
    state = ref.state[0] + offset
    out = law.evaluate(state, ref, 0)
    vdot = out.V_dot(out.tau)
    # Closed form: -e^T Kp Lambda e - s^T (Kd + R D R^T) s.
    psi = state[2]
    R = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    from auv_lmpc.vehicle import damping

    Dstar = R @ damping(falcon, state[3:]) @ R.T
    expected = -out.e @ np.diag(kp) @ np.diag(lam) @ out.e - out.s @ (np.diag(kd) + Dstar) @ out.s
    assert vdot == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert vdot <= 1e-12


@settings(max_examples=40, deadline=None)
@given(offset=states, t=st.floats(0.5, 40.0), tau=st.tuples(small, small, small))
def test_vdot_formula_matches_the_time_derivative(falcon, offset, t, tau):
    """sigma^T tau + b equals dV/dt along the dynamics for any force (central difference)."""
    law = BacksteppingLaw(falcon)
    ref = REF.evaluate([t])
    state = ref.state[0] + 0.5 * offset
    tau = 200.0 * np.array(tau)
    out = law.evaluate(state, ref, 0)
    h = 1e-6
    xdot = state_derivative(falcon, state, tau)
    numeric = (
        _lyapunov(law, state + h * xdot, t + h) - _lyapunov(law, state - h * xdot, t - h)
    ) / (2 * h)
    assert out.V_dot(tau) == pytest.approx(numeric, rel=1e-5, abs=1e-5)


@pytest.mark.parametrize("t", [0.0, 7.3, 21.0])
def test_zero_error_gives_the_feedforward(falcon, t):
    ref = REF.evaluate([t])
    out = BacksteppingLaw(falcon).evaluate(ref.state[0], ref, 0)
    np.testing.assert_allclose(out.tau, feedforward_tau(falcon, ref)[0], atol=1e-9)
    assert pytest.approx(0.0, abs=1e-20) == out.V


@given(offset=states, prev=st.tuples(*[st.floats(-500, 500)] * 4).map(np.array))
def test_auxiliary_thrust_is_admissible(falcon, offset, prev):
    limits = InputLimits(np.full(4, 500.0), np.full(4, 200.0))
    ref = REF.evaluate([3.0])
    out = BacksteppingLaw(falcon).evaluate(ref.state[0] + 5 * offset, ref, 0)
    T_h, saturated = auxiliary_thrust(falcon, out.tau, prev, limits)
    assert limits.admissible(T_h, prev, tol=0.0)
    if not saturated:
        np.testing.assert_allclose(falcon.B @ T_h, out.tau, atol=1e-9)


@given(st.floats(-100.0, 100.0, allow_nan=False))
def test_wrap_angle_range(a):
    w = float(wrap_angle(a))
    assert -np.pi < w <= np.pi
    assert np.isclose(np.cos(w), np.cos(a)) and np.isclose(np.sin(w), np.sin(a), atol=1e-9)


def test_gains_must_be_positive():
    with pytest.raises(ValueError, match="positive"):
        BacksteppingGains(Kp=(1.0, 0.0, 1.0))


@settings(max_examples=30, deadline=None)
@given(offset=states, t=times)
def test_numpy_and_casadi_backends_of_the_law_agree(falcon, offset, t):
    from auv_lmpc.backstepping import backstepping_terms

    law = BacksteppingLaw(falcon, BacksteppingGains(Kp=(2.0, 3.0, 0.5)))
    ref = REF.evaluate([t])
    state = ref.state[0] + offset
    out = law.evaluate(state, ref, 0)
    tau, V, sigma, off, e, s = backstepping_terms(
        falcon, law.gains, state, ref.eta_d[0], ref.eta_d_dot[0], ref.eta_d_ddot[0]
    )
    np.testing.assert_allclose(out.tau, tau, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose([out.V, out.offset], [V, off], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(np.r_[out.sigma, out.e, out.s], np.r_[sigma, e, s], atol=1e-12)
    f = law.function()
    np.testing.assert_allclose(
        np.asarray(f(state, ref.eta_d[0], ref.eta_d_dot[0], ref.eta_d_ddot[0])[0]).ravel(),
        out.tau,
        rtol=1e-12,
        atol=1e-9,
    )
