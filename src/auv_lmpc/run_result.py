"""The result of one closed-loop run, for notebooks and scripts: :func:`run`, :class:`RunResult`,
:func:`load_run`.

In the spirit of python-control's ``TimeResponseData``: named arrays sampled at the
controller's instants, a table (:meth:`RunResult.to_pandas`, the columns of
``trajectory.csv``), figures (:meth:`RunResult.plot`, returned, not shown or written) and
the run folder (:meth:`RunResult.save`, read back by :func:`load_run`).

Examples
--------
>>> import auv_lmpc as al
>>> res = al.run(al.load_scenario("case1").replace(duration=2.0))
>>> res.time.shape, res.states.shape, res.inputs.shape, len(res.status)
((11,), (11, 6), (11, 4), 10)
>>> res.status[0].value, res.metrics["fallback_count"]
('optimal', 0)
>>> list(res.to_pandas().columns[:4])
['t', 'x', 'y', 'psi']
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from auv_lmpc.controllers.base import StepStatus
from auv_lmpc.limits import InputLimits
from auv_lmpc.output_folder import OutputFolderError
from auv_lmpc.plots import FIGURE_KINDS, figure_kinds
from auv_lmpc.results import (
    PATH_COLUMNS,
    REF_COLUMNS,
    STEP_COLUMNS,
    TAU_COLUMNS,
    read_metrics_json,
    read_trajectory_csv,
    trajectory_columns,
    trajectory_rows,
)
from auv_lmpc.runner import RunOutput, run_figure, run_scenario, write_run
from auv_lmpc.scenario import Scenario, ScenarioError, load_scenario
from auv_lmpc.simulation import OUTER_COMMANDS, EstimationRecord, SimulationResult

if TYPE_CHECKING:  # pragma: no cover - typing only
    import pandas as pd
    from matplotlib.figure import Figure

logger = logging.getLogger(__name__)

DYNAMIC_STATES = ("x", "y", "psi", "u", "v", "r")
KINEMATIC_STATES = ("x", "y", "psi")


@dataclass(frozen=True)
class RunResult:
    """One closed-loop run: named arrays, metrics, a table, figures and the run folder.

    Arrays are sampled at the controller's instants ``t_k``; row ``k`` of ``inputs`` is
    the input held on ``[t_k, t_k+1)``, so its last row (nothing is applied after the
    end) is ``nan``, exactly like the empty cells of ``trajectory.csv``.

    Attributes
    ----------
    scenario : the scenario that was run (fully validated)
    simulation : the underlying :class:`~auv_lmpc.simulation.SimulationResult`
    metrics : the ``metrics.json`` values (README: metrics and their units)
    limits : the input limits the controller was held to
    """

    scenario: Scenario
    simulation: SimulationResult
    metrics: dict[str, Any]
    limits: InputLimits

    # ------------------------------------------------------------------ named arrays
    @property
    def time(self) -> np.ndarray:
        """``(n + 1,)`` sampling instants ``t_k`` (s)."""
        return self.simulation.t

    @property
    def states(self) -> np.ndarray:
        """``(n + 1, nx)`` plant state at ``t_k``, columns :attr:`state_names`."""
        return self.simulation.states

    @property
    def inputs(self) -> np.ndarray:
        """``(n + 1, nu)`` input held on ``[t_k, t_k+1)``, columns :attr:`input_names`
        (thrusts in N; on the kinematic vehicle ``u`` in m/s, ``r`` in rad/s); the last
        row is ``nan``."""
        cmd = self.simulation.commands
        return np.vstack([cmd, np.full((1, cmd.shape[1]), np.nan)])

    @property
    def reference(self) -> np.ndarray:
        """``(n + 1, 6)`` reference ``[x_d, y_d, psi_d, u_d, v_d, r_d]`` at ``t_k``."""
        return self.simulation.reference.state

    @property
    def status(self) -> tuple[StepStatus, ...]:
        """``(n,)`` how each step's input was obtained (``optimal``, a fallback, ``law``)."""
        return self.simulation.status

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the state columns (``x, y, psi, u, v, r``; ``x, y, psi`` kinematic)."""
        return self.simulation.state_names

    @property
    def input_names(self) -> tuple[str, ...]:
        """Names of the input columns (``T1..T4``; ``u, r`` on the kinematic vehicle)."""
        return self.simulation.input_names

    @property
    def controller(self) -> str:
        """The controller's label."""
        return self.simulation.controller

    # ------------------------------------------------------------------ views
    def to_pandas(self) -> pd.DataFrame:
        """One row per sampling instant with the columns of ``trajectory.csv``.

        Empty cells of the file (the last row's inputs and step records) are missing
        values: ``nan``, ``<NA>`` for the integer ``iterations`` and the text ``status``.
        """
        import pandas as pd

        frame = pd.DataFrame(trajectory_rows(self.simulation), columns=self.columns)
        numeric = [c for c in frame.columns if c != "status"]
        frame[numeric] = frame[numeric].astype(float)
        frame["iterations"] = frame["iterations"].astype("Int64")
        frame["status"] = frame["status"].astype("string")
        return frame

    @property
    def columns(self) -> list[str]:
        """The column names of ``trajectory.csv`` and :meth:`to_pandas`."""
        return trajectory_columns(self.simulation)

    @property
    def plot_kinds(self) -> list[str]:
        """The figure kinds :meth:`plot` draws for this run."""
        return figure_kinds([self.simulation])

    def plot(self, kind: str = "trajectory") -> Figure:
        """The figure ``kind`` of this run, as a :class:`matplotlib.figure.Figure`.

        Kinds: ``trajectory`` (x–y plane), ``tracking_error``, ``control_input`` (against
        the magnitude limits), ``input_rate`` (change per sample against its limit),
        ``velocity`` (``u, v, r`` against ``u_d, 0, r_d``) and, for thrust-driven runs,
        ``force`` (``tau = B T``). These are the PNGs of the run folder. The figure is not
        registered with ``pyplot``: it displays as a notebook cell's value; save it with
        ``fig.savefig(path)``.

        Raises
        ------
        ValueError
            If ``kind`` is unknown or does not apply to this run.
        """
        if kind not in self.plot_kinds:
            known = ", ".join(self.plot_kinds)
            what = "unknown figure kind" if kind not in FIGURE_KINDS else "no such figure here"
            raise ValueError(f"{what} {kind!r}; use one of: {known}")
        return run_figure(self._output(), kind)

    def save(self, out_dir: Path | str, *, overwrite: bool = False) -> list[Path]:
        """Write the run folder (``trajectory.csv``, ``metrics.json``, ``scenario.toml``,
        figures, ``manifest.json``) with the writer of ``auv-lmpc run --out DIR``: complete
        or not at all; an existing folder is refused unless ``overwrite`` (then replaced
        whole). Returns the files written.

        Raises
        ------
        OutputFolderError
            If ``out_dir`` exists (without ``overwrite``) or cannot be written; the message
            names the folder.
        """
        out = Path(out_dir)
        try:
            return write_run(
                self._output(), out, overwrite=overwrite, overwrite_hint="overwrite=True"
            )
        except OutputFolderError as exc:
            if str(out) in str(exc):
                raise
            raise OutputFolderError(f"{str(out)!r} {exc}") from None

    def _output(self) -> RunOutput:
        return RunOutput(self.scenario, self.simulation, self.metrics, self.limits)

    @classmethod
    def from_output(cls, output: RunOutput) -> RunResult:
        """Wrap the runner's output."""
        return cls(output.scenario, output.result, output.metrics, output.limits)


def run(
    scenario: Scenario | str | Path | dict[str, Any],
    *,
    on_step: Callable[[int, int], None] | None = None,
) -> RunResult:
    """Simulate a scenario in closed loop and compute its metrics (no files written).

    Parameters
    ----------
    scenario
        A :class:`~auv_lmpc.scenario.Scenario`, or anything :func:`load_scenario` takes
        (a built-in name, a file path, TOML text, a dict).
    on_step
        Called as ``on_step(k, n)`` after each of the ``n`` steps (progress).
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    return RunResult.from_output(run_scenario(sc, on_step=on_step))


def _estimation(columns: dict[str, np.ndarray]) -> EstimationRecord | None:
    """The estimator's record from the ``<name>_hat`` / ``<name>_std`` columns, if any."""
    names = tuple(c.removesuffix("_hat") for c in columns if c.endswith("_hat"))
    if not names:
        return None
    return EstimationRecord(
        names=names,
        values=np.column_stack([columns[f"{n}_hat"] for n in names]),
        std=np.column_stack([columns[f"{n}_std"] for n in names]),
        counts={},
    )


def load_run(run_dir: Path | str) -> RunResult:
    """Read a run folder written by :meth:`RunResult.save` or ``auv-lmpc run`` back.

    The arrays come from ``trajectory.csv`` (written at full precision, so they equal
    the original run's), the metrics from ``metrics.json``, the scenario from
    ``scenario.toml``; the reference's derivatives are re-evaluated from the scenario. With
    sensors, ``simulation.estimation`` is rebuilt from the ``*_hat`` and ``*_std`` columns
    (without its run-level counts and covariance, which the folder does not store) and
    ``simulation.measured`` is the state estimate; with ``[plant.noise]`` the noisy state
    the controller saw is not stored and ``simulation.measured`` holds the true state.

    Raises
    ------
    ScenarioError
        If the folder or one of its three data files is missing or inconsistent.
    """
    folder = Path(run_dir)
    missing = [
        f for f in ("scenario.toml", "trajectory.csv", "metrics.json") if not (folder / f).is_file()
    ]
    if missing:
        raise ScenarioError(
            f"{str(folder)!r} is not a run folder: {', '.join(missing)} missing "
            "(write one with RunResult.save or auv-lmpc run --out DIR)"
        )
    scenario = load_scenario(folder / "scenario.toml")
    metrics = read_metrics_json(folder / "metrics.json")
    columns = read_trajectory_csv(folder / "trajectory.csv")
    state_names = KINEMATIC_STATES if scenario.is_kinematic else DYNAMIC_STATES
    names = list(columns)
    after_state = [
        c for c in names[1 + len(state_names) :] if c not in REF_COLUMNS and c not in PATH_COLUMNS
    ]
    input_names = tuple(
        itertools.takewhile(lambda c: c not in TAU_COLUMNS and c not in STEP_COLUMNS, after_state)
    )
    t = columns["t"]
    n = t.size - 1
    if n < 1 or any(c not in columns for c in (*state_names, *STEP_COLUMNS)):
        raise ScenarioError(f"{str(folder / 'trajectory.csv')!r}: columns or rows missing")
    states = np.column_stack([columns[c] for c in state_names])
    has_tau = all(c in columns for c in TAU_COLUMNS)
    try:
        status = tuple(StepStatus(str(v)) for v in columns["status"][:n])
    except ValueError as exc:
        raise ScenarioError(f"{str(folder / 'trajectory.csv')!r}: {exc}") from None
    estimation = _estimation(columns)
    measured = states
    if estimation is not None and all(n in estimation.names for n in state_names):
        measured = np.column_stack([columns[f"{n}_hat"] for n in state_names])
    simulation = SimulationResult(
        t=t,
        states=states,
        measured=measured,
        commands=np.column_stack([columns[c][:n] for c in input_names]),
        tau=np.column_stack([columns[c][:n] for c in TAU_COLUMNS]) if has_tau else None,
        reference=scenario.build_reference().evaluate(t),
        status=status,
        solve_time_s=columns["solve_time_s"][:n],
        solver_time_s=columns["solver_time_s"][:n],
        iterations=columns["iterations"][:n].astype(int),
        contraction_margin=columns["contraction_margin"][:n],
        lyapunov=columns["V"][:n],
        controller=str(metrics.get("controller", scenario.controller.kind)),
        state_names=state_names,
        input_names=input_names,
        sampling_period=float(t[1] - t[0]),
        saturated=columns["saturated"][:n],
        estimation=estimation,
        deadline_s=columns["deadline_s"][:n] if "deadline_s" in columns else None,
        compute_time_s=columns["compute_time_s"][:n] if "compute_time_s" in columns else None,
        completed=bool(metrics.get("completed", True)),
        stop_reason=str(metrics.get("stop_reason") or ""),
        lyapunov_predicted=(
            columns["dV_pred"][:n] + columns["V"][:n] if "dV_pred" in columns else None
        ),
        outer_commands=(
            np.column_stack([columns[c][:n] for c in OUTER_COMMANDS])
            if all(c in columns for c in OUTER_COMMANDS)
            else None
        ),
    )
    logger.info("loaded run %s (%s, %d steps)", folder, simulation.controller, n)
    return RunResult(scenario, simulation, metrics, scenario.controller_limits())


__all__ = ["RunResult", "load_run", "run"]
