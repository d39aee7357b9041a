"""Pinocchio robot model that fills one `ModelSnapshot` per control cycle.

How `RobotModel.update` stays cheap (about 3.3 times a bare ``computeAllTerms``, see
``tools/bench_model.py``): a Python call costs about as much as the arithmetic of a 7-joint arm,
so the cycle is a fixed, short list of calls into compiled code.

- One ``computeAllTerms`` pass gives M (upper triangle), ν + g, g, the world joint Jacobians and
  their time variation, and the joint accelerations at q̈ = 0.
- Pinocchio's sparse ``M = U D Uᵀ`` factorisation gives M⁻¹ (``cholesky.decompose`` +
  ``cholesky.computeMinv``; cheaper than ``computeMinverse``).
- M is symmetrised by one ``take`` with a precomputed index into pinocchio's buffer.
- M⁻¹, g and the frame placements are read-only views of pinocchio's own buffers (no copy); the
  views keep the ``Data`` alive, so a snapshot stays valid after its model is dropped.
- Per tracked frame two calls (``getFrameJacobian``, ``getFrameJacobianTimeVariation``, both
  LOCAL_WORLD_ALIGNED) are gathered into one contiguous block by one ``concatenate``, and one
  matrix-vector product gives every twist ``J q̇`` and every ``J̇ q̇`` (the classical acceleration
  of the frame origin at q̈ = 0; checked against finite differences in ``tests/model``).
  Coinciding frames (a TCP on the flange) are computed once.
- The Cholesky factor L and ν = nle - g are computed only when a consumer reads them
  (`ModelSnapshot.L`, `ModelSnapshot.nu`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from service.config.robot import RobotConfig
from service.errors import ModelError, check_shape
from service.model.snapshot import FloatArray, FrameState, ModelSnapshot, _readonly

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_compute_all_terms = pin.computeAllTerms
_decompose = pin.cholesky.decompose
_compute_minv = pin.cholesky.computeMinv
_frame_jacobian = pin.getFrameJacobian
_frame_jacobian_dot = pin.getFrameJacobianTimeVariation

_ROWS = 12
"""Rows per tracked frame in the stacked block: 6 of J, then 6 of J̇."""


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


class _Foreign:
    """Hands memory owned by ``owner`` to numpy; the resulting array keeps ``owner`` alive."""

    __slots__ = ("__array_interface__", "_owner")

    def __init__(self, array: FloatArray, owner: object) -> None:
        self.__array_interface__ = array.__array_interface__
        self._owner = owner


def _live_view(get: Callable[[], FloatArray], owner: object, what: str) -> FloatArray:
    """A read-only array on the pinocchio buffer that ``get`` exposes, kept valid by ``owner``.

    Raises:
        ModelError: If pinocchio hands out a copy instead of its buffer.
    """
    a, b = get(), get()
    if not np.shares_memory(a, b):
        raise ModelError(f"pinocchio returned a copy of {what}, not its buffer")
    view: FloatArray = np.asarray(_Foreign(a, owner))
    view.flags.writeable = False
    return view


class RobotModel:
    """A fixed-base robot model built from a `RobotConfig`.

    `update` runs pinocchio once per cycle and returns the shared, read-only `ModelSnapshot`
    (the same object every call; its buffers are refreshed in place).

    Args:
        cfg: The robot configuration.
        frames: URDF frame names (or roles of ``cfg.frames``) to track in the snapshot; the
            ``tcp`` and ``flange`` roles are always tracked.

    Attributes:
        model: The pinocchio model.
        data: The pinocchio data `update` fills; the snapshot views some of its buffers
            (M⁻¹, g, frame placements), so read it but run no algorithm on it at another state
            (use ``model.createData()`` for scratch computations).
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
        self._scratch: pin.Data = full.createData()
        self.nv: int = int(full.nv)
        if self.nv != cfg.dof:
            raise ModelError(f"{cfg.urdf}: model has {self.nv} joints, config limits give {cfg.dof}")
        lim = cfg.limits
        self.q_min: FloatArray = _readonly(np.array(lim.position_min, dtype=float))
        self.q_max: FloatArray = _readonly(np.array(lim.position_max, dtype=float))
        self.dq_max: FloatArray = _readonly(np.array(lim.velocity_max, dtype=float))
        self.tau_max: FloatArray = _readonly(np.array(lim.torque_max, dtype=float))

        n, d = self.nv, self.data
        self._shape = (n,)
        self._qdq = np.zeros(2 * n)
        self._q, self._dq = self._qdq[:n], self._qdq[n:]
        # M: pinocchio fills the upper triangle; one take() from its buffer gives the full matrix.
        self._M = np.zeros((n, n))
        self._M_flat = self._M.reshape(-1)
        M_view = _live_view(lambda: d.M, d, "data.M")
        self._M_src = M_view.ravel(order="K")
        if not np.shares_memory(self._M_src, M_view):
            raise ModelError("pinocchio's data.M is not one contiguous buffer")
        s0, s1 = (s // M_view.itemsize for s in M_view.strides)
        i, j = np.indices((n, n))
        self._sym_index = (np.minimum(i, j) * s0 + np.maximum(i, j) * s1).reshape(-1)
        self._nle = _live_view(lambda: d.nle, d, "data.nle")
        self._g = _live_view(lambda: d.g, d, "data.g")
        self._nu = np.zeros(n)
        # Tracked frames: J and J̇ of frame k in rows [12k, 12k + 12) of one block, the products
        # with q̇ (twist, J̇ q̇) in the same rows of one vector; room for every frame of the model.
        cap = int(full.nframes)
        self._stack = np.zeros((cap * _ROWS, n))
        self._stack_q = np.zeros(cap * _ROWS)
        self._used = self._stack[:0]
        self._used_q = self._stack_q[:0]
        self._jobs: list[tuple[Callable[..., FloatArray], int]] = []
        self._blocks: dict[tuple[int, bytes], tuple[int, int]] = {}
        self.snapshot = ModelSnapshot(
            q=self._q, dq=self._dq, M=self._M,
            M_inv=_live_view(lambda: d.Minv, d, "data.Minv"),
            L=np.zeros((n, n)), nu=self._nu, g=self._g, frames={}, nle=self._nle,
            frame_jacobians=self._stack.reshape(cap, _ROWS, n)[:, :6],
            frame_motion=self._stack_q.reshape(cap, _ROWS),
        )
        for name in ("tcp", "flange", *frames):
            self.track_frame(name)

    def resolve_frame(self, name: str) -> str:
        """Map a frame role (``tcp``, ``elbow``, ...) to its URDF frame name, else return ``name``."""
        return self.cfg.frames.get(name, name)

    def track_frame(self, name: str) -> str:
        """Add a frame (URDF name or role) to the snapshot; returns the URDF frame name.

        Frames that coincide (same parent joint, same placement, e.g. a TCP on the flange) share
        one computation. J, J̇ q̇ and the twist of a new frame are filled from the next `update`.

        Raises:
            ModelError: If the frame does not exist.
        """
        frames = self.snapshot.frames
        urdf_name = self.resolve_frame(name)
        if urdf_name in frames:
            if name != urdf_name:
                frames[name] = frames[urdf_name]
            return urdf_name
        if not self.model.existFrame(urdf_name):
            raise ModelError(f"frame {urdf_name!r} not in {self.cfg.urdf.name}")
        fid = int(self.model.getFrameId(urdf_name))
        frame = self.model.frames[fid]
        key = (int(frame.parentJoint), frame.placement.homogeneous.tobytes())
        if key not in self._blocks:
            self._blocks[key] = (len(self._blocks), fid)
            self._jobs.extend(((_frame_jacobian, fid), (_frame_jacobian_dot, fid)))
            self._used = self._stack[: len(self._blocks) * _ROWS]
            self._used_q = self._stack_q[: len(self._blocks) * _ROWS]
        k, source = self._blocks[key]
        rows = slice(k * _ROWS, (k + 1) * _ROWS)
        block, block_q = self._stack[rows], self._stack_q[rows]
        d = self.data
        # getFrameJacobian refreshes data.oMf[source] (pinocchio's frames.hpp), which R and p view.
        state = FrameState(
            urdf_name,
            R=_live_view(lambda: d.oMf[source].rotation, d, f"data.oMf[{urdf_name}].rotation"),
            p=_live_view(lambda: d.oMf[source].translation, d, f"data.oMf[{urdf_name}].translation"),
            J=_readonly(block[:6]),
            dJdq=_readonly(block_q[6:]),
            v=_readonly(block_q[:6]),
            block=k,
        )
        frames[urdf_name] = state
        if name != urdf_name:
            frames[name] = state
        return urdf_name

    def update(self, q: FloatArray, dq: FloatArray, t: float = 0.0) -> ModelSnapshot:
        """Compute the snapshot at ``(q, q̇)``.

        Args:
            q: Joint positions [rad], shape (nv,).
            dq: Joint velocities [rad/s], shape (nv,).
            t: Time stamp [s].

        Returns:
            The shared snapshot, refreshed.

        Raises:
            ShapeError: If ``q`` or ``dq`` is not an array of shape (nv,).
        """
        shape = self._shape
        if getattr(q, "shape", None) != shape or getattr(dq, "shape", None) != shape:
            check_shape("q", q, shape)
            check_shape("dq", dq, shape)
        m, d, lwa = self.model, self.data, _LWA
        np.concatenate((q, dq), out=self._qdq)
        _compute_all_terms(m, d, self._q, self._dq)
        _decompose(m, d)
        _compute_minv(m, d)
        self._M_src.take(self._sym_index, out=self._M_flat, mode="clip")
        jobs = self._jobs
        if len(jobs) == 2:  # one block (a TCP on the flange): no comprehension frame
            (get0, fid0), (get1, fid1) = jobs
            np.concatenate((get0(m, d, fid0, lwa), get1(m, d, fid1, lwa)), out=self._used)
        else:
            np.concatenate([get(m, d, fid, lwa) for get, fid in jobs], out=self._used)
        np.dot(self._used, self._dq, out=self._used_q)
        snap = self.snapshot
        snap.t = t  # ModelSnapshot._mark_updated, inlined
        snap._L_stale = snap._nu_stale = True
        return snap

    def inverse_dynamics(self, q: FloatArray, dq: FloatArray, ddq: FloatArray) -> FloatArray:
        """RNEA torques ``M q̈ + ν + g`` [Nm] (independent of the snapshot; for checks)."""
        return np.array(pin.rnea(self.model, self._scratch, q, dq, ddq))

    def forward_dynamics(self, q: FloatArray, dq: FloatArray, tau: FloatArray) -> FloatArray:
        """ABA joint accelerations [rad/s²] for total torque ``tau`` (for checks)."""
        return np.array(pin.aba(self.model, self._scratch, q, dq, tau))
