"""Output folders: complete or absent, never mixed, reruns identical but for wall-clock
columns, and a run the plant cannot finish written as partial with its own exit code."""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from auv_lmpc import output_folder
from auv_lmpc import runner as runner_mod
from auv_lmpc.cli import EXIT_PARTIAL, app
from auv_lmpc.output_folder import (
    MANIFEST,
    STAGING_MARKER,
    OutputFolder,
    OutputFolderError,
    verify_manifest,
    write_file_atomic,
)
from auv_lmpc.plant import DynamicPlant
from auv_lmpc.results import WALL_CLOCK_COLUMNS, strict_json, write_metrics_json
from auv_lmpc.runner import RunOutput, run_scenario, write_run
from auv_lmpc.scenario import load_scenario

cli = CliRunner()
DATA = Path(__file__).parents[1] / "src/auv_lmpc/data"
SHORT = (DATA / "scenarios/case1.toml").read_text().replace("duration = 40.0", "duration = 1.0")


@pytest.fixture(scope="module")
def short_run() -> RunOutput:
    sc = load_scenario("case1").model_copy(update={"duration": 0.6})
    return run_scenario(sc)


@pytest.fixture
def scenario_file(tmp_path: Path) -> Path:
    path = tmp_path / "short.toml"
    path.write_text(SHORT)
    return path


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if ".partial-" in p.name or ".old-" in p.name)


def test_folder_is_renamed_into_place_with_a_manifest(tmp_path, short_run):
    out = tmp_path / "a" / "b"
    written = write_run(short_run, out)
    assert all(p.is_file() and p.parent == out for p in written)
    listed = verify_manifest(out)
    assert set(listed) == {p.name for p in written}
    assert _leftovers(out.parent) == []


def test_a_failure_while_plotting_leaves_no_folder(tmp_path, short_run, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("plotting failed")

    monkeypatch.setattr(runner_mod, "run_figure", broken)
    with pytest.raises(RuntimeError, match="plotting failed"):
        write_run(short_run, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert _leftovers(tmp_path) == []


def _write(target: Path, files: dict[str, str], *, overwrite: bool = False) -> None:
    with OutputFolder(target, overwrite=overwrite).staged() as staging:
        for name, text in files.items():
            (staging / name).write_text(text)


def test_existing_folders_are_refused_or_replaced_whole(tmp_path, short_run):
    out = tmp_path / "out"
    _write(out, {"a.csv": "1", "b.png": "2"})
    (out / "stale.txt").write_text("from an earlier run")
    with pytest.raises(OutputFolderError, match="--overwrite"):
        write_run(short_run, out)
    # a changed folder no longer verifies, but it is still ours: overwrite replaces it whole
    with pytest.raises(OutputFolderError, match=r"stale\.txt"):
        verify_manifest(out)
    _write(out, {"a.csv": "3"}, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["a.csv", MANIFEST]
    assert verify_manifest(out)["a.csv"]["bytes"] == 1
    assert _leftovers(tmp_path) == []
    # a folder auv-lmpc did not write is never deleted, even with overwrite
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    with pytest.raises(OutputFolderError, match="not an auv-lmpc output folder"):
        _write(mine, {"a.csv": "1"}, overwrite=True)
    assert (mine / "thesis.tex").read_text() == "precious"
    # an empty folder is fine
    (tmp_path / "empty").mkdir()
    _write(tmp_path / "empty", {"a.csv": "1"})
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize(
    ("name", "needle"),
    [("x" * 300, "bytes"), ("bad\0name", "NUL")],
)
def test_unusable_names_are_refused_before_anything_is_created(tmp_path, name, needle):
    with pytest.raises(OutputFolderError, match=needle):
        OutputFolder(tmp_path / "runs" / name).check()
    assert not (tmp_path / "runs").exists()


_KILL_SCRIPT = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from auv_lmpc import runner
    from auv_lmpc.scenario import load_scenario

    out, ready, overwrite = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3] == "1"
    run = runner.run_scenario(load_scenario("case1").model_copy(update={"duration": 0.4}))
    real = runner.run_figure

    def slow(*args, **kwargs):
        real(*args, **kwargs)
        ready.write_text("plotting")
        time.sleep(60)

    runner.run_figure = slow
    runner.write_run(run, out, overwrite=overwrite)
    """
)


def _start_writer(tmp_path: Path, out: Path, overwrite: bool) -> tuple[subprocess.Popen, Path]:
    ready = tmp_path / f"ready-{out.name}"
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILL_SCRIPT, str(out), str(ready), "1" if overwrite else "0"],
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    return proc, ready


def _kill_when_plotting(proc: subprocess.Popen, ready: Path) -> None:
    try:
        deadline = time.monotonic() + 120
        while not ready.exists():
            assert proc.poll() is None, "the writer ended before plotting"
            assert time.monotonic() < deadline, "the writer never reached plotting"
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()


def test_sigkill_while_writing_leaves_nothing_that_looks_complete(tmp_path, short_run):
    fresh, done = tmp_path / "fresh", tmp_path / "done"
    write_run(short_run, done)
    before = verify_manifest(done)
    # two writers at once: a new folder, and a rerun into the finished one
    writers = [_start_writer(tmp_path, fresh, False), _start_writer(tmp_path, done, True)]
    # and the command line, killed wherever it happens to be (loading or simulating 40 s)
    cli_out = tmp_path / "cli"
    command = [sys.executable, "-c", "from auv_lmpc.cli import app; app()", "run", "case1"]
    cli_proc = subprocess.Popen(
        [*command, "--out", str(cli_out)],
        env={**os.environ, "MPLBACKEND": "Agg"},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    for proc, ready in writers:
        _kill_when_plotting(proc, ready)
    cli_proc.send_signal(signal.SIGKILL)
    cli_proc.wait()
    assert not cli_out.exists()
    assert not fresh.exists()
    staged = _leftovers(tmp_path)
    assert len(staged) == 2 and all(".partial-" in name for name in staged), staged
    assert not any((tmp_path / name / MANIFEST).exists() for name in staged)
    # the killed rerun left the earlier run whole, not a mixture
    assert verify_manifest(done) == before
    assert all((tmp_path / name / STAGING_MARKER).is_file() for name in staged)


def test_the_next_write_removes_only_the_stale_staging_folders_and_logs_it(
    tmp_path, short_run, monkeypatch, caplog
):
    out = tmp_path / "out"
    killed = subprocess.Popen([sys.executable, "-c", "pass"])
    killed.wait()  # a process that has ended: what a killed writer's pid is
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    host = socket.gethostname()

    def staging(name: str, **marker: object) -> Path:
        folder = tmp_path / f".out.{name}"
        folder.mkdir()
        (folder / "trajectory.csv").write_text("t\n")
        if marker:
            payload = {"format": "auv-lmpc staging folder 1", "host": host, **marker}
            (folder / STAGING_MARKER).write_text(json.dumps(payload))
        return folder

    try:
        stale = staging("partial-aaaa", pid=killed.pid, created=time.time())
        stale_old = staging("old-bbbb", pid=killed.pid, created=time.time())
        live = staging("partial-cccc", pid=alive.pid, created=time.time())
        remote = {"pid": killed.pid, "created": time.time(), "host": host + "-elsewhere"}
        elsewhere = staging("partial-dddd", **remote)
        foreign = staging("partial-eeee")  # no marker: not written by auv-lmpc
        young = staging("partial-ffff", pid=killed.pid, created=time.time() + 3600)
        monkeypatch.setattr(output_folder, "_PROCESS_START", time.time() + 60)  # a later process
        with caplog.at_level("WARNING", logger="auv_lmpc.output_folder"):
            write_run(short_run, out)
    finally:
        alive.kill()
        alive.wait()
    assert not stale.exists() and not stale_old.exists()
    assert all(p.exists() for p in (live, elsewhere, foreign, young))
    removed = [
        r.getMessage() for r in caplog.records if "interrupted auv-lmpc run" in r.getMessage()
    ]
    assert len(removed) == 2 and str(stale) in removed[0] and str(stale_old) in removed[1]
    assert f"process {killed.pid}" in removed[0]
    assert not (out / STAGING_MARKER).exists() and STAGING_MARKER not in verify_manifest(out)


def test_cli_refuses_a_non_empty_out_before_running(tmp_path, scenario_file):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("keep")
    result = cli.invoke(app, ["run", str(scenario_file), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert "--overwrite" in result.output and "steps" not in result.output
    result = cli.invoke(app, ["run", str(scenario_file), "--out", str(out), "--overwrite"])
    assert result.exit_code == 2 and "not an auv-lmpc output folder" in result.output
    assert (out / "notes.txt").read_text() == "keep"


def _rows_without(path: Path, dropped: tuple[str, ...]) -> list[list[str]]:
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    keep = [i for i, name in enumerate(rows[0]) if name not in dropped]
    return [[row[i] for i in keep] for row in rows]


def test_reruns_are_bit_identical_except_wall_clock_columns(tmp_path, scenario_file):
    a, b = tmp_path / "first", tmp_path / "second"
    for out in (a, b):
        result = cli.invoke(app, ["run", str(scenario_file), "--out", str(out)])
        assert result.exit_code == 0, result.output
    assert set(WALL_CLOCK_COLUMNS) <= set(_rows_without(a / "trajectory.csv", ())[0])
    assert _rows_without(a / "trajectory.csv", WALL_CLOCK_COLUMNS) == _rows_without(
        b / "trajectory.csv", WALL_CLOCK_COLUMNS
    )
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    timing = {k for k in ma if k.startswith("solve_time_")}
    assert timing and {k: v for k, v in ma.items() if k not in timing} == {
        k: v for k, v in mb.items() if k not in timing
    }
    assert (a / "scenario.toml").read_bytes() == (b / "scenario.toml").read_bytes()


def test_metrics_json_is_strict(tmp_path):
    path = tmp_path / "m.json"
    write_metrics_json({"a": float("inf"), "b": [np.float64("nan"), 1.0], "c": None}, path)

    def refuse(token: str) -> None:
        raise AssertionError(f"non-standard JSON token {token}")

    data = json.loads(path.read_text(), parse_constant=refuse)
    assert data.pop("units") == {"a": None, "b": None, "c": None}  # no unit for these names
    assert data == {"a": None, "b": [None, 1.0], "c": None}
    assert "Infinity" not in strict_json({"x": -float("inf")})


def test_atomic_file_replaces_whole(tmp_path):
    path = tmp_path / "bench.json"
    write_file_atomic(path, "old")
    write_file_atomic(path, "new")
    assert path.read_text() == "new" and [p.name for p in tmp_path.iterdir()] == ["bench.json"]


def test_the_next_file_write_removes_only_stale_temporary_files_and_logs_it(
    tmp_path, monkeypatch, caplog
):
    path = tmp_path / "bench.json"
    # A writer killed between writing its temporary file and the rename.
    code = (
        "import os, sys; from pathlib import Path; from auv_lmpc import output_folder as o;"
        " os.replace = lambda *a: os._exit(9); o.write_file_atomic(Path(sys.argv[1]), 'half')"
    )
    killed = subprocess.run([sys.executable, "-c", code, str(path)], check=False)
    assert killed.returncode == 9
    (left,) = tmp_path.iterdir()
    assert left.name.startswith(".bench.json.partial-") and left.read_text() == "half"
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    tag = output_folder._host_tag()
    try:
        live = tmp_path / f".bench.json.partial-{alive.pid}-{tag}-aaaa"
        pid = left.name.split("-")[1]
        elsewhere = (
            tmp_path / f".bench.json.partial-{pid}-{'0' if tag[0] != '0' else '1'}{tag[1:]}-b"
        )
        foreign = tmp_path / ".bench.json.partial-cccc"  # not named by auv-lmpc
        other = tmp_path / f".other.json.partial-{pid}-{tag}-dddd"  # another target's
        for p in (live, elsewhere, foreign, other):
            p.write_text("{")
        young = tmp_path / f".bench.json.partial-{pid}-{tag}-eeee"
        young.write_text("{")
        os.utime(young, (time.time() + 3600, time.time() + 3600))  # after this process started
        monkeypatch.setattr(output_folder, "_PROCESS_START", time.time() + 60)  # a later process
        with caplog.at_level("WARNING", logger="auv_lmpc.output_folder"):
            write_file_atomic(path, "whole")
    finally:
        alive.kill()
        alive.wait()
    assert path.read_text() == "whole" and not left.exists()
    assert all(p.exists() for p in (live, elsewhere, foreign, other, young))
    removed = [
        r.getMessage() for r in caplog.records if "interrupted auv-lmpc write" in r.getMessage()
    ]
    assert len(removed) == 1 and str(left) in removed[0] and f"process {pid}" in removed[0]


def test_plant_failure_mid_run_writes_the_partial_run(tmp_path, scenario_file, monkeypatch):
    real = DynamicPlant.derivative

    def diverging(self, t, state, command):
        xdot = real(self, t, state, command)
        return xdot * np.nan if t > 0.5 else xdot

    monkeypatch.setattr(DynamicPlant, "derivative", diverging)
    out = tmp_path / "out"
    result = cli.invoke(app, ["run", str(scenario_file), "--out", str(out)])
    assert result.exit_code == EXIT_PARTIAL, result.output
    flat = " ".join(result.output.split())
    assert "stopped at t = 0.4 s of 1 s" in flat and "Traceback" not in flat
    assert "check the [plant] signals" in flat  # printed as written, not read as markup
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"] is False and metrics["stopped_at_s"] == pytest.approx(0.4)
    assert "not finite" in metrics["stop_reason"] and metrics["steps"] == 2
    with (out / "trajectory.csv").open() as fh:
        assert len(list(csv.reader(fh))) == 1 + 3  # header, t = 0, 0.2 and the stop at 0.4
    verify_manifest(out)
