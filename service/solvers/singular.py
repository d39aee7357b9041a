"""Smooth singularity handling of the projected task inertia (thesis eq. 2.32-2.38).

The inverse task inertia ``Λ̂⁻¹ = Ĵ M⁻¹ Ĵᵀ`` is decomposed as ``U Σ Uᵀ`` (eq. 2.32). Directions
with eigenvalue ``σ >= σ_max`` are inverted exactly (eq. 2.34); below ``σ_max`` the inverse
``1/σ`` is faded out by the smooth gain ``h(σ)`` of eq. 2.37-2.38, which is 0 under ``σ_min``
(eq. 2.36). The largest value the regularised inertia can take is therefore below ``1/σ_min``,
so the task force, and the torque, stay bounded through the singularity.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import model_validator

from service.config.base import StrictModel
from service.errors import ConfigError
from service.model.snapshot import FloatArray
from service.solvers import _lapack


class SingularityConfig(StrictModel):
    """Thresholds of the smooth inversion (eq. 2.37), in the units of ``Λ̂⁻¹``.

    Attributes:
        sigma_min: Eigenvalues below it are cut (``h = 0``) [1/kg, 1/(kg m²) for angular or
            joint rows]. The regularised inertia never exceeds ``1/sigma_min``.
        sigma_max: Eigenvalues at or above it are inverted exactly (``h = 1``).
    """

    sigma_min: float = 0.005
    sigma_max: float = 0.02

    @model_validator(mode="after")
    def _ordered(self) -> SingularityConfig:
        if not 0.0 < self.sigma_min < self.sigma_max:
            raise ValueError(
                f"need 0 < sigma_min < sigma_max, got sigma_min={self.sigma_min}, "
                f"sigma_max={self.sigma_max}"
            )
        return self


def smooth_gain(sigma: float, sigma_min: float, sigma_max: float) -> float:
    """The fading gain ``h(σ)`` of eq. 2.37-2.38.

    Args:
        sigma: Eigenvalue of ``Λ̂⁻¹`` (its absolute value is used).
        sigma_min: Lower threshold, ``h = 0`` below it.
        sigma_max: Upper threshold, ``h = 1`` at or above it.

    Returns:
        ``h ∈ [0, 1]``, continuous and continuously differentiable in ``σ``.
    """
    s = abs(sigma)
    if s >= sigma_max:
        return 1.0
    if s <= sigma_min:
        return 0.0
    return 0.5 + 0.5 * math.sin(math.pi / (sigma_max - sigma_min) * (s - sigma_min) - 0.5 * math.pi)


class SmoothInverse:
    """Preallocated smooth inverse of symmetric positive semi-definite matrices up to size ``k``.

    Regular matrices (every eigenvalue ``>= σ_max``) take a fast path: the plain inverse, accepted
    when ``1/‖A⁻¹‖_F >= σ_max`` (a lower bound of the smallest eigenvalue, since
    ``‖A⁻¹‖₂ <= ‖A⁻¹‖_F``). Otherwise, and always right after a matrix of the same call slot that
    was not regular, the eigen-decomposition of eq. 2.32 is used.

    Args:
        k: Largest matrix size.
        config: The thresholds.
    """

    def __init__(self, k: int, config: SingularityConfig) -> None:
        if k < 1:
            raise ConfigError(f"SmoothInverse: size must be >= 1, got {k}")
        self.k = k
        self.sigma_min = config.sigma_min
        self.sigma_max = config.sigma_max
        self._w = np.zeros(k)
        self._US = np.zeros((k, k))
        self.min_eig = math.inf
        """Smallest eigenvalue of the last matrix (a lower bound of it on the fast path)."""
        self.regular = True
        """True when the last matrix had every eigenvalue at or above ``σ_max`` (exact inverse)."""
        self.clean = True
        """True when no eigenvalue of the last matrix was inside the fading band ``(σ_min, σ_max)``:
        every direction was either inverted exactly or cut, so the result is the exact inverse
        on the kept directions (a pseudo-inverse) and a projector built from it is exact."""
        self.kept = 0
        """Number of directions inverted (``h = 1``) in the last call."""
        self.vectors: FloatArray | None = None
        """Eigenvectors (columns, ascending eigenvalues) of the last call on the eigen path;
        ``None`` after the fast path. The kept directions are the last `kept` columns."""
        self._hint = [True, True]  # per call slot: was the last matrix of that slot regular?

    def classify(self, A: FloatArray, slot: int = 0) -> None:
        """Set `regular`, `clean`, `kept`, `vectors` and `min_eig` for ``A`` without inverting it.

        The same classification as `inverse` (for a closed form that needs only which
        directions are inverted exactly). Fast path for ``m <= 3``: ``A - σ_max I`` positive
        definite (leading minors, float arithmetic) means every eigenvalue is above ``σ_max``
        (`min_eig` is then set to that lower bound); otherwise the eigen-decomposition decides.

        Args:
            A: Symmetric positive semi-definite matrix, shape (m, m) with m <= k.
            slot: Call site, as for `inverse`.
        """
        smin, smax = self.sigma_min, self.sigma_max
        m = A.shape[0]
        if self._hint[slot] and m <= 3:
            d = A.tolist()
            a = d[0][0] - smax
            ok = a > 0.0
            if ok and m >= 2:
                e = d[1][1] - smax
                b = d[0][1]
                m2 = a * e - b * b
                ok = m2 > 0.0
                if ok and m == 3:
                    c, f, i = d[0][2], d[1][2], d[2][2] - smax
                    ok = a * (e * i - f * f) - b * (b * i - f * c) + c * (b * f - e * c) > 0.0
            if ok:
                self.regular = self.clean = True
                self.kept = m
                self.vectors = None
                self.min_eig = smax
                return
        sig, U = _lapack.eigh(A)
        values = sig.tolist()
        self.min_eig = values[0]
        self.regular = self._hint[slot] = values[0] >= smax
        kept = 0
        clean = True
        for v in values:
            if v >= smax:
                kept += 1
            elif v > smin:
                clean = False
        self.clean, self.kept, self.vectors = clean, kept, U

    def inverse(self, A: FloatArray, out: FloatArray, slot: int = 0) -> FloatArray:
        """Write the regularised inverse ``U H(Σ) Σ⁻¹ Uᵀ`` of ``A`` into ``out``.

        Args:
            A: Symmetric positive semi-definite matrix, shape (m, m) with m <= k.
            out: Output buffer, shape (m, m), not sharing memory with ``A``.
            slot: Call site (0 or 1) whose last outcome predicts whether the fast path is
                worth trying (a hierarchy alternates between calls without and with a
                saturation task above, whose matrices differ).

        Returns:
            ``out``.
        """
        smin, smax = self.sigma_min, self.sigma_max
        if self._hint[slot]:  # the last matrix of this slot was regular: try the fast path
            _lapack.inv_into(A, out)  # overwritten below if the matrix is not regular
            fro2 = float(np.vdot(out, out))
            if fro2 * smax * smax <= 1.0:  # False for NaN (singular) too
                self.regular = self.clean = True
                self.kept = A.shape[0]
                self.vectors = None
                self.min_eig = 1.0 / math.sqrt(fro2)
                return out
        m = A.shape[0]
        sig, U = _lapack.eigh(A)
        values = sig.tolist()
        self.min_eig = values[0]
        self.regular = self._hint[slot] = values[0] >= smax
        scale = math.pi / (smax - smin)
        w = []
        clean = True
        kept = 0
        for s in values:
            if s >= smax:
                w.append(1.0 / s)
                kept += 1
            elif s <= smin:
                w.append(0.0)
            else:  # h(σ)/σ of eq. 2.38
                w.append((0.5 - 0.5 * math.cos(scale * (s - smin))) / s)
                clean = False
        self.clean, self.kept, self.vectors = clean, kept, U
        US = self._US[:m, :m]
        np.multiply(U, w, out=US)
        np.dot(US, U.T, out=out)
        return out
