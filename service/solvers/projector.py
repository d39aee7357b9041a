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
from pydantic import Field, PositiveFloat

from service.config.base import StrictModel
from service.constraints.base import Constraint
from service.errors import ShapeError, SolverError
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers import _lapack
from service.solvers.base import Solver, SolverResult
from service.solvers.singular import SingularityConfig, SmoothInverse
from service.solvers.sjs import SaturationConfig, SaturationLoop
from service.tasks.base import ImpedanceKind, Task, TaskTerms
from service.tasks.impedance import double_diagonalization_damping


class ProjectorConfig(StrictModel):
    """Options shared by the projector solvers.

    Attributes:
        singularity: Default thresholds of the smooth inversion (eq. 2.37) [1/kg for position
            rows; rotation rows mix in 1/(kg m²)].
        joint_singularity: Default thresholds of joint-space tasks (``dim == nv``)
            [1/(kg m²)]. Below a task inside its band, a joint task takes over the directions
            that task releases; thresholds much smaller than ``1/λ_max(M)`` make that hand-over
            steep (tested: up to 14 Nm per mrad with the Cartesian defaults, 2.3 with these).
        task_singularity: Per task name, thresholds that replace the defaults.
        saturation: Options of the SJS saturation loop (used when constraints are given).
        joint_shortcut: Closed form for a last OSC task with ``J = I`` when it gives the same
            torque as the eigen-decomposition (see `ProjectorSolver._joint_shortcut_ok`).
        torque_clip: **Baseline, not a safety feature.** The "naive torque clipping" the thesis
            compares DCTS against (ch. 6, octagon star): the total torque (incl. ``g``), after
            the hierarchy and SJS, is clipped per joint to ``±torque_clip`` [Nm] (one value
            for every joint, or one per joint). Clipping ignores the hierarchy and the
            constraints (a clipped torque no longer keeps SJS's boxes or the task priorities;
            that is what the comparison shows); torque limits that respect them are DCTS's
            (`service.solvers.dcts`). None (default): no clipping. When it binds, the solver
            counts the cycle (`ProjectorSolver.clipped_cycles`) and raises an event when it
            starts binding.
    """

    singularity: SingularityConfig = Field(default_factory=SingularityConfig)
    joint_singularity: SingularityConfig = Field(
        default_factory=lambda: SingularityConfig(sigma_min=0.02, sigma_max=0.15)
    )
    task_singularity: dict[str, SingularityConfig] = Field(default_factory=dict)
    saturation: SaturationConfig = Field(default_factory=SaturationConfig)
    joint_shortcut: bool = True
    torque_clip: PositiveFloat | list[PositiveFloat] | None = None


class _Level:
    """Buffers of one task level (rows ``s:e`` of the stacked level buffers, ``nv`` joints)."""

    def __init__(
        self, task: Task, s: int, Jh: FloatArray, JhMi: FloatArray, f: FloatArray,
        sing: SingularityConfig,
    ) -> None:
        k, nv = task.dim, Jh.shape[1]
        self.task = task
        self.k = k
        self.s = s
        self.iwis = task.kind is ImpedanceKind.IWIS
        self.joint = k == nv and not self.iwis  # candidate for the J = I shortcut
        self.inv = SmoothInverse(k, sing)
        self.Jh = Jh  # Ĵ = J Nᵀ (successive: J Nˢᵘᶜᵀ), view of the stacked buffer
        self.JhMi = JhMi  # Ĵ M⁻¹ (successive: J M⁻¹)
        self.f = f  # task force f̂
        self.Li = np.zeros((k, k))  # Λ̂⁻¹
        self.L = np.zeros((k, k))  # Λ̂ (regularised)
        self.D = np.zeros((k, k))  # IWIS damping matrix
        self.psd = PsdDamping(k)  # its buffers when Λ̂ is singular
        self.r = np.zeros(k)  # residual acceleration
        self.r0 = np.zeros(k)  # ẍ - J̇ q̇ of this cycle (the residual at a = 0); read only
        self.zero_drift = task.zero_drift
        self.fk = np.zeros(k)  # IWIS spring-damper part
        self.X = np.zeros((k, nv))  # Λ̂ Ĵ M⁻¹ (projector update)
        self.eq = np.zeros((k, nv), dtype=bool)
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
    _tau_from_acc = False
    """True when `_hierarchy` leaves only the acceleration; `solve` then sets the total torque
    ``τ = M q̈ + ν + g`` from it (``_tau`` is not used)."""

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
        n = nv
        K = sum(t.dim for t in self.tasks)
        # Rows [mm - m, mm) of _rows hold the m saturated constraint rows (filled backwards by
        # the SJS loop), rows [mm, mm + K) the levels' Ĵ: the Jacobians above any level are one
        # contiguous block. The torque is one product Σ Ĵᵢᵀ f̂ᵢ = Ĵ_allᵀ f_all.
        self._mm = min(sum(c.dim for c in self.constraints), n)
        self._rows = np.zeros((self._mm + K, n))
        self._Jh = self._rows[self._mm :]
        self._JhMi = np.zeros((K, n))
        self._f = np.zeros(K)
        self.levels: list[_Level] = []
        s = 0
        for t in self.tasks:
            e = s + t.dim
            default = cfg.joint_singularity if t.dim == n else cfg.singularity
            sing = cfg.task_singularity.get(t.name, default)
            self.levels.append(_Level(t, s, self._Jh[s:e], self._JhMi[s:e], self._f[s:e], sing))
            s = e
        self._eye = np.eye(n)
        self._eye_bytes = self._eye.tobytes()
        self._M_seen: FloatArray | None = None
        self._M_diag = self._eye.diagonal()
        # State handed from the saturation level to the hierarchy (Fig. 4.1): torque, projector
        # and acceleration that the saturation task produces.
        self._tau0 = np.zeros(n)
        self._N0 = np.eye(n)
        self._a0 = np.zeros(n)
        # Output of `_hierarchy`: torque without g (not with `_tau_from_acc`), acceleration
        # without τ_ext.
        self._tau = np.zeros(n)
        self._acc = np.zeros(n)
        self._a_nu = np.zeros(n)  # -M⁻¹ ν, read through `_nu_acc`
        self._a_nu_stale = True
        self._snap: ModelSnapshot | None = None  # the snapshot of the cycle being solved
        self._a_ext = np.zeros(n)  # M⁻¹ τ_ext
        self._vn = np.zeros(n)
        self._vn2 = np.zeros(n)
        self._G = [np.zeros((k, k)) for k in range(self._rows.shape[0] + 1)]
        # Right-hand sides of the rows of _rows in the closed forms: J_c q̈ of a saturated row
        # (written by the SJS loop), ẍ - J̇ q̇ of a task's rows.
        self._beta = np.zeros(self._rows.shape[0])
        self._joint_ok = False
        self._joint_candidate = cfg.joint_shortcut and self.levels[-1].joint
        self.shortcut_used = False
        """True when the last `_hierarchy` call used the ``J = I`` shortcut for the last task."""
        self.sjs: SaturationLoop | None = (
            SaturationLoop(self, self.constraints, cfg.saturation) if self.constraints else None
        )
        clip = cfg.torque_clip
        if isinstance(clip, list) and len(clip) != n:
            raise ShapeError(f"{self.name}: torque_clip has {len(clip)} values, expected 1 or nv={n}")
        self._clip: FloatArray | None = None if clip is None else np.broadcast_to(
            np.asarray(clip, dtype=np.float64), (n,)).copy()
        self._unclipped = np.zeros(n)
        self._dtau = np.zeros(n)
        self._clip_binding = False
        self.clipped_cycles = 0
        """Cycles in which ``torque_clip`` changed the torque (since construction)."""

    @property
    def stop_latched(self) -> bool:
        """True while the SJS stop strategy is latched (after a constraint conflict)."""
        return self.sjs is not None and self.sjs.stopped

    def release_stop(self) -> None:
        """Release a latched stop; the next cycle runs the hierarchy again."""
        if self.sjs is not None:
            self.sjs.release()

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
            terms = lv.task.compute(snap, t)
            lv.terms = terms
            if lv.zero_drift:  # ẍ - J̇ q̇ = ẍ: the task's own buffer (never written here)
                lv.r0 = terms.ddx
            else:
                np.subtract(terms.ddx, terms.dJdq, out=lv.r0)
        self._check_joint_shortcut(snap)
        Mi = snap.M_inv
        self._snap = snap
        self._a_nu_stale = True  # -M⁻¹ν on first use (the closed forms without saturation need none)
        np.dot(Mi, tau_ext, out=self._a_ext)
        if self.sjs is not None:
            self.sjs.run(snap, dt)
        elif not self._fast_begin(snap):
            self._hierarchy(snap, top=False)
        if self._tau_from_acc:  # the total torque from the hierarchy's acceleration: M q̈ + ν + g
            np.dot(snap.M, self._acc, out=res.tau)
            res.tau += snap.nle
        else:
            np.add(self._tau, snap.g, out=res.tau)
        np.add(self._acc, self._a_ext, out=res.ddq)
        if self._clip is not None:
            self._apply_clip(snap, t)
        return res

    @property
    def unclipped_tau(self) -> FloatArray:
        """The last cycle's total torque before ``torque_clip`` [Nm].

        A buffer; equals ``result.tau`` when the clip did not bind or is off.
        """
        return self._unclipped if self._clip is not None else self.result.tau

    def _apply_clip(self, snap: ModelSnapshot, t: float) -> None:
        """The ``torque_clip`` baseline: clip the total torque, correct the predicted ``q̈``."""
        res = self.result
        clip = self._clip
        if clip is None:  # pragma: no cover - checked by the caller
            return
        tau = res.tau
        np.copyto(self._unclipped, tau)
        np.clip(tau, -clip, clip, out=tau)
        d = self._dtau
        np.subtract(tau, self._unclipped, out=d)
        binding = bool(d.any())
        if binding:
            self.clipped_cycles += 1
            # The prediction follows the torque actually sent: q̈ += M⁻¹ (τ_clipped - τ).
            res.ddq += snap.M_inv @ d
            if not self._clip_binding:
                joints = np.flatnonzero(d).tolist()
                res.diag.events.append(
                    f"{self.name}: torque_clip binds at t = {t:.3f} s on joints "
                    f"{[j + 1 for j in joints]} (|τ| up to {float(np.abs(self._unclipped).max()):.1f} Nm)"
                )
        elif self._clip_binding:
            res.diag.events.append(f"{self.name}: torque_clip released at t = {t:.3f} s")
        self._clip_binding = binding

    def _nu_acc(self) -> FloatArray:
        """``-M⁻¹ ν`` of the cycle being solved (computed on the first call of the cycle)."""
        if self._a_nu_stale:
            snap = self._snap
            if snap is None:  # pragma: no cover - only called from within `solve`
                raise SolverError(f"{self.name}: no cycle is being solved")
            np.dot(snap.M_inv, snap.nu, out=self._a_nu)
            np.negative(self._a_nu, out=self._a_nu)
            self._a_nu_stale = False
        return self._a_nu

    @abstractmethod
    def _hierarchy(self, snap: ModelSnapshot, top: bool) -> None:
        """Compute the tasks' acceleration ``_acc`` and (unless ``_tau_from_acc``) torque ``_tau``.

        With ``_tau_from_acc``, `solve` forms the total torque once from ``_acc``.

        Args:
            snap: The snapshot.
            top: False: no saturation task. True: a saturation task sits above the tasks; its
                torque, null-space projector and acceleration are in ``_tau0, _N0, _a0``. The
                SJS loop calls ``top=False`` first in every cycle.
        """

    def _fast_begin(self, snap: ModelSnapshot) -> bool:
        """Closed form of this cycle's hierarchy without saturated rows, if the solver has one.

        Returns:
            True when ``_acc`` was set (the SJS loop then calls `_fast_update` after each
            saturated row); False: the caller runs `_hierarchy`.
        """
        return False

    def _fast_update(self, snap: ModelSnapshot, m: int, how: str) -> bool:
        """Closed form after the saturation level changed, if possible.

        ``how``: ``append`` (a row was added to the basis), ``retarget`` (the same basis, other
        rows and targets) or ``rebuild`` (a new basis).

        Returns:
            True when ``_acc`` was updated; False: the caller builds the saturation level's
            ``_N0, _a0`` and runs `_hierarchy` (for the rest of the cycle).
        """
        return False

    # ------------------------------------------------------------------ helpers

    def _joint_shortcut_ok(self, lv: _Level, snap: ModelSnapshot, exact_above: bool) -> bool:
        """Whether the last level may use the closed form for ``J = I`` (OSC).

        The eigen-decomposition of a joint task below exactly inverted levels (exact, idempotent
        projector ``N``) sees ``Λ̂⁻¹ = M⁻¹ N``: zero eigenvalues on the directions the levels
        above use (cut, ``h = 0``) and the others ``>= 1/λ_max(M) >= 1/tr(M)`` (interlacing);
        if ``σ_max tr(M) <= 1`` all of them are inverted exactly and the task's acceleration is
        the Euclidean projection of its residual on the null space of the levels above.
        """
        return exact_above and self._joint_ok

    def _check_joint_shortcut(self, snap: ModelSnapshot) -> None:
        """Per cycle: may the last level use the ``J = I`` closed form (if exact above)?"""
        if not self._joint_candidate:
            self._joint_ok = False
            return
        lv = self.levels[-1]
        M = snap.M
        if M is not self._M_seen:  # a view of the diagonal of the model's persistent buffer
            self._M_seen, self._M_diag = M, M.diagonal()
        # tr(M) as a float sum: numpy's reductions cost several µs on a 7×7 matrix.
        self._joint_ok = (
            lv.inv.sigma_max * sum(self._M_diag.tolist()) <= 1.0
            and lv.terms.J.tobytes() == self._eye_bytes  # J = I exactly (bitwise)
        )

    def _task_force(self, lv: _Level, a: FloatArray, slot: int = 0) -> FloatArray:
        """Task force ``f̂ = Λ̂ (ẍ - J̇ q̇ - J a)`` (OSC) or ``Λ̂ (ẍ_d - J̇ q̇ - J a) + K e + D ė`` (IWIS).

        Needs ``lv.Li`` (``Λ̂⁻¹``) filled; writes ``lv.L`` and returns ``lv.f``.

        Args:
            lv: The level.
            a: Joint acceleration that the torques above produce, including ``-M⁻¹ν``.
            slot: Call slot of the smooth inversion (0 without, 1 with a saturation task above).
        """
        r = lv.r
        np.dot(lv.terms.J, a, out=r)
        np.subtract(lv.r0, r, out=r)
        lv.inv.inverse(lv.Li, lv.L, slot)
        if not lv.iwis:
            return np.dot(lv.L, r, out=lv.f)
        return self._iwis_force(lv)

    def _iwis_force(self, lv: _Level) -> FloatArray:
        """IWIS force ``Λ̂ (ẍ_d - J̇q̇ - J a) + K e + D ė`` with ``D`` of eq. 2.16 built from Λ̂."""
        terms = lv.terms
        if lv.inv.regular:
            double_diagonalization_damping(lv.L, terms.stiffness, terms.damping, out=lv.D)
        else:
            lv.psd(lv.L, terms.stiffness, terms.damping, lv.D)
        np.dot(lv.L, lv.r, out=lv.f)
        np.dot(lv.D, terms.derror, out=lv.fk)
        lv.f += lv.fk
        np.multiply(terms.stiffness, terms.error, out=lv.fk)
        lv.f += lv.fk
        return lv.f


class PsdDamping:
    """Preallocated `psd_damping` for matrices of size ``k`` (the per-cycle path of a level).

    The factors that depend only on ``K`` and ``ξ`` (``1/(k_i k_j)^{1/2}`` and
    ``2 (ξ_i ξ_j k_i k_j)^{1/2}``) are cached and recomputed only when the gains change (a
    speed-limited task scales its stiffness); a call is then four numpy calls around one
    LAPACK ``syevd`` (`service.solvers._lapack`).

    Args:
        k: Matrix size.
    """

    def __init__(self, k: int) -> None:
        self.k = k
        self._key = b""
        self._inv_kk = np.zeros((k, k))  # 1 / (k_i k_j)^{1/2}
        self._gg2 = np.zeros((k, k))  # 2 (ξ_i ξ_j k_i k_j)^{1/2}
        self._L0 = np.zeros((k, k))
        self._VS = np.zeros((k, k))
        self._S = np.zeros((k, k))

    def __call__(self, Lambda: FloatArray, K: FloatArray, xi: FloatArray, out: FloatArray) -> FloatArray:
        """``D`` of `psd_damping` for ``Λ ∈ R^{k×k}``, ``K, ξ ∈ R^k``, written into ``out``."""
        key = K.tobytes() + xi.tobytes()
        if key != self._key:
            ks = np.sqrt(np.maximum(K, 1e-12))
            np.divide(1.0, np.outer(ks, ks), out=self._inv_kk)
            g = ks * np.sqrt(np.maximum(xi, 0.0))
            np.multiply(np.outer(g, g), 2.0, out=self._gg2)
            self._key = key
        # Λ₀ = K^{-1/2} Λ K^{-1/2} (the eigen-solver reads its lower triangle), S = Λ₀^{1/2}.
        np.multiply(Lambda, self._inv_kk, out=self._L0)
        w, V = _lapack.eigh(self._L0)
        np.maximum(w, 0.0, out=w)
        np.sqrt(w, out=w)
        np.multiply(V, w, out=self._VS)
        np.dot(self._VS, V.T, out=self._S)
        np.multiply(self._S, self._gg2, out=out)
        return out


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
    ``Λ`` must be symmetric (its lower triangle is read). The per-cycle path keeps one
    `PsdDamping` per level instead (same result, no allocation).

    Args:
        Lambda: ``Λ ∈ R^{k×k}``, symmetric positive semi-definite.
        K: Diagonal stiffness ``∈ R^k``, entries ≥ 0 (zeros are treated as 1e-12).
        xi: Damping ratios ``∈ R^k``.
        out: Output ``D ∈ R^{k×k}``.

    Returns:
        ``out``.
    """
    return PsdDamping(Lambda.shape[0])(
        np.ascontiguousarray(Lambda, dtype=np.float64),
        np.asarray(K, dtype=np.float64),
        np.asarray(xi, dtype=np.float64),
        out,
    )
