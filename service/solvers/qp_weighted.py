"""Soft task hierarchy: one weighted QP (thesis eq. 2.41, with the constraints of eq. 4.13).

In the command acceleration ``q̈_τ = M⁻¹(τ - ν - g)`` (`service.solvers.qp_common`):

    min   Σᵢ wᵢ ‖Jᵢ q̈_τ - rᵢ‖² + w_r R(q̈_τ)          rᵢ = ẍᵢ - J̇ᵢ q̇ - δᵢ      (eq. 2.41a)
    s.t.  τ_min - ν - g <= M q̈_τ <= τ_max - ν - g                               (eq. 4.13c)
          c̈_min - J̇_c q̇ - J_c M⁻¹τ_ext <= J_c q̈_τ <= c̈_max - J̇_c q̇ - J_c M⁻¹τ_ext   (eq. 4.13d)

with ``wᵢ < wᵢ₋₁`` (higher priority, larger weight) and the regularisation ``R`` of the
thesis's comparison (ch. 6.1): QP-MT ``‖τ‖²``, QP-MD ``‖q̈_τ + D q̇‖²`` or QP-MA ``‖q̈_τ‖²``.
The dynamics constraint (eq. 2.41b) is eliminated by the choice of variable; the torque is
``τ = M q̈_τ + ν + g``. ``diag.scaling`` holds, per task, the least-squares factor of the achieved
over the commanded task acceleration (1 when the task is realised).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from pydantic import Field

from service.constraints.base import Constraint
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers.qp_common import (
    DenseQP,
    QPOptions,
    QPSolverBase,
    RegularizationConfig,
    TaskWeightList,
    broadcast_values,
    regularization_terms,
    task_weights,
)
from service.solvers.singular import SingularityConfig
from service.tasks.base import Task


class WeightedQPConfig(QPOptions):
    """Configuration of `WeightedQPSolver` (``kind: qp_weighted``).

    Attributes:
        kind: ``qp_weighted``.
        weights: One weight per task, highest priority first; omitted: ``wᵢ = ratio^{-(i-1)}``.
        weight_ratio: ``wᵢ / wᵢ₊₁`` of the default weights.
        regularization: QP-MT / QP-MD / QP-MA term and its weight.
        singularity: Smooth inversion of the task inertia for IWIS tasks.
    """

    kind: Literal["qp_weighted"] = "qp_weighted"
    weights: TaskWeightList = None
    weight_ratio: float = Field(default=100.0, gt=0.0)
    regularization: RegularizationConfig = Field(default_factory=RegularizationConfig)
    singularity: SingularityConfig = Field(default_factory=SingularityConfig)


class WeightedQPSolver(QPSolverBase):
    """Weighted soft QP hierarchy (eq. 2.41) with torque limits and constraint rows (eq. 4.13).

    Args:
        nv: Number of joints.
        tasks: Task stack, highest priority first.
        constraints: Constraint stack.
        config: Options.

    Raises:
        ConfigError: If ``weights`` does not have one value per task.
    """

    name = "qp_weighted"

    def __init__(
        self,
        nv: int,
        tasks: Sequence[Task],
        constraints: Sequence[Constraint] = (),
        *,
        config: WeightedQPConfig | None = None,
    ) -> None:
        cfg = config if config is not None else WeightedQPConfig()
        super().__init__(nv, tasks, constraints, cfg, cfg.singularity)
        self.config = cfg
        k = len(self.tasks)
        default = cfg.weight_ratio ** -np.arange(k, dtype=float)
        self.weights = task_weights("qp_weighted", cfg.weights, k, default)
        self.damping = broadcast_values("regularization.damping", cfg.regularization.damping, nv, 0.0)
        self.qp = DenseQP(nv, 0, nv + self.rows.m, cfg.qp, "qp_weighted", last_resort=True)
        self._Wr = np.zeros(self.task_rows.m)
        self._WJ = np.zeros((self.task_rows.m, nv))
        for i, sl in enumerate(self.task_rows.slices):
            self._Wr[sl] = self.weights[i]

    def _solve_qp(self, snap: ModelSnapshot, t: float, dt: float) -> FloatArray:
        cfg = self.config
        tb = self.task_rows
        tb.update(snap, t, self.a_ext, cfg.external_torque_in_tasks)
        qp = self.qp
        n = self.nv
        # ½ xᵀ H x + gᵀ x with H = 2 Σ wᵢ JᵢᵀJᵢ, g = -2 Σ wᵢ Jᵢᵀ rᵢ.
        np.multiply(tb.J, self._Wr[:, None], out=self._WJ)
        np.dot(tb.J.T, self._WJ, out=qp.H)
        qp.H *= 2.0
        np.dot(self._WJ.T, tb.target, out=qp.g)
        qp.g *= -2.0
        reg = cfg.regularization
        regularization_terms(reg, self.damping, snap, qp.H, qp.g, reg.weight)
        self._fill_inequalities(qp, None, snap.M)
        x = qp.solve()
        self.qp_us += qp.solve_us
        self.result.diag.iterations += qp.iterations
        tb.effective_scaling(x, self.result.diag.scaling)
        return x[:n]
