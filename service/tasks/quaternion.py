"""Unit quaternions ``q = [w, x, y, z]`` (scalar first) for orientation errors.

The orientation error of a frame with orientation ``q`` towards ``q_d`` is the rotation vector
of ``q_e = q_d ⊗ q̄`` in world axes, taken along the shortest path (``q_e`` and ``-q_e`` are the
same rotation; the one with ``w ≥ 0`` is used), so ``exp(e) R = R_d``.
"""

from __future__ import annotations

import math

import numpy as np

from service.errors import PhriError, check_shape
from service.model.snapshot import FloatArray

_EPS = 1e-12


def quat_from_matrix(R: FloatArray, out: FloatArray | None = None) -> FloatArray:
    """Quaternion of a rotation matrix (Shepperd's method), canonical sign ``w ≥ 0``.

    Args:
        R: Rotation matrix ``∈ SO(3)``, shape (3, 3).
        out: Optional output buffer, shape (4,).

    Returns:
        ``q = [w, x, y, z]``, shape (4,).
    """
    check_shape("R", R, (3, 3))
    q = np.empty(4) if out is None else out
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr >= max(R[0, 0], R[1, 1], R[2, 2]):
        s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        q[0] = 0.25 * s
        q[1] = (R[2, 1] - R[1, 2]) / s
        q[2] = (R[0, 2] - R[2, 0]) / s
        q[3] = (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + R[0, 0] - R[1, 1] - R[2, 2], 0.0))
        q[0] = (R[2, 1] - R[1, 2]) / s
        q[1] = 0.25 * s
        q[2] = (R[0, 1] + R[1, 0]) / s
        q[3] = (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] >= R[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 - R[0, 0] + R[1, 1] - R[2, 2], 0.0))
        q[0] = (R[0, 2] - R[2, 0]) / s
        q[1] = (R[0, 1] + R[1, 0]) / s
        q[2] = 0.25 * s
        q[3] = (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 - R[0, 0] - R[1, 1] + R[2, 2], 0.0))
        q[0] = (R[1, 0] - R[0, 1]) / s
        q[1] = (R[0, 2] + R[2, 0]) / s
        q[2] = (R[1, 2] + R[2, 1]) / s
        q[3] = 0.25 * s
    q /= math.sqrt(float(q @ q))
    if q[0] < 0.0:
        np.negative(q, out=q)
    return q


def quat_to_matrix(q: FloatArray) -> FloatArray:
    """Rotation matrix of a (normalised on the fly) quaternion ``[w, x, y, z]``."""
    check_shape("q", q, (4,))
    w, x, y, z = q / math.sqrt(float(q @ q))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_multiply(a: FloatArray, b: FloatArray, out: FloatArray | None = None) -> FloatArray:
    """Hamilton product ``a ⊗ b`` (rotation ``b`` first, then ``a``), shape (4,)."""
    aw, ax, ay, az = float(a[0]), float(a[1]), float(a[2]), float(a[3])
    bw, bx, by, bz = float(b[0]), float(b[1]), float(b[2]), float(b[3])
    r = np.empty(4) if out is None else out
    r[0] = aw * bw - ax * bx - ay * by - az * bz
    r[1] = aw * bx + ax * bw + ay * bz - az * by
    r[2] = aw * by - ax * bz + ay * bw + az * bx
    r[3] = aw * bz + ax * by - ay * bx + az * bw
    return r


def quat_conjugate(q: FloatArray, out: FloatArray | None = None) -> FloatArray:
    """Conjugate ``q̄ = [w, -x, -y, -z]`` (the inverse rotation of a unit quaternion)."""
    r = np.empty(4) if out is None else out
    r[0] = q[0]
    np.negative(q[1:], out=r[1:])
    return r


def quat_log(q: FloatArray, out: FloatArray | None = None) -> FloatArray:
    """Rotation vector ``θ n`` [rad] of a unit quaternion along the shortest path, ``θ ∈ [0, π]``.

    ``q`` and ``-q`` give the same result. At exactly 180° (``w = 0``) both ``±π n`` are the
    same rotation; the sign is fixed so that the largest component of ``n`` is positive.

    Args:
        q: Unit quaternion ``[w, x, y, z]``, shape (4,).
        out: Optional output buffer, shape (3,).

    Returns:
        The rotation vector, shape (3,).

    Raises:
        PhriError: If ``q`` is (numerically) zero.
    """
    r = np.empty(3) if out is None else out
    w = float(q[0])
    vx, vy, vz = float(q[1]), float(q[2]), float(q[3])
    n = math.sqrt(vx * vx + vy * vy + vz * vz)
    norm = math.sqrt(w * w + n * n)
    if norm < _EPS:
        raise PhriError("quat_log: zero quaternion")
    sign = 1.0
    if w < 0.0:
        sign = -1.0
    elif w == 0.0:
        big = max((vx, vy, vz), key=abs)
        sign = 1.0 if big > 0.0 else -1.0
    w = abs(w)
    if n < 1e-9 * norm:
        # θ/n = 2 atan2(n, w)/n → (2/w)(1 - n²/(3w²)) for n → 0.
        scale = 2.0 / w * (1.0 - n * n / (3.0 * w * w))
    else:
        scale = 2.0 * math.atan2(n, w) / n
    scale *= sign
    r[0] = scale * vx
    r[1] = scale * vy
    r[2] = scale * vz
    return r


def quat_exp(e: FloatArray) -> FloatArray:
    """Unit quaternion of a rotation vector ``e = θ n`` [rad], shape (4,)."""
    check_shape("e", e, (3,))
    theta = math.sqrt(float(e @ e))
    q = np.empty(4)
    q[0] = math.cos(0.5 * theta)
    s = 0.5 - theta * theta / 48.0 if theta < 1e-6 else math.sin(0.5 * theta) / theta
    q[1:] = s * e
    return q


def orientation_error(
    q_d: FloatArray, q: FloatArray, out: FloatArray | None = None, *, tmp: FloatArray | None = None
) -> FloatArray:
    """Orientation error ``e = log(q_d ⊗ q̄)`` [rad], world axes, shortest path.

    ``exp(e) R(q) = R(q_d)``; for small errors ``e`` equals the rotation vector taking the frame
    to its target; sign-safe in both arguments.

    Args:
        q_d: Desired orientation ``[w, x, y, z]``.
        q: Current orientation ``[w, x, y, z]``.
        out: Optional output buffer, shape (3,).
        tmp: Optional scratch buffer, shape (4,).
    """
    qc = quat_conjugate(q, out=tmp)
    qe = quat_multiply(q_d, qc, out=qc if tmp is not None else None)
    return quat_log(qe, out=out)


def matrix_from_rpy(rpy: FloatArray) -> FloatArray:
    """``R = R_z(yaw) R_y(pitch) R_x(roll)`` (fixed-axis roll-pitch-yaw [rad])."""
    check_shape("rpy", rpy, (3,))
    cr, sr = math.cos(rpy[0]), math.sin(rpy[0])
    cp, sp = math.cos(rpy[1]), math.sin(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
