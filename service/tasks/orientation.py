"""Orientation task: a frame's orientation towards a target, on selected world axes.

The error is the quaternion error ``e = log(q_d ⊗ q̄)`` (world axes, shortest path, sign-safe;
see `service.tasks.quaternion`), ``ė = ω_d - ω`` with ``ω_d = 0``. ``J`` and ``J̇ q̇`` are the
selected rows of the frame's angular Jacobian and angular acceleration at ``q̈ = 0`` (world
axes). OSC: ``ω̇_cmd = K e + D ė``; IWIS as for positions. ``max_speed`` [rad/s] applies the
speed-limited goal reaching of eq. 4.27-4.28 to the rotation.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from service.config.base import AngleList
from service.model.snapshot import ModelSnapshot
from service.tasks.base import ImpedanceKind, TaskTerms
from service.tasks.impedance import ImpedanceGainsConfig
from service.tasks.quaternion import (
    matrix_from_rpy,
    orientation_error,
    quat_from_matrix,
)
from service.tasks.selected_impedance import Axis, SelectedImpedanceTask, all_axes, axis_indices

if TYPE_CHECKING:
    from service.model.robot_model import RobotModel
    from service.model.snapshot import FloatArray


class OrientationTaskConfig(ImpedanceGainsConfig):
    """YAML keys of an orientation task.

    Attributes:
        kind: ``orientation``.
        name: Task name.
        frame: URDF frame name or role.
        axes: Controlled world axes of the rotation error, e.g. ``[x, y]``; default all three.
        quaternion_wxyz: Target orientation as a quaternion ``[w, x, y, z]`` (normalised).
        rpy: Target as fixed-axis roll, pitch, yaw [rad] (``{deg: [...]}`` allowed),
            ``R = R_z R_y R_x``. Neither given: hold the orientation at reset.
        max_speed: Speed limit of the rotation [rad/s] (eq. 4.28); omitted: none.
    """

    kind: Literal["orientation"]
    name: str = Field(default="orientation", min_length=1)
    frame: str = Field(default="tcp", min_length=1)
    axes: list[Axis] = Field(default_factory=all_axes, min_length=1)
    quaternion_wxyz: list[float] | None = None
    rpy: AngleList | None = None
    max_speed: float | None = Field(default=None, gt=0.0)

    @field_validator("quaternion_wxyz")
    @classmethod
    def _unit(cls, value: list[float] | None) -> list[float] | None:
        if value is None:
            return None
        if len(value) != 4 or not all(math.isfinite(v) for v in value):
            raise ValueError(f"expected 4 finite values [w, x, y, z], got {value}")
        norm = math.sqrt(sum(v * v for v in value))
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(f"expected a unit quaternion, norm is {norm:.6g}")
        return [v / norm for v in value]

    @model_validator(mode="after")
    def _one_target(self) -> OrientationTaskConfig:
        if self.quaternion_wxyz is not None and self.rpy is not None:
            raise ValueError("give at most one of quaternion_wxyz and rpy")
        if self.rpy is not None and len(self.rpy) != 3:
            raise ValueError(f"rpy: expected 3 values, got {len(self.rpy)}")
        return self

    def target_quaternion(self) -> FloatArray | None:
        """The configured target ``[w, x, y, z]``, or ``None`` (hold)."""
        if self.quaternion_wxyz is not None:
            q = np.array(self.quaternion_wxyz, dtype=float)
            return q if q[0] >= 0.0 else -q
        if self.rpy is not None:
            return quat_from_matrix(matrix_from_rpy(np.array(self.rpy, dtype=float)))
        return None

    def build(self, model: RobotModel) -> OrientationTask:
        """Create the task for ``model``."""
        where = f"task {self.name!r}: "
        rows = axis_indices(self.axes, f"{where}axes")
        K, D = self.resolve(len(rows), where=where)
        return OrientationTask(
            model.nv,
            frame=self.frame,
            rows=rows,
            target=self.target_quaternion(),
            stiffness=K,
            damping=D,
            kind=self.impedance,
            max_speed=math.inf if self.max_speed is None else self.max_speed,
            name=self.name,
        )


class OrientationTask(SelectedImpedanceTask):
    """Orientation of a frame on selected world axes, quaternion error.

    Args:
        nv: Number of joints.
        frame: Frame (URDF name or role).
        rows: Selected world axes of the rotation error (0 = x, 1 = y, 2 = z).
        target: Target ``q_d = [w, x, y, z]``; ``None``: hold the orientation at reset.
        stiffness: ``K ∈ R^k`` (OSC [1/s²], IWIS [Nm/rad]).
        damping: OSC ``D ∈ R^k`` [1/s]; IWIS damping ratios ξ.
        kind: OSC or IWIS.
        max_speed: Speed limit [rad/s] (``inf``: none).
        name: Task name.

    Attributes:
        q_d: Target quaternion ``[w, x, y, z]``.
        error_full: Full 3-D rotation error of the last cycle [rad], world axes.
    """

    def __init__(
        self,
        nv: int,
        *,
        frame: str,
        rows: list[int],
        target: FloatArray | None = None,
        stiffness: FloatArray,
        damping: FloatArray,
        kind: ImpedanceKind = ImpedanceKind.OSC,
        max_speed: float = math.inf,
        name: str = "orientation",
    ) -> None:
        super().__init__(
            name,
            nv,
            frame,
            rows,
            stiffness,
            damping,
            kind,
            speed_limited=not math.isinf(max_speed),
        )
        self.max_speed = max_speed
        self._hold = target is None
        self.q_d = np.array([1.0, 0.0, 0.0, 0.0]) if target is None else target.copy()
        self._anchored = not self._hold
        self._q = np.zeros(4)
        self._qtmp = np.zeros(4)
        self.error_full = np.zeros(3)
        self._zero = np.zeros(self.dim)
        self._ang = 3 + self.rows
        self._ev = self.error_full

    def reset(self, snap: ModelSnapshot, t: float) -> None:
        """Hold the current orientation if no target was configured."""
        if self._hold:
            quat_from_matrix(snap.frame(self.frame).R, out=self.q_d)
        self._anchored = True

    def compute(self, snap: ModelSnapshot, t: float) -> TaskTerms:
        """Refresh the terms at time ``t`` [s]."""
        fs = snap.frame(self.frame)
        if not self._anchored:
            self.reset(snap, t)
        quat_from_matrix(fs.R, out=self._q)
        orientation_error(self.q_d, self._q, out=self.error_full, tmp=self._qtmp)
        if self._contiguous:  # views of the block of rows, bound once per frame state
            if fs is not self._bound:
                self._bind(fs, 3)
                r0 = int(self.rows[0])
                self._ev = self.error_full[r0 : r0 + self.dim]
            np.copyto(self._J, self._Jv)
            np.copyto(self._dJdq, self._dJv)
            np.copyto(self._e, self._ev)
            np.negative(self._vv, out=self._de)
        else:
            fs.J.take(self._ang, 0, out=self._J)
            fs.dJdq.take(self._ang, out=self._dJdq)
            self.error_full.take(self.rows, out=self._e)
            np.negative(fs.v.take(self._ang, out=self._de), out=self._de)
        self._apply_impedance(snap, self._zero, self.max_speed)
        return self._terms
