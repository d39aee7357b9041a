"""Small task and constraint doubles for the solver tests (and the projector benchmark).

They implement the base interfaces only, with the least logic that exercises the solvers:
Jacobians straight from the snapshot (or constant), commanded accelerations set by the test,
acceleration boxes from a plain implementation of eq. 4.4-4.12.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from service.config.robot import load_robot_config
from service.constraints.base import Constraint, ConstraintRows
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray, ModelSnapshot
from service.tasks.base import ImpedanceKind, Task, TaskTerms

ROBOT_YAML = Path(__file__).resolve().parents[2] / "configs" / "robots" / "iiwa14" / "robot.yaml"


def iiwa_model() -> RobotModel:
    """The project's iiwa 14 model, tracking tcp, flange and elbow."""
    return RobotModel(load_robot_config(ROBOT_YAML), frames=["elbow"])


def random_state(model: RobotModel, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """A configuration well inside the limits, away from the stretched arm and wrist, and a velocity."""
    q = rng.uniform(0.6 * model.q_min, 0.6 * model.q_max)
    q[1] = rng.uniform(0.3, 1.2) * rng.choice([-1.0, 1.0])
    q[3] = rng.uniform(0.5, 1.6) * rng.choice([-1.0, 1.0])
    q[5] = rng.uniform(0.4, 1.6) * rng.choice([-1.0, 1.0])
    dq = rng.uniform(-0.5, 0.5, model.nv)
    return q, dq


class FrameTask(Task):
    """Selected rows of a frame's ``[lin; ang]`` Jacobian with a commanded acceleration.

    OSC: ``ddx`` is the commanded task acceleration. IWIS: ``ddx`` is the reference
    acceleration, ``error``/``derror``/``stiffness``/``damping`` (ratios) set by the test.
    """

    def __init__(
        self,
        name: str,
        frame: str,
        rows: Sequence[int],
        nv: int,
        kind: ImpedanceKind = ImpedanceKind.OSC,
    ) -> None:
        super().__init__(name, len(rows), nv, kind)
        self.frame_name = frame
        self.rows = list(rows)
        self.ddx = np.zeros(len(rows))
        self.error = np.zeros(len(rows))
        self.derror = np.zeros(len(rows))
        self.K = np.ones(len(rows))
        self.xi = np.ones(len(rows))

    @property
    def frames(self) -> tuple[str, ...]:
        return (self.frame_name,)

    def compute(self, snap: ModelSnapshot, t: float) -> TaskTerms:
        fs = snap.frame(self.frame_name)
        self._J[:] = fs.J[self.rows]
        self._dJdq[:] = fs.dJdq[self.rows]
        self._ddx[:] = self.ddx
        self._e[:] = self.error
        self._de[:] = self.derror
        self._K[:] = self.K
        self._D[:] = self.xi
        return self._terms


class MatrixTask(Task):
    """A constant Jacobian ``J`` (``J̇ q̇ = 0``) with commanded acceleration ``ddx``."""

    def __init__(self, name: str, J: FloatArray, kind: ImpedanceKind = ImpedanceKind.OSC) -> None:
        super().__init__(name, J.shape[0], J.shape[1], kind)
        self.J = np.array(J, dtype=float)
        self.ddx = np.zeros(J.shape[0])

    def compute(self, snap: ModelSnapshot, t: float) -> TaskTerms:
        self._J[:] = self.J
        self._ddx[:] = self.ddx
        return self._terms


class JointDamping(Task):
    """``q̈ = -D q̇`` with ``J = I``."""

    def __init__(self, nv: int, damping: float = 10.0, name: str = "damping") -> None:
        super().__init__(name, nv, nv)
        self._J[:] = np.eye(nv)
        self.damping = damping

    def compute(self, snap: ModelSnapshot, t: float) -> TaskTerms:
        np.multiply(snap.dq, -self.damping, out=self._ddx)
        return self._terms


class JointPosture(Task):
    """OSC posture ``q̈ = K (q_d - q) - D q̇`` with ``J = I``."""

    def __init__(self, nv: int, q_d: ArrayLike, K: float = 100.0, D: float = 20.0) -> None:
        super().__init__("posture", nv, nv)
        self._J[:] = np.eye(nv)
        self.q_d = np.array(q_d, dtype=float)
        self.K, self.D = K, D

    def compute(self, snap: ModelSnapshot, t: float) -> TaskTerms:
        self._ddx[:] = self.K * (self.q_d - snap.q) - self.D * snap.dq
        return self._terms


def _upper_bound(
    d: FloatArray, dc: FloatArray, v_max: FloatArray, a_max: FloatArray, dt: float
) -> FloatArray:
    """Upper acceleration bound of eq. 4.4, 4.5 and 4.12, with the root term of eq. 4.8 for the
    next state (``ċ⁺ <= √(2 a (d - ċδt - ½c̈δt²))``), which keeps the limit in discrete time."""
    pos = 2.0 * (d - dc * dt) / dt**2
    vel = (v_max - dc) / dt
    s = 2.0 * d - dc * dt
    sf = np.where(np.isfinite(s), np.maximum(s, 0.0), 0.0)  # no limit: no shaped term
    y = sf / (0.5 * dt + np.sqrt(0.25 * dt**2 + sf / a_max))
    shaped = np.where(np.isfinite(s), np.where(s >= 0.0, (y - dc) / dt, pos), np.inf)
    out: FloatArray = np.minimum.reduce([pos, vel, shaped, a_max])
    return out


def shape_box(
    c: FloatArray,
    dc: FloatArray,
    c_min: FloatArray,
    c_max: FloatArray,
    v_max: FloatArray,
    a_max: FloatArray,
    dt: float,
) -> tuple[FloatArray, FloatArray]:
    """Acceleration box of eq. 4.10-4.12 (symmetric limits), clipped to ``±a_max``; an empty
    box (both sides violated) collapses to its midpoint."""
    hi = _upper_bound(c_max - c, dc, v_max, a_max, dt)
    lo = -_upper_bound(c - c_min, -dc, v_max, a_max, dt)
    hi = np.clip(hi, -a_max, a_max)
    lo = np.clip(lo, -a_max, a_max)
    bad = lo > hi
    mid = 0.5 * (lo + hi)
    lo[bad] = mid[bad]
    hi[bad] = mid[bad]
    return lo, hi


class JointLimitBox(Constraint):
    """Joint rows ``J = I`` with the box of eq. 3.13-3.17 (rows far from a limit stay active)."""

    def __init__(
        self,
        q_min: ArrayLike,
        q_max: ArrayLike,
        v_max: ArrayLike,
        a_max: ArrayLike,
        name: str = "joints",
    ) -> None:
        n = np.asarray(q_min).shape[0]
        super().__init__(name, n, n)
        self.q_min, self.q_max = np.asarray(q_min, float), np.asarray(q_max, float)
        self.v_max, self.a_max = np.asarray(v_max, float), np.asarray(a_max, float)
        self._J[:] = np.eye(n)

    def compute(self, snap: ModelSnapshot, dt: float) -> ConstraintRows:
        self._c[:] = snap.q
        self._dc[:] = snap.dq
        lo, hi = shape_box(snap.q, snap.dq, self.q_min, self.q_max, self.v_max, self.a_max, dt)
        self._lo[:] = lo
        self._hi[:] = hi
        return self._rows


class FixedBox(Constraint):
    """Constant rows ``J`` (``J̇ q̇ = 0``) with a fixed box ``[lo, hi]`` (tests of the loop)."""

    def __init__(self, name: str, J: FloatArray, lo: ArrayLike, hi: ArrayLike) -> None:
        super().__init__(name, J.shape[0], J.shape[1])
        self._J[:] = J
        self.lo = np.asarray(lo, float)
        self.hi = np.asarray(hi, float)

    def compute(self, snap: ModelSnapshot, dt: float) -> ConstraintRows:
        self._c[:] = self._J @ snap.q
        self._dc[:] = self._J @ snap.dq
        self._lo[:] = self.lo
        self._hi[:] = self.hi
        return self._rows


class FrameWall(Constraint):
    """Translational walls on a frame's position axes (rows of ``J_lin``), box from eq. 4.11-4.12."""

    def __init__(
        self,
        name: str,
        frame: str,
        axes: Sequence[int],
        nv: int,
        c_min: ArrayLike,
        c_max: ArrayLike,
        v_max: float = 1.0,
        a_max: float = 10.0,
    ) -> None:
        super().__init__(name, len(axes), nv)
        self.frame_name = frame
        self.axes = list(axes)
        self.c_min = np.asarray(c_min, float)
        self.c_max = np.asarray(c_max, float)
        self.v_max = np.full(len(axes), v_max)
        self.a_max = np.full(len(axes), a_max)

    @property
    def frames(self) -> tuple[str, ...]:
        return (self.frame_name,)

    def compute(self, snap: ModelSnapshot, dt: float) -> ConstraintRows:
        fs = snap.frame(self.frame_name)
        self._J[:] = fs.J[self.axes]
        self._dJdq[:] = fs.dJdq[self.axes]
        self._c[:] = fs.p[self.axes]
        self._dc[:] = fs.v[self.axes]
        lo, hi = shape_box(self._c, self._dc, self.c_min, self.c_max, self.v_max, self.a_max, dt)
        self._lo[:] = lo
        self._hi[:] = hi
        return self._rows
