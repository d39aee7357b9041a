"""What the monitor draws in 3D for one robot, and the fixed shapes of its configuration.

Moving parts: link capsules, skeleton and TCP, from the monitored joint positions. The capsules
are the URDF's ``<collision name="capsule">`` cylinders, read as capsules (radius = cylinder
radius, length = distance between the hemisphere centres), as the robot description documents.
Poses come from pinocchio forward kinematics.

From the configuration: Cartesian walls (`walls_of`), rotational cones (`cones_of`, drawn at the
constrained frame, `cone_lines`), analytic obstacles of obstacle constraints and static obstacles
of the cell's collision scene (`shapes_of`, `scene_shapes`), TIMC waypoint paths (`paths_of`) and
the robot's base pose in the cell (`base_pose`). Everything of a robot is drawn in its base frame
(the frame of its controller's model), placed in the cell by the base pose.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray


@dataclass(frozen=True, slots=True)
class Capsule:
    """A capsule fixed to a link: axis along the local z of ``origin``, centred on it."""

    link: str
    origin: pin.SE3
    radius: float
    length: float


def _origin(elem: ET.Element | None) -> pin.SE3:
    if elem is None:
        return pin.SE3.Identity()
    xyz = np.array([float(v) for v in elem.get("xyz", "0 0 0").split()])
    rpy = np.array([float(v) for v in elem.get("rpy", "0 0 0").split()])
    return pin.SE3(pin.rpy.rpyToMatrix(rpy), xyz)


def read_capsules(urdf: Path) -> list[Capsule]:
    """The capsule collisions of every link of ``urdf``."""
    root = ET.parse(urdf).getroot()
    out: list[Capsule] = []
    for link in root.iter("link"):
        for col in link.findall("collision"):
            if col.get("name") != "capsule":
                continue
            cyl = col.find("geometry/cylinder")
            if cyl is None:
                continue
            out.append(Capsule(link.get("name", ""), _origin(col.find("origin")),
                               float(cyl.get("radius", "0")), float(cyl.get("length", "0"))))
    return out


class RobotScene:
    """Forward kinematics of one robot for drawing.

    Args:
        model: The robot model (its pinocchio model is used with a private data).
    """

    def __init__(self, model: RobotModel) -> None:
        self._m = model.model
        self._d = self._m.createData()
        self.capsules = [c for c in read_capsules(model.cfg.urdf) if self._m.existFrame(c.link)]
        self._cap_frames = [self._m.getFrameId(c.link) for c in self.capsules]
        self._tcp = self._m.getFrameId(model.resolve_frame("tcp"))
        self._resolve = model.resolve_frame
        k = len(self.capsules)
        self.translations = np.zeros((k, 3))
        self.quaternions = np.zeros((k, 4))
        self.radii = np.array([c.radius for c in self.capsules])
        self.lengths = np.array([c.length for c in self.capsules])

    def update(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Kinematics at ``q``; returns the skeleton points (base, joints, TCP) and the TCP position.

        Also refreshes `translations` (capsule start points) and `quaternions` (xyzw).
        """
        m, d = self._m, self._d
        pin.framesForwardKinematics(m, d, q)
        pts = np.vstack([np.zeros(3), *(d.oMi[i].translation for i in range(1, m.njoints)),
                         d.oMf[self._tcp].translation])
        for i, (cap, fid) in enumerate(zip(self.capsules, self._cap_frames, strict=True)):
            pose = d.oMf[fid] * cap.origin
            # rerun's capsule starts at its translation and extends along its local +z
            self.translations[i] = pose.translation - pose.rotation[:, 2] * (0.5 * cap.length)
            self.quaternions[i] = pin.Quaternion(pose.rotation).coeffs()
        return pts, pts[-1].copy()

    def frame_pose(self, name: str) -> tuple[FloatArray, FloatArray]:
        """Rotation ``R ∈ R^{3×3}`` and position ``p`` [m] of frame ``name`` (URDF name or role).

        Valid after `update` (base frame of the robot).
        """
        pose = self._d.oMf[self._m.getFrameId(self._resolve(name))]
        return pose.rotation.copy(), pose.translation.copy()


@dataclass(frozen=True, slots=True)
class Wall:
    """A Cartesian wall ``nᵀ p = offset`` drawn as a thin square plate."""

    name: str
    normal: FloatArray
    offset: float


def walls_of(constraints: list[object]) -> list[Wall]:
    """The planes of the ``cartesian_wall`` constraint configs among ``constraints``."""
    out: list[Wall] = []
    for c in constraints:
        if getattr(c, "kind", None) != "cartesian_wall":
            continue
        axis = getattr(c, "axis", None)
        normal = getattr(c, "normal", None)
        if axis is not None:
            n = np.eye(3)[{"x": 0, "y": 1, "z": 2}[axis]]
        elif normal is not None:
            n = np.asarray(normal, dtype=float)
            n = n / np.linalg.norm(n)
        else:
            continue
        for side in ("min", "max"):
            v = getattr(c, side, None)
            if v is not None:
                out.append(Wall(f"{getattr(c, 'name', 'wall')}_{side}", n, float(v)))
    return out


def plate_pose(normal: FloatArray, offset: float) -> tuple[FloatArray, FloatArray]:
    """Centre [m] and quaternion (xyzw) of a plate whose local z is ``normal``, at ``normal·offset``."""
    z = np.array([0.0, 0.0, 1.0])
    q = pin.Quaternion.FromTwoVectors(z, np.asarray(normal, dtype=float))
    return normal * offset, np.asarray(q.coeffs())



@dataclass(frozen=True, slots=True)
class Cone:
    """A rotational cone limit: the frame axis ``u = R u_local`` within ``max`` of ``reference``.

    Attributes:
        name: Constraint name.
        frame: Constrained frame (URDF name or role).
        axis: ``u_local``, unit, frame coordinates.
        reference: Cone axis ``a``, unit, base frame.
        max: Half-angle ``θ_max`` [rad].
        min: Inner half-angle ``θ_min`` [rad] (0: none).
    """

    name: str
    frame: str
    axis: FloatArray
    reference: FloatArray
    max: float
    min: float


_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def _unit(v: Any) -> FloatArray:
    a: FloatArray = np.asarray(_AXES[v] if isinstance(v, str) else v, dtype=np.float64)
    out: FloatArray = a / np.linalg.norm(a)
    return out


def cones_of(constraints: Sequence[object]) -> list[Cone]:
    """The ``rotational_cone`` constraint configs among ``constraints``."""
    from service.constraints.rotational_cone import RotationalConeConfig

    return [Cone(c.name, c.frame, _unit(c.axis), _unit(c.reference), float(c.max),
                 0.0 if c.min is None else float(c.min))
            for c in constraints if isinstance(c, RotationalConeConfig)]


def cone_lines(apex: FloatArray, axis: FloatArray, angle: float, length: float,
               n: int = 24) -> list[FloatArray]:
    """Wireframe of a cone: ``n`` generator lines from ``apex`` and the rim circle.

    Args:
        apex: Apex [m], shape (3,).
        axis: Unit cone axis, shape (3,).
        angle: Half-angle [rad], in (0, π).
        length: Slant length of the generators [m].
        n: Number of generators.

    Returns:
        ``n`` two-point strips ``(2, 3)`` and the closed rim ``(n + 1, 3)``; every rim point ``p``
        has ``∠(p - apex, axis) = angle`` and ``‖p - apex‖ = length``.
    """
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    phi = np.linspace(0.0, 2.0 * math.pi, n + 1)
    dirs = (math.cos(angle) * a[None, :]
            + math.sin(angle) * (np.cos(phi)[:, None] * e1[None, :] + np.sin(phi)[:, None] * e2[None, :]))
    rim = apex[None, :] + length * dirs
    return [np.vstack([apex, rim[i]]) for i in range(n)] + [rim]


@dataclass(frozen=True, slots=True)
class Shape:
    """An obstacle to draw (base frame of the robot, or the cell frame for scene obstacles).

    Attributes:
        name: Obstacle name.
        kind: ``sphere``, ``box`` or ``capsule``.
        center: Centre at ``t = 0`` [m].
        velocity: Constant velocity [m/s] (analytic obstacles; zero otherwise).
        radius: Sphere/capsule radius [m].
        half_sizes: Box half extents [m] (zeros otherwise).
        quaternion: Box orientation, xyzw.
        a: Capsule segment start [m] (capsules).
        b: Capsule segment end [m] (capsules).
    """

    name: str
    kind: str
    center: FloatArray
    velocity: FloatArray
    radius: float = 0.0
    half_sizes: FloatArray | None = None
    quaternion: FloatArray | None = None
    a: FloatArray | None = None
    b: FloatArray | None = None


def _rpy_quat(rpy: Sequence[float]) -> FloatArray:
    from service.constraints.analytic_obstacles import rpy_matrix

    return np.asarray(pin.Quaternion(rpy_matrix(rpy)).coeffs(), dtype=float)


def _shape(o: object, velocity: bool) -> Shape | None:
    from geometry.shapes import BoxObstacleConfig, CapsuleObstacleConfig, SphereObstacleConfig
    from service.constraints.analytic_obstacles import ObstacleBoxConfig, ObstacleSphereConfig

    zero = np.zeros(3)
    vel: FloatArray = zero
    if velocity and isinstance(o, ObstacleSphereConfig | ObstacleBoxConfig):
        vel = np.asarray(o.velocity, dtype=np.float64)
    if isinstance(o, ObstacleSphereConfig | SphereObstacleConfig):
        return Shape(o.name, "sphere", np.asarray(o.center, dtype=float), vel, radius=float(o.radius))
    if isinstance(o, ObstacleBoxConfig | BoxObstacleConfig):
        return Shape(o.name, "box", np.asarray(o.center, dtype=float), vel,
                     half_sizes=0.5 * np.asarray(o.size, dtype=float), quaternion=_rpy_quat(o.rpy))
    if isinstance(o, CapsuleObstacleConfig):
        a = np.asarray(o.a, dtype=float)
        b = np.asarray(o.b, dtype=float)
        return Shape(o.name, "capsule", 0.5 * (a + b), zero, radius=float(o.radius), a=a, b=b)
    return None


def shapes_of(constraints: Sequence[object]) -> list[Shape]:
    """Obstacles of the analytic ``obstacle`` constraint configs among ``constraints`` (base frame)."""
    from service.constraints.obstacle import ObstacleConfig

    out: list[Shape] = []
    for c in constraints:
        if not isinstance(c, ObstacleConfig) or c.source != "analytic" or c.geometry is None:
            continue
        out += [s for o in c.geometry.obstacles if (s := _shape(o, velocity=True)) is not None]
    return out


def scene_shapes(scene: Any) -> list[Shape]:
    """Static obstacles of a collision-scene config (`geometry.distance.SceneConfig`, cell frame)."""
    return [s for o in scene.obstacles if (s := _shape(o, velocity=False)) is not None]


def base_pose(scene: Any, robot: str) -> tuple[FloatArray, FloatArray]:
    """Position [m] and quaternion (xyzw) of ``robot``'s base in the cell.

    Args:
        scene: The cell's collision-scene config (`geometry.distance.SceneConfig`) or None.
        robot: Robot name.

    Returns:
        The scene's base pose of the robot; the identity without a scene or when the robot is
        not in it.
    """
    for r in scene.robots if scene is not None else ():
        if r.name == robot:
            return np.asarray(r.base_position, dtype=float), _rpy_quat(r.base_rpy)
    return np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True, slots=True)
class Path3D:
    """A TIMC waypoint path.

    Attributes:
        name: Task name.
        points: Waypoints [m], shape (n_w, 3), base frame.
        r_i: Inner radius [m].
        r_e: Outer radius [m].
        r_d: Disappearance radius [m].
    """

    name: str
    points: FloatArray
    r_i: float
    r_e: float
    r_d: float


def paths_of(tasks: Sequence[object]) -> list[Path3D]:
    """The waypoint paths of the ``timc`` task configs among ``tasks``."""
    from service.tasks.timc import TimcTaskConfig

    return [Path3D(t.name, np.asarray(t.path.build().points, dtype=float), t.r_i, t.r_e, t.r_d)
            for t in tasks if isinstance(t, TimcTaskConfig)]


@dataclass(frozen=True, slots=True)
class Plane:
    """A rotational plane limit: the frame axis ``u = R u_local`` within ``[min, max]`` of a plane.

    The signed angle ``θ_s = atan2(u·n, ‖u × n‖)``: ``θ_s = max`` is the cone of half-angle
    ``90° - max`` about ``n``, ``θ_s = min`` the one of ``90° - min``.

    Attributes:
        name: Constraint name.
        frame: Constrained frame (URDF name or role).
        axis: ``u_local``, unit, frame coordinates.
        normal: Plane normal ``n``, unit, base frame.
        max: Upper bound of ``θ_s`` [rad].
        min: Lower bound of ``θ_s`` [rad].
    """

    name: str
    frame: str
    axis: FloatArray
    normal: FloatArray
    max: float
    min: float

    def boundary_angles(self) -> tuple[float, float]:
        """Half-angles [rad] about ``normal`` of the cones ``θ_s = max`` and ``θ_s = min``."""
        return 0.5 * math.pi - self.max, 0.5 * math.pi - self.min


def planes_of(constraints: Sequence[object]) -> list[Plane]:
    """The ``rotational_plane`` constraint configs among ``constraints``."""
    from service.constraints.rotational_plane import RotationalPlaneConfig

    return [Plane(c.name, c.frame, _unit(c.axis), _unit(c.normal), float(c.max),
                  -float(c.max) if c.min is None else float(c.min))
            for c in constraints if isinstance(c, RotationalPlaneConfig)]


@dataclass(frozen=True, slots=True)
class Body:
    """A robot body of an analytic obstacle constraint, fixed to a frame.

    Attributes:
        constraint: Constraint name.
        name: Body name.
        frame: Robot frame (URDF name or role).
        kind: ``sphere`` or ``capsule``.
        a: Sphere centre, or capsule segment start [m], frame coordinates.
        b: Capsule segment end [m], frame coordinates (None for spheres).
        radius: Radius [m].
    """

    constraint: str
    name: str
    frame: str
    kind: str
    a: FloatArray
    b: FloatArray | None
    radius: float

    def placed(self, R: FloatArray, p: FloatArray) -> Shape:
        """The body as a shape in the base frame, for the frame pose ``(R, p)`` [-, m]."""
        a = p + R @ self.a
        if self.b is None:
            return Shape(self.name, "sphere", a, np.zeros(3), radius=self.radius)
        b = p + R @ self.b
        return Shape(self.name, "capsule", 0.5 * (a + b), np.zeros(3), radius=self.radius, a=a, b=b)


def bodies_of(constraints: Sequence[object]) -> list[Body]:
    """Robot bodies of the analytic ``obstacle`` constraint configs among ``constraints``."""
    from service.constraints.analytic_obstacles import RobotCapsuleConfig, RobotSphereConfig
    from service.constraints.obstacle import ObstacleConfig

    out: list[Body] = []
    for c in constraints:
        if not isinstance(c, ObstacleConfig) or c.source != "analytic" or c.geometry is None:
            continue
        for b in c.geometry.bodies:
            if isinstance(b, RobotSphereConfig):
                out.append(Body(c.name, b.name, b.frame, "sphere", np.asarray(b.center, dtype=float), None,
                                float(b.radius)))
            elif isinstance(b, RobotCapsuleConfig):
                out.append(Body(c.name, b.name, b.frame, "capsule", np.asarray(b.a, dtype=float),
                                np.asarray(b.b, dtype=float), float(b.radius)))
    return out


@dataclass(frozen=True, slots=True)
class ReferencePath:
    """The waypoints of a Cartesian position task's ``waypoints`` or ``polygon`` reference.

    Attributes:
        name: Task name.
        task: Index of the task in the stack.
        points: Waypoints [m], shape (n_w, 3), base frame; offsets from the position at reset
            when ``relative``.
        relative: The points are offsets (placed once the task's target is known, `anchored`).
    """

    name: str
    task: int
    points: FloatArray
    relative: bool

    def anchored(self, index: int, target: FloatArray) -> FloatArray:
        """The placed points, given that waypoint ``index`` is at ``target`` [m]."""
        if not self.relative:
            return self.points
        out: FloatArray = self.points + (np.asarray(target, dtype=float) - self.points[index])
        return out


def reference_paths_of(tasks: Sequence[object]) -> list[ReferencePath]:
    """The waypoint references of the ``cartesian_position`` task configs among ``tasks``."""
    from service.references.waypoints import WaypointReference
    from service.tasks.cartesian_position import CartesianPositionTaskConfig

    out: list[ReferencePath] = []
    for i, t in enumerate(tasks):
        if not isinstance(t, CartesianPositionTaskConfig) or t.reference is None:
            continue
        ref = t.reference.build(3, None)
        if isinstance(ref, WaypointReference):
            out.append(ReferencePath(t.name, i, ref.points.copy(), ref.relative))
    return out
