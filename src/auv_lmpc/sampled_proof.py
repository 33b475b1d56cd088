"""Theorem [T5s] with its hypotheses [H1] and [H2] *proven* (``docs/theory.md`` §7.3), at
the sampling periods where interval bounds close.

**[H2] through the exact flow.** Hold ``T_h(k)`` (``B T_h = tau_h(t_k, x_k)``, [A3]) over
the sample and let ``y(s) = tau_h(t_k + s, x(s)) - tau_h(t_k, x_k)`` along the plant's exact
flow. The closed loop is the law's own plus ``B T - tau_h = -y``
(:mod:`auv_lmpc.rate_tube`), so

* ``V_dot = V_dot(tau_h) + sigma^T (B T - tau_h) <= -2 gamma V + |F sigma| |F^-T y|``
  ((3.8); ``F^T F = M``, ``|F sigma| <= sqrt(2 V)``), i.e.
  ``W' <= -gamma W + c_s |y|_s / sqrt 2`` with ``|y|_s = max_i s_i |y_i|`` and
  ``c_s = max_{|y|_s <= 1} |F^-T y|`` (:func:`weighted_force_gain`);
* ``y' = r - K y`` (``d tau_h / dt = r + K (B T - tau_h)``), so with ``F0 >= |r|_s`` and
  ``mu >=`` the logarithmic norm of ``-K`` (both proven by interval branch and bound over
  ``[0, t_end] x E_rhobar``, :func:`auv_lmpc.rate_tube.sup_over_level`),
  ``|y(s)|_s <= F0 (e^{mu s} - 1) / mu`` (Gronwall, ``y(0) = 0``).

Hence ``W(t_k + delta, Phi_delta(x_k, T_h)) <= e^{-gamma delta} W_k + c_s F0 I / sqrt 2`` with
``I = int_0^delta e^{-gamma (delta - s)} (e^{mu s} - 1) / mu ds`` (:func:`zoh_integral`), while
the sample stays in ``{V <= rhobar}`` (checked: ``sqrt(rho) + c_s F0 int_0^delta (e^{mu s} - 1) /
mu ds / sqrt 2 <= sqrt(rhobar)``; a first exit would contradict it). With [H1] (the predictor
within ``eps_F`` of the flow, :mod:`auv_lmpc.rk4_error`) this is [H2] on the predictor:
``g(W) = e^{-gamma delta} W + c_s F0(rho_j) I / sqrt 2 + eps_F`` for ``W`` up to ``sqrt(rho_j)``,
``F0`` taken per level ``rho_j`` (:data:`LEVEL_FRACTIONS` of the top level), so ``g`` is
non-decreasing, piecewise affine and upper semicontinuous (the larger piece at each joint).

**[T5s].** With ``eps = eps_F + eps_c`` (``eps_c = sqrt(tol)``, ``tol`` the answer check's
``1e-7 + 1e-5 |d V_next / d T|`` with the row scale proven in :mod:`auv_lmpc.rk4_error`)
the statement of §7.3 follows as there: the level ``rho_j`` is invariant where
``g(sqrt(rho_j)) + eps <= sqrt(rho_j)``, ``V`` cannot rise above the no-rise level, and the
ultimate bound ``g(W*) + eps`` is entered geometrically. :func:`proven_statement` does this
arithmetic; :func:`prove_sampled` runs the bounds for a scenario at a list of periods and
bisects the largest period at which the statement closes.

Examples
--------
>>> zoh_integral(0.0, 0.0, 0.1) >= 0.1**2 / 2       # int_0^delta s ds, bounded from above
True
>>> rates = [LevelRates(rho=1.0, rho_bar=1.1, F0=10.0, mu=1.0)]
>>> s = proven_statement(rates, gamma=1.0, c_s=0.1, delta=0.01, eps_F=1e-4, eps_c=1e-4)
>>> s.closes, round(s.V_invariant, 3), s.W_no_rise < 0.1
(True, 1.0, True)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import product
from typing import Any

import numpy as np

from auv_lmpc.controllers.contraction import sampled_tolerance
from auv_lmpc.guarantees import decay_rate
from auv_lmpc.level_sets import BacksteppingLevelSets
from auv_lmpc.rate_tube import sup_over_level, tube_functions
from auv_lmpc.rk4_error import PredictorErrorBound, predictor_error_bound

LEVEL_FRACTIONS = (1.0, 0.3, 0.1, 0.03, 0.01, 3e-3, 1e-3, 1e-4)
"""Levels ``rho_j`` (fractions of the top level) on which ``F0`` and ``mu`` are bounded."""
SAMPLE_LEVEL_FACTOR = 1.1
"""``rhobar_j / rho_j``: the level the sample is allowed to reach (checked per period)."""
DELTAS = (0.2, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001)
"""Sampling periods (s) of the report."""
QUADRATURE = 4000
"""Points of the right Riemann sums that bound the Gronwall integrals from above."""


def force_weights(params: Any) -> np.ndarray:
    """Weights ``s_i = sqrt(M_11 / M_ii)`` of the force norm ``|y|_s`` (any positive weights
    give a valid bound; these make each component's effect on ``W`` comparable)."""
    m = np.diag(np.asarray(params.M, dtype=float))
    return np.sqrt(m[0] / m)


def weighted_force_gain(params: Any, s: np.ndarray) -> float:
    """``c_s = max |F^-T y|_2`` over ``|y|_s <= 1``: at a corner ``y_i = +-1 / s_i`` (the form
    ``y^T M^-1 y`` is convex).

    Examples
    --------
    >>> from auv_lmpc.vehicle import load_vehicle
    >>> p = load_vehicle("falcon")
    >>> s = force_weights(p)
    >>> bool(abs(weighted_force_gain(p, s) - np.sqrt(3.0 / p.M_diag[0])) < 1e-12)
    True
    """
    M_inv = np.linalg.inv(np.asarray(params.M, dtype=float))
    corners = np.array(list(product((-1.0, 1.0), repeat=3))) / np.asarray(s)[None, :]
    return float(np.sqrt(np.max(np.einsum("ij,jk,ik->i", corners, M_inv, corners))))


def _riemann_upper(fun: Any, delta: float, n: int = QUADRATURE) -> float:
    """Right Riemann sum of a non-negative non-decreasing ``fun`` on ``[0, delta]``: an
    upper bound of its integral."""
    s = delta * np.arange(1, n + 1) / n
    return float(np.sum(fun(s)) * delta / n)


def _growth(mu: float, s: np.ndarray) -> np.ndarray:
    if abs(mu) * float(np.max(s)) < 1e-12:
        return np.asarray(s, dtype=float)
    with np.errstate(over="ignore"):
        return np.asarray(np.expm1(mu * s) / mu)


def zoh_integral(gamma: float, mu: float, delta: float) -> float:
    """Upper bound of ``int_0^delta e^{-gamma (delta - s)} (e^{mu s} - 1) / mu ds`` (the
    integrand is non-negative and non-decreasing in ``s``)."""
    return _riemann_upper(lambda s: np.exp(-gamma * (delta - s)) * _growth(mu, s), delta)


def sample_rise_integral(mu: float, delta: float) -> float:
    """Upper bound of ``int_0^delta (e^{mu s} - 1) / mu ds``: how far ``W`` can rise within the
    sample, per unit of ``c_s F0 / sqrt 2``."""
    return _riemann_upper(lambda s: _growth(mu, s), delta)


@dataclass(frozen=True)
class LevelRates:
    """Proven ``F0 >= |r|_s`` and ``mu >= mu_s(-K)`` on ``[0, t_end] x E_rho_bar``.

    Attributes
    ----------
    rho : the level ``rho_j`` of the piece of ``g``
    rho_bar : the level the bounds hold on (:data:`SAMPLE_LEVEL_FACTOR` ``rho``)
    F0, mu : proven upper bounds
    F0_found, mu_found : the largest values found at points (lower estimates)
    """

    rho: float
    rho_bar: float
    F0: float
    mu: float
    F0_found: float = float("nan")
    mu_found: float = float("nan")

    def as_dict(self) -> dict[str, float]:
        """JSON-ready form."""
        return {
            "rho": self.rho,
            "rho_bar": self.rho_bar,
            "F0_proven": self.F0,
            "F0_found": self.F0_found,
            "mu_proven": self.mu,
            "mu_found": self.mu_found,
        }


def level_rates(
    sets: BacksteppingLevelSets,
    *,
    rho_top: float,
    t_end: float,
    weights: np.ndarray,
    fractions: tuple[float, ...] = LEVEL_FRACTIONS,
    max_boxes: int = 100_000,
    max_seconds: float = 20.0,
) -> list[LevelRates]:
    """:class:`LevelRates` at ``fractions`` of ``rho_top`` (increasing levels)."""
    funcs = tube_functions(sets, weights)
    out: list[LevelRates] = []
    for frac in sorted(fractions):
        rho = float(rho_top * frac)
        rho_bar = SAMPLE_LEVEL_FACTOR * rho
        b = {
            name: sup_over_level(
                funcs,
                sets,
                name,
                rho=rho_bar,
                t_end=t_end,
                max_boxes=max_boxes,
                max_seconds=max_seconds,
            )
            for name in ("F0", "mu")
        }
        out.append(
            LevelRates(
                rho=rho,
                rho_bar=rho_bar,
                F0=float(b["F0"].upper),
                mu=float(b["mu"].upper),
                F0_found=float(b["F0"].lower),
                mu_found=float(b["mu"].lower),
            )
        )
    return out


@dataclass(frozen=True)
class ProvenStatement:
    """[T5s] at one period from proven [H1], [H2] (module docstring).

    Attributes
    ----------
    delta : the sampling period (s)
    eps_predictor, eps_tolerance : [H1] and the answer check's tolerance, W units
    contraction : ``e^{-gamma delta}``, the linear part of ``g``
    offsets : ``g(W) - e^{-gamma delta} W`` per piece ``W <= sqrt(rho_j)`` (the ZOH term
        ``c_s F0 I / sqrt 2`` plus ``eps_F``; a piece whose sample level is not shown takes
        the bound of the larger piece that gives the smallest offset)
    levels : the ``rho_j`` of the pieces
    sample_level_ok : per piece, whether some piece ``rho_i >= rho_j`` whose sample provably
        stays in ``rhobar_i`` bounds it
    V_invariant : the largest ``rho_j`` with ``g(sqrt(rho_j)) + eps <= sqrt(rho_j)`` (and every
        piece up to it valid): ``{V <= V_invariant}`` is invariant (0: none)
    closes : ``V_invariant > 0``
    W_no_rise, V_no_rise : above ``W_no_rise`` ``V`` cannot rise from one sample to the next
    W_ultimate, V_ultimate : the ultimate bound ``g(W_no_rise) + eps`` and its square
    decay_per_sample : ``max (g(W) + eps) / W`` over ``2 W_no_rise <= W <= sqrt(V_invariant)``
    """

    delta: float
    eps_predictor: float
    eps_tolerance: float
    contraction: float
    offsets: list[float]
    levels: list[float]
    sample_level_ok: list[bool]
    V_invariant: float
    closes: bool
    W_no_rise: float
    V_no_rise: float
    W_ultimate: float
    V_ultimate: float
    decay_per_sample: float
    extra: dict[str, Any] = field(default_factory=dict)

    def g(self, W: float) -> float:
        """The proven ``g(W)`` (``inf`` beyond the top piece or on a piece whose sample
        level is not shown)."""
        for rho, off, ok in zip(self.levels, self.offsets, self.sample_level_ok, strict=True):
            if np.sqrt(rho) * (1.0 + 1e-12) >= W:
                return self.contraction * W + off if ok else float("inf")
        return float("inf")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        out = {
            k: getattr(self, k)
            for k in (
                "delta",
                "eps_predictor",
                "eps_tolerance",
                "contraction",
                "offsets",
                "levels",
                "sample_level_ok",
                "V_invariant",
                "closes",
                "W_no_rise",
                "V_no_rise",
                "W_ultimate",
                "V_ultimate",
                "decay_per_sample",
            )
        }
        out["g_at"] = {f"{np.sqrt(r):.4g}": self.g(float(np.sqrt(r))) for r in self.levels}
        out.update(self.extra)
        return out


def proven_statement(
    rates: list[LevelRates],
    *,
    gamma: float,
    c_s: float,
    delta: float,
    eps_F: float | list[float],
    eps_c: float,
) -> ProvenStatement:
    """The arithmetic of [T5s] on the piecewise affine ``g`` (module docstring).

    ``eps_F`` is [H1] on the whole top level, or one value per piece (per level ``rho_j``,
    increasing): the predictor error at a state of ``{V <= rho_j}``.
    """
    order = np.argsort([r.rho for r in rates])
    rates = [rates[i] for i in order]
    eps_arr = np.broadcast_to(np.asarray(eps_F, dtype=float), (len(rates),))
    eps_list = [float(eps_arr[i]) for i in order]
    lam = float(np.exp(-gamma * delta))
    offsets, ok = [], []
    for r, eF in zip(rates, eps_list, strict=True):
        zoh = c_s * r.F0 * zoh_integral(gamma, r.mu, delta) / np.sqrt(2.0)
        offsets.append(float(zoh + eF))
        rise = c_s * r.F0 * sample_rise_integral(r.mu, delta) / np.sqrt(2.0)
        ok.append(bool(np.sqrt(r.rho) + rise <= np.sqrt(r.rho_bar) and np.isfinite(zoh)))
    tops = [np.sqrt(r.rho) for r in rates]
    # a_j: the whole offset g + eps on the closed piece [top_{j-1}, top_j]; a piece whose own
    # sample level is not shown borrows the bound of a larger valid piece (its ball is in that
    # level too), the smallest such: non-decreasing in j
    a_own = [
        off + eF + eps_c if k else np.inf for off, eF, k in zip(offsets, eps_list, ok, strict=True)
    ]
    src = [min(range(j, len(rates)), key=lambda i: a_own[i]) for j in range(len(rates))]
    a = [float(a_own[i]) for i in src]
    offsets = [float(offsets[i]) if np.isfinite(a_own[i]) else np.inf for i in src]
    eps_list = [eps_list[i] for i in src]
    ok = [bool(np.isfinite(v)) for v in a]
    V_inv = 0.0
    n_top = -1
    for j in range(len(rates)):
        if ok[j] and lam * tops[j] + a[j] <= tops[j]:
            V_inv, n_top = float(rates[j].rho), j
    if n_top < 0:
        nan = float("nan")
        return ProvenStatement(
            delta, eps_list[-1], eps_c, lam, offsets, [r.rho for r in rates], ok, 0.0, False,
            nan, nan, nan, nan, nan, {"eps_predictor_levels": eps_list},
        )  # fmt: skip
    # no-rise level: the largest W <= top with g(W) + eps >= W
    W_nr = 0.0
    for j in range(n_top + 1):
        lo = tops[j - 1] if j else 0.0
        hat = a[j] / (1.0 - lam)
        if hat >= lo:
            W_nr = max(W_nr, min(tops[j], hat))
    # the ultimate bound: g(W_nr) + eps with the larger piece at a joint
    pieces = [j for j in range(n_top + 1) if (tops[j - 1] if j else 0.0) <= W_nr <= tops[j]]
    W_u = lam * W_nr + max(a[j] for j in pieces)
    decay = 0.0
    for j in range(n_top + 1):
        lo = max(tops[j - 1] if j else 0.0, 2.0 * W_nr)
        if lo <= tops[j] and lo > 0.0:
            decay = max(decay, lam + a[j] / lo)
    return ProvenStatement(
        delta=float(delta),
        eps_predictor=eps_list[-1],
        eps_tolerance=float(eps_c),
        contraction=lam,
        offsets=offsets,
        levels=[r.rho for r in rates],
        sample_level_ok=ok,
        V_invariant=V_inv,
        closes=True,
        W_no_rise=float(W_nr),
        V_no_rise=float(W_nr**2),
        W_ultimate=float(W_u),
        V_ultimate=float(W_u**2),
        decay_per_sample=float(decay) if decay > 0.0 else float("nan"),
        extra={"eps_predictor_levels": eps_list},
    )


def tolerance_term(row_scale: float) -> float:
    """``eps_c = sqrt(SAMPLED_TOL_ABS + SAMPLED_TOL_REL |d V_next / d T|)`` (W units)."""
    return float(np.sqrt(sampled_tolerance(row_scale)))


@dataclass(frozen=True)
class ProofSettings:
    """Effort of :func:`prove_sampled`.

    Attributes
    ----------
    rate_boxes, rate_seconds : branch-and-bound budget of each ``F0`` / ``mu`` bound
    error_boxes, error_seconds : budget of each [H1] bound
    bisections : bisection steps between the last period that closes and the next
    deltas : periods of the report (s)
    error_refs : periods (s) at which [H1] is also bounded per level ``rho_j`` (scaled by
        ``(delta / ref)^3`` to every shorter period)
    fractions : levels of the pieces of ``g`` (of the top level)
    """

    rate_boxes: int = 100_000
    rate_seconds: float = 15.0
    error_boxes: int = 50_000
    error_seconds: float = 10.0
    bisections: int = 4
    deltas: tuple[float, ...] = DELTAS
    error_refs: tuple[float, ...] = (0.01, 0.005, 0.002)
    fractions: tuple[float, ...] = LEVEL_FRACTIONS


def prove_sampled(
    sets: BacksteppingLevelSets,
    *,
    rho_top: float,
    t_end: float,
    settings: ProofSettings | None = None,
    substeps: Any = None,
) -> dict[str, Any]:
    """[T5s] proven on ``{V <= rho_top}`` and its sub-levels at each period of
    ``settings.deltas``, and the largest period (bisected) at which it closes.

    ``substeps(delta)`` gives the predictor's RK4 substeps at ``delta`` (default 1).
    """
    settings = settings or ProofSettings()
    params = sets.params
    gamma = decay_rate(params, sets.law.gains)
    s = force_weights(params)
    c_s = weighted_force_gain(params, s)
    rates = level_rates(
        sets,
        rho_top=rho_top,
        t_end=t_end,
        weights=s,
        fractions=settings.fractions,
        max_boxes=settings.rate_boxes,
        max_seconds=settings.rate_seconds,
    )
    cache: dict[float, tuple[ProvenStatement, PredictorErrorBound]] = {}
    per_level: dict[tuple[int, float], float] = {}

    def h1(rho: float, delta: float, n: int) -> PredictorErrorBound:
        return predictor_error_bound(
            sets,
            rho=rho,
            delta=delta,
            t_end=t_end,
            substeps=n,
            max_boxes=settings.error_boxes,
            max_seconds=settings.error_seconds,
        )

    def level_eps(delta: float, top: float) -> list[float]:
        """[H1] per piece: the top level's bound at ``delta``, or a level's own bound at a
        reference period ``ref >= delta`` scaled by ``(delta / ref)^3`` (the enclosure for
        ``ref`` holds for ``delta`` too, and the remainder bound is ``h^3`` times its
        magnitudes), whichever is smaller."""
        out = []
        for j, r in enumerate(rates):
            best = top
            for ref in settings.error_refs:
                if ref >= delta:
                    if (j, ref) not in per_level:
                        per_level[(j, ref)] = h1(r.rho, ref, 1).eps_predictor
                    best = min(best, (delta / ref) ** 3 * per_level[(j, ref)])
            out.append(best)
        return out

    def at(delta: float) -> tuple[ProvenStatement, PredictorErrorBound]:
        if delta not in cache:
            n = 1 if substeps is None else int(substeps(delta))
            top = h1(rho_top, delta, n)
            eps = level_eps(delta, top.eps_predictor) if n == 1 else top.eps_predictor
            st = proven_statement(
                rates,
                gamma=gamma,
                c_s=c_s,
                delta=delta,
                eps_F=eps,
                eps_c=tolerance_term(top.row_scale),
            )
            cache[delta] = (st, top)
        return cache[delta]

    # The route's own ceiling: with F0, mu at the values found at points (lower estimates of
    # the suprema) and no predictor error, does the arithmetic close? Where not, no budget
    # of this proof can make it close.
    found = [
        LevelRates(r.rho, r.rho_bar, r.F0_found, r.mu_found, r.F0_found, r.mu_found) for r in rates
    ]
    rows = []
    for d in settings.deltas:
        st, top = at(float(d))
        ceiling = proven_statement(
            found, gamma=gamma, c_s=c_s, delta=float(d), eps_F=0.0, eps_c=0.0
        )
        rows.append(
            {
                **st.as_dict(),
                "H1": top.as_dict(),
                "closes_with_found_values_and_no_predictor_error": ceiling.closes,
            }
        )
    closing = sorted(float(d) for d in settings.deltas if at(float(d))[0].closes)
    largest = max(closing) if closing else None
    if largest is not None:
        above = [float(d) for d in settings.deltas if float(d) > largest]
        if above:
            good, bad = largest, min(above)
            for _ in range(settings.bisections):
                mid = float(np.sqrt(good * bad))
                if at(mid)[0].closes:
                    good = mid
                else:
                    bad = mid
            largest = good
    return {
        "theorem": "docs/theory.md section 7.3, [T5s] with [H1] and [H2] proven",
        "rho_top": float(rho_top),
        "gamma_per_s": gamma,
        "force_weights": s.tolist(),
        "force_gain_c_s": c_s,
        "levels": [r.as_dict() for r in rates],
        "rows": rows,
        "largest_delta_that_closes_s": largest,
        "largest_delta_statement": None if largest is None else at(largest)[0].as_dict(),
        "method": "proof: [H2] by a Gronwall bound of the held thrust's offset from the law"
        " along the exact flow (interval branch and bound of the law's rate), [H1] by"
        " interval Taylor remainders of RK4 and the flow; round-to-nearest arithmetic with"
        " widening (docs/theory.md section 7.4 caveat)",
    }


__all__ = [
    "DELTAS",
    "LEVEL_FRACTIONS",
    "QUADRATURE",
    "SAMPLE_LEVEL_FACTOR",
    "LevelRates",
    "ProofSettings",
    "ProvenStatement",
    "force_weights",
    "level_rates",
    "proven_statement",
    "prove_sampled",
    "sample_rise_integral",
    "tolerance_term",
    "weighted_force_gain",
    "zoh_integral",
]
