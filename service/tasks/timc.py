"""Time Invariant Motion Controller, TIMC (thesis ch. 5.1, eq. 5.3-5.11).

A path is a sequence of waypoints followed without a time law. The active waypoint ``x_w`` is
the attraction point; it is replaced by the next one when the position is within the
disappearance radius ``r_d`` (a waypoint is never skipped, so the path is traced with an error
below ``r_d``; after the last one the task settles on it). The distance ``r = ‖x_w - x‖`` selects
the mode and the speed limit:

- trajectory mode (3), ``r ≤ r_i``: ``s_max = s_tr``;
- transition mode (2), ``r_i < r < r_e``: ``s_max = S(r)``, eq. 5.9 corrected (DESIGN.md):
  ``S(r) = s_tr + (s_int - s_tr)(0.5 + 0.5 sin(π (r - r_i)/(r_e - r_i) - π/2))``, so that
  ``S(r_i) = s_tr``, ``S(r_e) = s_int`` and ``S'`` vanishes at both ends;
- interaction mode (1), ``r ≥ r_e``: ``s_max = s_int``.

The error counted by the speed limit is the remaining path length along the direction to the
active waypoint, ``e_l = l u`` with ``l = r + Σ_{i≥w} ‖x_{i+1} - x_i‖`` and ``u = (x_w - x)/r``
(eq. 5.10-5.11; `service.references.speed_limit.path_error`), so the desired speed does not drop
before each waypoint. The commanded (unit-mass, OSC) acceleration is the speed-scaled stiffness law
of eq. 5.3-5.6::

    ẋ_des = D⁻¹ K e_l,   v = min(1, s_max / ‖ẋ_des‖),   ẍ_cmd = v K e_l - D ẋ.

When saturated, ``‖v K e_l‖ = D s_max``: the spring force is bounded whatever the pull distance
and the potential ``E_p = ½ v K ‖e_l‖² = ½ D s_max l`` grows only linearly (eq. 5.8), against
``½ K d²`` for a fixed stiffness.

Orientation along the path (optional rows): the tool axis (frame z) is aligned with the inward
surface normal of the active waypoint, ``-n_w``, which is perpendicular to the path direction.
``tool_axis``: two rows (the frame's x and y axes; the rotation about the tool axis is left to
lower-priority tasks, so a spiral does not wind the wrist); ``full``: three rows towards the frame
``z = -n_w``, ``x`` along the path. The same speed scaling applies with ``ω_max = ω_tr s_max/s_tr``.

``law: time_indexed`` is the baseline the thesis argues against (ch. 5, [DR18]): the same
waypoints as a reference moving in time at ``s_tr`` (``s_int`` from the start position to the first
waypoint), tracked with the fixed stiffness ``K e + D ė`` (no speed scaling).

Reported terms: ``error = x_w - x`` (‖·‖ = r) with ``stiffness = v K l / r``, so that
``ẍ_cmd = K e + D ė`` holds row by row.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field, model_validator

from service.config.base import StrictModel
from service.errors import ConfigError
from service.model.snapshot import FloatArray, FrameState, ModelSnapshot
from service.tasks.base import ImpedanceKind, Task, TaskTerms
from service.tasks.quaternion import orientation_error, quat_from_matrix
from service.tasks.timc_path import TimcPath, TimcPathConfig

if TYPE_CHECKING:
    from service.model.robot_model import RobotModel


class TimcMode(IntEnum):
    """Controller modes (thesis ch. 5.1.2); 0 after the last waypoint was reached."""

    DONE = 0
    INTERACTION = 1
    TRANSITION = 2
    TRAJECTORY = 3


def transition_speed(r: float, r_i: float, r_e: float, s_int: float, s_tr: float) -> float:
    """Smooth transition ``S(r)`` of eq. 5.9 (corrected), clamped outside ``[r_i, r_e]``.

    Args:
        r: Distance to the active waypoint [m].
        r_i: Inner radius [m].
        r_e: Outer radius [m] > ``r_i``.
        s_int: Interaction speed [m/s].
        s_tr: Trajectory speed [m/s].

    Returns:
        ``S(r)`` [m/s]: ``s_tr`` for ``r ≤ r_i``, ``s_int`` for ``r ≥ r_e``.
    """
    if r <= r_i:
        return s_tr
    if r >= r_e:
        return s_int
    phase = math.pi * (r - r_i) / (r_e - r_i) - 0.5 * math.pi
    return s_tr + (s_int - s_tr) * (0.5 + 0.5 * math.sin(phase))


def mode_of(r: float, r_i: float, r_e: float) -> TimcMode:
    """Mode for the distance ``r`` [m] to the active waypoint."""
    if r <= r_i:
        return TimcMode.TRAJECTORY
    if r < r_e:
        return TimcMode.TRANSITION
    return TimcMode.INTERACTION


def scaled_spring(e: FloatArray, K: float, D: float, s_max: float) -> tuple[float, float]:
    """Speed scale and potential of the scaled spring (eq. 5.3-5.8).

    Args:
        e: Error counted by the spring ``e ∈ R^k``.
        K: Stiffness > 0 (unit-mass [1/s²] or [N/m]).
        D: Damping > 0 ([1/s] or [N·s/m]).
        s_max: Speed limit > 0 (``inf``: none).

    Returns:
        ``(v, E_p)`` with ``v = min(1, s_max/‖D⁻¹K e‖)`` and ``E_p = ½ v K ‖e‖²``.
    """
    n2 = float(e @ e)
    speed = K / D * math.sqrt(n2)
    v = 1.0 if speed <= s_max else s_max / speed
    return v, 0.5 * v * K * n2


class TimcOrientationConfig(StrictModel):
    """Orientation rows of the TIMC task.

    Attributes:
        axes: ``tool_axis`` (2 rows: tool z along ``-n``) or ``full`` (3 rows, x along the path).
        stiffness: Unit-mass stiffness [1/s²].
        damping: Unit-mass damping [1/s].
        max_speed: Rotation speed limit in trajectory mode ``ω_tr`` [rad/s], scaled by
            ``s_max/s_tr`` in the other modes.
        smoothing: Standard deviation [m] of arc length of the Gaussian filter applied to the
            target tool axes along the path (`TimcPath.smoothed_tool_axes`); 0: raw normals.
            A noisy recorded surface needs it: its face normals jump by tens of degrees from
            one waypoint to the next.
    """

    axes: Literal["tool_axis", "full"] = "tool_axis"
    stiffness: float = Field(default=400.0, gt=0.0)
    damping: float = Field(default=40.0, gt=0.0)
    max_speed: float = Field(default=0.8, gt=0.0)
    smoothing: float = Field(default=0.0, ge=0.0, allow_inf_nan=False)


class TimcTaskConfig(StrictModel):
    """YAML keys of the TIMC task (defaults: thesis Table 5.1).

    Attributes:
        kind: ``timc``.
        name: Task name.
        frame: Frame (URDF name or role) that follows the path (the tool centre point).
        path: The waypoints (``points`` or ``phantom_spiral``).
        r_d: Disappearance radius [m].
        r_i: Inner radius (trajectory zone) [m].
        r_e: Outer radius (end of the transition zone) [m].
        s_int: Interaction speed [m/s].
        s_tr: Trajectory speed [m/s].
        stiffness: ``K`` (unit mass, OSC) [1/s²].
        damping: ``D`` (unit mass, OSC) [1/s].
        orientation: Orientation rows; omitted: position only.
        law: ``timc`` or the ``time_indexed`` fixed-stiffness baseline.
    """

    kind: Literal["timc"]
    name: str = Field(default="timc", min_length=1)
    frame: str = Field(default="tcp", min_length=1)
    path: TimcPathConfig
    r_d: float = Field(default=0.012, gt=0.0)
    r_i: float = Field(default=0.02, gt=0.0)
    r_e: float = Field(default=0.03, gt=0.0)
    s_int: float = Field(default=0.048, gt=0.0)
    s_tr: float = Field(default=0.08, gt=0.0)
    stiffness: float = Field(default=400.0, gt=0.0)
    damping: float = Field(default=40.0, gt=0.0)
    orientation: TimcOrientationConfig | None = None
    law: Literal["timc", "time_indexed"] = "timc"

    @model_validator(mode="after")
    def _radii(self) -> TimcTaskConfig:
        if not self.r_i < self.r_e:
            raise ValueError(f"r_i must be < r_e, got r_i={self.r_i}, r_e={self.r_e}")
        return self

    def build(self, model: RobotModel) -> TimcTask:
        """Create the task for ``model``."""
        path = self.path.build()
        if self.orientation is not None and path.tool_axes is None:
            raise ConfigError(f"task {self.name!r}: orientation rows need path normals")
        return TimcTask(model.nv, path, self, name=self.name)


class TimcTask(Task):
    """The TIMC task on one frame (3 position rows, plus 0, 2 or 3 orientation rows).

    Args:
        nv: Number of joints.
        path: The waypoints.
        cfg: Radii, speeds, gains, orientation, law.
        name: Task name.

    Attributes:
        index: Active waypoint index ``w``.
        switches: Waypoint switches so far.
        finished: The last waypoint was reached within ``r_d``.
        mode: `TimcMode` of the last cycle.
        distance: ``r = ‖x_w - x‖`` [m].
        s_max: Speed limit of the mode, ``S(r)`` in transition [m/s].
        speed_factor: Position scale ``v`` of eq. 5.5.
        rot_speed_factor: Orientation scale.
        path_length: ``l`` of eq. 5.11 [m].
        potential_energy: ``½ v K ‖e_l‖²`` [J per unit mass; J with K in N/m as in Table 5.1].
    """

    def __init__(self, nv: int, path: TimcPath, cfg: TimcTaskConfig, *, name: str = "timc") -> None:
        ori = cfg.orientation
        n_rot = 0 if ori is None else (2 if ori.axes == "tool_axis" else 3)
        super().__init__(name, 3 + n_rot, nv, ImpedanceKind.OSC)
        self.path = path
        self.cfg = cfg
        self.frame = cfg.frame
        self.n_rot = n_rot
        self.K, self.D = cfg.stiffness, cfg.damping
        self.Ko = 0.0 if ori is None else ori.stiffness
        self.Do = 0.0 if ori is None else ori.damping
        self.w_tr = 0.0 if ori is None else ori.max_speed
        self._time_indexed = cfg.law == "time_indexed"
        self._axes: FloatArray | None = None
        if n_rot:
            if path.tool_axes is None or ori is None:
                raise ConfigError(f"task {name!r}: orientation rows need path normals")
            self._axes = path.smoothed_tool_axes(ori.smoothing)
            self._q_w = np.zeros((path.n, 4))
            self._fill_targets()
        self._dx = np.zeros(3)
        self._el = np.zeros(3)
        self._eo = np.zeros(3)
        self._q = np.zeros(4)
        self._qtmp = np.zeros(4)
        self._B = np.zeros((3, n_rot))
        self._x0 = np.zeros(3)
        self._t0 = 0.0
        self._lead = 0.0
        self.index = 0
        self.switches = 0
        self.finished = False
        self.mode = TimcMode.INTERACTION
        self.distance = 0.0
        self.s_max = cfg.s_int
        self.speed_factor = 1.0
        self.rot_speed_factor = 1.0
        self.path_length = 0.0
        self.potential_energy = 0.0
        self._anchored = False

    def _fill_targets(self) -> None:
        """Target quaternions of the full-frame orientation (z = -n, x along the path)."""
        axes = self._axes
        if axes is None:
            return
        pts = self.path.points
        tang = np.gradient(pts, axis=0) if self.path.n > 1 else np.tile([1.0, 0.0, 0.0], (1, 1))
        for i in range(self.path.n):
            z = axes[i]
            x = tang[i] - float(tang[i] @ z) * z
            if np.linalg.norm(x) < 1e-12:
                x = np.cross(z, [0.0, 1.0, 0.0])
                if np.linalg.norm(x) < 1e-12:
                    x = np.cross(z, [1.0, 0.0, 0.0])
            x /= np.linalg.norm(x)
            R = np.column_stack([x, np.cross(z, x), z])
            quat_from_matrix(R, out=self._q_w[i])

    @property
    def target_axes(self) -> FloatArray | None:
        """``(n_w, 3)`` target tool axes (smoothed if configured), ``None`` without orientation."""
        return self._axes

    @property
    def frames(self) -> tuple[str, ...]:
        """The frame that follows the path."""
        return (self.frame,)

    def reset(self, snap: ModelSnapshot, t: float) -> None:
        """Start at the first waypoint (the time-indexed law starts its clock at ``t``)."""
        self.index = 0
        self.switches = 0
        self.finished = False
        np.copyto(self._x0, snap.frame(self.frame).p)
        self._t0 = t
        self._lead = float(np.linalg.norm(self.path.points[0] - self._x0))
        self._anchored = True

    def _advance(self, x: FloatArray) -> float:
        """Switch waypoints while within ``r_d`` (eq. 5.1.3); returns ``r`` to the active one."""
        pts = self.path.points
        last = self.path.n - 1
        d = self._dx
        while True:
            np.subtract(pts[self.index], x, out=d)
            r = math.sqrt(float(d @ d))
            if r >= self.cfg.r_d:
                return r
            if self.index < last:
                self.index += 1
                self.switches += 1
                continue
            self.finished = True
            return r

    def _reference_at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Time-indexed baseline: reference position and velocity at ``t``; sets ``index``."""
        cfg, path = self.cfg, self.path
        tau = t - self._t0
        t_lead = self._lead / cfg.s_int
        x_ref, v_ref = np.empty(3), np.zeros(3)
        if tau < t_lead:
            u = path.points[0] - self._x0
            x_ref[:] = self._x0 + u * (tau / t_lead)
            v_ref[:] = u / t_lead
            self.index = 0
            return x_ref, v_ref
        s = cfg.s_tr * (tau - t_lead)
        if s >= path.length or path.n == 1:
            x_ref[:] = path.points[-1]
            self.index = path.n - 1
            self.finished = True
            return x_ref, v_ref
        i = int(np.searchsorted(path.cumulative, s, side="right")) - 1
        seg = path.points[i + 1] - path.points[i]
        ls = float(path.cumulative[i + 1] - path.cumulative[i])
        frac = 0.0 if ls <= 0.0 else (s - path.cumulative[i]) / ls
        x_ref[:] = path.points[i] + frac * seg
        if ls > 0.0:
            v_ref[:] = seg * (cfg.s_tr / ls)
        self.index = i + 1
        return x_ref, v_ref

    def compute(self, snap: ModelSnapshot, t: float) -> TaskTerms:
        """Refresh the terms at time ``t`` [s]."""
        fs = snap.frame(self.frame)
        if not self._anchored:
            self.reset(snap, t)
        cfg = self.cfg
        x, vel = fs.p, fs.v
        J, e, de, Kr, Dr, ddx = self._J, self._e, self._de, self._K, self._D, self._ddx
        J[:3] = fs.J[:3]
        self._dJdq[:3] = fs.dJdq[:3]
        if self._time_indexed:
            x_ref, v_ref = self._reference_at(t)
            np.subtract(x_ref, x, out=e[:3])
            np.subtract(v_ref, vel[:3], out=de[:3])
            r = math.sqrt(float(e[:3] @ e[:3]))
            self.distance = r
            self.mode = mode_of(r, cfg.r_i, cfg.r_e)
            self.s_max = math.inf
            self.speed_factor = 1.0
            self.path_length = r
            self.potential_energy = 0.5 * self.K * r * r
            Kr[:3] = self.K
        else:
            r = self._advance(x)
            self.distance = r
            self.mode = mode_of(r, cfg.r_i, cfg.r_e)
            self.s_max = transition_speed(r, cfg.r_i, cfg.r_e, cfg.s_int, cfg.s_tr)
            if self.finished:
                self.mode = TimcMode.DONE
            l_path = r + float(self.path.remaining[self.index])
            self.path_length = l_path
            np.copyto(e[:3], self._dx)
            if r > 0.0:
                np.multiply(self._dx, l_path / r, out=self._el)
            else:
                self._el[:] = 0.0
            v, ep = scaled_spring(self._el, self.K, self.D, self.s_max)
            self.speed_factor = v
            self.potential_energy = ep
            Kr[:3] = v * self.K * (l_path / r if r > 0.0 else 1.0)
            np.negative(vel[:3], out=de[:3])
        Dr[:3] = self.D
        np.multiply(Kr[:3], e[:3], out=ddx[:3])
        ddx[:3] += self.D * de[:3]
        if self.n_rot:
            self._orientation_rows(fs)
        return self._terms

    def _orientation_rows(self, fs: FrameState) -> None:
        """Fill rows 3.. with the tool-axis (2) or full-frame (3) orientation law."""
        axes = self._axes
        if axes is None:  # pragma: no cover - checked at construction
            return
        R = fs.R
        w = self.index
        eo = self._eo
        if self.n_rot == 2:
            z = R[:, 2]
            z_d = axes[w]
            a = np.cross(z, z_d)
            s = math.sqrt(float(a @ a))
            c = float(z @ z_d)
            ang = math.atan2(s, c)
            if s > 1e-12:
                np.multiply(a, ang / s, out=eo)
            elif c < 0.0:  # opposite: rotate about the frame's x axis
                np.multiply(R[:, 0], math.pi, out=eo)
            else:
                eo[:] = 0.0
            self._B[:, 0] = R[:, 0]
            self._B[:, 1] = R[:, 1]
        else:
            quat_from_matrix(R, out=self._q)
            orientation_error(self._q_w[w], self._q, out=eo, tmp=self._qtmp)
            self._B[:] = np.eye(3)
        B = self._B
        k = self.n_rot
        rows = slice(3, 3 + k)
        np.dot(B.T, fs.J[3:], out=self._J[rows])
        np.dot(B.T, fs.dJdq[3:], out=self._dJdq[rows])
        e = B.T @ eo
        self._e[rows] = e
        self._de[rows] = -(B.T @ fs.v[3:])
        if self._time_indexed:
            v = 1.0
        else:
            w_max = self.w_tr * self.s_max / self.cfg.s_tr
            v, _ = scaled_spring(e, self.Ko, self.Do, w_max)
        self.rot_speed_factor = v
        self._K[rows] = v * self.Ko
        self._D[rows] = self.Do
        self._ddx[rows] = self._K[rows] * self._e[rows] + self.Do * self._de[rows]
