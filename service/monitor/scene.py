"""What the monitor draws in 3D for one robot: link capsules, skeleton and TCP, from joint positions.

The capsules are the URDF's ``<collision name="capsule">`` cylinders, read as capsules (radius =
cylinder radius, length = distance between the hemisphere centres), as the robot description
documents. Poses come from pinocchio forward kinematics of the monitored joint positions.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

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
