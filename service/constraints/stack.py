"""All rows of a constraint stack in contiguous buffers, shaped in one pass (the per-cycle path).

A solver that handles its constraints row by row (the SJS loop) needs ``J_c``, ``J̇_c q̇`` and
the boxes of every row stacked. `ConstraintStack` takes the row buffers of its constraints over
(`Constraint._bind`: each constraint's buffers become views of the stack's), so a cycle is

1. ``_update`` of every shaped constraint (its rows straight into the stack; consecutive walls
   on the origin of one frame as one `OriginWallGroup`),
2. one shaping of all rows (`ShapingWork.shape`, 17 numpy calls for any number of rows),
3. the few per-constraint adjustments (rows without data, sides never limited),
4. ``compute`` of constraints that shape their own box (e.g. test doubles).

The result is exactly that of calling every constraint's `Constraint.compute` (the shaping is
row-wise); each constraint's `Constraint.compute` keeps working, on the stack's buffers. A
constraint can belong to one stack; another stack that gets it copies its rows instead.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from service.constraints.base import Constraint
from service.constraints.cartesian_wall import CartesianWallConstraint, OriginWallGroup
from service.constraints.shaped import ShapedConstraint
from service.constraints.shaping import ShapingLimits, ShapingWork, make_limits
from service.errors import ShapeError
from service.model.snapshot import FloatArray, ModelSnapshot


class ConstraintStack:
    """The rows of ``constraints`` (in order) for a robot with ``nv`` joints.

    Args:
        constraints: The constraints; their row buffers become views of the stack's.
        nv: Number of joints.

    Attributes:
        J: ``J_c ∈ R^{m×nv}`` of all rows.
        dJdq: ``J̇_c q̇ ∈ R^m``.
        c: Coordinates ``c ∈ R^m``.
        dc: Rates ``ċ ∈ R^m``.
        lo: ``c̈_min ∈ R^m``.
        hi: ``c̈_max ∈ R^m``.

    Raises:
        ShapeError: If a constraint was built for another number of joints.
    """

    def __init__(self, constraints: Sequence[Constraint], nv: int) -> None:
        self.constraints = list(constraints)
        self.nv = nv
        m = sum(c.dim for c in self.constraints)
        self.m = m
        self.work = ShapingWork(m)
        w = self.work
        self.J: FloatArray = np.zeros((m, nv))
        self.dJdq: FloatArray = np.zeros(m)
        self.c: FloatArray = w.cc[0]
        self.dc: FloatArray = w.vv[0]
        self.hi: FloatArray = w.box[0]
        self.lo: FloatArray = w.box[1]
        self._shaped: list[ShapedConstraint] = []
        self._flagging: list[ShapedConstraint] = []
        self._finishing: list[ShapedConstraint] = []
        self._plain: list[Constraint] = []
        self._foreign: list[tuple[Constraint, slice]] = []
        parts: list[ShapingLimits] = []
        s = 0
        for con in self.constraints:
            if con.nv != nv:
                raise ShapeError(f"constraint {con.name!r}: built for nv={con.nv}, stack has nv={nv}")
            e = s + con.dim
            shaped = isinstance(con, ShapedConstraint) and type(con).compute is ShapedConstraint.compute
            parts.append(con.limits if isinstance(con, ShapedConstraint) and shaped else make_limits(con.dim))
            if con._stack is not None:
                self._foreign.append((con, slice(s, e)))
            else:
                con._bind(self.J[s:e], self.dJdq[s:e], self.c[s:e], self.dc[s:e], self.lo[s:e], self.hi[s:e])
                con._stack = self
                if isinstance(con, ShapedConstraint) and shaped:
                    self._shaped.append(con)
                    if con.flags_rows:
                        self._flagging.append(con)
                    if con.flags_rows or type(con)._after_shaping is not ShapedConstraint._after_shaping:
                        self._finishing.append(con)
                else:
                    self._plain.append(con)
            s = e
        self.unit = [-1] * m
        """Per row: the joint ``i`` if the row is the constant unit row ``e_iᵀ`` (joint limits),
        else -1 (lets a solver skip products with it)."""
        s = 0
        for con in self.constraints:
            if con.constant_jacobian:
                for k in range(con.dim):
                    row = self.J[s + k]
                    nz = np.flatnonzero(row)
                    if len(nz) == 1 and row[nz[0]] == 1.0:
                        self.unit[s + k] = int(nz[0])
            s += con.dim
        self._groups = self._group_walls()
        self.limits = ShapingLimits(*(np.concatenate(arrs) for arrs in zip(*parts, strict=True)))
        """The limits of every row (free rows for constraints that shape their own box)."""
        w.prepare(self.limits)

    def _group_walls(self) -> list[OriginWallGroup]:
        """Runs of 2 or more consecutive walls on the origin of one frame become one group.

        The group computes their rows together (`OriginWallGroup`); they leave `_shaped`.
        """
        groups: list[OriginWallGroup] = []
        run: list[tuple[CartesianWallConstraint, int]] = []

        def close() -> None:
            if len(run) >= 2:
                s, e = run[0][1], run[-1][1] + 1
                walls = [w for w, _ in run]
                groups.append(OriginWallGroup(walls, self.J[s:e], self.dJdq[s:e], self.c[s:e], self.dc[s:e]))
                for w in walls:
                    self._shaped.remove(w)
            run.clear()

        s = 0
        for con in self.constraints:
            mine = con in self._shaped
            if mine and type(con) is CartesianWallConstraint and con._at_origin:
                if run and (run[-1][0].frame != con.frame or run[-1][1] != s - 1):
                    close()
                run.append((con, s))
            else:
                close()
            s += con.dim
        close()
        return groups

    def compute(self, snap: ModelSnapshot, dt: float) -> None:
        """Refresh every row and box of the stack for control period ``dt`` [s].

        Raises:
            ShapeError: If the snapshot has another number of joints.
            ValueError: If ``dt`` is not positive and finite.
        """
        if snap.q.shape[0] != self.nv:  # (the nv property costs more than the test)
            raise ShapeError(f"constraint stack: expected a snapshot with {self.nv} joints, got {snap.nv}")
        for con in self._flagging:
            con._inactive[:] = False
        for con in self._shaped:
            con._update(snap)
        for group in self._groups:
            group.update(snap)
        self.work.shape(dt)
        for con in self._finishing:
            con._finish()
        for plain in self._plain:
            plain.compute(snap, dt)
        for other, sl in self._foreign:
            rows = other.compute(snap, dt)
            self.J[sl] = rows.J
            self.dJdq[sl] = rows.dJdq
            self.c[sl] = rows.c
            self.dc[sl] = rows.dc
            self.lo[sl] = rows.ddc_min
            self.hi[sl] = rows.ddc_max
