"""Shared machinery of the null-space projector solvers (thesis ch. 2.2, Fig. 3.7 / 4.1).

Both projector hierarchies (`SuccessiveProjectorSolver`, `AugmentedProjectorSolver`) derive from
`ProjectorSolver`, which

- collects the task terms once per cycle and turns OSC and IWIS tasks into one task force
  ``f̂ᵢ = Λ̂ᵢ (ẍᵢ - J̇ᵢ q̇ - Jᵢ a) (+ K e + D ė for IWIS)``, where ``a`` is the joint acceleration
  the torque computed so far produces without external torque;
- keeps every per-cycle quantity in preallocated buffers and uses ``M⁻¹`` from the snapshot
  (no factorisation of ``M``);
- hands constraint handling to the SJS saturation loop (`service.solvers.sjs`) whenever
  constraints are given: the loop places a saturation task above the hierarchy and calls
  `ProjectorSolver._hierarchy` again with it.

Dynamics convention: ``M q̈ + ν + g = τ + τ_ext``. The torque returned is total (includes ``g``).
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Sequence

import numpy as np
from pydantic import Field

from service.config.base import StrictModel
from service.constraints.base import Constraint
from service.errors import ShapeError, SolverError
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers.base import Solver, SolverResult
from service.solvers.singular import SingularityConfig, SmoothInverse
from service.solvers.sjs import SaturationConfig, SaturationLoop
from service.tasks.base import ImpedanceKind, Task, TaskTerms
from service.tasks.impedance import double_diagonalization_damping


class ProjectorConfig(StrictModel):
    """Options shared by the projector solvers.

    Attributes:
        singularity: Default thresholds of the smooth inversion (eq. 2.37).
        task_singularity: Per task name, thresholds that replace the default (task spaces have
            different units: 1/kg for positions, 1/(kg m²) for rotations and joints).
        saturation: Options of the SJS saturation loop (used when constraints are given).
    """

    singularity: SingularityConfig = Field(default_factory=SingularityConfig)
    task_singularity: dict[str, SingularityConfig] = Field(default_factory=dict)
    saturation: SaturationConfig = Field(default_factory=SaturationConfig)


class _Level:
    """Buffers of one task level (dimension k) of a hierarchy with nv joints."""

    def __init__(self, task: Task, nv: int, sing: SingularityConfig) -> None:
        k = task.dim
        self.task = task
        self.k = k
        self.iwis = task.kind is ImpedanceKind.IWIS
        self.inv = SmoothInverse(k, sing)
        self.JhT = np.zeros((nv, k))  # Ĵᵀ = N Jᵀ
        self.MiJhT = np.zeros((nv, k))  # M⁻¹ Ĵᵀ
        self.Li = np.zeros((k, k))  # Λ̂⁻¹
        self.L = np.zeros((k, k))  # Λ̂ (regularised)
        self.LS = np.zeros((k, k))  # Λ̂^{1/2} (IWIS only)
        self.D = np.zeros((k, k))  # IWIS damping matrix
        self.r = np.zeros(k)  # residual acceleration
        self.f = np.zeros(k)  # task force f̂
        self.fk = np.zeros(k)  # IWIS spring-damper part
        self.JbT = np.zeros((k, nv))  # J̄ᵀ = Λ̂ Ĵ M⁻¹ (projector update)
        z = np.zeros(k)
        self.terms = TaskTerms(np.zeros((k, nv)), z, z, z, z, z, z)
        """The task's terms of this cycle (zeros before the first cycle)."""


class ProjectorSolver(Solver):
    """Base of the projector hierarchies; subclasses implement `_hierarchy`.

    Args:
        nv: Number of joints.
        tasks: Task stack, highest priority first.
        constraints: Constraint stack; when not empty, the SJS loop of Fig. 3.7 / 4.1 keeps
            every row inside its acceleration box.
        config: Options.

    Raises:
        ShapeError: If a task or constraint was built for another number of joints.
        SolverError: If the task stack is empty.
    """

    name = "projector"

    def __init__(
        self,
        nv: int,
        tasks: Sequence[Task],
        constraints: Sequence[Constraint] = (),
        *,
        config: ProjectorConfig | None = None,
    ) -> None:
        super().__init__(nv, tasks, constraints)
        cfg = config if config is not None else ProjectorConfig()
        self.config = cfg
        if not self.tasks:
            raise SolverError(f"{self.name}: the task stack is empty")
        for name, item_nv in [(t.name, t.nv) for t in self.tasks] + [
            (c.name, c.nv) for c in self.constraints
        ]:
            if item_nv != nv:
                raise ShapeError(f"{name!r}: built for nv={item_nv}, solver has nv={nv}")
        self.levels = [
            _Level(t, nv, cfg.task_singularity.get(t.name, cfg.singularity)) for t in self.tasks
        ]
        n = nv
        self._eye = np.eye(n)
        # State handed from the saturation level to the hierarchy (Fig. 4.1): torque, projector
        # and acceleration that the levels above the tasks produce.
        self._tau0 = np.zeros(n)
        self._N0 = np.eye(n)
        self._a0 = np.zeros(n)
        # Output of `_hierarchy`: torque without g, acceleration without τ_ext.
        self._tau = np.zeros(n)
        self._acc = np.zeros(n)
        self._a_nu = np.zeros(n)  # -M⁻¹ ν
        self._a_ext = np.zeros(n)  # M⁻¹ τ_ext
        self._vn = np.zeros(n)
        self._vk = np.zeros(max(lv.k for lv in self.levels))
        self.sjs: SaturationLoop | None = (
            SaturationLoop(self, self.constraints, cfg.saturation) if self.constraints else None
        )

    # ------------------------------------------------------------------ per cycle

    def solve(self, snap: ModelSnapshot, t: float, dt: float, tau_ext: FloatArray) -> SolverResult:
        """Compute the torque of the hierarchy (with SJS when constraints are given).

        Args:
            snap: The cycle's model snapshot.
            t: Time [s].
            dt: Control period [s].
            tau_ext: Measured/estimated external joint torque [Nm], shape (nv,). It enters only
                the prediction of the constrained accelerations (eq. 3.18) and the saturation
                task (eq. 3.19); the tasks never cancel it (App. A.3).

        Returns:
            The shared result: total torque (incl. ``g``), predicted ``q̈`` (incl.
            ``M⁻¹ τ_ext``) and diagnostics.
        """
        res = self.result
        diag = res.diag
        diag.events.clear()
        diag.iterations = 0
        diag.stopped = False
        for lv in self.levels:
            lv.terms = lv.task.compute(snap, t)
        Mi = snap.M_inv
        np.dot(Mi, snap.nu, out=self._a_nu)
        np.negative(self._a_nu, out=self._a_nu)
        np.dot(Mi, tau_ext, out=self._a_ext)
        if self.sjs is not None:
            self.sjs.run(snap, dt)
        else:
            self._top_none()
            self._hierarchy(snap, top=False)
        np.add(self._tau, snap.g, out=res.tau)
        np.add(self._acc, self._a_ext, out=res.ddq)
        return res

    def _top_none(self) -> None:
        """Reset the top state: no saturation task (``τ₀ = 0, N₀ = I, a₀ = -M⁻¹ν``)."""
        self._tau0[:] = 0.0
        np.copyto(self._N0, self._eye)
        np.copyto(self._a0, self._a_nu)

    @abstractmethod
    def _hierarchy(self, snap: ModelSnapshot, top: bool) -> None:
        """Compute the task torques below the top state into ``_tau`` (no g) and ``_acc``.

        Args:
            snap: The snapshot.
            top: False when ``_tau0, _N0, _a0`` are the neutral state (no saturation task),
                True when a saturation task sits above the tasks (its torque, null-space
                projector and acceleration are in those buffers).
        """

    # ------------------------------------------------------------------ helpers

    def _task_force(self, lv: _Level, a: FloatArray) -> FloatArray:
        """Task force ``f̂ = Λ̂ (ẍ - J̇ q̇ - J a)`` (OSC) or ``Λ̂ (ẍ_d - J̇ q̇ - J a) + K e + D ė`` (IWIS).

        Needs ``lv.Li`` (``Λ̂⁻¹``) filled; writes ``lv.L`` and returns ``lv.f``.

        Args:
            lv: The level.
            a: Joint acceleration that the torques above produce, including ``-M⁻¹ν``.
        """
        terms = lv.terms
        r = lv.r
        np.dot(terms.J, a, out=r)
        np.add(r, terms.dJdq, out=r)
        np.subtract(terms.ddx, r, out=r)
        if not lv.iwis:
            lv.inv.inverse(lv.Li, lv.L)
            return np.dot(lv.L, r, out=lv.f)
        return self._iwis_force(lv)

    def _iwis_force(self, lv: _Level) -> FloatArray:
        """IWIS force ``Λ̂ (ẍ_d - J̇q̇ - J a) + K e + D ė`` with ``D`` of eq. 2.16 built from Λ̂."""
        terms = lv.terms
        lv.inv.inverse(lv.Li, lv.L)
        if lv.inv.regular:
            double_diagonalization_damping(lv.L, terms.stiffness, terms.damping, out=lv.D)
        else:
            psd_damping(lv.L, terms.stiffness, terms.damping, out=lv.D)
        np.dot(lv.L, lv.r, out=lv.f)
        np.dot(lv.D, terms.derror, out=lv.fk)
        lv.f += lv.fk
        np.multiply(terms.stiffness, terms.error, out=lv.fk)
        lv.f += lv.fk
        return lv.f


def psd_damping(
    Lambda: FloatArray, K: FloatArray, xi: FloatArray, out: FloatArray
) -> FloatArray:
    """Double-diagonalisation damping (eq. 2.16) for a *semi*-definite inertia.

    With ``K = diag(k) > 0`` and ``Λ₀ = K^{-1/2} Λ K^{-1/2}``, the factor ``Q = K^{1/2} V Σ^{1/2}``
    of eq. 2.15 (``Λ₀ = V Σ Vᵀ``) gives ``D = 2 Q D_ξ K₀^{1/2} Qᵀ = 2 K^{1/2} (ξ Λ₀)^{1/2}...``;
    for a common ratio ``ξ`` this is ``D = 2 ξ K^{1/2} Λ₀^{1/2} K^{1/2}``, which stays finite when
    ``Λ`` loses rank (the regularised inertia of a singular task). Per-coordinate ratios enter
    symmetrically as ``ξ^{1/2} (·) ξ^{1/2}``. Agrees with
    `service.tasks.impedance.double_diagonalization_damping` for a definite ``Λ`` and one ratio.

    Args:
        Lambda: ``Λ ∈ R^{k×k}``, symmetric positive semi-definite.
        K: Diagonal stiffness ``∈ R^k``, entries ≥ 0 (zeros are treated as 1e-12).
        xi: Damping ratios ``∈ R^k``.
        out: Output ``D ∈ R^{k×k}``.

    Returns:
        ``out``.
    """
    ks = np.sqrt(np.maximum(K, 1e-12))
    L0 = Lambda / np.outer(ks, ks)
    w, V = np.linalg.eigh(0.5 * (L0 + L0.T))
    S = (V * np.sqrt(np.maximum(w, 0.0))) @ V.T
    g = ks * np.sqrt(np.maximum(xi, 0.0))
    np.multiply(S, np.outer(g, g), out=out)
    out *= 2.0
    return out
