"""Kinematic rows of points and axes fixed on a robot frame (helpers of the Cartesian constraints).

All quantities are in world axes. For a point at world offset ``r = R r_local`` from a frame
origin ``p`` (``FrameState``: ``J = [J_v; J_ω]``, classical ``J̇ q̇ = [a_o; α]``, twist
``[v_o; ω]``):

- velocity ``ṗ_r = v_o + ω × r``, so ``J_p = J_v - [r]_× J_ω`` and ``nᵀ J_p = nᵀ J_v + (r × n)ᵀ J_ω``;
- classical acceleration at ``q̈ = 0`` (a point fixed on the body):
  ``J̇_p q̇ = a_o + α × r + ω × (ω × r)``.

An axis ``u = R u_local`` moves as ``u̇ = ω × u``.
"""

from __future__ import annotations

import math

import numpy as np

from service.errors import ConfigError
from service.model.snapshot import FloatArray, FrameState

DEGENERATE = 1e-6
"""Norm of a cross product below which a direction is treated as undefined (≈ 0.2″)."""


def cross3(a: FloatArray, b: FloatArray, out: FloatArray) -> FloatArray:
    """``out = a × b`` for 3-vectors without a temporary (``out`` must not alias ``a`` or ``b``)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    out[0] = a1 * b2 - a2 * b1
    out[1] = a2 * b0 - a0 * b2
    out[2] = a0 * b1 - a1 * b0
    return out


def dot3(a: FloatArray, b: FloatArray) -> float:
    """``a · b`` of 3-vectors as a float."""
    return float(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


def norm3(a: FloatArray) -> float:
    """Euclidean norm of a 3-vector."""
    return math.sqrt(dot3(a, a))


def vector3(v: object, where: str, *, normalize: bool = False) -> FloatArray:
    """A new float 3-vector from ``v``, optionally normalised.

    Raises:
        ConfigError: If ``v`` is not 3 finite values, or is (almost) zero when ``normalize``.
    """
    problem = vector3_problem(v, normalize=normalize)
    if problem:
        raise ConfigError(f"{where}: {problem}")
    arr = np.array(v, dtype=float)
    return arr / float(np.linalg.norm(arr)) if normalize else arr


def vector3_problem(v: object, *, normalize: bool = False) -> str:
    """Why ``v`` is not a usable 3-vector (empty string if it is); for validators."""
    try:
        arr = np.array(v, dtype=float)
    except (TypeError, ValueError):
        return f"expected 3 finite numbers, got {v!r}"
    if arr.shape != (3,) or not np.isfinite(arr).all():
        return f"expected 3 finite numbers, got {v!r}"
    if normalize and float(np.linalg.norm(arr)) < 1e-9:
        return f"expected a non-zero direction, got {v!r}"
    return ""


def perpendicular(u: FloatArray, hint: FloatArray | None, out: FloatArray) -> FloatArray:
    """A unit vector perpendicular to unit ``u``: ``hint`` made perpendicular, else a fixed choice.

    The hint (e.g. the last well-defined direction) keeps the choice continuous; without a usable
    hint the world axis least aligned with ``u`` is crossed with ``u``.
    """
    if hint is not None:
        k = dot3(hint, u)
        out[:] = hint
        out -= k * u
        n = norm3(out)
        if n > 0.1:
            out /= n
            return out
    axis = np.zeros(3)
    axis[int(np.argmin(np.abs(u)))] = 1.0
    cross3(u, axis, out)
    out /= norm3(out)
    return out


def point_row(
    frame: FrameState,
    r: FloatArray,
    n: FloatArray,
    out_J: FloatArray,
    tmp: FloatArray,
    tmp_row: FloatArray,
) -> float:
    """Row ``nᵀ J_p`` of a point at world offset ``r`` from the frame origin, and its drift.

    Args:
        frame: The frame's kinematics.
        r: Offset of the point from the frame origin [m], world axes, shape (3,).
        n: Direction (world), shape (3,).
        out_J: Output row ``nᵀ J_p ∈ R^{nv}``.
        tmp: Scratch, shape (2, 3).
        tmp_row: Scratch, shape (nv,).

    Returns:
        ``nᵀ J̇_p q̇`` [m/s²]: the direction's component of the point's classical acceleration
        at zero joint acceleration.
    """
    rxn = tmp[0]
    cross3(r, n, rxn)
    np.dot(n, frame.J[:3], out=out_J)
    np.dot(rxn, frame.J[3:], out=tmp_row)
    out_J += tmp_row
    w = frame.v[3:]
    alpha = frame.dJdq[3:]
    wxr = tmp[1]
    cross3(w, r, wxr)
    # n·(α × r) = α·(r × n);  n·(ω × (ω × r)) = (ω × r)·(n × ω) = -(ω × r)·(ω × n)
    drift = dot3(n, frame.dJdq[:3]) + dot3(alpha, rxn)
    nxw0 = n[1] * w[2] - n[2] * w[1]
    nxw1 = n[2] * w[0] - n[0] * w[2]
    nxw2 = n[0] * w[1] - n[1] * w[0]
    drift += float(wxr[0] * nxw0 + wxr[1] * nxw1 + wxr[2] * nxw2)
    return drift


def point_velocity(frame: FrameState, r: FloatArray, out: FloatArray) -> FloatArray:
    """Velocity ``v_o + ω × r`` [m/s] of a point at world offset ``r`` from the frame origin."""
    cross3(frame.v[3:], r, out)
    out += frame.v[:3]
    return out


FRAME_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
"""Names of the frame axes a rotational limit may constrain."""


def axis_vector(axis: str | list[float], where: str) -> FloatArray:
    """Unit axis in frame coordinates from ``x``/``y``/``z`` or 3 numbers.

    Raises:
        ConfigError: If the axis is unknown or not a non-zero 3-vector.
    """
    if isinstance(axis, str):
        if axis not in FRAME_AXES:
            raise ConfigError(f"{where}: expected x, y, z or 3 numbers, got {axis!r}")
        return np.array(FRAME_AXES[axis])
    return vector3(axis, where, normalize=True)


def check_axis(value: str | list[float]) -> str | list[float]:
    """Validator of an ``axis`` key: ``x``/``y``/``z`` or a non-zero 3-vector."""
    if isinstance(value, str):
        if value not in FRAME_AXES:
            raise ValueError(f"expected x, y, z or 3 numbers, got {value!r}")
        return value
    problem = vector3_problem(value, normalize=True)
    if problem:
        raise ValueError(problem)
    return value
