"""Build constraints from configuration.

`ConstraintConfig` is the discriminated union (on ``kind``) of every constraint's config model;
scenario files embed a list of them. `build_constraint` creates the constraint and makes the
robot model track every frame it reads (before the first `RobotModel.update`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Annotated

from pydantic import Field

from service.constraints.base import Constraint
from service.constraints.cartesian_wall import CartesianWallConfig
from service.constraints.joint_limits import JointLimitsConfig
from service.constraints.obstacle import ObstacleConfig
from service.constraints.rotational_cone import RotationalConeConfig
from service.constraints.rotational_plane import RotationalPlaneConfig
from service.errors import ConfigError, ModelError

if TYPE_CHECKING:
    from service.model.robot_model import RobotModel

ConstraintConfig = Annotated[
    JointLimitsConfig
    | CartesianWallConfig
    | RotationalPlaneConfig
    | RotationalConeConfig
    | ObstacleConfig,
    Field(discriminator="kind"),
]
"""Any constraint configuration, selected by its ``kind`` key."""


def build_constraint(cfg: ConstraintConfig, robot_model: RobotModel) -> Constraint:
    """Create a constraint and register the frames it reads with the robot model.

    Args:
        cfg: The constraint configuration.
        robot_model: The robot model whose snapshots the constraint will read.

    Returns:
        The constraint.

    Raises:
        ConfigError: If the configuration does not fit the robot (sizes, frames, limits).
    """
    constraint = cfg.build(robot_model)
    for frame in constraint.frames:
        try:
            robot_model.track_frame(frame)
        except ModelError as exc:
            raise ConfigError(f"constraint {constraint.name!r}: frame: {exc}") from exc
    return constraint


def build_constraints(cfgs: Sequence[ConstraintConfig], robot_model: RobotModel) -> list[Constraint]:
    """Create a constraint stack; names must be unique.

    Raises:
        ConfigError: On duplicate names or any `build_constraint` error.
    """
    names = [c.name for c in cfgs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"constraints: duplicate constraint names {dup}")
    return [build_constraint(c, robot_model) for c in cfgs]
