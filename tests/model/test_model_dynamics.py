"""Joint-space dynamics of the snapshot against pinocchio's CRBA, RNEA, ABA and the potential energy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml
from model_helpers import ARMS, States

from service.config.robot import load_robot_config
from service.model.robot_model import RobotModel


def _crba(model: RobotModel, q: np.ndarray) -> np.ndarray:
    data = model.model.createData()
    M = np.asarray(pin.crba(model.model, data, q))
    full: np.ndarray = np.triu(M) + np.triu(M, 1).T
    return full


def test_mass_matrix_symmetric_and_equal_to_crba(model: RobotModel, states: States) -> None:
    for q, dq in states:
        snap = model.update(q, dq)
        np.testing.assert_array_equal(snap.M, snap.M.T)
        np.testing.assert_allclose(snap.M, _crba(model, q), rtol=0, atol=1e-12)


def test_inverse_and_cholesky_factor(model: RobotModel, states: States) -> None:
    eye = np.eye(model.nv)
    for q, dq in states:
        snap = model.update(q, dq)
        np.testing.assert_allclose(snap.M_inv @ snap.M, eye, atol=1e-9)
        np.testing.assert_allclose(snap.M_inv, snap.M_inv.T, atol=1e-9)
        np.testing.assert_allclose(snap.L @ snap.L.T, snap.M, atol=1e-12)
        np.testing.assert_array_equal(snap.L, np.tril(snap.L))
        assert np.all(np.diag(snap.L) > 0)


def test_cholesky_factor_follows_the_state(model: RobotModel, states: States) -> None:
    """L is computed on first read after each update, never left from the previous state."""
    (q0, dq0), (q1, dq1) = states[:2]
    L0 = model.update(q0, dq0).L.copy()
    snap = model.update(q1, dq1)
    assert not np.allclose(snap.L, L0)
    np.testing.assert_allclose(snap.L @ snap.L.T, _crba(model, q1), atol=1e-12)


def test_nu_plus_g_is_rnea_at_zero_acceleration(model: RobotModel, states: States) -> None:
    data = model.model.createData()
    zero = np.zeros(model.nv)
    for q, dq in states:
        snap = model.update(q, dq)
        np.testing.assert_allclose(snap.nu + snap.g, pin.rnea(model.model, data, q, dq, zero), atol=1e-10)
        np.testing.assert_allclose(snap.g, pin.computeGeneralizedGravity(model.model, data, q), atol=1e-10)


def test_equation_of_motion_against_rnea_and_aba(model: RobotModel, states: States) -> None:
    """M q̈ + ν + g from the snapshot equals RNEA(q, q̇, q̈); ABA maps that torque back to q̈."""
    rng = np.random.default_rng(7)
    data = model.model.createData()
    for q, dq in states:
        ddq = rng.uniform(-5.0, 5.0, model.nv)
        snap = model.update(q, dq)
        tau = snap.M @ ddq + snap.nu + snap.g
        np.testing.assert_allclose(tau, pin.rnea(model.model, data, q, dq, ddq), atol=1e-9)
        np.testing.assert_allclose(tau, model.inverse_dynamics(q, dq, ddq), atol=1e-9)
        np.testing.assert_allclose(model.forward_dynamics(q, dq, tau), ddq, atol=1e-8)
        np.testing.assert_allclose(snap.M_inv @ (tau - snap.nu - snap.g), ddq, atol=1e-8)


def test_gravity_is_gradient_of_potential_energy(model: RobotModel, states: States) -> None:
    data = model.model.createData()
    h = 1e-6

    def potential(q: np.ndarray) -> float:
        return float(pin.computePotentialEnergy(model.model, data, q))

    for q, dq in states:
        snap = model.update(q, dq)
        grad = np.array([
            (potential(q + h * e) - potential(q - h * e)) / (2 * h) for e in np.eye(model.nv)
        ])
        np.testing.assert_allclose(snap.g, grad, atol=1e-6)


def test_coriolis_is_quadratic_in_velocity(model: RobotModel, states: States) -> None:
    """ν(q, s q̇) = s² ν(q, q̇) and ν(q, 0) = 0."""
    for q, dq in states[:5]:
        nu = model.update(q, dq).nu.copy()
        np.testing.assert_allclose(model.update(q, 2.0 * dq).nu, 4.0 * nu, atol=1e-9)
        np.testing.assert_allclose(model.update(q, np.zeros(model.nv)).nu, 0.0, atol=1e-12)


def test_kinetic_energy_matches_pinocchio(model: RobotModel, states: States) -> None:
    data = model.model.createData()
    for q, dq in states[:5]:
        snap = model.update(q, dq)
        assert abs(snap.kinetic_energy() - pin.computeKineticEnergy(model.model, data, q, dq)) < 1e-10


def test_config_joint_subset_locks_the_rest(tmp_path: Path) -> None:
    """``joints:`` naming six of seven joints gives a 6-DOF model: the full one with joint 7 at 0."""
    full_yaml = ARMS[0].yaml
    data = yaml.safe_load(full_yaml.read_text(encoding="utf-8"))
    data["urdf"] = str(full_yaml.parent / data["urdf"])
    data["joints"] = [f"iiwa_joint_{i}" for i in range(1, 7)]
    for key in ("position_min", "position_max", "velocity_max"):
        data["limits"][key] = {"deg": data["limits"][key]["deg"][:6]}
    data["limits"]["torque_max"] = data["limits"]["torque_max"][:6]
    path = tmp_path / "iiwa6.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    reduced = RobotModel(load_robot_config(path), frames=("elbow",))
    full = RobotModel(load_robot_config(full_yaml), frames=("elbow",))
    assert reduced.nv == 6
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, dq = rng.uniform(-1.0, 1.0, 6), rng.uniform(-1.0, 1.0, 6)
        r = reduced.update(q, dq)
        f = full.update(np.append(q, 0.0), np.append(dq, 0.0))
        np.testing.assert_allclose(r.M, f.M[:6, :6], atol=1e-12)
        np.testing.assert_allclose(r.g, f.g[:6], atol=1e-12)
        np.testing.assert_allclose(r.nu, f.nu[:6], atol=1e-12)
        np.testing.assert_allclose(r.frame("tcp").p, f.frame("tcp").p, atol=1e-12)
        np.testing.assert_allclose(r.frame("tcp").J, f.frame("tcp").J[:, :6], atol=1e-12)
        np.testing.assert_allclose(r.frame("tcp").dJdq, f.frame("tcp").dJdq, atol=1e-12)
