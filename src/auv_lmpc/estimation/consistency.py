"""Monte-Carlo consistency of the estimator (EKF or UKF) in the closed loop
(``auv-lmpc consistency``).

A filter is consistent when its errors are as large as its covariance says: the
normalised estimation error squared ``eps_k = e_k^T P_k^-1 e_k`` of an ``n``-dimensional
estimate is then ``chi^2(n)``, mean ``n``. Over ``M`` runs that differ only in the
sensors' noise seed, the average ``eps_bar_k`` satisfies ``M eps_bar_k ~ chi^2(M n)``,
which gives a two-sided 95 % band at every instant (Bar-Shalom, Li & Kirubarajan 2001
§5.4.2); a consistent filter keeps about 95 % of the instants inside it. The test can
fail both ways: a filter that trusts itself too much (too small ``P``) lies above the
band, one with too much process noise below.

The NEES is taken over ``[x, y, psi, u, v, r, V_x, V_y]``, whose truth the simulation
knows (:data:`~auv_lmpc.estimation.metrics.NEES_COMPONENTS`). The test's premise is
that the initial error is a draw from the filter's prior, ``z_0 - z_hat_0 ~ N(0, P_0)``
(Bar-Shalom, Li & Kirubarajan 2001 §5.4): each run's prior mean is therefore drawn around
the truth, ``z_hat_0 = z_0 + P_0^(1/2) w`` with ``w ~ N(0, I)`` seeded by the run's seed
(:func:`drawn_prior`); with ``draw_prior=False`` every run starts from the scenario's own
prior (the truth's initial state, zero current), an error common to all runs. The first
``settle`` seconds are left out of the verdict.

Examples
--------
>>> from auv_lmpc.scenario import load_scenario
>>> sc = load_scenario("case1-current-ekf").model_copy(update={"duration": 1.0})
>>> mc = monte_carlo(sc, seeds=2, settle=0.0)
>>> mc.nees.shape, len(mc.band)
((2, 6), 2)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from auv_lmpc.estimation.ekf import NZ
from auv_lmpc.estimation.metrics import (
    NEES_BLOCKS,
    NEES_COMPONENTS,
    estimation_error,
    nees,
    nees_band,
)
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import Scenario, ScenarioError

CONSISTENCY_FRACTION = 0.95
"""The verdict "consistent": at least this fraction of the judged instants (after
``settle``) lie inside the 95 % band, for the full NEES and for every block of
:data:`~auv_lmpc.estimation.metrics.NEES_BLOCKS`. A filter that is exactly consistent
puts 95 % of the instants inside *on average* (the band is the 95 % interval of the
run-averaged NEES at one instant), so it meets this criterion only about half the time;
meeting it reliably asks for the averaged NEES near the middle of the band at nearly
every instant (``docs/estimation.md``)."""


@dataclass(frozen=True)
class ConsistencyResult:
    """A Monte-Carlo run of one scenario over sensor seeds.

    Attributes
    ----------
    scenario : the scenario's name
    seeds : the sensor seeds used
    t : ``(K,)`` sampling instants (s)
    nees : ``(M, K)`` NEES of each run at each instant
    band : the 95 % band of the ``M``-run average at one instant
    settle : seconds left out at the start
    rmse : per-run RMSE of position (m), heading (rad), velocity (m/s) and current (m/s)
    metrics : every run's ``metrics.json``
    blocks : ``(M, K)`` NEES of each block of :data:`NEES_BLOCKS` (its own covariance
        block, its own degrees of freedom)
    drawn_prior : whether each run's prior mean was drawn from ``N(z_0, P_0)``
    """

    scenario: str
    seeds: tuple[int, ...]
    t: np.ndarray
    nees: np.ndarray
    band: tuple[float, float]
    settle: float
    rmse: dict[str, np.ndarray]
    metrics: list[dict[str, Any]]
    blocks: dict[str, np.ndarray] = field(default_factory=dict)
    drawn_prior: bool = True

    @property
    def average(self) -> np.ndarray:
        """The NEES averaged over the runs at each instant."""
        return np.asarray(self.nees.mean(axis=0))

    @property
    def judged(self) -> np.ndarray:
        """The instants that count (after ``settle``)."""
        return np.asarray(self.t >= self.settle - 1e-9)

    @property
    def fraction_inside(self) -> float:
        """Fraction of the judged instants whose average NEES lies inside :attr:`band`."""
        avg = self.average[self.judged]
        lo, hi = self.band
        return float(np.mean((avg >= lo) & (avg <= hi)))

    @property
    def consistent(self) -> bool:
        """Whether at least :data:`CONSISTENCY_FRACTION` of the judged instants are inside
        the band, for the full NEES and for every block."""
        blocks = self.block_figures().values()
        return self.fraction_inside >= CONSISTENCY_FRACTION and all(
            b["inside"] >= CONSISTENCY_FRACTION for b in blocks
        )

    def block_figures(self) -> dict[str, dict[str, float]]:
        """Per block of :data:`NEES_BLOCKS`: its band, the time average of its run-averaged
        NEES and the fractions of the judged instants inside / above / below the band."""
        out: dict[str, dict[str, float]] = {}
        for name, values in self.blocks.items():
            dof = len(NEES_BLOCKS[name])
            lo, hi = nees_band(len(self.seeds), dof)
            avg = values.mean(axis=0)[self.judged]
            out[name] = {
                "dof": dof,
                "band_lo": lo,
                "band_hi": hi,
                "time_average": float(avg.mean()),
                "inside": float(np.mean((avg >= lo) & (avg <= hi))),
                "above": float(np.mean(avg > hi)),
                "below": float(np.mean(avg < lo)),
            }
        return out

    def summary(self) -> dict[str, Any]:
        """The figures of ``consistency.json``."""
        avg = self.average[self.judged]
        return {
            "scenario": self.scenario,
            "runs": len(self.seeds),
            "seeds": list(self.seeds),
            "nees_components": NEES_COMPONENTS,
            "settle_s": self.settle,
            "prior": "drawn from N(truth, P0) per run (Bar-Shalom et al. 2001 sec. 5.4)"
            if self.drawn_prior
            else "the scenario's prior, common to all runs",
            "nees_initial_average": float(self.average[0]),
            "band_95": list(self.band),
            "nees_time_average": float(avg.mean()),
            "nees_per_run_time_average": [float(v) for v in self.nees[:, self.judged].mean(axis=1)],
            "nees_fraction_inside_band": self.fraction_inside,
            "nees_fraction_above_band": float(np.mean(avg > self.band[1])),
            "nees_fraction_below_band": float(np.mean(avg < self.band[0])),
            "consistent": self.consistent,
            "full_consistent": self.fraction_inside >= CONSISTENCY_FRACTION,
            "consistency_criterion": f"fraction inside >= {CONSISTENCY_FRACTION:g}, full NEES"
            " and every block",
            "blocks": self.block_figures(),
            **{f"rmse_{k}_mean": float(v.mean()) for k, v in self.rmse.items()},
            **{f"rmse_{k}_max": float(v.max()) for k, v in self.rmse.items()},
            **self._window_figures(),
            "fallbacks_total": int(sum(m.get("fallback_count", 0) for m in self.metrics)),
            "limit_violations_total": int(
                sum(
                    m.get("thrust_limit_violations", 0) + m.get("rate_limit_violations", 0)
                    for m in self.metrics
                )
            ),
        }

    def _window_figures(self) -> dict[str, float]:
        """The realistic-sensor targets over the runs: the mean estimated error over the
        last window of each run, its average norm (and median, largest, fraction of the
        runs within the 1 mm target), and the bias common to all runs (the norm of its
        average vector, which the run-to-run noise does not inflate)."""
        keys = ("mean_estimated_error_window_x", "mean_estimated_error_window_y")
        if not all(k in m for m in self.metrics for k in keys):
            return {}
        vec = np.array([[m[k] for k in keys] for m in self.metrics])
        ratio = [
            m["rms_error_window"] / (1.2 * m["estimate_rmse_position_window"] + 1e-3)
            for m in self.metrics
        ]
        per_run = np.linalg.norm(vec, axis=1)
        return {
            "mean_estimated_error_window_mean": float(per_run.mean()),
            "mean_estimated_error_window_median": float(np.median(per_run)),
            "mean_estimated_error_window_max": float(per_run.max()),
            "mean_estimated_error_window_fraction_le_1mm": float(np.mean(per_run <= 1e-3)),
            "mean_estimated_error_window_bias": float(np.linalg.norm(vec.mean(axis=0))),
            "rms_error_window_mean": float(np.mean([m["rms_error_window"] for m in self.metrics])),
            "rms_error_over_1p2_estimate_rmse_plus_1mm_max": float(np.max(ratio)),
            "total_input_variation_mean": float(
                np.mean([m["total_input_variation"] for m in self.metrics])
            ),
        }


PRIOR_STREAM = 14
"""Stream key of the prior draws: run ``seed`` draws its prior from
``numpy.random.default_rng([PRIOR_STREAM, seed])``, independent of its sensors' noise."""


def true_initial(scenario: Scenario) -> np.ndarray:
    """The truth of every component of the filter's state at ``t = 0``, as far as the
    simulation knows it: the initial state, the plant's current, its rate and (harmonic
    model) its mean ``V_m = V_c + V_c'' / omega^2`` (central differences of the current),
    the gyro's bias; the force bias is zero (its truth, without model error)."""
    if scenario.estimator is None:
        raise ScenarioError(f"{scenario.name}: no [estimator]")
    settings = scenario.estimator.settings()
    z = np.zeros(len(settings.names))
    z[0:6] = scenario.initial_state.state
    current = scenario.plant.disturbances().current
    if current is not None:
        h = 1e-3
        c0, cp, cm = (np.asarray(current(t), dtype=float) for t in (0.0, h, -h))
        z[6:8] = c0
        if len(z) > NZ:
            z[12:14] = (cp - cm) / (2.0 * h)
        if settings.current_model == "harmonic":
            omega2 = (2.0 * np.pi / settings.current_period) ** 2
            z[14:16] = c0 + (cp - 2.0 * c0 + cm) / h**2 / omega2
    elif settings.current_model == "harmonic":
        z[14:16] = 0.0
    gyro = scenario.sensors.yaw_rate if scenario.sensors is not None else None
    if gyro is not None:
        z[11] = gyro.bias
    return z


def drawn_prior(scenario: Scenario, seed: int) -> np.ndarray:
    """Run ``seed``'s prior mean: the truth at ``t = 0`` (:func:`true_initial`) plus a draw
    from the filter's prior ``N(0, P_0)``, ``P_0 = diag(initial_std^2)``.

    Examples
    --------
    >>> from auv_lmpc.scenario import load_scenario
    >>> sc = load_scenario("case1-current-ekf")
    >>> z0 = drawn_prior(sc, 3)
    >>> z0.shape, bool(np.all(z0 == drawn_prior(sc, 3))), bool(np.any(z0 != drawn_prior(sc, 4)))
    ((16,), True, True)
    """
    if scenario.estimator is None:
        raise ScenarioError(f"{scenario.name}: no [estimator]")
    std = scenario.estimator.settings().prior_std()
    rng = np.random.default_rng([PRIOR_STREAM, seed])
    return true_initial(scenario) + std * rng.standard_normal(len(std))


def monte_carlo(
    scenario: Scenario,
    *,
    seeds: int = 50,
    first_seed: int = 0,
    settle: float = 5.0,
    draw_prior: bool = True,
    on_run: Callable[[int], None] | None = None,
) -> ConsistencyResult:
    """Run ``scenario`` with sensor seeds ``first_seed .. first_seed + seeds - 1``, each
    from its own prior mean :func:`drawn_prior` (or, ``draw_prior=False``, from the
    scenario's prior).

    Raises
    ------
    ScenarioError
        If the scenario has no ``[sensors]`` and ``[estimator]``, ``seeds < 2``, or
        ``settle`` leaves no instant to judge.
    """
    if not (math.isfinite(settle) and 0.0 <= settle < scenario.duration):
        raise ScenarioError(
            f"--settle (settle) must be a number of seconds from 0 to below the run's duration"
            f" ({scenario.duration:g} s), got {settle!r}: the verdict counts the instants"
            " after it"
        )
    if scenario.sensors is None or scenario.estimator is None:
        raise ScenarioError(
            f"{scenario.name}: the consistency test needs [sensors] and an [estimator]"
            " (e.g. case1-current-ekf)"
        )
    if seeds < 2:
        raise ScenarioError("--seeds: the consistency test needs at least 2 runs")
    all_nees: list[np.ndarray] = []
    blocks: dict[str, list[np.ndarray]] = {name: [] for name in NEES_BLOCKS}
    rmse: dict[str, list[float]] = {"position": [], "heading": [], "velocity": [], "current": []}
    metrics: list[dict[str, Any]] = []
    current = scenario.plant.disturbances().current
    t = np.zeros(0)
    used = tuple(range(first_seed, first_seed + seeds))
    for i, seed in enumerate(used):
        update: dict[str, Any] = {
            "sensors": scenario.sensors.model_copy(update={"seed": seed}),
        }
        if draw_prior:
            mean = tuple(float(v) for v in drawn_prior(scenario, seed))
            update["estimator"] = scenario.estimator.model_copy(update={"initial_mean": mean})
        run = run_scenario(scenario.model_copy(update=update))
        res = run.result
        est = res.estimation
        if est is None or est.covariance is None:  # pragma: no cover - checked above
            raise ScenarioError("the run kept no covariance")
        err = estimation_error(res, current)
        all_nees.append(nees(err[:, :NEES_COMPONENTS], est.covariance))
        for name, rows in NEES_BLOCKS.items():
            idx = np.asarray(rows)
            cov = est.covariance[:, idx[:, None], idx[None, :]]
            blocks[name].append(nees(err[:, idx], cov))
        rmse["position"].append(float(np.sqrt(np.mean(np.sum(err[:, :2] ** 2, axis=1)))))
        rmse["heading"].append(float(np.sqrt(np.mean(err[:, 2] ** 2))))
        rmse["velocity"].append(float(np.sqrt(np.mean(np.sum(err[:, 3:5] ** 2, axis=1)))))
        rmse["current"].append(float(np.sqrt(np.mean(np.sum(err[:, 6:8] ** 2, axis=1)))))
        metrics.append(run.metrics)
        t = res.t
        if on_run is not None:
            on_run(i + 1)
    size = min(len(n) for n in all_nees)
    return ConsistencyResult(
        scenario=scenario.name,
        seeds=used,
        t=t[:size],
        nees=np.array([n[:size] for n in all_nees]),
        band=nees_band(seeds, NEES_COMPONENTS),
        settle=settle,
        rmse={k: np.array(v) for k, v in rmse.items()},
        metrics=metrics,
        blocks={k: np.array([n[:size] for n in v]) for k, v in blocks.items()},
        drawn_prior=draw_prior,
    )


def plot_nees(result: ConsistencyResult, path: Any = None, *, title: str = "") -> Any:
    """The run-averaged NEES against its 95 % band; written to ``path`` if given
    (no pyplot state is touched). Returns the figure."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 3.5))
    ax = fig.subplots()
    ax.semilogy(result.t, result.average, color="tab:red", label="NEES, average over runs")
    lo, hi = result.band
    ax.axhline(lo, color="k", ls="--", lw=0.8, label="95 % band")
    ax.axhline(hi, color="k", ls="--", lw=0.8)
    ax.axvline(result.settle, color="0.6", ls=":", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"NEES ({NEES_COMPONENTS} dof)")
    ax.set_title(title or f"{result.scenario}: NEES over {len(result.seeds)} runs")
    ax.legend(loc="upper right")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


__all__ = [
    "CONSISTENCY_FRACTION",
    "PRIOR_STREAM",
    "ConsistencyResult",
    "drawn_prior",
    "monte_carlo",
    "plot_nees",
    "true_initial",
]
