"""The MuJoCo model of the robot, compiled from the same URDF as the controller's model.

What is added to the URDF: one drive per joint (a general actuator ``τ = u - K q - D q̇`` whose
gains the robot sets per control mode), robot-side gravity compensation (body ``gravcomp = 1`` with
joint ``actuatorgravcomp``, so it appears in ``qfrc_actuator`` and counts against the torque
limits), the hardware position and torque limits of the robot config, joint friction and damping,
model mismatch (mass and inertia factors per link) and an optional payload that is not compensated.
Dry friction uses a stiff friction constraint (``solref = [2 h, 1]``, ``solimp = 0.999``), so a
joint sticks under torques below its friction torque.
Static frames such as ``flange`` stay bodies (``fusestatic`` off). Self-collisions are off: robot
geoms have ``contype = 1, conaffinity = 0``, so they still collide with environment geoms that have
``conaffinity = 1``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from drivers.mujoco_fri.config import SimConfig, joint_vector
from service.config.robot import RobotConfig
from service.errors import ConfigError, ModelError

PAYLOAD_BODY = "payload"
"""Name of the body that carries the configured payload."""

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


@dataclass(frozen=True, slots=True)
class SimModel:
    """A compiled model and the indices the robot needs.

    Attributes:
        model: The compiled MuJoCo model.
        joint_names: Actuated joints in model order, shape (n,).
        qpos_adr: qpos address of each joint, shape (n,).
        dof_adr: dof address of each joint, shape (n,).
        frames: Frame roles of the robot config -> body names.
    """

    model: mujoco.MjModel
    joint_names: tuple[str, ...]
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    frames: dict[str, str]

    @property
    def n(self) -> int:
        """Number of actuated joints."""
        return len(self.joint_names)

    def body_id(self, name: str, key: str = "body") -> int:
        """Id of a body given by name or frame role.

        Raises:
            ConfigError: If there is no such body; the message names ``key``.
        """
        body = self.frames.get(name, name)
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid < 0:
            names = [self.model.body(i).name for i in range(1, self.model.nbody)]
            raise ConfigError(f"sim: {key}: unknown body {name!r}; bodies: {names}")
        return int(bid)


def _spec_from_urdf(urdf: Path) -> mujoco.MjSpec:
    """Parse the URDF, keeping the parser's warnings (duplicate geom names) off stderr."""
    if not urdf.is_file():
        raise ModelError(f"URDF not found: {urdf}")
    try:
        with open(os.devnull, "w") as devnull:
            saved = os.dup(2)
            os.dup2(devnull.fileno(), 2)
            try:
                return mujoco.MjSpec.from_file(str(urdf))
            finally:
                os.dup2(saved, 2)
                os.close(saved)
    except ValueError as exc:
        raise ModelError(f"{urdf}: MuJoCo cannot parse it: {exc}") from exc


def _apply_mismatch(spec: mujoco.MjSpec, sim: SimConfig) -> None:
    links = {b.name: b for b in spec.bodies if b.name != "world"}
    for key in ("mass_scale", "inertia_scale"):
        value = getattr(sim.mismatch, key)
        if isinstance(value, dict):
            for link in value:
                if link not in links:
                    raise ConfigError(f"sim: mismatch.{key}.{link}: unknown link; links: {sorted(links)}")
    for name, body in links.items():
        s_m = sim.mismatch.scale_of("mass_scale", name)
        s_i = sim.mismatch.scale_of("inertia_scale", name)
        body.mass = body.mass * s_m
        full = np.asarray(body.fullinertia, dtype=float)
        if np.all(np.isfinite(full)):
            body.fullinertia = full * s_i
        else:
            body.inertia = np.asarray(body.inertia, dtype=float) * s_i


def _add_payload(spec: mujoco.MjSpec, sim: SimConfig, frames: dict[str, str]) -> None:
    p = sim.payload
    if p is None:
        return
    parent_name = frames.get(p.body, p.body)
    try:
        parent = spec.body(parent_name)
    except (KeyError, ValueError):
        parent = None
    if parent is None:
        raise ConfigError(f"sim: payload.body: unknown body {p.body!r}")
    body = parent.add_body(name=PAYLOAD_BODY)
    body.mass = p.mass
    body.ipos = list(p.com)
    ixx, iyy, izz = p.inertia[:3]
    ixy, ixz, iyz = p.inertia[3:] if len(p.inertia) == 6 else (0.0, 0.0, 0.0)
    if ixy == ixz == iyz == 0.0:
        body.inertia = [ixx, iyy, izz]  # principal axes = body axes; a point mass is allowed
        body.iquat = [1.0, 0.0, 0.0, 0.0]
    else:
        body.fullinertia = [ixx, iyy, izz, ixy, ixz, iyz]
    body.explicitinertial = True
    body.gravcomp = 0.0


def build_model(robot_cfg: RobotConfig, sim: SimConfig) -> SimModel:
    """Compile the MuJoCo model of ``robot_cfg`` with the settings of ``sim``.

    Args:
        robot_cfg: The robot (URDF, joints, limits).
        sim: The simulation settings.

    Returns:
        The compiled model and its indices.

    Raises:
        ModelError: The URDF cannot be compiled or does not match the robot config.
        ConfigError: A sim setting names an unknown link or has the wrong joint count.
    """
    n = robot_cfg.dof
    sim.check_joint_counts(n)
    spec = _spec_from_urdf(robot_cfg.urdf)
    spec.compiler.fusestatic = False
    spec.compiler.degree = False
    spec.compiler.balanceinertia = False
    spec.compiler.boundmass = 0.0
    spec.compiler.boundinertia = 0.0

    all_joints = [j.name for j in spec.joints]
    wanted = list(robot_cfg.joints) if robot_cfg.joints is not None else all_joints
    unknown = [j for j in wanted if j not in all_joints]
    if unknown:
        raise ModelError(f"{robot_cfg.urdf}: joints {unknown} not in the URDF")
    if [j for j in all_joints if j in wanted] != wanted:
        raise ModelError(f"{robot_cfg.urdf}: joints must be listed in tree order {all_joints}, got {wanted}")
    for j in list(spec.joints):
        if j.name not in wanted:
            spec.delete(j)  # the body stays fixed to its parent at q = 0
    if len(wanted) != n:
        raise ModelError(f"{robot_cfg.urdf}: {len(wanted)} joints, config limits give {n}")

    frames = dict(robot_cfg.frames)
    _apply_mismatch(spec, sim)
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    _add_payload(spec, sim, frames)

    lim = robot_cfg.limits
    friction = joint_vector(sim.friction, n, "friction")
    damping = joint_vector(sim.damping, n, "damping")
    for i, name in enumerate(wanted):
        j = spec.joint(name)
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.range = [lim.position_min[i], lim.position_max[i]]
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.actfrcrange = [-lim.torque_max[i], lim.torque_max[i]]
        j.actgravcomp = True
        j.armature = 0.0
        j.damping = [float(damping[i]), 0.0, 0.0]
        j.frictionloss = float(friction[i])
        # Stiff dry friction: MuJoCo's default (soft) friction constraint lets a joint creep
        # under torques well below the friction torque.
        j.solref_friction = [2.0 * sim.physics_dt, 1.0]
        j.solimp_friction = [0.999, 0.999, 0.001, 0.5, 2.0]
        spec.add_actuator(
            name=f"drive_{name}",
            target=name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            gainprm=[1.0] + [0.0] * 9,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            biasprm=[0.0] * 10,
            ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
        )
    for geom in spec.geoms:
        geom.contype = 1
        geom.conaffinity = 0

    spec.option.timestep = sim.physics_dt
    spec.option.integrator = _INTEGRATORS[sim.integrator]
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
    try:
        model = spec.compile()
    except ValueError as exc:
        raise ModelError(f"{robot_cfg.urdf}: MuJoCo cannot compile it: {exc}") from exc

    qpos_adr = np.array([model.jnt_qposadr[model.joint(nm).id] for nm in wanted], dtype=int)
    dof_adr = np.array([model.jnt_dofadr[model.joint(nm).id] for nm in wanted], dtype=int)
    if model.nv != n or not np.array_equal(dof_adr, np.arange(n)):
        raise ModelError(
            f"{robot_cfg.urdf}: expected {n} hinge joints as the only dofs, model has nv={model.nv}"
        )
    for role, frame in frames.items():
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, frame) < 0:
            raise ModelError(f"{robot_cfg.urdf}: frame {role}={frame!r} is not a body of the MuJoCo model")
    return SimModel(model=model, joint_names=tuple(wanted), qpos_adr=qpos_adr, dof_adr=dof_adr, frames=frames)
