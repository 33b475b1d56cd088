"""``auv-lmpc run``, ``check``, ``show`` and ``scenarios``: one scenario, run, checked or
printed, and the list of the built-in ones."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.markup import escape
from rich.table import Table

from auv_lmpc.cli_common import (
    EXIT_USER_ERROR,
    QUIET,
    AllowInfeasibleOption,
    OverwriteOption,
    ScenarioArgument,
    SetOption,
    _fmt,
    console,
    err_console,
    exit_if_partial,
    load_or_exit,
    out_option,
    output_folder,
    print_error,
    run_with_progress,
    user_errors,
    writing,
    written_to,
)
from auv_lmpc.feasibility import check_reference
from auv_lmpc.metric_units import INPUT_UNITS
from auv_lmpc.metrics import is_thrust_input
from auv_lmpc.runner import RunOutput, write_run
from auv_lmpc.scenario import (
    builtin_scenarios,
)


def check(
    scenario: ScenarioArgument,
    settings: SetOption = None,
) -> None:
    """Check, without running, that the vehicle can fly the scenario's reference: the
    thrust (or speed and yaw rate) perfect tracking needs, as a fraction of the limits.
    Exit code 2 if it cannot (the reason and the fix are printed)."""
    sc = load_or_exit(scenario, settings, allow_infeasible_reference=True)
    with user_errors(scenario):
        reports = check_reference(sc)
    table = Table(title=escape(f"{sc.name}: reference feasibility"), header_style="bold")
    for head in ("check", "peak demand", "at t", "allowed", "first over", "verdict"):
        table.add_column(head, justify="left" if head in ("check", "verdict") else "right")
    for r in reports:
        k = r.first_violation
        table.add_row(
            r.label,
            f"{r.peak:.0%}",
            f"{r.t_peak:.4g} s",
            f"{r.allowed:.0%}",
            "—" if k is None else f"{r.t[k]:.4g} s",
            "feasible" if r.feasible else "[red]not feasible[/red]",
        )
    console.print(table)
    bad = [r for r in reports if not r.feasible]
    for r in bad:
        print_error(r.message())
    if bad:
        raise typer.Exit(EXIT_USER_ERROR)


def run(
    scenario: ScenarioArgument,
    out: Annotated[Path | None, out_option("runs/NAME-TIME")] = None,
    settings: SetOption = None,
    overwrite: OverwriteOption = False,
    allow_infeasible_reference: AllowInfeasibleOption = False,
) -> None:
    """Run a scenario and write trajectory.csv, metrics.json, scenario.toml and figures.

    Exit codes: 0 done; 2 a mistake in the scenario, an option or the output path, or a
    reference the vehicle cannot fly (nothing run); 3 the plant could not be integrated
    to the end (the partial run is written, marked "completed": false in metrics.json).
    """
    sc = load_or_exit(scenario, settings, allow_infeasible_reference=allow_infeasible_reference)
    out_dir = output_folder(out, sc.name, overwrite=overwrite)
    output = run_with_progress(sc, allow_infeasible_reference=allow_infeasible_reference)
    with writing(out_dir):
        write_run(output, out_dir, overwrite=overwrite)
    if not QUIET["on"]:
        console.print(summary_table(output.metrics, f"{sc.name} — {sc.controller.kind}", output))
    written_to("outputs", out_dir)
    exit_if_partial([output])


def _peak_rows(metrics: dict[str, Any], output: RunOutput | None) -> list[tuple[str, str]]:
    """Peak input and input step: thrusts in N; per input (own units) otherwise."""
    names = () if output is None else output.result.input_names
    if is_thrust_input(names):
        return [
            ("peak |thrust|", _fmt(metrics["max_abs_thrust"], " N")),
            ("peak |thrust step|", _fmt(metrics["max_abs_thrust_step"], " N")),
        ]

    def per_input(key: str) -> str:
        return ", ".join(
            f"{n} {_fmt(metrics[key.format(n)], ' ' + INPUT_UNITS[n[0]])}" for n in names
        )

    return [
        ("peak |input|", per_input("max_abs_{}_command")),
        ("peak |input step|", per_input("max_abs_{}_command_step")),
    ]


def _fallbacks_cell(metrics: dict[str, Any], output: RunOutput | None) -> str:
    """The fallback count and, if any, how many of each kind (``5 (deadline 5)``)."""
    count = str(metrics["fallback_count"])
    if output is None or not metrics["fallback_count"]:
        return count
    kinds = Counter(
        s.value.removeprefix("fallback-") for s in output.result.status if s.is_fallback
    )
    return f"{count} ({', '.join(f'{k} {n}' for k, n in sorted(kinds.items()))})"


def summary_table(metrics: dict[str, Any], title: str, output: RunOutput | None = None) -> Table:
    """The end-of-run summary (``output``: labels the inputs of a non-thrust vehicle)."""
    table = Table(title=escape(title), show_header=True, header_style="bold")
    table.add_column("metric")
    table.add_column("value", justify="right")
    thrusts = output is None or output.result.tau is not None
    size = "thrust" if thrusts else "magnitude"
    limit = "thrust" if "thrust_limit_violations" in metrics else "command"
    rows = [
        ("position IAE", _fmt(metrics["iae_position"], " m·s")),
        ("position RMSE", _fmt(metrics["rmse_position"], " m")),
        ("final position error", _fmt(metrics["final_position_error"], " mm", 1e3)),
        ("converged within 5 cm at", _fmt(metrics["convergence_time_s"], " s")),
        *_peak_rows(metrics, output),
        (
            f"limit violations ({size} / rate)",
            f"{metrics[f'{limit}_limit_violations']} / {metrics['rate_limit_violations']}",
        ),
        (
            f"steps at {size} / rate limit / contraction",
            f"{metrics[f'{limit}_limit_active_steps']} / {metrics['rate_limit_active_steps']} / "
            f"{metrics['contraction_active_steps']} of {metrics['steps']}",
        ),
        ("fallbacks", _fallbacks_cell(metrics, output)),
        ("contraction violations", str(metrics["contraction_violations"])),
        (
            "solve time median / p95 / max",
            " / ".join(
                _fmt(metrics[k], " ms", 1e3, 3)
                for k in ("solve_time_median_s", "solve_time_p95_s", "solve_time_max_s")
            ),
        ),
    ]
    for name, value in rows:
        table.add_row(name, value)
    return table


def show(
    name: Annotated[str, typer.Argument(help="A built-in scenario or vehicle name.")],
) -> None:
    """Print a built-in scenario (or vehicle) as a commented TOML template to start from."""
    from auv_lmpc.templates import TemplateError, template

    try:
        text = template(name)
    except TemplateError as exc:
        err_console.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False)
        raise typer.Exit(EXIT_USER_ERROR) from None
    typer.echo(text, nl=False)


def scenarios() -> None:
    """List the built-in scenarios (the paper's cases first)."""
    table = Table(show_header=True, header_style="bold")
    table.add_column("name")
    table.add_column("description")
    for name, description in builtin_scenarios().items():
        table.add_row(name, escape(description))
    console.print(table)
