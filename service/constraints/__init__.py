"""Unilateral constraints: fixed-size rows (J_c, c, ċ, c̈_min, c̈_max), inactive rows at ±inf."""

from service.constraints.analytic_obstacles import AnalyticObstaclesConfig, AnalyticObstacleSource
from service.constraints.base import Constraint, ConstraintRows
from service.constraints.cartesian_wall import CartesianWallConfig, CartesianWallConstraint
from service.constraints.critical_point import CriticalPoint, CriticalPointSource
from service.constraints.joint_limits import JointLimitConstraint, JointLimitsConfig
from service.constraints.obstacle import ObstacleConfig, ObstacleConstraint
from service.constraints.rotational_cone import RotationalConeConfig, RotationalConeConstraint
from service.constraints.rotational_plane import RotationalPlaneConfig, RotationalPlaneConstraint
from service.constraints.shaped import ShapedConstraint
from service.constraints.shaping import (
    ShapingLimits,
    ShapingWork,
    active_rows,
    make_limits,
    saturate,
    shape_box,
)

__all__ = [
    "AnalyticObstacleSource",
    "AnalyticObstaclesConfig",
    "CartesianWallConfig",
    "CartesianWallConstraint",
    "Constraint",
    "ConstraintRows",
    "CriticalPoint",
    "CriticalPointSource",
    "JointLimitConstraint",
    "JointLimitsConfig",
    "ObstacleConfig",
    "ObstacleConstraint",
    "RotationalConeConfig",
    "RotationalConeConstraint",
    "RotationalPlaneConfig",
    "RotationalPlaneConstraint",
    "ShapedConstraint",
    "ShapingLimits",
    "ShapingWork",
    "active_rows",
    "make_limits",
    "saturate",
    "shape_box",
]
