"""Task Jacobians and J̇q̇ against finite differences on random iiwa14 configurations."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import TypeAdapter
from task_helpers import random_state

from service.model.robot_model import RobotModel
from service.tasks.cartesian_position import CartesianPositionTask
from service.tasks.factory import TaskConfig, build_task
from service.tasks.orientation import OrientationTask
from service.tasks.quaternion import orientation_error, quat_from_matrix, quat_log, quat_multiply

ADAPTER: TypeAdapter[TaskConfig] = TypeAdapter(TaskConfig)
H = 1e-6
N_CONFIGS = 6


def _position_task(model: RobotModel, frame: str, coords: list[str]) -> CartesianPositionTask:
    cfg = ADAPTER.validate_python(
        {"kind": "cartesian_position", "frame": frame, "coordinates": coords, "stiffness": 100}
    )
    task = build_task(cfg, model)
    assert isinstance(task, CartesianPositionTask)
    return task


def _orientation_task(model: RobotModel, frame: str, axes: list[str]) -> OrientationTask:
    cfg = ADAPTER.validate_python({"kind": "orientation", "frame": frame, "axes": axes})
    task = build_task(cfg, model)
    assert isinstance(task, OrientationTask)
    return task


@pytest.mark.parametrize(
    ("frame", "coords"),
    [("tcp", ["x", "y", "z"]), ("elbow", ["z"]), ("flange", ["x", "z"]), ("iiwa_link_5", ["y"])],
)
def test_position_jacobian_and_dJdq(model: RobotModel, frame: str, coords: list[str]) -> None:
    task = _position_task(model, frame, coords)
    rows = ["xyz".index(c) for c in coords]
    rng = np.random.default_rng(10)
    worst_J = worst_a = 0.0
    for _ in range(N_CONFIGS):
        q, dq = random_state(model, rng)
        terms = task.compute(model.update(q, dq), 0.0)
        J, dJdq = terms.J.copy(), terms.dJdq.copy()
        assert J.shape == (len(rows), 7)
        fd = np.zeros_like(J)
        for j in range(7):
            step = np.zeros(7)
            step[j] = H
            p_plus = model.update(q + step, dq).frame(frame).p[rows].copy()
            p_minus = model.update(q - step, dq).frame(frame).p[rows].copy()
            fd[:, j] = (p_plus - p_minus) / (2 * H)
        # J̇ q̇ = d/dt (J q̇) at q̈ = 0: central difference along q̇.
        Jp = model.update(q + H * dq, dq).frame(frame).J[rows, :].copy()
        Jm = model.update(q - H * dq, dq).frame(frame).J[rows, :].copy()
        fd_a = (Jp - Jm) @ dq / (2 * H)
        worst_J = max(worst_J, float(np.abs(J - fd).max()))
        worst_a = max(worst_a, float(np.abs(dJdq - fd_a).max()))
    print(f"position {frame} {coords}: max |J - FD| = {worst_J:.2e}, |J̇q̇ - FD| = {worst_a:.2e}")
    assert worst_J < 1e-7
    assert worst_a < 1e-6


def _rel_rotvec(model: RobotModel, frame: str, qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """log(quat(R(qa)) ⊗ conj(quat(R(qb)))) in world axes."""
    Ra = model.update(qa, np.zeros(7)).frame(frame).R.copy()
    Rb = model.update(qb, np.zeros(7)).frame(frame).R.copy()
    qa_, qb_ = quat_from_matrix(Ra), quat_from_matrix(Rb)
    qb_[1:] *= -1.0
    return quat_log(quat_multiply(qa_, qb_))


@pytest.mark.parametrize(("frame", "axes"), [("tcp", ["x", "y", "z"]), ("flange", ["x", "y"])])
def test_orientation_jacobian_and_dJdq(model: RobotModel, frame: str, axes: list[str]) -> None:
    task = _orientation_task(model, frame, axes)
    rows = ["xyz".index(a) for a in axes]
    rng = np.random.default_rng(11)
    worst_J = worst_a = worst_e = 0.0
    for _ in range(N_CONFIGS):
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        task.reset(snap, 0.0)  # hold: q_d = current orientation
        terms = task.compute(snap, 0.0)
        J, dJdq = terms.J.copy(), terms.dJdq.copy()
        np.testing.assert_allclose(terms.error, 0.0, atol=1e-12)
        fd = np.zeros((3, 7))
        for j in range(7):
            step = np.zeros(7)
            step[j] = H
            fd[:, j] = _rel_rotvec(model, frame, q + step, q - step) / (2 * H)
        worst_J = max(worst_J, float(np.abs(J - fd[rows]).max()))
        # Angular J̇q̇ = d/dt(J_ang q̇) at q̈ = 0.
        Jp = model.update(q + H * dq, dq).frame(frame).J[3:, :].copy()
        Jm = model.update(q - H * dq, dq).frame(frame).J[3:, :].copy()
        fd_a = (Jp - Jm) @ dq / (2 * H)
        worst_a = max(worst_a, float(np.abs(dJdq - fd_a[rows]).max()))
        # The task error moves opposite to the frame: e(q + hδ) ≈ -h J δ.
        delta = rng.normal(size=7)
        terms = task.compute(model.update(q + 1e-5 * delta, dq), 0.0)
        worst_e = max(worst_e, float(np.abs(terms.error + 1e-5 * (J @ delta)).max()))
    print(
        f"orientation {frame} {axes}: max |J - FD| = {worst_J:.2e}, "
        f"|J̇q̇ - FD| = {worst_a:.2e}, |e + hJδ| = {worst_e:.2e}"
    )
    assert worst_J < 1e-7
    assert worst_a < 1e-6
    assert worst_e < 1e-9


def test_orientation_error_matches_quaternion_definition(model: RobotModel) -> None:
    task = _orientation_task(model, "tcp", ["x", "y", "z"])
    rng = np.random.default_rng(12)
    q0, _ = random_state(model, rng)
    task.reset(model.update(q0, np.zeros(7)), 0.0)
    q1, dq1 = random_state(model, rng)
    terms = task.compute(model.update(q1, dq1), 0.0)
    R1 = model.snapshot.frame("tcp").R
    expected = orientation_error(task.q_d, quat_from_matrix(R1))
    np.testing.assert_allclose(terms.error, expected, atol=1e-14)
    np.testing.assert_allclose(terms.derror, -model.snapshot.frame("tcp").v[3:], atol=1e-14)
