"""The work a campaign sends out: pure functions, scenario dicts in, metrics rows out.

:func:`run_chunk` runs a list of tasks ``{"draw", "controller", "scenario",
"allow_infeasible_reference"}`` (the scenario as a plain dict; the flag optional, default
false) and returns one row per task: the ``metrics.json`` fields, the error text if the
run raised (then the metrics are missing; the campaign goes on), whether an infeasible
reference was allowed, and the wall time. Any Dask scheduler can run it; so can a plain
loop (``--workers 1``).

Building a controller (CasADi functions, possibly compiled QP data) costs far more than
one short run, so each worker process keeps the controllers it built, keyed by their
configuration (``[controller]``, ``[reference]``, ``[vehicle]``, ``duration``), and
reuses them: :func:`~auv_lmpc.simulation.simulate` calls ``reset`` before every run,
which forgets every warm start, so a reused controller gives the same run, bit for bit,
as a fresh one (``tests/campaign_test.py``). The reference's feasibility reports are kept
the same way, keyed by what they depend on (:func:`~auv_lmpc.feasibility.reports_key`),
and the RK4 plant's traced function by its plant configuration (:mod:`auv_lmpc.plant`).
"""

from __future__ import annotations

import json
import time
import traceback
from collections import OrderedDict
from typing import Any

from auv_lmpc.controllers.base import Controller
from auv_lmpc.feasibility import FeasibilityReport, check_reference, reports_key
from auv_lmpc.reference import Reference
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import Scenario

CACHE_SIZE = 16
"""Controllers a worker process keeps (least recently used dropped first)."""
TIMING_COLUMNS = ("wall_time_s", "solve_time_median_s", "solve_time_p95_s", "solve_time_max_s")
"""Columns that hold wall-clock times (they differ between otherwise identical runs)."""

_BUILT: OrderedDict[str, tuple[Reference, Controller]] = OrderedDict()
_REPORTS: OrderedDict[str, tuple[FeasibilityReport, ...]] = OrderedDict()


def configuration_key(scenario: dict[str, Any]) -> str:
    """What a built controller depends on: its scenario's controller, reference, vehicle
    and duration."""
    keys = ("controller", "reference", "vehicle", "duration")
    return json.dumps({k: scenario.get(k) for k in keys}, sort_keys=True)


def _reports(scenario: Scenario, key: str, reference: Reference) -> tuple[FeasibilityReport, ...]:
    if key in _REPORTS:
        _REPORTS.move_to_end(key)
        return _REPORTS[key]
    reports = _REPORTS[key] = check_reference(scenario, reference)
    while len(_REPORTS) > CACHE_SIZE:
        _REPORTS.popitem(last=False)
    return reports


def _built(scenario: Scenario, key: str) -> tuple[Reference, Controller]:
    if key in _BUILT:
        _BUILT.move_to_end(key)
        return _BUILT[key]
    reference = scenario.build_reference()
    built = (reference, scenario.build_controller(reference))
    _BUILT[key] = built
    while len(_BUILT) > CACHE_SIZE:
        _BUILT.popitem(last=False)
    return built


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """One closed loop; never raises for a failing run (the error is in the row).

    Examples
    --------
    >>> from auv_lmpc.scenario import load_scenario
    >>> sc = load_scenario("case1").model_dump(mode="json", exclude_none=True)
    >>> sc.update(duration=0.4, controller={"kind": "pid"})
    >>> row = run_task({"draw": 0, "controller": "pid", "scenario": sc})
    >>> row["draw"], row["controller"], row["steps"], row["error"]
    (0, 'pid', 2, None)
    """
    tic = time.perf_counter()
    allow = bool(task.get("allow_infeasible_reference", False))
    row: dict[str, Any] = {"draw": int(task["draw"]), "controller": str(task["controller"])}
    row["allow_infeasible_reference"] = allow
    try:
        scenario = Scenario.model_validate(task["scenario"])
        built = _built(scenario, configuration_key(task["scenario"]))
        reports = _reports(scenario, reports_key(scenario), built[0])
        output = run_scenario(
            scenario, built=built, reports=reports, allow_infeasible_reference=allow
        )
        metrics = dict(output.metrics)
        metrics.pop("controller", None)
        metrics.pop("scenario", None)
        row.update(metrics)
        row["error"] = None
    except Exception as exc:  # noqa: BLE001 - a failing run is recorded, never fatal
        last = traceback.extract_tb(exc.__traceback__)[-1:]
        where = f" ({last[0].filename.rsplit('/', 1)[-1]}:{last[0].lineno})" if last else ""
        row["error"] = f"{type(exc).__name__}: {exc}{where}"
    row["wall_time_s"] = time.perf_counter() - tic
    return row


def run_chunk(tasks: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Run ``tasks`` in order on this process (one Dask task)."""
    return [run_task(task) for task in tasks]


__all__ = [
    "CACHE_SIZE",
    "TIMING_COLUMNS",
    "configuration_key",
    "run_chunk",
    "run_task",
]
