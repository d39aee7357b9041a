"""Mixed task hierarchy: GHC with dynamically consistent projectors (thesis eq. 2.43).

Generalized hierarchical control [LTP16] with the dynamically consistent projectors of [DS19]
and the constraints of eq. 4.13.

Every task ``i`` contributes a joint acceleration in the directions its augmented, dynamically
consistent projector passes (eq. 2.43c, `AugmentedProjectors`, acceleration level ``Jⱼ Nᵢ = 0``
for ``j < i``): ``q̈_τ = Σᵢ J̄̂ᵢ aᵢ + J̄̂₀ a₀ = B x`` with ``Ĵᵢ = Jᵢ Nᵢ``, its dynamically consistent
inverse ``J̄̂ᵢ = M⁻¹ Ĵᵢᵀ Λ̂ᵢ`` and a last, null-space level (``J = I``, projector ``N_{k+1}``). This
is the printed ``q̈ = Σ Nᵢ q̈ᵢ`` with each ``q̈ᵢ = J̄̂ᵢ aᵢ`` reduced to the directions that matter:
the printed ``q̈^aug`` is redundant (``N₁ = I`` alone reaches every acceleration) and an
unpenalised redundant split drifts without bound from one warm-started cycle to the next. Each
variable ``aᵢ`` is a task acceleration of its level, so the diagonal blocks of the Hessian are
projectors. The QP over ``x = [a₁ … a_k; a₀]``:

    min   Σᵢ wᵢ ‖Pᵢ (Jᵢ B x - rᵢ)‖² + ε ‖x‖²                              (eq. 2.43a)
    s.t.  τ_min - ν - g <= M B x <= τ_max - ν - g                         (eq. 4.13c)
          c̈_min - J̇_c q̇ - J_c M⁻¹τ_ext <= J_c B x <= c̈_max - …               (eq. 4.13d)

The printed objective ``‖Jᵢ q̈ᵢ - …‖`` is read on the acceleration the robot gets,
``Jᵢ q̈_τ = Σ_{j<=i} Jᵢ J̄̂ⱼ aⱼ`` (a term on a level's own ``q̈ᵢ`` would ignore what the levels
above do to task ``i``), measured by ``Pᵢ``, the orthogonal projector onto the directions level
``i`` can still reach (the range of ``Ĵᵢ``; ``Pᵢ = I`` unless the level conflicts with the ones
above). Without ``Pᵢ`` a conflicting or joint-space lower task would pull on the variables of the
levels above; with it every level reaches zero error in its reachable directions whenever the
stack is feasible, which is the strict hierarchy of Algorithm 1 (least squares of the conflicting
levels, tested against it). Once inequalities bind, the weighted sum trades levels against each
other: the "mixed" behaviour. The weights are equal by default (eq. 2.43a). The regularisation
(QP-MT ``J = M, r = -(ν + g)``; QP-MD ``J = I, r = -D q̇``; QP-MA ``J = I, r = 0``) is the
objective of the null-space level ("the least important task must be a joint space task"), so it
only shapes the null space of all tasks and never biases them; it has nothing left to do when the
stack already ends with a joint-space task. IWIS tasks use the projected inertia ``Λ̂ᵢ`` like the
augmented projector solver.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from pydantic import Field

from service.constraints.base import Constraint
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers import _lapack as lapack
from service.solvers.qp_common import (
    AugmentedProjectors,
    DenseQP,
    QPOptions,
    QPSolverBase,
    RegularizationConfig,
    TaskWeightList,
    broadcast_values,
    task_weights,
)
from service.solvers.singular import SingularityConfig
from service.tasks.base import Task


class GHCConfig(QPOptions):
    """Configuration of `GHCSolver` (``kind: ghc``).

    Attributes:
        kind: ``ghc``.
        weights: One weight per task; omitted: all 1 (eq. 2.43a).
        regularization: QP-MT / QP-MD / QP-MA term and its weight.
        proximal: ``ε`` on ``‖x‖²``; 0 (default) leaves the remaining freedom (the null-space
            level's own null space, or the whole null space without regularisation) to ProxSuite's
            proximal iterations (a small ε made the Hessian ill-conditioned and the solve fail).
        rank_threshold: Eigenvalues of ``Λ̂ᵢ⁻¹`` at or below it count as lost directions.
        singularity: Smooth inversion of the task inertia for IWIS tasks.
    """

    kind: Literal["ghc"] = "ghc"
    weights: TaskWeightList = None
    regularization: RegularizationConfig = Field(default_factory=RegularizationConfig)
    proximal: float = Field(default=0.0, ge=0.0)
    rank_threshold: float = Field(default=1e-3, gt=0.0)
    singularity: SingularityConfig = Field(default_factory=SingularityConfig)


class GHCSolver(QPSolverBase):
    """GHC with augmented dynamically consistent projectors (eq. 2.43) and eq. 4.13's constraints.

    Args:
        nv: Number of joints.
        tasks: Task stack, highest priority first.
        constraints: Constraint stack.
        config: Options.

    Raises:
        ConfigError: If ``weights`` does not have one value per task.
    """

    name = "ghc"

    def __init__(
        self,
        nv: int,
        tasks: Sequence[Task],
        constraints: Sequence[Constraint] = (),
        *,
        config: GHCConfig | None = None,
    ) -> None:
        cfg = config if config is not None else GHCConfig()
        super().__init__(nv, tasks, constraints, cfg, cfg.singularity)
        self.config = cfg
        k = len(self.tasks)
        self.weights = task_weights("ghc", cfg.weights, k, np.ones(k))
        self.damping = broadcast_values("regularization.damping", cfg.regularization.damping, nv, 0.0)
        n = nv
        self.k = k
        reg = cfg.regularization
        self.has_reg = reg.kind != "none"
        tb = self.task_rows
        mt = tb.m
        # Rows: the tasks, then the regularisation of the null-space level (if any).
        self.m = mt + (n if self.has_reg else 0)
        self._slices = [*tb.slices] + ([slice(mt, mt + n)] if self.has_reg else [])
        # The projectors of the tasks and of the null space left by all of them.
        self.projectors = AugmentedProjectors(n, [t.dim for t in self.tasks] + [n], cfg.rank_threshold)
        self.nx = mt + n
        self.qp = DenseQP(self.nx, 0, n + self.rows.m, cfg.qp, "ghc")
        self.B = np.zeros((n, self.nx))  # q̈_τ = B x = [J̄̂₁ … J̄̂_k  J̄̂₀] x
        self._J = np.zeros((self.m, n))
        self._E = np.zeros((self.m, self.nx))  # stacked Pᵢ Jᵢ B
        self._WE = np.zeros((self.m, self.nx))
        self._r = np.zeros(self.m)
        self._Wr = np.zeros(self.m)
        for i, sl in enumerate(tb.slices):
            self._Wr[sl] = self.weights[i]
        if self.has_reg:
            self._Wr[mt:] = reg.weight
            if reg.kind != "mt":
                self._J[mt:] = np.eye(n)
        self.acc = np.zeros(n)
        self._eye = np.eye(n)
        self._MiJhT = [np.zeros((n, t.dim)) for t in self.tasks] + [np.zeros((n, n))]
        self._cols = [np.zeros((n, t.dim)) for t in self.tasks] + [np.zeros((n, n))]

    def _solve_qp(self, snap: ModelSnapshot, t: float, dt: float) -> FloatArray:
        cfg = self.config
        tb = self.task_rows
        tb.update(snap, t, self.a_ext, cfg.external_torque_in_tasks, resolve_iwis=False)
        k, mt = self.k, tb.m
        J, r = self._J, self._r
        J[:mt] = tb.J
        reg = cfg.regularization
        if self.has_reg:
            if reg.kind == "mt":
                J[mt:] = snap.M
                r[mt:] = snap.nu
                if reg.torque_offset == "none":
                    r[mt:] += snap.g
                np.negative(r[mt:], out=r[mt:])
            elif reg.kind == "md":
                np.multiply(self.damping, snap.dq, out=r[mt:])
                np.negative(r[mt:], out=r[mt:])
            else:
                r[mt:] = 0.0
        proj = self.projectors
        proj.update([*(tb.J[sl] for sl in tb.slices), self._eye], snap.M_inv)
        if tb.any_iwis:
            for i in range(k):
                if tb.iwis[i]:
                    tb.iwis_acceleration(i, proj.G[i])
            np.subtract(tb.ddx, tb.drift, out=tb.target)
        r[:mt] = tb.target
        Mi = snap.M_inv
        B = self.B
        # Level i acts through its dynamically consistent inverse J̄̂ᵢ = M⁻¹ Ĵᵢᵀ Λ̂ᵢ on its
        # non-singular directions (the null-space level is a level with J = I): its variable is a
        # task acceleration, the diagonal Hessian blocks are projectors (well conditioned), and no
        # numerically null column reaches ProxSuite's equilibration.
        for i, sl in enumerate([*tb.slices, slice(mt, mt + self.nv)]):
            np.dot(Mi, proj.Jh[i].T, out=self._MiJhT[i])
            np.dot(self._MiJhT[i], proj.pinv_inertia(i), out=self._cols[i])
            B[:, sl] = self._cols[i]
        qp = self.qp
        E = self._E
        np.dot(J, B, out=E)
        for i, sl in enumerate(tb.slices):
            keep = proj.keep[i]
            if not keep.all():
                V = proj.V[i] * keep  # P = V_keep V_keepᵀ
                P = V @ V.T
                E[sl] = P @ E[sl]
                r[sl] = P @ r[sl]
        if self.has_reg:
            # The regularisation is measured where the null-space level reaches: range(J_r B₀).
            Ar = J[mt:] @ B[:, mt:]
            w, V = lapack.eigh(Ar @ Ar.T)
            V = V * (w > 1e-10 * float(np.einsum("ij,ij->", J[mt:], J[mt:])))
            P = V @ V.T
            E[mt:] = P @ E[mt:]
            r[mt:] = P @ r[mt:]
        np.multiply(E, self._Wr[:, None], out=self._WE)
        np.dot(E.T, self._WE, out=qp.H)
        qp.H *= 2.0
        np.dot(self._WE.T, r, out=qp.g)
        qp.g *= -2.0
        if cfg.proximal:
            qp.H[np.diag_indices(self.nx)] += 2.0 * cfg.proximal
        self._fill_inequalities(qp, self.B, snap.M)
        x = qp.solve()
        self.qp_us += qp.solve_us
        self.result.diag.iterations += qp.iterations
        np.dot(self.B, x, out=self.acc)
        tb.effective_scaling(self.acc, self.result.diag.scaling)
        return self.acc
