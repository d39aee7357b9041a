"""The floor of the projector solvers: a minimal numpy operational-space controller.

One Cartesian position task on a frame (unit-mass OSC, eq. 2.12) and a joint posture in its
dynamically consistent null space, nothing else (no constraints, no singularity handling, no
diagnostics). Pinocchio gives the model terms, numpy the rest, every buffer preallocated:

    pinocchio: computeAllTerms (M, ν + g, g, joint Jacobians and their variation),
               cholesky decompose + computeMinv (M⁻¹), getFrameJacobian and
               getFrameJacobianTimeVariation of the frame (LOCAL_WORLD_ALIGNED)
    Λ = (J M⁻¹ Jᵀ)⁻¹                                           J ∈ R^{3×n}
    F = Λ (ẍ_d + K (x_d - x) + D (ẋ_d - J q̇) - J̇ q̇)         [N]
    τ₀ = M (K_q (q₀ - q) - D_q q̇)                              posture, as an OSC joint task
    τ = Jᵀ F + τ₀ - Jᵀ (Λ J M⁻¹ τ₀) + ν + g                    Nᵀ τ₀ with N = I - M⁻¹ Jᵀ Λ J

which gives ``J q̈ + J̇ q̇ = ẍ_d + K e + D ė`` exactly (the task acceleration of the augmented
projector, Algorithm 1, for the same two tasks with no row active) and, in the null space, the
M-orthogonal projection ``N q̈₀`` of the posture's acceleration (the classic dynamically
consistent posture; Algorithm 1 resolves the posture through its augmented projected Jacobian
instead, so the null-space motion of the two differs). ``tools/bench_suite.py`` checks the
torque against RNEA of ``J̄ a + N q̈₀`` and the task acceleration against the augmented projector
on random states, and times ``step`` (model terms included) against the project's solvers.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class OscFloor:
    """Minimal OSC with a null-space posture for a pinocchio model.

    Args:
        model: Pinocchio model (fixed base, ``nq == nv``).
        frame: Name of the task frame.
        stiffness: Unit-mass task stiffness ``K`` [1/s²].
        posture_stiffness: Unit-mass posture stiffness ``K_q`` [1/s²].
        posture: Posture ``q₀`` [rad], shape (n,).
        damping_ratio: ``ξ`` of both dampings ``D = 2 ξ √K``.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str,
        *,
        stiffness: float,
        posture_stiffness: float,
        posture: np.ndarray,
        damping_ratio: float = 1.0,
    ) -> None:
        if not model.existFrame(frame):
            raise ValueError(f"frame {frame!r} not in the model")
        n = int(model.nv)
        if posture.shape != (n,):
            raise ValueError(f"posture: expected shape ({n},), got {posture.shape}")
        self.model, self.data = model, model.createData()
        self.fid = int(model.getFrameId(frame))
        self.n = n
        self.K, self.D = stiffness, 2.0 * damping_ratio * stiffness**0.5
        self.Kq, self.Dq = posture_stiffness, 2.0 * damping_ratio * posture_stiffness**0.5
        self.q0 = posture.astype(float).copy()
        self.tau = np.zeros(n)
        self._M = np.zeros((n, n))
        self._iu = np.triu_indices(n, 1)
        self._JMinv = np.zeros((3, n))
        self._Linv = np.zeros((3, 3))
        self._a = np.zeros(3)
        self._F = np.zeros(3)
        self._y = np.zeros(3)
        self._qa = np.zeros(n)
        self._tau0 = np.zeros(n)
        self._tmp = np.zeros(n)

    def step(
        self, q: np.ndarray, dq: np.ndarray, xd: np.ndarray, dxd: np.ndarray, ddxd: np.ndarray
    ) -> np.ndarray:
        """Total torque [Nm] (gravity included) of one cycle at ``(q, q̇)``, shape (n,).

        Args:
            q: Joint positions [rad], shape (n,).
            dq: Joint velocities [rad/s], shape (n,).
            xd: Desired frame position [m], world, shape (3,).
            dxd: Desired velocity [m/s], shape (3,).
            ddxd: Desired acceleration [m/s²], shape (3,).

        Returns:
            The torque buffer (overwritten by the next call).
        """
        m, d = self.model, self.data
        pin.computeAllTerms(m, d, q, dq)
        pin.cholesky.decompose(m, d)
        Minv = pin.cholesky.computeMinv(m, d)
        J = pin.getFrameJacobian(m, d, self.fid, _LWA)[:3]
        dJ = pin.getFrameJacobianTimeVariation(m, d, self.fid, _LWA)[:3]
        M = self._M
        M[:] = d.M
        M[self._iu[1], self._iu[0]] = M[self._iu]  # pinocchio fills M's upper triangle (M⁻¹ in full)
        # a = ẍ_d + K (x_d - x) + D (ẋ_d - J q̇) - J̇ q̇
        a = self._a
        np.subtract(xd, d.oMf[self.fid].translation, out=a)
        a *= self.K
        a += ddxd
        self._y[:] = dxd
        self._y -= J @ dq
        self._y *= self.D
        a += self._y
        a -= dJ @ dq
        np.dot(J, Minv, out=self._JMinv)
        np.dot(self._JMinv, J.T, out=self._Linv)
        # posture τ₀ = M (K_q (q₀ - q) - D_q q̇)
        qa = self._qa
        np.subtract(self.q0, q, out=qa)
        qa *= self.Kq
        np.multiply(dq, self.Dq, out=self._tmp)
        qa -= self._tmp
        np.dot(M, qa, out=self._tau0)
        # F - Λ J M⁻¹ τ₀ = Λ (a - J M⁻¹ τ₀): one 3×3 solve for both
        a -= self._JMinv @ self._tau0
        self._F[:] = np.linalg.solve(self._Linv, a)
        tau = self.tau
        np.dot(J.T, self._F, out=tau)
        tau += self._tau0
        tau += d.nle
        return tau
