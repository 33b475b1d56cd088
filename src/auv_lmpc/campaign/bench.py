"""``auv-lmpc bench --campaign``: what a campaign's throughput is made of.

Two measurements, each in one process on one machine, so that their ratios mean
something even on a busy machine:

1. **Closed-loop steps per second** of one full ``case1`` run (the controller built
   once and warmed up, as a campaign worker reuses it): ``solver = "rti"`` with the
   DOP853 reference plant and with the RK4 plant, and ``solver = "rti-c"`` (the generated
   C step, when a C compiler is present) with the RK4 plant; the wall time split into
   the controller's ``step`` calls, the plant's integration and the rest (bookkeeping:
   measurement, limit checks, records). One process runs one loop at a time, so these
   are steps per second per worker.
2. **Scaling**: the same small campaign (``case1``, LMPC/RTI, initial offsets) with
   ``--workers 1`` (in-process) and on a local cluster of ``--workers 2``; runs per
   second of each (the cluster's start-up is reported apart and not counted).

Both are checked against the targets of a campaign (:data:`TARGETS`): at least 3,000
closed-loop steps per second per worker with ``rti`` on ``case1`` (RK4 plant), and at
least 1.7 times the throughput with two workers as with one (on a machine with two idle
cores: on a loaded one, neither can be met and the report says the load).
"""

from __future__ import annotations

import os
import platform
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc import plant as plant_mod
from auv_lmpc.bench import TimedController
from auv_lmpc.campaign import tasks as tasks_mod
from auv_lmpc.campaign.config import CampaignConfig, load_campaign
from auv_lmpc.campaign.engine import dask_client, run_campaign
from auv_lmpc.codegen.build import find_compiler
from auv_lmpc.plant import DynamicPlant, PlantIntegrator
from auv_lmpc.scenario import Scenario, load_scenario
from auv_lmpc.simulation import simulate

TARGETS = {"rti_rk4_steps_per_s": 3000.0, "speed_up": 1.7}
"""What a campaign needs: ``rti`` steps/s per worker on ``case1`` with the RK4 plant, and
the throughput of ``--workers 2`` over ``--workers 1``."""


@dataclass
class LoopTiming:
    """One timed closed loop: steps per second and the split of its wall time."""

    solver: str
    integrator: str
    steps: int
    wall_s: float
    controller_s: float
    plant_s: float
    cpu_s: float = float("nan")

    @property
    def steps_per_s(self) -> float:
        """Closed-loop steps per second."""
        return self.steps / self.wall_s

    @property
    def steps_per_cpu_s(self) -> float:
        """Closed-loop steps per second of the process's CPU time (on a loaded machine
        closer to what an idle core gives than :attr:`steps_per_s`)."""
        return self.steps / self.cpu_s

    @property
    def shares(self) -> dict[str, float]:
        """Fractions of the wall time in the controller, the plant and the rest."""
        rest = max(self.wall_s - self.controller_s - self.plant_s, 0.0)
        return {
            "controller": self.controller_s / self.wall_s,
            "plant": self.plant_s / self.wall_s,
            "bookkeeping": rest / self.wall_s,
        }


class _TimedPlant:
    """Delegates to a :class:`DynamicPlant` and adds up the time of ``advance``."""

    def __init__(self, inner: DynamicPlant) -> None:
        self.inner = inner
        self.state_names = inner.state_names
        self.input_names = inner.input_names
        self.total_s = 0.0

    def derivative(self, t: float, state: np.ndarray, command: np.ndarray) -> np.ndarray:
        return self.inner.derivative(t, state, command)

    def generalised_force(self, command: np.ndarray) -> np.ndarray:
        return self.inner.generalised_force(command)

    def advance(self, t0: float, state: np.ndarray, command: np.ndarray, h: float) -> np.ndarray:
        tic = time.perf_counter()
        out = self.inner.advance(t0, state, command, h)
        self.total_s += time.perf_counter() - tic
        return out


LOOPS: tuple[tuple[str, PlantIntegrator], ...] = (
    ("rti", "dop853"),
    ("rti", "rk4"),
    ("rti-c", "rk4"),
)
"""The (solver, plant integrator) pairs :func:`time_loop` times."""


def _case(case: str, solver: str, integrator: PlantIntegrator) -> Scenario:
    data = load_scenario(case).model_dump(mode="json", exclude_none=True)
    data["controller"]["solver"] = solver
    data["plant"] = {**data.get("plant", {}), "integrator": integrator}
    return Scenario.model_validate(data)


def time_loop(
    case: str = "case1",
    *,
    repeats: int = 3,
    loops: tuple[tuple[str, PlantIntegrator], ...] = LOOPS,
    duration: float | None = None,
) -> list[LoopTiming]:
    """The best of ``repeats`` full runs of ``case`` (or of its first ``duration`` s) per
    (solver, plant integrator) pair (``rti-c`` is left out without a C compiler)."""
    out = []
    for solver, integrator in loops:
        if solver == "rti-c" and find_compiler() is None:
            continue
        scenario = _case(case, solver, integrator)
        reference = scenario.build_reference()
        controller = TimedController(scenario.build_controller(reference))
        best: LoopTiming | None = None
        for _ in range(repeats + 1):  # the first run warms up (RK4 build, caches)
            plant = _TimedPlant(scenario.plant.build(scenario.vehicle_params))
            tic, cpu = time.perf_counter(), time.process_time()
            result = simulate(
                plant,
                controller,
                reference,
                state0=scenario.initial_state.state,
                duration=scenario.duration if duration is None else duration,
            )
            wall, cpu = time.perf_counter() - tic, time.process_time() - cpu
            timing = LoopTiming(
                solver,
                integrator,
                len(result.status),
                wall,
                float(sum(controller.times)),
                plant.total_s,
                cpu,
            )
            if best is None or timing.wall_s < best.wall_s:
                best = timing
        assert best is not None
        out.append(best)
    return out


SCALING_CAMPAIGN = {
    "name": "bench-scaling",
    "base": "case1",
    "seed": 0,
    "controllers": ["lmpc"],
    "duration": 10.0,
    "set": {"controller.solver": "rti"},
    "vary": {"initial_state.eta": {"offset": [[-0.5, 0.5], [-0.5, 0.5], [-0.5, 0.5]]}},
}
"""The short scaling campaign: LMPC/RTI runs of 10 s on ``case1`` from random offsets
(each run takes a few hundredths of a second: fixed costs weigh in)."""
REPRESENTATIVE_SAMPLES = 100
"""Draws of the representative scaling campaign (``case1-robustness`` cut to this many
draws: 4 paired controllers, 20 s runs, currents and model mismatch varied per draw)."""


def representative_campaign(samples: int = REPRESENTATIVE_SAMPLES) -> CampaignConfig:
    """The built-in ``case1-robustness`` campaign with ``samples`` draws."""
    return load_campaign("case1-robustness").model_copy(update={"samples": samples})


def _clear_worker_caches() -> None:
    """Forget the controllers, feasibility reports and RK4 functions this process built
    (so that a timed in-process campaign builds them as a fresh worker does)."""
    tasks_mod._BUILT.clear()
    tasks_mod._REPORTS.clear()
    plant_mod._RK4_HOLDS.clear()


def time_scaling(config: CampaignConfig, client: Any) -> dict[str, Any]:
    """Runs per second of ``config`` in-process and on ``client``'s workers.

    Both runs build their controllers (each worker its own) but compile nothing: an
    untimed in-process run of the same campaign cut to 0.4 s first fills the compiled-code
    cache, then this process's built controllers are forgotten. Also reported: each mode's
    mean run wall time (``run_wall_s``; longer with two workers if they slow each other
    down) and, with workers, the fraction of ``workers x wall time`` spent inside runs
    (``worker_busy_fraction``; the rest is scheduling, transfer and fixed costs).
    """
    workers = len(client.scheduler_info()["workers"])
    out: dict[str, Any] = {"name": config.name, "runs": 0, "workers": workers}
    with tempfile.TemporaryDirectory() as tmp:
        warm = config.model_copy(update={"duration": 0.4})
        run_campaign(warm, Path(tmp) / "warm", workers=1)
        _clear_worker_caches()
        single = run_campaign(config, Path(tmp) / "w1", workers=1)
        multi = run_campaign(config, Path(tmp) / "wn", client=client)
    runs = len(single.table)
    out["runs"] = runs
    out["duration_s"] = float(config.duration or 0.0)
    out["workers_1_runs_per_s"] = runs / single.wall_time_s
    out[f"workers_{workers}_runs_per_s"] = runs / multi.wall_time_s
    out["speed_up"] = out[f"workers_{workers}_runs_per_s"] / out["workers_1_runs_per_s"]
    out["workers_1_run_wall_s"] = float(single.table["wall_time_s"].mean())
    out[f"workers_{workers}_run_wall_s"] = float(multi.table["wall_time_s"].mean())
    busy = float(multi.table["wall_time_s"].sum()) / (workers * multi.wall_time_s)
    out["worker_busy_fraction"] = busy
    return out


def time_scalings(
    workers: int = 2, representative_samples: int = REPRESENTATIVE_SAMPLES
) -> dict[str, Any]:
    """:func:`time_scaling` of the short and the representative campaign on one local
    cluster of ``workers`` processes (its start-up, worker imports included, timed apart)."""
    tic = time.perf_counter()
    with dask_client(workers, None) as client:
        start = time.perf_counter() - tic
        short_config = CampaignConfig.model_validate({**SCALING_CAMPAIGN, "samples": 40})
        short = time_scaling(short_config, client)
        representative = time_scaling(representative_campaign(representative_samples), client)
    return {"cluster_start_s": start, "short": short, "representative": representative}


def machine() -> dict[str, Any]:
    """What the numbers were measured on (load included: the machine may be shared)."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "cpu": platform.processor() or platform.machine(),
        "nproc": os.cpu_count(),
        "load_average_1min": load[0],
        "python": platform.python_version(),
        "casadi": ca.CasadiMeta.version(),
    }


def targets(rti_steps_per_s: float, speed_up: float) -> dict[str, dict[str, Any]]:
    """Each measured number beside its :data:`TARGETS` value and whether it met it.

    Examples
    --------
    >>> t = targets(3500.0, 1.2)
    >>> t["rti_rk4_steps_per_s"]["met"], t["speed_up"]["met"], t["speed_up"]["target"]
    (True, False, 1.7)
    """
    measured = {"rti_rk4_steps_per_s": rti_steps_per_s, "speed_up": speed_up}
    return {
        key: {"value": measured[key], "target": goal, "met": measured[key] >= goal}
        for key, goal in TARGETS.items()
    }


def run_campaign_bench(
    *, workers: int = 2, representative_samples: int = REPRESENTATIVE_SAMPLES
) -> dict[str, Any]:
    """Both measurements and the targets, as a JSON-ready dict (the speed-up target is
    checked on the representative campaign; the short one's is reported beside it)."""
    loops = time_loop()
    by = {(t.solver, t.integrator): t for t in loops}
    rti = by[("rti", "rk4")]
    compiled = by.get(("rti-c", "rk4"))
    scaling = time_scalings(workers, representative_samples)
    return {
        "loop": [
            {
                "solver": t.solver,
                "integrator": t.integrator,
                "steps": t.steps,
                "wall_s": t.wall_s,
                "steps_per_s": t.steps_per_s,
                "steps_per_cpu_s": t.steps_per_cpu_s,
                **{f"share_{k}": v for k, v in t.shares.items()},
            }
            for t in loops
        ],
        "rk4_over_dop853": rti.steps_per_s / by[("rti", "dop853")].steps_per_s,
        "rti_c_over_rti": None if compiled is None else compiled.steps_per_s / rti.steps_per_s,
        "rti_c": "timed" if compiled is not None else "skipped: no C compiler (set CC)",
        "scaling": scaling,
        "targets": targets(rti.steps_per_s, scaling["representative"]["speed_up"]),
        "machine": machine(),
    }


__all__ = [
    "LOOPS",
    "REPRESENTATIVE_SAMPLES",
    "SCALING_CAMPAIGN",
    "TARGETS",
    "LoopTiming",
    "representative_campaign",
    "run_campaign_bench",
    "targets",
    "time_loop",
    "time_scaling",
    "time_scalings",
]
