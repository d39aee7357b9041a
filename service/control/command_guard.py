"""Last check before a torque command leaves the controller."""

from __future__ import annotations

import numpy as np

from service.model.snapshot import FloatArray


class CommandGuard:
    """Validates an outgoing torque before it is sent.

    Non-finite values are replaced by a safe command, values beyond the hardware torque limits
    are clamped; both are counted.

    Args:
        tau_max: Hardware torque limits [Nm], shape (n,).
        margin: Fraction of ``tau_max`` the controller may command (0 < margin <= 1).
    """

    def __init__(self, tau_max: FloatArray, margin: float = 1.0) -> None:
        self.limit = np.asarray(tau_max, dtype=float) * margin
        self._neg_limit = -self.limit
        self._finite = np.zeros(self.limit.shape, dtype=bool)
        self._all_finite = np.ones(self.limit.shape, dtype=bool).tobytes()
        self.clamped = 0
        self.non_finite = 0

    def apply(self, tau: FloatArray, fallback: FloatArray, out: FloatArray) -> bool:
        """Write the command to send into ``out``.

        Args:
            tau: Proposed overlay torque [Nm], shape (n,).
            fallback: Torque to send if ``tau`` is not finite (e.g. joint damping), shape (n,).
            out: Output buffer, shape (n,).

        Returns:
            True if ``tau`` was usable (possibly clamped), False if the fallback was used.
        """
        np.isfinite(tau, out=self._finite)
        if self._finite.tobytes() != self._all_finite:  # some τᵢ is NaN or ±inf
            self.non_finite += 1
            safe = np.nan_to_num(fallback, nan=0.0, posinf=0.0, neginf=0.0)
            np.clip(safe, -self.limit, self.limit, out=out)
            return False
        np.minimum(tau, self.limit, out=out)
        np.maximum(out, self._neg_limit, out=out)
        # Finite values, and clipping keeps the bits of a value inside the limits (also -0.0).
        if out.tobytes() != tau.tobytes():
            self.clamped += 1
        return True
