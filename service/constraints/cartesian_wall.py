"""Translational Cartesian wall for a point on any robot frame (thesis ch. 4.1, 4.3, Table 4.1).

One row: the coordinate of a point ``p_r`` (a frame origin or a point fixed on the frame) along a
world direction ``n``, ``c = nᵀ p_r``, limited to ``[c_min, c_max]``: a plane ``nᵀ p ≤ d``, a
plane ``nᵀ p ≥ d``, or a slab between two parallel planes. ``axis: z`` with ``max: 0.5`` is the
"virtual roof" for the elbow of Table 4.1. ``J_c = nᵀ J_p`` and ``J̇_c q̇ = nᵀ J̇_p q̇``
(`frame_rows.point_row`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from service.constraints.frame_rows import (
    FRAME_AXES,
    dot3,
    point_row,
    vector3,
    vector3_problem,
)
from service.constraints.shaped import ShapedConstraint
from service.constraints.shaping import LinearMotionLimitsConfig, ShapingLimits, make_limits
from service.errors import ConfigError
from service.model.snapshot import FloatArray, ModelSnapshot

if TYPE_CHECKING:
    from service.model.robot_model import RobotModel

class CartesianWallConfig(LinearMotionLimitsConfig):
    """YAML keys of a Cartesian wall (plus the motion keys of `LinearMotionLimitsConfig`).

    Attributes:
        kind: ``cartesian_wall``.
        name: Constraint name.
        frame: Robot frame: URDF name or role (``tcp``, ``elbow``, ...).
        point: Point on the frame in the frame's coordinates [m]; default its origin.
        axis: World axis ``x``/``y``/``z`` of the limited coordinate (or give ``normal``).
        normal: World direction ``n`` of the limited coordinate (normalised on load).
        min: Lower limit of ``nᵀ p`` [m] (plane ``nᵀ p ≥ min``); null: none.
        max: Upper limit of ``nᵀ p`` [m] (plane ``nᵀ p ≤ max``); null: none.
    """

    kind: Literal["cartesian_wall"]
    name: str = Field(min_length=1)
    frame: str = Field(min_length=1)
    point: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    axis: Literal["x", "y", "z"] | None = None
    normal: list[float] | None = None
    min: float | None = None
    max: float | None = None

    @field_validator("point")
    @classmethod
    def _point3(cls, value: list[float]) -> list[float]:
        problem = vector3_problem(value)
        if problem:
            raise ValueError(problem)
        return value

    @field_validator("normal")
    @classmethod
    def _direction(cls, value: list[float] | None) -> list[float] | None:
        problem = "" if value is None else vector3_problem(value, normalize=True)
        if problem:
            raise ValueError(problem)
        return value

    @model_validator(mode="after")
    def _consistent(self) -> CartesianWallConfig:
        if (self.axis is None) == (self.normal is None):
            raise ValueError("give exactly one of 'axis' (x, y or z) and 'normal' (3 values)")
        if self.min is None and self.max is None:
            raise ValueError("give 'min', 'max' or both (limits of the coordinate along the normal)")
        for key in ("min", "max"):
            value = getattr(self, key)
            if value is not None and not math.isfinite(value):
                raise ValueError(f"{key}: expected a finite limit [m] or null, got {value}")
        if self.min is not None and self.max is not None and not self.min < self.max:
            raise ValueError(f"min ({self.min}) must be < max ({self.max})")
        return self

    def direction(self) -> FloatArray:
        """The unit world direction ``n``."""
        value = FRAME_AXES[self.axis] if self.axis is not None else self.normal
        return vector3(value, f"constraint {self.name!r}: normal", normalize=True)

    def build(self, model: RobotModel) -> CartesianWallConstraint:
        """Create the constraint for ``model``."""
        lim = make_limits(
            1,
            c_min=-math.inf if self.min is None else self.min,
            c_max=math.inf if self.max is None else self.max,
            where=f"constraint {self.name!r}: ",
            **self.motion_kwargs(),
        )
        return CartesianWallConstraint(
            model.nv, self.frame, self.direction(), lim, point=np.array(self.point), name=self.name
        )


class CartesianWallConstraint(ShapedConstraint):
    """One translational limit ``c_min ≤ nᵀ p_r ≤ c_max`` of a point on a robot frame.

    Args:
        nv: Number of joints.
        frame: Frame name or role (must be tracked by the robot model).
        normal: Unit world direction ``n``, shape (3,).
        limits: Limits of the one row [m, m/s, m/s²].
        point: Point in the frame's coordinates [m], shape (3,); default the origin.
        name: Constraint name.
    """

    def __init__(
        self,
        nv: int,
        frame: str,
        normal: FloatArray,
        limits: ShapingLimits,
        *,
        point: FloatArray | None = None,
        name: str = "wall",
    ) -> None:
        if limits.dim != 1:
            raise ConfigError(f"constraint {name!r}: a wall has 1 row, got limits for {limits.dim}")
        super().__init__(name, nv, limits)
        self.frame = frame
        self.normal = vector3(normal, f"constraint {name!r}: normal", normalize=True)
        self.point_local = np.zeros(3) if point is None else vector3(point, f"constraint {name!r}: point")
        self._r = np.zeros(3)
        self._tmp = np.zeros((2, 3))
        self._tmp_row = np.zeros(nv)

    @property
    def frames(self) -> tuple[str, ...]:
        """The one frame the wall reads."""
        return (self.frame,)

    def _update(self, snap: ModelSnapshot) -> None:
        f = snap.frame(self.frame)
        np.dot(f.R, self.point_local, out=self._r)
        self._c[0] = dot3(self.normal, f.p) + dot3(self.normal, self._r)
        self._dJdq[0] = point_row(f, self._r, self.normal, self._J[0], self._tmp, self._tmp_row)
        self._dc[0] = float(self._J[0] @ snap.dq)

