# ruff: noqa: E501  (Markdown table rows)
"""The evidence of issue #10 per case, and the tables of docs/theory.md §7.3/§7.5/§7.6 on
the certified levels, from one command.

Every number comes from a command run on the scenario's certified level ``rho_cert``, which
is read from ``roa.json``, never typed in. The steps, per case (``DIR`` default
``runs/evidence``; with a load average of 10-20 on 2 cores each step took: the certificate
1.5-5 min, the [T5]/[T5s] checks 2-4 min, the tube report 4-13 min, each pair of loops
0.4-1.7 min, the proof 6-20 min; on an idle machine a fraction of that):

1. ``auv-lmpc roa CASE --samples 0 --certificate-boxes 12000 --certificate-seconds 3600
   --out DIR/roa-CASE``: ``rho_cert`` (a proof) and the sampled estimate;
2. ``python scripts/t5s_certified_levels.py CASE --roa DIR/roa-CASE/roa.json --delta-search
   --json DIR/t5s-CASE.json``: [T5] (``L`` proven and sampled), [T5s] at the scenario's
   period, its period range, [H2]'s second-order attempt, the tolerated force, the bound on
   ``|d tau_h/dt|``;
3. ``python scripts/rate_tube_report.py CASE --roa DIR/roa-CASE/roa.json --json
   DIR/tube-CASE.json``: [T9] (the candidate tube) and the closed loops with the tube on/off;
4. ``python scripts/guarantees_evidence.py loops CASE --mode MODE --dir DIR`` for MODE in
   ipopt, sqp, rti, rti-c: both contraction forms in that solver mode (IAE, convergence,
   fallbacks, mean solve time, rises of ``V`` classified against the [T5s] no-rise level of
   step 2) -> ``DIR/loops-CASE-MODE.json``;
5. for ``case1-sampled`` and ``case2-sampled``: ``python scripts/sampled_proof_report.py CASE
   --roa DIR/roa-{name}/roa.json --json DIR/proof-CASE.json``: [T5s] with [H1] and [H2] proven
   by interval bounds, per sampling period (10-20 min each under load);
6. ``python scripts/guarantees_evidence.py forces --dir DIR``: the plant's force off the
   model along ``case1-current`` and ``case2-mismatch`` (on and inside the certified levels
   of ``case1``, ``case2``) against the tolerated force of §9 -> ``DIR/forces.json``;
7. ``python scripts/guarantees_evidence.py table --dir DIR``: prints the per-case evidence
   table and the detailed tables (Markdown).

``python scripts/guarantees_evidence.py all --dir DIR`` runs every step whose output is
missing, in that order, then prints the tables. The solve-time cost is the ratio of the mean
CPU time per solve (the controller's thread) of the two forms of one mode, run back to back;
the wall times are in the JSON, but on a loaded machine they measure the waiting for a core.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from auv_lmpc.certify import closed_loop
from auv_lmpc.scenario import load_scenario

CASES = ("case1", "case2", "case1-sampled", "case2-sampled")
MODES = ("ipopt", "sqp", "rti", "rti-c")
FORMS = ("instantaneous", "sampled")
PROVEN_CASES = ("case1-sampled", "case2-sampled")
"""The cases ``scripts/sampled_proof_report.py`` proves [T5s] for (the certificate gains)."""
HERE = Path(__file__).resolve().parent


def _read(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


def _t5s(dir_: Path, case: str) -> dict[str, Any]:
    rows = _read(dir_ / f"t5s-{case}.json")
    return rows[0] if isinstance(rows, list) else rows


def loops(case: str, mode: str, dir_: Path) -> dict[str, Any]:
    """Both contraction forms of ``case`` in solver ``mode`` on its certified level, the
    rises classified against the [T5s] no-rise level of ``DIR/t5s-CASE.json``."""
    stat = _t5s(dir_, case)
    rho, bound = float(stat["rho_certified"]), stat["T5s"]
    V_no_rise = float(bound["V_no_rise"]) if bound["invariant"] else 0.0
    sc = load_scenario(case)
    out: dict[str, Any] = {
        "scenario": case,
        "mode": mode,
        "rho_certified": rho,
        "T5s_invariant": bool(bound["invariant"]),
        "V_no_rise": V_no_rise,
        "eps_predictor": bound["eps_predictor"],
        "forms": {},
    }
    for form in FORMS:
        update = {"contraction": form, "solver": mode}
        run_sc = sc.model_copy(update={"controller": sc.controller.model_copy(update=update)})
        _, row = closed_loop(run_sc, rho, V_no_rise)
        out["forms"][form] = row
        print(f"{case} {mode}/{form}: {json.dumps(row, default=float)}", flush=True)
    return out


FORCE_CASES = (*((c, c) for c in CASES), ("case1-current", "case1"), ("case2-mismatch", "case2"))
"""§9's scenarios, each with the case whose certified level is its level (the disturbed
plants share that case's vehicle model, reference and gains)."""


def forces(dir_: Path) -> list[dict[str, Any]]:
    """§9: the largest force by which each plant departs from the model along its
    run, over the run and over the samples inside the certified level of its nominal case
    (:func:`auv_lmpc.guarantees.disturbance_force`), against the tolerated force there."""
    from auv_lmpc.guarantees import disturbance_force
    from auv_lmpc.runner import run_scenario

    rows = []
    for name, base in FORCE_CASES:
        stat = _t5s(dir_, base)
        rho = float(stat["rho_certified"])
        sc = load_scenario(name)
        result = run_scenario(sc).result
        rows.append(
            {
                "scenario": name,
                "level_of": base,
                "rho_certified": rho,
                "tolerated_constant_force_N": stat["tolerated_constant_force_N"],
                "disturbance_force_max_N": disturbance_force(sc, result),
                "disturbance_force_max_inside_level_N": disturbance_force(sc, result, rho),
            }
        )
        print(json.dumps(rows[-1], default=float), flush=True)
    return rows


def _g(x: Any, digits: int = 3) -> str:
    """A number in ``digits`` significant figures (``—`` for none)."""
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    return f"{float(x):.{digits}g}"


def _periods_T9(tube: dict[str, Any]) -> tuple[list[float], list[float]]:
    """Sampling periods at which [T9] closes (some row proven) and those tried."""
    rows = tube["theorem"]["rows"]
    tried = sorted({float(r["delta_s"]) for r in rows})
    proven = sorted({float(r["delta_s"]) for r in rows if r["proven"]})
    return proven, tried


def _loop(dir_: Path, case: str, mode: str) -> dict[str, Any] | None:
    path = dir_ / f"loops-{case}-{mode}.json"
    return _read(path) if path.exists() else None


def _gains(case: str) -> str:
    """The scenario's auxiliary gains preset, as the tables name it."""
    name = load_scenario(case).controller.auxiliary_gains_name
    return {"mpc4amvs": "MPC4AMVs", "certificate": "certificate"}.get(name, name)


def _section(title: str, header: str) -> list[str]:
    """A blank line, ``title``, a blank line, the table's ``header`` row and its rule."""
    return ["", title, "", header, "|---" * (header.count("|") - 1) + "|"]


def _cost(lp: dict[str, Any]) -> str:
    """Mean solve time of the sampled form over the instantaneous one: CPU time of the
    controller's thread (the wall times are in the JSON; on a loaded machine they measure
    the waiting for a core more than the solve)."""
    a, b = (lp["forms"][f] for f in FORMS)
    if a.get("mean_compute_time_ms") and b.get("mean_compute_time_ms"):
        return f"{b['mean_compute_time_ms'] / a['mean_compute_time_ms']:.2g}×"
    return "—"


def _t5s_proven(dir_: Path, case: str) -> str:
    """The periods at which [T5s] is proven with [H1] and [H2] bounded by interval arithmetic
    (``DIR/proof-CASE.json``, written by ``scripts/sampled_proof_report.py CASE --json``), or
    that none is where that proof was not run."""
    path = dir_ / f"proof-{case}.json"
    if not path.exists():
        if _t5s(dir_, case)["T5s"]["level_largest_invariant"] == 0.0:
            return (
                "none at 0.2 s (even the estimate finds no invariant level), other periods not run"
            )
        return "not run here (`scripts/sampled_proof_report.py`)"
    data = _read(path)
    proof = data[0] if isinstance(data, list) else data
    closes = sorted(
        ((float(r["delta"]), float(r["V_invariant"])) for r in proof["rows"] if r["closes"]),
        key=lambda dv: (-dv[1], dv[0]),
    )
    if not closes:
        return f"none of {', '.join(_g(float(r['delta'])) for r in proof['rows'])} s"
    # the periods grouped by the largest level proven invariant at each (a sub-level at the
    # longer ones), then the bisected largest period and its level
    groups: dict[float, list[float]] = {}
    for d, v in closes:
        groups.setdefault(v, []).append(d)
    parts = [
        ", ".join(_g(d) for d in sorted(ds)) + f" s on $V \\le$ {_g(v)}"
        if k == 0
        else ", ".join(_g(d) for d in sorted(ds)) + f" s on {_g(v)}"
        for k, (v, ds) in enumerate(groups.items())
    ]
    best = proof.get("largest_delta_that_closes_s")
    st = proof.get("largest_delta_statement") or {}
    tail = f", up to {_g(best)} s on {_g(st['V_invariant'])}" if best and st else ""
    return "$\\delta$ = " + ", ".join(parts) + tail + " ([H1], [H2] by interval bounds, §7.3)"


def _every_rise(dir_: Path, case: str) -> str:
    """Every rise of ``V`` inside the level in the sampled-form IPOPT run, ``attained + not``."""
    lp = _loop(dir_, case, "ipopt")
    if lp is None:
        return "—"
    r = lp["forms"]["sampled"]["rises_inside_level"]
    return f"{r['attained']} + {r['not_attained']}"


def evidence_table(dir_: Path, cases: list[str], modes: list[str]) -> str:
    """The per-case evidence table (rows: quantities, columns: cases)."""
    stats = {c: _t5s(dir_, c) for c in cases}
    roas = {c: _read(dir_ / f"roa-{c}" / "roa.json") for c in cases}
    tubes = {
        c: _read(dir_ / f"tube-{c}.json")[c] for c in cases if (dir_ / f"tube-{c}.json").exists()
    }
    lines = ["| | " + " | ".join(f"`{c}`" for c in cases) + " |", "|---" * (len(cases) + 1) + "|"]

    def row(label: str, cells: list[str]) -> None:
        lines.append(f"| {label} | " + " | ".join(cells) + " |")

    row(
        "$\\rho_{\\mathrm{cert}}$ (proof) / sampled estimate",
        [f"{_g(roas[c]['rho_certified'])} / {_g(roas[c]['rho'])}" for c in cases],
    )
    row(
        "smallest verified unattainable $V$",
        [_g(roas[c]["certificate"].get("rho_upper_counterexample")) for c in cases],
    )
    row(
        "magnitude part of [A3]",
        ["proven on $\\Omega_{\\rho_{\\mathrm{cert}}}$ (any $\\delta$)" for _ in cases],
    )
    row(
        "[T4] (contraction at every instant)",
        [
            "proven for $\\delta \\to 0$ only, decay rate"
            f" $\\gamma$ = {_g(stats[c]['T5']['gamma_per_s'], 2)} 1/s (with the rate part of [A3])"
            for c in cases
        ],
    )
    cells = []
    for c in cases:
        t5 = stats[c]["T5"]
        cells.append(
            f"proven: $\\delta \\le$ {t5['largest_delta_proven_s']:.1e} s; estimated:"
            f" $\\le$ {t5['largest_delta_sampled_L_s']:.1e} s; not established above"
        )
    row("[T5] (seed's row (9f))", cells)
    cells = []
    for c in cases:
        s = stats[c]
        search = s.get("delta_search_T5s")
        at = "estimated to hold" if s["T5s"]["invariant"] else "fails"
        if search is None:
            window = "range not searched"
        elif search["smallest_delta_holds_s"] is None:
            window = "estimated: no $\\delta$ of the grid (1 ms–0.5 s)"
        else:
            lo = search["smallest_delta_holds_s"]
            lo_s = f"≤ {_g(lo)}" if search["smallest_delta_fails_s"] is None else _g(lo)
            window = f"estimated: $\\delta \\in$ [{lo_s}, {_g(search['largest_delta_holds_s'])}] s"
        cells.append(f"proven: {_t5s_proven(dir_, c)}; {window}; at 0.2 s: {at}")
    row("[T5s] (sampled row (9f$_s$))", cells)
    cells = []
    for c in cases:
        if c not in tubes:
            cells.append("—")
            continue
        proven, tried = _periods_T9(tubes[c])
        if proven:
            text = "proven: $\\delta$ = " + ", ".join(_g(d) for d in proven) + " s (small levels)"
        else:
            text = "proven: no period tried"
        rest = [d for d in tried if d not in proven]
        cells.append(f"{text}; not established: " + ", ".join(_g(d) for d in rest) + " s")
    row("rate part of [A3] ([T9], candidate tube)", cells)

    def per_mode(fmt: Callable[[dict[str, Any]], str]) -> list[str]:
        """Per case: ``MODE fmt(loops)`` for each mode run, comma-separated."""
        cells = []
        for c in cases:
            parts = [f"{m} {fmt(lp)}" for m in modes if (lp := _loop(dir_, c, m)) is not None]
            cells.append(", ".join(parts) or "—")
        return cells

    def rises(lp: dict[str, Any], form: str) -> str:
        if lp["T5s_invariant"]:
            r = lp["forms"][form]["rises"]
            return f"{r['rises_above_bound_attained']} / {r['rises_above_bound_not_attained']}"
        r = lp["forms"][form]["rises_inside_level"]
        return f"({r['attained']} / {r['not_attained']})"

    for form in FORMS:
        row(
            f"rises of $V$ above the no-rise level, unclipped / clipped, {form} form",
            per_mode(lambda lp, form=form: rises(lp, form)),
        )
    for key, label, digits in (
        ("iae_position_m_s", "position IAE (m·s), instantaneous / sampled", 4),
        ("convergence_time_s", "convergence (5 cm, s), instantaneous / sampled", 3),
    ):
        row(
            label,
            per_mode(
                lambda lp, key=key, digits=digits: " / ".join(
                    _g(lp["forms"][f][key], digits) for f in FORMS
                )
            ),
        )
    row("solve-time cost, sampled / instantaneous (mean CPU time per solve)", per_mode(_cost))
    return "\n".join(lines)


def detail_tables(dir_: Path, cases: list[str], modes: list[str]) -> str:
    """The tables of docs/theory.md §7.3, §7.5 and §7.6 on the certified levels."""
    stats = {c: _t5s(dir_, c) for c in cases}
    out = _section(
        "[T5] (§7.3):",
        "| scenario | $\\rho_{\\mathrm{cert}}$ | $\\gamma$ (1/s) | $L$ proven (W/s) | largest $\\delta$,"
        " proven | $L$ sampled (W/s) | largest $\\delta$ from the sampled $L$ |",
    )[1:]  # no blank line before the first table
    for c in cases:
        s, t5 = stats[c], stats[c]["T5"]
        out.append(
            f"| `{c}` | {_g(s['rho_certified'])} | {_g(t5['gamma_per_s'], 2)} |"
            f" {t5['L_proven_W_per_s']:.3g} | {t5['largest_delta_proven_s']:.1e} s |"
            f" {t5['L_sampled_W_per_s']:.3g} | {t5['largest_delta_sampled_L_s']:.1e} s |"
        )
    out += _section(
        "[H2] second-order attempt (§7.3):",
        "| scenario | $\\rho_{\\mathrm{cert}}$ | $\\max_t\\Vert A_t\\Vert$ | $\\max_t\\vert c_t\\vert$ |"
        " curvature $H$ (sampled) | $H$ needed for any invariant level |",
    )
    for c in cases:
        s, h = stats[c], stats[c]["linearised_bound_H2"]
        need = h["curvature_needed"]
        need_s = "none (≤ 0)" if need is None or need <= 0 else _g(need, 2)
        out.append(
            f"| `{c}` | {_g(s['rho_certified'])} | {_g(h['A_norm_max'])} | {_g(h['floor_max'])} |"
            f" {_g(h['curvature_sampled'], 2)} | {need_s} |"
        )
    out += _section(
        "[T5s] (§7.3; closed loop: sampled form, IPOPT):",
        "| scenario | $\\rho_{\\mathrm{cert}}$ | $\\varepsilon_F$ (sampled; realised on the run) |"
        " ZOH floor $g(0)^2$ | $\\Omega_{\\rho_{\\mathrm{cert}}}$ invariant | no-rise level $W^{\\ast 2}$"
        " (random points only) | ultimate bound $W_u^2$ | decay $\\lambda$ / sample | rises above"
        " the no-rise level, attained + not | rises below it | steps with $\\tau_h$ not attained |"
        " largest $V$ after entering |",
    )
    for c in cases:
        s, b, lp = stats[c], stats[c]["T5s"], stats[c]["closed_loop_sampled_ipopt"]
        raised = s["eps_predictor_raised_to_closed_loop"]
        eps = (
            f"**{_g(b['eps_predictor'], 2)}** ({_g(s['eps_predictor_sampled'], 2)}; {_g(lp['max_predictor_error'], 2)})"
            if raised
            else f"{_g(b['eps_predictor'], 2)} ({_g(lp['max_predictor_error'], 2)})"
        )
        inv = b["invariant"]
        out.append(
            f"| `{c}` | {_g(s['rho_certified'])} | {eps} | {_g(b['zoh_floor'] ** 2, 2)} |"
            f" {'yes' if inv else 'no'} |"
            + (
                f" {_g(b['V_no_rise'])} ({_g(b['V_no_rise_random'])}) | {_g(b['V_ultimate'])} |"
                f" {_g(b['decay_per_sample'])} |"
                if inv
                else " — | — | — |"
            )
            + (
                f" {lp['rises_above_bound_attained']} + {lp['rises_above_bound_not_attained']} |"
                f" {lp['rises_below_bound']} |"
                if inv
                else f" no bound: {_every_rise(dir_, c)} rises inside the level | — |"
            )
            + f" {s['steps_tau_h_not_attained']} |"
            f" {_g(lp['max_level_after_entering'], 4)} |"
        )
    out += _section(
        "[T5s] period range (§7.3, `certify.delta_window`):",
        "| scenario | gains | [T5] largest $\\delta$, proven (sampled $L$) | [T5s] holds for $\\delta$"
        " in (s) | fails at (s) |",
    )
    for c in cases:
        s, t5, w = stats[c], stats[c]["T5"], stats[c].get("delta_search_T5s")
        if w is None:
            continue
        if w["smallest_delta_holds_s"] is None:
            holds, fails = "none on the grid", "every period of the grid"
        else:
            lo = w["smallest_delta_holds_s"]
            lo_s = f"≤ {_g(lo)}" if w["smallest_delta_fails_s"] is None else _g(lo)
            holds = f"[{lo_s}, {_g(w['largest_delta_holds_s'])}]"
            fails = (
                ", ".join(
                    f"{_g(x)} ({side})"
                    for x, side in (
                        (w["smallest_delta_fails_s"], "below"),
                        (w["largest_delta_fails_s"], "above"),
                    )
                    if x is not None
                )
                or "—"
            )
        out.append(
            f"| `{c}` | {_gains(c)} | {t5['largest_delta_proven_s']:.1e}"
            f" ({t5['largest_delta_sampled_L_s']:.1e}) | {holds} | {fails} |"
        )
    out += _section(
        "Contraction forms per solver mode (§7.3; rises: above the no-rise level inside"
        " $\\Omega_{\\rho_{\\mathrm{cert}}}$, attained + not; in brackets where [T5s] gives no bound:"
        " every rise inside the level):",
        "| scenario | mode | IAE inst. / sampled (m·s) | converged (5 cm) inst. / sampled (s) |"
        " fallbacks inst. / sampled | rises inst. / sampled | mean CPU time per solve, sampled /"
        " inst. |",
    )
    for c in cases:
        for mode in modes:
            lp = _loop(dir_, c, mode)
            if lp is None:
                continue
            a, b = (lp["forms"][f] for f in FORMS)

            def rises(f: dict[str, Any], bounded: bool = lp["T5s_invariant"]) -> str:
                if bounded:
                    return f"{f['rises']['rises_above_bound_attained']} + {f['rises']['rises_above_bound_not_attained']}"
                r = f["rises_inside_level"]
                return f"({r['attained']} + {r['not_attained']})"

            pct = 100.0 * (b["iae_position_m_s"] / a["iae_position_m_s"] - 1.0)
            out.append(
                f"| `{c}` | {mode} | {a['iae_position_m_s']:.3f} / {b['iae_position_m_s']:.3f}"
                f" ({pct:+.0f} %) | {_g(a['convergence_time_s'])} / {_g(b['convergence_time_s'])} |"
                f" {a['fallback_count']} / {b['fallback_count']} | {rises(a)} / {rises(b)} |"
                f" {_cost(lp)} |"
            )
    out += _section(
        "Rate of the candidate (§7.5, `rate_bound`):",
        "| scenario | $\\rho_{\\mathrm{cert}}$ | $D$ (N/s, N/s, N m/s), proven | sampled lower estimate"
        " of $\\sup\\lvert\\dot\\tau_h\\rvert$ | $\\max_i (\\lvert B^+\\rvert D\\delta)_i$ (N) | same"
        " with the sampled estimate (N) | $\\Delta T$ (N) |",
    )
    for c in cases:
        s, r = stats[c], stats[c]["rate_part_A3"]
        out.append(
            f"| `{c}` | {_g(s['rho_certified'])} | {', '.join(_g(x) for x in r['D_tau_dot_bound'])} |"
            f" {', '.join(_g(x) for x in r['sampled_lower_estimate'])} |"
            f" {_g(r['max_change_per_sample_N'])} | {_g(r['max_change_per_sample_sampled_N'])} |"
            f" {_g(max(r['rate_limit_N']))} |"
        )
    out += _section(
        "Gains (§7.6, §9):",
        "| scenario | gains | $\\gamma$ (1/s) | $1/\\gamma$ (s) | $\\rho_{\\mathrm{cert}}$ (proof) |"
        " tolerated force (N) | [T5s] at 0.2 s on $\\rho_{\\mathrm{cert}}$ |",
    )
    for c in cases:
        s = stats[c]
        g = s["T5"]["gamma_per_s"]
        verdict = "holds ([H1], [H2] estimated)" if s["T5s"]["invariant"] else "fails"
        out.append(
            f"| `{c}` | {_gains(c)} | {_g(g, 2)} | {_g(1.0 / g)} | {_g(s['rho_certified'])} |"
            f" {_g(s['tolerated_constant_force_N'])} | {verdict} |"
        )
    if (dir_ / "forces.json").exists():
        out += _section(
            "§9: the plant's force off the model:",
            "| scenario | tolerated force $\\gamma\\sqrt{2\\rho\\,\\lambda_{\\min}(M)}$ (N) | plant's"
            " force off the model: on the run / inside $\\Omega_{\\rho_{\\mathrm{cert}}}$ (N) |"
            " remark applies |",
        )
        for f in _read(dir_ / "forces.json"):
            applies = f["disturbance_force_max_inside_level_N"] <= f["tolerated_constant_force_N"]
            out.append(
                f"| `{f['scenario']}`"
                + ("" if f["scenario"] == f["level_of"] else f" (level of `{f['level_of']}`)")
                + " |"
                f" {_g(f['tolerated_constant_force_N'])} | {_g(f['disturbance_force_max_N'])} /"
                f" {_g(f['disturbance_force_max_inside_level_N'])} | {_g(applies)} |"
            )
    tubes = {
        c: _read(dir_ / f"tube-{c}.json")[c] for c in cases if (dir_ / f"tube-{c}.json").exists()
    }
    if tubes:
        out += _section(
            "[T9] rows (§7.5): at 0.2 s every level, at each shorter period the level with the"
            " widest tube:",
            "| scenario | $\\delta$ (s) | $\\Delta T$ (N) | $\\rho$ | $W$ (N) | $\\bar\\rho$ | $F_0$ (N/s) |"
            " $\\mu$ (1/s) | $m(0)$ (N) | $c_{\\max}$ proven (N) | $c_{\\max}$ from point values (N) |"
            " (H-r2) proven | row |",
        )
        for c, tube in tubes.items():
            rows = tube["theorem"]["rows"]
            delta0 = max(float(r["delta_s"]) for r in rows)
            picked = [r for r in rows if float(r["delta_s"]) == delta0]
            for d in sorted(
                {float(r["delta_s"]) for r in rows if float(r["delta_s"]) < delta0}, reverse=True
            ):
                best = max(
                    (r for r in rows if float(r["delta_s"]) == d), key=lambda r: r["c_max_N"]
                )
                picked.append(best)
            for r in picked:
                status = "**proven**" if r["proven"] else r["status"].replace("_", " ")
                out.append(
                    f"| `{c}` | {_g(r['delta_s'])} | {_g(r['delta_T_N'])} | {_g(r['rho'])} | {_g(r['W'])} |"
                    f" {_g(r['rho_bar'])} | {_g(r['F0'])} | {_g(r['mu'])} | {_g(r['move_c0_N'])} |"
                    f" {_g(r['c_max_N'])} | {_g(r['c_max_sampled_values_N'])} |"
                    f" {_g(r['magnitude_proven'])} | {status} |"
                )
        out += _section(
            "Closed loops with the candidate tube (§7.5):",
            "| scenario | mode | tube | IAE (m s) | convergence (s) | fallbacks | $\\tau_h$ not attained,"
            " all steps | first step in $\\Omega$ | after it: not attained / rate-clipped / left $\\Omega$ |"
            " after it: max $\\lvert T_k - T^*_k\\rvert$, max $\\lvert T^*_{k+1} - T^*_k\\rvert$ (N) |",
        )
        for c, tube in tubes.items():
            for key, lp in tube["closed_loop"].items():
                mode, c_tube = key.split("/tube=")
                out.append(
                    f"| `{c}` | {mode} | {'off' if c_tube == 'None' else _g(float(c_tube)) + ' N'} |"
                    f" {_g(lp['iae_position_m_s'], 4)} | {_g(lp['convergence_time_s'])} |"
                    f" {lp['fallback_count']} | {lp['steps_tau_h_not_attained']} |"
                    f" {lp.get('first_in_omega')} | {lp.get('not_attained_after_entry')} /"
                    f" {lp.get('rate_clipped_after_entry')} / {lp.get('left_omega_after_entry')} |"
                    f" {_g(lp.get('max_thrust_to_T_star_after_entry_N'))},"
                    f" {_g(lp.get('max_T_star_move_after_entry_N'))} |"
                )
    return "\n".join(out)


def run_missing(dir_: Path, cases: list[str], modes: list[str]) -> None:
    """Run every step of the module docstring whose output is missing."""
    py = sys.executable
    for c in cases:
        roa = dir_ / f"roa-{c}" / "roa.json"
        steps = [
            (roa, [py, "-m", "auv_lmpc", "roa", c, "--samples", "0", "--certificate-boxes",
                   "12000", "--certificate-seconds", "3600", "--out", str(roa.parent),
                   "--overwrite"]),
            (dir_ / f"t5s-{c}.json", [py, str(HERE / "t5s_certified_levels.py"), c, "--roa",
                                      str(roa), "--delta-search", "--json",
                                      str(dir_ / f"t5s-{c}.json")]),
            (dir_ / f"tube-{c}.json", [py, str(HERE / "rate_tube_report.py"), c, "--roa",
                                       str(roa), "--json", str(dir_ / f"tube-{c}.json")]),
        ] + [
            (dir_ / f"loops-{c}-{m}.json", [py, str(HERE / "guarantees_evidence.py"), "loops", c,
                                            "--mode", m, "--dir", str(dir_)])
            for m in modes
        ]  # fmt: skip
        if c in PROVEN_CASES:
            proof = dir_ / f"proof-{c}.json"
            pattern = str(dir_ / "roa-{name}" / "roa.json")
            steps.append(
                (proof, [py, str(HERE / "sampled_proof_report.py"), c, "--roa", pattern,
                         "--json", str(proof)])
            )  # fmt: skip
        for target, cmd in steps:
            if not target.exists():
                print("running:", " ".join(cmd[1:]), flush=True)
                subprocess.run(cmd, check=True)
    if not (dir_ / "forces.json").exists():
        cmd = [py, str(HERE / "guarantees_evidence.py"), "forces", "--dir", str(dir_)]
        print("running:", " ".join(cmd[1:]), flush=True)
        subprocess.run(cmd, check=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_loops = sub.add_parser("loops", help="both contraction forms of one case in one mode")
    p_loops.add_argument("case", choices=CASES)
    p_loops.add_argument("--mode", choices=MODES, required=True)
    for name in ("table", "all"):
        p = sub.add_parser(name, help="print the tables" if name == "table" else "run, then print")
        p.add_argument("--cases", default=",".join(CASES))
        p.add_argument("--modes", default=",".join(MODES))
        p.add_argument("--dir", type=Path, default=Path("runs/evidence"))
    p_loops.add_argument("--dir", type=Path, default=Path("runs/evidence"))
    p_forces = sub.add_parser("forces", help="section 9: the disturbed plants' force off the model")
    p_forces.add_argument("--dir", type=Path, default=Path("runs/evidence"))
    args = parser.parse_args()
    args.dir.mkdir(parents=True, exist_ok=True)
    if args.command == "loops":
        result = loops(args.case, args.mode, args.dir)
        path = args.dir / f"loops-{args.case}-{args.mode}.json"
        path.write_text(json.dumps(result, indent=1, default=float), encoding="utf-8")
        return
    if args.command == "forces":
        rows = forces(args.dir)
        (args.dir / "forces.json").write_text(json.dumps(rows, indent=1, default=float), "utf-8")
        return
    cases = [c for c in args.cases.split(",") if c]
    modes = [m for m in args.modes.split(",") if m]
    if args.command == "all":
        run_missing(args.dir, cases, modes)
    print(evidence_table(args.dir, cases, modes))
    print()
    print(detail_tables(args.dir, cases, modes))


if __name__ == "__main__":
    main()
