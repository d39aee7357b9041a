"""Joint posture task: an impedance in joint space around a desired posture ``q_d``.

``J = I``, ``J̇ q̇ = 0``, ``e = q_d - q``, ``ė = q̇_d - q̇`` (with ``q̇_d = q̈_d = 0``) and, for
OSC, ``q̈_cmd = q̈_d + K e + D ė``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field

from service.config.base import AngleList
from service.errors import ConfigError, check_shape
from service.model.snapshot import FloatArray, ModelSnapshot
from service.tasks.base import ImpedanceKind, Task, TaskTerms
from service.tasks.impedance import ImpedanceGainsConfig

if TYPE_CHECKING:
    from service.model.robot_model import RobotModel


class JointPostureTaskConfig(ImpedanceGainsConfig):
    """YAML keys of a joint posture task.

    Attributes:
        kind: ``joint_posture``.
        name: Task name.
        target: Desired posture [rad] (one per joint; YAML may write ``{deg: [...]}``); omitted
            or null: hold the posture at reset (start of the run).
    """

    kind: Literal["joint_posture"]
    name: str = Field(default="posture", min_length=1)
    target: AngleList | None = None

    def build(self, model: RobotModel) -> JointPostureTask:
        """Create the task for ``model``."""
        K, D = self.resolve(model.nv, where=f"task {self.name!r}: ")
        target = None
        if self.target is not None:
            if len(self.target) != model.nv:
                raise ConfigError(
                    f"task {self.name!r}: target: expected {model.nv} values, "
                    f"got {len(self.target)}"
                )
            target = np.array(self.target, dtype=float)
        return JointPostureTask(
            model.nv, target=target, stiffness=K, damping=D, kind=self.impedance, name=self.name
        )


class JointPostureTask(Task):
    """Joint-space impedance towards a posture ``q_d`` (highest-level usage: a secondary task).

    Args:
        nv: Number of joints.
        target: Desired posture ``q_d`` [rad], shape (nv,); ``None`` holds the posture at reset.
        stiffness: ``K ∈ R^nv``; OSC: [1/s²], IWIS: [Nm/rad].
        damping: ``D ∈ R^nv``; OSC: [1/s], IWIS: damping ratios ξ.
        kind: OSC or IWIS.
        name: Task name.
    """

    zero_drift = True  # J = I: J̇ q̇ = 0

    def __init__(
        self,
        nv: int,
        *,
        target: FloatArray | None = None,
        stiffness: FloatArray,
        damping: FloatArray,
        kind: ImpedanceKind = ImpedanceKind.OSC,
        name: str = "posture",
    ) -> None:
        super().__init__(name, nv, nv, kind)
        check_shape("stiffness", stiffness, (nv,))
        check_shape("damping", damping, (nv,))
        self._hold = target is None
        self.q_d = np.zeros(nv)
        if target is not None:
            check_shape("target", target, (nv,))
            self.q_d[:] = target
        self._anchored = not self._hold
        np.copyto(self._J, np.eye(nv))
        self._K[:] = stiffness
        self._D[:] = damping
        self._tmp = np.zeros(nv)

    def reset(self, snap: ModelSnapshot, t: float) -> None:
        """Hold the current posture if no target was configured."""
        if self._hold:
            np.copyto(self.q_d, snap.q)
        self._anchored = True

    def compute(self, snap: ModelSnapshot, t: float) -> TaskTerms:
        """Refresh ``e = q_d - q``, ``ė = -q̇`` and, for OSC, ``q̈_cmd = K e + D ė``."""
        if not self._anchored:
            self.reset(snap, t)
        np.subtract(self.q_d, snap.q, out=self._e)
        np.negative(snap.dq, out=self._de)
        if self.kind is ImpedanceKind.OSC:
            np.multiply(self._K, self._e, out=self._ddx)
            np.multiply(self._D, self._de, out=self._tmp)
            self._ddx += self._tmp
        else:
            self._ddx[:] = 0.0
        return self._terms
