"""The unit of every ``metrics.json`` key, written into the file itself as ``units``.

``metrics.json`` holds a run's metrics (:mod:`auv_lmpc.metrics`), the estimator's
(:mod:`auv_lmpc.estimation.metrics`), the controller's run-level record
(``run_summary()``), the reference check (:func:`auv_lmpc.feasibility.feasibility_summary`)
and labels. :func:`metric_units` gives each key its unit: SI units, ``steps`` for
counts of control steps, ``count`` for other counts, ``1`` for dimensionless ratios,
``bool`` and ``text``. A key without a unit here maps to ``None``; the tests run every
kind of scenario and check that none does, so a new key must be given its unit here.

Examples
--------
>>> metric_units({"iae_position": 0.7, "max_abs_thrust": 500.0, "max_abs_u_command": 1.2})
{'iae_position': 'm·s', 'max_abs_thrust': 'N', 'max_abs_u_command': 'm/s'}
>>> metric_unit("reference_peak_thrust_time_s"), metric_unit("u_command_effort")
('s', 'm²/s')
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

INPUT_UNITS = {"T": "N", "u": "m/s", "v": "m/s", "r": "rad/s"}
"""Unit of an input column by its first letter: thrusts ``T1..Tn`` in N, the kinematic
vehicle's commands ``u`` (surge speed) in m/s and ``r`` (yaw rate) in rad/s."""

METRIC_UNITS: dict[str, str] = {
    # labels and run status
    "controller": "text",
    "scenario": "text",
    "completed": "bool",
    "stopped_at_s": "s",
    "stop_reason": "text",
    "duration_s": "s",
    "steps": "steps",
    # tracking (auv_lmpc.metrics)
    "iae_position": "m·s",
    "rmse_position": "m",
    "iae_heading": "rad·s",
    "rmse_heading": "rad",
    "final_position_error": "m",
    "final_heading_error": "rad",
    "max_position_error_after_5s": "m",
    "convergence_time_s": "s",
    "iae_cross_track": "m·s",
    "rmse_cross_track": "m",
    "rmse_along_track": "m",
    "max_abs_cross_track": "m",
    # thrust inputs (auv_lmpc.metrics.input_metrics)
    "control_effort": "N²·s",
    "total_input_variation": "N",
    "max_abs_thrust": "N",
    "max_abs_thrust_step": "N per sample",
    "thrust_limit_violations": "steps",
    "thrust_limit_active_steps": "steps",
    # command inputs (kinematic vehicle)
    "command_limit_violations": "steps",
    "command_limit_active_steps": "steps",
    # limits, solver, contraction
    "rate_limit_violations": "steps",
    "rate_limit_active_steps": "steps",
    "fallback_count": "steps",
    "contraction_active_steps": "steps",
    "contraction_violations": "steps",
    "saturated_steps": "steps",
    "deadline_misses": "steps",
    "solve_time_median_s": "s",
    "solve_time_p95_s": "s",
    "solve_time_max_s": "s",
    # controllers' run_summary()
    "qp_data_compiled": "bool",
    "generated_c": "bool",
    "candidate_clipped_steps": "steps",
    "bounded_law_speed_bound": "m/s",
    "bounded_law_yaw_rate_bound": "rad/s",
    "bounded_law_within_magnitude_limits": "bool",
    # reference check (auv_lmpc.feasibility)
    "reference_feasible": "bool",
    "reference_allowed_fraction": "1",
    "reference_peak_demand_fraction": "1",
    # estimation (auv_lmpc.estimation.metrics, SensorFeedback.summary)
    "estimate_rmse_position": "m",
    "estimate_rmse_heading": "rad",
    "estimate_rmse_velocity": "m/s",
    "estimate_rmse_current": "m/s",
    "estimate_nees_mean": "1",
    "rms_error_window": "m",
    "estimate_rmse_position_window": "m",
    "mean_estimated_error_window": "m",
    "mean_estimated_error_window_x": "m",
    "mean_estimated_error_window_y": "m",
    "dropout_max_position_error": "m",
    "dropout_max_estimate_error": "m",
    "dropout_max_position_std": "m",
    "predropout_max_position_error": "m",
    "predropout_max_estimate_error": "m",
    "estimator_updates": "count",
    "estimator_rejected": "count",
    "estimator_forced": "count",
    "estimator_repaired": "count",
    "disturbance_held": "steps",
    "state_held": "steps",
    "sensor_outliers": "count",
}
"""Units of the keys with fixed names (the patterned ones: :func:`metric_unit`)."""

_REFERENCE_PEAK = re.compile(r"reference_peak_[a-z_]+?_(fraction|time_s)")
_COMMAND = re.compile(r"(max_abs_)?([a-z])_command(_effort|_variation|_step)?")


def _command_unit(name: str, what: str) -> str | None:
    unit = INPUT_UNITS.get(name)
    if unit is None or name == "T":
        return None
    base = unit.split("/")[0]
    return {
        "": unit,
        "_step": f"{unit} per sample",
        "_variation": unit,
        "_effort": f"{base}²/s",
    }[what]


def metric_unit(key: str) -> str | None:
    """The unit of one ``metrics.json`` key, ``None`` if it has none here.

    Examples
    --------
    >>> metric_unit("max_abs_r_command_step"), metric_unit("r_command_effort")
    ('rad/s per sample', 'rad²/s')
    >>> metric_unit("no_such_key") is None
    True
    """
    if key in METRIC_UNITS:
        return METRIC_UNITS[key]
    peak = _REFERENCE_PEAK.fullmatch(key)
    if peak:
        return "1" if peak.group(1) == "fraction" else "s"
    command = _COMMAND.fullmatch(key)
    if command:
        prefix, name, what = command.groups()
        if prefix and what in ("_effort", "_variation"):
            return None
        if not prefix and what in (None, "_step"):
            return None
        return _command_unit(name, what or "")
    return None


def metric_units(metrics: Mapping[str, Any]) -> dict[str, str | None]:
    """``{key: unit}`` for every key of ``metrics`` (the ``units`` entry of
    ``metrics.json``)."""
    return {key: metric_unit(key) for key in metrics if key != "units"}


__all__ = ["INPUT_UNITS", "METRIC_UNITS", "metric_unit", "metric_units"]
