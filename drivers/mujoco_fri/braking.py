"""The braking reference of a safety stop (STOP1/STOP2): constant deceleration per joint.

Each joint decelerates from its velocity at the stop, ``v0``, to rest at ``a`` (the configured
deceleration), so it stops after ``T = |v0| / a`` having travelled ``v0² / (2a)``. A joint that
would not stop ``margin`` inside its position limit at that rate brakes harder, just enough to
stop there; a joint already past that point moving outward gets a reference at rest at once.
"""

from __future__ import annotations

import numpy as np

from drivers.mujoco_fri.config import FloatArray
from service.errors import check_shape


class BrakeProfile:
    """Per-joint constant-deceleration stop reference.

    Args:
        n: Number of joints.
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self.q0 = np.zeros(n)
        self.v0 = np.zeros(n)
        self.decel = np.zeros(n)
        self.sign = np.zeros(n)
        self.T = np.zeros(n)
        self._e = np.zeros(n)

    @property
    def duration(self) -> float:
        """Time until every joint's reference is at rest [s]."""
        return float(self.T.max()) if self.n else 0.0

    def start(
        self,
        q0: FloatArray,
        v0: FloatArray,
        decel: FloatArray,
        q_min: FloatArray,
        q_max: FloatArray,
        margin: float,
    ) -> float:
        """Plan the stop from ``(q0, v0)``.

        Args:
            q0: Joint positions at the stop [rad], shape (n,).
            v0: Joint velocities at the stop [rad/s], shape (n,).
            decel: Braking deceleration [rad/s²], shape (n,), > 0.
            q_min: Lower position limits [rad], shape (n,).
            q_max: Upper position limits [rad], shape (n,).
            margin: Distance kept from the limits [rad].

        Returns:
            The duration of the stop [s].
        """
        for name, v in (("q0", q0), ("v0", v0), ("decel", decel), ("q_min", q_min), ("q_max", q_max)):
            check_shape(name, v, (self.n,))
        np.copyto(self.q0, q0)
        np.copyto(self.v0, v0)
        np.sign(v0, out=self.sign)
        np.copyto(self.decel, decel)
        bound = np.where(v0 > 0, q_max - margin, q_min + margin)
        room = (bound - q0) * self.sign
        dist = v0 * v0 / (2.0 * decel)
        moving = self.sign != 0
        blocked = moving & (room <= 0)
        harder = moving & ~blocked & (dist > room)
        safe_room = np.where(harder, room, 1.0)
        self.decel[harder] = (v0[harder] ** 2) / (2.0 * safe_room[harder])
        self.v0[blocked] = 0.0
        self.sign[blocked] = 0.0
        np.divide(np.abs(self.v0), self.decel, out=self.T)
        return self.duration

    def sample(self, elapsed: float, q: FloatArray, v: FloatArray, a: FloatArray) -> None:
        """Write the reference at ``elapsed`` seconds after the stop.

        Args:
            elapsed: Time since the stop [s].
            q: Out: reference positions [rad], shape (n,).
            v: Out: reference velocities [rad/s], shape (n,).
            a: Out: reference accelerations [rad/s²], shape (n,).
        """
        e = self._e
        np.minimum(self.T, max(elapsed, 0.0), out=e)
        # a_s = signed deceleration
        np.multiply(self.decel, self.sign, out=a)
        np.multiply(a, e, out=v)
        np.subtract(self.v0, v, out=v)  # v = v0 - a_s e
        np.add(self.v0, v, out=q)
        np.multiply(q, e, out=q)
        q *= 0.5
        np.add(q, self.q0, out=q)  # q = q0 + (v0 + v) e / 2
        np.negative(a, out=a)
        a[elapsed >= self.T] = 0.0
