"""Benchmark of the geometry cycle: two iiwa 14 (bases 0.7 m apart along y) and a table.

Per cycle: `CollisionScene.update` (placement, broad phase, FCL / exact narrow phase) and the
critical points of robot 1 (all 64 link pairs with robot 2 plus 5 with the table). Both arms move
from the thesis's start pose q0 = [0, π/9, 0, -π/2, 0, π/2, 0] towards each other (joint 1 turned
towards the other base, the elbow stretched) and back, so the cycles mix far and close poses.
The robots' pinocchio snapshots are computed outside the timed region.

    .venv/bin/python tools/bench_geometry.py [--cycles 4000] [--cutoff 0.3]
"""

from __future__ import annotations

import argparse
import gc
import math
import time
from pathlib import Path

import numpy as np

from geometry.distance import SceneConfig
from service.config.robot import load_robot_config
from service.model.robot_model import RobotModel

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=4000)
    ap.add_argument("--cutoff", type=float, default=0.3)
    args = ap.parse_args()
    urdf = str(ROOT / "configs/robots/iiwa14/iiwa14.urdf")
    rc = load_robot_config(ROOT / "configs/robots/iiwa14/robot.yaml")
    q0 = np.array([0.0, math.pi / 9, 0.0, -math.pi / 2, 0.0, math.pi / 2, 0.0])
    n = args.cycles
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, 2.0 * np.pi, n))  # 0 -> 1 -> 0
    reach = np.array([0.45, 0.45, 0.0, 0.9, 0.0, -0.6, 0.0])
    for broad in (True, False):
        cfg = SceneConfig.model_validate({
            "robots": [
                # links 0-2 cannot reach the table top (link 2's capsule stays 0.11 m above it)
                {"name": "r1", "urdf": urdf,
                 "exclude": [["iiwa_link_0", "table"], ["iiwa_link_1", "table"], ["iiwa_link_2", "table"]]},
                {"name": "r2", "urdf": urdf, "base_position": [0.0, 0.7, 0.0], "avoid": []},
            ],
            "obstacles": [{"kind": "box", "name": "table", "center": [0.3, 0.35, -0.03],
                           "size": [1.6, 1.6, 0.06]}],
            "cutoff": args.cutoff, "broad_phase": broad,
        })
        scene = cfg.build()
        m1 = RobotModel(rc, frames=scene.frames("r1"))
        m2 = RobotModel(rc, frames=scene.frames("r2"))
        dq = np.zeros(7)
        times = np.zeros(n)
        near = np.zeros(n)
        dmin, dpair = np.inf, ""
        gc.disable()
        for k in range(n):
            q1 = q0 + s[k] * reach
            q2 = q0 - s[k] * reach * np.array([1, -1, 1, -1, 1, -1, 1])
            states = {"r1": m1.update(q1, dq, k * 1e-3), "r2": m2.update(q2, dq, k * 1e-3)}
            t0 = time.perf_counter()
            scene.update(states)
            cps = scene.critical_points("r1")
            times[k] = time.perf_counter() - t0
            near[k] = scene.near_count
            for name, c in zip(scene.pair_names("r1"), cps, strict=True):
                if c is not None and c.distance < dmin:
                    dmin, dpair = c.distance, name
        gc.enable()
        us = times[n // 10:] * 1e6
        print(f"broad_phase={broad!s:5}  pairs={scene.pair_count}  rows(r1)={len(cps)}  "
              f"near pairs mean={near.mean():.1f} max={near.max():.0f}  "
              f"p50={np.percentile(us, 50):.0f} us  p99={np.percentile(us, 99):.0f} us  "
              f"max={us.max():.0f} us  min distance={dmin:.4f} m ({dpair})")


if __name__ == "__main__":
    main()
