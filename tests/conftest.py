"""Shared fixtures: the nominal Falcon, closed-loop runs of the paper's two cases, and
short variants of the built-in scenarios."""

from __future__ import annotations

import os
from typing import Any

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from auv_lmpc.runner import RunOutput, run_scenario  # noqa: E402
from auv_lmpc.scenario import Scenario, load_scenario  # noqa: E402
from auv_lmpc.vehicle import VehicleParams, load_vehicle  # noqa: E402


def variant(name: str, **updates: Any) -> Scenario:
    """A built-in scenario with top-level keys replaced (validated)."""
    data = load_scenario(name).model_dump(mode="json", exclude_none=True)
    data.update(updates)
    return Scenario.model_validate(data)


@pytest.fixture(scope="session")
def falcon() -> VehicleParams:
    return load_vehicle("falcon")


@pytest.fixture(scope="session")
def case1() -> Scenario:
    return load_scenario("case1")


@pytest.fixture(scope="session")
def coupled_bluerov2(tmp_path_factory: pytest.TempPathFactory) -> Scenario:
    """``bluerov2-case1`` on a BlueROV2 with its centre of gravity 3 cm forward: a fully
    actuated vehicle with a coupled inertia (``M_{v r} = m x_g``)."""
    import tomli_w

    vehicle = load_vehicle("bluerov2").model_dump(mode="json", exclude_none=True)
    vehicle["rigid_body"]["x_g"] = 0.03
    path = tmp_path_factory.mktemp("coupled") / "coupled.toml"
    path.write_text(tomli_w.dumps(vehicle))
    data = load_scenario("bluerov2-case1").model_dump(mode="json", exclude_none=True)
    data["vehicle"] = {"model": str(path)}
    return Scenario.model_validate(data)


@pytest.fixture(scope="session")
def case_runs() -> dict[str, RunOutput]:
    """The dynamic LMPC on the seed's Case 1 and Case 2 (40 s each), run once."""
    return {name: run_scenario(load_scenario(name)) for name in ("case1", "case2")}


def run_scenario_text(tmp_path: Any, text: str | bytes, *extra: str) -> tuple[int, str]:
    """``auv-lmpc run`` on a scenario file holding ``text`` (in-process), output folder
    ``tmp_path / "out"``: the exit code and the console output."""
    from typer.testing import CliRunner

    from auv_lmpc.cli import app

    path = tmp_path / "sc.toml"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    result = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "out"), *extra])
    return result.exit_code, result.output


def assert_clean_error(code: int, output: str, *needles: str) -> None:
    """Exit code 2, no traceback, and every needle in the (unwrapped) output."""
    assert code == 2, output
    assert "Traceback" not in output, output
    flat = " ".join(output.split())  # the console wraps long messages
    for needle in needles:
        assert needle in flat, output


def small_t5s_bound(
    scenario: Scenario,
    rho: float,
    *,
    n_times: int,
    n_points: int,
    n_predictor: int,
    n_sphere_times: int,
) -> Any:
    """The [T5s] bound (``guarantees.one_step_bound``) of ``scenario``'s dynamic LMPC at
    its 0.2 s and 500 N, at a small effort (six level radii)."""
    from auv_lmpc.guarantees import one_step_bound

    ctrl: Any = scenario.build_controller()
    return one_step_bound(
        ctrl.params,
        ctrl.law,
        scenario.build_reference(),
        ctrl.next_lyapunov,
        rho=rho,
        delta=0.2,
        thrust_max=500.0,
        t_end=scenario.duration,
        n_times=n_times,
        n_points=n_points,
        n_predictor=n_predictor,
        n_sphere_times=n_sphere_times,
        n_radii=6,
    )
