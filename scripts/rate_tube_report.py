"""Print the candidate-tube numbers of ``docs/theory.md`` §7.5 for the four seed cases.

For each case: the tube theorem (:func:`auv_lmpc.rate_tube.tube_certificate`, at the
certified level ``rho_cert`` of §7.4 and below it, at the scenario's sampling period and
shorter ones), then the closed loop with ``candidate_tube`` on against off
(:func:`auv_lmpc.rate_tube.count_tube_steps`). Usage, from the repository root::

    python scripts/rate_tube_report.py                  # all four cases, tube 50 N
    python scripts/rate_tube_report.py case1 --tube 20  # one case, another tube
    python scripts/rate_tube_report.py --json out.json  # also write everything as JSON
    python scripts/rate_tube_report.py --roa runs/evidence/roa-{name}/roa.json

The certified level of each case is never typed in: it is read from the ``roa.json`` (or
``certify.json``) given with ``--roa`` -- for the tables of docs/theory.md that of
``auv-lmpc roa NAME --samples 0 --certificate-boxes 12000 --certificate-seconds 3600`` --
or computed here at ``--certificate-boxes`` (default 12,000, the same level;
``scripts/_levels.py``; that adds 2.5-12 min per case under load).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from _levels import add_level_options, certified_level

from auv_lmpc.guarantees import decay_rate
from auv_lmpc.level_sets import scenario_level_sets
from auv_lmpc.rate_tube import TubeSettings, count_tube_steps, tube_certificate
from auv_lmpc.runner import run_scenario
from auv_lmpc.scenario import load_scenario

CASES = ("case1", "case2", "case1-sampled", "case2-sampled")
"""The four seed cases of docs/theory.md §7.5."""


def report(
    name: str, level: dict, tube: float, modes: list[str], boxes: int, seconds: float
) -> dict:
    sc = load_scenario(name)
    rho_cert = float(level["rho_cert"])
    cfg = sc.controller
    _, sets = scenario_level_sets(sc, "the rate part is checked")
    theorem = tube_certificate(
        sets,
        rho_top=rho_cert,
        delta=cfg.sampling_period,
        rate_max=cfg.thrust_rate_max,
        gamma=decay_rate(sets.params, sets.law.gains),
        t_end=sc.duration,
        settings=TubeSettings(full_boxes=boxes, full_seconds=seconds),
    )
    print(f"\n{name}: rho_cert {rho_cert:.4g} ({level['source']})")
    print(f"{name}: weights {np.round(theorem['weights'], 3).tolist()}")
    print(
        "  delta(s) dT(N)  rho      W(N)   rho_bar   F0(N/s)    F1(1/s)  mu(1/s)"
        "  m(0)(N)   c_max(N) c_pts(N)  status        T* in box"
    )
    for r in theorem["rows"]:
        print(
            f"  {r['delta_s']:<8.3g} {r['delta_T_N']:<6.3g} {r['rho']:<8.3g} {r['W']:<6.3g}"
            f" {r['rho_bar']:<9.3g} {r['F0']:<10.3g} {r['F1']:<8.3g} {r['mu']:<8.3g}"
            f" {r['move_c0_N']:<9.3g} {r['c_max_N']:<8.3g} {r['c_max_sampled_values_N']:<9.3g}"
            f" {r['status']:<13} {r['magnitude_proven']}"
        )
    print(
        f"  closes at delta = {cfg.sampling_period} s: {theorem['closes_at_scenario_delta']};"
        f" largest delta that closes: {theorem['largest_delta_that_closes_s']}"
    )
    step = cfg.limits(sets.params).step
    loops = {}
    for mode in modes:
        for c in (None, tube):
            update = {"solver": mode, "candidate_tube": c}
            run = run_scenario(sc.model_copy(update={"controller": cfg.model_copy(update=update)}))
            counts = count_tube_steps(run.result, sets, rho=rho_cert, step_limit=step)
            m = run.metrics
            key = f"{mode}/tube={c}"
            loops[key] = {
                "iae_position_m_s": m.get("iae_position"),
                "convergence_time_s": m.get("convergence_time_s"),
                "fallback_count": m.get("fallback_count"),
                "steps_tau_h_not_attained": int(np.nansum(run.result.saturated)),
                **counts,
            }
            print(
                f"  {key:<18} IAE {m.get('iae_position'):.4f} m s, convergence"
                f" {m.get('convergence_time_s')} s, fallbacks {m.get('fallback_count')},"
                f" not attained {loops[key]['steps_tau_h_not_attained']}; first in Omega"
                f" {counts['first_in_omega']}, after it: not attained"
                f" {counts.get('not_attained_after_entry')}, rate-clipped"
                f" {counts.get('rate_clipped_after_entry')}, left Omega"
                f" {counts.get('left_omega_after_entry')}, max |T - T*|"
                f" {counts.get('max_thrust_to_T_star_after_entry_N', float('nan')):.1f} N,"
                f" max T* move {counts.get('max_T_star_move_after_entry_N', float('nan')):.1f} N"
            )
    return {"rho_certified": rho_cert, "level_source": level["source"], "theorem": theorem,
            "closed_loop": loops}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", default=list(CASES))
    add_level_options(parser)
    parser.add_argument("--tube", type=float, default=50.0, help="candidate_tube (N) of the runs")
    parser.add_argument("--modes", default="ipopt,rti", help="solver modes of the runs")
    parser.add_argument("--boxes", type=int, default=20_000, help="boxes per bound")
    parser.add_argument("--seconds", type=float, default=20.0, help="seconds per bound at most")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    modes = [m for m in args.modes.split(",") if m]
    out = {
        c: report(c, certified_level(c, args), args.tube, modes, args.boxes, args.seconds)
        for c in args.cases
    }
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
