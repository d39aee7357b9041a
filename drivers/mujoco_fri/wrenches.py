"""Scripted external wrenches (a person's push), applied through MuJoCo's ``xfrc_applied``.

``xfrc_applied`` holds, per body, a force and a torque at the body's centre of mass in world
axes. A force ``F`` at a point ``p`` of a body therefore enters as ``(F, τ + (p - c) × F)`` with
``c`` the body's CoM. The robot rewrites the whole array every physics step (a passive viewer
clears it on each sync), from the kinematics of that step.

A wrench with a ``spring`` (a holding hand) depends on the state: its force is computed in
`ScriptedWrenches.apply` from the point's position and velocity after ``mj_step1`` and kept, so
the ground truth (`joint_torque`, `applied`) reports the force that acted in that step. An anchor
left open is taken where the point is when the wrench becomes active, and released when it ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from drivers.mujoco_fri.build import SimModel
from drivers.mujoco_fri.config import FloatArray, WrenchConfig


@dataclass(frozen=True, slots=True)
class AppliedWrench:
    """A wrench acting at one instant (ground truth).

    Attributes:
        name: Label of the scripted wrench.
        body: Body name.
        point: Point of application in world coordinates [m], shape (3,).
        force: Force in world axes [N], shape (3,).
        torque: Pure torque in world axes [Nm], shape (3,).
    """

    name: str
    body: str
    point: FloatArray
    force: FloatArray
    torque: FloatArray


def ramp_scale(t: float, t0: float, t1: float | None, ramp: float) -> float:
    """Trapezoid scale of a scripted wrench at time ``t`` [s], in [0, 1]."""
    if t < t0 or (t1 is not None and t > t1):
        return 0.0
    s = 1.0
    if ramp > 0.0:
        s = min(s, (t - t0) / ramp)
        if t1 is not None:
            s = min(s, (t1 - t) / ramp)
    return max(0.0, min(1.0, s))


class ScriptedWrenches:
    """The configured wrenches of a simulation.

    Args:
        sim_model: The compiled model (for body ids).
        cfgs: The wrench settings.

    Raises:
        ConfigError: A wrench names an unknown body (key ``wrenches[i].body``).
    """

    def __init__(self, sim_model: SimModel, cfgs: list[WrenchConfig]) -> None:
        self._cfgs = list(cfgs)
        self._model = sim_model.model
        self._bodies = [sim_model.body_id(c.body, key=f"wrenches[{i}].body") for i, c in enumerate(cfgs)]
        self._names = [c.name or f"wrench{i}" for i, c in enumerate(cfgs)]
        self._body_names = [sim_model.model.body(b).name for b in self._bodies]
        self._point = [np.array(c.point, dtype=float) for c in cfgs]
        self._force = [np.array(c.force, dtype=float) for c in cfgs]
        self._torque = [np.array(c.torque, dtype=float) for c in cfgs]
        self._spring_f = [np.zeros(3) for _ in cfgs]
        self._anchor: list[FloatArray | None] = [
            None if c.spring is None or c.spring.anchor is None else np.array(c.spring.anchor, dtype=float)
            for c in cfgs
        ]
        self._vel = np.zeros(6)
        self._p = np.zeros(3)
        self._f = np.zeros(3)
        self._m = np.zeros(3)
        self._tmp = np.zeros(3)

    def __len__(self) -> int:
        return len(self._cfgs)

    def _point_world(self, data: mujoco.MjData, i: int, out: FloatArray) -> FloatArray:
        b = self._bodies[i]
        np.dot(data.xmat[b].reshape(3, 3), self._point[i], out=out)
        out += data.xpos[b]
        return out

    def _scale(self, i: int, t: float) -> float:
        c = self._cfgs[i]
        return ramp_scale(t, c.t0, c.t1, c.ramp)

    def _force_at(self, i: int, s: float, out: FloatArray) -> FloatArray:
        """Scaled force of wrench ``i`` [N]: constant part plus the spring force of the last apply."""
        np.add(self._force[i], self._spring_f[i], out=out)
        out *= s
        return out

    def _update_spring(self, i: int, data: mujoco.MjData, p: FloatArray, active: bool) -> None:
        """Spring force ``k (a - p) - d ṗ`` at the point ``p`` (velocities current)."""
        sp = self._cfgs[i].spring
        if sp is None:
            return
        f = self._spring_f[i]
        if not active:
            f[:] = 0.0
            if sp.anchor is None:
                self._anchor[i] = None
            return
        anchor = self._anchor[i]
        if anchor is None:
            anchor = p.copy()
            self._anchor[i] = anchor
        b = self._bodies[i]
        mujoco.mj_objectVelocity(self._model, data, mujoco.mjtObj.mjOBJ_BODY, b, self._vel, 0)
        np.subtract(p, data.xpos[b], out=self._tmp)
        v = np.cross(self._vel[:3], self._tmp)
        v += self._vel[3:]
        np.subtract(anchor, p, out=f)
        f *= sp.stiffness
        f -= sp.damping * v

    def apply(self, t: float, data: mujoco.MjData) -> bool:
        """Add the wrenches active at ``t`` to ``data.xfrc_applied`` (kinematics must be current).

        Returns:
            True if any wrench is active.
        """
        active = False
        for i, b in enumerate(self._bodies):
            s = self._scale(i, t)
            c = self._cfgs[i]
            on = c.t0 <= t and (c.t1 is None or t <= c.t1)
            if c.spring is not None:
                self._update_spring(i, data, self._point_world(data, i, self._p), on)
            if s == 0.0:
                continue
            active = True
            self._force_at(i, s, self._f)
            np.multiply(self._torque[i], s, out=self._m)
            p = self._point_world(data, i, self._p)
            np.subtract(p, data.xipos[b], out=self._tmp)
            data.xfrc_applied[b, :3] += self._f
            data.xfrc_applied[b, 3:] += self._m
            data.xfrc_applied[b, 3:] += np.cross(self._tmp, self._f)
        return active

    def joint_torque(
        self, t: float, model: mujoco.MjModel, data: mujoco.MjData, out: FloatArray
    ) -> FloatArray:
        """Joint torques ``Σ Jᵀ F`` of the wrenches active at ``t`` [Nm] (kinematics current).

        Computed independently of ``xfrc_applied`` with ``mj_applyFT`` at the point itself.

        Args:
            t: Time [s].
            model: The model.
            data: The data whose kinematics are used.
            out: Out: joint torques, shape (nv,).
        """
        out[:] = 0.0
        for i, b in enumerate(self._bodies):
            s = self._scale(i, t)
            if s == 0.0:
                continue
            self._force_at(i, s, self._f)
            np.multiply(self._torque[i], s, out=self._m)
            p = self._point_world(data, i, self._p)
            mujoco.mj_applyFT(model, data, self._f, self._m, p, b, out)
        return out

    def applied(self, t: float, data: mujoco.MjData) -> list[AppliedWrench]:
        """The wrenches active at ``t`` (new arrays; for ground truth)."""
        result = []
        for i in range(len(self._cfgs)):
            s = self._scale(i, t)
            if s == 0.0:
                continue
            result.append(
                AppliedWrench(
                    name=self._names[i],
                    body=self._body_names[i],
                    point=self._point_world(data, i, np.zeros(3)),
                    force=self._force_at(i, s, np.zeros(3)),
                    torque=self._torque[i] * s,
                )
            )
        return result
