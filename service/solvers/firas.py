"""Joint limits by potential fields on top of a projector hierarchy (thesis ch. 3.1-3.2).

The baseline the thesis compares SJS against. Distances to the limits (eq. 3.1)
``ρ_lo = q - q_min``, ``ρ_hi = q_max - q``; inside the critical zone ``ρ <= ρ₀`` the FIRAS
function of [Kha85] pushes the joint back (eq. 3.2-3.4):

    γ_lo = +η (1/ρ_lo - 1/ρ₀) / ρ_lo²,   γ_hi = -η (1/ρ_hi - 1/ρ₀) / ρ_hi²,   f = γ_lo + γ_hi

The rows of the joints under a field form ``J_lim`` (unit rows, eq. 3.5-3.6) and

    τ = τ_lim + N_lim (τ_stack - g) + g,   τ_lim = J_limᵀ (f + μ_lim)

(force control of ch. 2.1 with ``J_t = J_lim``), which gives the limited joints the acceleration
``Λ_lim⁻¹ f`` whatever the tasks ask. Implemented as ``τ = τ_stack + J_limᵀ (f - Λ_lim y_lim)``
with ``y = M⁻¹(τ_stack - g - ν)``, the same torque in fewer operations.

Variable gain (ch. 3.2, ``variable_gain: true``): a damping zone outside the critical zone,
active only while the joint moves towards its limit, with the field of eq. 3.3 in the shifted
distance ``ρ̃ = ρ + ρ₀`` (printed ``ρ̃ⱼ = q̄ⱼ + ρ̄ⱼ₍₀₎ - qⱼ``), influence ``ρ̃₀`` (the damping-zone
threshold; the zone is ``ρ₀ < ρ <= ρ̃₀ - ρ₀``) and the gain of eq. 3.10

    η = Λⱼ ρ̇ⱼ² / (1/ρⱼ - 1/ρ₀)²,   Λⱼ = 1 / (M⁻¹)ⱼⱼ   (eq. 2.6 for one joint row)

which grows without bound as the joint nears the critical zone with speed left, so the joint
arrives there with (asymptotically) zero speed. Eq. 3.9 prints ``ρ̃ⱼ`` where eq. 3.10, which is
implemented, has ``ρ̄ⱼ``; with ``ρ̃`` the gain would stay bounded and the stated purpose (zero
speed at the critical zone) would not follow. ``eta_max`` optionally caps the gain.

The upper-limit boundary of the critical zone is ``q_max - ρ₀`` (the text's ``q̄ⱼ + ρ̄ⱼ₍₀₎``
has a sign slip).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from service.config.base import Angle, AngleList, StrictModel
from service.constraints.base import Constraint
from service.errors import ConfigError
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers.augmented import AugmentedConfig, AugmentedProjectorSolver
from service.solvers.base import Solver, SolverResult
from service.solvers.projector import ProjectorSolver
from service.solvers.successive import SuccessiveConfig, SuccessiveProjectorSolver
from service.tasks.base import Task

HierarchyConfig = Annotated[SuccessiveConfig | AugmentedConfig, Field(discriminator="kind")]
"""A projector hierarchy configuration (``kind: successive`` or ``kind: augmented``)."""


def firas_gamma(rho: float, rho0: float, eta: float) -> float:
    """Magnitude of the FIRAS repulsion for distance ``ρ`` (eq. 3.2; eq. 3.3 is its negative).

    Args:
        rho: Distance to the limit [rad], > 0.
        rho0: Influence distance ``ρ₀`` [rad].
        eta: Gain ``η`` [Nm·rad³].

    Returns:
        ``η (1/ρ - 1/ρ₀) / ρ²`` inside ``ρ <= ρ₀``, else 0 [Nm].
    """
    if rho > rho0:
        return 0.0
    return eta * (1.0 / rho - 1.0 / rho0) / (rho * rho)


def variable_eta(Lambda: float, drho: float, rho: float, rho0: float) -> float:
    """The variable gain of eq. 3.10: ``η = Λ ρ̇² / (1/ρ - 1/ρ₀)²``.

    Args:
        Lambda: Joint-space inertia of the joint row ``Λⱼ`` [kg·m²].
        drho: Rate of the distance ``ρ̇`` [rad/s].
        rho: Distance to the physical limit ``ρ > ρ₀`` [rad].
        rho0: Critical-zone width ``ρ₀`` [rad].

    Returns:
        ``η`` [Nm·rad³].
    """
    d = 1.0 / rho - 1.0 / rho0
    return Lambda * drho * drho / (d * d)


def _per_joint(name: str, value: float | list[float], n: int) -> FloatArray:
    if isinstance(value, int | float):
        return np.full(n, float(value))
    if len(value) != n:
        raise ConfigError(f"firas: {name}: expected a scalar or {n} values, got {len(value)}")
    return np.array(value, dtype=float)


class FirasConfig(StrictModel):
    """Configuration of `FirasSolver` (``kind: firas``).

    Attributes:
        kind: ``firas``.
        hierarchy: The projector hierarchy below the fields (default: augmented).
        position_min: Physical lower joint limits ``q_min`` [rad] (YAML may use ``{deg: ...}``).
        position_max: Physical upper joint limits ``q_max`` [rad].
        critical_distance: Critical-zone width ``ρ₀`` [rad], scalar or per joint.
        eta: FIRAS gain ``η`` of the critical zone [Nm·rad³], scalar or per joint.
        variable_gain: Add the damping zone with the variable gain of eq. 3.10.
        damping_distance: Damping-zone threshold ``ρ̃₀`` in the shifted distance
            ``ρ̃ = ρ + ρ₀`` [rad], must exceed ``2 ρ₀``; needed with ``variable_gain``.
        eta_max: Optional cap of the variable gain [Nm·rad³].
        min_distance: Distances below it (at or past a limit) are evaluated at it [rad].
    """

    kind: Literal["firas"] = "firas"
    hierarchy: HierarchyConfig = Field(default_factory=AugmentedConfig)
    position_min: AngleList
    position_max: AngleList
    critical_distance: Angle | AngleList
    eta: float | list[float]
    variable_gain: bool = False
    damping_distance: Angle | AngleList | None = None
    eta_max: float | None = Field(default=None, gt=0.0)
    min_distance: float = Field(default=1e-3, gt=0.0)

    @model_validator(mode="after")
    def _consistent(self) -> FirasConfig:
        n = len(self.position_min)
        if len(self.position_max) != n:
            raise ValueError(f"position_max: expected {n} values, got {len(self.position_max)}")
        if any(not lo < hi for lo, hi in zip(self.position_min, self.position_max, strict=True)):
            raise ValueError("position_min must be < position_max for every joint")
        rho0 = _per_joint("critical_distance", self.critical_distance, n)
        if np.any(rho0 <= 0.0):
            raise ValueError("critical_distance: every value must be > 0")
        if np.any(_per_joint("eta", self.eta, n) < 0.0):
            raise ValueError("eta: every value must be >= 0")
        if self.variable_gain:
            if self.damping_distance is None:
                raise ValueError("damping_distance: required with variable_gain")
            rt0 = _per_joint("damping_distance", self.damping_distance, n)
            if np.any(rt0 <= 2.0 * rho0):
                raise ValueError(
                    "damping_distance: must exceed 2 * critical_distance (ρ̃₀ > 2ρ₀), "
                    f"got {rt0.tolist()} vs {(2.0 * rho0).tolist()}"
                )
        return self


class FirasSolver(Solver):
    """A projector hierarchy with FIRAS (optionally variable-gain) joint-limit fields on top.

    Args:
        nv: Number of joints.
        tasks: Task stack, highest priority first.
        constraints: Passed to the hierarchy (handled by its SJS loop, below the fields).
        config: Options.

    Raises:
        ConfigError: If the limit lists do not have ``nv`` values.
    """

    name = "firas"

    def __init__(
        self,
        nv: int,
        tasks: Sequence[Task],
        constraints: Sequence[Constraint] = (),
        *,
        config: FirasConfig,
    ) -> None:
        super().__init__(nv, tasks, constraints)
        if len(config.position_min) != nv:
            raise ConfigError(
                f"firas: position_min: expected {nv} values, got {len(config.position_min)}"
            )
        self.config = config
        h = config.hierarchy
        self.inner: ProjectorSolver
        if isinstance(h, SuccessiveConfig):
            self.inner = SuccessiveProjectorSolver(nv, tasks, constraints, config=h)
        else:
            self.inner = AugmentedProjectorSolver(nv, tasks, constraints, config=h)
        self.q_min = np.array(config.position_min, dtype=float)
        self.q_max = np.array(config.position_max, dtype=float)
        self.rho0 = _per_joint("critical_distance", config.critical_distance, nv)
        self.eta = _per_joint("eta", config.eta, nv)
        self.rho_t0 = (
            _per_joint("damping_distance", config.damping_distance, nv)
            if config.damping_distance is not None
            else np.full(nv, math.inf)
        )
        self.f_firas = np.zeros(nv)
        """Joint torques of the fields this cycle, ``f_FIRAS`` (eq. 3.4) [Nm]."""
        self.zone = np.zeros(nv, dtype=np.int8)
        """Per joint: 0 free, 1 critical zone, 2 damping zone (this cycle)."""
        self.eta_var = np.zeros(nv)
        """Per joint: variable gain of eq. 3.10 used this cycle (0 outside the damping zone)."""

    @property
    def stop_latched(self) -> bool:
        """True while the hierarchy's SJS stop strategy is latched."""
        return self.inner.stop_latched

    def release_stop(self) -> None:
        """Release a latched stop of the hierarchy's SJS loop."""
        self.inner.release_stop()

    def _side(self, j: int, rho: float, drho: float, Lambda: float) -> tuple[float, int, float]:
        """Repulsion magnitude (pushing ``ρ`` up), zone and variable gain for one limit side."""
        rho0 = float(self.rho0[j])
        if rho <= rho0:
            r = max(rho, self.config.min_distance)
            return firas_gamma(r, rho0, float(self.eta[j])), 1, 0.0
        if not self.config.variable_gain or drho >= 0.0:
            return 0.0, 0, 0.0
        rt, rt0 = rho + rho0, float(self.rho_t0[j])
        if rt > rt0:
            return 0.0, 0, 0.0
        eta = variable_eta(Lambda, drho, rho, rho0)
        if self.config.eta_max is not None:
            eta = min(eta, self.config.eta_max)
        return firas_gamma(rt, rt0, eta), 2, eta

    def solve(self, snap: ModelSnapshot, t: float, dt: float, tau_ext: FloatArray) -> SolverResult:
        """Hierarchy torque, then the fields of the joints in a zone (eq. 3.4-3.6).

        Args:
            snap: The cycle's model snapshot.
            t: Time [s].
            dt: Control period [s].
            tau_ext: External joint torque [Nm], shape (nv,) (used by the hierarchy's SJS only).
        """
        inner = self.inner
        ires = inner.solve(snap, t, dt, tau_ext)
        res = self.result
        d, idiag = res.diag, ires.diag
        np.copyto(d.active, idiag.active)
        d.iterations, d.stopped = idiag.iterations, idiag.stopped
        d.events.clear()
        d.events.extend(idiag.events)
        np.copyto(res.tau, ires.tau)
        np.copyto(res.ddq, ires.ddq)
        if idiag.stopped:
            self.f_firas[:] = 0.0
            self.zone[:] = 0
            return res
        Mi = snap.M_inv
        q, dq = snap.q.tolist(), snap.dq.tolist()
        lo, hi = self.q_min.tolist(), self.q_max.tolist()
        active: list[int] = []
        for j in range(self.nv):
            Lj = 1.0 / float(Mi[j, j])
            g_lo, z_lo, e_lo = self._side(j, q[j] - lo[j], dq[j], Lj)
            g_hi, z_hi, e_hi = self._side(j, hi[j] - q[j], -dq[j], Lj)
            f = g_lo - g_hi
            self.f_firas[j] = f
            self.zone[j] = max(z_lo, z_hi)
            self.eta_var[j] = max(e_lo, e_hi)
            if z_lo or z_hi:
                active.append(j)
        if not active:
            return res
        S = np.array(active)
        # τ += J_Sᵀ (f_S - Λ_S y_S) with Λ_S = ((M⁻¹)_SS)⁻¹ and y the hierarchy's acceleration
        # without τ_ext: the limited joints then get q̈_S = Λ_S⁻¹ f_S (plus the τ_ext part).
        A = Mi[np.ix_(S, S)]
        corr = self.f_firas[S] - np.linalg.solve(A, inner._acc[S])
        res.tau[S] += corr
        res.ddq += Mi[:, S] @ corr
        return res
