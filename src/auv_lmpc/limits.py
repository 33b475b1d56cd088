"""Actuator limits: magnitude (seed eq. 9d) and per-sample rate (seed eq. 9e)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class InputLimits:
    """Box and slew limits of an input vector, applied per component.

    Parameters
    ----------
    magnitude
        ``|u_i| <= magnitude_i``.
    step
        ``|u_i(k) - u_i(k-1)| <= step_i`` per sampling period (``inf`` for none).

    Examples
    --------
    >>> lim = InputLimits(np.array([500.0]), np.array([200.0]))
    >>> lo, hi = lim.box(np.array([400.0]))
    >>> float(lo[0]), float(hi[0])
    (200.0, 500.0)
    """

    magnitude: np.ndarray
    step: np.ndarray

    def __post_init__(self) -> None:
        mag = np.asarray(self.magnitude, dtype=float).reshape(-1)
        step = np.broadcast_to(np.asarray(self.step, dtype=float), mag.shape).copy()
        if np.any(~np.isfinite(mag)) or np.any(mag <= 0):
            raise ValueError("input magnitude limits must be positive and finite")
        if np.any(np.isnan(step)) or np.any(step <= 0):
            raise ValueError("input step limits must be positive (inf for no limit)")
        object.__setattr__(self, "magnitude", mag)
        object.__setattr__(self, "step", step)

    @property
    def size(self) -> int:
        """Number of input components."""
        return int(self.magnitude.size)

    def box(self, previous: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Admissible interval for the next input given the previous one.

        The intersection of the magnitude box and the rate box around ``previous``;
        it is non-empty whenever ``previous`` itself lies in the magnitude box.
        """
        prev = np.clip(np.asarray(previous, dtype=float), -self.magnitude, self.magnitude)
        lo = np.maximum(-self.magnitude, prev - self.step)
        hi = np.minimum(self.magnitude, prev + self.step)
        return lo, hi

    def project(self, value: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """Clip ``value`` to :meth:`box` ``(previous)``.

        A non-finite component (a law that produced ``nan``) is replaced by the previous
        input, clipped: the result is always admissible. Callers that must record
        clipping compare the result with ``value`` (``nan != anything``, so it counts).
        """
        lo, hi = self.box(previous)
        value = np.asarray(value, dtype=float)
        prev = np.broadcast_to(np.asarray(previous, dtype=float), value.shape)
        return np.clip(np.where(np.isfinite(value), value, prev), lo, hi)

    def clip(
        self, value: np.ndarray, previous: np.ndarray, tol: float = 1e-9
    ) -> tuple[np.ndarray, bool]:
        """:meth:`project` and whether it changed ``value`` by more than ``tol``
        (a non-finite ``value`` always counts as changed).

        Examples
        --------
        >>> lim = InputLimits(np.array([1.0, 1.0]), np.array([0.5, 0.5]))
        >>> u, changed = lim.clip(np.array([0.2, np.nan]), np.zeros(2))
        >>> u.tolist(), changed
        ([0.2, 0.0], True)
        """
        projected = self.project(value, previous)
        changed = not bool(np.all(np.abs(projected - np.asarray(value, dtype=float)) <= tol))
        return projected, changed

    def admissible(self, value: np.ndarray, previous: np.ndarray, tol: float = 1e-9) -> bool:
        """Whether ``value`` satisfies both limits (with absolute tolerance ``tol``)."""
        value = np.asarray(value, dtype=float)
        lo, hi = self.box(previous)
        return bool(
            np.all(np.isfinite(value)) and np.all(value >= lo - tol) and np.all(value <= hi + tol)
        )
