"""DCTS (thesis eq. 6.4-6.5): equivalence with the augmented projector, scaling, limits, τ_ext."""

from __future__ import annotations

import numpy as np
import pytest
from solver_doubles import FixedBox, FrameTask, JointDamping, random_state
from test_qp_reference import algorithm1, regular_state, set_commands, stack

from service.errors import ConfigError, SolverError
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers.augmented import AugmentedProjectorSolver
from service.solvers.dcts import DCTSConfig, DCTSSolver
from service.tasks.base import ImpedanceKind, Task

DT = 1e-3
ZERO = np.zeros(7)


def aba(model: RobotModel, snap: ModelSnapshot, tau: FloatArray) -> FloatArray:
    return model.forward_dynamics(np.array(snap.q), np.array(snap.dq), tau)


def task_acc(snap: ModelSnapshot, task: FrameTask, ddq: FloatArray) -> FloatArray:
    fs = snap.frame(task.frame_name)
    out: FloatArray = fs.J[task.rows] @ ddq + fs.dJdq[task.rows]
    return out


def rel(a: FloatArray, b: FloatArray, snap: ModelSnapshot) -> float:
    return float(np.linalg.norm(a - b)) / max(float(np.linalg.norm(b - snap.g)), 1e-12)


@pytest.mark.parametrize("n_tasks", [1, 2, 3])
def test_equals_augmented_projector_osc(model: RobotModel, rng: np.random.Generator, n_tasks: int) -> None:
    tasks = stack(n_tasks)
    dcts = DCTSSolver(7, tasks)
    aug = AugmentedProjectorSolver(7, tasks)
    worst_ref = worst_aug = 0.0
    for _ in range(20):
        set_commands(tasks, rng)
        snap = regular_state(model, rng, tasks)
        ref, _ = algorithm1(snap, tasks)
        tau_aug = aug.solve(snap, 0.0, DT, ZERO).tau.copy()
        res = dcts.solve(snap, 0.0, DT, ZERO)
        worst_ref = max(worst_ref, rel(res.tau, ref, snap))
        worst_aug = max(worst_aug, rel(res.tau, tau_aug, snap))
        np.testing.assert_allclose(res.diag.scaling, np.ones(n_tasks), atol=1e-9)
        np.testing.assert_allclose(res.ddq, aba(model, snap, res.tau), atol=1e-8)
    assert worst_ref <= 1e-6, worst_ref
    assert worst_aug <= 1e-6, worst_aug


def test_conflicting_tasks_equal_the_pseudo_inverse_hierarchy(
    model: RobotModel, rng: np.random.Generator
) -> None:
    # 3 + 3 + 3 rows on 7 joints: the elbow task keeps only what the tcp tasks leave free.
    tasks: list[Task] = [*stack(2), FrameTask("elbow", "elbow", [0, 1, 2], 7)]
    dcts = DCTSSolver(7, tasks)
    aug = AugmentedProjectorSolver(7, tasks)
    for _ in range(10):
        set_commands(tasks, rng)
        snap = regular_state(model, rng, tasks)
        ref, _ = algorithm1(snap, tasks)
        res = dcts.solve(snap, 0.0, DT, ZERO)
        assert dcts.rank_loss
        assert rel(res.tau, ref, snap) <= 1e-6
        assert rel(res.tau, aug.solve(snap, 0.0, DT, ZERO).tau, snap) <= 1e-6


def test_iwis_task_equals_augmented_projector(model: RobotModel, rng: np.random.Generator) -> None:
    pos = FrameTask("position", "tcp", [0, 1, 2], 7, kind=ImpedanceKind.IWIS)
    ori = FrameTask("orientation", "tcp", [3, 4], 7)
    tasks: list[Task] = [pos, ori, JointDamping(7, 4.0)]
    dcts = DCTSSolver(7, tasks)
    aug = AugmentedProjectorSolver(7, tasks)
    for _ in range(10):
        pos.ddx = rng.normal(size=3)
        pos.error = 0.05 * rng.normal(size=3)
        pos.derror = 0.2 * rng.normal(size=3)
        pos.K = np.array([800.0, 500.0, 300.0])
        pos.xi = np.full(3, 0.7)
        ori.ddx = rng.normal(size=2)
        snap = regular_state(model, rng, tasks)
        tau_aug = aug.solve(snap, 0.0, DT, ZERO).tau.copy()
        assert rel(dcts.solve(snap, 0.0, DT, ZERO).tau, tau_aug, snap) <= 1e-6


def test_external_torque_not_in_tasks_adds_its_natural_effect(
    model: RobotModel, rng: np.random.Generator
) -> None:
    tasks = stack(2)
    dcts = DCTSSolver(7, tasks)
    for _ in range(5):
        set_commands(tasks, rng)
        snap = regular_state(model, rng, tasks)
        tau_ext = 5.0 * rng.normal(size=7)
        ref, _ = algorithm1(snap, tasks)
        res = dcts.solve(snap, 0.0, DT, tau_ext)
        assert rel(res.tau, ref, snap) <= 1e-6  # the push is never cancelled ...
        ddq = aba(model, snap, res.tau + tau_ext)
        np.testing.assert_allclose(res.ddq, ddq, atol=1e-8)  # ... and the prediction includes it
        Mi_ext = np.asarray(snap.M_inv) @ tau_ext
        for t in tasks:
            assert isinstance(t, FrameTask)
            fs = snap.frame("tcp")
            np.testing.assert_allclose(task_acc(snap, t, ddq), t.ddx + fs.J[t.rows] @ Mi_ext, atol=1e-7)


def test_external_torque_in_tasks_holds_the_real_task_acceleration(
    model: RobotModel, rng: np.random.Generator
) -> None:
    tasks = stack(2)
    dcts = DCTSSolver(7, tasks, config=DCTSConfig(external_torque_in_tasks=True))
    for _ in range(5):
        set_commands(tasks, rng)
        snap = regular_state(model, rng, tasks)
        tau_ext = 5.0 * rng.normal(size=7)
        res = dcts.solve(snap, 0.0, DT, tau_ext)
        ddq = aba(model, snap, res.tau + tau_ext)
        for t in tasks:
            assert isinstance(t, FrameTask)
            np.testing.assert_allclose(task_acc(snap, t, ddq), t.ddx, atol=1e-7)
        # τ_ext enters exactly like a bias torque -τ_ext (the free motion is M⁻¹(τ_ext - ν)).
        ref, _ = algorithm1(snap, tasks, nu=np.asarray(snap.nu) - tau_ext)
        assert rel(res.tau, ref, snap) <= 1e-6


def _tight_limits(snap: ModelSnapshot, tau0: FloatArray, fraction: float) -> list[float]:
    """Per-joint symmetric limits that keep gravity and ``fraction`` of the task torque."""
    g = np.abs(np.asarray(snap.g))
    return list(g + fraction * np.abs(tau0 - np.asarray(snap.g)) + 0.5)


def test_scaling_is_one_when_feasible_and_below_one_only_when_torque_blocks(
    model: RobotModel, rng: np.random.Generator
) -> None:
    blocked = 0
    for _ in range(8):
        task = FrameTask("position", "tcp", [0, 1, 2], 7)
        task.ddx = 30.0 * rng.normal(size=3)
        q, dq = random_state(model, rng)
        snap = model.update(q, 0.1 * dq)
        tau0, _ = algorithm1(snap, [task])
        loose = DCTSSolver(7, [task], config=DCTSConfig(torque_max=list(np.abs(tau0) + 5.0)))
        res = loose.solve(snap, 0.0, DT, ZERO)
        assert res.diag.scaling[0] == pytest.approx(1.0, abs=1e-9)
        assert rel(res.tau, tau0, snap) <= 1e-6
        limits = _tight_limits(snap, tau0, 0.2)
        tight = DCTSSolver(7, [task], config=DCTSConfig(torque_max=limits))
        res = tight.solve(snap, 0.0, DT, ZERO)
        s = res.diag.scaling[0]
        assert s <= 1.0 + 1e-9
        assert (np.abs(res.tau) <= np.array(limits) + 1e-6).all()
        # The direction is kept: the real task acceleration is s times the commanded one.
        np.testing.assert_allclose(task_acc(snap, task, aba(model, snap, res.tau)), s * task.ddx, atol=1e-6)
        # s < 1 exactly when s = 1 is infeasible under the same limits.
        full = DCTSSolver(
            7,
            [task],
            config=DCTSConfig.model_validate(
                {"torque_max": limits, "scaling_min": 1.0, "relaxed": {"enabled": False}}
            ),
        )
        if s < 1.0 - 1e-6:
            blocked += 1
            assert tight.torque_active.any()
            with pytest.raises(SolverError, match="not solved"):
                full.solve(snap, 0.0, DT, ZERO)
        else:
            assert rel(full.solve(snap, 0.0, DT, ZERO).tau, res.tau, snap) <= 1e-6
    assert blocked >= 3


def test_lower_priority_task_is_scaled_first(model: RobotModel, rng: np.random.Generator) -> None:
    checked = 0
    for _ in range(8):
        pos = FrameTask("position", "tcp", [0, 1, 2], 7)
        ori = FrameTask("orientation", "tcp", [3, 4, 5], 7)
        pos.ddx = 0.5 * rng.normal(size=3)
        ori.ddx = 40.0 * rng.normal(size=3)
        q, dq = random_state(model, rng)
        snap = model.update(q, 0.1 * dq)
        tau0, _ = algorithm1(snap, [pos, ori])
        solver = DCTSSolver(7, [pos, ori], config=DCTSConfig(torque_max=_tight_limits(snap, tau0, 0.3)))
        res = solver.solve(snap, 0.0, DT, ZERO)
        s1, s2 = res.diag.scaling
        if s2 > 1.0 - 1e-3:
            continue  # the limits did not block this sample
        checked += 1
        assert s1 == pytest.approx(1.0, abs=1e-7)
        ddq = aba(model, snap, res.tau)
        np.testing.assert_allclose(task_acc(snap, pos, ddq), pos.ddx, atol=1e-6)
        np.testing.assert_allclose(task_acc(snap, ori, ddq), s2 * ori.ddx, atol=1e-6)
    assert checked >= 3


@pytest.mark.parametrize("in_tasks", [False, True])
def test_constraint_box_holds_with_external_torque(
    model: RobotModel, rng: np.random.Generator, in_tasks: bool
) -> None:
    rows = [1, 3]
    lo, hi = np.full(2, -0.4), np.full(2, 0.4)
    box = FixedBox("joints", np.eye(7)[rows], lo, hi)
    tasks: list[Task] = [FrameTask("position", "tcp", [0, 1, 2], 7), JointDamping(7, 6.0)]
    solver = DCTSSolver(
        7, tasks, [box], config=DCTSConfig(torque_max=150.0, external_torque_in_tasks=in_tasks)
    )
    n_active = 0
    for _ in range(10):
        set_commands(tasks, rng, scale=10.0)
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        tau_ext = 8.0 * rng.normal(size=7)
        res = solver.solve(snap, 0.0, DT, tau_ext)
        ddq = aba(model, snap, res.tau + tau_ext)
        c_acc = ddq[rows]
        assert (c_acc >= lo - 1e-6).all() and (c_acc <= hi + 1e-6).all()
        assert (np.abs(res.tau) <= 150.0 + 1e-6).all()
        n_active += int(res.diag.active.sum())
        np.testing.assert_array_equal(res.diag.active, (np.abs(np.abs(c_acc) - 0.4) < 1e-5).astype(float))
    assert n_active > 0


def test_active_constraint_with_redundancy_left_keeps_the_task(
    model: RobotModel, rng: np.random.Generator
) -> None:
    task = FrameTask("position", "tcp", [0, 1, 2], 7)
    box = FixedBox("joints", np.eye(7)[[0, 2]], [-0.1, -0.1], [0.1, 0.1])
    solver = DCTSSolver(7, [task], [box])
    for _ in range(5):
        task.ddx = 5.0 * rng.normal(size=3)
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        tau0, _ = algorithm1(snap, [task])
        free_ddq = aba(model, snap, tau0)
        res = solver.solve(snap, 0.0, DT, ZERO)
        ddq = aba(model, snap, res.tau)
        if (np.abs(free_ddq[[0, 2]]) > 0.1).any():
            assert res.diag.active.any()
        assert res.diag.scaling[0] == pytest.approx(1.0, abs=1e-7)
        np.testing.assert_allclose(task_acc(snap, task, ddq), task.ddx, atol=1e-6)
        assert (np.abs(ddq[[0, 2]]) <= 0.1 + 1e-6).all()


def test_infeasible_problem_raises_and_the_solver_recovers(
    model: RobotModel, rng: np.random.Generator
) -> None:
    e0 = np.eye(7)[[0, 0]]
    box = FixedBox("contradiction", e0, [1.0, -2.0], [2.0, -1.0])
    tasks = stack(1)
    set_commands(tasks, rng)
    # Without the repair of conflicting boxes (tests/solvers/test_qp_repair.py has it on).
    solver = DCTSSolver(7, tasks, [box], config=DCTSConfig.model_validate({"repair": {"enabled": False}}))
    q, dq = random_state(model, rng)
    snap = model.update(q, dq)
    with pytest.raises(SolverError, match="not solved"):
        solver.solve(snap, 0.0, DT, ZERO)
    box.lo = np.array([-np.inf, -np.inf])
    box.hi = np.array([np.inf, np.inf])
    ref, _ = algorithm1(snap, tasks)
    assert rel(solver.solve(snap, 0.0, DT, ZERO).tau, ref, snap) <= 1e-6


def test_task_into_a_wall_falls_back_to_least_squares_within_the_limits(
    model: RobotModel, rng: np.random.Generator
) -> None:
    # A floor demands an upward tcp acceleration the command cannot give at any scale (it is
    # horizontal: the scaled task keeps the vertical acceleration at zero), so the exact problem
    # has no solution; the fallback keeps the box and the torque limits and reports it.
    task = FrameTask("position", "tcp", [0, 1, 2], 7)
    task.ddx = np.array([5.0, 0.0, 0.0])
    relaxed = 0
    for _ in range(5):
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        fs = snap.frame("tcp")
        up = 2.0  # c̈_z = J_z q̈ + J̇_z q̇ >= 2 m/s²
        floor = FixedBox("floor", fs.J[2:3].copy(), [up - fs.dJdq[2]], [np.inf])
        solver = DCTSSolver(7, [task, JointDamping(7, 5.0)], [floor], config=DCTSConfig(torque_max=150.0))
        res = solver.solve(snap, 0.0, DT, ZERO)
        ddq = aba(model, snap, res.tau)
        assert fs.J[2] @ ddq + fs.dJdq[2] >= up - 1e-6
        assert (np.abs(res.tau) <= 150.0 + 1e-6).all()
        if solver.relaxed_active:
            relaxed += 1
            assert any("relaxed" in e for e in res.diag.events)
        else:
            assert res.diag.scaling[0] < 1.0
    assert relaxed == 5
    strict = DCTSSolver(
        7,
        [task],
        [floor],
        config=DCTSConfig.model_validate({"torque_max": 150.0, "relaxed": {"enabled": False}}),
    )
    with pytest.raises(SolverError, match="not solved"):
        strict.solve(snap, 0.0, DT, ZERO)


def test_joint_space_task_only_last(model: RobotModel) -> None:
    with pytest.raises(ConfigError, match="only the last task"):
        DCTSSolver(7, [JointDamping(7), FrameTask("position", "tcp", [0, 1, 2], 7)])
    with pytest.raises(ConfigError, match="must be OSC"):
        iwis = JointDamping(7)
        iwis.kind = ImpedanceKind.IWIS
        DCTSSolver(7, [FrameTask("position", "tcp", [0], 7), iwis])


def test_config_round_trip() -> None:
    cfg = DCTSConfig.model_validate({"kind": "dcts", "torque_max": 100.0, "scaling_min": -5.0})
    assert cfg.scaling_min == -5.0
    with pytest.raises(ValueError, match="scaling_ratio"):
        DCTSConfig.model_validate({"scaling_ratio": 0.5})


def _angle(a: FloatArray, b: FloatArray) -> float:
    """Angle between two vectors [rad]."""
    c = float(a @ b) / (float(np.linalg.norm(a)) * float(np.linalg.norm(b)))
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


@pytest.mark.parametrize("bound", [2.0, 1.1, 1.01, 1.001, 1.0 + 1e-6, 0.999, 0.5, 0.0, -0.4])
def test_scaling_factor_follows_an_acceleration_limit_along_the_task(
    model: RobotModel, rng: np.random.Generator, bound: float
) -> None:
    """A limit on the tcp acceleration along the commanded direction ``u = ẍ/‖ẍ‖``,
    ``uᵀ ẍ_real <= bound ‖ẍ‖``: the known solution is ``s = min(1, bound)``. So ``s = 1`` while the
    limit leaves the task feasible (row inactive), ``0 < s < 1`` for a smaller bound, ``s = 0``
    (stop accelerating) and ``s < 0`` (decelerate: at acceleration level the scaled task turns
    round, thesis 6.1.1) when the limit demands it; in every case the real task acceleration is
    ``s ẍ``, on the line of ``ẍ`` (angle 0, or π for ``s < 0``).

    Near ``bound = 1`` the row and ``s <= 1`` are dependent through the task rows (a degenerate
    active set); ProxSuite 0.8.0 declares such feasible problems primal infeasible (a sign slip in
    its certificate test) and the recheck in `DenseQP` must solve them exactly, without the
    relaxed fallback."""
    task = FrameTask("position", "tcp", [0, 1, 2], 7)
    angles = []
    for _ in range(5):
        q, dq = random_state(model, rng)
        snap = model.update(q, 0.2 * dq)
        fs = snap.frame("tcp")
        task.ddx = 4.0 * rng.normal(size=3)
        norm = float(np.linalg.norm(task.ddx))
        u = task.ddx / norm
        # uᵀ (J q̈ + J̇ q̇) <= bound ‖ẍ‖; FixedBox rows have no drift, so it goes into the bound.
        row = (u @ fs.J[:3])[None, :]
        box = FixedBox("along", row, [-np.inf], [bound * norm - float(u @ fs.dJdq[:3])])
        solver = DCTSSolver(7, [task], [box], config=DCTSConfig(torque_max=300.0))
        res = solver.solve(snap, 0.0, DT, ZERO)
        s = float(res.diag.scaling[0])
        assert not solver.relaxed_active
        assert s == pytest.approx(min(1.0, bound), abs=1e-6)
        assert bool(res.diag.active[0]) == (bound < 1.0)
        achieved = task_acc(snap, task, aba(model, snap, res.tau))
        np.testing.assert_allclose(achieved, s * task.ddx, atol=1e-6 * norm)
        if abs(s) > 1e-3:
            angle = _angle(achieved, task.ddx)
            angles.append(angle)
            assert min(angle, np.pi - angle) < 1e-6
            assert (angle < 1e-6) == (s > 0.0)
        if bound >= 1.0:  # feasible: the solution is the unconstrained projector torque
            ref, _ = algorithm1(snap, [task])
            assert rel(res.tau, ref, snap) <= 1e-6
    print(f"bound {bound}: s = {min(1.0, bound)}, angles to ẍ [rad]: {np.round(angles, 9).tolist()}")


@pytest.mark.parametrize(("fold", "recheck"), [(True, False), (False, True)])
def test_limit_along_the_task_just_short_of_binding_is_solved_exactly(
    model: RobotModel, rng: np.random.Generator, fold: bool, recheck: bool
) -> None:
    """``bound = 1.001``: the row and ``s <= 1`` are dependent through the task rows, and
    ProxSuite 0.8.0 reports the feasible problem primal infeasible. Each remedy alone solves it
    exactly: `DenseQP`'s recheck of the verdict, or the retry with the row folded into the box of
    ``s``. Either way ``s = 1`` exactly, no fallback, and the torque is the projector's."""
    task = FrameTask("position", "tcp", [0, 1, 2], 7)
    rechecked = folded = 0
    for _ in range(5):
        q, dq = random_state(model, rng)
        snap = model.update(q, 0.2 * dq)
        fs = snap.frame("tcp")
        task.ddx = 4.0 * rng.normal(size=3)
        norm = float(np.linalg.norm(task.ddx))
        u = task.ddx / norm
        box = FixedBox("along", (u @ fs.J[:3])[None, :], [-np.inf], [1.001 * norm - float(u @ fs.dJdq[:3])])
        cfg = DCTSConfig.model_validate(
            {
                "torque_max": 300.0,
                "fold_dependent_rows": fold,
                "qp": {"eps_abs": 1e-10, "max_iter": 40, "recheck_infeasible": recheck},
            }
        )
        solver = DCTSSolver(7, [task], [box], config=cfg)
        res = solver.solve(snap, 0.0, DT, ZERO)
        assert not solver.relaxed_active
        assert res.diag.scaling[0] == pytest.approx(1.0, abs=1e-9)
        assert not res.diag.active[0]
        ref, _ = algorithm1(snap, [task])
        assert rel(res.tau, ref, snap) <= 1e-6
        assert solver.qp.rechecks == solver.qp.false_verdicts
        rechecked += solver.qp.false_verdicts
        folded += int(solver.folded[0])
    assert (rechecked if recheck else folded) == 5
    print(f"fold {fold}, recheck {recheck}: verdicts rechecked and solved {rechecked}, folded {folded} of 5")
