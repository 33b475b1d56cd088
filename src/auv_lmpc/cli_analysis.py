"""``auv-lmpc roa`` (the region of attraction, sampled) and ``consistency`` (the
estimator's Monte-Carlo consistency test, EKF or UKF)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.table import Table

from auv_lmpc.certified_region import CERTIFICATE_CELL_SECONDS, CERTIFICATE_HEADING_CELLS
from auv_lmpc.cli_common import (
    QUIET,
    CertificateBoxesOption,
    CertificateCellSecondsOption,
    CertificateHeadingCellsOption,
    CertificateSecondsOption,
    LMPCScenarioArgument,
    OverwriteOption,
    SeedOption,
    SetOption,
    _fmt,
    certificate_cell,
    console,
    load_or_exit,
    out_option,
    output_folder,
    progress_bar,
    staged_outputs,
    track,
    user_errors,
    written_to,
)
from auv_lmpc.estimation.consistency import monte_carlo, plot_nees
from auv_lmpc.plots import save_figure
from auv_lmpc.roa import ROASettings, estimate_region, plot_roa, roa_summary


def roa(
    scenario: LMPCScenarioArgument,
    out: Annotated[Path | None, out_option("runs/NAME-roa-TIME")] = None,
    samples: Annotated[
        int, typer.Option("--samples", help="Simulated starts (half inside, half outside).")
    ] = 24,
    duration: Annotated[
        float, typer.Option("--duration", help="Closed-loop duration of each start (s).")
    ] = 15.0,
    velocity: Annotated[
        str,
        typer.Option(
            "--velocity", help="Initial velocity: 'sliding' (s = 0), 'reference' or 'rest'."
        ),
    ] = "sliding",
    seed: SeedOption = 0,
    certificate_seconds: CertificateSecondsOption = 120.0,
    certificate_boxes: CertificateBoxesOption = 60_000,
    certificate_cell_seconds: CertificateCellSecondsOption = CERTIFICATE_CELL_SECONDS,
    certificate_heading_cells: CertificateHeadingCellsOption = CERTIFICATE_HEADING_CELLS,
    overwrite: OverwriteOption = False,
) -> None:
    """Certify and estimate the dynamic LMPC's region of attraction; write roa.json and
    roa.png."""
    sc = load_or_exit(scenario)
    out_dir = output_folder(out, f"{sc.name}-roa", overwrite=overwrite)
    with user_errors(scenario):
        settings = ROASettings(
            samples=samples,
            duration=duration,
            velocity=velocity,
            seed=seed,
            certificate_seconds=certificate_seconds,
            certificate_boxes=certificate_boxes,
            certificate_cell_seconds=certificate_cell_seconds,
            certificate_heading_cells=certificate_heading_cells,
        )
        with progress_bar("starts") as progress:
            on_start = track(
                progress, f"{sc.name}: level search, certificate, then starts", samples
            )
            region = estimate_region(sc, settings, on_start=on_start)
    summary = roa_summary(region, sc.name, settings)
    with staged_outputs(out_dir, "roa", summary, overwrite=overwrite) as staging:
        title = f"{sc.name}: region of attraction (initial velocity: {velocity})"
        save_figure(plot_roa(region, title=title), staging / "roa.png")
    table = Table(title=escape(f"{sc.name} — region of attraction"), header_style="bold")
    table.add_column("quantity")
    table.add_column("value", justify="right")

    def converged(inside: bool) -> str:
        starts = [o for o in region.outcomes if o.inside == inside]
        return f"{sum(o.converged for o in starts)} / {len(starts)}"

    cert = summary["certificate"]
    n_cert, conv_cert = region.certified_starts()
    for name, value in (
        ("rho certified (proof)", _fmt(summary["rho_certified"])),
        (
            "certificate",
            certificate_cell(cert),
        ),
        (
            "smallest unattainable V found (certificate / sampling)",
            f"{_fmt(cert.get('rho_upper_counterexample'))} /"
            f" {_fmt(summary['rho_unattainable_found_by_sampling'])}",
        ),
        ("rho estimate (sampled; not a proof)", _fmt(summary["rho"])),
        ("V at zero position error", _fmt(summary["slice"]["V_at_zero_position_error"])),
        ("largest position error inside", _fmt(region.extent, " m")),
        ("starts inside / outside", f"{summary['n_inside']} / {summary['n_outside']}"),
        ("converged inside", converged(True)),
        ("converged outside", converged(False)),
        ("converged inside the certified level", f"{conv_cert} / {n_cert}"),
    ):
        table.add_row(name, value)
    if not QUIET["on"]:
        console.print(table)
    written_to("outputs", out_dir)


def consistency(
    scenario: Annotated[
        str,
        typer.Argument(help="Built-in scenario or TOML path with [sensors] and an [estimator]."),
    ],
    seeds: Annotated[int, typer.Option("--seeds", help="Runs (sensor seeds).")] = 50,
    first_seed: Annotated[
        int, typer.Option("--first-seed", min=0, help="First sensor seed (>= 0).")
    ] = 0,
    duration: Annotated[
        float | None, typer.Option("--duration", help="Run length (s; default: the scenario's).")
    ] = None,
    settle: Annotated[
        float, typer.Option("--settle", help="Seconds left out of the verdict at the start.")
    ] = 5.0,
    common_prior: Annotated[
        bool,
        typer.Option(
            "--common-prior",
            help="Start every run from the scenario's prior (default: each run's prior mean"
            " drawn around the truth from N(0, P0), the standard NEES protocol).",
        ),
    ] = False,
    out: Annotated[Path | None, out_option("runs/NAME-consistency-TIME")] = None,
    overwrite: OverwriteOption = False,
    settings: SetOption = None,
) -> None:
    """Monte-Carlo consistency test of the estimator (EKF or UKF: NEES against its 95 % band
    over sensor seeds, in the closed loop); write consistency.json and nees.png."""
    sc = load_or_exit(scenario, settings)
    out_dir = output_folder(out, f"{sc.name}-consistency", overwrite=overwrite)
    with user_errors(scenario):
        if duration is not None:
            sc = type(sc).model_validate({**sc.model_dump(), "duration": duration})
    with user_errors(scenario), progress_bar("runs") as progress:
        on_run = track(progress, f"{sc.name}: seeds", seeds)
        result = monte_carlo(
            sc, seeds=seeds, first_seed=first_seed, settle=settle,
            draw_prior=not common_prior, on_run=lambda i: on_run(i, seeds),
        )  # fmt: skip
    summary = result.summary()
    with staged_outputs(out_dir, "consistency", summary, overwrite=overwrite) as staging:
        plot_nees(result, staging / "nees.png")
    kind = sc.estimator.kind.upper() if sc.estimator is not None else "estimator"
    table = Table(title=escape(f"{sc.name} — {kind} consistency"), header_style="bold")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    lo, hi = result.band
    for name, value in (
        ("runs", str(len(result.seeds))),
        ("prior", summary["prior"]),
        (f"95 % band, average NEES ({summary['nees_components']} dof)", f"{lo:.2f} – {hi:.2f}"),
        ("average NEES over time", _fmt(summary["nees_time_average"])),
        ("instants inside / above / below the band", " / ".join(
            f"{100 * summary[k]:.0f} %" for k in (
                "nees_fraction_inside_band", "nees_fraction_above_band",
                "nees_fraction_below_band")
        )),
        ("consistent (>= 95 % inside, full and every block)",
         "yes" if summary["consistent"] else "no"),
        ("RMSE position / heading", f"{summary['rmse_position_mean']:.4f} m / "
         f"{summary['rmse_heading_mean']:.4f} rad"),
        ("RMSE velocity / current", f"{summary['rmse_velocity_mean']:.4f} / "
         f"{summary['rmse_current_mean']:.4f} m/s"),
        ("fallbacks / limit violations (all runs)",
         f"{summary['fallbacks_total']} / {summary['limit_violations_total']}"),
    ):  # fmt: skip
        table.add_row(name, value)
    if "mean_estimated_error_window_mean" in summary:
        table.add_row(
            "|mean estimated error| (last 20 s): mean / median / max; runs <= 1 mm",
            " / ".join(f"{1e3 * summary[f'mean_estimated_error_window_{k}']:.2f}"
                       for k in ("mean", "median", "max"))
            + f" mm; {100 * summary['mean_estimated_error_window_fraction_le_1mm']:.0f} %",
        )  # fmt: skip
    for block, fig in summary["blocks"].items():
        table.add_row(
            f"  {block} ({fig['dof']} dof): average NEES, inside / above / below",
            f"{fig['time_average']:.2f}; {100 * fig['inside']:.0f} / {100 * fig['above']:.0f}"
            f" / {100 * fig['below']:.0f} %",
        )
    if not QUIET["on"]:
        console.print(table)
    written_to("outputs", out_dir)
