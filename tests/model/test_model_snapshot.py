"""Snapshot contract: read-only arrays, shared buffers refreshed in place, shapes, lifetimes."""

from __future__ import annotations

import gc

import numpy as np
import pinocchio as pin
import pytest
from model_helpers import ARMS, Arm, States

from service.config.robot import RobotConfig, load_robot_config
from service.errors import ModelError, PhriError, ShapeError
from service.model.robot_model import RobotModel
from service.model.snapshot import ModelSnapshot


def _arrays(snap: ModelSnapshot) -> dict[str, np.ndarray]:
    out = {k: getattr(snap, k) for k in ("q", "dq", "M", "M_inv", "L", "nu", "g")}
    for name, fs in snap.frames.items():
        for k in ("R", "p", "J", "dJdq", "v"):
            out[f"frames[{name}].{k}"] = getattr(fs, k)
    return out


def test_snapshot_arrays_are_read_only(model: RobotModel, states: States) -> None:
    q, dq = states[0]
    snap = model.update(q, dq)
    for key, a in _arrays(snap).items():
        assert not a.flags.writeable, key
        with pytest.raises(ValueError, match="read-only"):
            a[...] = 0.0
        with pytest.raises(ValueError, match="read-only"):
            a.flat[0] = 1.0
    np.testing.assert_allclose(snap.q, q)


def test_same_snapshot_refreshed_in_place(model: RobotModel, states: States) -> None:
    (q0, dq0), (q1, dq1) = states[:2]
    snap = model.update(q0, dq0, t=0.5)
    tcp, M = snap.frame("tcp"), snap.M
    p0 = tcp.p.copy()
    assert model.update(q1, dq1, t=0.501) is snap
    assert snap.t == 0.501
    assert snap.frame("tcp") is tcp and snap.M is M
    assert not np.allclose(tcp.p, p0)
    reference = RobotModel(model.cfg).update(q1, dq1)
    np.testing.assert_allclose(tcp.p, reference.frame("tcp").p, atol=1e-14)
    np.testing.assert_allclose(tcp.J, reference.frame("tcp").J, atol=1e-14)


def test_frame_tracked_later_keeps_earlier_states_valid(
    model: RobotModel, cfg: RobotConfig, states: States
) -> None:
    (q0, dq0), (q1, dq1) = states[:2]
    snap = model.update(q0, dq0)
    flange = snap.frame("flange")
    name = model.model.names[3]  # the frame of joint 3, not tracked yet
    assert model.track_frame(name) == name
    model.update(q1, dq1)
    fresh = RobotModel(cfg, frames=(name,)).update(q1, dq1)
    for key in (name, "flange"):
        np.testing.assert_allclose(snap.frame(key).J, fresh.frame(key).J, atol=1e-14)
        np.testing.assert_allclose(snap.frame(key).dJdq, fresh.frame(key).dJdq, atol=1e-12)
    assert snap.frame("flange") is flange


def test_stacked_frame_arrays_hold_every_tracked_frame(
    model: RobotModel, cfg: RobotConfig, states: States
) -> None:
    """``frame_jacobians[f.block]`` and ``frame_motion[f.block]`` are ``J`` and ``[v; dJdq]`` of
    every tracked frame, also of one tracked after the first update; read-only like the rest."""
    (q0, dq0), (q1, dq1) = states[:2]
    snap = model.update(q0, dq0)
    name = model.model.names[3]
    model.track_frame(name)
    model.update(q1, dq1)
    jac, motion = snap.frame_jacobians, snap.frame_motion
    fresh = RobotModel(cfg, frames=tuple(snap.frames)).update(q1, dq1)
    for key in snap.frames:
        f = snap.frame(key)
        assert f.block >= 0
        np.testing.assert_array_equal(jac[f.block], f.J)
        np.testing.assert_array_equal(motion[f.block], np.concatenate((f.v, f.dJdq)))
        np.testing.assert_allclose(jac[f.block], fresh.frame(key).J, atol=1e-14)
        np.testing.assert_allclose(motion[f.block, 6:], fresh.frame(key).dJdq, atol=1e-12)
        np.testing.assert_allclose(motion[f.block, :6], fresh.frame(key).J @ dq1, atol=1e-12)
    with pytest.raises(ValueError):
        jac[0, 0, 0] = 1.0
    with pytest.raises(ValueError):
        motion[0, 0] = 1.0


def test_coinciding_frames_report_their_own_names(
    model: RobotModel, cfg: RobotConfig, states: States
) -> None:
    q, dq = states[0]
    snap = model.update(q, dq)
    tcp, flange = snap.frame("tcp"), snap.frame("flange")
    assert tcp.name == cfg.frames["tcp"] and flange.name == cfg.frames["flange"]
    m = model.model
    data = m.createData()
    pin.framesForwardKinematics(m, data, q)
    np.testing.assert_allclose(tcp.p, data.oMf[m.getFrameId(tcp.name)].translation, atol=1e-12)


def test_snapshot_outlives_its_model(cfg: RobotConfig, states: States) -> None:
    q, dq = states[0]
    snap = RobotModel(cfg, frames=("elbow",)).update(q, dq)
    gc.collect()
    others = [RobotModel(cfg, frames=("elbow",)) for _ in range(3)]  # reuse any freed memory
    for other in others:
        other.update(-q, dq)
    reference = RobotModel(cfg, frames=("elbow",)).update(q, dq)
    for key, a in _arrays(reference).items():
        np.testing.assert_array_equal(_arrays(snap)[key], a, err_msg=key)


@pytest.mark.parametrize("bad", [np.zeros(6), np.zeros((7, 1)), [0.0] * 7, np.zeros(8)])
def test_update_rejects_wrong_shapes(model: RobotModel, bad: object) -> None:
    good = np.zeros(model.nv)
    with pytest.raises(ShapeError, match=r"expected shape \(7,\)"):
        model.update(bad, good)  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="dq"):
        model.update(good, bad)  # type: ignore[arg-type]


def test_unknown_frames(model: RobotModel) -> None:
    with pytest.raises(ModelError, match="not in"):
        model.track_frame("no_such_frame")
    with pytest.raises(PhriError, match="not tracked"):
        model.snapshot.frame("no_such_frame")


def test_limits_come_from_the_config(model: RobotModel, cfg: RobotConfig) -> None:
    np.testing.assert_array_equal(model.q_min, cfg.limits.position_min)
    np.testing.assert_array_equal(model.q_max, cfg.limits.position_max)
    np.testing.assert_array_equal(model.dq_max, cfg.limits.velocity_max)
    np.testing.assert_array_equal(model.tau_max, cfg.limits.torque_max)
    assert np.all(model.q_min < model.q_max)


def test_the_arm_is_chosen_by_config() -> None:
    """Both arms load through the same path and differ where their published data differ."""
    models = {a.name: RobotModel(load_robot_config(a.yaml)) for a in ARMS}
    assert {m.cfg.name for m in models.values()} == {"iiwa14", "panda"}
    masses = {k: sum(i.mass for i in m.model.inertias) for k, m in models.items()}
    assert masses["panda"] < masses["iiwa14"]
    np.testing.assert_array_equal(models["panda"].tau_max, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_array_equal(models["iiwa14"].tau_max, [320, 320, 176, 176, 110, 40, 40])
    panda = models["panda"].cfg.limits
    assert panda.acceleration_max is not None and panda.acceleration_max[1] == 7.5
    assert panda.position_max[3] < 0  # the Panda's elbow only bends one way


def test_arm_fixture_covers_every_arm(arm: Arm) -> None:
    assert arm in ARMS
