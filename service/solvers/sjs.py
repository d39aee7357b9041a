"""Saturation of constraint rows above a projector hierarchy (SJS, thesis Fig. 3.7 / Fig. 4.1).

Generalised from joint space to any constraint space (ch. 4.1-4.2). Each cycle:

1. The hierarchy computes the joint acceleration its torque produces; the prediction
   adds the external torque, ``q̈_e = M⁻¹(τ + τ_ext - g - ν)`` (eq. 3.18).
2. Every constraint row's predicted ``c̈ = J_c q̈_e + J̇_c q̇`` (eq. 4.3) is compared with its box
   ``[c̈_min, c̈_max]`` (eq. 4.10-4.12, computed by the constraint itself).
3. The row with the largest violation is saturated at the bound it crosses and joins the
   saturation task ``J_sat``, which takes the highest priority. Its force (eq. 3.19)

       f_sat = Λ_sat (c̈_sat - J̇_sat q̇ + J_sat M⁻¹ ν) - f_ext,sat,   f_ext,sat = Λ_sat J_sat M⁻¹ τ_ext

   holds the saturated rows exactly at their bounds whatever the external torque, and the
   hierarchy is recomputed in the null space ``N_sat = I - J_satᵀ Λ_sat J_sat M⁻¹`` (or, for
   one task above a joint task, its closed form is updated: `AugmentedProjectorSolver`).
4. Repeat until no row is violated.

**Saturation order (hysteresis).** Step 3 read literally (the largest violation first, every
cycle afresh) chatters when the task cannot be met inside the boxes: the rows saturated first
decide the null space left to the others, so two candidates violated by nearly the same amount
lead to different corners of the boxes, and the state each corner produces reverses the tie in
the next cycle. Seen in ``ch3_velocity_circle_sjs.yaml`` started at ``[0, 80, 0, -90, 0, 90, 0]°``
(joint 2 at its position limit, joint 3 at its velocity limit, the circle out of reach): joint
2's position row and joint 4's acceleration row were violated by 514 and 528 °/s², the saturated
set alternated on 788 of 800 cycles and joints 4-7 flipped between ±300 °/s²
(``tests/solvers/test_solver_sjs_chatter.py``). By default (``order: hysteretic``) a row
saturated at the end of the previous cycle and violated again at the *same* bound is saturated
before any other violated row, in the previous cycle's order; new rows follow by largest
violation. Any order gives a solution inside the boxes (the loop's invariant is unchanged), and
with no row saturated in the previous cycle the order is the thesis's. A row whose violation
moved to its other bound is not preferred (keeping it would hold a joint on the side it just
left). ``order: greedy`` keeps the literal order.

The external torque is used only to *hold* saturated rows; the tasks never compensate it
(App. A.3), so a person can always move the robot inside its limits.

**The saturation task in an M⁻¹-orthonormal basis.** The saturated rows are kept as rows
``u_k`` with ``u_k M⁻¹ u_lᵀ = δ_kl`` (Gram-Schmidt in the M⁻¹ metric, one row at a time), so
``Λ_sat = I`` in that basis: for a new row ``j`` with ``b_k = j M⁻¹ u_kᵀ``,
``j_⊥ = j - Σ b_k u_k`` and ``δ = j_⊥ M⁻¹ j_⊥ᵀ`` (the Schur complement of the rows saturated
before), ``u = j_⊥ / √δ`` and its force ``f_u = (c̈_sat - c̈_drift - Σ b_k f_k) / √δ`` with
``c̈_drift = J_c M⁻¹(τ_ext - ν) + J̇_c q̇`` (the row's ``c̈`` at ``τ = g``). Then
``τ_sat = Σ f_k u_kᵀ``, ``N_sat = I - Σ u_kᵀ (M⁻¹ u_kᵀ)ᵀ``: the same torque and projector as
eq. 3.19 in any basis of the rows, without inverting the (possibly ill-conditioned)
``J_sat M⁻¹ J_satᵀ``.

**Conflicts versus redundancy (the project's reading of ch. 4.1, "if J_c does not have full
rank ... not all constraints can be respected").** Rank loss of ``J_sat`` alone is not a
conflict. A new row whose squared M⁻¹-sine to the span of the saturated rows,
``δ / (j M⁻¹ jᵀ)``, is below ``conflict_tolerance`` lies (numerically) in that span; its
acceleration is then fixed by the saturated rows: ``c̈_implied = c̈_drift + Σ b_k f_k``, the
``c̈`` the saturation torque alone produces (the tasks act in ``N_sat`` and reach the row only
through ``j_⊥ ≈ 0``). Three cases:

- ``c̈_implied`` inside the row's box (within ``tolerance``): the row is *redundant-consistent*,
  already satisfied by the saturated rows. It is held anyway when ``δ`` is not negligible
  (``δ > 1e-12 j M⁻¹ jᵀ``): the bound it crosses lies between ``c̈_implied`` and the prediction,
  so ``|f_u| ≤ |c̈_pred - c̈_implied| / √δ ≤ ‖q̈_tasks‖_M``, bounded by the tasks' own
  accelerations (no torque blow-up); otherwise (exactly in the span) it is skipped
  (`SaturationLoop.redundant_rows`). No stop.
- ``c̈_implied`` outside the box, but other values inside the saturated rows' own boxes bring it
  to the row's nearest bound (``j = Σ β_l J_l``: moving row ``l`` by ``Δ_l`` moves ``c̈_j`` by
  ``β_l Δ_l``; rows are moved, largest capacity first, at most to their other bound, and the one
  moved part of the way leaves the saturated set for ``j``): the greedy order of step 3 held a
  row at a bound it did not need. The rows are exchanged and re-targeted (same span, same
  ``N_sat``; `SaturationLoop.exchanges`). No stop. Seen in closed loop: five pitch-joint
  acceleration rows and a tcp floor (``tests/solvers/test_solver_sjs_closed_loop.py``), where
  the first implementation stopped although the boxes were feasible.
- Otherwise the rows genuinely conflict (the boxes cannot all hold, e.g. a wall that asks for
  more deceleration than the joints' acceleration limits allow): the stop strategy.

The loop counts as a conflict only what survives these tests; ``conflict_tolerance`` separates
"numerically in the span" (where a force would grow like ``1/√δ``) from a regular row.

**Stop strategy** (ch. 1.3): every joint is braked with ``q̈_stop = clip(-D_stop q̇, -a_stop,
a_stop)``, and never less than the boxes of the joint rows ask (the joint limits' unit rows:
``q̈ᵢ <= c̈_max`` while ``q̇ᵢ >= 0``, ``q̈ᵢ >= c̈_min`` while ``q̇ᵢ <= 0``; independent per
joint, so always jointly feasible; their shaping brakes a joint in reach of its limit hard
enough, the damping alone does not: a slow joint close to its limit would drift past it),
``τ = M q̈_stop + ν + g``, ``diag.stopped`` is set and an event is
raised. The stop latches (by default) until `SaturationLoop.release`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import partial
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field

from service.config.base import StrictModel
from service.constraints.base import Constraint
from service.constraints.stack import ConstraintStack
from service.errors import SolverError
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers import _lapack

if TYPE_CHECKING:
    from service.solvers.projector import ProjectorSolver

_NEGLIGIBLE = 1e-12
"""Squared M⁻¹-sine below which a consistent redundant row is skipped rather than held."""
_NEGLIGIBLE_PART = 1e-9
"""Relative part of a dependent row below which a saturated row does not take part in an exchange."""


class SaturationConfig(StrictModel):
    """Options of the saturation loop and of its stop strategy.

    Attributes:
        max_iterations: Saturation passes per cycle; default: number of constraint rows + 1
            (enough to saturate every row).
        tolerance: A row counts as violated when ``c̈`` leaves its box by more than this
            [constraint units/s²]; also the tolerance of the consistency test of a redundant row.
        conflict_tolerance: Rank test of the saturated rows: a row whose squared sine of the
            M⁻¹-angle to the span of the rows already saturated (1 for an M⁻¹-orthogonal row,
            0 for a dependent one) is below this lies in their span; it conflicts with them only
            if the acceleration they imply for it is outside its box (see the module).
        stop_damping: Brake gain ``D_stop`` of the stop strategy [1/s].
        stop_deceleration: Largest braking deceleration per joint ``a_stop`` [rad/s²].
        latch_stop: Keep braking after a conflict until `SaturationLoop.release` is called.
        order: ``hysteretic`` (default): a violated row that was saturated in the previous cycle
            is saturated before any other violated row, in the previous cycle's order; new rows
            follow by largest violation. ``greedy``: always the largest violation first (the
            thesis's Fig. 3.7 read literally; it chatters when the task cannot be met inside the
            boxes, see the module).
    """

    max_iterations: int | None = Field(default=None, ge=1)
    tolerance: float = Field(default=1e-9, ge=0.0)
    conflict_tolerance: float = Field(default=1e-4, gt=0.0, lt=1.0)
    stop_damping: float = Field(default=20.0, gt=0.0)
    stop_deceleration: float = Field(default=5.0, gt=0.0)
    latch_stop: bool = True
    order: Literal["hysteretic", "greedy"] = "hysteretic"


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
        self.max_iterations = config.max_iterations if config.max_iterations is not None else m + 1
        self.stack = ConstraintStack(self.constraints, n)
        """The constraints' rows, stacked (their buffers are views of the stack's)."""
        self.Jc = self.stack.J
        self.dJc = self.stack.dJdq
        self.lo = self.stack.lo
        self.hi = self.stack.hi
        self._ddc = np.zeros(m)
        self._ddc_stale = False  # `ddc` is J_c q̈ (in _y) + ddc0, formed when read
        self._v = np.zeros((2, m))  # violations: row 0 of c̈_max, row 1 of c̈_min
        self._v_flat = self._v.reshape(-1)
        self._v_hi, self._v_lo = self._v[0], self._v[1]
        self._y = np.zeros(m)  # J_c q̈ of the current solution (without τ_ext)
        self._ddc0 = np.zeros(m)  # J_c M⁻¹ τ_ext + J̇_c q̇
        # Bounds on J_c q̈: [c̈_min, c̈_max] - ddc0; ∓inf for rows saturated or skipped.
        self._box = self.stack.work.box  # [c̈_max; c̈_min] rows: hi and lo are its views
        if not (np.shares_memory(self._box[0], self.hi) and np.shares_memory(self._box[1], self.lo)):
            raise SolverError("sjs: the constraint stack's bounds are not rows of its box buffer")
        self._box_w = np.zeros((2, m))
        self._hi_w = self._box_w[0]
        self._lo_w = self._box_w[1]
        self._unit = self.stack.unit
        self._unit_rows = [(j, i) for j, i in enumerate(self._unit) if i >= 0]
        self.m_max = solver._mm
        mm = self.m_max
        self.sat_rows: list[int] = []
        """Indices (into the stacked rows) of the rows saturated this cycle, in order."""
        self.redundant_rows: list[int] = []
        """Rows skipped this cycle as redundant and consistent (exactly in the saturated span)."""
        self.exchanges = 0
        """Saturated rows exchanged for a dependent row this cycle (see the module)."""
        # The k-th saturated row lives at index mm - 1 - k of JS / dJS / target, so the m rows
        # saturated so far are the contiguous block [mm - m, mm) (and, in the solver's _rows,
        # directly above the levels' Jacobians).
        self.JS = solver._rows[:mm]
        self.dJS = np.zeros(mm)
        self.target = np.zeros(mm)
        """Saturated accelerations ``c̈_sat`` of the saturated rows (same layout as ``JS``)."""
        # M⁻¹-orthonormal basis of the saturated rows, forward order: U[k] = u_k,
        # W[k] = M⁻¹ u_kᵀ, F[k] = f_k.
        self._UW = np.zeros((mm, 2, n))  # [u_k; M⁻¹ u_kᵀ] per row: one product for both parts
        self._UW2 = self._UW.reshape(mm, 2 * n)
        self._U = self._UW[:, 0]
        self._W = self._UW[:, 1]
        self._F = np.zeros(mm)
        self._b = np.zeros(mm)
        self._w = np.zeros(n)
        self._jpwp = np.zeros(2 * n)  # [j_⊥, M⁻¹ j_⊥ᵀ] of a new row
        self._jp = self._jpwp[:n]
        self._wp = self._jpwp[n:]
        self._bUW = np.zeros(2 * n)
        self._tol = config.tolerance
        self._ctol = config.conflict_tolerance
        self._NN = np.zeros((n, n))
        self._stop_acc = np.zeros(n)
        self._Mi: FloatArray | None = None
        self._changed = False
        self._how = "append"  # how the last pass changed the saturation level (see _fast_update)
        self.stopped = False
        """True while the stop strategy is latched."""
        self._hysteretic = config.order == "hysteretic"
        self._prev: list[int] = []  # rows saturated at the end of the previous cycle, in order
        self._prev_up: list[bool] = []  # ... and whether at their upper bound

    @property
    def ddc(self) -> FloatArray:
        """Predicted constraint accelerations of the last cycle's solution [units/s²], shape (m,).

        ``J_c q̈ + J_c M⁻¹ τ_ext + J̇_c q̇``; formed on the first read after a cycle (a buffer).
        """
        if self._ddc_stale:
            np.add(self._y, self._ddc0, out=self._ddc)
            self._ddc_stale = False
        return self._ddc

    def release(self) -> None:
        """Release a latched stop: the next cycle runs the hierarchy again."""
        self.stopped = False

    @property
    def m_sat(self) -> int:
        """Number of rows saturated so far in this cycle."""
        return len(self.sat_rows)

    @property
    def tau_sat(self) -> FloatArray:
        """The saturation task's torque ``J_satᵀ f_sat`` [Nm] of the last cycle (computed here)."""
        m = self.m_sat
        return np.asarray(self._F[:m] @ self._U[:m], dtype=np.float64)

    @property
    def N_sat(self) -> FloatArray:
        """The null-space projector ``I - J_satᵀ Λ_sat J_sat M⁻¹`` of the last cycle (computed here)."""
        m = self.m_sat
        return np.asarray(np.eye(self.solver.nv) - self._U[:m].T @ self._W[:m], dtype=np.float64)

    @property
    def Lambda_sat(self) -> FloatArray:
        """``Λ_sat = (J_sat M⁻¹ J_satᵀ)⁻¹`` of the rows saturated in the last cycle (block order).

        Computed on demand (the loop itself never forms it, see the module).
        """
        m = self.m_sat
        if m == 0 or self._Mi is None:
            return np.zeros((0, 0))
        JS = self.JS[self.m_max - m :]
        return np.asarray(np.linalg.inv(JS @ self._Mi @ JS.T), dtype=np.float64)

    def _gather(self, snap: ModelSnapshot, dt: float) -> None:
        self.stack.compute(snap, dt)
        # Parts of the prediction that do not change within the cycle: J_c M⁻¹ τ_ext + J̇_c q̇,
        # and with the drift, J_c M⁻¹ (τ_ext - ν) + J̇_c q̇ (what c̈ would be with τ = g).
        np.dot(self.Jc, self.solver._a_ext, out=self._ddc0)
        self._ddc0 += self.dJc
        np.subtract(self._box, self._ddc0, out=self._box_w)  # both bounds in one call

    def _drift(self, j: int) -> float:
        """``c̈_drift`` of row ``j``: its ``c̈`` at ``τ = g``, ``J_c M⁻¹(τ_ext - ν) + J̇_c q̇``."""
        i = self._unit[j]
        a_nu = self.solver._nu_acc()
        return float(self._ddc0[j]) + (float(a_nu[i]) if i >= 0 else float(np.dot(self.Jc[j], a_nu)))

    def _block(self, j: int) -> None:
        """Take row ``j`` out of the violation search (saturated or skipped)."""
        self._hi_w[j] = math.inf
        self._lo_w[j] = -math.inf

    def _unblock(self, j: int) -> None:
        self._hi_w[j] = self.hi[j] - self._ddc0[j]
        self._lo_w[j] = self.lo[j] - self._ddc0[j]

    def _predict(self) -> tuple[int, float]:
        """``J_c q̈`` of the current solution; returns the worst free row and its violation."""
        y = self._y
        np.dot(self.Jc, self.solver._acc, out=y)
        np.subtract(y, self._hi_w, out=self._v_hi)
        np.subtract(self._lo_w, y, out=self._v_lo)
        k = int(self._v_flat.argmax())
        m = self.m
        self._upper = upper = k < m  # the worst violation is of c̈_max
        return (k if upper else k - m), float(self._v_flat[k])

    def run(self, snap: ModelSnapshot, dt: float) -> None:
        """Run the loop for this cycle; leaves the torque (no g) and acceleration in the solver.

        ``diag.iterations`` counts the passes that saturated a new row (the number of rows
        saturated at the end); skipped redundant rows and exchanges are in `redundant_rows`
        and `exchanges`.

        Args:
            snap: The snapshot.
            dt: Control period [s] (passed to the constraints' shaping).
        """
        s = self.solver
        diag = s.result.diag
        self._Mi = snap.M_inv
        self._gather(snap, dt)
        if self.sat_rows or self.redundant_rows or self.exchanges:
            diag.active[:] = 0.0
            self.sat_rows.clear()
            self.redundant_rows.clear()
            self.exchanges = 0
        if self.stopped:
            self._stop(snap, event=None)
            return
        fast = s._fast_begin(snap)
        if not fast:
            s._hierarchy(snap, top=False)
        tol = self._tol
        others = 0  # passes that skipped or exchanged a row (at most one per row and kind)
        while True:
            j, v = self._predict()
            if not v > tol:
                break
            if self._prev:
                j = self._preferred(j)
            if len(self.sat_rows) >= self.max_iterations or others > 2 * self.m:
                diag.events.append(
                    f"sjs: iteration limit {self.max_iterations} reached, row "
                    f"{self.row_names[j]} still violated by {v:.3g}"
                )
                break
            before = len(self.sat_rows)
            self._changed = True
            self._how = "append"
            why = self._saturate(snap, j)
            if why:
                self._conflict(snap, j, why)
                return
            m = len(self.sat_rows)
            diag.iterations = m
            if m == before:
                others += 1
            if self._changed:
                fast = s._fast_update(snap, m, self._how)
                if not fast:
                    self._level(m)
                    s._hierarchy(snap, top=True)
        self._ddc_stale = True  # `_y` holds J_c q̈ of the final solution
        if self._hysteretic and (self.sat_rows or self._prev):
            self._prev[:] = self.sat_rows
            self._prev_up[:] = [bool(self.target[self.m_max - 1 - k] >= self.hi[r])
                                for k, r in enumerate(self.sat_rows)]

    def _preferred(self, j: int) -> int:
        """The first row of the previous cycle's saturated set violated again at the same bound.

        Returns that row (``_upper`` unchanged: the same bound), else ``j``. Rows already
        saturated or skipped this cycle have infinite bounds and are never violated.
        """
        v, tol = self._v, self._tol
        for r, up in zip(self._prev, self._prev_up, strict=True):
            if v[0 if up else 1, r] > tol:
                self._upper = up
                return r
        return j

    # ------------------------------------------------------------------ saturation level

    def _saturate(self, snap: ModelSnapshot, j: int) -> str:
        """Handle the violated row ``j``: saturate, skip or exchange it; or name a conflict.

        Returns:
            An empty string, or the reason of a conflict.
        """
        Mi = snap.M_inv
        row = self.Jc[j]
        hi_j, lo_j = float(self.hi[j]), float(self.lo[j])
        t = hi_j if self._upper else lo_j
        m = len(self.sat_rows)
        i = self._unit[j]
        if i >= 0:  # e_iᵀ: M⁻¹ e_i is a column of M⁻¹ (= row, symmetric), b_k = (M⁻¹ u_kᵀ)_i
            w = Mi[i]
            alpha = float(w[i])
        else:
            w = self._w
            np.dot(Mi, row, out=w)
            alpha = float(np.dot(row, w))
        jp, wp = self._jp, self._wp
        if i >= 0:
            b = self._W[:m, i]  # a view: used before the basis changes
        else:
            b = self._b[:m]
            if m:
                np.dot(self._U[:m], w, out=b)
        if m:
            bUW = self._bUW
            np.dot(b, self._UW2[:m], out=bUW)  # [Σ b_k u_k, Σ b_k M⁻¹ u_kᵀ]
            n = self.solver.nv
            np.subtract(row, bUW[:n], out=jp)
            np.subtract(w, bUW[n:], out=wp)
            delta = float(np.dot(jp, wp))
            bf = float(np.dot(b, self._F[:m]))
        else:
            np.copyto(jp, row)
            np.copyto(wp, w)
            delta, bf = alpha, 0.0
        if not alpha > 0.0:  # a zero row with a violated box: nothing can move it
            return f"row {self.row_names[j]} has a zero Jacobian"
        # Written so that NaN counts as dependent.
        if not delta >= self._ctol * alpha:
            implied = self._drift(j) + bf
            tol = self._tol
            if not lo_j - tol <= implied <= hi_j + tol:
                return self._exchange(snap, j, implied, b, delta > _NEGLIGIBLE * alpha)
            if m == self.m_max or not delta > _NEGLIGIBLE * alpha:
                self._block(j)
                self.redundant_rows.append(j)
                self._changed = False  # the solution is unchanged
                return ""
        elif m == self.m_max:
            return "more saturated rows than joints"
        self._append(j, t, delta, bf)
        return ""

    def _append(self, j: int, t: float, delta: float, bf: float) -> None:
        """Add row ``j`` saturated at ``t``.

        Its M⁻¹-orthogonal part is in ``_jp``, ``_wp``.
        """
        s = self.solver
        m = len(self.sat_rows)
        sq = math.sqrt(delta)
        self._F[m] = (t - self._drift(j) - bf) / sq
        np.multiply(self._jpwp, 1.0 / sq, out=self._UW2[m])
        k = self.m_max - 1 - m
        self.JS[k] = self.Jc[j]
        self.dJS[k] = self.dJc[j]
        self.target[k] = t
        s._beta[k] = t - self._ddc0[j]  # J_c q̈ of the row (q̈ without τ_ext)
        self._block(j)
        self.sat_rows.append(j)
        s.result.diag.active[j] = 1.0

    def _level(self, m: int) -> None:
        """The saturation task's torque, null-space projector and acceleration for ``m`` rows."""
        s = self.solver
        F, U, W = self._F[:m], self._U[:m], self._W[:m]
        if not s._tau_from_acc:
            np.dot(F, U, out=s._tau0)
        np.dot(F, W, out=s._a0)
        s._a0 += s._nu_acc()
        np.dot(U.T, W, out=self._NN)
        np.subtract(s._eye, self._NN, out=s._N0)

    def _exchange(
        self, snap: ModelSnapshot, j: int, implied: float, b: FloatArray, exact: bool
    ) -> str:
        """Re-target the saturated rows so that the dependent row ``j`` fits in its box.

        With ``j = Σ β_i J_i`` (``J_i`` the saturated rows, held at ``c̈_sat,i``), the row's
        acceleration is ``c̈_implied = J̇_j q̇ + Σ β_i (c̈_sat,i - J̇_i q̇)``. Moving row ``i`` to
        another value of its own box changes it by ``β_i Δ_i``. The gap ``g = c̈_j - c̈_implied``
        to the nearest bound ``c̈_j`` of row ``j`` is closed by the rows with the largest
        capacity first: each is moved at most to its opposite bound (it stays saturated there);
        the one moved part of the way leaves the saturated set and row ``j``, saturated at
        ``c̈_j``, takes its place (the same span, so the same ``N_sat``). If the capacity of all
        rows is smaller than the gap, the rows genuinely conflict.

        ``β`` comes from the basis: ``j ≈ bᵀ U`` and ``J_sat = R U``, ``R = J_sat M⁻¹ Uᵀ``, give
        ``Rᵀ β = b``.

        Args:
            snap: The snapshot.
            j: The row.
            implied: Its ``c̈`` implied by the saturated rows.
            b: Its coefficients on the M⁻¹-orthonormal basis of the saturated rows.
            exact: The row has a part outside their span that is not negligible: the level is
                then rebuilt row by row (Gram-Schmidt), else only re-targeted (`_retarget`).

        Returns:
            An empty string after the exchange, else the reason of the conflict.
        """
        hi_j, lo_j = float(self.hi[j]), float(self.lo[j])
        t = hi_j if implied > hi_j else lo_j
        gap = t - implied
        m = len(self.sat_rows)
        mm = self.m_max
        rows = list(self.sat_rows)
        # J_sat = R U with R = J_sat M⁻¹ Uᵀ (U W ᵀ = I); j ≈ bᵀ U = βᵀ J_sat: Rᵀ β = b.
        R = self.Jc[rows] @ self._W[:m].T if m else None
        beta = _lapack.solve(R.T, np.ascontiguousarray(b)) if R is not None else b
        if R is not None and np.isfinite(beta).all():
            targets = self.target[mm - m : mm][::-1].tolist()  # saturation order
            bl = beta.tolist()
            # A row whose part of j, |β_k| ‖J_k‖_M⁻¹ = |β_k| ‖R_k‖, is negligible against
            # ‖j‖_M⁻¹ ≈ ‖b‖ is not in j's direction: it has no capacity (a one-sided row's
            # infinite room times a round-off β_k would otherwise release it, and the rows
            # left would no longer span the saturated space).
            part = (np.abs(beta) * np.sqrt(np.einsum("ij,ij->i", R, R))).tolist()
            floor = _NEGLIGIBLE_PART * math.sqrt(float(np.dot(b, b)))
            # Capacity of row k in the direction of the gap: the largest sign(g) β_k Δ_k.
            sign = 1.0 if gap > 0.0 else -1.0
            caps = []
            for k, i in enumerate(rows):
                if not part[k] > floor:
                    continue
                bk = sign * bl[k]
                room = float(self.hi[i]) - targets[k] if bk > 0.0 else targets[k] - float(self.lo[i])
                caps.append((abs(bk) * room, k))
            caps.sort(reverse=True)
            need = abs(gap)
            released = -1
            for cap, k in caps:
                if not cap > 0.0:
                    break
                if cap >= need:  # part of the way: row k leaves, row j takes its place
                    targets[k] += sign * need / bl[k]
                    released = k
                    need = 0.0
                    break
                targets[k] = float(self.hi[rows[k]]) if sign * bl[k] > 0.0 else float(self.lo[rows[k]])
                need -= cap
            if need <= self._tol:
                retarget = self._retarget if not exact else partial(self._rebuild, snap)
                if released < 0:  # every row moved to its other bound: row j is then consistent
                    retarget(rows, targets)
                    self._block(j)
                    self.redundant_rows.append(j)
                else:
                    kept = [k for k in range(m) if k != released]
                    retarget([rows[k] for k in kept] + [j], [targets[k] for k in kept] + [t])
                    self._unblock(rows[released])
                    self.solver.result.diag.active[rows[released]] = 0.0
                    self._block(j)
                    self.solver.result.diag.active[j] = 1.0
                self.exchanges += 1
                self._how = "rebuild" if exact else "retarget"
                return ""
        names = ", ".join(self.row_names[i] for i in rows)
        return (
            f"saturated rows lose rank: row {self.row_names[j]} lies in the span of "
            f"[{names}], which imply c̈ = {implied:.6g} outside [{lo_j:.6g}, {hi_j:.6g}]"
        )

    def _rebuild(self, snap: ModelSnapshot, rows: list[int], targets: list[float]) -> None:
        """The saturation level from scratch for the rows and targets (Gram-Schmidt, in order)."""
        Mi = snap.M_inv
        self.sat_rows.clear()
        n = self.solver.nv
        jp, wp, w = self._jp, self._wp, self._w
        for i, t in zip(rows, targets, strict=True):
            m = len(self.sat_rows)
            row = self.Jc[i]
            np.dot(Mi, row, out=w)
            b = self._b[:m]
            if m:
                np.dot(self._U[:m], w, out=b)
                np.dot(b, self._UW2[:m], out=self._bUW)
                np.subtract(row, self._bUW[:n], out=jp)
                np.subtract(w, self._bUW[n:], out=wp)
                bf = float(np.dot(b, self._F[:m]))
            else:
                np.copyto(jp, row)
                np.copyto(wp, w)
                bf = 0.0
            self._append(i, t, float(np.dot(jp, wp)), bf)

    def _retarget(self, rows: list[int], targets: list[float]) -> None:
        """New saturated rows and targets spanning the same space.

        The basis stays; the forces follow from ``P F = c̈_sat - c̈_drift`` with
        ``P = J_sat M⁻¹ Uᵀ`` (``J_sat = P U``).
        """
        s = self.solver
        m = len(rows)
        mm = self.m_max
        idx = np.array(rows)
        JS = self.Jc[idx]
        P = JS @ self._W[:m].T
        t = np.array(targets)
        drift = self._ddc0[idx] + JS @ s._nu_acc()
        self._F[:m] = _lapack.solve(P, t - drift)
        rev = slice(mm - m, mm)
        self.JS[rev] = JS[::-1]
        self.dJS[rev] = self.dJc[idx][::-1]
        self.target[rev] = t[::-1]
        s._beta[rev] = (t - self._ddc0[idx])[::-1]
        self.sat_rows[:] = rows

    # ------------------------------------------------------------------ stop

    def _conflict(self, snap: ModelSnapshot, row: int, why: str) -> None:
        names = ", ".join(self.row_names[i] for i in self.sat_rows)
        self._stop(snap, event=f"sjs: stop: constraint conflict ({why}) at rows [{names}]")
        if self.config.latch_stop:
            self.stopped = True

    def _stop(self, snap: ModelSnapshot, event: str | None) -> None:
        """The stop strategy: brake every joint, ``q̈ = clip(-D_stop q̇, ±a_stop)``."""
        s = self.solver
        cfg = self.config
        self._prev.clear()
        self._prev_up.clear()
        a = self._stop_acc
        np.multiply(snap.dq, -cfg.stop_damping, out=a)
        np.clip(a, -cfg.stop_deceleration, cfg.stop_deceleration, out=a)
        if self._unit_rows:
            # A joint never brakes less than its rows' boxes ask (the damping alone brakes a
            # slow joint close to its limit too gently); at rest it is clipped into them.
            lo, hi, ddc0, dq = self.lo, self.hi, self._ddc0, snap.dq
            for j, i in self._unit_rows:
                v, ai = float(dq[i]), float(a[i])
                if v >= 0.0:
                    ai = min(ai, float(hi[j] - ddc0[j]))
                if v <= 0.0:
                    ai = max(ai, float(lo[j] - ddc0[j]))
                a[i] = ai
        np.dot(snap.M, a, out=s._tau)
        s._tau += snap.nu
        np.copyto(s._acc, a)
        diag = s.result.diag
        diag.stopped = True
        if event is not None:
            diag.events.append(event)
        # Report the prediction of the braking command.
        np.dot(self.Jc, a, out=self._y)
        self._ddc_stale = True
