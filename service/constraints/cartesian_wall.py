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

from service.constraints.frame_rows import FRAME_AXES, vector3, vector3_problem
from service.constraints.shaped import ShapedConstraint
from service.constraints.shaping import LinearMotionLimitsConfig, ShapingLimits, make_limits
from service.errors import ConfigError
from service.model.snapshot import FloatArray, FrameState, ModelSnapshot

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
        n0, n1, n2 = (float(x) for x in self.normal)
        self._n = (n0, n1, n2)
        self._at_origin = not bool(np.any(self.point_local))
        self._g = np.zeros(6)  # [n; r × n]: J_c = gᵀ J (frame_rows.point_row)
        self._g[:3] = self.normal
        self._snap: ModelSnapshot | None = None
        self._fs: FrameState  # set with _snap on the first cycle

    @property
    def frames(self) -> tuple[str, ...]:
        """The one frame the wall reads."""
        return (self.frame,)

    def _update(self, snap: ModelSnapshot) -> None:
        # J_c = nᵀ J_v + (r × n)ᵀ J_ω = gᵀ J (one product); c, ċ = gᵀ v and the drift
        # nᵀ a_o + (r × n)·α + (ω × r)·(n × ω) in float arithmetic (frame_rows.point_row).
        if snap is self._snap:  # a model hands out one snapshot, refreshed in place
            f = self._fs
        else:
            f = self._fs = snap.frame(self.frame)
            self._snap = snap
        n0, n1, n2 = self._n
        p0, p1, p2 = f.p.tolist()
        v0, v1, v2, w0, w1, w2 = f.v.tolist()
        a0, a1, a2, al0, al1, al2 = f.dJdq.tolist()
        if self._at_origin:
            np.dot(self.normal, f.J[:3], out=self._J[0])
            self._c[0] = n0 * p0 + n1 * p1 + n2 * p2
            self._dc[0] = n0 * v0 + n1 * v1 + n2 * v2
            self._dJdq[0] = n0 * a0 + n1 * a1 + n2 * a2
            return
        R = f.R.tolist()
        x, y, z = self.point_local.tolist()
        r0 = R[0][0] * x + R[0][1] * y + R[0][2] * z
        r1 = R[1][0] * x + R[1][1] * y + R[1][2] * z
        r2 = R[2][0] * x + R[2][1] * y + R[2][2] * z
        g3, g4, g5 = r1 * n2 - r2 * n1, r2 * n0 - r0 * n2, r0 * n1 - r1 * n0  # r × n
        g = self._g
        g[3:] = (g3, g4, g5)
        np.dot(g, f.J, out=self._J[0])
        self._c[0] = n0 * (p0 + r0) + n1 * (p1 + r1) + n2 * (p2 + r2)
        self._dc[0] = n0 * v0 + n1 * v1 + n2 * v2 + g3 * w0 + g4 * w1 + g5 * w2
        wr0, wr1, wr2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0  # ω × r
        nw0, nw1, nw2 = n1 * w2 - n2 * w1, n2 * w0 - n0 * w2, n0 * w1 - n1 * w0  # n × ω
        self._dJdq[0] = (
            n0 * a0 + n1 * a1 + n2 * a2 + g3 * al0 + g4 * al1 + g5 * al2
            + wr0 * nw0 + wr1 * nw1 + wr2 * nw2
        )


class OriginWallGroup:
    """Walls on the origin of one frame whose rows are consecutive in a `ConstraintStack`.

    Their rows are what each wall's `CartesianWallConstraint._update` gives, computed together:
    one product ``N J_v`` for the Jacobian rows (``N`` the stacked normals) and the scalars
    ``c = nᵀ p``, ``ċ = nᵀ v``, ``J̇_c q̇ = nᵀ a_o`` in float arithmetic.

    Args:
        walls: The walls (at least one; all on ``walls[0].frame`` with the point at its origin).
        J: The walls' rows of the stack's ``J_c``, shape (k, nv).
        dJdq: Their rows of ``J̇_c q̇``, shape (k,).
        c: Their coordinates, shape (k,).
        dc: Their rates, shape (k,).

    Raises:
        ConfigError: If a wall is on another frame or not at the frame's origin.
    """

    def __init__(
        self,
        walls: list[CartesianWallConstraint],
        J: FloatArray,
        dJdq: FloatArray,
        c: FloatArray,
        dc: FloatArray,
    ) -> None:
        if not walls:
            raise ConfigError("wall group: expected at least one wall")
        self.frame = walls[0].frame
        bad = [w.name for w in walls if w.frame != self.frame or not w._at_origin]
        if bad:
            raise ConfigError(f"wall group on {self.frame!r}: walls {bad} are elsewhere")
        self.walls = list(walls)
        self.normals = np.array([w.normal for w in walls])
        self._n = [w._n for w in walls]
        self._J, self._dJdq, self._c, self._dc = J, dJdq, c, dc
        self._snap: ModelSnapshot | None = None
        self._fs: FrameState  # set with _snap on the first cycle
        self._J_lin = np.zeros((3, J.shape[1]))

    def update(self, snap: ModelSnapshot) -> None:
        """Fill the walls' rows (J_c, c, ċ, J̇_c q̇) from the snapshot."""
        if snap is not self._snap:  # a model hands out one snapshot, refreshed in place
            self._fs = snap.frame(self.frame)
            self._J_lin = self._fs.J[:3]
            self._snap = snap
        f = self._fs
        np.dot(self.normals, self._J_lin, out=self._J)
        p0, p1, p2 = f.p.tolist()
        v0, v1, v2, _, _, _ = f.v.tolist()
        a0, a1, a2, _, _, _ = f.dJdq.tolist()
        c, dc, dd = self._c, self._dc, self._dJdq
        for i, (n0, n1, n2) in enumerate(self._n):
            c[i] = n0 * p0 + n1 * p1 + n2 * p2
            dc[i] = n0 * v0 + n1 * v1 + n2 * v2
            dd[i] = n0 * a0 + n1 * a1 + n2 * a2
