"""The direct LAPACK calls agree with numpy.linalg (and the fallbacks behave alike)."""

from __future__ import annotations

import numpy as np

from service.solvers import _lapack


def test_direct_calls_match_numpy_linalg(rng: np.random.Generator) -> None:
    for n in (1, 3, 7, 9):
        B = rng.normal(size=(n, n))
        A = B @ B.T + 0.1 * np.eye(n)
        b = rng.normal(size=n)
        for inv, eigh, solve in (
            (_lapack.inv, _lapack.eigh, _lapack.solve),
            (_lapack._public_inv, _lapack._public_eigh, _lapack._public_solve),
        ):
            np.testing.assert_allclose(inv(A), np.linalg.inv(A), rtol=1e-10, atol=1e-12)
            w, U = eigh(A)
            np.testing.assert_allclose(w, np.linalg.eigvalsh(A), rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose((U * w) @ U.T, A, atol=1e-10)
            np.testing.assert_allclose(A @ solve(A, b), b, atol=1e-10)
    singular = np.zeros((3, 3))
    assert np.all(np.isnan(_lapack.inv(singular)))
    assert np.all(np.isnan(_lapack._public_inv(singular)))
