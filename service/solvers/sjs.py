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

if TYPE_CHECKING:
    from service.solvers.projector import ProjectorSolver


class SaturationConfig(StrictModel):
    """Options of the saturation loop and of its stop strategy.

    Attributes:
        max_iterations: Saturation passes per cycle; default: number of constraint rows + 1
            (enough to saturate every row).
        tolerance: A row counts as violated when ``c̈`` leaves its box by more than this
            [constraint units/s²].
        conflict_tolerance: Rank test of the saturated rows: the smallest eigenvalue of the
            row-normalised ``J_sat M⁻¹ J_satᵀ`` (1 for M⁻¹-orthogonal rows, 0 for dependent
            ones) below this means the constraints conflict.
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
        self.m_max = min(m, n)
        mm = self.m_max
        self.sat_rows: list[int] = []
        """Indices (into the stacked rows) of the rows saturated this cycle, in order."""
        self.JS = np.zeros((mm, n))
        self.dJS = np.zeros(mm)
        self.target = np.zeros(mm)
        self._JSMi = np.zeros((mm, n))  # J_sat M⁻¹ = (M⁻¹ J_satᵀ)ᵀ
        # One contiguous buffer per size (numpy's out= needs C-contiguous arrays).
        self._A = [np.zeros((k, k)) for k in range(mm + 1)]
        self._LS = [np.zeros((k, k)) for k in range(mm + 1)]
        self._rS = np.zeros(mm)
        self._fS = np.zeros(mm)
        self._JbT = np.zeros((mm, n))
        self._NN = np.zeros((n, n))
        self._stop_acc = np.zeros(n)
        self.stopped = False
        """True while the stop strategy is latched."""

    def release(self) -> None:
        """Release a latched stop: the next cycle runs the hierarchy again."""
        self.stopped = False

    def _gather(self, snap: ModelSnapshot, dt: float) -> None:
        for c, sl in zip(self.constraints, self._slices, strict=True):
            rows = c.compute(snap, dt)
            np.copyto(self.Jc[sl], rows.J)
            np.copyto(self.dJc[sl], rows.dJdq)
            np.copyto(self.lo[sl], rows.ddc_min)
            np.copyto(self.hi[sl], rows.ddc_max)

    def _predict(self) -> tuple[int, float]:
        """Predicted ``c̈`` of the current solution; returns the worst free row and its violation."""
        s = self.solver
        np.add(s._acc, s._a_ext, out=self._qe)
        np.dot(self.Jc, self._qe, out=self.ddc)
        self.ddc += self.dJc
        np.subtract(self.ddc, self.hi, out=self._vh)
        np.subtract(self.lo, self.ddc, out=self._vl)
        np.maximum(self._vh, self._vl, out=self._vh)
        self._vh += self._mask
        j = int(np.argmax(self._vh))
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
        diag.active[:] = 0.0
        self.sat_rows.clear()
        if self.stopped:
            self._stop(snap, event=None)
            return
        self._mask[:] = 0.0
        s._top_none()
        s._hierarchy(snap, top=False)
        tol = self.config.tolerance
        for _ in range(self.max_iterations):
            j, v = self._predict()
            if not v > tol:
                break
            diag.iterations += 1
            m = len(self.sat_rows)
            if m == self.m_max:
                self._conflict(snap, j, "more saturated rows than joints")
                return
            self.JS[m] = self.Jc[j]
            self.dJS[m] = self.dJc[j]
            self.target[m] = self.hi[j] if self.ddc[j] > self.hi[j] else self.lo[j]
            self._mask[j] = -math.inf
            self.sat_rows.append(j)
            diag.active[j] = 1.0
            if not self._saturation_level(snap, m + 1):
                self._conflict(snap, j, "saturated rows lose rank")
                return
            s._hierarchy(snap, top=True)
        else:
            j, v = self._predict()
            if v > tol:
                diag.events.append(
                    f"sjs: iteration limit {self.max_iterations} reached, row "
                    f"{self.row_names[j]} still violated by {v:.3g}"
                )

    def _saturation_level(self, snap: ModelSnapshot, m: int) -> bool:
        """Build the saturation task of the first ``m`` saturated rows into the solver's top state.

        Returns:
            False if the rows are (nearly) linearly dependent (conflict).
        """
        s = self.solver
        Mi = snap.M_inv
        JS = self.JS[:m]
        JSMi = self._JSMi[:m]
        A = self._A[m]
        np.dot(JS, Mi, out=JSMi)
        np.dot(JS, JSMi.T, out=A)
        d = np.sqrt(np.maximum(np.diagonal(A), 0.0))
        if float(d.min()) <= 1e-12 * max(1.0, float(d.max())):
            return False
        C = A / np.outer(d, d)
        w, U = np.linalg.eigh(C)
        if float(w[0]) < self.config.conflict_tolerance:
            return False
        LS = self._LS[m]
        np.dot(U / w, U.T, out=LS)
        LS /= np.outer(d, d)
        # f_sat = Λ (c̈_sat - J̇q̇ - J M⁻¹(τ_ext - ν)): the rows hold under the external torque.
        r = self._rS[:m]
        np.add(s._a_nu, s._a_ext, out=self._qe)
        np.dot(JS, self._qe, out=r)
        r += self.dJS[:m]
        np.subtract(self.target[:m], r, out=r)
        f = self._fS[:m]
        np.dot(LS, r, out=f)
        np.dot(JS.T, f, out=s._tau0)
        np.dot(JSMi.T, f, out=s._a0)
        s._a0 += s._a_nu
        JbT = self._JbT[:m]
        np.dot(LS, JSMi, out=JbT)
        np.dot(JS.T, JbT, out=self._NN)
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
        np.add(s._acc, s._a_ext, out=self._qe)
        np.dot(self.Jc, self._qe, out=self.ddc)
        self.ddc += self.dJc
