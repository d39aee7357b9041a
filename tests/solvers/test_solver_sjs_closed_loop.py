"""SJS in closed loop with the MuJoCo robot: joint limits with their acceleration rows always
active, a tcp floor, a push on the wrist (augmented projectors).

This stack used to stop at t ≈ 2.7 s with "saturated rows lose rank": five joint rows and the
floor were saturated, and the floor row lies in the span of the five pitch-joint rows (joint 1
turns about the vertical and the tcp lies on joint 7's axis, so neither moves the tcp in z). The
boxes of that cycle are feasible (a linear program finds a q̈ inside all of them): the greedy
saturation order had held a row at a bound it did not need. The loop now exchanges such rows
(see `service.solvers.sjs`) and stops only on a genuine conflict. That case arises with the
greedy saturation order (largest violation first), which this test pins to keep the exchange
path exercised; with the default hysteretic order (`SaturationConfig.order`) the same run must
keep the same bounds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drivers.fri.protocol import SessionState
from drivers.mujoco_fri import MujocoFriRobot
from service.config.robot import load_robot_config
from service.config.scenario import ScenarioConfig
from service.control.build import build_controller
from service.solvers.projector import ProjectorSolver

ROOT = Path(__file__).resolve().parents[2]
FLOOR = 0.42
DURATION = 3.2  # [s]; the old loop stopped at 2.72 s


def scenario(order: str = "greedy") -> ScenarioConfig:
    return ScenarioConfig.model_validate({
        "name": "sjs_wrist_push_floor",
        "robot": str(ROOT / "configs/robots/iiwa14/robot.yaml"),
        "duration": DURATION,
        "initial": {"q": {"deg": [0, 30, 0, -80, 0, 60, 0]}},
        "sim": {
            "control_period": 0.001,
            "physics_dt": 0.0005,
            "wrenches": [{"name": "push", "body": "iiwa_link_6", "force": [15.0, 10.0, -40.0],
                          "t0": 1.0, "t1": 2.5, "ramp": 0.1}],
        },
        "controller": {
            "solver": {"kind": "augmented", "saturation": {"order": order}},
            "tasks": [
                {"kind": "cartesian_position", "name": "tcp", "frame": "tcp", "stiffness": 400.0,
                 "reference": {"kind": "circle", "radius": 0.1, "plane": "xz",
                               "angular_speed": 1.5, "ramp_time": 0.5}},
                {"kind": "joint_damping", "damping": 5.0},
            ],
            "constraints": [
                {"kind": "joint_limits", "position_margin": {"deg": 5}, "acceleration_max": [10.0] * 7},
                {"kind": "cartesian_wall", "name": "floor", "frame": "tcp", "axis": "z", "min": FLOOR,
                 "acceleration_max": 5.0, "velocity_max": 0.5},
            ],
        },
    })


@pytest.mark.parametrize("order", ["greedy", "hysteretic"])
def test_wrist_push_on_a_floor_does_not_stop_and_keeps_every_box(order: str) -> None:
    cfg = scenario(order)
    rc = load_robot_config(cfg.robot)
    robot = MujocoFriRobot(rc, cfg.sim, seed=0)
    q0 = np.array(cfg.initial.draw(0))
    robot.reset(q0, None)
    ctrl = build_controller(cfg.controller, rc, robot.dt)
    ctrl.velocity.reset(q0, None)
    robot.connect()
    for _ in range(5000):
        msg = robot.monitoring()
        if msg.session_state == SessionState.COMMANDING_ACTIVE:
            break
        if msg.session_state == SessionState.MONITORING_READY:
            robot.request_commanding()
        robot.command(ctrl.step(msg))
        robot.step()
    solver = ctrl.solver
    assert isinstance(solver, ProjectorSolver) and solver.sjs is not None
    sjs = solver.sjs
    limits = ctrl.constraints[0]
    rng_q = limits.c_max - limits.c_min
    worst, exchanges, most, z_min, q_over, tau_max = -np.inf, 0, 0, np.inf, -np.inf, 0.0
    for _ in range(round(DURATION / robot.dt)):
        msg = robot.monitoring()
        robot.command(ctrl.step(msg))
        robot.step()
        res = ctrl.result
        assert res is not None
        assert not res.diag.stopped, res.diag.events
        # The solver's predicted c̈ (with τ_ext) lies in every row's box.
        scale = 1.0 + np.abs(np.nan_to_num(sjs.hi, posinf=0.0, neginf=0.0))
        over = np.maximum(sjs.ddc - sjs.hi, sjs.lo - sjs.ddc) / scale
        worst = max(worst, float(over.max()))
        exchanges += sjs.exchanges
        most = max(most, sjs.m_sat)
        tau_max = max(tau_max, float(np.abs(res.tau - ctrl.model.update(msg.measured_position,
                                                                           np.zeros(7)).g).max()))
        truth = robot.truth()
        snap = ctrl.model.update(truth.q, truth.dq)
        z_min = min(z_min, float(snap.frame("tcp").p[2]))
        q_out = np.maximum(truth.q - limits.c_max, limits.c_min - truth.q) / rng_q
        q_over = max(q_over, float(q_out.max()))
    print(f"\n{order}: worst box excess {worst:.2e} (relative), {exchanges} exchanges, "
          f"up to {most} saturated rows, "
          f"floor crossed by {max(0.0, FLOOR - z_min) * 1e3:.3f} mm, joint excess {max(q_over, 0.0):.2e} "
          f"of range, max |τ - g| {tau_max:.1f} Nm")
    assert worst <= 1e-9
    if order == "greedy":
        assert exchanges > 0 and most >= 5  # the case that used to stop was met
    assert z_min >= FLOOR - 1e-3
    assert q_over <= 1e-3
    assert tau_max < 200.0
