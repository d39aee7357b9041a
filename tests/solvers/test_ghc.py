"""GHC mixed hierarchy (eq. 2.43) with dynamically consistent augmented projectors."""

from __future__ import annotations

import numpy as np
import pytest
from solver_doubles import FixedBox, FrameTask, random_state
from test_qp_reference import regular_state, set_commands, stack

from service.errors import ConfigError
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers.augmented import AugmentedProjectorSolver
from service.solvers.ghc import GHCConfig, GHCSolver
from service.solvers.qp_common import RegularizationConfig
from service.tasks.base import Task

DT = 1e-3
ZERO = np.zeros(7)


def aba(model: RobotModel, snap: ModelSnapshot, tau: FloatArray) -> FloatArray:
    return model.forward_dynamics(np.array(snap.q), np.array(snap.dq), tau)


def frame_acc(snap: ModelSnapshot, task: FrameTask, ddq: FloatArray) -> FloatArray:
    fs = snap.frame(task.frame_name)
    out: FloatArray = fs.J[task.rows] @ ddq + fs.dJdq[task.rows]
    return out


@pytest.mark.parametrize("n_tasks", [1, 2, 3])
def test_reproduces_the_projector_task_accelerations(
    model: RobotModel, rng: np.random.Generator, n_tasks: int
) -> None:
    tasks = stack(n_tasks)
    # The regularisation is a level of its own: even a large weight leaves the tasks untouched.
    ghc = GHCSolver(7, tasks, config=GHCConfig(regularization=RegularizationConfig(kind="md", weight=1.0)))
    aug = AugmentedProjectorSolver(7, tasks)
    for _ in range(20):
        set_commands(tasks, rng)
        snap = regular_state(model, rng, tasks)
        ddq_ghc = aba(model, snap, ghc.solve(snap, 0.0, DT, ZERO).tau)
        ddq_aug = aba(model, snap, aug.solve(snap, 0.0, DT, ZERO).tau)
        for t in tasks:
            if isinstance(t, FrameTask):
                np.testing.assert_allclose(
                    frame_acc(snap, t, ddq_ghc), frame_acc(snap, t, ddq_aug), atol=1e-6
                )


def level_form(ghc: GHCSolver, snap: ModelSnapshot) -> tuple[FloatArray, list[FloatArray]]:
    """eq. 2.43 in the levels' own variables (no inequalities), in numpy: ``q̈_τ`` and each level's part.

    ``q̈_τ = Σᵢ J̄̂ᵢ aᵢ`` with ``J̄̂ᵢ = M⁻¹ Ĵᵢᵀ Λ̂ᵢ`` (the null-space level last, ``J = I``),
    ``min Σᵢ wᵢ ‖Pᵢ (Jᵢ q̈_τ - rᵢ)‖² + w₀ ‖P₀ (q̈_τ + D q̇)‖²`` over ``a`` (QP-MD), the
    minimum-norm least-squares solution.
    """
    tb, proj = ghc.task_rows, ghc.projectors
    Mi = np.asarray(snap.M_inv)
    k = len(tb.slices)
    cols = []
    for i in range(k + 1):
        if i < k:
            Jh = proj.Jh[i]
            sig, V, keep = proj.sigma[i], proj.V[i], proj.keep[i]
        else:  # the null-space level, J = I: Ĵ = N_{k+1}
            Jh = proj.N[k]
            sig, V = np.linalg.eigh(Jh @ Mi @ Jh.T)
            keep = sig > ghc.config.rank_threshold
        Lh = (V[:, keep] / sig[keep]) @ V[:, keep].T
        cols.append(Mi @ Jh.T @ Lh)
    B = np.hstack(cols)
    rows, targets, weights = [], [], []
    for i, sl in enumerate(tb.slices):
        V = proj.V[i][:, proj.keep[i]]
        rows.append(V @ V.T @ tb.J[sl] @ B)
        targets.append(V @ V.T @ tb.target[sl])
        weights.append(np.full(sl.stop - sl.start, ghc.weights[i]))
    A0 = cols[-1]
    w, V = np.linalg.eigh(A0 @ A0.T)
    V = V[:, w > 1e-10 * 7]
    P0 = V @ V.T
    rows.append(P0 @ B)
    targets.append(-P0 @ (ghc.damping * np.asarray(snap.dq)))
    weights.append(np.full(7, ghc.config.regularization.weight))
    sw = np.sqrt(np.concatenate(weights))
    a = np.linalg.lstsq(np.vstack(rows) * sw[:, None], np.concatenate(targets) * sw, rcond=1e-10)[0]
    parts = []
    off = 0
    for c in cols:
        parts.append(c @ a[off : off + c.shape[1]])
        off += c.shape[1]
    return B @ a, parts


def test_lower_levels_never_accelerate_higher_tasks(model: RobotModel, rng: np.random.Generator) -> None:
    # Conflicting stack (3 + 3 + 3 rows on 7 joints). The solver's QP is in q̈_τ; the printed
    # form, in each level's own variables, gives the same q̈_τ, and every level's projected
    # contribution is invisible to the tasks above it (away from singularities).
    tasks: list[Task] = [*stack(2), FrameTask("elbow", "elbow", [0, 1, 2], 7)]
    ghc = GHCSolver(7, tasks)
    aug = AugmentedProjectorSolver(7, tasks)
    for _ in range(5):
        set_commands(tasks, rng)
        snap = regular_state(model, rng, tasks)
        ddq = aba(model, snap, ghc.solve(snap, 0.0, DT, ZERO).tau)
        # The conflicting level gets the projector's least-squares solution.
        ddq_aug = aba(model, snap, aug.solve(snap, 0.0, DT, ZERO).tau)
        for t in tasks:
            assert isinstance(t, FrameTask)
            np.testing.assert_allclose(frame_acc(snap, t, ddq), frame_acc(snap, t, ddq_aug), atol=1e-5)
        ref, parts = level_form(ghc, snap)
        np.testing.assert_allclose(ghc.ddq_tau, ref, atol=1e-6 * max(1.0, float(np.abs(ref).max())))
        Js = [snap.frame("tcp").J[:3], snap.frame("tcp").J[3:], snap.frame("elbow").J[:3]]
        for i in range(1, 4):
            for j in range(i):
                np.testing.assert_allclose(Js[j] @ parts[i], 0.0, atol=1e-9)


@pytest.mark.parametrize("n_tasks", [1, 2])
def test_matches_the_level_form_with_regularisation(
    model: RobotModel, rng: np.random.Generator, n_tasks: int
) -> None:
    # One task leaves a 4-dimensional null space to the QP-MD level; two end with a posture.
    tasks = stack(n_tasks)
    ghc = GHCSolver(7, tasks, config=GHCConfig(regularization=RegularizationConfig(kind="md", weight=0.5)))
    for _ in range(5):
        set_commands(tasks, rng)
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        ghc.solve(snap, 0.0, DT, ZERO)
        ref, _ = level_form(ghc, snap)
        np.testing.assert_allclose(ghc.ddq_tau, ref, atol=1e-6 * max(1.0, float(np.abs(ref).max())))


def test_limits_hold_with_external_torque(model: RobotModel, rng: np.random.Generator) -> None:
    rows = [1, 3]
    box = FixedBox("joints", np.eye(7)[rows], [-0.5, -0.5], [0.5, 0.5])
    tasks = stack(3)
    ghc = GHCSolver(7, tasks, [box], config=GHCConfig(torque_max=100.0))
    active = 0
    for _ in range(10):
        set_commands(tasks, rng, scale=10.0)
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        tau_ext = 8.0 * rng.normal(size=7)
        res = ghc.solve(snap, 0.0, DT, tau_ext)
        ddq = aba(model, snap, res.tau + tau_ext)
        assert (np.abs(ddq[rows]) <= 0.5 + 1e-6).all()
        assert (np.abs(res.tau) <= 100.0 + 1e-6).all()
        active += int(res.diag.active.sum())
    assert active > 0


def test_weights_must_match_the_task_count() -> None:
    with pytest.raises(ConfigError, match="expected 3 values"):
        GHCSolver(7, stack(3), config=GHCConfig(weights=[1.0, 1.0]))
