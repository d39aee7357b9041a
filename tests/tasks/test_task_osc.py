"""A single task on a perfect model: the task law is realised exactly by the dynamics.

The solver here is the minimal textbook one, independent of the project's solvers:
OSC: ``q̈ = J⁺_M (ẍ_cmd - J̇q̇)`` with ``J⁺_M = M⁻¹Jᵀ Λ``, ``τ`` by RNEA, ABA gives ``q̈`` back;
IWIS: ``τ = Jᵀ f + ν + g`` with ``f = Λ(ẍ_d - J̇q̇) + K e + D ė`` (eq. 2.14 without null space).
"""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import TypeAdapter
from task_helpers import random_state

from service.model.robot_model import RobotModel
from service.tasks.base import ImpedanceKind
from service.tasks.factory import TaskConfig, build_task
from service.tasks.impedance import double_diagonalization_damping

ADAPTER: TypeAdapter[TaskConfig] = TypeAdapter(TaskConfig)

CONFIGS = [
    {
        "kind": "cartesian_position",
        "frame": "tcp",
        "stiffness": 800,
        "reference": {"kind": "circle", "radius": 0.2, "plane": "yz", "angular_speed": 2.0},
    },
    {"kind": "cartesian_position", "frame": "elbow", "coordinates": ["x", "z"], "stiffness": 50},
    {"kind": "orientation", "frame": "tcp", "axes": ["x", "y"], "rpy": {"deg": [180, 0, 0]}},
    {"kind": "joint_posture", "target": [0.1, 0.2, 0.3, -1.0, 0.0, 0.5, 0.0]},
]


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: f"{c['kind']}")
def test_osc_task_realised_exactly(model: RobotModel, cfg: dict[str, object]) -> None:
    task = build_task(ADAPTER.validate_python(cfg), model)
    rng = np.random.default_rng(20)
    worst = 0.0
    for i in range(5):
        q, dq = random_state(model, rng)
        snap = model.update(q, dq, t=0.1 * i)
        if i == 0:
            task.reset(snap, 0.0)
        terms = task.compute(snap, 0.1 * i)
        J, dJdq, ddx = terms.J.copy(), terms.dJdq.copy(), terms.ddx.copy()
        Mi = snap.M_inv.copy()
        Lam = np.linalg.inv(J @ Mi @ J.T)
        ddq = Mi @ J.T @ Lam @ (ddx - dJdq)
        tau = model.inverse_dynamics(q, dq, ddq)
        ddq_sim = model.forward_dynamics(q, dq, tau)
        worst = max(worst, float(np.abs(J @ ddq_sim + dJdq - ddx).max()))
    print(f"OSC {cfg['kind']}: max |J q̈ + J̇q̇ - ẍ_cmd| = {worst:.2e}")
    assert worst < 1e-8


@pytest.mark.parametrize("xi", [0.3, 0.8])
def test_iwis_task_yields_the_designed_impedance(model: RobotModel, xi: float) -> None:
    cfg = {
        "kind": "cartesian_position",
        "impedance": "iwis",
        "stiffness": [500, 1500, 3000],
        "damping_ratio": xi,
        "reference": {"kind": "circle", "radius": 0.1, "plane": "xy", "angular_speed": 1.0},
    }
    task = build_task(ADAPTER.validate_python(cfg), model)
    assert task.kind is ImpedanceKind.IWIS
    rng = np.random.default_rng(21)
    q, dq = random_state(model, rng)
    snap = model.update(q, dq)
    task.reset(snap, 0.0)
    snap = model.update(q + 0.05, dq, t=0.3)
    terms = task.compute(snap, 0.3)
    J, dJdq = terms.J.copy(), terms.dJdq.copy()
    e, de, K = terms.error.copy(), terms.derror.copy(), terms.stiffness.copy()
    np.testing.assert_allclose(terms.damping, xi)
    Lam: np.ndarray = np.linalg.inv(J @ snap.M_inv @ J.T)
    D = double_diagonalization_damping(Lam, K, terms.damping)
    f = Lam @ (terms.ddx - dJdq) + K * e + D @ de
    tau = J.T @ f + snap.nu + snap.g
    ddq = model.forward_dynamics(q + 0.05, dq, tau)
    # ë = ẍ_d - ẍ must satisfy Λ ë + D ė + K e = 0.
    dde = terms.ddx - (J @ ddq + dJdq)
    residual = Lam @ dde + D @ de + K * e
    scale = float(np.abs(K * e).max() + np.abs(D @ de).max())
    print(f"IWIS ξ={xi}: |Λë + Dė + Ke| / scale = {np.abs(residual).max() / scale:.2e}")
    assert np.abs(residual).max() < 1e-9 * scale
