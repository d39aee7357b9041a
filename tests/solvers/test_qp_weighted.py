"""Weighted soft QP hierarchy (eq. 2.41) with the constraints of eq. 4.13."""

from __future__ import annotations

import numpy as np
import pytest
from solver_doubles import FixedBox, FrameTask, JointDamping, random_state
from test_qp_reference import regular_state, set_commands, stack

from service.errors import ConfigError
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers.qp_common import RegularizationConfig
from service.solvers.qp_strict import StrictQPSolver
from service.solvers.qp_weighted import WeightedQPConfig, WeightedQPSolver
from service.tasks.base import Task

DT = 1e-3
ZERO = np.zeros(7)


def aba(model: RobotModel, snap: ModelSnapshot, tau: FloatArray) -> FloatArray:
    return model.forward_dynamics(np.array(snap.q), np.array(snap.dq), tau)


def frame_acc(snap: ModelSnapshot, task: FrameTask, ddq: FloatArray) -> FloatArray:
    fs = snap.frame(task.frame_name)
    out: FloatArray = fs.J[task.rows] @ ddq + fs.dJdq[task.rows]
    return out


def test_single_task_with_acceleration_regularisation_is_the_tikhonov_solution(
    model: RobotModel, rng: np.random.Generator
) -> None:
    task = FrameTask("position", "tcp", [0, 1, 2], 7)
    wr = 1e-3
    qp = WeightedQPSolver(
        7, [task], config=WeightedQPConfig(regularization=RegularizationConfig(kind="ma", weight=wr))
    )
    for _ in range(5):
        task.ddx = rng.normal(size=3)
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        fs = snap.frame("tcp")
        J, r = fs.J[:3], task.ddx - fs.dJdq[:3]
        ref = np.linalg.solve(J.T @ J + wr * np.eye(7), J.T @ r)
        res = qp.solve(snap, 0.0, DT, ZERO)
        np.testing.assert_allclose(res.ddq, ref, atol=1e-6)
        s_ref = (J @ ref - r + task.ddx) @ task.ddx / (task.ddx @ task.ddx)
        assert res.diag.scaling[0] == pytest.approx(s_ref, abs=1e-6)
        assert 0.9 < res.diag.scaling[0] < 1.0


def test_conflicting_tasks_meet_at_the_weighted_mean(model: RobotModel, rng: np.random.Generator) -> None:
    a = FrameTask("a", "tcp", [0, 1, 2], 7)
    b = FrameTask("b", "tcp", [0, 1, 2], 7)
    w = np.array([1.0, 0.25])
    wr = 1e-4
    cfg = WeightedQPConfig(weights=list(w), regularization=RegularizationConfig(kind="ma", weight=wr))
    qp = WeightedQPSolver(7, [a, b], config=cfg)
    for _ in range(5):
        a.ddx, b.ddx = rng.normal(size=3), rng.normal(size=3)
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        fs = snap.frame("tcp")
        J, d = fs.J[:3], fs.dJdq[:3]
        ref = np.linalg.solve(
            w.sum() * J.T @ J + wr * np.eye(7), J.T @ (w[0] * (a.ddx - d) + w[1] * (b.ddx - d))
        )
        res = qp.solve(snap, 0.0, DT, ZERO)
        np.testing.assert_allclose(res.ddq, ref, atol=1e-6)
        mean = (w[0] * a.ddx + w[1] * b.ddx) / w.sum()
        np.testing.assert_allclose(frame_acc(snap, a, res.ddq), mean, atol=1e-2 * (1.0 + np.abs(mean).max()))


def test_a_larger_weight_ratio_approaches_the_strict_hierarchy(
    model: RobotModel, rng: np.random.Generator
) -> None:
    pos = FrameTask("position", "tcp", [0, 1, 2], 7)
    clash = FrameTask("clash", "tcp", [1, 2], 7)
    tasks: list[Task] = [pos, clash, JointDamping(7)]
    set_commands(tasks, rng)
    clash.ddx = pos.ddx[1:] + 1.0
    snap = regular_state(model, rng, [pos])
    strict = StrictQPSolver(7, tasks)
    ddq_strict = aba(model, snap, strict.solve(snap, 0.0, DT, ZERO).tau)
    errors = []
    for ratio in (10.0, 100.0, 1000.0):
        cfg = WeightedQPConfig(weight_ratio=ratio, regularization=RegularizationConfig(kind="none"))
        qp = WeightedQPSolver(7, tasks, config=cfg)
        ddq = aba(model, snap, qp.solve(snap, 0.0, DT, ZERO).tau)
        errors.append(np.linalg.norm(frame_acc(snap, pos, ddq) - frame_acc(snap, pos, ddq_strict)))
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 2e-3


def test_weights_must_match_the_task_count() -> None:
    with pytest.raises(ConfigError, match="expected 2 values"):
        WeightedQPSolver(7, stack(2), config=WeightedQPConfig(weights=[1.0]))
    with pytest.raises(ValueError, match="weight must be finite"):
        WeightedQPConfig(weights=[1.0, -1.0])


@pytest.mark.parametrize("kind", ["mt", "md", "ma"])
def test_limits_hold_with_external_torque(model: RobotModel, rng: np.random.Generator, kind: str) -> None:
    rows = [2, 4]
    box = FixedBox("joints", np.eye(7)[rows], [-0.5, -0.5], [0.5, 0.5])
    tasks = stack(2)
    cfg = WeightedQPConfig(
        torque_max=60.0,
        external_torque_in_tasks=True,
        regularization=RegularizationConfig(kind=kind),
    )
    qp = WeightedQPSolver(7, tasks, [box], config=cfg)
    active = 0
    for _ in range(10):
        set_commands(tasks, rng, scale=10.0)
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        tau_ext = 8.0 * rng.normal(size=7)
        res = qp.solve(snap, 0.0, DT, tau_ext)
        ddq = aba(model, snap, res.tau + tau_ext)
        assert (np.abs(ddq[rows]) <= 0.5 + 1e-6).all()
        assert (np.abs(res.tau) <= 60.0 + 1e-6).all()
        active += int(res.diag.active.sum()) + int(qp.torque_active.sum())
    assert active > 0
