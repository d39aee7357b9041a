"""Joint position, velocity and acceleration limits: the SJS joint-space constraint (eq. 3.11-3.17).

One row per joint: ``c = q``, ``J_c = I``, ``J̇_c q̇ = 0``; the box comes from `shape_box`.
The position limits are virtual limits (thesis ch. 3.3: set at a safe distance from the
hardware stops); the scenario gives them (Tables 3.1, 4.1, 6.1), else the robot's hardware limits
shrunk by ``position_margin`` are used.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field

from service.config.base import Angle, AngleList, StrictModel
from service.constraints.shaped import ShapedConstraint
from service.constraints.shaping import DEFAULT_RECOVERY_RATE, ShapingLimits, make_limits
from service.errors import ConfigError
from service.model.snapshot import ModelSnapshot

if TYPE_CHECKING:
    from service.model.robot_model import RobotModel

DEFAULT_JOINT_ACCELERATION = math.radians(300.0)
"""Joint acceleration limit [rad/s²] when neither scenario nor robot gives one (Tables 3.1, 4.1)."""


class JointLimitsConfig(StrictModel):
    """YAML keys of the joint-limit (SJS) constraint; every list has one value per joint.

    Attributes:
        kind: ``joint_limits``.
        name: Constraint name.
        position_min: Lower virtual limits [rad] (``{deg: [...]}`` allowed); default: hardware
            lower limits + ``position_margin``.
        position_max: Upper virtual limits [rad]; default: hardware upper limits -
            ``position_margin``.
        position_margin: Distance from the hardware limits used for defaults [rad] (Table 6.1 is
            the iiwa's hardware range with 5°).
        velocity_max: Upper velocity limits [rad/s]; default: hardware velocity limits.
        velocity_min: Lower velocity limits [rad/s]; default ``-velocity_max``.
        acceleration_max: Upper acceleration limits [rad/s²]; default: the robot's
            ``acceleration_max``, else 300°/s².
        acceleration_min: Lower acceleration limits [rad/s²]; default ``-acceleration_max``.
        recovery_rate: ``ω`` [1/s] of the return past a limit (see `shape_box`).
        braking_fraction: ``κ ∈ (0, 1]`` of the velocity shaping (see `shape_box`).
    """

    kind: Literal["joint_limits"]
    name: str = Field(default="joint_limits", min_length=1)
    position_min: AngleList | None = None
    position_max: AngleList | None = None
    position_margin: Angle = Field(default=0.0, ge=0.0)
    velocity_max: AngleList | None = None
    velocity_min: AngleList | None = None
    acceleration_max: AngleList | None = None
    acceleration_min: AngleList | None = None
    recovery_rate: float = Field(default=DEFAULT_RECOVERY_RATE, gt=0.0, allow_inf_nan=False)
    braking_fraction: float = Field(default=1.0, gt=0.0, le=1.0)

    def limits(self, model: RobotModel) -> ShapingLimits:
        """Resolve the defaults against ``model`` and validate.

        Raises:
            ConfigError: On a wrong number of values or inconsistent limits.
        """
        n = model.nv
        where = f"constraint {self.name!r}: "
        for key in (
            "position_min", "position_max", "velocity_max", "velocity_min",
            "acceleration_max", "acceleration_min",
        ):
            value = getattr(self, key)
            if value is not None and len(value) != n:
                raise ConfigError(f"{where}{key}: expected {n} values (one per joint), got {len(value)}")
        q_min = (
            np.asarray(model.q_min) + self.position_margin
            if self.position_min is None else np.array(self.position_min)
        )
        q_max = (
            np.asarray(model.q_max) - self.position_margin
            if self.position_max is None else np.array(self.position_max)
        )
        v_max = np.asarray(model.dq_max) if self.velocity_max is None else np.array(self.velocity_max)
        v_min = -v_max if self.velocity_min is None else np.array(self.velocity_min)
        hw_acc = model.cfg.limits.acceleration_max
        if self.acceleration_max is not None:
            a_max = np.array(self.acceleration_max)
        elif hw_acc is not None:
            a_max = np.array(hw_acc, dtype=float)
        else:
            a_max = np.full(n, DEFAULT_JOINT_ACCELERATION)
        a_min = -a_max if self.acceleration_min is None else np.array(self.acceleration_min)
        return make_limits(
            n, c_min=q_min, c_max=q_max, v_min=v_min, v_max=v_max, a_min=a_min, a_max=a_max,
            recovery_rate=self.recovery_rate, braking_fraction=self.braking_fraction, where=where,
        )

    def build(self, model: RobotModel) -> JointLimitConstraint:
        """Create the constraint for ``model``."""
        return JointLimitConstraint(model.nv, self.limits(model), name=self.name)


class JointLimitConstraint(ShapedConstraint):
    """Joint limits in joint space (SJS, thesis ch. 3.3): ``c = q``, ``J_c = I ∈ R^{nv×nv}``.

    Args:
        nv: Number of joints.
        limits: Row limits, one row per joint [rad, rad/s, rad/s²].
        name: Constraint name.
    """

    constant_jacobian = True

    def __init__(self, nv: int, limits: ShapingLimits, *, name: str = "joint_limits") -> None:
        if limits.dim != nv:
            raise ConfigError(f"constraint {name!r}: expected limits for {nv} joints, got {limits.dim}")
        super().__init__(name, nv, limits)
        np.copyto(self._J, np.eye(nv))

    def _update(self, snap: ModelSnapshot) -> None:
        np.copyto(self._c, snap.q)
        np.copyto(self._dc, snap.dq)
