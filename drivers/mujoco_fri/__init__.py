"""The emulated KUKA LBR: MuJoCo physics with FRI semantics (TORQUE command mode).

``MujocoFriRobot`` is a plain Python object (no bus): ``monitoring()`` / ``command()`` /
``step()`` per send period, ``truth()`` for evaluation only.
"""

from drivers.mujoco_fri.config import SimConfig, load_sim_config, parse_sim_config
from drivers.mujoco_fri.robot import REJECT_REASONS, Drive, MujocoFriRobot
from drivers.mujoco_fri.session import ReplyGrade, SessionError
from drivers.mujoco_fri.truth import GroundTruth
from drivers.mujoco_fri.wrenches import AppliedWrench

__all__ = [
    "REJECT_REASONS",
    "AppliedWrench",
    "Drive",
    "GroundTruth",
    "MujocoFriRobot",
    "ReplyGrade",
    "SessionError",
    "SimConfig",
    "load_sim_config",
    "parse_sim_config",
]
