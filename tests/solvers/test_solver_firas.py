"""FIRAS (eq. 3.1-3.6) and variable-gain FIRAS (eq. 3.7-3.10) against the printed formulas."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest
from solver_doubles import FrameTask, JointDamping, JointPosture

from service.model.robot_model import RobotModel
from service.solvers.augmented import AugmentedProjectorSolver
from service.solvers.firas import FirasConfig, FirasSolver, firas_gamma, variable_eta

ZERO = np.zeros(7)
RHO0 = 0.2
ETA = 0.05
RT0 = 0.7  # damping-zone threshold in ρ̃ = ρ + ρ₀


def config(model: RobotModel, **kw: Any) -> FirasConfig:
    base: dict[str, Any] = dict(
        position_min=model.q_min.tolist(),
        position_max=model.q_max.tolist(),
        critical_distance=RHO0,
        eta=ETA,
    )
    base.update(kw)
    return FirasConfig(**base)


def test_firas_function_is_eq_3_2_and_grows_towards_the_limit() -> None:
    rhos = np.linspace(0.01, 0.3, 59)
    vals = [firas_gamma(r, RHO0, ETA) for r in rhos]
    for r, v in zip(rhos, vals, strict=True):
        printed = ETA * (1 / r - 1 / RHO0) * (1 / r**2) if r <= RHO0 else 0.0
        assert v == pytest.approx(printed, rel=1e-14, abs=1e-14)
    inside = [v for r, v in zip(rhos, vals, strict=True) if r <= RHO0]
    assert all(a > b for a, b in itertools.pairwise(inside))  # decreasing in ρ
    assert firas_gamma(RHO0, RHO0, ETA) == 0.0  # continuous at the zone boundary
    assert firas_gamma(0.01, RHO0, ETA) > 100 * firas_gamma(0.1, RHO0, ETA)


def test_critical_zone_torque_and_joint_acceleration(model: RobotModel, rng: np.random.Generator) -> None:
    """Joints 2 (lower) and 4 (upper) in the critical zone: f from eq. 3.2/3.3 and the limited
    joints accelerate as Λ_lim⁻¹ f (eq. 3.5-3.6) whatever the tasks ask (checked with ABA)."""
    task = FrameTask("tcp", "tcp", [0, 1, 2], 7)
    task.ddx = np.array([2.0, -1.0, 0.5])
    solver = FirasSolver(7, [task, JointDamping(7)], config=config(model))
    q = np.array([0.3, model.q_min[1] + 0.05, 0.2, model.q_max[3] - 0.12, 0.1, 0.7, 0.0])
    dq = np.array([0.1, -0.2, 0.0, 0.3, 0.0, 0.0, 0.1])
    snap = model.update(q, dq)
    tau_ext = rng.normal(0, 2.0, 7)
    res = solver.solve(snap, 0.0, 1e-3, tau_ext)
    rho_lo, rho_hi = 0.05, 0.12
    f_lo = ETA * (1 / rho_lo - 1 / RHO0) / rho_lo**2
    f_hi = -ETA * (1 / rho_hi - 1 / RHO0) / rho_hi**2
    expected = np.zeros(7)
    expected[1], expected[3] = f_lo, f_hi
    np.testing.assert_allclose(solver.f_firas, expected, rtol=1e-10, atol=1e-12)
    assert solver.zone.tolist() == [0, 1, 0, 1, 0, 0, 0]
    ddq = model.forward_dynamics(q, dq, res.tau + tau_ext)
    np.testing.assert_allclose(res.ddq, ddq, atol=1e-8)
    S = [1, 3]
    Mi = snap.M_inv
    ext = (Mi @ tau_ext)[S]
    np.testing.assert_allclose(ddq[S] - ext, Mi[np.ix_(S, S)] @ expected[S], atol=1e-8)
    # Equivalent to the thesis's τ = τ_lim + N_lim τ_stack with τ_lim = J_limᵀ (f + μ_lim).
    inner = AugmentedProjectorSolver(7, [task, JointDamping(7)])
    tau_stack = inner.solve(snap, 0.0, 1e-3, tau_ext).tau - snap.g
    Jl = np.eye(7)[S]
    Lam = np.linalg.inv(Jl @ Mi @ Jl.T)
    mu = Lam @ Jl @ Mi @ snap.nu
    N = np.eye(7) - Jl.T @ Lam @ Jl @ Mi
    np.testing.assert_allclose(
        res.tau, Jl.T @ (expected[S] + mu) + N @ tau_stack + snap.g, rtol=1e-9, atol=1e-9
    )


def test_outside_the_zones_the_hierarchy_torque_is_unchanged(model: RobotModel) -> None:
    task = FrameTask("tcp", "tcp", [0, 1, 2], 7)
    solver = FirasSolver(7, [task, JointDamping(7)], config=config(model))
    inner = AugmentedProjectorSolver(7, [task, JointDamping(7)])
    q = np.array([0.3, 0.5, 0.2, -1.0, 0.1, 0.7, 0.0])
    snap = model.update(q, np.full(7, 0.3))
    np.testing.assert_allclose(
        solver.solve(snap, 0.0, 1e-3, ZERO).tau, inner.solve(snap, 0.0, 1e-3, ZERO).tau, atol=1e-12
    )
    assert not solver.zone.any()


def test_variable_gain_in_the_damping_zone_is_eq_3_10(model: RobotModel) -> None:
    cfg = config(model, variable_gain=True, damping_distance=RT0)
    solver = FirasSolver(7, [JointDamping(7)], config=cfg)
    rho = 0.35  # ρ₀ < ρ and ρ̃ = ρ + ρ₀ = 0.55 < ρ̃₀: damping zone
    q = np.array([0.0, 0.5, 0.0, model.q_max[3] - rho, 0.0, 0.7, 0.0])
    dq = np.zeros(7)
    dq[3] = 0.8  # towards the upper limit: ρ̇ = -0.8
    snap = model.update(q, dq)
    solver.solve(snap, 0.0, 1e-3, ZERO)
    Lj = 1.0 / snap.M_inv[3, 3]  # eq. 2.6 with J = e₄ᵀ
    eta = Lj * 0.8**2 / (1 / rho - 1 / RHO0) ** 2  # eq. 3.10 as printed
    rt = rho + RHO0  # ρ̃ = q̄ + ρ₀ - q
    gamma = -eta * (1 / rt - 1 / RT0) / rt**2  # eq. 3.3 in ρ̃ with ρ̃₀
    assert solver.zone[3] == 2
    assert solver.eta_var[3] == pytest.approx(eta, rel=1e-12)
    assert solver.f_firas[3] == pytest.approx(gamma, rel=1e-12)
    assert variable_eta(Lj, -0.8, rho, RHO0) == pytest.approx(eta, rel=1e-14)
    # Moving away from the limit: the damping zone is inactive.
    dq[3] = -0.8
    solver.solve(model.update(q, dq), 0.0, 1e-3, ZERO)
    assert solver.zone[3] == 0 and solver.f_firas[3] == 0.0
    # Outside the damping zone (ρ̃ > ρ̃₀): inactive.
    q[3] = model.q_max[3] - 0.6
    dq[3] = 0.8
    solver.solve(model.update(q, dq), 0.0, 1e-3, ZERO)
    assert solver.zone[3] == 0
    # The gain grows without bound as the joint nears the critical zone with speed left.
    assert variable_eta(Lj, 0.8, RHO0 + 1e-3, RHO0) > 1e3 * variable_eta(Lj, 0.8, 0.4, RHO0)


def test_variable_gain_reduces_penetration_of_the_critical_zone(model: RobotModel) -> None:
    """A posture beyond joint 4's limit pulls the joint in; the damping zone slows it first."""
    q0 = np.array([0.0, 0.5, 0.0, model.q_max[3] - 0.8, 0.0, 0.6, 0.0])
    target = q0.copy()
    target[3] = model.q_max[3] + 0.3
    depth = {}
    for variable in (False, True):
        kw = dict(variable_gain=True, damping_distance=RT0) if variable else {}
        posture = JointPosture(7, target, K=30.0, D=6.0)
        solver = FirasSolver(7, [posture], config=config(model, **kw))
        q, dq = q0.copy(), np.zeros(7)
        closest = np.inf
        for _ in range(1500):
            snap = model.update(q, dq)
            tau = solver.solve(snap, 0.0, 1e-3, ZERO).tau
            dq = dq + 1e-3 * model.forward_dynamics(q, dq, tau)
            q = q + 1e-3 * dq
            closest = min(closest, model.q_max[3] - q[3])
        depth[variable] = closest
    assert depth[False] > 0.0 and depth[True] > 0.0  # the limit is never reached
    assert depth[True] > depth[False]


def test_config_validation(model: RobotModel) -> None:
    with pytest.raises(ValueError, match="damping_distance"):
        config(model, variable_gain=True)
    with pytest.raises(ValueError, match="2 \\* critical_distance"):
        config(model, variable_gain=True, damping_distance=0.3)
    cfg = FirasConfig(
        position_min={"deg": [-170] * 7},
        position_max={"deg": [170] * 7},
        critical_distance={"deg": 10},
        eta=[0.1] * 7,
    )
    assert cfg.critical_distance == pytest.approx(np.radians(10))
    with pytest.raises(ValueError, match="position_max"):
        FirasConfig(position_min=[0.0] * 7, position_max=[1.0] * 6, critical_distance=0.1, eta=0.1)
