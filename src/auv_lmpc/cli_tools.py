"""``auv-lmpc bench`` (solver timings), ``cache`` (the compiled QP data) and ``fallbacks``
(fallback rates over randomized scenarios)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from auv_lmpc.cli_common import (
    EXIT_USER_ERROR,
    check_output_path,
    console,
    load_or_exit,
    print_error,
    progress_bar,
    track,
    writing,
    written_to,
)

JsonOption = Annotated[Path | None, typer.Option("--json", help="Write the results as JSON.")]
SmokeOption = Annotated[bool, typer.Option("--smoke", help="A few steps of case1 at N = 7.")]
CaseOption = Annotated[list[str] | None, typer.Option("--case", help="Scenario (repeatable).")]
HorizonOption = Annotated[list[int] | None, typer.Option("--horizon", help="N (repeatable).")]
ModeOption = Annotated[
    list[str] | None,
    typer.Option("--mode", help="ipopt, sqp, rti, rti-c, do-mpc (repeatable)."),
]
QPOption = Annotated[
    list[str] | None,
    typer.Option("--qp-solver", help="QP solver of sqp/rti (repeatable; default auto)."),
]
CompileOption = Annotated[
    bool | None,
    typer.Option(
        "--compile/--no-compile",
        help="Compile the QP data functions with the C compiler (default: the scenario's"
        " qp.compile, auto = when a compiler is found).",
    ),
]


MarkdownOption = Annotated[
    Path | None, typer.Option("--markdown", help="Also write the table as Markdown.")
]


def bench(
    json_file: JsonOption = None,
    markdown_file: MarkdownOption = None,
    smoke: SmokeOption = False,
    case: CaseOption = None,
    horizon: HorizonOption = None,
    mode: ModeOption = None,
    qp_solver: QPOption = None,
    compile_qp: CompileOption = None,
    c_driver: Annotated[
        bool,
        typer.Option(
            "--c-driver/--no-c-driver",
            help="Also time rti-c from the generated example_main (default: on, off for --smoke).",
        ),
    ] = True,
    codegen_sweep: Annotated[
        bool,
        typer.Option(
            "--codegen-sweep",
            help="The generated C's N sweep: case1, N = 5, 7, 10, 20, 40, modes ipopt, rti"
            " (auto and daqp), rti-c with its C driver, do-mpc (--case/--horizon/--mode"
            " still override).",
        ),
    ] = False,
    campaign_bench: Annotated[
        bool,
        typer.Option(
            "--campaign",
            help="Instead: campaign throughput (steps/s per worker of rti with the DOP853 and"
            " RK4 plants and of rti-c, time shares, 1 vs 2 workers) against the targets.",
        ),
    ] = False,
) -> None:
    """Time every solver mode over full closed loops, against do-mpc; print the table."""
    from auv_lmpc import bench as bench_mod

    if campaign_bench:
        _bench_campaign(json_file)
        return

    sweep = bench_mod.CODEGEN_SWEEP if codegen_sweep else {}
    cases = case or list(sweep.get("cases", ["case1"] if smoke else bench_mod.DEFAULT_CASES))
    horizons = horizon or list(sweep.get("horizons", [7] if smoke else bench_mod.DEFAULT_HORIZONS))
    mode = mode or list(sweep.get("modes", ())) or None
    qp_solver = qp_solver or list(sweep.get("qp_solvers", ())) or None
    for name in cases:
        load_or_exit(name)
    if json_file is not None:
        check_output_path(json_file, "--json", is_file=True)
    if markdown_file is not None:
        check_output_path(markdown_file, "--markdown", is_file=True)
    try:
        report = bench_mod.run_bench(
            cases=cases,
            horizons=horizons,
            modes=mode or list(bench_mod.MODES),
            qp_solvers=qp_solver or ["auto"],
            duration=bench_mod.SMOKE_DURATION if smoke else None,
            compile_qp=compile_qp,
            c_driver=c_driver and not smoke,
            on_row=lambda r: console.print(
                escape(
                    f"  {r.case} N={r.horizon} {r.mode} {r.qp_solver}: "
                    f"median {r.step_median_ms:.3f} ms"
                ),
                highlight=False,
            ),
        )
    except bench_mod.BenchError as exc:
        print_error(str(exc))
        raise typer.Exit(EXIT_USER_ERROR) from None
    wide = Console(width=max(console.width, 150))
    wide.print(bench_mod.report_table(report))
    for line in bench_mod.exponent_lines(report):
        wide.print(escape(line), highlight=False)
    info = report.machine
    wide.print(
        f"machine: {info['cpu']} ({info['nproc']} cores), casadi {info['casadi']}, "
        f"do-mpc {info['do_mpc']}",
        highlight=False,
    )
    for note in report.notes:
        wide.print(f"note: {escape(note)}", highlight=False)
    if json_file is not None:
        with writing(json_file, "--json"):
            bench_mod.write_json(report, json_file)
        written_to("results", json_file)
    if markdown_file is not None:
        with writing(markdown_file, "--markdown"):
            bench_mod.write_markdown(report, markdown_file)
        written_to("table", markdown_file)


def _bench_campaign(json_file: Path | None) -> None:
    """``bench --campaign``: print (and optionally write) the campaign throughput."""
    import json

    from auv_lmpc.campaign.bench import run_campaign_bench
    from auv_lmpc.output_folder import write_file_atomic

    if json_file is not None:
        check_output_path(json_file, "--json", is_file=True)
    with console.status("timing closed loops and two campaigns on 1 and 2 workers ..."):
        report = run_campaign_bench()
    table = Table(title="case1: one full closed loop per worker", header_style="bold")
    heads = ("solver", "plant", "steps/s", "steps/CPU-s", "controller", "plant share")
    for head in (*heads, "bookkeeping"):
        table.add_column(head, justify="left" if head in ("solver", "plant") else "right")
    for row in report["loop"]:
        table.add_row(
            row["solver"],
            row["integrator"],
            f"{row['steps_per_s']:.0f}",
            f"{row['steps_per_cpu_s']:.0f}",
            f"{row['share_controller']:.0%}",
            f"{row['share_plant']:.0%}",
            f"{row['share_bookkeeping']:.0%}",
        )
    console.print(table)
    sc = report["scaling"]
    short, rep = sc["short"], sc["representative"]
    m = report["machine"]
    ratio = report["rti_c_over_rti"]
    targets = report["targets"]
    steps, speed = targets["rti_rk4_steps_per_s"], targets["speed_up"]
    console.print(
        f"rk4 / dop853 steps/s (rti): {report['rk4_over_dop853']:.2f}x\n"
        + (
            f"rti-c / rti steps/s (rk4): {ratio:.2f}x\n"
            if ratio is not None
            else f"rti-c: {report['rti_c']}\n"
        )
        + "".join(
            f"campaign {c['name']} ({c['runs']} runs of {c['duration_s']:g} s):"
            f" {c['workers_1_runs_per_s']:.2f} runs/s with --workers 1,"
            f" {c['workers_2_runs_per_s']:.2f} runs/s with --workers 2 ({c['speed_up']:.2f}x;"
            f" mean run {c['workers_1_run_wall_s'] * 1e3:.0f} /"
            f" {c['workers_2_run_wall_s'] * 1e3:.0f} ms,"
            f" workers busy {c['worker_busy_fraction']:.0%})\n"
            for c in (short, rep)
        )
        + f"cluster start {sc['cluster_start_s']:.1f} s (worker imports included), not counted\n"
        f"target: rti steps/s per worker (rk4) {steps['value']:.0f} >= {steps['target']:.0f}:"
        f" {'met' if steps['met'] else 'NOT met'}\n"
        f"target: --workers 2 / --workers 1 ({rep['name']}) {speed['value']:.2f}x >="
        f" {speed['target']:.1f}x:"
        f" {'met' if speed['met'] else 'NOT met'}\n"
        f"machine: {m['cpu']} ({m['nproc']} cores, load {m['load_average_1min']:.1f}"
        " when it ended; the targets need idle cores), casadi "
        f"{m['casadi']}",
        highlight=False,
    )
    if json_file is not None:
        with writing(json_file, "--json"):
            write_file_atomic(json_file, json.dumps(report, indent=2) + "\n")
        written_to("results", json_file)


cache_app = typer.Typer(
    no_args_is_help=True, help="The cache of compiled QP data (qp.compile): info, clear."
)


def _size(n_bytes: int) -> str:
    return f"{n_bytes / 1024**2:.1f} MiB" if n_bytes >= 1024**2 else f"{n_bytes / 1024:.1f} KiB"


@cache_app.command("info")
def cache_info_command() -> None:
    """Where the cache is, how many files it holds and their size."""
    from auv_lmpc.cache import MAX_AGE_DAYS, MAX_BYTES, cache_info

    info = cache_info()
    age = ""
    if info.oldest_s is not None:
        age = f", least recently used {info.oldest_s / 86400:.1f} days ago"
    console.print(
        escape(f"{info.folder}: {info.files} files, {_size(info.bytes)}{age}"), highlight=False
    )
    console.print(
        f"pruned after each compile to {_size(MAX_BYTES)}, files unused for"
        f" {MAX_AGE_DAYS:g} days removed",
        highlight=False,
    )


@cache_app.command("clear")
def cache_clear_command() -> None:
    """Remove every cached compiled file (they are rebuilt when next needed)."""
    from auv_lmpc.cache import clear_cache

    gone = clear_cache()
    console.print(
        escape(f"removed {gone.files} files ({_size(gone.bytes)}) from {gone.folder}"),
        highlight=False,
    )


def fallbacks(
    scenarios: Annotated[
        int, typer.Option("--scenarios", min=1, max=1000, help="Randomized scenarios.")
    ] = 20,
    seed: Annotated[
        int, typer.Option("--seed", min=0, help="Seed of the scenario generator (>= 0).")
    ] = 0,
    duration: Annotated[
        float, typer.Option("--duration", min=0.2, max=600.0, help="Seconds per run.")
    ] = 20.0,
    solver: Annotated[
        list[str] | None, typer.Option("--solver", help="ipopt, sqp, rti (repeatable).")
    ] = None,
    full_steps: Annotated[
        bool, typer.Option("--full-steps", help="SQP without its line search (qp.line_search).")
    ] = False,
    max_sqp_iterations: Annotated[
        int | None,
        typer.Option("--max-sqp-iterations", min=1, max=1000, help="qp.max_sqp_iterations."),
    ] = None,
    contraction: Annotated[
        str,
        typer.Option(
            "--contraction",
            help="controller.contraction of every run: instantaneous (the cases') or sampled.",
        ),
    ] = "instantaneous",
) -> None:
    """Fallback rates of the solver modes over randomized scenarios (README, Benchmarks)."""
    from auv_lmpc import fallbacks as fb
    from auv_lmpc.controllers.contraction import CONTRACTION_FORMS

    if contraction not in CONTRACTION_FORMS:
        print_error(f"--contraction: unknown {contraction!r}; use {' or '.join(CONTRACTION_FORMS)}")
        raise typer.Exit(EXIT_USER_ERROR)

    solvers = solver or list(fb.SOLVER_MODES)
    unknown = [s for s in solvers if s not in fb.SOLVER_MODES]
    if unknown:
        print_error(f"--solver: unknown {', '.join(unknown)}; use {', '.join(fb.SOLVER_MODES)}")
        raise typer.Exit(EXIT_USER_ERROR)
    if abs(duration / 0.2 - round(duration / 0.2)) > 1e-9:
        print_error("--duration: must be a whole number of 0.2 s samples, e.g. 20")
        raise typer.Exit(EXIT_USER_ERROR)
    cases = fb.random_scenarios(scenarios, seed=seed, duration=duration, contraction=contraction)
    total = len(cases) * len(solvers)
    with progress_bar("runs") as progress:
        advance = track(progress, "randomized closed loops", total)
        done: list[int] = []

        def on_run(name: str, mode: str) -> None:
            advance(len(done), total)
            done.append(1)

        qp: dict[str, Any] = {"line_search": not full_steps}
        if max_sqp_iterations is not None:
            qp["max_sqp_iterations"] = max_sqp_iterations
        rows = fb.fallback_table(cases, solvers, on_run=on_run, **qp)
        advance(total, total)
    table = Table(
        title=f"fallbacks over {scenarios} randomized scenarios (seed {seed},"
        f" {contraction} contraction)"
    )
    for col in ("solver", "runs", "steps", "fallbacks", "rate", "worst run", "runs with any"):
        table.add_column(col, justify="left" if col == "solver" else "right")
    for name, row in fb.summarise(rows).items():
        table.add_row(
            name,
            str(int(row["runs"])),
            str(int(row["steps"])),
            str(int(row["fallbacks"])),
            f"{100 * row['rate']:.1f} %",
            f"{100 * row['worst_rate']:.1f} %",
            str(int(row["runs_with_fallbacks"])),
        )
    console.print(table)
