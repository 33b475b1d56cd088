"""Shared fixtures: the nominal Falcon and closed-loop runs of the paper's two cases."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from auv_lmpc.runner import RunOutput, run_scenario  # noqa: E402
from auv_lmpc.scenario import load_scenario  # noqa: E402
from auv_lmpc.vehicle import VehicleParams, load_vehicle  # noqa: E402


@pytest.fixture(scope="session")
def falcon() -> VehicleParams:
    return load_vehicle("falcon")


@pytest.fixture(scope="session")
def case_runs() -> dict[str, RunOutput]:
    """The dynamic LMPC on the seed's Case 1 and Case 2 (40 s each), run once."""
    return {name: run_scenario(load_scenario(name)) for name in ("case1", "case2")}
