"""Trajectory references for tasks: goals with speed limit, circles, waypoint paths, polygons."""

from service.references.base import Reference
from service.references.circle import CircleReference, CircleReferenceConfig
from service.references.factory import ReferenceConfig, build_reference
from service.references.goal import GoalReference, GoalReferenceConfig
from service.references.speed_limit import path_error, speed_scale
from service.references.waypoints import (
    PolygonReferenceConfig,
    WaypointReference,
    WaypointsReferenceConfig,
)

__all__ = [
    "CircleReference",
    "CircleReferenceConfig",
    "GoalReference",
    "GoalReferenceConfig",
    "PolygonReferenceConfig",
    "Reference",
    "ReferenceConfig",
    "WaypointReference",
    "WaypointsReferenceConfig",
    "build_reference",
    "path_error",
    "speed_scale",
]
