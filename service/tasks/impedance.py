"""Impedance gains of a task and the double-diagonalisation damping (thesis ch. 2.1).

Two realisations (`ImpedanceKind`):

- OSC (eq. 2.12): unit-mass inertia shaping. Stiffness ``K`` [1/s²] and damping ``D`` [1/s] are
  per-coordinate and the task hands the solver the commanded acceleration
  ``ẍ_cmd = ẍ_d + K e + D ė``. The default damping is ``D = 2 ξ √K`` (eq. 2.13, unit mass).
- IWIS (eq. 2.14): no inertia shaping. Stiffness ``K`` is physical [N/m or Nm/rad]; the solver
  builds the damping matrix from the task-space inertia ``Λ`` by double diagonalisation
  (eq. 2.15-2.16, `double_diagonalization_damping`) with the task's damping ratio ``ξ``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import Field, field_validator, model_validator

from service.config.base import StrictModel
from service.errors import ConfigError, PhriError, ShapeError, check_shape
from service.model.snapshot import FloatArray
from service.tasks.base import ImpedanceKind


def broadcast_gain(name: str, value: float | Sequence[float], k: int) -> FloatArray:
    """Broadcast a scalar gain or check a per-coordinate list against the task dimension.

    Args:
        name: Key name, used in the message.
        value: A scalar or ``k`` values.
        k: Task dimension.

    Returns:
        A new array of shape (k,).

    Raises:
        ConfigError: If a list does not have ``k`` values.
    """
    if isinstance(value, int | float):
        return np.full(k, float(value))
    arr = np.asarray(value, dtype=float)
    if arr.shape != (k,):
        raise ConfigError(f"{name}: expected a scalar or {k} values, got {len(arr)}")
    return arr


class ImpedanceGainsConfig(StrictModel):
    """Impedance keys shared by the impedance tasks (fields of each task's YAML mapping).

    Attributes:
        impedance: ``osc`` (unit-mass, eq. 2.12) or ``iwis`` (eq. 2.14).
        stiffness: Scalar or one value per task coordinate. OSC: unit-mass [1/s²];
            IWIS: physical [N/m] or [Nm/rad].
        damping: OSC only: unit-mass damping [1/s], scalar or per coordinate; default
            ``2 ξ √K`` (critical for ξ = 1).
        damping_ratio: ξ ≥ 0; OSC: used for the default damping; IWIS: damping ratio of every
            mode of the double-diagonalised system.
    """

    impedance: ImpedanceKind = ImpedanceKind.OSC
    stiffness: float | list[float] = 100.0
    damping: float | list[float] | None = None
    damping_ratio: float = Field(default=1.0, ge=0.0)

    @field_validator("stiffness", "damping")
    @classmethod
    def _non_negative(cls, value: float | list[float] | None) -> float | list[float] | None:
        values = [] if value is None else ([value] if isinstance(value, int | float) else value)
        if any(not (np.isfinite(v) and v >= 0.0) for v in values):
            raise ValueError(f"every value must be finite and >= 0, got {value}")
        return value

    @model_validator(mode="after")
    def _iwis_uses_ratio(self) -> ImpedanceGainsConfig:
        if self.impedance is ImpedanceKind.IWIS and self.damping is not None:
            raise ValueError(
                "damping: not used with impedance 'iwis' (the damping follows from Λ, K and "
                "damping_ratio, eq. 2.16); remove it or use impedance 'osc'"
            )
        return self

    def resolve(self, k: int, where: str = "") -> tuple[FloatArray, FloatArray]:
        """Per-coordinate stiffness and damping terms for a task of dimension ``k``.

        Args:
            k: Task dimension.
            where: Prefix for error messages (e.g. the task name).

        Returns:
            ``(K, D)``: OSC: unit-mass stiffness [1/s²] and damping [1/s]; IWIS: physical
            stiffness and damping ratios ξ. Both of shape (k,).

        Raises:
            ConfigError: If a per-coordinate list does not have ``k`` values.
        """
        K = broadcast_gain(f"{where}stiffness", self.stiffness, k)
        if self.impedance is ImpedanceKind.IWIS:
            return K, np.full(k, self.damping_ratio)
        if self.damping is None:
            return K, 2.0 * self.damping_ratio * np.sqrt(K)
        return K, broadcast_gain(f"{where}damping", self.damping, k)


def _check_pair(Lambda: FloatArray, K: FloatArray) -> int:
    k = int(Lambda.shape[0])
    check_shape("Lambda", Lambda, (k, k))
    if K.ndim == 1:
        check_shape("K", K, (k,))
    else:
        check_shape("K", K, (k, k))
    return k


def _check_xi(xi: float | FloatArray, k: int) -> FloatArray:
    xi_arr = np.asarray(xi, dtype=float)
    if xi_arr.ndim not in (0, 1) or (xi_arr.ndim == 1 and xi_arr.shape != (k,)):
        raise ShapeError(f"xi: expected a scalar or shape ({k},), got {xi_arr.shape}")
    return xi_arr


def double_diagonalization(Lambda: FloatArray, K: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Simultaneous diagonalisation ``Λ = Q Qᵀ``, ``K = Q K₀ Qᵀ`` (eq. 2.15).

    With ``Λ = L Lᵀ`` (Cholesky) and ``L⁻¹ K L⁻ᵀ = V K₀ Vᵀ`` (symmetric eigen-decomposition),
    ``Q = L V``; ``K₀`` holds the generalised eigenvalues of ``K`` with respect to ``Λ``.

    Args:
        Lambda: Task-space inertia ``Λ ∈ R^{k×k}``, symmetric positive definite.
        K: Stiffness, its diagonal ``∈ R^k`` or a symmetric PSD matrix ``∈ R^{k×k}``.

    Returns:
        ``(Q, k0)``: ``Q ∈ R^{k×k}`` non-singular, ``k0 ∈ R^k`` ascending, ≥ 0.

    Raises:
        ShapeError: On inconsistent shapes.
        PhriError: If ``Λ`` is not positive definite.
    """
    _check_pair(Lambda, K)
    try:
        L = np.linalg.cholesky(Lambda)
    except np.linalg.LinAlgError as exc:
        raise PhriError("double diagonalisation: Λ is not positive definite") from exc
    Linv = np.linalg.inv(L)
    Kt = Linv * K if K.ndim == 1 else Linv @ K
    Kt = Kt @ Linv.T
    Kt = 0.5 * (Kt + Kt.T)
    k0, V = np.linalg.eigh(Kt)
    np.maximum(k0, 0.0, out=k0)
    Q: FloatArray = L @ V
    return Q, k0


def double_diagonalization_damping(
    Lambda: FloatArray,
    K: FloatArray,
    xi: float | FloatArray,
    out: FloatArray | None = None,
) -> FloatArray:
    """Damping matrix by double diagonalisation (eq. 2.16): ``D = 2 Q D_ξ K₀^{1/2} Qᵀ``.

    Every mode of ``Λ ë + D ė + K e = 0`` then has natural frequency ``√k₀ᵢ`` and damping
    ratio ``ξᵢ`` (`double_diagonalization` gives ``Q`` and ``K₀``).

    Args:
        Lambda: Task-space inertia ``Λ ∈ R^{k×k}``, symmetric positive definite [kg or kg·m²].
        K: Stiffness, either the diagonal ``∈ R^k`` or a symmetric positive semi-definite
            matrix ``∈ R^{k×k}`` [N/m or Nm/rad].
        xi: Damping ratio, a scalar or one per mode ``∈ R^k`` (modes in ascending order of the
            generalised eigenvalues ``k₀``).
        out: Optional output buffer of shape (k, k).

    Returns:
        ``D ∈ R^{k×k}``, symmetric positive semi-definite [N·s/m or Nm·s/rad].

    Raises:
        ShapeError: On inconsistent shapes.
        PhriError: If ``Λ`` is not positive definite.
    """
    k = _check_pair(Lambda, K)
    xi_arr = _check_xi(xi, k)
    Q, k0 = double_diagonalization(Lambda, K)
    d = 2.0 * xi_arr * np.sqrt(k0)
    D: FloatArray = (Q * d) @ Q.T
    D = 0.5 * (D + D.T)
    if out is None:
        return D
    check_shape("out", out, (k, k))
    np.copyto(out, D)
    return out


def damped_velocity_gain(
    Lambda: FloatArray, K: FloatArray, xi: float | FloatArray
) -> FloatArray:
    """``G = D⁻¹ K`` for the double-diagonalisation damping, without inverting ``D``.

    ``D⁻¹ K = Q⁻ᵀ diag(√k₀ / (2ξ)) Qᵀ``; finite even where ``K`` (hence ``D``) is singular.
    ``G e`` is the desired velocity of eq. 5.3 for an IWIS task.

    Args:
        Lambda: ``Λ ∈ R^{k×k}``, symmetric positive definite.
        K: Stiffness (diagonal ``∈ R^k`` or matrix).
        xi: Damping ratio(s) > 0.

    Returns:
        ``G ∈ R^{k×k}`` [1/s].

    Raises:
        PhriError: If a damping ratio is not > 0 or ``Λ`` is not positive definite.
    """
    k = _check_pair(Lambda, K)
    xi_arr = _check_xi(xi, k)
    if np.any(xi_arr <= 0.0):
        raise PhriError(f"velocity gain D⁻¹K needs damping ratios > 0, got {xi}")
    Q, k0 = double_diagonalization(Lambda, K)
    g = np.sqrt(k0) / (2.0 * xi_arr)
    # Q⁻ᵀ diag(g) Qᵀ = solve(Qᵀ, diag(g) Qᵀ)
    G: FloatArray = np.linalg.solve(Q.T, Q.T * g[:, None]).astype(np.float64, copy=False)
    return G
