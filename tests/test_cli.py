"""The command line: outputs of a run, and clean errors for bad scenario files."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from auv_lmpc.cli import app
from auv_lmpc.metrics import compute_metrics
from auv_lmpc.results import arrays_from_csv, read_trajectory_csv
from auv_lmpc.scenario import load_scenario

runner = CliRunner()
CASE1 = (Path(__file__).parents[1] / "src/auv_lmpc/data/scenarios/case1.toml").read_text()


@pytest.fixture(scope="module")
def case1_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "case1"
    result = runner.invoke(app, ["run", "case1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "position IAE" in result.output
    return out


def test_run_writes_every_output(case1_dir):
    for name in (
        "trajectory.csv",
        "metrics.json",
        "scenario.toml",
        "trajectory.png",
        "tracking_error.png",
        "control_input.png",
        "input_rate.png",
        "velocity.png",
        "force.png",
    ):
        assert (case1_dir / name).stat().st_size > 0, name


def test_trajectory_csv_layout(case1_dir):
    cols = read_trajectory_csv(case1_dir / "trajectory.csv")
    required = [
        "t",
        "x",
        "y",
        "psi",
        "u",
        "v",
        "r",
        "x_ref",
        "y_ref",
        "psi_ref",
        "T1",
        "T2",
        "T3",
        "T4",
        "tau_u",
        "tau_v",
        "tau_r",
        "solve_time_s",
        "status",
    ]
    assert all(c in cols for c in required)
    assert cols["t"].size == 201
    np.testing.assert_allclose(np.diff(cols["t"]), 0.2, atol=1e-12)
    assert np.all(np.isnan(cols["T1"][-1:])) and np.all(np.isfinite(cols["T1"][:-1]))
    assert cols["status"][-1] == ""
    # tau = B T on every row.
    from auv_lmpc.vehicle import load_vehicle

    B = load_vehicle("falcon").B
    T = np.column_stack([cols[f"T{i}"][:-1] for i in range(1, 5)])
    tau = np.column_stack([cols[c][:-1] for c in ("tau_u", "tau_v", "tau_r")])
    np.testing.assert_allclose(T @ B.T, tau, rtol=1e-12, atol=1e-9)


def test_metrics_recompute_from_csv(case1_dir):
    metrics = json.loads((case1_dir / "metrics.json").read_text())
    cols = read_trajectory_csv(case1_dir / "trajectory.csv")
    sc = load_scenario(case1_dir / "scenario.toml")
    limits = sc.controller.limits(sc.vehicle_params)
    again = compute_metrics(arrays_from_csv(cols, ["T1", "T2", "T3", "T4"]), limits)
    for key, value in again.items():
        if value is None:
            assert metrics[key] is None, key
        else:
            assert metrics[key] == pytest.approx(value, rel=1e-12, abs=0), key
    for key in (
        "iae_position",
        "rmse_position",
        "final_position_error",
        "max_abs_thrust",
        "max_abs_thrust_step",
        "fallback_count",
        "contraction_violations",
        "solve_time_median_s",
        "solve_time_p95_s",
    ):
        assert key in metrics


def test_resolved_scenario_reproduces_the_run(case1_dir, tmp_path):
    resolved = load_scenario(case1_dir / "scenario.toml")
    expected = load_scenario("case1").model_dump()
    expected["controller"]["deadline"] = 0.2  # resolved: the default, the sampling period
    expected["controller"]["rk4_substeps"] = 1  # resolved: "auto" for the Falcon at 0.2 s
    # resolved: the auxiliary law's gains by name and value (the MPC4AMVs ones)
    expected["controller"]["auxiliary_gains"] = "mpc4amvs"
    expected["controller"]["gains"] = {"Lambda": (1.0,) * 3, "Kp": (1.0,) * 3, "Kd": (1.0,) * 3}
    assert resolved.model_dump() == expected
    data = tomllib.loads((case1_dir / "scenario.toml").read_text())
    assert data["controller"]["thrust_max"] == 500.0
    out = tmp_path / "again"
    result = runner.invoke(app, ["run", str(case1_dir / "scenario.toml"), "--out", str(out)])
    assert result.exit_code == 0, result.output
    a = read_trajectory_csv(case1_dir / "trajectory.csv")
    b = read_trajectory_csv(out / "trajectory.csv")
    np.testing.assert_allclose(a["x"], b["x"], atol=1e-9)
    np.testing.assert_allclose(a["T1"], b["T1"], atol=1e-6)


def test_scenarios_lists_builtins():
    result = runner.invoke(app, ["scenarios"])
    assert result.exit_code == 0
    assert "case1" in result.output and "case2" in result.output


def _bad(tmp_path: Path, text: str) -> tuple[int, str]:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    result = runner.invoke(app, ["run", str(path), "--out", str(tmp_path / "out")])
    return result.exit_code, result.output


@pytest.mark.parametrize(
    ("old", "new", "field", "hint"),
    [
        ("horizon = 7", "horizon = 7\nhorizn = 3", "controller.horizn", "unknown key"),
        ("horizon = 7", 'horizon = "seven"', "controller.horizon", "integer"),
        ("horizon = 7", "horizon = -3", "controller.horizon", "greater than or equal to 1"),
        ('y = "sin(0.5*t)"', 'y = "sin(0.5*t"', "reference.y", "cannot parse"),
        ('y = "sin(0.5*t)"', 'y = "os.system(1)"', "reference.y", "not allowed"),
        ("duration = 40.0", "duration = nan", "duration", "finite"),
        ("thrust_max = 500.0", "thrust_max = -5.0", "controller.thrust_max", "greater than 0"),
        ('kind = "lmpc"', 'kind = "magic"', "controller", "unknown controller kind"),
        ("Q = [1e5, 1e5, 1e3, 1e2, 1e2, 1e2]", "Q = [1.0, 2.0]", "controller.Q", "6 entries"),
        ('name = "case1"\n', "", "name", "missing"),
        (
            "eta = [0.0, -0.5, 1.5707963267948966]",
            "eta = [0.0, inf, 0.0]",
            "initial_state.eta.1",
            "finite",
        ),
        ("duration = 40.0", "duration = 40.1", "duration", "whole number"),
        ("thrust_max = 500.0", "thrust_max = 600.0", "controller.thrust_max", "exceeds"),
    ],
)
def test_bad_scenario_is_a_clean_error(tmp_path, old, new, field, hint):
    assert old in CASE1
    code, output = _bad(tmp_path, CASE1.replace(old, new, 1))
    assert code == 2, output
    assert field in output and hint in output, output
    assert "Traceback" not in output
    assert not (tmp_path / "out").exists()


def test_unknown_scenario_name_and_bad_toml(tmp_path):
    result = runner.invoke(app, ["run", "no-such-case"])
    assert result.exit_code == 2 and "neither a built-in" in result.output
    code, output = _bad(tmp_path, "name = ")
    assert code == 2 and "not valid TOML" in output
    code, output = _bad(tmp_path, CASE1.replace('x = "0.5*t"', 'x = "0*t"'))
    assert code == 2 and "cusp" in output
    code, output = _bad(tmp_path, CASE1.replace('model = "falcon"', 'model = "nope.toml"'))
    assert code == 2 and "nope.toml" in output


def test_scenario_can_point_at_its_own_vehicle_file(tmp_path):
    vehicle = (Path(__file__).parents[1] / "src/auv_lmpc/data/vehicles/falcon.toml").read_text()
    (tmp_path / "heavy.toml").write_text(
        vehicle.replace('name = "falcon"', 'name = "heavy"').replace("mass = 116.0", "mass = 150.0")
    )
    text = CASE1.replace('model = "falcon"', 'model = "heavy.toml"').replace(
        "duration = 40.0", "duration = 4.0"
    )
    (tmp_path / "sc.toml").write_text(text)
    sc = load_scenario(tmp_path / "sc.toml")
    assert sc.vehicle_params.name == "heavy"
    assert sc.vehicle_params.rigid_body.mass == 150.0
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(tmp_path / "sc.toml"), "--out", str(out)])
    assert result.exit_code == 0, result.output
    resolved = tomllib.loads((out / "scenario.toml").read_text())
    assert Path(resolved["vehicle"]["model"]).is_absolute()
    assert load_scenario(out / "scenario.toml").vehicle_params.rigid_body.mass == 150.0


def test_errors_name_the_offending_field(tmp_path):
    code, output = _bad(tmp_path, CASE1.replace('y = "sin(0.5*t)"', 'y = "1/(t-3)"'))
    assert code == 2 and "reference.y:" in output and "t = 3 s" in output
    assert "reference.x" not in output
    code, output = _bad(tmp_path, CASE1.replace("duration = 40.0", "duration = 40.1"))
    assert code == 2 and "  duration: " in output and "(top level)" not in output


def test_output_file_may_be_overwritten_but_not_be_a_folder(tmp_path):
    import typer

    from auv_lmpc.cli import check_output_path

    existing = tmp_path / "bench.json"
    existing.write_text("{}")
    check_output_path(existing, "--json", is_file=True)  # overwriting a file is fine
    check_output_path(tmp_path / "new" / "bench.json", "--json", is_file=True)
    with pytest.raises(typer.Exit):
        check_output_path(tmp_path, "--json", is_file=True)
    with pytest.raises(typer.Exit):
        check_output_path(existing / "sub.json", "--json", is_file=True)
