"""What a vehicle can fly: actuation of the controllers and feasibility of the reference.

A thrust-level tracking law (the dynamic LMPC, NMPC, backstepping, PID) needs a force in
every direction, i.e. a fully actuated vehicle; :func:`require_full_actuation` refuses
an underactuated one and names the controller that works.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from auv_lmpc.limits import InputLimits
from auv_lmpc.plant import Disturbances
from auv_lmpc.reference import Reference, ReferenceSample
from auv_lmpc.vehicle import VehicleParams, coriolis_damping_force

if TYPE_CHECKING:
    from auv_lmpc.scenario import Scenario


class ActuationError(ValueError):
    """The controller needs an actuation the vehicle does not have."""


_FULL_ACTUATION_REASON = {
    "lmpc": "the dynamic LMPC's auxiliary backstepping law (seed eq. 9f) commands a force"
    " in surge, sway and yaw",
    "nmpc": "the NMPC baseline shares the dynamic LMPC's problem and its backstepping guess",
    "backstepping": "the backstepping law commands a force in surge, sway and yaw",
    "pid": "the PID law commands a force in surge, sway and yaw",
}


def require_full_actuation(params: VehicleParams, kind: str) -> None:
    """Refuse a thrust-level tracking controller on an underactuated vehicle.

    Raises
    ------
    ActuationError
        If ``params`` has no independent sway force (``rank B < 3``); the message gives
        the reason and the controller that works (the kinematic LMPC cascade).
    """
    if params.fully_actuated:
        return
    rank = int(np.linalg.matrix_rank(params.B))
    reason = _FULL_ACTUATION_REASON.get(kind, f"controller {kind!r} needs one")
    raise ActuationError(
        f"controller.kind = {kind!r} needs a fully actuated vehicle, but vehicle"
        f" {params.name!r} is underactuated (its thruster matrix B has rank {rank}: no"
        f" independent sway force); {reason}. Use controller.kind = 'lmpc-kinematic': the"
        " kinematic LMPC commands surge speed and yaw rate, which the velocity loop"
        " [controller.inner] tracks with the available thrusters"
    )


# ------------------------------------------------------------------ reference feasibility

FEEDBACK_MARGIN = 0.2
"""Share of each limit kept free for feedback: the reference alone may ask for at most
``1 - FEEDBACK_MARGIN`` (80 %) of what the actuators (or the kinematic limits) give."""
CHECK_STEP = 0.05
"""Grid (s) on which the reference is checked (finer than any sampling period used)."""


CHECK_LABELS = {
    "thrust": "thrust (B T = tau_d, T in the thrust box)",
    "kinematic": "kinematic (speed, yaw rate and their rates)",
    "thrust_rate": "thrust rate (minimum-change allocation within the rate limit)",
    "thrust_lag": "thrust lag (the lagged thrust's command in the thrust box)",
}
"""The label of each check kind (the ``check`` command's table)."""


class InfeasibleReferenceError(ValueError):
    """The reference asks for more than the vehicle can deliver (the message says when,
    how much, and what to change)."""


def zonotope_normals(B: np.ndarray) -> np.ndarray:
    """Facet normals of the zonotope ``{B T : T in a box}`` (rows, unit length).

    ``B`` has 2 or 3 rows of full row rank. In 3-D every facet is parallel to a pair of
    generators (columns of ``B``), so its normal is their cross product; in 2-D each
    edge is parallel to one generator. Both signs are returned.
    """
    B = np.asarray(B, dtype=float)
    cols = [B[:, k] for k in range(B.shape[1])]
    normals = []
    if B.shape[0] == 2:
        normals = [np.array([-b[1], b[0]]) for b in cols]
    else:
        for i in range(len(cols)):
            for j in range(i + 1, len(cols)):
                normals.append(np.cross(cols[i], cols[j]))
    N = np.array([n / np.linalg.norm(n) for n in normals if np.linalg.norm(n) > 1e-12])
    return np.vstack([N, -N])


def demand_fraction(
    B: np.ndarray, lower: np.ndarray, upper: np.ndarray, tau: np.ndarray
) -> np.ndarray:
    """Smallest ``lambda >= 0`` with ``tau = B T`` for some ``lambda lower <= T <= lambda
    upper``, for each row of ``tau`` (the gauge of the thrust zonotope; exact).

    ``lambda <= 1`` means some admissible thrust produces ``tau`` exactly (not only the
    ``B^+`` allocation). It is ``max_n (n . tau) / h(n)`` over the zonotope's facet
    normals ``n``, with the support ``h(n) = sum_k max(n . b_k lower_k, n . b_k upper_k)``.

    Examples
    --------
    >>> B = np.eye(2)
    >>> demand_fraction(B, -np.ones(2), np.array([2.0, 1.0]), np.array([[1.0, -0.5]])).tolist()
    [0.5]
    """
    N = zonotope_normals(B)
    proj = N @ np.asarray(B, dtype=float)  # (facets, thrusters): n . b_k
    h = np.sum(np.maximum(proj * lower, proj * upper), axis=1)
    tau = np.atleast_2d(np.asarray(tau, dtype=float))
    return np.maximum(np.max((tau @ N.T) / h, axis=1), 0.0)


@dataclass(frozen=True)
class FeasibilityReport:
    """What the reference asks of the vehicle at each time of the run.

    Attributes
    ----------
    t : check times (s)
    demand : ``(n, m)`` the demand at ``t`` (``tau_d`` in N, N, N m for a thrust check;
        ``[u_d, r_d, u_d', r_d']`` for a kinematic one)
    fraction : ``(n,)`` the demand as a fraction of the limits (``1``: at the limit)
    allowed : the largest fraction accepted (``1 - FEEDBACK_MARGIN``)
    kind : ``"thrust"``, ``"kinematic"``, ``"thrust_rate"`` or ``"thrust_lag"``
        (:mod:`auv_lmpc.feasibility_rate`)
    available : ``(n, m)`` the largest demand in the same direction that the limits
        allow (``demand / fraction``)
    names, units : labels of the demand's components
    """

    t: np.ndarray
    demand: np.ndarray
    fraction: np.ndarray
    allowed: float
    kind: str
    names: tuple[str, ...]
    units: tuple[str, ...]

    @property
    def label(self) -> str:
        """What the check tests, for tables."""
        return CHECK_LABELS.get(self.kind, self.kind)

    @property
    def peak(self) -> float:
        """Largest demand fraction over the run."""
        return float(self.fraction.max())

    @property
    def t_peak(self) -> float:
        """Time of the peak (s)."""
        return float(self.t[int(np.argmax(self.fraction))])

    @property
    def first_violation(self) -> int | None:
        """Index of the first time above ``allowed``, or ``None``."""
        bad = np.flatnonzero(self.fraction > self.allowed + 1e-12)
        return int(bad[0]) if bad.size else None

    @property
    def feasible(self) -> bool:
        """Whether the demand stays within ``allowed`` at every time."""
        return self.first_violation is None

    def _vector(self, values: np.ndarray) -> str:
        return ", ".join(
            f"{n} {v:.4g}{' ' + u if u else ''}"
            for n, v, u in zip(self.names, values, self.units, strict=True)
        )

    def message(self) -> str:
        """The refusal: the first time, the demand, what is available, and the fix."""
        k = self.first_violation
        if k is None:
            return "the reference is feasible"
        need = self.demand[k]
        scale = self.fraction[k] / self.allowed
        if self.kind == "thrust_rate":
            bound = float(np.max(np.abs(need))) / scale
            what = (
                f"between two samples the thrusts must change by at least"
                f" ({self._vector(need)}) per sample (the minimum-change admissible"
                f" allocation), {self.fraction[k]:.0%} of the rate limit; with"
                f" {1 - self.allowed:.0%} kept for feedback a thruster may change by at most"
                f" +-{bound:.4g} N per sample"
            )
            fix = "a slower or smoother reference, or a higher controller.thrust_rate_max"
        elif self.kind == "thrust_lag":
            what = (
                f"with the thruster lag the command must lead the thrust: the command force"
                f" ({self._vector(need)}) is {self.fraction[k]:.0%} of what any admissible"
                f" thrust can produce in that direction; with {1 - self.allowed:.0%} kept"
                f" for feedback the thrusters may give ({self._vector(need / scale)})"
            )
            fix = "a slower or smoother reference, or faster thrusters (a shorter time_constant)"
        elif self.kind == "thrust":
            what = (
                f"the force that perfect tracking needs, tau_d = M nu_d' + C(nu_d) nu_d +"
                f" D(nu_d) nu_d = ({self._vector(need)}), is {self.fraction[k]:.0%} of what"
                f" any admissible thrust can produce in that direction; with"
                f" {1 - self.allowed:.0%} kept for feedback the thrusters may give"
                f" ({self._vector(need / scale)})"
            )
        else:
            what = (
                f"the reference asks ({self._vector(need)}), {self.fraction[k]:.0%} of the"
                f" kinematic limits; with {1 - self.allowed:.0%} kept for feedback they allow"
                f" ({self._vector(need / scale)})"
            )
        if self.kind in ("thrust", "kinematic"):
            fix = (
                "a slower reference (lower reference.speed or the curve's rate), a larger"
                " reference.turn_radius / gentler curve, or higher limits"
            )
        return (
            f"reference: not feasible for this vehicle, first at t = {self.t[k]:.4g} s: {what}"
            f" (peak {self.peak:.0%} at t = {self.t_peak:.4g} s). Fix: {fix}; or run it"
            " anyway with --allow-infeasible-reference"
        )


def thrust_demand(
    params: VehicleParams, sample: ReferenceSample, disturbances: Disturbances | None = None
) -> np.ndarray:
    """The thrusters' share of the force that perfect tracking needs, ``(n, 3)``.

    ``tau_d = M (nu_d' - a_c) + C(nu_r) nu_r + D(nu_r) nu_r - tau_ext`` with the relative
    velocity ``nu_r = nu_d - R^T V_c`` and ``a_c = [r_d v_c, -r_d u_c, 0] + R^T V_c'``:
    the plant model (:func:`auv_lmpc.vehicle.state_derivative`) solved for the force
    along the reference. Without disturbances ``tau_d = M nu_d' + C(nu_d) nu_d +
    D(nu_d) nu_d``.
    """
    d = disturbances or Disturbances()
    n = sample.t.size
    nu_d, nu_dot = sample.nu_d, sample.nu_d_dot
    nu_r, acc = nu_d.copy(), nu_dot.copy()
    if d.current is not None:
        for k in range(n):
            c, s = np.cos(sample.eta_d[k, 2]), np.sin(sample.eta_d[k, 2])
            vx, vy = np.asarray(d.current(float(sample.t[k])), dtype=float)
            uc, vc = c * vx + s * vy, -s * vx + c * vy
            nu_r[k, :2] -= (uc, vc)
            r = nu_d[k, 2]
            acc[k, :2] -= (r * vc, -r * uc)
            if d.current_rate is not None:
                ax, ay = np.asarray(d.current_rate(float(sample.t[k])), dtype=float)
                acc[k, :2] -= (c * ax + s * ay, -s * ax + c * ay)
    tau = acc @ params.M.T + _coriolis_damping_rows(params, nu_r)
    if d.tau_ext is not None:
        tau -= np.array([np.asarray(d.tau_ext(float(tk)), dtype=float) for tk in sample.t])
    return tau


def _coriolis_damping_rows(params: VehicleParams, nu: np.ndarray) -> np.ndarray:
    """``C(nu) nu + D(nu) nu`` for each row of ``nu`` (one CasADi function of the model,
    mapped over the rows)."""
    sym = ca.SX.sym("nu", 3)
    f = ca.Function("cd", [sym], [coriolis_damping_force(params, sym)])
    if nu.shape[0] == 0:
        return np.zeros((0, 3))
    return np.asarray(f.map(nu.shape[0])(nu.T), dtype=float).T


def thrust_report(
    params: VehicleParams,
    limits: InputLimits,
    sample: ReferenceSample,
    disturbances: Disturbances | None = None,
    margin: float = FEEDBACK_MARGIN,
) -> FeasibilityReport:
    """Exact thrust feasibility of the reference at the times of ``sample``.

    For an underactuated vehicle only the reachable directions (surge and yaw for the
    Otter) are checked: its sway is not controlled (the cascade regulates ``u`` and
    ``r``).
    """
    tau = thrust_demand(params, sample, disturbances)
    rows = independent_rows(params.B)
    frac = demand_fraction(params.B[rows], limits.lower, limits.upper, tau[:, rows])
    names = tuple(("F_u", "F_v", "F_r")[i] for i in rows)
    units = tuple(("N", "N", "N m")[i] for i in rows)
    return FeasibilityReport(sample.t, tau[:, rows], frac, 1.0 - margin, "thrust", names, units)


def kinematic_report(
    sample: ReferenceSample,
    limits: InputLimits,
    sampling_period: float,
    margin: float = FEEDBACK_MARGIN,
) -> FeasibilityReport:
    """The reference's speed, yaw rate and their rates against the kinematic LMPC's
    command limits ``[v, w]`` (magnitude, and per-step change over ``sampling_period``)."""
    step_period = float(sampling_period)
    u, r = sample.nu_d[:, 0], sample.nu_d[:, 2]
    du, dr = sample.nu_d_dot[:, 0], sample.nu_d_dot[:, 2]
    demand = np.column_stack([u, r, du, dr])
    bound = np.concatenate([limits.bound, limits.step / step_period])
    frac = np.max(np.abs(demand) / bound, axis=1)
    return FeasibilityReport(
        sample.t,
        demand,
        frac,
        1.0 - margin,
        "kinematic",
        ("u_d", "r_d", "u_d'", "r_d'"),
        ("m/s", "rad/s", "m/s^2", "rad/s^2"),
    )


def independent_rows(B: np.ndarray) -> list[int]:
    """The first rows of ``B`` that are linearly independent (the reachable force
    directions: all three for a fully actuated vehicle, surge and yaw for the Otter)."""
    rows: list[int] = []
    for i in range(B.shape[0]):
        if np.linalg.matrix_rank(B[[*rows, i]]) == len(rows) + 1:
            rows.append(i)
    return rows


def check_reference(
    scenario: Scenario | str | Path | Mapping[str, Any], reference: Reference | None = None
) -> tuple[FeasibilityReport, ...]:
    """Every feasibility report of ``scenario``'s reference, over ``[0, duration]``.

    ``scenario`` is a :class:`~auv_lmpc.scenario.Scenario` or, as for
    :func:`auv_lmpc.run`, anything :func:`~auv_lmpc.scenario.load_scenario` takes (a
    built-in name, a file path, TOML text, a dict). The kinematic LMPC (on the kinematic
    vehicle or as the cascade's outer loop) is checked against its command limits; a
    thrust-commanding controller, and the cascade's velocity loop, against the thrust box
    (with the scenario's current and external force; the nominal model).

    Examples
    --------
    >>> [r.kind for r in check_reference("case1")]
    ['thrust', 'thrust_rate']
    """
    if isinstance(scenario, str | Path | Mapping):
        from auv_lmpc.scenario import load_scenario

        scenario = load_scenario(scenario)
    ref = reference if reference is not None else scenario.build_reference()
    delta = scenario.controller.sampling_period
    t = np.arange(0.0, scenario.duration + 1e-9, min(CHECK_STEP, delta))
    sample = ref.evaluate(t)
    reports = []
    controller = scenario.controller
    command_limits = getattr(controller, "command_limits", None)
    if callable(command_limits):
        reports.append(kinematic_report(sample, command_limits(), delta))
    if not scenario.is_kinematic:
        from auv_lmpc.feasibility_rate import rate_reports

        params = scenario.vehicle_params
        disturbances = scenario.plant.build(params).disturbances
        limits = scenario.controller_limits()
        reports.append(thrust_report(params, limits, sample, disturbances))
        inner = getattr(controller, "inner", None)
        period = delta / inner.inner_steps if inner is not None else delta
        reports += rate_reports(
            params, limits, ref, t_end=scenario.duration, period=period, disturbances=disturbances
        )
    return tuple(reports)


def reports_key(scenario: Scenario) -> str:
    """Everything :func:`check_reference` reads from ``scenario``, as one string: two
    scenarios with the same key get the same reports (a campaign checks the reference once
    per key, e.g. once for the paired controllers of a draw that share their limits).

    Examples
    --------
    >>> from auv_lmpc.compare import controller_variant
    >>> from auv_lmpc.scenario import load_scenario
    >>> lmpc = load_scenario("case1")
    >>> pid = controller_variant(lmpc, "pid")  # as a campaign pairs its controllers
    >>> moved = lmpc.replace(**{"initial_state.eta": [1.0, 0.0, 0.0]})
    >>> reports_key(lmpc) == reports_key(moved), reports_key(lmpc) == reports_key(pid)
    (True, True)
    >>> reports_key(lmpc) == reports_key(lmpc.replace(**{"plant.current": [0.1, 0.0]}))
    False
    """

    def box(limits: InputLimits) -> list[list[float]]:
        return [limits.lower.tolist(), limits.magnitude.tolist(), limits.step.tolist()]

    controller = scenario.controller
    command_limits = getattr(controller, "command_limits", None)
    inner = getattr(controller, "inner", None)
    data: dict[str, object] = {
        "reference": scenario.reference.model_dump(mode="json"),
        "base_dir": None if scenario.base_dir is None else str(scenario.base_dir),
        "duration": scenario.duration,
        "sampling_period": controller.sampling_period,
        "command_limits": box(command_limits()) if callable(command_limits) else None,
        "kinematic": scenario.is_kinematic,
    }
    if not scenario.is_kinematic:
        data["vehicle"] = scenario.vehicle_params.model_dump(mode="json")
        data["current"] = scenario.plant.current
        data["tau_ext"] = scenario.plant.tau_ext
        data["limits"] = box(scenario.controller_limits())
        data["inner_steps"] = None if inner is None else inner.inner_steps
    return json.dumps(data, sort_keys=True)


def feasibility_summary(reports: tuple[FeasibilityReport, ...]) -> dict[str, object]:
    """``metrics.json`` entries: the peak demand fraction of each check and overall."""
    out: dict[str, object] = {
        "reference_peak_demand_fraction": max(r.peak for r in reports) if reports else None,
        "reference_feasible": all(r.feasible for r in reports),
        "reference_allowed_fraction": 1.0 - FEEDBACK_MARGIN,
    }
    for r in reports:
        out[f"reference_peak_{r.kind}_fraction"] = r.peak
        out[f"reference_peak_{r.kind}_time_s"] = r.t_peak
    return out
