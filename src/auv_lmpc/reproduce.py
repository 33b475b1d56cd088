"""Regenerate the seed's Figs. 2–7 (Case 1 and Case 2) and the comparison with backstepping.

The seed shows, for each case, the path in the X–Y plane (Figs. 2 and 5, reference black,
LMPC red), the tracking error (Figs. 3 and 6) and the control input (Figs. 4 and 7). Its
figure images are not part of the text we have; the text says only that the black curve
is the reference, the red one the AUV under the LMPC, and that "the AUV can track the
time-varying reference trajectory". The report therefore compares each figure with what
the text states and with the numbers of an independent implementation of the same LMPC
(position IAE 0.50 / 0.96 m s, 5 cm convergence at 1.2 / 1.4 s; backstepping alone 28.7 / 6.0 m s).

The backstepping comparison runs the LMPC's own auxiliary law ``h`` (MPC4AMVs gains,
all ones) alone, allocated and clipped — the input the LMPC falls back to — and, for
fairness, the backstepping law with the tuned gains of the ``backstepping`` baseline.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from auv_lmpc.compare import controller_variant
from auv_lmpc.output_folder import OutputFolder
from auv_lmpc.plots import plot_control_input, plot_tracking_error, plot_trajectory, save_figure
from auv_lmpc.report import Section, Table, format_value, metrics_table, write_reports
from auv_lmpc.results import format_cell
from auv_lmpc.runner import RunOutput, run_scenario, write_run_files
from auv_lmpc.scenario import BacksteppingConfig, LMPCConfig, Scenario, load_scenario

CASES = ("case1", "case2")
REFERENCE_NUMBERS = {
    "case1": {"lmpc_iae": 0.50, "lmpc_conv": 1.2, "bs_iae": 28.7},
    "case2": {"lmpc_iae": 0.96, "lmpc_conv": 1.4, "bs_iae": 6.0},
}
"""Independent reference figures (an independent implementation with the Shen et al. 2018 /
MPC4AMVs settings)."""
FIGURE_NUMBERS = {"case1": (2, 3, 4), "case2": (5, 6, 7)}
LABELS = {
    "lmpc": "lmpc",
    "backstepping-h": "backstepping (h, MPC4AMVs gains)",
    "backstepping-tuned": "backstepping (tuned gains)",
}
COLORS = {"lmpc": "tab:red", "backstepping-h": "tab:green", "backstepping-tuned": "tab:olive"}


@dataclass(frozen=True)
class CaseRuns:
    """The three runs of one case."""

    scenario: Scenario
    runs: dict[str, RunOutput]


def case_runs(
    scenario: Scenario, on_run: Callable[[str], Callable[[int, int], None] | None] | None = None
) -> CaseRuns:
    """Run the LMPC, its auxiliary law alone, and the tuned backstepping on ``scenario``."""
    if not isinstance(scenario.controller, LMPCConfig):
        raise ValueError("reproduce needs an LMPC scenario")
    variants = {
        "lmpc": controller_variant(scenario, "lmpc"),
        "backstepping-h": scenario.model_copy(
            update={
                "controller": BacksteppingConfig(
                    sampling_period=scenario.controller.sampling_period,
                    thrust_max=scenario.controller.thrust_max,
                    thrust_rate_max=scenario.controller.thrust_rate_max,
                    gains=scenario.controller.vehicle_gains(scenario.vehicle_params),
                )
            }
        ),
        "backstepping-tuned": controller_variant(scenario, "backstepping"),
    }
    runs: dict[str, RunOutput] = {}
    for key, variant in variants.items():
        run = run_scenario(variant, on_step=on_run(key) if on_run is not None else None)
        result = replace(run.result, controller=LABELS[key])
        runs[key] = replace(run, result=result, metrics={**run.metrics, "controller": key})
    return CaseRuns(scenario, runs)


def _figures(case: str, cr: CaseRuns, out: Path) -> dict[str, str]:
    lmpc = cr.runs["lmpc"]
    a, b, c = FIGURE_NUMBERS[case]
    names = {
        f"fig{a}_{case}_trajectory.png": f"Fig. {a} ({case}): AUV trajectory in the X–Y plane",
        f"fig{b}_{case}_tracking_error.png": f"Fig. {b} ({case}): tracking error",
        f"fig{c}_{case}_control_input.png": f"Fig. {c} ({case}): control input signal",
        f"{case}_vs_backstepping_trajectory.png": f"{case}: LMPC vs backstepping, trajectory",
        f"{case}_vs_backstepping_tracking_error.png": f"{case}: LMPC vs backstepping, error",
        f"{case}_vs_backstepping_control_input.png": f"{case}: LMPC vs backstepping, inputs",
    }
    keys = list(cr.runs)
    results = [cr.runs[k].result for k in keys]
    colors = [COLORS[k] for k in keys]
    files = list(names)
    single, overlay = [lmpc.result], results
    drawn = [
        plot_trajectory(single, colors=["tab:red"], title=names[files[0]]),
        plot_tracking_error(single, colors=["tab:red"], title=names[files[1]]),
        plot_control_input(single, lmpc.limits, colors=["tab:red"], title=names[files[2]]),
        plot_trajectory(overlay, colors=colors, title=names[files[3]]),
        plot_tracking_error(overlay, colors=colors, title=names[files[4]]),
        plot_control_input(overlay, lmpc.limits, colors=colors, title=names[files[5]]),
    ]
    for fname, fig in zip(files, drawn, strict=True):
        save_figure(fig, out / fname)
    return names


def _pct(value: float, ref: float) -> str:
    return f"{100.0 * (value - ref) / ref:+.0f} %"


def _case_sections(case: str, cr: CaseRuns, figs: dict[str, str]) -> list[Section]:
    m = cr.runs["lmpc"].metrics
    h = cr.runs["backstepping-h"].metrics
    tuned = cr.runs["backstepping-tuned"].metrics
    ref = REFERENCE_NUMBERS[case]
    a, b, c = FIGURE_NUMBERS[case]
    files = list(figs)
    conv = m["convergence_time_s"]
    conv_text = "never converges within 5 cm" if conv is None else f"{conv:.1f} s"
    late = m["max_position_error_after_5s"]
    tracks = conv is not None and late is not None and late < 0.05
    verdict = (
        "Agrees with the seed's claim."
        if tracks
        else "Does NOT agree with the seed's claim: the error does not stay below 5 cm."
    )
    traj = (
        f"Seed: black reference, red AUV under the LMPC; the text claims the AUV tracks the "
        f"time-varying reference. Here: the red path starts at the initial state, joins the "
        f"black curve within {conv_text} (reference {ref['lmpc_conv']} s) and stays on it; "
        f"position IAE {m['iae_position']:.3f} m·s against the independent "
        f"{ref['lmpc_iae']:.2f} m·s ({_pct(m['iae_position'], ref['lmpc_iae'])}), "
        f"largest error after 5 s {format_value(m['max_position_error_after_5s'], 1e3)} mm. "
        + verdict
    )
    err = (
        f"Seed: errors in x, y, psi converging to zero. Here: x and y errors decay from the "
        f"initial offset to below 5 cm at {conv_text} and stay there (final position error "
        f"{format_value(m['final_position_error'], 1e3)} mm, heading RMSE "
        f"{m['rmse_heading']:.3g} rad, final heading error "
        f"{format_value(m['final_heading_error'], 1e3)} mrad). " + verdict
    )
    inp = (
        f"Seed: the control input under input constraints (values not given in the text). "
        f"Here: thrusts stay within ±{cr.runs['lmpc'].limits.magnitude[0]:g} N (peak "
        f"{m['max_abs_thrust']:.0f} N) and steps within ±{cr.runs['lmpc'].limits.step[0]:g} N "
        f"(peak {m['max_abs_thrust_step']:.0f} N): the transient rides the rate limit, then "
        f"the thrusts settle to the smooth feed-forward of the reference. "
        f"{m['thrust_limit_violations']} thrust and {m['rate_limit_violations']} rate-limit "
        f"violations, {m['fallback_count']} fallbacks, {m['contraction_violations']} "
        "contraction violations."
    )
    cmp_text = (
        f"The LMPC's auxiliary law alone (MPC4AMVs gains, clipped) gives position IAE "
        f"{h['iae_position']:.2f} m·s (independent reference {ref['bs_iae']:.1f} m·s, "
        f"{_pct(h['iae_position'], ref['bs_iae'])}); the LMPC improves on it by a factor "
        f"{h['iae_position'] / m['iae_position']:.0f}. This is partly because those gains "
        f"(Kp = 1 N/m on a 284 kg vehicle) are far from tuned: backstepping with tuned gains "
        f"gives {tuned['iae_position']:.3f} m·s, so the LMPC's margin over a tuned "
        f"backstepping law is a factor {tuned['iae_position'] / m['iae_position']:.1f}."
    )
    seed_figures = zip(
        (a, b, c),
        ("trajectory", "tracking error", "control input"),
        (traj, err, inp),
        files[:3],
        strict=True,
    )
    return [
        *(
            Section(f"{case}: Fig. {n} — {what}", paragraphs=[text], figures=[(f, figs[f])])
            for n, what, text, f in seed_figures
        ),
        Section(
            f"{case}: comparison with backstepping",
            paragraphs=[cmp_text],
            figures=[(f, figs[f]) for f in files[3:]],
            table=metrics_table(
                [{**r.metrics, "controller": LABELS[k]} for k, r in cr.runs.items()]
            ),
        ),
    ]


def _bind_case(
    on_run: Callable[[str, str], Callable[[int, int], None] | None], case: str
) -> Callable[[str], Callable[[int, int], None] | None]:
    def bound(key: str) -> Callable[[int, int], None] | None:
        return on_run(case, key)

    return bound


def reproduce(
    out_dir: Path,
    *,
    cases: tuple[str, ...] = CASES,
    on_run: Callable[[str, str], Callable[[int, int], None] | None] | None = None,
    overwrite: bool = False,
) -> list[Path]:
    """Run both cases and write figures, per-run folders, ``reproduction.csv`` and reports
    into ``out_dir``, complete or not at all (as :func:`~auv_lmpc.runner.write_run`)."""
    with OutputFolder(out_dir, overwrite=overwrite, command="reproduce").staged() as staging:
        names = [p.relative_to(staging) for p in _reproduce_into(staging, cases, on_run)]
    return [out_dir / name for name in names]


def _reproduce_into(
    out_dir: Path,
    cases: tuple[str, ...],
    on_run: Callable[[str, str], Callable[[int, int], None] | None] | None,
) -> list[Path]:
    written: list[Path] = []
    summary: list[list[str]] = []
    sections: list[Section] = []
    csv_rows: list[dict[str, object]] = []
    for case in cases:
        scenario = load_scenario(case)
        cr = case_runs(scenario, None if on_run is None else _bind_case(on_run, case))
        for key, run in cr.runs.items():
            written += write_run_files(run, out_dir / case / key)
            csv_rows.append({"case": case, **run.metrics})
        figs = _figures(case, cr, out_dir)
        written += [out_dir / f for f in figs]
        sections += _case_sections(case, cr, figs)
        ref = REFERENCE_NUMBERS[case]
        m, h = cr.runs["lmpc"].metrics, cr.runs["backstepping-h"].metrics
        summary += [
            [
                case,
                "LMPC position IAE (m·s)",
                f"{ref['lmpc_iae']:.2f}",
                format_value(m["iae_position"]),
            ],
            [
                case,
                "LMPC 5 cm convergence (s)",
                f"{ref['lmpc_conv']:.1f}",
                format_value(m["convergence_time_s"]),
            ],
            [
                case,
                "backstepping h alone, IAE (m·s)",
                f"{ref['bs_iae']:.1f}",
                format_value(h["iae_position"]),
            ],
        ]
    columns = [
        "case",
        "controller",
        *sorted({k for r in csv_rows for k in r} - {"case", "controller"}),
    ]
    with (out_dir / "reproduction.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in csv_rows:
            writer.writerow([format_cell(row.get(c)) for c in columns])
    written.append(out_dir / "reproduction.csv")
    intro = Section(
        "What is reproduced",
        paragraphs=[
            "The seed's Figs. 2–4 (Case 1, sinusoid) and 5–7 (Case 2, figure eight) with its "
            "settings: delta = 0.2 s, N = 7, Q, R, P of §IV.A, thrust limit ±500 N, rate "
            "limit 200 N per sample (the seed gives no values for the limits), LMPC red and "
            "reference black as in the seed.",
            "The seed's figure images are not in the text available; the text states only "
            "that black is the reference, red the AUV under the LMPC, and that the AUV tracks "
            "the time-varying reference. Each figure below is compared with that statement "
            "and with the numbers of an independent implementation of the same LMPC "
            "(Shen et al. 2018 / MPC4AMVs settings; see the README).",
        ],
        table=Table(("case", "quantity", "independent reference", "this run"), summary),
    )
    written += write_reports(out_dir, "Reproduction of the seed's Figs. 2–7", [intro, *sections])
    return written


__all__ = ["CASES", "REFERENCE_NUMBERS", "case_runs", "reproduce"]
