"""Actuator limits: magnitude (seed eq. 9d) and per-sample rate (seed eq. 9e)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class InputLimits:
    """Box and slew limits of an input vector, applied per component.

    Parameters
    ----------
    magnitude
        Upper limit ``u_i <= magnitude_i`` (and ``|u_i| <= magnitude_i`` when ``lower``
        is not given).
    step
        ``|u_i(k) - u_i(k-1)| <= step_i`` per sampling period (``inf`` for none).
    lower
        Lower limit ``u_i >= lower_i`` (``<= 0``; a thruster's reverse limit, which is
        often smaller in size than its forward one); default ``-magnitude``.

    Examples
    --------
    >>> lim = InputLimits(np.array([500.0]), np.array([200.0]))
    >>> lo, hi = lim.box(np.array([400.0]))
    >>> float(lo[0]), float(hi[0])
    (200.0, 500.0)
    >>> asym = InputLimits(np.array([50.0]), np.array([100.0]), lower=np.array([-40.0]))
    >>> [float(v) for v in asym.project(np.array([-90.0]), np.zeros(1))]
    [-40.0]
    """

    magnitude: np.ndarray
    step: np.ndarray
    lower: np.ndarray = field(default=None)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        mag = np.asarray(self.magnitude, dtype=float).reshape(-1)
        step = np.broadcast_to(np.asarray(self.step, dtype=float), mag.shape).copy()
        if np.any(~np.isfinite(mag)) or np.any(mag <= 0):
            raise ValueError("input magnitude limits must be positive and finite")
        if np.any(np.isnan(step)) or np.any(step <= 0):
            raise ValueError("input step limits must be positive (inf for no limit)")
        if self.lower is None:
            lower = -mag
        else:
            lower = np.broadcast_to(np.asarray(self.lower, dtype=float), mag.shape).copy()
            if np.any(~np.isfinite(lower)) or np.any(lower > 0):
                raise ValueError("input lower limits must be finite and <= 0")
        object.__setattr__(self, "magnitude", mag)
        object.__setattr__(self, "step", step)
        object.__setattr__(self, "lower", lower)

    @property
    def upper(self) -> np.ndarray:
        """Upper limit per component (the same array as ``magnitude``)."""
        return self.magnitude

    @property
    def symmetric(self) -> bool:
        """Whether ``lower == -upper`` for every component."""
        return bool(np.array_equal(self.lower, -self.magnitude))

    @property
    def bound(self) -> np.ndarray:
        """``max(|lower_i|, upper_i)``: the largest admissible size per component."""
        return np.maximum(self.magnitude, -self.lower)

    @property
    def inner_bound(self) -> np.ndarray:
        """``min(|lower_i|, upper_i)``: the largest symmetric box inside the limits."""
        return np.minimum(self.magnitude, -self.lower)

    def excess(self, value: np.ndarray) -> float:
        """Largest violation of the magnitude limits by ``value`` (``<= 0``: inside)."""
        value = np.asarray(value, dtype=float)
        return float(np.max(np.maximum(value - self.magnitude, self.lower - value)))

    @property
    def size(self) -> int:
        """Number of input components."""
        return int(self.magnitude.size)

    def box(self, previous: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Admissible interval for the next input given the previous one.

        The intersection of the magnitude box and the rate box around ``previous``;
        it is non-empty whenever ``previous`` itself lies in the magnitude box.
        """
        prev = np.clip(np.asarray(previous, dtype=float), self.lower, self.magnitude)
        lo = np.maximum(self.lower, prev - self.step)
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
        if value.shape == lo.shape:  # on Python floats: the same comparisons, no NumPy calls
            return all(
                math.isfinite(v) and l_i - tol <= v <= h_i + tol
                for v, l_i, h_i in zip(value.tolist(), lo.tolist(), hi.tolist(), strict=True)
            )
        return bool(
            np.all(np.isfinite(value)) and np.all(value >= lo - tol) and np.all(value <= hi + tol)
        )
