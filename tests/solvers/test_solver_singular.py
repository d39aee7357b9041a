"""Smooth singularity handling (eq. 2.32-2.38): no NaN, bounded torque through a singularity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from solver_doubles import FrameTask, JointDamping, MatrixTask

from service.errors import ConfigError
from service.model.robot_model import RobotModel
from service.solvers.augmented import AugmentedConfig, AugmentedProjectorSolver
from service.solvers.projector import ProjectorSolver
from service.solvers.singular import SingularityConfig, SmoothInverse, smooth_gain
from service.solvers.successive import SuccessiveConfig, SuccessiveProjectorSolver

ZERO = np.zeros(7)


def test_smooth_gain_is_eq_2_38() -> None:
    smin, smax = 0.01, 0.05
    assert smooth_gain(0.0, smin, smax) == 0.0
    assert smooth_gain(smin, smin, smax) == 0.0
    assert smooth_gain(smax, smin, smax) == 1.0
    assert smooth_gain(1.0, smin, smax) == 1.0
    for s in np.linspace(smin, smax, 17):
        direct = 0.5 + 0.5 * math.sin(math.pi / (smax - smin) * (abs(s) - smin) - math.pi / 2)
        assert smooth_gain(s, smin, smax) == pytest.approx(direct, abs=1e-15)
        assert smooth_gain(-s, smin, smax) == pytest.approx(direct, abs=1e-15)
    assert smooth_gain(0.5 * (smin + smax), smin, smax) == pytest.approx(0.5)
    # Continuous derivative at both ends (zero slope).
    eps = 1e-7
    assert (smooth_gain(smin + eps, smin, smax) - 0.0) / eps < 1e-3
    assert (1.0 - smooth_gain(smax - eps, smin, smax)) / eps < 1e-3


def test_smooth_inverse_exact_when_regular_and_bounded_otherwise(rng: np.random.Generator) -> None:
    cfg = SingularityConfig(sigma_min=0.01, sigma_max=0.05)
    inv = SmoothInverse(4, cfg)
    A = rng.normal(size=(4, 4))
    A = A @ A.T + np.eye(4)
    out = np.zeros((4, 4))
    np.testing.assert_allclose(inv.inverse(A, out), np.linalg.inv(A), rtol=1e-10)
    regular = [inv.regular]
    # Eigenvalues 1, 0.03 (band), 1e-3 and 0 (cut).
    U, _ = np.linalg.qr(rng.normal(size=(4, 4)))
    sig = np.array([1.0, 0.03, 1e-3, 0.0])
    B = (U * sig) @ U.T
    inv.inverse(B, out)
    regular.append(inv.regular)
    assert regular == [True, False]
    h = smooth_gain(0.03, 0.01, 0.05)
    expected = (U * np.array([1.0, h / 0.03, 0.0, 0.0])) @ U.T
    np.testing.assert_allclose(out, expected, atol=1e-9)
    assert np.linalg.norm(out, 2) <= 1.0 / cfg.sigma_min
    with pytest.raises(ValueError, match="sigma_min < sigma_max"):
        SingularityConfig(sigma_min=0.1, sigma_max=0.05)
    with pytest.raises(ConfigError):
        SmoothInverse(0, cfg)


@pytest.mark.parametrize("cls", [AugmentedProjectorSolver, SuccessiveProjectorSolver])
def test_stretched_arm_sweep_has_bounded_continuous_torque(
    model: RobotModel, cls: type[ProjectorSolver]
) -> None:
    """Sweep the elbow (q4) through the stretched arm: the tcp position task becomes singular."""
    task = FrameTask("tcp_pos", "tcp", [0, 1, 2], 7)
    task.ddx = np.array([0.2, -0.1, 0.5])  # asks to move along the arm's axis too
    cfg = SingularityConfig(sigma_min=0.005, sigma_max=0.02)
    # The joint task's Λ̂⁻¹ is in 1/(kg m²); thresholds of its own keep the direction that task 1
    # releases from entering level 2 abruptly (with the Cartesian thresholds the torque still
    # stays bounded, < 60 Nm, but changes by up to 14 Nm per mrad).
    joint = {"damping": SingularityConfig(sigma_min=0.05, sigma_max=0.5)}
    ccls = AugmentedConfig if cls is AugmentedProjectorSolver else SuccessiveConfig
    solver = cls(7, [task, JointDamping(7, 5.0)], config=ccls(singularity=cfg, task_singularity=joint))
    q = np.array([0.3, 0.4, -0.2, 0.0, 0.3, 0.0, 0.0])  # q6 = 0: wrist stretched
    dq = np.array([0.1, -0.1, 0.1, 0.2, 0.0, 0.1, 0.0])
    taus, plain, mins = [], [], []
    for q4 in np.linspace(-0.6, 0.6, 1201):
        q[3] = q4
        snap = model.update(q, dq)
        res = solver.solve(snap, 0.0, 1e-3, ZERO)
        taus.append(res.tau - snap.g)
        assert np.all(np.isfinite(res.tau)) and np.all(np.isfinite(res.ddq))
        mins.append(solver.levels[0].inv.min_eig)
        # The plain OSC torque for comparison (exact inverse).
        J, dJ = snap.frame("tcp").J[:3], snap.frame("tcp").dJdq[:3]
        Lam = np.linalg.pinv(J @ snap.M_inv @ J.T, rcond=1e-15)
        plain.append(J.T @ (Lam @ (task.ddx - dJ + J @ snap.M_inv @ snap.nu)))
    tau_a, plain_a = np.array(taus), np.array(plain)
    assert min(mins) < cfg.sigma_min < cfg.sigma_max < max(mins)  # crossed the whole band
    # Bound from ‖Λ̂‖ ≤ 1/σ_min: ‖Jᵀ f‖ ≤ ‖J‖ ‖r‖ / σ_min, plus ν and the damping task.
    assert np.abs(tau_a).max() < 20.0
    assert np.abs(plain_a).max() > 100 * np.abs(tau_a).max()  # the singularity is real
    # No jumps: consecutive torques of the 1 mrad sweep differ little.
    assert np.abs(np.diff(tau_a, axis=0)).max() < 1.0


def test_collinear_task_rows_sweep_algorithmic_singularity(
    model: RobotModel, rng: np.random.Generator
) -> None:
    """Task 2's row turns collinear with task 1's row: Λ̂₂⁻¹ → 0 at θ = 0."""
    q = np.array([0.2, 0.7, -0.3, -1.1, 0.4, 0.8, 0.1])
    dq = np.zeros(7)
    e0, e1 = np.eye(7)[0], np.eye(7)[1]
    t1 = MatrixTask("a", e0[None, :])
    t1.ddx = np.array([1.0])
    t2 = MatrixTask("b", e0[None, :])
    t2.ddx = np.array([-2.0])  # conflicts with task 1 at θ = 0
    cfg = AugmentedConfig(singularity=SingularityConfig(sigma_min=0.02, sigma_max=0.2))
    solver = AugmentedProjectorSolver(7, [t1, t2, JointDamping(7)], config=cfg)
    snap = model.update(q, dq)
    taus, acc1 = [], []
    for th in np.linspace(-0.2, 0.2, 201):
        t2.J = (math.cos(th) * e0 + math.sin(th) * e1)[None, :]
        res = solver.solve(snap, 0.0, 1e-3, ZERO)
        assert np.all(np.isfinite(res.tau))
        taus.append(res.tau - snap.g)
        acc1.append(res.ddq[0])
    tau_a = np.array(taus)
    # Without the smooth inversion the torque grows like 1/θ near the conflict.
    plain = AugmentedProjectorSolver(
        7,
        [t1, t2, JointDamping(7)],
        config=AugmentedConfig(singularity=SingularityConfig(sigma_min=1e-14, sigma_max=1e-13)),
    )
    t2.J = (math.cos(1e-3) * e0 + math.sin(1e-3) * e1)[None, :]
    tau_plain = plain.solve(snap, 0.0, 1e-3, ZERO).tau - snap.g
    assert np.abs(tau_plain).max() > 20 * np.abs(tau_a).max()
    # Task 1 is never disturbed (strict), whatever task 2 does near its singularity.
    np.testing.assert_allclose(acc1, 1.0, atol=1e-9)
    assert np.abs(tau_a).max() < 10.0
    assert np.abs(np.diff(tau_a, axis=0)).max() < 5.0


def test_classify_agrees_with_inverse() -> None:
    """`SmoothInverse.classify` reports the same exact/cut/fading split as `inverse`."""
    from service.solvers.singular import SmoothInverse

    rng = np.random.default_rng(7)
    cfg = SingularityConfig(sigma_min=0.01, sigma_max=0.04)
    seen = set()
    for _ in range(400):
        k = int(rng.integers(1, 5))
        Q, _ = np.linalg.qr(rng.normal(size=(k, k)))
        w = rng.choice([0.0, 0.003, 0.02, 0.05, 0.5], size=k) * rng.uniform(0.8, 1.2, k)
        A = (Q * w) @ Q.T
        a, b = SmoothInverse(4, cfg), SmoothInverse(4, cfg)
        for slot in (0, 1):
            a.inverse(A, np.zeros((k, k)), slot)
            b.classify(A, slot)
            assert (a.regular, a.clean, a.kept) == (b.regular, b.clean, b.kept)
            assert b.min_eig <= float(np.linalg.eigvalsh(A).min()) + 1e-12
            if b.vectors is not None:
                kept = b.vectors[:, k - b.kept :]
                top = np.sort(np.linalg.eigvalsh(A))[k - b.kept :]
                np.testing.assert_allclose(kept.T @ A @ kept, np.diag(top), atol=1e-12)
            seen.add((b.regular, b.clean))
    assert seen == {(True, True), (False, True), (False, False)}
