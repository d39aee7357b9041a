"""Repair of constraint boxes that cannot all hold at once (the QP solvers' fallback).

Every constraint row's acceleration box ``[c̈_min, c̈_max]`` (eq. 4.4-4.12) is feasible on its
own, but the shaping is row-wise: several rows that brake at the same time can ask for more than
the joints can give together. In closed loop this happens when the null-space motion meets the
joint limits and a few Cartesian rows at once (8 rows binding in 7 joints: the strict QP and
DCTS failed hundreds of cycles, every cycle's rows jointly infeasible by up to 0.02 m/s²). No
QP of the hierarchy has a solution then, whatever its objective.

The repair finds the command acceleration that violates the *soft* rows least,

    min   ½ Σⱼ sⱼ²                                      over  y = q̈_τ ∈ R^{nv},  s ∈ R^{m_s}
    s.t.  τ_min - ν - g <= M y <= τ_max - ν - g          (torque rows, hard)
          lo_h <= J_h y <= hi_h                          (hard constraint rows, e.g. joint limits)
          lo_s <= J_s y + s <= hi_s                      (soft rows with their violation s)

and widens the violated bounds of the soft rows just past that point (``lo' = J y* - margin``
where ``J y* < lo``, the same for ``hi``). The solver's own problem is then solved on the
widened boxes: it is feasible (``y*`` lies in it), its hard rows are the original ones, and
the soft rows give way by the least amount the hard rows leave (plus the margin). The minimiser
is unique in ``s`` (strictly convex in ``s``); ``y*`` need not be, ProxSuite's proximal
iterations pick one.

Hard rows are the torque rows and the rows of the constraints named in
``RepairConfig.hard_constraints`` (default: every joint-limit constraint). When those cannot
hold together the repair fails and the solver raises as before.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from service.constraints.base import Constraint
from service.constraints.joint_limits import JointLimitConstraint
from service.errors import ConfigError, SolverError
from service.model.snapshot import FloatArray
from service.solvers.qp_common import DenseQP, RepairConfig


class BoxRepair:
    """The minimum-violation repair of the constraint boxes (see the module docstring).

    Args:
        nv: Number of joints.
        constraints: The constraint stack's constraints (their order is the row order).
        slices: Rows of each constraint.
        config: Options.
        name: Name used in error messages.

    Attributes:
        hard: Per constraint row, True for a row that is never widened, shape (m,).
        widened: Per row, True where the last `repair` widened the box (every soft row at or
            past a bound at the repaired point), shape (m,).
        violation: The least violation of each row the hard rows leave, from the last
            `repair` (``max(lo - J y*, J y* - hi, 0)`` for soft rows) [task units/s²], shape (m,).
        repairs: Number of `repair` calls that widened a box.
        qp: The repair QP.

    Raises:
        ConfigError: If a name in ``hard_constraints`` is not a constraint of the stack.
    """

    def __init__(
        self,
        nv: int,
        constraints: Sequence[Constraint],
        slices: Sequence[slice],
        config: RepairConfig,
        name: str,
    ) -> None:
        self.nv = nv
        self.config = config
        m = sum(sl.stop - sl.start for sl in slices)
        self.m = m
        names = [c.name for c in constraints]
        if config.hard_constraints is None:
            hard_names = {c.name for c in constraints if isinstance(c, JointLimitConstraint)}
        else:
            unknown = sorted(set(config.hard_constraints) - set(names))
            if unknown:
                raise ConfigError(
                    f"{name}: repair.hard_constraints: {unknown} not in the constraints {names}"
                )
            hard_names = set(config.hard_constraints)
        self.hard = np.zeros(m, dtype=bool)
        for con, sl in zip(constraints, slices, strict=True):
            if con.name in hard_names:
                self.hard[sl] = True
        soft = np.flatnonzero(~self.hard)
        self.soft = soft
        ms = soft.size
        n = nv
        self.qp = DenseQP(n + ms, 0, n + m, config.qp, f"{name} repair", last_resort=True)
        qp = self.qp
        qp.H[:] = 0.0
        qp.H[n:, n:] = np.eye(ms)
        qp.g[:] = 0.0
        qp.C[:] = 0.0
        qp.C[n + soft, n + np.arange(ms)] = 1.0
        self.widened = np.zeros(m, dtype=bool)
        self.violation = np.zeros(m)
        self.repairs = 0
        self._v = np.zeros(m)
        self._lo_gap = np.zeros(m)
        self._hi_gap = np.zeros(m)
        self._v_gap = np.zeros(m)
        self._soft_mask = ~self.hard

    def repair(
        self,
        M: FloatArray,
        tau_lo: FloatArray,
        tau_hi: FloatArray,
        J: FloatArray,
        lo: FloatArray,
        hi: FloatArray,
    ) -> bool:
        """Widen the soft rows' boxes in place where the rows cannot all hold.

        Args:
            M: Joint-space inertia, shape (nv, nv).
            tau_lo: Lower bound of ``M q̈_τ`` (``τ_min - ν - g``), shape (nv,).
            tau_hi: Upper bound of ``M q̈_τ``, shape (nv,).
            J: Constraint rows in ``q̈_τ``, shape (m, nv).
            lo: Lower bounds of ``J q̈_τ``, shape (m,), widened in place.
            hi: Upper bounds of ``J q̈_τ``, shape (m,), widened in place.

        Returns:
            True when some box was widened (the rows conflicted); False when they can all hold
            (within ``tolerance``): nothing changed.

        Raises:
            SolverError: If the hard rows (torque and hard constraints) cannot hold together.
        """
        n, cfg, qp = self.nv, self.config, self.qp
        qp.C[:n, :n] = M
        qp.C[n:, :n] = J
        qp.l[:n] = tau_lo
        qp.u[:n] = tau_hi
        qp.l[n:] = lo
        qp.u[n:] = hi
        try:
            x = qp.solve()
        except SolverError as exc:
            raise SolverError(f"{qp.name}: the hard rows conflict ({exc})") from exc
        v = self._v
        np.dot(J, x[:n], out=v)
        np.subtract(lo, v, out=self._lo_gap)  # > 0: below the lower bound
        np.subtract(v, hi, out=self._hi_gap)  # > 0: above the upper bound
        viol = self.violation
        np.maximum(self._lo_gap, self._hi_gap, out=viol)
        np.maximum(viol, 0.0, out=viol)
        viol[self.hard] = 0.0
        if not float(viol.max(initial=0.0)) > cfg.tolerance:
            return False
        self.repairs += 1
        # Every soft row at or past a bound at y* gets room (also those violated by less than
        # the tolerance: the solver's own tolerance may be finer).
        wid = self.widened
        np.maximum(self._lo_gap, self._hi_gap, out=self._v_gap)
        np.greater(self._v_gap, -cfg.margin, out=wid)
        wid &= self._soft_mask
        for r in np.flatnonzero(wid).tolist():
            extra = cfg.margin + cfg.margin_ratio * float(viol[r])
            if self._lo_gap[r] > -cfg.margin:
                lo[r] = min(float(lo[r]), float(v[r]) - extra)
            if self._hi_gap[r] > -cfg.margin:
                hi[r] = max(float(hi[r]), float(v[r]) + extra)
        return True
