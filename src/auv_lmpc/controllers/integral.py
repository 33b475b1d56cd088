"""Integral action on the estimated position error (``controller.integral_time``).

On measured feedback the offset-free LMPC removes the offsets that the estimated current
and force bias explain. What is left in the estimated error ``e = p_hat - p_ref`` is its
answer to the estimator's own corrections: at each position fix the EKF moves ``p_hat``
by ``K`` times the innovation (about 10 mm per axis in the ``-ekf`` scenarios), and ``e``
carries each jump until the controller has answered it. The window mean of ``e`` is then
the sum of the jumps times the area of that answer (about 1.9 samples, measured;
``docs/estimation.md``), a random walk in the corrections: a vehicle whose thrust sets
its acceleration cannot undo a jump in less than 1.5 samples under a zero-order hold
without overshooting it (the two-step deadbeat answer). An integrator on ``e`` gives the
loop a zero gain at zero frequency from a correction to the estimated error: it pays the
area of each correction back with an opposite one, a slow overshoot spread over
``integral_time``::

    s_k     = clamp(xi_k / T_i, |s_k| <= band)
    the controller acts on [p_hat_k + s_k, psi_k, nu_k]
    xi_k+1  = xi_k + delta e_k            only while |e_k| <= band

The vehicle model does not depend on where the vehicle is (the current is uniform in
space), so acting on the position shifted by ``+s_k`` is exactly tracking the reference
shifted by ``-s_k``, in every part of the LMPC at once: the OCP, the auxiliary law, the
contraction row and its candidate, so ``T_0 = T_h`` stays feasible by construction and
the guarantees of ``docs/theory.md`` §12 hold for the shifted reference, a bounded
(``|s| <= band``) and slowly moving one. Anti-windup: the integrator runs only while the
estimated error is inside ``band`` (never in the approach to the reference, whose area
it would otherwise pay back as an overshoot) and its shift never leaves it.

Examples
--------
>>> from auv_lmpc.reference import Reference
>>> pi = PositionIntegral(Reference("0.5*t", "0"), integral_time=2.0, band=0.05,
...                      sampling_period=0.2)
>>> x = np.array([0.01, 0.0, 0.0, 0.5, 0.0, 0.0])   # 1 cm ahead of the reference at t = 0
>>> pi.shifted(0.0, x)[:2].tolist()   # nothing integrated yet
[0.01, 0.0]
>>> [round(float(v), 6) for v in pi.shifted(0.0, x)[:2]]   # 0.01 m for 0.2 s, over 2 s
[0.011, 0.0]
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from auv_lmpc.reference import Reference


class _IntegralSettings(Protocol):
    """What :meth:`PositionIntegral.of` reads of a tracking problem (``LMPCProblem``)."""

    @property
    def reference(self) -> Reference: ...
    @property
    def integral_time(self) -> float | None: ...
    @property
    def integral_band(self) -> float: ...
    @property
    def sampling_period(self) -> float: ...


MIN_INTEGRAL_PERIODS = 5
"""``integral_time`` must be at least this many sampling periods: the integrator has to be
slower than the LMPC's answer to a correction (about two samples), or the two loops
interact."""


def check_integral_time(value: float, sampling_period: float, field: str = "integral_time") -> None:
    """Refuse an integral time that is not a finite number of at least
    :data:`MIN_INTEGRAL_PERIODS` sampling periods.

    Raises
    ------
    ValueError
        Naming ``field``, the value and the accepted range.

    Examples
    --------
    >>> check_integral_time(2.0, 0.2)
    >>> check_integral_time(0.4, 0.2)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: integral_time = 0.4 s: ... give at least 5 sampling periods (1 s), ...
    """
    low = MIN_INTEGRAL_PERIODS * sampling_period
    if not (math.isfinite(value) and value >= low - 1e-12):
        raise ValueError(
            f"{field} = {value:g} s: the integrator must be slower than the LMPC's answer to a"
            f" correction; give at least {MIN_INTEGRAL_PERIODS} sampling periods ({low:g} s),"
            " or leave it unset for no integral action"
        )


class PositionIntegral:
    """The integrator of the estimated earth-frame position error and its shift.

    Parameters
    ----------
    reference
        The reference the controller tracks.
    integral_time
        ``T_i`` (s): the shift is ``xi / T_i``.
    band
        (m): the integrator runs only while ``|p_hat - p_ref| <= band``, and ``|shift|``
        never exceeds it.
    sampling_period
        ``delta`` (s): the integration step.

    Attributes
    ----------
    shift : the shift ``s`` (m, earth frame) applied at the last step
    max_shift : the largest ``|s|`` of the run (m)
    paused : steps at which the error was outside ``band`` (the integrator held)
    """

    def __init__(
        self, reference: Reference, integral_time: float, band: float, sampling_period: float
    ) -> None:
        if not (np.isfinite(integral_time) and integral_time > 0.0):
            raise ValueError(f"integral_time must be a positive number of s, got {integral_time}")
        if not (np.isfinite(band) and band > 0.0):
            raise ValueError(f"integral_band must be a positive number of m, got {band}")
        self.reference = reference
        self.integral_time = float(integral_time)
        self.band = float(band)
        self.delta = float(sampling_period)
        self.reset()

    def reset(self) -> None:
        """Start a run: nothing integrated."""
        self._xi = np.zeros(2)
        self.shift = np.zeros(2)
        self.max_shift = 0.0
        self.paused = 0

    def shifted(self, t: float, state: np.ndarray) -> np.ndarray:
        """The state the controller acts on at ``t``: the position plus the shift of the
        error integrated so far; then integrate the error at ``t`` (a copy; ``state`` is
        not changed)."""
        x = np.array(state, dtype=float)
        shift = self._xi / self.integral_time
        size = float(np.hypot(shift[0], shift[1]))
        if size > self.band:
            shift *= self.band / size
            self._xi = shift * self.integral_time
        self.shift = shift
        self.max_shift = max(self.max_shift, min(size, self.band))
        e = x[:2] - self.reference.evaluate(t).eta_d[0, :2]
        if float(np.hypot(e[0], e[1])) <= self.band:
            self._xi = self._xi + self.delta * e
        else:
            self.paused += 1
        x[:2] += shift
        return x

    @classmethod
    def of(cls, problem: _IntegralSettings) -> PositionIntegral | None:
        """The integral action of a tracking problem (``None`` without ``integral_time``):
        the one construction for the Python controllers and the generated C's wrapper."""
        if problem.integral_time is None:
            return None
        return cls(
            problem.reference,
            problem.integral_time,
            problem.integral_band,
            problem.sampling_period,
        )

    def summary(self) -> dict[str, float | int]:
        """Run-level record (``metrics.json``)."""
        return {"integral_max_shift": self.max_shift, "integral_paused_steps": self.paused}


__all__ = ["MIN_INTEGRAL_PERIODS", "PositionIntegral", "check_integral_time"]
