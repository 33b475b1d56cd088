"""Shared fixtures: short variants of the built-in scenarios."""

from __future__ import annotations

from typing import Any

import pytest

from auv_lmpc.scenario import Scenario, load_scenario


def variant(name: str, **updates: Any) -> Scenario:
    """A built-in scenario with top-level keys replaced (validated)."""
    data = load_scenario(name).model_dump(mode="json", exclude_none=True)
    data.update(updates)
    return Scenario.model_validate(data)


@pytest.fixture(scope="session")
def case1() -> Scenario:
    return load_scenario("case1")
