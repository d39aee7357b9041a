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

**Solved in q̈_τ.** Objective and rows depend on ``x`` only through ``q̈_τ = B x``, and ``B`` maps
onto all of ``R^{nv}`` (the levels' ranges, the null-space level included, add up to the joint
space: a direction a level drops stays in the projectors below it). The QP above is therefore the
same problem as the ``nv``-variable QP

    min   Σᵢ wᵢ ‖Pᵢ (Jᵢ q̈_τ - rᵢ)‖² + w₀ ‖P₀ (J_r q̈_τ - r_r)‖²   s.t. the rows of eq. 4.13c-d

with ``P₀`` the projector onto ``range(J_r J̄̂₀)`` (zero when the null-space level keeps no
direction), which is what `GHCSolver` solves: 7 variables instead of ``Σ dim + nv`` (17 for a tcp
task and a posture), no ``B`` to build, and the same rows as the other QP solvers. The level
form is kept in the tests as the reference (``tests/solvers/test_ghc.py``: ``level_form``).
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
        # Rows of the objective: the tasks, then the regularisation of the null-space level (if any).
        self.m = mt + (n if self.has_reg else 0)
        # The projectors of the tasks and of the null space left by all of them.
        self.projectors = AugmentedProjectors(n, [t.dim for t in self.tasks] + [n], cfg.rank_threshold)
        self.nx = n
        self.qp = DenseQP(n, 0, n + self.rows.m, cfg.qp, "ghc", last_resort=True)
        self._J = np.zeros((self.m, n))  # stacked Pᵢ Jᵢ (and P₀ J_r)
        self._r = np.zeros(self.m)  # stacked Pᵢ rᵢ (and P₀ r_r)
        self._WJ = np.zeros((self.m, n))
        self._w = np.zeros(self.m)
        for i, sl in enumerate(tb.slices):
            self._w[sl] = self.weights[i]
        if self.has_reg:
            self._w[mt:] = reg.weight
        self._Jr = np.zeros((n, n))  # J_r of the regularisation (QP-MD / QP-MA: I)
        if self.has_reg and reg.kind != "mt":
            self._Jr[:] = np.eye(n)
        self._rr = np.zeros(n)
        self._B0 = np.zeros((n, n))
        self._Ar = np.zeros((n, n))
        self._AAt = np.zeros((n, n))
        self._eye = np.eye(n)
        self._js = [self.task_rows.J[sl] for sl in tb.slices]  # views of the rows
        self._null_level = False

    def _solve_qp(self, snap: ModelSnapshot, t: float, dt: float) -> FloatArray:
        cfg = self.config
        tb = self.task_rows
        tb.update(snap, t, self.a_ext, cfg.external_torque_in_tasks, resolve_iwis=False)
        k, mt, n = self.k, tb.m, self.nv
        proj = self.projectors
        proj.update(self._js, snap.M_inv)
        # The null-space level has directions only when the tasks leave some (not after a
        # posture of full rank, for example): skipped otherwise.
        self._null_level = self.has_reg and sum(int(kp.sum()) for kp in proj.keep[:k]) < n
        if self._null_level:
            proj.level(k, self._eye, snap.M_inv)
        if tb.any_iwis:
            for i in range(k):
                if tb.iwis[i]:
                    tb.iwis_acceleration(i, proj.G[i])
            np.subtract(tb.ddx, tb.drift, out=tb.target)
        J, r = self._J, self._r
        J[:mt] = tb.J
        r[:mt] = tb.target
        # Level i's objective ‖Pᵢ (Jᵢ q̈_τ - rᵢ)‖²: Pᵢ = I unless the level lost directions.
        for i, sl in enumerate(tb.slices):
            keep = proj.keep[i]
            if not keep.all():
                V = proj.V[i] * keep  # P = V_keep V_keepᵀ
                P = V @ V.T
                J[sl] = P @ J[sl]
                r[sl] = P @ r[sl]
        if self.has_reg:
            self._regularization_rows(snap, J[mt:], r[mt:])
        qp = self.qp
        WJ = self._WJ
        np.multiply(J, self._w[:, None], out=WJ)
        np.dot(J.T, WJ, out=qp.H)
        qp.H *= 2.0
        np.dot(r, WJ, out=qp.g)
        qp.g *= -2.0
        if cfg.proximal:
            qp.H[np.diag_indices(n)] += 2.0 * cfg.proximal
        self._fill_inequalities(qp, None, snap.M)
        x = qp.solve()
        self.qp_us += qp.solve_us
        self.result.diag.iterations += qp.iterations
        tb.effective_scaling(x, self.result.diag.scaling)
        return x

    def _regularization_rows(self, snap: ModelSnapshot, Jo: FloatArray, ro: FloatArray) -> None:
        """``P₀ J_r`` and ``P₀ r_r`` into ``Jo`` / ``ro``: the regularisation where the null level reaches.

        ``P₀`` is the orthogonal projector onto ``range(J_r J̄̂₀)``, the directions the null-space
        level (``J = I``, projector ``N_{k+1}``) moves ``J_r q̈_τ`` in; nothing when that level
        kept no direction (a stack that ends with a joint-space task).
        """
        proj = self.projectors
        k = self.k
        if not self._null_level or not proj.keep[k].any():
            Jo[:] = 0.0
            ro[:] = 0.0
            return
        reg = self.config.regularization
        Jr, rr = self._Jr, self._rr
        if reg.kind == "mt":
            Jr[:] = snap.M
            np.copyto(rr, snap.nu)
            if reg.torque_offset == "none":
                rr += snap.g
            np.negative(rr, out=rr)
        elif reg.kind == "md":
            np.multiply(self.damping, snap.dq, out=rr)
            np.negative(rr, out=rr)
        else:
            rr[:] = 0.0
        # J̄̂₀ = M⁻¹ Ĵ₀ᵀ Λ̂₀ on the kept directions; A_r = J_r J̄̂₀.
        np.dot(proj._MiJhT[k], proj.pinv_inertia(k), out=self._B0)
        np.dot(Jr, self._B0, out=self._Ar)
        np.dot(self._Ar, self._Ar.T, out=self._AAt)
        w, V = lapack.eigh(self._AAt)
        V = V * (w > 1e-10 * float(np.einsum("ij,ij->", Jr, Jr)))
        P = V @ V.T
        np.dot(P, Jr, out=Jo)
        np.dot(P, rr, out=ro)
