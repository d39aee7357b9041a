"""Double-diagonalisation damping (eq. 2.15-2.16): every mode gets the damping ratio ξ."""

from __future__ import annotations

import numpy as np
import pytest

from service.errors import PhriError
from service.tasks.impedance import (
    ImpedanceGainsConfig,
    damped_velocity_gain,
    double_diagonalization_damping,
)


def _spd(rng: np.random.Generator, k: int, cond: float) -> np.ndarray:
    Qm, _ = np.linalg.qr(rng.normal(size=(k, k)))
    out: np.ndarray = (Qm * np.geomspace(1.0, cond, k)) @ Qm.T
    return out


@pytest.mark.parametrize("k", [1, 3, 6])
@pytest.mark.parametrize("xi", [0.0, 0.2, 0.7, 1.0])
def test_damping_ratio_in_every_mode(k: int, xi: float) -> None:
    rng = np.random.default_rng(40 + k)
    worst = 0.0
    for _ in range(10):
        Lam = _spd(rng, k, cond=50.0) * rng.uniform(0.5, 20.0)
        K = rng.uniform(50.0, 3000.0, k)
        D = double_diagonalization_damping(Lam, K, xi)
        np.testing.assert_allclose(D, D.T, atol=1e-12 * np.abs(D).max(initial=1.0))
        # Generalised eigenvectors of (K, Λ) from a general (non-symmetric) eigen-solver.
        k0, Phi = np.linalg.eig(np.linalg.solve(Lam, np.diag(K)))
        k0, Phi = k0.real, Phi.real
        m = Phi.T @ Lam @ Phi  # modal masses (diagonal)
        d = Phi.T @ D @ Phi  # modal damping: diagonal = 2 ξ ωᵢ mᵢ
        off = d - np.diag(np.diag(d))
        omega = np.sqrt(k0)
        zeta = np.diag(d) / (2.0 * omega * np.diag(m))
        worst = max(worst, float(np.abs(zeta - xi).max()))
        assert np.abs(off).max() < 1e-9 * np.abs(d).max(initial=1.0) + 1e-12
        if 0.0 < xi < 1.0:
            # The state matrix of Λ ë + D ė + K e = 0 has poles -ξωᵢ ± iωᵢ√(1-ξ²).
            A = np.block(
                [
                    [np.zeros((k, k)), np.eye(k)],
                    [-np.linalg.solve(Lam, np.diag(K)), -np.linalg.solve(Lam, D)],
                ]
            )
            poles = np.linalg.eigvals(A)
            np.testing.assert_allclose(-poles.real / np.abs(poles), xi, atol=1e-9)
            np.testing.assert_allclose(
                np.sort(np.abs(poles)), np.sort(np.repeat(omega, 2)), rtol=1e-9
            )
    print(f"k={k} ξ={xi}: max |ζ_mode - ξ| = {worst:.2e}")
    assert worst < 1e-9


def test_unit_inertia_reduces_to_osc_rule() -> None:
    K = np.array([100.0, 400.0, 900.0])
    D = double_diagonalization_damping(np.eye(3), K, 0.5)
    np.testing.assert_allclose(D, np.diag(2 * 0.5 * np.sqrt(K)), atol=1e-12)
    _, D_osc = ImpedanceGainsConfig(stiffness=[100, 400, 900], damping_ratio=0.5).resolve(3)
    np.testing.assert_allclose(D_osc, np.diag(D))


def test_per_mode_ratios_full_stiffness_and_velocity_gain() -> None:
    rng = np.random.default_rng(45)
    Lam = _spd(rng, 4, 30.0)
    Kfull = _spd(rng, 4, 10.0) * 500.0
    xi = np.array([0.1, 0.4, 0.6, 0.9])  # ascending modes
    D = double_diagonalization_damping(Lam, Kfull, xi)
    k0, Phi = np.linalg.eig(np.linalg.solve(Lam, Kfull))
    order = np.argsort(k0.real)
    k0, Phi = k0.real[order], Phi.real[:, order]
    zeta = np.diag(Phi.T @ D @ Phi) / (2.0 * np.sqrt(k0) * np.diag(Phi.T @ Lam @ Phi))
    np.testing.assert_allclose(zeta, xi, atol=1e-9)
    G = damped_velocity_gain(Lam, Kfull, xi)
    np.testing.assert_allclose(G, np.linalg.solve(D, Kfull), rtol=1e-9, atol=1e-12)
    out = np.zeros((4, 4))
    assert double_diagonalization_damping(Lam, Kfull, xi, out=out) is out


def test_zero_stiffness_and_errors() -> None:
    Lam = np.diag([2.0, 3.0])
    G = damped_velocity_gain(Lam, np.array([0.0, 12.0]), 1.0)
    np.testing.assert_allclose(G, np.diag([0.0, 12.0 / (2 * np.sqrt(12.0 * 3.0))]), atol=1e-14)
    with pytest.raises(PhriError, match="positive definite"):
        double_diagonalization_damping(np.diag([1.0, -1.0]), np.ones(2), 1.0)
    with pytest.raises(PhriError, match="expected shape"):
        double_diagonalization_damping(np.eye(2), np.ones(3), 1.0)
    with pytest.raises(PhriError, match="> 0"):
        damped_velocity_gain(np.eye(2), np.ones(2), 0.0)
