"""Known-solution QPs for the ProxSuite wrapper, and the shared QP building blocks."""

from __future__ import annotations

import numpy as np
import pytest
from solver_doubles import FixedBox, FrameTask, random_state

from service.errors import ConfigError, SolverError
from service.model.robot_model import RobotModel
from service.solvers.qp_common import (
    LAST_RESORT_ACCEPT,
    AugmentedProjectors,
    ConstraintBlock,
    DenseQP,
    ProxQPSettings,
    QPOptions,
    TaskBlock,
)
from service.solvers.singular import SingularityConfig

SETTINGS = ProxQPSettings()


def test_equality_constrained_least_squares_matches_kkt() -> None:
    rng = np.random.default_rng(0)
    n, k, e = 6, 8, 2
    F = rng.normal(size=(k, n))
    y = rng.normal(size=k)
    E = rng.normal(size=(e, n))
    f = rng.normal(size=e)
    qp = DenseQP(n, e, 0, SETTINGS, "ls")
    qp.H[:] = 2.0 * F.T @ F
    qp.g[:] = -2.0 * F.T @ y
    qp.A[:] = E
    qp.b[:] = f
    x = qp.solve().copy()
    # KKT of min ‖F x - y‖² s.t. E x = f.
    K = np.block([[2.0 * F.T @ F, E.T], [E, np.zeros((e, e))]])
    ref = np.linalg.solve(K, np.concatenate([2.0 * F.T @ y, f]))[:n]
    np.testing.assert_allclose(x, ref, atol=1e-8)
    np.testing.assert_allclose(E @ x, f, atol=1e-9)


def test_single_active_bound_is_the_projection() -> None:
    # min ½‖x - x0‖² s.t. x₁ + x₂ <= 1: the projection of x0 on the half plane.
    qp = DenseQP(2, 0, 2, SETTINGS, "bound")
    x0 = np.array([2.0, 1.0])
    qp.H[:] = np.eye(2)
    qp.g[:] = -x0
    qp.C[0] = [1.0, 1.0]
    qp.u[0] = 1.0
    qp.C[1] = [1.0, -1.0]  # an inert row: both bounds infinite
    x = qp.solve()
    a = np.array([1.0, 1.0])
    ref = x0 - (a @ x0 - 1.0) / (a @ a) * a
    np.testing.assert_allclose(x, ref, atol=1e-8)
    assert qp.z[0] == pytest.approx(1.0, abs=1e-6)  # multiplier (x0·a - 1)/‖a‖² = 1
    assert qp.z[1] == pytest.approx(0.0, abs=1e-9)


def test_inactive_infinite_rows_change_nothing() -> None:
    rng = np.random.default_rng(1)
    n = 5
    R = rng.normal(size=(n, n))
    H = R @ R.T + np.eye(n)
    g = rng.normal(size=n)
    free = DenseQP(n, 0, 0, SETTINGS, "free")
    free.H[:] = H
    free.g[:] = g
    boxed = DenseQP(n, 0, 4, SETTINGS, "boxed")
    boxed.H[:] = H
    boxed.g[:] = g
    boxed.C[:] = rng.normal(size=(4, n))
    np.testing.assert_allclose(boxed.solve(), np.linalg.solve(H, -g), atol=1e-8)
    np.testing.assert_allclose(free.solve(), np.linalg.solve(H, -g), atol=1e-8)


def test_infeasible_raises_and_the_next_feasible_solve_recovers() -> None:
    qp = DenseQP(2, 1, 1, SETTINGS, "infeasible")
    qp.H[:] = np.eye(2)
    qp.A[0] = [1.0, 0.0]
    qp.b[0] = 2.0
    qp.C[0] = [1.0, 0.0]
    qp.l[0], qp.u[0] = -1.0, 1.0
    with pytest.raises(SolverError, match="not solved"):
        qp.solve()
    qp.b[0] = 0.5
    np.testing.assert_allclose(qp.solve(), [0.5, 0.0], atol=1e-8)


def test_iteration_limit_is_an_error() -> None:
    qp = DenseQP(3, 0, 3, ProxQPSettings(max_iter=1, warm_start=False), "limit")
    qp.H[:] = np.diag([1.0, 100.0, 1e4])
    qp.g[:] = [-5.0, 3.0, -1e3]
    qp.C[:] = np.eye(3)
    qp.l[:] = 0.0
    qp.u[:] = 0.01
    with pytest.raises(SolverError, match="MAX_ITER"):
        qp.solve()


def test_warm_start_needs_fewer_iterations_on_a_repeated_problem() -> None:
    rng = np.random.default_rng(2)
    n = 7
    R = rng.normal(size=(n, n))
    qp = DenseQP(n, 2, n, SETTINGS, "warm")
    qp.H[:] = R @ R.T + 0.1 * np.eye(n)
    qp.g[:] = 10.0 * rng.normal(size=n)
    qp.A[:] = rng.normal(size=(2, n))
    qp.C[:] = np.eye(n)
    qp.l[:] = -0.5
    qp.u[:] = 0.5
    x1 = qp.solve().copy()
    cold = qp.iterations
    x2 = qp.solve()
    np.testing.assert_allclose(x2, x1, atol=1e-8)
    assert qp.iterations <= max(cold - 1, 1)


def test_torque_bounds_config() -> None:
    lo, hi = QPOptions(torque_max=100.0).torque_bounds(3)
    np.testing.assert_array_equal(hi, [100.0] * 3)
    np.testing.assert_array_equal(lo, [-100.0] * 3)
    lo, hi = QPOptions().torque_bounds(2)
    assert np.isinf(lo).all() and np.isinf(hi).all()
    with pytest.raises(ConfigError, match="expected a scalar or 3 values"):
        QPOptions(torque_max=[1.0, 2.0]).torque_bounds(3)
    with pytest.raises(ConfigError, match="torque_min > torque_max"):
        QPOptions(torque_max=1.0, torque_min=[0.0, 2.0]).torque_bounds(2)


def test_constraint_rows_shift_by_drift_and_external_torque(
    model: RobotModel, rng: np.random.Generator
) -> None:
    q, dq = random_state(model, rng)
    snap = model.update(q, dq)
    J = rng.normal(size=(2, 7))
    box = FixedBox("box", J, [-1.0, -np.inf], [2.0, np.inf])
    block = ConstraintBlock(7, [box])
    a_ext = rng.normal(size=7)
    block.update(snap, 1e-3, a_ext)
    np.testing.assert_allclose(block.lo[0], -1.0 - J[0] @ a_ext)
    np.testing.assert_allclose(block.hi[0], 2.0 - J[0] @ a_ext)
    assert block.lo[1] == -np.inf and block.hi[1] == np.inf
    empty = ConstraintBlock(7, [FixedBox("empty", J, [1.0, 0.0], [0.0, 1.0])])
    with pytest.raises(SolverError, match="box empty"):
        empty.update(snap, 1e-3, a_ext)


def test_task_rows_compensate_only_operational_tasks(model: RobotModel, rng: np.random.Generator) -> None:
    from solver_doubles import JointDamping

    q, dq = random_state(model, rng)
    snap = model.update(q, dq)
    pos = FrameTask("pos", "tcp", [0, 1, 2], 7)
    pos.ddx = np.array([1.0, 2.0, 3.0])
    tb = TaskBlock(7, [pos, JointDamping(7, 4.0)], SingularityConfig())
    a_ext = rng.normal(size=7)
    tb.update(snap, 0.0, a_ext, compensate=True)
    fs = snap.frame("tcp")
    np.testing.assert_allclose(tb.target[:3], pos.ddx - fs.dJdq[:3] - fs.J[:3] @ a_ext)
    np.testing.assert_allclose(tb.target[3:], -4.0 * dq)  # joint-space task: never compensated
    tb.update(snap, 0.0, a_ext, compensate=False)
    np.testing.assert_allclose(tb.target[:3], pos.ddx - fs.dJdq[:3])


def test_augmented_projectors_match_the_stacked_definition(
    model: RobotModel, rng: np.random.Generator
) -> None:
    q, dq = random_state(model, rng)
    snap = model.update(q, dq)
    Mi = snap.M_inv
    fs = snap.frame("tcp")
    Js = [fs.J[:3], fs.J[3:5], snap.frame("elbow").J[2:3]]
    proj = AugmentedProjectors(7, [3, 2, 1], 1e-6)
    proj.update(Js, Mi)
    assert not proj.rank_loss
    for i in range(1, 3):
        Ja = np.vstack(Js[:i])
        Jbar = Mi @ Ja.T @ np.linalg.inv(Ja @ Mi @ Ja.T)  # eq. 2.5 on the augmented Jacobian (2.27)
        np.testing.assert_allclose(proj.N[i], np.eye(7) - Jbar @ Ja, atol=1e-10)
        np.testing.assert_allclose(Ja @ proj.N[i], 0.0, atol=1e-10)
        np.testing.assert_allclose(proj.N[i] @ proj.N[i], proj.N[i], atol=1e-10)


def test_augmented_projectors_report_a_conflict(model: RobotModel, rng: np.random.Generator) -> None:
    q, dq = random_state(model, rng)
    snap = model.update(q, dq)
    J = snap.frame("tcp").J
    proj = AugmentedProjectors(7, [3, 2], 1e-6)
    proj.update([J[:3], J[1:3]], snap.M_inv)  # the second task repeats rows of the first
    assert proj.rank_loss
    assert not proj.keep[1].any()


@pytest.mark.parametrize(
    ("kind", "cls"),
    [
        ("qp_weighted", "WeightedQPSolver"),
        ("qp_strict", "StrictQPSolver"),
        ("ghc", "GHCSolver"),
        ("dcts", "DCTSSolver"),
    ],
)
def test_factory_builds_the_qp_solvers(
    model: RobotModel, rng: np.random.Generator, kind: str, cls: str
) -> None:
    from pydantic import TypeAdapter

    from service.solvers.factory import SolverConfig, build_solver

    cfg = TypeAdapter(SolverConfig).validate_python({"kind": kind, "torque_max": 80.0})
    task = FrameTask("position", "tcp", [0, 1, 2], 7)
    task.ddx = rng.normal(size=3)
    solver = build_solver(cfg, 7, [task], [])
    assert type(solver).__name__ == cls
    q, dq = random_state(model, rng)
    res = solver.solve(model.update(q, dq), 0.0, 1e-3, np.zeros(7))
    assert np.isfinite(res.tau).all() and (np.abs(res.tau) <= 80.0 + 1e-6).all()


def test_primal_infeasibility_verdict_on_a_feasible_degenerate_problem_is_rechecked() -> None:
    # min ½x² - 2x s.t. x <= 1 and x <= 1 + 1e-5 (two nearly parallel rows, lower bounds -inf):
    # feasible, x = 1. ProxSuite 0.8.0's certificate test evaluates the lower bounds with the
    # wrong sign and declares it infeasible; the recheck without the test must solve it.
    for gap in (1e-5, 1e-6):
        qp = DenseQP(1, 0, 2, SETTINGS, "parallel")
        qp.H[:] = 1.0
        qp.g[:] = -2.0
        qp.C[:] = 1.0
        qp.u[:] = [1.0, 1.0 + gap]
        np.testing.assert_allclose(qp.solve(), [1.0], atol=1e-9)
        assert qp.rechecks == qp.false_verdicts  # every recheck of this feasible problem solved it
        print(f"gap {gap}: rechecks {qp.rechecks}, iterations {qp.iterations}")


def test_recheck_keeps_a_certified_infeasible_problem_infeasible() -> None:
    qp = DenseQP(2, 1, 1, SETTINGS, "infeasible")
    qp.H[:] = np.eye(2)
    qp.A[0] = [1.0, 0.0]
    qp.b[0] = 2.0
    qp.C[0] = [1.0, 0.0]
    qp.l[0], qp.u[0] = -1.0, 1.0
    with pytest.raises(SolverError, match="not solved"):
        qp.solve()
    assert qp.false_verdicts == 0


def test_a_stalled_solve_within_the_acceptance_residuals_is_taken() -> None:
    def problem(settings: ProxQPSettings) -> DenseQP:
        qp = DenseQP(3, 0, 3, settings, "stalled")
        qp.H[:] = np.diag([1.0, 100.0, 1e4])
        qp.g[:] = [-5.0, 3.0, -1e3]
        qp.C[:] = np.eye(3)
        qp.l[:] = 0.0
        qp.u[:] = 0.01
        return qp

    loose = problem(ProxQPSettings(max_iter=1, warm_start=False, accept_primal=1e3, accept_dual=1e6))
    x = loose.solve()
    assert loose.inexact == 1
    assert np.isfinite(x).all()
    off = problem(ProxQPSettings(max_iter=1, warm_start=False, accept_primal=0.0, accept_dual=0.0))
    with pytest.raises(SolverError, match="MAX_ITER"):
        off.solve()
    assert off.inexact == 0
    # Converged solves are never counted: the known solution clip(-g/H, 0, 0.01).
    exact = problem(ProxQPSettings())
    np.testing.assert_allclose(exact.solve(), [0.01, 0.0, 0.01], atol=1e-8)
    assert exact.inexact == 0


def test_last_resort_problems_accept_by_default() -> None:
    tight = ProxQPSettings()
    assert DenseQP(2, 0, 0, tight, "plain")._accept_primal == 0.0
    assert DenseQP(2, 0, 0, tight, "last", last_resort=True)._accept_primal == LAST_RESORT_ACCEPT
    off = ProxQPSettings(accept_primal=0.0, accept_dual=0.0)
    assert DenseQP(2, 0, 0, off, "off", last_resort=True)._accept_primal == 0.0
