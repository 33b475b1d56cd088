"""The pure kinematic vehicle of seed eqs. 10–14: a unicycle commanded in velocity.

State ``eta = [x, y, psi]`` (m, m, rad); input ``[u, r]``: the surge speed (m/s) and
yaw rate (rad/s), applied instantly (no dynamics, no sway):

    x' = u cos psi,   y' = u sin psi,   psi' = r.

Select it in a scenario with ``[vehicle] model = "kinematic"``. The input columns of
``trajectory.csv`` are then named ``u`` and ``r`` (the commanded, hence actual, body
velocity; the sway speed of this vehicle is identically zero).
"""

from __future__ import annotations

import numpy as np

KINEMATIC_VEHICLE = "kinematic"
"""The reserved ``[vehicle] model`` name of the unicycle."""


class KinematicPlant:
    """Unicycle driven by ``[u, r]`` (m/s, rad/s), integrated like every plant (DOP853).

    Examples
    --------
    >>> from auv_lmpc.plant import integrate_hold
    >>> x1 = integrate_hold(KinematicPlant(), 0.0, np.zeros(3), np.array([1.0, 0.0]), 2.0)
    >>> [round(float(v), 9) for v in x1]
    [2.0, 0.0, 0.0]
    """

    state_names: tuple[str, ...] = ("x", "y", "psi")
    input_names: tuple[str, ...] = ("u", "r")

    def derivative(self, t: float, state: np.ndarray, command: np.ndarray) -> np.ndarray:
        """``eta_dot = [u cos psi, u sin psi, r]``."""
        psi = float(state[2])
        u, r = float(command[0]), float(command[1])
        return np.array([u * np.cos(psi), u * np.sin(psi), r])

    def generalised_force(self, command: np.ndarray) -> None:
        """The input is a velocity, not a force."""
        return None
