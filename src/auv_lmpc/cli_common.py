"""What the ``auv-lmpc`` commands share: the consoles, the exit codes, turning user
mistakes into a message and exit code 2, loading a scenario with ``--set`` overrides,
progress bars, output folders, and the option types several commands take (one
definition each).

Examples
--------
>>> parse_overrides(["duration=4"])
{'duration': 4}
"""

from __future__ import annotations

import datetime as _dt
import tomllib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from auv_lmpc.compare import (
    ComparisonError,
)
from auv_lmpc.expressions import ExpressionError
from auv_lmpc.feasibility import ActuationError, InfeasibleReferenceError, check_reference
from auv_lmpc.input_files import describe_validation_error
from auv_lmpc.output_folder import (
    OutputFolder,
    OutputFolderError,
    check_writable_path,
)
from auv_lmpc.plant import PlantIntegrationError
from auv_lmpc.plant_config import PlantSignalError
from auv_lmpc.reference import ReferenceCurveError
from auv_lmpc.results import strict_json
from auv_lmpc.roa import ROAError
from auv_lmpc.runner import RunOutput, run_scenario
from auv_lmpc.scenario import (
    Scenario,
    ScenarioError,
    controller_config_classes,
    load_scenario,
)
from auv_lmpc.vehicle import VehicleFileError

console = Console()
err_console = Console(stderr=True, soft_wrap=True)
QUIET = {"on": False}
"""Set by ``--quiet``: no progress bars or summary tables."""


class OverrideError(ValueError):
    """A ``--set`` item is not ``KEY=VALUE``."""


USER_ERRORS: tuple[type[Exception], ...] = (
    OverrideError,
    ScenarioError,
    ActuationError,
    InfeasibleReferenceError,
    ExpressionError,
    ReferenceCurveError,
    PlantSignalError,
    ComparisonError,
    FileNotFoundError,
    ROAError,
    PlantIntegrationError,
    VehicleFileError,
    OutputFolderError,
)
"""User mistakes (exit code 2); a CodegenError (rti-c, codegen) is a ScenarioError."""
EXIT_USER_ERROR = 2
"""Exit code of a user mistake (bad scenario, option or output path): nothing was run."""
EXIT_PARTIAL = 3
"""Exit code of a run the plant could not integrate to the end: what was simulated is
written (``metrics.json``: ``"completed": false``, ``stopped_at_s``) and the console says
where it stopped."""


def print_error(message: str) -> None:
    """Print ``error: message`` on stderr; the message is escaped, so user text in it (a
    name, an expression, a path) is shown as written, never read as Rich markup."""
    err_console.print(f"[red]error:[/red] {escape(message)}", highlight=False)


def check_output_path(
    path: Path,
    option: str = "--out",
    *,
    is_file: bool = False,
    overwrite: bool = False,
    overwrite_hint: str | None = "--overwrite",
) -> None:
    """Exit with code 2 before any work if ``path`` cannot be written.

    ``path`` is a folder (``is_file=False``: it may exist if it is empty, or, with
    ``overwrite``, an earlier output folder) or a file (an existing file may be replaced,
    a folder may not); every component's name must fit the file system and the nearest
    existing ancestor must be a writable folder. ``overwrite_hint`` names the option that
    replaces an earlier output folder (``None``: the command has none).
    """
    try:
        if is_file:
            check_writable_path(path, is_file=True)
        else:
            OutputFolder(path, overwrite=overwrite, overwrite_hint=overwrite_hint).check()
    except OutputFolderError as exc:
        print_error(f"{option} {str(path)!r} {exc}")
        raise typer.Exit(EXIT_USER_ERROR) from None


@contextmanager
def writing(path: Path, option: str = "--out") -> Iterator[None]:
    """Turn an operating-system error while writing outputs into exit code 2."""
    try:
        yield
    except OutputFolderError as exc:
        print_error(f"{option} {str(path)!r}: {exc}")
        raise typer.Exit(EXIT_USER_ERROR) from None
    except OSError as exc:
        print_error(f"{option} {str(path)!r}: cannot write the outputs: {exc.strerror or exc}")
        raise typer.Exit(EXIT_USER_ERROR) from None


@contextmanager
def staged_outputs(
    out_dir: Path, command: str, summary: Any, *, overwrite: bool = False
) -> Iterator[Path]:
    """Write ``summary`` as ``<command>.json`` (strict JSON) and whatever the block adds
    into a staging folder that becomes ``out_dir`` when the block ends
    (:meth:`OutputFolder.staged`); an operating-system error exits with code 2."""
    with (
        writing(out_dir),
        OutputFolder(out_dir, overwrite=overwrite, command=command).staged() as staging,
    ):
        (staging / f"{command}.json").write_text(strict_json(summary), encoding="utf-8")
        yield staging


def format_validation_error(source: str, exc: ValidationError) -> str:
    """One line per invalid field, with the field's dotted path and a hint."""
    lines = describe_validation_error(exc, Scenario, kinds=_controller_kinds())
    return "\n".join([f"invalid scenario {source!r}:", *lines])


def _controller_kinds() -> list[str]:
    return list(controller_config_classes())


@contextmanager
def user_errors(source: str) -> Iterator[None]:
    """Turn user mistakes into a one-paragraph message and exit code 2."""
    try:
        yield
    except ValidationError as exc:
        print_error(format_validation_error(source, exc))
        raise typer.Exit(EXIT_USER_ERROR) from None
    except USER_ERRORS as exc:
        print_error(str(exc))
        raise typer.Exit(EXIT_USER_ERROR) from None


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """``["controller.horizon=10", "reference.x=0.5*t"]`` -> ``{"controller.horizon": 10, ...}``.

    A value is read as a TOML value (``10``, ``0.5``, ``true``, ``[1, 2]``, ``"text"``);
    anything that is not one is taken as text (``rti``, ``0.5*t``).

    Examples
    --------
    >>> parse_overrides(["controller.horizon=10", "controller.solver=rti", "Q=[1, 2]"])
    {'controller.horizon': 10, 'controller.solver': 'rti', 'Q': [1, 2]}
    """
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise OverrideError(
                f"--set {item!r}: expected KEY=VALUE with a dotted key, e.g. controller.horizon=10"
            )
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()
        out[key] = value
    return out


SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Change a scenario setting, e.g. --set controller.horizon=10 (repeatable;"
        " validated like the file).",
    ),
]


def load_or_exit(
    source: str, overrides: list[str] | None = None, *, allow_infeasible_reference: bool = False
) -> Scenario:
    """Load and fully check a scenario with the ``--set`` overrides applied (including
    building its reference and vehicle, and checking that the vehicle can fly the
    reference: exit 2 if not, unless ``allow_infeasible_reference``, which warns and goes
    on)."""
    with user_errors(source):
        scenario = load_scenario(source)
        changes = parse_overrides(overrides)
        if changes:
            try:
                scenario = scenario.replace(**changes)
            except ValidationError as exc:
                if "controller.kind" not in changes:
                    raise
                print_error(
                    format_validation_error(source, exc) + "\n  --set controller.kind keeps"
                    " the scenario's other [controller] settings; to fly another kind on this"
                    f" scenario run `auv-lmpc compare {source} --controllers"
                    f" {changes['controller.kind']}`, or write that kind's [controller] table"
                    " in a scenario file (`auv-lmpc show NAME` prints a template)"
                )
                raise typer.Exit(EXIT_USER_ERROR) from None
        reference = scenario.build_reference()
        scenario.controller_limits()
        if not scenario.is_kinematic:
            scenario.plant.check_signals(scenario.duration)
        bad = [r for r in check_reference(scenario, reference) if not r.feasible]
        if bad and not allow_infeasible_reference:
            raise InfeasibleReferenceError(bad[0].message())
        for report in bad:
            err_console.print(
                f"[yellow]warning:[/yellow] {escape(report.message())} — running it anyway"
                " (--allow-infeasible-reference); metrics.json records"
                " reference_feasible = false",
                highlight=False,
            )
        return scenario
    raise AssertionError("unreachable")  # pragma: no cover


def progress_bar(unit: str = "steps", *, remaining: bool = False) -> Progress:
    """A console progress bar: description, bar, ``completed/total unit``, elapsed time
    (and the estimated remaining time if ``remaining``)."""
    columns: list[Any] = [
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn(f"{{task.completed}}/{{task.total}} {unit}"),
        TimeElapsedColumn(),
    ]
    if remaining:
        columns.append(TimeRemainingColumn())
    return Progress(*columns, console=console, disable=QUIET["on"])


def track(progress: Progress, label: str, total: int | None = None) -> Callable[[int, int], None]:
    """A new task on ``progress`` and the ``(k, n)`` callback that advances it."""
    task = progress.add_task(escape(label), total=total)
    return lambda k, n: progress.update(task, completed=k, total=n)


def run_with_progress(
    scenario: Scenario, label: str | None = None, *, allow_infeasible_reference: bool = False
) -> RunOutput:
    """Run ``scenario`` under a progress bar (none with ``--quiet``)."""
    if QUIET["on"]:
        with user_errors(scenario.name):
            return run_scenario(scenario, allow_infeasible_reference=allow_infeasible_reference)
    with progress_bar(remaining=True) as progress:
        on_step = track(progress, label or scenario.name)
        with user_errors(scenario.name):
            return run_scenario(
                scenario, on_step=on_step, allow_infeasible_reference=allow_infeasible_reference
            )
    raise AssertionError("unreachable")  # pragma: no cover


def _fmt(value: Any, unit: str = "", scale: float = 1.0, digits: int = 4) -> str:
    if value is None:
        return "—"
    if isinstance(value, int):
        return str(value)
    return f"{value * scale:.{digits}g}{unit}"


def certificate_cell(cert: dict[str, Any]) -> str:
    """The certificate's table cell for ``roa`` and ``certify``: status, effort and initial
    grid, or why there is no certificate."""
    if not cert["available"]:
        return str(cert["reason"])
    grid = cert["initial_grid"]
    return (
        f"{cert['status']}, {cert['boxes']} boxes, {cert['seconds']:.0f} s,"
        f" initial grid {grid['cell_seconds']:g} s x {grid['heading_cells']}"
    )


def default_out_dir(name: str) -> Path:
    """A new folder ``runs/<name>-<timestamp>``."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{name}-{stamp}"
    out, i = base, 1
    while out.exists():
        out = base.with_name(f"{base.name}-{i}")
        i += 1
    return out


AllowInfeasibleOption = Annotated[
    bool,
    typer.Option(
        "--allow-infeasible-reference",
        help="Run even if the vehicle cannot fly the reference (warns; see 'check').",
    ),
]
OverwriteOption = Annotated[
    bool,
    typer.Option(
        "--overwrite",
        help="Replace an existing output folder written by auv-lmpc (default: refuse a"
        " non-empty --out).",
    ),
]


ScenarioArgument = Annotated[str, typer.Argument(help="Built-in scenario name or TOML path.")]
LMPCScenarioArgument = Annotated[
    str, typer.Argument(help="Built-in scenario name or TOML path (kind = 'lmpc').")
]
SeedOption = Annotated[int, typer.Option("--seed", min=0, help="Random seed (>= 0).")]
CertificateSecondsOption = Annotated[
    float,
    typer.Option(
        "--certificate-seconds",
        help="Time budget of the certified level (branch and bound; 0: skip it).",
    ),
]
CertificateBoxesOption = Annotated[
    int,
    typer.Option("--certificate-boxes", help="Box budget of the certified level."),
]
CertificateCellSecondsOption = Annotated[
    float,
    typer.Option(
        "--certificate-cell-seconds",
        help="Initial grid of the certified level: length of its time cells (s).",
    ),
]
CertificateHeadingCellsOption = Annotated[
    int,
    typer.Option(
        "--certificate-heading-cells",
        help="Initial grid of the certified level: heading-error cells over [-pi, pi].",
    ),
]


def out_option(default: str) -> Any:
    """The ``--out`` option of a command whose default output folder is ``default``."""
    return typer.Option("--out", help=f"Output folder (default: {default}).")


def output_folder(out: Path | None, name: str, *, overwrite: bool = False) -> Path:
    """``out``, or a new ``runs/<name>-<time>``; exit with code 2 before any work if it
    cannot be written (:func:`check_output_path`)."""
    out_dir = out if out is not None else default_out_dir(name)
    check_output_path(out_dir, overwrite=overwrite)
    return out_dir


def written_to(what: str, path: Path, suffix: str = "") -> None:
    """Print where the outputs went (the path escaped, shown as it is)."""
    console.print(f"{what} written to [bold]{escape(str(path))}[/bold]{escape(suffix)}")


def exit_if_partial(outputs: list[RunOutput]) -> None:
    """Say where each run the plant could not finish stopped; exit with
    :data:`EXIT_PARTIAL` if any did."""
    partial = [o for o in outputs if not o.result.completed]
    for o in partial:
        err_console.print(
            f"[yellow]warning:[/yellow] {escape(o.scenario.name)} ({escape(o.result.controller)})"
            f" stopped at t = {o.result.t[-1]:g} s of {o.scenario.duration:g} s:"
            f" {escape(o.result.stop_reason)}; the partial run is written (metrics.json:"
            ' "completed": false)',
            highlight=False,
        )
    if partial:
        raise typer.Exit(EXIT_PARTIAL)
