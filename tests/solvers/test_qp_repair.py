"""Repair of conflicting constraint boxes (`service.solvers.qp_repair`) in every QP solver.

Known solutions: two soft rows on the same joint acceleration that ask for ``q̈₀ >= 1`` and
``q̈₀ <= -1`` are violated least (sum of squares) at ``q̈₀ = 0``, each by 1; a hard row
``q̈₀ <= -1`` against a soft ``q̈₀ >= 1`` keeps ``q̈₀ <= -1`` and the soft row gives by 2. The
accelerations are checked on pinocchio's ABA of the returned torque.
"""

from __future__ import annotations

import numpy as np
import pytest
from solver_doubles import FixedBox, random_state
from test_qp_reference import set_commands, stack

from service.errors import ConfigError, SolverError
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray, ModelSnapshot
from service.solvers.dcts import DCTSConfig, DCTSSolver
from service.solvers.ghc import GHCConfig, GHCSolver
from service.solvers.qp_common import QPSolverBase
from service.solvers.qp_strict import StrictQPConfig, StrictQPSolver
from service.solvers.qp_weighted import WeightedQPConfig, WeightedQPSolver

DT = 1e-3
ZERO = np.zeros(7)
KINDS = {
    "qp_weighted": (WeightedQPSolver, WeightedQPConfig),
    "qp_strict": (StrictQPSolver, StrictQPConfig),
    "ghc": (GHCSolver, GHCConfig),
    "dcts": (DCTSSolver, DCTSConfig),
}


def aba(model: RobotModel, snap: ModelSnapshot, tau: FloatArray) -> FloatArray:
    return model.forward_dynamics(np.array(snap.q), np.array(snap.dq), tau)


def build(kind: str, constraints: list[FixedBox], **config: object) -> QPSolverBase:
    cls, cfg = KINDS[kind]
    tasks = stack(2)
    set_commands(tasks, np.random.default_rng(3))
    solver: QPSolverBase = cls(7, tasks, constraints, config=cfg.model_validate(config))  # type: ignore[attr-defined]
    return solver


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_conflicting_soft_rows_give_way_least(model: RobotModel, rng: np.random.Generator, kind: str) -> None:
    e0 = np.eye(7)[[0]]
    up = FixedBox("up", e0, [1.0], [np.inf])
    down = FixedBox("down", e0, [-np.inf], [-1.0])
    solver = build(kind, [up, down], torque_max=300.0)
    rep = solver.repair
    assert rep is not None
    for _ in range(3):
        q, dq = random_state(model, rng)
        snap = model.update(q, dq)
        res = solver.solve(snap, 0.0, DT, ZERO)
        ddq = aba(model, snap, res.tau)
        # Least squares of the two violations: q̈₀ = 0, each row violated by 1 (the widened
        # boxes leave margin_ratio = 5 % of that).
        np.testing.assert_allclose(rep.violation, [1.0, 1.0], atol=1e-6)
        assert abs(ddq[0]) <= 0.05 + 1e-5
        assert (np.abs(res.tau) <= 300.0 + 1e-6).all()
        assert any("constraint rows conflict" in e for e in res.diag.events)
        assert solver.repairing
    # Once the rows agree again the boxes are the constraints' own.
    down.hi = np.array([2.0])
    snap = model.update(*random_state(model, rng))
    res = solver.solve(snap, 0.0, DT, ZERO)
    assert not solver.repairing
    assert 1.0 - 1e-6 <= aba(model, snap, res.tau)[0] <= 2.0 + 1e-6
    assert not any("conflict" in e for e in res.diag.events)


@pytest.mark.parametrize("kind", ["qp_strict", "dcts"])
def test_hard_rows_hold_and_soft_rows_give(model: RobotModel, rng: np.random.Generator, kind: str) -> None:
    e0 = np.eye(7)[[0]]
    hard = FixedBox("hard", e0, [-np.inf], [-1.0])
    soft = FixedBox("soft", e0, [1.0], [np.inf])
    solver = build(kind, [hard, soft], torque_max=300.0, repair={"hard_constraints": ["hard"]})
    assert solver.repair is not None
    q, dq = random_state(model, rng)
    snap = model.update(q, dq)
    res = solver.solve(snap, 0.0, DT, ZERO)
    assert aba(model, snap, res.tau)[0] <= -1.0 + 1e-6
    np.testing.assert_allclose(solver.repair.violation, [0.0, 2.0], atol=1e-6)
    np.testing.assert_array_equal(solver.repair.widened, [False, True])


def test_conflicting_hard_rows_raise(model: RobotModel, rng: np.random.Generator) -> None:
    e0 = np.eye(7)[[0]]
    a = FixedBox("a", e0, [-np.inf], [-1.0])
    b = FixedBox("b", e0, [1.0], [np.inf])
    solver = build("qp_strict", [a, b], repair={"hard_constraints": ["a", "b"]})
    snap = model.update(*random_state(model, rng))
    with pytest.raises(SolverError, match="hard rows conflict"):
        solver.solve(snap, 0.0, DT, ZERO)
    off = build(
        "qp_strict",
        [FixedBox("a", e0, [-np.inf], [-1.0]), FixedBox("b", e0, [1.0], [np.inf])],
        repair={"enabled": False},
    )
    with pytest.raises(SolverError, match="not solved"):
        off.solve(snap, 0.0, DT, ZERO)


def test_unknown_hard_constraint_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="hard_constraints"):
        build("ghc", [FixedBox("a", np.eye(7)[[0]], [0.0], [1.0])], repair={"hard_constraints": ["b"]})


def test_joint_limits_are_hard_by_default(model: RobotModel) -> None:
    from service.constraints.joint_limits import JointLimitsConfig

    jl = JointLimitsConfig(kind="joint_limits").build(model)
    wall = FixedBox("wall", np.eye(7)[[0]], [0.0], [1.0])
    solver = build("qp_strict", [jl, wall])  # type: ignore[list-item]
    assert solver.repair is not None
    np.testing.assert_array_equal(solver.repair.hard, [True] * 7 + [False])
