"""Input limits: the admissible box is never empty (the feasibility argument)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from auv_lmpc.limits import InputLimits

vec = st.tuples(*[st.floats(-1e3, 1e3, allow_nan=False)] * 4).map(np.array)


@given(prev=vec, mag=st.floats(1.0, 600.0), step=st.floats(0.1, 300.0))
def test_box_is_nonempty_and_contains_projection(prev, mag, step):
    lim = InputLimits(np.full(4, mag), np.full(4, step))
    prev_in = np.clip(prev, -mag, mag)
    lo, hi = lim.box(prev_in)
    assert np.all(lo <= hi)
    T = lim.project(prev * 3.0, prev_in)
    assert lim.admissible(T, prev_in, tol=1e-12)
    # Holding the previous input is always admissible.
    assert lim.admissible(prev_in, prev_in, tol=0.0)


def test_rejects_bad_limits():
    import pytest

    with pytest.raises(ValueError, match="magnitude"):
        InputLimits(np.array([0.0]), np.array([1.0]))
    with pytest.raises(ValueError, match="step"):
        InputLimits(np.array([1.0]), np.array([np.nan]))


def test_non_finite_values_are_replaced_and_flagged():
    lim = InputLimits(np.full(2, 1.0), np.full(2, 0.5))
    prev = np.array([0.8, -0.2])
    u, changed = lim.clip(np.array([np.nan, np.inf]), prev)
    assert changed
    assert lim.admissible(u, prev, tol=0.0)
    np.testing.assert_allclose(u, [0.8, -0.2])
    u, changed = lim.clip(np.array([0.9, -0.1]), prev)
    assert not changed
