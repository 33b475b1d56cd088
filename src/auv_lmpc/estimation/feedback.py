"""What the controller sees: sensors read the plant, an estimator turns readings into a state.

:class:`SensorFeedback` sits between the plant and the controller in the closed loop
(:func:`auv_lmpc.simulation.simulate`). Over each sampling period the simulator
integrates the plant to every sensor instant and hands the true state to
:meth:`SensorFeedback.measure`; at the next sampling instant
:meth:`SensorFeedback.estimate` processes the readings in time order (predict to the
reading, update) with the thrust held over the period and returns the estimate the
controller acts on.

Two estimators implement :class:`StateEstimator`:

* :class:`~auv_lmpc.estimation.ekf.ExtendedKalmanFilter` (``[estimator] kind = "ekf"``):
  state, current and force bias;
* :class:`LatestReadings` (no ``[estimator]``): each component is the latest reading of
  the sensor that measures it, held — what a controller without a filter sees.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from auv_lmpc.estimation.sensors import Measurement, SensorSuite
from auv_lmpc.vehicle import STATE_NAMES


class StateEstimator(Protocol):
    """An estimator fed with timed readings and the thrust held between them."""

    names: tuple[str, ...]

    def reset(self, t0: float, state0: np.ndarray) -> None:
        """Start at ``t0`` from the prior ``state0``."""
        ...

    def predict(self, t: float, command: np.ndarray) -> None:
        """Advance to ``t`` with ``command`` held."""
        ...

    def update(self, measurement: Measurement) -> bool:
        """Process one reading; ``False`` if it was rejected."""
        ...

    @property
    def state(self) -> np.ndarray:
        """The estimated ``[x, y, psi, u, v, r]``."""
        ...

    @property
    def disturbance(self) -> np.ndarray | None:
        """The estimated ``[V_x, V_y, b_u, b_v, b_r]``, or ``None`` if not estimated."""
        ...

    @property
    def z(self) -> np.ndarray:
        """Every estimated component (``names``)."""
        ...

    @property
    def std(self) -> np.ndarray:
        """Standard deviation of every component (``nan`` where none is kept)."""
        ...

    @property
    def covariance(self) -> np.ndarray | None:
        """The covariance of ``z``, or ``None`` if none is kept."""
        ...


_COMPONENTS = {"position": (0, 1), "heading": (2,), "velocity": (3, 4), "yaw_rate": (5,)}


class LatestReadings:
    """The latest reading of each state component, held (no filter, no disturbance).

    Components no sensor measures keep their initial value. The sensors' biases are not
    removed.

    Examples
    --------
    >>> est = LatestReadings()
    >>> est.reset(0.0, np.zeros(6))
    >>> est.update(Measurement("heading", 0.1, np.array([0.3]), np.array([0.01])))
    True
    >>> est.state.tolist()
    [0.0, 0.0, 0.3, 0.0, 0.0, 0.0]
    """

    names: tuple[str, ...] = STATE_NAMES
    updates = 0
    rejected = 0

    def __init__(self) -> None:
        self._x = np.zeros(6)

    def reset(self, t0: float, state0: np.ndarray) -> None:
        """Start from ``state0``."""
        self._x = np.asarray(state0, dtype=float).copy()
        self.updates = 0

    def predict(self, t: float, command: np.ndarray) -> None:
        """Hold (nothing to propagate)."""

    def update(self, measurement: Measurement) -> bool:
        """Overwrite the components the reading measures."""
        self._x[list(_COMPONENTS[measurement.sensor])] = measurement.value
        self.updates += 1
        return True

    @property
    def state(self) -> np.ndarray:
        """The held readings ``[x, y, psi, u, v, r]``."""
        return self._x.copy()

    @property
    def disturbance(self) -> None:
        """Not estimated."""
        return None

    @property
    def z(self) -> np.ndarray:
        """The held readings."""
        return self._x.copy()

    @property
    def std(self) -> np.ndarray:
        """No covariance is kept."""
        return np.full(6, np.nan)

    @property
    def covariance(self) -> None:
        """No covariance is kept."""
        return None


@dataclass(frozen=True)
class Estimate:
    """The estimator's output at one sampling instant.

    Attributes
    ----------
    state : ``[x, y, psi, u, v, r]`` the controller acts on
    disturbance : ``[V_x, V_y, b_u, b_v, b_r]``, or ``None``
    z : every estimated component
    std : their standard deviations (``nan`` where none is kept)
    covariance : the covariance of ``z``, or ``None``
    """

    state: np.ndarray
    disturbance: np.ndarray | None
    z: np.ndarray
    std: np.ndarray
    covariance: np.ndarray | None = None


class SensorFeedback:
    """Sensors plus an estimator: the measured feedback of one run.

    Parameters
    ----------
    sensors
        The sensors (fresh generators for this run).
    estimator
        What turns the readings into a state.
    """

    def __init__(self, sensors: SensorSuite, estimator: StateEstimator) -> None:
        self.sensors = sensors
        self.estimator = estimator
        self.names = tuple(estimator.names)
        self._pending: list[Measurement] = []

    def times(self, t0: float, t1: float) -> np.ndarray:
        """The sensor instants in ``(t0, t1]``."""
        return self.sensors.times(t0, t1)

    def reset(self, t0: float, state0: np.ndarray) -> None:
        """Start the estimator at ``t0`` (prior: ``state0``, the scenario's initial state)."""
        self.estimator.reset(t0, state0)
        self._pending = []

    def measure(self, t: float, state: np.ndarray) -> None:
        """Take the readings due at ``t`` from the plant's true ``state``."""
        self._pending.extend(self.sensors.measure(t, state))

    def estimate(self, t: float, command: np.ndarray) -> Estimate:
        """Process the pending readings (``command`` held since the last call) up to ``t``."""
        est = self.estimator
        for m in sorted(self._pending, key=lambda m: m.t):
            est.predict(m.t, command)
            est.update(m)
        self._pending = []
        est.predict(t, command)
        return Estimate(est.state, est.disturbance, est.z, est.std, est.covariance)

    def summary(self) -> dict[str, int]:
        """Run-level counts: readings used, rejected by the gate, taken after
        ``max_rejections`` rejections in a row, UKF steps whose covariance needed the
        eigenvalue fallback (0 for the EKF), outliers injected."""
        return {
            "estimator_updates": int(getattr(self.estimator, "updates", 0)),
            "estimator_rejected": int(getattr(self.estimator, "rejected", 0)),
            "estimator_forced": int(getattr(self.estimator, "forced", 0)),
            "estimator_repaired": int(getattr(self.estimator, "repaired", 0)),
            "sensor_outliers": int(self.sensors.outliers),
        }


__all__ = ["Estimate", "LatestReadings", "SensorFeedback", "StateEstimator"]
