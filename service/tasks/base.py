"""The task interface.

A task owns preallocated buffers of fixed size ``dim`` and refreshes them from the per-cycle
`ModelSnapshot` in `Task.compute`; solvers only read the returned `TaskTerms`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from enum import StrEnum
from typing import ClassVar, NamedTuple

import numpy as np

from service.model.snapshot import FloatArray, ModelSnapshot


class ImpedanceKind(StrEnum):
    """How a task's impedance is realised (thesis ch. 2.1)."""

    OSC = "osc"
    """Operational space control, unit-mass inertia shaping (eq. 2.12)."""
    IWIS = "iwis"
    """Impedance without inertia shaping (eq. 2.14), damping by double diagonalisation."""


class TaskTerms(NamedTuple):
    """What a task hands to a solver each cycle (views of the task's buffers).

    Attributes:
        J: Task Jacobian ``J ∈ R^{k×nv}``.
        dJdq: ``J̇ q̇ ∈ R^k`` [task units/s²].
        ddx: Commanded task acceleration ``ẍ_cmd ∈ R^k`` for OSC (reference acceleration plus
            unit-mass stiffness and damping terms); for IWIS the desired acceleration of the
            reference only (the impedance is in ``stiffness``/``damping``).
        error: Task error ``e = x_d - x ∈ R^k`` [m or rad].
        derror: Task velocity error ``ė = ẋ_d - ẋ ∈ R^k``.
        stiffness: Diagonal stiffness ``K ∈ R^k`` (unit-mass for OSC, physical for IWIS).
        damping: Diagonal damping ``D ∈ R^k`` (unit-mass for OSC; IWIS: damping ratios ξ).
    """

    J: FloatArray
    dJdq: FloatArray
    ddx: FloatArray
    error: FloatArray
    derror: FloatArray
    stiffness: FloatArray
    damping: FloatArray


class Task(ABC):
    """A task of fixed dimension ``dim`` for a robot with ``nv`` joints.

    Args:
        name: Unique name (used in reports and diagnostics).
        dim: Number of task coordinates k.
        nv: Number of robot joints.
        kind: OSC or IWIS.
    """

    zero_drift: ClassVar[bool] = False
    """True for tasks whose ``J̇ q̇`` is identically zero (a constant Jacobian): a solver may then
    use ``ẍ_cmd`` itself as ``ẍ_cmd - J̇ q̇``."""

    def __init__(
        self, name: str, dim: int, nv: int, kind: ImpedanceKind = ImpedanceKind.OSC
    ) -> None:
        self.name = name
        self.dim = dim
        self.nv = nv
        self.kind = kind
        self._J = np.zeros((dim, nv))
        self._dJdq = np.zeros(dim)
        self._ddx = np.zeros(dim)
        self._e = np.zeros(dim)
        self._de = np.zeros(dim)
        self._K = np.zeros(dim)
        self._D = np.zeros(dim)
        self._terms = TaskTerms(self._J, self._dJdq, self._ddx, self._e, self._de, self._K, self._D)

    @property
    def frames(self) -> tuple[str, ...]:
        """Frames (URDF names or roles) this task reads from the snapshot."""
        return ()

    @abstractmethod
    def compute(self, snap: ModelSnapshot, t: float) -> TaskTerms:
        """Refresh and return the task terms at time ``t`` [s] from the snapshot."""

    def reset(self, snap: ModelSnapshot, t: float) -> None:  # noqa: B027 - optional hook
        """Re-anchor references on the current state (called once before the first cycle)."""
