"""Strict task hierarchy: one QP per priority level (thesis eq. 2.42, constraints of eq. 4.13).

In the command acceleration ``q̈_τ = M⁻¹(τ - ν - g)`` (`service.solvers.qp_common`), level
``i = 1..k`` solves

    min   ‖Jᵢ q̈_τ - rᵢ‖² + ε ‖q̈_τ‖²                    rᵢ = ẍᵢ - J̇ᵢ q̇ - δᵢ      (eq. 2.42a)
    s.t.  Jⱼ q̈_τ = Jⱼ q̈*ᵢ₋₁,  j < i                                             (eq. 2.42c-e)
          τ_min - ν - g <= M q̈_τ <= τ_max - ν - g                               (eq. 4.13c)
          c̈_min - J̇_c q̇ - J_c M⁻¹τ_ext <= J_c q̈_τ <= c̈_max - J̇_c q̇ - J_c M⁻¹τ_ext   (eq. 4.13d)

where ``q̈*ᵢ₋₁`` is the previous level's solution (it satisfies every earlier equality, so the
task values of all higher levels are frozen at what they achieved). A last level minimises the
regularisation (QP-MT ``‖τ‖²``, QP-MD ``‖q̈_τ + D q̇‖²``, QP-MA ``‖q̈_τ‖²``) subject to all task
equalities; with ``regularization.kind: none`` the last task must fix the null space itself
(e.g. a joint-space task). An optional ``ε`` (default 0) regularises each task level.
Each level is its own persistent ProxSuite QP (its number of equality rows differs). With
inequalities active, the frozen task values can leave a lower level an (almost) single-point
feasible set that ProxSuite reports infeasible (observed: 6 frozen rows and 3 active joint rows
on 7 joints, infeasible even when started at the feasible previous solution). Since the previous
level's solution meets every constraint and keeps every higher task, a failing lower level keeps
it (counted in ``degenerate_levels``); only a failing first level raises.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from pydantic import Field

from service.constraints.base import Constraint
from service.errors import SolverError
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers.qp_common import (
    DenseQP,
    QPOptions,
    QPSolverBase,
    RegularizationConfig,
    broadcast_values,
    eigvalsh,
    regularization_terms,
)
from service.solvers.singular import SingularityConfig
from service.tasks.base import Task


class StrictQPConfig(QPOptions):
    """Configuration of `StrictQPSolver` (``kind: qp_strict``).

    Attributes:
        kind: ``qp_strict``.
        regularization: The last level (QP-MT / QP-MD / QP-MA or none).
        proximal: ``ε`` of the task levels; 0 (default) leaves the uniqueness to ProxSuite's
            proximal iterations (a small ε makes the level Hessians ill-conditioned: ε = 1e-9 needed
            hundreds of iterations, ε = 0 two to eight).
        singularity: Smooth inversion of the task inertia for IWIS tasks.
    """

    kind: Literal["qp_strict"] = "qp_strict"
    regularization: RegularizationConfig = Field(default_factory=RegularizationConfig)
    proximal: float = Field(default=0.0, ge=0.0)
    singularity: SingularityConfig = Field(default_factory=SingularityConfig)


class StrictQPSolver(QPSolverBase):
    """Strict multi-QP hierarchy (eq. 2.42) with torque limits and constraint rows (eq. 4.13).

    Args:
        nv: Number of joints.
        tasks: Task stack, highest priority first.
        constraints: Constraint stack.
        config: Options.

    Attributes:
        levels: One persistent QP per level (tasks, then the regularisation if any).
        degenerate_levels: Count of lower levels that failed and kept the solution of the level
            above (see the module docstring).
        skipped_levels: Count of levels not solved because a joint-space task of full column
            rank above them (e.g. a joint posture) leaves them a single feasible point, the
            solution of its level.
    """

    name = "qp_strict"

    def __init__(
        self,
        nv: int,
        tasks: Sequence[Task],
        constraints: Sequence[Constraint] = (),
        *,
        config: StrictQPConfig | None = None,
    ) -> None:
        cfg = config if config is not None else StrictQPConfig()
        super().__init__(nv, tasks, constraints, cfg, cfg.singularity)
        self.config = cfg
        self.damping = broadcast_values("regularization.damping", cfg.regularization.damping, nv, 0.0)
        n, m = nv, self.rows.m
        tb = self.task_rows
        self.levels: list[DenseQP] = []
        for i, sl in enumerate(tb.slices):
            # Only the first level's failure has no fallback (a lower level keeps the one above).
            self.levels.append(
                DenseQP(n, sl.start, n + m, cfg.qp, f"qp_strict level {i + 1}", last_resort=i == 0)
            )
        if cfg.regularization.kind != "none":
            self.levels.append(DenseQP(n, tb.m, n + m, cfg.qp, "qp_strict regularisation"))
        for qp in self.levels:
            qp.A[:] = 0.0
        self.degenerate_levels = 0
        # Tasks that can fix q̈_τ alone (dim >= nv, e.g. a joint posture): when their Jacobian
        # has full column rank the levels below have a single feasible point and are skipped.
        self._spanning = [t.dim >= nv for t in self.tasks]
        self._JtJ = np.zeros((n, n))
        self.skipped_levels = 0

    def _solve_qp(self, snap: ModelSnapshot, t: float, dt: float) -> FloatArray:
        cfg = self.config
        tb = self.task_rows
        tb.update(snap, t, self.a_ext, cfg.external_torque_in_tasks)
        n = self.nv
        eps2 = 2.0 * cfg.proximal
        diag = self.result.diag
        x: FloatArray = self.ddq_tau
        k = len(tb.slices)
        for lvl, qp in enumerate(self.levels):
            ne = qp.n_eq
            if ne:
                qp.A[:] = tb.J[:ne]
                np.dot(qp.A, x, out=qp.b)
            if lvl < k:
                sl = tb.slices[lvl]
                J = tb.J[sl]
                np.dot(J.T, J, out=qp.H)
                qp.H *= 2.0
                np.dot(J.T, tb.target[sl], out=qp.g)
                qp.g *= -2.0
                if eps2:
                    qp.H[np.diag_indices(n)] += eps2
            else:
                qp.H[:] = 0.0
                qp.g[:] = 0.0
                regularization_terms(cfg.regularization, self.damping, snap, qp.H, qp.g, 1.0)
            self._fill_inequalities(qp, None, snap.M)
            try:
                x = qp.solve()
            except SolverError:
                if not lvl:
                    raise
                # The previous level's solution meets every constraint and keeps every higher
                # task: this level's failure is numerical degeneracy of an (almost) empty
                # remaining freedom, so that solution stands for the levels below too.
                self.qp_us += qp.solve_us
                diag.iterations += qp.iterations
                self.degenerate_levels += 1
                break
            self.qp_us += qp.solve_us
            diag.iterations += qp.iterations
            if lvl < k and self._spanning[lvl] and lvl + 1 < len(self.levels) and self._full_rank(J):
                # J q̈_τ = J q̈* has the single solution q̈*: the levels below cannot change it.
                self.skipped_levels += len(self.levels) - lvl - 1
                break
        tb.effective_scaling(x, diag.scaling)
        return x

    def _full_rank(self, J: FloatArray) -> bool:
        """True when ``J`` (k >= nv rows) has full column rank (well conditioned)."""
        JtJ = self._JtJ
        np.dot(J.T, J, out=JtJ)
        return bool(eigvalsh(JtJ)[0] > 1e-9 * float(JtJ.trace()))
