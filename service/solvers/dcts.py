"""DCTS: the dynamically-consistent constrained task hierarchy solver (thesis ch. 6.1).

Derivation (full text, with the printed slips, in ``docs/dcts.md``). With the command
acceleration ``q̈_τ = M⁻¹(τ - ν - g)`` (dynamics ``M q̈ + ν + g = τ + τ_ext`` give the real
acceleration ``q̈ = q̈_τ + M⁻¹ τ_ext``) the control torque on top of gravity compensation is
``τ - g = M q̈_τ + ν``, and Gauss's "acceleration energy" of eq. 6.3 is

    (τ - g)ᵀ M⁻¹ (τ - g) = q̈_τᵀ M q̈_τ + 2 νᵀ q̈_τ + const.

DCTS solves, over ``x = [q̈_τ; s₁ … s_p]``,

    min   γ (q̈_τᵀ M q̈_τ + 2 νᵀ q̈_τ) + Σᵢ wᵢ (1 - sᵢ)² + ρᵢ (1 - sᵢ)        (eq. 6.4a / 6.5a)
    s.t.  Uᵢᵀ (Jᵢ q̈_τ - sᵢ ẍᵢ) = -Uᵢᵀ (J̇ᵢ q̇ + δᵢ)        i = 1..p        (eq. 6.4e / 6.5e)
          τ_min - ν - g <= M q̈_τ <= τ_max - ν - g                          (eq. 6.4c)
          c̈_min - J̇_c q̇ - J_c M⁻¹τ_ext <= J_c q̈_τ <= c̈_max - J̇_c q̇ - J_c M⁻¹τ_ext   (eq. 6.4d)
          s_min <= sᵢ <= 1

with ``δᵢ = Jᵢ M⁻¹ τ_ext`` when ``external_torque_in_tasks`` (eq. 6.4e as printed), else 0, and
``γ`` (``energy_scale``) a constant that keeps the multipliers of the penalties near the
solver's absolute tolerance.
``Uᵢ`` spans the directions task ``i`` keeps in the null space of the tasks above: the
non-singular eigenvectors of ``Λ̂ᵢ⁻¹ = Ĵᵢ M⁻¹ Ĵᵢᵀ`` with the augmented projected Jacobian
``Ĵᵢ = Jᵢ Nᵢ`` (eq. 2.26-2.30). When the stacked Jacobian has full row rank every ``Uᵢ = I`` and
no projector needs computing. Without inequalities and with ``sᵢ = 1`` the minimiser is exactly the
torque of Algorithm 1 (the augmented-projector OSC): that torque satisfies every equality and
lies in the span of the stacked ``Jᵢᵀ Uᵢ``, which makes it the unique minimiser of the Gauss
objective on that affine set. A last task of dimension ``nv`` (a joint-space task such as joint
damping, ``J = I``) cannot be an equality (it would leave no freedom to the constraints); Algorithm 1
realises it in the least-squares sense of its own coordinates within the null space of the tasks
above, so DCTS uses the objective ``γ ‖J_k q̈_τ - r_k‖²`` instead of the Gauss term, which again
reproduces Algorithm 1 exactly when nothing is active.

The scaling factors follow [FL13]: ``sᵢ`` scales only the commanded acceleration, so the real
task acceleration ``Jᵢ q̈ + J̇ᵢ q̇`` is ``sᵢ ẍᵢ`` (``+ Jᵢ M⁻¹ τ_ext`` when the push is not
compensated): the direction is kept. ``wᵢ (1 - sᵢ)²`` is eq. 6.5a's term; the linear term makes
the penalty exact, so ``sᵢ = 1`` exactly whenever the task is feasible (a quadratic penalty alone
always trades a little ``sᵢ`` for torque): ``ρᵢ`` must exceed the sensitivity of the scaled
objective to ``sᵢ``, ``γ · 2 ẍᵢᵀ Λ̂ᵢ ẍᵢ`` at most. Higher priority means larger weights,
``w₁ ≫ w₂ ≫ …`` (the printed "``wᵢ ≫ wᵢ₋₁``" inverts the index order); as the thesis notes,
finite weights give a strict order only as long as the task forces ``Λᵢ ẍᵢ`` of the levels do
not differ by more than the weight ratio.

One factor scales a whole task: a task whose command points into an active limit is scaled as a
whole and coasts (``s = 0`` keeps its task acceleration at zero in every coordinate). Give the
limited coordinate its own, lower-priority task (e.g. ``[x, z]`` above ``[y]`` against a wall
``y <= y_max``) to keep the others tracking. A cycle where no scaling meets the limits (the
command cannot be turned into the acceleration a limit demands) solves the relaxed problem:
the same objective with the task rows as priority-weighted least squares under the same limits,
reported by an event and `DCTSSolver.relaxed_active`. Only conflicting limits raise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
from pydantic import Field

from service.config.base import StrictModel
from service.constraints.base import Constraint
from service.errors import ConfigError, SolverError
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers import _lapack as lapack
from service.solvers.qp_common import (
    AugmentedProjectors,
    DenseQP,
    ProxQPSettings,
    QPOptions,
    QPSolverBase,
    eigvalsh,
)
from service.solvers.singular import SingularityConfig
from service.tasks.base import Task


class RelaxedConfig(StrictModel):
    """The fallback of a cycle whose exact DCTS problem has no solution (or is not solved).

    A task whose commanded acceleration points into an active limit cannot always be saved by
    scaling it (a scaled acceleration keeps its direction); the cycle then solves DCTS with the
    task rows as priority-weighted least squares under the same torque and constraint limits,
    and raises an event. Only when the limits themselves conflict does the solver raise.

    Attributes:
        enabled: Use the fallback; False: raise `SolverError` at once.
        weight: Weight of the lowest-priority task's squared residual (times ``scaling_ratio``
            per level above), relative to the scaled acceleration energy.
        qp: ProxSuite settings of the fallback problem (a last resort: a solve stalled within
            1e-6 of feasibility and optimality is taken, ``ProxQPSettings.accept_primal``).
    """

    enabled: bool = True
    weight: float = Field(default=1.0, gt=0.0)
    qp: ProxQPSettings = Field(default_factory=ProxQPSettings)


class DCTSConfig(QPOptions):
    """Configuration of `DCTSSolver` (``kind: dcts``).

    Attributes:
        kind: ``dcts``.
        energy_scale: ``γ``, the factor of the acceleration energy in the objective [1/(kg m²/s⁴)].
        scaling_weight: Quadratic weight ``w`` of ``(1 - s)²`` for the lowest-priority task (eq. 6.5a).
        scaling_penalty: Linear exact-penalty weight ``ρ`` of ``(1 - s)`` for the lowest-priority
            task; ``s = 1`` is exact when feasible as long as ``ρ > γ · 2 ẍᵀ Λ ẍ`` (the default
            covers ``ẍᵀ Λ ẍ`` up to 5e6, e.g. 300 m/s² on a 50 kg task inertia).
        scaling_ratio: ``wᵢ / wᵢ₊₁`` and ``ρᵢ / ρᵢ₊₁`` between consecutive priorities (> 1); the
            largest penalty ``ρ · ratio^(p-1)`` should stay below about ``1e7`` for the default
            tolerance ``qp.eps_abs = 1e-9``.
        scaling_min: Lower bound of every ``sᵢ``; omitted: unbounded (at acceleration level a
            limit may need ``s < 0``, a deceleration of the task).
        rank_threshold: Eigenvalues of ``Λ̂ᵢ⁻¹`` at or below it count as lost directions
            [1/kg, 1/(kg m²)].
        fold_dependent_rows: When the exact problem is not solved, try it once more with every
            constraint row that is a combination of the task rows (a limit on a task's own
            coordinates, e.g. a wall on the tcp under a tcp position task) passed as the bound on
            the scaling factor it is, ``lo <= βᵀ s + γ <= hi``, tightening the box of ``s``,
            before the relaxed fallback. Mathematically the same problem; the row and ``s <= 1``
            are otherwise dependent through the task equalities, a degenerate active set near
            ``s = 1`` that ProxSuite cannot resolve to its tolerance when the two bounds are
            closer than about 1e-5 relative (docs/dcts.md §11). Only on failure: folding every
            cycle cost 90-130 µs of p50 in ``tools/bench_dcts.py``.
        dependent_row_tolerance: A row counts as a combination of the task rows when its
            distance to their span is at most this fraction of its norm.
        singularity: Smooth inversion of the projected inertia for IWIS tasks (eq. 2.36-2.38).
        qp: ProxSuite settings; the default absolute tolerance is 1e-10 here, for the torque to
            match the projector solution to better than 1e-6 despite ``γ``, and at most 40
            iterations (a warm-started cycle takes 2-9) so that a cycle without exact solution
            reaches the fallback quickly.
        relaxed: The fallback of a cycle without exact solution.
    """

    kind: Literal["dcts"] = "dcts"
    energy_scale: float = Field(default=1e-3, gt=0.0)
    scaling_weight: float = Field(default=1.0, gt=0.0)
    scaling_penalty: float = Field(default=1e4, gt=0.0)
    scaling_ratio: float = Field(default=10.0, gt=1.0)
    scaling_min: float | None = None
    rank_threshold: float = Field(default=1e-3, gt=0.0)
    fold_dependent_rows: bool = True
    dependent_row_tolerance: float = Field(default=1e-9, gt=0.0)
    singularity: SingularityConfig = Field(default_factory=SingularityConfig)
    qp: ProxQPSettings = Field(default_factory=lambda: ProxQPSettings(eps_abs=1e-10, max_iter=40))
    relaxed: RelaxedConfig = Field(default_factory=lambda: RelaxedConfig())


class DCTSSolver(QPSolverBase):
    """DCTS, single task (eq. 6.4) or multi-task with augmented projectors (eq. 6.5).

    Args:
        nv: Number of joints.
        tasks: Task stack, highest priority first; a task with ``dim == nv`` may only be last.
        constraints: Constraint stack (all above the tasks).
        config: Options.

    Attributes:
        scaling: The scaling factors ``sᵢ`` of the operational tasks (also in ``diag.scaling``).
        rank_loss: True when a task lost a direction (conflict or singularity) in the last cycle.

    Raises:
        ConfigError: If a joint-space task is not the last task.
    """

    name = "dcts"

    def __init__(
        self,
        nv: int,
        tasks: Sequence[Task],
        constraints: Sequence[Constraint] = (),
        *,
        config: DCTSConfig | None = None,
    ) -> None:
        cfg = config if config is not None else DCTSConfig()
        super().__init__(nv, tasks, constraints, cfg, cfg.singularity)
        self.config = cfg
        tb = self.task_rows
        k = len(self.tasks)
        for i, js in enumerate(tb.joint_space[:-1]):
            if js:
                raise ConfigError(
                    f"dcts: task {self.tasks[i].name!r} spans the joint space (dim {nv}); only the "
                    "last task may"
                )
        self.joint_objective = tb.joint_space[-1]
        if self.joint_objective and tb.iwis[-1]:
            raise ConfigError(f"dcts: the joint-space task {self.tasks[-1].name!r} must be OSC, not IWIS")
        self.op = [i for i in range(k) if not (self.joint_objective and i == k - 1)]
        p = len(self.op)
        self.p = p
        self.m_eq = sum(self.tasks[i].dim for i in self.op)
        n, m = nv, self.rows.m
        self.qp = DenseQP(n + p, self.m_eq, n + m + p, cfg.qp, "dcts")
        # The relaxed problem of a cycle without exact solution: tasks as weighted least squares.
        self.relaxed: DenseQP | None = (
            DenseQP(n, 0, n + m, cfg.relaxed.qp, "dcts relaxed", last_resort=True)
            if cfg.relaxed.enabled
            else None
        )
        self.relaxed_active = False
        self._Wrow = np.zeros(self.m_eq)
        self._WJ = np.zeros((self.m_eq, n))
        self._rr = np.zeros(self.m_eq)
        expo = np.arange(p - 1, -1, -1, dtype=float)
        self.w = cfg.scaling_weight * cfg.scaling_ratio**expo
        self.rho = cfg.scaling_penalty * cfg.scaling_ratio**expo
        self.projectors = AugmentedProjectors(n, [self.tasks[i].dim for i in self.op], cfg.rank_threshold)
        self.scaling = np.ones(p)
        self.rank_loss = False
        self._Hq = np.zeros((n, n))  # np.dot needs a contiguous output (joint-space objective)
        self._Hq_qp = self.qp.H[:n, :n]  # the q̈_τ blocks of the objective, views
        self._gq_qp = self.qp.g[:n]
        self._MiJT = np.zeros((n, self.m_eq))
        self._G = np.zeros((self.m_eq, self.m_eq))
        self._eq_slices = []
        off = 0
        for i in self.op:
            self._eq_slices.append(slice(off, off + self.tasks[i].dim))
            off += self.tasks[i].dim
        # Where -ẍᵢ goes in A (row of each task coordinate, column of its sᵢ).
        self._s_rows = np.arange(self.m_eq)
        self._s_cols = np.zeros(self.m_eq, dtype=np.intp)
        self._nddx = np.zeros(self.m_eq)
        for j, sl in enumerate(self._eq_slices):
            self._Wrow[sl] = cfg.relaxed.weight * cfg.scaling_ratio ** (p - 1 - j)
            self._s_cols[sl] = n + j
        qp = self.qp
        # Constant parts: the s rows of the inequalities and the s block of the objective.
        s_lo = -math.inf if cfg.scaling_min is None else cfg.scaling_min
        self._s_lo = s_lo
        self._s_l = qp.l[n + m :]  # views: the box of s (tightened by folded rows)
        self._s_u = qp.u[n + m :]
        # Folding constraint rows that are combinations of the task rows into the box of s.
        me = self.m_eq
        self._fold = cfg.fold_dependent_rows and m > 0 and 0 < me <= n
        self._K = np.zeros((me, me))
        self._AC = np.zeros((me, m))
        self._coef = np.zeros((me, m))
        self._perp = np.zeros((m, n))
        self._perp2 = np.zeros(m)
        self._cn2 = np.zeros(m)
        self._beta = np.zeros((m, p))
        self._gamma = np.zeros(m)
        self.folded = np.zeros(m, dtype=bool)
        """Per constraint row, True when the last cycle passed it as a bound on ``s``."""
        self._folded_any = False
        for j in range(p):
            qp.C[n + m + j, n + j] = 1.0
            qp.l[n + m + j] = s_lo
            qp.u[n + m + j] = 1.0
            qp.H[n + j, n + j] = 2.0 * self.w[j]
            qp.g[n + j] = -2.0 * self.w[j] - self.rho[j]

    def _full_rank(self, snap: ModelSnapshot) -> bool:
        """True when the stacked operational Jacobian keeps every direction (all ``Uᵢ = I``).

        The smallest eigenvalue of a Schur complement of ``J M⁻¹ Jᵀ`` is at least the smallest
        eigenvalue of the whole matrix, so this bounds every projected ``Λ̂ᵢ⁻¹`` from below.
        """
        if self.m_eq > self.nv:
            return False
        J = self.task_rows.J[: self.m_eq]  # the operational tasks are the first rows
        np.dot(snap.M_inv, J.T, out=self._MiJT)
        np.dot(J, self._MiJT, out=self._G)
        return bool(eigvalsh(self._G)[0] > self.config.rank_threshold)

    def _solve_qp(self, snap: ModelSnapshot, t: float, dt: float) -> FloatArray:
        cfg = self.config
        tb = self.task_rows
        tb.update(snap, t, self.a_ext, cfg.external_torque_in_tasks, resolve_iwis=False)
        n, p = self.nv, self.p
        qp = self.qp
        A, b = qp.A, qp.b
        general = tb.any_iwis or not self._full_rank(snap)
        self.rank_loss = False
        if general:
            proj = self.projectors
            proj.update([tb.J[tb.slices[i]] for i in self.op], snap.M_inv)
            self.rank_loss = proj.rank_loss
            for j, i in enumerate(self.op):
                if tb.iwis[i]:
                    tb.iwis_acceleration(i, proj.G[j])
            np.subtract(tb.ddx, tb.drift, out=tb.target)
        me = self.m_eq
        if general and self.rank_loss:
            for j, (i, sl) in enumerate(zip(self.op, self._eq_slices, strict=True)):
                ts = tb.slices[i]
                if self.projectors.keep[j].all():
                    A[sl, :n] = tb.J[ts]
                    A[sl, n + j] = -tb.ddx[ts]
                    np.negative(tb.drift[ts], out=b[sl])
                else:
                    V = self.projectors.V[j] * self.projectors.keep[j]  # dropped directions -> 0 = 0
                    A[sl, :n] = V.T @ tb.J[ts]
                    A[sl, n + j] = -(V.T @ tb.ddx[ts])
                    b[sl] = -(V.T @ tb.drift[ts])
        else:
            # Uᵢ = I: the rows are the operational tasks' rows (the first ``me`` rows of the stack).
            A[:, :n] = tb.J[:me]
            np.negative(tb.drift[:me], out=b)
            np.negative(tb.ddx[:me], out=self._nddx)
            A[self._s_rows, self._s_cols] = self._nddx
        Hq, gq = self._Hq_qp, self._gq_qp
        gam = cfg.energy_scale
        if self.joint_objective:
            ts = tb.slices[-1]
            Jk = tb.J[ts]
            np.dot(Jk.T, Jk, out=self._Hq)
            np.multiply(self._Hq, 2.0 * gam, out=Hq)
            np.dot(tb.target[ts], Jk, out=gq)
            gq *= -2.0 * gam
        else:
            np.multiply(snap.M, 2.0 * gam, out=Hq)
            np.multiply(snap.nu, 2.0 * gam, out=gq)
        if self._folded_any:  # the last cycle tightened the box of s: back to [s_min, 1]
            self._s_l[:] = self._s_lo
            self._s_u[:] = 1.0
            self.folded[:] = False
            self._folded_any = False
        self._fill_inequalities(qp, None, snap.M)
        diag = self.result.diag
        self.relaxed_active = False
        try:
            x = qp.solve()
        except SolverError as exc:
            self.qp_us += qp.solve_us
            diag.iterations += qp.iterations
            folded: FloatArray | None = None
            if self._fold and self._fold_dependent_rows():
                # The same problem with the limits on the tasks' own coordinates as bounds on s.
                try:
                    folded = qp.solve()
                except SolverError:
                    folded = None
                self.qp_us += qp.solve_us
                diag.iterations += qp.iterations
            if folded is None:
                if self.relaxed is None:
                    raise
                return self._solve_relaxed(snap, self.relaxed, str(exc))
            x = folded
        self.qp_us += qp.solve_us
        diag.iterations += qp.iterations
        np.copyto(self.scaling, x[n : n + p])
        sc = diag.scaling
        sc[:] = 1.0
        for j, i in enumerate(self.op):
            sc[i] = x[n + j]
        return x[:n]

    def _fold_dependent_rows(self) -> bool:
        """Pass constraint rows that are combinations of the task rows as bounds on ``s``.

        With the task equalities ``A_q q̈_τ + A_s s = b`` (``A_q`` of full row rank), a row
        ``c = A_qᵀ a`` gives ``cᵀ q̈_τ = aᵀ b - (A_sᵀ a)ᵀ s =: γ + βᵀ s``. When ``β`` has one
        non-zero entry ``βⱼ`` the row ``lo <= cᵀ q̈_τ <= hi`` is the bound
        ``(lo - γ)/βⱼ <= sⱼ <= (hi - γ)/βⱼ`` (swapped for ``βⱼ < 0``): it tightens the box of
        ``sⱼ`` and the row is passed as inactive (±inf). With ``β = 0`` a satisfied row is dropped.
        Other rows, a row whose bound would empty the box, and cycles with a lost task direction
        (``A_q`` rank deficient) are left as they are. The problem is unchanged; the rows'
        activity is still reported from ``J_c q̈_τ`` (`_mark_active`).

        Returns:
            True when a row was folded (the QP buffers changed).
        """
        n, m = self.nv, self.rows.m
        qp = self.qp
        s_l, s_u = self._s_l, self._s_u
        if self.rank_loss:
            return False
        Aq = qp.A[:, :n]
        Cr = self.rows.J
        np.dot(Aq, Aq.T, out=self._K)
        Kinv = lapack.inv(self._K)
        np.dot(Aq, Cr.T, out=self._AC)
        np.dot(Kinv, self._AC, out=self._coef)  # a of every row, column-wise
        np.dot(self._coef.T, Aq, out=self._perp)
        self._perp -= Cr
        np.einsum("ij,ij->i", self._perp, self._perp, out=self._perp2)
        np.einsum("ij,ij->i", Cr, Cr, out=self._cn2)
        tol = self.config.dependent_row_tolerance
        self._cn2 *= tol * tol
        lo, hi = qp.l[n : n + m], qp.u[n : n + m]
        # Rows with a finite bound only (an inactive row needs nothing).
        cand = np.flatnonzero((self._perp2 <= self._cn2) & (np.isfinite(lo) | np.isfinite(hi)))
        if not cand.size or not math.isfinite(float(Kinv[0, 0])):
            return False
        np.dot(self._coef.T, qp.A[:, n:], out=self._beta)
        np.negative(self._beta, out=self._beta)
        np.dot(self._coef.T, qp.b, out=self._gamma)
        for r in cand.tolist():
            beta = self._beta[r]
            big = float(np.abs(beta).max())
            g = float(self._gamma[r])
            rlo, rhi = float(lo[r]), float(hi[r])
            if big <= 1e-12 * math.sqrt(float(self._cn2[r])) / tol:
                # cᵀ q̈_τ = γ for every s: drop the row if γ meets it, else leave it to fail.
                if rlo - 1e-12 <= g <= rhi + 1e-12:
                    lo[r], hi[r] = -math.inf, math.inf
                    self.folded[r] = True
                continue
            nz = np.flatnonzero(np.abs(beta) > 1e-12 * big)
            if nz.size != 1:
                continue
            j = int(nz[0])
            bj = float(beta[j])
            a, b = (rlo - g) / bj, (rhi - g) / bj
            if bj < 0.0:
                a, b = b, a
            new_l, new_u = max(float(s_l[j]), a), min(float(s_u[j]), b)
            if new_l > new_u:
                continue  # no s meets it: left in the QP, which then fails to the fallback
            s_l[j], s_u[j] = new_l, new_u
            lo[r], hi[r] = -math.inf, math.inf
            self.folded[r] = True
        self._folded_any = bool(self.folded.any())
        return self._folded_any

    def _solve_relaxed(self, snap: ModelSnapshot, rq: DenseQP, reason: str) -> FloatArray:
        """The cycle's tasks as priority-weighted least squares under the same limits.

        ``min γ E + Σᵢ Wᵢ ‖Uᵢᵀ (Jᵢ q̈_τ - rᵢ)‖²`` subject to the torque and constraint rows, with
        ``E`` the objective of the exact problem (Gauss or the joint-space task) and
        ``Wᵢ = relaxed.weight · ratio^(p-i)``. Raises an event; ``diag.scaling`` then holds the
        least-squares factor of each task.

        Args:
            snap: Snapshot.
            rq: The fallback QP.
            reason: Why the exact problem failed (for the event).

        Raises:
            SolverError: If the limits themselves cannot be met (conflicting constraints).
        """
        n = self.nv
        A, b = self.qp.A, self.qp.b
        # The task rows at s = 1: A[:, :n] q̈ = b - A[:, n:] 1.
        np.subtract(b, A[:, n:].sum(axis=1), out=self._rr)
        np.multiply(A[:, :n], self._Wrow[:, None], out=self._WJ)
        np.dot(A[:, :n].T, self._WJ, out=rq.H)
        rq.H *= 2.0
        rq.H += self._Hq_qp
        np.dot(self._WJ.T, self._rr, out=rq.g)
        rq.g *= -2.0
        rq.g += self._gq_qp
        self._fill_inequalities(rq, None, snap.M)
        try:
            x = rq.solve()
        finally:
            self.qp_us += rq.solve_us
            self.result.diag.iterations += rq.iterations
        self.relaxed_active = True
        diag = self.result.diag
        diag.events.append(f"dcts: tasks relaxed to least squares ({reason})")
        self.task_rows.effective_scaling(x, diag.scaling)
        for j, i in enumerate(self.op):
            self.scaling[j] = diag.scaling[i]
        if self.joint_objective:
            diag.scaling[-1] = 1.0
        return x
