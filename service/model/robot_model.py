"""Pinocchio robot model that fills one `ModelSnapshot` per control cycle."""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from service.config.robot import RobotConfig
from service.errors import ModelError, check_shape
from service.model.snapshot import FloatArray, FrameState, ModelSnapshot, _readonly

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True, slots=True)
class UrdfSummary:
    """Names found in a URDF: movable joints in model order and all frames."""

    joint_names: list[str]
    frame_names: list[str]


def _build_model(urdf: Path) -> pin.Model:
    if not urdf.is_file():
        raise ModelError(f"URDF not found: {urdf}")
    # urdfdom prints parse warnings for elements it does not know on stderr; keep them quiet.
    try:
        with open(os.devnull, "w") as devnull:
            saved = os.dup(2)
            os.dup2(devnull.fileno(), 2)
            try:
                return pin.buildModelFromUrdf(str(urdf))
            finally:
                os.dup2(saved, 2)
                os.close(saved)
    except (RuntimeError, ValueError) as exc:
        raise ModelError(f"{urdf}: cannot build a model: {exc}") from exc


def urdf_summary(urdf: Path) -> UrdfSummary:
    """List the movable joints and the frames of a URDF.

    Raises:
        ModelError: If the URDF cannot be parsed.
    """
    model = _build_model(urdf)
    joints = [model.names[i] for i in range(1, model.njoints)]
    frames = [f.name for f in model.frames]
    return UrdfSummary(joint_names=joints, frame_names=frames)


class RobotModel:
    """A fixed-base robot model built from a `RobotConfig`.

    `update` runs pinocchio once per cycle and returns the shared, read-only `ModelSnapshot`
    (the same object every call; its buffers are refreshed in place).

    Args:
        cfg: The robot configuration.
        frames: URDF frame names (or roles of ``cfg.frames``) to track in the snapshot; the
            ``tcp`` and ``flange`` roles are always tracked.
    """

    def __init__(self, cfg: RobotConfig, frames: Iterable[str] = ()) -> None:
        full = _build_model(cfg.urdf)
        names = [full.names[i] for i in range(1, full.njoints)]
        if cfg.joints is not None and list(cfg.joints) != names:
            lock = [full.getJointId(n) for n in names if n not in cfg.joints]
            full = pin.buildReducedModel(full, lock, pin.neutral(full))
        self.cfg = cfg
        self.model: pin.Model = full
        self.data: pin.Data = full.createData()
        self.nv: int = int(full.nv)
        if self.nv != cfg.dof:
            raise ModelError(f"{cfg.urdf}: model has {self.nv} joints, config limits give {cfg.dof}")
        lim = cfg.limits
        self.q_min: FloatArray = _readonly(np.array(lim.position_min, dtype=float))
        self.q_max: FloatArray = _readonly(np.array(lim.position_max, dtype=float))
        self.dq_max: FloatArray = _readonly(np.array(lim.velocity_max, dtype=float))
        self.tau_max: FloatArray = _readonly(np.array(lim.torque_max, dtype=float))

        n = self.nv
        self._q = np.zeros(n)
        self._dq = np.zeros(n)
        self._M = np.zeros((n, n))
        self._M_inv = np.zeros((n, n))
        self._L = np.zeros((n, n))
        self._nu = np.zeros(n)
        self._g = np.zeros(n)
        self._zero = np.zeros(n)
        self._lower = np.tril_indices(n, -1)
        self._frame_ids: list[int] = []
        self._frame_bufs: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]] = []
        frame_states: dict[str, FrameState] = {}
        self.snapshot = ModelSnapshot(
            q=self._q, dq=self._dq, M=self._M, M_inv=self._M_inv, L=self._L, nu=self._nu,
            g=self._g, frames=frame_states,
        )
        for name in ("tcp", "flange", *frames):
            self.track_frame(name)

    def resolve_frame(self, name: str) -> str:
        """Map a frame role (``tcp``, ``elbow``, ...) to its URDF frame name, else return ``name``."""
        return self.cfg.frames.get(name, name)

    def track_frame(self, name: str) -> str:
        """Add a frame (URDF name or role) to the snapshot; returns the URDF frame name.

        Raises:
            ModelError: If the frame does not exist.
        """
        urdf_name = self.resolve_frame(name)
        if urdf_name in self.snapshot.frames:
            if name != urdf_name:
                self.snapshot.frames[name] = self.snapshot.frames[urdf_name]
            return urdf_name
        if not self.model.existFrame(urdf_name):
            raise ModelError(f"frame {urdf_name!r} not in {self.cfg.urdf.name}")
        fid = self.model.getFrameId(urdf_name)
        bufs = (np.eye(3), np.zeros(3), np.zeros((6, self.nv)), np.zeros(6), np.zeros(6))
        self._frame_ids.append(fid)
        self._frame_bufs.append(bufs)
        state = FrameState(urdf_name, *(_readonly(b) for b in bufs))
        self.snapshot.frames[urdf_name] = state
        if name != urdf_name:
            self.snapshot.frames[name] = state
        return urdf_name

    def update(self, q: FloatArray, dq: FloatArray, t: float = 0.0) -> ModelSnapshot:
        """Compute the snapshot at ``(q, q̇)``.

        Args:
            q: Joint positions [rad], shape (nv,).
            dq: Joint velocities [rad/s], shape (nv,).
            t: Time stamp [s].

        Returns:
            The shared snapshot, refreshed.
        """
        check_shape("q", q, (self.nv,))
        check_shape("dq", dq, (self.nv,))
        m, d = self.model, self.data
        np.copyto(self._q, q)
        np.copyto(self._dq, dq)
        pin.computeAllTerms(m, d, self._q, self._dq)
        pin.computeMinverse(m, d, self._q)
        M, Mi, lo = self._M, self._M_inv, self._lower
        np.copyto(M, d.M)
        M[lo] = M.T[lo]
        np.copyto(Mi, d.Minv)
        Mi[lo] = Mi.T[lo]
        np.copyto(self._L, np.linalg.cholesky(M))
        np.copyto(self._g, d.g)
        np.subtract(d.nle, d.g, out=self._nu)
        # Classical frame accelerations at zero joint acceleration give J̇ q̇.
        pin.forwardKinematics(m, d, self._q, self._dq, self._zero)
        pin.updateFramePlacements(m, d)
        for fid, (R, p, J, dJdq, v) in zip(self._frame_ids, self._frame_bufs, strict=True):
            oMf = d.oMf[fid]
            np.copyto(R, oMf.rotation)
            np.copyto(p, oMf.translation)
            np.copyto(J, pin.getFrameJacobian(m, d, fid, _LWA))
            np.copyto(dJdq, pin.getFrameClassicalAcceleration(m, d, fid, _LWA).vector)
            np.dot(J, self._dq, out=v)
        self.snapshot.t = t
        return self.snapshot

    def inverse_dynamics(self, q: FloatArray, dq: FloatArray, ddq: FloatArray) -> FloatArray:
        """RNEA torques ``M q̈ + ν + g`` [Nm] (independent of the snapshot; for checks)."""
        return np.array(pin.rnea(self.model, self.model.createData(), q, dq, ddq))

    def forward_dynamics(self, q: FloatArray, dq: FloatArray, tau: FloatArray) -> FloatArray:
        """ABA joint accelerations [rad/s²] for total torque ``tau`` (for checks)."""
        return np.array(pin.aba(self.model, self.model.createData(), q, dq, tau))
