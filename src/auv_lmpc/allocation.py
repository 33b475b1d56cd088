"""The best admissible thrust for a demanded generalised force.

Given a force ``tau`` (N, N, N m) and the admissible thrust box ``lo <= T <= hi`` (the
magnitude box of seed eq. 9d intersected with the rate box of eq. 9e around the previous
thrust), :class:`ThrustAllocator` returns

    T* = argmin_{lo <= T <= hi} ||B T - tau||^2,  ties broken by the smallest ||T||,

the thrust that comes closest to producing ``tau``, and whether it produces it exactly
(``B T* = tau``). It is the LMPC's auxiliary thrust ``T_h`` (its fallback and the
candidate of the contraction constraint, ``docs/theory.md`` §5.1). Three cases, in the
order they are tried:

1. ``B^+ tau`` is admissible: it is the answer (the minimum-norm allocation; exactly the
   thrust the seed's unconstrained law would use);
2. with one redundant thruster (``n_T = 3 + 1``, the Falcon), every thrust with
   ``B T = tau`` is ``B^+ tau + a n`` (``n`` the unit null vector of ``B``, orthogonal
   to ``B^+ tau``); the admissible ``a`` form an interval, and the norm-minimising one is
   ``a* = clip(0, a_lo, a_hi)`` — closed form, exact;
3. otherwise ``tau`` is not attainable: the bounded least-squares problem with a ``1e-12``
   relative Tikhonov term as the norm tie-break, solved exactly — for up to
   :data:`ENUMERATED_THRUSTERS` thrusters by trying every active set (each thruster at its
   lower bound, its upper bound or free; the KKT point of smallest cost), written with
   scalar sums in a fixed order so that the generated C (``auv-lmpc codegen``) computes the
   same bits; beyond that by the bounded-variable least-squares method of Stark & Parker
   1995 (``scipy.optimize.lsq_linear(method="bvls")``). With one redundant thruster the
   tie-break is then made exact by case 2 applied to the attained force.

Unlike ``clip(B^+ tau)``, the answer uses the null space of ``B``: on the Falcon it
attains ``tau`` on a much larger set of demands (``docs/theory.md`` §7.4).

Examples
--------
>>> import numpy as np
>>> from auv_lmpc.vehicle import load_vehicle
>>> p = load_vehicle("falcon")
>>> alloc = ThrustAllocator(p.B)
>>> lo, hi = np.full(4, -500.0), np.full(4, 500.0)
>>> small = alloc.allocate(np.array([100.0, 0.0, 0.0]), lo, hi)
>>> small.attained, bool(np.allclose(small.thrust, p.B_pinv @ [100.0, 0.0, 0.0]))
(True, True)
>>> tau = np.array([0.0, 0.0, 600.0])      # B^+ tau needs 510 N ...
>>> round(float(np.max(np.abs(p.B_pinv @ tau))), 1)
510.4
>>> out = alloc.allocate(tau, lo, hi)       # ... but tau is attainable within 500 N
>>> out.attained, bool(np.max(np.abs(out.thrust)) <= 500.0), out.residual < 1e-6
(True, True, True)
>>> far = alloc.allocate(np.array([0.0, 0.0, 800.0]), lo, hi)  # not attainable
>>> far.attained, round(far.residual, 1)
(False, 182.3)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import product
from typing import Any

import numpy as np
from scipy.optimize import lsq_linear

from auv_lmpc._backend import dot, matvec
from auv_lmpc.feasibility import zonotope_normals

ATTAIN_TOL = 1e-6
"""``B T = tau`` counts as attained when ``|B T - tau| <= ATTAIN_TOL (1 + |tau|)`` (N)."""
BOX_TOL = 1e-9
"""Absolute tolerance (N) with which ``B^+ tau`` is accepted as admissible."""
_TIKHONOV = 1e-12
"""Relative weight of the ``||T||^2`` tie-break in the unattainable case."""
ENUMERATED_THRUSTERS = 5
"""Up to this many thrusters the unattainable case tries every active set (``3^n``)."""
KKT_TOL = 1e-8
"""Tolerance of the enumeration's optimality test on the gradient, relative to ``1 + |tau|``."""


@dataclass(frozen=True)
class Allocation:
    """The best admissible thrust for one demanded force.

    Attributes
    ----------
    thrust : ``T*`` (N), inside the box
    attained : whether ``B T* = tau`` (within :data:`ATTAIN_TOL`)
    residual : ``|B T* - tau|`` (N)
    pinv_admissible : whether ``B^+ tau`` itself was admissible (case 1)
    """

    thrust: np.ndarray
    attained: bool
    residual: float
    pinv_admissible: bool


class ThrustAllocator:
    """``argmin ||B T - tau||`` over a box, norm tie-break (see the module docstring).

    Parameters
    ----------
    B
        Thruster matrix ``(3, n_T)`` of full row rank.
    """

    def __init__(self, B: np.ndarray) -> None:
        B = np.asarray(B, dtype=float)
        U, S, Vt = np.linalg.svd(B)
        rank = int(np.sum(1e-10 * S[0] < S))
        if rank != B.shape[0]:
            raise ValueError(f"the thruster matrix must have full row rank, got rank {rank}")
        self.B = B
        self.B_pinv = B.T @ np.linalg.inv(B @ B.T)
        self.null = Vt[rank:].T  # (n_T, n_T - 3), orthonormal columns
        self._facet_cache: tuple[np.ndarray, np.ndarray] | None = None
        self._patterns: _PatternTable | None = None
        self._aug = np.vstack([B, np.sqrt(_TIKHONOV) * S[0] * np.eye(B.shape[1])])
        self.tikhonov = _TIKHONOV * float(S[0]) ** 2
        """Weight of ``||T||^2`` in the unattainable case."""
        self._rows = B.tolist()

    def attainability_margin(self, tau: np.ndarray, thrust_max: float) -> float:
        """Signed distance (N) of ``tau`` outside the set ``{B T : |T|_inf <= thrust_max}``
        of attainable forces, measured along the facet normals; ``<= 0`` exactly where
        some admissible thrust produces ``tau``.

        That set is a zonotope; each of its facets is spanned by two columns of ``B``, so
        its normals are the cross products ``n_ij = B_i x B_j``
        (:func:`auv_lmpc.feasibility.zonotope_normals`) and it is
        ``{tau : |n_ij^T tau| <= thrust_max sum_k |n_ij^T B_k|}`` (unit ``n_ij``).

        Examples
        --------
        >>> from auv_lmpc.vehicle import load_vehicle
        >>> alloc = ThrustAllocator(load_vehicle("falcon").B)
        >>> alloc.attainability_margin(np.array([0.0, 0.0, 600.0]), 500.0) < 0.0
        True
        >>> alloc.attainability_margin(np.array([0.0, 0.0, 800.0]), 500.0) > 0.0
        True
        """
        normals, support = self._facets()
        return float(np.max(np.abs(normals @ np.asarray(tau, dtype=float)) - thrust_max * support))

    def _facets(self) -> tuple[np.ndarray, np.ndarray]:
        if self._facet_cache is None:
            normals = zonotope_normals(self.B)
            self._facet_cache = (normals, np.abs(normals @ self.B).sum(axis=1))
        return self._facet_cache

    def allocate(self, tau: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Allocation:
        """The best admissible thrust for ``tau`` in the box ``[lo, hi]`` (``lo <= hi``)."""
        tau = np.asarray(tau, dtype=float)
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        if not all(math.isfinite(v) for v in tau.tolist()):
            T = np.clip(np.zeros_like(lo), lo, hi)
            return Allocation(T, False, float("inf"), False)
        T0 = matvec(self.B_pinv, tau)  # fixed order: the generated C gives the same bits
        # Case 1 on Python floats (a handful of thrusters: faster than NumPy calls; the
        # same comparisons and the same clip, min(max(T0, lo), hi), as np.clip).
        box = list(zip(T0.tolist(), lo.tolist(), hi.tolist(), strict=True))
        if all(l_i - BOX_TOL <= v <= h_i + BOX_TOL for v, l_i, h_i in box):
            return self._result(np.array([min(max(v, l_i), h_i) for v, l_i, h_i in box]), tau, True)
        T = self._on_null_line(T0, lo, hi)
        if T is None:
            if lo.size <= ENUMERATED_THRUSTERS:
                found = self._enumerate(tau, lo, hi)
                T = np.clip(T0, lo, hi) if found is None else found
            else:
                rhs = np.concatenate([tau, np.zeros(lo.size)])
                T = lsq_linear(self._aug, rhs, bounds=(lo, hi), method="bvls", tol=1e-12).x
            exact = self._on_null_line(matvec(self.B_pinv, matvec(self.B, T)), lo, hi)
            T = T if exact is None else exact
        return self._result(np.clip(T, lo, hi), tau, False)

    def _enumerate(self, tau: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
        """``argmin |B T - tau|^2 + lam |T|^2`` over the box by trying every active set.

        For each pattern (thruster ``i`` free, at ``lo_i`` or at ``hi_i``; the first
        thruster varies slowest) the free thrusts solve the reduced normal equations by
        Cholesky; a pattern is a candidate if its free thrusts lie in the box (``BOX_TOL``)
        and the gradient has the sign of a minimum on the bound ones (``KKT_TOL``); the
        candidate of smallest cost wins (the first on a tie). Every sum runs over the
        indices in increasing order, so the generated C gives the same bits. ``None`` if
        no pattern passes.

        All ``3^n`` patterns are evaluated at once, one NumPy operation per scalar
        operation of that description (elementwise IEEE arithmetic: the same bits as the
        scalar loop); the Cholesky factor of each free set depends only on ``B`` and is
        computed once per allocator.
        """
        if self._patterns is None:
            self._patterns = _PatternTable(self._rows, self.tikhonov)
        return self._patterns.best(tau, lo, hi)

    def _on_null_line(self, T0: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
        """``T0 + a* n`` with the admissible ``a`` of smallest magnitude, or ``None`` if no
        ``a`` is admissible or ``B`` has not exactly one redundant direction."""
        if self.null.shape[1] != 1:
            return None
        n = self.null[:, 0]
        a_lo, a_hi = -np.inf, np.inf
        for Ti, li, hi_i, ni in zip(T0, lo, hi, n, strict=True):
            if abs(ni) < 1e-12:
                if Ti < li - BOX_TOL or Ti > hi_i + BOX_TOL:
                    return None
                continue
            a1, a2 = (li - Ti) / ni, (hi_i - Ti) / ni
            a_lo, a_hi = max(a_lo, min(a1, a2)), min(a_hi, max(a1, a2))
        if a_lo > a_hi + BOX_TOL:
            return None
        a = min(max(0.0, a_lo), a_hi)
        return T0 + a * n

    def _result(self, T: np.ndarray, tau: np.ndarray, pinv_ok: bool) -> Allocation:
        r = matvec(self.B, T) - tau
        residual = math.sqrt(dot(r, r))
        attained = residual <= ATTAIN_TOL * (1.0 + math.sqrt(dot(tau, tau)))
        return Allocation(T, attained, residual, pinv_ok)


def _col_dot(B: list[list[float]], a: int, b: int, m: int) -> float:
    """``(B^T B)_{ab}``, summed over the rows in order."""
    acc = 0.0
    for j in range(m):
        acc = acc + B[j][a] * B[j][b]
    return acc


def _cholesky_factor(G: list[list[float]]) -> list[list[float]] | None:
    """The lower Cholesky factor of a small symmetric ``G`` (``None`` if it is not positive
    definite), with sums in a fixed order."""
    k = len(G)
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
    return L


class _PatternTable:
    """The active-set patterns of :meth:`ThrustAllocator._enumerate`, grouped by their
    number of free thrusters, with each free set's Cholesky factor (computed once)."""

    def __init__(self, B: list[list[float]], lam: float) -> None:
        self.B, self.lam = B, lam
        self.m, self.n = m, n = len(B), len(B[0])
        P = np.array(list(product((0, 1, 2), repeat=n)), dtype=np.int8)
        self.size = P.shape[0]
        self.at_lo = [P[:, i] == 1 for i in range(n)]
        self.at_hi = [P[:, i] == 2 for i in range(n)]
        self.bound = [P[:, i] != 0 for i in range(n)]
        # per number k of free thrusters: the patterns' rows, their free thrusters (in
        # increasing order), whether the free set's Gram matrix is positive definite,
        # its factor entries L[i][q] and the rows B[j][free_a], one array over the patterns
        self.groups: list[tuple[np.ndarray, list[np.ndarray], np.ndarray, Any, Any]] = []
        factors: dict[tuple[int, ...], list[list[float]] | None] = {}
        for k in range(1, n + 1):
            rows = np.flatnonzero((P == 0).sum(axis=1) == k)
            free = [tuple(np.flatnonzero(P[r] == 0).tolist()) for r in rows]
            for f in free:
                if f not in factors:
                    factors[f] = _cholesky_factor(
                        [[_col_dot(B, a, b, m) + (lam if a == b else 0.0) for b in f] for a in f]
                    )
            ok = np.array([factors[f] is not None for f in free])
            L = np.array([factors[f] or [[1.0] * k] * k for f in free])  # (R, k, k)
            F = np.array(free, dtype=int).reshape(len(free), k)
            L_entries = {(i, q): L[:, i, q].copy() for i in range(k) for q in range(k)}
            B_free = [[np.array([B[j][i] for i in F[:, a]]) for j in range(m)] for a in range(k)]
            self.groups.append((rows, [F[:, a].copy() for a in range(k)], ok, L_entries, B_free))

    def best(self, tau: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
        """The winning pattern's thrust (see :meth:`ThrustAllocator._enumerate`)."""
        B, lam, m, n, size = self.B, self.lam, self.m, self.n, self.size
        t = tau.tolist()
        gtol = KKT_TOL * (1.0 + math.sqrt(dot(tau, tau)))
        low, high = lo.tolist(), hi.tolist()
        T = [
            np.where(self.at_lo[i], low[i], np.where(self.at_hi[i], high[i], 0.0)) for i in range(n)
        ]
        r = [np.full(size, t[j]) for j in range(m)]
        for i in range(n):
            for j in range(m):
                r[j] = np.where(self.bound[i], r[j] - B[j][i] * T[i], r[j])
        valid = np.ones(size, dtype=bool)
        lo_tol, hi_tol = lo - BOX_TOL, hi + BOX_TOL
        for rows, F, ok, L, B_free in self.groups:
            k = len(F)
            rr = [r[j][rows] for j in range(m)]
            h = []
            for a in range(k):
                acc = np.zeros(rows.size)
                for j in range(m):
                    acc = acc + B_free[a][j] * rr[j]
                h.append(acc)
            y: list[np.ndarray] = []
            for i in range(k):
                s = h[i]
                for q in range(i):
                    s = s - L[i, q] * y[q]
                y.append(s / L[i, i])
            x: list[np.ndarray] = [y[0]] * k
            for i in range(k - 1, -1, -1):
                s = y[i]
                for q in range(i + 1, k):
                    s = s - L[q, i] * x[q]
                x[i] = s / L[i, i]
            inside = ok.copy()
            for a in range(k):
                inside &= (x[a] >= lo_tol[F[a]]) & (x[a] <= hi_tol[F[a]])
                for i in range(n):
                    hit = F[a] == i
                    if hit.any():
                        T[i][rows[hit]] = x[a][hit]
            valid[rows] = inside
        res = []
        for j in range(m):
            acc = np.zeros(size)
            for i in range(n):
                acc = acc + B[j][i] * T[i]
            res.append(acc - t[j])
        for i in range(n):
            g = np.zeros(size)
            for j in range(m):
                g = g + B[j][i] * res[j]
            g = g + lam * T[i]
            valid &= ~((self.at_lo[i] & (g < -gtol)) | (self.at_hi[i] & (g > gtol)))
        cost = np.zeros(size)
        for j in range(m):
            cost = cost + res[j] * res[j]
        for i in range(n):
            cost = cost + lam * T[i] * T[i]
        cost = np.where(valid & (cost < math.inf), cost, math.inf)
        best = int(np.argmin(cost))  # the first of the smallest, as the scalar loop's "<"
        if not cost[best] < math.inf:
            return None
        return np.array([T[i][best] for i in range(n)])


__all__ = ["ATTAIN_TOL", "ENUMERATED_THRUSTERS", "Allocation", "ThrustAllocator"]
