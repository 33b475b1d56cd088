"""The mean estimated position error over the last 20 s, over sensor seeds, and where it
comes from (docs/estimation.md, "Mean of the estimated position error").

For each seed ``0 .. SEEDS - 1`` (the scenario's own prior, as ``auv-lmpc run``) this runs
the scenario as given (with its ``controller.integral_time``), the same without the
integral action, and the backstepping law on the same estimator (the Σ|ΔT| target's
reference), and records every correction the EKF makes to the position at a fix
(``p_hat`` after the update minus before). It prints, per variant:

* the metric ``mean_estimated_error_window`` (mm): mean, median, fraction ≤ 1 mm, largest,
  and seed 11's (the documented single run);
* ``area``: the samples for which the loop carries a correction in the estimated error,
  the least-squares slope of the window sum of ``p_hat - p_ref`` on the window sum of the
  corrections (both axes of every seed); ``fit``: their correlation;
* ``oracle``: the metric a controller that removed every correction within one sample
  would leave: the window sum of the corrections over the window's samples (mm);
* Σ|ΔT| (N), its ratio to the backstepping law's, seed by seed (mean and largest), the
  true RMS error over the window (mm) and fallbacks.

Run: ``python scripts/mean_estimated_error.py case1-current-ekf [SEEDS]`` (and
``case2-mismatch-ekf``); 20 seeds take about 3 minutes on an idle machine. ``--json FILE``
also writes every seed's figures; ``--set KEY=VALUE`` (repeatable) changes the scenario as
``auv-lmpc run --set`` does, e.g. ``--set 'controller.R=[1e-4,1e-4,1e-4,1e-4]'``;
``--variants no-integral,backstepping`` runs only those (names: ``as-given``,
``no-integral``, ``backstepping``; the ratio of Σ|ΔT| needs ``backstepping``).
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np

from auv_lmpc.cli_common import parse_overrides
from auv_lmpc.compare import controller_variant
from auv_lmpc.estimation.feedback import StateEstimator
from auv_lmpc.estimation.metrics import estimation_metrics
from auv_lmpc.estimation.sensors import Measurement
from auv_lmpc.results import result_metrics
from auv_lmpc.scenario import Scenario, load_scenario
from auv_lmpc.simulation import simulate

WINDOW = 20.0
"""s: the window of the target (``estimation_metrics``' default)."""


class RecordingEstimator:
    """An estimator passed through, recording the position corrections of its fixes."""

    def __init__(self, inner: StateEstimator) -> None:
        self.inner = inner
        self.names = inner.names
        self.corrections: list[tuple[float, float, float]] = []

    def __getattr__(self, name: str) -> Any:  # counts, restart, ...
        return getattr(self.inner, name)

    def reset(self, t0: float, state0: np.ndarray) -> None:
        self.inner.reset(t0, state0)
        self.corrections = []

    def predict(self, t: float, command: np.ndarray) -> None:
        self.inner.predict(t, command)

    def update(self, measurement: Measurement) -> bool:
        before = self.inner.state[:2]
        ok = self.inner.update(measurement)
        if measurement.sensor == "position" and ok:
            d = self.inner.state[:2] - before
            self.corrections.append((measurement.t, float(d[0]), float(d[1])))
        return ok

    state = property(lambda self: self.inner.state)
    disturbance = property(lambda self: self.inner.disturbance)
    z = property(lambda self: self.inner.z)
    std = property(lambda self: self.inner.std)
    covariance = property(lambda self: self.inner.covariance)


def one_run(scenario: Scenario) -> dict[str, Any]:
    """One closed loop with the corrections recorded; its metrics and window sums."""
    feedback = scenario.build_feedback()
    if feedback is None:
        raise SystemExit(f"{scenario.name}: needs [sensors] and an [estimator]")
    recorder = RecordingEstimator(feedback.estimator)
    feedback.estimator = recorder
    reference = scenario.build_reference()
    controller = scenario.build_controller(reference)
    plant = scenario.build_plant()
    command0 = np.zeros(len(plant.input_names))
    res = simulate(
        plant,
        controller,
        reference,
        state0=scenario.initial_state.state,
        duration=scenario.duration,
        command0=command0,
        feedback=feedback,
    )
    m = result_metrics(res, controller.limits, command0)
    m.update(estimation_metrics(res, scenario.plant.disturbances().current, window=WINDOW))
    summary = getattr(controller, "run_summary", None)
    if callable(summary):
        m.update(summary())
    last = res.t >= res.t[-1] - WINDOW - 1e-9
    assert res.estimation is not None
    e = res.estimation.values[last, :2] - res.reference.eta_d[last, :2]
    fixes = np.array(recorder.corrections).reshape(-1, 3)
    in_window = fixes[:, 0] >= res.t[-1] - WINDOW - 1e-9
    return {
        "metric_mm": 1e3 * m["mean_estimated_error_window"],
        "sum_error": e.sum(axis=0).tolist(),
        "sum_corrections": fixes[in_window, 1:].sum(axis=0).tolist(),
        "samples": int(last.sum()),
        "total_input_variation": m["total_input_variation"],
        "rms_error_window_mm": 1e3 * m["rms_error_window"],
        "fallbacks": m["fallback_count"],
        "limit_violations": m["thrust_limit_violations"] + m["rate_limit_violations"],
        "integral_max_shift_mm": 1e3 * m.get("integral_max_shift", 0.0),
    }


def variants(scenario: Scenario) -> dict[str, Scenario]:
    """The scenario as given, without its integral action, and the backstepping law."""
    ctrl = scenario.controller
    out = {"as-given": scenario}
    if getattr(ctrl, "integral_time", None) is not None:
        plain = ctrl.model_copy(update={"integral_time": None})
        out["no-integral"] = scenario.model_copy(update={"controller": plain})
    out["backstepping"] = controller_variant(scenario, "backstepping")  # the compare row
    return out


def summarise(rows: list[dict[str, Any]], base: list[dict[str, Any]] | None) -> dict[str, Any]:
    """The figures printed for one variant (``base``: the backstepping runs, if run)."""
    metric = np.array([r["metric_mm"] for r in rows])
    se = np.array([r["sum_error"] for r in rows]).ravel()
    sd = np.array([r["sum_corrections"] for r in rows]).ravel()
    n = np.array([r["samples"] for r in rows], dtype=float)
    oracle = np.linalg.norm(np.array([r["sum_corrections"] for r in rows]), axis=1) / n * 1e3
    tv = np.array([r["total_input_variation"] for r in rows])
    ratio = (
        tv / np.array([b["total_input_variation"] for b in base]) if base else np.full(1, np.nan)
    )
    seed11 = metric[11] if len(metric) > 11 else float("nan")
    return {
        "metric_mean_mm": float(metric.mean()),
        "metric_median_mm": float(np.median(metric)),
        "metric_fraction_le_1mm": float(np.mean(metric <= 1.0)),
        "metric_max_mm": float(metric.max()),
        "metric_seed11_mm": float(seed11),
        "area_samples": float(se @ sd / (sd @ sd)),
        "fit_correlation": float(np.corrcoef(se, sd)[0, 1]),
        "oracle_mean_mm": float(oracle.mean()),
        "oracle_fraction_le_1mm": float(np.mean(oracle <= 1.0)),
        "total_input_variation_mean": float(tv.mean()),
        "tv_over_backstepping_mean": float(ratio.mean()),
        "tv_over_backstepping_max": float(ratio.max()),
        "rms_error_window_mean_mm": float(np.mean([r["rms_error_window_mm"] for r in rows])),
        "fallbacks": int(sum(r["fallbacks"] for r in rows)),
        "limit_violations": int(sum(r["limit_violations"] for r in rows)),
        "integral_max_shift_mm": float(max(r["integral_max_shift_mm"] for r in rows)),
    }


def main(argv: list[str]) -> None:
    options: dict[str, list[str]] = {"--json": [], "--set": [], "--variants": []}
    rest: list[str] = []
    it = iter(argv)
    for arg in it:
        if arg in options:
            options[arg].append(next(it))
        else:
            rest.append(arg)
    argv = rest
    json_path = options["--json"][-1] if options["--json"] else None
    name = argv[0] if argv else "case1-current-ekf"
    seeds = int(argv[1]) if len(argv) > 1 else 20
    scenario = load_scenario(name)
    changes = parse_overrides(options["--set"])
    if changes:
        scenario = scenario.replace(**changes)
    if scenario.sensors is None:
        raise SystemExit(f"{name}: needs [sensors] and an [estimator]")
    chosen = [v for item in options["--variants"] for v in item.split(",")]
    runs: dict[str, list[dict[str, Any]]] = {}
    for label, variant in variants(scenario).items():
        if chosen and label not in chosen:
            continue
        sensors = variant.sensors
        assert sensors is not None
        runs[label] = [
            one_run(variant.model_copy(update={"sensors": sensors.model_copy(update={"seed": s})}))
            for s in range(seeds)
        ]
    base = runs.get("backstepping")
    out = {
        "scenario": name,
        "set": options["--set"],
        "seeds": seeds,
        **{k: summarise(v, base) for k, v in runs.items()},
    }
    print(json.dumps(out, indent=1))
    if json_path is not None:
        with open(json_path, "w", encoding="utf-8") as f:
            json.dump({**out, "runs": runs}, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1:])
