"""Ground truth of the simulated robot, kept apart from what the robot reports over FRI."""

from __future__ import annotations

from dataclasses import dataclass

from drivers.mujoco_fri.config import FloatArray
from drivers.mujoco_fri.wrenches import AppliedWrench


@dataclass(frozen=True, slots=True)
class GroundTruth:
    """The true state of the simulation after a step (for evaluation only; never for control).

    ``q`` and ``dq`` are the state at ``t``. The dynamic quantities come from the last physics
    evaluation of the step, at ``t_eval = t - physics_dt``, which produced that state.

    Attributes:
        t: Time [s].
        q: Joint positions [rad], shape (n,).
        dq: Joint velocities [rad/s], shape (n,).
        ddq: Joint accelerations [rad/s²] at ``t_eval``, shape (n,) (before a brake lock).
        tau_motor: Total drive torque incl. the robot's gravity compensation, after the torque
            limits [Nm], shape (n,); zero with the brakes locked (drives off).
        tau_sensor: Link-side joint torque (what the torque sensors see, noise-free) [Nm],
            shape (n,).
        tau_ext_true: ``Σ Jᵀ F`` of the applied wrenches [Nm], shape (n,).
        wrenches: The wrenches acting at ``t_eval`` (points in world coordinates).
        t_eval: Time of the dynamics evaluation [s].
    """

    t: float
    q: FloatArray
    dq: FloatArray
    ddq: FloatArray
    tau_motor: FloatArray
    tau_sensor: FloatArray
    tau_ext_true: FloatArray
    wrenches: tuple[AppliedWrench, ...]
    t_eval: float
