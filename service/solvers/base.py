"""The common solver interface.

A solver is built once for a fixed task and constraint stack (so it can preallocate), then
called every cycle with the snapshot and the measured external torque. It returns the *total*
joint torque of the model's dynamics ``M q̈ + ν + g = τ + τ_ext``; the controller subtracts
the gravity the robot compensates itself before sending.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from service.constraints.base import Constraint
from service.model.snapshot import FloatArray, ModelSnapshot
from service.tasks.base import Task


@dataclass(slots=True)
class SolverDiagnostics:
    """Per-cycle solver diagnostics (buffers reused across cycles).

    Attributes:
        active: Per constraint row, 1 where the row is saturated/active, shape (m_total,).
        scaling: Per task scaling factor (1 = task fully realised), shape (n_tasks,).
        iterations: Saturation-loop or QP iterations of this cycle.
        stopped: True when the solver chose the stop strategy (conflicting constraints).
        events: Short event strings raised this cycle (cleared every cycle).
    """

    active: FloatArray
    scaling: FloatArray
    iterations: int = 0
    stopped: bool = False
    events: list[str] = field(default_factory=list)


@dataclass(slots=True)
class SolverResult:
    """Output of one solver call.

    Attributes:
        tau: Total joint torque [Nm], shape (nv,), including gravity ``g``.
        ddq: Joint acceleration the model predicts for ``tau`` (and τ_ext) [rad/s²], shape (nv,).
        diag: Diagnostics.
    """

    tau: FloatArray
    ddq: FloatArray
    diag: SolverDiagnostics


class Solver(ABC):
    """Base of all solvers.

    Args:
        nv: Number of joints.
        tasks: Task stack, highest priority first.
        constraints: Constraint stack.
    """

    name = "base"

    def __init__(self, nv: int, tasks: Sequence[Task], constraints: Sequence[Constraint]) -> None:
        self.nv = nv
        self.tasks = list(tasks)
        self.constraints = list(constraints)
        self.n_rows = sum(c.dim for c in self.constraints)
        self.result = SolverResult(
            tau=np.zeros(nv),
            ddq=np.zeros(nv),
            diag=SolverDiagnostics(active=np.zeros(self.n_rows), scaling=np.ones(len(self.tasks))),
        )

    @abstractmethod
    def solve(self, snap: ModelSnapshot, t: float, dt: float, tau_ext: FloatArray) -> SolverResult:
        """Compute the torque for this cycle.

        Args:
            snap: The cycle's model snapshot.
            t: Time [s].
            dt: Control period [s].
            tau_ext: Measured/estimated external joint torque [Nm], shape (nv,).
        """
