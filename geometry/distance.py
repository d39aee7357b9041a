"""Minimum distances and nearest points of a robot cell's collision shapes (python-fcl).

A `CollisionScene` holds every robot's link capsules (placed at the robot's base in the cell) and
the static obstacles, and a fixed list of pairs. Its FCL objects are built once. Each cycle the
robots are placed, either from their joint states (the geometry process:
`CollisionScene.attach_model` once, then per cycle `CollisionScene.set_joint_state` of every robot
and `CollisionScene.compute`) or from one `ModelSnapshot` per robot (`CollisionScene.update`, the
in-process sources), and then:

1. **Placement**: every capsule is fixed to a frame with pose ``(R, p)`` in the cell; its segment
   ends are ``p + R a`` for all capsules at once. Joint states: one
   ``pinocchio.forwardKinematics`` call per robot gives all joint poses (`LinkKinematics`, the
   base folded into the model, read through views of pinocchio's buffers), and the capsule ends
   are stored in their joint frames. Snapshots: the link frames' poses and the base.
2. **Broad phase** (``broad_phase: true``): every pair's bounding spheres (centre: segment
   midpoint or box centre; radius: half length + radius), ``‖c_i - c_j‖² <= (cutoff + r_i +
   r_j)²`` for all pairs in three array operations (the differences as one product with the
   pairs' incidence matrix); capsule-box pairs: the capsule centre's distance to the box within
   ``cutoff`` plus its bounding radius. Pairs out of range cost nothing more; only the capsules
   of the remaining pairs get their FCL transform.
3. **Narrow phase** (``narrow_phase``): capsule-capsule and capsule-sphere pairs (a sphere is a
   capsule of length 0). ``fcl``: ``fcl.distance`` per pair, whose capsule-capsule routine is exact
   and signed. ``batch``: the same exact solution for all near pairs at once in a few array
   operations (the segments' nearest points from the clamped normal equations: the interior
   stationary point, clamped to the unit square along the boundary edge it leaves by; then the
   surface points ``c ± r n`` along the centre line ``n``), without FCL's per-pair Python calls
   and transforms. Both are checked against an independent segment-segment solution in
   ``tests/geometry`` and agree with each other to 1e-9 m. Capsule-box pairs do not use FCL:
   python-fcl 0.7 runs GJK/EPA for them, measured here off by up to 2e-5 m in distance, 1.5 mm in
   the nearest points and 5 cm in penetration depth on random poses; they use the exact
   segment-box minimisation of `service.constraints.analytic_obstacles` instead.
4. **Rows** (`CollisionScene.write_rows`): only the rows in range are filled, and only for them
   the obstacle point's velocity is computed.

The broad phase never changes a result: a pair farther than ``cutoff`` is out of range (``None``)
with or without it.

**Signed distance.** Apart: ``d = ‖x_o - x_r‖``. Penetrating: ``d < 0`` is minus the depth (for
capsules the segment distance minus both radii); then ``x_r`` is the robot's surface point inside
the obstacle and ``x_o`` the obstacle's surface point inside the robot, so ``x_o - x_r`` points
from the obstacle into the robot (the obstacle constraint flips it, `CriticalPoint`). Crossing
segment axes (distance ``-r_1 - r_2``) have no defined direction; FCL then picks one.

**Obstacle point velocity.** On another robot (or the robot itself, self-collision): the twist
``[v_o; ω]`` of the frame the obstacle's shape is fixed to (joint states: pinocchio's joint
velocity ``data.v`` in the joint frame; snapshots: the link frame's ``J q̇``), ``v = v_o + ω × r``
in the cell axes with ``r`` from the frame origin to the point: the other robot's point Jacobian
times its joint velocities. Moving obstacles without encoders: finite differences
of the poses given to `CollisionScene.set_obstacle_pose`. Fixed obstacles: zero.

**Frames.** Critical points of a robot are returned in that robot's base frame (the frame of its
model's Jacobians); `CollisionScene.world_points` gives the cell-frame points of the last cycle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import fcl
import numpy as np
import pinocchio as pin
from pydantic import Field, ValidationInfo, field_validator, model_validator

from geometry.kinematics import LinkKinematics
from geometry.shapes import (
    LinkCapsule,
    ObstacleShape,
    RobotShapes,
    StaticObstacleConfig,
    load_robot_shapes,
    obstacle_shape,
)
from service.config.base import AngleList, StrictModel, resolve_file
from service.constraints.analytic_obstacles import _segment_box_nearest, box_nearest, rpy_matrix
from service.constraints.critical_point import CriticalPoint
from service.errors import ConfigError, PhriError, check_shape
from service.model.snapshot import FloatArray, ModelSnapshot


def _axis_quaternions(ends: FloatArray, out: FloatArray) -> None:
    """Unit quaternions ``(w, x, y, z)`` turning z onto each segment's axis (FCL's capsule axis).

    Half-way between z and the axis ``a``: ``q ∝ (‖a‖ + a_z, -a_y, a_x, 0)`` (``q ∝ (1 + z·u, z × u)``
    scaled by ``‖a‖``); ``a`` along -z turns about x; a point segment keeps the identity.

    Args:
        ends: Segment ends, shape (n, 2, 3).
        out: Quaternions, shape (n, 4), written in place.
    """
    axis = ends[:, 1] - ends[:, 0]
    length = np.sqrt(np.einsum("ij,ij->i", axis, axis))
    np.add(length, axis[:, 2], out=out[:, 0])
    np.negative(axis[:, 1], out=out[:, 1])
    out[:, 2] = axis[:, 0]
    out[:, 3] = 0.0
    bad = out[:, 0] <= 1e-9 * length
    if bad.any():
        out[bad] = np.where((length[bad] > 0.0)[:, None], (0.0, 1.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    out /= np.sqrt(np.einsum("ij,ij->i", out, out))[:, None]


class SceneRobotConfig(StrictModel):
    """One robot of the collision scene.

    Attributes:
        name: Robot name (no ``/`` or ``.``).
        urdf: URDF with the link capsules (relative paths resolve against the YAML's folder).
        base_position: Base origin in the cell frame [m].
        base_rpy: Base orientation in the cell frame, roll, pitch, yaw [rad].
        avoid: Names of the obstacles and robots whose shapes this robot keeps away from (one row
            per own capsule and their shape); default all obstacles and all other robots; ``[]``
            for a robot that only is an obstacle.
        self_collision: Add rows between own capsules whose links are more than
            ``self_adjacent`` movable joints apart.
        self_adjacent: Own links at most this many movable joints apart are never paired.
        exclude: ``[capsule, obstacle]`` rows to leave out, the obstacle named as in the pair
            names (``table``, ``r2.iiwa_link_5``).
    """

    name: str = Field(pattern=r"^[^/.]+$")
    urdf: Path
    base_position: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    base_rpy: AngleList = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    avoid: list[str] | None = None
    self_collision: bool = False
    self_adjacent: int = Field(default=1, ge=1)
    exclude: list[tuple[str, str]] = Field(default_factory=list)

    @field_validator("urdf", mode="before")
    @classmethod
    def _resolve_urdf(cls, value: Any, info: ValidationInfo) -> Any:
        return resolve_file(value, info, "URDF file")

    @field_validator("base_position", "base_rpy")
    @classmethod
    def _vec(cls, value: list[float]) -> list[float]:
        if len(value) != 3 or not all(math.isfinite(v) for v in value):
            raise ValueError(f"expected 3 finite numbers, got {value}")
        return value


class SceneConfig(StrictModel):
    """Robots, obstacles and the distance settings of a collision scene.

    Attributes:
        robots: Robots (names unique).
        obstacles: Static or moving obstacles (names unique, distinct from robot names).
        cutoff: Pairs farther apart than this are out of range (no critical point) [m].
        broad_phase: Skip pairs whose bounding-sphere lower bound exceeds ``cutoff``.
        narrow_phase: ``fcl`` (python-fcl per pair) or ``batch`` (all capsule pairs at once).
    """

    robots: list[SceneRobotConfig] = Field(min_length=1)
    obstacles: list[StaticObstacleConfig] = Field(default_factory=list)
    cutoff: float = Field(default=0.3, gt=0.0)
    broad_phase: bool = True
    narrow_phase: Literal["fcl", "batch"] = "fcl"

    @model_validator(mode="after")
    def _names(self) -> SceneConfig:
        names = [r.name for r in self.robots] + [o.name for o in self.obstacles]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"duplicate robot/obstacle names {dup}")
        for r in self.robots:
            unknown = sorted(set(r.avoid or ()) - set(names))
            if unknown:
                raise ValueError(f"robots.{r.name}.avoid: unknown names {unknown}; known: {names}")
        return self

    def build(self) -> CollisionScene:
        """Load the robots' shapes and create the scene."""
        return CollisionScene(self)


@dataclass(slots=True)
class _Robot:
    name: str
    R: FloatArray
    p: FloatArray
    shapes: RobotShapes
    links: tuple[str, ...]
    first: int  # index of its first capsule in the scene's object arrays
    link_R: FloatArray  # (nlinks, 3, 3) buffer
    link_p: FloatArray  # (nlinks, 3) buffer
    cap_link: Any  # (ncap,) link index of each capsule
    ends_local: FloatArray  # (ncap, 2, 3)
    t: float = 0.0
    identity_base: bool = False
    link_v: FloatArray = field(default_factory=lambda: np.zeros((0, 6)))
    row_pair: Any = None
    row_swapped: Any = None
    row_obstacle: Any = None
    kin: LinkKinematics | None = None  # joint-state path (`CollisionScene.attach_model`)
    cap_joint: Any = None  # (ncap,) parent joint of each capsule's link (joint-state path)
    ends_joint: FloatArray | None = None  # (ncap, 2, 3) ends in joint frames (base folded in)
    source: str = ""  # "snapshot" or "joints": which ends `_ends_src` holds
    views: Any = None  # its capsules' slices of the scene's (R, p, twist, time) arrays


_CROSS_A = np.array([[1, 2, 0], [2, 0, 1]])
_CROSS_B = np.array([[2, 0, 1], [1, 2, 0]])
"""``(a × b)_i = a_{A0,i} b_{B0,i} - a_{A1,i} b_{B1,i}``: index pairs of the cross product."""


class _RowWork:
    """Scratch of `CollisionScene.write_rows` for one robot's ``m`` rows."""

    def __init__(self, swapped: Any) -> None:
        m = len(swapped)
        self.shape_out = (m, 12)
        self.ok = np.zeros(m, dtype=bool)
        self.ends = np.zeros((m, 2), dtype=np.intp)  # rows of the flat (2 npair, 3) pair points


@dataclass(slots=True)
class _Row:
    name: str
    frame: str
    pair: int
    swapped: bool  # the robot's capsule is the pair's second object
    obstacle: int  # object index of the obstacle side


class CollisionScene:
    """Link capsules of the cell's robots and obstacles, with distances of the configured pairs.

    Args:
        cfg: The scene configuration.

    Raises:
        ConfigError: If an ``exclude`` entry names an unknown row.
        ModelError: If a URDF has collision geometry that is not a capsule or sphere.
    """

    def __init__(self, cfg: SceneConfig) -> None:
        self.cfg = cfg
        self.cutoff = float(cfg.cutoff)
        self.broad_phase = bool(cfg.broad_phase)
        self.batch = cfg.narrow_phase == "batch"
        self._robots: list[_Robot] = []
        caps: list[tuple[int, LinkCapsule]] = []
        for k, rc in enumerate(cfg.robots):
            shapes = load_robot_shapes(rc.urdf)
            links = tuple(dict.fromkeys(c.link for c in shapes.capsules))
            n = len(shapes.capsules)
            self._robots.append(_Robot(
                rc.name, rpy_matrix(rc.base_rpy), np.array(rc.base_position, dtype=float), shapes, links,
                len(caps), np.zeros((len(links), 3, 3)), np.zeros((len(links), 3)),
                np.array([links.index(c.link) for c in shapes.capsules], dtype=np.intp),
                np.array([[c.a, c.b] for c in shapes.capsules]).reshape(n, 2, 3),
            ))
            self._robots[-1].identity_base = not (any(rc.base_position) or any(rc.base_rpy))
            caps.extend((k, c) for c in shapes.capsules)
        self._ncap = len(caps)
        self._statics: list[ObstacleShape] = [obstacle_shape(o) for o in cfg.obstacles]
        n_obj = self._ncap + len(self._statics)
        self.names: list[str] = [f"{self._robots[k].name}.{c.name}" for k, c in caps] + [
            s.name for s in self._statics
        ]
        self._owner = np.array([k for k, _ in caps] + [-1] * len(self._statics), dtype=np.intp)
        self._radius = np.array([c.radius for _, c in caps] + [s.radius for s in self._statics])
        self._link = [c.link for _, c in caps] + [""] * len(self._statics)
        self._is_box = np.array([False] * self._ncap + [s.half_extents is not None for s in self._statics])
        self._ends = np.zeros((n_obj, 2, 3))  # world segment ends (boxes: centre twice)
        self._centre = np.zeros((n_obj, 3))
        self._quat = np.zeros((self._ncap, 4))
        self._bound = np.zeros(n_obj)
        for i, (_, c) in enumerate(caps):
            self._bound[i] = 0.5 * float(np.linalg.norm(c.b - c.a)) + c.radius
        # Static / moving obstacles: pose (R, p), finite-difference twist, pose time.
        self._obs_R = np.array([s.R for s in self._statics]).reshape(-1, 3, 3)
        self._obs_p = np.array([s.p for s in self._statics]).reshape(-1, 3)
        self._obs_v = np.zeros((len(self._statics), 6))
        self._obs_t = np.full(len(self._statics), -math.inf)
        # Per object: pose (R, p) in the cell frame of the frame it is fixed to (a link or joint
        # frame, the obstacle's frame), that frame's twist [v_o; ω] in its own axes, its ends in
        # that frame, and the time of its state (inf: fixed obstacle).
        self._obj_R = np.tile(np.eye(3), (n_obj, 1, 1))
        self._obj_p = np.zeros((n_obj, 3))
        self._obj_L = np.zeros((n_obj, 6))
        self._ends_src = np.zeros((self._ncap, 2, 3))
        self._time = np.full(n_obj, math.inf)
        for rob in self._robots:
            sl = slice(rob.first, rob.first + len(rob.cap_link))
            rob.views = (self._obj_R[sl], self._obj_p[sl], self._obj_L[sl], self._time[sl])
        self._fcl: list[fcl.CollisionObject | None] = []
        for _, c in caps:
            geom = fcl.Capsule(c.radius, float(np.linalg.norm(c.b - c.a)))
            self._fcl.append(fcl.CollisionObject(geom, fcl.Transform()))
        for j, s in enumerate(self._statics):
            i = self._ncap + j
            if s.half_extents is None:
                self._bound[i] = 0.5 * float(np.linalg.norm(s.b - s.a)) + s.radius
                self._fcl.append(fcl.CollisionObject(
                    fcl.Capsule(s.radius, float(np.linalg.norm(s.b - s.a))), fcl.Transform()))
            else:
                self._bound[i] = float(np.linalg.norm(s.half_extents))
                self._fcl.append(None)
            self._place_static(j)
        self._build_pairs()
        npair = len(self._pi)
        self._dist = np.zeros(npair)
        self._pts = np.zeros((npair, 2, 3))
        self._near = np.zeros(npair, dtype=bool)
        self._valid = np.zeros(npair, dtype=bool)
        for rob in self._robots:
            rob_rows = self._rows[rob.name]
            rob.row_pair = np.array([r.pair for r in rob_rows], dtype=np.intp)
            rob.row_swapped = np.array([r.swapped for r in rob_rows], dtype=bool)
            rob.row_obstacle = np.array([r.obstacle for r in rob_rows], dtype=np.intp)
            rob.link_v = np.zeros((len(rob.links), 6))
        self._rowbuf = {rob.name: _RowWork(rob.row_swapped) for rob in self._robots}
        for rob in self._robots:
            sw, g2 = rob.row_swapped.astype(np.intp), 2 * rob.row_pair
            self._rowbuf[rob.name].ends[:] = np.stack([g2 + sw, g2 + 1 - sw], axis=1)
        self._pair_cap = ~self._pair_box
        self._pair_list = list(zip(self._pi.tolist(), self._pj.tolist(), self._pair_box.tolist(),
                                   strict=True))
        # FCL narrow phase: the two objects of every capsule pair (None for capsule-box pairs), and
        # which robot capsules each pair uses
        self._pair_objs = [(self._fcl[i], self._fcl[k]) if not box else None
                           for i, k, box in self._pair_list]
        self._pair_caps = np.zeros((npair, self._ncap), dtype=bool)
        for g, (i, k, _) in enumerate(self._pair_list):
            self._pair_caps[g, [x for x in (i, k) if x < self._ncap]] = True
        self._touch_caps = np.zeros(self._ncap, dtype=bool)
        self._cap_near = np.zeros(npair, dtype=bool)
        # broad phase: pair incidence (+1 at i, -1 at j), squared reach (cutoff + r_i + r_j)²
        self._incidence = np.zeros((npair, n_obj))
        self._incidence[np.arange(npair), self._pi] = 1.0
        self._incidence[np.arange(npair), self._pj] = -1.0
        self._reach2 = (self.cutoff + self._bound[self._pi] + self._bound[self._pj]) ** 2
        self._gap = np.zeros((npair, 3))
        nc = self._ncap
        self._compute_views = (self._ends[:nc], self._obj_R[:nc].transpose(0, 2, 1), self._obj_p[:nc, None],
                               self._ends[:, 0], self._ends[:, 1])
        self._sq = np.zeros(npair)
        bi = np.flatnonzero(self._pair_box)
        self._box_g = bi
        self._box_i = self._pi[bi]
        self._box_j = self._pj[bi] - self._ncap
        self._box_h = np.array([self._statics[j].half_extents for j in self._box_j]).reshape(-1, 3)
        self._box_reach2 = (self.cutoff + self._bound[self._box_i]) ** 2
        self._reach2[bi] = math.inf
        self._request = fcl.DistanceRequest(enable_nearest_points=True)
        self._result = fcl.DistanceResult()
        self._states: dict[str, ModelSnapshot] = {}
        self._r = np.zeros(3)
        self._v = np.zeros(3)

    # ---------------------------------------------------------------- construction helpers
    def _build_pairs(self) -> None:
        index: dict[tuple[int, int], int] = {}
        pi: list[int] = []
        pj: list[int] = []
        self._rows: dict[str, list[_Row]] = {}
        robot_names = [r.name for r in self._robots]
        for k, (rob, rc) in enumerate(zip(self._robots, self.cfg.robots, strict=True)):
            avoid = set(rc.avoid) if rc.avoid is not None else None
            rows: list[_Row] = []
            caps = rob.shapes.capsules
            for ci, cap in enumerate(caps):
                me = rob.first + ci
                others: list[int] = []
                for j, s in enumerate(self._statics):
                    if avoid is None or s.name in avoid:
                        others.append(self._ncap + j)
                for m, other in enumerate(self._robots):
                    if m != k and (avoid is None or robot_names[m] in avoid):
                        others.extend(range(other.first, other.first + len(other.shapes.capsules)))
                if rc.self_collision:
                    for cj in range(ci):
                        if rob.shapes.joints_between(cap.link, caps[cj].link) > rc.self_adjacent:
                            others.append(rob.first + cj)
                for o in others:
                    name = f"{cap.name}/{self.names[o]}"
                    if (cap.name, self.names[o]) in rc.exclude:
                        continue
                    key = (min(me, o), max(me, o))
                    if key not in index:
                        index[key] = len(pi)
                        pi.append(me)
                        pj.append(o)
                    g = index[key]
                    rows.append(_Row(name, cap.link, g, pi[g] != me, o))
            for cap_name, obs in rc.exclude:
                known = any(c.name == cap_name for c in caps) and obs in self.names
                if not known:
                    raise ConfigError(
                        f"robots.{rob.name}.exclude: [{cap_name}, {obs}] names no capsule/obstacle; "
                        f"capsules: {[c.name for c in caps]}"
                    )
            self._rows[rob.name] = rows
        self._pi = np.array(pi, dtype=np.intp)
        self._pj = np.array(pj, dtype=np.intp)
        self._pair_box = self._is_box[self._pj] if len(pj) else np.zeros(0, dtype=bool)

    def _place_static(self, j: int) -> None:
        s, i = self._statics[j], self._ncap + j
        R, p = self._obs_R[j], self._obs_p[j]
        self._ends[i, 0] = p + R @ s.a
        self._ends[i, 1] = p + R @ s.b
        self._centre[i] = 0.5 * (self._ends[i, 0] + self._ends[i, 1])
        self._obj_R[i] = R
        self._obj_p[i] = p
        self._obj_L[i, :3] = self._obs_v[j, :3] @ R
        self._obj_L[i, 3:] = self._obs_v[j, 3:] @ R
        self._time[i] = self._obs_t[j] if self._obs_t[j] > -math.inf else math.inf
        obj = self._fcl[i]
        if obj is not None:
            q = np.zeros((1, 4))
            _axis_quaternions(self._ends[i: i + 1], q)
            obj.setQuatRotation(q[0])
            obj.setTranslation(self._centre[i].copy())

    # ---------------------------------------------------------------- queries
    @property
    def robots(self) -> tuple[str, ...]:
        """Robot names in config order."""
        return tuple(r.name for r in self._robots)

    def _robot(self, name: str) -> _Robot:
        for r in self._robots:
            if r.name == name:
                return r
        raise PhriError(f"no robot {name!r} in the scene; robots: {list(self.robots)}")

    def frames(self, robot: str) -> tuple[str, ...]:
        """URDF link frames carrying capsules of ``robot`` (its model must track them all)."""
        return self._robot(robot).links

    def pair_names(self, robot: str) -> tuple[str, ...]:
        """``"capsule/obstacle"`` of every row of ``robot``, in row order.

        Row order: own capsules in URDF order; for each, the avoided obstacles in config order,
        then the capsules of the avoided robots (config order, URDF order), then the own proximal
        capsules (self-collision). Obstacles on robots are named ``"<robot>.<capsule>"``.
        """
        return tuple(r.name for r in self._rows[self._robot(robot).name])

    def row_frames(self, robot: str) -> tuple[str, ...]:
        """Link frame of every row of ``robot`` (the frame its critical point is fixed to)."""
        return tuple(r.frame for r in self._rows[self._robot(robot).name])

    @property
    def pair_count(self) -> int:
        """Number of distinct geometric pairs (rows of two robots on one pair share it)."""
        return len(self._pi)

    @property
    def near_count(self) -> int:
        """Pairs that passed the broad phase in the last update."""
        return int(self._near.sum())

    def set_obstacle_pose(self, name: str, R: FloatArray, p: FloatArray, t: float) -> None:
        """Move an obstacle marked ``moving`` (an object without encoders) to a new pose.

        The obstacle's twist is the finite difference of this pose and the previous one (zero
        after the first), ``v = Δp / Δt``, ``ω = log(R R_prevᵀ) / Δt``.

        Args:
            name: Obstacle name.
            R: Orientation in the cell frame, shape (3, 3).
            p: Position of its origin (sphere/box centre, capsule midpoint) [m], shape (3,).
            t: Time of the pose [s].

        Raises:
            PhriError: If the obstacle is unknown, not moving, or time does not advance.
        """
        j = next((j for j, s in enumerate(self._statics) if s.name == name), None)
        if j is None or not self._statics[j].moving:
            raise PhriError(f"obstacle {name!r} is not a moving obstacle of the scene")
        if self._obs_t[j] > -math.inf:
            dt = t - float(self._obs_t[j])
            if not dt > 0.0:
                raise PhriError(f"obstacle {name!r}: pose time must advance, got dt = {dt}")
            self._obs_v[j, :3] = (p - self._obs_p[j]) / dt
            self._obs_v[j, 3:] = pin.log3(R @ self._obs_R[j].T) / dt
        self._obs_R[j] = R
        self._obs_p[j] = p
        self._obs_t[j] = t
        self._place_static(j)

    # ---------------------------------------------------------------- per cycle
    def attach_model(self, robot: str, model: pin.Model) -> None:
        """Give ``robot`` its pinocchio model for the joint-state path (`set_joint_state`).

        The scene keeps its own copy (`LinkKinematics`, the base placement folded in) and maps
        every capsule to the parent joint of its link.

        Args:
            robot: Robot name.
            model: The robot's pinocchio model (the joints its states carry).

        Raises:
            PhriError: If the robot is unknown.
            ModelError: If a capsule's link is not a frame of the model.
        """
        rob = self._robot(robot)
        kin = LinkKinematics(model, rob.R, rob.p)
        n = len(rob.cap_link)
        cap_joint = np.zeros(n, dtype=np.intp)
        ends = np.zeros((n, 2, 3))
        for ci in range(n):
            j, R_jf, p_jf = kin.joint_of_frame(rob.links[int(rob.cap_link[ci])])
            cap_joint[ci] = j
            ends[ci] = rob.ends_local[ci] @ R_jf.T + p_jf
            if j == 0:  # fixed to the universe: oMi[0] is the identity, the base goes into the ends
                ends[ci] = ends[ci] @ rob.R.T + rob.p
        rob.kin, rob.cap_joint, rob.ends_joint = kin, cap_joint, ends
        rob.source = ""

    def set_joint_state(self, robot: str, q: FloatArray, dq: FloatArray, t: float) -> None:
        """Place ``robot``'s capsules at ``(q, q̇)`` (one forward-kinematics call) for `compute`.

        Args:
            robot: Robot name (with a model from `attach_model`).
            q: Joint positions [rad], shape (nq,).
            dq: Joint velocities [rad/s], shape (nv,).
            t: Time of the state [s].

        Raises:
            PhriError: If the robot is unknown or has no model attached.
        """
        rob = self._robot(robot)
        kin = rob.kin
        if kin is None or rob.ends_joint is None:
            raise PhriError(f"robot {robot!r}: no model attached (CollisionScene.attach_model)")
        kin.update(q, dq)
        R, p, L, tm = rob.views
        if rob.source != "joints":
            self._ends_src[rob.first: rob.first + len(rob.cap_link)] = rob.ends_joint
            rob.source = "joints"
        cj = rob.cap_joint
        kin.R.take(cj, axis=0, out=R)
        kin.p.take(cj, axis=0, out=p)
        kin.v_local.take(cj, axis=0, out=L)
        tm.fill(t)
        rob.t = t

    def update(self, states: Mapping[str, ModelSnapshot]) -> None:
        """Place every robot at its snapshot and compute the distances of all pairs in range.

        Args:
            states: Snapshot of every robot of the scene (tracking `frames` of that robot).

        Raises:
            PhriError: If a robot's snapshot is missing or lacks a frame.
        """
        for rob in self._robots:
            snap = states.get(rob.name)
            if snap is None:
                raise PhriError(f"no state of robot {rob.name!r}; got {sorted(states)}")
            self._states[rob.name] = snap
            rob.t = snap.t
            frames = snap.frames
            for li, link in enumerate(rob.links):
                f = frames.get(link)
                if f is None:
                    raise PhriError(f"robot {rob.name!r}: snapshot does not track frame {link!r}")
                rob.link_R[li] = f.R
                rob.link_p[li] = f.p
                rob.link_v[li] = f.v
            n = len(rob.cap_link)
            sl = slice(rob.first, rob.first + n)
            if rob.source != "snapshot":
                self._ends_src[sl] = rob.ends_local
                rob.source = "snapshot"
            cl = rob.cap_link
            R, p, L = self._obj_R[sl], self._obj_p[sl], self._obj_L[sl]
            np.take(rob.link_R, cl, axis=0, out=R)
            np.take(rob.link_p, cl, axis=0, out=p)
            if not rob.identity_base:
                np.matmul(rob.R, R, out=R)
                p[...] = p @ rob.R.T + rob.p
            # the link twist (base axes) in the link's own axes: ω_link = R_linkᵀ R_b ω_b etc.
            tw = rob.link_v[cl].reshape(n, 2, 3)
            if not rob.identity_base:
                tw = tw @ rob.R.T
            np.matmul(tw, R, out=L.reshape(n, 2, 3))
            self._time[sl] = snap.t
        self.compute()

    def compute(self) -> None:
        """Distances of all pairs in range at the robots' current placements.

        Called by `update`; after `set_joint_state` of every robot, call it directly.
        """
        centre = self._centre
        cap_ends, cap_RT, cap_p, e0, e1 = self._compute_views
        np.matmul(self._ends_src, cap_RT, out=cap_ends)
        cap_ends += cap_p
        np.add(e0, e1, out=centre)
        centre *= 0.5
        near = self._near
        if self.broad_phase:
            # ‖c_i - c_j‖² <= (cutoff + r_i + r_j)²: the pair differences as one product with the
            # pairs' incidence matrix (+1 at i, -1 at j)
            gap, sq = self._gap, self._sq
            np.matmul(self._incidence, centre, out=gap)
            np.einsum("ij,ij->i", gap, gap, out=sq)
            np.less_equal(sq, self._reach2, out=near)
            if self._box_g.size:
                # capsule-box: distance of the capsule's centre to the box within cutoff + its radius
                j = self._box_j
                local = np.einsum("ki,kij->kj", centre[self._box_i] - self._obs_p[j], self._obs_R[j])
                out = np.maximum(np.abs(local) - self._box_h, 0.0)
                near[self._box_g] = np.einsum("ij,ij->i", out, out) <= self._box_reach2
        else:
            near[:] = True
        pi, pj = self._pi, self._pj
        dist, pts = self._dist, self._pts
        if self.batch:
            np.logical_and(near, self._pair_cap, out=self._cap_near)
            sel = np.flatnonzero(self._cap_near)
            if sel.size:
                self._segments(sel)
            if self._box_g.size:
                for g in self._box_g[near[self._box_g]].tolist():
                    dist[g] = self._capsule_box(int(pi[g]), int(pj[g]), pts[g])
            np.less_equal(dist, self.cutoff, out=self._valid)
            self._valid &= near
            return
        sel = near.nonzero()[0]
        if sel.size:
            self._place_capsules(sel)
        req, res = self._request, self._result
        big = 1.7976931348623157e308
        distance = fcl.distance
        objs = self._pair_objs
        for g in sel.tolist():
            ab = objs[g]
            if ab is None:
                dist[g] = self._capsule_box(int(pi[g]), int(pj[g]), pts[g])
                continue
            res.min_distance = big
            dist[g] = distance(ab[0], ab[1], req, res)
            pts[g] = res.nearest_points
        np.less_equal(dist, self.cutoff, out=self._valid)
        self._valid &= near

    def _segments(self, sel: Any) -> None:
        """Batch narrow phase: exact capsule-capsule distances and surface points of pairs ``sel``."""
        i, k = self._pi[sel], self._pj[sel]
        e = self._ends
        p1, p2 = e[i, 0], e[k, 0]
        d1, d2 = e[i, 1] - p1, e[k, 1] - p2
        r = p1 - p2
        a = np.einsum("ij,ij->i", d1, d1)
        b = np.einsum("ij,ij->i", d1, d2)
        c = np.einsum("ij,ij->i", d1, r)
        ee = np.einsum("ij,ij->i", d2, d2)
        f = np.einsum("ij,ij->i", d2, r)
        pa, pe = a <= 1e-18, ee <= 1e-18  # point segments (spheres)
        a_ = np.where(pa, 1.0, a)
        e_ = np.where(pe, 1.0, ee)
        den = a * ee - b * b
        par = den <= 1e-12 * a_ * e_  # parallel (or a point): any s; start at s = 0
        s = np.where(par, 0.0, np.clip((b * f - c * ee) / np.where(par, 1.0, den), 0.0, 1.0))
        t = np.where(pe, 0.0, (b * s + f) / e_)
        # t outside [0, 1]: clamp it and take the s nearest to that end of segment 2
        lo, hi = t < 0.0, t > 1.0
        s = np.where(lo, np.clip(-c / a_, 0.0, 1.0), np.where(hi, np.clip((b - c) / a_, 0.0, 1.0), s))
        s = np.where(pe, np.clip(-c / a_, 0.0, 1.0), s)  # segment 2 a point: project it on segment 1
        s = np.where(pa, 0.0, s)
        t = np.where(pa, np.where(pe, 0.0, np.clip(f / e_, 0.0, 1.0)), np.clip(t, 0.0, 1.0))
        c1 = p1 + s[:, None] * d1
        c2 = p2 + t[:, None] * d2
        gap = c2 - c1
        n = np.sqrt(np.einsum("ij,ij->i", gap, gap))
        crossing = n <= 1e-12  # axes meet: no direction; take one normal to segment 1
        if crossing.any():
            ax = np.where(pa[crossing, None], (0.0, 0.0, 1.0), d1[crossing])
            other = np.where(np.abs(ax[:, :1]) < 0.9 * np.linalg.norm(ax, axis=1, keepdims=True),
                             (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
            gap[crossing] = np.cross(ax, other)
            n[crossing] = np.sqrt(np.einsum("ij,ij->i", gap[crossing], gap[crossing]))
        u = gap / n[:, None]
        r1, r2 = self._radius[i], self._radius[k]
        self._dist[sel] = np.where(crossing, 0.0, n) - r1 - r2
        self._pts[sel, 0] = c1 + r1[:, None] * u
        self._pts[sel, 1] = c2 - r2[:, None] * u

    def _place_capsules(self, sel: Any) -> None:
        """Set the FCL transforms of the robot capsules used by the pairs ``sel``."""
        touch = self._touch_caps
        np.logical_or.reduce(self._pair_caps[sel], axis=0, out=touch)
        idx = touch.nonzero()[0]
        if idx.size == 0:
            return
        q = self._quat[: idx.size]
        _axis_quaternions(self._ends[idx], q)
        centre = self._centre
        objs = self._fcl
        for k, i in enumerate(idx.tolist()):
            obj = objs[i]
            if obj is not None:
                obj.setQuatRotation(q[k])
                obj.setTranslation(centre[i])

    def _capsule_box(self, i: int, j: int, out: FloatArray) -> float:
        """Exact capsule ``i`` - box ``j`` distance; nearest points into ``out`` (2, 3)."""
        s = self._statics[j - self._ncap]
        R, c = self._obs_R[j - self._ncap], self._obs_p[j - self._ncap]
        h = s.half_extents
        if h is None:  # pragma: no cover - pairs are typed at construction
            raise PhriError("internal: capsule-box pair without a box")
        a_l = (self._ends[i, 0] - c) @ R
        b_l = (self._ends[i, 1] - c) @ R
        s_l = _segment_box_nearest(a_l, b_l, h)
        q_l, n_l, sd = box_nearest(s_l, h)
        r = float(self._radius[i])
        u = -(R @ n_l)
        out[0] = c + R @ s_l + r * u
        out[1] = c + R @ q_l
        return sd - r

    def world_points(self, robot: str) -> tuple[FloatArray, FloatArray, FloatArray, Any]:
        """Copies of the last cycle's rows of ``robot`` in the cell frame.

        Returns:
            ``(distance (m,), robot points (m, 3), obstacle points (m, 3), valid (m,))``.
        """
        rows = self._rows[self._robot(robot).name]
        g = np.array([r.pair for r in rows], dtype=np.intp)
        sw = np.array([r.swapped for r in rows], dtype=bool)
        p = self._pts[g]
        rp = np.where(sw[:, None], p[:, 1], p[:, 0])
        op = np.where(sw[:, None], p[:, 0], p[:, 1])
        return self._dist[g].copy(), rp, op, self._valid[g].copy()

    def write_rows(self, robot: str, out: FloatArray) -> FloatArray:
        """The last `update`'s rows of ``robot`` as message rows, in its base frame, into ``out``.

        Row layout (`geometry.messages`): valid (1/0), distance [m], timestamp [s] (the oldest of
        the two states used), robot point (3) [m], obstacle point (3) [m], obstacle point velocity
        (3) [m/s]; rows out of range are all zero. Vectorised over the rows in range (no Python
        per row; the obstacle point velocity only for them): the per-cycle path of the geometry
        process.

        Args:
            robot: Robot name.
            out: Shape (m, 12), written in place.

        Returns:
            ``out``.
        """
        rob = self._robot(robot)
        w = self._rowbuf[rob.name]
        check_shape(f"rows of {robot}", out, w.shape_out)
        out.fill(0.0)
        g = rob.row_pair
        self._valid.take(g, out=w.ok)
        idx = w.ok.nonzero()[0]
        if idx.size == 0:
            return out
        k = idx.size
        o = rob.row_obstacle[idx]
        block = np.empty((k, 12))
        block[:, 0] = 1.0
        block[:, 1] = self._dist[g[idx]]
        np.minimum(self._time[o], rob.t, out=block[:, 2])
        # robot point, obstacle point: rows 2 g + swapped and 2 g + 1 - swapped of the pair points
        pts = block[:, 3:9]
        pts[...] = self._pts.reshape(-1, 3)[w.ends[idx]].reshape(k, 6)
        x_o, v = block[:, 6:9], block[:, 9:12]
        # obstacle point velocity v = v_o + ω × r, only for the published rows (cell axes)
        tw = np.matmul(self._obj_L[o].reshape(k, 2, 3), self._obj_R[o].transpose(0, 2, 1))
        r = x_o - self._obj_p[o]
        cr = tw[:, 1][:, _CROSS_A] * r[:, _CROSS_B]
        np.add(tw[:, 0], cr[:, 0], out=v)
        v -= cr[:, 1]
        if not rob.identity_base:
            xs = pts.reshape(k, 2, 3)
            xs -= rob.p
            xs[...] = xs @ rob.R
            v[...] = v @ rob.R
        out[idx] = block
        return out

    def critical_points(self, robot: str) -> list[CriticalPoint | None]:
        """Critical points of every row of ``robot`` from the last `update`, in its base frame.

        ``None`` for rows out of range (farther than ``cutoff``). Each point's timestamp is the
        oldest of the states it was computed from. The arrays are new every call (the values of
        `write_rows`).
        """
        rob = self._robot(robot)
        rows = self._rows[rob.name]
        vals = self.write_rows(robot, np.zeros((len(rows), 12)))
        out: list[CriticalPoint | None] = [None] * len(rows)
        for i in np.flatnonzero(vals[:, 0]).tolist():
            r = vals[i]
            out[i] = CriticalPoint(rows[i].frame, r[3:6], r[6:9], r[9:12], float(r[1]), float(r[2]))
        return out
