"""Rotational limit: angle between a frame axis and a reference plane (thesis eq. 4.20-4.24).

A unit axis ``u = R u_local`` of a robot frame may not leave a world-fixed plane by more than
``θ_max``. The plane is given by its unit normal ``n`` (the thesis's ``u_k,ref``).

**Signed angle.** The thesis measures the unsigned angle between ``u`` and its projection
``p = n × (u × n)`` onto the plane, ``θ = atan2(‖u × p‖, u · p)`` (eq. 4.21), and uses
``u_θ = (p × u) / ‖p × u‖`` (eq. 4.23). Both are undefined at ``θ = 0`` (``u`` in the plane, the
usual, admissible state). Since ``p × u = (u · n)(u × n)``, the same limit is written here with the
*signed* angle

    θ_s = atan2(u · n, ‖u × n‖) ∈ [-90°, 90°],   -θ_max ≤ θ_s ≤ θ_max  ⇔  |θ| ≤ θ_max,

one row with both bounds (asymmetric bounds are allowed). Its rate is ``θ̇_s = eᵀ ω`` with
``e = (u × n) / ‖u × n‖`` (``sin θ_s = u · n`` gives ``cos θ_s θ̇_s = (ω × u) · n = ω · (u × n)`` and
``‖u × n‖ = cos θ_s``), which is the thesis's ``u_θ`` up to the sign of ``θ``, so
``J_c = eᵀ J_ω`` (eq. 4.24). This is smooth at ``θ_s = 0``.

**Drift.** ``θ̈_s = eᵀ ω̇ + ėᵀ ω`` with ``ω̇ = J_ω q̈ + α``, ``w = u × n``, ``ẇ = (ω × u) × n`` and
``ė = (I - e eᵀ) ẇ / ‖w‖``, so ``J̇_c q̇ = eᵀ α + (ωᵀ ẇ - (eᵀ ω)(eᵀ ẇ)) / ‖w‖``.

**Pole** (``u = ±n``, ``θ_s = ±90°``, always past a limit since ``|θ_max| < 90°``): ``e`` is
undefined. Below ``‖w‖ < 1e-6`` the last well-defined ``e`` (made perpendicular to ``u``) is
kept, else a fixed perpendicular; the ``ė`` term is dropped. Any rotation about such an ``e``
moves ``u`` off the pole and the direction stays continuous when ``u`` leaves it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from service.config.base import Angle
from service.constraints.frame_rows import (
    DEGENERATE,
    axis_vector,
    check_axis,
    cross3,
    dot3,
    norm3,
    perpendicular,
    vector3,
    vector3_problem,
)
from service.constraints.shaped import ShapedConstraint
from service.constraints.shaping import AngularMotionLimitsConfig, ShapingLimits, make_limits
from service.errors import ConfigError
from service.model.snapshot import FloatArray, ModelSnapshot

if TYPE_CHECKING:
    from service.model.robot_model import RobotModel

class RotationalPlaneConfig(AngularMotionLimitsConfig):
    """YAML keys of a rotational plane limit (plus the motion keys, angles in rad or ``{deg:}``).

    Attributes:
        kind: ``rotational_plane``.
        name: Constraint name.
        frame: Robot frame: URDF name or role.
        axis: The frame axis ``u_local`` that is limited: ``x``/``y``/``z`` or 3 numbers (frame
            coordinates).
        normal: Unit normal ``n`` of the reference plane, world coordinates (normalised).
        max: Upper bound of the signed angle ``θ_s`` [rad], in (-90°, 90°).
        min: Lower bound of ``θ_s`` [rad], in (-90°, max); default ``-max``.
    """

    kind: Literal["rotational_plane"]
    name: str = Field(min_length=1)
    frame: str = Field(min_length=1)
    axis: Literal["x", "y", "z"] | list[float] = "z"
    normal: list[float]
    max: Angle
    min: Angle | None = None

    @field_validator("axis")
    @classmethod
    def _axis(cls, value: str | list[float]) -> str | list[float]:
        return check_axis(value)

    @field_validator("normal")
    @classmethod
    def _normal(cls, value: list[float]) -> list[float]:
        problem = vector3_problem(value, normalize=True)
        if problem:
            raise ValueError(problem)
        return value

    @model_validator(mode="after")
    def _range(self) -> RotationalPlaneConfig:
        lo = -self.max if self.min is None else self.min
        if not -math.pi / 2 < lo < self.max < math.pi / 2:
            raise ValueError(
                f"expected -90° < min < max < 90°, got min {math.degrees(lo):.6g}°, "
                f"max {math.degrees(self.max):.6g}°"
            )
        return self

    def build(self, model: RobotModel) -> RotationalPlaneConstraint:
        """Create the constraint for ``model``."""
        where = f"constraint {self.name!r}: "
        lim = make_limits(
            1, c_min=-self.max if self.min is None else self.min, c_max=self.max, where=where,
            **self.motion_kwargs(),
        )
        return RotationalPlaneConstraint(
            model.nv, self.frame, axis_vector(self.axis, where + "axis"),
            vector3(self.normal, where + "normal", normalize=True), lim, name=self.name,
        )


class RotationalPlaneConstraint(ShapedConstraint):
    """``θ_min ≤ θ_s ≤ θ_max``: signed angle between a frame axis and a world plane (one row).

    Args:
        nv: Number of joints.
        frame: Frame name or role (tracked by the robot model).
        axis: Unit axis in frame coordinates, shape (3,).
        normal: Unit plane normal in world coordinates, shape (3,).
        limits: Limits of the row [rad, rad/s, rad/s²].
        name: Constraint name.
    """

    def __init__(
        self,
        nv: int,
        frame: str,
        axis: FloatArray,
        normal: FloatArray,
        limits: ShapingLimits,
        *,
        name: str = "rotational_plane",
    ) -> None:
        if limits.dim != 1:
            raise ConfigError(f"constraint {name!r}: expected limits for 1 row, got {limits.dim}")
        super().__init__(name, nv, limits)
        self.frame = frame
        self.axis_local = vector3(axis, f"constraint {name!r}: axis", normalize=True)
        self.normal = vector3(normal, f"constraint {name!r}: normal", normalize=True)
        self.direction = np.zeros(3)
        """The row's rotation direction ``e`` of the last cycle (world)."""
        self.degenerate = False
        """True when the last cycle used the fallback direction (axis along the normal)."""
        self._has_last = False
        self._u = np.zeros(3)
        self._w = np.zeros(3)
        self._wu = np.zeros(3)
        self._wd = np.zeros(3)
        self._hint = np.zeros(3)

    @property
    def frames(self) -> tuple[str, ...]:
        """The one frame the limit reads."""
        return (self.frame,)

    def _update(self, snap: ModelSnapshot) -> None:
        f = snap.frame(self.frame)
        u, w, e, n = self._u, self._w, self.direction, self.normal
        np.dot(f.R, self.axis_local, out=u)
        cross3(u, n, w)
        cw = norm3(w)
        self._c[0] = math.atan2(dot3(u, n), cw)
        omega, alpha = f.v[3:], f.dJdq[3:]
        if cw > DEGENERATE:
            np.divide(w, cw, out=e)
            cross3(omega, u, self._wu)
            cross3(self._wu, n, self._wd)  # ẇ = (ω × u) × n
            wd = self._wd
            curv = (dot3(omega, wd) - dot3(e, omega) * dot3(e, wd)) / cw
            self._has_last = True
            self.degenerate = False
        else:
            np.copyto(self._hint, e)
            perpendicular(u, self._hint if self._has_last else None, e)
            curv = 0.0
            self.degenerate = True
        np.dot(e, f.J[3:], out=self._J[0])
        self._dc[0] = dot3(e, omega)
        self._dJdq[0] = dot3(e, alpha) + curv
