"""The constraint stack gives every constraint's own rows (walls grouped on a frame included)."""

from __future__ import annotations

import math

import numpy as np
from constraint_helpers import DT, random_state

from service.constraints.base import Constraint
from service.constraints.cartesian_wall import CartesianWallConstraint
from service.constraints.joint_limits import JointLimitConstraint
from service.constraints.shaping import make_limits
from service.constraints.stack import ConstraintStack
from service.model.robot_model import RobotModel


def _constraints(model: RobotModel) -> list[Constraint]:
    n = model.nv
    lim = make_limits(
        n, c_min=np.asarray(model.q_min) + 0.1, c_max=np.asarray(model.q_max) - 0.1,
        v_min=-1.0, v_max=1.0, a_min=-10.0, a_max=10.0,
    )

    def wall(frame: str, normal: list[float], name: str, point: list[float] | None = None,
             c_min: float = -math.inf, c_max: float = math.inf) -> CartesianWallConstraint:
        return CartesianWallConstraint(
            n, frame, np.array(normal),
            make_limits(1, c_min=c_min, c_max=c_max, v_min=-1.0, v_max=1.0, a_min=-2.0, a_max=2.0),
            point=None if point is None else np.array(point), name=name,
        )

    return [
        JointLimitConstraint(n, lim),
        wall("tcp", [0.0, 0.0, 1.0], "floor", c_min=0.3),
        wall("tcp", [0.0, 1.0, 0.0], "side", c_max=0.2),
        wall("tcp", [0.6, 0.0, 0.8], "slant", c_min=-0.5, c_max=0.9),
        wall("elbow", [1.0, 0.0, 0.0], "elbow_x", c_min=-0.4, c_max=0.4),
        wall("tcp", [0.0, 0.0, 1.0], "tip", point=[0.0, 0.05, 0.1], c_min=0.25),
        wall("tcp", [1.0, 0.0, 0.0], "front", c_max=0.8),
    ]


def test_stack_rows_equal_each_constraints_own_rows(model: RobotModel) -> None:
    rng = np.random.default_rng(3)
    stacked = _constraints(model)
    alone = _constraints(model)
    stack = ConstraintStack(stacked, model.nv)
    # The three consecutive origin walls on the tcp form one group; the others stay single.
    assert [[w.name for w in g.walls] for g in stack._groups] == [["floor", "side", "slant"]]
    for _ in range(20):
        q, dq = random_state(model, rng, speed=1.5)
        snap = model.update(q, dq)
        stack.compute(snap, DT)
        s = 0
        for con in alone:
            r = con.compute(snap, DT)
            e = s + con.dim
            np.testing.assert_allclose(stack.J[s:e], r.J, rtol=0, atol=1e-14)
            np.testing.assert_allclose(stack.dJdq[s:e], r.dJdq, rtol=0, atol=1e-12)
            np.testing.assert_allclose(stack.c[s:e], r.c, rtol=0, atol=1e-14)
            np.testing.assert_allclose(stack.dc[s:e], r.dc, rtol=0, atol=1e-14)
            np.testing.assert_allclose(stack.lo[s:e], r.ddc_min, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(stack.hi[s:e], r.ddc_max, rtol=1e-12, atol=1e-9)
            s = e


def test_grouped_wall_rows_match_finite_differences(model: RobotModel) -> None:
    rng = np.random.default_rng(4)
    stack = ConstraintStack(_constraints(model), model.nv)
    rows = slice(model.nv, model.nv + 3)  # the group
    q, dq = random_state(model, rng)
    snap = model.update(q, dq)
    stack.compute(snap, DT)
    J, c, dJdq = stack.J[rows].copy(), stack.c[rows].copy(), stack.dJdq[rows].copy()
    h = 1e-6
    fd = np.zeros_like(J)
    for i in range(model.nv):
        dqi = np.zeros(model.nv)
        dqi[i] = h
        stack.compute(model.update(q + dqi, dq), DT)
        cp = stack.c[rows].copy()
        stack.compute(model.update(q - dqi, dq), DT)
        fd[:, i] = (cp - stack.c[rows]) / (2 * h)
    np.testing.assert_allclose(J, fd, atol=1e-7)
    # J̇ q̇ = d/dt (J q̇) along q(t) = q + t q̇ (q̈ = 0).
    stack.compute(model.update(q + h * dq, dq), DT)
    Jp = stack.J[rows].copy()
    stack.compute(model.update(q - h * dq, dq), DT)
    np.testing.assert_allclose(dJdq, (Jp - stack.J[rows]) @ dq / (2 * h), atol=1e-6)
    assert np.isfinite(c).all()
