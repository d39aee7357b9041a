from pathlib import Path

import numpy as np
import pinocchio as pin
from pydantic import TypeAdapter

from service.config.robot import load_robot_config
from service.constraints.factory import ConstraintConfig
from service.model.robot_model import RobotModel
from service.monitor.scene import RobotScene, plate_pose, read_capsules, walls_of

ROBOT = Path(__file__).resolve().parents[2] / "configs" / "robots" / "iiwa14" / "robot.yaml"


def test_capsules_follow_the_links_and_the_skeleton_ends_at_the_tcp():
    cfg = load_robot_config(ROBOT)
    caps = read_capsules(cfg.urdf)
    assert len(caps) >= 8 and all(c.radius > 0 and c.length >= 0 for c in caps)
    model = RobotModel(cfg)
    scene = RobotScene(model)
    q = np.random.default_rng(1).uniform(-1, 1, 7)
    pts, tcp = scene.update(q)
    snap = model.update(q, np.zeros(7))
    np.testing.assert_allclose(tcp, snap.frames[model.resolve_frame("tcp")].p, atol=1e-12)
    np.testing.assert_allclose(pts[0], 0.0)
    # each capsule: start + (length/2) axis is the link pose times the collision origin
    data = model.model.createData()
    pin.framesForwardKinematics(model.model, data, q)
    for cap, start, quat in zip(scene.capsules, scene.translations, scene.quaternions, strict=True):
        pose = data.oMf[model.model.getFrameId(cap.link)] * cap.origin
        axis = pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix()[:, 2]
        np.testing.assert_allclose(start + 0.5 * cap.length * axis, pose.translation, atol=1e-12)


def test_walls_from_constraint_configs():
    adapter: TypeAdapter = TypeAdapter(ConstraintConfig)
    motion = {"acceleration_max": 5.0, "velocity_max": 0.5}
    wall = adapter.validate_python({"kind": "cartesian_wall", "name": "table", "frame": "tcp", "axis": "z",
                                    "min": 0.2, **motion})
    tilted = adapter.validate_python({"kind": "cartesian_wall", "name": "side", "frame": "tcp",
                                      "normal": [1.0, 1.0, 0.0], "max": 0.5, **motion})
    limits = adapter.validate_python({"kind": "joint_limits"})
    walls = walls_of([wall, tilted, limits])
    assert [w.name for w in walls] == ["table_min", "side_max"]
    for w in walls:
        centre, quat = plate_pose(w.normal, w.offset)
        R = pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix()
        np.testing.assert_allclose(R[:, 2], w.normal, atol=1e-12)
        np.testing.assert_allclose(centre @ w.normal, w.offset, atol=1e-12)
