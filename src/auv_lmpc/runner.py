"""Run a scenario end to end and write its output folder."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from auv_lmpc.controllers.base import Controller
from auv_lmpc.estimation.metrics import estimation_metrics
from auv_lmpc.feasibility import (
    FeasibilityReport,
    InfeasibleReferenceError,
    check_reference,
    feasibility_summary,
)
from auv_lmpc.limits import InputLimits
from auv_lmpc.output_folder import OutputFolder
from auv_lmpc.plots import FIGURE_KINDS, figure_kinds, make_figure, save_figure
from auv_lmpc.reference import Reference
from auv_lmpc.results import result_metrics, write_metrics_json, write_trajectory_csv
from auv_lmpc.scenario import Scenario
from auv_lmpc.simulation import SimulationResult, simulate

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunOutput:
    """A finished run: the simulation, its metrics and the limits it was held to."""

    scenario: Scenario
    result: SimulationResult
    metrics: dict[str, Any]
    limits: InputLimits


def run_scenario(
    scenario: Scenario,
    *,
    on_step: Callable[[int, int], None] | None = None,
    allow_infeasible_reference: bool = False,
    built: tuple[Reference, Controller] | None = None,
    reports: tuple[FeasibilityReport, ...] | None = None,
) -> RunOutput:
    """Simulate ``scenario`` and compute its metrics (no files written).

    The reference is first checked against the vehicle
    (:func:`~auv_lmpc.feasibility.check_reference`); ``metrics.json`` records the peak
    demand as a fraction of the limits. ``built`` passes a reference and controller
    already built for this scenario's ``[reference]`` and ``[controller]`` (campaigns
    reuse them; ``reset`` starts each run afresh), instead of building them here;
    ``reports`` the feasibility reports already computed for a scenario with the same
    reference, duration, vehicle, controller and plant disturbances (instead of checking
    again).

    Raises
    ------
    InfeasibleReferenceError
        If the reference asks for more than the vehicle can deliver (with the margin
        kept for feedback), unless ``allow_infeasible_reference``.
    """
    reference = scenario.build_reference() if built is None else built[0]
    if reports is None:
        reports = check_reference(scenario, reference)
    bad = [r for r in reports if not r.feasible]
    if bad and not allow_infeasible_reference:
        raise InfeasibleReferenceError(bad[0].message())
    controller = scenario.build_controller(reference) if built is None else built[1]
    plant = scenario.build_plant()
    logger.info(
        "running %s: controller %s, %g s at %g s per sample",
        scenario.name,
        controller.name,
        scenario.duration,
        controller.sampling_period,
    )
    command0 = np.zeros(len(plant.input_names))
    result = simulate(
        plant,
        controller,
        reference,
        state0=scenario.initial_state.state[: len(plant.state_names)],
        duration=scenario.duration,
        command0=command0,
        noise=scenario.plant.build_noise(),
        feedback=scenario.build_feedback(),
        on_step=on_step,
    )
    metrics = result_metrics(result, controller.limits, command0)
    if result.estimation is not None:
        metrics.update(
            estimation_metrics(
                result,
                scenario.plant.disturbances().current,
                dropouts=scenario.position_dropouts(),
            )
        )
    # Optional hook: controllers may report run-level counts (e.g. clipping of an inner loop).
    summary = getattr(controller, "run_summary", None)
    if callable(summary):
        metrics.update(summary())
    metrics.update(feasibility_summary(reports))
    metrics["scenario"] = scenario.name
    logger.info(
        "finished %s: position IAE %.4g m s, %d fallbacks, %d contraction violations",
        scenario.name,
        metrics["iae_position"],
        metrics["fallback_count"],
        metrics["contraction_violations"],
    )
    return RunOutput(scenario, result, metrics, controller.limits)


def write_run(
    run: RunOutput,
    out_dir: Path,
    *,
    overwrite: bool = False,
    overwrite_hint: str | None = "--overwrite",
) -> list[Path]:
    """Write the run's output folder, complete or not at all.

    The files of :func:`write_run_files` are written into a staging folder beside
    ``out_dir`` and renamed into place with their ``manifest.json``
    (:class:`~auv_lmpc.output_folder.OutputFolder`): a failure or a kill leaves no folder
    at ``out_dir``, and an existing one is refused unless ``overwrite`` (then replaced
    whole, never mixed; ``overwrite_hint`` names that option in the refusal).

    Raises
    ------
    OutputFolderError
        If ``out_dir`` cannot be written (checked before anything is written).
    """
    folder = OutputFolder(
        out_dir, overwrite=overwrite, command="run", overwrite_hint=overwrite_hint
    )
    with folder.staged() as staging:
        names = [p.relative_to(staging) for p in write_run_files(run, staging)]
    return [out_dir / name for name in names]


def write_run_files(run: RunOutput, out_dir: Path) -> list[Path]:
    """Write ``trajectory.csv``, ``metrics.json``, ``scenario.toml`` and the figures into
    the existing folder ``out_dir`` (a folder being assembled, e.g. one controller's
    subfolder of a comparison; use :func:`write_run` for a folder of its own)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    files: dict[str, Callable[[Path], Any]] = {
        "trajectory.csv": lambda p: write_trajectory_csv(run.result, p),
        "metrics.json": lambda p: write_metrics_json(run.metrics, p),
        "scenario.toml": lambda p: p.write_text(run.scenario.resolved_toml()),
    }
    for kind in figure_kinds([run.result]):
        files[FIGURE_KINDS[kind].file] = _figure_writer(run, kind)
    written = []
    for name, write in files.items():
        path = out_dir / name
        write(path)
        written.append(path)
    return written


def _figure_writer(run: RunOutput, kind: str) -> Callable[[Path], Any]:
    return lambda path: save_figure(run_figure(run, kind), path)


FIGURE_TITLES = {
    "trajectory": "trajectory in the X–Y plane",
    "tracking_error": "tracking error",
    "control_input": "control inputs",
    "input_rate": "input change per sample",
    "velocity": "velocities",
    "force": "generalised force τ = B T",
}


def run_figure(run: RunOutput, kind: str) -> Any:
    """The figure ``kind`` of one run, titled with the scenario's name."""
    title = f"{run.scenario.name}: {FIGURE_TITLES.get(kind, kind)}"
    cross_track = not run.scenario.reference.is_expression
    return make_figure(kind, [run.result], run.limits, title=title, cross_track=cross_track)
