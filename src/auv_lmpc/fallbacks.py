"""How often each solver mode falls back, over randomized closed-loop scenarios.

:func:`random_scenarios` draws dynamic-LMPC scenarios around the seed's two cases: the
reference of Case 1 or Case 2, an initial pose offset from the reference start by up to
``offset`` metres with any heading, a random initial velocity, and a horizon from
``(5, 7, 10)``. :func:`fallback_table` runs each scenario with every solver mode
(``ipopt``, ``sqp``, ``rti`` by default) and counts the fallback steps by status. The
command ``auv-lmpc fallbacks`` prints the table (``--scenarios``, ``--seed``,
``--duration``, ``--solver``, ``--contraction``; ``--full-steps`` and
``--max-sqp-iterations`` reproduce the SQP before its globalisation).

Examples
--------
>>> [sc.name for sc in random_scenarios(2, seed=0, duration=1.0)]
['random-0-case2', 'random-1-case2']
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from auv_lmpc.controllers.base import StepStatus
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import LMPCConfig, Scenario, load_scenario

SOLVER_MODES = ("ipopt", "sqp", "rti")
"""The solver modes of the dynamic LMPC, in table order."""
HORIZONS = (5, 7, 10)
"""The horizons the randomized scenarios draw from."""


def random_scenarios(
    count: int,
    *,
    seed: int = 0,
    duration: float = 20.0,
    offset: float = 3.0,
    contraction: str = "instantaneous",
) -> list[Scenario]:
    """``count`` randomized dynamic-LMPC scenarios (reproducible from ``seed``; the
    contraction form does not change the draws).

    Parameters
    ----------
    count
        Number of scenarios.
    seed
        Seed of the generator.
    duration
        Length of each run (s; a whole number of 0.2 s samples).
    offset
        Largest initial position offset from the reference start (m, per axis).
    contraction
        ``controller.contraction`` of every scenario (``"instantaneous"``, the cases'
        own, or ``"sampled"``).
    """
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        case = ("case1", "case2")[int(rng.integers(2))]
        base = load_scenario(case)
        ref0 = base.build_reference().evaluate(np.array([0.0]))
        x0, y0 = ref0.eta_d[0, :2] + rng.uniform(-offset, offset, 2)
        psi0 = float(rng.uniform(-np.pi, np.pi))
        nu0 = rng.uniform(-1.0, 1.0, 3) * np.array([0.5, 0.2, 0.3])
        horizon = int(HORIZONS[int(rng.integers(len(HORIZONS)))])
        data = base.model_dump(mode="json", exclude_none=True)
        data.update(
            name=f"random-{i}-{case}",
            duration=duration,
            initial_state={"eta": [float(x0), float(y0), psi0], "nu": [float(v) for v in nu0]},
        )
        data["controller"]["horizon"] = horizon
        data["controller"]["contraction"] = contraction
        out.append(Scenario.model_validate(data))
    return out


@dataclass(frozen=True)
class FallbackRow:
    """One scenario run with one solver mode."""

    scenario: str
    solver: str
    steps: int
    fallbacks: dict[str, int]
    iae_position: float

    @property
    def fallback_count(self) -> int:
        """Steps that applied the auxiliary thrust."""
        return sum(self.fallbacks.values())

    @property
    def rate(self) -> float:
        """Fraction of steps that fell back."""
        return self.fallback_count / self.steps if self.steps else 0.0


def with_solver(scenario: Scenario, solver: str, **qp: Any) -> Scenario:
    """``scenario`` with ``controller.solver`` and any ``controller.qp`` settings replaced
    (a dynamic LMPC scenario), validated."""
    cfg = scenario.controller
    if not isinstance(cfg, LMPCConfig):
        raise ValueError(f"scenario {scenario.name!r} is not a dynamic LMPC scenario")
    data = cfg.model_dump()
    data["solver"] = solver
    data["qp"].update(qp)
    return scenario.model_copy(update={"controller": LMPCConfig.model_validate(data)})


def fallback_table(
    scenarios: Sequence[Scenario],
    solvers: Sequence[str] = SOLVER_MODES,
    *,
    on_run: Callable[[str, str], None] | None = None,
    **qp: Any,
) -> list[FallbackRow]:
    """Run every scenario with every solver mode (and the ``controller.qp`` settings
    ``qp``, e.g. ``line_search=False``) and count the fallbacks by status."""
    rows = []
    for sc in scenarios:
        for solver in solvers:
            if on_run is not None:
                on_run(sc.name, solver)
            run = run_scenario(with_solver(sc, solver, **qp))
            counts = {
                s.value: sum(status is s for status in run.result.status)
                for s in StepStatus
                if s.is_fallback
            }
            rows.append(
                FallbackRow(
                    sc.name,
                    solver,
                    len(run.result.status),
                    counts,
                    float(run.metrics["iae_position"]),
                )
            )
    return rows


def summarise(rows: Sequence[FallbackRow]) -> dict[str, dict[str, float]]:
    """Per solver mode: total steps, fallbacks, overall rate, worst scenario's rate and the
    number of scenarios with any fallback."""
    out: dict[str, dict[str, float]] = {}
    for solver in dict.fromkeys(r.solver for r in rows):
        mine = [r for r in rows if r.solver == solver]
        steps = sum(r.steps for r in mine)
        falls = sum(r.fallback_count for r in mine)
        out[solver] = {
            "runs": len(mine),
            "steps": steps,
            "fallbacks": falls,
            "rate": falls / steps if steps else 0.0,
            "worst_rate": max(r.rate for r in mine),
            "runs_with_fallbacks": sum(r.fallback_count > 0 for r in mine),
        }
    return out


__all__ = [
    "SOLVER_MODES",
    "FallbackRow",
    "fallback_table",
    "random_scenarios",
    "summarise",
    "with_solver",
]
