"""User mistakes found by trying the command line as a new user: each ends with exit
code 2 and a message naming the field (or option) and the fix, never a traceback."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import assert_clean_error, run_scenario_text
from typer.testing import CliRunner

from auv_lmpc.cli import app
from auv_lmpc.compare import controller_variant, default_controllers
from auv_lmpc.plant import Disturbances, DynamicPlant, PlantIntegrationError, integrate_hold
from auv_lmpc.scenario import load_scenario
from auv_lmpc.vehicle import load_vehicle

runner = CliRunner()
DATA = Path(__file__).parents[1] / "src/auv_lmpc/data"
CASE1 = (DATA / "scenarios/case1.toml").read_text().replace("duration = 40.0", "duration = 1.0")
FALCON = (DATA / "vehicles/falcon.toml").read_text()


_run = run_scenario_text
_clean_error = assert_clean_error


@pytest.mark.parametrize(
    ("old", "new", "needles"),
    [
        # TOML booleans and quoted numbers are not silently taken for numbers
        ("duration = 1.0", "duration = true", ("duration", "valid number")),
        ("duration = 1.0", 'duration = "1"', ("duration", "valid number")),
        ("horizon = 7 ", "horizon = true ", ("controller.horizon", "valid integer")),
        # the name becomes the default output folder
        ('name = "case1"', 'name = "../elsewhere/x"', ("name", "folder name")),
        ('kind = "lmpc"', "", ("controller.kind", "required key is missing", "lmpc-kinematic")),
    ],
)
def test_scenario_type_mistakes(tmp_path, old, new, needles):
    assert old in CASE1
    _clean_error(*_run(tmp_path, CASE1.replace(old, new, 1)), *needles)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("plant", "needles"),
    [
        ('current = ["exp(100*t)", 0.0]', ("plant.current", "10 m/s")),
        ('current = [0.1, "1/(t - 0.5678)"]', ("plant.current",)),
        ('tau_ext = ["exp(30*t)", 0.0, 0.0]', ("plant.tau_ext",)),
    ],
)
def test_diverging_plant_signals_are_rejected(tmp_path, plant, needles):
    _clean_error(*_run(tmp_path, CASE1 + f"\n[plant]\n{plant}\n"), *needles)


def test_plant_integration_failure_is_a_plant_error():
    params = load_vehicle("falcon")
    plant = DynamicPlant(params, Disturbances(tau_ext=lambda t: np.array([np.nan, 0.0, 0.0])))
    with pytest.raises(PlantIntegrationError, match="plant"):
        integrate_hold(plant, 0.0, np.zeros(6), np.zeros(4), 0.2)


@pytest.mark.parametrize(
    ("vehicle", "needles"),
    [
        ("not toml = = ", ("vehicle file", "not valid TOML")),
        (FALCON.replace("mass = 116.0", "mass = -1.0"), ("vehicle file", "rigid_body.mass")),
        (
            FALCON.replace("[0.7974, 0.8643, 0.8127, 0.8270]", "[0.7974, 0.8643, 0.8127]"),
            ("vehicle file", "thrusters.B", "equal length"),
        ),
        # a boolean or a quoted number was taken for one (mass = true: 1 kg)
        (FALCON.replace("mass = 116.0", "mass = true"), ("rigid_body.mass", "valid number")),
        (FALCON.replace("mass = 116.0", 'mass = "116"'), ("rigid_body.mass", "valid number")),
        # 1e300 overflowed in the automatic RK4 step count (a traceback)
        (FALCON.replace("Y_v = 35.8", "Y_v = 1e300"), ("linear_damping.Y_v", "plausible")),
        # a damping that needs 10^5 RK4 substeps per sample
        (
            FALCON.replace("Y_v = 35.8", "Y_v = 1e9"),
            ("controller.rk4_substeps", "more than 50", "sampling period"),
        ),
    ],
)
def test_bad_vehicle_file(tmp_path, vehicle, needles):
    (tmp_path / "veh.toml").write_text(vehicle)
    text = CASE1.replace('model = "falcon"', 'model = "veh.toml"')
    _clean_error(*_run(tmp_path, text), *needles)


def test_out_pointing_at_a_file_fails_before_running(tmp_path):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    for args in (
        ["run", "case1", "--out", str(blocker)],
        ["run", "case1", "--out", str(blocker / "sub")],
        ["compare", "case1", "--controllers", "pid", "--out", str(blocker)],
        ["roa", "case1", "--samples", "0", "--out", str(blocker)],
        ["reproduce", "--out", str(blocker)],
        ["bench", "--smoke", "--mode", "ipopt", "--json", str(tmp_path)],
    ):
        result = runner.invoke(app, args)
        _clean_error(result.exit_code, result.output, "error")
        assert "--out" in result.output or "--json" in result.output, result.output
        assert "steps" not in result.output, "the run should not start"


def test_compare_on_the_kinematic_vehicle(tmp_path):
    sc = load_scenario("case1-kinematic")
    assert default_controllers(sc) == ("lmpc-kinematic", "los-pid")
    text = (DATA / "scenarios/case1-kinematic.toml").read_text()
    path = tmp_path / "k.toml"
    path.write_text(text.replace("duration = 40.0", "duration = 1.0"))
    result = runner.invoke(
        app, ["compare", str(path), "--controllers", "lmpc", "--out", str(tmp_path / "o")]
    )
    _clean_error(result.exit_code, result.output, "--controllers", "'lmpc'", "kinematic")


def test_compare_keeps_the_scenarios_controller_and_its_limits():
    cascade = load_scenario("case1-cascade")
    assert default_controllers(cascade)[-1] == "lmpc-kinematic"
    lmpc = load_scenario("case1").model_copy()
    lmpc = lmpc.model_copy(
        update={"controller": lmpc.controller.model_copy(update={"thrust_rate_max": 400.0})}
    )
    variant = controller_variant(lmpc, "lmpc-kinematic")
    assert variant.controller.inner.thrust_rate_max == 400.0
    assert variant.controller.inner.thrust_max == 500.0
    back = controller_variant(variant, "pid")
    assert back.controller.thrust_rate_max == 400.0


def test_kinematic_summary_labels_its_inputs(tmp_path):
    text = (DATA / "scenarios/case1-kinematic.toml").read_text()
    code, output = _run(tmp_path, text.replace("duration = 40.0", "duration = 1.0"))
    assert code == 0, output
    assert "peak |input|" in output and "m/s" in output and "rad/s" in output
    assert "peak |thrust|" not in output


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        # a negative seed reached NumPy's SeedSequence: a traceback, exit 1
        (["fallbacks", "--scenarios", "1", "--seed", "-1"], ("--seed",)),
        (["roa", "case1", "--samples", "0", "--seed", "-1"], ("--seed",)),
        (["certify", "case1", "--seed", "-1"], ("--seed",)),
        (["consistency", "case1-current-ekf", "--first-seed", "-1"], ("--first-seed",)),
        # the message named an option that does not exist (--n-points)
        (["certify", "case1", "--points", "0"], ("--points",)),
        # a settling time that leaves no instant made every NEES figure NaN, exit 0
        (["consistency", "case1-current-ekf", "--settle", "nan"], ("--settle",)),
        (
            ["consistency", "case1-current-ekf", "--duration", "3", "--settle", "5"],
            ("--settle", "(3 s)"),
        ),
    ],
)
def test_analysis_options_out_of_range_are_exit_2(tmp_path, args, needles):
    out = [] if args[0] == "fallbacks" else ["--out", str(tmp_path / "o")]
    result = runner.invoke(app, [*args, *out])
    _clean_error(result.exit_code, result.output, *needles)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        # the filter squared 1e300 (OverflowError, a traceback)
        (
            ["case1-current-ekf", "--set", "estimator.current_rate_std=1e300"],
            ("estimator.current_rate_std", "less than or equal to"),
        ),
        # a command limit of 1e300 m/s ran (and overflowed in the law's products)
        (
            ["case1-kinematic", "--set", "controller.speed_max=1e300"],
            ("controller.speed_max", "less than or equal to 20"),
        ),
        (
            ["case1-kinematic", "--set", "controller.gains.xi1=1e300"],
            ("controller.gains.xi1", "less than or equal to"),
        ),
        # a fixed-length array one entry short: "controller.P.1: required key is missing"
        (
            ["case1-kinematic", "--set", "controller.P=[1]"],
            ("controller.P: needs 3 entries, 1 given",),
        ),
        # switching the kind by --set: every other key was "unknown", with no way out named
        (
            ["case1", "--set", "controller.kind=pid"],
            (
                "controller.horizon: not a setting of controller.kind = 'pid'",
                "auv-lmpc compare case1 --controllers pid",
            ),
        ),
    ],
)
def test_implausible_settings_name_the_field(tmp_path, args, needles):
    result = runner.invoke(app, ["run", *args, "--out", str(tmp_path / "o")])
    _clean_error(result.exit_code, result.output, *needles)
    assert not (tmp_path / "o").exists(), "the run should not start"


def test_commands_without_overwrite_do_not_suggest_it(tmp_path):
    used = tmp_path / "used"
    used.mkdir()
    (used / "notes.txt").write_text("mine")
    campaign = tmp_path / "c.toml"
    campaign.write_text(
        'name = "c"\nbase = "case1"\nsamples = 2\ncontrollers = ["pid"]\nduration = 1.0\n'
        '[vary]\n"plant.hydrodynamic_factor" = { uniform = [0.9, 1.1] }\n'
    )
    for args in (["campaign", str(campaign)], ["codegen", "case1", "--no-build"]):
        result = runner.invoke(app, [*args, "--out", str(used)])
        _clean_error(result.exit_code, result.output, "exists and is not empty")
        if args[0] == "campaign":
            assert "--overwrite" not in result.output, result.output
    assert [p.name for p in used.iterdir()] == ["notes.txt"]
    (used / "campaign.toml").write_text("")  # an interrupted campaign: resume it
    result = runner.invoke(app, ["campaign", str(campaign), "--out", str(used)])
    _clean_error(result.exit_code, result.output, "holds a campaign", f"--resume {used}")


def test_a_failed_codegen_leaves_no_package_folder(tmp_path, monkeypatch):
    from auv_lmpc.codegen import generate

    def half_written(problem, out_dir, **_):
        (Path(out_dir) / "lmpc.c").write_text("/* half */")
        raise generate.CodegenError("the C compiler failed")

    monkeypatch.setattr(generate, "write_package", half_written)
    out = tmp_path / "pkg"
    result = runner.invoke(app, ["codegen", "case1", "--no-build", "--out", str(out)])
    _clean_error(result.exit_code, result.output, "the C compiler failed")
    assert list(tmp_path.iterdir()) == [], "neither the package nor its staging folder is left"


def test_quiet_prints_only_where_the_outputs_went(tmp_path):
    out = tmp_path / "o"
    args = ["compare", "case1", "--controllers", "pid", "--set", "duration=0.4", "--out", str(out)]
    result = runner.invoke(app, ["--quiet", *args])
    assert result.exit_code == 0, result.output
    assert result.output.split() == [
        "report",
        "written",
        "to",
        f"{out}/report.md",
        "(and",
        "report.html)",
    ]


def test_check_takes_set_like_run(tmp_path):
    result = runner.invoke(app, ["check", "case1", "--set", "controller.thrust_max=60"])
    _clean_error(result.exit_code, result.output, "not feasible", "allow-infeasible-reference")


def test_summary_says_why_steps_fell_back(tmp_path):
    # a deadline no solve meets: every step falls back, and the summary says it was that
    args = ["run", "case1", "--set", "duration=0.4", "--set", "controller.deadline=1e-9"]
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    assert "2 (deadline 2)" in result.output, result.output
