"""Rotational limit: a frame axis inside (or outside) a cone around a world axis (eq. 4.25-4.26).

A unit axis ``u = R u_local`` of a robot frame keeps the angle to a world-fixed unit cone axis
``a`` (the thesis's ``u_i,ref``) below ``θ_max``, which limits two rotational coordinates at once;
an optional ``θ_min`` keeps ``u`` outside a cone (the thesis's inverted cone for ``θ_max > 90°`` is
``θ_max`` itself, up to 180°). One row:

    c = θ = atan2(‖a × u‖, a · u) ∈ [0, π]   (eq. 4.25),

    θ̇ = eᵀ ω,  e = (a × u) / ‖a × u‖  (eq. 4.26),  J_c = eᵀ J_ω  (eq. 4.24),

(from ``cos θ = a · u``: ``-sin θ θ̇ = a · (ω × u) = -ω · (a × u)`` and ``‖a × u‖ = sin θ``).

**Drift.** With ``w = a × u``, ``ẇ = a × (ω × u)`` and ``ė = (I - e eᵀ) ẇ / ‖w‖``:
``J̇_c q̇ = eᵀ α + (ωᵀ ẇ - (eᵀ ω)(eᵀ ẇ)) / ‖w‖``. The second term is the curvature of the angle
near the cone axis (``≈ ω_⊥² cot θ``): the angle behaves like a distance to a point there.

**θ = 0 (and θ = π).** ``e`` is undefined where ``u = ±a``, and ``θ`` has no derivative there.
Two rules make the row well defined:

1. *Inactive far from the limits.* A side of the row is active only within ``activation`` of its
   bound (default: the larger of half the admissible range and, for a finite ``v_max``, 1.5 times
   the braking distance ``v_max² / (2 b)``, ``b`` the smaller acceleration limit). With
   ``θ_max`` alone the row is therefore inactive (``±inf``) around ``θ = 0``, where the
   coordinate is ill-conditioned, and no solver sees it. The price: the inactive zone limits
   nothing, so the bound holds if ``θ̇ ≤ √(2 b · activation)`` when the axis enters the active
   zone (the default covers ``θ̇ ≤ v_max``); an axis swept through the cone centre faster than
   that can overshoot ``θ_max``. Limit the speed elsewhere (joint limits) or raise
   ``activation``.
2. *Stable direction.* Where ``‖a × u‖ < 1e-6`` (needed when a ``θ_min`` bound, ``θ = π`` or a large
   activation makes such a point matter), the last well-defined ``e`` (made perpendicular to
   ``u``) is kept, else a fixed perpendicular of ``a``; the ``ė`` term is dropped. A rotation
   about any such ``e`` increases ``θ`` from 0 (and decreases it from π), so the box still
   pushes the axis the right way, and ``e`` is continuous when ``u`` leaves the singular point.
   No NaN can occur.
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


class RotationalConeConfig(AngularMotionLimitsConfig):
    """YAML keys of a cone limit (plus the motion keys, angles in rad or ``{deg: ...}``).

    Attributes:
        kind: ``rotational_cone``.
        name: Constraint name.
        frame: Robot frame: URDF name or role.
        axis: The frame axis ``u_local``: ``x``/``y``/``z`` or 3 numbers (frame coordinates).
        reference: The cone axis ``a``, world coordinates (normalised).
        max: ``θ_max`` [rad], in (0°, 180°).
        min: ``θ_min`` [rad], in [0°, max): keep ``u`` outside the cone of this half-angle;
            null: none.
        activation: Distance to a bound [rad] beyond which that side is inactive; default
            ``max((max - min)/2, 1.5 v_max²/(2 b))`` (``b`` the smaller acceleration limit; the
            second term only when ``v_max`` is finite).
    """

    kind: Literal["rotational_cone"]
    name: str = Field(min_length=1)
    frame: str = Field(min_length=1)
    axis: Literal["x", "y", "z"] | list[float] = "z"
    reference: list[float]
    max: Angle
    min: Angle | None = None
    activation: Angle | None = Field(default=None, ge=0.0)  # type: ignore[assignment]

    @field_validator("axis")
    @classmethod
    def _axis(cls, value: str | list[float]) -> str | list[float]:
        return check_axis(value)

    @field_validator("reference")
    @classmethod
    def _reference(cls, value: list[float]) -> list[float]:
        problem = vector3_problem(value, normalize=True)
        if problem:
            raise ValueError(problem)
        return value

    @model_validator(mode="after")
    def _range(self) -> RotationalConeConfig:
        lo = 0.0 if self.min is None else self.min
        if not (0.0 <= lo < self.max < math.pi and self.max > 0.0):
            raise ValueError(
                f"expected 0° <= min < max < 180°, got min {math.degrees(lo):.6g}°, "
                f"max {math.degrees(self.max):.6g}°"
            )
        return self

    def build(self, model: RobotModel) -> RotationalConeConstraint:
        """Create the constraint for ``model``."""
        where = f"constraint {self.name!r}: "
        kw = self.motion_kwargs()
        if self.activation is None:
            span = self.max - (0.0 if self.min is None else self.min)
            v = max(kw["v_max"], -kw["v_min"])
            brake = min(-kw["a_min"], kw["a_max"])
            braking = 1.5 * v * v / (2.0 * brake) if math.isfinite(v) else 0.0
            kw["activation"] = max(0.5 * span, braking)
        lim = make_limits(
            1, c_min=-math.inf if self.min is None else self.min, c_max=self.max, where=where, **kw
        )
        return RotationalConeConstraint(
            model.nv, self.frame, axis_vector(self.axis, where + "axis"),
            vector3(self.reference, where + "reference", normalize=True), lim, name=self.name,
        )


class RotationalConeConstraint(ShapedConstraint):
    """``θ_min ≤ θ ≤ θ_max``: angle between a frame axis and a world cone axis (one row).

    Args:
        nv: Number of joints.
        frame: Frame name or role (tracked by the robot model).
        axis: Unit axis in frame coordinates, shape (3,).
        reference: Unit cone axis in world coordinates, shape (3,).
        limits: Limits of the row [rad, rad/s, rad/s²].
        name: Constraint name.
    """

    def __init__(
        self,
        nv: int,
        frame: str,
        axis: FloatArray,
        reference: FloatArray,
        limits: ShapingLimits,
        *,
        name: str = "rotational_cone",
    ) -> None:
        if limits.dim != 1:
            raise ConfigError(f"constraint {name!r}: expected limits for 1 row, got {limits.dim}")
        super().__init__(name, nv, limits)
        self.frame = frame
        self.axis_local = vector3(axis, f"constraint {name!r}: axis", normalize=True)
        self.reference = vector3(reference, f"constraint {name!r}: reference", normalize=True)
        self.direction = np.zeros(3)
        """The row's rotation direction ``e`` of the last cycle (world)."""
        self.degenerate = False
        """True when the last cycle used the fallback direction (axis along ``±a``)."""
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
        u, w, e, a = self._u, self._w, self.direction, self.reference
        np.dot(f.R, self.axis_local, out=u)
        cross3(a, u, w)
        sw = norm3(w)
        self._c[0] = math.atan2(sw, dot3(a, u))
        omega, alpha = f.v[3:], f.dJdq[3:]
        if sw > DEGENERATE:
            np.divide(w, sw, out=e)
            cross3(omega, u, self._wu)
            cross3(a, self._wu, self._wd)  # ẇ = a × (ω × u)
            wd = self._wd
            curv = (dot3(omega, wd) - dot3(e, omega) * dot3(e, wd)) / sw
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
