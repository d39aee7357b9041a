"""Strict hierarchy with augmented, dynamically consistent projectors (thesis Algorithm 1).

For task ``i`` (highest priority first), with ``N₁ = I`` (or the saturation task's null space
when SJS is active, Fig. 4.1):

    Ĵᵢ = Jᵢ Nᵢᵀ                                              (eq. 2.29)
    Λ̂ᵢ = smooth inverse of Ĵᵢ M⁻¹ Ĵᵢᵀ                         (eq. 2.32-2.38)
    f̂ᵢ = Λ̂ᵢ (ẍᵢ - J̇ᵢ q̇ - Jᵢ aᵢ),  aᵢ = M⁻¹(Σ_{j<i} τⱼᴾ - ν)   (eq. 2.31, Algorithm 1)
    τᵢᴾ = Nᵢ Jᵢᵀ f̂ᵢ = Ĵᵢᵀ f̂ᵢ                                 (eq. 2.25)
    Nᵢ₊₁ = Nᵢ - Ĵᵢᵀ Λ̂ᵢ Ĵᵢ M⁻¹                                  (eq. 2.26/2.30)
    τ = Σ τᵢᴾ + g                                             (eq. 2.24)

``aᵢ`` is the acceleration everything above task ``i`` produces, so task ``i`` achieves exactly
``Jᵢ q̈ + J̇ᵢ q̇ = ẍᵢ`` in every direction the tasks above leave free, and nothing below it can
accelerate it (``Jⱼ M⁻¹ Nᵢ = 0`` for ``j < i``). For IWIS tasks the force is
``Λ̂ᵢ (ẍ_d - J̇ᵢ q̇ - Jᵢ aᵢ) + K e + D ė`` with the double-diagonalisation damping of Λ̂ᵢ
(Algorithm 1's ``ẍᵢ = Λᵢ⁻¹ fᵢ``).

Slip in the printed equations: eq. 2.31 and Algorithm 1 combine ``-Λ Jᵢ M⁻¹(τᵢ₋₁ - ν)`` with
``μ̂ᵢ = Ĵ̄ᵢᵀ ν - Λ̂ᵢ J̇ᵢ q̇``, which counts ``ν`` twice (for a single task it gives
``Λ(ẍ - J̇q̇) + 2 Λ J M⁻¹ ν`` instead of eq. 2.12's ``Λ(ẍ - J̇q̇) + Λ J M⁻¹ ν``). Here ``ν``
enters once, through ``aᵢ``; a single task then realises ``ẍ`` exactly (tested through ABA).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from service.constraints.base import Constraint
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers.projector import ProjectorConfig, ProjectorSolver
from service.tasks.base import Task


class AugmentedConfig(ProjectorConfig):
    """Configuration of `AugmentedProjectorSolver` (``kind: augmented``)."""

    kind: Literal["augmented"] = "augmented"


class AugmentedProjectorSolver(ProjectorSolver):
    """Strict task hierarchy with augmented projectors and smooth singularity handling.

    Args:
        nv: Number of joints.
        tasks: Task stack, highest priority first.
        constraints: Constraint stack; when given, the SJS loop keeps every row in its box.
        config: Options.
    """

    name = "augmented"

    def __init__(
        self,
        nv: int,
        tasks: Sequence[Task],
        constraints: Sequence[Constraint] = (),
        *,
        config: AugmentedConfig | None = None,
    ) -> None:
        super().__init__(nv, tasks, constraints, config=config or AugmentedConfig())
        n = nv
        # Projector applied to each level; level 0 uses the top state's projector.
        self._Ns: list[FloatArray] = [self._N0] + [np.zeros((n, n)) for _ in self.levels[1:]]
        self._NN = np.zeros((n, n))

    def projector(self, i: int) -> FloatArray:
        """The projector ``Nᵢ`` applied to task ``i`` in the last call (read-only view)."""
        v = self._Ns[i].view()
        v.flags.writeable = False
        return v

    def _hierarchy(self, snap: ModelSnapshot, top: bool) -> None:
        Mi = snap.M_inv
        tau, a, vn = self._tau, self._acc, self._vn
        np.copyto(tau, self._tau0)
        np.copyto(a, self._a0)
        last = len(self.levels) - 1
        for i, lv in enumerate(self.levels):
            terms = lv.terms
            N = self._Ns[i]
            if i == 0 and not top:
                np.copyto(lv.JhT, terms.J.T)
            else:
                np.dot(N, terms.J.T, out=lv.JhT)
            np.dot(Mi, lv.JhT, out=lv.MiJhT)
            np.dot(lv.JhT.T, lv.MiJhT, out=lv.Li)
            f = self._task_force(lv, a)
            np.dot(lv.JhT, f, out=vn)
            tau += vn
            np.dot(lv.MiJhT, f, out=vn)
            a += vn
            if i < last:
                np.dot(lv.L, lv.MiJhT.T, out=lv.JbT)
                np.dot(lv.JhT, lv.JbT, out=self._NN)
                np.subtract(N, self._NN, out=self._Ns[i + 1])
