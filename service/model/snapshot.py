"""The per-cycle model snapshot: computed once by `RobotModel.update`, then only read.

All arrays are read-only views of buffers owned by the `RobotModel` (its own buffers or those of
its pinocchio ``Data``); they are refreshed in place every cycle, so a consumer that needs a value
beyond the cycle must copy it. Writing to any of them raises ``ValueError``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from service.errors import ModelError, PhriError

FloatArray = NDArray[np.float64]


def _readonly(a: FloatArray) -> FloatArray:
    v = a.view()
    v.flags.writeable = False
    return v


@dataclass(frozen=True, slots=True)
class FrameState:
    """Kinematics of one named frame, world axes (LOCAL_WORLD_ALIGNED).

    Attributes:
        name: URDF frame name.
        R: Orientation of the frame in the world, ``R ∈ SO(3)``, shape (3, 3).
        p: Position of the frame origin in the world [m], shape (3,).
        J: Jacobian ``[J_lin; J_ang] ∈ R^{6×nv}`` mapping q̇ [rad/s] to the origin's linear
            velocity [m/s] and the frame's angular velocity [rad/s], both in world axes.
        dJdq: ``J̇ q̇ ∈ R^6``: the classical acceleration of the origin [m/s²] and the angular
            acceleration [rad/s²] at zero joint acceleration, world axes.
        v: Twist ``J q̇ ∈ R^6`` [m/s, rad/s].
        block: Index of this frame's rows in the snapshot's stacked frame arrays
            (`ModelSnapshot.frame_jacobians`, `ModelSnapshot.frame_motion`); -1: not in them.
    """

    name: str
    R: FloatArray
    p: FloatArray
    J: FloatArray
    dJdq: FloatArray
    v: FloatArray
    block: int = -1


class ModelSnapshot:
    """Dynamics and kinematics of the robot at one instant; read-only.

    Attributes:
        t: Time of the state [s].
        q: Joint positions [rad], shape (nv,).
        dq: Joint velocities [rad/s], shape (nv,).
        M: Joint-space inertia matrix [kg·m²], symmetric, shape (nv, nv).
        M_inv: Its inverse, symmetric, shape (nv, nv).
        nu: Coriolis and centrifugal torques ``ν = C(q, q̇) q̇`` [Nm], shape (nv,).
        g: Gravity torques [Nm], shape (nv,). Dynamics: ``M q̈ + ν + g = τ + τ_ext``.
        nle: ``ν + g`` [Nm], shape (nv,) (the model's own sum, so ``M q̈ + nle`` is one addition).
        frames: Frame name -> `FrameState` for every frame the model was asked to track.
        frame_jacobians: Every tracked frame's ``J`` stacked, shape (blocks, 6, nv): frame ``f``
            is ``frame_jacobians[f.block]``. Frames that coincide share a block.
        frame_motion: Every tracked frame's twist and ``J̇ q̇`` stacked, shape (blocks, 12):
            ``[v; dJdq]`` of frame ``f`` is ``frame_motion[f.block]``.
    """

    __slots__ = (
        "M", "M_inv", "_L", "_L_buf", "_L_stale", "_nu", "_nu_buf", "_nu_stale", "dq", "frame_jacobians",
        "frame_motion", "frames", "g", "nle", "q", "t",
    )

    def __init__(
        self,
        *,
        q: FloatArray,
        dq: FloatArray,
        M: FloatArray,
        M_inv: FloatArray,
        L: FloatArray,
        nu: FloatArray,
        g: FloatArray,
        frames: dict[str, FrameState],
        nle: FloatArray,
        frame_jacobians: FloatArray,
        frame_motion: FloatArray,
    ) -> None:
        """Wrap the owner's buffers; ``L`` and ``nu`` are the buffers ``L`` and ``ν`` are written to.

        ``ν = nle - g`` is formed on the first read of `nu` after each update.
        """
        self.t = 0.0
        self.q = _readonly(q)
        self.dq = _readonly(dq)
        self.M = _readonly(M)
        self.M_inv = _readonly(M_inv)
        self._L_buf = L
        self._L = _readonly(L)
        self._L_stale = True
        self._nu_buf = nu
        self._nu = _readonly(nu)
        self._nu_stale = True
        self.g = _readonly(g)
        self.nle = _readonly(nle)
        self.frames = frames
        self.frame_jacobians = _readonly(frame_jacobians)
        self.frame_motion = _readonly(frame_motion)

    @property
    def L(self) -> FloatArray:
        """Lower Cholesky factor of M, ``M = L Lᵀ``, shape (nv, nv).

        Computed from `M` on the first read after each update (most cycles never need it).

        Raises:
            ModelError: If M is not positive definite.
        """
        if self._L_stale:
            try:
                np.copyto(self._L_buf, np.linalg.cholesky(self.M))
            except np.linalg.LinAlgError as exc:
                raise ModelError(f"M is not positive definite at q = {self.q.tolist()}") from exc
            self._L_stale = False
        return self._L

    @property
    def nu(self) -> FloatArray:
        """Coriolis and centrifugal torques ``ν = C(q, q̇) q̇ = nle - g`` [Nm], shape (nv,).

        Formed from `nle` and `g` on the first read after each update (the total torque of a
        solver needs only ``nle``).
        """
        if self._nu_stale:
            np.subtract(self.nle, self.g, out=self._nu_buf)
            self._nu_stale = False
        return self._nu

    def _mark_updated(self, t: float) -> None:
        """Called by the owner after it refreshed the buffers for time ``t`` [s]."""
        self.t = t
        self._L_stale = True
        self._nu_stale = True

    @property
    def nv(self) -> int:
        """Number of joints."""
        return int(self.q.shape[0])

    def frame(self, name: str) -> FrameState:
        """Return the tracked frame ``name``.

        Raises:
            PhriError: If the frame is not tracked by this snapshot's model.
        """
        try:
            return self.frames[name]
        except KeyError:
            raise PhriError(
                f"frame {name!r} is not tracked; tracked frames: {sorted(self.frames)}"
            ) from None

    def kinetic_energy(self) -> float:
        """Kinetic energy ``½ q̇ᵀ M q̇`` [J]."""
        return 0.5 * float(self.dq @ self.M @ self.dq)
