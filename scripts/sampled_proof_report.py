"""[T5s] with [H1] and [H2] proven (docs/theory.md §7.3), per scenario and sampling period.

For ``case1-sampled`` and ``case2-sampled`` (certificate gains, the scenario's rate limit
``Delta T = 1000 delta`` N and its predictor, one RK4 step per sample at every period
listed) on a proven attainable level (the certified levels of §7.4 before its final
bisection, 25.24 and 20.85, each below the final ``rho_cert``; with ``--roa FILE`` the
certified level read from a ``roa.json`` / ``certify.json``, see ``_levels.py``), this prints
for each period
of ``sampled_proof.DELTAS``: the proven predictor error ``eps_F`` ([H1]), the proven one-step
bound ``g`` at a few ``W`` ([H2]), whether [T5s] closes and on which level, the proven
no-rise level and ultimate bound; then the largest period at which it closes (bisected
between the listed periods). ``--json FILE`` also writes everything (the branch-and-bound
results of every bound included).

Run: ``python scripts/sampled_proof_report.py [NAME ...] [--json FILE] [--roa FILE]`` (about
two minutes of CPU per scenario; far longer in wall time on a loaded machine).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from auv_lmpc.level_sets import scenario_level_sets
from auv_lmpc.sampled_proof import ProofSettings, prove_sampled
from auv_lmpc.scenario import load_scenario
from auv_lmpc.step_size import rk4_substeps_for

LEVELS = {"case1-sampled": 25.24, "case2-sampled": 20.85}
"""Proven attainable levels (docs/theory.md §7.4) on which the statements are made."""
SETTINGS = ProofSettings(
    rate_boxes=60_000, rate_seconds=300.0, error_boxes=60_000, error_seconds=300.0
)
"""Effort: each ``F0`` / ``mu`` bound and each ``eps_F`` bound up to 60,000 boxes (the time caps
only guard against a stalled machine, so the numbers do not depend on the machine's load)."""


def report(name: str, rho: float | None = None) -> dict[str, Any]:
    """The proof for one scenario (module docstring) on ``rho`` (default :data:`LEVELS`)."""
    tic = time.perf_counter()
    sc = load_scenario(name)
    _, sets = scenario_level_sets(sc, "the sampled-data theorem is proven")
    out = prove_sampled(
        sets,
        rho_top=LEVELS[name] if rho is None else float(rho),
        t_end=sc.duration,
        settings=SETTINGS,
        substeps=lambda d: rk4_substeps_for(sets.params, d, sets.thrust_max),
    )
    out["scenario"] = name
    out["seconds"] = time.perf_counter() - tic
    return out


def _fmt(v: Any) -> str:
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.4g}"


def print_table(out: dict[str, Any]) -> None:
    """One line per period."""
    print(f"\n{out['scenario']}: level {out['rho_top']:g}, gamma {out['gamma_per_s']:g} 1/s")
    print("  levels of g:  rho_j  F0 proven (found)  mu proven (found)")
    for lv in out["levels"]:
        print(
            f"    {lv['rho']:.4g}  {lv['F0_proven']:.4g} ({lv['F0_found']:.4g})"
            f"  {lv['mu_proven']:.4g} ({lv['mu_found']:.4g})"
        )
    print(
        "  delta (s) | eps_F | eps_c | g(W) at W = sqrt(rho_j), top three | closes | invariant"
        " V | no-rise V | ultimate V | decay/sample"
    )
    for r in out["rows"]:
        g_at = list(r["g_at"].items())[-3:]
        g_txt = ", ".join(f"g({w})={_fmt(v)}" for w, v in g_at)
        print(
            f"  {r['delta']:g} | {_fmt(r['eps_predictor'])} | {_fmt(r['eps_tolerance'])} | {g_txt}"
            f" | {'yes' if r['closes'] else 'no'} | {_fmt(r['V_invariant'])}"
            f" | {_fmt(r['V_no_rise'])} | {_fmt(r['V_ultimate'])} | {_fmt(r['decay_per_sample'])}"
        )
    best = out["largest_delta_that_closes_s"]
    if best is None:
        print("  [T5s] is proven at none of these periods")
    else:
        st = out["largest_delta_statement"]
        print(
            f"  largest period proven: {best:.3g} s (invariant V <= {st['V_invariant']:.4g},"
            f" no-rise V {st['V_no_rise']:.3g}, ultimate V {st['V_ultimate']:.3g})"
        )
    print(f"  ({out['seconds']:.0f} s)")


def main() -> None:
    """Print the table of every scenario named (both by default)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", default=list(LEVELS))
    parser.add_argument("--json", default=None, help="write everything to this file")
    parser.add_argument(
        "--roa",
        default=None,
        help="roa.json or certify.json to read the certified level from ({name} is replaced"
        " by the scenario); default: the proven levels of LEVELS",
    )
    args = parser.parse_args()
    unknown = [n for n in args.names if n not in LEVELS]
    if unknown and args.roa is None:
        parser.error(f"{', '.join(unknown)}: no proven level stored here; pass --roa FILE")
    results = []
    for name in args.names:
        rho = None
        if args.roa is not None:
            from _levels import certified_level

            rho = certified_level(name, args)["rho_cert"]
        out = report(name, rho)
        print_table(out)
        results.append(out)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(results if len(results) > 1 else results[0], fh, indent=1, default=float)


if __name__ == "__main__":
    main()
