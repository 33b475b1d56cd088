"""The 3-DOF horizontal-plane vehicle model (surge, sway, yaw) in Fossen notation.

State ``x = [eta, nu]`` with ``eta = [x, y, psi]`` (earth frame; m, m, rad) and
``nu = [u, v, r]`` (body frame; m/s, m/s, rad/s). The model (seed eqs. 1–4,
Fossen 2011 eqs. 2.19 and 6.1) is

    eta_dot = R(psi) nu
    M nu_r_dot + C(nu_r) nu_r + D(nu_r) nu_r = tau + tau_ext,    tau = B T

with ``nu_r = nu - nu_c`` the velocity relative to an irrotational ocean current of
earth-fixed velocity ``V_c`` (``nu_c = R^T V_c``, Fossen 2011 §10.3). Without current
``nu_r = nu``. Every function here is a pure function of its arguments and works on
NumPy arrays and CasADi symbols, so the plant and the predictor share one model.
"""

from __future__ import annotations

import json
import math
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from auv_lmpc._backend import components, ops_for
from auv_lmpc.cross_flow import CrossFlowDrag, cross_flow_force, cross_flow_matrix
from auv_lmpc.input_files import read_toml

STATE_NAMES = ("x", "y", "psi", "u", "v", "r")
STATE_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")
TAU_NAMES = ("tau_u", "tau_v", "tau_r")

_FROZEN = ConfigDict(frozen=True, extra="forbid")


class VehicleFileError(ValueError):
    """A vehicle file cannot be read (not TOML, or invalid content; the message says why)."""


class RigidBody(BaseModel):
    """Rigid-body inertia: mass ``m`` (kg), yaw inertia ``I_z`` (kg m^2) about the
    body-frame origin, and the centre of gravity ``(x_g, y_g)`` (m) in the body frame.

    The rigid-body inertia matrix follows (Fossen 2011 ch. 7, the horizontal-plane
    manoeuvring model)::

        M_RB = [[m, 0, -m y_g], [0, m, m x_g], [-m y_g, m x_g, I_z]]
    """

    model_config = _FROZEN
    mass: float = Field(gt=0, allow_inf_nan=False)
    inertia_z: float = Field(gt=0, allow_inf_nan=False)
    x_g: float = Field(default=0.0, allow_inf_nan=False)
    y_g: float = Field(default=0.0, allow_inf_nan=False)

    @property
    def matrix(self) -> np.ndarray:
        """``M_RB`` (3x3)."""
        m, xg, yg = self.mass, self.x_g, self.y_g
        return np.array([[m, 0.0, -m * yg], [0.0, m, m * xg], [-m * yg, m * xg, self.inertia_z]])


class AddedMass(BaseModel):
    """Hydrodynamic added mass (Fossen sign convention: the diagonal is negative).

    ``M_A = -[[X_udot, X_vdot, X_rdot], [X_vdot, Y_vdot, Y_rdot], [X_rdot, Y_rdot, N_rdot]]``
    (symmetric, as for an ideal fluid, Fossen 2011 ch. 6: ``N_vdot = Y_rdot``). The
    off-diagonal terms default to zero.
    """

    model_config = _FROZEN
    X_udot: float = Field(le=0, allow_inf_nan=False)
    Y_vdot: float = Field(le=0, allow_inf_nan=False)
    N_rdot: float = Field(le=0, allow_inf_nan=False)
    X_vdot: float = Field(default=0.0, allow_inf_nan=False)
    X_rdot: float = Field(default=0.0, allow_inf_nan=False)
    Y_rdot: float = Field(default=0.0, allow_inf_nan=False)

    @property
    def matrix(self) -> np.ndarray:
        """``M_A`` (3x3, symmetric)."""
        return -np.array(
            [
                [self.X_udot, self.X_vdot, self.X_rdot],
                [self.X_vdot, self.Y_vdot, self.Y_rdot],
                [self.X_rdot, self.Y_rdot, self.N_rdot],
            ]
        )


class LinearDamping(BaseModel):
    """Linear damping ``D_L`` (Fossen 2011 ch. 7, stored with the signs flipped so that the
    diagonal is positive)::

        D_L = [[X_u, X_v, X_r], [Y_u, Y_v, Y_r], [N_u, N_v, N_r]]

    The off-diagonal terms default to zero; the symmetric part of ``D_L`` must be
    positive semi-definite (the damping dissipates energy).
    """

    model_config = _FROZEN
    X_u: float = Field(ge=0, allow_inf_nan=False)
    Y_v: float = Field(ge=0, allow_inf_nan=False)
    N_r: float = Field(ge=0, allow_inf_nan=False)
    X_v: float = Field(default=0.0, allow_inf_nan=False)
    X_r: float = Field(default=0.0, allow_inf_nan=False)
    Y_u: float = Field(default=0.0, allow_inf_nan=False)
    Y_r: float = Field(default=0.0, allow_inf_nan=False)
    N_u: float = Field(default=0.0, allow_inf_nan=False)
    N_v: float = Field(default=0.0, allow_inf_nan=False)

    @property
    def matrix(self) -> np.ndarray:
        """``D_L`` (3x3)."""
        return np.array(
            [
                [self.X_u, self.X_v, self.X_r],
                [self.Y_u, self.Y_v, self.Y_r],
                [self.N_u, self.N_v, self.N_r],
            ]
        )


class QuadraticDamping(BaseModel):
    """Quadratic damping coefficients ``X_u|u|`` etc., stored positive:
    ``D_n(nu) = diag(X_uu |u|, Y_vv |v|, N_rr |r|)``."""

    model_config = _FROZEN
    X_uu: float = Field(ge=0, allow_inf_nan=False)
    Y_vv: float = Field(ge=0, allow_inf_nan=False)
    N_rr: float = Field(ge=0, allow_inf_nan=False)


PerThruster = float | tuple[float, ...]
"""One number for every thruster, or one per thruster."""


class Thrusters(BaseModel):
    """Thruster configuration: ``tau = B T``, the per-thruster limits (N) and lag (s).

    ``thrust_max`` is the forward limit and ``thrust_min`` the reverse one (negative;
    default ``-thrust_max``), each one number or one per thruster: real thrusters push
    less in reverse. ``time_constant`` is an optional first-order thruster lag
    ``T_dot = (T_cmd - T) / time_constant`` of the simulated plant (0: none). ``B`` may
    have rank 2 (an underactuated craft, e.g. two propellers and no sway force).
    """

    model_config = _FROZEN
    B: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]
    thrust_max: PerThruster
    thrust_min: PerThruster | None = None
    time_constant: float = Field(default=0.0, ge=0, allow_inf_nan=False)

    @field_validator("B")
    @classmethod
    def _check_B(cls, B: tuple[tuple[float, ...], ...]) -> tuple[tuple[float, ...], ...]:
        if len({len(row) for row in B}) != 1:
            raise ValueError(
                "B must be 3 rows (F_u, F_v, F_r) of equal length (one column per thruster),"
                f" got rows of lengths {[len(row) for row in B]}"
            )
        arr = np.asarray(B, dtype=float)
        if arr.ndim != 2 or arr.shape[0] != 3 or arr.shape[1] < 2:
            raise ValueError("B must be 3 rows (F_u, F_v, F_r) of equal length >= 2")
        if not np.all(np.isfinite(arr)):
            raise ValueError("B must contain finite numbers")
        if np.linalg.matrix_rank(arr) < 2:
            raise ValueError(
                "B must have row rank 3 (fully actuated) or 2 (underactuated: surge and yaw"
                " reachable), got rank < 2"
            )
        return B

    @model_validator(mode="after")
    def _check_limits(self) -> Thrusters:
        n = len(self.B[0])
        for name in ("thrust_max", "thrust_min"):
            value = getattr(self, name)
            if isinstance(value, tuple) and len(value) != n:
                raise ValueError(
                    f"{name}: one number or {n} (one per column of B), got {len(value)}"
                )
        upper, lower = self.upper, self.lower
        if not np.all(np.isfinite(upper)) or np.any(upper <= 0):
            raise ValueError("thrust_max: forward limits must be positive and finite (N)")
        if not np.all(np.isfinite(lower)) or np.any(lower > 0):
            raise ValueError(
                "thrust_min: reverse limits must be finite and <= 0 (N, e.g. -40.0);"
                " zero thrust must be admissible"
            )
        return self

    @property
    def upper(self) -> np.ndarray:
        """Forward limit per thruster (N)."""
        return np.broadcast_to(np.asarray(self.thrust_max, dtype=float), (len(self.B[0]),)).copy()

    @property
    def lower(self) -> np.ndarray:
        """Reverse limit per thruster (N, <= 0)."""
        if self.thrust_min is None:
            return -self.upper
        return np.broadcast_to(np.asarray(self.thrust_min, dtype=float), (len(self.B[0]),)).copy()


class VehicleParams(BaseModel):
    """Frozen, validated parameters of a 3-DOF vehicle (see ``data/vehicles/falcon.toml``).

    Examples
    --------
    >>> p = load_vehicle("falcon")
    >>> [round(m, 1) for m in p.M_diag]
    [283.6, 593.2, 29.0]
    >>> p.fully_actuated, p.is_diagonal
    (True, True)
    """

    model_config = _FROZEN
    name: str
    source: str = Field(default="", description="where the parameters come from")
    rigid_body: RigidBody
    added_mass: AddedMass
    linear_damping: LinearDamping
    quadratic_damping: QuadraticDamping
    thrusters: Thrusters
    cross_flow_drag: CrossFlowDrag | None = None

    @model_validator(mode="after")
    def _check_physics(self) -> VehicleParams:
        M = self.M
        if np.min(np.linalg.eigvalsh(M)) <= 0:
            raise ValueError(
                "rigid_body / added_mass: the inertia matrix M = M_RB + M_A is not positive"
                " definite; check the off-diagonal added mass and x_g, y_g"
            )
        DL = self.linear_damping.matrix
        if np.min(np.linalg.eigvalsh(0.5 * (DL + DL.T))) < -1e-12:
            raise ValueError(
                "linear_damping: the symmetric part of D_L is not positive semi-definite"
                " (the damping would feed energy in); check the off-diagonal terms"
            )
        return self

    @cached_property
    def M(self) -> np.ndarray:
        """The inertia matrix ``M = M_RB + M_A`` (3x3, symmetric positive definite)."""
        if self.is_diagonal:
            return np.diag(self.M_diag)
        return self.rigid_body.matrix + self.added_mass.matrix

    @property
    def M_diag(self) -> tuple[float, float, float]:
        """The diagonal of ``M``: ``(M_x, M_y, M_psi)`` (kg, kg, kg m^2)."""
        rb, am = self.rigid_body, self.added_mass
        return (rb.mass - am.X_udot, rb.mass - am.Y_vdot, rb.inertia_z - am.N_rdot)

    @cached_property
    def M_inv(self) -> np.ndarray:
        """``M^{-1}``."""
        return np.linalg.inv(self.M)

    @cached_property
    def is_diagonal(self) -> bool:
        """Whether ``M`` and ``D_L`` are diagonal (no surge–sway–yaw coupling)."""
        rb, am, ld = self.rigid_body, self.added_mass, self.linear_damping
        off = (rb.x_g, rb.y_g, am.X_vdot, am.X_rdot, am.Y_rdot)
        off_d = (ld.X_v, ld.X_r, ld.Y_u, ld.Y_r, ld.N_u, ld.N_v)
        return all(v == 0.0 for v in off + off_d)

    @cached_property
    def B(self) -> np.ndarray:
        """Thruster matrix (3 x n_thrusters)."""
        return np.asarray(self.thrusters.B, dtype=float)

    @cached_property
    def fully_actuated(self) -> bool:
        """Whether ``B`` has rank 3 (an independent force in surge, sway and yaw)."""
        return bool(np.linalg.matrix_rank(self.B) == 3)

    @cached_property
    def B_pinv(self) -> np.ndarray:
        """Minimum-norm allocation ``B^+ = B^T (B B^T)^{-1}`` (the least-squares
        pseudo-inverse for an underactuated ``B``)."""
        B = self.B
        if not self.fully_actuated:
            return np.linalg.pinv(B)
        return B.T @ np.linalg.inv(B @ B.T)

    @property
    def quadratic_diagonal(self) -> tuple[float, float, float]:
        """Quadratic damping per axis in pure surge, sway and yaw (N s^2/m^2, N s^2/m^2,
        N m s^2/rad^2): ``X_uu, Y_vv, N_rr`` plus the cross-flow drag's pure-motion
        equivalents (:mod:`auv_lmpc.cross_flow`), for estimates that need one number per
        axis (terminal speeds, step sizes)."""
        qd, cf = self.quadratic_damping, self.cross_flow_drag
        if cf is None:
            return (qd.X_uu, qd.Y_vv, qd.N_rr)
        return (qd.X_uu, qd.Y_vv + cf.pure_sway_coefficient, qd.N_rr + cf.pure_yaw_coefficient)

    @property
    def n_thrusters(self) -> int:
        """Number of thrusters."""
        return self.B.shape[1]

    @property
    def thrust_upper(self) -> np.ndarray:
        """Forward limit per thruster (N)."""
        return self.thrusters.upper

    @property
    def thrust_lower(self) -> np.ndarray:
        """Reverse limit per thruster (N, <= 0)."""
        return self.thrusters.lower

    @property
    def thrust_max(self) -> float:
        """Largest forward limit over the thrusters (N)."""
        return float(np.max(self.thrusters.upper))

    def scaled(self, factor: float) -> VehicleParams:
        """Return a copy with every hydrodynamic coefficient scaled by ``factor``.

        Added mass and damping are scaled; rigid-body inertia and thrusters are kept.
        Used for parametric model mismatch of the plant.
        """
        if not np.isfinite(factor) or factor <= 0:
            raise ValueError("the mismatch factor must be a positive finite number")
        data = self.model_dump()
        for group in ("added_mass", "linear_damping", "quadratic_damping"):
            data[group] = {k: v * factor for k, v in data[group].items()}
        if data.get("cross_flow_drag") is not None:
            data["cross_flow_drag"]["drag_coefficient"] *= factor
        data["name"] = f"{self.name} (hydrodynamics x{factor:g})"
        return VehicleParams.model_validate(data)


BUILTIN_VEHICLES = ("falcon", "bluerov2", "otter")


def load_vehicle(model: str | Path) -> VehicleParams:
    """Load vehicle parameters from a built-in name or a TOML file.

    Parameters
    ----------
    model
        ``"falcon"`` or the path of a vehicle TOML file with the layout of
        ``data/vehicles/falcon.toml``.

    Raises
    ------
    FileNotFoundError
        If ``model`` is neither a built-in name nor an existing file.
    VehicleFileError
        If the file is not valid TOML.
    pydantic.ValidationError
        If the file's content is invalid (the message names the field).
    """
    if str(model) in BUILTIN_VEHICLES:
        raw = (resources.files("auv_lmpc") / "data" / "vehicles" / f"{model}.toml").read_bytes()
    else:
        path = Path(model)
        if not path.is_file():
            raise FileNotFoundError(
                f"vehicle model {str(model)!r} is neither a built-in "
                f"({', '.join(BUILTIN_VEHICLES)}) nor an existing TOML file"
            )
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise VehicleFileError(
                f"vehicle file {str(model)!r}: cannot be read: {exc.strerror or exc}"
            ) from None
    source = f"vehicle file {str(model)!r}"
    data = read_toml(raw, source, VehicleFileError)
    _check_magnitudes(data, source)
    # Strict JSON-mode validation, as for scenario files: ``mass = true`` is not 1 kg and
    # ``mass = "116"`` is not a number.
    return VehicleParams.model_validate_json(json.dumps(data, default=str), strict=True)


MAX_VEHICLE_NUMBER = 1e12
"""Largest accepted magnitude of a vehicle file's number (SI units): a plausibility bound
above any marine vehicle's mass, inertia or damping, with which the model's products stay
finite."""


def _check_magnitudes(data: Any, source: str, path: str = "") -> None:
    """Raise :class:`VehicleFileError` naming the first number beyond
    :data:`MAX_VEHICLE_NUMBER`."""
    if isinstance(data, dict):
        for key, value in data.items():
            _check_magnitudes(value, source, f"{path}.{key}" if path else str(key))
    elif isinstance(data, list):
        for i, value in enumerate(data):
            _check_magnitudes(value, source, f"{path}.{i}")
    elif isinstance(data, int | float) and not isinstance(data, bool):
        finite = not isinstance(data, float) or math.isfinite(data)  # nan: pydantic says so
        if finite and abs(data) > MAX_VEHICLE_NUMBER:
            raise VehicleFileError(
                f"{source}: {path} = {data:g} is not a plausible vehicle parameter (at most"
                f" {MAX_VEHICLE_NUMBER:g} in magnitude, SI units)"
            )


# --------------------------------------------------------------------------- model terms


def rotation(psi: Any) -> Any:
    """Rotation ``R(psi)`` from body to earth frame (seed eq. 2), as a 3x3 nested list."""
    o = ops_for(psi)
    c, s = o.cos(psi), o.sin(psi)
    return [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]


def _momentum(params: VehicleParams, nu: Any) -> tuple[Any, Any]:
    """The surge and sway components ``(a_x, a_y)`` of the linear momentum ``M nu``.

    For a diagonal ``M`` these are ``(M_x u, M_y v)``; coupling terms are added only
    where ``M`` has them (so a diagonal vehicle's expressions keep their exact form).
    """
    u, v, r = components(nu, 3)
    Mx, My, _ = params.M_diag
    a_x, a_y = Mx * u, My * v
    if not params.is_diagonal:
        M = params.M
        if M[0, 1] != 0.0 or M[0, 2] != 0.0:
            a_x = a_x + M[0, 1] * v + M[0, 2] * r
        if M[1, 0] != 0.0 or M[1, 2] != 0.0:
            a_y = a_y + M[1, 0] * u + M[1, 2] * r
    return a_x, a_y


def coriolis(params: VehicleParams, nu: Any) -> Any:
    """Coriolis–centripetal matrix ``C(nu)`` (rigid body + added mass), 3x3 (NumPy or
    CasADi, like ``nu``).

    Derived from the inertia matrix so that it is skew-symmetric (Fossen 2011 Thm. 3.2,
    the 3-DOF reduction of his ``m2c``): with ``(a_x, a_y)`` the surge and sway
    components of ``M nu``, ``C = [[0, 0, -a_y], [0, 0, a_x], [a_y, -a_x, 0]]``.
    """
    o = ops_for(nu)
    a_x, a_y = _momentum(params, nu)
    return o.matrix([[0.0, 0.0, -a_y], [0.0, 0.0, a_x], [a_y, -a_x, 0.0]])


def damping(params: VehicleParams, nu: Any) -> Any:
    """Damping matrix ``D(nu) = D_L + diag(X_u|u| |u|, Y_v|v| |v|, N_r|r| |r|) + D_cf(nu)``
    (positive), 3x3 (NumPy or CasADi, like ``nu``); ``D_cf`` is the sway–yaw block of the
    cross-flow drag, if the vehicle has one (:mod:`auv_lmpc.cross_flow`)."""
    o = ops_for(nu)
    u, v, r = components(nu, 3)
    ld, qd = params.linear_damping, params.quadratic_damping
    d = [ld.X_u + qd.X_uu * o.fabs(u), ld.Y_v + qd.Y_vv * o.fabs(v), ld.N_r + qd.N_rr * o.fabs(r)]
    d_vr, d_rv = ld.Y_r, ld.N_v
    if params.cross_flow_drag is not None:
        cf = cross_flow_matrix(params.cross_flow_drag, v, r, o.fabs)
        d[1], d[2] = d[1] + cf[0][0], d[2] + cf[1][1]
        d_vr, d_rv = d_vr + cf[0][1], d_rv + cf[1][0]
    return o.matrix([[d[0], ld.X_v, ld.X_r], [ld.Y_u, d[1], d_vr], [ld.N_u, d_rv, d[2]]])


def coriolis_damping_force(params: VehicleParams, nu: Any) -> Any:
    """``C(nu) nu + D(nu) nu`` as a 3-vector (NumPy or CasADi)."""
    o = ops_for(nu)
    Mx, My, _ = params.M_diag
    ld, qd = params.linear_damping, params.quadratic_damping
    u, v, r = components(nu, 3)
    f = [
        -My * v * r + (ld.X_u + qd.X_uu * o.fabs(u)) * u,
        Mx * u * r + (ld.Y_v + qd.Y_vv * o.fabs(v)) * v,
        (My - Mx) * u * v + (ld.N_r + qd.N_rr * o.fabs(r)) * r,
    ]
    if not params.is_diagonal:
        # C(nu) nu = [-a_y r, a_x r, u a_y - v a_x]: the coupling parts of (a_x, a_y),
        # then the off-diagonal linear damping.
        a_x, a_y = _momentum(params, nu)
        dx, dy = a_x - Mx * u, a_y - My * v
        f[0] = f[0] - dy * r + ld.X_v * v + ld.X_r * r
        f[1] = f[1] + dx * r + ld.Y_u * u + ld.Y_r * r
        f[2] = f[2] + u * dy - v * dx + ld.N_u * u + ld.N_v * v
    if params.cross_flow_drag is not None:
        f_v, f_r = cross_flow_force(params.cross_flow_drag, v, r, o.fabs)
        f[1], f[2] = f[1] + f_v, f[2] + f_r
    return o.stack(f)


def thrust_to_tau(params: VehicleParams, T: Any) -> Any:
    """Generalised force ``tau = B T`` (N, N, N m) from thrusts ``T`` (N)."""
    if ops_for(T).is_symbolic:
        return params.B @ T
    return params.B @ np.asarray(T, dtype=float)


def state_derivative(
    params: VehicleParams,
    state: Any,
    tau: Any,
    current: Any = None,
    tau_ext: Any = None,
) -> Any:
    """Right-hand side ``x_dot = f(x, tau)`` of seed eq. 4, optionally with disturbances.

    Parameters
    ----------
    params
        Vehicle parameters.
    state
        ``[x, y, psi, u, v, r]`` (NumPy array or CasADi column).
    tau
        ``[F_u, F_v, F_r]`` body-frame thruster force (N, N, N m).
    current
        Earth-fixed ocean current velocity ``[V_x, V_y]`` (m/s), irrotational; ``None``
        for still water.
    tau_ext
        Additional body-frame force ``[F_u, F_v, F_r]``; ``None`` for none.

    Returns
    -------
    The time derivative of ``state`` (same backend as the inputs).

    Examples
    --------
    >>> import numpy as np
    >>> p = load_vehicle("falcon")
    >>> xdot = state_derivative(p, np.zeros(6), np.array([283.6, 0.0, 0.0]))
    >>> float(xdot[3])  # u_dot = F_u / M_x at rest
    1.0
    """
    o = ops_for(state, tau)
    x, y, psi, u, v, r = components(state, 6)
    Fu, Fv, Fr = components(tau, 3)
    if tau_ext is not None:
        ex = components(tau_ext, 3)
        Fu, Fv, Fr = Fu + ex[0], Fv + ex[1], Fr + ex[2]
    c, s = o.cos(psi), o.sin(psi)
    if current is None:
        uc = vc = 0.0
        ur, vr = u, v
    else:
        Vx, Vy = components(current, 2)
        uc, vc = c * Vx + s * Vy, -s * Vx + c * Vy
        ur, vr = u - uc, v - vc
    Mx, My, Mpsi = params.M_diag
    cd = coriolis_damping_force(params, o.stack([ur, vr, r]))
    cd_u, cd_v, cd_r = components(cd, 3)
    if params.is_diagonal:
        acc = [(Fu - cd_u) / Mx, (Fv - cd_v) / My, (Fr - cd_r) / Mpsi]
    else:
        Mi = params.M_inv
        g = [Fu - cd_u, Fv - cd_v, Fr - cd_r]
        acc = [Mi[i, 0] * g[0] + Mi[i, 1] * g[1] + Mi[i, 2] * g[2] for i in range(3)]
    # nu = nu_r + nu_c; for a constant earth-fixed current, nu_c_dot = [r v_c, -r u_c, 0].
    return o.stack(
        [
            c * u - s * v,
            s * u + c * v,
            r,
            acc[0] + r * vc,
            acc[1] - r * uc,
            acc[2],
        ]
    )


def disturbance_force(params: VehicleParams, state: Any, current: Any, tau_ext: Any) -> Any:
    """The generalised force ``w`` by which a current and an external force change
    ``M nu_dot`` at ``state``: ``M (f(x, tau; V_c, tau_ext) - f(x, tau))[nu]``.

    ``state_derivative`` is affine in ``tau`` with the same ``M``, so ``w`` does not
    depend on ``tau``: a law that applies ``tau - w`` gives the disturbed vehicle the
    nominal acceleration. Works on NumPy arrays and CasADi symbols.

    Examples
    --------
    >>> import numpy as np
    >>> p = load_vehicle("falcon")
    >>> w = disturbance_force(p, np.zeros(6), [0.0, 0.0], [10.0, -5.0, 1.0])
    >>> [round(float(v), 9) for v in w]
    [10.0, -5.0, 1.0]
    """
    o = ops_for(state, current, tau_ext)
    zero = o.stack([0.0, 0.0, 0.0])
    disturbed = components(state_derivative(params, state, zero, current, tau_ext), 6)
    nominal = components(state_derivative(params, state, zero), 6)
    diff = [disturbed[3 + i] - nominal[3 + i] for i in range(3)]
    if not params.is_diagonal:
        M = params.M
        return o.stack(
            [M[i, 0] * diff[0] + M[i, 1] * diff[1] + M[i, 2] * diff[2] for i in range(3)]
        )
    Md = params.M_diag
    return o.stack([Md[i] * diff[i] for i in range(3)])


def kinetic_energy(params: VehicleParams, nu: Any) -> float:
    """Kinetic energy ``1/2 nu^T M nu`` (J) of the body-frame velocity."""
    nu = np.asarray(nu, dtype=float)
    return 0.5 * float(nu @ (params.M @ nu))
