"""Region of attraction of the dynamic LMPC: a sublevel set of the backstepping ``V``.

``V = 1/2 e^T K_p e + 1/2 sigma^T M sigma`` (:mod:`auv_lmpc.level_sets`). Where ``tau_h``
is attainable the Lyapunov decrease of the law carries over to the LMPC
(``docs/theory.md`` §7). This module

1. finds two levels: the **certified** ``rho_cert`` (:mod:`auv_lmpc.certified_region`: a
   branch-and-bound proof that ``tau_h`` is attainable on all of ``{V <= rho_cert}`` at
   every time of the run) and the **sampled estimate**
   (:meth:`~auv_lmpc.level_sets.BacksteppingLevelSets.estimate_level`, an upper-side
   guess, never called certified); the region drawn and checked is the certified one
   unless ``level = "estimate"`` is asked for;
2. checks it by closed-loop simulation from sampled initial position errors at the
   scenario's initial heading, inside and outside ``{V(0, x_0) <= rho}``. The initial
   velocity is a choice (``velocity``):

   * ``"sliding"`` (default): ``nu_0 = nu_r = R^T (eta_d_dot - Lambda e)``, the
     backstepping's reference velocity, so ``s = 0`` and ``V = 1/2 e^T K_p e``: the
     error is one of pose only and the region is a disc in the position-error plane;
   * ``"reference"``: the reference's earth-frame velocity, ``R(psi_0) nu_0 = eta_d_dot``
     (``nu_0 = nu_d(0)`` at zero heading error), so ``s = Lambda e``;
   * ``"rest"``: ``nu_0 = 0`` as in the seed's cases. Then ``s = Lambda e - eta_d_dot``;
     at the position error ``e = Lambda^{-1} eta_d_dot(0)`` it vanishes and
     ``V = 1/2 e^T K_p e`` (0.25 for Case 1 with the MPC4AMVs gains, inside the level),
     so some starts from rest do lie inside; the seed's own starts do not.

Starts outside the region are drawn in the square of half-width twice the region's
extent (at least 0.5 m): with the ``"sliding"`` slice a larger error means a larger
initial speed, and beyond that box it exceeds the Falcon's top speed.

Neither level includes the rate limit: the first moves from rest may clip ``T_h`` to the
rate box, which the simulation check covers (``docs/theory.md`` §7.5).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, cast

import numpy as np

from auv_lmpc.backstepping import wrap_angle
from auv_lmpc.certified_region import CERTIFICATE_CELL_SECONDS, CERTIFICATE_HEADING_CELLS
from auv_lmpc.controllers.base import Controller
from auv_lmpc.level_sets import (
    SAFETY_FACTOR,
    VELOCITY_CHOICES,
    BacksteppingLevelSets,
    LevelSetEstimate,
    ROAError,
    scenario_level_sets,
)
from auv_lmpc.metrics import CONVERGENCE_RADIUS
from auv_lmpc.plant import Plant
from auv_lmpc.reference import Reference, ReferenceSample, feedforward_thrust
from auv_lmpc.roa_certificate import CertificateError, CertifiedLevel
from auv_lmpc.simulation import simulate


@dataclass(frozen=True)
class StartOutcome:
    """One simulated start: initial position error, its ``V``, and the outcome."""

    e_x: float
    e_y: float
    V0: float
    inside: bool
    converged: bool
    final_error: float
    fallbacks: int


@dataclass(frozen=True)
class RegionOfAttraction:
    """The estimated region and its simulation check."""

    level: LevelSetEstimate
    heading_error0: float
    velocity: str
    extent: float
    outcomes: list[StartOutcome] = field(default_factory=list)
    sets: BacksteppingLevelSets | None = None
    half_width: float = 0.5
    certified: CertifiedLevel | None = None
    certificate_note: str | None = None

    def fraction_converged(self, inside: bool) -> float | None:
        """Fraction of starts inside (or outside) the estimated region that converged."""
        sel = [o for o in self.outcomes if o.inside is inside]
        return None if not sel else sum(o.converged for o in sel) / len(sel)

    def certified_starts(self) -> tuple[int, int]:
        """Starts with ``V0`` inside the certified level and how many of them converged."""
        if self.certified is None:
            return 0, 0
        sel = [o for o in self.outcomes if self.certified.rho_cert >= o.V0]
        return len(sel), sum(o.converged for o in sel)


def initial_level(
    sets: BacksteppingLevelSets,
    ref0: ReferenceSample,
    e_x: float,
    e_y: float,
    e_psi: float,
    velocity: str = "sliding",
) -> float:
    """``V(0, x_0)`` of a start with position error ``(e_x, e_y)``, heading error ``e_psi``
    and the slice's initial velocity."""
    e = np.array([e_x, e_y, e_psi])
    return sets.V(e, sets.initial_sigma(e, ref0, velocity))


def sample_starts(
    sets: BacksteppingLevelSets,
    ref0: ReferenceSample,
    e_psi: float,
    rho: float,
    *,
    n_samples: int,
    half_width: float,
    rng: np.random.Generator,
    velocity: str = "sliding",
) -> list[tuple[float, float, float, bool]]:
    """``n_samples`` position errors in ``[-half_width, half_width]^2``: half inside the
    region (rejection sampling), half outside; all outside if the region is empty.
    Returns ``(e_x, e_y, V0, inside)``."""
    want_in = n_samples // 2 + n_samples % 2
    want_out = n_samples - want_in
    inside: list[tuple[float, float, float, bool]] = []
    outside: list[tuple[float, float, float, bool]] = []
    for _ in range(200 * max(n_samples, 1)):
        if len(inside) >= want_in and len(outside) >= want_out:
            break
        ex, ey = rng.uniform(-half_width, half_width, size=2)
        V0 = initial_level(sets, ref0, ex, ey, e_psi, velocity)
        if rho >= V0 and len(inside) < want_in:
            inside.append((float(ex), float(ey), V0, True))
        elif rho < V0 and len(outside) < want_out:
            outside.append((float(ex), float(ey), V0, False))
    if len(inside) < want_in:  # an empty (or tiny) region: spend the rest outside
        for _ in range(200 * max(n_samples, 1)):
            if len(inside) + len(outside) >= n_samples:
                break
            ex, ey = rng.uniform(-half_width, half_width, size=2)
            lv = initial_level(sets, ref0, ex, ey, e_psi, velocity)
            if lv > rho:
                outside.append((float(ex), float(ey), lv, False))
    return inside + outside


def region_extent(
    sets: BacksteppingLevelSets,
    ref0: ReferenceSample,
    e_psi: float,
    rho: float,
    *,
    r_max: float = 5.0,
    velocity: str = "sliding",
) -> float:
    """Largest position-error norm inside ``{V(0, x_0) <= rho}`` along 72 rays (m);
    ``0`` if the slice's region is empty."""
    best = 0.0
    for ang in np.linspace(0.0, 2 * np.pi, 72, endpoint=False):
        d = np.array([np.cos(ang), np.sin(ang)])
        radii = np.linspace(0.0, r_max, 1001)
        vals = [
            initial_level(sets, ref0, float(r * d[0]), float(r * d[1]), e_psi, velocity)
            for r in radii
        ]
        ok = np.nonzero(np.asarray(vals) <= rho)[0]
        if ok.size:
            best = max(best, float(radii[ok.max()]))
    return best


def check_by_simulation(
    starts: list[tuple[float, float, float, bool]],
    *,
    plant: Plant,
    controller: Controller,
    reference: Reference,
    sets: BacksteppingLevelSets,
    psi0: float,
    duration: float,
    velocity: str = "sliding",
    on_start: Callable[[int, int], None] | None = None,
) -> list[StartOutcome]:
    """Simulate from each start (heading ``psi0``, the slice's velocity) and classify it
    as converged when the final position error is below 5 cm.

    The thrust before ``t = 0`` (the rate limit's start) is the clipped feed-forward
    thrust of the reference for a moving start, zero for a start at rest.
    """
    ref0 = reference.evaluate([0.0])
    out: list[StartOutcome] = []
    T_max = sets.thrust_max
    if velocity == "rest":
        command0 = np.zeros(sets.params.n_thrusters)
    else:
        command0 = np.clip(feedforward_thrust(sets.params, ref0)[0], -T_max, T_max)
    e_psi = float(wrap_angle(psi0 - ref0.eta_d[0, 2]))
    for k, (ex, ey, V0, inside) in enumerate(starts):
        nu0 = sets.initial_velocity(np.array([ex, ey, e_psi]), ref0, velocity)
        state0 = np.array([ref0.eta_d[0, 0] + ex, ref0.eta_d[0, 1] + ey, psi0, *nu0])
        res = simulate(
            plant, controller, reference, state0=state0, duration=duration, command0=command0
        )
        err = res.position_error
        # a start the plant could not integrate to the end (it diverged) did not converge
        final = float(err[-1]) if res.completed and np.all(np.isfinite(err)) else float("inf")
        out.append(
            StartOutcome(
                e_x=ex,
                e_y=ey,
                V0=V0,
                inside=inside,
                converged=final < CONVERGENCE_RADIUS,
                final_error=final,
                fallbacks=res.fallback_count,
            )
        )
        if on_start is not None:
            on_start(k + 1, len(starts))
    return out


def heading_error0(reference: Reference, psi0: float) -> float:
    """Initial heading error ``psi0 - psi_d(0)``, wrapped (rad)."""
    return float(wrap_angle(psi0 - reference.evaluate([0.0]).eta_d[0, 2]))


MAX_HEADING_CELLS = 4096
"""The largest initial heading grid accepted (each cell is bounded at least once)."""


class CertificateEffort(Protocol):
    """The effort settings that ``roa`` and ``certify`` share (level search and certificate)."""

    @property
    def n_directions(self) -> int: ...
    @property
    def certificate_seconds(self) -> float: ...
    @property
    def certificate_tol(self) -> float: ...
    @property
    def certificate_boxes(self) -> int: ...
    @property
    def certificate_cell_seconds(self) -> float: ...
    @property
    def certificate_heading_cells(self) -> int: ...


def check_certificate_budget(settings: CertificateEffort) -> None:
    """Refuse a certificate budget that ``roa`` or ``certify`` cannot use, naming the option.

    Raises
    ------
    ROAError
        If the box budget is below 1, the time budget is negative or not finite, the
        target gap does not lie strictly between 0 and 1, or the initial grid is not a
        positive cell length with at least one heading cell.
    """
    if settings.certificate_boxes < 1:
        raise ROAError("--certificate-boxes must be at least 1")
    cell = settings.certificate_cell_seconds
    if not np.isfinite(cell) or cell <= 0:
        raise ROAError(
            f"--certificate-cell-seconds must be a positive number of seconds, got {cell}"
        )
    if not 1 <= settings.certificate_heading_cells <= MAX_HEADING_CELLS:
        raise ROAError(
            f"--certificate-heading-cells must be an integer in [1, {MAX_HEADING_CELLS}],"
            f" got {settings.certificate_heading_cells}"
        )
    if not np.isfinite(settings.certificate_seconds) or settings.certificate_seconds < 0:
        raise ROAError("--certificate-seconds must be a number of seconds >= 0")
    if not 0.0 < settings.certificate_tol < 1.0:
        raise ROAError("--certificate-tol must lie strictly between 0 and 1")


@dataclass(frozen=True)
class ROASettings:
    """How the region is estimated and checked.

    Attributes
    ----------
    samples : simulated starts (half inside the region, half outside)
    duration : closed-loop duration of each check (s)
    velocity : initial velocity of the slice: ``"sliding"``, ``"reference"`` or ``"rest"``
    n_directions, n_times, n_starts : effort of the level search
    seed : random seed (directions and starts)
    certificate_seconds : wall-time budget of the certified level (``0``: not computed)
    certificate_tol : target gap of the certificate to its smallest counterexample
    certificate_boxes : box budget of the certificate (deterministic, unlike the time)
    certificate_cell_seconds, certificate_heading_cells : its initial grid, cells of that
        many seconds times that many heading-error cells
    """

    samples: int = 24
    duration: float = 15.0
    velocity: str = "sliding"
    n_directions: int = 200
    n_times: int = 8
    n_starts: int = 6
    seed: int = 0
    certificate_seconds: float = 120.0
    certificate_tol: float = 0.02
    certificate_boxes: int = 60_000
    certificate_cell_seconds: float = CERTIFICATE_CELL_SECONDS
    certificate_heading_cells: int = CERTIFICATE_HEADING_CELLS

    def __post_init__(self) -> None:
        check_certificate_budget(self)
        if self.samples < 0:
            raise ROAError("--samples must be >= 0")
        if not np.isfinite(self.duration) or self.duration <= 0:
            raise ROAError("--duration must be a positive number of seconds")
        if self.velocity not in VELOCITY_CHOICES:
            raise ROAError(
                f"--velocity must be one of {', '.join(VELOCITY_CHOICES)}, got {self.velocity!r}"
            )


def estimate_region(
    scenario: Any,
    settings: ROASettings | None = None,
    *,
    on_start: Callable[[int, int], None] | None = None,
) -> RegionOfAttraction:
    """Estimate and check the region of attraction of a dynamic-LMPC ``scenario``.

    Parameters
    ----------
    scenario
        A :class:`~auv_lmpc.scenario.Scenario` with ``controller.kind = "lmpc"``.
    settings
        Effort and slice choices.
    on_start
        Progress callback ``(k, n)`` after each simulated start.

    Raises
    ------
    ROAError
        If the scenario's controller is not the dynamic LMPC.
    """
    from auv_lmpc.plant import DynamicPlant

    settings = settings or ROASettings()
    _, sets = scenario_level_sets(scenario, "the region of attraction is computed")
    params, reference = sets.params, sets.reference
    rng = np.random.default_rng(settings.seed)
    level, certified, note = estimate_and_certify(
        sets,
        settings,
        t_end=scenario.duration,
        n_times=settings.n_times,
        n_starts=settings.n_starts,
        rng=rng,
    )
    psi0 = float(scenario.initial_state.eta[2])
    e_psi = heading_error0(reference, psi0)
    ref0 = reference.evaluate([0.0])
    extent = region_extent(sets, ref0, e_psi, level.rho, velocity=settings.velocity)
    half_width = max(2.0 * extent, 0.5)
    starts = sample_starts(
        sets,
        ref0,
        e_psi,
        level.rho,
        n_samples=settings.samples,
        half_width=half_width,
        rng=rng,
        velocity=settings.velocity,
    )
    outcomes = check_by_simulation(
        starts,
        plant=cast(Plant, DynamicPlant(params)),
        controller=scenario.build_controller(reference),
        reference=reference,
        sets=sets,
        psi0=psi0,
        duration=settings.duration,
        velocity=settings.velocity,
        on_start=on_start,
    )
    return RegionOfAttraction(
        level=level,
        heading_error0=e_psi,
        velocity=settings.velocity,
        extent=extent,
        outcomes=outcomes,
        sets=sets,
        half_width=half_width,
        certified=certified,
        certificate_note=note,
    )


def certified_level(
    sets: BacksteppingLevelSets,
    *,
    t_end: float,
    seconds: float,
    tol: float,
    boxes: int = 60_000,
    estimate: LevelSetEstimate | None = None,
    cell_seconds: float = CERTIFICATE_CELL_SECONDS,
    heading_cells: int = CERTIFICATE_HEADING_CELLS,
) -> tuple[CertifiedLevel | None, str | None]:
    """The certified level (:func:`auv_lmpc.certified_region.certify_region`) within
    ``seconds``, with the estimate's worst point as a known counterexample; ``(None,
    reason)`` when it is not computed (``seconds = 0``) or not available (a spline
    reference)."""
    from auv_lmpc.certified_region import certify_region

    if seconds <= 0.0:
        return None, "not computed (budget 0 s)"
    known = [estimate.worst] if estimate is not None and estimate.worst else []
    try:
        level = certify_region(
            sets,
            t_end=t_end,
            tol=tol,
            max_seconds=seconds,
            max_boxes=boxes,
            known=known,
            t_cell=cell_seconds,
            n_e3=heading_cells,
        )
        return level, None
    except CertificateError as err:
        return None, str(err)


def estimate_and_certify(
    sets: BacksteppingLevelSets,
    settings: CertificateEffort,
    *,
    t_end: float,
    n_times: int,
    n_starts: int,
    rng: np.random.Generator,
) -> tuple[LevelSetEstimate, CertifiedLevel | None, str | None]:
    """Both levels of ``sets`` on ``[0, t_end]``, as ``roa`` and ``certify`` compute them:
    the sampled estimate (:meth:`BacksteppingLevelSets.estimate_level`, ``rng`` drawn from),
    then the certified level seeded with its worst point (:func:`certified_level`)."""
    level = sets.estimate_level(
        t_end=t_end,
        n_directions=settings.n_directions,
        n_times=n_times,
        n_starts=n_starts,
        rng=rng,
    )
    certified, note = certified_level(
        sets,
        t_end=t_end,
        seconds=settings.certificate_seconds,
        tol=settings.certificate_tol,
        boxes=settings.certificate_boxes,
        estimate=level,
        cell_seconds=settings.certificate_cell_seconds,
        heading_cells=settings.certificate_heading_cells,
    )
    return level, certified, note


def certificate_summary(
    certified: CertifiedLevel | None, note: str | None, estimate: LevelSetEstimate
) -> dict[str, Any]:
    """The certified level next to the sampled estimate (``roa.json``, ``certify.json``)."""
    unattainable = min(estimate.rho_sampling, estimate.rho_optimised)
    out: dict[str, Any] = {
        "rho_estimate": estimate.rho,
        "rho_estimate_method": "sampled estimate (ray search + local minimisation, safety"
        f" factor {SAFETY_FACTOR}); not a proof",
        "rho_unattainable_found_by_sampling": unattainable,
    }
    if certified is None:
        out.update(rho_certified=None, certificate={"available": False, "reason": note})
        return out
    out["rho_certified"] = certified.rho_cert
    out["certificate"] = {
        "available": True,
        "method": "interval branch and bound over (t, e3), S-procedure trust-region bounds"
        " per sign pattern of (u, v, r); proves tau_h attainable on all of {V <= rho}"
        " for every t in the run (docs/theory.md section 7.4)",
        **certified.as_dict(),
        "consistent_with_sampling": bool(certified.rho_cert <= unattainable),
    }
    return out


def roa_summary(
    region: RegionOfAttraction, scenario_name: str, settings: ROASettings
) -> dict[str, Any]:
    """The content of ``roa.json``."""
    lv = region.level
    ref0 = region.sets.reference.evaluate([0.0]) if region.sets is not None else None
    V_zero = (
        initial_level(region.sets, ref0, 0.0, 0.0, region.heading_error0, region.velocity)
        if region.sets is not None and ref0 is not None
        else None
    )
    return {
        "scenario": scenario_name,
        "lyapunov": "V = 1/2 e^T Kp e + 1/2 sigma^T M sigma (backstepping; docs/theory.md)",
        "rho": lv.rho,
        **certificate_summary(region.certified, region.certificate_note, lv),
        "rho_sampling": lv.rho_sampling,
        "rho_optimised": lv.rho_optimised,
        "heading_cap": lv.heading_cap,
        "safety_factor": SAFETY_FACTOR,
        "worst_inadmissible_point": lv.worst,
        "slice": {
            "t": 0.0,
            "heading_error_rad": region.heading_error0,
            "velocity": region.velocity,
            "V_at_zero_position_error": V_zero,
            "max_position_error_inside_m": region.extent,
        },
        "settings": {
            "samples": settings.samples,
            "duration_s": settings.duration,
            "n_directions": settings.n_directions,
            "n_times": settings.n_times,
            "n_starts": settings.n_starts,
            "seed": settings.seed,
            "certificate_seconds": settings.certificate_seconds,
            "certificate_tol": settings.certificate_tol,
            "certificate_boxes": settings.certificate_boxes,
            "convergence_radius_m": CONVERGENCE_RADIUS,
        },
        "samples": [
            {
                "e_x": o.e_x,
                "e_y": o.e_y,
                "V0": o.V0,
                "inside": o.inside,
                "converged": o.converged,
                "final_error_m": o.final_error,
                "fallbacks": o.fallbacks,
            }
            for o in region.outcomes
        ],
        "n_inside": sum(o.inside for o in region.outcomes),
        "n_outside": sum(not o.inside for o in region.outcomes),
        "fraction_converged_inside": region.fraction_converged(True),
        "fraction_converged_outside": region.fraction_converged(False),
        "n_inside_certified": region.certified_starts()[0],
        "n_converged_inside_certified": region.certified_starts()[1],
    }


def plot_roa(region: RegionOfAttraction, *, title: str | None = None) -> Any:
    """The region ``{V(0, x_0) <= rho}`` in the position-error plane with the outcomes, as a
    :class:`matplotlib.figure.Figure` (the legend lists the region only where this slice
    of it is drawn)."""
    from matplotlib.figure import Figure

    if region.sets is None:
        raise ROAError("the region has no level-set data to plot")
    sets = region.sets
    ref0 = sets.reference.evaluate([0.0])
    L = region.half_width * 1.1
    g = np.linspace(-L, L, 161)
    V = np.array(
        [
            [initial_level(sets, ref0, ex, ey, region.heading_error0, region.velocity) for ex in g]
            for ey in g
        ]
    )
    fig = Figure(figsize=(6.4, 5.6), layout="constrained")
    ax = fig.subplots()
    rho = region.level.rho
    drawn = bool(np.any(rho >= V))
    if drawn:
        ax.contourf(g, g, V, levels=[V.min() - 1.0, rho], colors=["tab:green"], alpha=0.25)
        ax.contour(g, g, V, levels=[rho], colors=["tab:green"], linewidths=1.5)
    cs = ax.contour(g, g, V, levels=6, colors="gray", linewidths=0.6, alpha=0.6)
    ax.clabel(cs, fontsize=7, fmt="V=%.3g")
    styles = {
        (True, True): ("o", "tab:green", "inside, converged"),
        (True, False): ("o", "tab:red", "inside, not converged"),
        (False, True): ("x", "tab:blue", "outside, converged"),
        (False, False): ("x", "tab:red", "outside, not converged"),
    }
    for key, (marker, color, label) in styles.items():
        pts = [(o.e_x, o.e_y) for o in region.outcomes if (o.inside, o.converged) == key]
        if pts:
            arr = np.array(pts)
            ax.scatter(arr[:, 0], arr[:, 1], marker=marker, color=color, label=label, s=36)
    cert = region.certified.rho_cert if region.certified is not None else None
    if cert is not None and bool(np.any(cert >= V)):
        ax.contour(g, g, V, levels=[cert], colors=["tab:purple"], linewidths=2.0)
        ax.plot([], [], color="tab:purple", lw=2.0, label=f"certified: V = {cert:.3g}")
    if drawn:
        ax.plot([], [], color="tab:green", lw=1.5, label=f"estimate: V = {rho:.3g}")
    else:
        ax.plot([], [], ls="none", label=f"no point of this slice has V ≤ rho = {rho:.3g}")
    ax.set_xlabel("e_x = x0 - x_d(0) (m)")
    ax.set_ylabel("e_y = y0 - y_d(0) (m)")
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    fig.legend(loc="outside lower center", fontsize=8, ncols=2, frameon=False)
    ax.set_title(
        title
        or (
            f"Region of attraction (heading error {region.heading_error0:.3g} rad,"
            f" velocity: {region.velocity})"
        ),
        fontsize=9,
    )
    return fig


__all__ = [
    "CERTIFICATE_CELL_SECONDS",
    "CERTIFICATE_HEADING_CELLS",
    "SAFETY_FACTOR",
    "certificate_summary",
    "certified_level",
    "check_certificate_budget",
    "estimate_and_certify",
    "ROAError",
    "ROASettings",
    "estimate_region",
    "plot_roa",
    "roa_summary",
    "BacksteppingLevelSets",
    "LevelSetEstimate",
    "RegionOfAttraction",
    "StartOutcome",
    "check_by_simulation",
    "heading_error0",
    "initial_level",
    "region_extent",
    "sample_starts",
]
