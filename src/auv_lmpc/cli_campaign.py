"""``auv-lmpc campaign`` (robustness campaigns over randomized closed loops) and
``campaigns`` (the built-in ones)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import ValidationError
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from auv_lmpc.cli_common import (
    EXIT_USER_ERROR,
    QUIET,
    _fmt,
    check_output_path,
    console,
    default_out_dir,
    err_console,
    out_option,
    print_error,
    writing,
)


def campaign(
    source: Annotated[str, typer.Argument(help="Built-in campaign name or TOML path.")],
    out: Annotated[Path | None, out_option("runs/NAME-TIME")] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            min=1,
            help="Local worker processes (default: one per core; 1: in-process, without Dask).",
        ),
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Dask scheduler address, tcp://HOST:8786.")
    ] = None,
    resume: Annotated[
        Path | None, typer.Option("--resume", help="Continue the campaign in this folder.")
    ] = None,
    chunk_size: Annotated[
        int | None, typer.Option("--chunk-size", min=1, help="Runs per task (default: auto).")
    ] = None,
) -> None:
    """Run a robustness campaign: many randomized closed loops, every controller on every
    draw; write runs.parquet, summary.json, report.md/.html and worst/."""
    from auv_lmpc.campaign.config import CampaignError, format_campaign_error, load_campaign
    from auv_lmpc.campaign.engine import run_campaign
    from auv_lmpc.campaign.report import write_outputs

    if workers is not None and scheduler is not None:
        print_error("give --workers or --scheduler, not both")
        raise typer.Exit(EXIT_USER_ERROR)
    if resume is not None and out is not None and resume != out:
        print_error("--resume DIR writes into DIR; leave out --out")
        raise typer.Exit(EXIT_USER_ERROR)
    try:
        config = load_campaign(source)
    except ValidationError as exc:
        err_console.print(
            f"[red]error:[/red] {format_campaign_error(source, exc)}", highlight=False
        )
        raise typer.Exit(EXIT_USER_ERROR) from None
    except CampaignError as exc:
        print_error(str(exc))
        raise typer.Exit(EXIT_USER_ERROR) from None
    out_dir = resume if resume is not None else (out or default_out_dir(config.name))
    if resume is None and (out_dir / "campaign.toml").is_file():
        print_error(
            f"--out {str(out_dir)!r} holds a campaign already: continue it with --resume"
            f" {out_dir}, or choose a new folder"
        )
        raise typer.Exit(EXIT_USER_ERROR)
    if resume is None:
        check_output_path(out_dir, overwrite_hint=None)
    elif not (resume / "campaign.toml").is_file():
        print_error(f"--resume {str(resume)!r}: no campaign.toml there; give a campaign folder")
        raise typer.Exit(EXIT_USER_ERROR)
    columns: list[Any] = [
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} runs"),
        TextColumn("{task.fields[rate]}"),
        TextColumn("failures {task.fields[failures]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    ]
    with Progress(*columns, console=console, disable=QUIET["on"]) as progress:
        task = progress.add_task(config.name, total=None, rate="", failures=0)
        start: list[tuple[float, int]] = []

        def on_progress(done: int, total: int, failures: int) -> None:
            now = time.perf_counter()
            if not start:
                start.append((now, done))
            t0, d0 = start[0]
            rate = f"{(done - d0) / (now - t0):.2f} runs/s" if now > t0 and done > d0 else ""
            progress.update(task, completed=done, total=total, rate=rate, failures=failures)

        try:
            with writing(out_dir, "--out"):
                result = run_campaign(
                    config,
                    out_dir,
                    workers=workers,
                    scheduler=scheduler,
                    resume=resume is not None,
                    chunk_size=chunk_size,
                    on_progress=on_progress,
                )
        except CampaignError as exc:
            print_error(str(exc))
            raise typer.Exit(EXIT_USER_ERROR) from None
    with writing(out_dir, "--out"):
        summary = write_outputs(result, out_dir)
    table = Table(title=f"{config.name}: {len(result.table)} runs", header_style="bold")
    for head in ("controller", "success rate", "95 % CI", "IAE p50", "IAE p90", "raised"):
        table.add_column(head, justify="left" if head == "controller" else "right")
    for kind, s in summary["controllers"].items():
        iae = s["quantiles"].get("iae_position", {})
        table.add_row(
            kind,
            _fmt(s["success_rate"]),
            "[{:.3f}, {:.3f}]".format(*s["success_rate_ci95"]),
            _fmt(iae.get("p50"), " m·s"),
            _fmt(iae.get("p90"), " m·s"),
            str(s["errors"]),
        )
    if not QUIET["on"]:
        console.print(table)
    console.print(
        f"{result.runs_executed} runs in {result.wall_time_s:.1f} s on {result.workers}; "
        f"outputs written to [bold]{escape(str(out_dir))}[/bold]",
        highlight=False,
    )


def campaigns() -> None:
    """List the built-in campaigns."""
    from auv_lmpc.campaign.config import builtin_campaigns

    table = Table(show_header=True, header_style="bold")
    table.add_column("name")
    table.add_column("description")
    for name, description in builtin_campaigns().items():
        table.add_row(name, description)
    console.print(table)
