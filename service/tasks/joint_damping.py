"""Joint damping task ``q̈ = -D q̇`` (``J = I``): the usual lowest-priority task.

It reduces the kinetic energy in whatever null space the tasks above leave (thesis ch. 4.6.1,
``ẍ₂ = -D₂ q̇``). It is always realised as OSC (a commanded acceleration); IWIS would need a
stiffness to build its damping from.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field, field_validator

from service.config.base import StrictModel
from service.errors import check_shape
from service.model.snapshot import FloatArray, ModelSnapshot
from service.tasks.base import ImpedanceKind, Task, TaskTerms
from service.tasks.impedance import broadcast_gain

if TYPE_CHECKING:
    from service.model.robot_model import RobotModel


class JointDampingTaskConfig(StrictModel):
    """YAML keys of a joint damping task.

    Attributes:
        kind: ``joint_damping``.
        name: Task name.
        damping: ``D`` [1/s], scalar or one per joint (the thesis quotes 10).
    """

    kind: Literal["joint_damping"]
    name: str = Field(default="damping", min_length=1)
    damping: float | list[float] = 10.0

    @field_validator("damping")
    @classmethod
    def _non_negative(cls, value: float | list[float]) -> float | list[float]:
        values = [value] if isinstance(value, int | float) else value
        if any(not (np.isfinite(v) and v >= 0.0) for v in values):
            raise ValueError(f"every value must be finite and >= 0, got {value}")
        return value

    def build(self, model: RobotModel) -> JointDampingTask:
        """Create the task for ``model``."""
        D = broadcast_gain(f"task {self.name!r}: damping", self.damping, model.nv)
        return JointDampingTask(model.nv, damping=D, name=self.name)


class JointDampingTask(Task):
    """``q̈_cmd = -D q̇`` with ``J = I`` and ``J̇ q̇ = 0``.

    Args:
        nv: Number of joints.
        damping: ``D ∈ R^nv`` [1/s].
        name: Task name.
    """

    zero_drift = True  # J = I: J̇ q̇ = 0

    def __init__(self, nv: int, *, damping: FloatArray, name: str = "damping") -> None:
        super().__init__(name, nv, nv, ImpedanceKind.OSC)
        check_shape("damping", damping, (nv,))
        np.copyto(self._J, np.eye(nv))
        self._D[:] = damping

    def compute(self, snap: ModelSnapshot, t: float) -> TaskTerms:
        """Refresh ``ė = -q̇`` and ``q̈_cmd = -D q̇``."""
        np.negative(snap.dq, out=self._de)
        np.multiply(self._D, self._de, out=self._ddx)
        return self._terms
