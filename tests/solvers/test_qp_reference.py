"""A reference implementation of Algorithm 1 for the QP solver tests, checked against ABA.

`algorithm1` is the augmented, dynamically consistent projector OSC (thesis Algorithm 1, ν
counted once) with an exact pseudo-inverse of each projected task inertia. The QP tests import
it and `regular_state` by name (this folder is on sys.path under pytest).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from solver_doubles import FrameTask, JointDamping, random_state

from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray, ModelSnapshot
from service.tasks.base import Task

FADE_BAND = (1e-9, 0.03)
"""Eigenvalues of Λ̂⁻¹ inside this band are treated specially by the project's projector solver
(smooth fading of eq. 2.36-2.38, σ_max = 0.02 by default); equivalence is tested outside it."""


def algorithm1(
    snap: ModelSnapshot, tasks: Sequence[Task], nu: FloatArray | None = None
) -> tuple[FloatArray, list[FloatArray]]:
    """Torque of the augmented projector OSC and the eigenvalues of each level's ``Λ̂⁻¹``.

    Args:
        snap: Snapshot.
        tasks: Task stack (computed here).
        nu: Bias torque to use instead of ``snap.nu`` (e.g. ``ν - τ_ext``).

    Returns:
        ``(τ, eigs)``: total torque incl. ``g``; per level the eigenvalues of ``Λ̂⁻¹``.
    """
    n = snap.nv
    Mi = snap.M_inv
    bias = snap.nu if nu is None else nu
    Nt = np.eye(n)  # torque-level projector Nᵀ
    tau = np.zeros(n)
    a = -Mi @ bias
    eigs = []
    for task in tasks:
        terms = task.compute(snap, 0.0)
        J = terms.J
        Jh = J @ Nt.T
        Li = Jh @ Mi @ Jh.T
        w, V = np.linalg.eigh(0.5 * (Li + Li.T))
        eigs.append(w)
        inv = np.where(w > 1e-9, 1.0 / np.where(w > 1e-9, w, 1.0), 0.0)
        L = (V * inv) @ V.T
        f = L @ (terms.ddx - terms.dJdq - J @ a)
        tau = tau + Jh.T @ f
        a = a + Mi @ Jh.T @ f
        Nt = Nt - Jh.T @ L @ Jh @ Mi
    return tau + snap.g, eigs


def stack(n_tasks: int, nv: int = 7) -> list[Task]:
    """1: tcp position; 2: + tcp orientation; 3: + joint damping (the usual last task)."""
    tasks: list[Task] = [FrameTask("position", "tcp", [0, 1, 2], nv)]
    if n_tasks >= 2:
        tasks.append(FrameTask("orientation", "tcp", [3, 4, 5], nv))
    if n_tasks >= 3:
        tasks.append(JointDamping(nv, 6.0))
    return tasks


def set_commands(tasks: Sequence[Task], rng: np.random.Generator, scale: float = 3.0) -> None:
    """Random commanded accelerations for the frame tasks."""
    for t in tasks:
        if isinstance(t, FrameTask):
            t.ddx = scale * rng.normal(size=t.dim)


def regular_state(model: RobotModel, rng: np.random.Generator, tasks: Sequence[Task]) -> ModelSnapshot:
    """A random state where no projected task inertia lies in the projector's fading band."""
    for _ in range(200):
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        _, eigs = algorithm1(snap, tasks)
        if all(((w < FADE_BAND[0]) | (w > FADE_BAND[1])).all() for w in eigs):
            return snap
    raise RuntimeError("no regular state found")


def test_algorithm1_realises_every_task_through_aba(model: RobotModel, rng: np.random.Generator) -> None:
    tasks = stack(2)
    for _ in range(5):
        set_commands(tasks, rng)
        snap = regular_state(model, rng, tasks)
        tau, _ = algorithm1(snap, tasks)
        ddq = model.forward_dynamics(np.array(snap.q), np.array(snap.dq), tau)
        fs = snap.frame("tcp")
        for t in tasks:
            assert isinstance(t, FrameTask)
            np.testing.assert_allclose(fs.J[t.rows] @ ddq + fs.dJdq[t.rows], t.ddx, atol=1e-8)


def test_algorithm1_last_joint_task_is_least_squares_in_the_null_space(
    model: RobotModel, rng: np.random.Generator
) -> None:
    tasks = stack(3)
    set_commands(tasks, rng)
    snap = regular_state(model, rng, tasks)
    tau, _ = algorithm1(snap, tasks)
    ddq = model.forward_dynamics(np.array(snap.q), np.array(snap.dq), tau)
    J = snap.frame("tcp").J
    # Higher tasks realised; the damping error is orthogonal to the null space of J.
    commanded = np.concatenate([t.ddx for t in tasks[:2] if isinstance(t, FrameTask)])
    np.testing.assert_allclose(J @ ddq + snap.frame("tcp").dJdq, commanded, atol=1e-8)
    err = ddq - (-6.0 * np.asarray(snap.dq))
    null = np.linalg.svd(J)[2][6:].T
    np.testing.assert_allclose(null.T @ err, 0.0, atol=1e-8)
