"""Extended Kalman filter of the vehicle state and its disturbances.

The filter's state augments the vehicle state with what the controller needs to remove
an offset (Pannocchia & Rawlings 2003; Maeder, Borrelli & Morari 2009)::

    z = [x, y, psi, u, v, r,  V_x, V_y,  b_u, b_v, b_r,  b_g]

* ``V_c = [V_x, V_y]``: an earth-fixed, irrotational current (m/s), entering through the
  relative velocity ``nu_r = nu - R^T V_c`` (Fossen 2011 §10.3);
* ``b = [b_u, b_v, b_r]``: a body-frame force bias (N, N, N m), added to ``tau``: it
  absorbs model error (added mass, damping) and unmodelled forces;
* ``b_g``: the gyro's bias (rad/s), seen only by the yaw-rate sensor;
* with ``current_model = "integrated-random-walk"``, also ``a_c = dV_c/dt = [a_x, a_y]``
  (m/s^2), appended as ``z[12:14]``; with ``"harmonic"``, ``a_c`` and the current's mean
  ``V_m = [V_mx, V_my]`` (m/s), appended as ``z[12:14]`` and ``z[14:16]``.

The vehicle part follows **the same model function** as the plant and the predictor,
:func:`auv_lmpc.vehicle.state_derivative` with ``current = V_c`` and ``tau_ext = b``; the
biases are random walks. The current is either a random walk (``V_c' = w``, the default)
or an integrated random walk (``V_c' = a_c + w``, ``a_c' = w_a``: a current that drifts at
a rate that itself changes slowly), or a harmonic current of a known period ``P``
(``V_c' = a_c + w``, ``a_c' = -(2 pi / P)^2 (V_c - V_m) + w_a``, ``V_m' = w_m``: a mean
current plus an oscillation of that period, as a tidal, inertial or internal-wave current,
whose phase and amplitude are estimated); with a rate state the
vehicle part also carries the term ``R^T a_c`` of ``nu' `` that an accelerating current
adds (the plant's :class:`~auv_lmpc.plant.Disturbances` ``current_rate``), so the filter's
model is the plant's model. The model is integrated with RK4 (steps of at most
``max_step``) and its Jacobian ``dF/dz`` is built once by CasADi's automatic
differentiation and expanded to one scalar graph. The readings are linear in ``z``
(the heading's innovation is wrapped), so the update needs no Jacobian.

Each reading is processed at its own instant (multirate): predict to it, gate it, update.
The gate rejects a reading whose normalised innovation squared
``y^T S^-1 y`` exceeds the ``gate_probability`` quantile of ``chi^2(m)``; after
``max_rejections`` consecutive rejections of one sensor its next reading is taken anyway
(counted in ``forced``), so a filter whose covariance became too small re-locks instead
of ignoring that sensor for ever. The covariance
update is Joseph's form ``P = (I - K H) P (I - K H)^T + K R K^T``, symmetrised, so ``P``
stays symmetric positive definite in floating point (Bar-Shalom, Li & Kirubarajan 2001
§5.2.3).

Examples
--------
>>> from auv_lmpc.vehicle import load_vehicle
>>> from auv_lmpc.estimation.sensors import Measurement
>>> ekf = ExtendedKalmanFilter(load_vehicle("falcon"), EKFSettings())
>>> ekf.reset(0.0, np.zeros(6))
>>> ekf.predict(0.5, np.zeros(4))
>>> ekf.update(Measurement("position", 0.5, np.array([0.1, 0.0]), np.array([0.1, 0.1])))
True
>>> bool(0.0 < ekf.z[0] < 0.1), bool(np.all(np.linalg.eigvalsh(ekf.P) > 0))
(True, True)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np
from scipy.stats import chi2

from auv_lmpc.estimation.sensors import Measurement
from auv_lmpc.integrators import rk4_step
from auv_lmpc.vehicle import STATE_NAMES, VehicleParams, state_derivative

DISTURBANCE_NAMES = ("Vc_x", "Vc_y", "b_u", "b_v", "b_r")
"""The disturbance the offset-free controllers take: current (m/s) and force bias."""
EKF_NAMES = (*STATE_NAMES, *DISTURBANCE_NAMES, "b_g")
"""The components of the EKF's state ``z``."""
NZ = len(EKF_NAMES)
CURRENT_RATE_NAMES = ("Vc_rate_x", "Vc_rate_y")
"""The current's rate ``a_c`` (m/s^2): estimated by the integrated-random-walk and the
harmonic model."""
CURRENT_MEAN_NAMES = ("Vc_mean_x", "Vc_mean_y")
"""The harmonic current's mean ``V_m`` (m/s)."""
CurrentModel = Literal["random-walk", "integrated-random-walk", "harmonic"]

_ROWS = {"position": (0, 1), "heading": (2,), "velocity": (3, 4), "yaw_rate": (5,)}
"""The state components each sensor reads (the yaw-rate reading also carries ``b_g``)."""


@dataclass(frozen=True)
class EKFSettings:
    """Tuning of the filter (the ``[estimator]`` section fills it in).

    Attributes
    ----------
    acceleration_std : white acceleration noise on ``[u, v, r]`` (m/s^2, m/s^2, rad/s^2
        per sqrt(Hz)): the model's error between readings
    current_model : ``"random-walk"`` (``V_c' = w``), ``"integrated-random-walk"``
        (``V_c' = a_c + w``, ``a_c' = w_a``; two more states) or ``"harmonic"``
        (``a_c' = -(2 pi / current_period)^2 (V_c - V_m) + w_a``, ``V_m' = w_m``; four more)
    current_period : the harmonic current's period (s; harmonic only)
    current_mean_rate_std : intensity of ``w_m`` on each component of ``V_m`` (m/s per
        sqrt(s); harmonic only)
    current_rate_std : intensity of ``w``, the white noise on each current component's
        rate (m/s per sqrt(s))
    current_jerk_std : intensity of ``w_a`` on each component of ``a_c`` (m/s^2 per
        sqrt(s); integrated random walk and harmonic)
    current_rate_initial_std : prior standard deviation of ``a_c`` (m/s^2; integrated
        random walk and harmonic; ``V_m``'s prior is that of ``V_c``)
    force_bias_rate_std : random-walk intensity of ``b`` (N, N, N m per sqrt(s))
    gyro_bias_rate_std : random-walk intensity of ``b_g`` (rad/s per sqrt(s))
    initial_std : prior standard deviation of each component of ``z``
    gate_probability : the chi-square gate's quantile (a reading whose normalised
        innovation squared exceeds it is rejected)
    max_rejections : consecutive rejections of one sensor after which its next reading is
        accepted regardless of the gate
    max_step : longest RK4 step of the prediction (s)
    initial_mean : the prior mean of every component of ``z`` (:attr:`names`), or ``None``:
        the initial state handed to :meth:`ExtendedKalmanFilter.reset`, every disturbance
        zero (the NEES Monte-Carlo draws it around the truth,
        :func:`auv_lmpc.estimation.consistency.drawn_prior`)
    sigma_alpha, sigma_beta, sigma_kappa : the scaled unscented transform's parameters
        (UKF only, :mod:`auv_lmpc.estimation.ukf`): spread ``alpha``, prior-knowledge
        ``beta`` (2 for a Gaussian), secondary scaling ``kappa``; the defaults give the
        sigma points non-negative weights
    """

    acceleration_std: tuple[float, float, float] = (0.05, 0.05, 0.05)
    current_model: CurrentModel = "random-walk"
    current_period: float = 0.0
    current_mean_rate_std: float = 1e-3
    current_rate_std: float = 0.01
    current_jerk_std: float = 1e-3
    current_rate_initial_std: float = 0.01
    force_bias_rate_std: tuple[float, float, float] = (10.0, 10.0, 2.5)
    gyro_bias_rate_std: float = 1e-5
    initial_std: tuple[float, ...] = (
        0.5, 0.5, 0.1, 0.1, 0.1, 0.05, 0.3, 0.3, 50.0, 50.0, 10.0, 0.005
    )  # fmt: skip
    gate_probability: float = 0.9999
    max_rejections: int = 5
    max_step: float = 0.05
    initial_mean: tuple[float, ...] | None = None
    sigma_alpha: float = 1.0
    sigma_beta: float = 2.0
    sigma_kappa: float = 0.0

    @property
    def names(self) -> tuple[str, ...]:
        """The components of ``z`` under this current model."""
        if self.current_model == "integrated-random-walk":
            return (*EKF_NAMES, *CURRENT_RATE_NAMES)
        if self.current_model == "harmonic":
            return (*EKF_NAMES, *CURRENT_RATE_NAMES, *CURRENT_MEAN_NAMES)
        return EKF_NAMES

    def process_intensity(self) -> np.ndarray:
        """Diagonal of the continuous process-noise intensity ``Q_c`` (per second)."""
        q = np.zeros(len(self.names))
        q[0:3] = 1e-12  # kinematics are exact; a floor keeps Q_d positive definite
        q[3:6] = np.square(self.acceleration_std)
        q[6:8] = self.current_rate_std**2
        q[8:11] = np.square(self.force_bias_rate_std)
        q[11] = self.gyro_bias_rate_std**2
        q[12:14] = self.current_jerk_std**2
        q[14:16] = self.current_mean_rate_std**2
        return q

    def prior_std(self) -> np.ndarray:
        """Prior standard deviation of every component of ``z``."""
        extra = [self.current_rate_initial_std] * min(2, len(self.names) - NZ)
        if self.current_model == "harmonic":
            extra += list(self.initial_std[6:8])
        return np.array([*self.initial_std, *extra], dtype=float)


def transition(params: VehicleParams, settings: EKFSettings) -> tuple[Any, Any, Any, Any]:
    """The filter's model, one RK4 step: symbols ``z``, ``T``, ``h`` and ``z_next(z, T, h)``.

    The vehicle part is :func:`auv_lmpc.vehicle.state_derivative` (the plant's and the
    predictor's model) with ``current = V_c`` and ``tau_ext = b``; the disturbances follow
    ``settings.current_model``. The EKF and the UKF build their functions from it.

    Raises
    ------
    ValueError
        If the harmonic model has no positive ``current_period``.
    """
    nz = len(settings.names)
    z = ca.SX.sym("z", nz)
    T = ca.SX.sym("T", params.n_thrusters)
    h: Any = ca.SX.sym("h")
    B = ca.DM(params.B)
    drifting = nz > NZ
    harmonic = settings.current_model == "harmonic"
    if harmonic and not (np.isfinite(settings.current_period) and settings.current_period > 0):
        raise ValueError(
            "current_model = 'harmonic' needs current_period > 0 s (the oscillation's"
            f" period), got {settings.current_period!r}"
        )
    omega2 = (2.0 * np.pi / settings.current_period) ** 2 if harmonic else 0.0

    def f(zz: ca.SX, TT: ca.SX) -> ca.SX:
        xdot = state_derivative(params, zz[0:6], B @ TT, current=zz[6:8], tau_ext=zz[8:11])
        if not drifting:
            return ca.vertcat(xdot, ca.SX.zeros(nz - 6))
        # nu = nu_r + R^T V_c: an accelerating current adds R^T a_c to nu' (as the plant).
        a = zz[12:14]
        c, s = ca.cos(zz[2]), ca.sin(zz[2])
        xdot = xdot + ca.vertcat(0, 0, 0, c * a[0] + s * a[1], -s * a[0] + c * a[1], 0)
        if not harmonic:
            return ca.vertcat(xdot, a, ca.SX.zeros(nz - 8))
        a_dot = -omega2 * (zz[6:8] - zz[14:16])
        return ca.vertcat(xdot, a, ca.SX.zeros(4), a_dot, ca.SX.zeros(2))

    return z, T, h, rk4_step(f, z, T, h)


class MultirateKalmanFilter:
    """What the EKF and the UKF share: the state ``z``, the prior, the process noise, the
    multirate bookkeeping, the chi-square gate and the update.

    The readings are linear in ``z`` (:data:`_ROWS`), so the update is the Kalman update
    for both filters: the unscented transform of a linear map is exact (Julier & Uhlmann
    2004), so the UKF's sigma-point update would give the same gain and covariance.
    Subclasses build their transition from :func:`transition` and implement
    :meth:`predict`.

    Parameters
    ----------
    params
        The vehicle model (the controller's nominal parameters).
    settings
        Noise intensities, prior and gate.
    """

    def __init__(self, params: VehicleParams, settings: EKFSettings) -> None:
        self.params = params
        self.settings = settings
        self.names: tuple[str, ...] = settings.names
        nz = self.nz = len(self.names)
        mean = settings.initial_mean
        if mean is not None and (len(mean) != nz or not np.all(np.isfinite(mean))):
            raise ValueError(
                f"initial_mean: needs {nz} finite entries ({', '.join(self.names)}),"
                f" got {list(mean)!r}"
            )
        self._build(*transition(params, settings))
        self._q = settings.process_intensity()
        self._gate = {m: float(chi2.ppf(settings.gate_probability, m)) for m in (1, 2)}
        self.z = np.zeros(nz)
        self.P = np.diag(np.square(settings.prior_std()))
        self.t = 0.0
        self.updates = 0
        self.rejected = 0
        self.forced = 0
        self._streak: dict[str, int] = {}

    def _build(self, z: Any, T: Any, h: Any, z_next: Any) -> None:
        """Build the transition's numerical functions (subclasses)."""
        raise NotImplementedError

    def predict(self, t: float, command: np.ndarray) -> None:
        """Propagate ``z`` and ``P`` to ``t`` with the thrust ``command`` held (subclasses)."""
        raise NotImplementedError

    def _substeps(self, t: float) -> tuple[int, float]:
        """The number and length of the RK4 steps from :attr:`t` to ``t`` (0 if none)."""
        span = float(t) - self.t
        if span <= 0.0:
            return 0, 0.0
        n = max(1, int(np.ceil(span / self.settings.max_step - 1e-9)))
        return n, span / n

    def reset(self, t0: float, state0: np.ndarray) -> None:
        """Start at ``t0`` from the prior ``z = [state0, 0, ..., 0]`` (or
        ``settings.initial_mean`` when given), ``P = diag(prior_std^2)``."""
        self.z = np.zeros(self.nz)
        self.z[0:6] = np.asarray(state0, dtype=float)
        if self.settings.initial_mean is not None:
            self.z = np.array(self.settings.initial_mean, dtype=float)
        self.P = np.diag(np.square(self.settings.prior_std()))
        self.t = float(t0)
        self.updates = 0
        self.rejected = 0
        self.forced = 0
        self._streak = {}

    def update(self, measurement: Measurement) -> bool:
        """Process one reading taken at the filter's current time; ``False`` if gated out."""
        rows = _ROWS[measurement.sensor]
        m = len(rows)
        H = np.zeros((m, self.nz))
        for i, row in enumerate(rows):
            H[i, row] = 1.0
        if measurement.sensor == "yaw_rate":
            H[0, 11] = 1.0
        y = np.asarray(measurement.value, dtype=float) - H @ self.z
        if measurement.sensor == "heading":
            y = np.pi - np.mod(np.pi - y, 2.0 * np.pi)
        R = np.diag(np.square(measurement.std))
        PHt = self.P @ H.T
        S = H @ PHt + R
        nis = float(y @ np.linalg.solve(S, y))
        streak = self._streak.get(measurement.sensor, 0)
        if nis > self._gate[m]:
            if streak < self.settings.max_rejections:
                self._streak[measurement.sensor] = streak + 1
                self.rejected += 1
                return False
            self.forced += 1
        self._streak[measurement.sensor] = 0
        K = np.linalg.solve(S, PHt.T).T
        self.z = self.z + K @ y
        I_KH = np.eye(self.nz) - K @ H
        P = I_KH @ self.P @ I_KH.T + K @ R @ K.T
        self.P = 0.5 * (P + P.T)
        self.updates += 1
        return True

    @property
    def state(self) -> np.ndarray:
        """The estimated vehicle state ``[x, y, psi, u, v, r]``."""
        return self.z[0:6].copy()

    @property
    def disturbance(self) -> np.ndarray:
        """The estimated ``[V_x, V_y, b_u, b_v, b_r]``."""
        return self.z[6:11].copy()

    @property
    def covariance(self) -> np.ndarray:
        """The covariance ``P`` of ``z`` (a copy)."""
        return self.P.copy()

    @property
    def std(self) -> np.ndarray:
        """Standard deviations ``sqrt(diag(P))`` of every component of ``z``."""
        return np.sqrt(np.diag(self.P))


class ExtendedKalmanFilter(MultirateKalmanFilter):
    """Multirate EKF of the vehicle state, current, force bias and gyro bias.

    Parameters
    ----------
    params
        The vehicle model (the controller's nominal parameters).
    settings
        Noise intensities, prior and gate.
    """

    def _build(self, z: Any, T: Any, h: Any, z_next: Any) -> None:
        self._step = ca.Function(
            "ekf_transition", [z, T, h], [z_next, ca.jacobian(z_next, z)]
        ).expand()

    def predict(self, t: float, command: np.ndarray) -> None:
        """Propagate ``z`` and ``P`` to ``t`` with the thrust ``command`` held."""
        n, h = self._substeps(t)
        if n == 0:
            return
        Qd = np.diag(self._q * h)
        z, P = self.z, self.P
        for _ in range(n):
            z_next, A = self._step(z, command, h)
            z = np.asarray(z_next).reshape(-1)
            A = np.asarray(A)
            P = A @ P @ A.T + Qd
        self.z = z
        self.P = 0.5 * (P + P.T)
        self.t = float(t)


__all__ = [
    "CURRENT_MEAN_NAMES",
    "CURRENT_RATE_NAMES",
    "DISTURBANCE_NAMES",
    "EKF_NAMES",
    "EKFSettings",
    "ExtendedKalmanFilter",
    "MultirateKalmanFilter",
    "transition",
]
