"""The Python API: ``import auv_lmpc as al``, scenarios from every source, validated changes,
the run result (arrays, table, figures, run folder and back), step-by-step use, logging and
no global state changed on import."""

from __future__ import annotations

import importlib.metadata
import json
import logging
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from pydantic import ValidationError

import auv_lmpc as al
from auv_lmpc.results import read_trajectory_csv

SHORT = {"duration": 2.0}


@pytest.fixture(scope="module")
def short_run() -> al.RunResult:
    """Case 1 for 2 s (10 steps)."""
    return al.run(al.load_scenario("case1").replace(**SHORT))


def test_version_is_the_installed_package_version() -> None:
    assert al.__version__ == importlib.metadata.version("auv-lmpc")


def test_every_exported_name_exists_and_is_documented() -> None:
    for name in al.__all__:
        obj = getattr(al, name)
        if name != "__version__":
            assert obj.__doc__ and obj.__doc__.strip(), name


def test_import_changes_no_global_state() -> None:
    code = """
import logging, sys, warnings
import matplotlib
matplotlib.use("pdf")
# Dependencies install warnings filters of their own (CasADi, SciPy): import them first.
import casadi, scipy.integrate, scipy.optimize, matplotlib.figure, pydantic, typer, rich
filters = list(warnings.filters)
root = list(logging.getLogger().handlers)
import auv_lmpc, auv_lmpc.cli, auv_lmpc.plots, auv_lmpc.roa, auv_lmpc.compare, auv_lmpc.reproduce
assert matplotlib.get_backend() == "pdf", matplotlib.get_backend()
assert list(warnings.filters) == filters
assert list(logging.getLogger().handlers) == root
assert logging.getLogger("auv_lmpc").handlers == []
assert "matplotlib.pyplot" not in sys.modules, "pyplot imported"
"""
    env = {k: v for k, v in __import__("os").environ.items() if k != "MPLBACKEND"}
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=False, env=env
    )
    assert proc.returncode == 0, proc.stderr


def test_load_scenario_from_name_path_text_and_dict(tmp_path: Path) -> None:
    by_name = al.load_scenario("case1")
    text = by_name.resolved_toml()
    path = tmp_path / "case1.toml"
    path.write_text(text)
    from_file = al.load_scenario(path)
    # The resolved TOML fills in defaults (e.g. the vehicle's thrust limit): compare it.
    assert tomllib.loads(from_file.resolved_toml()) == tomllib.loads(text)
    assert from_file.base_dir == tmp_path.resolve()
    assert tomllib.loads(al.load_scenario(text).resolved_toml()) == tomllib.loads(text)
    data = by_name.model_dump(mode="json", exclude_none=True)
    assert al.load_scenario(data).model_dump() == by_name.model_dump()
    with pytest.raises(al.ScenarioError, match="neither a built-in"):
        al.load_scenario("no-such-case")
    with pytest.raises(al.ScenarioError, match="not valid TOML"):
        al.load_scenario("duration = = 3")
    with pytest.raises(TypeError, match="not int \\(5\\)"):  # was "neither a built-in"
        al.load_scenario(5)  # type: ignore[arg-type]


def test_dict_and_text_are_validated_like_a_file() -> None:
    data = al.load_scenario("case1").model_dump(mode="json", exclude_none=True)
    data["duration"] = True  # strict: a boolean is not a number
    with pytest.raises(ValidationError, match="duration"):
        al.load_scenario(data)


def test_replace_is_validated_like_the_file_loader() -> None:
    base = al.load_scenario("case1")
    sc = base.replace(**{"controller.horizon": 10, "plant.tau_ext": [0.0, 5.0, 0.0]})
    assert sc.controller.horizon == 10 and sc.plant.tau_ext == (0.0, 5.0, 0.0)
    assert base.controller.horizon == 7  # the original is unchanged (frozen)
    for change, field in (
        ({"controller.horizon": 0}, "horizon"),
        ({"controller.horizn": 3}, "horizn"),
        ({"controller.horizon": 7.5}, "horizon"),
        ({"duration": "40"}, "duration"),
        ({"controller.Q": [1.0]}, "Q"),
    ):
        with pytest.raises(ValidationError, match=field):
            base.replace(**change)
    with pytest.raises(al.ScenarioError, match="is a value, not a table"):
        base.replace(**{"duration.x": 1.0})
    # A whole table may be replaced, e.g. to switch the controller.
    pid = base.replace(controller={"kind": "pid"})
    assert pid.controller.kind == "pid"


def test_replace_keeps_the_folder_of_a_file_scenario(tmp_path: Path) -> None:
    vehicle = tmp_path / "boat.toml"
    from importlib import resources

    vehicle.write_text(
        (resources.files("auv_lmpc") / "data" / "vehicles" / "falcon.toml").read_text()
    )
    text = al.load_scenario("case1").resolved_toml().replace('"falcon"', '"boat.toml"')
    (tmp_path / "s.toml").write_text(text)
    sc = al.load_scenario(tmp_path / "s.toml").replace(duration=1.0)
    assert sc.vehicle_params.thrust_max == 500.0


def test_result_arrays_are_named_and_aligned(short_run: al.RunResult) -> None:
    res = short_run
    n = 10
    assert res.time.shape == (n + 1,)
    assert res.states.shape == (n + 1, 6) and res.state_names == ("x", "y", "psi", "u", "v", "r")
    assert res.inputs.shape == (n + 1, 4) and res.input_names == ("T1", "T2", "T3", "T4")
    assert np.all(np.isnan(res.inputs[-1])) and np.all(np.isfinite(res.inputs[:-1]))
    assert np.all(np.abs(res.inputs[:-1]) <= 500.0)
    assert res.reference.shape == (n + 1, 6)
    np.testing.assert_allclose(res.reference[:, 1], np.sin(0.5 * res.time), atol=1e-12)
    assert len(res.status) == n and all(isinstance(s, al.StepStatus) for s in res.status)
    assert res.metrics["steps"] == n and res.controller == "lmpc"


def test_to_pandas_is_trajectory_csv(short_run: al.RunResult, tmp_path: Path) -> None:
    frame = short_run.to_pandas()
    short_run.save(tmp_path / "run")
    columns = read_trajectory_csv(tmp_path / "run" / "trajectory.csv")
    assert list(frame.columns) == list(columns)
    assert len(frame) == short_run.time.size
    for name, values in columns.items():
        if name == "status":
            assert list(frame[name][:-1]) == list(values[:-1])
            assert frame[name].isna().iloc[-1]
        else:
            np.testing.assert_array_equal(frame[name].to_numpy(dtype=float), values)


def test_save_and_load_run_round_trip(short_run: al.RunResult, tmp_path: Path) -> None:
    written = short_run.save(tmp_path / "run")
    names = {p.name for p in written}
    assert {"trajectory.csv", "metrics.json", "scenario.toml", "velocity.png"} <= names
    back = al.load_run(tmp_path / "run")
    np.testing.assert_array_equal(back.time, short_run.time)
    np.testing.assert_array_equal(back.states, short_run.states)
    np.testing.assert_array_equal(back.inputs, short_run.inputs)
    np.testing.assert_allclose(back.reference, short_run.reference, rtol=0, atol=1e-12)
    assert back.status == short_run.status
    assert back.metrics == json.loads(json.dumps(short_run.metrics))
    assert tomllib.loads(back.scenario.resolved_toml()) == tomllib.loads(
        short_run.scenario.resolved_toml()
    )
    assert isinstance(back.plot("control_input"), Figure)
    with pytest.raises(al.ScenarioError, match="not a run folder"):
        al.load_run(tmp_path)
    # never mixes two runs; the refusal names the folder and the Python way to replace it
    target = str(tmp_path / "run")
    with pytest.raises(al.OutputFolderError, match="overwrite=True") as refused:
        short_run.save(target)
    assert target in str(refused.value) and "--overwrite" not in str(refused.value)
    assert short_run.save(tmp_path / "run", overwrite=True)


def test_plot_returns_figures_without_pyplot(short_run: al.RunResult) -> None:
    for kind in short_run.plot_kinds:
        fig = short_run.plot(kind)
        assert isinstance(fig, Figure) and fig.axes, kind
    assert (
        "matplotlib.pyplot" not in sys.modules
        or not __import__("matplotlib.pyplot").pyplot.get_fignums()
    )
    with pytest.raises(ValueError, match="use one of"):
        short_run.plot("bode")


def test_run_accepts_any_scenario_source() -> None:
    res = al.run({**al.load_scenario("case1").model_dump(mode="json"), "duration": 0.4})
    assert res.metrics["steps"] == 2


def test_step_by_step_with_the_predicted_horizon() -> None:
    sc = al.load_scenario("case1").replace(**{"controller.horizon": 5})
    controller = sc.build_controller()
    plant = sc.build_plant()
    x = sc.initial_state.state
    T_prev = np.zeros(4)
    controller.reset(0.0, x, T_prev)
    assert controller.last_prediction is None
    delta = controller.sampling_period
    for k in range(3):
        step = controller.step(k * delta, x)
        pred = controller.last_prediction
        assert isinstance(pred, al.Prediction) and pred.accepted
        assert pred.states.shape == (6, 6) and pred.inputs.shape == (5, 4)
        np.testing.assert_allclose(pred.time, k * delta + delta * np.arange(6))
        np.testing.assert_allclose(pred.states[0], x, atol=1e-8)
        np.testing.assert_allclose(pred.inputs[0], step.command, atol=1e-3)
        # the plan respects the thrust and rate limits (seed eqs. 9d, 9e)
        assert np.all(np.abs(pred.inputs) <= 500.0 + 1e-4)
        steps = np.diff(np.vstack([T_prev, pred.inputs]), axis=0)
        assert np.all(np.abs(steps) <= 200.0 + 1e-4)
        T_prev = step.command
        x = al.integrate_hold(plant, k * delta, x, step.command, delta)
    # The predicted next state is the plant's up to the predictor's discretisation (one RK4
    # step of 0.2 s against DOP853 at 1e-10: a few 1e-2 in the yaw rate during the turn).
    assert np.linalg.norm(pred.states[1] - x) < 0.1
    assert np.linalg.norm(pred.states[1, :3] - x[:3]) < 5e-3


def test_cascade_and_explicit_laws_expose_their_prediction() -> None:
    cascade = al.load_scenario("case1-cascade").build_controller()
    cascade.reset(0.0, np.array([0.0, -0.5, np.pi / 2, 0, 0, 0]), np.zeros(4))
    cascade.step(0.0, np.array([0.0, -0.5, np.pi / 2, 0, 0, 0]))
    pred = cascade.last_prediction
    assert pred is not None and pred.states.shape == (8, 3) and pred.inputs.shape == (7, 2)
    pid = al.load_scenario("case1").replace(controller={"kind": "pid"}).build_controller()
    assert pid.last_prediction is None


def test_library_logs_through_the_package_logger(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO, logger="auv_lmpc"):
        al.run(al.load_scenario("case1").replace(duration=0.4))
    messages = [r.getMessage() for r in caplog.records if r.name.startswith("auv_lmpc")]
    assert any(m.startswith("running case1") for m in messages)
    assert any(m.startswith("finished case1") for m in messages)


def test_explicit_laws_have_no_solve_time() -> None:
    from auv_lmpc.report import metrics_table

    res = al.run(al.load_scenario("case1").replace(controller={"kind": "pid"}, duration=0.4))
    assert np.all(np.isnan(res.simulation.solve_time_s))
    assert res.metrics["solve_time_median_s"] is None
    table = metrics_table([res.metrics])
    row = next(r for r in table.rows if r[0] == "solve time median")
    assert row[2] == "n/a"


@pytest.mark.parametrize("name", ["case1-current-ekf", "case1-kinematic"])
def test_load_run_of_other_vehicles_and_feedback(name: str, tmp_path: Path) -> None:
    res = al.run(al.load_scenario(name).replace(duration=0.6))
    res.save(tmp_path / "run")
    back = al.load_run(tmp_path / "run")
    assert back.input_names == res.input_names and back.state_names == res.state_names
    np.testing.assert_array_equal(back.inputs, res.inputs)
    np.testing.assert_array_equal(back.simulation.measured, res.simulation.measured)
    if res.simulation.estimation is not None:
        assert back.simulation.estimation is not None
        assert back.simulation.estimation.names == res.simulation.estimation.names
        np.testing.assert_array_equal(
            back.simulation.estimation.values, res.simulation.estimation.values
        )
    assert list(back.to_pandas().columns) == list(res.to_pandas().columns)


def test_reference_check_and_allocation_are_exported() -> None:
    sc = al.load_scenario("case1")
    reports = al.check_reference(sc)
    assert reports and all(float(r.fraction.max()) <= r.allowed for r in reports)
    fast = sc.replace(**{"reference.x": "4*t"})
    assert max(float(r.fraction.max()) for r in al.check_reference(fast)) > 1.0
    params = sc.vehicle_params
    allocator = al.ThrustAllocator(params.B)
    lo, hi = -np.full(4, 500.0), np.full(4, 500.0)
    tau = np.array([100.0, -50.0, 20.0])
    best = allocator.allocate(tau, lo, hi)
    assert best.attained
    np.testing.assert_allclose(best.thrust, np.linalg.pinv(params.B) @ tau, atol=1e-9)
    far = allocator.allocate(np.array([1e5, 0.0, 0.0]), lo, hi)
    assert not far.attained and np.all(np.abs(far.thrust) <= 500.0 + 1e-9)
