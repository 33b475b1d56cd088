"""The vectorised active-set enumeration of the allocation gives the same bits as the
scalar loop it replaced (whose order the generated C follows), on random boxes and demands."""

from __future__ import annotations

import math
from itertools import product

import numpy as np
import pytest

from auv_lmpc._backend import dot
from auv_lmpc.allocation import BOX_TOL, KKT_TOL, ThrustAllocator
from auv_lmpc.vehicle import load_vehicle


def _scalar_enumerate(
    B: list[list[float]], lam: float, tau: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray | None:
    """The scalar loop the vectorised enumeration replaced (the generated C's order)."""
    t = tau.tolist()
    low, high = lo.tolist(), hi.tolist()
    n, m = len(low), len(t)
    gtol = KKT_TOL * (1.0 + math.sqrt(dot(tau, tau)))
    best: list[float] | None = None
    best_cost = math.inf
    for pattern in product((0, 1, 2), repeat=n):
        T = [low[i] if c == 1 else high[i] if c == 2 else 0.0 for i, c in enumerate(pattern)]
        free = [i for i in range(n) if pattern[i] == 0]
        if free:
            r = list(t)
            for i in range(n):
                if pattern[i] != 0:
                    for j in range(m):
                        r[j] = r[j] - B[j][i] * T[i]
            x = _cholesky_solve(
                [[_col_dot(B, a, b, m) + (lam if a == b else 0.0) for b in free] for a in free],
                [_col_rhs(B, a, r, m) for a in free],
            )
            if x is None:
                continue
            for a, v in zip(free, x, strict=True):
                T[a] = v
            if any(T[a] < low[a] - BOX_TOL or T[a] > high[a] + BOX_TOL for a in free):
                continue
        res = [-t[j] for j in range(m)]
        for j in range(m):
            acc = 0.0
            for i in range(n):
                acc = acc + B[j][i] * T[i]
            res[j] = acc - t[j]
        ok = True
        for i in range(n):
            if pattern[i] == 0:
                continue
            g = 0.0
            for j in range(m):
                g = g + B[j][i] * res[j]
            g = g + lam * T[i]
            if (pattern[i] == 1 and g < -gtol) or (pattern[i] == 2 and g > gtol):
                ok = False
                break
        if not ok:
            continue
        cost = 0.0
        for j in range(m):
            cost = cost + res[j] * res[j]
        for i in range(n):
            cost = cost + lam * T[i] * T[i]
        if cost < best_cost:
            best, best_cost = T, cost
    return None if best is None else np.array(best)


def _col_dot(B: list[list[float]], a: int, b: int, m: int) -> float:
    """``(B^T B)_{ab}``, summed over the rows in order."""
    acc = 0.0
    for j in range(m):
        acc = acc + B[j][a] * B[j][b]
    return acc


def _col_rhs(B: list[list[float]], a: int, r: list[float], m: int) -> float:
    """``(B^T r)_a``, summed over the rows in order."""
    acc = 0.0
    for j in range(m):
        acc = acc + B[j][a] * r[j]
    return acc


def _cholesky_solve(G: list[list[float]], h: list[float]) -> list[float] | None:
    """``G x = h`` for a small symmetric positive definite ``G`` (``None`` if it is not),
    by Cholesky with sums in a fixed order."""
    k = len(h)
    L = [[0.0] * k for _ in range(k)]
    for i in range(k):
        for j in range(i + 1):
            s = G[i][j]
            for q in range(j):
                s = s - L[i][q] * L[j][q]
            if i == j:
                if not s > 0.0:
                    return None
                L[i][i] = math.sqrt(s)
            else:
                L[i][j] = s / L[j][j]
    y = [0.0] * k
    for i in range(k):
        s = h[i]
        for q in range(i):
            s = s - L[i][q] * y[q]
        y[i] = s / L[i][i]
    x = [0.0] * k
    for i in range(k - 1, -1, -1):
        s = y[i]
        for q in range(i + 1, k):
            s = s - L[q][i] * x[q]
        x[i] = s / L[i][i]
    return x


def _cases(n: int, count: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        prev = rng.uniform(-500.0, 500.0, n)
        step = rng.uniform(5.0, 300.0, n)
        lo, hi = np.maximum(-500.0, prev - step), np.minimum(500.0, prev + step)
        if rng.uniform() < 0.1:
            lo = hi = np.clip(prev, -500.0, 500.0)  # a degenerate box: every thrust fixed
        yield rng.normal(size=3) * [800.0, 800.0, 300.0] * rng.uniform(0.1, 3.0), lo, hi


@pytest.mark.parametrize("vehicle", ["falcon", "bluerov2", "five-thrusters"])
def test_vectorised_enumeration_equals_the_scalar_loop_bitwise(vehicle: str) -> None:
    if vehicle == "five-thrusters":
        B = np.random.default_rng(3).normal(size=(3, 5))
    else:
        B = load_vehicle(vehicle).B
    alloc = ThrustAllocator(B)
    n = B.shape[1]
    found = 0
    for tau, lo, hi in _cases(n, 50 if n == 5 else 120, seed=n):
        fast = alloc._enumerate(tau, lo, hi)
        slow = _scalar_enumerate(alloc._rows, alloc.tikhonov, tau, lo, hi)
        assert (fast is None) == (slow is None)
        if slow is not None:
            found += 1
            assert fast is not None
            assert fast.tobytes() == slow.tobytes()  # the same bits, signs of zero included
    assert found >= 40
