"""The reference interface: a desired position, velocity and acceleration per control cycle.

A reference of dimension ``dim`` owns its buffers ``x``, ``dx``, ``ddx`` and refreshes them in
`Reference.update` from the time and the current position (waypoint paths switch on the
position). The task that owns it applies the speed limit `max_speed` (eq. 4.27-4.28,
5.3-5.6; see `service.references.speed_limit`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np
from pydantic import Field

from service.config.base import StrictModel
from service.model.snapshot import FloatArray


class Reference(ABC):
    """A reference trajectory ``x_d(t), ẋ_d(t), ẍ_d(t) ∈ R^dim``.

    Args:
        dim: Dimension of the reference (3 for a position).
        max_speed: Speed limit ``s_max`` of the impedance's correction motion [units/s];
            ``inf`` for none.

    Attributes:
        x: Desired position ``x_d``, shape (dim,).
        dx: Desired velocity ``ẋ_d``, shape (dim,).
        ddx: Desired acceleration ``ẍ_d``, shape (dim,).
        max_speed: Speed limit [units/s] (``inf``: none).
        extra_distance: Path length beyond the active target [units] that the speed limit counts
            as error (eq. 5.11); 0 for plain goal reaching.
        t0: Time of the last `reset` [s].
    """

    def __init__(self, dim: int, *, max_speed: float = math.inf) -> None:
        self.dim = dim
        self.x = np.zeros(dim)
        self.dx = np.zeros(dim)
        self.ddx = np.zeros(dim)
        self.max_speed = max_speed
        self.extra_distance = 0.0
        self.t0 = 0.0

    def reset(self, t: float, x: FloatArray) -> None:
        """Anchor the reference at time ``t`` [s] on the current position ``x``."""
        self.t0 = t
        self.update(t, x)

    @abstractmethod
    def update(self, t: float, x: FloatArray) -> None:
        """Refresh ``x``, ``dx``, ``ddx`` for time ``t`` [s] and current position ``x``."""


class ReferenceConfigBase(StrictModel):
    """Keys every reference accepts.

    Attributes:
        max_speed: Speed limit ``s_max`` of the motion towards the reference [m/s or rad/s]
            (eq. 4.28); omitted: no limit.
    """

    max_speed: float | None = Field(default=None, gt=0.0)

    @property
    def speed_limit(self) -> float:
        """``max_speed`` or ``inf``."""
        return math.inf if self.max_speed is None else self.max_speed
