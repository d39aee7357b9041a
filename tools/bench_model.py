"""Time `RobotModel.update` against a bare `pin.computeAllTerms` on the same machine, same run.

Usage:
    .venv/bin/python tools/bench_model.py [--robot configs/robots/iiwa14/robot.yaml ...]
        [--frames elbow] [--calls 20000] [--rounds 4] [--cpu 1]

For each robot: one `RobotModel` tracking tcp, flange and ``--frames``; ``--calls`` timed calls of
each function, split into ``--rounds`` interleaved rounds (baseline, update, baseline, ...) so that
a slow phase of the machine hits both alike; states cycle through 64 random (q, q̇) within the
joint limits. Prints median and 99th percentile [µs] of every timed call and their ratio.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin

from service.config.robot import load_robot_config
from service.model.robot_model import RobotModel

ROOT = Path(__file__).resolve().parents[1]


def _time_calls(fn: Callable[[np.ndarray, np.ndarray], object], states: np.ndarray, calls: int) -> np.ndarray:
    out = np.empty(calls)
    k = len(states)
    clock = time.perf_counter_ns
    for i in range(calls):
        q, dq = states[i % k]
        t0 = clock()
        fn(q, dq)
        out[i] = clock() - t0
    return out * 1e-3


def bench(robot: Path, frames: list[str], calls: int, rounds: int, seed: int = 0) -> None:
    cfg = load_robot_config(robot)
    model = RobotModel(cfg, frames)
    m, d = model.model, model.model.createData()
    rng = np.random.default_rng(seed)
    n = model.nv
    states = np.empty((64, 2, n))
    states[:, 0] = rng.uniform(model.q_min, model.q_max, (64, n))
    states[:, 1] = rng.uniform(-1.0, 1.0, (64, n)) * model.dq_max

    def baseline(q: np.ndarray, dq: np.ndarray) -> None:
        pin.computeAllTerms(m, d, q, dq)

    per_round = max(calls // rounds, 1)
    base, upd = [], []
    _time_calls(baseline, states, 1000)
    _time_calls(model.update, states, 1000)
    for _ in range(rounds):
        base.append(_time_calls(baseline, states, per_round))
        upd.append(_time_calls(model.update, states, per_round))
    b, u = np.concatenate(base), np.concatenate(upd)
    tracked = sorted({fs.name for fs in model.snapshot.frames.values()})
    print(f"{cfg.name}: nv={n}, tracked frames {tracked}, {len(u)} calls each")
    for label, x in (("pin.computeAllTerms (baseline)", b), ("RobotModel.update", u)):
        print(f"  {label:32s} p50 {np.median(x):7.2f} µs   p99 {np.percentile(x, 99):7.2f} µs")
    print(f"  update / baseline (p50)          {np.median(u) / np.median(b):7.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", type=Path, nargs="+", default=[ROOT / "configs/robots/iiwa14/robot.yaml"])
    ap.add_argument("--frames", nargs="*", default=["elbow"], help="extra frames to track")
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--cpu", type=int, default=None, help="pin the process to this CPU")
    args = ap.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    for robot in args.robot:
        bench(robot, list(args.frames), args.calls, args.rounds)


if __name__ == "__main__":
    main()
