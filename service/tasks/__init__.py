"""Tasks: each provides Jacobian rows and a commanded task acceleration (OSC) or force (IWIS)."""

from service.tasks.base import ImpedanceKind, Task, TaskTerms
from service.tasks.cartesian_position import CartesianPositionTask, CartesianPositionTaskConfig
from service.tasks.joint_damping import JointDampingTask, JointDampingTaskConfig
from service.tasks.joint_posture import JointPostureTask, JointPostureTaskConfig
from service.tasks.orientation import OrientationTask, OrientationTaskConfig

__all__ = [
    "CartesianPositionTask",
    "CartesianPositionTaskConfig",
    "ImpedanceKind",
    "JointDampingTask",
    "JointDampingTaskConfig",
    "JointPostureTask",
    "JointPostureTaskConfig",
    "OrientationTask",
    "OrientationTaskConfig",
    "Task",
    "TaskTerms",
]
