"""The SJS saturation loop (Fig. 3.7 / 4.1): bounds, stop on conflict, external torque."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest
from solver_doubles import (
    FixedBox,
    FrameTask,
    FrameWall,
    JointDamping,
    JointLimitBox,
    JointPosture,
    random_state,
)

from service.constraints.base import Constraint
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray
from service.solvers.augmented import AugmentedConfig, AugmentedProjectorSolver
from service.solvers.base import Solver
from service.solvers.projector import ProjectorSolver
from service.solvers.sjs import SaturationConfig
from service.solvers.successive import SuccessiveConfig, SuccessiveProjectorSolver
from service.tasks.base import ImpedanceKind

SOLVERS = [AugmentedProjectorSolver, SuccessiveProjectorSolver]
DT = 1e-3


def joint_box(model: RobotModel, margin: float = 0.2, a_max: float = 10.0) -> JointLimitBox:
    n = model.nv
    return JointLimitBox(model.q_min + margin, model.q_max - margin, model.dq_max, np.full(n, a_max))


def check_bounds(
    model: RobotModel,
    q: FloatArray,
    dq: FloatArray,
    tau: FloatArray,
    tau_ext: FloatArray,
    constraints: Sequence[Constraint],
    snap_dt: float = DT,
    tol: float = 1e-7,
) -> FloatArray:
    """ABA acceleration with τ + τ_ext; every row's c̈ inside its box (boxes recomputed)."""
    ddq = model.forward_dynamics(q, dq, tau + tau_ext)
    snap = model.update(q, dq)
    worst = -np.inf
    for c in constraints:
        rows = c.compute(snap, snap_dt)
        ddc = rows.J @ ddq + rows.dJdq
        scale = 1.0 + np.abs(np.where(np.isfinite(rows.ddc_max), rows.ddc_max, 0.0))
        worst = max(
            worst, float(np.max((ddc - rows.ddc_max) / scale)), float(np.max((rows.ddc_min - ddc) / scale))
        )
    assert worst <= tol, f"bound violated by {worst}"
    return ddq


@pytest.mark.parametrize("cls", SOLVERS)
def test_accelerations_respect_every_bound(
    model: RobotModel, rng: np.random.Generator, cls: type[ProjectorSolver]
) -> None:
    limits = joint_box(model, a_max=30.0)
    wall = FrameWall("wall", "tcp", [0, 2], 7, c_min=[-0.5, 0.3], c_max=[0.5, 2.0], a_max=5.0)
    task = FrameTask("tcp", "tcp", [0, 1, 2], 7)
    solver = cls(7, [task, JointDamping(7, 2.0)], [limits, wall])
    saturated = stops = 0
    ext_scale = np.array([5.0, 5.0, 3.0, 3.0, 0.5, 0.2, 0.2])  # light wrist: small torques
    for _ in range(40):
        q, dq = random_state(model, rng)
        # Push joints towards their limits and ask the task for large accelerations.
        dq = rng.uniform(-0.5, 0.5, 7) * model.dq_max
        task.ddx = rng.normal(0.0, 5.0, 3)
        tau_ext = rng.normal(0.0, 1.0, 7) * ext_scale
        snap = model.update(q, dq)
        res = solver.solve(snap, 0.0, DT, tau_ext)
        if res.diag.stopped:
            stops += 1
            assert solver.sjs is not None
            solver.sjs.release()
            continue
        ddq = check_bounds(model, q, dq, res.tau, tau_ext, [limits, wall])
        np.testing.assert_allclose(res.ddq, ddq, atol=1e-8)
        # Rows marked active are exactly at a bound.
        ddc = np.concatenate(
            [limits.compute(snap, DT).J @ ddq, wall.compute(snap, DT).J @ ddq + wall.compute(snap, DT).dJdq]
        )
        lo = np.concatenate([limits._lo, wall._lo])
        hi = np.concatenate([limits._hi, wall._hi])
        act = res.diag.active > 0
        assert res.diag.iterations == int(act.sum())
        gap = np.minimum(np.abs(ddc - lo), np.abs(ddc - hi))[act]
        assert np.all(gap <= 1e-7 * (1 + np.abs(hi[act])))
        saturated += int(act.sum())
        assert res.diag.scaling.tolist() == [1.0, 1.0]
    assert saturated > 40  # the loop was exercised
    assert stops <= 5  # conflicts (e.g. six joint rows and the z wall) stop; rare here


def test_no_active_row_means_plain_hierarchy_and_no_cancellation_of_tau_ext(
    model: RobotModel, rng: np.random.Generator
) -> None:
    """Inside the box the result is the hierarchy's, and τ_ext does not enter the torque (A.3)."""
    task = FrameTask("tcp", "tcp", [0, 1, 2], 7)
    task.ddx = np.array([0.1, 0.0, -0.1])
    plain = AugmentedProjectorSolver(7, [task, JointDamping(7)])
    with_c = AugmentedProjectorSolver(7, [task, JointDamping(7)], [joint_box(model, a_max=1e4)])
    q, dq = random_state(model, rng)
    dq *= 0.1
    snap = model.update(q, dq)
    tau0 = plain.solve(snap, 0.0, DT, np.zeros(7)).tau.copy()
    tau_ext = rng.normal(0.0, 1.0, 7) * np.array([5.0, 5.0, 3.0, 3.0, 0.5, 0.2, 0.2])
    res = with_c.solve(snap, 0.0, DT, tau_ext)
    assert res.diag.iterations == 0 and not res.diag.active.any()
    np.testing.assert_allclose(res.tau, tau0, atol=1e-12)
    np.testing.assert_allclose(res.ddq, model.forward_dynamics(q, dq, res.tau + tau_ext), atol=1e-8)


@pytest.mark.parametrize("cls", SOLVERS)
def test_rank_loss_conflict_stops_with_event(
    model: RobotModel, rng: np.random.Generator, cls: type[ProjectorSolver]
) -> None:
    """Two collinear rows that demand opposite accelerations: J_sat loses rank -> stop."""
    e = np.eye(7)[2][None, :]
    a = FixedBox("a", e, lo=[1.0], hi=[np.inf])  # q̈₃ >= 1
    b = FixedBox("b", 2.0 * e, lo=[-np.inf], hi=[-1.0])  # 2 q̈₃ <= -1
    cfg = SaturationConfig(stop_damping=20.0, stop_deceleration=3.0)
    solver: ProjectorSolver
    if cls is AugmentedProjectorSolver:
        solver = AugmentedProjectorSolver(
            7, [JointDamping(7)], [a, b], config=AugmentedConfig(saturation=cfg)
        )
    else:
        solver = SuccessiveProjectorSolver(
            7, [JointDamping(7)], [a, b], config=SuccessiveConfig(saturation=cfg)
        )
    q, _ = random_state(model, rng)
    dq = np.array([0.5, -0.01, 0.2, -0.3, 0.0, 0.1, -0.05])
    snap = model.update(q, dq)
    res = solver.solve(snap, 0.0, DT, np.zeros(7))
    assert res.diag.stopped
    assert any("stop" in e and "conflict" in e for e in res.diag.events), res.diag.events
    ddq = model.forward_dynamics(q, dq, res.tau)
    expected = np.clip(-20.0 * dq, -3.0, 3.0)
    np.testing.assert_allclose(ddq, expected, atol=1e-8)
    np.testing.assert_allclose(res.ddq, expected, atol=1e-8)
    assert np.all(ddq * dq <= 0.0)  # every moving joint decelerates
    assert np.all(np.abs(ddq) <= 3.0 + 1e-9)
    # Latched: the next cycle brakes again, without a new event; release resumes.
    res = solver.solve(model.update(q, 0.5 * dq), 0.0, DT, np.zeros(7))
    assert res.diag.stopped and not res.diag.events
    assert solver.sjs is not None
    solver.sjs.release()
    res = solver.solve(model.update(q, dq), 0.0, DT, np.zeros(7))
    assert res.diag.stopped and res.diag.events  # still conflicting: stops again


def test_more_saturated_rows_than_joints_is_a_conflict(model: RobotModel, rng: np.random.Generator) -> None:
    """Eight rows in a 7-joint space, each pair independent, cannot all be saturated."""
    J = np.vstack([np.eye(7), np.ones((1, 7))])
    lo = np.full(8, -np.inf)
    hi = np.full(8, 1.0)  # every q̈ <= 1 ...
    lo[7], hi[7] = 100.0, np.inf  # ... and their sum >= 100
    box = FixedBox("over", J, lo=lo, hi=hi)
    solver = AugmentedProjectorSolver(7, [JointDamping(7)], [box])
    q, dq = random_state(model, rng)
    res = solver.solve(model.update(q, dq), 0.0, DT, np.zeros(7))
    assert res.diag.stopped and res.diag.events


def simulate(
    model: RobotModel,
    solver: Solver,
    q0: FloatArray,
    steps: int,
    tau_ext: FloatArray,
    tau_ext_seen: FloatArray,
) -> FloatArray:
    """ABA acceleration held over each period DT (the box's model, eq. 4.2); joint trajectory."""
    q, dq = q0.copy(), np.zeros(7)
    qs = []
    for _ in range(steps):
        snap = model.update(q, dq)
        res = solver.solve(snap, 0.0, DT, tau_ext_seen)
        ddq = model.forward_dynamics(q, dq, res.tau + tau_ext)
        q = q + DT * dq + 0.5 * DT**2 * ddq
        dq = dq + DT * ddq
        qs.append(q.copy())
    return np.array(qs)


def test_external_torque_in_prediction_keeps_the_limit(model: RobotModel) -> None:
    """A constant push towards joint 4's upper limit: with τ_ext in the prediction the limit
    holds; without it (the solver sees zero) the push drives the joint through the limit."""
    q0 = np.array([0.0, 0.5, 0.0, -1.0, 0.0, 0.6, 0.0])
    q_max = model.q_max.copy()
    q_max[3] = -0.7  # a virtual limit 0.3 rad ahead
    limits = JointLimitBox(model.q_min, q_max, model.dq_max, np.full(7, 20.0))
    tau_ext = np.zeros(7)
    tau_ext[3] = 30.0  # pushes q4 up
    runs = {}
    for seen in ("aware", "unaware"):
        posture = JointPosture(7, q0, K=50.0, D=15.0)
        solver = AugmentedProjectorSolver(7, [posture], [limits])
        runs[seen] = simulate(model, solver, q0, 1200, tau_ext, tau_ext if seen == "aware" else np.zeros(7))
    aware, unaware = runs["aware"][:, 3], runs["unaware"][:, 3]
    assert aware.max() <= -0.7 + 1e-6
    assert aware.max() > -0.72  # it did reach the limit (the push wins against the posture)
    assert unaware.max() > -0.7 + 0.01  # τ_ext ignored: the limit is exceeded


def test_successive_sjs_keeps_the_higher_priority_projection(
    model: RobotModel, rng: np.random.Generator
) -> None:
    """With successive projectors the saturated rows hold exactly (N_sat is idempotent)."""
    limits = joint_box(model, margin=0.3, a_max=2.0)
    task = FrameTask("tcp", "tcp", [0, 1, 2], 7)
    task.ddx = np.array([30.0, -20.0, 10.0])
    solver = SuccessiveProjectorSolver(7, [task, JointDamping(7)], [limits])
    q, dq = random_state(model, rng)
    snap = model.update(q, dq)
    res = solver.solve(snap, 0.0, DT, np.zeros(7))
    assert res.diag.iterations >= 1
    check_bounds(model, q, dq, res.tau, np.zeros(7), [limits])


def _sjs_solver(constraints: Sequence[Constraint], damping: float = 10.0) -> AugmentedProjectorSolver:
    return AugmentedProjectorSolver(7, [JointDamping(7, damping)], constraints)


def _moving_state(
    model: RobotModel, rng: np.random.Generator, dq3: float, dq4: float
) -> tuple[FloatArray, FloatArray]:
    q, _ = random_state(model, rng)
    dq = np.zeros(7)
    dq[2], dq[3] = dq3, dq4  # damping 10: q̈3 = -10 dq3, q̈4 = -10 dq4
    return q, dq


def test_redundant_consistent_row_is_held_without_stop(model: RobotModel, rng: np.random.Generator) -> None:
    """b = e3 / 2 + 1e-3 e4 lies (numerically) in the span of a = e3; with q̈3 held at 1 it implies
    c̈_b = 0.5, inside its box: no conflict. It is still violated through its small e4 part, and held
    exactly, with a bounded torque."""
    e3, e4 = np.eye(7)[2], np.eye(7)[3]
    a = FixedBox("a", e3[None, :], lo=[-np.inf], hi=[1.0])
    b = FixedBox("b", (0.5 * e3 + 1e-3 * e4)[None, :], lo=[-np.inf], hi=[0.5005])
    solver = _sjs_solver([a, b])
    q, dq = _moving_state(model, rng, -0.5, -1.0)  # q̈3 = 5 (violates a most), q̈4 = 10
    snap = model.update(q, dq)
    res = solver.solve(snap, 0.0, DT, np.zeros(7))
    assert not res.diag.stopped, res.diag.events
    assert solver.sjs is not None
    assert solver.sjs.sat_rows == [0, 1] and not solver.sjs.exchanges
    ddq = check_bounds(model, q, dq, res.tau, np.zeros(7), [a, b], tol=1e-9)
    assert ddq[2] == pytest.approx(1.0, abs=1e-9)
    assert 0.5 * ddq[2] + 1e-3 * ddq[3] == pytest.approx(0.5005, abs=1e-9)
    # The force along the nearly dependent direction is bounded by the task's own acceleration:
    # q̈4 is reduced from 10 to 0.5, not driven to ~1/sine.
    assert 0.0 < ddq[3] <= 10.0 + 1e-9


def test_redundant_row_exactly_in_the_span_is_skipped(model: RobotModel, rng: np.random.Generator) -> None:
    """A row with a negligible part outside the saturated span and a consistent implied c̈ is
    skipped (no stop); it is then violated only through that part."""
    e3, e4 = np.eye(7)[2], np.eye(7)[3]
    a = FixedBox("a", e3[None, :], lo=[-np.inf], hi=[1.0])
    b = FixedBox("b", (0.5 * e3 + 1e-8 * e4)[None, :], lo=[-np.inf], hi=[0.5 + 5e-8])
    solver = _sjs_solver([a, b])
    q, dq = _moving_state(model, rng, -0.5, -1.0)
    res = solver.solve(model.update(q, dq), 0.0, DT, np.zeros(7))
    assert not res.diag.stopped, res.diag.events
    assert solver.sjs is not None
    assert solver.sjs.sat_rows == [0] and solver.sjs.redundant_rows == [1]
    ddq = model.forward_dynamics(q, dq, res.tau)
    assert ddq[2] == pytest.approx(1.0, abs=1e-9)
    assert 0.5 * ddq[2] + 1e-8 * ddq[3] - (0.5 + 5e-8) <= 1e-7  # 1e-8 · q̈4 at most


def test_redundant_inconsistent_row_stops(model: RobotModel, rng: np.random.Generator) -> None:
    """b nearly collinear with a, and the acceleration a's bound implies for b is outside b's
    box: no other value of a's box helps, the rows genuinely conflict."""
    e3, e4 = np.eye(7)[2], np.eye(7)[3]
    a = FixedBox("a", e3[None, :], lo=[1.0], hi=[np.inf])  # q̈3 >= 1
    b = FixedBox("b", (2.0 * e3 + 1e-3 * e4)[None, :], lo=[-np.inf], hi=[-1.0])
    solver = _sjs_solver([a, b])
    q, dq = _moving_state(model, rng, 0.5, 0.0)  # q̈3 = -5 violates a
    res = solver.solve(model.update(q, dq), 0.0, DT, np.zeros(7))
    assert res.diag.stopped
    assert any("conflict" in e and "b[0]" in e and "span" in e for e in res.diag.events), res.diag.events


def test_dependent_row_exchanged_for_a_saturated_row(model: RobotModel, rng: np.random.Generator) -> None:
    """Greedy order: q̈3 <= 1 and q̈4 >= -1 are saturated first, then (q̈3 + q̈4)/10 >= 0.15 lies in
    their span and is violated (implies 0). Moving q̈4 inside its box to 0.5 satisfies every row: the
    loop exchanges q̈4's row for the sum row instead of stopping (the boxes are feasible)."""
    e3, e4 = np.eye(7)[2], np.eye(7)[3]
    r3 = FixedBox("r3", e3[None, :], lo=[-1.0], hi=[1.0])
    r4 = FixedBox("r4", e4[None, :], lo=[-1.0], hi=[1.0])
    rs = FixedBox("sum", (0.1 * (e3 + e4))[None, :], lo=[0.15], hi=[np.inf])
    solver = _sjs_solver([r3, r4, rs])
    q, dq = _moving_state(model, rng, -0.5, 0.45)  # q̈3 = 5, q̈4 = -4.5
    res = solver.solve(model.update(q, dq), 0.0, DT, np.zeros(7))
    assert not res.diag.stopped, res.diag.events
    assert solver.sjs is not None
    assert solver.sjs.exchanges == 1 and solver.sjs.sat_rows == [0, 2]
    ddq = check_bounds(model, q, dq, res.tau, np.zeros(7), [r3, r4, rs], tol=1e-9)
    np.testing.assert_allclose([ddq[2], ddq[3]], [1.0, 0.5], atol=1e-9)
    assert res.diag.active.tolist() == [1.0, 0.0, 1.0]
    # The other joints keep the damping task's accelerations (they are outside every row).
    other = [0, 1, 4, 5, 6]
    np.testing.assert_allclose(ddq[other], -10.0 * dq[other], atol=1e-8)


def test_m_inverse_orthonormal_saturation_matches_eq_3_19(
    model: RobotModel, rng: np.random.Generator
) -> None:
    """The saturation level built row by row equals eq. 3.19 with Λ_sat = (J_sat M⁻¹ J_satᵀ)⁻¹."""
    limits = joint_box(model, margin=0.3, a_max=1.0)
    wall = FrameWall("wall", "tcp", [0, 2], 7, c_min=[-0.5, 0.3], c_max=[0.5, 2.0], a_max=0.5)
    task = FrameTask("tcp", "tcp", [0, 1, 2], 7)
    solver = AugmentedProjectorSolver(7, [task, JointDamping(7, 2.0)], [limits, wall])
    checked = 0
    for _ in range(20):
        q, dq = random_state(model, rng)
        task.ddx = rng.normal(0.0, 5.0, 3)
        tau_ext = rng.normal(0.0, 2.0, 7)
        snap = model.update(q, dq)
        res = solver.solve(snap, 0.0, DT, tau_ext)
        sjs = solver.sjs
        assert sjs is not None
        m = sjs.m_sat
        if res.diag.stopped or m == 0:
            if res.diag.stopped:
                sjs.release()
            continue
        JS = sjs.JS[sjs.m_max - m :]
        c_sat = sjs.target[sjs.m_max - m :]
        Mi = snap.M_inv
        Lam = np.linalg.inv(JS @ Mi @ JS.T)
        drift = JS @ Mi @ (tau_ext - snap.nu) + sjs.dJS[sjs.m_max - m :]
        f = Lam @ (c_sat - drift)
        np.testing.assert_allclose(sjs.tau_sat, JS.T @ f, rtol=1e-9, atol=1e-9)
        N = np.eye(7) - JS.T @ Lam @ JS @ Mi
        np.testing.assert_allclose(sjs.N_sat, N, atol=1e-9)
        np.testing.assert_allclose(sjs.Lambda_sat, Lam, rtol=1e-9)
        checked += 1
    assert checked >= 5


@pytest.mark.parametrize("iwis", [False, True])
def test_joint_closed_form_below_cut_levels_equals_the_eigen_path(
    model: RobotModel, rng: np.random.Generator, iwis: bool
) -> None:
    """Walls on the task's own coordinates block task directions (their eigenvalues in N_sat
    vanish and are cut): the least-distance closed form (OSC) and the last joint task's closed
    form in the hierarchy on the kept directions give the torque of the general
    eigen-decomposition path (joint_shortcut off) to rounding."""
    kind = ImpedanceKind.IWIS if iwis else ImpedanceKind.OSC
    limits = joint_box(model, margin=0.3, a_max=3.0)
    wall = FrameWall("wall", "tcp", [1, 2], 7, c_min=[-2.0, -2.0], c_max=[2.0, 2.0], a_max=0.2)
    solvers = []
    for shortcut, closed in ((True, True), (True, False), (False, False)):
        task = FrameTask("tcp", "tcp", [0, 1, 2], 7, kind=kind)
        cfg = AugmentedConfig(joint_shortcut=shortcut, closed_form=closed)
        solver = AugmentedProjectorSolver(7, [task, JointDamping(7, 5.0)], [limits, wall], config=cfg)
        solvers.append((task, solver))
    reduced = 0
    for _ in range(40):
        q, dq = random_state(model, rng)
        ddx = rng.normal(0.0, 3.0, 3)
        err, derr = rng.normal(0.0, 0.02, 3), rng.normal(0.0, 0.1, 3)
        tau_ext = rng.normal(0.0, 1.0, 7) * np.array([5.0, 5.0, 3.0, 3.0, 0.5, 0.2, 0.2])
        snap = model.update(q, dq)
        taus = []
        for task, solver in solvers:
            task.ddx, task.error, task.derror = ddx, err, derr
            task.K = np.full(3, 50.0)
            res = solver.solve(snap, 0.0, DT, tau_ext)
            taus.append((res.tau.copy(), res.diag.stopped, solver.shortcut_used))
            if res.diag.stopped:
                solver.release_stop()
        (t_fast, stop_fast, used), (t_hier, stop_hier, used_hier), (t_ref, stop_ref, used_ref) = taus
        assert stop_fast == stop_hier == stop_ref and not used_ref and used == used_hier
        np.testing.assert_allclose(t_fast, t_ref, atol=1e-8)
        np.testing.assert_allclose(t_hier, t_ref, atol=1e-8)
        lv = solvers[0][1].levels[0]
        reduced += used and lv.inv.kept < lv.k
    assert reduced >= 5  # the closed form below a cut level was exercised


@pytest.mark.parametrize("order", ["greedy", "hysteretic"])
def test_closed_form_equals_algorithm_1_on_random_stacks(
    model: RobotModel, rng: np.random.Generator, order: str
) -> None:
    """The least-distance closed form (with its switches to the hierarchy and back within a
    cycle, exchanges and re-targeted rows) gives Algorithm 1's torque and active set.

    The states are independent draws, so the hysteretic order only reshuffles the greedy one;
    the switches are counted on the greedy order (the sequence they were found on)."""
    limits = joint_box(model, margin=0.4, a_max=4.0)
    runs = []
    for closed in (True, False):
        task = FrameTask("tcp", "tcp", [0, 1, 2], 7)
        wall = FrameWall("wall", "tcp", [2, 1], 7, c_min=[-2.0, -2.0], c_max=[2.0, 2.0], a_max=0.8)
        elbow = FrameWall("elbow", "elbow", [2], 7, c_min=[-2.0], c_max=[2.0], a_max=0.5)
        cfg = AugmentedConfig(closed_form=closed, saturation=SaturationConfig(order=order))
        solver = AugmentedProjectorSolver(7, [task, JointDamping(7, 8.0)], [limits, wall, elbow], config=cfg)
        runs.append((task, solver))
    switches = 0
    for _ in range(150):
        q, dq = random_state(model, rng)
        dq *= rng.uniform(0.5, 3.0)
        ddx = rng.normal(0.0, 6.0, 3)
        tau_ext = rng.normal(0.0, 2.0, 7) * np.array([5.0, 5.0, 3.0, 3.0, 0.5, 0.2, 0.2])
        snap = model.update(q, dq)
        out = []
        for task, solver in runs:
            task.ddx = ddx
            res = solver.solve(snap, 0.0, DT, tau_ext)
            assert solver.sjs is not None
            out.append((res.tau.copy(), res.diag.stopped, res.diag.active.copy(), solver.sjs.exchanges))
            if res.diag.stopped:
                solver.release_stop()
        (t1, s1, a1, e1), (t2, s2, a2, e2) = out
        assert s1 == s2 and e1 == e2
        np.testing.assert_array_equal(a1, a2)
        if not s1:
            np.testing.assert_allclose(t1, t2, atol=1e-8)
        sjs0 = runs[0][1].sjs
        switches += not runs[0][1]._fast and sjs0 is not None and sjs0.m_sat > 0
    assert switches > 0 or order == "hysteretic"  # some cycles left the closed form


def test_stop_brakes_a_joint_near_its_limit_as_hard_as_its_box_asks(model: RobotModel) -> None:
    """A conflict elsewhere (joint 3) latches the stop while joint 5 creeps towards its upper
    limit: the stop's damping alone (q̈ = -20 q̇) would carry it q̇/20 further, past the limit; the
    stop brakes it as the joint-limit box asks, so it comes to rest inside (closed loop, ABA)."""
    from pydantic import TypeAdapter

    from service.constraints.factory import ConstraintConfig, build_constraint

    e3 = np.eye(7)[2][None, :]
    a = FixedBox("a", e3, lo=[1.0], hi=[np.inf])  # q̈3 >= 1 ...
    b = FixedBox("b", 2.0 * e3, lo=[-np.inf], hi=[-1.0])  # ... and 2 q̈3 <= -1: a conflict
    limits = build_constraint(
        TypeAdapter(ConstraintConfig).validate_python({"kind": "joint_limits", "position_margin": 0.1}), model
    )
    q_max = float(model.q_max[4]) - 0.1
    solver = AugmentedProjectorSolver(
        7, [JointDamping(7)], [limits, a, b],
        config=AugmentedConfig(saturation=SaturationConfig(stop_damping=20.0, stop_deceleration=5.0)),
    )
    q = np.array([0.3, 0.5, 0.0, -1.2, q_max - 0.004, 0.4, 0.0])
    dq = np.zeros(7)
    dq[4] = 0.2  # the damping alone brakes over 0.2 / 20 = 0.01 rad; the limit is 0.004 rad away
    stopped = 0
    for i in range(1500):
        res = solver.solve(model.update(q, dq), i * DT, DT, np.zeros(7))
        stopped += res.diag.stopped
        ddq = model.forward_dynamics(q, dq, res.tau)
        np.testing.assert_allclose(ddq, res.ddq, atol=1e-8)
        assert ddq[4] * dq[4] <= 1e-12  # joint 5 only ever decelerates
        q = q + DT * dq + 0.5 * DT**2 * ddq
        dq = dq + DT * ddq
        assert q[4] <= q_max + 1e-5, f"cycle {i}: joint 5 at {q[4] - q_max:.3g} rad past its limit"
    assert stopped == 1500  # latched all along
    assert np.max(np.abs(dq)) < 1e-3  # at rest


def test_exchange_ignores_a_one_sided_row_with_a_round_off_coefficient(
    model: RobotModel, rng: np.random.Generator
) -> None:
    """As `test_dependent_row_exchanged_for_a_saturated_row`, with a one-sided row on joint 5
    saturated as well and the sum row carrying a round-off part of it (-1e-16 e5). That row's
    capacity, round-off coefficient times infinite room, must not count: releasing it would leave
    rows that no longer span the saturated space (a singular re-targeting, NaN forces)."""
    e3, e4, e5 = np.eye(7)[2], np.eye(7)[3], np.eye(7)[4]
    r3 = FixedBox("r3", e3[None, :], lo=[-1.0], hi=[1.0])
    r4 = FixedBox("r4", e4[None, :], lo=[-1.0], hi=[1.0])
    r5 = FixedBox("r5", e5[None, :], lo=[-np.inf], hi=[-1.0])
    rs = FixedBox("sum", (0.1 * (e3 + e4) - 1e-16 * e5)[None, :], lo=[0.15], hi=[np.inf])
    solver = _sjs_solver([r3, r4, r5, rs])
    q, dq = _moving_state(model, rng, -0.5, 0.45)  # q̈3 = 5, q̈4 = -4.5
    dq[4] = -0.2  # q̈5 = 2, violates q̈5 <= -1 by 3 (saturated third)
    res = solver.solve(model.update(q, dq), 0.0, DT, np.zeros(7))
    assert not res.diag.stopped, res.diag.events
    assert np.isfinite(res.tau).all()
    assert solver.sjs is not None and solver.sjs.exchanges == 1
    assert sorted(solver.sjs.sat_rows) == [0, 2, 3]  # r4 left for the sum row; r5 stays
    ddq = check_bounds(model, q, dq, res.tau, np.zeros(7), [r3, r4, r5, rs], tol=1e-9)
    np.testing.assert_allclose([ddq[2], ddq[3], ddq[4]], [1.0, 0.5, -1.0], atol=1e-9)
