"""Planes for planar references: an orthonormal basis ``(u, w)`` with normal ``n = u × w``."""

from __future__ import annotations

from typing import Literal

import numpy as np

from service.errors import ConfigError
from service.model.snapshot import FloatArray

PlaneName = Literal["xy", "yz", "zx", "xz", "yx", "zy"]
"""A coordinate plane: the first letter is ``u``, the second ``w`` (rotation from u to w)."""

_AXIS = {"x": 0, "y": 1, "z": 2}


def plane_basis(
    plane: str | None, normal: list[float] | None
) -> tuple[FloatArray, FloatArray]:
    """Orthonormal in-plane axes ``(u, w)`` of a named plane or of a plane normal.

    For a normal ``n``, ``u`` is the world axis least aligned with ``n`` projected onto the
    plane and ``w = n × u`` (so positive angles turn right-handed about ``n``).

    Args:
        plane: A `PlaneName`, or ``None`` when ``normal`` is given.
        normal: Plane normal (any length > 0), or ``None`` when ``plane`` is given.

    Returns:
        ``(u, w)``, each of shape (3,).

    Raises:
        ConfigError: Unless exactly one of ``plane`` and ``normal`` is given and valid.
    """
    if (plane is None) == (normal is None):
        raise ConfigError("give exactly one of 'plane' and 'normal'")
    if plane is not None:
        if len(plane) != 2 or plane[0] == plane[1] or any(c not in _AXIS for c in plane):
            raise ConfigError(f"plane: expected two different axes of x, y, z, got {plane!r}")
        u = np.zeros(3)
        w = np.zeros(3)
        u[_AXIS[plane[0]]] = 1.0
        w[_AXIS[plane[1]]] = 1.0
        return u, w
    n = np.asarray(normal, dtype=float)
    if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
        raise ConfigError(f"normal: expected 3 finite values, not all zero, got {normal}")
    n = n / np.linalg.norm(n)
    axis = np.zeros(3)
    axis[int(np.argmin(np.abs(n)))] = 1.0
    u = axis - (axis @ n) * n
    u /= np.linalg.norm(u)
    w = np.cross(n, u)
    return u, w
