"""Build tasks from configuration.

`TaskConfig` is the discriminated union (on ``kind``) of every task's config model; scenario
files embed a list of them, highest priority first. `build_task` creates the task and makes the
robot model track every frame the task reads.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Annotated

from pydantic import Field

from service.errors import ConfigError, ModelError
from service.tasks.base import Task
from service.tasks.cartesian_position import CartesianPositionTaskConfig
from service.tasks.joint_damping import JointDampingTaskConfig
from service.tasks.joint_posture import JointPostureTaskConfig
from service.tasks.orientation import OrientationTaskConfig
from service.tasks.timc import TimcTaskConfig

if TYPE_CHECKING:
    from service.model.robot_model import RobotModel

TaskConfig = Annotated[
    JointPostureTaskConfig
    | JointDampingTaskConfig
    | CartesianPositionTaskConfig
    | OrientationTaskConfig
    | TimcTaskConfig,
    Field(discriminator="kind"),
]
"""Any task configuration, selected by its ``kind`` key."""


def build_task(cfg: TaskConfig, robot_model: RobotModel) -> Task:
    """Create a task and register the frames it reads with the robot model.

    Args:
        cfg: The task configuration.
        robot_model: The robot model whose snapshots the task will read.

    Returns:
        The task.

    Raises:
        ConfigError: If the configuration does not fit the robot (sizes, frames).
    """
    task = cfg.build(robot_model)
    for frame in task.frames:
        try:
            robot_model.track_frame(frame)
        except ModelError as exc:
            raise ConfigError(f"task {task.name!r}: frame: {exc}") from exc
    return task


def build_tasks(cfgs: Sequence[TaskConfig], robot_model: RobotModel) -> list[Task]:
    """Create a task stack (highest priority first); task names must be unique.

    Raises:
        ConfigError: On duplicate names or any `build_task` error.
    """
    names = [c.name for c in cfgs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"tasks: duplicate task names {dup}")
    return [build_task(c, robot_model) for c in cfgs]
