"""Base of the constraints whose acceleration box comes from the shared shaping (eq. 4.4-4.12).

A subclass fills ``J_c``, ``J̇_c q̇``, ``c`` and ``ċ`` in `ShapedConstraint._update`; `compute`
then shapes the box of the row limits, and rows the subclass marked inactive get ``±inf``.

The row buffers ``c``, ``ċ``, ``c̈_min``, ``c̈_max`` are views of the constraint's own
`ShapingWork` (nothing is copied per cycle), or, once a `ConstraintStack` has taken the
constraint, views of the stack's buffers: the stack then updates every constraint and shapes all
rows at once.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from typing import ClassVar

import numpy as np

from service.constraints.base import Constraint, ConstraintRows
from service.constraints.shaping import ShapingLimits, ShapingWork
from service.errors import ShapeError
from service.model.snapshot import FloatArray, ModelSnapshot


class ShapedConstraint(Constraint):
    """A constraint of ``limits.dim`` rows shaped by `shape_box`.

    Args:
        name: Constraint name.
        nv: Number of joints.
        limits: Limits of every row (`make_limits`).

    Attributes:
        limits: The row limits.
        c_min: ``limits.c_min`` (read-only), and likewise ``c_max``, ``v_min``, ``v_max``,
            ``a_min``, ``a_max``.
        dc_max: Symmetric velocity bound ``max(|v_min|, v_max)`` per row (for reports).
    """

    flags_rows: ClassVar[bool] = False
    """True for subclasses that mark rows inactive in ``_update`` (``self._inactive``)."""

    def __init__(self, name: str, nv: int, limits: ShapingLimits) -> None:
        super().__init__(name, limits.dim, nv)
        for arr in limits:
            arr.flags.writeable = False
        self.limits = limits
        self.c_min: FloatArray = limits.c_min
        self.c_max: FloatArray = limits.c_max
        self.v_min: FloatArray = limits.v_min
        self.v_max: FloatArray = limits.v_max
        self.a_min: FloatArray = limits.a_min
        self.a_max: FloatArray = limits.a_max
        self.dc_max: FloatArray = np.maximum(-limits.v_min, limits.v_max)
        self._work = ShapingWork(limits.dim)
        self._work.prepare(limits)
        w = self._work
        self._bind(self._J, self._dJdq, w.cc[0], w.vv[0], w.box[1], w.box[0])
        self._inactive = np.zeros(limits.dim, dtype=bool)

    @abstractmethod
    def _update(self, snap: ModelSnapshot) -> None:
        """Fill ``self._J``, ``self._dJdq``, ``self._c``, ``self._dc``; flag rows in ``self._inactive``."""

    def _after_shaping(self) -> None:
        """Adjust ``self._lo`` / ``self._hi`` after shaping (e.g. a side that is never limited)."""

    def _finish(self) -> None:
        """After the shaping: the subclass's adjustment, then ``±inf`` for the flagged rows."""
        self._after_shaping()
        if self.flags_rows and np.count_nonzero(self._inactive):
            np.copyto(self._lo, -math.inf, where=self._inactive)
            np.copyto(self._hi, math.inf, where=self._inactive)

    def compute(self, snap: ModelSnapshot, dt: float) -> ConstraintRows:
        """Refresh the rows from the snapshot and shape their box for control period ``dt`` [s].

        Raises:
            ShapeError: If the snapshot has another number of joints.
            ValueError: If ``dt`` is not positive and finite.
        """
        if snap.nv != self.nv:
            raise ShapeError(
                f"constraint {self.name!r}: expected a snapshot with {self.nv} joints, got {snap.nv}"
            )
        if self.flags_rows:
            self._inactive[:] = False
        self._update(snap)
        w = self._work
        if self._stack is None:
            w.shape(dt)
        else:  # the buffers are views of a stack's: shape this constraint's rows alone
            np.copyto(w.cc[0], self._c)
            np.copyto(w.vv[0], self._dc)
            w.shape(dt)
            np.copyto(self._hi, w.box[0])
            np.copyto(self._lo, w.box[1])
        self._finish()
        return self._rows
