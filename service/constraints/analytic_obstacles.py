"""In-process critical points against analytic obstacles (spheres and boxes), no FCL needed.

Robot bodies are spheres (a point with a radius) or capsules (a segment with a radius) fixed on
robot frames; obstacles are spheres and oriented boxes in the world, static or moving with a
constant velocity (``center(t) = center + velocity t``, ``t`` the snapshot time). For every
configured (body, obstacle) pair the source returns the exact nearest points and the signed
distance:

- sphere obstacle: the body's core point (the sphere centre, or the point of the segment nearest
  to the obstacle centre) and the obstacle centre give the direction; both radii are subtracted;
- box obstacle: along a capsule's segment the signed distance of the box is convex and
  piecewise simple, and is minimised exactly (`_segment_box_nearest`); the nearest box point and
  the outward normal follow from the box's local coordinates (inside the box: the nearest face).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from service.config.base import AngleList, StrictModel
from service.constraints.critical_point import CriticalPoint, CriticalPointSource
from service.constraints.frame_rows import vector3, vector3_problem
from service.errors import ConfigError
from service.model.snapshot import FloatArray, ModelSnapshot


def _vec_validator(value: list[float]) -> list[float]:
    problem = vector3_problem(value)
    if problem:
        raise ValueError(problem)
    return value


class RobotSphereConfig(StrictModel):
    """A sphere fixed on a robot frame.

    Attributes:
        kind: ``sphere``.
        name: Body name (used in pair names).
        frame: Robot frame (URDF name or role).
        center: Centre in frame coordinates [m].
        radius: Radius [m] (0: a point).
    """

    kind: Literal["sphere"]
    name: str = Field(min_length=1)
    frame: str = Field(min_length=1)
    center: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    radius: float = Field(default=0.0, ge=0.0, allow_inf_nan=False)

    _check = field_validator("center")(_vec_validator)


class RobotCapsuleConfig(StrictModel):
    """A capsule (segment ``a``-``b`` with a radius) fixed on a robot frame.

    Attributes:
        kind: ``capsule``.
        name: Body name.
        frame: Robot frame (URDF name or role).
        a: First segment end in frame coordinates [m].
        b: Second segment end in frame coordinates [m].
        radius: Radius [m].
    """

    kind: Literal["capsule"]
    name: str = Field(min_length=1)
    frame: str = Field(min_length=1)
    a: list[float]
    b: list[float]
    radius: float = Field(default=0.0, ge=0.0, allow_inf_nan=False)

    _check = field_validator("a", "b")(_vec_validator)


class ObstacleSphereConfig(StrictModel):
    """A sphere obstacle in the world.

    Attributes:
        kind: ``sphere``.
        name: Obstacle name.
        center: Centre at ``t = 0`` [m], world.
        radius: Radius [m].
        velocity: Constant velocity [m/s], world.
    """

    kind: Literal["sphere"]
    name: str = Field(min_length=1)
    center: list[float]
    radius: float = Field(gt=0.0, allow_inf_nan=False)
    velocity: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0])

    _check = field_validator("center", "velocity")(_vec_validator)


class ObstacleBoxConfig(StrictModel):
    """An oriented box obstacle in the world (e.g. a table).

    Attributes:
        kind: ``box``.
        name: Obstacle name.
        center: Centre at ``t = 0`` [m], world.
        size: Edge lengths along the box axes [m].
        rpy: Orientation as roll, pitch, yaw [rad] (``R = R_z(yaw) R_y(pitch) R_x(roll)``).
        velocity: Constant velocity [m/s], world.
    """

    kind: Literal["box"]
    name: str = Field(min_length=1)
    center: list[float]
    size: list[float]
    rpy: AngleList = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    velocity: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0])

    _check = field_validator("center", "velocity", "rpy")(_vec_validator)

    @field_validator("size")
    @classmethod
    def _size(cls, value: list[float]) -> list[float]:
        problem = vector3_problem(value)
        if problem or any(not v > 0.0 for v in value):
            raise ValueError(problem or f"expected 3 positive edge lengths [m], got {value}")
        return value


RobotBodyConfig = Annotated[RobotSphereConfig | RobotCapsuleConfig, Field(discriminator="kind")]
"""A robot body: ``sphere`` or ``capsule``."""

ObstacleShapeConfig = Annotated[ObstacleSphereConfig | ObstacleBoxConfig, Field(discriminator="kind")]
"""An obstacle: ``sphere`` or ``box``."""


class AnalyticObstaclesConfig(StrictModel):
    """Robot bodies, obstacles and the pairs whose distances become constraint rows.

    Attributes:
        bodies: Robot bodies (names unique).
        obstacles: Obstacles (names unique).
        pairs: ``[body, obstacle]`` name pairs, one row each; default every combination.
    """

    bodies: list[RobotBodyConfig] = Field(min_length=1)
    obstacles: list[ObstacleShapeConfig] = Field(min_length=1)
    pairs: list[tuple[str, str]] | None = None

    @model_validator(mode="after")
    def _names(self) -> AnalyticObstaclesConfig:
        for key, items in (("bodies", self.bodies), ("obstacles", self.obstacles)):
            names = [i.name for i in items]
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise ValueError(f"{key}: duplicate names {dup}")
        if self.pairs is not None:
            bodies = {b.name for b in self.bodies}
            obstacles = {o.name for o in self.obstacles}
            for body, obstacle in self.pairs:
                if body not in bodies:
                    raise ValueError(f"pairs: unknown body {body!r}; bodies: {sorted(bodies)}")
                if obstacle not in obstacles:
                    raise ValueError(f"pairs: unknown obstacle {obstacle!r}; obstacles: {sorted(obstacles)}")
        return self

    def build(self) -> AnalyticObstacleSource:
        """Create the source."""
        bodies = [
            RobotBody(b.name, b.frame, vector3(b.center, "center"), None, b.radius)
            if isinstance(b, RobotSphereConfig)
            else RobotBody(b.name, b.frame, vector3(b.a, "a"), vector3(b.b, "b"), b.radius)
            for b in self.bodies
        ]
        obstacles = [
            Obstacle(o.name, vector3(o.center, "center"), vector3(o.velocity, "velocity"),
                     radius=o.radius)
            if isinstance(o, ObstacleSphereConfig)
            else Obstacle(o.name, vector3(o.center, "center"), vector3(o.velocity, "velocity"),
                          half_extents=0.5 * np.array(o.size), rotation=rpy_matrix(o.rpy))
            for o in self.obstacles
        ]
        if self.pairs is None:
            pairs = [(i, j) for i in range(len(bodies)) for j in range(len(obstacles))]
        else:
            bi = {b.name: i for i, b in enumerate(bodies)}
            oi = {o.name: j for j, o in enumerate(obstacles)}
            pairs = [(bi[b], oi[o]) for b, o in self.pairs]
        return AnalyticObstacleSource(bodies, obstacles, pairs)


def rpy_matrix(rpy: Sequence[float]) -> FloatArray:
    """Rotation ``R_z(yaw) R_y(pitch) R_x(roll)`` from ``[roll, pitch, yaw]`` [rad]."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


@dataclass(frozen=True, slots=True)
class RobotBody:
    """A sphere (``b is None``) or capsule on a robot frame; points in frame coordinates [m]."""

    name: str
    frame: str
    a: FloatArray
    b: FloatArray | None
    radius: float


@dataclass(frozen=True, slots=True)
class Obstacle:
    """A sphere (``radius``) or oriented box (``half_extents``, ``rotation``) in the world."""

    name: str
    center: FloatArray
    velocity: FloatArray
    radius: float = 0.0
    half_extents: FloatArray | None = None
    rotation: FloatArray | None = None


def box_signed_distance(x: float, y: float, z: float, hx: float, hy: float, hz: float) -> float:
    """Signed distance [m] of a point in box coordinates to a box of half extents ``h``."""
    dx, dy, dz = abs(x) - hx, abs(y) - hy, abs(z) - hz
    ox, oy, oz = max(dx, 0.0), max(dy, 0.0), max(dz, 0.0)
    return math.sqrt(ox * ox + oy * oy + oz * oz) + min(max(dx, dy, dz), 0.0)


def box_nearest(p: FloatArray, h: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """Nearest surface point, outward normal and signed distance of point ``p`` (box coordinates)."""
    q = np.clip(p, -h, h)
    diff = p - q
    dist = float(np.linalg.norm(diff))
    if dist > 0.0:
        return q, diff / dist, dist
    margins = h - np.abs(p)
    i = int(np.argmin(margins))
    sign = 1.0 if p[i] >= 0.0 else -1.0
    q = p.copy()
    q[i] = sign * h[i]
    normal = np.zeros(3)
    normal[i] = sign
    return q, normal, -float(margins[i])


class AnalyticObstacleSource(CriticalPointSource):
    """Critical points of robot spheres/capsules against analytic spheres and boxes.

    Args:
        bodies: Robot bodies.
        obstacles: Obstacles.
        pairs: ``(body index, obstacle index)`` per row.

    Raises:
        ConfigError: If a pair index is out of range.
    """

    def __init__(
        self, bodies: Sequence[RobotBody], obstacles: Sequence[Obstacle], pairs: Sequence[tuple[int, int]]
    ) -> None:
        self.bodies = list(bodies)
        self.obstacles = list(obstacles)
        for i, j in pairs:
            if not (0 <= i < len(self.bodies) and 0 <= j < len(self.obstacles)):
                raise ConfigError(f"obstacle pair ({i}, {j}) out of range")
        self._pairs = [(self.bodies[i], self.obstacles[j]) for i, j in pairs]
        self._names = tuple(f"{b.name}/{o.name}" for b, o in self._pairs)

    @property
    def pairs(self) -> tuple[str, ...]:
        """``"body/obstacle"`` per row."""
        return self._names

    @property
    def frames(self) -> tuple[str, ...]:
        """Frames of the bodies used by the pairs."""
        return tuple(dict.fromkeys(b.frame for b, _ in self._pairs))

    def critical_points(self, snap: ModelSnapshot) -> list[CriticalPoint | None]:
        """Exact critical points of every pair at the snapshot's state and time."""
        return [self.pair_point(snap, body, obstacle) for body, obstacle in self._pairs]

    @staticmethod
    def pair_point(snap: ModelSnapshot, body: RobotBody, obstacle: Obstacle) -> CriticalPoint:
        """The critical point of one body-obstacle pair."""
        f = snap.frame(body.frame)
        a = f.p + f.R @ body.a
        b = None if body.b is None else f.p + f.R @ body.b
        center = obstacle.center + obstacle.velocity * snap.t
        if obstacle.half_extents is None:
            s = a if b is None else _segment_nearest(a, b, center)
            diff = center - s
            rho = float(np.linalg.norm(diff))
            u = diff / rho if rho > 1e-12 else np.array([0.0, 0.0, 1.0])
            x_o = center - obstacle.radius * u
            dist = rho - obstacle.radius - body.radius
        else:
            R = obstacle.rotation if obstacle.rotation is not None else np.eye(3)
            h = obstacle.half_extents
            a_l = R.T @ (a - center)
            if b is None:
                s_l = a_l
            else:
                s_l = _segment_box_nearest(a_l, R.T @ (b - center), h)
            q_l, n_l, sd = box_nearest(s_l, h)
            s = center + R @ s_l
            x_o = center + R @ q_l
            u = -(R @ n_l)
            dist = sd - body.radius
        x_r = s + body.radius * u
        return CriticalPoint(body.frame, x_r, x_o, obstacle.velocity.copy(), dist, snap.t)


def _segment_nearest(a: FloatArray, b: FloatArray, p: FloatArray) -> FloatArray:
    """Point of segment ``a``-``b`` nearest to ``p``."""
    ab = b - a
    den = float(ab @ ab)
    t = 0.0 if den <= 0.0 else min(max(float((p - a) @ ab) / den, 0.0), 1.0)
    return a + t * ab


def _segment_box_nearest(a: FloatArray, b: FloatArray, h: FloatArray) -> FloatArray:
    """Point of segment ``a``-``b`` (box coordinates) with the least signed distance to the box.

    Apart: the squared distance ``q(t) = Σ max(|p_i(t)| - h_i, 0)²`` along ``p(t) = a + t (b - a)``
    is convex and C¹ with a piecewise-linear derivative whose kinks are where ``|p_i| = h_i``; its
    root is found exactly between the kinks. Penetrating (``q = 0`` somewhere): inside the box the
    signed distance is ``max_i (|p_i| - h_i)``, a maximum of six lines in ``t``, minimised exactly
    over their pairwise intersections and the ends.
    """
    ax, ay, az = float(a[0]), float(a[1]), float(a[2])
    dx, dy, dz = float(b[0]) - ax, float(b[1]) - ay, float(b[2]) - az
    hx, hy, hz = float(h[0]), float(h[1]), float(h[2])
    pa, pd, ph = (ax, ay, az), (dx, dy, dz), (hx, hy, hz)

    def slope(t: float) -> float:  # q'(t) / 2
        g = 0.0
        for i in range(3):
            p = pa[i] + t * pd[i]
            if p > ph[i]:
                g += (p - ph[i]) * pd[i]
            elif p < -ph[i]:
                g += (p + ph[i]) * pd[i]
        return g

    knots = [0.0, 1.0]
    for i in range(3):
        if pd[i] != 0.0:
            for bound in (ph[i], -ph[i]):
                t = (bound - pa[i]) / pd[i]
                if 0.0 < t < 1.0:
                    knots.append(t)
    knots.sort()
    t_best = 1.0
    g_prev = slope(knots[0])
    if g_prev >= 0.0:
        t_best = 0.0
    else:
        for k in range(1, len(knots)):
            g = slope(knots[k])
            if g >= 0.0:
                t0, t1 = knots[k - 1], knots[k]
                t_best = t0 + (t1 - t0) * (-g_prev) / (g - g_prev) if g > g_prev else t1
                break
            g_prev = g
    def sd(t: float) -> float:
        return box_signed_distance(ax + t * dx, ay + t * dy, az + t * dz, hx, hy, hz)

    if sd(t_best) <= 1e-9:
        # Touching or penetrating: minimise the max of the lines ±p_i(t) - h_i over [0, 1].
        lines = [(sg * pa[i] - ph[i], sg * pd[i]) for i in range(3) for sg in (1.0, -1.0)]
        cands = [t_best, 0.0, 1.0]
        for j in range(6):
            for k in range(j + 1, 6):
                den = lines[j][1] - lines[k][1]
                if den != 0.0:
                    t = (lines[k][0] - lines[j][0]) / den
                    if 0.0 < t < 1.0:
                        cands.append(t)
        t_best = min(cands, key=sd)
    return np.array([ax + t_best * dx, ay + t_best * dy, az + t_best * dz])
