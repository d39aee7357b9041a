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
from service.solvers import _lapack
from service.solvers.projector import ProjectorConfig, ProjectorSolver, _Level
from service.tasks.base import Task


class AugmentedConfig(ProjectorConfig):
    """Configuration of `AugmentedProjectorSolver` (``kind: augmented``).

    Attributes:
        closed_form: For one OSC task above a last joint task, compute the hierarchy as the
            least-distance problem it is equivalent to (`AugmentedProjectorSolver._fast_begin`);
            false: Algorithm 1 level by level (the same torque, slower).
    """

    kind: Literal["augmented"] = "augmented"
    closed_form: bool = True


class AugmentedProjectorSolver(ProjectorSolver):
    """Strict task hierarchy with augmented projectors and smooth singularity handling.

    Args:
        nv: Number of joints.
        tasks: Task stack, highest priority first.
        constraints: Constraint stack; when given, the SJS loop keeps every row in its box.
        config: Options.
    """

    name = "augmented"
    _tau_from_acc = True

    def __init__(
        self,
        nv: int,
        tasks: Sequence[Task],
        constraints: Sequence[Constraint] = (),
        *,
        config: AugmentedConfig | None = None,
    ) -> None:
        cfg = config or AugmentedConfig()
        super().__init__(nv, tasks, constraints, config=cfg)
        self._closed_form = cfg.closed_form
        n = nv
        # Projector applied to each level (level 0: I, or N_sat below a saturation task).
        self._Ns: list[FloatArray] = [self._N0] + [np.zeros((n, n)) for _ in self.levels[1:]]
        self._NN = np.zeros((n, n))
        self._top = False
        self._y = np.zeros(self._rows.shape[0])
        self._ys = [self._y[:k] for k in range(self._y.shape[0] + 1)]  # its leading parts
        self._A = np.zeros_like(self._rows)  # rows above a last joint task when a level was cut
        self._n_valid = 0  # projectors _Ns[0 .. _n_valid] are those of the last call
        # Closed form of "one OSC task above a last joint task" (see `_fast_begin`).
        k1 = self.levels[0].k
        mm = self._mm
        self._Li1 = np.zeros((k1, k1))  # J₁ M⁻¹ J₁ᵀ of the cycle
        self._LiS = np.zeros((k1, k1))  # Ĵ₁ M⁻¹ Ĵ₁ᵀ below the saturated rows
        self._CC = np.zeros((k1, k1))
        self._Ct = np.zeros((mm, k1))  # row k: J₁ M⁻¹ u_kᵀ (u_k the M⁻¹-orthonormal saturated rows)
        self._kk = k1  # task rows in the closed form (kept directions of task 1)
        self._fast = False  # the closed form holds for the current solution
        self._fast_ok = False  # the stack allows the closed form this cycle
        self._fast_top = False
        self._fast_snap: ModelSnapshot | None = None
        self._all_rows = False  # task 1's rows of B hold J₁ (all rows) this cycle

    @property
    def closed_form_used(self) -> bool:
        """The last call's torque came from the closed form (`_fast_begin`), not level by level."""
        return self._fast

    def projector(self, i: int) -> FloatArray:
        """The projector ``Nᵢ`` applied to task ``i`` in the last call (read-only view).

        A projector the last call did not need (the one above a last joint task that used the
        closed form) is computed here from the levels' buffers of that call (after the closed
        form of `_fast_begin`, the hierarchy is first evaluated again for that call).
        """
        if self._n_valid < 0 and self._fast_snap is not None:
            acc = self._acc.copy()
            if self._fast_top and self.sjs is not None:
                self.sjs._level(self.sjs.m_sat)
            self._hierarchy(self._fast_snap, self._fast_top)
            np.copyto(self._acc, acc)
        for k in range(self._n_valid + 1, i + 1):
            lv = self.levels[k - 1]
            above = self._Ns[k - 1] if k - 1 or self._top else self._eye
            np.dot(lv.L, lv.JhMi, out=lv.X)
            np.dot(lv.Jh.T, lv.X, out=self._NN)
            np.subtract(above, self._NN, out=self._Ns[k])
        self._n_valid = max(self._n_valid, i)
        v = (self._Ns[i] if i or self._top else self._eye).view()
        v.flags.writeable = False
        return v

    def _hierarchy(self, snap: ModelSnapshot, top: bool) -> None:
        self._all_rows = False  # the levels' rows of _rows now hold Ĵ, not the closed form's
        Mi = snap.M_inv
        a, vn = self._acc, self._vn
        np.copyto(a, self._a0 if top else self._nu_acc())
        self._top = top
        self.shortcut_used = False
        N: FloatArray | None = self._N0 if top else None
        levels = self.levels
        last = len(levels) - 1
        may_shortcut = top or last > 0
        # Every level so far inverted exactly or cut (h ∈ {0, 1}, `SmoothInverse.clean`): its
        # projector is exact. `reduced`: some level was cut, only its kept directions constrain.
        exact = True
        reduced = False
        self._n_valid = 0
        if last == 0 and top and self._joint_shortcut_ok(levels[0], snap, True):
            self._joint_last(levels[0], snap, top, False)
            return
        for i, lv in enumerate(levels):
            J = lv.terms.J
            if N is None:
                np.copyto(lv.Jh, J)
            else:
                np.dot(J, N.T, out=lv.Jh)
            np.dot(lv.Jh, Mi, out=lv.JhMi)
            np.dot(lv.Jh, lv.JhMi.T, out=lv.Li)
            f = self._task_force(lv, a, 1 if top else 0)
            exact = exact and lv.inv.clean
            reduced = reduced or lv.inv.kept < lv.k
            np.dot(f, lv.JhMi, out=vn)
            a += vn
            if i == last:
                break
            if i + 1 == last and may_shortcut and self._joint_shortcut_ok(levels[last], snap, exact):
                self._joint_last(levels[last], snap, top, reduced)
                return
            np.dot(lv.L, lv.JhMi, out=lv.X)
            np.dot(lv.Jh.T, lv.X, out=self._NN)
            Nn = self._Ns[i + 1]
            np.subtract(self._eye if N is None else N, self._NN, out=Nn)
            N = Nn
            self._n_valid = i + 1

    # ------------------------------------------------------------------ closed form

    def _fast_begin(self, snap: ModelSnapshot) -> bool:
        """One OSC task above a last joint task: the hierarchy as a least-distance problem.

        When task 1's projected inertia is inverted exactly or cut (`SmoothInverse.clean`,
        kept directions ``V``) and the last task has ``J = I`` (`_joint_shortcut_ok`), the
        hierarchy of Algorithm 1 realises ``B q̈ = β`` exactly, ``B = [J_sat; Vᵀ J₁]``,
        ``β = [J_sat q̈_sat; Vᵀ (ẍ₁ - J̇₁ q̇)]``, and the last task's acceleration is the
        Euclidean projection of its residual on the null space of ``B`` (`_joint_last`), so

            q̈ = q̈₂ + Bᵀ (B Bᵀ)⁻¹ (β - B q̈₂),   q̈₂ = ẍ₂ - J̇₂ q̇   (the last task's command),

        and ``τ = M q̈ + ν``: the same torque as Algorithm 1 (tested against it). A saturated
        row changes ``B`` by one row and task 1's projected inverse inertia by a rank-one term,
        ``Ĵ₁ M⁻¹ Ĵ₁ᵀ = J₁ M⁻¹ J₁ᵀ - Σ_k c_k c_kᵀ``, ``c_k = J₁ M⁻¹ u_kᵀ`` (`_fast_update`); no
        hierarchy pass is needed.
        """
        self._fast = self._fast_ok = False
        self._all_rows = False
        levels = self.levels
        if not self._closed_form or len(levels) != 2 or levels[0].iwis:
            return False
        if not self._joint_shortcut_ok(levels[1], snap, True):
            return False
        self._fast_ok = True  # the structure allows the closed form this cycle
        lv = levels[0]
        J1 = lv.terms.J
        np.dot(J1, snap.M_inv, out=lv.JhMi)
        np.dot(J1, lv.JhMi.T, out=self._Li1)
        lv.inv.classify(self._Li1, 0)
        if not lv.inv.clean:
            return False
        self._fast = True
        self._fast_snap = snap
        self._fast_top = False
        if lv.inv.vectors is None or lv.inv.kept == lv.k:
            # No saturated row and every task row kept: B = J₁, β = ẍ₁ - J̇₁ q̇ are read where
            # they are (a saturated row later copies them below its rows, `_task_rows`).
            self._kk = lv.k
            self._n_valid = -1
            self.shortcut_used = True
            self._least_distance_on(J1, lv.r0)
            return True
        self._task_rows(lv)
        self._least_distance(0)
        return True

    def _fast_update(self, snap: ModelSnapshot, m: int, how: str) -> bool:
        if not self._fast_ok:
            return False
        sjs = self.sjs
        if sjs is None:  # pragma: no cover - only the SJS loop calls this
            return False
        if how == "retarget" and self._fast:  # same span: task 1's rows are unchanged
            self._least_distance(m)
            return True
        lv = self.levels[0]
        J1 = lv.terms.J
        Ct = self._Ct[:m]
        if how == "append" and self._fast:
            np.dot(J1, sjs._W[m - 1], out=Ct[m - 1])
        else:
            np.dot(sjs._W[:m], J1.T, out=Ct)
        np.dot(Ct.T, Ct, out=self._CC)
        np.subtract(self._Li1, self._CC, out=self._LiS)
        lv.inv.classify(self._LiS, 1)
        if not lv.inv.clean:
            self._fast = False
            return False
        self._fast = True
        self._fast_top = True
        self._task_rows(lv)
        self._least_distance(m)
        return True

    def _task_rows(self, lv: _Level) -> None:
        """Task 1's rows of ``B`` and ``β``: all rows, or ``Vᵀ J₁`` on its kept directions."""
        inv = lv.inv
        mm = self._mm
        J1 = lv.terms.J
        if inv.vectors is None or inv.kept == lv.k:
            if not self._all_rows:  # J₁ and ẍ₁ - J̇₁q̇ not yet in the buffers this cycle
                np.copyto(lv.Jh, J1)
                np.copyto(self._beta[mm : mm + lv.k], lv.r0)
                self._all_rows = True
            self._kk = lv.k
        else:
            kk = inv.kept
            V = inv.vectors[:, lv.k - kk :]
            np.dot(V.T, J1, out=self._rows[mm : mm + kk])
            np.dot(V.T, lv.r0, out=self._beta[mm : mm + kk])
            self._kk = kk
            self._all_rows = False
        self._n_valid = -1  # the levels' buffers do not hold the hierarchy's quantities
        self.shortcut_used = True

    def _least_distance(self, m: int) -> None:
        """``q̈ = q̈₂ + Bᵀ (B Bᵀ)⁻¹ (β - B q̈₂)`` for the m saturated rows and task 1's rows."""
        mm = self._mm
        self._least_distance_on(self._rows[mm - m : mm + self._kk], self._beta[mm - m : mm + self._kk])

    def _least_distance_on(self, B: FloatArray, beta: FloatArray) -> None:
        """``q̈ = q̈₂ + Bᵀ (B Bᵀ)⁻¹ (β - B q̈₂)`` for the rows ``B`` and their targets ``β``."""
        q2 = self.levels[-1].r0
        a = self._acc
        rows = B.shape[0]
        if rows == 0:
            np.copyto(a, q2)
            return
        y = self._ys[rows]
        np.dot(B, q2, out=y)
        np.subtract(beta, y, out=y)
        G = self._G[rows]
        np.dot(B, B.T, out=G)
        np.dot(_lapack.solve(G, y), B, out=a)
        a += q2

    # ------------------------------------------------------------------ hierarchy helpers

    def _joint_last(self, lv: _Level, snap: ModelSnapshot, top: bool, reduced: bool) -> None:
        """Last level ``J = I`` below exactly inverted or cut levels (see `_joint_shortcut_ok`).

        With ``A`` the stacked rows above (saturated rows and the levels' ``Ĵ``, which have
        the same null space as the levels' Jacobians; for a level with cut directions only its
        kept directions ``V_keepᵀ Ĵ``, the rows its exact projector removes), the task's
        acceleration is ``Π r``, ``Π = I - Aᵀ (A Aᵀ)⁻¹ A``, ``r = q̈_cmd - a``, and its torque
        ``M Π r`` (``= Nᵢ f̂ᵢ`` of Algorithm 1; `solve` forms the total from the acceleration).
        """
        self.shortcut_used = True
        s = lv.s
        m = self.sjs.m_sat if (top and self.sjs is not None) else 0
        if not reduced:
            A = self._rows[self._mm - m : self._mm + s]
        else:
            buf = self._A
            np.copyto(buf[:m], self._rows[self._mm - m : self._mm])
            k = m
            for up in self.levels[:-1]:
                inv = up.inv
                if inv.vectors is None or inv.kept == up.k:
                    np.copyto(buf[k : k + up.k], up.Jh)
                    k += up.k
                elif inv.kept:
                    np.dot(inv.vectors[:, up.k - inv.kept :].T, up.Jh, out=buf[k : k + inv.kept])
                    k += inv.kept
            A = buf[:k]
        a, r = self._acc, lv.r
        np.subtract(lv.r0, a, out=r)
        rows = A.shape[0]
        if rows:
            G = self._G[rows]
            np.dot(A, A.T, out=G)
            y = self._y[:rows]
            np.dot(A, r, out=y)
            np.dot(_lapack.solve(G, y), A, out=self._vn)
            r -= self._vn  # r <- Π r
        a += r
