"""The seed's bounded kinematic law (eq. 13) and Lyapunov function (eq. 14)."""

from __future__ import annotations

import casadi as ca
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_lmpc.kinematic import (
    KinematicGains,
    KinematicLaw,
    error_dynamics,
    lyapunov,
    sinc,
    tracking_error,
)

finite = st.floats(-50.0, 50.0, allow_nan=False)
angle = st.floats(-np.pi, np.pi, allow_nan=False)
tiny_angle = st.floats(-1e-6, 1e-6, allow_nan=False)
speed = st.floats(0.0, 2.0, allow_nan=False)
gains = st.builds(
    KinematicGains,
    lambda1=st.floats(0.01, 20.0),
    xi1=st.floats(0.01, 10.0),
    xi2=st.floats(0.01, 5.0),
)


def _grad_V(x_e: np.ndarray, lam: float) -> np.ndarray:
    xe, ye, th = x_e
    den = 1.0 + xe**2 + ye**2
    return np.array([lam * xe / den, lam * ye / den, th])


@settings(max_examples=300, deadline=None)
@given(finite, finite, st.one_of(angle, tiny_angle), speed, gains)
def test_V_dot_under_h_is_non_positive_and_matches_closed_form(xe, ye, th, v_d, g):
    law = KinematicLaw(g)
    x_e = np.array([xe, ye, th])
    out = law.evaluate(x_e, v_d=v_d, w_d=0.3)
    closed = -g.lambda1 * g.xi2 * xe * np.tanh(xe) / (1 + xe**2 + ye**2) - g.xi1 * th * np.tanh(th)
    assert out.V_dot_h <= 1e-12
    assert np.isclose(out.V_dot_h, closed, rtol=1e-9, atol=1e-12)
    # the candidate command reproduces h: V_dot(command_h) = V_dot(x_e, h)
    assert np.isclose(out.V_dot(out.command), out.V_dot_h, rtol=1e-9, atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(finite, finite, st.one_of(angle, tiny_angle), speed, gains)
def test_h_within_global_bounds(xe, ye, th, v_d, g):
    law = KinematicLaw(g)
    h = law.h(np.array([xe, ye, th]), v_d)
    assert np.all(np.isfinite(h))
    assert np.all(np.abs(h) <= law.bounds(v_d) * (1 + 1e-12))


@settings(max_examples=200, deadline=None)
@given(
    finite,
    finite,
    angle,
    speed,
    st.floats(-3.0, 3.0),
    st.floats(-2.0, 2.0),
    st.floats(-3.0, 3.0),
    gains,
)
def test_V_dot_is_gradient_times_error_dynamics_for_any_yaw_rate(xe, ye, th, v_d, w_d, v, w, g):
    """The w terms cancel: dV/dx_e . f(x_e, v, w) equals the affine form for every w."""
    law = KinematicLaw(g)
    x_e = np.array([xe, ye, th])
    f = error_dynamics(x_e, np.array([v, w]), v_d, w_d)
    exact = float(_grad_V(x_e, g.lambda1) @ f)
    out = law.evaluate(x_e, v_d=v_d, w_d=w_d)
    u_e = np.array([v_d * np.cos(th) - v, w_d - w])
    assert np.isclose(out.V_dot(np.array([v, w])), exact, rtol=1e-9, atol=1e-9)
    assert np.isclose(law.V_dot(x_e, u_e, v_d), exact, rtol=1e-9, atol=1e-9)


def test_h_is_continuous_through_zero_heading_error():
    law = KinematicLaw()
    x_e = np.array([0.4, -0.7, 0.0])
    h0 = law.h(x_e, 0.6)
    for th in (1e-3, 1e-6, 1e-9, -1e-9):
        assert np.allclose(law.h(x_e + [0, 0, th], 0.6), h0, atol=5 * abs(th) + 1e-15)
    lam, v_d = law.gains.lambda1, 0.6
    assert np.isclose(h0[1], -lam * v_d * (-0.7) / (1 + 0.16 + 0.49))


def test_sinc_numpy_and_casadi_agree():
    th = ca.SX.sym("th")
    f = ca.Function("s", [th], [sinc(th)])
    grad = ca.Function("ds", [th], [ca.jacobian(sinc(th), th)])
    for v in (0.0, 1e-8, 5e-5, 1e-4, 2e-4, 0.3, -2.0, np.pi):
        assert np.isclose(float(f(v)), float(sinc(v)), rtol=1e-14, atol=1e-15)
        assert np.isfinite(float(grad(v)))


def test_error_frame_and_V():
    # vehicle at the origin facing +y; the reference one metre ahead: x_e = 1, y_e = 0
    x_e = tracking_error(np.array([0.0, 0.0, np.pi / 2]), np.array([0.0, 1.0, np.pi / 2]))
    assert np.allclose(x_e, [1.0, 0.0, 0.0])
    # heading error wraps
    x_e = tracking_error(np.zeros(3), np.array([0.0, 0.0, 2 * np.pi - 0.1]))
    assert np.isclose(x_e[2], -0.1)
    assert lyapunov(np.zeros(3), 2.0) == 0.0
    assert np.isclose(lyapunov(np.array([1.0, 0.0, 0.0]), 2.0), np.log(2.0))
