"""Goal reaching with a speed limit (eq. 4.27-4.28, 5.3-5.6).

The desired velocity of the impedance towards its goal is ``ẋ_d = D⁻¹ K e`` (eq. 5.3; the
footnote of eq. 4.27 prints ``K⁻¹ D e``, which is dimensionally wrong). It is scaled by
``v = min(1, s_max / ‖ẋ_d‖)`` (eq. 4.28 / 5.5) and the commanded acceleration becomes
``ẍ = -D (ẋ - v ẋ_d) = v K e - D ẋ`` (eq. 4.27 / 5.6): the stiffness is scaled by ``v``, so the
equilibrium speed of the damper never exceeds ``s_max``.
"""

from __future__ import annotations

import math

import numpy as np

from service.model.snapshot import FloatArray


def speed_scale(velocity: FloatArray, max_speed: float) -> float:
    """Scale factor ``v = min(1, s_max / ‖ẋ_d‖)`` (eq. 4.28 / 5.5).

    Args:
        velocity: Unscaled desired velocity ``ẋ_d = D⁻¹ K e``.
        max_speed: ``s_max`` ≥ 0 (``inf``: no limit).

    Returns:
        ``v ∈ [0, 1]``.
    """
    if math.isinf(max_speed):
        return 1.0
    speed = math.sqrt(float(velocity @ velocity))
    if speed <= max_speed:
        return 1.0
    return max_speed / speed


def path_error(error: FloatArray, extra_distance: float, out: FloatArray) -> FloatArray:
    """Error counted by the speed limit along a path (eq. 5.10-5.11).

    Returns ``l u`` with ``l = ‖e‖ + extra_distance`` and ``u = e/‖e‖`` (eq. 5.7 prints
    ``e/√‖e‖``; a direction is ``e/‖e‖``).

    Args:
        error: ``e = x_w - x`` towards the active waypoint.
        extra_distance: Remaining path length beyond the active waypoint (≥ 0).
        out: Output buffer, same shape as ``error`` (may be ``error`` itself).

    Returns:
        ``out``.
    """
    norm = math.sqrt(float(error @ error))
    if extra_distance <= 0.0 or norm == 0.0:
        np.copyto(out, error)
    else:
        np.multiply(error, (norm + extra_distance) / norm, out=out)
    return out
