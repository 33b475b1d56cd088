"""Fixed-step integrators for the predictor (separate from the models they integrate)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def rk4_step(f: Callable[[Any, Any], Any], x: Any, u: Any, h: float, substeps: int = 1) -> Any:
    """Classical fourth-order Runge–Kutta over ``h`` with ``u`` held constant.

    Works on NumPy arrays and CasADi symbols. ``substeps`` splits ``h`` evenly.

    Examples
    --------
    >>> import numpy as np
    >>> x1 = rk4_step(lambda x, u: -x, np.array([1.0]), None, 0.1)
    >>> bool(abs(x1[0] - np.exp(-0.1)) < 1e-6)
    True
    """
    dt = h / substeps
    for _ in range(substeps):
        k1 = f(x, u)
        k2 = f(x + dt / 2 * k1, u)
        k3 = f(x + dt / 2 * k2, u)
        k4 = f(x + dt * k3, u)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x
