"""Joint placements and velocities of one robot from one pinocchio forward-kinematics call.

The geometry process needs, per cycle and robot, only the pose of every link that carries a
capsule and, for the few published rows, the velocity of a point on a link. `LinkKinematics`
runs ``pinocchio.forwardKinematics(model, data, q, q̇)`` once and reads the results through
array views of pinocchio's own buffers (no per-joint Python call, no copy):

- ``data.oMi`` is one contiguous ``std::vector`` of ``SE3`` (a column-major 3×3 rotation, then the
  translation: 12 doubles per joint), so all joint rotations are one ``(nj, 3, 3)`` view and all
  translations one ``(nj, 3)`` view;
- ``data.v`` likewise holds each joint's spatial velocity in its own frame ``[v; ω]`` (6 doubles).

The layout is checked when the views are made (addresses, and the values after a forward
kinematics call at a random state against pinocchio's per-joint accessors); a pinocchio whose
buffers differ raises `ModelError`.

The robot's base placement in the cell is folded into the model copy: every joint attached to the
universe gets ``jointPlacement ← base · jointPlacement``, so the views are cell-frame poses.
Links fixed to the universe (joint 0) do not move; their shapes are placed once by the caller with
`base` (``oMi[0]`` stays the identity).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from service.errors import ModelError, check_shape
from service.model.snapshot import FloatArray

_forward_kinematics = pin.forwardKinematics


class _Foreign:
    """Memory owned by ``owner`` described by an array interface; the array keeps ``owner`` alive."""

    __slots__ = ("__array_interface__", "_owner")

    def __init__(self, ptr: int, shape: tuple[int, ...], strides: tuple[int, ...], owner: object) -> None:
        self.__array_interface__ = {"data": (ptr, True), "shape": shape, "strides": strides,
                                    "typestr": "<f8", "version": 3}
        self._owner = owner


def _address(a: FloatArray) -> int:
    return int(a.__array_interface__["data"][0])


def _strided_view(first: FloatArray, nxt: FloatArray, count: int, inner: tuple[int, ...],
                  inner_strides: tuple[int, ...], owner: object, what: str) -> FloatArray:
    """A read-only ``(count, *inner)`` view from the first element, stepping by the element gap."""
    step = _address(nxt) - _address(first)
    if step <= 0:
        raise ModelError(f"pinocchio's {what} is not one contiguous buffer (step {step} bytes)")
    view: FloatArray = np.asarray(_Foreign(_address(first), (count, *inner), (step, *inner_strides), owner))
    view.flags.writeable = False
    return view


class LinkKinematics:
    """Cell-frame joint poses and local joint velocities of one robot, for the collision scene.

    Args:
        model: The robot's pinocchio model (copied; the copy gets the base placement).
        base_R: Base orientation in the cell frame, shape (3, 3).
        base_p: Base origin in the cell frame [m], shape (3,).

    Attributes:
        R: Joint orientations in the cell frame, ``R[j] ∈ SO(3)``, shape (nj, 3, 3) (read-only view).
        p: Joint origins in the cell frame [m], shape (nj, 3) (read-only view).
        v_local: Joint spatial velocities ``[v; ω]`` in each joint's frame [m/s, rad/s],
            shape (nj, 6) (read-only view).
        nv: Number of joint velocities.

    Raises:
        ModelError: If pinocchio's buffers do not have the expected layout.
    """

    def __init__(self, model: pin.Model, base_R: FloatArray, base_p: FloatArray) -> None:
        m = pin.Model(model)
        base = pin.SE3(np.asarray(base_R, dtype=float), np.asarray(base_p, dtype=float))
        for j in range(1, m.njoints):
            if m.parents[j] == 0:
                m.jointPlacements[j] = base * m.jointPlacements[j]
        self.model = m
        self.data = m.createData()
        self.nv = int(m.nv)
        self._qshape = (int(m.nq),)
        self._shape = (self.nv,)
        nj = int(m.njoints)
        d = self.data
        if nj < 2:
            raise ModelError("LinkKinematics needs a model with at least one joint")
        o0, o1 = d.oMi[0], d.oMi[1]
        r0 = o0.rotation
        self.R = _strided_view(r0, o1.rotation, nj, (3, 3), r0.strides, d, "data.oMi rotations")
        self.p = _strided_view(o0.translation, o1.translation, nj, (3,), (8,), d, "data.oMi translations")
        v0, v1 = d.v[0], d.v[1]
        self.v_local = _strided_view(v0.vector, v1.vector, nj, (6,), (8,), d, "data.v")
        self._check(nj)

    def _check(self, nj: int) -> None:
        """The views must be the per-joint values pinocchio hands out."""
        d = self.data
        rng = np.random.default_rng(0)
        q = pin.randomConfiguration(self.model, -np.ones(self.model.nq), np.ones(self.model.nq))
        _forward_kinematics(self.model, d, q, rng.standard_normal(self.nv))
        for j in range(nj):
            if _address(d.oMi[j].rotation) != _address(self.R[j]) or not (
                np.array_equal(d.oMi[j].rotation, self.R[j])
                and np.array_equal(d.oMi[j].translation, self.p[j])
                and np.array_equal(d.v[j].vector, self.v_local[j])
            ):
                raise ModelError(f"pinocchio's data.oMi / data.v layout is not the expected one (joint {j})")

    def update(self, q: FloatArray, dq: FloatArray) -> None:
        """Forward kinematics at ``(q, q̇)``; refreshes `R`, `p` and `v_local` in place.

        Args:
            q: Joint positions [rad], shape (nq,).
            dq: Joint velocities [rad/s], shape (nv,).

        Raises:
            ShapeError: If ``q`` or ``dq`` has the wrong shape.
        """
        if getattr(q, "shape", None) != self._qshape or getattr(dq, "shape", None) != self._shape:
            check_shape("q", q, self._qshape)
            check_shape("dq", dq, self._shape)
        _forward_kinematics(self.model, self.data, q, dq)

    def joint_of_frame(self, name: str) -> tuple[int, FloatArray, FloatArray]:
        """Parent joint of a URDF frame and the frame's placement in it ``(j, R_jf, p_jf)``.

        Raises:
            ModelError: If the frame does not exist.
        """
        if not self.model.existFrame(name):
            raise ModelError(f"frame {name!r} not in the robot model")
        f = self.model.frames[self.model.getFrameId(name)]
        return int(f.parentJoint), np.array(f.placement.rotation), np.array(f.placement.translation)
