"""Unscented Kalman filter of the vehicle state and its disturbances (``kind = "ukf"``).

The same filter as :class:`~auv_lmpc.estimation.ekf.ExtendedKalmanFilter` — the same
state ``z``, the same model (:func:`~auv_lmpc.estimation.ekf.transition`: the plant's and
the predictor's :func:`~auv_lmpc.vehicle.state_derivative`, RK4 in steps of at most
``max_step``), the same process noise, prior, multirate bookkeeping, chi-square gate and
Joseph update — except for the prediction, which propagates the covariance through the
model instead of through its Jacobian. At every RK4 step:

1. ``2 n + 1`` sigma points ``X_i`` of ``(z, P)`` by the scaled unscented transform
   (Julier 2002; Wan & van der Merwe 2000), :class:`filterpy.kalman.MerweScaledSigmaPoints`
   with ``alpha``, ``beta``, ``kappa`` (``sigma_alpha`` ... of the settings), the square
   root of ``P`` by Cholesky;
2. each point through the step, all at once (the CasADi step mapped over the points);
3. ``z, P`` the weighted mean and covariance of the propagated points plus ``Q h``
   (:func:`filterpy.kalman.unscented_transform`).

With the defaults ``alpha = 1``, ``beta = 2``, ``kappa = 0`` the points lie at
``± sqrt(n)`` standard deviations and every weight is non-negative (``W_0 = 0`` for the
mean, ``2`` for the covariance, ``1 / (2 n)`` for the others), so the predicted ``P`` is a
sum of positive semi-definite terms plus ``Q h``: positive definite by construction, as
the Joseph update keeps it. A small ``alpha`` (1e-3, Wan & van der Merwe's suggestion)
makes the centre weight large and negative; should ``P`` then lose its positive
definiteness in floating point, the square root falls back to the symmetric eigenvalue
decomposition with the negative eigenvalues set to zero, and the step is counted in
:attr:`UnscentedKalmanFilter.repaired`.

The readings are linear in ``z``, so the unscented update equals the Kalman update
exactly (the unscented transform of a linear map is exact): the update is the EKF's.
On a linear model the whole filter is the Kalman filter to rounding
(``tests/estimation_ukf_test.py``).

Examples
--------
>>> from auv_lmpc.vehicle import load_vehicle
>>> from auv_lmpc.estimation.ekf import EKFSettings
>>> from auv_lmpc.estimation.sensors import Measurement
>>> ukf = UnscentedKalmanFilter(load_vehicle("falcon"), EKFSettings())
>>> ukf.reset(0.0, np.zeros(6))
>>> ukf.predict(0.5, np.zeros(4))
>>> ukf.update(Measurement("position", 0.5, np.array([0.1, 0.0]), np.array([0.1, 0.1])))
True
>>> bool(0.0 < ukf.z[0] < 0.1), bool(np.all(np.linalg.eigvalsh(ukf.P) > 0)), ukf.repaired
(True, True, 0)
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
import scipy.linalg
from filterpy.kalman import MerweScaledSigmaPoints, unscented_transform

from auv_lmpc.estimation.ekf import EKFSettings, MultirateKalmanFilter
from auv_lmpc.vehicle import VehicleParams


class UnscentedKalmanFilter(MultirateKalmanFilter):
    """Multirate UKF of the vehicle state, current, force bias and gyro bias.

    Parameters
    ----------
    params
        The vehicle model (the controller's nominal parameters).
    settings
        Noise intensities, prior, gate and the sigma points' ``sigma_alpha``,
        ``sigma_beta``, ``sigma_kappa``.

    Raises
    ------
    ValueError
        If the sigma-point parameters leave ``n + lambda <= 0`` (no real spread), or as
        :class:`~auv_lmpc.estimation.ekf.MultirateKalmanFilter`.

    Attributes
    ----------
    repaired : RK4 steps at which ``P`` was not numerically positive definite and its
        square root was taken from its clipped eigenvalues (0 with the default weights)
    """

    def __init__(self, params: VehicleParams, settings: EKFSettings) -> None:
        self.repaired = 0
        super().__init__(params, settings)
        n = self.nz
        alpha, beta, kappa = settings.sigma_alpha, settings.sigma_beta, settings.sigma_kappa
        spread = alpha**2 * (n + kappa)
        if not (np.isfinite(spread) and spread > 0.0 and np.isfinite(beta)):
            raise ValueError(
                f"sigma_alpha = {alpha!r}, sigma_kappa = {kappa!r}: the sigma points need"
                f" alpha^2 (n + kappa) > 0 (n = {n}); e.g. alpha = 1, kappa = 0"
            )
        self._points = MerweScaledSigmaPoints(
            n, alpha=alpha, beta=beta, kappa=kappa, sqrt_method=self._sqrt
        )

    def _build(self, z: Any, T: Any, h: Any, z_next: Any) -> None:
        step = ca.Function("ukf_transition", [z, T, h], [z_next]).expand()
        self._step = step.map(2 * z.numel() + 1)

    def reset(self, t0: float, state0: np.ndarray) -> None:
        """As :meth:`MultirateKalmanFilter.reset`; also zeroes :attr:`repaired`."""
        super().reset(t0, state0)
        self.repaired = 0

    def _sqrt(self, A: np.ndarray) -> np.ndarray:
        """An upper-triangular ``U`` with ``U^T U = A`` (Cholesky); if ``A`` is not
        numerically positive definite, ``diag(sqrt(max(w, 0))) V^T`` from its eigenvalues."""
        try:
            return np.asarray(scipy.linalg.cholesky(A, lower=False))
        except np.linalg.LinAlgError:
            self.repaired += 1
            w, V = np.linalg.eigh(0.5 * (A + A.T))
            return np.sqrt(np.clip(w, 0.0, None))[:, None] * V.T

    def predict(self, t: float, command: np.ndarray) -> None:
        """Propagate ``z`` and ``P`` to ``t`` with the thrust ``command`` held, by the
        unscented transform at every RK4 step."""
        n, h = self._substeps(t)
        if n == 0:
            return
        Qd = np.diag(self._q * h)
        pts = self._points
        z, P = self.z, self.P
        for _ in range(n):
            X = pts.sigma_points(z, P)
            Y = np.asarray(self._step(X.T, command, h)).T
            z, P = unscented_transform(Y, pts.Wm, pts.Wc, Qd)
            P = 0.5 * (P + P.T)
        self.z = np.asarray(z)
        self.P = P
        self.t = float(t)


__all__ = ["UnscentedKalmanFilter"]
