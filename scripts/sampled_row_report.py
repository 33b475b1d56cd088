"""The sampled contraction row under the SQP and real-time-iteration modes, with and
without its curvature (docs/performance.md, "The sampled row in the QP").

For each scenario (``case1-sampled``, ``case2-sampled`` and ``case1-current`` with
``controller.contraction = "sampled"``) and each solver mode this runs the 40 s closed
loop and prints one row: the fallbacks (and how many fell in the first 5 s, the
transient), the position IAE, the QPs per step (mean, max), and the controller's time per
step (mean and median of ``solve_time_s``, in ms). The modes are

``ipopt``                the exact mode (the row as a nonlinear constraint): the reference
``sqp`` / ``rti``        the QP with the row's curvature (``RealTimeLMPC(row_curvature=True)``,
                         the default) and, with ``/linear``, the row linearised only, as
                         before the curvature was built (``row_curvature=False``)
``rti-c``                the generated C of ``rti`` (skipped without a C compiler)

All runs are in one process, so the time ratios between rows compare like with like
(on a loaded machine the absolute times are not comparable between runs of the script).

With ``--hessian`` it prints instead, per scenario (``rti``), at ``T_h`` and at the applied
thrust of every step: the smallest ratio ``lambda_2 / lambda_max`` of the exact Hessian
``d^2 phi / dT^2`` (its smallest eigenvalue belongs to ``B``'s null vector; ``lambda_2 > 0``:
``phi`` strictly convex on ``range(B^T)``) and the relative difference ``|H - J^T J| / |H|``
of the Gauss–Newton form the QP uses (median, 90th percentile, maximum).

With ``--row-iterations K1,K2,...`` it runs ``rti`` with at most ``K`` SQP steps after a
real-time iteration whose first move fails the exact row (``ROW_ITERATIONS``, 8 by
default; 0: the curvature in the QP only) and prints the same rows per ``K``.

Run: ``python scripts/sampled_row_report.py [--json FILE | --hessian | --row-iterations
0,4,6,8]`` (about a minute on an idle machine; ``rti-c`` compiles each configuration once,
into the user cache).
"""

from __future__ import annotations

import json
import sys
from typing import Any

import casadi as ca
import numpy as np

from auv_lmpc.backstepping import lyapunov_residual
from auv_lmpc.codegen.build import find_compiler
from auv_lmpc.controller_config import LMPCConfig
from auv_lmpc.controllers.rti import RealTimeLMPC
from auv_lmpc.metrics import compute_metrics
from auv_lmpc.results import arrays_from_result
from auv_lmpc.scenario import Scenario, load_scenario
from auv_lmpc.simulation import simulate

CASES: tuple[tuple[str, dict[str, Any]], ...] = (
    ("case1-sampled", {}),
    ("case2-sampled", {}),
    ("case1-current", {"controller.contraction": "sampled"}),
)
MODES = ("ipopt", "sqp", "sqp/linear", "rti", "rti/linear", "rti-c")
TRANSIENT_S = 5.0
"""Fallbacks before this time are counted as in the transient."""


def controller(sc: Scenario, mode: str) -> Any:
    """The scenario's LMPC in ``mode`` (``/linear``: without the row's curvature;
    ``/K``: at most ``K`` SQP steps after a real-time iteration)."""
    solver, _, variant = mode.partition("/")
    sc = sc.replace(**{"controller.solver": solver})
    ref = sc.build_reference()
    ctrl = sc.build_controller(ref)
    if variant.isdigit():
        assert isinstance(ctrl, RealTimeLMPC)
        ctrl.row_iterations = int(variant)
        return ctrl
    if variant != "linear":
        return ctrl
    cfg = sc.controller
    assert isinstance(cfg, LMPCConfig) and isinstance(ctrl, RealTimeLMPC)
    return RealTimeLMPC(
        ctrl.problem,
        mode=ctrl.mode,
        qp_solver=cfg.qp.solver,
        max_sqp_iterations=cfg.qp.max_sqp_iterations,
        sqp_tol=cfg.qp.sqp_tol,
        compile_qp_data=cfg.qp.compile,
        deadline=cfg.deadline,
        line_search=cfg.qp.line_search,
        deadline_clock=cfg.deadline_clock,
        row_curvature=False,
    )


def row(name: str, extra: dict[str, Any], mode: str) -> dict[str, Any]:
    """One closed loop's figures (module docstring)."""
    sc = load_scenario(name).replace(**extra)
    ctrl = controller(sc, mode)
    ref = sc.build_reference()
    res = simulate(sc.build_plant(), ctrl, ref, state0=sc.initial_state.state, duration=sc.duration)
    metrics = compute_metrics(arrays_from_result(res), ctrl.limits)
    fallback = np.array([s.value != "optimal" for s in res.status])
    t = np.asarray(res.t[: fallback.size])
    step_ms = 1e3 * np.asarray(res.solve_time_s, dtype=float)
    return {
        "scenario": name,
        "mode": mode,
        "fallbacks": int(fallback.sum()),
        "fallbacks_transient": int(fallback[t < TRANSIENT_S].sum()),
        "iae_position": float(metrics["iae_position"] or np.nan),
        "qps_mean": float(np.mean(res.iterations)),
        "qps_max": int(np.max(res.iterations)),
        "step_ms_mean": float(np.nanmean(step_ms)),
        "step_ms_median": float(np.nanmedian(step_ms)),
    }


def hessian_check(name: str, extra: dict[str, Any]) -> dict[str, Any]:
    """The exact Hessian of ``phi`` against ``J^T J`` along the ``rti`` closed loop."""
    sc = load_scenario(name).replace(**extra)
    ctrl = controller(sc, "rti")
    x, T, x_ref1 = ca.SX.sym("x", 6), ca.SX.sym("T", ctrl.params.n_thrusters), ca.SX.sym("r", 6)
    r = lyapunov_residual(ctrl.params, ctrl.law.gains, ctrl.ocp.F(x, T), x_ref1)
    J = ca.jacobian(r, T)
    pair = ca.Function("pair", [x, T, x_ref1], [ca.hessian(0.5 * ca.dot(r, r), T)[0], J.T @ J])
    ratios: list[float] = []
    gaps: list[float] = []
    check = ctrl.check

    def recording_check(problem: Any, outcome: Any) -> Any:
        T_apply, status = check(problem, outcome)
        for T_k in (problem.T_h, T_apply):
            H, G = (np.array(v) for v in pair(problem.state, T_k, problem.x_ref[1]))
            eig = np.linalg.eigvalsh(H)
            ratios.append(float(eig[1] / eig[-1]))
            gaps.append(float(np.linalg.norm(H - G, 2) / np.linalg.norm(H, 2)))
        return T_apply, status

    ctrl.check = recording_check  # type: ignore[method-assign]
    ref = sc.build_reference()
    simulate(sc.build_plant(), ctrl, ref, state0=sc.initial_state.state, duration=sc.duration)
    return {
        "scenario": name,
        "min_lambda2_over_lambda_max": min(ratios),
        "gauss_newton_gap_median": float(np.median(gaps)),
        "gauss_newton_gap_p90": float(np.percentile(gaps, 90)),
        "gauss_newton_gap_max": max(gaps),
    }


def main(argv: list[str]) -> int:
    out = None
    if argv == ["--hessian"]:
        for name, extra in CASES:
            print(json.dumps(hessian_check(name, extra)), flush=True)
        return 0
    modes = [m for m in MODES if m != "rti-c" or find_compiler() is not None]
    if argv[:1] == ["--json"] and len(argv) == 2:
        out = argv[1]
    elif argv[:1] == ["--row-iterations"] and len(argv) == 2:
        modes = [f"rti/{int(k)}" for k in argv[1].split(",")]
    elif argv:
        print(__doc__)
        return 2
    rows = []
    header = f"{'scenario':14} {'mode':11} {'fallbacks':>9} {'<5 s':>5} {'IAE m s':>8}"
    header += f" {'QPs':>5} {'max':>4} {'ms mean':>8} {'median':>7}"
    print(header)
    for name, extra in CASES:
        for mode in modes:
            r = row(name, extra, mode)
            rows.append(r)
            print(
                f"{name:14} {mode:11} {r['fallbacks']:9d} {r['fallbacks_transient']:5d}"
                f" {r['iae_position']:8.4f} {r['qps_mean']:5.2f} {r['qps_max']:4d}"
                f" {r['step_ms_mean']:8.3f} {r['step_ms_median']:7.3f}",
                flush=True,
            )
    if out is not None:
        with open(out, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
