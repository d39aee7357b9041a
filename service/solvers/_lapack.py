"""Small dense LAPACK calls without numpy.linalg's Python wrappers (per-cycle path only).

``np.linalg.inv``/``eigh``/``solve`` spend 2-4 µs per call on argument handling around a
sub-microsecond LAPACK call on the 3×3-9×9 matrices of a hierarchy. The generalised ufuncs they
wrap (``numpy.linalg._umath_linalg``) are called directly here when they are present and pass a
self-test at import; otherwise the public functions are used. Inputs must be finite float64
arrays; ``inv`` returns NaN (no exception, no warning) for a singular matrix.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from service.model.snapshot import FloatArray

Eigh = Callable[[FloatArray], tuple[FloatArray, FloatArray]]


def _public_inv(A: FloatArray) -> FloatArray:
    try:
        return np.asarray(np.linalg.inv(A), dtype=np.float64)
    except np.linalg.LinAlgError:
        return np.full(A.shape, np.nan)


def _public_inv_into(A: FloatArray, out: FloatArray) -> FloatArray:
    np.copyto(out, _public_inv(A))
    return out


def _public_eigh(A: FloatArray) -> tuple[FloatArray, FloatArray]:
    w, U = np.linalg.eigh(A)
    return w, U


def _public_solve(A: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(np.linalg.solve(A, b), dtype=np.float64)


inv: Callable[[FloatArray], FloatArray] = _public_inv
"""Inverse of a square matrix; NaN where it is singular."""
inv_into: Callable[[FloatArray, FloatArray], FloatArray] = _public_inv_into
"""`inv` written into ``out`` (same shape, C-contiguous float64); returns ``out``."""
eigh: Eigh = _public_eigh
"""Eigenvalues (ascending) and eigenvectors of a symmetric matrix (lower triangle read)."""
solve: Callable[[FloatArray, FloatArray], FloatArray] = _public_solve
"""Solution ``x`` of ``A x = b`` for a non-singular ``A`` and a vector ``b``."""
FAST = False
"""True when the direct LAPACK ufuncs are in use."""

try:  # pragma: no branch - depends on the numpy build
    from numpy.linalg import _umath_linalg as _ul

    def _fast_inv(A: FloatArray) -> FloatArray:
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            out: FloatArray = _ul.inv(A, signature="d->d")
        return out

    def _fast_inv_into(A: FloatArray, out: FloatArray) -> FloatArray:
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            _ul.inv(A, out=out, signature="d->d")
        return out

    def _fast_eigh(A: FloatArray) -> tuple[FloatArray, FloatArray]:
        w, U = _ul.eigh_lo(A, signature="d->dd")
        return w, U

    def _fast_solve(A: FloatArray, b: FloatArray) -> FloatArray:
        out: FloatArray = _ul.solve1(A, b, signature="dd->d")
        return out

    _A = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]])
    _b = np.array([1.0, -2.0, 0.5])
    _w, _U = _fast_eigh(_A)
    if (
        np.allclose(_fast_inv(_A) @ _A, np.eye(3), atol=1e-12)
        and np.allclose((_U * _w) @ _U.T, _A, atol=1e-12)
        and np.all(np.diff(_w) > 0)
        and np.allclose(_A @ _fast_solve(_A, _b), _b, atol=1e-12)
        and np.all(np.isnan(_fast_inv(np.zeros((2, 2)))))
        and np.allclose(_fast_inv_into(_A, np.zeros((3, 3))) @ _A, np.eye(3), atol=1e-12)
        and np.all(np.isnan(_fast_inv_into(np.zeros((2, 2)), np.zeros((2, 2)))))
    ):
        inv, inv_into, eigh, solve, FAST = _fast_inv, _fast_inv_into, _fast_eigh, _fast_solve, True
except (ImportError, AttributeError, TypeError, ValueError):  # pragma: no cover
    pass
