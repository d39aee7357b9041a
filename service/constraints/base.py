"""The constraint interface (thesis ch. 4.1).

A constraint has a fixed number of rows ``dim``. Each cycle it refreshes, from the snapshot,
the constrained coordinates ``c = f(q)``, their Jacobian ``J_c``, ``J̇_c q̇`` and the admissible
acceleration box ``c̈_min <= c̈ <= c̈_max`` produced by the shared shaping function of
eq. 4.4-4.12. A row with nothing to limit has ``c̈_min = -inf`` and ``c̈_max = +inf`` so solvers
keep fixed sizes and warm starts.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, ClassVar, NamedTuple

import numpy as np

from service.errors import ShapeError
from service.model.snapshot import FloatArray, ModelSnapshot

if TYPE_CHECKING:
    from service.constraints.stack import ConstraintStack


class ConstraintRows(NamedTuple):
    """Rows of one constraint at one instant (views of the constraint's buffers).

    Attributes:
        J: ``J_c ∈ R^{m×nv}``.
        dJdq: ``J̇_c q̇ ∈ R^m``.
        c: Constrained coordinates ``c ∈ R^m`` [m or rad].
        dc: Their rates ``ċ ∈ R^m``.
        ddc_min: Lower acceleration bound ``c̈_min ∈ R^m`` (``-inf`` when inactive).
        ddc_max: Upper acceleration bound ``c̈_max ∈ R^m`` (``+inf`` when inactive).
    """

    J: FloatArray
    dJdq: FloatArray
    c: FloatArray
    dc: FloatArray
    ddc_min: FloatArray
    ddc_max: FloatArray


class Constraint(ABC):
    """A constraint with ``dim`` fixed rows for a robot with ``nv`` joints."""

    constant_jacobian: ClassVar[bool] = False
    """True when ``J_c`` is set once at construction and never changes (e.g. joint rows)."""

    def __init__(self, name: str, dim: int, nv: int) -> None:
        self.name = name
        self.dim = dim
        self.nv = nv
        self._J = np.zeros((dim, nv))
        self._dJdq = np.zeros(dim)
        self._c = np.zeros(dim)
        self._dc = np.zeros(dim)
        self._lo = np.full(dim, -np.inf)
        self._hi = np.full(dim, np.inf)
        self._rows = ConstraintRows(self._J, self._dJdq, self._c, self._dc, self._lo, self._hi)
        self._stack: ConstraintStack | None = None  # the stack whose buffers these are, if any
        # Configured limits of each row, for evaluation and reports (±inf where none):
        # c_min <= c <= c_max [m or rad], v_min <= ċ <= v_max (dc_max = max(|v_min|, v_max)),
        # a_min <= c̈ <= a_max.
        self.c_min = np.full(dim, -np.inf)
        self.c_max = np.full(dim, np.inf)
        self.v_min = np.full(dim, -np.inf)
        self.v_max = np.full(dim, np.inf)
        self.dc_max = np.full(dim, np.inf)
        self.a_min = np.full(dim, -np.inf)
        self.a_max = np.full(dim, np.inf)

    def _bind(
        self, J: FloatArray, dJdq: FloatArray, c: FloatArray, dc: FloatArray, lo: FloatArray,
        hi: FloatArray,
    ) -> None:
        """Move the row buffers to the given arrays (e.g. views of a stack's buffers).

        The current contents are copied over, so constant rows set at construction (``J = I``
        of a joint constraint) survive. Subclasses must reach the buffers through the
        attributes (``self._J``, ...) at call time, never keep references of their own.
        """
        for new, old in ((J, self._J), (dJdq, self._dJdq), (c, self._c), (dc, self._dc), (lo, self._lo),
                         (hi, self._hi)):
            if new.shape != old.shape:
                raise ShapeError(
                    f"constraint {self.name!r}: buffer of shape {new.shape}, expected {old.shape}"
                )
            if new is not old:
                np.copyto(new, old)
        self._J, self._dJdq, self._c, self._dc, self._lo, self._hi = J, dJdq, c, dc, lo, hi
        self._rows = ConstraintRows(J, dJdq, c, dc, lo, hi)

    @property
    def frames(self) -> tuple[str, ...]:
        """Frames (URDF names or roles) this constraint reads from the snapshot."""
        return ()

    @abstractmethod
    def compute(self, snap: ModelSnapshot, dt: float) -> ConstraintRows:
        """Refresh and return the rows for control period ``dt`` [s]."""
