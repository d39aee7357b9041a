"""In-process critical points from a `CollisionScene` (python-fcl), for the obstacle constraint.

`FclCriticalPointSource` is interchangeable with the analytic source
(`service.constraints.analytic_obstacles.AnalyticObstacleSource`): fixed ``"body/obstacle"`` pair
names in row order, the frames the model must track, and one `CriticalPoint` (or ``None``: out of
range) per pair, in the frame of the controlled robot's model (its base). The states of the other
robots are read from their snapshots, which their `RobotModel` refreshes in place; in a cell the
geometry process publishes the same points instead.
"""

from __future__ import annotations

from collections.abc import Mapping

from geometry.distance import CollisionScene
from service.constraints.critical_point import CriticalPoint, CriticalPointSource
from service.errors import PhriError
from service.model.snapshot import ModelSnapshot


class FclCriticalPointSource(CriticalPointSource):
    """Critical points of one robot's rows of a collision scene.

    Args:
        scene: The collision scene.
        robot: Name of the controlled robot in the scene.
        others: Snapshot of every other robot of the scene (the same objects each cycle; their
            models must track ``scene.frames(name)``); default none.

    Raises:
        PhriError: If ``robot`` is not in the scene or an other robot's snapshot is missing.
    """

    def __init__(
        self, scene: CollisionScene, robot: str, others: Mapping[str, ModelSnapshot] | None = None
    ) -> None:
        self.scene = scene
        self.robot = robot
        self._names = scene.pair_names(robot)
        self._frames = scene.frames(robot)
        self._states: dict[str, ModelSnapshot] = dict(others or {})
        missing = sorted(set(scene.robots) - {robot} - set(self._states))
        if missing:
            raise PhriError(f"FCL source of {robot!r}: no snapshots of robots {missing}")

    @property
    def pairs(self) -> tuple[str, ...]:
        """``"capsule/obstacle"`` per row (see `CollisionScene.pair_names`)."""
        return self._names

    @property
    def frames(self) -> tuple[str, ...]:
        """Link frames of the robot's capsules."""
        return self._frames

    def critical_points(self, snap: ModelSnapshot) -> list[CriticalPoint | None]:
        """Update the scene at ``snap`` and the other robots' current snapshots; the robot's rows."""
        self._states[self.robot] = snap
        self.scene.update(self._states)
        return self.scene.critical_points(self.robot)
