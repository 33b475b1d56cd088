"""Campaigns: the file's validation, designs, determinism, Dask (a LocalCluster and a
real scheduler + worker), resume after a kill, and the outputs."""

from __future__ import annotations

import json
import logging
import math
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from auv_lmpc.campaign import tasks as tasks_mod
from auv_lmpc.campaign.config import CampaignConfig, CampaignError, load_campaign
from auv_lmpc.campaign.design import noise_seed, unit_points
from auv_lmpc.campaign.engine import dask_client, plan_campaign, quiet_worker_kill, run_campaign
from auv_lmpc.campaign.report import _infeasible_paragraph, write_outputs
from auv_lmpc.campaign.summary import summarise
from auv_lmpc.campaign.tasks import TIMING_COLUMNS
from auv_lmpc.cli import app
from auv_lmpc.codegen.build import find_compiler
from auv_lmpc.codegen.controller import CompiledLMPC

SMALL = """
name = "small"
base = "case1"
samples = 4
seed = 3
controllers = ["lmpc", "pid"]
duration = 2.0
[set]
"controller.solver" = "rti"
"controller.qp.compile" = false
[vary]
"initial_state.eta" = { offset = [[-0.5, 0.5], [-0.5, 0.5], [-1.0, 1.0]] }
"plant.current" = { speed = [0.0, 0.3], direction = [0.0, 6.28319] }
"controller.thrust_rate_max" = { choice = [500.0, 1000.0] }
"plant.noise.std" = { uniform = [[0.0, 0.01], [0.0, 0.01], [0, 0], [0, 0], [0, 0], [0, 0]] }
[success]
final_position_error = 0.2
"""


def _write(folder: Path, text: str, name: str = "c.toml") -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(text))
    return path


def _stable(table: pd.DataFrame) -> pd.DataFrame:
    return table.drop(columns=[c for c in TIMING_COLUMNS if c in table])


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> CampaignConfig:
    folder = tmp_path_factory.mktemp("campaign")
    return load_campaign(_write(folder, SMALL))


@pytest.fixture(scope="module")
def in_process(small, tmp_path_factory) -> tuple[Path, pd.DataFrame]:
    out = tmp_path_factory.mktemp("run") / "out"
    result = run_campaign(small, out, workers=1)
    write_outputs(result, out)
    return out, result.table


@pytest.fixture(scope="module")
def cluster_client() -> Iterator[object]:
    with dask_client(2, None) as client:  # the campaign's own local cluster
        yield client


# ---------------------------------------------------------------------------- the file


@pytest.mark.parametrize(
    ("edit", "named"),
    [
        ("samples = 4\nsmaples = 3", "smaples"),
        ('[vary]\n"plant.curent" = { uniform = [0.0, 1.0] }', "plant.curent"),
        ('[vary]\n"controller.horizon_len" = { choice = [5, 7] }', "controller.horizon_len"),
        ('[vary]\n"plant.hydrodynamic_factor" = { normal = [1.0, 0.1] }', "normal"),
        ('[vary]\n"plant.hydrodynamic_factor" = { uniform = [1.3, 0.7] }', "uniform"),
        ('[vary]\n"plant.hydrodynamic_factor" = { uniform = [0.7] }', "uniform"),
        ('[vary]\n"controller.thrust_rate_max" = { choice = [1.0, "a"] }', "choice"),
        ('[vary]\n"plant.current" = { speed = [0.0, 0.3] }', "plant.current"),
        ('[set]\n"initial_state.etta" = [0.0, 0.0, 0.0]', "initial_state.etta"),
        ('design = "halton"', "design"),
        ('controllers = ["lmpc", "mpc"]', "controllers"),
        (
            'design = "grid"\n[vary]\n"initial_state.eta" = { offset = [[0, 1], [0, 1], [0, 1]] }',
            "samples",
        ),
        ('[vary]\n"plant.hydrodynamic_factor" = { uniform = [11.0, 12.0] }', "hydrodynamic_factor"),
        ("[success]\nfinal_position_errror = 0.1", "final_position_errror"),
    ],
)
def test_malformed_campaign_is_rejected_with_the_field_named(tmp_path, edit, named) -> None:
    body = 'name = "bad"\nbase = "case1"\nsamples = 4\n' + edit + "\n"
    if edit.startswith("samples"):
        body = 'name = "bad"\nbase = "case1"\n' + edit + "\n"
    path = _write(tmp_path, body)
    result = CliRunner().invoke(app, ["campaign", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2, result.output
    assert named in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "o").exists()


def test_builtin_campaigns_plan_paired_runs() -> None:
    cfg = load_campaign("case1-robustness")
    assert (cfg.samples, cfg.controllers) == (500, ("lmpc", "nmpc", "backstepping", "pid"))
    fault = plan_campaign(load_campaign("case2-thruster-fault"))
    assert len(fault.tasks) == 4 * fault.config.samples
    faults = [d.scenario["plant"]["fault"] for d in fault.draws]
    assert {f["thruster"] for f in faults} == {1, 2, 3, 4}
    assert all(0.0 <= f["effectiveness"] <= 1.0 and 5.0 <= f["start"] <= 20.0 for f in faults)
    result = CliRunner().invoke(app, ["campaigns"])
    assert result.exit_code == 0 and "case2-thruster-fault" in result.output


def test_designs_fill_the_unit_cube_deterministically() -> None:
    for design in ("sobol", "lhs", "random"):
        a, b = unit_points(design, 16, 3, seed=5), unit_points(design, 16, 3, seed=5)
        np.testing.assert_array_equal(a, b)
        assert a.shape == (16, 3) and a.min() >= 0.0 and a.max() <= 1.0
        assert not np.array_equal(a, unit_points(design, 16, 3, seed=6))
    lhs = unit_points("lhs", 8, 2, seed=0)
    for j in range(2):  # one point per stratum in each coordinate
        assert sorted(np.floor(lhs[:, j] * 8).astype(int)) == list(range(8))


def test_draws_apply_the_distributions_and_share_noise_per_draw(small) -> None:
    plan = plan_campaign(small)
    base = small.load_base()
    for draw in plan.draws:
        p, sc = draw.parameters, draw.scenario
        speed, direction = p["plant.current.speed"], p["plant.current.direction"]
        np.testing.assert_allclose(
            sc["plant"]["current"], [speed * math.cos(direction), speed * math.sin(direction)]
        )
        np.testing.assert_allclose(
            sc["initial_state"]["eta"],
            np.array(base.initial_state.eta)
            + [p[f"initial_state.eta.offset[{i}]"] for i in range(3)],
        )
        assert sc["controller"]["thrust_rate_max"] in (500.0, 1000.0)
        assert sc["plant"]["integrator"] == "rk4" and sc["controller"]["solver"] == "rti"
        assert sc["plant"]["noise"]["seed"] == noise_seed(3, draw.draw)
    seeds = {(t["draw"], t["scenario"]["plant"]["noise"]["seed"]) for t in plan.tasks}
    assert len(seeds) == len(plan.draws)  # every controller of a draw sees the same noise


# ---------------------------------------------------------------------------- running


def test_in_process_campaign_table_and_outputs(in_process, small) -> None:
    out, table = in_process
    assert len(table) == 8 and list(table["controller"][:2]) == ["lmpc", "pid"]
    assert table["error"].isna().all()
    assert {"initial_state.eta.offset[0]", "plant.current.speed", "iae_position", "success"} <= set(
        table.columns
    )
    np.testing.assert_array_equal(
        table["success"].to_numpy(dtype=bool), (table["final_position_error"] <= 0.2).to_numpy()
    )
    pd.testing.assert_frame_equal(pd.read_parquet(out / "runs.parquet"), table)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["worst_reproduced"] == {"lmpc": True, "pid": True}
    assert summary["paired"]["pid"]["draws"] == 4
    html = (out / "report.html").read_text()
    assert "data:image/png;base64" in html and "Wilson" in html
    worst = sorted(p.name for p in (out / "worst").iterdir())
    assert len(worst) == 8 and worst[0].startswith("lmpc-")


def test_worst_file_reruns_bit_for_bit_from_the_cli(in_process, tmp_path) -> None:
    out, table = in_process
    name = sorted((out / "worst").glob("pid-*.toml"))[0]
    draw = int(name.stem.split("-")[1])
    result = CliRunner().invoke(app, ["run", str(name), "--out", str(tmp_path / "r")])
    assert result.exit_code == 0, result.output
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    row = table[(table["controller"] == "pid") & (table["draw"] == draw)].iloc[0]
    for key in ("iae_position", "final_position_error", "control_effort", "steps"):
        assert metrics[key] == row[key]


def test_same_seed_same_table_on_a_local_cluster(in_process, small, cluster_client, tmp_path):
    _, table = in_process
    again = run_campaign(small, tmp_path / "again", client=cluster_client, chunk_size=1)
    pd.testing.assert_frame_equal(_stable(again.table), _stable(table))


def test_a_run_that_raises_is_recorded_and_the_campaign_goes_on(tmp_path, cluster_client):
    text = SMALL.replace("duration = 2.0", "duration = 1.0").replace(
        '"plant.current" = { speed = [0.0, 0.3], direction = [0.0, 6.28319] }',
        '"plant.current" = { uniform = [[0.0, 4.0], [0.0, 0.0]] }',
    )
    # A strong current makes the reference infeasible for the vehicle: those runs raise
    # (InfeasibleReferenceError), the others finish.
    cfg = load_campaign(_write(tmp_path, text))
    result = run_campaign(cfg, tmp_path / "out", client=cluster_client)
    table = result.table
    raised = table["error"].notna()
    assert raised.any() and (~raised).any()
    assert table.loc[raised, "error"].str.contains("InfeasibleReferenceError").all()
    assert not table["allow_infeasible_reference"].any()
    summary = summarise(table, ["lmpc", "pid"], result.plan.parameters)
    raised_counts = sum(
        s["infeasible_reference"]["raised"] for s in summary["controllers"].values()
    )
    assert raised_counts == int(raised.sum())
    assert f"{raised_counts} runs raised `InfeasibleReferenceError`" in _infeasible_paragraph(
        False, summary
    )
    assert not table.loc[raised, "success"].any() and table.loc[raised, "iae_position"].isna().all()
    current = table["plant.current[0]"]
    assert current[raised].min() > current[~raised].max()


def test_allow_infeasible_reference_flies_those_draws_and_reports_the_count(tmp_path) -> None:
    text = SMALL.replace("duration = 2.0", "duration = 0.6").replace(
        '"plant.current" = { speed = [0.0, 0.3], direction = [0.0, 6.28319] }',
        '"plant.current" = { uniform = [[0.0, 4.0], [0.0, 0.0]] }',
    )
    allowed = load_campaign(
        _write(tmp_path, text.replace("seed = 3", "seed = 3\nallow_infeasible_reference = true"))
    )
    assert "allow_infeasible_reference = true" in allowed.resolved_toml()
    refused = load_campaign(_write(tmp_path, text, "refused.toml"))
    assert "allow_infeasible_reference = false" in refused.resolved_toml()
    out = tmp_path / "allowed"
    result = run_campaign(allowed, out, workers=1)
    table = result.table
    infeasible = ~table["reference_feasible"].astype(bool)
    assert infeasible.any() and (~infeasible).any()
    assert table["error"].isna().all() and table["allow_infeasible_reference"].all()
    summary = write_outputs(result, out)
    counts = {k: s["infeasible_reference"] for k, s in summary["controllers"].items()}
    assert counts["lmpc"] == {
        "flown": int(infeasible[table["controller"] == "lmpc"].sum()),
        "raised": 0,
    }
    assert summary["allow_infeasible_reference"] is True
    report = (out / "report.md").read_text()
    flown = sum(c["flown"] for c in counts.values())
    assert f"{flown} runs flew a reference beyond the vehicle's limits" in report
    assert all(summary["worst_reproduced"].values())
    worst = next((out / "worst").glob("lmpc-*.toml")).read_text()
    assert worst.startswith("# Drawn by a campaign with allow_infeasible_reference = true")
    bad = _write(tmp_path, text.replace("seed = 3", 'seed = 3\nallow_infeasible_reference = "yes"'))
    cli = CliRunner().invoke(app, ["campaign", str(bad), "--out", str(tmp_path / "o")])
    assert cli.exit_code == 2 and "allow_infeasible_reference" in cli.output


def test_cluster_shutdown_silences_only_the_worker_kill_record(caplog) -> None:
    nanny = logging.getLogger("distributed.nanny")
    with caplog.at_level(logging.WARNING, logger="distributed.nanny"):
        with quiet_worker_kill():
            nanny.warning("Worker process still alive after 4.0 seconds, killing")
            nanny.warning("Restarting worker")
        nanny.warning("Worker process still alive after 4.0 seconds, killing")
    assert [r.getMessage() for r in caplog.records] == [
        "Restarting worker",
        "Worker process still alive after 4.0 seconds, killing",
    ]
    assert not nanny.filters


COMPILED = """
name = "compiled"
base = "case1"
samples = 2
seed = 4
controllers = ["lmpc"]
duration = 1.0
[set]
"controller.solver" = "rti-c"
[vary]
"initial_state.eta" = { offset = [[-0.5, 0.5], [-0.5, 0.5], [-1.0, 1.0]] }
"""


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler (set CC or install gcc)")
def test_a_campaign_runs_the_generated_c_and_matches_the_python_rti(tmp_path) -> None:
    compiled = run_campaign(load_campaign(_write(tmp_path, COMPILED)), tmp_path / "c", workers=1)
    python = load_campaign(_write(tmp_path, COMPILED.replace('"rti-c"', '"rti"'), "py.toml"))
    rti = run_campaign(python, tmp_path / "py", workers=1).table
    table = compiled.table
    assert table["error"].isna().all() and len(table) == 2
    built = [ctrl for _, ctrl in tasks_mod._BUILT.values()]
    assert any(isinstance(ctrl, CompiledLMPC) for ctrl in built)  # built once, reused
    for key in ("iae_position", "final_position_error", "control_effort"):
        np.testing.assert_allclose(table[key], rti[key], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(table["fallback_count"], rti["fallback_count"])


def test_a_campaign_with_rti_c_and_no_compiler_is_refused(tmp_path, monkeypatch) -> None:
    from auv_lmpc.codegen import build as cbuild

    monkeypatch.setattr(cbuild, "find_compiler", lambda: None)
    path = _write(tmp_path, COMPILED)
    result = CliRunner().invoke(app, ["campaign", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2, result.output
    assert "controller 'lmpc'" in result.output and "needs a C compiler" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "o" / "parts").exists()
    hpipm = COMPILED.replace("[vary]", '"controller.qp.solver" = "hpipm"\n[vary]')
    with pytest.raises(CampaignError, match="qp.solver"):
        plan_campaign(load_campaign(_write(tmp_path, hpipm, "h.toml")))


def test_bench_loop_splits_the_wall_time_and_checks_the_targets() -> None:
    from auv_lmpc.campaign.bench import TARGETS, targets, time_loop

    (timing,) = time_loop(repeats=1, loops=(("rti", "rk4"),), duration=1.0)
    assert (timing.solver, timing.integrator, timing.steps) == ("rti", "rk4", 5)
    shares = timing.shares
    assert all(v >= 0 for v in shares.values()) and sum(shares.values()) == pytest.approx(1.0)
    # what each part took (no comparison between them: that would be a timed test)
    assert timing.controller_s > 0 and timing.plant_s > 0
    assert timing.controller_s + timing.plant_s <= timing.wall_s
    assert timing.cpu_s > 0 and timing.steps_per_cpu_s == timing.steps / timing.cpu_s
    checked = targets(timing.steps_per_s, 1.0)
    assert checked["speed_up"] == {"value": 1.0, "target": TARGETS["speed_up"], "met": False}
    assert checked["rti_rk4_steps_per_s"]["met"] is (timing.steps_per_s >= 3000.0)


def test_bench_scaling_times_one_campaign_in_process_and_on_the_workers(cluster_client) -> None:
    from auv_lmpc.campaign.bench import SCALING_CAMPAIGN, time_scaling

    spec = {**SCALING_CAMPAIGN, "samples": 3, "duration": 0.6}
    out = time_scaling(CampaignConfig.model_validate(spec), cluster_client)
    assert (out["runs"], out["workers"], out["duration_s"]) == (3, 2, 0.6)
    ratio = out["workers_2_runs_per_s"] / out["workers_1_runs_per_s"]
    assert out["speed_up"] == pytest.approx(ratio) and out["speed_up"] > 0
    assert 0 < out["worker_busy_fraction"] <= 1
    assert min(out["workers_1_run_wall_s"], out["workers_2_run_wall_s"]) > 0


KILL = """
name = "kill"
base = "case1"
samples = 8
seed = 7
controllers = ["pid"]
duration = 1.0
[vary]
"initial_state.eta" = { offset = [[-0.5, 0.5], [-0.5, 0.5], [-1.0, 1.0]] }
"plant.hydrodynamic_factor" = { uniform = [0.8, 1.2] }
"""


def test_campaign_on_a_real_scheduler_and_worker(tmp_path) -> None:
    path = _write(tmp_path, KILL.replace("samples = 20", "samples = 3"))
    table = run_campaign(load_campaign(path), tmp_path / "local", workers=1).table
    scheduler_file = tmp_path / "scheduler.json"
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "distributed.cli.dask_scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(scheduler_file),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "distributed.cli.dask_worker",
                    address,
                    "--nthreads",
                    "1",
                    "--nworkers",
                    "1",
                    "--host",
                    "127.0.0.1",
                    "--no-dashboard",
                    "--no-nanny",
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(1, timeout=60)
        got = run_campaign(load_campaign(path), tmp_path / "out", scheduler=address).table
        pd.testing.assert_frame_equal(_stable(got), _stable(table))
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in reversed(procs):
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_resume_after_a_kill_runs_no_draw_twice_and_gives_the_same_table(tmp_path) -> None:
    path = _write(tmp_path, KILL)
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [
            str(Path(sys.executable).parent / "auv-lmpc"),
            "campaign",
            str(path),
            "--out",
            str(out),
            "--workers",
            "1",
            "--chunk-size",
            "1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((out / "parts").glob("part-*.parquet"))) >= 3:
                break
            time.sleep(0.002)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    parts_before = len(list((out / "parts").glob("part-*.parquet")))
    assert proc.returncode != 0 and 3 <= parts_before < 8, "not killed part-way"
    assert not (out / "runs.parquet").exists()
    cfg = load_campaign(path)
    resumed = run_campaign(cfg, out, workers=1, resume=True)
    assert resumed.runs_executed == 8 - parts_before
    rows = pd.concat(pd.read_parquet(p) for p in sorted((out / "parts").glob("*.parquet")))
    assert len(rows) == 8 and not rows.duplicated(["draw", "controller"]).any()
    whole = run_campaign(cfg, tmp_path / "whole", workers=1)
    pd.testing.assert_frame_equal(_stable(resumed.table), _stable(whole.table))
    with pytest.raises(CampaignError, match="already holds a campaign"):
        run_campaign(cfg, out, workers=1)
    other = load_campaign(_write(tmp_path, KILL.replace("seed = 7", "seed = 8"), "o.toml"))
    with pytest.raises(CampaignError, match="different campaign"):
        run_campaign(other, out, workers=1, resume=True)
    # a folder written before a key with a default existed resumes as the same campaign
    stored = out / "campaign.toml"
    stored.write_text(stored.read_text().replace("allow_infeasible_reference = false\n", ""))
    assert "allow_infeasible_reference" not in stored.read_text()
    again = run_campaign(cfg, out, workers=1, resume=True)
    assert again.runs_executed == 0
    pd.testing.assert_frame_equal(_stable(again.table), _stable(whole.table))
