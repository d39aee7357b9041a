"""Waypoint paths (time-invariant, thesis ch. 5.1.3-5.1.4 and 6.2): go to one point after another.

The active waypoint is the goal (``ẋ_d = ẍ_d = 0``); once the position is within the reach
tolerance of it (on the coordinates the task controls), the next one becomes active. With a
speed limit this is the goal reaching of eq. 4.27-4.28 per segment (the octagon of ch. 6 heads
to each vertex at 0.85 m/s and switches within 1 mm). With ``speed_along_path`` the speed limit
counts the remaining path length as error (eq. 5.10-5.11) so the speed does not drop before
each waypoint.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from service.config.base import Angle
from service.errors import ConfigError, check_shape
from service.model.snapshot import FloatArray
from service.references.base import Reference, ReferenceConfigBase
from service.references.plane import PlaneName, plane_basis


class WaypointsReferenceConfig(ReferenceConfigBase):
    """YAML keys of a waypoint path.

    Attributes:
        kind: ``waypoints``.
        points: Waypoints [m], world (or offsets from the position at reset when ``relative``).
        relative: Points are offsets from the position at reset.
        tolerance: Reach tolerance [m] > 0: switch to the next point when within it.
        loop: After the last point start again at the first; otherwise stay at the last.
        speed_along_path: Count the remaining path length in the speed limit (eq. 5.11).
        max_speed: Speed limit [m/s].
    """

    kind: Literal["waypoints"]
    points: list[list[float]] = Field(min_length=1)
    relative: bool = False
    tolerance: float = Field(default=0.001, gt=0.0)
    loop: bool = False
    speed_along_path: bool = False

    def build(self, dim: int, select: list[int] | None = None) -> WaypointReference:
        """Create the reference; ``select``: coordinates used for the reach test."""
        pts = np.array(self.points, dtype=float) if self.points else np.zeros((0, dim))
        if pts.ndim != 2 or pts.shape[1] != dim:
            raise ConfigError(f"reference.points: expected points of {dim} values each")
        return WaypointReference(
            pts,
            tolerance=self.tolerance,
            relative=self.relative,
            loop=self.loop,
            speed_along_path=self.speed_along_path,
            select=select,
            max_speed=self.speed_limit,
        )


class PolygonReferenceConfig(ReferenceConfigBase):
    """YAML keys of a regular polygon traced as a waypoint path (thesis ch. 6.2: an octagon).

    Attributes:
        kind: ``polygon``.
        centre: Centre [m], world; omitted: the position at reset.
        radius: Circumradius [m] > 0.
        sides: Number of vertices ≥ 3.
        plane: Named plane, or give ``normal`` (see `plane_basis`).
        normal: Plane normal.
        phase: Angle of the first vertex [rad] from the plane's first axis.
        through_centre: Return to the centre between vertices (centre, v1, centre, v2, ...).
        tolerance: Reach tolerance [m].
        loop: Repeat forever; otherwise stop at the last point.
        speed_along_path: As for waypoints.
        max_speed: Speed limit [m/s].
    """

    kind: Literal["polygon"]
    centre: list[float] | None = None
    radius: float = Field(gt=0.0)
    sides: int = Field(ge=3)
    plane: PlaneName | None = None
    normal: list[float] | None = None
    phase: Angle = 0.0
    through_centre: bool = False
    tolerance: float = Field(default=0.001, gt=0.0)
    loop: bool = False
    speed_along_path: bool = False

    @model_validator(mode="after")
    def _check(self) -> PolygonReferenceConfig:
        if self.centre is not None and len(self.centre) != 3:
            raise ValueError(f"centre: expected 3 values, got {len(self.centre)}")
        try:
            plane_basis(self.plane, self.normal)
        except ConfigError as exc:
            raise ValueError(str(exc)) from exc
        return self

    def vertices(self, centre: FloatArray) -> FloatArray:
        """The path's points for a given centre, shape (n_points, 3)."""
        u, w = plane_basis(self.plane, self.normal)
        pts = []
        for i in range(self.sides):
            th = self.phase + 2.0 * math.pi * i / self.sides
            v = centre + self.radius * (math.cos(th) * u + math.sin(th) * w)
            if self.through_centre:
                pts.append(centre.copy())
            pts.append(v)
        if self.through_centre:
            pts.append(centre.copy())
        else:
            pts.append(pts[0].copy())
        return np.array(pts)

    def build(self, dim: int, select: list[int] | None = None) -> WaypointReference:
        """Create the waypoint path (``dim`` must be 3)."""
        if dim != 3:
            raise ConfigError(f"reference: a polygon is 3-dimensional, the task needs {dim}")
        centre = np.zeros(3) if self.centre is None else np.array(self.centre, dtype=float)
        return WaypointReference(
            self.vertices(centre),
            tolerance=self.tolerance,
            relative=self.centre is None,
            loop=self.loop,
            speed_along_path=self.speed_along_path,
            select=select,
            max_speed=self.speed_limit,
        )


class WaypointReference(Reference):
    """A sequence of goals switched by distance.

    Args:
        points: Waypoints, shape (n, dim).
        tolerance: Reach tolerance [units] > 0.
        relative: Points are offsets from the position at reset.
        loop: Restart at the first point after the last.
        speed_along_path: Set `extra_distance` to the remaining path length (eq. 5.11).
        select: Coordinates compared for the reach test (default: all).
        max_speed: Speed limit [units/s].

    Attributes:
        index: Index of the active waypoint.
        switches: Number of switches so far.
    """

    def __init__(
        self,
        points: FloatArray,
        *,
        tolerance: float,
        relative: bool = False,
        loop: bool = False,
        speed_along_path: bool = False,
        select: list[int] | None = None,
        max_speed: float = math.inf,
    ) -> None:
        n, dim = points.shape
        if n < 1:
            raise ConfigError("waypoints: at least one point is needed")
        super().__init__(dim, max_speed=max_speed)
        check_shape("points", points, (n, dim))
        if not tolerance > 0.0:
            raise ConfigError(f"waypoints: tolerance must be > 0, got {tolerance}")
        self._base = points.copy()
        self.points = points.copy()
        self.tolerance = tolerance
        self.relative = relative
        self.loop = loop
        self.speed_along_path = speed_along_path
        self.select = np.arange(dim) if select is None else np.asarray(select, dtype=int)
        self.index = 0
        self.switches = 0
        self._anchored = not relative
        self._remaining = np.zeros(n)
        self._diff = np.zeros(len(self.select))
        self._refresh_lengths()
        np.copyto(self.x, self.points[0])

    def _refresh_lengths(self) -> None:
        sel = self.points[:, self.select]
        seg = np.linalg.norm(np.diff(sel, axis=0), axis=1)
        # remaining[i] = length of the path from point i to the last point.
        self._remaining[:] = 0.0
        if len(seg):
            self._remaining[:-1] = np.cumsum(seg[::-1])[::-1]

    def reset(self, t: float, x: FloatArray) -> None:
        """Start at the first waypoint; shift relative points by the position ``x``."""
        self.t0 = t
        if self.relative:
            np.add(self._base, x, out=self.points)
            self._refresh_lengths()
        self.index = 0
        self.switches = 0
        self._anchored = True
        self.update(t, x)

    def update(self, t: float, x: FloatArray) -> None:
        """Advance to the next waypoint when within the tolerance of the active one."""
        if not self._anchored:
            self.reset(t, x)
            return
        n = self.points.shape[0]
        target = self.points[self.index]
        np.subtract(target[self.select], x[self.select], out=self._diff)
        if math.sqrt(float(self._diff @ self._diff)) <= self.tolerance:
            if self.index + 1 < n:
                self.index += 1
                self.switches += 1
            elif self.loop and n > 1:
                self.index = 0
                self.switches += 1
        np.copyto(self.x, self.points[self.index])
        self.extra_distance = float(self._remaining[self.index]) if self.speed_along_path else 0.0
