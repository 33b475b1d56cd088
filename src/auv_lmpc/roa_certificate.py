"""A certified level of the backstepping ``V`` on which ``tau_h`` is attainable.

The question (``docs/theory.md`` §7.4): the largest ``rho`` with ``tau_h(t, z)`` in the
attainable zonotope ``Z = B [-T_max, T_max]^n`` for **every** ``z = (e, sigma)`` of the
ellipsoid ``E_rho = {1/2 e^T K_p e + 1/2 sigma^T M sigma <= rho}`` and **every** time
``t`` of ``[0, t_end]``. ``Z`` is ``{tau : |n_j^T tau| <= h_j}`` over its facet normals
(:meth:`~auv_lmpc.allocation.ThrustAllocator.attainability_margin`), so the question is
whether every functional ``f_j = n_j^T tau_h`` stays within ``[-h_j, h_j]`` on ``E_rho``.

**Structure used.** Write ``w = (e_1, e_2, sigma_1, sigma_2, sigma_3)``. For a fixed heading
error ``e_3`` and time ``t`` the rotation ``R(psi_d(t) + e_3)`` is fixed, ``nu`` is affine in
``w`` and ``tau_h`` is a quadratic in ``w`` plus the damping terms ``a_k(w) |l_k(w)|``
(``l_k`` = ``u``, ``v``, ``r``, affine in ``w``; ``a_k`` affine). For any sign ``s_k``,
``a |l| = s a l + 2 a max(0, -s l)``, so

    f_j(w) = q_js(w) + sum_k 2 a_jk(w) max(0, -s_k l_k(w)),

``q_js`` an exact quadratic (``|l_k|`` replaced by ``s_k l_k``). ``s_k`` is chosen per cell as
the sign of ``l_k`` at ``w = 0``; the correction vanishes where the slice stays on that side.

**Bounds on a cell** ``[t_0, t_1] x [e_0, e_1]``. The coefficients of ``q_js``, ``a_jk``,
``l_k`` are CasADi expressions of ``(t, e_3)``, bracketed over the cell by interval
arithmetic (:func:`auv_lmpc.interval.enclose`; the reference enters through its curve,
never sampled in time). In the scaled coordinates ``y = diag(sqrt(k)) w`` the slice is the
ball ``|y| <= r``, ``r^2 = 2 rho - K_p3 min e_3^2``. With ``A = A_m + dA``, ``b = b_m + db``:

    max f <= TRS(A_m, b_m, r) + |dA|_G r^2 + |db| r + c_hi + sum_k 2 (|a_k|_max)(max -s_k l_k)^+

``TRS`` the trust-region value ``max_{|y| <= r} y^T A_m y + b_m^T y``, bounded by its
Lagrange dual ``lambda r^2 + b^T (lambda I - A)^{-1} b / 4`` at a ``lambda`` found by
bisection on the secular equation (every ``lambda > max(lambda_max(A), 0)`` gives an upper
bound; the S-lemma makes the best one exact), ``|dA|_G`` the largest Gershgorin row sum
of ``|dA|`` (``>=`` its spectral norm). The largest ``r`` with the bound ``<= h_j`` for every
functional and both signs gives the cell's certified level
``rho_cell = 1/2 r^2 + 1/2 K_p3 min e_3^2``.

**Branch and bound.** ``rho_cert = min rho_cell`` over a partition of ``[0, t_end] x
[-pi, pi]``; the cells below the target are bisected (in ``t`` or ``e_3``, whichever is
wider relative to the initial grid). At the worst cell a real point is tried: the
maximiser of the midpoint quadratic, scaled along its ray until the law itself
(:meth:`~auv_lmpc.level_sets.BacksteppingLevelSets.thrust_excess`, an independent code
path) says ``tau_h`` is unattainable; its ``V`` bounds the true level from above. The search
stops when ``rho_cert >= (1 - tol) rho_upper`` or at the box or time budget. If the budget
runs out during a level, the partition reached is still bounded once more: a bisection on
the level between the last certified one and the one being tried (the last
:data:`FINAL_FRACTION` of the time budget is kept for it) certifies the largest level at
which every cell of it is proven, instead of the schedule's last completed step.

**Rounding.** Interval arithmetic and the eigen-decomposition round to nearest; every
coefficient bracket is widened by :data:`EPS_REL` (relative) + :data:`EPS_ABS`, and a cell
counts as proven only with the bound below ``h_j (1 - EPS_REL) - EPS_ABS``. This covers
the rounding of these computations by a wide margin, but it is not directed rounding.

Examples
--------
A synthetic family with a known answer: ``f = 1 + 2 y_1`` (unit scale, no heading term)
against ``|f| <= 3`` holds exactly for ``|y| <= 1``, i.e. ``rho = 1/2``:

>>> import casadi as ca
>>> t, e3, w = ca.SX.sym("t"), ca.SX.sym("e3"), ca.SX.sym("w", 5)
>>> fam = family_from_expressions(
...     [1 + 2 * w[0]], t=t, e3=e3, w=w, bounds=np.array([3.0]),
...     scale=np.ones(5), k3=1.0, t_end=1.0, cap=4.0,
...     margin=lambda t, e3, w: abs(1 + 2 * w[0]) - 3.0)
>>> lv = certify_level(fam, tol=1e-3)
>>> round(lv.rho_cert, 3), round(lv.rho_upper, 3), lv.status
(0.5, 0.5, 'converged')
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import product
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.interval import enclose

EPS_REL = 1e-9
"""Relative widening of every bracket and of the proof test (rounding; see the docstring)."""
EPS_ABS = 1e-9
"""Absolute widening (N, or the functional's unit)."""
N_SCALED = 5
MULTIPLIER_SCALES: tuple[tuple[float, bool], ...] = ((1.0, False), (0.5, False), (1.0, True))
"""The S-procedure multipliers tried per sign pattern (:meth:`_CellData.upper`): a scale of
``nu*`` and whether only the constraints of the pattern's minority side are used."""
"""Coordinates ``w = (e_1, e_2, sigma_1, sigma_2, sigma_3)`` of the slice at fixed ``e_3``."""
_UPPER = [(i, j) for i in range(N_SCALED) for j in range(i, N_SCALED)]
_BLOCK = len(_UPPER) + N_SCALED + 1  # A (upper triangle), b, c
_AFFINE = N_SCALED + 1  # value at w = 0, gradient


class CertificateError(ValueError):
    """The certificate cannot be computed (unsupported reference or model) or contradicts a
    verified point."""


@dataclass(frozen=True)
class QuadraticFamily:
    """Functionals ``f_j(t, e_3, w)`` to keep within ``[-h_j, h_j]`` on ``E_rho``, as
    coefficient expressions of ``(t, e_3)`` (module docstring).

    Attributes
    ----------
    coefficients : CasADi function ``(t, e_3) ->`` the stacked coefficients: for each
        functional and each sign pattern the quadratic ``(A upper, b, c)``, then for each
        functional and ``|l_k|`` the affine ``a_jk``, then each affine ``l_k``
    n_functionals, n_abs : ``J`` and ``K``
    bounds : ``h_j``
    scale : ``k`` with ``V = 1/2 k_3 e_3^2 + 1/2 sum_i k_i w_i^2`` (``K_p1, K_p2, M_11..33``)
    k3 : ``K_p3``
    t_end : times ``[0, t_end]`` are covered (s)
    cap : levels are capped here (``1/2 K_p3 pi^2``: no heading wrap inside)
    margin : the true ``max_j |f_j| - h_j`` at ``(t, e_3, w)``, for counterexamples
        (``None``: none are searched)
    """

    coefficients: ca.Function
    n_functionals: int
    n_abs: int
    bounds: np.ndarray
    scale: np.ndarray
    k3: float
    t_end: float
    cap: float
    margin: Callable[[float, float, np.ndarray], float] | None = None
    slopes: ca.Function | None = None
    """``d coefficients / d(t, e_3)`` (all outputs for ``t``, then for ``e_3``): with it
    the brackets are also taken in mean-value form and intersected."""


@dataclass(frozen=True)
class Counterexample:
    """A point with ``tau_h`` not attainable: its level, time and coordinates."""

    V: float
    t: float
    e3: float
    w: np.ndarray
    margin: float
    source: str

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (``e``, ``sigma`` as in :mod:`auv_lmpc.level_sets`)."""
        return {
            "V": self.V,
            "t": self.t,
            "e": [float(self.w[0]), float(self.w[1]), self.e3],
            "sigma": [float(v) for v in self.w[2:5]],
            "margin_N": self.margin,
            "source": self.source,
        }


@dataclass(frozen=True)
class CertifiedLevel:
    """The outcome of :func:`certify_level`.

    Attributes
    ----------
    rho_cert : proven level: every functional within bounds on ``E_rho`` for all ``t``
    rho_upper : smallest level of a verified counterexample (``cap`` if none was found)
    status : ``"converged"`` (within ``tol`` of ``rho_upper``) or ``"budget"``
    n_boxes : cells bounded in all; n_leaves : cells of the final partition
    seconds : wall time
    counterexample : the point behind ``rho_upper`` (``None`` if none)
    worst_cell : ``(t_0, t_1, e_0, e_1)`` of the cell that limits ``rho_cert``
    extra : further JSON-ready fields (the initial grid: ``cell_seconds``, the length of
        its time cells, ``t_end`` split evenly, and ``heading_cells``)
    """

    rho_cert: float
    rho_upper: float
    status: str
    n_boxes: int
    n_leaves: int
    seconds: float
    tol: float
    counterexample: Counterexample | None = None
    worst_cell: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "rho_certified": self.rho_cert,
            "rho_upper_counterexample": self.rho_upper,
            "status": self.status,
            "tolerance": self.tol,
            "boxes": self.n_boxes,
            "leaves": self.n_leaves,
            "seconds": self.seconds,
            "counterexample": None
            if self.counterexample is None
            else self.counterexample.as_dict(),
            "worst_cell": {
                "t": [self.worst_cell[0], self.worst_cell[1]],
                "e3": [self.worst_cell[2], self.worst_cell[3]],
            },
            **self.extra,
            "rounding": f"brackets widened by {EPS_REL:g} relative + {EPS_ABS:g} absolute;"
            " round-to-nearest arithmetic, not directed rounding",
        }


# --------------------------------------------------------------------------- building
def replace_fabs(
    fun: ca.Function, inputs: list[ca.SX]
) -> tuple[list[ca.SX], list[ca.SX], list[ca.SX]]:
    """Rebuild the SX function ``fun`` on ``inputs`` with every ``fabs(l_k)`` node replaced by
    a new symbol ``p_k``. Returns ``(outputs, p, l)``."""
    work: list[Any] = [None] * fun.sz_w()
    outs = [ca.SX.zeros(fun.sparsity_out(i)) for i in range(fun.n_out())]
    ps: list[ca.SX] = []
    args: list[ca.SX] = []
    for k in range(fun.n_instructions()):
        op = fun.instruction_id(k)
        i = fun.instruction_input(k)
        o = fun.instruction_output(k)
        if op == ca.OP_INPUT:
            work[o[0]] = inputs[i[0]][i[1]]
        elif op == ca.OP_OUTPUT:
            outs[o[0]][o[1]] = work[i[0]]
        elif op == ca.OP_CONST:
            work[o[0]] = ca.SX(fun.instruction_constant(k))
        elif op == ca.OP_FABS:
            p = ca.SX.sym(f"abs{len(ps)}")
            ps.append(p)
            args.append(work[i[0]])
            work[o[0]] = p
        elif len(i) == 1:
            work[o[0]] = ca.SX.unary(op, work[i[0]])
        else:
            work[o[0]] = ca.SX.binary(op, work[i[0]], work[i[1]])
    return outs, ps, args


def _affine(expr: ca.SX, w: ca.SX) -> list[ca.SX]:
    zero = ca.DM.zeros(w.shape)
    g = ca.substitute(ca.gradient(expr, w), w, zero)
    return [ca.substitute(expr, w, zero)] + [g[i] for i in range(N_SCALED)]


def family_from_expressions(
    functionals: list[ca.SX],
    *,
    t: ca.SX,
    e3: ca.SX,
    w: ca.SX,
    bounds: np.ndarray,
    scale: np.ndarray,
    k3: float,
    t_end: float,
    cap: float,
    p: list[ca.SX] | None = None,
    abs_args: list[ca.SX] | None = None,
    margin: Callable[[float, float, np.ndarray], float] | None = None,
) -> QuadraticFamily:
    """A :class:`QuadraticFamily` from SX expressions ``f_j(t, e_3, w, p)``, quadratic in
    ``w`` once each ``p_k`` stands for ``|abs_args[k]|`` (``abs_args`` affine in ``w``, each
    ``f_j`` linear in ``p``)."""
    p = p or []
    abs_args = abs_args or []
    outs: list[ca.SX] = []
    zero = ca.DM.zeros(w.shape)
    for f in functionals:
        for signs in product((1.0, -1.0), repeat=len(p)):
            fs = ca.substitute([f], p, [s * a for s, a in zip(signs, abs_args, strict=True)])[0]
            H = ca.substitute(ca.hessian(fs, w)[0], w, zero)
            outs += [0.5 * H[i, j] for i, j in _UPPER]
            value_grad = _affine(fs, w)
            outs += value_grad[1:] + value_grad[:1]  # b, then c
    for f in functionals:
        for pk in p:
            outs += _affine(ca.jacobian(f, pk), w)
    for a in abs_args:
        outs += _affine(a, w)
    fun = ca.Function("certificate_coefficients", [t, e3], [ca.SX(o) for o in outs])
    jac = ca.jacobian(ca.vertcat(*outs), ca.vertcat(t, e3))
    jac_fun = ca.Function(
        "certificate_slopes", [t, e3], [jac[i, j] for j in range(2) for i in range(len(outs))]
    )
    return QuadraticFamily(
        coefficients=fun,
        n_functionals=len(functionals),
        n_abs=len(p),
        bounds=np.asarray(bounds, dtype=float),
        scale=np.asarray(scale, dtype=float),
        k3=float(k3),
        t_end=float(t_end),
        cap=float(cap),
        margin=margin,
        slopes=jac_fun,
    )


# --------------------------------------------------------------------------- bounding
def _widen(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pad = EPS_REL * np.maximum(np.abs(lo), np.abs(hi)) + EPS_ABS
    return lo - pad, hi + pad


def trust_region_bound(mu: np.ndarray, beta: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Upper bound on ``max_{|y| <= r} y^T A y + b^T y`` from the eigenvalues ``mu`` of
    ``A`` and the components ``beta`` of ``b`` in its eigenbasis (last axis): the Lagrange
    dual ``lambda r^2 + sum beta_i^2 / (4 (lambda - mu_i))`` at the ``lambda`` of the secular
    equation, found by bisection (any ``lambda > max(mu_max, 0)`` gives an upper bound; by
    the S-lemma the best one is the maximum).

    Examples
    --------
    >>> mu, beta = np.array([[1.0, -2.0]]), np.array([[2.0, 0.0]])   # y1^2 - 2 y2^2 + 2 y1
    >>> round(float(trust_region_bound(mu, beta, np.array([1.0]))[0]), 6)   # at y = (1, 0)
    3.0
    """
    lam = _secular(mu, beta, r)
    beta2 = beta * beta
    return lam * r * r + (beta2 / (4.0 * (lam[..., None] - mu))).sum(axis=-1)


def _secular(mu: np.ndarray, beta: np.ndarray, r: np.ndarray, iterations: int = 24) -> np.ndarray:
    """The smallest ``lambda > max(mu_max, 0)`` (up to the bisection) with
    ``|(lambda I - A)^-1 b / 2| <= r``: the dual's minimiser, or its boundary."""
    r = np.maximum(np.asarray(r, dtype=float), 1e-300)
    beta2 = beta * beta
    mmax = mu.max(axis=-1)
    lam0 = np.maximum(mmax, 0.0)
    hi = np.maximum(lam0, mmax + np.sqrt(beta2.sum(axis=-1)) / (2.0 * r))
    hi = hi + 1e-12 * (np.abs(hi) + np.abs(mu).max(axis=-1)) + 1e-300
    lo = lam0
    r2 = r * r
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        gap = mid[..., None] - mu
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            psi = np.where(gap > 0, beta2 / (4.0 * gap * gap), np.inf).sum(axis=-1)
        ok = psi <= r2
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid)
    return hi


@dataclass
class _CellData:
    """Bound data of ``n`` cells: per functional ``J`` and sign pattern ``P`` the scaled
    quadratic, per ``|l_k|`` the scaled half-space data."""

    mu: np.ndarray  # (n, J, P, 5)
    Q: np.ndarray  # (n, J, P, 5, 5)
    beta: np.ndarray  # (n, J, P, 5)   Q^T b_mid
    A: np.ndarray  # (n, J, P, 5, 5)
    b: np.ndarray  # (n, J, P, 5)
    c_lo: np.ndarray  # (n, J, P)
    c_hi: np.ndarray  # (n, J, P)
    gersh: np.ndarray  # (n, J, P)
    brad: np.ndarray  # (n, J, P)
    l_lo: np.ndarray  # (n, K)
    l_hi: np.ndarray  # (n, K)
    g_dir: np.ndarray  # (n, K, 5) unit direction of the mid gradient
    g_norm: np.ndarray  # (n, K)
    g_rad: np.ndarray  # (n, K)   |radius of the gradient|
    signs: np.ndarray  # (P, K)
    h: np.ndarray  # (J,)

    def upper(
        self, r: np.ndarray, candidates: tuple[tuple[float, bool], ...] | None = None
    ) -> np.ndarray:
        """Upper bounds of ``+f_j`` and ``-f_j`` on the ball of radius ``r`` (per cell):
        shape ``(2, n, J)``.

        Every point of the ball lies in the orthant of some sign pattern ``s``, where
        ``f_j = q_js`` exactly. On it ``m_k = s_k l_k`` lies in ``[0, M_k]`` (``M_k`` its
        maximum on the ball), so ``m_k (M_k - m_k) >= 0``: with multipliers ``nu_k >= 0``,
        ``q_js + sum_k nu_k m_k (M_k - m_k)`` bounds ``q_js`` there (S-procedure) and is
        again a quadratic, bounded on the ball by :func:`trust_region_bound`. The
        multipliers tried are ``tau nu*_k``, ``nu*_k`` the curvature of ``q`` along ``l_k``'s
        gradient (which it cancels), for ``tau`` in :data:`MULTIPLIER_SCALES`; the least
        bound is kept per pattern, the largest over the patterns is the bound.
        """
        n, J, P = self.c_lo.shape
        rr = r[:, None]  # (n, 1)
        s = self.signs[None]  # (1, P, K)
        # m_k = s_k l_k = m0 + gamma^T y (mid), spread eps on the ball; M_k its maximum
        m0 = s * 0.5 * (self.l_lo + self.l_hi)[:, None, :]  # (n, P, K)
        m_rad = 0.5 * (self.l_hi - self.l_lo)[:, None, :]
        gn = self.g_norm[:, None, :]
        eps = m_rad + self.g_rad[:, None, :] * rr[..., None]
        M = m0 + gn * rr[..., None] + eps
        empty = (m0 + gn * rr[..., None] + eps < 0.0).any(axis=-1)  # (n, P)
        gamma = s[..., None] * (self.g_dir * self.g_norm[..., None])[:, None]  # (n, P, K, 5)
        slack = eps * (M + 2.0 * (np.abs(m0) + gn * rr[..., None]))
        # the orthant constraint binds only where m_k can be negative on the ball
        active = (m0 - gn * rr[..., None] - eps < 0.0).astype(float)
        common = self.gersh * rr[..., None] ** 2 + self.brad * rr[..., None]
        out = []
        for sign, c_top in ((1.0, self.c_hi), (-1.0, -self.c_lo)):
            A = sign * self.A  # (n, J, P, 5, 5)
            b = sign * self.b
            gam_hat = gamma / np.maximum(gn, 1e-300)[..., None]
            curv = np.einsum("npka,njpab,npkb->njpk", gam_hat, A, gam_hat)
            nu_star = np.maximum(curv, 0.0) / np.maximum(gn[:, None], 1e-300) ** 2
            nu_star = nu_star * active[:, None]
            best = np.full((n, J, P), np.inf)
            minority = (m0 < 0.0).astype(float)[:, None]  # the pattern's side is not the centre's
            for tau, only_minority in candidates or MULTIPLIER_SCALES:
                nu = tau * nu_star * (minority if only_minority else 1.0)  # (n, J, P, K)
                A_nu = A - np.einsum("njpk,npka,npkb->njpab", nu, gamma, gamma)
                b_nu = b + np.einsum("njpk,npk,npka->njpa", nu, M - 2.0 * m0, gamma)
                c_nu = np.einsum("njpk,npk->njp", nu, m0 * M - m0 * m0 + slack)
                mu, Q = np.linalg.eigh(A_nu)
                beta = np.einsum("...ji,...j->...i", Q, b_nu)
                trs = trust_region_bound(mu, beta, np.broadcast_to(rr[..., None], mu.shape[:-1]))
                best = np.minimum(best, trs + c_nu)
            bound = best + c_top + common
            bound = np.where(empty[:, None, :], -np.inf, bound)
            out.append(bound.max(axis=-1))  # (n, J)
        return np.stack(out)

    def take(self, idx: np.ndarray) -> _CellData:
        """The data of the cells ``idx``."""
        kept = {"signs", "h"}
        return _CellData(
            **{name: value if name in kept else value[idx] for name, value in vars(self).items()}
        )

    def proven(self, r: np.ndarray) -> np.ndarray:
        """Whether every functional is proven within its bound on the ball (per cell)."""
        limit = self.h * (1.0 - EPS_REL) - EPS_ABS
        ok = np.asarray((self.upper(r, MULTIPLIER_SCALES[:1]) <= limit).all(axis=(0, 2)))
        retry = np.nonzero(~ok)[0]
        if retry.size:  # the other multipliers only where the first one did not suffice
            ok[retry] = (self.take(retry).upper(r[retry]) <= limit).all(axis=(0, 2))
        return ok


def _cell_data(fam: QuadraticFamily, lo: np.ndarray, hi: np.ndarray) -> _CellData:
    """Bound data from coefficient brackets ``lo``, ``hi`` of shape ``(n_out, n)``."""
    J, K, n = fam.n_functionals, fam.n_abs, lo.shape[1]
    lo, hi = _widen(lo, hi)
    P = 2**K
    S = 1.0 / np.sqrt(fam.scale)
    nq = J * P * _BLOCK
    q_lo = lo[:nq].reshape(J, P, _BLOCK, n).transpose(3, 0, 1, 2)  # (n, J, P, BLOCK)
    q_hi = hi[:nq].reshape(J, P, _BLOCK, n).transpose(3, 0, 1, 2)
    mid, rad = 0.5 * (q_lo + q_hi), 0.5 * (q_hi - q_lo)
    A = np.zeros((n, J, P, N_SCALED, N_SCALED))
    A_rad = np.zeros_like(A)
    for m, (i, j) in enumerate(_UPPER):  # the stored entries are those of A = H / 2
        A[..., i, j] = A[..., j, i] = S[i] * S[j] * mid[..., m]
        A_rad[..., i, j] = A_rad[..., j, i] = S[i] * S[j] * rad[..., m]
    k0 = len(_UPPER)
    b = mid[..., k0 : k0 + N_SCALED] * S
    b_rad = rad[..., k0 : k0 + N_SCALED] * S
    mu, Q = np.linalg.eigh(A)
    beta = np.einsum("...ji,...j->...i", Q, b)
    base_l = nq + J * K * _AFFINE
    l_lo = lo[base_l:].reshape(K, _AFFINE, n).transpose(2, 0, 1)  # (n, K, 6)
    l_hi = hi[base_l:].reshape(K, _AFFINE, n).transpose(2, 0, 1)
    g_mid = 0.5 * (l_lo[..., 1:] + l_hi[..., 1:]) * S
    g_rad = 0.5 * (l_hi[..., 1:] - l_lo[..., 1:]) * S
    g_norm = np.linalg.norm(g_mid, axis=-1)
    g_dir = g_mid / np.maximum(g_norm, 1e-300)[..., None]
    return _CellData(
        mu=mu,
        Q=Q,
        beta=beta,
        A=A,
        b=b,
        c_lo=q_lo[..., -1],
        c_hi=q_hi[..., -1],
        gersh=np.abs(A_rad).sum(axis=-1).max(axis=-1),
        brad=np.linalg.norm(b_rad, axis=-1),
        l_lo=l_lo[..., 0],
        l_hi=l_hi[..., 0],
        g_dir=g_dir,
        g_norm=g_norm,
        g_rad=np.linalg.norm(g_rad, axis=-1),
        signs=np.array(list(product((1.0, -1.0), repeat=K))).reshape(P, K),
        h=fam.bounds,
    )


def _heading_min2(e_lo: np.ndarray, e_hi: np.ndarray) -> np.ndarray:
    return np.where((e_lo <= 0) & (e_hi >= 0), 0.0, np.minimum(e_lo**2, e_hi**2))


def coefficient_brackets(
    fam: QuadraticFamily, t_lo: np.ndarray, t_hi: np.ndarray, e_lo: np.ndarray, e_hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Brackets of every coefficient over each cell: the natural interval extension,
    intersected with the mean-value form ``c(mid) + [dc] * [-half width, half width]`` when
    the family has slopes (second order in the cell width instead of first)."""
    box_lo, box_hi = np.vstack([t_lo, e_lo]), np.vstack([t_hi, e_hi])
    lo, hi = enclose(fam.coefficients, box_lo, box_hi)
    if fam.slopes is None:
        return lo, hi
    mid = 0.5 * (box_lo + box_hi)
    half = 0.5 * (box_hi - box_lo)
    c_lo, c_hi = enclose(fam.coefficients, mid, mid)
    c_lo, c_hi = _widen(c_lo, c_hi)
    d_lo, d_hi = enclose(fam.slopes, box_lo, box_hi)
    m = lo.shape[0]
    slope = np.maximum(np.abs(d_lo), np.abs(d_hi))
    with np.errstate(invalid="ignore"):
        spread = slope[:m] * half[0] + slope[m:] * half[1]
    spread = np.where(np.isfinite(spread), spread, np.inf)
    return np.maximum(lo, c_lo - spread), np.minimum(hi, c_hi + spread)


def cell_data(
    fam: QuadraticFamily, t_lo: np.ndarray, t_hi: np.ndarray, e_lo: np.ndarray, e_hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Coefficient brackets of each cell (``(n_out, n)`` twice; non-finite ones zeroed and
    flagged by a last row of ``1``), to keep with the cell."""
    lo, hi = coefficient_brackets(fam, t_lo, t_hi, e_lo, e_hi)
    finite = np.all(np.isfinite(lo) & np.isfinite(hi), axis=0)
    lo, hi = np.where(finite, lo, 0.0), np.where(finite, hi, 0.0)
    flag = (~finite).astype(float)[None]
    return np.vstack([lo, flag]), np.vstack([hi, flag])


def cells_proven(
    fam: QuadraticFamily,
    rho: float | np.ndarray,
    brackets: tuple[np.ndarray, np.ndarray],
    e_lo: np.ndarray,
    e_hi: np.ndarray,
) -> np.ndarray:
    """Whether each cell (its :func:`cell_data` and heading interval) is proven at the
    level ``rho`` (one for all cells, or one per cell): every functional within its bound
    on the cell's part of ``E_rho``."""
    r2 = 2.0 * np.asarray(rho, dtype=float) - fam.k3 * _heading_min2(e_lo, e_hi)
    out = r2 <= 0.0  # the cell lies outside the ellipsoid
    todo = np.nonzero(~out)[0]
    if todo.size:
        lo, hi = brackets[0][:, todo], brackets[1][:, todo]
        ok = _cell_data(fam, lo[:-1], hi[:-1]).proven(np.sqrt(r2[todo]))
        out[todo] = ok & (lo[-1] == 0.0)
    return out


# --------------------------------------------------------------------------- counterexamples
def _maximisers(fam: QuadraticFamily, t: float, e3: float, r: float) -> np.ndarray:
    """The maximisers ``w`` on the ball of radius ``r`` of every functional's quadratic (both
    signs, every sign pattern) at the point ``(t, e_3)``: shape ``(2 J P, 5)``."""
    one = np.array([[t], [e3]])
    lo, _ = enclose(fam.coefficients, one, one)
    data = _cell_data(fam, lo, lo)
    out = []
    for sign in (1.0, -1.0):
        mu, beta = sign * data.mu[0], sign * data.beta[0]  # (J, P, 5)
        lam = _secular(mu, beta, np.full(mu.shape[:-1], r), iterations=80)
        with np.errstate(divide="ignore", invalid="ignore"):
            gap = lam[..., None] - mu
            y = np.where(gap > 1e-12 * (1.0 + np.abs(mu)), beta / (2.0 * gap), 0.0)
        short = r * r - (y * y).sum(axis=-1)
        top = np.argmax(mu, axis=-1)
        fill = np.sqrt(np.maximum(short, 0.0))
        np.put_along_axis(
            y, top[..., None], np.take_along_axis(y, top[..., None], -1) + fill[..., None], -1
        )
        w = np.einsum("jpab,jpb->jpa", data.Q[0], y) / np.sqrt(fam.scale)
        out.append(w.reshape(-1, N_SCALED))
    return np.concatenate(out)


def find_counterexample(
    fam: QuadraticFamily, t: float, e3: float, rho: float
) -> Counterexample | None:
    """A verified point at a level ``<= rho`` where some ``|f_j| > h_j``, near ``(t, e_3)``:
    the maximisers of the point quadratics on the slice of ``E_rho``, each shrunk along its
    ray to the boundary of the unattainable set (``None`` if no maximiser is unattainable)."""
    r2 = 2.0 * rho - fam.k3 * e3**2
    if fam.margin is None or r2 <= 0.0:
        return None
    best: Counterexample | None = None
    margin = fam.margin
    scored = []
    for w in _maximisers(fam, t, e3, float(np.sqrt(r2))):
        if np.all(np.isfinite(w)):
            m = margin(t, e3, w)
            if m > 0.0:
                scored.append((m, w))
    # shrink the three most unattainable maximisers to the boundary along their rays
    for _, w in sorted(scored, key=lambda mw: -mw[0])[:3]:
        lo_f, hi_f = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo_f + hi_f)
            lo_f, hi_f = (lo_f, mid) if margin(t, e3, mid * w) > 0.0 else (mid, hi_f)
        wb = hi_f * w
        V = 0.5 * float(np.sum(fam.scale * wb * wb)) + 0.5 * fam.k3 * e3**2
        if best is None or V < best.V:
            best = Counterexample(V, t, e3, wb, margin(t, e3, wb), "certificate search")
    return best


# --------------------------------------------------------------------------- branch and bound
@dataclass
class _Partition:
    """Cells of ``[0, t_end] x [-pi, pi]``, their coefficient brackets and the largest level
    each is proven at."""

    t_lo: np.ndarray
    t_hi: np.ndarray
    e_lo: np.ndarray
    e_hi: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    proven_at: np.ndarray

    def split(self, fam: QuadraticFamily, sel: np.ndarray, wt0: float, we0: float) -> int:
        """Bisect the cells ``sel`` in ``t`` or ``e_3`` (whichever is wider relative to the
        initial grid), bound the children; they inherit the parent's proven level.
        Returns the index of the first child."""
        tl, th, el, eh = self.t_lo[sel], self.t_hi[sel], self.e_lo[sel], self.e_hi[sel]
        in_t = (th - tl) / wt0 >= (eh - el) / we0
        tm, em = 0.5 * (tl + th), 0.5 * (el + eh)
        c_tl = np.concatenate([tl, np.where(in_t, tm, tl)])
        c_th = np.concatenate([np.where(in_t, tm, th), th])
        c_el = np.concatenate([el, np.where(in_t, el, em)])
        c_eh = np.concatenate([np.where(in_t, eh, em), eh])
        c_lo, c_hi = cell_data(fam, c_tl, c_th, c_el, c_eh)
        keep = np.ones(self.t_lo.size, dtype=bool)
        keep[sel] = False
        first = int(keep.sum())
        cat = np.concatenate
        self.t_lo, self.t_hi = cat([self.t_lo[keep], c_tl]), cat([self.t_hi[keep], c_th])
        self.e_lo, self.e_hi = cat([self.e_lo[keep], c_el]), cat([self.e_hi[keep], c_eh])
        self.lo = np.hstack([self.lo[:, keep], c_lo])
        self.hi = np.hstack([self.hi[:, keep], c_hi])
        self.proven_at = cat([self.proven_at[keep], self.proven_at[sel], self.proven_at[sel]])
        return first


LEVEL_SCHEDULE = (0.25, 0.5, 0.7, 0.85, 0.93, 0.97, 1.0)
"""Levels proven in turn, as fractions of the goal ``(1 - tol) rho_upper``."""


def certify_level(
    fam: QuadraticFamily,
    *,
    tol: float = 0.02,
    max_boxes: int = 60_000,
    max_seconds: float = 120.0,
    batch: int = 512,
    t_cell: float = 1.0,
    n_e3: int = 8,
    known: list[Counterexample] | None = None,
    on_progress: Callable[[float, float, int], None] | None = None,
) -> CertifiedLevel:
    """Branch and bound for an increasing sequence of levels (module docstring).

    The levels :data:`LEVEL_SCHEDULE` of the goal ``(1 - tol) rho_upper`` are proven in
    turn: the cells not yet proven at the level are bounded, the failing ones bisected,
    until every cell is proven (the level is certified; on to the next) or the budget runs
    out (then a bisection on the level over the partition reached, up to the level being
    tried, gives the answer; module docstring). The failing cells are searched for a
    real counterexample; one below ``rho_upper`` lowers it and the goal.

    Parameters
    ----------
    fam
        The functionals and their bounds.
    tol
        Target relative gap between the proven level and the smallest counterexample.
    max_boxes, max_seconds
        Budget (cells bounded, wall time).
    batch
        Cells bounded per call.
    t_cell, n_e3
        Initial partition: cells of ``t_cell`` seconds, ``n_e3`` heading-error cells.
    known
        Verified counterexamples from elsewhere (the sampled estimate).
    on_progress
        Callback ``(rho_cert, rho_upper, boxes)`` after each level.

    Raises
    ------
    CertificateError
        If a certified level exceeds a verified counterexample (a bug).
    """
    tic = time.perf_counter()
    n_t = max(1, int(np.ceil(fam.t_end / t_cell)))
    te = np.linspace(0.0, fam.t_end, n_t + 1)
    ee = np.linspace(-np.pi, np.pi, n_e3 + 1)
    T0, E0 = np.meshgrid(np.arange(n_t), np.arange(n_e3), indexing="ij")
    t_lo, t_hi = te[T0.ravel()], te[T0.ravel() + 1]
    e_lo, e_hi = ee[E0.ravel()], ee[E0.ravel() + 1]
    lo, hi = cell_data(fam, t_lo, t_hi, e_lo, e_hi)
    part = _Partition(t_lo, t_hi, e_lo, e_hi, lo, hi, np.zeros(t_lo.size))
    boxes = t_lo.size
    wt0, we0 = fam.t_end / n_t, 2.0 * np.pi / n_e3
    cex: Counterexample | None = None
    for k in known or []:
        if k.margin > 0.0 and (cex is None or k.V < cex.V):
            cex = k
    upper = fam.cap if cex is None else min(fam.cap, cex.V)
    certified = 0.0
    tried: set[tuple[float, float]] = set()
    status = "budget"

    def spent() -> bool:  # a share of the time is kept for the final bisection
        return boxes >= max_boxes or time.perf_counter() - tic > (1 - FINAL_FRACTION) * max_seconds

    # a first upper bound from real points at zero heading error, one per initial time cell
    # (within the time budget: a fine grid has many)
    for tc in 0.5 * (te[:-1] + te[1:]):
        if time.perf_counter() - tic > (1 - FINAL_FRACTION) * max_seconds:
            break
        found = find_counterexample(fam, float(tc), 0.0, upper)
        if found is not None and upper > found.V:
            cex, upper = found, found.V

    step = 0
    rho = LEVEL_SCHEDULE[0] * (1.0 - tol) * upper
    while step < len(LEVEL_SCHEDULE) and not spent():
        rho = LEVEL_SCHEDULE[step] * (1.0 - tol) * upper
        if rho <= certified:
            step += 1
            continue
        proven = True
        while True:
            todo = np.nonzero(part.proven_at < rho)[0][:batch]
            if todo.size == 0:
                break
            if spent():
                proven = False
                break
            ok = cells_proven(
                fam, rho, (part.lo[:, todo], part.hi[:, todo]), part.e_lo[todo], part.e_hi[todo]
            )
            part.proven_at[todo[ok]] = rho
            failed = todo[~ok]
            if failed.size == 0:
                continue
            found = _search(fam, part, failed, tried, upper)
            if found is not None:
                cex, upper = found, found.V
                if rho > (1.0 - tol) * upper:  # the level is refuted: rescale the schedule
                    proven = False
                    break
            part.split(fam, failed, wt0, we0)
            boxes += 2 * failed.size
        if proven:
            certified = rho
            step += 1
        elif rho > (1.0 - tol) * upper:
            step = 0  # a counterexample lowered the goal: restart the schedule below it
        if certified > upper * (1.0 + 1e-9):
            raise CertificateError(
                f"the certified level {certified:.6g} exceeds the verified unattainable point"
                f" at V = {upper:.6g}: the certificate is wrong"
            )
        if on_progress is not None:
            on_progress(certified, upper, boxes)
    if certified < (1.0 - tol) * upper * (1.0 - 1e-12):
        # the budget ran out during a level: the partition is still a proof at the least
        # level each of its cells is proven at, found by bisection per cell
        goal = min(rho, (1.0 - tol) * upper)  # the level the budget ran out on
        level = _partition_level(fam, part, certified, goal, tic + max_seconds)
        certified = max(certified, level)
    if certified >= (1.0 - tol) * upper * (1.0 - 1e-12):
        status = "converged"
    worst = int(np.argmin(part.proven_at))
    return CertifiedLevel(
        rho_cert=float(certified),
        rho_upper=float(upper),
        status=status,
        n_boxes=int(boxes),
        n_leaves=int(part.t_lo.size),
        seconds=time.perf_counter() - tic,
        tol=tol,
        counterexample=cex,
        worst_cell=(
            float(part.t_lo[worst]),
            float(part.t_hi[worst]),
            float(part.e_lo[worst]),
            float(part.e_hi[worst]),
        ),
        extra={"initial_grid": {"cell_seconds": float(wt0), "heading_cells": int(n_e3)}},
    )


FINAL_BISECTIONS = 10
"""Bisection steps of :func:`_partition_level` (the level to ``2**-10`` of its bracket)."""
FINAL_FRACTION = 0.1
"""Share of the time budget kept for :func:`_partition_level` when a level is not reached."""


def _partition_level(
    fam: QuadraticFamily,
    part: _Partition,
    lo: float,
    hi: float,
    deadline: float,
    batch: int = 512,
) -> float:
    """The largest level in ``[lo, hi]`` at which every cell of ``part`` is proven, by
    bisection on the level (:data:`FINAL_BISECTIONS` steps, each bounding the cells not yet
    proven there, stopped at the first failing batch or at ``deadline``, a
    ``time.perf_counter`` value); every cell is proven at ``lo``, the last certified level,
    so the answer is a level the partition proves. ``proven_at`` is raised to it."""
    good, bad = lo, hi
    for _ in range(FINAL_BISECTIONS):
        if not bad > good or time.perf_counter() > deadline:
            break
        mid = 0.5 * (good + bad)
        idx = np.nonzero(part.proven_at < mid)[0]
        ok = True
        for start in range(0, idx.size, batch):
            if time.perf_counter() > deadline:
                return _raise_partition(part, good)
            cells = idx[start : start + batch]
            brackets = (part.lo[:, cells], part.hi[:, cells])
            if not cells_proven(fam, mid, brackets, part.e_lo[cells], part.e_hi[cells]).all():
                ok = False
                break
        good, bad = (mid, bad) if ok else (good, mid)
    return _raise_partition(part, good)


def _raise_partition(part: _Partition, level: float) -> float:
    part.proven_at = np.maximum(part.proven_at, level)
    return level


def _search(
    fam: QuadraticFamily,
    part: _Partition,
    failed: np.ndarray,
    tried: set[tuple[float, float]],
    upper: float,
) -> Counterexample | None:
    """A counterexample below ``upper`` in the two narrowest failing cells not tried yet."""
    best: Counterexample | None = None
    width = part.t_hi[failed] - part.t_lo[failed]
    n = 0
    for i in failed[np.argsort(width)]:
        t = 0.5 * float(part.t_lo[i] + part.t_hi[i])
        a, b = float(part.e_lo[i]), float(part.e_hi[i])
        e3 = 0.0 if a <= 0.0 <= b else min((a, b), key=abs)
        key = (round(t, 6), round(e3, 6))
        if key in tried:
            continue
        tried.add(key)
        c = find_counterexample(fam, t, e3, upper)
        if c is not None and (upper if best is None else best.V) > c.V:
            best = c
        n += 1
        if n >= 2:
            break
    return best


__all__ = [
    "EPS_ABS",
    "EPS_REL",
    "FINAL_FRACTION",
    "CertificateError",
    "CertifiedLevel",
    "Counterexample",
    "QuadraticFamily",
    "cell_data",
    "cells_proven",
    "certify_level",
    "family_from_expressions",
    "find_counterexample",
    "replace_fabs",
    "trust_region_bound",
]
