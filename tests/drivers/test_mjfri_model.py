"""The MuJoCo model built from the URDF agrees with the controller's pinocchio model."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
from mjfri_helpers import rel_err

from drivers.mujoco_fri import MujocoFriRobot, SimConfig
from service.config.robot import RobotConfig
from service.model.robot_model import RobotModel


def test_dynamics_and_flange_jacobian_match_pinocchio(robot_cfg: RobotConfig) -> None:
    robot = MujocoFriRobot(robot_cfg, SimConfig())
    m = robot.model
    d = mujoco.MjData(m)
    rm = RobotModel(robot_cfg, frames=("elbow",))
    rng = np.random.default_rng(7)
    n = robot.n
    M = np.zeros((n, n))
    jp, jr = np.zeros((3, n)), np.zeros((3, n))
    bodies = {name: m.body(name).id for name in ("flange", "elbow", "tcp")}
    worst = dict.fromkeys(("M", "g", "bias", "gravcomp", "J_flange", "J_elbow", "J_tcp", "p_flange"), 0.0)
    for _ in range(20):
        q = rng.uniform(rm.q_min, rm.q_max)
        dq = rng.uniform(-1.5, 1.5, n)
        snap = rm.update(q, dq)
        d.qpos[:] = q
        d.qvel[:] = dq
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        worst["M"] = max(worst["M"], rel_err(M, snap.M))
        worst["bias"] = max(worst["bias"], rel_err(d.qfrc_bias, snap.nu + snap.g))
        worst["gravcomp"] = max(worst["gravcomp"], rel_err(d.qfrc_gravcomp, snap.g))
        for name, bid in bodies.items():
            mujoco.mj_jacBody(m, d, jp, jr, bid)
            worst[f"J_{name}"] = max(worst[f"J_{name}"], rel_err(np.vstack([jp, jr]), snap.frame(name).J))
        worst["p_flange"] = max(worst["p_flange"], rel_err(d.xpos[bodies["flange"]], snap.frame("flange").p))
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        worst["g"] = max(worst["g"], rel_err(d.qfrc_bias, snap.g))
    print("max relative errors MuJoCo vs pinocchio (20 configurations):",
          {k: f"{v:.2e}" for k, v in worst.items()})
    for key, value in worst.items():
        assert value <= 1e-6, (key, value)


def test_static_frames_stay_bodies_and_no_self_collision(robot_cfg: RobotConfig) -> None:
    robot = MujocoFriRobot(robot_cfg, SimConfig())
    m = robot.model
    names = {m.body(i).name for i in range(m.nbody)}
    assert {"flange", "tcp", "elbow", "iiwa_link_0"} <= names
    assert m.nu == robot.n
    assert np.all(m.geom_conaffinity == 0)  # robot geoms never pair with each other
    assert np.all(m.jnt_actgravcomp == 1)
    assert np.all(m.body_gravcomp[1:] == 1.0)
    np.testing.assert_allclose(m.jnt_actfrcrange[:, 1], robot_cfg.limits.torque_max)
    np.testing.assert_allclose(m.jnt_range[:, 0], robot_cfg.limits.position_min)
    assert m.opt.timestep == SimConfig().physics_dt


def test_robot_side_gravity_compensation_in_actuator_torque(robot_cfg: RobotConfig) -> None:
    """Holding still, the drive torque is exactly pinocchio's g(q): it sits in qfrc_actuator."""
    robot = MujocoFriRobot(robot_cfg, SimConfig())
    rm = RobotModel(robot_cfg)
    q0 = np.array([0.3, 0.8, -0.2, -1.2, 0.4, 0.9, 0.1])
    robot.reset(q0)
    g = rm.update(q0, np.zeros(7)).g
    assert rel_err(robot.truth().tau_motor, g) < 1e-9
    assert rel_err(robot.monitoring().measured_torque, g) < 1e-9
    ref = pin.computeGeneralizedGravity(rm.model, rm.model.createData(), q0)
    assert rel_err(robot.truth().tau_motor, ref) < 1e-9
