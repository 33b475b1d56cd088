"""The level sets of the backstepping ``V`` and the sampled estimate of the attainable level.

The backstepping Lyapunov function (Shen et al. 2018) is, in the error coordinates
``e = eta - eta_d`` and ``sigma = R^T s`` (body-frame sliding variable),

    V = 1/2 e^T K_p e + 1/2 sigma^T M sigma .

Where ``tau_h`` is *attainable* — some thrust within the magnitude limit produces it, not
necessarily ``B^+ tau_h`` — the auxiliary thrust ``T_h`` (:mod:`auv_lmpc.allocation`)
produces it and the Lyapunov decrease of the law carries over (``docs/theory.md`` §7).
:class:`BacksteppingLevelSets` maps ``(e, sigma, t)`` to the state and ``tau_h``, and
:meth:`~BacksteppingLevelSets.estimate_level` **estimates** the largest level with ``tau_h``
attainable: random directions in ``(e, sigma)`` (6-D) at reference times spread over the
run, the first unattainable radius along each ray (grid + bisection), then a local
minimisation of ``V`` over the unattainable set (SLSQP) started from the worst rays;
the level is the smallest ``V`` found, times a safety factor, capped below
``1/2 K_p,psi pi^2`` so the set never reaches the heading-wrap discontinuity. It is a
**sampled estimate** (every unattainable point found bounds the true level from above;
nothing bounds it from below). The proven level is :mod:`auv_lmpc.certified_region`'s.

:func:`scenario_level_sets` is the one set-up both ``auv-lmpc roa`` and ``auv-lmpc
certify`` use: the scenario's law, reference and thrust limit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from auv_lmpc.allocation import ThrustAllocator
from auv_lmpc.backstepping import BacksteppingLaw
from auv_lmpc.reference import Reference, ReferenceSample
from auv_lmpc.vehicle import VehicleParams, rotation

VELOCITY_CHOICES = ("sliding", "reference", "rest")
"""Initial-velocity slices of the region (see the module docstring)."""
SAFETY_FACTOR = 0.9
"""``rho`` is the smallest inadmissible level found, times this factor."""


@dataclass(frozen=True)
class LevelSetEstimate:
    """The estimated level ``rho`` and how it was found.

    Attributes
    ----------
    rho : the estimated level (safety factor and heading cap applied; a sampled estimate)
    rho_sampling : smallest unattainable ``V`` found by the ray search
    rho_optimised : smallest unattainable ``V`` found by the local minimisation
    heading_cap : ``1/2 K_p,psi pi^2``
    worst : the ``(e, sigma, t)`` of the smallest unattainable ``V`` found
    """

    rho: float
    rho_sampling: float
    rho_optimised: float
    heading_cap: float
    worst: dict[str, Any]


def inertia_factor(params: VehicleParams) -> np.ndarray:
    """The upper-triangular ``F`` with ``F^T F = M`` (``F = L^T``, ``M = L L^T`` by Cholesky):
    ``sigma^T M sigma = |F sigma|^2``, so ``F sigma`` are the coordinates in which the
    velocity part of a level set ``{V <= rho}`` is a ball. ``diag(sqrt(M_ii))`` for a
    diagonal ``M``; a coupled ``M`` (``x_g != 0``, off-diagonal added mass) gets the full
    factor, never its diagonal.

    Examples
    --------
    >>> from auv_lmpc.vehicle import load_vehicle
    >>> F = inertia_factor(load_vehicle("falcon"))
    >>> [round(float(v), 3) for v in np.diag(F)], bool(np.count_nonzero(F - np.diag(np.diag(F))))
    ([16.84, 24.356, 5.385], False)
    """
    if params.is_diagonal:
        return np.diag(np.sqrt(np.asarray(params.M_diag, dtype=float)))
    return np.linalg.cholesky(np.asarray(params.M, dtype=float)).T


def sigma_reach(params: VehicleParams, rho: float) -> np.ndarray:
    """``max |sigma_i|`` on ``{1/2 sigma^T M sigma <= rho}``: ``sqrt(2 rho (M^-1)_ii)``, the
    half-widths of the ellipsoid's bounding box (``sqrt(2 rho / M_ii)`` only for a diagonal
    ``M``; a coupled ``M`` reaches further, ``(M^-1)_ii >= 1 / M_ii``).

    Examples
    --------
    >>> from auv_lmpc.vehicle import load_vehicle
    >>> p = load_vehicle("falcon")
    >>> bool(np.allclose(sigma_reach(p, 2.0), np.sqrt(4.0 / np.asarray(p.M_diag))))
    True
    """
    return np.sqrt(2.0 * float(rho) * np.diag(np.asarray(params.M_inv, dtype=float)))


class ROAError(ValueError):
    """The scenario has no region of attraction to estimate (e.g. not a dynamic LMPC)."""


def dynamic_lmpc_config(scenario: Any, what: str) -> Any:
    """The scenario's :class:`~auv_lmpc.scenario.LMPCConfig`, or :class:`ROAError` naming
    ``controller.kind`` if it is not the dynamic LMPC (``what`` completes the message)."""
    from auv_lmpc.scenario import LMPCConfig

    config = scenario.controller
    if not isinstance(config, LMPCConfig) or config.kind != "lmpc":
        raise ROAError(
            f"controller.kind: {what} for the dynamic LMPC (kind = 'lmpc'), not {config.kind!r}"
        )
    return config


class BacksteppingLevelSets:
    """``V`` and the allocated auxiliary thrust as functions of ``(e, sigma, t)``.

    Parameters
    ----------
    params
        Nominal vehicle parameters.
    law
        The backstepping law (its gains define ``V``).
    reference
        The reference trajectory.
    thrust_max
        Per-thruster limit (N).
    """

    def __init__(
        self,
        params: VehicleParams,
        law: BacksteppingLaw,
        reference: Reference,
        thrust_max: float,
    ) -> None:
        self.params = params
        self.law = law
        self.reference = reference
        self.thrust_max = float(thrust_max)
        self._Kp = np.asarray(law.gains.Kp, dtype=float)
        self._Lambda = np.asarray(law.gains.Lambda, dtype=float)
        self._M = np.asarray(params.M_diag, dtype=float)
        # a coupled M (x_g, off-diagonal added mass): V and its level sets use the full
        # matrix, sigma = radius F^-1 z with F^T F = M (inertia_factor); a diagonal M
        # keeps the elementwise forms below exactly
        self._M_full = None if params.is_diagonal else np.asarray(params.M, dtype=float)
        self._F = inertia_factor(params)
        self._alloc = ThrustAllocator(params.B)

    # ---------------------------------------------------------------- coordinates
    def V(self, e: np.ndarray, sigma: np.ndarray) -> float:
        """``1/2 e^T K_p e + 1/2 sigma^T M sigma``."""
        if self._M_full is not None:
            return float(0.5 * np.sum(self._Kp * e**2) + 0.5 * sigma @ self._M_full @ sigma)
        return float(0.5 * np.sum(self._Kp * e**2) + 0.5 * np.sum(self._M * sigma**2))

    def state(self, e: np.ndarray, sigma: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """Vehicle state with error ``e`` and body sliding variable ``sigma`` at ``ref[0]``."""
        eta = ref.eta_d[0] + e
        R = np.asarray(rotation(eta[2]), dtype=float)
        eta_r_dot = ref.eta_d_dot[0] - self._Lambda * e
        nu = sigma + R.T @ eta_r_dot
        return np.concatenate([eta, nu])

    def initial_velocity(self, e: np.ndarray, ref: ReferenceSample, velocity: str) -> np.ndarray:
        """``nu_0`` of the slice (see the module docstring for the three choices)."""
        if velocity == "rest":
            return np.zeros(3)
        R = np.asarray(rotation(ref.eta_d[0, 2] + e[2]), dtype=float)
        if velocity == "reference":
            return R.T @ ref.eta_d_dot[0]
        if velocity == "sliding":
            return R.T @ (ref.eta_d_dot[0] - self._Lambda * e)
        raise ValueError(f"velocity must be one of {VELOCITY_CHOICES}, got {velocity!r}")

    def initial_sigma(self, e: np.ndarray, ref: ReferenceSample, velocity: str) -> np.ndarray:
        """``sigma = R^T (R nu_0 - eta_d_dot + Lambda e)`` of the slice's start."""
        R = np.asarray(rotation(ref.eta_d[0, 2] + e[2]), dtype=float)
        nu0 = self.initial_velocity(e, ref, velocity)
        return nu0 - R.T @ (ref.eta_d_dot[0] - self._Lambda * e)

    def thrust_excess(
        self,
        e: np.ndarray,
        sigma: np.ndarray,
        ref: ReferenceSample,
        thrust_max: float | None = None,
    ) -> float:
        """How far (N) ``tau_h`` lies outside the forces some thrust within ``T_max``
        (or ``thrust_max``) produces (:meth:`ThrustAllocator.attainability_margin`):
        ``<= 0`` exactly where ``tau_h`` is attainable, not only by ``B^+ tau_h``."""
        out = self.law.evaluate(self.state(e, sigma, ref), ref, 0)
        limit = self.thrust_max if thrust_max is None else float(thrust_max)
        return self._alloc.attainability_margin(out.tau, limit)

    def point(self, z: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """``(e, sigma)`` on the level ``V = radius^2 / 2`` in unit direction ``z`` (6-D)."""
        e = radius * z[:3] / np.sqrt(self._Kp)
        if self._M_full is not None:
            return e, radius * np.linalg.solve(self._F, z[3:])
        sigma = radius * z[3:] / np.sqrt(self._M)
        return e, sigma

    # ---------------------------------------------------------------- estimate
    def estimate_level(
        self,
        *,
        t_end: float,
        n_directions: int = 200,
        n_times: int = 8,
        n_starts: int = 6,
        rng: np.random.Generator | None = None,
    ) -> LevelSetEstimate:
        """Estimated largest ``rho`` with ``tau_h`` attainable on ``{V <= rho}`` (sampled).

        Parameters
        ----------
        t_end
            Reference times are sampled in ``[0, t_end]`` (s).
        n_directions, n_times
            Rays per time and number of times of the ray search.
        n_starts
            Local minimisations started from the worst rays.
        rng
            Random generator (reproducible estimates).
        """
        rng = rng if rng is not None else np.random.default_rng(0)
        heading_cap = 0.5 * self._Kp[2] * np.pi**2
        r_cap = np.sqrt(2.0 * heading_cap)
        times = np.linspace(0.0, t_end, n_times, endpoint=False)
        found: list[tuple[float, np.ndarray, np.ndarray, float]] = []
        for t in times:
            ref = self.reference.evaluate([t])
            Z = rng.normal(size=(n_directions, 6))
            Z /= np.linalg.norm(Z, axis=1, keepdims=True)
            for z in Z:
                r = self._first_inadmissible_radius(z, ref, r_cap)
                if r is not None:
                    e, sigma = self.point(z, r)
                    found.append((0.5 * r**2, e, sigma, float(t)))
        rho_sampling = min((f[0] for f in found), default=heading_cap)
        rho_opt = rho_sampling
        worst: dict[str, Any] = {}
        if found:
            found.sort(key=lambda f: f[0])
            best = found[0]
            worst = {"e": best[1].tolist(), "sigma": best[2].tolist(), "t": best[3]}
            for V0, e0, s0, t0 in found[:n_starts]:
                res = self._minimise_inadmissible(e0, s0, t0, t_end)
                if res is not None and res[0] < rho_opt:
                    rho_opt = res[0]
                    worst = {"e": res[1].tolist(), "sigma": res[2].tolist(), "t": res[3]}
                del V0
        rho = min(SAFETY_FACTOR * min(rho_sampling, rho_opt), SAFETY_FACTOR * heading_cap)
        return LevelSetEstimate(
            rho=float(rho),
            rho_sampling=float(rho_sampling),
            rho_optimised=float(rho_opt),
            heading_cap=float(heading_cap),
            worst=worst,
        )

    def _first_inadmissible_radius(
        self, z: np.ndarray, ref: ReferenceSample, r_max: float, n_grid: int = 24
    ) -> float | None:
        radii = np.linspace(0.0, r_max, n_grid + 1)[1:]
        lo = 0.0
        for r in radii:
            if self.thrust_excess(*self.point(z, r), ref) > 0.0:
                hi = r
                for _ in range(12):
                    mid = 0.5 * (lo + hi)
                    if self.thrust_excess(*self.point(z, mid), ref) > 0.0:
                        hi = mid
                    else:
                        lo = mid
                return hi
            lo = r
        return None

    def _minimise_inadmissible(
        self, e0: np.ndarray, s0: np.ndarray, t0: float, t_end: float
    ) -> tuple[float, np.ndarray, np.ndarray, float] | None:
        """Minimise ``V`` subject to ``thrust_excess >= 0`` from a boundary point."""

        def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
            return x[:3], x[3:6], float(np.clip(x[6], 0.0, t_end))

        def objective(x: np.ndarray) -> float:
            e, s, _ = unpack(x)
            return self.V(e, s)

        def excess(x: np.ndarray) -> float:
            e, s, t = unpack(x)
            return self.thrust_excess(e, s, self.reference.evaluate([t]))

        x0 = np.concatenate([e0, s0, [t0]])
        # Only levels below the heading cap matter: bound each coordinate by its extent there.
        cap = 0.5 * self._Kp[2] * np.pi**2
        reach = np.concatenate([np.sqrt(2.0 * cap / self._Kp), sigma_reach(self.params, cap)])
        bounds = [(-float(b), float(b)) for b in reach]
        bounds[2] = (-np.pi, np.pi)
        bounds.append((0.0, t_end))
        res = minimize(
            objective,
            x0,
            method="SLSQP",
            bounds=bounds,
            constraints=[{"type": "ineq", "fun": excess}],
            options={"maxiter": 60, "ftol": 1e-8},
        )
        e, s, t = unpack(res.x)
        # Accept only a verified inadmissible point (the answer must satisfy the constraint).
        if not np.all(np.isfinite(res.x)) or excess(res.x) < 0.0:
            return None
        return self.V(e, s), e.copy(), s.copy(), t


def scenario_level_sets(
    scenario: Any, what: str = "the level sets are built"
) -> tuple[Any, BacksteppingLevelSets]:
    """The dynamic-LMPC ``scenario``'s config and its level sets: its backstepping law,
    reference and the per-thruster limit ``T_max`` (the smallest magnitude bound, both
    directions), shared by ``auv-lmpc roa`` and ``auv-lmpc certify``.

    Raises
    ------
    ROAError
        If the controller is not the dynamic LMPC (``what`` completes the message).
    """
    config = dynamic_lmpc_config(scenario, what)
    params = scenario.vehicle_params
    reference = scenario.build_reference()
    limits = config.limits(params)
    law = BacksteppingLaw(params, config.vehicle_gains(params))
    return config, BacksteppingLevelSets(params, law, reference, float(limits.inner_bound.min()))


__all__ = [
    "SAFETY_FACTOR",
    "VELOCITY_CHOICES",
    "BacksteppingLevelSets",
    "LevelSetEstimate",
    "ROAError",
    "dynamic_lmpc_config",
    "inertia_factor",
    "scenario_level_sets",
    "sigma_reach",
]
