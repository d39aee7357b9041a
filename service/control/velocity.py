"""Joint velocity estimation from measured positions (FRI sends none)."""

from __future__ import annotations

import math

import numpy as np

from service.errors import ConfigError, check_shape
from service.model.snapshot import FloatArray


class VelocityEstimator:
    """Filtered finite differences with a half-period acceleration correction.

    The difference ``(q_k - q_{k-1}) / dt`` is the mean velocity over the last period, i.e. the
    velocity half a period ago. With the joint acceleration ``a`` that acted over that period
    (the controller knows the acceleration its model predicted for the torque it sent), the
    velocity at ``t_k`` is ``Δq/dt + a dt/2``, exact for a constant acceleration. Without a
    prediction (``ddq=None``) the plain difference is used. A first-order low-pass follows:
    ``v_k = v_{k-1} + α (raw - v_{k-1})`` with ``α = 1 - exp(-2π f_c dt)``; ``cutoff_hz = inf``
    gives the raw value.

    Args:
        n: Number of joints.
        dt: Sample period [s].
        cutoff_hz: Low-pass cut-off frequency [Hz].
    """

    def __init__(self, n: int, dt: float, cutoff_hz: float) -> None:
        if not dt > 0:
            raise ConfigError(f"velocity estimator: dt must be > 0, got {dt}")
        if not cutoff_hz > 0:
            raise ConfigError(f"velocity estimator: cutoff_hz must be > 0, got {cutoff_hz}")
        self.n = n
        self.dt = dt
        self.alpha = 1.0 if math.isinf(cutoff_hz) else 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)
        self._q_prev = np.zeros(n)
        self._v = np.zeros(n)
        self._raw = np.zeros(n)
        self._corr = np.zeros(n)
        self._primed = False

    @property
    def value(self) -> FloatArray:
        """The current estimate [rad/s], shape (n,) (internal buffer, read only)."""
        return self._v

    def reset(self, q: FloatArray, dq: FloatArray | None = None) -> None:
        """Start from position ``q`` [rad] and velocity ``dq`` [rad/s] (default zero)."""
        check_shape("q", q, (self.n,))
        np.copyto(self._q_prev, q)
        self._v[:] = 0.0 if dq is None else dq
        self._primed = True

    def update(self, q: FloatArray, ddq: FloatArray | None = None) -> FloatArray:
        """Feed the next measured position; returns the velocity estimate (internal buffer).

        Args:
            q: Measured joint positions [rad], shape (n,).
            ddq: Joint acceleration over the last period [rad/s²], shape (n,), or None.
        """
        if not self._primed:
            self.reset(q)
            return self._v
        np.subtract(q, self._q_prev, out=self._raw)
        self._raw *= 1.0 / self.dt
        if ddq is not None:
            np.multiply(ddq, 0.5 * self.dt, out=self._corr)
            self._raw += self._corr
        self._raw -= self._v
        self._raw *= self.alpha
        self._v += self._raw
        np.copyto(self._q_prev, q)
        return self._v
