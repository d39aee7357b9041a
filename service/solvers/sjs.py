"""Saturation of constraint rows above a projector hierarchy (SJS, thesis Fig. 3.7 / Fig. 4.1).

Generalised from joint space to any constraint space (ch. 4.1-4.2). Each cycle:

1. The hierarchy computes its torque and the joint acceleration it produces; the prediction
   adds the external torque, ``q̈_e = M⁻¹(τ + τ_ext - g - ν)`` (eq. 3.18).
2. Every constraint row's predicted ``c̈ = J_c q̈_e + J̇_c q̇`` (eq. 4.3) is compared with its box
   ``[c̈_min, c̈_max]`` (eq. 4.10-4.12, computed by the constraint itself).
3. The row with the largest violation is saturated at the bound it crosses and joins the
   saturation task ``J_sat``, which takes the highest priority. Its force (eq. 3.19)

       f_sat = Λ_sat (c̈_sat - J̇_sat q̇ + J_sat M⁻¹ ν) - f_ext,sat,   f_ext,sat = Λ_sat J_sat M⁻¹ τ_ext

   holds the saturated rows exactly at their bounds whatever the external torque, and the
   hierarchy is recomputed in the null space ``N_sat = I - J_satᵀ Λ_sat J_sat M⁻¹``.
4. Repeat until no row is violated.

The external torque is used only to *hold* saturated rows; the tasks never compensate it
(App. A.3), so a person can always move the robot inside its limits.

If the next row to saturate is (nearly) linearly dependent on the rows already saturated,
``J_sat`` loses rank: the constraints conflict and cannot all be respected (ch. 4.1). The
safe reaction is to stop (ch. 1.3): every joint is braked with
``q̈_stop = clip(-D_stop q̇, -a_stop, a_stop)``, ``τ = M q̈_stop + ν + g``, ``diag.stopped`` is set
and an event is raised. The stop latches (by default) until `SaturationLoop.release`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from pydantic import Field

from service.config.base import StrictModel
from service.constraints.base import Constraint
from service.model.snapshot import ModelSnapshot
from service.solvers import _lapack

if TYPE_CHECKING:
    from service.solvers.projector import ProjectorSolver


class SaturationConfig(StrictModel):
    """Options of the saturation loop and of its stop strategy.

    Attributes:
        max_iterations: Saturation passes per cycle; default: number of constraint rows + 1
            (enough to saturate every row).
        tolerance: A row counts as violated when ``c̈`` leaves its box by more than this
            [constraint units/s²].
        conflict_tolerance: Rank test of the saturated rows: a row whose squared sine of the
            M⁻¹-angle to the span of the rows already saturated (1 for an M⁻¹-orthogonal row,
            0 for a dependent one) is below this conflicts with them.
        stop_damping: Brake gain ``D_stop`` of the stop strategy [1/s].
        stop_deceleration: Largest braking deceleration per joint ``a_stop`` [rad/s²].
        latch_stop: Keep braking after a conflict until `SaturationLoop.release` is called.
    """

    max_iterations: int | None = Field(default=None, ge=1)
    tolerance: float = Field(default=1e-9, ge=0.0)
    conflict_tolerance: float = Field(default=1e-4, gt=0.0, lt=1.0)
    stop_damping: float = Field(default=20.0, gt=0.0)
    stop_deceleration: float = Field(default=5.0, gt=0.0)
    latch_stop: bool = True


class SaturationLoop:
    """The SJS loop over a fixed constraint stack, driving one `ProjectorSolver`.

    Args:
        solver: The hierarchy whose ``_hierarchy`` it calls (and whose buffers it fills).
        constraints: The constraints (all rows, stacked in order).
        config: Options.
    """

    def __init__(
        self,
        solver: ProjectorSolver,
        constraints: Sequence[Constraint],
        config: SaturationConfig,
    ) -> None:
        self.solver = solver
        self.constraints = list(constraints)
        self.config = config
        n = solver.nv
        m = sum(c.dim for c in self.constraints)
        self.m = m
        self.row_names = [f"{c.name}[{i}]" for c in self.constraints for i in range(c.dim)]
        self._slices = []
        start = 0
        for c in self.constraints:
            self._slices.append(slice(start, start + c.dim))
            start += c.dim
        self.max_iterations = config.max_iterations if config.max_iterations is not None else m + 1
        self.Jc = np.zeros((m, n))
        self.dJc = np.zeros(m)
        self.lo = np.full(m, -np.inf)
        self.hi = np.full(m, np.inf)
        self.ddc = np.zeros(m)
        """Predicted constraint accelerations of the final solution [units/s²]."""
        self._vh = np.zeros(m)
        self._vl = np.zeros(m)
        self._mask = np.zeros(m)  # 0 free, -inf saturated
        self._qe = np.zeros(n)
        self._ddc0 = np.zeros(m)
        self._drift = np.zeros(m)
        self.m_max = solver._mm
        mm = self.m_max
        self.sat_rows: list[int] = []
        """Indices (into the stacked rows) of the rows saturated this cycle, in order."""
        # The k-th saturated row lives at index mm - 1 - k of every buffer below, so the m rows
        # saturated so far are the contiguous block [mm - m, mm) (and, in the solver's _rows,
        # directly above the levels' Jacobians).
        self.JS = solver._rows[:mm]
        self.dJS = np.zeros(mm)
        self.target = np.zeros(mm)
        self._JSMi = np.zeros((mm, n))  # J_sat M⁻¹ = (M⁻¹ J_satᵀ)ᵀ
        self._A = [np.zeros((k, k)) for k in range(mm + 1)]  # J_sat M⁻¹ J_satᵀ per size
        self.Lambda_sat = np.zeros((0, 0))
        """``Λ_sat`` of the rows saturated in the last cycle (block order)."""
        self._rS = np.zeros(mm)
        self._fS = np.zeros(mm)
        self._X = np.zeros((mm, n))
        self._NN = np.zeros((n, n))
        self._stop_acc = np.zeros(n)
        self.stopped = False
        """True while the stop strategy is latched."""

    def release(self) -> None:
        """Release a latched stop: the next cycle runs the hierarchy again."""
        self.stopped = False

    def _gather(self, snap: ModelSnapshot, dt: float) -> None:
        rows = [c.compute(snap, dt) for c in self.constraints]
        np.concatenate([r.J for r in rows], out=self.Jc)
        np.concatenate([r.dJdq for r in rows], out=self.dJc)
        np.concatenate([r.ddc_min for r in rows], out=self.lo)
        np.concatenate([r.ddc_max for r in rows], out=self.hi)
        # Parts of the prediction that do not change within the cycle: J_c M⁻¹ τ_ext + J̇_c q̇,
        # and with the drift, J_c M⁻¹ (τ_ext - ν) + J̇_c q̇ (what c̈ would be with τ = g).
        np.dot(self.Jc, self.solver._a_ext, out=self._ddc0)
        self._ddc0 += self.dJc
        np.dot(self.Jc, self.solver._a_nu, out=self._drift)
        self._drift += self._ddc0

    def _predict(self, masked: bool) -> tuple[int, float]:
        """Predicted ``c̈`` of the current solution; returns the worst free row and its violation."""
        np.dot(self.Jc, self.solver._acc, out=self.ddc)
        self.ddc += self._ddc0
        np.subtract(self.ddc, self.hi, out=self._vh)
        np.subtract(self.lo, self.ddc, out=self._vl)
        np.maximum(self._vh, self._vl, out=self._vh)
        if masked:
            self._vh += self._mask
        j = int(self._vh.argmax())
        return j, float(self._vh[j])

    def run(self, snap: ModelSnapshot, dt: float) -> None:
        """Run the loop for this cycle; leaves the torque (no g) and acceleration in the solver.

        Args:
            snap: The snapshot.
            dt: Control period [s] (passed to the constraints' shaping).
        """
        s = self.solver
        diag = s.result.diag
        self._gather(snap, dt)
        if self.sat_rows:
            diag.active[:] = 0.0
            self._mask[:] = 0.0
            self.sat_rows.clear()
        if self.stopped:
            self._stop(snap, event=None)
            return
        s._hierarchy(snap, top=False)
        tol = self.config.tolerance
        for _ in range(self.max_iterations):
            j, v = self._predict(bool(self.sat_rows))
            if not v > tol:
                break
            diag.iterations += 1
            m = len(self.sat_rows)
            if m == self.m_max:
                self._conflict(snap, j, "more saturated rows than joints")
                return
            k = self.m_max - 1 - m
            self.JS[k] = self.Jc[j]
            self.dJS[k] = self.dJc[j]
            self.target[k] = self.hi[j] if self.ddc[j] > self.hi[j] else self.lo[j]
            self._rS[k] = self.target[k] - self._drift[j]
            self._mask[j] = -math.inf
            self.sat_rows.append(j)
            diag.active[j] = 1.0
            if not self._saturation_level(snap, m + 1):
                self._conflict(snap, j, "saturated rows lose rank")
                return
            s._hierarchy(snap, top=True)
        else:
            j, v = self._predict(bool(self.sat_rows))
            if v > tol:
                diag.events.append(
                    f"sjs: iteration limit {self.max_iterations} reached, row "
                    f"{self.row_names[j]} still violated by {v:.3g}"
                )

    @property
    def m_sat(self) -> int:
        """Number of rows saturated so far in this cycle."""
        return len(self.sat_rows)

    def _saturation_level(self, snap: ModelSnapshot, m: int) -> bool:
        """Add the m-th saturated row (already in ``JS[mm - m]``) to the saturation task.

        ``Λ_sat = (J_sat M⁻¹ J_satᵀ)⁻¹``. For the new row ``j`` (first of the block) with
        ``α = j M⁻¹ jᵀ``, the first diagonal entry of ``Λ_sat`` is ``1/δ``, ``δ`` the Schur
        complement of the rows saturated before; ``δ/α = 1/(α Λ_sat,00)`` is the squared sine
        of the M⁻¹-angle between the new row and their span. Below ``conflict_tolerance`` the
        rows have lost rank (conflict).

        Returns:
            False on a conflict (the solver's top state is then not updated).
        """
        s = self.solver
        i0 = self.m_max - m
        JS = self.JS[i0:]
        JSMi = self._JSMi[i0:]
        np.dot(JS[0], snap.M_inv, out=JSMi[0])
        A = self._A[m]
        np.dot(JS, JSMi.T, out=A)
        LS = _lapack.inv(A)
        alpha, l00 = float(A[0, 0]), float(LS[0, 0])
        # Written so that NaN (a singular block) fails the test.
        if not (alpha > 1e-12 and alpha * l00 * self.config.conflict_tolerance < 1.0 and l00 > 0.0):
            return False
        self.Lambda_sat = LS
        # f_sat = Λ (c̈_sat - J̇q̇ - J M⁻¹(τ_ext - ν)) (residuals set when the rows saturated):
        # the rows hold whatever the external torque.
        f = self._fS[i0:]
        np.dot(LS, self._rS[i0:], out=f)
        np.dot(f, JS, out=s._tau0)
        np.dot(f, JSMi, out=s._a0)
        s._a0 += s._a_nu
        X = self._X[i0:]
        np.dot(LS, JSMi, out=X)
        np.dot(JS.T, X, out=self._NN)
        np.subtract(s._eye, self._NN, out=s._N0)
        return True

    def _conflict(self, snap: ModelSnapshot, row: int, why: str) -> None:
        names = ", ".join(self.row_names[i] for i in self.sat_rows)
        self._stop(snap, event=f"sjs: stop: constraint conflict ({why}) at rows [{names}]")
        if self.config.latch_stop:
            self.stopped = True

    def _stop(self, snap: ModelSnapshot, event: str | None) -> None:
        """The stop strategy: brake every joint, ``q̈ = clip(-D_stop q̇, ±a_stop)``."""
        s = self.solver
        cfg = self.config
        a = self._stop_acc
        np.multiply(snap.dq, -cfg.stop_damping, out=a)
        np.clip(a, -cfg.stop_deceleration, cfg.stop_deceleration, out=a)
        np.dot(snap.M, a, out=s._tau)
        s._tau += snap.nu
        np.copyto(s._acc, a)
        diag = s.result.diag
        diag.stopped = True
        if event is not None:
            diag.events.append(event)
        # Report the prediction of the braking command.
        np.dot(self.Jc, a, out=self.ddc)
        self.ddc += self._ddc0
