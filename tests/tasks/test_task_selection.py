"""Selected rows of position and orientation tasks: every subset, and a second model's snapshot."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import TypeAdapter
from task_helpers import random_state

from service.config.robot import RobotConfig
from service.model.robot_model import RobotModel
from service.tasks.factory import TaskConfig, build_task
from service.tasks.quaternion import orientation_error, quat_from_matrix

ADAPTER: TypeAdapter[TaskConfig] = TypeAdapter(TaskConfig)
SUBSETS = [["x"], ["y"], ["z"], ["x", "y"], ["y", "z"], ["x", "z"], ["x", "y", "z"], ["z", "x"]]


@pytest.mark.parametrize("coords", SUBSETS)
def test_position_terms_are_the_selected_rows(
    model: RobotModel, robot_cfg: RobotConfig, coords: list[str]
) -> None:
    """J, J̇q̇, e = x_d - x, ė = ẋ_d - ẋ are the frame's rows in the configured order; the task
    follows the snapshot it is given (a new model's frame state, as after a rebuild)."""
    rows = ["xyz".index(c) for c in coords]
    task = build_task(ADAPTER.validate_python({
        "kind": "cartesian_position", "frame": "tcp", "coordinates": coords, "stiffness": 100.0,
        "reference": {"kind": "circle", "radius": 0.1, "plane": "xz", "angular_speed": 1.0},
    }), model)
    rng = np.random.default_rng(3)
    other = RobotModel(robot_cfg)
    for m in (model, other, model):
        q, dq = random_state(model, rng)
        snap = m.update(q, dq)
        terms = task.compute(snap, 0.7)
        fs = snap.frame("tcp")
        ref = task.reference
        np.testing.assert_array_equal(terms.J, fs.J[rows])
        np.testing.assert_array_equal(terms.dJdq, fs.dJdq[rows])
        np.testing.assert_allclose(terms.error, ref.x[rows] - fs.p[rows], atol=1e-15)
        np.testing.assert_allclose(terms.derror, ref.dx[rows] - fs.v[rows], atol=1e-15)
        expected = ref.ddx[rows] + terms.stiffness * terms.error + terms.damping * terms.derror
        np.testing.assert_allclose(terms.ddx, expected, atol=1e-12)


@pytest.mark.parametrize("axes", SUBSETS)
def test_orientation_terms_are_the_selected_rows(
    model: RobotModel, robot_cfg: RobotConfig, axes: list[str]
) -> None:
    rows = ["xyz".index(c) for c in axes]
    task = build_task(ADAPTER.validate_python({"kind": "orientation", "frame": "tcp", "axes": axes}), model)
    rng = np.random.default_rng(4)
    other = RobotModel(robot_cfg)
    q0, _ = random_state(model, rng)
    task.reset(model.update(q0, np.zeros(7)), 0.0)  # holds the orientation at q0
    q_d = quat_from_matrix(model.update(q0, np.zeros(7)).frame("tcp").R)
    for m in (model, other, model):
        q, dq = random_state(model, rng)
        snap = m.update(q, dq)
        terms = task.compute(snap, 0.0)
        fs = snap.frame("tcp")
        err = orientation_error(q_d, quat_from_matrix(fs.R))
        np.testing.assert_array_equal(terms.J, fs.J[[3 + r for r in rows]])
        np.testing.assert_array_equal(terms.dJdq, fs.dJdq[[3 + r for r in rows]])
        np.testing.assert_allclose(terms.error, err[rows], atol=1e-12)
        np.testing.assert_allclose(terms.derror, -fs.v[[3 + r for r in rows]], atol=1e-15)
