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
        self._force = [np.array(c.force, dtype=float) for c in cfgs]
        self._torque = [np.array(c.torque, dtype=float) for c in cfgs]
        self._point_body = [tuple(float(x) for x in c.point) for c in cfgs]
        self._force_xyz = [tuple(float(x) for x in c.force) for c in cfgs]
        self._torque_xyz = [tuple(float(x) for x in c.torque) for c in cfgs]
        self._spring_f = [np.zeros(3) for _ in cfgs]
        self._anchor: list[FloatArray | None] = [
            None if c.spring is None or c.spring.anchor is None else np.array(c.spring.anchor, dtype=float)
            for c in cfgs
        ]
        self._vel = np.zeros(6)
        self._p = np.zeros(3)
        self._f = np.zeros(3)
        self._m = np.zeros(3)

    def __len__(self) -> int:
        return len(self._cfgs)

    def _point_xyz(self, data: mujoco.MjData, i: int) -> tuple[float, float, float]:
        """Point of application of wrench ``i`` in world coordinates [m] (body pose current)."""
        b = self._bodies[i]
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = data.xmat[b].tolist()
        ox, oy, oz = data.xpos[b].tolist()
        x, y, z = self._point_body[i]
        return (ox + r00 * x + r01 * y + r02 * z, oy + r10 * x + r11 * y + r12 * z,
                oz + r20 * x + r21 * y + r22 * z)

    def _point_world(self, data: mujoco.MjData, i: int, out: FloatArray) -> FloatArray:
        out[:] = self._point_xyz(data, i)
        return out

    def _scale(self, i: int, t: float) -> float:
        c = self._cfgs[i]
        return ramp_scale(t, c.t0, c.t1, c.ramp)

    def _force_at(self, i: int, s: float, out: FloatArray) -> FloatArray:
        """Scaled force of wrench ``i`` [N]: constant part plus the spring force of the last apply."""
        np.add(self._force[i], self._spring_f[i], out=out)
        out *= s
        return out

    def _update_spring(self, i: int, data: mujoco.MjData, p: tuple[float, float, float],
                       active: bool) -> None:
        """Spring force ``k (a - p) - d ṗ`` at the point ``p`` [m] (velocities current).

        ``ṗ = v_o + ω × (p - o)`` from the body's velocity at its origin ``o``.
        """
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
            anchor = np.array(p)
            self._anchor[i] = anchor
        b = self._bodies[i]
        mujoco.mj_objectVelocity(self._model, data, mujoco.mjtObj.mjOBJ_BODY, b, self._vel, 0)
        wx, wy, wz, vx, vy, vz = self._vel.tolist()  # [angular; linear] at the body origin, world axes
        ox, oy, oz = data.xpos[b].tolist()
        px, py, pz = p
        rx, ry, rz = px - ox, py - oy, pz - oz
        vx += wy * rz - wz * ry
        vy += wz * rx - wx * rz
        vz += wx * ry - wy * rx
        ax, ay, az = anchor.tolist()
        k, d = sp.stiffness, sp.damping
        f[:] = (k * (ax - px) - d * vx, k * (ay - py) - d * vy, k * (az - pz) - d * vz)

    def apply(self, t: float, data: mujoco.MjData) -> bool:
        """Add the wrenches active at ``t`` to ``data.xfrc_applied`` (kinematics must be current).

        The lever arm of a force ``F`` at ``p`` about the CoM ``c`` is written out,
        ``τ += (p - c) × F``, in plain float arithmetic (three-vectors: numpy's per-call cost
        would dominate).

        Returns:
            True if any wrench is active.
        """
        active = False
        xfrc = data.xfrc_applied
        for i, b in enumerate(self._bodies):
            c = self._cfgs[i]
            s = ramp_scale(t, c.t0, c.t1, c.ramp)
            p: tuple[float, float, float] | None = None
            if c.spring is not None:
                p = self._point_xyz(data, i)
                self._update_spring(i, data, p, c.t0 <= t and (c.t1 is None or t <= c.t1))
            if s == 0.0:
                continue
            active = True
            if p is None:
                p = self._point_xyz(data, i)
            f0, f1, f2 = self._force_xyz[i]
            s0, s1, s2 = self._spring_f[i].tolist()
            fx, fy, fz = (f0 + s0) * s, (f1 + s1) * s, (f2 + s2) * s
            t0, t1, t2 = self._torque_xyz[i]
            cx, cy, cz = data.xipos[b].tolist()
            rx, ry, rz = p[0] - cx, p[1] - cy, p[2] - cz
            row = xfrc[b]
            w0, w1, w2, w3, w4, w5 = row.tolist()
            row[:] = (w0 + fx, w1 + fy, w2 + fz,
                      w3 + t0 * s + (ry * fz - rz * fy),
                      w4 + t1 * s + (rz * fx - rx * fz),
                      w5 + t2 * s + (rx * fy - ry * fx))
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
