"""Build references from configuration: `ReferenceConfig` is the union over ``kind``."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from service.references.base import Reference
from service.references.circle import CircleReferenceConfig
from service.references.goal import GoalReferenceConfig
from service.references.waypoints import PolygonReferenceConfig, WaypointsReferenceConfig

ReferenceConfig = Annotated[
    GoalReferenceConfig | CircleReferenceConfig | WaypointsReferenceConfig | PolygonReferenceConfig,
    Field(discriminator="kind"),
]
"""Any reference configuration, selected by its ``kind`` key."""


def build_reference(cfg: ReferenceConfig, dim: int, select: list[int] | None = None) -> Reference:
    """Create a reference of dimension ``dim``.

    Args:
        cfg: The configuration.
        dim: Dimension the task needs (3 for positions).
        select: Coordinates the task controls (waypoint reach tests use only these).

    Raises:
        ConfigError: If the configuration does not fit ``dim``.
    """
    return cfg.build(dim, select)
