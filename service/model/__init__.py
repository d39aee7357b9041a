"""The robot model (pinocchio) and its per-cycle read-only snapshot."""

from service.model.robot_model import RobotModel, urdf_summary
from service.model.snapshot import FrameState, ModelSnapshot

__all__ = ["FrameState", "ModelSnapshot", "RobotModel", "urdf_summary"]
