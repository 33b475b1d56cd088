"""``auv-lmpc certify SCENARIO``: the stability statements and their hypotheses
(:mod:`auv_lmpc.certify`), written to ``certify.json`` and summarised in a table.

Registered on :data:`auv_lmpc.cli.app` by :mod:`auv_lmpc.cli`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.markup import escape
from rich.table import Table

from auv_lmpc.certified_region import CERTIFICATE_CELL_SECONDS, CERTIFICATE_HEADING_CELLS
from auv_lmpc.certify import CertifySettings, certify_scenario
from auv_lmpc.cli_common import (
    QUIET,
    CertificateBoxesOption,
    CertificateCellSecondsOption,
    CertificateHeadingCellsOption,
    CertificateSecondsOption,
    LMPCScenarioArgument,
    OverwriteOption,
    SeedOption,
    _fmt,
    certificate_cell,
    console,
    load_or_exit,
    out_option,
    output_folder,
    staged_outputs,
    user_errors,
    written_to,
)


def certify(
    scenario: LMPCScenarioArgument,
    out: Annotated[Path | None, out_option("runs/NAME-certify-TIME")] = None,
    points: Annotated[
        int, typer.Option("--points", min=1, help="Sampled points per reference time (H2).")
    ] = 150,
    seed: SeedOption = 0,
    certificate_seconds: CertificateSecondsOption = 120.0,
    certificate_boxes: CertificateBoxesOption = 60_000,
    certificate_cell_seconds: CertificateCellSecondsOption = CERTIFICATE_CELL_SECONDS,
    certificate_heading_cells: CertificateHeadingCellsOption = CERTIFICATE_HEADING_CELLS,
    delta_search: Annotated[
        bool,
        typer.Option(
            "--delta-search",
            help="Also search sampling_period for the delta range on which [T5s] holds.",
        ),
    ] = False,
    tube: Annotated[
        float | None,
        typer.Option(
            "--tube",
            help="candidate_tube (N) of the closed loops run with the tube; default: the"
            " widest proven, else Delta T / 4 (then reported as not proven).",
        ),
    ] = None,
    tube_boxes: Annotated[
        int,
        typer.Option(
            "--tube-boxes", help="Box budget per bound of the candidate-tube theorem (0: skip)."
        ),
    ] = 20_000,
    overwrite: OverwriteOption = False,
) -> None:
    """Check the stability statements' hypotheses at the scenario's sampling period, on the
    certified level (what is estimated is labelled so); write certify.json (docs/theory.md
    §7 quotes it)."""
    sc = load_or_exit(scenario)
    out_dir = output_folder(out, f"{sc.name}-certify", overwrite=overwrite)
    with user_errors(scenario):
        settings = CertifySettings(
            n_points=points,
            seed=seed,
            certificate_seconds=certificate_seconds,
            certificate_boxes=certificate_boxes,
            certificate_cell_seconds=certificate_cell_seconds,
            certificate_heading_cells=certificate_heading_cells,
            tube=tube,
            tube_boxes=tube_boxes,
        )
        with console.status(f"{sc.name}: sampling the hypotheses, then two closed loops"):
            report = certify_scenario(sc, settings, delta_search=delta_search)
    with staged_outputs(out_dir, "certify", report, overwrite=overwrite):
        pass  # certify.json only
    lv, ct = report["level"], report["continuous_time"]
    t5, t5s = report["instantaneous_theorem_T5"], report["sampled_theorem_T5s"]
    table = Table(title=escape(f"{sc.name} — stability statements"), header_style="bold")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    cert = lv["certificate"]
    rate = report["rate_part_A3"]
    rows = [
        ("rho certified (tau_h attainable; proof)", _fmt(lv["rho_certified"])),
        (
            "certificate",
            certificate_cell(cert),
        ),
        ("rho (tau_h attainable; sampled estimate)", _fmt(lv["rho"])),
        (
            "level of the statements below",
            f"{_fmt(lv['rho_statements'])} ({lv['rho_statements_source']})",
        ),
        (
            "rate: candidate change per sample bound / rate limit",
            "—"
            if "candidate_change_per_sample_N" not in rate
            else f"{_fmt(max(rate['candidate_change_per_sample_N']), ' N')}"
            f" / {_fmt(max(rate['rate_limit_N']), ' N')}",
        ),
        *_tube_rows(rate),
        (
            "gamma, time constant",
            f"{_fmt(ct['gamma_per_s'], ' 1/s')}, {_fmt(ct['time_constant_s'], ' s')}",
        ),
        (
            "tolerated constant force (on that level)",
            _fmt(ct["tolerated_constant_force_N"], " N"),
        ),
        (
            "plant's force off the model: max on the run, inside rho",
            f"{_fmt(ct['disturbance_force_max_N'], ' N')},"
            f" {_fmt(ct['disturbance_force_max_inside_level_N'], ' N')}",
        ),
        ("§9 robustness remark applies", str(ct["robustness_remark_applies"])),
        ("[T5] largest delta (L sampled)", _fmt(t5["largest_delta_s"], " s")),
        (
            f"[T5] largest delta (L proven, on the {t5['level_source']} level)",
            _fmt(t5["largest_delta_proven_s"], " s"),
        ),
        ("[T5s] predictor error eps_F (W; estimate)", _fmt(t5s["eps_predictor"])),
        ("[T5s] {V <= rho} invariant ([H1], [H2] estimated)", str(t5s["invariant"])),
    ]
    if t5s["invariant"]:
        rows += [
            ("[T5s] no-rise level V", _fmt(t5s["V_no_rise"])),
            ("[T5s]   same, random points only", _fmt(t5s["V_no_rise_random"])),
            ("[T5s] ultimate bound V", _fmt(t5s["V_ultimate"])),
            ("[T5s] decay of W per sample", _fmt(t5s["decay_per_sample"])),
        ]
    else:
        rows.append(("[T5s] ultimate bound", "none: the level set is not invariant"))
    lb = report["linearised_bound_H2"]
    rows.append(
        (
            "[H2] expansion bound: curvature sampled / needed",
            f"{_fmt(lb['curvature'])} / {_fmt(lb['curvature_needed'])}",
        )
    )
    search = report.get("delta_search_T5s")
    if search is not None:
        for end in ("smallest", "largest"):
            held, failed = search[f"{end}_delta_holds_s"], search[f"{end}_delta_fails_s"]
            rows.append(
                (
                    f"[T5s] {end} delta: holds / fails at",
                    f"{_fmt(held, ' s')} / {_fmt(failed, ' s')}",
                )
            )
    for form, loop in report["closed_loop"].items():
        rises = loop["rises"]
        up = (rises["rises_above_bound_attained"], rises["rises_above_bound_not_attained"])
        iae, solve = loop["iae_position_m_s"], loop["mean_solve_time_ms"]
        rows.append((f"{form}: IAE, mean solve", f"{_fmt(iae, ' m s')}, {_fmt(solve, ' ms')}"))
        rows.append(
            (f"{form}: V rises above no-rise level", f"{up[0]} + {up[1]} (tau_h not attained)")
        )
        rows.append((f"{form}: realised predictor error (W)", _fmt(rises["max_predictor_error"])))
    exceeded = report["H1_estimate_exceeded_on"]
    rows.append(("[H1] estimate exceeded on the runs", ", ".join(exceeded) or "none"))
    for mode, ratio in report["solve_time_ratio_sampled_over_instantaneous"].items():
        rows.append((f"{mode}: solve time sampled / instantaneous", _fmt(ratio)))
    for name, value in rows:
        table.add_row(name, value)
    if not QUIET["on"]:
        console.print(table)
    written_to("outputs", out_dir)


def _tube_rows(rate: dict[str, Any]) -> list[tuple[str, str]]:
    """Table rows of the candidate-tube theorem and its closed loops."""
    rows: list[tuple[str, str]] = []
    theorem = rate.get("tube_theorem")
    if theorem is None:
        rows.append(("rate: tube theorem", "not computed (no certified level or --tube-boxes 0)"))
    else:
        widest = theorem["widest_proven_tube_at_scenario_delta_N"]
        rows.append(
            (
                "rate: tube theorem closes at delta (proof)",
                f"yes, c <= {_fmt(widest, ' N')}" if theorem["closes_at_scenario_delta"] else "no",
            )
        )
        rows.append(
            ("rate: largest delta it closes at", _fmt(theorem["largest_delta_that_closes_s"], " s"))
        )
    loops = rate.get("tube_closed_loop")
    if loops is not None:
        proven = "proven" if loops["tube_proven"] else "not proven"
        for name, pair in loops["runs"].items():
            on, off = pair["tube_on"], pair["tube_off"]
            rows.append(
                (
                    f"{name}: tau_h not attained after entry, tube"
                    f" {_fmt(loops['candidate_tube_N'], ' N')} ({proven}) / off",
                    f"{on.get('not_attained_after_entry', '—')} / "
                    f"{off.get('not_attained_after_entry', '—')}",
                )
            )
            rows.append(
                (
                    f"{name}: IAE tube on / off",
                    f"{_fmt(on['iae_position_m_s'], ' m s')} /"
                    f" {_fmt(off['iae_position_m_s'], ' m s')}",
                )
            )
    return rows
