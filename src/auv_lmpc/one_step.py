"""The auxiliary law's one-step map and its worst point on each level set
(``docs/theory.md`` §7.3, hypothesis [H2] of theorem [T5s]).

Write the tracking error in the coordinates ``w = (sqrt(K_p / 2) e, F sigma / sqrt(2))``
(``F^T F = M``, :func:`auv_lmpc.level_sets.inertia_factor`; ``sqrt(M / 2) sigma`` for a
diagonal ``M``) in which ``W = sqrt(V) = |w|`` (:func:`auv_lmpc.backstepping.lyapunov_value`). One
sample of the auxiliary law held constant (zero-order hold) on the LMPC's predictor
``F`` maps the error at ``t`` to the error at ``t + delta``,

    w' = Z_t(w) = F-step of x(t, w) under the thrust B^+ tau_h(t, x(t, w)),

(``F`` depends on the thrust only through ``B T``, so where ``tau_h`` is attained this is
exactly the step under the LMPC's ``T_h``.) [H2] asks for a non-decreasing ``g`` with
``|Z_t(w)| <= g(|w|)`` for every reference time: the supremum of ``|Z_t|`` over the
ball ``|w| <= W`` at every ``t``. Random points of the ball miss it, because in six
dimensions few directions come close to the worst one. :meth:`OneStepMap.worst_on_sphere`
instead *maximises* ``|Z_t(w)|`` on the sphere ``|w| = W``:

1. it linearises ``Z_t(w) ~ c + A w`` and solves ``max_{|w| = W} |c + A w|`` exactly
   (a trust-region problem: the stationarity condition ``(A^T A - mu I) w = -A^T c``
   with ``mu >= sigma_max(A)^2`` and a bisection on the secular equation
   ``|w(mu)| = W``; Moré & Sorensen 1983);
2. it repeats the step on the linearisation at the point found (a few times, keeping the
   largest true value) — each iterate is a point of the sphere, so every value returned
   is attained by the map: a lower bound on the supremum, and a far better estimate
   of it than random sampling.

Examples
--------
>>> import numpy as np
>>> c, A = np.array([0.1, 0.0]), np.diag([0.9, 0.5])
>>> value, w = trust_region_max(c, A, 1.0)      # the worst point lies along c
>>> round(value, 6), [round(float(v), 6) for v in w]
(1.0, [1.0, 0.0])
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.allocation import ThrustAllocator
from auv_lmpc.backstepping import BacksteppingLaw, backstepping_terms
from auv_lmpc.level_sets import inertia_factor
from auv_lmpc.reference import ReferenceSample
from auv_lmpc.vehicle import VehicleParams

REFINEMENTS = 4
"""Re-linearisations of :meth:`OneStepMap.worst_on_sphere` after the first one."""


def trust_region_max(c: np.ndarray, A: np.ndarray, radius: float) -> tuple[float, np.ndarray]:
    """``max |c + A w|`` over ``|w| = radius`` and its maximiser (exact up to the bisection,
    relative ``1e-12``).

    The maximum of the convex ``|c + A w|^2`` over the ball is on the sphere, at
    ``w = (mu I - A^T A)^{-1} A^T c`` with the multiplier ``mu > sigma_max(A)^2`` that gives
    ``|w| = radius`` (``|w(mu)|`` decreases in ``mu``). If ``A^T c`` has no component along
    the top singular direction the maximiser may be that direction itself (the "hard
    case"); both candidates are compared.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> c, A = rng.normal(size=3), rng.normal(size=(3, 3))
    >>> best, w = trust_region_max(c, A, 0.5)
    >>> W = rng.normal(size=(20000, 3))
    >>> W = 0.5 * W / np.linalg.norm(W, axis=1, keepdims=True)
    >>> bool(np.max(np.linalg.norm(c + W @ A.T, axis=1)) <= best + 1e-12)
    True
    """
    G = A.T @ A
    b = A.T @ c
    lam, U = np.linalg.eigh(G)
    bt = U.T @ b
    top = U[:, -1] * radius
    candidates = [top, -top]
    if np.linalg.norm(bt) > 1e-14 * max(1.0, float(np.linalg.norm(c))):
        lo = lam[-1]
        hi = lam[-1] + float(np.linalg.norm(b)) / radius + 1.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            with np.errstate(divide="ignore"):
                size = np.sqrt(np.sum((bt / (mid - lam)) ** 2))
            if size > radius:
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-12 * hi:
                break
        w = U @ (bt / (hi - lam))
        candidates.append(w * (radius / np.linalg.norm(w)))
    values = [float(np.linalg.norm(c + A @ w)) for w in candidates]
    k = int(np.argmax(values))
    return values[k], candidates[k]


@dataclass(frozen=True)
class SpherePoint:
    """A point ``w`` of the sphere ``|w| = W0`` and the one-step value ``W1 = |Z_t(w)|``
    there; ``attained`` is whether the thrusters produce ``tau_h`` at it."""

    t: float
    W0: float
    W1: float
    w: np.ndarray
    attained: bool


class OneStepMap:
    """``w -> Z_t(w)`` of the module docstring with its Jacobian, built once in CasADi.

    Parameters
    ----------
    params
        Nominal vehicle parameters.
    law
        The backstepping law (its gains define ``V`` and ``tau_h``).
    F
        The LMPC's one-sample predictor ``X_{k+1} = F(X_k, T_k)`` (CasADi function).
    thrust_max
        Per-thruster limit (N), for the attainability of ``tau_h``.

    Examples
    --------
    >>> import numpy as np
    >>> from auv_lmpc.scenario import load_scenario
    >>> sc = load_scenario("case1-sampled")
    >>> ctrl = sc.build_controller()
    >>> Z = OneStepMap(ctrl.params, ctrl.law, ctrl.ocp.F, 500.0)
    >>> ref = sc.build_reference().evaluate([10.0, 10.2])
    >>> w1, J = Z.evaluate(np.zeros(6), ref)   # from the reference: the ZOH floor
    >>> 0.0 < float(np.linalg.norm(w1)) < 0.1, J.shape
    (True, (6, 6))
    """

    def __init__(
        self, params: VehicleParams, law: BacksteppingLaw, F: ca.Function, thrust_max: float
    ) -> None:
        self.params = params
        self.law = law
        self.thrust_max = float(thrust_max)
        gains = law.gains
        kp = np.sqrt(0.5 * np.asarray(gains.Kp, dtype=float))
        self._kp = kp
        # sigma's coordinates G sigma with G^T G = M / 2: elementwise for a diagonal M, the
        # Cholesky factor of the full M for a coupled one
        self._G = (
            np.diag(np.sqrt(0.5 * np.asarray(params.M_diag, dtype=float)))
            if params.is_diagonal
            else np.sqrt(0.5) * inertia_factor(params)
        )
        m = np.diag(self._G)
        G, G_inv = ca.DM(self._G), ca.DM(np.linalg.inv(self._G))
        lam = np.asarray(gains.Lambda, dtype=float)
        w = ca.SX.sym("w", 6)
        ref0 = ca.SX.sym("ref0", 9)  # eta_d, eta_d_dot, eta_d_ddot at t
        ref1 = ca.SX.sym("ref1", 6)  # eta_d, eta_d_dot at t + delta
        e = w[0:3] / kp
        sigma = w[3:6] / m if params.is_diagonal else G_inv @ w[3:6]
        eta_d, eta_d_dot, eta_d_ddot = ref0[0:3], ref0[3:6], ref0[6:9]
        psi = eta_d[2] + e[2]
        c, s = ca.cos(psi), ca.sin(psi)
        Rt = ca.vertcat(ca.horzcat(c, s, 0), ca.horzcat(-s, c, 0), ca.horzcat(0, 0, 1))
        x = ca.vertcat(eta_d + e, sigma + Rt @ (eta_d_dot - lam * e))
        tau = backstepping_terms(params, gains, x, eta_d, eta_d_dot, eta_d_ddot)[0]
        theta = [ca.DM.zeros(F.size1_in(2))] if F.n_in() > 2 else []  # no disturbance
        X1 = F(x, ca.DM(params.B_pinv) @ tau, *theta)
        _, _, sigma1, _, e1, _ = backstepping_terms(
            params, gains, X1, ref1[0:3], ref1[3:6], ca.DM.zeros(3)
        )
        w1 = ca.vertcat(kp * e1, m * sigma1 if params.is_diagonal else G @ sigma1)
        self._fun = ca.Function(
            "one_step_map", [w, ref0, ref1], [w1, ca.jacobian(w1, w), tau]
        ).expand()
        self._symbols = (w, ref0, ref1, w1)
        self._hessians: ca.Function | None = None
        self._alloc = ThrustAllocator(params.B)

    @staticmethod
    def _args(ref: ReferenceSample) -> tuple[np.ndarray, np.ndarray]:
        r0 = np.concatenate([ref.eta_d[0], ref.eta_d_dot[0], ref.eta_d_ddot[0]])
        r1 = np.concatenate([ref.eta_d[1], ref.eta_d_dot[1]])
        return r0, r1

    def evaluate(self, w: np.ndarray, ref: ReferenceSample) -> tuple[np.ndarray, np.ndarray]:
        """``Z_t(w)`` and ``d Z_t / d w``; ``ref`` holds the reference at ``t`` and
        ``t + delta`` (``reference.evaluate([t, t + delta])``)."""
        w1, J, _ = self._fun(w, *self._args(ref))
        return np.asarray(w1, dtype=float).reshape(-1), np.asarray(J, dtype=float)

    def attained(self, w: np.ndarray, ref: ReferenceSample) -> bool:
        """Whether some thrust within ``thrust_max`` produces ``tau_h`` at ``w``."""
        tau = np.asarray(self._fun(w, *self._args(ref))[2], dtype=float).reshape(-1)
        return self._alloc.attainability_margin(tau, self.thrust_max) <= 0.0

    def error_coordinates(self, e: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """``w`` of the error ``(e, sigma)``."""
        return np.concatenate([self._kp * np.asarray(e), self._G @ np.asarray(sigma)])

    def curvature(self, w: np.ndarray, ref: ReferenceSample) -> float:
        """``sqrt(sum_i ||d^2 Z_i / d w^2||_2^2)`` at ``w``: a bound on the bilinear norm of
        the second derivative, ``|Z''[u, v]| <= curvature |u| |v|`` (built on first use)."""
        if self._hessians is None:
            w_, ref0, ref1, w1 = self._symbols
            blocks = [ca.hessian(w1[i], w_)[0] for i in range(6)]
            self._hessians = ca.Function("one_step_hessians", [w_, ref0, ref1], blocks).expand()
        H = self._hessians(w, *self._args(ref))
        return float(np.sqrt(sum(np.linalg.norm(np.asarray(h, dtype=float), 2) ** 2 for h in H)))

    def error_from_coordinates(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(e, sigma)`` of the coordinates ``w``."""
        w = np.asarray(w, dtype=float)
        return w[0:3] / self._kp, np.linalg.solve(self._G, w[3:6])

    def worst_on_sphere(
        self, ref: ReferenceSample, radius: float, start: np.ndarray | None = None
    ) -> SpherePoint:
        """The largest ``|Z_t(w)|`` found on ``|w| = radius`` (module docstring: exact on the
        linearisation at 0, then :data:`REFINEMENTS` re-linearisations; ``start`` is an
        optional first point, e.g. the worst point of the previous radius)."""
        c0, A0 = self.evaluate(np.zeros(6), ref)
        _, w = trust_region_max(c0, A0, radius)
        points = [w]
        if start is not None and np.linalg.norm(start) > 0.0:
            points.append(start * (radius / np.linalg.norm(start)))
        best_val, best_w = -1.0, w
        for w in points:
            for _ in range(REFINEMENTS + 1):
                w1, J = self.evaluate(w, ref)
                val = float(np.linalg.norm(w1))
                if val > best_val:
                    best_val, best_w = val, w
                _, w = trust_region_max(w1 - J @ w, J, radius)
        return SpherePoint(
            t=float(ref.t[0]),
            W0=float(radius),
            W1=best_val,
            w=best_w,
            attained=self.attained(best_w, ref),
        )

    def sphere_envelope(
        self, reference: Any, delta: float, times: np.ndarray, radii: np.ndarray
    ) -> list[SpherePoint]:
        """:meth:`worst_on_sphere` at every time of ``times`` and radius of ``radii``
        (increasing), each radius started from the previous radius' worst point."""
        out: list[SpherePoint] = []
        for t in times:
            ref = reference.evaluate([float(t), float(t) + delta])
            start: np.ndarray | None = None
            for r in radii:
                p = self.worst_on_sphere(ref, float(r), start)
                start = p.w
                out.append(p)
        return out


@dataclass(frozen=True)
class LinearisedBound:
    """The bound on ``g`` from a second-order expansion of the one-step map at the
    reference (``docs/theory.md`` §7.3), ``Z_t(w) = c_t + A_t w + r``, ``|r| <= H |w|^2 / 2``:
    ``|Z_t(w)| <= max_{|w'| = |w|} |c_t + A_t w'| + curvature |w|^2 / 2``.

    Attributes
    ----------
    A_norm_max : largest ``||A_t||_2`` over the reference times (the linear part's gain)
    floor_max : largest ``|c_t|`` (the zero-order-hold floor at the reference)
    curvature : sampled supremum of :meth:`OneStepMap.curvature` over the ball — the one
        constant that is estimated, not computed
    W_invariant : largest radius ``W <= W_max`` with ``bound(W) + eps <= W`` (0 if none):
        with this bound, ``{V <= W^2}`` is invariant
    curvature_needed : the largest curvature constant with which the bound would still
        show some level invariant, ``max_W 2 (W - linear(W) - eps) / W^2`` (``<= 0``: not
        even the linear part leaves room)
    method : what is exact and what is sampled
    """

    A_norm_max: float
    floor_max: float
    curvature: float
    W_invariant: float
    curvature_needed: float
    method: str = (
        "linear part exact at the reference times (trust-region maximum); the curvature"
        " constant sampled (a lower estimate): a bound only if that constant holds"
    )


def linearised_bound(
    zmap: OneStepMap,
    reference: Any,
    delta: float,
    times: np.ndarray,
    *,
    W_max: float,
    eps: float,
    n_curvature: int = 200,
    seed: int = 0,
) -> LinearisedBound:
    """:class:`LinearisedBound` on ``|w| <= W_max`` at ``times`` (s); ``eps`` is the
    predictor and tolerance term of [T5s] (W units)."""
    rng = np.random.default_rng(seed)
    refs = [reference.evaluate([float(t), float(t) + delta]) for t in times]
    lin = [zmap.evaluate(np.zeros(6), r) for r in refs]
    H = 0.0
    for _ in range(n_curvature):
        w = rng.normal(size=6)
        w *= W_max * rng.uniform() ** (1.0 / 6.0) / np.linalg.norm(w)
        H = max(H, zmap.curvature(w, refs[int(rng.integers(len(refs)))]))
    radii = W_max * np.logspace(-4.0, 0.0, 60)
    linear = np.array([max(trust_region_max(c, A, float(W))[0] for c, A in lin) for W in radii])
    room = radii - linear - eps
    ok = radii[room >= 0.5 * H * radii**2]
    return LinearisedBound(
        A_norm_max=max(float(np.linalg.norm(A, 2)) for _, A in lin),
        floor_max=max(float(np.linalg.norm(c)) for c, _ in lin),
        curvature=H,
        W_invariant=float(ok.max()) if ok.size else 0.0,
        curvature_needed=float(np.max(2.0 * room / radii**2)),
    )


__all__ = [
    "REFINEMENTS",
    "LinearisedBound",
    "OneStepMap",
    "SpherePoint",
    "linearised_bound",
    "trust_region_max",
]
