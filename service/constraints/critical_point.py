"""Critical points: the nearest points between a robot body and an obstacle (thesis ch. 4.4).

A distance process (FCL, `geometry/`) or an in-process source computes them for a fixed list of
configured (robot body, obstacle) pairs; the obstacle constraint turns each pair into one row.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import NamedTuple

from service.model.snapshot import FloatArray, ModelSnapshot


class CriticalPoint(NamedTuple):
    """The nearest points of one (robot body, obstacle) pair at one instant, world frame.

    Attributes:
        frame: Robot frame the body is fixed to (URDF name or role); the controller's model
            must track it.
        robot_point: Critical point on the robot's surface ``x_c,r`` [m], shape (3,).
        obstacle_point: Critical point on the obstacle's surface ``x_c,o`` [m], shape (3,).
        obstacle_velocity: Velocity ``ẋ_c,o`` of the obstacle point [m/s], shape (3,).
        distance: Signed distance ``d_o`` [m]: ``‖x_c,o - x_c,r‖`` when apart, ``-‖x_c,o - x_c,r‖``
            when the bodies penetrate (then ``x_c,r`` lies inside the obstacle).
        timestamp: Time of the robot and obstacle states the points were computed from [s].
    """

    frame: str
    robot_point: FloatArray
    obstacle_point: FloatArray
    obstacle_velocity: FloatArray
    distance: float
    timestamp: float


class CriticalPointSource(ABC):
    """Supplies one `CriticalPoint` (or ``None``: no data / out of range) per configured pair."""

    @property
    @abstractmethod
    def pairs(self) -> tuple[str, ...]:
        """Names of the pairs, in row order (e.g. ``"forearm/table"``)."""

    @property
    @abstractmethod
    def frames(self) -> tuple[str, ...]:
        """Robot frames the critical points refer to (the model must track them)."""

    @abstractmethod
    def critical_points(self, snap: ModelSnapshot) -> Sequence[CriticalPoint | None]:
        """The newest critical point of every pair (``len(pairs)`` entries) for this cycle."""

    def row_table(self) -> tuple[FloatArray, tuple[str, ...], float] | None:
        """The newest critical points as one table, for a batched evaluation of all rows.

        Returns:
            ``(rows, row_frames, origin)``: ``rows`` of shape (m, 12) laid out as
            `service.constraints.bus_source.ROW_FIELDS` (valid flag, distance [m], timestamp [s],
            robot point, obstacle point, obstacle point velocity, world frame), read only and
            valid until the next cycle; the robot frame of every row; ``origin`` [s], to subtract
            from the timestamps for controller time. None: this source has no table (or no data
            yet); use `critical_points`.
        """
        return None
