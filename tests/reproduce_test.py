"""``auv-lmpc reproduce``: the seed's figures and the independent reference numbers."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from auv_lmpc.reproduce import REFERENCE_NUMBERS, reproduce


@pytest.mark.slow
def test_reproduce_case1_matches_independent_reference(tmp_path: Path) -> None:
    reproduce(tmp_path, cases=("case1",))
    for fig in (
        "fig2_case1_trajectory.png",
        "fig3_case1_tracking_error.png",
        "fig4_case1_control_input.png",
        "case1_vs_backstepping_trajectory.png",
    ):
        assert (tmp_path / fig).stat().st_size > 10_000
    rows = {r["controller"]: r for r in csv.DictReader((tmp_path / "reproduction.csv").open())}
    ref = REFERENCE_NUMBERS["case1"]
    # An independent implementation (README): LMPC IAE 0.50 m s, 5 cm at 1.2 s;
    # backstepping h alone 28.7 m s. Tolerances: 20 % on IAE, one sample on convergence.
    assert float(rows["lmpc"]["iae_position"]) == pytest.approx(ref["lmpc_iae"], rel=0.2)
    assert float(rows["lmpc"]["convergence_time_s"]) == pytest.approx(ref["lmpc_conv"], abs=0.21)
    assert float(rows["backstepping-h"]["iae_position"]) == pytest.approx(ref["bs_iae"], rel=0.1)
    md = (tmp_path / "report.md").read_text()
    assert "Fig. 2" in md and "Fig. 4" in md and "](fig2_case1_trajectory.png)" in md
