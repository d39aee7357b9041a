"""Obstacle point velocity against finite differences; the FCL source inside the obstacle constraint."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from geometry_paths import IIWA_URDF

from geometry.distance import SceneConfig
from geometry.shapes import load_robot_shapes
from geometry.source import FclCriticalPointSource
from service.config.robot import RobotConfig
from service.constraints.obstacle import ObstacleConfig, ObstacleConstraint
from service.errors import PhriError
from service.model.robot_model import RobotModel


def two_arms(**kw: Any) -> SceneConfig:
    return SceneConfig.model_validate({"robots": [
        {"name": "r1", "urdf": str(IIWA_URDF), "base_rpy": [0.0, 0.1, 0.5]},
        {"name": "r2", "urdf": str(IIWA_URDF), "base_position": [0.05, 0.45, 0.1],
         "base_rpy": [0.2, 0.0, -0.3],
         "avoid": []},
    ], "cutoff": math.inf, **kw})


def test_obstacle_velocity_of_the_other_robot_matches_finite_differences(iiwa_cfg: RobotConfig) -> None:
    scene = two_arms().build()
    m1 = RobotModel(iiwa_cfg, frames=scene.frames("r1"))
    m2 = RobotModel(iiwa_cfg, frames=scene.frames("r2"))
    probe = m2.model.createData()
    R2 = pin.rpy.rpyToMatrix(0.2, 0.0, -0.3)
    p2 = np.array([0.05, 0.45, 0.1])
    R1 = pin.rpy.rpyToMatrix(0.0, 0.1, 0.5)
    rng = np.random.default_rng(7)
    names = scene.pair_names("r1")
    h = 1e-6
    for _ in range(4):
        q1 = rng.uniform(-1.0, 1.0, 7)
        q2, dq2 = rng.uniform(-1.0, 1.0, 7), rng.uniform(-1.0, 1.0, 7)
        s1 = m1.update(q1, np.zeros(7), 0.0)
        scene.update({"r1": s1, "r2": m2.update(q2, dq2, 0.0)})
        points = scene.critical_points("r1")
        for k in rng.choice(len(names), 8, replace=False):
            cp = points[k]
            assert cp is not None
            link = names[k].split("/")[1].split(".")[1]
            fid = m2.model.getFrameId(link)
            # The obstacle point as a point fixed on r2's link (cell frame -> r2 base -> link).
            x_cell = R1 @ cp.obstacle_point
            pin.framesForwardKinematics(m2.model, probe, q2)
            x_link = probe.oMf[fid].actInv(R2.T @ x_cell - R2.T @ p2)

            def at(q: Any, x_link: Any = x_link, fid: int = fid) -> Any:
                pin.framesForwardKinematics(m2.model, probe, q)
                return R1.T @ (p2 + R2 @ probe.oMf[fid].act(x_link))

            fd = (at(q2 + h * dq2) - at(q2 - h * dq2)) / (2 * h)
            np.testing.assert_allclose(cp.obstacle_velocity, fd, atol=1e-7)
            # The nearest point slides along the surfaces, so only the distance rate is shared:
            # with r1 at rest, d' = u · v_o.
            u = cp.obstacle_point - cp.robot_point
            u *= np.sign(cp.distance) / np.linalg.norm(u)
            dist = []
            for sgn in (1.0, -1.0):
                scene.update({"r1": s1, "r2": m2.update(q2 + sgn * h * dq2, dq2, 0.0)})
                dist.append(scene.critical_points("r1")[k].distance)  # type: ignore[union-attr]
            scene.update({"r1": s1, "r2": m2.update(q2, dq2, 0.0)})
            assert (dist[0] - dist[1]) / (2 * h) == pytest.approx(float(u @ cp.obstacle_velocity), abs=1e-6)


def test_moving_obstacle_velocity_from_pose_differences(iiwa_cfg: RobotConfig) -> None:
    scene = SceneConfig.model_validate({
        "robots": [{"name": "r1", "urdf": str(IIWA_URDF)}],
        "obstacles": [{"kind": "capsule", "name": "arm", "a": [0.4, -0.2, 0.8], "b": [0.4, 0.2, 0.8],
                       "radius": 0.05, "moving": True}],
        "cutoff": math.inf,
    }).build()
    model = RobotModel(iiwa_cfg, frames=scene.frames("r1"))
    snap = model.update(np.zeros(7), np.zeros(7), 0.0)
    v, w = np.array([0.1, -0.2, 0.05]), np.array([0.0, 0.3, -0.4])
    dt = 1e-3
    for k in range(3):
        t = k * dt
        scene.set_obstacle_pose("arm", pin.exp3(w * t), np.array([0.4, 0.0, 0.8]) + v * t, t)
    scene.update({"r1": snap})
    for cp in scene.critical_points("r1"):
        assert cp is not None
        r = cp.obstacle_point - (np.array([0.4, 0.0, 0.8]) + v * 2 * dt)
        np.testing.assert_allclose(cp.obstacle_velocity, v + np.cross(w, r), atol=1e-12)
        assert cp.timestamp == 0.0  # the robot state is older than the obstacle pose
    with pytest.raises(PhriError, match="advance"):
        scene.set_obstacle_pose("arm", np.eye(3), np.zeros(3), 0.0)


def test_fcl_source_gives_the_analytic_rows_for_a_sphere(iiwa_cfg: RobotConfig) -> None:
    ball = {"kind": "sphere", "name": "head", "center": [0.45, 0.2, 0.7], "radius": 0.1}
    scene = SceneConfig.model_validate({
        "robots": [{"name": "r1", "urdf": str(IIWA_URDF)}], "obstacles": [ball], "cutoff": math.inf,
    }).build()
    bodies = [{"kind": "capsule", "name": c.name, "frame": c.link, "a": c.a.tolist(), "b": c.b.tolist(),
               "radius": c.radius} for c in load_robot_shapes(IIWA_URDF).capsules]
    cfg = ObstacleConfig.model_validate({
        "kind": "obstacle", "safe_distance": 0.04, "approach_velocity_max": 0.4, "braking": 2.0,
        "activation": 10.0, "geometry": {"bodies": bodies, "obstacles": [ball]},
    })
    m_a = RobotModel(iiwa_cfg, frames=scene.frames("r1"))
    m_f = RobotModel(iiwa_cfg, frames=scene.frames("r1"))
    analytic = cfg.build(m_a)
    fcl_src = FclCriticalPointSource(scene, "r1")
    fcl_con = ObstacleConstraint(m_f.nv, fcl_src, cfg.limits(len(fcl_src.pairs)), name="fcl")
    assert fcl_src.pairs == analytic.pairs and fcl_src.frames == tuple(dict.fromkeys(analytic.frames))
    rng = np.random.default_rng(8)
    for _ in range(10):
        q = rng.uniform(0.9 * np.asarray(m_a.q_min), 0.9 * np.asarray(m_a.q_max))
        dq = rng.uniform(-1.0, 1.0, 7)
        ra = analytic.compute(m_a.update(q, dq, 0.0), 1e-3)
        rf = fcl_con.compute(m_f.update(q, dq, 0.0), 1e-3)
        for key in ("J", "dJdq", "c", "dc", "ddc_min", "ddc_max"):
            np.testing.assert_allclose(getattr(rf, key), getattr(ra, key), atol=1e-9, rtol=1e-9, err_msg=key)

