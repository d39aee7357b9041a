"""Projector hierarchies: OSC/IWIS realisation through ABA, strictness, projector properties."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from solver_doubles import FrameTask, JointDamping, MatrixTask, random_state

from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray
from service.solvers.augmented import AugmentedConfig, AugmentedProjectorSolver
from service.solvers.projector import ProjectorSolver, psd_damping
from service.solvers.singular import SingularityConfig
from service.solvers.successive import SuccessiveConfig, SuccessiveProjectorSolver
from service.tasks.base import ImpedanceKind, Task
from service.tasks.impedance import double_diagonalization_damping

SOLVERS = [AugmentedProjectorSolver, SuccessiveProjectorSolver]
ZERO = np.zeros(7)
# Thresholds far below the eigenvalues met here: exact inversion ("away from singularities").
EXACT: dict[str, Any] = {"singularity": SingularityConfig(sigma_min=1e-7, sigma_max=1e-6)}


def exact(cls: type[ProjectorSolver], tasks: list[Task]) -> Any:
    """A solver of class ``cls`` with exact inversion."""
    if cls is AugmentedProjectorSolver:
        return AugmentedProjectorSolver(7, tasks, config=AugmentedConfig(**EXACT))
    return SuccessiveProjectorSolver(7, tasks, config=SuccessiveConfig(**EXACT))


def task_acc(
    model: RobotModel, task: FrameTask, q: FloatArray, dq: FloatArray, tau: FloatArray
) -> FloatArray:
    """``J q̈ + J̇ q̇`` of a frame task with q̈ from pinocchio ABA (independent of the snapshot)."""
    ddq = model.forward_dynamics(q, dq, tau)
    snap = model.update(q, dq)
    fs = snap.frame(task.frame_name)
    acc: FloatArray = fs.J[task.rows] @ ddq + fs.dJdq[task.rows]
    return acc


@pytest.mark.parametrize("cls", SOLVERS)
@pytest.mark.parametrize("rows", [[0, 1, 2], [0, 1, 2, 3, 4, 5], [3, 4]])
def test_single_osc_task_realises_command_through_aba(
    model: RobotModel, rng: np.random.Generator, cls: type[ProjectorSolver], rows: list[int]
) -> None:
    task = FrameTask("tcp", "tcp", rows, 7)
    solver = exact(cls, [task])
    for _ in range(5):
        q, dq = random_state(model, rng)
        task.ddx = rng.normal(0.0, 2.0, len(rows))
        snap = model.update(q, dq)
        res = solver.solve(snap, 0.0, 1e-3, ZERO)
        acc = task_acc(model, task, q, dq, res.tau)
        np.testing.assert_allclose(acc, task.ddx, atol=1e-8)
        # The reported prediction is the ABA acceleration.
        np.testing.assert_allclose(res.ddq, model.forward_dynamics(q, dq, res.tau), atol=1e-8)
        assert res.diag.scaling.tolist() == [1.0]


def test_single_iwis_task_is_eq_2_14(model: RobotModel, rng: np.random.Generator) -> None:
    """IWIS: τ = Jᵀ(Λ(ẍ_d - J̇q̇ + J M⁻¹ν) + K e + D ė) + g, D by double diagonalisation."""
    task = FrameTask("tcp", "tcp", [0, 1, 2], 7, kind=ImpedanceKind.IWIS)
    solver = exact(AugmentedProjectorSolver, [task])
    q, dq = random_state(model, rng)
    task.ddx = rng.normal(size=3)
    task.error = rng.normal(0, 0.05, 3)
    task.derror = rng.normal(0, 0.1, 3)
    task.K = np.array([500.0, 800.0, 300.0])
    task.xi = np.full(3, 0.7)
    snap = model.update(q, dq)
    tau = solver.solve(snap, 0.0, 1e-3, ZERO).tau.copy()
    J = snap.frame("tcp").J[:3]
    Lam: FloatArray = np.asarray(np.linalg.inv(J @ snap.M_inv @ J.T), dtype=np.float64)
    D = double_diagonalization_damping(Lam, task.K, 0.7)
    f = Lam @ (task.ddx - snap.frame("tcp").dJdq[:3] + J @ snap.M_inv @ snap.nu)
    f += task.K * task.error + D @ task.derror
    np.testing.assert_allclose(tau, J.T @ f + snap.g, rtol=1e-9, atol=1e-9)
    # Closed-loop meaning: Λ (ẍ - ẍ_d) = K e + D ė.
    acc = task_acc(model, task, q, dq, tau)
    np.testing.assert_allclose(Lam @ (acc - task.ddx), task.K * task.error + D @ task.derror, atol=1e-7)


def test_psd_damping_matches_double_diagonalisation_and_handles_rank_loss(rng: np.random.Generator) -> None:
    A = rng.normal(size=(3, 3))
    Lam = A @ A.T + 0.1 * np.eye(3)
    K = np.array([100.0, 400.0, 900.0])
    out = np.zeros((3, 3))
    np.testing.assert_allclose(
        psd_damping(Lam, K, np.full(3, 0.8), out), double_diagonalization_damping(Lam, K, 0.8), rtol=1e-9
    )
    # Diagonal case: D = 2 ξ √(λ k).
    psd_damping(np.diag([2.0, 0.0, 5.0]), K, np.ones(3), out)
    np.testing.assert_allclose(out, np.diag(2.0 * np.sqrt([200.0, 0.0, 4500.0])), atol=1e-12)


def three_tasks(nv: int = 7) -> tuple[FrameTask, FrameTask, JointDamping]:
    t1 = FrameTask("tcp_pos", "tcp", [0, 1, 2], nv)
    t2 = FrameTask("elbow_xy", "elbow", [0, 1], nv)
    t3 = JointDamping(nv, 5.0)
    return t1, t2, t3


def test_strict_lower_tasks_do_not_accelerate_higher_tasks(
    model: RobotModel, rng: np.random.Generator
) -> None:
    t1, t2, t3 = three_tasks()
    solver = exact(AugmentedProjectorSolver, [t1, t2, t3])
    q, dq = random_state(model, rng)
    snap_q = (q, dq)
    t1.ddx = np.array([0.3, -0.2, 0.5])
    t2.ddx = np.array([0.1, 0.4])
    ref = None
    for damping in [0.0, 5.0, 80.0]:
        for ddx2 in ([0.1, 0.4], [-3.0, 2.0]):
            t3.damping = damping
            t2.ddx = np.array(ddx2)
            snap = model.update(*snap_q)
            tau = solver.solve(snap, 0.0, 1e-3, ZERO).tau.copy()
            a1 = task_acc(model, t1, q, dq, tau)
            a2 = task_acc(model, t2, q, dq, tau)
            np.testing.assert_allclose(a1, t1.ddx, atol=1e-9)
            # 3 + 2 rows < 7 joints and no conflict: task 2 is achieved exactly too.
            np.testing.assert_allclose(a2, t2.ddx, atol=1e-9)
            if ref is None:
                ref = a1
    # The projected torque of each level produces no acceleration in the levels above.
    snap = model.update(q, dq)
    solver.solve(snap, 0.0, 1e-3, ZERO)
    Mi = snap.M_inv
    J1 = snap.frame("tcp").J[:3]
    J2 = snap.frame("elbow").J[:2]
    N2, N3 = solver.projector(1), solver.projector(2)
    tau_any = rng.normal(0, 10, 7)
    assert np.abs(J1 @ Mi @ (N2 @ tau_any)).max() < 1e-9
    assert np.abs(J1 @ Mi @ (N3 @ tau_any)).max() < 1e-9
    assert np.abs(J2 @ Mi @ (N3 @ tau_any)).max() < 1e-9


def test_augmented_projectors_are_dynamically_consistent_and_idempotent(
    model: RobotModel, rng: np.random.Generator
) -> None:
    t1, t2, t3 = three_tasks()
    solver = exact(AugmentedProjectorSolver, [t1, t2, t3])
    for _ in range(3):
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        solver.solve(snap, 0.0, 1e-3, ZERO)
        Mi = snap.M_inv
        Jaug = np.vstack([snap.frame("tcp").J[:3], snap.frame("elbow").J[:2]])
        for i, Ja in [(1, Jaug[:3]), (2, Jaug)]:
            N = solver.projector(i)
            # Direct eq. 2.26-2.27: N = I - J_augᵀ J̄_augᵀ, J̄ = M⁻¹ Jᵀ Λ.
            Lam = np.linalg.inv(Ja @ Mi @ Ja.T)
            N_direct = np.eye(7) - Ja.T @ Lam @ Ja @ Mi
            np.testing.assert_allclose(N, N_direct, atol=1e-9)
            np.testing.assert_allclose(N @ N, N, atol=1e-9)  # idempotent
            np.testing.assert_allclose(Mi @ N, (Mi @ N).T, atol=1e-9)  # M⁻¹N = NᵀM⁻¹
            np.testing.assert_allclose(N @ Ja.T, 0.0, atol=1e-9)


def test_soft_and_strict_differ_as_expected(model: RobotModel, rng: np.random.Generator) -> None:
    """Soft: task 1 exact, task 2 only approximately (and disturbed by task 3); strict: exact."""
    t1, t2, t3 = three_tasks()
    strict = exact(AugmentedProjectorSolver, [t1, t2, t3])
    soft = exact(SuccessiveProjectorSolver, [t1, t2, t3])
    q, dq = random_state(model, rng)
    t1.ddx = np.array([0.3, -0.2, 0.5])
    t2.ddx = np.array([0.1, 0.4])
    out = {}
    for name, solver in [("strict", strict), ("soft", soft)]:
        for damping in (0.0, 50.0):
            t3.damping = damping
            snap = model.update(q, dq)
            tau = solver.solve(snap, 0.0, 1e-3, ZERO).tau.copy()
            out[name, damping] = (task_acc(model, t1, q, dq, tau), task_acc(model, t2, q, dq, tau))
    for key, (a1, _) in out.items():
        np.testing.assert_allclose(a1, t1.ddx, atol=1e-9, err_msg=str(key))
    for damping in (0.0, 50.0):
        np.testing.assert_allclose(out["strict", damping][1], t2.ddx, atol=1e-9)
        assert np.abs(out["soft", damping][1] - t2.ddx).max() > 1e-3
    # In the soft hierarchy the third task reaches into the second task's space.
    assert np.abs(out["soft", 0.0][1] - out["soft", 50.0][1]).max() > 1e-3
    assert np.abs(out["strict", 0.0][1] - out["strict", 50.0][1]).max() < 1e-9
    # The successive projector of level 3 is not idempotent, the augmented one is.
    N3s = soft.projector(2)
    assert np.abs(N3s @ N3s - N3s).max() > 1e-6


def test_soft_two_task_formula(model: RobotModel, rng: np.random.Generator) -> None:
    """Successive with two tasks: τ = τ₁ + (I - J₁ᵀ J̄₁ᵀ) τ₂ + g, each τᵢ computed alone."""
    t1 = FrameTask("tcp_pos", "tcp", [0, 1, 2], 7)
    t2 = JointDamping(7, 7.0)
    solver = exact(SuccessiveProjectorSolver, [t1, t2])
    q, dq = random_state(model, rng)
    t1.ddx = np.array([1.0, 0.0, -0.5])
    snap = model.update(q, dq)
    tau = solver.solve(snap, 0.0, 1e-3, ZERO).tau.copy()
    Mi, nu = snap.M_inv, snap.nu
    J, dJ = snap.frame("tcp").J[:3], snap.frame("tcp").dJdq[:3]
    Lam = np.linalg.inv(J @ Mi @ J.T)
    tau1 = J.T @ (Lam @ (t1.ddx - dJ) + Lam @ J @ Mi @ nu)
    tau2 = snap.M @ (-7.0 * dq) + nu
    N1 = np.eye(7) - J.T @ Lam @ J @ Mi
    np.testing.assert_allclose(tau, tau1 + N1 @ tau2 + snap.g, rtol=1e-10, atol=1e-9)


def test_rejects_mismatched_task(model: RobotModel) -> None:
    from service.errors import ShapeError, SolverError

    with pytest.raises(ShapeError, match="nv=6"):
        AugmentedProjectorSolver(7, [MatrixTask("m", np.ones((1, 6)))])
    with pytest.raises(SolverError, match="empty"):
        AugmentedProjectorSolver(7, [])


@pytest.mark.parametrize("cls", SOLVERS)
@pytest.mark.parametrize("stack", ["pos+damping", "pos+elbow+damping", "pose+posture"])
def test_joint_shortcut_equals_eigen_decomposition(
    model: RobotModel, rng: np.random.Generator, cls: type[ProjectorSolver], stack: str
) -> None:
    """The closed form for a last ``J = I`` task gives the thesis's eigen-decomposition result."""
    from solver_doubles import JointLimitBox, JointPosture

    def tasks() -> list[Task]:
        out: list[Task] = []
        if stack.startswith("pose"):
            out.append(FrameTask("tcp", "tcp", [0, 1, 2, 3, 4, 5], 7))
        else:
            out.append(FrameTask("tcp", "tcp", [0, 1, 2], 7))
        if "elbow" in stack:
            out.append(FrameTask("elbow", "elbow", [0, 1], 7))
        out.append(
            JointPosture(7, np.zeros(7), K=30.0, D=10.0) if "posture" in stack else JointDamping(7, 5.0)
        )
        return out

    ccls = AugmentedConfig if cls is AugmentedProjectorSolver else SuccessiveConfig
    limits = JointLimitBox(model.q_min + 0.3, model.q_max - 0.3, model.dq_max, np.full(7, 8.0))
    for constraints in ([], [limits]):
        fast_tasks, slow_tasks = tasks(), tasks()
        fast = cls(7, fast_tasks, constraints, config=ccls())
        slow = cls(7, slow_tasks, constraints, config=ccls(joint_shortcut=False))
        used = used_top = 0
        for _ in range(12):
            q, dq = random_state(model, rng)
            for ft, st in zip(fast_tasks, slow_tasks, strict=True):
                if isinstance(ft, FrameTask) and isinstance(st, FrameTask):
                    ft.ddx = st.ddx = rng.normal(0.0, 3.0, ft.dim)
            snap = model.update(q, dq)
            tau_ext = rng.normal(0.0, 0.5, 7) * np.array([4, 4, 2, 2, 0.3, 0.1, 0.05])
            a = fast.solve(snap, 0.0, 1e-3, tau_ext)
            ta, ia = a.tau.copy(), a.diag.iterations
            used += fast.shortcut_used
            used_top += fast.shortcut_used and ia > 0
            b = slow.solve(snap, 0.0, 1e-3, tau_ext)
            assert not slow.shortcut_used
            assert ia == b.diag.iterations
            np.testing.assert_allclose(ta, b.tau, rtol=1e-8, atol=1e-8)
        if not constraints:
            assert used >= 6  # the shortcut was taken
        elif stack == "pos+damping" and cls is AugmentedProjectorSolver:
            assert used_top >= 1  # ... also below a saturation task


def test_iwis_task_below_a_task_uses_the_rank_deficient_inertia(
    model: RobotModel, rng: np.random.Generator
) -> None:
    """An IWIS joint task below a Cartesian task: Λ̂ is singular (psd damping path); the
    higher task stays exact and the joint task's force is Λ̂ (ẍ_d - J̇q̇ - J a) + K e + D ė."""
    class IwisJoint(FrameTask):
        def compute(self, snap: Any, t: float) -> Any:
            self._J[:] = np.eye(7)
            self._dJdq[:] = 0.0
            self._ddx[:] = 0.0
            self._e[:] = 0.1 - snap.q
            self._de[:] = -snap.dq
            self._K[:] = 20.0
            self._D[:] = 0.7
            return self._terms

    t1 = FrameTask("tcp", "tcp", [0, 1, 2], 7)
    t1.ddx = np.array([0.5, -0.2, 0.1])
    t2 = IwisJoint("posture", "tcp", list(range(7)), 7, kind=ImpedanceKind.IWIS)
    solver = exact(AugmentedProjectorSolver, [t1, t2])
    q, dq = random_state(model, rng)
    snap = model.update(q, dq)
    tau = solver.solve(snap, 0.0, 1e-3, ZERO).tau.copy()
    assert not solver.levels[1].inv.regular
    np.testing.assert_allclose(task_acc(model, t1, q, dq, tau), t1.ddx, atol=1e-9)
    lv = solver.levels[1]
    D = psd_damping(lv.L, np.full(7, 20.0), np.full(7, 0.7), np.zeros((7, 7)))
    f = lv.L @ lv.r + np.full(7, 20.0) * (0.1 - q) + D @ (-dq)
    np.testing.assert_allclose(lv.f, f, atol=1e-9)
    N2 = solver.projector(1)
    np.testing.assert_allclose(tau - snap.g - solver.levels[0].Jh.T @ solver.levels[0].f, N2 @ f, atol=1e-8)
