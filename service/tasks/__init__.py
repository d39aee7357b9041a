"""Tasks: each provides Jacobian rows and a commanded task acceleration (OSC) or force (IWIS)."""

from service.tasks.base import ImpedanceKind, Task, TaskTerms
from service.tasks.joint_damping import JointDampingTask, JointDampingTaskConfig
from service.tasks.joint_posture import JointPostureTask, JointPostureTaskConfig

__all__ = [
    "ImpedanceKind",
    "JointDampingTask",
    "JointDampingTaskConfig",
    "JointPostureTask",
    "JointPostureTaskConfig",
    "Task",
    "TaskTerms",
]
