"""Obstacle avoidance from critical points (thesis eq. 4.14-4.19).

One row per configured (robot body, obstacle) pair, fed by a `CriticalPointSource`. With the
critical points ``x_c,r`` (robot) and ``x_c,o`` (obstacle) and their signed distance ``d_o``:

- direction ``u_c = (x_c,o - x_c,r) / ‖x_c,o - x_c,r‖`` (eq. 4.14), negated when the bodies
  penetrate so that it always points from the robot into the obstacle;
- coordinate ``c = -d_o`` (the approach), limit ``c ≤ -d_s``, so ``d_max = d_o - d_s``
  (eq. 4.16-4.17) and the upper side of `shape_box` brakes the approach with ``|a_min|``;
- ``J_c = u_cᵀ J_p`` (eq. 4.15) with ``J_p`` the Jacobian of the robot point (a point fixed on its
  frame), and ``ċ = J_c q̇ - u_cᵀ ẋ_c,o`` (eq. 4.18-4.19: the obstacle point's velocity enters);
- ``J̇_c q̇ = u_cᵀ J̇_p q̇``: the direction and the critical points are held over the period,
  as in the thesis. For a robot point against a convex obstacle this over-estimates the
  approach acceleration (the neglected term, ``-‖(I - u uᵀ) ṗ_r‖² / ρ`` for a sphere obstacle of
  centre distance ``ρ``, is never positive), so the row is conservative. The rotation of the
  surface point of a robot sphere and the sliding of a capsule's nearest point add terms of
  either sign that are neglected too;
- ``c̈_min = -inf`` (the thesis: the robot may always move away).

**Inactive rows.** A pair without a critical point (``None``: out of the source's range) and a pair
farther than ``activation`` from the safe distance give ``±inf`` (``c = -inf`` when missing). The
approach speed is only limited inside the activation distance: the default (1.5 times the
braking distance from ``v_max``) lets an approach at up to ``v_max`` stop in time.

**Stale data.** A critical point older than the snapshot (``age = t - timestamp > 0``, while the
source's data is not yet old, below) is made conservative: the distance is reduced by
``(‖ẋ_c,o‖ + ‖ṗ_r‖) · age``, the farthest the pair can have closed since.

**Old or missing data** (``max_age``, ``brake_after``): the age of the source's newest data is
judged every cycle (a bus-fed source: the robot state the geometry process used; a source that
has never delivered counts as old from controller time 0; otherwise the newest row).

1. *Hold* (age > ``max_age``): every row with a last known point keeps it. The robot point stays
   fixed on its link (carried along with the link's motion since the last fresh cycle), the
   obstacle point is taken at rest where it was last seen, the direction ``u_c`` is held, and the
   coordinate is held on or past its limit, ``c = max(-d, -d_s)`` with ``ċ = J_c q̇``: the
   approach speed bound is zero (an approach under way is braked with ``|a_min|``), so the robot
   approaches none of the last known obstacle points; it may move away. (Extrapolating the
   obstacle's last velocity instead asks every row for a retreat of its own direction at once:
   30 conflicting rows that threw the arm about in a first cross-process test; ``q̇ = 0``
   satisfies all the held rows together.) Rows without a last point stay inactive.
2. *Stop* (age > ``max_age + brake_after``): ``nv`` stop rows (joint accelerations, appended
   after the pair rows when ``brake_after`` is finite, inactive otherwise) take over with the
   box ``c̈_min = c̈_max = clip(-D_stop q̇, ±a_stop)``: every joint brakes to rest and is then held
   (the tasks keep no freedom). The pair rows are inactive meanwhile (with all joints
   prescribed they would only add a rank-deficient conflict); braking every joint at the same
   rate keeps the direction of the joint motion, so the approach rates of the held rows keep
   their sign while they shrink. `stopping` is set.

Fresh data again (age ≤ ``max_age``) ends both at once: the rows follow the new points and the
tasks resume. `conservative` / `stopping` tell the node (events) and the tests.

**Touching points** (``‖x_c,o - x_c,r‖ < 1e-9``): the row keeps its last direction, else uses the
direction from the frame origin to ``x_c,o``.

**Batched rows.** A source with a row table (`CriticalPointSource.row_table`, the bus source) has
all its rows evaluated at once: a few array operations over the m rows instead of a Python loop
per row, with the same formulas, while the data is fresh (`_rows_batched`) and while it is held
(`_rows_held`). Touching points, and rows that get their first point while the data is old, take
the per-row path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator, model_validator

from service.config.base import StrictModel, resolve_file
from service.constraints.analytic_obstacles import AnalyticObstaclesConfig
from service.constraints.bus_source import BusCriticalPointSource, row_point
from service.constraints.critical_point import CriticalPoint, CriticalPointSource
from service.constraints.frame_rows import norm3, point_row, point_velocity
from service.constraints.shaped import ShapedConstraint
from service.constraints.shaping import DEFAULT_RECOVERY_RATE, ShapingLimits, make_limits
from service.errors import ConfigError, SafetyStop
from service.model.snapshot import FloatArray, FrameState, ModelSnapshot

if TYPE_CHECKING:
    from service.model.robot_model import RobotModel

_TOUCH = 1e-9
_EPS = np.zeros((3, 3, 3))
"""Levi-Civita symbol: ``(a × b)_i = ε_ijk a_j b_k`` of rows of 3-vectors in one einsum (a third
of ``np.cross``'s time on 30 rows)."""
_EPS[0, 1, 2] = _EPS[1, 2, 0] = _EPS[2, 0, 1] = 1.0
_EPS[0, 2, 1] = _EPS[2, 1, 0] = _EPS[1, 0, 2] = -1.0


def _cross_rows(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross products of two (m, 3) arrays."""
    out: FloatArray = np.einsum("ijk,mj,mk->mi", _EPS, a, b)
    return out


class ObstacleConfig(StrictModel):
    """YAML keys of the obstacle-avoidance constraint.

    Attributes:
        kind: ``obstacle``.
        name: Constraint name.
        safe_distance: ``d_s`` [m] kept between robot and obstacle surfaces.
        approach_velocity_max: Largest approach speed ``v_max`` [m/s] within the activation
            distance.
        braking: Deceleration available to stop an approach ``|a_min|`` [m/s²].
        approach_acceleration_max: Largest approach acceleration ``a_max`` [m/s²]; default none.
        recovery_rate: ``ω`` [1/s] of the return when closer than ``d_s`` (see `shape_box`).
        activation: Rows farther than this from ``d_s`` are inactive [m]; default
            ``max(0.1, 1.5 v_max² / (2 |a_min|))`` (``inf`` if ``v_max`` is).
        braking_fraction: ``κ ∈ (0, 1]`` of the velocity shaping (see `shape_box`).
        source: Where the critical points come from (``analytic``: in-process spheres/boxes;
            ``bus``: the cell's geometry process).
        geometry: Bodies, obstacles and pairs of the analytic source.
        scene: Bus source: the collision-scene YAML the geometry process uses (`SceneConfig`;
            relative to this file); it fixes the rows.
        robot: Bus source: this robot's name in the scene.
        max_age: Data older than this [s] holds the rows (no approach; see the module docstring).
        brake_after: Held for longer than this [s]: the stop rows brake every joint to rest.
        stop_damping: ``D_stop`` [1/s] of the stop rows (``q̈ = -D_stop q̇``).
        stop_deceleration: ``a_stop`` [rad/s²]: largest braking acceleration per joint.
    """

    kind: Literal["obstacle"]
    name: str = Field(default="obstacles", min_length=1)
    safe_distance: float = Field(ge=0.0, allow_inf_nan=False)
    approach_velocity_max: float = Field(default=math.inf, gt=0.0)
    braking: float = Field(gt=0.0, allow_inf_nan=False)
    approach_acceleration_max: float = Field(default=math.inf, gt=0.0)
    recovery_rate: float = Field(default=DEFAULT_RECOVERY_RATE, gt=0.0, allow_inf_nan=False)
    activation: float | None = Field(default=None, ge=0.0)
    braking_fraction: float = Field(default=1.0, gt=0.0, le=1.0)
    source: Literal["analytic", "bus"] = "analytic"
    geometry: AnalyticObstaclesConfig | None = None
    scene: Path | None = None
    robot: str | None = None
    max_age: float = Field(default=math.inf, gt=0.0)
    brake_after: float = Field(default=math.inf, ge=0.0)
    stop_damping: float = Field(default=20.0, gt=0.0, allow_inf_nan=False)
    stop_deceleration: float = Field(default=5.0, gt=0.0, allow_inf_nan=False)

    @field_validator("scene", mode="before")
    @classmethod
    def _resolve_scene(cls, value: Any, info: ValidationInfo) -> Any:
        return resolve_file(value, info, "scene file")

    @model_validator(mode="after")
    def _source(self) -> ObstacleConfig:
        if self.source == "analytic" and self.geometry is None:
            raise ValueError("source analytic needs 'geometry'")
        if self.source == "bus" and (self.scene is None or self.robot is None):
            raise ValueError("source bus needs 'scene' and 'robot'")
        return self

    def limits(self, rows: int) -> ShapingLimits:
        """Limits of ``rows`` identical rows."""
        act = self.activation
        if act is None:
            v = self.approach_velocity_max
            act = max(0.1, 1.5 * v * v / (2.0 * self.braking)) if math.isfinite(v) else math.inf
        return make_limits(
            rows, c_max=-self.safe_distance, v_max=self.approach_velocity_max, a_min=-self.braking,
            a_max=self.approach_acceleration_max, recovery_rate=self.recovery_rate, activation=act,
            braking_fraction=self.braking_fraction, where=f"constraint {self.name!r}: ",
        )

    def build(self, model: RobotModel) -> ObstacleConstraint:
        """Create the constraint and its source (analytic, or fed from the bus) for ``model``."""
        source: CriticalPointSource
        if self.source == "bus":
            from geometry.distance import SceneConfig  # the scene fixes the rows
            from service.config.base import load_yaml_model

            if self.scene is None or self.robot is None:  # pragma: no cover - validated
                raise ConfigError(f"constraint {self.name!r}: bus source needs scene and robot")
            scene = load_yaml_model(self.scene, SceneConfig).build()
            source = BusCriticalPointSource(scene.pair_names(self.robot), scene.row_frames(self.robot))
        else:
            if self.geometry is None:  # pragma: no cover - validated
                raise ConfigError(f"constraint {self.name!r}: analytic source needs geometry")
            source = self.geometry.build()
        return ObstacleConstraint(model.nv, source, self.limits(len(source.pairs)), name=self.name,
                                  max_age=self.max_age, brake_after=self.brake_after,
                                  stop_damping=self.stop_damping, stop_deceleration=self.stop_deceleration)


class ObstacleConstraint(ShapedConstraint):
    """Distance rows ``-d_o ≤ -d_s`` of every pair of a critical-point source (eq. 4.14-4.19).

    Args:
        nv: Number of joints.
        source: The critical-point source (fixed pairs, one row each).
        limits: Limits of the ``m`` pair rows (``c_max = -d_s``, approach speed, braking).
        name: Constraint name.
        max_age: Data older than this [s] holds the rows (no approach).
        brake_after: Data older than ``max_age + brake_after`` [s]: the stop rows brake the robot
            to rest. Finite: the constraint has ``m + nv`` rows (pair rows, then stop rows).
        stop_damping: ``D_stop`` [1/s] of the stop rows.
        stop_deceleration: ``a_stop`` [rad/s²] of the stop rows.

    Attributes:
        pair_rows: Number of pair rows ``m`` (the first rows).
        direction: ``u_c`` of every pair row of the last cycle, shape (m, 3).
        data_age: Age of the source's newest data in the last cycle [s].
        conservative: The last cycle held the rows (old data: no approach).
        stopping: The last cycle braked every joint with the stop rows (data old for longer
            than ``brake_after``).
        missing: Pair rows without a critical point in the last cycle.
        stale: Pair rows whose critical point was older than the snapshot in the last cycle.
    """

    flags_rows = True

    def __init__(
        self, nv: int, source: CriticalPointSource, limits: ShapingLimits, *, name: str = "obstacles",
        max_age: float = math.inf, brake_after: float = math.inf, stop_damping: float = 20.0,
        stop_deceleration: float = 5.0,
    ) -> None:
        m = len(source.pairs)
        if limits.dim != m:
            raise ConfigError(f"constraint {name!r}: expected limits for {m} pairs, got {limits.dim}")
        if m == 0:
            raise ConfigError(f"constraint {name!r}: the source has no pairs")
        if not (stop_damping > 0.0 and stop_deceleration > 0.0):
            raise ConfigError(f"constraint {name!r}: expected stop_damping > 0 and stop_deceleration > 0, "
                              f"got {stop_damping}, {stop_deceleration}")
        self.pair_rows = m
        self.stop_rows = nv if math.isfinite(brake_after) else 0
        if self.stop_rows:
            free = make_limits(nv)  # no limits: the stop rows' box is set in _after_shaping
            limits = ShapingLimits(*(np.concatenate((a, b)) for a, b in zip(limits, free, strict=True)))
        super().__init__(name, nv, limits)
        self.source = source
        self.max_age = float(max_age)
        self.brake_after = float(brake_after)
        self.stop_damping = float(stop_damping)
        self.stop_deceleration = float(stop_deceleration)
        self.data_age = 0.0
        self.conservative = False
        self.stopping = False
        if self.stop_rows:
            self._J[m:] = np.eye(nv)
        self._q_dot = np.zeros(nv)
        self._frames = tuple(source.frames)
        self._pose_R = np.zeros((len(self._frames), 3, 3))
        self._pose_p = np.zeros((len(self._frames), 3))
        self._pose_of = {f: k for k, f in enumerate(self._frames)}
        self._posed = False
        self._x = np.zeros(3)
        self._rl = np.zeros(3)
        self.direction = np.zeros((m, 3))
        self.missing = np.zeros(m, dtype=bool)
        self.stale = np.zeros(m, dtype=bool)
        self._has_dir = np.zeros(m, dtype=bool)
        self._diff = np.zeros(3)
        self._r = np.zeros(3)
        self._vp = np.zeros(3)
        self._tmp = np.zeros((2, 3))
        self._tmp_row = np.zeros(nv)
        self.batched = True
        """Evaluate a source's row table at once (False: the per-row path; the same rows)."""
        self._Fp = np.zeros((len(self._frames), 3))  # the frames' origins
        self._Fp_flat = self._Fp.reshape(-1)
        self._p_views: list[FloatArray] = []
        self._R_views: list[FloatArray] = []
        self._FR = np.zeros((len(self._frames), 3, 3))  # the frames' rotations (hold)
        self._snap_seen: ModelSnapshot | None = None
        self._blocks_ok = False
        self._Jrows = np.zeros((m, 6, nv))  # each row's frame Jacobian
        self._mot = np.zeros((m, 12))  # each row's frame twist and J̇ q̇
        self._B = np.zeros((m, 4, 3))  # per row: u, r × u, r, ω (the frame's angular velocity)
        self._W6 = self._B[:, :2].reshape(m, 6)  # [u, r × u]: the row's wrench direction (a view)
        self._BT = self._B.transpose(0, 2, 1)
        self._G = np.zeros((m, 4, 4))  # per row: the dot products of the four (B Bᵀ)
        self._Jc = np.zeros((m, nv))
        self._negd = np.zeros(m)
        self._row_frames: tuple[str, ...] | None = None
        self._fi = np.zeros(m, dtype=np.intp)  # row -> index in `frames`
        self._bi = np.zeros(m, dtype=np.intp)  # row -> block of the snapshot's frame stacks

    @property
    def pairs(self) -> tuple[str, ...]:
        """Names of the rows' pairs."""
        return self.source.pairs

    @property
    def frames(self) -> tuple[str, ...]:
        """Frames the source's critical points refer to."""
        return self.source.frames

    def _newest(self, snap: ModelSnapshot, points: Sequence[CriticalPoint | None],
                table: tuple[FloatArray, tuple[str, ...], float] | None = None) -> float:
        """Time of the source's newest data [s, controller time] (see the module docstring)."""
        src = self.source
        if isinstance(src, BusCriticalPointSource):
            return src.data_time() if src.has_data else 0.0
        if table is not None:
            rows, _, origin = table
            valid = rows[:, 0] != 0.0
            newest = float(rows[valid, 2].max()) - origin if valid.any() else -math.inf
        else:
            newest = max((cp.timestamp for cp in points if cp is not None), default=-math.inf)
        return snap.t if newest == -math.inf else newest  # nothing in range: no age to judge

    def _row(self, i: int, cp: CriticalPoint | None, snap: ModelSnapshot, hold: bool) -> None:
        """Row ``i`` from its critical point (the per-row path)."""
        if cp is None:
            self._row_missing(i)
            return
        if not (
            math.isfinite(cp.distance) and np.isfinite(cp.robot_point).all()
            and np.isfinite(cp.obstacle_point).all() and np.isfinite(cp.obstacle_velocity).all()
        ):
            raise SafetyStop(f"constraint {self.name!r}: pair {self.pairs[i]!r}: non-finite critical point")
        f = snap.frame(cp.frame)
        u = self.direction[i]
        if hold and self._has_dir[i]:
            self._hold_row(i, cp, f, snap)
            return
        np.subtract(cp.obstacle_point, cp.robot_point, out=self._diff)
        gap = norm3(self._diff)
        if gap > _TOUCH:
            np.multiply(self._diff, (1.0 if cp.distance >= 0.0 else -1.0) / gap, out=u)
        elif not self._has_dir[i]:
            np.subtract(cp.obstacle_point, f.p, out=self._diff)
            gap = norm3(self._diff)
            if gap <= _TOUCH:
                self._row_missing(i)
                return
            np.divide(self._diff, gap, out=u)
        self._has_dir[i] = True
        np.subtract(cp.robot_point, f.p, out=self._r)
        self._dJdq[i] = point_row(f, self._r, u, self._J[i], self._tmp, self._tmp_row)
        v_rob = float(self._J[i] @ snap.dq)
        v_obs = float(u @ cp.obstacle_velocity)
        self._dc[i] = v_rob - v_obs
        dist = cp.distance
        age = snap.t - cp.timestamp
        if age > 0.0:
            point_velocity(f, self._r, self._vp)
            dist -= (norm3(cp.obstacle_velocity) + norm3(self._vp)) * age
            self.stale[i] = True
        self._c[i] = -dist
        if self.conservative:  # old data before any fresh cycle: hold at the limit
            self._c[i] = max(self._c[i], float(self.c_max[i]))

    def _frame_arrays(self, snap: ModelSnapshot, row_frames: tuple[str, ...]) -> bool:
        """Gather every row's frame data of this cycle for the batched paths.

        Fills the frames' origins (`_Fp`) and each row's frame Jacobian (`_Jrows`) and motion
        (`_mot`: twist, then ``J̇ q̇``), and keeps views of the frames' rotations (`_R_views`,
        for the hold). Returns False when a row's frame is not in the snapshot's stacked frame
        arrays (the per-row path is then taken).
        """
        if row_frames is not self._row_frames or snap is not self._snap_seen:
            index = {f: k for k, f in enumerate(self._frames)}
            self._fi[:] = [index[f] for f in row_frames]
            self._bi[:] = [snap.frame(f).block for f in row_frames]
            # the frames' poses are views the snapshot refreshes in place
            self._p_views = [snap.frame(f).p for f in self._frames]
            self._R_views = [snap.frame(f).R for f in self._frames]
            self._blocks_ok = bool((self._bi >= 0).all())
            self._row_frames, self._snap_seen = row_frames, snap
        if not self._blocks_ok:  # pragma: no cover - a model's frames always have a block
            return False
        np.concatenate(self._p_views, out=self._Fp_flat)
        np.take(snap.frame_jacobians, self._bi, axis=0, out=self._Jrows)
        np.take(snap.frame_motion, self._bi, axis=0, out=self._mot)
        return True

    def _check_finite(self, rows: FloatArray, valid: np.ndarray) -> None:
        """SafetyStop naming the first row in ``valid`` with a non-finite value."""
        if not np.isfinite(rows).all() and not np.isfinite(rows[valid, 1:]).all():
            bad = int(np.flatnonzero(valid & ~np.isfinite(rows[:, 1:]).all(axis=1))[0])
            raise SafetyStop(f"constraint {self.name!r}: pair {self.pairs[bad]!r}: non-finite critical point")

    def _point_rows(self) -> tuple[FloatArray, FloatArray]:
        """``J_c``, ``J̇_c q̇`` and the robot part of ``ċ`` of every row from `_B`'s ``u`` and ``r``.

        Sets `_B`'s ``r × u`` and ``ω``; ``J_c`` goes to `_Jc`. Returns ``(drift, u·v_o + (r×u)·ω)``
        (shape (m,) each): `point_row`'s drift ``u·a_o + α·(r × u) + (ω × r)·(u × ω)``, the last
        term as ``(ω·u)(r·ω) - |ω|² (r·u)``.
        """
        B, w6, mot = self._B, self._W6, self._mot
        u, r, w = B[:, 0], B[:, 2], B[:, 3]
        np.einsum("ijk,mj,mk->mi", _EPS, r, u, out=B[:, 1])  # r × u
        np.copyto(w, mot[:, 3:6])
        np.einsum("mk,mkn->mn", w6, self._Jrows, out=self._Jc)
        G = np.matmul(B, self._BT, out=self._G)
        drift = np.einsum("mk,mk->m", w6, mot[:, 6:])
        drift += G[:, 3, 0] * G[:, 2, 3] - G[:, 3, 3] * G[:, 2, 0]
        return drift, np.einsum("mk,mk->m", w6, mot[:, :6])

    def _rows_batched(self, snap: ModelSnapshot, rows: FloatArray, row_frames: tuple[str, ...],
                      origin: float) -> bool:
        """Every pair row from the source's table at once (fresh data; `_row`'s formulas).

        Touching points go through `_row`; rows without a point are missing. Returns False
        (nothing written) when a row's frame is not in the snapshot's stacked frame arrays;
        `_update` then takes the per-row path.
        """
        if not self._frame_arrays(snap, row_frames):  # pragma: no cover - see _frame_arrays
            return False
        valid = rows[:, 0] != 0.0
        n_valid = int(np.count_nonzero(valid))
        if not n_valid:  # nothing in range: every row missing, nothing to evaluate
            self._rows_missing(~valid)
            return True
        self._check_finite(rows, valid)
        m = self.pair_rows
        dist, p_rob, p_obs, v_obs = rows[:, 1], rows[:, 3:6], rows[:, 6:9], rows[:, 9:12]
        mot = self._mot
        B = self._B
        u, r, w = B[:, 0], B[:, 2], B[:, 3]
        diff = p_obs - p_rob
        gap = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        ok = valid & (gap > _TOUCH)
        ok2 = ok[:, None]
        # u = ±diff / gap (away from the obstacle when apart, towards it inside); other rows keep
        # their last (finite) values and are not written back
        np.divide(diff, np.copysign(gap, dist + 0.0)[:, None], out=u, where=ok2)
        np.take(self._Fp, self._fi, axis=0, out=r)
        np.subtract(p_rob, r, out=r)
        # ċ = u·v_o + (r × u)·ω - u·v_obs
        drift, dc = self._point_rows()
        dc -= np.einsum("ij,ij->i", u, v_obs)
        age = np.subtract(snap.t + origin, rows[:, 2])
        stale = ok & (age > 0.0)
        negd = np.negative(dist, out=self._negd)
        if stale.any():  # c = -(d - (|v_obs| + |v_point|) age)
            vp = mot[:, :3] + _cross_rows(w, r)  # the robot point's velocity
            closing = np.sqrt(np.einsum("ij,ij->i", v_obs, v_obs)) + np.sqrt(np.einsum("ij,ij->i", vp, vp))
            np.add(negd, closing * age, out=negd, where=stale)
        np.copyto(self._J[:m], self._Jc, where=ok2)
        np.copyto(self._dJdq[:m], drift, where=ok)
        np.copyto(self._dc[:m], dc, where=ok)
        np.copyto(self._c[:m], negd, where=ok)
        np.copyto(self.direction, u, where=ok2)
        self._has_dir |= ok
        self.stale[:] = stale
        if n_valid < m:
            self._rows_missing(~valid)
        if int(np.count_nonzero(ok)) < n_valid:
            for i in np.flatnonzero(valid & ~ok):  # touching points
                self._row(int(i), row_point(rows[i], row_frames[i], origin), snap, False)
        return True

    def _rows_held(self, snap: ModelSnapshot, rows: FloatArray, row_frames: tuple[str, ...],
                   origin: float) -> bool:
        """Every pair row at once while the data is old (`_hold_row`'s formulas).

        Rows with a last point and a direction are held; a row with a point but no direction
        yet goes through `_row`; rows without a point are missing. Returns False (nothing
        written) where `_rows_batched` would.
        """
        if not self._frame_arrays(snap, row_frames):  # pragma: no cover - see _frame_arrays
            return False
        valid = rows[:, 0] != 0.0
        held = valid & self._has_dir
        m = self.pair_rows
        if held.any():
            self._check_finite(rows, held)
            dist, p_rob = rows[:, 1], rows[:, 3:6]
            B = self._B
            u, r = B[:, 0], B[:, 2]
            np.copyto(u, self.direction)
            # the robot point fixed on its link: its offset at the last fresh pose, carried to
            # the current pose (r from the frame's origin, axes of the base)
            fi = self._fi
            np.stack(self._R_views, out=self._FR)
            local = np.einsum("mj,mjk->mk", p_rob - self._pose_p[fi], self._pose_R[fi])
            np.einsum("mij,mj->mi", self._FR[fi], local, out=r)
            moved = np.einsum("ij,ij->i", u, self._Fp[fi] + r - p_rob)  # the point's approach since
            drift, dc = self._point_rows()
            c = np.maximum(moved - dist, self.c_max[:m])
            h2 = held[:, None]
            np.copyto(self._J[:m], self._Jc, where=h2)
            np.copyto(self._dJdq[:m], drift, where=held)
            np.copyto(self._dc[:m], dc, where=held)
            np.copyto(self._c[:m], c, where=held)
            self.stale |= held
        if not valid.all():
            self._rows_missing(~valid)
        for i in np.flatnonzero(valid & ~self._has_dir):  # a point but no direction yet
            self._row(int(i), row_point(rows[i], row_frames[i], origin), snap, True)
        return True

    def _update(self, snap: ModelSnapshot) -> None:
        m = self.pair_rows
        table = self.source.row_table() if self.batched else None
        points: Sequence[CriticalPoint | None] = ()
        if table is None:
            points = self.source.critical_points(snap)
            if len(points) != m:
                raise SafetyStop(f"constraint {self.name!r}: expected {m} critical points, got {len(points)}")
        elif table[0].shape[0] != m:
            raise SafetyStop(f"constraint {self.name!r}: expected {m} critical points, "
                             f"got {table[0].shape[0]}")
        self.data_age = age_data = snap.t - self._newest(snap, points, table)
        hold = age_data > self.max_age and self._posed
        self.conservative = age_data > self.max_age
        self.stopping = self.stop_rows > 0 and age_data > self.max_age + self.brake_after
        self.missing[:] = False
        self.stale[:] = False
        if table is None:
            batched = False
        elif not self.conservative:
            batched = self._rows_batched(snap, *table)
        else:
            batched = hold and self._rows_held(snap, *table)
        if not batched:
            if table is not None:
                points = self.source.critical_points(snap)
            for i, cp in enumerate(points):
                self._row(i, cp, snap, hold)
        if not self.conservative:
            self._keep_poses(snap)
        if self.stop_rows:
            np.copyto(self._dc[m:], snap.dq)
            np.copyto(self._q_dot, snap.dq)
            self._c[m:] = 0.0
            self._dJdq[m:] = 0.0
            if self.stopping:
                self._inactive[:m] = True
            else:
                self._inactive[m:] = True

    def _keep_poses(self, snap: ModelSnapshot) -> None:
        """Remember the frames' poses of a fresh cycle (the hold carries points along from them)."""
        for k, name in enumerate(self._frames):
            f = snap.frame(name)
            np.copyto(self._pose_R[k], f.R)
            np.copyto(self._pose_p[k], f.p)
        self._posed = True

    def _hold_row(self, i: int, cp: CriticalPoint, f: FrameState, snap: ModelSnapshot) -> None:
        """Row ``i`` from its last point while the data is old (module docstring, *Hold*)."""
        u = self.direction[i]
        k = self._pose_of[cp.frame]
        # robot point fixed on its link: local offset at the last fresh pose, carried to the current
        np.subtract(cp.robot_point, self._pose_p[k], out=self._x)
        np.dot(self._x, self._pose_R[k], out=self._rl)
        np.dot(f.R, self._rl, out=self._r)
        np.add(f.p, self._r, out=self._x)
        self._x -= cp.robot_point  # robot point's displacement since the data
        moved = float(u @ self._x)
        self._dJdq[i] = point_row(f, self._r, u, self._J[i], self._tmp, self._tmp_row)
        self._dc[i] = float(self._J[i] @ snap.dq)
        self._c[i] = max(-(cp.distance - moved), float(self.c_max[i]))
        self.stale[i] = True

    def _rows_missing(self, gone: np.ndarray) -> None:
        """`_row_missing` of every pair row flagged in ``gone`` (shape (m,), bool)."""
        m = self.pair_rows
        self.missing[:] = gone
        self._inactive[:m] |= gone
        np.copyto(self._J[:m], 0.0, where=gone[:, None])
        np.copyto(self._dJdq[:m], 0.0, where=gone)
        np.copyto(self._dc[:m], 0.0, where=gone)
        np.copyto(self._c[:m], self.c_max[:m] - 1.0, where=gone)

    def _row_missing(self, i: int) -> None:
        self.missing[i] = True
        self._inactive[i] = True
        self._J[i] = 0.0
        self._dJdq[i] = 0.0
        self._dc[i] = 0.0
        self._c[i] = self.c_max[i] - 1.0  # finite stand-in for shaping; reported as -inf

    def _after_shaping(self) -> None:
        m = self.pair_rows
        self._lo[:m] = -math.inf
        if self.missing.any():
            np.copyto(self._c[:m], -math.inf, where=self.missing)
        if self.stopping:
            lo, hi = self._lo[m:], self._hi[m:]
            np.multiply(self._q_dot, -self.stop_damping, out=hi)
            np.clip(hi, -self.stop_deceleration, self.stop_deceleration, out=hi)
            np.copyto(lo, hi)
