"""Conflicting constraint boxes in closed loop: the strict QP on the benchmark's fence (issue 9).

A tcp circle (OSC, K = 400) on the iiwa with the joint limits (5° margin) and one-row Cartesian
slabs (a floor and a side wall on the tcp, five fence slabs on the elbow and links 3, 5, 6, 7),
integrated with pinocchio's ABA at 1 kHz: after about 2.4 s the null-space motion runs into
several joint rows and fence rows at once, and for a couple of hundred cycles no acceleration
meets every box (a linear program finds a violation of up to 0.02 m/s²). Without the repair
each of those cycles failed (``PROXQP_MAX_ITER_REACHED``); with it every cycle is solved, the
joint rows (hard) hold to the solver's tolerance in every cycle and the joint positions stay
inside their limits.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import TypeAdapter
from solver_doubles import ROBOT_YAML

from service.config.robot import load_robot_config
from service.constraints.factory import ConstraintConfig, build_constraint
from service.errors import SolverError
from service.model.robot_model import RobotModel
from service.solvers.qp_strict import StrictQPConfig, StrictQPSolver
from service.tasks.factory import TaskConfig, build_task

Q0 = np.array([0.3, 0.6, -0.2, -1.3, 0.2, 0.9, 0.1])
DT = 1e-3
MARGIN = math.radians(5.0)
FENCE = ("elbow", "iiwa_link_3", "iiwa_link_5", "iiwa_link_6", "iiwa_link_7")


def build(repair: bool) -> tuple[RobotModel, StrictQPSolver]:
    model = RobotModel(load_robot_config(ROBOT_YAML))
    p0 = np.array(model.update(Q0, np.zeros(7)).frame("tcp").p)
    walls: list[dict[str, Any]] = [
        {"kind": "cartesian_wall", "name": "floor", "frame": "tcp", "axis": "z", "min": float(p0[2]) - 0.08},
        {"kind": "cartesian_wall", "name": "side", "frame": "tcp", "axis": "y", "max": float(p0[1]) + 0.04},
    ]
    for k, frame in enumerate(FENCE):
        model.track_frame(frame)
        fs = model.update(Q0, np.zeros(7)).frame(frame)
        c0 = float((np.asarray(fs.R) @ np.array([0.0, 0.0, 0.05]) + np.asarray(fs.p))[0])
        d = 0.15 + 0.2 * k / 21.0
        walls.append(
            {
                "kind": "cartesian_wall",
                "name": f"fence{k}",
                "frame": frame,
                "point": [0.0, 0.0, 0.05],
                "axis": "x",
                "min": c0 - d,
                "max": c0 + d,
            }
        )
    for w in walls:
        w.update(acceleration_max=2.0, velocity_max=1.0)
    cons_cfg = [{"kind": "joint_limits", "position_margin": MARGIN}, *walls]
    tcp = {
        "kind": "cartesian_position",
        "name": "tcp",
        "frame": "tcp",
        "stiffness": 400.0,
        "reference": {"kind": "circle", "radius": 0.12, "plane": "xz", "angular_speed": 1.0},
    }
    tasks = [build_task(c, model) for c in TypeAdapter(list[TaskConfig]).validate_python([tcp])]
    cons = [build_constraint(c, model) for c in TypeAdapter(list[ConstraintConfig]).validate_python(cons_cfg)]
    cfg = StrictQPConfig.model_validate(
        {"torque_max": [float(t) for t in model.tau_max], "repair": {"enabled": repair}}
    )
    solver = StrictQPSolver(7, tasks, cons, config=cfg)
    snap = model.update(Q0, np.zeros(7), 0.0)
    for task in tasks:
        task.reset(snap, 0.0)
    return model, solver


def run(repair: bool, cycles: int) -> tuple[int, StrictQPSolver, float, float]:
    """Closed loop; failures brake as the controller does. Returns failures, solver, worst
    joint-row violation of the command [rad/s²], worst joint position beyond its limit [rad]."""
    model, solver = build(repair)
    q, dq = Q0.copy(), np.zeros(7)
    failures = 0
    worst_row = worst_q = 0.0
    hard = np.arange(7)  # the joint-limit rows come first
    for k in range(cycles):
        snap = model.update(q, dq, k * DT)
        try:
            tau = solver.solve(snap, k * DT, DT, np.zeros(7)).tau
            rows = solver.rows
            v = rows.J[hard] @ solver.ddq_tau
            worst_row = max(worst_row, float(np.max(rows.lo[hard] - v)), float(np.max(v - rows.hi[hard])))
        except SolverError:
            failures += 1
            tau = np.asarray(snap.g) - np.asarray(snap.M) @ (10.0 * dq)
        ddq = model.forward_dynamics(q, dq, tau)
        q = q + DT * dq + 0.5 * DT**2 * ddq
        dq = dq + DT * ddq
        worst_q = max(worst_q, float(np.max(q - model.q_max)), float(np.max(model.q_min - q)))
    return failures, solver, worst_row, worst_q


def test_conflicting_fence_and_joint_rows_are_solved_every_cycle() -> None:
    failures, solver, worst_row, worst_q = run(True, 3300)
    print(f"repaired cycles {solver.repaired_cycles}, worst joint-row violation {worst_row:.2e} rad/s²")
    assert failures == 0
    assert solver.repaired_cycles > 50  # the conflict was met
    assert worst_row <= 1e-6
    assert worst_q <= 0.0
    # The same run without the repair fails in the conflict.
    failures_off, _, _, _ = run(False, 3300)
    print(f"without the repair: {failures_off} failed cycles")
    assert failures_off > 50
