"""A fixed goal, reached with an optional speed limit (eq. 4.27-4.28, 5.3-5.6)."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from service.errors import ConfigError
from service.model.snapshot import FloatArray
from service.references.base import Reference, ReferenceConfigBase


class GoalReferenceConfig(ReferenceConfigBase):
    """YAML keys of a goal.

    Attributes:
        kind: ``goal``.
        position: The goal [m] in world coordinates; omitted: the position at reset.
        offset: Added to the goal [m] (e.g. "20 cm above where the run starts").
        max_speed: Speed limit [m/s] (eq. 4.28); omitted: a plain spring-damper.
    """

    kind: Literal["goal"]
    position: list[float] | None = None
    offset: list[float] | None = None

    def build(self, dim: int, select: list[int] | None = None) -> GoalReference:
        """Create the reference (``select`` is unused: a goal does not switch)."""
        for key in ("position", "offset"):
            value = getattr(self, key)
            if value is not None and len(value) != dim:
                raise ConfigError(f"reference.{key}: expected {dim} values, got {len(value)}")
        return GoalReference(
            dim,
            position=None if self.position is None else np.array(self.position, dtype=float),
            offset=None if self.offset is None else np.array(self.offset, dtype=float),
            max_speed=self.speed_limit,
        )


class GoalReference(Reference):
    """``x_d`` constant, ``ẋ_d = ẍ_d = 0``.

    Args:
        dim: Dimension.
        position: Goal; ``None``: the position at reset.
        offset: Added to the goal.
        max_speed: Speed limit [units/s].
    """

    def __init__(
        self,
        dim: int,
        *,
        position: FloatArray | None = None,
        offset: FloatArray | None = None,
        max_speed: float = math.inf,
    ) -> None:
        super().__init__(dim, max_speed=max_speed)
        self._position = None if position is None else position.copy()
        self._offset = np.zeros(dim) if offset is None else offset.copy()
        self._anchored = False
        if self._position is not None:
            np.add(self._position, self._offset, out=self.x)
            self._anchored = True

    def reset(self, t: float, x: FloatArray) -> None:
        """Take the current position as goal (plus offset) if none was configured."""
        self.t0 = t
        if self._position is None:
            np.add(x, self._offset, out=self.x)
        self._anchored = True

    def update(self, t: float, x: FloatArray) -> None:
        """Nothing moves; anchors on ``x`` if `reset` was never called."""
        if not self._anchored:
            self.reset(t, x)
