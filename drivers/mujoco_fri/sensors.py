"""Sensor model of a measured joint quantity: additive Gaussian noise, then quantisation."""

from __future__ import annotations

import numpy as np

from drivers.mujoco_fri.config import FloatArray


class NoisySensor:
    """Measures ``x`` as ``round((x + N(0, σ²)) / q) · q`` (each part optional).

    Args:
        n: Size of the measured vector.
        std: Noise standard deviation σ (0: none), in the quantity's unit.
        quantum: Resolution q (0: none), in the quantity's unit.
    """

    def __init__(self, n: int, std: float, quantum: float) -> None:
        self.std = std
        self.quantum = quantum
        self._noise = np.zeros(n)

    def measure(self, x: FloatArray, rng: np.random.Generator, out: FloatArray) -> FloatArray:
        """Write the measurement of ``x`` into ``out`` and return it."""
        np.copyto(out, x)
        if self.std > 0.0:
            rng.standard_normal(out=self._noise)
            self._noise *= self.std
            out += self._noise
        if self.quantum > 0.0:
            out /= self.quantum
            np.round(out, out=out)
            out *= self.quantum
        return out
