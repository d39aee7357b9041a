"""Joint posture and joint damping tasks, and the task factory."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError
from task_helpers import random_state

from service.errors import ConfigError
from service.model.robot_model import RobotModel
from service.tasks import ImpedanceKind
from service.tasks.factory import TaskConfig, build_task, build_tasks
from service.tasks.joint_damping import JointDampingTask
from service.tasks.joint_posture import JointPostureTask

ADAPTER = TypeAdapter(list[TaskConfig])


def test_posture_from_degrees_and_osc_law(model: RobotModel) -> None:
    cfgs = ADAPTER.validate_python(
        [
            {
                "kind": "joint_posture",
                "target": {"deg": [10, 20, 30, -40, 50, 60, 70]},
                "stiffness": 25.0,
                "damping_ratio": 0.5,
            }
        ]
    )
    task = build_task(cfgs[0], model)
    assert isinstance(task, JointPostureTask)
    rng = np.random.default_rng(1)
    q, dq = random_state(model, rng)
    snap = model.update(q, dq)
    task.reset(snap, 0.0)
    terms = task.compute(snap, 0.0)
    q_d = np.radians([10, 20, 30, -40, 50, 60, 70])
    np.testing.assert_allclose(terms.J, np.eye(7))
    np.testing.assert_array_equal(terms.dJdq, np.zeros(7))
    np.testing.assert_allclose(terms.error, q_d - q, atol=1e-15)
    np.testing.assert_allclose(terms.derror, -dq)
    # unit-mass: D = 2 ξ √K = 2·0.5·5
    np.testing.assert_allclose(terms.damping, np.full(7, 5.0))
    np.testing.assert_allclose(terms.ddx, 25.0 * (q_d - q) + 5.0 * (0.0 - dq), atol=1e-12)


def test_posture_holds_initial_posture(model: RobotModel) -> None:
    data = [{"kind": "joint_posture", "stiffness": [1, 2, 3, 4, 5, 6, 7]}]
    cfg = ADAPTER.validate_python(data)[0]
    task = build_task(cfg, model)
    rng = np.random.default_rng(2)
    q0, _ = random_state(model, rng)
    snap = model.update(q0, np.zeros(7))
    task.reset(snap, 0.0)
    q1 = q0 + 0.1
    terms = task.compute(model.update(q1, np.zeros(7)), 0.01)
    np.testing.assert_allclose(terms.error, -0.1 * np.ones(7), atol=1e-12)
    np.testing.assert_allclose(terms.ddx, -0.1 * np.arange(1, 8), atol=1e-12)


def test_posture_iwis_passes_physical_gains(model: RobotModel) -> None:
    cfg = ADAPTER.validate_python(
        [{"kind": "joint_posture", "impedance": "iwis", "stiffness": 50, "damping_ratio": 0.7}]
    )[0]
    task = build_task(cfg, model)
    assert task.kind is ImpedanceKind.IWIS
    terms = task.compute(model.update(np.zeros(7), np.ones(7)), 0.0)
    np.testing.assert_allclose(terms.stiffness, 50.0)
    np.testing.assert_allclose(terms.damping, 0.7)
    np.testing.assert_array_equal(terms.ddx, np.zeros(7))


def test_joint_damping(model: RobotModel) -> None:
    task = build_task(ADAPTER.validate_python([{"kind": "joint_damping", "damping": 10}])[0], model)
    assert isinstance(task, JointDampingTask)
    dq = np.linspace(-1, 1, 7)
    terms = task.compute(model.update(np.zeros(7), dq), 0.0)
    np.testing.assert_allclose(terms.ddx, -10.0 * dq)
    np.testing.assert_allclose(terms.J, np.eye(7))


def test_config_errors(model: RobotModel) -> None:
    with pytest.raises(ValidationError, match=r"unknown|extra"):
        ADAPTER.validate_python([{"kind": "joint_damping", "dampin": 1}])
    with pytest.raises(ValidationError):
        ADAPTER.validate_python([{"kind": "no_such_task"}])
    with pytest.raises(ValidationError, match="damping"):
        ADAPTER.validate_python([{"kind": "joint_posture", "impedance": "iwis", "damping": 3}])
    with pytest.raises(ValidationError, match=">= 0"):
        ADAPTER.validate_python([{"kind": "joint_damping", "damping": -1}])
    bad = ADAPTER.validate_python([{"kind": "joint_posture", "target": [0.0] * 6}])[0]
    with pytest.raises(ConfigError, match="expected 7 values, got 6"):
        build_task(bad, model)
    bad = ADAPTER.validate_python([{"kind": "joint_damping", "damping": [1.0, 2.0]}])[0]
    with pytest.raises(ConfigError, match="expected a scalar or 7 values"):
        build_task(bad, model)
    two = ADAPTER.validate_python([{"kind": "joint_damping"}, {"kind": "joint_damping"}])
    with pytest.raises(ConfigError, match="duplicate"):
        build_tasks(two, model)
    assert two[0].damping == 10.0
