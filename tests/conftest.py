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
def case_runs() -> dict[str, RunOutput]:
    """The dynamic LMPC on the seed's Case 1 and Case 2 (40 s each), run once."""
    return {name: run_scenario(load_scenario(name)) for name in ("case1", "case2")}
