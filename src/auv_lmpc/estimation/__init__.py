"""Navigation sensors and state/disturbance estimation for measured-feedback control.

Data flow in the closed loop::

    plant (true x)  ──►  sensors (position, heading, velocity, yaw rate; own rates,
          ▲              noise, bias, dropouts)
          │                    │ timed readings
          │                    ▼
          │              estimator: EKF or UKF on [x, V_c, b, b_g]  (or the latest readings)
          │                    │ x̂, d̂ = [V̂_c, b̂]
          │                    ▼
          └── thrust T ◄─ controller (offset-free: predicts and compensates with d̂)

* :mod:`~auv_lmpc.estimation.sensors`: the ``[sensors]`` section and the seeded readings;
* :mod:`~auv_lmpc.estimation.ekf`: the multirate EKF (CasADi Jacobians, chi-square gate,
  Joseph update);
* :mod:`~auv_lmpc.estimation.ukf`: the same filter with the prediction by sigma points;
* :mod:`~auv_lmpc.estimation.feedback`: sensors + estimator as the loop's feedback;
* :mod:`~auv_lmpc.estimation.config`: the ``[estimator]`` section.
"""

from auv_lmpc.estimation.config import EstimatorConfig, build_feedback
from auv_lmpc.estimation.ekf import (
    DISTURBANCE_NAMES,
    EKF_NAMES,
    EKFSettings,
    ExtendedKalmanFilter,
)
from auv_lmpc.estimation.feedback import Estimate, LatestReadings, SensorFeedback
from auv_lmpc.estimation.sensors import (
    HeadingSensor,
    Measurement,
    PositionSensor,
    SensorsConfig,
    SensorSuite,
    VelocitySensor,
    YawRateSensor,
)
from auv_lmpc.estimation.ukf import UnscentedKalmanFilter

__all__ = [
    "DISTURBANCE_NAMES",
    "EKF_NAMES",
    "EKFSettings",
    "Estimate",
    "EstimatorConfig",
    "ExtendedKalmanFilter",
    "HeadingSensor",
    "LatestReadings",
    "Measurement",
    "PositionSensor",
    "SensorFeedback",
    "SensorSuite",
    "SensorsConfig",
    "UnscentedKalmanFilter",
    "VelocitySensor",
    "YawRateSensor",
    "build_feedback",
]
