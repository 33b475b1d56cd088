"""Safe expression parsing: whitelist only, exact values."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from auv_lmpc.expressions import ExpressionError, parse_expression


def _eval(text: str, t: float) -> float:
    s = ca.SX.sym("t")
    return float(ca.Function("f", [s], [parse_expression(text, s)])(t))


@pytest.mark.parametrize(
    ("text", "t", "expected"),
    [
        ("0.5*t", 3.0, 1.5),
        ("sin(0.5*t)", 1.0, np.sin(0.5)),
        ("-t**2 + 2*t - 1", 3.0, -4.0),
        ("exp(log(t))", 2.5, 2.5),
        ("2*pi*cos(t/e)", 1.0, 2 * np.pi * np.cos(1 / np.e)),
        ("+sqrt(t)", 4.0, 2.0),
    ],
)
def test_values(text, t, expected):
    assert _eval(text, t) == pytest.approx(expected, rel=1e-14)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("__import__('os').system('true')", "not allowed"),
        ("t.real", "not allowed"),
        ("x + 1", "unknown name 'x'"),
        ("sin(t, t)", "exactly one argument"),
        ("open(t)", "not allowed"),
        ("t +", "cannot parse"),
        ("", "empty"),
        ("[t]", "not allowed"),
        ("t if t else 1", "not allowed"),
        ("1e999*t", "non-finite"),
        ("'a'", "not allowed"),
    ],
)
def test_rejected(text, match):
    with pytest.raises(ExpressionError, match=match):
        parse_expression(text, ca.SX.sym("t"))
