"""``auv-lmpc codegen SCENARIO --out DIR``: write (and build) the scenario's C package."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer


def codegen(
    scenario: Annotated[
        str, typer.Argument(help="Built-in scenario name or TOML path (kind = 'lmpc'/'nmpc').")
    ],
    out: Annotated[Path, typer.Option("--out", help="Folder of the C package.")],
    build: Annotated[
        bool | None,
        typer.Option(
            "--build/--no-build",
            help="Compile the package and run example_main once (default: when a C compiler"
            " is found).",
        ),
    ] = None,
    cross: Annotated[
        bool,
        typer.Option(
            "--cross",
            help="Also compile with every cross compiler found (aarch64-linux-gnu-gcc,"
            " arm-none-eabi-gcc for a Cortex-M7) and report the code size.",
        ),
    ] = False,
    overwrite: Annotated[
        bool,
        typer.Option(
            "--overwrite",
            help="Replace an existing package folder written by auv-lmpc codegen (default:"
            " refuse a non-empty --out).",
        ),
    ] = False,
) -> None:
    """Write the scenario's dynamic LMPC (real-time iteration) as a C99 package: lmpc.h/.c,
    the generated CasADi functions, DAQP, example_main.c, Makefile, CMakeLists.txt, README.md.

    The package is generated and built in a staging folder beside ``--out`` and moved into
    place with its ``manifest.json`` at the end: an interrupted or failed codegen leaves no
    folder at ``--out``."""
    from auv_lmpc.cli import (
        EXIT_USER_ERROR,
        QUIET,
        check_output_path,
        console,
        err_console,
        load_or_exit,
        user_errors,
        writing,
    )
    from auv_lmpc.cli_common import written_to
    from auv_lmpc.codegen import build as cbuild
    from auv_lmpc.codegen.controller import check_config, check_supported
    from auv_lmpc.codegen.generate import CodegenOptions, write_package
    from auv_lmpc.output_folder import OutputFolder
    from auv_lmpc.scenario import LMPCConfig, step_count

    sc = load_or_exit(scenario)
    cfg = sc.controller
    if not isinstance(cfg, LMPCConfig):
        err_console.print(
            f"[red]error:[/red] controller.kind = {cfg.kind!r}: codegen writes the dynamic LMPC;"
            " use a scenario with controller.kind = 'lmpc' (or 'nmpc')",
            highlight=False,
        )
        raise typer.Exit(EXIT_USER_ERROR)
    check_output_path(out, overwrite=overwrite)
    cc = cbuild.find_compiler()
    if build and cc is None:
        err_console.print(
            "[red]error:[/red] --build needs a C compiler and none was found (set CC, or "
            "install gcc); --no-build writes the package only",
            highlight=False,
        )
        raise typer.Exit(EXIT_USER_ERROR)
    compilers = cbuild.available_cross_compilers() if cross else []
    if cross and not compilers:
        err_console.print(
            "[red]error:[/red] --cross: no cross compiler found (tried "
            + ", ".join(cbuild.CROSS_COMPILERS)
            + "); install one, e.g. apt-get install gcc-aarch64-linux-gnu",
            highlight=False,
        )
        raise typer.Exit(EXIT_USER_ERROR)
    folder = OutputFolder(out, overwrite=overwrite, command="codegen")
    with writing(out), folder.staged() as staging:
        with user_errors(scenario):
            check_config(cfg, standalone=True)
            problem = cfg.problem(sc.vehicle_params, sc.build_reference())
            check_supported(problem)
            package = write_package(
                problem,
                staging,
                options=CodegenOptions(
                    cfg.qp.max_sqp_iterations, cfg.qp.sqp_tol, cfg.deadline, cfg.qp.line_search
                ),
                scenario_name=sc.name,
                scenario_arg=scenario,
                example_steps=step_count(sc),
                initial_state=sc.initial_state.state,
            )
        table = _package_table(sc.name, out, package)
        if build or (build is None and cc is not None):
            with user_errors(scenario):
                exe = cbuild.build_example(staging, cc)
                cbuild.build_shared(staging, cc)
                timing = cbuild.run_example(exe.parent)
            _record_timing(staging, timing, table)
            _static_bounds(staging, staging, str(cc), (), table)
        elif cc is None:
            table.add_row("build", "skipped: no C compiler found (set CC)")
        for compiler in compilers:
            with user_errors(scenario):
                size = cbuild.cross_build(staging, compiler)
            label = " ".join((compiler, *cbuild.optimisation(compiler), *size.flags))
            table.add_row(
                f"code size, {label} (text / data / bss): controller",
                f"{size.text} / {size.data} / {size.bss} bytes",
            )
            table.add_row(
                "    DAQP",
                f"{size.daqp_text} / {size.daqp_data} / {size.daqp_bss} bytes",
            )
            _static_bounds(staging, size.folder, compiler, size.flags, table)
    if not QUIET["on"]:
        console.print(table)
    written_to("C package", Path(out), " (see its README.md)")


def _package_table(name: str, out: Path, package: Any) -> Any:
    """The summary table of a generated package: sizes and memory."""
    from rich.table import Table

    from auv_lmpc.codegen.generate import daqp_bytes, memory_bytes

    s = package.sizes
    table = Table(title=f"{name}: C package in {out}", header_style="bold")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("horizon N / thrusters / QP variables", f"{s['N']} / {s['NU']} / {s['NZ']}")
    table.add_row("files", str(len(package.files)))
    table.add_row(
        "static lmpc_memory (64-bit / 32-bit targets)",
        f"{memory_bytes(s)} / {memory_bytes(s, pointer_bytes=4)} bytes",
    )
    table.add_row(
        "DAQP workspace (malloc'ed once by lmpc_init)", f"{daqp_bytes(s['NZ'], s['NA'])} bytes"
    )
    return table


def _record_timing(package: Path, timing: Any, table: Any) -> None:
    """Write ``example_main``'s run into the package (``trajectory.csv``, a README section)
    and the table."""
    from auv_lmpc.bench import machine_info
    from auv_lmpc.codegen import build as cbuild

    cpu = machine_info()["cpu"] or "unknown CPU"
    (package / "trajectory.csv").write_text(timing.csv)
    with (package / "README.md").open("a") as readme:
        readme.write(
            "\n## Timings measured when generated\n\n"
            f"`auv-lmpc codegen` built the package with `cc {' '.join(cbuild.OPT)}` and ran"
            " `./example_main`"
            f" once on the generating machine ({cpu}): `lmpc_step` median"
            f" {timing.median_us:.1f} µs, p95 {timing.p95_us:.1f} µs, max"
            f" {timing.max_us:.1f} µs over the {timing.steps} steps of the scenario"
            " (the first, a start from the auxiliary roll-out, included; the machine"
            " may have been busy). Measure on the target with"
            " `./example_main STEPS REPEATS`.\n"
        )
    table.add_row(
        f"example_main: lmpc_step over {timing.steps} steps (median / p95 / max)",
        f"{timing.median_us:.1f} / {timing.p95_us:.1f} / {timing.max_us:.1f} µs",
    )


def _static_bounds(
    package: Path, folder: Path, compiler: str, flags: tuple[str, ...], table: Any
) -> None:
    """Add the stack bound and the allocation proof of ``folder``'s build to the table and
    to the package's README (skipped for a compiler without call graphs)."""
    from auv_lmpc.codegen.analysis import analyse_step
    from auv_lmpc.codegen.generate import CodegenError

    try:
        result = analyse_step(folder, compiler, flags)
    except CodegenError as exc:
        table.add_row(f"stack bound ({Path(compiler).name})", f"skipped: {exc}")
        return
    table.add_row(
        f"lmpc_step stack bound, {' '.join((Path(compiler).name, *flags))}",
        "unbounded" if result.stack_bytes is None else f"{result.stack_bytes} bytes",
    )
    table.add_row(
        "allocator reachable from lmpc_step (past lmpc_init)",
        "no" if not result.allocator_paths else "YES",
    )
    with (package / "README.md").open("a") as readme:
        if "## Static bounds" not in (package / "README.md").read_text():
            readme.write("\n## Static bounds computed when generated\n")
        readme.write("\n" + result.summary() + "\n")


__all__ = ["codegen"]
