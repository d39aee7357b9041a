"""Helpers of the emulated-robot tests: configurations, simple clients, relative errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drivers.fri import CommandMessage, MonitoringMessage
from drivers.mujoco_fri import MujocoFriRobot, SimConfig
from service.config.robot import RobotConfig

ROBOT_YAML = Path(__file__).resolve().parents[2] / "configs" / "robots" / "iiwa14" / "robot.yaml"

Q_TEST = (
    np.array([0.3, 0.8, -0.2, -1.2, 0.4, 0.9, 0.1]),
    np.array([-1.0, -0.5, 1.2, 1.5, -2.0, -1.0, 2.0]),
    np.array([2.0, 1.4, 0.5, -0.4, 1.0, 1.8, -1.5]),
)
"""Configurations away from singularities and limits [rad]."""


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """||a - b|| / ||b|| (Frobenius / 2-norm)."""
    return float(np.linalg.norm(a - b)) / max(float(np.linalg.norm(b)), 1e-300)


def torque_cmd(msg: MonitoringMessage, tau: np.ndarray, q: np.ndarray | None = None) -> CommandMessage:
    """A reply to ``msg`` commanding ``tau`` around ``q`` (default: the measured position)."""
    qc = msg.measured_position if q is None else q
    return CommandMessage(
        seq=msg.seq, joint_position=np.array(qc, dtype=float), torque=np.array(tau, dtype=float)
    )


def run_torque(robot: MujocoFriRobot, tau: np.ndarray, cycles: int, q: np.ndarray | None = None) -> None:
    """Answer ``cycles`` cycles with the same overlay torque."""
    for _ in range(cycles):
        robot.command(torque_cmd(robot.monitoring(), tau, q))
        robot.step()


def commanding_robot(
    robot_cfg: RobotConfig, sim: SimConfig, q0: np.ndarray, seed: int = 0
) -> MujocoFriRobot:
    """A robot reset at ``q0`` and brought to COMMANDING_ACTIVE with hold commands."""
    robot = MujocoFriRobot(robot_cfg, sim, seed=seed)
    robot.reset(np.asarray(q0, dtype=float))
    robot.run_until_commanding()
    return robot
