"""Shared law of the Cartesian tasks: an impedance on selected world axes with a speed limit.

A subclass fills, each cycle, the selected rows of ``J``, ``J̇ q̇``, ``e = x_d - x`` and
``ė = ẋ_d - ẋ`` and calls `SelectedImpedanceTask._apply_impedance` with ``ẍ_d``. That applies
the speed limit of eq. 4.27-4.28 / 5.3-5.6 (``v = min(1, s_max/‖D⁻¹K e‖)`` scales the stiffness)
and writes ``ẍ_cmd = ẍ_d + K e + D ė`` (OSC) or ``ẍ_d`` (IWIS).

IWIS and the speed limit: the solver builds ``D(K)`` from ``Λ``, the reported stiffness and ξ by
double diagonalisation, and ``D(σK) = √σ D(K)``. Reporting ``σ K`` with ``σ = v²`` keeps every
mode's damping ratio at ξ and makes the equilibrium speed ``‖D(σK)⁻¹ σK e‖ = v ‖D⁻¹K e‖ ≤ s_max``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np

from service.errors import ConfigError, check_shape
from service.model.snapshot import FloatArray, FrameState, ModelSnapshot
from service.references.speed_limit import path_error, speed_scale
from service.tasks.base import ImpedanceKind, Task
from service.tasks.impedance import damped_velocity_gain

Axis = Literal["x", "y", "z"]
"""A world axis name."""

_AXES = {"x": 0, "y": 1, "z": 2}

_LAMBDA_REG = 1e-10
"""Regularisation of ``J M⁻¹ Jᵀ`` before inverting it for the IWIS speed limit [1/kg]."""


def all_axes() -> list[Axis]:
    """``["x", "y", "z"]`` (a fresh list: config default)."""
    return ["x", "y", "z"]


def axis_indices(names: Sequence[str], key: str = "coordinates") -> list[int]:
    """Indices of world axis names (``["x", "z"]`` → ``[0, 2]``), in the given order.

    Raises:
        ConfigError: On an empty list, unknown or repeated names.
    """
    if not names:
        raise ConfigError(f"{key}: expected at least one of x, y, z")
    unknown = [n for n in names if n not in _AXES]
    if unknown:
        raise ConfigError(f"{key}: unknown axes {unknown}; expected x, y, z")
    if len(set(names)) != len(names):
        raise ConfigError(f"{key}: repeated axes in {list(names)}")
    return [_AXES[n] for n in names]


class SelectedImpedanceTask(Task):
    """Base of tasks on selected rows of a 3-D quantity of one frame.

    Args:
        name: Task name.
        nv: Number of joints.
        frame: Frame (URDF name or role) the task reads.
        rows: Selected world axes (indices 0..2).
        stiffness: Configured ``K ∈ R^k`` (OSC unit-mass [1/s²], IWIS physical).
        damping: OSC: ``D ∈ R^k`` [1/s]; IWIS: damping ratios ξ.
        kind: OSC or IWIS.
        speed_limited: Whether a speed limit will be applied (checks the gains allow it).

    Attributes:
        speed_factor: The scale ``v`` of the last cycle (1 when not limited).
    """

    def __init__(
        self,
        name: str,
        nv: int,
        frame: str,
        rows: Sequence[int],
        stiffness: FloatArray,
        damping: FloatArray,
        kind: ImpedanceKind,
        *,
        speed_limited: bool = False,
    ) -> None:
        k = len(rows)
        super().__init__(name, k, nv, kind)
        check_shape("stiffness", stiffness, (k,))
        check_shape("damping", damping, (k,))
        if speed_limited and np.any(damping <= 0.0):
            what = "damping" if kind is ImpedanceKind.OSC else "damping_ratio"
            raise ConfigError(
                f"task {name!r}: a speed limit needs {what} > 0 (ẋ_d = D⁻¹K e), got {damping}"
            )
        self.frame = frame
        self.rows = np.array(rows, dtype=int)
        self.K0 = stiffness.copy()
        self._D[:] = damping
        np.copyto(self._K, self.K0)
        self._K_is_K0 = True  # K holds K0 (it differs only after a speed-limited cycle)
        self._gain = np.zeros(k)
        if kind is ImpedanceKind.OSC and speed_limited:
            np.divide(self.K0, damping, out=self._gain)
        self._tmp = np.zeros(k)
        self.speed_factor = 1.0
        r0 = int(self.rows[0])
        # The rows are one block: the per-cycle selection copies views instead of gathering.
        self._contiguous = self.rows.tolist() == list(range(r0, r0 + k))
        self._bound: FrameState | None = None
        self._Jv = self._dJv = self._pv = self._vv = np.zeros(k)

    def _bind(self, fs: FrameState, offset: int) -> None:
        """Views of the selected rows of ``fs`` (buffers the model refreshes in place).

        Only for `_contiguous` rows.

        Args:
            fs: The frame state of this cycle (the same object every cycle of one model).
            offset: 0 for the linear rows (and ``p``), 3 for the angular rows.
        """
        r0 = int(self.rows[0])
        sl = slice(offset + r0, offset + r0 + self.dim)
        self._Jv, self._dJv, self._vv = fs.J[sl], fs.dJdq[sl], fs.v[sl]
        self._pv = fs.p[r0 : r0 + self.dim]
        self._bound = fs

    @property
    def frames(self) -> tuple[str, ...]:
        """The one frame this task reads."""
        return (self.frame,)

    def _apply_impedance(
        self,
        snap: ModelSnapshot,
        ddx_d: FloatArray,
        max_speed: float = math.inf,
        extra_distance: float = 0.0,
    ) -> None:
        """Speed limit, stiffness and the commanded acceleration from ``e``, ``ė``, ``ẍ_d``.

        Args:
            snap: The snapshot (IWIS speed limit: ``Λ = (J M⁻¹ Jᵀ)⁻¹``).
            ddx_d: Selected reference acceleration ``ẍ_d ∈ R^k``.
            max_speed: ``s_max`` (``inf``: none).
            extra_distance: Path length beyond the target counted as error (eq. 5.11).
        """
        e, de, K = self._e, self._de, self._K
        if math.isinf(max_speed):
            self.speed_factor = 1.0
            if not self._K_is_K0:
                np.copyto(K, self.K0)
                self._K_is_K0 = True
        else:
            self._K_is_K0 = False
            path_error(e, extra_distance, out=e)
            if self.kind is ImpedanceKind.OSC:
                np.multiply(self._gain, e, out=self._tmp)
                v = speed_scale(self._tmp, max_speed)
                np.multiply(self.K0, v, out=K)
            else:
                J = self._terms.J
                A: FloatArray = J @ snap.M_inv @ J.T
                A[np.diag_indices_from(A)] += _LAMBDA_REG
                Lam: FloatArray = np.linalg.inv(A).astype(np.float64, copy=False)
                G = damped_velocity_gain(Lam, self.K0, self._D)
                v = speed_scale(G @ e, max_speed)
                np.multiply(self.K0, v * v, out=K)
            self.speed_factor = v
        if self.kind is ImpedanceKind.OSC:
            np.multiply(K, e, out=self._ddx)
            np.multiply(self._D, de, out=self._tmp)
            self._ddx += self._tmp
            self._ddx += ddx_d
        else:
            np.copyto(self._ddx, ddx_d)
