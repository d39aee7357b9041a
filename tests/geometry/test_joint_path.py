"""The geometry process's joint-state path (one forward-kinematics call per robot) against
independent solutions: pinocchio's per-joint values, the analytic capsule-capsule distance, the
snapshot path's rows, and finite differences of the obstacle point."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from test_distance import check_capsules, iiwa, random_q, scene_of, world_segments

from geometry.kinematics import LinkKinematics
from service.config.robot import RobotConfig
from service.errors import PhriError
from service.model.robot_model import RobotModel

R2 = pin.rpy.rpyToMatrix(0.2, -0.1, 0.4)
P2 = np.array([0.1, 0.35, 0.05])
R1 = pin.rpy.rpyToMatrix(0.0, 0.1, -0.3)
P1 = np.array([0.0, -0.05, 0.02])


def two(**kw: Any) -> Any:
    return scene_of([iiwa("r1", base_position=P1.tolist(), base_rpy=[0.0, 0.1, -0.3], self_collision=True,
                          self_adjacent=2),
                     iiwa("r2", base_position=P2.tolist(), base_rpy=[0.2, -0.1, 0.4], avoid=[])],
                    [{"kind": "sphere", "name": "head", "center": [0.4, 0.2, 0.6], "radius": 0.1},
                     {"kind": "box", "name": "table", "center": [0.3, 0.2, -0.05], "size": [1.0, 1.2, 0.1]}],
                    **kw)


def test_link_kinematics_views_are_pinocchio_values(iiwa_cfg: RobotConfig) -> None:
    model = RobotModel(iiwa_cfg).model
    kin = LinkKinematics(model, R2, P2)
    data = model.createData()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, dq = rng.uniform(-2.0, 2.0, 7), rng.standard_normal(7)
        kin.update(q, dq)
        pin.forwardKinematics(model, data, q, dq)
        for j in range(1, model.njoints):
            np.testing.assert_allclose(kin.R[j], R2 @ data.oMi[j].rotation, atol=1e-14)
            np.testing.assert_allclose(kin.p[j], P2 + R2 @ data.oMi[j].translation, atol=1e-14)
            np.testing.assert_allclose(kin.v_local[j], data.v[j].vector, atol=1e-14)
    assert not kin.R.flags.writeable and not kin.v_local.flags.writeable
    with pytest.raises(PhriError, match="expected shape"):
        kin.update(np.zeros(6), np.zeros(7))


@pytest.mark.parametrize("narrow", ["fcl", "batch"])
def test_joint_path_matches_segment_segment_and_the_snapshot_path(iiwa_cfg: RobotConfig, narrow: str) -> None:
    joints, snaps = two(cutoff=0.3, narrow_phase=narrow), two(cutoff=0.3, broad_phase=False)
    m1 = RobotModel(iiwa_cfg, frames=snaps.frames("r1"))
    m2 = RobotModel(iiwa_cfg, frames=snaps.frames("r2"))
    joints.attach_model("r1", m1.model)
    joints.attach_model("r2", m2.model)
    names = joints.pair_names("r1")
    rows_j, rows_s = np.zeros((len(names), 12)), np.zeros((len(names), 12))
    rng = np.random.default_rng(4)
    capsule_rows = valid = 0
    for k in range(30):
        q1, q2 = random_q(m1, rng), random_q(m2, rng)
        dq1, dq2 = rng.standard_normal(7), rng.standard_normal(7)
        joints.set_joint_state("r1", q1, dq1, 0.01 * k)
        joints.set_joint_state("r2", q2, dq2, 0.01 * k - 0.002)
        joints.compute()
        snaps.update({"r1": m1.update(q1, dq1, 0.01 * k), "r2": m2.update(q2, dq2, 0.01 * k - 0.002)})
        joints.write_rows("r1", rows_j)
        snaps.write_rows("r1", rows_s)
        # the same rows in range, the same values (points in r1's base frame, r2's point velocity)
        np.testing.assert_allclose(rows_j, rows_s, atol=1e-9)
        valid += int(rows_j[:, 0].sum())
        seg1 = world_segments(m1, q1, R1, P1)
        seg2 = world_segments(m2, q2, R2, P2)
        for name, cp in zip(names, joints.critical_points("r1"), strict=True):
            body, obstacle = name.split("/")
            if cp is None or "." not in obstacle:
                continue
            robot, cap = obstacle.split(".")
            # critical points are in r1's base frame; the reference segments in the cell frame
            check_capsules(P1 + R1 @ cp.robot_point, P1 + R1 @ cp.obstacle_point, cp.distance, seg1[body],
                           (seg2 if robot == "r2" else seg1)[cap])
            capsule_rows += 1
    assert capsule_rows > 100 and valid > capsule_rows  # obstacle rows (sphere, box) too


def test_joint_path_obstacle_velocity_matches_finite_differences(iiwa_cfg: RobotConfig) -> None:
    scene = two(cutoff=math.inf)
    model = RobotModel(iiwa_cfg).model
    scene.attach_model("r1", model)
    scene.attach_model("r2", model)
    probe = model.createData()
    names = scene.pair_names("r1")
    rng = np.random.default_rng(5)
    h = 1e-6
    checked = 0
    for _ in range(4):
        q1, q2, dq2 = rng.uniform(-1.0, 1.0, 7), rng.uniform(-1.0, 1.0, 7), rng.uniform(-1.0, 1.0, 7)
        scene.set_joint_state("r1", q1, np.zeros(7), 0.0)
        scene.set_joint_state("r2", q2, dq2, 0.0)
        scene.compute()
        points = scene.critical_points("r1")
        for k in range(len(names)):
            link = names[k].split("/")[1]
            cp = points[k]
            if cp is None or not link.startswith("r2."):
                continue
            fid = model.getFrameId(link.split(".")[1])
            pin.framesForwardKinematics(model, probe, q2)
            # the obstacle point as a point fixed on r2's link (r1 base -> cell -> r2 base -> link)
            x_link = probe.oMf[fid].actInv(R2.T @ (P1 + R1 @ cp.obstacle_point - P2))

            def at(q: Any, x_link: Any = x_link, fid: int = fid) -> Any:
                pin.framesForwardKinematics(model, probe, q)
                return R1.T @ (P2 + R2 @ probe.oMf[fid].act(x_link) - P1)

            fd = (at(q2 + h * dq2) - at(q2 - h * dq2)) / (2 * h)
            np.testing.assert_allclose(cp.obstacle_velocity, fd, atol=1e-7)
            checked += 1
    assert checked == 4 * 64


def test_set_joint_state_needs_a_model() -> None:
    scene = two()
    with pytest.raises(PhriError, match="no model attached"):
        scene.set_joint_state("r1", np.zeros(7), np.zeros(7), 0.0)
