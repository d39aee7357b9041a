"""Cartesian position task: selected world coordinates of a frame's origin follow a reference.

``J`` = the selected rows of the frame's linear Jacobian (LOCAL_WORLD_ALIGNED),
``J̇ q̇`` = the selected rows of its classical acceleration at ``q̈ = 0``, ``e = x_d - x``,
``ė = ẋ_d - ẋ``; OSC: ``ẍ_cmd = ẍ_d + K e + D ė`` (eq. 2.12, unit mass), IWIS: the solver
realises ``f = Λ ẍ_d + K e + D(Λ, K, ξ) ė`` (eq. 2.14-2.16). A reference's ``max_speed``
applies the speed-limited goal reaching of eq. 4.27-4.28 / 5.3-5.6.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field

from service.model.snapshot import FrameState, ModelSnapshot
from service.references.base import Reference
from service.references.factory import ReferenceConfig, build_reference
from service.references.goal import GoalReference
from service.tasks.base import ImpedanceKind, TaskTerms
from service.tasks.impedance import ImpedanceGainsConfig
from service.tasks.selected_impedance import Axis, SelectedImpedanceTask, all_axes, axis_indices

if TYPE_CHECKING:
    from service.model.robot_model import RobotModel
    from service.model.snapshot import FloatArray


class CartesianPositionTaskConfig(ImpedanceGainsConfig):
    """YAML keys of a Cartesian position task.

    Attributes:
        kind: ``cartesian_position``.
        name: Task name.
        frame: URDF frame name or role (``tcp``, ``flange``, ``elbow``).
        coordinates: Controlled world coordinates, e.g. ``[x, z]``; default all three.
        reference: A reference (``goal``, ``circle``, ``waypoints``, ``polygon``); omitted: hold
            the position at reset.
    """

    kind: Literal["cartesian_position"]
    name: str = Field(default="position", min_length=1)
    frame: str = Field(default="tcp", min_length=1)
    coordinates: list[Axis] = Field(default_factory=all_axes, min_length=1)
    reference: ReferenceConfig | None = None

    def build(self, model: RobotModel) -> CartesianPositionTask:
        """Create the task for ``model``."""
        where = f"task {self.name!r}: "
        rows = axis_indices(self.coordinates, f"{where}coordinates")
        K, D = self.resolve(len(rows), where=where)
        ref: Reference = (
            GoalReference(3) if self.reference is None else build_reference(self.reference, 3, rows)
        )
        return CartesianPositionTask(
            model.nv,
            frame=self.frame,
            rows=rows,
            reference=ref,
            stiffness=K,
            damping=D,
            kind=self.impedance,
            name=self.name,
        )


class CartesianPositionTask(SelectedImpedanceTask):
    """Position of a frame's origin on selected world axes.

    Args:
        nv: Number of joints.
        frame: Frame (URDF name or role).
        rows: Selected world axes (0 = x, 1 = y, 2 = z).
        reference: A 3-D position reference [m].
        stiffness: ``K ∈ R^k`` (OSC [1/s²], IWIS [N/m]).
        damping: OSC ``D ∈ R^k`` [1/s]; IWIS damping ratios ξ.
        kind: OSC or IWIS.
        name: Task name.
    """

    def __init__(
        self,
        nv: int,
        *,
        frame: str,
        rows: list[int],
        reference: Reference,
        stiffness: FloatArray,
        damping: FloatArray,
        kind: ImpedanceKind = ImpedanceKind.OSC,
        name: str = "position",
    ) -> None:
        super().__init__(
            name,
            nv,
            frame,
            rows,
            stiffness,
            damping,
            kind,
            speed_limited=not np.isinf(reference.max_speed),
        )
        self.reference = reference
        self._ddx_d = np.zeros(self.dim)
        self._xv = self._dxv = self._ddxv = self._ddx_d
        self._anchored = False
        self._snap: ModelSnapshot | None = None
        self._fs: FrameState  # set with _snap on the first cycle

    def reset(self, snap: ModelSnapshot, t: float) -> None:
        """Anchor the reference on the frame's current position."""
        self.reference.reset(t, snap.frame(self.frame).p)
        self._anchored = True

    def compute(self, snap: ModelSnapshot, t: float) -> TaskTerms:
        """Refresh the terms at time ``t`` [s]."""
        if snap is self._snap:  # a model hands out one snapshot, refreshed in place
            fs = self._fs
        else:
            fs = self._fs = snap.frame(self.frame)
            self._snap = snap
        if not self._anchored:
            self.reset(snap, t)
        ref = self.reference
        ref.update(t, fs.p)
        if self._contiguous:  # views of the block of rows, bound once per frame state
            if fs is not self._bound:
                self._bind(fs, 0)
                r0 = int(self.rows[0])
                sl = slice(r0, r0 + self.dim)
                self._xv, self._dxv, self._ddxv = ref.x[sl], ref.dx[sl], ref.ddx[sl]
                # J and J̇ q̇ are the frame's rows themselves (read-only views the model
                # refreshes in place): no copy per cycle.
                self._terms = self._terms._replace(J=self._Jv, dJdq=self._dJv)
            np.subtract(self._xv, self._pv, out=self._e)
            np.subtract(self._dxv, self._vv, out=self._de)
            self._apply_impedance(snap, self._ddxv, ref.max_speed, ref.extra_distance)
            return self._terms
        r = self.rows
        if self._terms.J is not self._J:  # pragma: no cover - rows are fixed at construction
            self._terms = self._terms._replace(J=self._J, dJdq=self._dJdq)
        fs.J.take(r, 0, out=self._J)
        fs.dJdq.take(r, out=self._dJdq)
        sel = self._tmp
        ref.x.take(r, out=self._e)
        self._e -= fs.p.take(r, out=sel)
        ref.dx.take(r, out=self._de)
        self._de -= fs.v.take(r, out=sel)
        ref.ddx.take(r, out=self._ddx_d)
        self._apply_impedance(snap, self._ddx_d, ref.max_speed, ref.extra_distance)
        return self._terms
