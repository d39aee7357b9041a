"""Strict multi-QP hierarchy (eq. 2.42) with the constraints of eq. 4.13."""

from __future__ import annotations

import numpy as np
import pytest
from solver_doubles import FixedBox, FrameTask, JointDamping, random_state
from test_qp_reference import algorithm1, regular_state, set_commands, stack

from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers.augmented import AugmentedProjectorSolver
from service.solvers.qp_common import RegularizationConfig
from service.solvers.qp_strict import StrictQPConfig, StrictQPSolver
from service.tasks.base import Task

DT = 1e-3
ZERO = np.zeros(7)


def aba(model: RobotModel, snap: ModelSnapshot, tau: FloatArray) -> FloatArray:
    return model.forward_dynamics(np.array(snap.q), np.array(snap.dq), tau)


def frame_acc(snap: ModelSnapshot, task: FrameTask, ddq: FloatArray) -> FloatArray:
    fs = snap.frame(task.frame_name)
    out: FloatArray = fs.J[task.rows] @ ddq + fs.dJdq[task.rows]
    return out


@pytest.mark.parametrize("n_tasks", [1, 2, 3])
def test_reproduces_the_projector_task_accelerations(
    model: RobotModel, rng: np.random.Generator, n_tasks: int
) -> None:
    tasks = stack(n_tasks)
    strict = StrictQPSolver(7, tasks)
    aug = AugmentedProjectorSolver(7, tasks)
    for _ in range(20):
        set_commands(tasks, rng)
        snap = regular_state(model, rng, tasks)
        ddq_qp = aba(model, snap, strict.solve(snap, 0.0, DT, ZERO).tau)
        ddq_aug = aba(model, snap, aug.solve(snap, 0.0, DT, ZERO).tau)
        for t in tasks:
            if isinstance(t, FrameTask):
                np.testing.assert_allclose(frame_acc(snap, t, ddq_qp), frame_acc(snap, t, ddq_aug), atol=1e-6)
                np.testing.assert_allclose(frame_acc(snap, t, ddq_qp), t.ddx, atol=1e-6)
        np.testing.assert_allclose(strict.result.diag.scaling[: min(n_tasks, 2)], 1.0, atol=1e-6)


def test_joint_task_last_without_regularisation_is_algorithm_1(
    model: RobotModel, rng: np.random.Generator
) -> None:
    # The last level min ‖q̈ + D q̇‖² under the higher task equalities is Algorithm 1's least squares.
    tasks = stack(3)
    strict = StrictQPSolver(7, tasks, config=StrictQPConfig(regularization=RegularizationConfig(kind="none")))
    for _ in range(10):
        set_commands(tasks, rng)
        snap = regular_state(model, rng, tasks)
        ref, _ = algorithm1(snap, tasks)
        tau = strict.solve(snap, 0.0, DT, ZERO).tau
        assert np.linalg.norm(tau - ref) <= 1e-6 * np.linalg.norm(ref - snap.g)


@pytest.mark.parametrize("kind", ["ma", "md", "mt"])
def test_regularisation_level_matches_its_kkt_solution(
    model: RobotModel, rng: np.random.Generator, kind: str
) -> None:
    task = FrameTask("orientation", "tcp", [3, 4], 7)
    D = np.linspace(3.0, 9.0, 7)
    reg = RegularizationConfig(kind=kind, damping=list(D))
    strict = StrictQPSolver(7, [task], config=StrictQPConfig(regularization=reg))
    for _ in range(5):
        task.ddx = rng.normal(size=2)
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        fs = snap.frame("tcp")
        J, r = fs.J[3:5], task.ddx - fs.dJdq[3:5]
        M, h = np.asarray(snap.M), np.asarray(snap.nu) + np.asarray(snap.g)
        # KKT of min ½ q̈ᵀ P q̈ + cᵀ q̈ s.t. J q̈ = r.
        if kind == "ma":
            P, c = 2.0 * np.eye(7), np.zeros(7)
        elif kind == "md":
            P, c = 2.0 * np.eye(7), 2.0 * D * np.asarray(snap.dq)
        else:
            P, c = 2.0 * M @ M, 2.0 * M @ h
        K = np.block([[P, J.T], [J, np.zeros((2, 2))]])
        ref = np.linalg.solve(K, np.concatenate([-c, r]))[:7]
        res = strict.solve(snap, 0.0, DT, ZERO)
        # QP-MT's Hessian 2M² is ill-conditioned (ratio ~1e4): the wrist accelerations carry the
        # solver tolerance divided by its small eigenvalues.
        np.testing.assert_allclose(res.ddq, ref, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(res.tau, M @ ref + h, rtol=1e-6, atol=1e-5)


def test_conflicting_lower_task_cannot_disturb_the_higher(
    model: RobotModel, rng: np.random.Generator
) -> None:
    pos = FrameTask("position", "tcp", [0, 1, 2], 7)
    clash = FrameTask("clash", "tcp", [1, 2], 7)  # asks other values for rows of the first task
    strict = StrictQPSolver(7, [pos, clash, JointDamping(7)])
    for _ in range(5):
        pos.ddx = rng.normal(size=3)
        clash.ddx = pos.ddx[1:] + rng.normal(size=2)
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        ddq = aba(model, snap, strict.solve(snap, 0.0, DT, ZERO).tau)
        np.testing.assert_allclose(frame_acc(snap, pos, ddq), pos.ddx, atol=1e-6)
        assert strict.result.diag.scaling[1] < 0.999


@pytest.mark.parametrize("in_tasks", [False, True])
def test_limits_hold_with_external_torque(
    model: RobotModel, rng: np.random.Generator, in_tasks: bool
) -> None:
    rows = [1, 3]
    box = FixedBox("joints", np.eye(7)[rows], [-0.5, -0.5], [0.5, 0.5])
    tasks: list[Task] = [FrameTask("position", "tcp", [0, 1, 2], 7), JointDamping(7, 6.0)]
    cfg = StrictQPConfig(torque_max=150.0, external_torque_in_tasks=in_tasks)
    strict = StrictQPSolver(7, tasks, [box], config=cfg)
    active = 0
    for _ in range(10):
        set_commands(tasks, rng, scale=10.0)
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        tau_ext = 8.0 * rng.normal(size=7)
        res = strict.solve(snap, 0.0, DT, tau_ext)
        ddq = aba(model, snap, res.tau + tau_ext)
        np.testing.assert_allclose(res.ddq, ddq, atol=1e-8)
        assert (np.abs(ddq[rows]) <= 0.5 + 1e-6).all()
        assert (np.abs(res.tau) <= 150.0 + 1e-6).all()
        active += int(res.diag.active.sum())
        if in_tasks and not res.diag.active.any():
            t0 = tasks[0]
            assert isinstance(t0, FrameTask)
            np.testing.assert_allclose(frame_acc(snap, t0, ddq), t0.ddx, atol=1e-6)
    assert active > 0


def test_a_failing_lower_level_keeps_the_level_above(model: RobotModel, rng: np.random.Generator) -> None:
    from service.errors import SolverError

    tasks = stack(2)
    set_commands(tasks, rng)
    strict = StrictQPSolver(7, tasks)
    snap = regular_state(model, rng, tasks)

    def fail() -> FloatArray:
        raise SolverError("degenerate")

    strict.levels[2].solve = fail  # type: ignore[method-assign]
    res = strict.solve(snap, 0.0, DT, ZERO)
    assert strict.degenerate_levels == 1
    np.testing.assert_allclose(res.ddq, strict.levels[1].x, atol=1e-12)  # level 2's solution stands
    strict.levels[0].solve = fail  # type: ignore[method-assign]
    with pytest.raises(SolverError, match="degenerate"):
        strict.solve(snap, 0.0, DT, ZERO)
