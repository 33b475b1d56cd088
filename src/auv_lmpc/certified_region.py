"""The certified attainable level of a dynamic-LMPC scenario (``docs/theory.md`` §7.4).

:func:`backstepping_family` writes the facet functionals ``n_j^T tau_h`` of the
attainable zonotope as the :class:`~auv_lmpc.roa_certificate.QuadraticFamily` of
:mod:`auv_lmpc.roa_certificate`: the state is parametrised by ``(t, e_3, w)`` with
``R = R(psi_d(t) + e_3)`` built from the reference curve's velocity (``cos psi_d =
x_d' / u_d``, no ``atan2``), ``nu = sigma + R^T (eta_d_dot - Lambda e)``, and ``tau_h`` from
:func:`auv_lmpc.backstepping.law_terms` — the law's own equations, so the certificate
and the controller share one source. For a coupled inertia the velocity coordinates are
``xi = F sigma`` (``F^T F = M``, :func:`~auv_lmpc.level_sets.inertia_factor`), so that
``1/2 sigma^T M sigma = 1/2 |xi|^2`` and the slices are balls again; counterexamples are
reported in ``sigma``. Counterexamples are checked with
:meth:`~auv_lmpc.level_sets.BacksteppingLevelSets.thrust_excess` (the law evaluated
numerically, heading wrapped, and the allocator's margin): an independent path.

:func:`certify_region` runs the branch and bound for the level sets of a scenario.

Examples
--------
>>> from auv_lmpc.scenario import load_scenario
>>> from auv_lmpc.level_sets import scenario_level_sets
>>> _, sets = scenario_level_sets(load_scenario("case1"), "the level is certified")
>>> lv = certify_region(sets, t_end=1.0, tol=0.3, max_boxes=100)  # a tiny budget
>>> lv.rho_cert <= lv.rho_upper, lv.counterexample.margin > 0.0, lv.status
(True, True, 'budget')
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import casadi as ca
import numpy as np

from auv_lmpc.backstepping import law_terms
from auv_lmpc.feasibility import zonotope_normals
from auv_lmpc.level_sets import BacksteppingLevelSets, inertia_factor
from auv_lmpc.reference import ReferenceCurveError, ReferenceSample
from auv_lmpc.roa_certificate import (
    CertificateError,
    CertifiedLevel,
    Counterexample,
    QuadraticFamily,
    certify_level,
    family_from_expressions,
    replace_fabs,
)
from auv_lmpc.vehicle import VehicleParams

CERTIFICATE_CELL_SECONDS = 1.0
"""Default length (s) of the certificate's initial time cells (``--certificate-cell-seconds``)."""
CERTIFICATE_HEADING_CELLS = 8
"""Default number of its initial heading-error cells over ``[-pi, pi]``
(``--certificate-heading-cells``)."""


def parametrised_tau_h(sets: BacksteppingLevelSets) -> tuple[ca.SX, ...]:
    """``(t, e_3, w, tau_h, R, nu, e)``: the symbols, ``tau_h`` as an SX expression of them
    with ``R = R(psi_d(t) + e_3)`` from the curve's velocity (module docstring), and the
    rotation, body velocity and error it is built from.

    Raises
    ------
    CertificateError
        If the reference is not an SX expression of ``t``.
    """
    params, law = sets.params, sets.law
    t, e3 = ca.SX.sym("t"), ca.SX.sym("e3")
    w = ca.SX.sym("w", 5)
    try:
        ex = sets.reference.expressions(t)
    except ReferenceCurveError as err:
        raise CertificateError(str(err)) from err
    cd, sd = ex["x_dot"] / ex["u_d"], ex["y_dot"] / ex["u_d"]
    c = cd * ca.cos(e3) - sd * ca.sin(e3)
    s = sd * ca.cos(e3) + cd * ca.sin(e3)
    R = ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
    e = ca.vertcat(w[0], w[1], e3)
    eta_d_dot = ca.vertcat(ex["x_dot"], ex["y_dot"], ex["r_d"])
    eta_d_ddot = ca.vertcat(ex["x_ddot"], ex["y_ddot"], ex["r_d_dot"])
    Lam = np.diag(law.gains.Lambda)
    nu = w[2:5] + R.T @ (eta_d_dot - Lam @ e)
    tau = law_terms(params, law.gains, R, nu, e, eta_d_dot, eta_d_ddot)[0]
    return t, e3, w, tau, R, nu, e


def backstepping_family(
    sets: BacksteppingLevelSets, *, t_end: float, thrust_max: float | None = None
) -> QuadraticFamily:
    """The facet functionals of ``tau_h`` for ``sets`` over ``[0, t_end]`` (module docstring).

    ``thrust_max`` overrides the level sets' limit (N; tests use it to plant a bug).

    Raises
    ------
    CertificateError
        If the reference is not an SX expression of ``t``.
    """
    params, law = sets.params, sets.law
    T_max = sets.thrust_max if thrust_max is None else float(thrust_max)
    t, e3, w, tau = parametrised_tau_h(sets)[:4]
    kp = np.asarray(law.gains.Kp[:2], dtype=float)
    F_inv = np.linalg.inv(inertia_factor(params))
    if params.is_diagonal:
        scale = np.concatenate([kp, np.asarray(params.M_diag)])
    else:  # w = (e_1, e_2, xi) with sigma = F^-1 xi: V's velocity part is 1/2 |xi|^2
        xi = ca.SX.sym("xi", 5)
        tau = ca.substitute(tau, w, ca.vertcat(xi[0:2], ca.DM(F_inv) @ xi[2:5]))
        w = xi
        scale = np.concatenate([kp, np.ones(3)])
    raw = ca.Function("tau_h", [t, e3, w], [tau])
    (tau_p,), p, abs_args = replace_fabs(raw, [t, e3, w])
    normals = zonotope_normals(params.B)
    normals = normals[: normals.shape[0] // 2]  # the other half is the negatives
    support = T_max * np.abs(normals @ params.B).sum(axis=1)
    functionals = [ca.dot(ca.DM(n), tau_p) for n in normals]
    k3 = float(law.gains.Kp[2])

    def margin(tt: float, e_3: float, ww: np.ndarray) -> float:
        ref = sets.reference.evaluate([tt])
        e_ = np.array([ww[0], ww[1], e_3])
        return _excess(sets, e_, _sigma(params, F_inv, ww), ref, T_max)

    return family_from_expressions(
        functionals,
        t=t,
        e3=e3,
        w=w,
        bounds=support,
        scale=scale,
        k3=k3,
        t_end=t_end,
        cap=0.5 * k3 * np.pi**2,
        p=p,
        abs_args=abs_args,
        margin=margin,
    )


def _sigma(params: VehicleParams, F_inv: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``sigma`` of the family's coordinates ``w`` (``F^-1 xi`` for a coupled inertia)."""
    w = np.asarray(w, dtype=float)
    return w[2:5] if params.is_diagonal else F_inv @ w[2:5]


def _excess(
    sets: BacksteppingLevelSets,
    e: np.ndarray,
    sigma: np.ndarray,
    ref: ReferenceSample,
    T_max: float,
) -> float:
    return sets.thrust_excess(e, sigma, ref, thrust_max=T_max)


def certify_region(
    sets: BacksteppingLevelSets,
    *,
    t_end: float,
    tol: float = 0.02,
    max_boxes: int = 40_000,
    max_seconds: float = 120.0,
    known: list[dict[str, object]] | None = None,
    thrust_max: float | None = None,
    on_progress: Callable[[float, float, int], None] | None = None,
    t_cell: float = CERTIFICATE_CELL_SECONDS,
    n_e3: int = CERTIFICATE_HEADING_CELLS,
) -> CertifiedLevel:
    """Certified level of ``sets`` for every time in ``[0, t_end]``.

    Parameters
    ----------
    sets
        The scenario's level sets.
    t_end
        Last reference time covered (s); the seed's references are periodic, so a run's
        duration of at least a period covers every time.
    tol, max_boxes, max_seconds
        Branch-and-bound target gap and budget (:func:`~auv_lmpc.roa_certificate.certify_level`).
    known
        Unattainable points from the sampled estimate (``{"e", "sigma", "t"}``); each is
        re-checked and used as an upper bound if it holds.
    thrust_max
        Override of ``T_max`` (N).
    on_progress
        Callback ``(rho_cert, rho_upper, boxes)``.
    t_cell, n_e3
        Initial partition: cells of ``t_cell`` seconds times ``n_e3`` heading-error cells.
    """
    fam = backstepping_family(sets, t_end=t_end, thrust_max=thrust_max)
    T_max = sets.thrust_max if thrust_max is None else float(thrust_max)
    params = sets.params
    F = inertia_factor(params)
    points: list[Counterexample] = []
    for k in known or []:
        e = np.asarray(k["e"], dtype=float)
        sigma = np.asarray(k["sigma"], dtype=float)
        tk = float(k["t"])  # type: ignore[arg-type]
        m = _excess(sets, e, sigma, sets.reference.evaluate([tk]), T_max)
        if m > 0.0 and abs(e[2]) < np.pi:
            w = np.concatenate([e[:2], sigma if params.is_diagonal else F @ sigma])
            points.append(
                Counterexample(sets.V(e, sigma), tk, float(e[2]), w, m, "sampled estimate")
            )
    level = certify_level(
        fam,
        tol=tol,
        max_boxes=max_boxes,
        max_seconds=max_seconds,
        known=points,
        on_progress=on_progress,
        t_cell=t_cell,
        n_e3=n_e3,
    )
    cex = level.counterexample
    if cex is None or params.is_diagonal:
        return level
    # report the counterexample in sigma, as the level sets and roa.json do
    w = np.concatenate([cex.w[:2], _sigma(params, np.linalg.inv(F), cex.w)])
    return replace(level, counterexample=replace(cex, w=w))


__all__ = [
    "CERTIFICATE_CELL_SECONDS",
    "CERTIFICATE_HEADING_CELLS",
    "CertificateError",
    "backstepping_family",
    "certify_region",
    "parametrised_tau_h",
]
