"""``auv-lmpc bench``: solver modes of the LMPC against each other and against do-mpc.

For each case (built-in scenario), horizon ``N`` and mode, the full closed loop is run
(same plant, same reference, same initial state) and every controller step is timed
from the outside (``time.perf_counter`` around ``Controller.step``: Python overhead,
reference, auxiliary law, checks and the solver together). Modes:

``ipopt``  the exact mode (IPOPT on the multiple-shooting NLP) — the reference
``sqp``    converged Gauss–Newton SQP on the QP of :mod:`auv_lmpc.controllers.qp`
``rti``    one QP per sample (real-time iteration)
``rti-c``  the ``rti`` step as generated C (:mod:`auv_lmpc.codegen`), called from Python;
           if a C compiler is found. Its step is also timed from the C driver
           (``example_main`` of the generated package, the same closed loop in C)
``do-mpc`` the same OCP through do-mpc (:mod:`auv_lmpc.dompc_baseline`), if installed

Reported per run: per-step wall time (median, p95, max), the solver's own time
(median), the position IAE and its deviation from the exact mode, the largest
difference of the position-error trajectory from the exact mode, fallbacks and limit
violations. Per mode: the exponent ``b`` of ``median ~ N^b`` (least squares in log–log
over the horizons run), and for ``rti-c`` that of the C driver's median as well.

``auv-lmpc bench --codegen-sweep`` runs :data:`CODEGEN_SWEEP`: the generated C against
the Python RTI (with ``qp.solver = "auto"`` and with the C's own condensed DAQP QP), the
exact mode and do-mpc at N = 5, 7, 10, 20, 40 on case 1.
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.controllers.base import Controller, ControlStep
from auv_lmpc.controllers.qp import QP_SOLVERS, resolve_qp_solver
from auv_lmpc.limits import InputLimits
from auv_lmpc.output_folder import write_file_atomic
from auv_lmpc.results import result_metrics, strict_json
from auv_lmpc.scenario import LMPCConfig, Scenario, load_scenario
from auv_lmpc.simulation import simulate

MODES = ("ipopt", "sqp", "rti", "rti-c", "do-mpc")
C_DRIVER_REPEATS = 10
"""Runs of the closed loop in ``example_main`` for the C-driver timing of ``rti-c``."""
DEFAULT_CASES = ("case1", "case2")
DEFAULT_HORIZONS = (5, 7, 10, 20, 40, 80)
DOMPC_NOTE = (
    "do-mpc solves the same OCP: discrete RK4 model of the same dynamics, same cost, thrust "
    "bounds as input bounds, the rate limit as hard constraints on a state-augmented model "
    "(T_prev+ = T; do-mpc itself offers only a penalty on input changes), the contraction "
    "row as a hard constraint on the first move; IPOPT with the same tolerance"
)
CODEGEN_SWEEP: dict[str, tuple[Any, ...]] = {
    "cases": ("case1",),
    "horizons": (5, 7, 10, 20, 40),
    "modes": ("ipopt", "rti", "rti-c", "do-mpc"),
    "qp_solvers": ("auto", "daqp"),
}
"""The ``--codegen-sweep`` grid (``rti`` with ``auto``, which switches to HPIPM above
N = 20, and with the condensed DAQP QP the generated C solves at every N)."""
RTI_C_MAX_HORIZON = 40
"""Longest horizon ``rti-c`` is run at: the generated C solves the condensed dense QP,
whose step grows as about N^3.5 (``docs/performance.md``): at N = 80 one closed loop and
its C-driver runs would take many minutes. Longer horizons are skipped with a note."""
C_DRIVER_KEY = "rti-c C driver"
"""Key of the C driver's growth exponent in :attr:`BenchReport.exponents`."""
SMOKE_DURATION = 1.0
"""Simulated seconds of the ``--smoke`` run (5 steps at 0.2 s)."""


class BenchError(ValueError):
    """Invalid benchmark request (unknown mode, bad horizon ...)."""


class TimedController:
    """Wraps a controller and records the wall time of every ``step`` call (s)."""

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.name: str = inner.name
        self.sampling_period: float = inner.sampling_period
        self.limits: InputLimits = inner.limits
        self.times: list[float] = []

    def reset(self, t0: float, state0: np.ndarray, command0: np.ndarray) -> None:
        """Reset the wrapped controller and the timings."""
        self.times.clear()
        self.inner.reset(t0, state0, command0)

    def step(self, t: float, state: np.ndarray) -> ControlStep:
        """Time one step of the wrapped controller."""
        tic = time.perf_counter()
        out = self.inner.step(t, state)
        self.times.append(time.perf_counter() - tic)
        return out


@dataclass(frozen=True)
class BenchRow:
    """One closed loop of the benchmark (times in ms; ``limit_violations`` counts thrust,
    rate and contraction violations as :func:`auv_lmpc.metrics.compute_metrics` does)."""

    case: str
    horizon: int
    mode: str
    qp_solver: str
    steps: int
    build_s: float
    step_median_ms: float
    step_p95_ms: float
    step_max_ms: float
    solver_median_ms: float
    iterations_median: float
    iae_position: float
    iae_rel_exact_pct: float | None
    max_position_error_diff_m: float | None
    fallbacks: int
    limit_violations: int
    position_error: list[float] = field(repr=False, default_factory=list)
    c_step_median_us: float | None = None
    c_step_p95_us: float | None = None
    c_step_p99_us: float | None = None
    c_step_max_us: float | None = None


def _scenario_for(
    case: str,
    horizon: int,
    mode: str,
    qp_solver: str,
    duration: float | None,
    compile_qp: bool | None,
) -> Scenario:
    sc = load_scenario(case)
    cfg = sc.controller
    if not isinstance(cfg, LMPCConfig):
        raise TypeError(f"benchmarks need an LMPC scenario, got kind {cfg.kind!r}")
    solver = "ipopt" if mode in ("ipopt", "do-mpc") else mode
    if mode == "rti-c":
        qp_solver = "auto"
    ctrl = cfg.model_copy(
        update={
            "horizon": horizon,
            "solver": solver,
            "qp": cfg.qp.model_copy(
                update={"solver": qp_solver}
                | ({} if compile_qp is None else {"compile": compile_qp})
            ),
        }
    )
    update: dict[str, Any] = {"controller": ctrl}
    if duration is not None:
        update["duration"] = duration
    return sc.model_copy(update=update)


def build_controller(sc: Scenario, mode: str) -> Controller:
    """The controller of ``mode`` for scenario ``sc`` (do-mpc imported only here)."""
    if mode != "do-mpc":
        return sc.build_controller()
    from auv_lmpc.dompc_baseline import DoMPCLMPC

    cfg = sc.controller
    if not isinstance(cfg, LMPCConfig):
        raise TypeError(f"do-mpc benchmarks need an LMPC scenario, got kind {cfg.kind!r}")
    return DoMPCLMPC(
        cfg.problem(sc.vehicle_params, sc.build_reference()),
        ipopt_tol=cfg.ipopt.tol,
        ipopt_max_iter=cfg.ipopt.max_iter,
    )


def run_one(
    case: str,
    horizon: int,
    mode: str,
    *,
    qp_solver: str = "auto",
    duration: float | None = None,
    compile_qp: bool | None = None,
    c_driver: bool = False,
) -> BenchRow:
    """Run one closed loop and summarise it (IAE comparisons filled in by :func:`run_bench`;
    with ``c_driver``, an ``rti-c`` row is also timed by the generated ``example_main``)."""
    sc = _scenario_for(case, horizon, mode, qp_solver, duration, compile_qp)
    tic = time.perf_counter()
    ctrl = build_controller(sc, mode)
    build_s = time.perf_counter() - tic
    timed = TimedController(ctrl)
    plant = sc.build_plant()
    res = simulate(
        plant,
        timed,
        sc.build_reference(),
        state0=sc.initial_state.state,
        duration=sc.duration,
        command0=np.zeros(len(plant.input_names)),
    )
    times = np.asarray(timed.times) * 1e3
    metrics = result_metrics(res, ctrl.limits, np.zeros(len(plant.input_names)))
    violations = int(
        metrics["thrust_limit_violations"]
        + metrics["rate_limit_violations"]
        + metrics["contraction_violations"]
    )
    pe = res.position_error
    used_qp = getattr(ctrl, "qp_solver", "") if mode in ("sqp", "rti", "rti-c") else ""
    if used_qp and getattr(ctrl, "qp_data_compiled", False):
        used_qp += "+c"
    return BenchRow(
        case=case,
        horizon=horizon,
        mode=mode,
        qp_solver=used_qp,
        steps=len(times),
        build_s=build_s,
        step_median_ms=float(np.median(times)),
        step_p95_ms=float(np.percentile(times, 95)),
        step_max_ms=float(np.max(times)),
        solver_median_ms=float(np.nanmedian(res.solver_time_s) * 1e3),
        iterations_median=float(np.median(res.iterations)),
        iae_position=float(metrics["iae_position"]),
        iae_rel_exact_pct=None,
        max_position_error_diff_m=None,
        fallbacks=res.fallback_count,
        limit_violations=violations,
        position_error=[float(v) for v in pe],
        **(c_driver_row(sc) if c_driver and mode == "rti-c" else {}),
    )


def c_driver_row(sc: Scenario, repeats: int = C_DRIVER_REPEATS) -> dict[str, float]:
    """The ``rti-c`` step timed from C: ``example_main`` of the scenario's cached package
    (the library ``rti-c`` loads), its closed loop from the scenario's initial state run
    ``repeats`` times (µs: median, p95, p99, max over all steps)."""
    from auv_lmpc.codegen.build import build_example, run_example
    from auv_lmpc.codegen.controller import compiled_library
    from auv_lmpc.codegen.generate import CodegenOptions
    from auv_lmpc.scenario import step_count

    cfg = sc.controller
    if not isinstance(cfg, LMPCConfig):  # pragma: no cover - checked by _scenario_for
        raise TypeError("the C driver needs an LMPC scenario")
    problem = cfg.problem(sc.vehicle_params, sc.build_reference())
    folder = compiled_library(
        problem,
        CodegenOptions(cfg.qp.max_sqp_iterations, cfg.qp.sqp_tol, cfg.deadline, cfg.qp.line_search),
    )
    folder = folder.parent
    if not (folder / "example_main").exists():
        build_example(folder)
    timing = run_example(
        folder, steps=step_count(sc), repeats=repeats, initial_state=sc.initial_state.state.tolist()
    )
    return {
        "c_step_median_us": timing.median_us,
        "c_step_p95_us": timing.p95_us,
        "c_step_p99_us": timing.p99_us,
        "c_step_max_us": timing.max_us,
    }


@dataclass
class BenchReport:
    """All rows, the fitted exponents and the machine they ran on."""

    rows: list[BenchRow]
    exponents: dict[str, float]
    machine: dict[str, Any]
    notes: list[str]

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dictionary (position-error trajectories omitted)."""
        rows = []
        for r in self.rows:
            d = asdict(r)
            d.pop("position_error")
            rows.append(d)
        return {
            "machine": self.machine,
            "rows": rows,
            "exponents": self.exponents,
            "notes": self.notes,
        }

    def row(self, case: str, horizon: int, mode: str) -> BenchRow | None:
        """The row of ``(case, horizon, mode)`` (first QP solver), if run."""
        for r in self.rows:
            if (r.case, r.horizon, r.mode) == (case, horizon, mode):
                return r
        return None


def machine_info() -> dict[str, Any]:
    """CPU model, core count and library versions."""
    model = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info: dict[str, Any] = {
        "cpu": model,
        "nproc": os.cpu_count(),
        "python": platform.python_version(),
        "casadi": ca.CasadiMeta.version(),
        "numpy": np.__version__,
        "platform": platform.platform(),
    }
    try:
        from importlib.metadata import version

        info["do_mpc"] = version("do-mpc")
    except Exception:  # noqa: BLE001 - metadata lookup of an optional extra
        info["do_mpc"] = None
    return info


def dompc_available() -> bool:
    """Whether do-mpc can be imported (without importing it)."""
    from importlib.util import find_spec

    return find_spec("do_mpc") is not None


def run_bench(
    *,
    cases: Sequence[str] = DEFAULT_CASES,
    horizons: Sequence[int] = DEFAULT_HORIZONS,
    modes: Sequence[str] = MODES,
    qp_solvers: Sequence[str] = ("auto",),
    duration: float | None = None,
    compile_qp: bool | None = None,
    c_driver: bool = True,
    on_row: Callable[[BenchRow], None] | None = None,
) -> BenchReport:
    """Run the benchmark grid; see the module docstring.

    Raises
    ------
    BenchError
        For an unknown mode or a horizon outside 1..500.
    """
    bad = [m for m in modes if m not in MODES]
    if bad:
        raise BenchError(f"--mode: unknown mode {bad[0]!r}; use one of {', '.join(MODES)}")
    if any(not 1 <= int(n) <= 500 for n in horizons):
        raise BenchError("--horizon: horizons must be between 1 and 500")
    notes: list[str] = []
    modes = list(dict.fromkeys(modes))
    if "do-mpc" in modes and not dompc_available():
        modes.remove("do-mpc")
        notes.append('do-mpc is not installed (pip install "auv-lmpc[bench]"): skipped')
    if "rti-c" in modes:
        from auv_lmpc.codegen.build import find_compiler

        if find_compiler() is None:
            modes.remove("rti-c")
            notes.append("rti-c needs a C compiler and none was found (set CC): skipped")
    too_long = sorted({int(n) for n in horizons if int(n) > RTI_C_MAX_HORIZON})
    if "rti-c" in modes and too_long:
        notes.append(
            f"rti-c skipped at N = {', '.join(map(str, too_long))}: the generated C solves the"
            f" condensed dense QP (step ~ N^3.5), run up to N = {RTI_C_MAX_HORIZON}"
        )
    if "ipopt" not in modes:
        notes.append("the exact mode (ipopt) was not run: no IAE comparison")
    if "do-mpc" in modes:
        notes.append(DOMPC_NOTE)
    bad_qp = [q for q in qp_solvers if q != "auto" and q not in QP_SOLVERS]
    if bad_qp:
        raise BenchError(
            f"--qp-solver: unknown QP solver {bad_qp[0]!r}; use auto or one of "
            f"{', '.join(QP_SOLVERS)}"
        )
    rows: list[BenchRow] = []
    for case in cases:
        for N in horizons:
            exact: BenchRow | None = None
            for mode in modes:
                if mode == "rti-c" and int(N) > RTI_C_MAX_HORIZON:
                    continue
                for qp in (
                    _distinct_solvers(qp_solvers, int(N)) if mode in ("sqp", "rti") else ("auto",)
                ):
                    row = run_one(
                        case,
                        int(N),
                        mode,
                        qp_solver=qp,
                        duration=duration,
                        compile_qp=compile_qp,
                        c_driver=c_driver,
                    )
                    if mode == "ipopt":
                        exact = row
                    if exact is not None:
                        a, b = np.asarray(exact.position_error), np.asarray(row.position_error)
                        row = BenchRow(
                            **{
                                **asdict(row),
                                "iae_rel_exact_pct": 100.0
                                * (row.iae_position - exact.iae_position)
                                / exact.iae_position,
                                "max_position_error_diff_m": float(np.max(np.abs(a - b))),
                            }
                        )
                    rows.append(row)
                    if on_row is not None:
                        on_row(row)
    return BenchReport(rows, fit_exponents(rows), machine_info(), notes)


def _distinct_solvers(qp_solvers: Sequence[str], horizon: int) -> list[str]:
    """The requested QP solvers without those that resolve to the same one at ``horizon``
    (``auto`` is ``daqp`` up to N = 20: one row, not two identical runs).

    Examples
    --------
    >>> _distinct_solvers(["auto", "daqp"], 7), _distinct_solvers(["auto", "daqp"], 40)
    (['auto'], ['auto', 'daqp'])
    """
    seen: set[str] = set()
    out = []
    for qp in qp_solvers:
        name = resolve_qp_solver(qp, horizon)
        if name not in seen:
            seen.add(name)
            out.append(qp)
    return out


def fit_exponents(rows: Sequence[BenchRow]) -> dict[str, float]:
    """Least-squares slope of ``log(median step)`` against ``log(N)``, per mode and QP
    solver, over the horizons run (cases pooled); for ``rti-c`` rows timed by the C driver
    also the slope of the C driver's median (key :data:`C_DRIVER_KEY`)."""
    groups: dict[str, list[tuple[int, float]]] = {}
    for r in rows:
        key = r.mode + (f" ({r.qp_solver})" if r.qp_solver else "")
        groups.setdefault(key, []).append((r.horizon, r.step_median_ms))
        if r.c_step_median_us is not None:
            groups.setdefault(C_DRIVER_KEY, []).append((r.horizon, r.c_step_median_us))
    out: dict[str, float] = {}
    for key, pts in groups.items():
        Ns = np.array([p[0] for p in pts], dtype=float)
        if np.unique(Ns).size < 2:
            continue
        slope = np.polyfit(np.log(Ns), np.log([p[1] for p in pts]), 1)[0]
        out[key] = float(slope)
    return out


def write_json(report: BenchReport, path: Path) -> None:
    """Write the report as JSON."""
    write_file_atomic(path, strict_json(report.to_json()))


TABLE_COLUMNS = (
    "case",
    "N",
    "mode",
    "median ms",
    "p95 ms",
    "max ms",
    "solver ms",
    "iter",
    "IAE pos m·s",
    "ΔIAE vs exact",
    "speed-up vs do-mpc",
    "vs exact",
    "fallbacks",
    "violations",
    "C driver µs",
)


def table_rows(report: BenchReport) -> list[list[str]]:
    """The benchmark as rows of text cells, one per run (columns :data:`TABLE_COLUMNS`)."""
    rows = []
    for r in report.rows:
        dompc = report.row(r.case, r.horizon, "do-mpc")
        exact = report.row(r.case, r.horizon, "ipopt")
        rows.append(
            [
                r.case,
                str(r.horizon),
                r.mode + (f" ({r.qp_solver})" if r.qp_solver else ""),
                f"{r.step_median_ms:.3f}",
                f"{r.step_p95_ms:.3f}",
                f"{r.step_max_ms:.3f}",
                f"{r.solver_median_ms:.3f}",
                f"{r.iterations_median:g}",
                f"{r.iae_position:.4f}",
                "—" if r.iae_rel_exact_pct is None else f"{r.iae_rel_exact_pct:+.3f} %",
                "—" if dompc is None else f"{dompc.step_median_ms / r.step_median_ms:.1f}×",
                "—" if exact is None else f"{exact.step_median_ms / r.step_median_ms:.1f}×",
                str(r.fallbacks),
                str(r.limit_violations),
                "—"
                if r.c_step_median_us is None
                else f"{r.c_step_median_us:.1f} (p95 {r.c_step_p95_us:.1f},"
                f" p99 {r.c_step_p99_us:.1f})",
            ]
        )
    return rows


def report_table(report: BenchReport) -> Any:
    """The benchmark as a :class:`rich.table.Table` (times in ms)."""
    from rich.table import Table

    table = Table(
        title="auv-lmpc bench: per-step wall time of the whole controller step", header_style="bold"
    )
    for col in TABLE_COLUMNS:
        table.add_column(col, justify="left" if col in ("case", "mode") else "right")
    from rich.markup import escape

    for row in table_rows(report):
        table.add_row(*(escape(cell) for cell in row))
    return table


def write_markdown(report: BenchReport, path: Path) -> None:
    """Write the table, the fitted exponents and the machine as Markdown."""
    lines = [
        "| " + " | ".join(TABLE_COLUMNS) + " |",
        "|" + "|".join("---" if c in ("case", "mode") else "---:" for c in TABLE_COLUMNS) + "|",
        *("| " + " | ".join(row) + " |" for row in table_rows(report)),
        "",
        *(f"- {line}" for line in exponent_lines(report)),
        "",
        "Machine: " + ", ".join(f"{k} {v}" for k, v in report.machine.items()),
    ]
    write_file_atomic(path, "\n".join(lines) + "\n")


def exponent_lines(report: BenchReport) -> list[str]:
    """``median step ~ N^b`` per mode, as text lines."""
    return [
        f"{key}: median step ~ N^{b:.2f} (over the horizons run)"
        for key, b in sorted(report.exponents.items())
    ]
