"""Collision shapes of the cell: robot link capsules from the URDF and static obstacles from config.

Robot links. Every ``<collision name="capsule">`` of a link whose geometry is a ``<cylinder>`` is a
capsule (the project's URDF convention, see the header of ``configs/robots/iiwa14/iiwa14.urdf``):
``radius`` is the cylinder radius and ``length`` the distance between the two hemisphere centres,
along z of the collision ``<origin>``. A ``<sphere>`` collision is a capsule of length 0. The
segment ends are stored in link coordinates, so the world segment is ``p + R a``, ``p + R b`` with
the link frame's pose ``(R, p)``. Other geometry (meshes, boxes on links) raises `ModelError`.

The URDF is read with the standard library (no pinocchio GeometryModel): pinocchio's own frames
keep the URDF link names, which is all the scene needs to place the shapes.

Obstacles. Spheres, capsules and oriented boxes in world coordinates (e.g. a table and a
human-head sphere); ``moving: true`` marks an object without encoders whose pose is set at run
time and whose velocity is taken from finite differences of its poses.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, field_validator

from service.config.base import AngleList, StrictModel
from service.constraints.analytic_obstacles import rpy_matrix
from service.constraints.frame_rows import vector3_problem
from service.errors import ModelError
from service.model.snapshot import FloatArray


@dataclass(frozen=True, slots=True)
class LinkCapsule:
    """A capsule fixed on a robot link.

    Attributes:
        name: Unique name within the robot: the link name, ``link#k`` for its k-th extra capsule.
        link: URDF link (= pinocchio frame) the capsule is fixed to.
        a: First segment end in link coordinates [m], shape (3,).
        b: Second segment end in link coordinates [m], shape (3,).
        radius: Radius [m].
    """

    name: str
    link: str
    a: FloatArray
    b: FloatArray
    radius: float


@dataclass(frozen=True, slots=True)
class RobotShapes:
    """The capsules of one robot and its link tree.

    Attributes:
        capsules: Capsules in URDF order.
        parent: Link -> (parent link, the joint between them is movable) for every non-root link.
    """

    capsules: tuple[LinkCapsule, ...]
    parent: dict[str, tuple[str, bool]]

    def joints_between(self, link_a: str, link_b: str) -> int:
        """Number of movable joints on the tree path between two links (0: rigidly connected)."""
        def chain(link: str) -> list[str]:
            out = [link]
            while out[-1] in self.parent:
                out.append(self.parent[out[-1]][0])
            return out

        ca, cb = chain(link_a), chain(link_b)
        common = next(x for x in ca if x in cb)
        n = 0
        for c in (ca, cb):
            for link in c[: c.index(common)]:
                n += int(self.parent[link][1])
        return n


def _floats(text: str | None, n: int, where: str) -> list[float]:
    try:
        values = [float(v) for v in (text or "").split()]
    except ValueError:
        values = []
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise ModelError(f"{where}: expected {n} finite numbers, got {text!r}")
    return values


def load_robot_shapes(urdf: Path) -> RobotShapes:
    """Read the link capsules and the link tree of a URDF.

    Args:
        urdf: Path to the URDF.

    Returns:
        The capsules (in link coordinates) and the parent map.

    Raises:
        ModelError: If the file cannot be read or a collision element is not a capsule or sphere.
    """
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ModelError(f"{urdf}: cannot read the URDF: {exc}") from exc
    parent: dict[str, tuple[str, bool]] = {}
    for joint in root.iter("joint"):
        p, c = joint.find("parent"), joint.find("child")
        if p is None or c is None:
            raise ModelError(f"{urdf}: joint {joint.get('name')!r} lacks a parent or child")
        parent[str(c.get("link"))] = (str(p.get("link")), joint.get("type") != "fixed")
    capsules: list[LinkCapsule] = []
    for link in root.iter("link"):
        lname = str(link.get("name"))
        for k, col in enumerate(link.findall("collision")):
            where = f"{urdf.name}: link {lname!r} collision {k}"
            geom = col.find("geometry")
            shape = None if geom is None else next(iter(geom), None)
            origin = col.find("origin")
            xyz = _floats(origin.get("xyz", "0 0 0") if origin is not None else "0 0 0", 3, where)
            rpy = _floats(origin.get("rpy", "0 0 0") if origin is not None else "0 0 0", 3, where)
            if shape is not None and shape.tag == "cylinder" and col.get("name") == "capsule":
                radius = _floats(shape.get("radius"), 1, where)[0]
                half = 0.5 * _floats(shape.get("length"), 1, where)[0]
            elif shape is not None and shape.tag == "sphere":
                radius, half = _floats(shape.get("radius"), 1, where)[0], 0.0
            else:
                tag = None if shape is None else shape.tag
                raise ModelError(
                    f"{where}: expected a <cylinder> in <collision name=\"capsule\"> or a <sphere>, "
                    f"got {tag!r} (name {col.get('name')!r})"
                )
            if radius < 0.0 or half < 0.0:
                raise ModelError(f"{where}: expected radius, length >= 0, got {radius}, {2 * half}")
            R = rpy_matrix(rpy)
            centre = np.array(xyz)
            name = lname if not any(x.link == lname for x in capsules) else f"{lname}#{k}"
            ax = half * R[:, 2]
            capsules.append(LinkCapsule(name, lname, centre - ax, centre + ax, radius))
    return RobotShapes(tuple(capsules), parent)


def _vec(value: list[float]) -> list[float]:
    problem = vector3_problem(value)
    if problem:
        raise ValueError(problem)
    return value


class SphereObstacleConfig(StrictModel):
    """A sphere in the world (e.g. a human head).

    Attributes:
        kind: ``sphere``.
        name: Obstacle name (unique in the scene, no ``/`` or ``.``).
        center: Centre [m], world.
        radius: Radius [m].
        moving: Pose set at run time, velocity from finite differences.
    """

    kind: Literal["sphere"]
    name: str = Field(pattern=r"^[^/.]+$")
    center: list[float]
    radius: float = Field(gt=0.0, allow_inf_nan=False)
    moving: bool = False

    _check = field_validator("center")(_vec)


class CapsuleObstacleConfig(StrictModel):
    """A capsule in the world (segment ``a``-``b`` with a radius, e.g. a forearm).

    Attributes:
        kind: ``capsule``.
        name: Obstacle name.
        a: First segment end [m], world.
        b: Second segment end [m], world.
        radius: Radius [m].
        moving: Pose set at run time, velocity from finite differences.
    """

    kind: Literal["capsule"]
    name: str = Field(pattern=r"^[^/.]+$")
    a: list[float]
    b: list[float]
    radius: float = Field(gt=0.0, allow_inf_nan=False)
    moving: bool = False

    _check = field_validator("a", "b")(_vec)


class BoxObstacleConfig(StrictModel):
    """An oriented box in the world (e.g. a table).

    Attributes:
        kind: ``box``.
        name: Obstacle name.
        center: Centre [m], world.
        size: Edge lengths along the box axes [m].
        rpy: Orientation roll, pitch, yaw [rad] (``R = R_z R_y R_x``).
        moving: Pose set at run time, velocity from finite differences.
    """

    kind: Literal["box"]
    name: str = Field(pattern=r"^[^/.]+$")
    center: list[float]
    size: list[float]
    rpy: AngleList = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    moving: bool = False

    _check = field_validator("center", "rpy")(_vec)

    @field_validator("size")
    @classmethod
    def _size(cls, value: list[float]) -> list[float]:
        problem = vector3_problem(value)
        if problem or any(not v > 0.0 for v in value):
            raise ValueError(problem or f"expected 3 positive edge lengths [m], got {value}")
        return value


StaticObstacleConfig = Annotated[
    SphereObstacleConfig | CapsuleObstacleConfig | BoxObstacleConfig, Field(discriminator="kind")
]
"""An obstacle of the scene: ``sphere``, ``capsule`` or ``box``."""


@dataclass(frozen=True, slots=True)
class ObstacleShape:
    """An obstacle in its own frame: a capsule (``half_extents is None``) or a box.

    Attributes:
        name: Obstacle name.
        a: Capsule segment end in the obstacle frame [m] (sphere: ``a = b = 0``).
        b: Other segment end [m].
        radius: Capsule radius [m] (0 for a box).
        half_extents: Box half edge lengths [m], or ``None``.
        R: Initial orientation in the world.
        p: Initial origin in the world [m].
        moving: Pose set at run time.
    """

    name: str
    a: FloatArray
    b: FloatArray
    radius: float
    half_extents: FloatArray | None
    R: FloatArray
    p: FloatArray
    moving: bool


def obstacle_shape(cfg: SphereObstacleConfig | CapsuleObstacleConfig | BoxObstacleConfig) -> ObstacleShape:
    """The shape of an obstacle config (a capsule's frame origin is its segment midpoint)."""
    z = np.zeros(3)
    if isinstance(cfg, SphereObstacleConfig):
        return ObstacleShape(cfg.name, z, z.copy(), cfg.radius, None, np.eye(3), np.array(cfg.center),
                             cfg.moving)
    if isinstance(cfg, CapsuleObstacleConfig):
        a, b = np.array(cfg.a), np.array(cfg.b)
        m = 0.5 * (a + b)
        return ObstacleShape(cfg.name, a - m, b - m, cfg.radius, None, np.eye(3), m, cfg.moving)
    return ObstacleShape(cfg.name, z, z.copy(), 0.0, 0.5 * np.array(cfg.size), rpy_matrix(cfg.rpy),
                         np.array(cfg.center), cfg.moving)

