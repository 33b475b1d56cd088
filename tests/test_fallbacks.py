"""The randomized fallback-rate driver (``auv-lmpc fallbacks``)."""

from __future__ import annotations

from typer.testing import CliRunner

from auv_lmpc.cli import app
from auv_lmpc.fallbacks import fallback_table, random_scenarios, summarise, with_solver


def test_random_scenarios_are_reproducible_and_varied() -> None:
    a = random_scenarios(4, seed=3, duration=1.0)
    b = random_scenarios(4, seed=3, duration=1.0)
    assert [s.model_dump() for s in a] == [s.model_dump() for s in b]
    assert len({s.initial_state.eta for s in a}) == 4
    assert {s.controller.horizon for s in random_scenarios(12, seed=0, duration=1.0)} == {5, 7, 10}


def test_table_counts_every_fallback_by_status() -> None:
    scenarios = random_scenarios(1, seed=0, duration=1.0)
    rows = fallback_table(scenarios, ["sqp"], line_search=False, max_sqp_iterations=3)
    (row,) = rows
    assert row.steps == 5
    assert set(row.fallbacks) == {"fallback-solver", "fallback-infeasible", "fallback-deadline"}
    assert 0 < row.fallback_count <= row.steps  # 3 full Gauss-Newton steps do not converge
    summary = summarise(rows)["sqp"]
    assert summary["fallbacks"] == row.fallback_count and summary["rate"] == row.rate
    cfg = with_solver(scenarios[0], "sqp", line_search=False).controller
    assert cfg.solver == "sqp" and cfg.qp.line_search is False  # type: ignore[union-attr]


def test_cli_prints_the_table_and_rejects_unknown_modes() -> None:
    runner = CliRunner()
    ok = runner.invoke(
        app, ["fallbacks", "--scenarios", "1", "--duration", "0.4", "--solver", "rti"]
    )
    assert ok.exit_code == 0, ok.output
    assert "rti" in ok.output and "randomized scenarios" in ok.output
    bad = runner.invoke(app, ["fallbacks", "--solver", "warp"])
    assert bad.exit_code == 2 and "--solver" in bad.output
    bad = runner.invoke(app, ["fallbacks", "--contraction", "exact"])
    assert bad.exit_code == 2 and "--contraction" in bad.output


def test_contraction_form_is_set_and_leaves_the_draws_alone() -> None:
    inst = random_scenarios(3, seed=1, duration=1.0)
    samp = random_scenarios(3, seed=1, duration=1.0, contraction="sampled")
    assert [s.initial_state for s in inst] == [s.initial_state for s in samp]
    assert {s.controller.contraction for s in samp} == {"sampled"}  # type: ignore[union-attr]
