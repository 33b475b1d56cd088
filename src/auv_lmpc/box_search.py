"""Interval branch and bound of a supremum over a level set of ``V`` (the boxes cover
``[0, t_end] x`` the bounding box of ``E_rho`` in the coordinates
``(t, e3, e_1, e_2, sigma_1, sigma_2, sigma_3)`` of :mod:`auv_lmpc.certified_region`),
with mean-value enclosures of SX functions; used by :mod:`auv_lmpc.rate_tube`.

Examples
--------
The supremum of ``x_1^2 + x_2`` over ``1/2 (x_1^2 + x_2^2) <= 1/2`` (the other
coordinates held near 0, ``t = x_0`` in ``[0, 1]``): on the circle the function is
``1 - x_2^2 + x_2``, maximal ``5/4`` at ``x_2 = 1/2``.

>>> import casadi as ca
>>> x = [ca.SX.sym(f"x{i}") for i in range(N_X)]
>>> enc = Enclosure.of([x[1] ** 2 + x[2]], x, [], "f")
>>> f = ca.Function("f", x, [x[1] ** 2 + x[2]])
>>> scale = np.array([1.0, 1.0] + [1e6] * 4)  # only x_2, x_3 free (the others ~0)
>>> lo0, hi0 = -np.ones((N_X, 1)), np.ones((N_X, 1))
>>> lo0[0], lo0[3:], hi0[3:] = 0.0, -1e-3, 1e-3
>>> def objective(lo, hi):
...     none = np.zeros((0, lo.shape[1]))
...     b_lo, b_hi, smear = enc.bracket(lo, hi, none, none)
...     return b_hi[0], smear
>>> b = bound_over_level(objective, lambda x: points(f, x)[0], lo0, hi0, scale=scale, rho=0.5)
>>> bool(1.2 < b.lower <= 1.25 <= b.upper < 1.3), b.status
(True, 'converged')
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.interval import enclose
from auv_lmpc.roa_certificate import EPS_ABS, EPS_REL

N_X = 7
"""Box coordinates ``(t, e3, e_1, e_2, sigma_1, sigma_2, sigma_3)``."""


@dataclass(frozen=True)
class Enclosure:
    """An SX function of ``(x_1..x_7, q_1..q_K)`` and its Jacobian in ``x`` (row-major),
    bracketed together in mean-value form."""

    fun: ca.Function
    jac: ca.Function
    n_q: int

    @classmethod
    def of(cls, outs: list[ca.SX], x: list[ca.SX], q: list[ca.SX], name: str) -> Enclosure:
        out = ca.vertcat(*outs)
        J = ca.jacobian(out, ca.vertcat(*x))
        jac = [J[i, j] for i in range(J.shape[0]) for j in range(J.shape[1])]
        return cls(ca.Function(name, x + q, outs), ca.Function(f"{name}_jac", x + q, jac), len(q))

    def bracket(
        self, lo: np.ndarray, hi: np.ndarray, q_lo: np.ndarray, q_hi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(lo, hi)`` of every output over each box (natural extension intersected with
        the mean-value form, widened for rounding) and the smear ``|df/dx_j| h_j`` per
        coordinate (summed over outputs), to choose where to split."""
        n_out = self.fun.n_out()
        shape = (self.n_q, lo.shape[1])
        q_lo, q_hi = (np.asarray(v, dtype=float).reshape(shape) for v in (q_lo, q_hi))
        nat_lo, nat_hi = enclose(self.fun, np.vstack([lo, q_lo]), np.vstack([hi, q_hi]))
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        c_lo, c_hi = enclose(self.fun, np.vstack([mid, q_lo]), np.vstack([mid, q_hi]))
        d_lo, d_hi = enclose(self.jac, np.vstack([lo, q_lo]), np.vstack([hi, q_hi]))
        slope = np.maximum(np.abs(d_lo), np.abs(d_hi)).reshape(n_out, N_X, -1)
        with np.errstate(invalid="ignore"):
            spread = slope * half[None]
        spread = np.where(np.isfinite(spread), spread, np.inf)
        total = spread.sum(axis=1)
        b_lo = np.maximum(nat_lo, c_lo - total)
        b_hi = np.minimum(nat_hi, c_hi + total)
        pad = EPS_REL * np.maximum(np.abs(b_lo), np.abs(b_hi)) + EPS_ABS
        return b_lo - pad, b_hi + pad, spread.sum(axis=0)


@dataclass(frozen=True)
class BoxBound:
    """What :func:`bound_over_level` proved.

    Attributes
    ----------
    upper : proven upper bound of the objective over the set
    lower : largest objective found at points of the set (a lower estimate of the sup)
    worst : the point of ``lower`` (the box coordinates)
    boxes : boxes evaluated
    seconds : time taken
    status : ``"target"`` (upper bound at most the target), ``"refuted"`` (a point above
        it), ``"converged"`` (gap within ``tol``) or ``"budget"``
    """

    upper: float
    lower: float
    worst: list[float]
    boxes: int
    seconds: float
    status: str

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "upper_proven": self.upper,
            "lower_found": self.lower,
            "worst_point": self.worst,
            "boxes": self.boxes,
            "seconds": self.seconds,
            "status": self.status,
        }


Objective = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""``(lo, hi) -> (upper bound per box, smear per coordinate and box)``."""


def meets_level(lo: np.ndarray, hi: np.ndarray, scale: np.ndarray, rho: float) -> np.ndarray:
    """Whether each box (rows 1..6 = ``e3, w``) meets ``{V <= rho}``,
    ``V = 1/2 sum scale_j x_j^2``."""
    gap = np.maximum(0.0, np.maximum(lo[1:N_X], -hi[1:N_X]))
    return 0.5 * (scale[:, None] * gap**2).sum(axis=0) <= rho


def bound_over_level(
    objective: Objective,
    point: Callable[[np.ndarray], np.ndarray],
    lo0: np.ndarray,
    hi0: np.ndarray,
    *,
    scale: np.ndarray,
    rho: float,
    target: float = -np.inf,
    tol: float = 0.02,
    max_boxes: int = 50_000,
    max_seconds: float = 60.0,
    batch: int = 512,
) -> BoxBound:
    """Interval branch and bound of ``sup objective`` over the boxes ``[lo0, hi0]``
    (columns over :data:`N_X` coordinates) intersected with ``{V <= rho}``.

    The boxes with the largest bounds are bisected (a batch at a time) along the
    coordinate with the largest smear; boxes that miss the level set are dropped. Stops
    when the bound is at most ``target`` (proven), a point of the set exceeds ``target``
    (refuted), the gap to the best point is within ``tol`` (relative), or at the budget.
    """
    tic = time.perf_counter()
    heap: list[tuple[float, int]] = []
    store: list[tuple[np.ndarray, np.ndarray, int]] = []
    best, worst, boxes = -np.inf, [float("nan")] * N_X, 0

    def add(lo: np.ndarray, hi: np.ndarray) -> None:
        nonlocal best, worst, boxes
        keep = meets_level(lo, hi, scale, rho)
        lo, hi = lo[:, keep], hi[:, keep]
        if lo.shape[1] == 0:
            return
        boxes += lo.shape[1]
        ub, smear = objective(lo, hi)
        mid = 0.5 * (lo + hi)
        inside = meets_level(mid, mid, scale, rho)
        if np.any(inside):
            val = point(mid[:, inside])
            j = int(np.argmax(val))
            if val[j] > best:
                best, worst = float(val[j]), mid[:, inside][:, j].tolist()
        split = np.argmax(np.where(np.isfinite(smear), smear, np.inf), axis=0)
        for j in range(lo.shape[1]):
            bound = float(ub[j]) if np.isfinite(ub[j]) else np.inf
            heapq.heappush(heap, (-bound, len(store)))
            store.append((lo[:, j], hi[:, j], int(split[j])))

    add(lo0, hi0)
    status = "budget"
    while heap:
        upper = -heap[0][0]
        if upper <= target:
            status = "target"
            break
        if best > target > -np.inf:
            status = "refuted"
            break
        if upper <= best + tol * abs(best):
            status = "converged"
            break
        if boxes >= max_boxes or time.perf_counter() - tic > max_seconds:
            break
        take = [store[heapq.heappop(heap)[1]] for _ in range(min(batch, len(heap)))]
        lo = np.stack([b[0] for b in take], axis=1)
        hi = np.stack([b[1] for b in take], axis=1)
        dim = np.array([b[2] for b in take])
        cols = np.arange(lo.shape[1])
        cut = 0.5 * (lo[dim, cols] + hi[dim, cols])
        hi_a, lo_b = hi.copy(), lo.copy()
        hi_a[dim, cols] = cut
        lo_b[dim, cols] = cut
        add(np.concatenate([lo, lo_b], axis=1), np.concatenate([hi_a, hi], axis=1))
    upper = -heap[0][0] if heap else -np.inf
    seconds = time.perf_counter() - tic
    return BoxBound(float(upper), float(best), worst, boxes, seconds, status)


def points(fun: ca.Function, x: np.ndarray) -> np.ndarray:
    """``fun`` (scalar inputs) at the columns of ``x``: ``(n_out_entries, n)``."""
    outs = fun.map(x.shape[1])(*[x[i][None, :] for i in range(x.shape[0])])
    outs = outs if isinstance(outs, tuple | list) else [outs]
    return np.vstack([np.asarray(o.full()).reshape(-1, x.shape[1]) for o in outs])


__all__ = ["N_X", "BoxBound", "Enclosure", "Objective", "bound_over_level", "points"]
