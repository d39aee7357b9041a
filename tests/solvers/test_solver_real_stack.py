"""The projector solvers with the project's real tasks and constraints (built from configs)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pydantic import TypeAdapter

from service.constraints.factory import ConstraintConfig, build_constraint
from service.model.robot_model import RobotModel
from service.solvers.augmented import AugmentedProjectorSolver
from service.solvers.factory import SolverConfig, build_solver
from service.solvers.projector import ProjectorSolver
from service.solvers.successive import SuccessiveProjectorSolver
from service.tasks.base import Task
from service.tasks.factory import TaskConfig, build_task

DT = 1e-3
FLOOR = 0.42


def real_stack(model: RobotModel, kind: str) -> tuple[list[Task], ProjectorSolver, list[Any]]:
    tasks_cfg = TypeAdapter(list[TaskConfig]).validate_python(
        [
            {
                "kind": "cartesian_position",
                "name": "tcp",
                "frame": "tcp",
                "stiffness": 100.0,
                "reference": {"kind": "goal", "position": [0.55, 0.15, 0.3], "max_speed": 0.3},
            },
            {"kind": "joint_damping", "damping": 10.0},
        ]
    )
    cons_cfg = TypeAdapter(list[ConstraintConfig]).validate_python(
        [
            {"kind": "joint_limits", "position_margin": {"deg": 5}, "acceleration_max": [15.0] * 7},
            {
                "kind": "cartesian_wall",
                "name": "floor",
                "frame": "tcp",
                "axis": "z",
                "min": FLOOR,
                "acceleration_max": 5.0,
                "velocity_max": 1.0,
            },
        ]
    )
    tasks = [build_task(c, model) for c in tasks_cfg]
    cons = [build_constraint(c, model) for c in cons_cfg]
    solver = build_solver(TypeAdapter(SolverConfig).validate_python({"kind": kind}), 7, tasks, cons)
    assert isinstance(solver, ProjectorSolver)
    return tasks, solver, cons


@pytest.mark.parametrize("kind", ["augmented", "successive"])
def test_closed_loop_with_push_keeps_every_box(model: RobotModel, kind: str) -> None:
    """The tcp is pulled through a floor and pushed by a person: every cycle's ABA acceleration
    (with the external torque) stays in every row's box, and the floor and joint limits hold."""
    tasks, solver, cons = real_stack(model, kind)
    assert isinstance(solver, AugmentedProjectorSolver | SuccessiveProjectorSolver)
    q = np.array([0.3, 0.6, -0.2, -1.3, 0.2, 0.9, 0.1])
    dq = np.zeros(7)
    snap = model.update(q, dq)
    for t in tasks:
        t.reset(snap, 0.0)
    push = np.array([6.0, -8.0, 3.0, 4.0, 0.3, 0.1, 0.02])
    worst, saturated, z_min = -np.inf, 0, np.inf
    for i in range(1200):
        tau_ext = push if 300 <= i < 700 else np.zeros(7)
        snap = model.update(q, dq, i * DT)
        res = solver.solve(snap, i * DT, DT, tau_ext)
        assert np.all(np.isfinite(res.tau))
        assert not res.diag.stopped, res.diag.events
        saturated += res.diag.iterations > 0
        ddq = model.forward_dynamics(q, dq, res.tau + tau_ext)
        np.testing.assert_allclose(res.ddq, ddq, atol=1e-7)
        for c in cons:  # boxes of this state, recomputed (rows are views: read them now)
            rows = c.compute(snap, DT)
            ddc = rows.J @ ddq + rows.dJdq
            scale = 1.0 + np.abs(np.nan_to_num(rows.ddc_max, posinf=0.0, neginf=0.0))
            worst = max(
                worst,
                float(np.max((ddc - rows.ddc_max) / scale)),
                float(np.max((rows.ddc_min - ddc) / scale)),
            )
        q = q + DT * dq + 0.5 * DT**2 * ddq
        dq = dq + DT * ddq
        z_min = min(z_min, float(model.update(q, dq).frame("tcp").p[2]))
    assert worst <= 1e-7
    assert saturated > 100  # the floor (and the push) were felt
    # The solver holds every box exactly (above). The floor itself is crossed by a few µm when
    # the braking curve is met at full deceleration, and then by up to 0.08 mm (successive) under
    # the shaping's gentle past-limit return law (c̈_min ≈ 2 ω |ċ|), a property of the boxes.
    assert z_min >= FLOOR - 2e-4
    margin = np.radians(5.0)
    assert np.all(q >= model.q_min + margin - 1e-6) and np.all(q <= model.q_max - margin + 1e-6)


def test_real_cartesian_task_realises_its_command_through_aba(model: RobotModel) -> None:
    tasks, _, _ = real_stack(model, "augmented")
    solver = AugmentedProjectorSolver(7, tasks[:1])
    q = np.array([0.3, 0.6, -0.2, -1.3, 0.2, 0.9, 0.1])
    dq = np.array([0.1, -0.2, 0.3, 0.1, -0.1, 0.2, 0.0])
    snap = model.update(q, dq)
    tasks[0].reset(snap, 0.0)
    snap = model.update(q, dq, 0.01)
    res = solver.solve(snap, 0.01, DT, np.zeros(7))
    terms = tasks[0].compute(snap, 0.01)
    J, dJdq, ddx = terms.J.copy(), terms.dJdq.copy(), terms.ddx.copy()
    ddq = model.forward_dynamics(q, dq, res.tau)
    np.testing.assert_allclose(J @ ddq + dJdq, ddx, atol=1e-8)
    assert np.abs(ddx).max() > 0.1
