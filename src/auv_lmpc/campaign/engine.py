"""Plan a campaign, send its chunks to Dask (or run them in-process), collect the table.

The driver turns the campaign into tasks (one per draw and controller, every scenario a
plain dict), groups them by controller configuration into chunks, and submits each chunk
as one :func:`~auv_lmpc.campaign.tasks.run_chunk` call:

* ``workers=1`` (and no scheduler): in this process, without Dask (debugging, profiling);
* ``workers=N``: a :class:`distributed.LocalCluster` of ``N`` single-threaded worker
  processes on 127.0.0.1 (default: one per core);
* ``scheduler="tcp://host:8786"``: an existing cluster (``dask scheduler`` /
  ``dask worker``, dask-jobqueue, dask-kubernetes; ``docs/campaigns.md``).

Each finished chunk is written at once as a part of ``runs.parquet``; ``resume=True``
reads the parts already in the folder and runs only the missing (draw, controller)
pairs.
"""

from __future__ import annotations

import logging
import math
import os
import time
import tomllib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
from pydantic import ValidationError

from auv_lmpc.campaign.config import CampaignConfig, CampaignError, set_path
from auv_lmpc.campaign.design import Draw, make_draws
from auv_lmpc.campaign.table import read_parts, rows_to_frame, write_part
from auv_lmpc.campaign.tasks import configuration_key, run_chunk
from auv_lmpc.compare import controller_variant
from auv_lmpc.scenario import Scenario

MAX_CHUNK = 20
"""Largest default chunk (runs per task)."""

Progress = Callable[[int, int, int], None]
"""``on_progress(done, total, failures)`` after every finished chunk."""


@dataclass(frozen=True)
class CampaignPlan:
    """Everything a campaign will run: its draws and one task per (draw, controller)."""

    config: CampaignConfig
    draws: list[Draw]
    tasks: list[dict[str, Any]]

    @property
    def parameters(self) -> list[str]:
        """The varied-parameter columns, in ``[vary]`` order."""
        return [c for d in self.config.distributions() for c in d.columns]


@dataclass
class CampaignResult:
    """A finished (or resumed) campaign: the table and how it ran."""

    plan: CampaignPlan
    table: pd.DataFrame
    wall_time_s: float
    runs_executed: int
    workers: str
    info: dict[str, Any] = field(default_factory=dict)


def _validation_message(where: str, exc: ValidationError) -> str:
    lines = [f"{where}: the drawn scenario is invalid:"]
    for err in exc.errors():
        loc = [str(p) for p in err["loc"]]
        if len(loc) >= 2 and loc[0] == "controller":
            loc = [loc[0], *loc[2:]]
        msg = str(err["msg"]).removeprefix("Value error, ")
        lines.append(f"  {'.'.join(loc) or '(top level)'}: {msg} (got {err.get('input')!r})")
    return "\n".join(lines)


def base_scenario_dict(config: CampaignConfig) -> dict[str, Any]:
    """The resolved base scenario with the campaign's duration, integrator and ``[set]``."""
    base = config.check()
    data = tomllib.loads(base.resolved_toml())
    if config.duration is not None:
        data["duration"] = config.duration
    set_path(data, "plant.integrator", config.integrator)
    for path, value in config.fixed.items():
        set_path(data, path, value)
    return data


def plan_campaign(config: CampaignConfig) -> CampaignPlan:
    """Draw the design and build every run's scenario (validated; errors name the field).

    Raises
    ------
    CampaignError
        If a drawn scenario is invalid (the draw and the field are named).
    """
    draws = make_draws(config, base_scenario_dict(config))
    tasks = []
    compiled: set[str] = set()
    for draw in draws:
        try:
            scenario = Scenario.model_validate(draw.scenario)
        except ValidationError as exc:
            raise CampaignError(_validation_message(f"draw {draw.draw}", exc)) from None
        for kind in config.controllers:
            variant = controller_variant(scenario, kind)
            _check_compiled(variant, kind, compiled)
            data = variant.model_dump(mode="json", exclude_none=True)
            data["name"] = f"{config.name}-{kind}-{draw.draw:04d}"
            tasks.append(
                {
                    "draw": draw.draw,
                    "controller": kind,
                    "scenario": data,
                    "allow_infeasible_reference": config.allow_infeasible_reference,
                }
            )
    return CampaignPlan(config, draws, tasks)


def _check_compiled(scenario: Scenario, kind: str, seen: set[str]) -> None:
    """Refuse, before any run, a ``solver = "rti-c"`` controller this machine cannot build
    (no C compiler) or a setting its generated C does not implement (once per setting)."""
    cfg = scenario.controller
    if getattr(cfg, "solver", None) != "rti-c":
        return
    key = cfg.model_dump_json()
    if key in seen:
        return
    seen.add(key)
    from auv_lmpc.codegen.build import require_compiler
    from auv_lmpc.codegen.controller import check_config
    from auv_lmpc.codegen.generate import CodegenError

    try:
        check_config(cfg)
        require_compiler()
    except CodegenError as exc:
        raise CampaignError(f"controller {kind!r}: {exc}") from None


def make_chunks(tasks: list[dict[str, Any]], size: int) -> list[list[dict[str, Any]]]:
    """Tasks grouped by controller configuration, in chunks of at most ``size``."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for task in tasks:
        groups.setdefault(configuration_key(task["scenario"]), []).append(task)
    return [group[i : i + size] for group in groups.values() for i in range(0, len(group), size)]


def default_chunk_size(n_tasks: int, n_workers: int) -> int:
    """About eight chunks per worker, at most :data:`MAX_CHUNK` runs each."""
    return max(1, min(MAX_CHUNK, math.ceil(n_tasks / (8 * max(n_workers, 1)))))


def _warm_up_worker() -> None:
    """Import what a chunk needs (CasADi, the controllers, the simulator) on a worker, so
    that the first chunk does not pay for it."""
    import auv_lmpc.campaign.tasks  # noqa: F401


@contextmanager
def dask_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """A Dask client on ``scheduler``, or on a fresh local cluster of ``workers``
    single-threaded processes bound to 127.0.0.1 (closed on exit, even on error). The
    workers present have imported the campaign's code when it is yielded (their start-up,
    not the first chunk's; workers that join later import it with their first chunk)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise CampaignError(
                f"--scheduler {scheduler!r}: cannot connect ({exc}); start one with "
                "`dask scheduler` or check the address"
            ) from None
        try:
            client.run(_warm_up_worker)
            yield client
        finally:
            client.close()
        return
    cluster = LocalCluster(
        n_workers=workers or os.cpu_count() or 1,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        # No dashboard; the scheduler's small HTTP server (health, metrics) on a free local
        # port, so a second cluster on this machine starts without a port warning.
        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
    )
    client = Client(cluster)
    try:
        client.run(_warm_up_worker)
        yield client
    finally:
        client.close()
        with quiet_worker_kill():
            cluster.close()


class _WorkerKillFilter(logging.Filter):
    """Drops the nanny's "Worker process still alive after ... seconds, killing" record."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith("Worker process still alive after")


@contextmanager
def quiet_worker_kill() -> Iterator[None]:
    """Silence one record of the ``distributed.nanny`` logger while a local cluster closes.

    Closing a :class:`distributed.LocalCluster` gives each worker process 4 s to exit; a
    worker that has loaded CasADi and built controllers often needs longer on a busy
    machine, and the nanny then logs a warning and ends it. All of the campaign's results
    are in by then, so that warning is noise; every other record of the logger (and of
    every other logger) still comes through.
    """
    logger = logging.getLogger("distributed.nanny")
    quiet = _WorkerKillFilter()
    logger.addFilter(quiet)
    try:
        yield
    finally:
        logger.removeFilter(quiet)


def _error_rows(chunk: list[dict[str, Any]], exc: BaseException) -> list[dict[str, Any]]:
    return [
        {"draw": t["draw"], "controller": t["controller"], "error": f"{type(exc).__name__}: {exc}"}
        for t in chunk
    ]


def run_campaign(
    config: CampaignConfig,
    out_dir: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    chunk_size: int | None = None,
    on_progress: Progress | None = None,
    client: Any = None,
) -> CampaignResult:
    """Run (or resume) ``config`` into ``out_dir``; return the final table.

    Parameters
    ----------
    config
        The campaign.
    out_dir
        Output folder; ``campaign.toml`` and ``parts/`` are written as the runs finish.
    workers
        Worker processes of a local cluster (default: one per core); 1 runs in-process.
    scheduler
        Address of an existing Dask scheduler (overrides ``workers``).
    resume
        Continue the campaign already in ``out_dir`` (same resolved campaign required).
    chunk_size
        Runs per task (default: :func:`default_chunk_size`).
    on_progress
        Called as ``on_progress(done, total, failures)``.
    client
        An existing :class:`distributed.Client` to submit to (tests share one).

    Raises
    ------
    CampaignError
        If ``out_dir`` holds another campaign, or a draw is invalid.
    """
    tic = time.perf_counter()
    plan = plan_campaign(config)
    out_dir = Path(out_dir)
    stored = out_dir / "campaign.toml"
    resolved = config.resolved_toml()
    if resume:
        if not stored.is_file():
            raise CampaignError(f"--resume {str(out_dir)!r}: no campaign.toml there to resume")
        if not _same_campaign(stored.read_text(), resolved):
            raise CampaignError(
                f"--resume {str(out_dir)!r}: it holds a different campaign (campaign.toml"
                " differs from this one); resume with the same campaign file"
            )
    elif stored.exists() or (out_dir / "parts").exists():
        raise CampaignError(
            f"--out {str(out_dir)!r} already holds a campaign; use --resume to continue it"
            " or choose a new folder"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    stored.write_text(resolved)
    rows, next_part = read_parts(out_dir) if resume else ([], 0)
    done = {(int(r["draw"]), str(r["controller"])) for r in rows}
    pending = [t for t in plan.tasks if (t["draw"], t["controller"]) not in done]
    total = len(plan.tasks)
    failures = sum(1 for r in rows if not r.get("success"))
    params = {d.draw: d.parameters for d in plan.draws}
    in_process = scheduler is None and client is None and workers == 1
    n_workers = 1 if in_process else (workers or os.cpu_count() or 1)
    chunks = make_chunks(pending, chunk_size or default_chunk_size(len(pending), n_workers))
    if on_progress is not None:
        on_progress(len(done), total, failures)

    def finish(chunk_rows: list[dict[str, Any]]) -> None:
        nonlocal next_part, failures
        for row in chunk_rows:
            row.update(params[row["draw"]])
            row["success"] = config.success.check(row)
            failures += not row["success"]
        write_part(
            out_dir, next_part, rows_to_frame(chunk_rows, plan.parameters, config.controllers)
        )
        next_part += 1
        rows.extend(chunk_rows)
        if on_progress is not None:
            on_progress(len(rows), total, failures)

    if in_process:
        for chunk in chunks:
            finish(run_chunk(chunk))
        label = "in-process"
    else:
        with _client(client, workers, scheduler) as dask:
            _run_on_dask(dask, chunks, finish)
            label = str(getattr(dask, "scheduler", None) and dask.scheduler.address)
    table = rows_to_frame(rows, plan.parameters, config.controllers)
    table.to_parquet(out_dir / "runs.parquet", engine="pyarrow", index=False)
    return CampaignResult(
        plan=plan,
        table=table,
        wall_time_s=time.perf_counter() - tic,
        runs_executed=len(pending),
        workers=f"{n_workers} worker(s), {label}",
    )


def _same_campaign(stored: str, resolved: str) -> bool:
    """Whether a folder's ``campaign.toml`` is the campaign ``resolved``: the same text, or
    the same once the defaults of keys added since it was written are filled in."""
    if stored == resolved:
        return True
    try:
        again = CampaignConfig.model_validate(tomllib.loads(stored)).resolved_toml()
    except (ValidationError, tomllib.TOMLDecodeError, CampaignError):
        return False
    return again == resolved


@contextmanager
def _client(client: Any, workers: int | None, scheduler: str | None) -> Iterator[Any]:
    if client is not None:
        yield client
        return
    with dask_client(workers, scheduler) as fresh:
        yield fresh


def _run_on_dask(
    client: Any, chunks: list[list[dict[str, Any]]], finish: Callable[[list[dict[str, Any]]], None]
) -> None:
    from distributed import as_completed

    futures = {client.submit(run_chunk, chunk, pure=False): chunk for chunk in chunks}
    try:
        for future in as_completed(futures):
            try:
                result = future.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker fails its chunk only
                result = _error_rows(futures[future], exc)
            finish(result)
    finally:
        for future in futures:
            future.cancel()


__all__ = [
    "CampaignPlan",
    "CampaignResult",
    "base_scenario_dict",
    "dask_client",
    "default_chunk_size",
    "make_chunks",
    "plan_campaign",
    "quiet_worker_kill",
    "run_campaign",
]
