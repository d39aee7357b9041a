"""Soft hierarchy with successive null-space projectors (thesis eq. 2.21-2.24).

Each task computes its torque as if it were alone (eq. 2.12 / 2.14 without ``g``):

    τᵢ = Jᵢᵀ fᵢ,  fᵢ = Λᵢ (ẍᵢ - J̇ᵢ q̇ + Jᵢ M⁻¹ ν)          (OSC; IWIS adds K e + D ė)

and is projected through the product of the projectors of all tasks above it:

    N₁ˢᵘᶜ = I,  Nᵢ₊₁ˢᵘᶜ = Nᵢˢᵘᶜ (I - Jᵢᵀ J̄ᵢᵀ),  τ = Σ Nᵢˢᵘᶜ τᵢ + g   (eq. 2.22-2.24)

Only the first projector is idempotent, so a task can disturb every task above it except the
first (a soft hierarchy); in exchange no algorithmic singularity arises between tasks, and only
a task's own singularity needs the smooth inversion of eq. 2.32-2.38 (applied here to ``Λᵢ``).

With SJS the saturation task sits on top and the stack is projected into its null space:
``τ = τ_sat + N_sat τ_stack`` (Fig. 3.7); the stack itself does not change within a cycle, so
it is computed once per cycle.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from service.constraints.base import Constraint
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers.projector import ProjectorConfig, ProjectorSolver, _Level
from service.tasks.base import Task


class SuccessiveConfig(ProjectorConfig):
    """Configuration of `SuccessiveProjectorSolver` (``kind: successive``)."""

    kind: Literal["successive"] = "successive"


class SuccessiveProjectorSolver(ProjectorSolver):
    """Soft task hierarchy with successive projectors.

    Args:
        nv: Number of joints.
        tasks: Task stack, highest priority first.
        constraints: Constraint stack; when given, the SJS loop keeps every row in its box.
        config: Options.
    """

    name = "successive"

    def __init__(
        self,
        nv: int,
        tasks: Sequence[Task],
        constraints: Sequence[Constraint] = (),
        *,
        config: SuccessiveConfig | None = None,
    ) -> None:
        super().__init__(nv, tasks, constraints, config=config or SuccessiveConfig())
        n = nv
        self._Ns: list[FloatArray] = [self._eye] + [np.zeros((n, n)) for _ in self.levels[1:]]
        self._NN = np.zeros((n, n))
        self._tau_stack = np.zeros(n)

    def projector(self, i: int) -> FloatArray:
        """The successive projector ``Nᵢˢᵘᶜ`` of task ``i`` in the last call (read-only view)."""
        v = self._Ns[i].view()
        v.flags.writeable = False
        return v

    def _stack(self, snap: ModelSnapshot) -> None:
        """``τ_stack = Σ Nᵢˢᵘᶜ τᵢ`` (eq. 2.21-2.24, without g)."""
        Mi = snap.M_inv
        ts = self._tau_stack
        last = len(self.levels) - 1
        self.shortcut_used = False
        joint: _Level | None = None
        for i, lv in enumerate(self.levels):
            terms = lv.terms
            J = terms.J
            N = self._Ns[i]
            if i == last and self._joint_shortcut_ok(lv, snap, True):
                joint = lv
                break
            # The task alone: JhMi = J M⁻¹, Λ⁻¹ = J M⁻¹ Jᵀ; Jh = J Nᵀ, so Jhᵀ f = N Jᵀ f.
            np.dot(J, Mi, out=lv.JhMi)
            np.dot(J, lv.JhMi.T, out=lv.Li)
            self._task_force(lv, self._nu_acc())
            if i == 0:
                np.copyto(lv.Jh, J)
            else:
                np.dot(J, N.T, out=lv.Jh)
            if i < last:
                np.dot(lv.L, lv.JhMi, out=lv.X)
                np.dot(lv.Jh.T, lv.X, out=self._NN)
                np.subtract(N, self._NN, out=self._Ns[i + 1])
        if joint is None:
            np.dot(self._f, self._Jh, out=ts)
            return
        # Last task with J = I: Λ = M exactly (eigenvalues of M⁻¹ >= 1/tr(M) >= σ_max), so
        # τ_k = M (q̈_cmd - J̇q̇) + ν, projected by N_k.
        self.shortcut_used = True
        s = joint.s
        r, vn = joint.r, self._vn
        np.subtract(joint.terms.ddx, joint.terms.dJdq, out=r)
        np.dot(snap.M, r, out=vn)
        vn += snap.nu
        np.dot(self._Ns[len(self.levels) - 1], vn, out=ts)
        np.dot(self._f[:s], self._Jh[:s], out=vn)
        ts += vn

    def _hierarchy(self, snap: ModelSnapshot, top: bool) -> None:
        if not top:
            self._stack(snap)
            np.copyto(self._tau, self._tau_stack)
        else:
            np.dot(self._N0, self._tau_stack, out=self._tau)
            self._tau += self._tau0
        np.dot(snap.M_inv, self._tau, out=self._acc)
        self._acc += self._nu_acc()
