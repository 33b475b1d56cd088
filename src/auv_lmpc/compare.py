"""Run several controllers on one scenario and write a comparison folder.

Every controller sees the same plant (including the scenario's ``[plant]``
disturbances, mismatch and noise seed), the same reference, the same initial state and
the same duration. The scenario's ``[controller]`` table is swapped for each ``kind``
while the settings the controllers share are kept: the sampling period and the thrust
and rate limits always; for ``lmpc`` <-> ``nmpc`` also the horizon, weights, gains and
solver settings (they share one config class). A baseline's own tuning (e.g. the PID
gains) comes from the scenario when its ``kind`` is the scenario's, else from its
documented defaults.

On a scenario with ``[sensors]`` a controller name may carry modifiers:
``KIND+offset-free`` (``controller.offset_free = true``: predict and compensate with the
estimated disturbance) and ``KIND+no-estimator`` (no ``[estimator]``: the controller sees
the latest reading of each component). Without a modifier the controller uses the
scenario's estimator and is not offset-free (nor has the offset-free mode's integral
action, ``controller.integral_time``).

The folder holds one subfolder per controller (the ``auv-lmpc run`` layout:
``trajectory.csv``, ``metrics.json``, ``scenario.toml``, figures), the overlaid figures
``trajectory.png``, ``tracking_error.png``, ``control_input.png``, ``input_rate.png``,
``velocity.png``, the table
``comparison.csv`` (one row per controller, column ``controller`` = its ``kind``, then
the ``metrics.json`` keys) and the reports ``report.md`` and ``report.html``
(:mod:`auv_lmpc.report`).
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from auv_lmpc.controller_config import VELOCITY_COMMAND_CONFIGS
from auv_lmpc.feasibility import ActuationError, require_full_actuation
from auv_lmpc.output_folder import OutputFolder
from auv_lmpc.plots import FIGURE_KINDS, make_figure, save_figure
from auv_lmpc.report import Section, metrics_table, write_reports
from auv_lmpc.results import format_cell
from auv_lmpc.runner import FIGURE_TITLES, RunOutput, run_scenario, write_run_files
from auv_lmpc.scenario import Scenario, controller_config_classes

DEFAULT_CONTROLLERS = ("lmpc", "nmpc", "backstepping", "pid")
CONTROLLER_COLORS = {
    "lmpc": "tab:red",
    "nmpc": "tab:blue",
    "backstepping": "tab:green",
    "pid": "tab:orange",
    "lmpc-kinematic": "tab:purple",
    "los-pid": "tab:brown",
}
"""Fixed colours so every figure uses the same one per controller (LMPC red, as in the
seed; the reference is black)."""
_SPARE_COLORS = ("tab:pink", "tab:olive", "tab:cyan", "tab:gray")
SHARED_SETTINGS = ("sampling_period", "thrust_max", "thrust_rate_max")
"""Controller settings carried over to every controller of a comparison (for the
cascade, ``lmpc-kinematic`` on a dynamic vehicle, the thrust limits of its inner loop)."""
KINEMATIC_KIND = "lmpc-kinematic"
LOS_KIND = "los-pid"
VELOCITY_KINDS = (KINEMATIC_KIND, LOS_KIND)
"""The controllers that command surge speed and yaw rate: the only ones for the kinematic
vehicle and for an underactuated one (compared against each other there)."""
COMMAND_LIMITS = ("speed_max", "yaw_rate_max", "acceleration_max", "yaw_acceleration_max")
"""Command limits carried over between the velocity-commanding controllers."""
OFFSET_FREE = "+offset-free"
NO_ESTIMATOR = "+no-estimator"
MODIFIERS = (OFFSET_FREE, NO_ESTIMATOR)
"""Controller-name modifiers for scenarios with ``[sensors]`` (module docstring)."""
ESTIMATION_CONTROLLERS = ("lmpc" + OFFSET_FREE, "lmpc" + NO_ESTIMATOR)
"""Added to the default comparison of a scenario with an ``[estimator]``."""


def split_modifiers(name: str) -> tuple[str, tuple[str, ...]]:
    """``"lmpc+offset-free"`` -> ``("lmpc", ("+offset-free",))``.

    Examples
    --------
    >>> split_modifiers("pid+no-estimator")
    ('pid', ('+no-estimator',))
    """
    kind, *rest = name.split("+")
    return kind, tuple("+" + m for m in rest)


def default_controllers(scenario: Scenario) -> tuple[str, ...]:
    """The controllers compared when none are named: :data:`DEFAULT_CONTROLLERS` plus the
    scenario's own kind; on the kinematic vehicle and on an underactuated one the
    velocity-commanding controllers: the kinematic LMPC and the LOS baseline.

    Examples
    --------
    >>> from auv_lmpc.scenario import load_scenario
    >>> default_controllers(load_scenario("case1-cascade"))
    ('lmpc', 'nmpc', 'backstepping', 'pid', 'lmpc-kinematic')
    >>> default_controllers(load_scenario("otter-lawnmower"))
    ('lmpc-kinematic', 'los-pid')
    """
    if scenario.is_kinematic or not scenario.vehicle_params.fully_actuated:
        # the kinematic vehicle, and an underactuated one (no sway force), admit only
        # the controllers that command surge speed and yaw rate (directly, or over the
        # velocity loop)
        return VELOCITY_KINDS
    own = scenario.controller.kind
    base = DEFAULT_CONTROLLERS if own in DEFAULT_CONTROLLERS else (*DEFAULT_CONTROLLERS, own)
    return (*base, *ESTIMATION_CONTROLLERS) if scenario.estimator is not None else base


class ComparisonError(ValueError):
    """The list of controllers to compare is invalid (the message says why)."""


def parse_controllers(text: str) -> tuple[str, ...]:
    """Parse ``"lmpc,nmpc,pid"``; raise :class:`ComparisonError` on unknown or repeated kinds.

    Examples
    --------
    >>> parse_controllers("lmpc, pid")
    ('lmpc', 'pid')
    """
    kinds = tuple(k.strip() for k in text.split(",") if k.strip())
    known = controller_config_classes()
    if not kinds:
        raise ComparisonError("--controllers: give at least one controller kind")
    unknown = [k for k in kinds if split_modifiers(k)[0] not in known]
    if unknown:
        raise ComparisonError(
            f"--controllers: unknown kind {unknown[0]!r}; use one of: {', '.join(known)}"
            f" (on a scenario with [sensors], optionally followed by {' or '.join(MODIFIERS)})"
        )
    for k in kinds:
        bad = [m for m in split_modifiers(k)[1] if m not in MODIFIERS]
        if bad:
            raise ComparisonError(
                f"--controllers: unknown modifier {bad[0]!r} in {k!r}; use {' or '.join(MODIFIERS)}"
            )
    if len(set(kinds)) != len(kinds):
        raise ComparisonError("--controllers: each kind may appear only once")
    return kinds


def controller_variant(scenario: Scenario, name: str) -> Scenario:
    """``scenario`` with its controller replaced by one of kind ``name`` (shared settings
    kept), with the modifiers of the module docstring applied."""
    kind, modifiers = split_modifiers(name)
    classes = controller_config_classes()
    if kind not in classes:
        raise ComparisonError(f"unknown controller kind {kind!r}; use one of: {', '.join(classes)}")
    if scenario.is_kinematic and kind not in VELOCITY_KINDS:
        raise ComparisonError(
            f"--controllers: {kind!r} commands thrusts, but the scenario's vehicle.model = "
            f"'kinematic' has none; on the kinematic vehicle only {' and '.join(VELOCITY_KINDS)}"
            " run (compare on a Falcon scenario, e.g. case1-cascade)"
        )
    if not scenario.is_kinematic and kind not in VELOCITY_KINDS:
        try:
            require_full_actuation(scenario.vehicle_params, kind)
        except ActuationError as exc:
            raise ComparisonError(
                f"--controllers: {kind!r} does not apply: {exc}; compare"
                f" {' and '.join(VELOCITY_KINDS)} (the default on this vehicle)"
            ) from None
    current = scenario.controller
    target = classes[kind]
    if isinstance(current, target):
        data = current.model_dump()
    elif isinstance(current, VELOCITY_COMMAND_CONFIGS) and target in VELOCITY_COMMAND_CONFIGS:
        # the kinematic LMPC <-> the LOS baseline: same period, command limits and
        # velocity loop (they differ only in the outer loop)
        data = {
            "sampling_period": current.sampling_period,
            "inner": current.inner.model_dump(),
            **{key: getattr(current, key) for key in COMMAND_LIMITS},
        }
    else:
        # The cascade keeps its thrust limits in [controller.inner].
        source = current.inner if isinstance(current, VELOCITY_COMMAND_CONFIGS) else current
        data = {"sampling_period": current.sampling_period}
        limits = {
            key: getattr(source, key)
            for key in SHARED_SETTINGS
            if key != "sampling_period" and getattr(source, key, None) is not None
        }
        if target in VELOCITY_COMMAND_CONFIGS:
            data["inner"] = limits
        else:
            data.update({k: v for k, v in limits.items() if k in target.model_fields})
    data["kind"] = kind
    if modifiers and scenario.sensors is None:
        raise ComparisonError(
            f"--controllers: {name!r}: the modifiers {' and '.join(MODIFIERS)} need a scenario"
            " with [sensors] and an [estimator] (e.g. case1-current-ekf)"
        )
    if "offset_free" in target.model_fields:
        data["offset_free"] = OFFSET_FREE in modifiers
        if not data["offset_free"]:  # the integral action is part of the offset-free mode
            data.pop("integral_time", None)
    elif OFFSET_FREE in modifiers:
        raise ComparisonError(f"--controllers: {kind!r} has no offset-free mode")
    if OFFSET_FREE in modifiers and NO_ESTIMATOR in modifiers:
        raise ComparisonError(
            f"--controllers: {name!r}: offset-free needs the estimator's disturbance estimate"
        )
    config = target.model_validate(data)
    update: dict[str, Any] = {"controller": config}
    if NO_ESTIMATOR in modifiers:
        update["estimator"] = None
    variant = scenario.model_copy(update=update)
    try:
        variant.check_feedback()
    except ValueError as exc:
        raise ComparisonError(f"--controllers: {name!r}: {exc}") from None
    return variant


def color_for(kind: str, index: int) -> str:
    """The fixed colour of ``kind`` (a spare colour for unlisted kinds and variants)."""
    return CONTROLLER_COLORS.get(kind, _SPARE_COLORS[index % len(_SPARE_COLORS)])


@dataclass(frozen=True)
class Comparison:
    """The runs of one comparison, in the requested order."""

    scenario: Scenario
    runs: dict[str, RunOutput]

    @property
    def kinds(self) -> tuple[str, ...]:
        """Controller kinds, in order."""
        return tuple(self.runs)

    def rows(self) -> list[dict[str, Any]]:
        """One metrics row per controller, ``controller`` first."""
        return [{**run.metrics, "controller": kind} for kind, run in self.runs.items()]


def run_comparison(
    scenario: Scenario,
    kinds: Sequence[str] = DEFAULT_CONTROLLERS,
    *,
    on_run: Callable[[str], Callable[[int, int], None] | None] | None = None,
    allow_infeasible_reference: bool = False,
) -> Comparison:
    """Run every controller of ``kinds`` on ``scenario``.

    Parameters
    ----------
    scenario
        The scenario (its controller is replaced per kind, its plant is kept).
    kinds
        Controller kinds, e.g. ``("lmpc", "pid")``.
    on_run
        Called with each kind before its run; may return a per-step progress callback.
    allow_infeasible_reference
        Run a reference the vehicle cannot fly anyway (see
        :func:`~auv_lmpc.runner.run_scenario`).
    """
    runs: dict[str, RunOutput] = {}
    variants = {kind: controller_variant(scenario, kind) for kind in kinds}  # refuse first
    for kind, variant in variants.items():
        progress = on_run(kind) if on_run is not None else None
        runs[kind] = run_scenario(
            variant, on_step=progress, allow_infeasible_reference=allow_infeasible_reference
        )
    return Comparison(scenario, runs)


def metric_columns(rows: Sequence[dict[str, Any]]) -> list[str]:
    """``controller`` then every other metrics key, sorted (as in ``metrics.json``)."""
    keys = sorted({k for row in rows for k in row} - {"controller"})
    return ["controller", *keys]


def write_comparison_csv(rows: Sequence[dict[str, Any]], path: Path) -> None:
    """Write ``comparison.csv`` (full-precision numbers, empty cells for undefined)."""
    columns = metric_columns(rows)
    with Path(path).open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([format_cell(row.get(c)) for c in columns])


def write_comparison(
    comparison: Comparison, out_dir: Path, *, overwrite: bool = False
) -> list[Path]:
    """Write the comparison folder, complete or not at all (as
    :func:`~auv_lmpc.runner.write_run`); return the files written."""
    with OutputFolder(out_dir, overwrite=overwrite, command="compare").staged() as staging:
        names = [p.relative_to(staging) for p in _write_comparison_files(comparison, staging)]
    return [out_dir / name for name in names]


def _write_comparison_files(comparison: Comparison, out_dir: Path) -> list[Path]:
    written: list[Path] = []
    for kind, run in comparison.runs.items():
        written += write_run_files(run, out_dir / kind)
    results = [run.result for run in comparison.runs.values()]
    colors = [color_for(k, i) for i, k in enumerate(comparison.kinds)]
    limits = next(iter(comparison.runs.values())).limits
    name = comparison.scenario.name
    for kind in OVERLAY_KINDS:
        fname = FIGURE_KINDS[kind].file
        fig = make_figure(
            kind,
            results,
            limits,
            colors=colors,
            title=f"{name}: {FIGURE_TITLES[kind]}",
            cross_track=not comparison.scenario.reference.is_expression,
        )
        written.append(save_figure(fig, out_dir / fname))
    rows = comparison.rows()
    write_comparison_csv(rows, out_dir / "comparison.csv")
    written.append(out_dir / "comparison.csv")
    sections = [
        Section("Setup", paragraphs=comparison_intro(comparison)),
        Section("Figures", figures=list(FIGURE_CAPTIONS.items())),
        Section(
            "Metrics",
            paragraphs=[
                "Integrals over the run on the sampling grid (trapezoidal; the input held "
                "constant over each sample). Counts are numbers of sampling steps; '—' "
                "means not applicable. Explicit laws have no optimiser (solve time n/a). For "
                "`nmpc` the contraction margin is still evaluated, so its 'contraction "
                "violations' count the steps on which the unconstrained MPC did not decrease "
                "V as fast as the auxiliary law (the LMPC enforces it)."
            ],
            table=metrics_table(rows),
        ),
    ]
    written += write_reports(out_dir, f"Controller comparison — {name}", sections)
    return written


OVERLAY_KINDS = ("trajectory", "tracking_error", "control_input", "input_rate", "velocity")
"""The overlaid figures of a comparison (the kinds of :data:`auv_lmpc.plots.FIGURE_KINDS`)."""
FIGURE_CAPTIONS = {FIGURE_KINDS[k].file: FIGURE_KINDS[k].caption for k in OVERLAY_KINDS}


def comparison_intro(comparison: Comparison) -> list[str]:
    """Paragraphs describing the setup of a comparison."""
    sc = comparison.scenario
    first = next(iter(comparison.runs.values()))
    lim = first.limits
    plant = sc.plant
    if plant.is_nominal:
        plant_text = "nominal plant (no current, no external force, no mismatch, no noise)"
    else:
        parts = []
        if plant.hydrodynamic_factor != 1.0:
            parts.append(f"hydrodynamic coefficients ×{plant.hydrodynamic_factor:g}")
        if plant.current is not None:
            parts.append(f"current V_c = [{', '.join(map(str, plant.current))}] m/s")
        if plant.tau_ext is not None:
            parts.append(f"external body force [{', '.join(map(str, plant.tau_ext))}] N, N, N m")
        if plant.noise is not None:
            parts.append(
                f"measurement noise std [{', '.join(f'{v:g}' for v in plant.noise.std)}], "
                f"seed {plant.noise.seed}"
            )
        plant_text = "plant with " + "; ".join(parts) + " (controllers use the nominal model)"
    if sc.sensors is not None:
        units = {"position": "m", "heading": "rad", "velocity": "m/s", "yaw_rate": "rad/s"}
        listed = ", ".join(
            f"{name} {sensor.std:g} {units[name]} at {sensor.rate:g} Hz"  # type: ignore[attr-defined]
            for name, sensor in sc.sensors.present().items()
        )
        est = "an EKF" if sc.estimator is not None else "the latest readings (no estimator)"
        plant_text += f"; sensors (seed {sc.sensors.seed}): {listed}; the controllers see {est}"
    return [
        f"Scenario `{sc.name}`: {sc.description}",
        f"Duration {sc.duration:g} s, sampling period {sc.controller.sampling_period:g} s, "
        f"thrust limit ±{lim.magnitude[0]:g} N and step limit ±{lim.step[0]:g} N per sample "
        f"per thruster; {plant_text}.",
        "Controllers: " + ", ".join(f"`{k}`" for k in comparison.kinds) + ". Each run's "
        "trajectory.csv, metrics.json and scenario.toml are in its own subfolder; "
        "comparison.csv holds every metric at full precision.",
    ]


__all__ = [
    "CONTROLLER_COLORS",
    "DEFAULT_CONTROLLERS",
    "VELOCITY_KINDS",
    "Comparison",
    "ComparisonError",
    "controller_config_classes",
    "controller_variant",
    "default_controllers",
    "parse_controllers",
    "run_comparison",
    "write_comparison",
    "write_comparison_csv",
]
