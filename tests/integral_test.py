"""The integral action on the estimated position error (controllers/integral.py): a shift
of the measured position is a shift of the reference, the integrator's anti-windup, the
settings' checks, and the window mean it removes in the closed loop."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from pydantic import ValidationError

from auv_lmpc.codegen.controller import check_config
from auv_lmpc.codegen.generate import CodegenError
from auv_lmpc.compare import controller_variant
from auv_lmpc.controller_config import LMPCConfig
from auv_lmpc.controllers.integral import PositionIntegral
from auv_lmpc.reference import Reference
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import Scenario, load_scenario

X = np.array([0.02, -0.49, 1.55, 0.1, 0.0, 0.05])


def _lmpc(sc: Scenario, reference: Reference, **update: object):  # type: ignore[no-untyped-def]
    cfg = sc.controller.model_copy(update=update)
    ctrl = cfg.build(sc.vehicle_params, reference)
    ctrl.reset(0.0, X, np.zeros(4))
    return ctrl


def test_a_shifted_position_is_a_shifted_reference() -> None:
    # The model does not depend on where the vehicle is: acting on p + s against p_ref is
    # tracking p_ref - s from p, in the OCP, the law and the contraction row at once.
    sc = load_scenario("case1")
    s = np.array([0.03, -0.02])
    shifted_ref = Reference(f"0.5*t - ({s[0]})", f"sin(0.5*t) - ({s[1]})")
    a = _lmpc(sc, sc.build_reference(), solver="rti")
    b = _lmpc(sc, shifted_ref, solver="rti")
    x_shift = X.copy()
    x_shift[:2] += s
    for k in range(3):
        ta, tb = a.step(0.2 * k, x_shift), b.step(0.2 * k, X)
        np.testing.assert_allclose(ta.command, tb.command, atol=1e-6)
        assert ta.status == tb.status


def test_the_prediction_is_reported_in_the_measured_frame() -> None:
    sc = load_scenario("case1-current-ekf")
    ctrl = _lmpc(sc, sc.build_reference())
    ctrl.integral._xi = np.array([0.04, -0.02])  # 2 s of (2, -1) cm: a shift of (2, -1) cm
    ctrl.step(0.0, X)
    np.testing.assert_allclose(ctrl.integral.shift, [0.02, -0.01])
    pred = ctrl.last_prediction
    np.testing.assert_allclose(pred.states[0, :2], X[:2], atol=1e-9)
    ref0 = sc.build_reference().evaluate(0.0).eta_d[0, :2]
    np.testing.assert_allclose(pred.reference[0, :2], ref0 - [0.02, -0.01], atol=1e-12)


def test_the_integrator_holds_outside_its_band_and_clamps_its_shift() -> None:
    ref = Reference("0.5*t", "0")
    pi = PositionIntegral(ref, integral_time=1.0, band=0.05, sampling_period=0.2)
    far = np.array([0.3, 0.0, 0.0, 0.5, 0.0, 0.0])  # 30 cm off: the approach
    for _ in range(5):
        np.testing.assert_array_equal(pi.shifted(0.0, far), far)
    assert pi.paused == 5 and pi.max_shift == 0.0
    near = np.array([0.04, 0.0, 0.0, 0.5, 0.0, 0.0])
    for _ in range(50):  # 4 cm for 10 s, over 1 s, would be 40 cm: clamped to the band
        out = pi.shifted(0.0, near)
    assert out[0] - near[0] == pytest.approx(0.05) and pi.max_shift == pytest.approx(0.05)
    np.testing.assert_array_equal(out[2:], near[2:])
    pi.reset()
    assert pi.max_shift == 0.0 and pi.shifted(0.0, near)[0] == near[0]


def test_integral_settings_are_checked(caplog: pytest.LogCaptureFixture) -> None:
    sc = load_scenario("case1-current-ekf")
    data = sc.controller.model_dump()
    with pytest.raises(ValidationError, match="integral_time = 0.4 s: .* at least 5 sampling"):
        LMPCConfig.model_validate({**data, "integral_time": 0.4})
    with pytest.raises(ValidationError, match="integral_band"):
        LMPCConfig.model_validate({**data, "integral_band": -1.0})
    # without the offset-free mode it has no effect, and says so
    plain = LMPCConfig.model_validate({**data, "offset_free": False})
    with caplog.at_level(logging.WARNING, logger="auv_lmpc"):
        ctrl = plain.build(sc.vehicle_params, sc.build_reference())
    assert ctrl.integral is None and "has no effect without offset_free" in caplog.text
    # rti-c applies it in Python around the C step; the standalone C of codegen refuses it
    check_config(sc.controller.model_copy(update={"solver": "rti-c"}))
    with pytest.raises(CodegenError, match="controller.integral_time = 2.0: the standalone"):
        check_config(sc.controller, standalone=True)
    # compare: the integral action goes with the offset-free mode, never without it
    assert controller_variant(sc, "lmpc+offset-free").controller.integral_time == 2.0
    assert controller_variant(sc, "lmpc").controller.integral_time is None


def test_the_integral_action_removes_the_mean_of_the_estimated_error() -> None:
    # case1-current-ekf as documented (40 s, seed 11, the last 20 s judged): without the
    # integrator the fixes' corrections leave 1.9 mm of mean in p_hat - p_ref; with it the
    # target (<= 1 mm) is met, at no more thrust variation.
    sc = load_scenario("case1-current-ekf")
    plain = sc.controller.model_copy(update={"integral_time": None})
    out = {}
    for label, scen in (("on", sc), ("off", sc.model_copy(update={"controller": plain}))):
        m = out[label] = run_scenario(scen).metrics
        assert m["fallback_count"] == 0 and m["contraction_violations"] == 0
        assert m["thrust_limit_violations"] == 0 and m["rate_limit_violations"] == 0
    on, off = out["on"], out["off"]
    assert on["mean_estimated_error_window"] <= 1e-3 < off["mean_estimated_error_window"]
    assert on["mean_estimated_error_window"] < 0.5 * off["mean_estimated_error_window"]
    assert 0.0 < on["integral_max_shift"] <= 0.05 and on["integral_paused_steps"] > 0
    assert "integral_max_shift" not in off
    assert on["total_input_variation"] < 1.05 * off["total_input_variation"]
    # the true error is not traded for it
    assert on["rms_error_window"] < 1.05 * off["rms_error_window"]
