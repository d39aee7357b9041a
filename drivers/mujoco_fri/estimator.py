"""The robot's external joint torque estimate, from the simulator's dynamics, low-pass filtered.

The LBR's joint torque sensors sit on the link side of the gears, so drive friction and damping
do not reach them: the sensor torque is ``τ_s = τ_act + τ_damper + τ_friction`` (the latter two
are the passive and dry-friction torques MuJoCo applies, both opposing motion). The link
dynamics ``M q̈ + b = τ_s + τ_ext`` (``b = ν + g``, MuJoCo's ``qfrc_bias``) give

    τ_ext,raw = M q̈ + b - τ_s,

evaluated at each physics step from that step's ``qacc``, ``qfrc_bias`` and forces. It contains
the applied wrenches ``Jᵀ F`` and any joint-limit (end-stop) reaction. The estimate reported is
``τ_ext,raw`` through a first-order low-pass filter of cut-off ``f_c``:
``y += α (x - y)`` with ``α = 1 - exp(-2π f_c h)`` per physics step ``h``.

The robot evaluates ``M`` and ``b`` with its *own* model, which knows its links but not an
unmodelled payload. When the simulation carries such a payload, ``M`` and ``b`` come from an
internal copy of the model without it (same links, same mismatch), so the payload's weight and
inertia forces appear in the estimate, as they would on a real LBR.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from drivers.mujoco_fri.config import FloatArray
from service.errors import check_shape


class ExternalTorqueEstimator:
    """First-order filtered external torque estimate.

    Args:
        n: Number of joints.
        cutoff_hz: Filter cut-off [Hz]; 0 disables the filter.
        h: Update period [s] (the physics step).
        internal: The robot's own model and a data buffer for it, when it differs from the
            simulated one (an unmodelled payload); None: the simulated model is the robot's.
    """

    def __init__(
        self,
        n: int,
        cutoff_hz: float,
        h: float,
        internal: tuple[mujoco.MjModel, mujoco.MjData] | None = None,
    ) -> None:
        self.n = n
        self._internal = internal
        self.alpha = 1.0 if cutoff_hz <= 0 else 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * h)
        self.raw = np.zeros(n)
        self.value = np.zeros(n)
        self._tmp = np.zeros(n)

    def reset(self, initial: FloatArray | None = None) -> None:
        """Restart the filter at ``initial`` (default zero) [Nm], shape (n,)."""
        if initial is None:
            self.value[:] = 0.0
            self.raw[:] = 0.0
        else:
            check_shape("initial", initial, (self.n,))
            np.copyto(self.value, initial)
            np.copyto(self.raw, initial)

    def compute_raw(self, model: mujoco.MjModel, data: mujoco.MjData, tau_sensor: FloatArray) -> FloatArray:
        """Unfiltered ``M q̈ + b - τ_s`` [Nm] from the last dynamics evaluation, into ``raw``.

        Args:
            model: The model.
            data: Data after ``mj_step2`` / ``mj_forward`` (``qM``, ``qacc``, ``qfrc_bias``).
            tau_sensor: Link-side joint torque ``τ_s`` [Nm], shape (n,).
        """
        if self._internal is None:
            mujoco.mj_mulM(model, data, self._tmp, data.qacc)
            np.add(self._tmp, data.qfrc_bias, out=self.raw)
        else:
            mi, di = self._internal
            np.copyto(di.qpos, data.qpos)
            np.copyto(di.qvel, data.qvel)
            np.copyto(di.qacc, data.qacc)
            mujoco.mj_kinematics(mi, di)
            mujoco.mj_comPos(mi, di)
            mujoco.mj_comVel(mi, di)
            mujoco.mj_rne(mi, di, 1, self.raw)  # M q̈ + b of the robot's own model
        np.subtract(self.raw, tau_sensor, out=self.raw)
        return self.raw

    def update(self, model: mujoco.MjModel, data: mujoco.MjData, tau_sensor: FloatArray) -> FloatArray:
        """Compute the raw estimate and advance the filter by one step; returns the estimate."""
        self.compute_raw(model, data, tau_sensor)
        np.subtract(self.raw, self.value, out=self._tmp)
        self._tmp *= self.alpha
        self.value += self._tmp
        return self.value
