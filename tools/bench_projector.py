"""Per-cycle compute of the augmented projector solver with SJS (not a test).

Usage:
    .venv/bin/python tools/bench_projector.py [--cycles 20000] [--cpu 1] [--solver augmented]
        [--doubles]

Configuration (the project's target case): iiwa 14, two tasks (tcp position, OSC, 3 rows; joint
damping, 7 rows), constraints with 7 joint rows (joint limits) and 2 Cartesian rows (two walls
on the tcp). The real tasks and constraints are built from their configs; ``--doubles`` (or an
import failure) uses the test doubles of ``tests/solvers/solver_doubles.py`` instead.

States come from a closed-loop run (pinocchio ABA, 1 ms, occasional pushes) in which the tcp is
pulled through two walls and slides along them, so most cycles saturate rows. Timed per cycle:
``RobotModel.update``, ``solver.solve`` (which runs the tasks' and constraints' ``compute``;
these are also timed alone to give the solver's own share) and their sum; p50 and p99 [µs], for
all cycles and split by the number of saturated rows. Also prints the number of numpy calls the
solver's own code makes in one ``solve``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from service.config.robot import load_robot_config  # noqa: E402
from service.model.robot_model import RobotModel  # noqa: E402
from service.solvers.factory import build_solver  # noqa: E402

DT = 1e-3
Q0 = [0.3, 0.6, -0.2, -1.3, 0.2, 0.9, 0.1]
GOAL = [0.5, 0.35, 0.3]  # behind both walls: the tcp slides along them
FLOOR = 0.4  # z >= FLOOR
SIDE = 0.25  # y <= SIDE


def build_real(model: RobotModel) -> tuple[list[Any], list[Any], str]:
    from pydantic import TypeAdapter

    from service.constraints.factory import ConstraintConfig, build_constraint
    from service.tasks.factory import TaskConfig, build_task

    tasks_cfg = TypeAdapter(list[TaskConfig]).validate_python([
        {"kind": "cartesian_position", "name": "tcp", "frame": "tcp", "stiffness": 100.0,
         "reference": {"kind": "goal", "position": GOAL, "max_speed": 0.25}},
        {"kind": "joint_damping", "damping": 10.0},
    ])
    cons_cfg = TypeAdapter(list[ConstraintConfig]).validate_python([
        {"kind": "joint_limits", "position_margin": {"deg": 5}, "acceleration_max": [15.0] * 7},
        {"kind": "cartesian_wall", "name": "floor", "frame": "tcp", "axis": "z", "min": FLOOR,
         "acceleration_max": 5.0, "velocity_max": 1.0},
        {"kind": "cartesian_wall", "name": "side", "frame": "tcp", "axis": "y", "max": SIDE,
         "acceleration_max": 5.0, "velocity_max": 1.0},
    ])
    tasks = [build_task(c, model) for c in tasks_cfg]
    cons = [build_constraint(c, model) for c in cons_cfg]
    return tasks, cons, "real tasks/constraints"


def build_doubles(model: RobotModel) -> tuple[list[Any], list[Any], str]:
    sys.path.insert(0, str(ROOT / "tests" / "solvers"))
    from solver_doubles import FrameTask, FrameWall, JointDamping, JointLimitBox

    class GoalTask(FrameTask):
        def compute(self, snap: Any, t: float) -> Any:
            fs = snap.frame(self.frame_name)
            e = np.array(GOAL) - fs.p
            e *= min(1.0, 0.25 / max(20.0 * float(np.linalg.norm(e)), 1e-9) * 20.0)
            self.ddx = 100.0 * e - 20.0 * fs.v[:3]
            return super().compute(snap, t)

    n = model.nv
    tasks = [GoalTask("tcp", "tcp", [0, 1, 2], n), JointDamping(n, 10.0)]
    margin = np.radians(5.0)
    cons = [
        JointLimitBox(model.q_min + margin, model.q_max - margin, model.dq_max, np.full(n, 15.0)),
        FrameWall("walls", "tcp", [2, 1], n, c_min=[FLOOR, -np.inf], c_max=[np.inf, SIDE],
                  v_max=1.0, a_max=5.0),
    ]
    return tasks, cons, "test doubles"


def states_from_run(model: RobotModel, solver: Any, tasks: list[Any], cycles: int) -> np.ndarray:
    q = np.array(Q0)
    dq = np.zeros(model.nv)
    snap = model.update(q, dq)
    for t in tasks:
        t.reset(snap, 0.0)
    out = np.empty((cycles, 2, model.nv))
    rng = np.random.default_rng(0)
    tau_ext = np.zeros(model.nv)
    for i in range(cycles):
        if i % 500 == 0:  # a person pushes now and then
            tau_ext = rng.normal(0.0, 1.0, model.nv) * np.array([4, 4, 2, 2, 0.3, 0.1, 0.03])
        out[i, 0], out[i, 1] = q, dq
        snap = model.update(q, dq, i * DT)
        res = solver.solve(snap, i * DT, DT, tau_ext)
        if res.diag.stopped:
            solver.release_stop()
        ddq = model.forward_dynamics(q, dq, res.tau + tau_ext)
        q = q + DT * dq + 0.5 * DT**2 * ddq
        dq = dq + DT * ddq
    return out


class _CountingNumpy:
    """Stands in for ``np`` in a module: counts every call of a numpy function or ufunc."""

    def __init__(self, real: Any, counts: Counter[str], prefix: str = "np.") -> None:
        self._real, self._counts, self._prefix = real, counts, prefix

    def __getattr__(self, name: str) -> Any:
        obj = getattr(self._real, name)
        if name in ("linalg",):
            return _CountingNumpy(obj, self._counts, f"{self._prefix}{name}.")
        if callable(obj) and not isinstance(obj, type):
            return _Counted(obj, self._counts, self._prefix + name)
        return obj


class _Counted:
    def __init__(self, obj: Any, counts: Counter[str], key: str) -> None:
        self._obj, self._counts, self._key = obj, counts, key

    def __call__(self, *a: Any, **k: Any) -> Any:
        self._counts[self._key] += 1
        return self._obj(*a, **k)

    def __getattr__(self, name: str) -> Any:  # ufunc methods: np.multiply.outer, ...
        return _Counted(getattr(self._obj, name), self._counts, f"{self._key}.{name}")


def count_numpy_calls(fn: Any) -> Counter[str]:
    """numpy calls made by the solver modules during ``fn()`` (in-place operators not included)."""
    import importlib

    counts: Counter[str] = Counter()
    names = ["projector", "augmented", "successive", "sjs", "singular", "_lapack", "firas"]
    mods = [importlib.import_module(f"service.solvers.{n}") for n in names]
    saved = [getattr(m, "np") for m in mods]  # noqa: B009
    try:
        for m in mods:
            setattr(m, "np", _CountingNumpy(np, counts))  # noqa: B010
        fn()
    finally:
        for m, real in zip(mods, saved, strict=True):
            setattr(m, "np", real)  # noqa: B010
    return counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--cpu", type=int, default=None, help="pin the process to this CPU")
    ap.add_argument("--solver", default="augmented", choices=["augmented", "successive"])
    ap.add_argument("--doubles", action="store_true", help="use the test doubles")
    args = ap.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    from pydantic import TypeAdapter

    from service.solvers.factory import SolverConfig

    model = RobotModel(load_robot_config(ROOT / "configs/robots/iiwa14/robot.yaml"))
    try:
        if args.doubles:
            raise ImportError("doubles requested")
        tasks, cons, what = build_real(model)
    except ImportError as exc:
        if not args.doubles:
            print(f"real tasks/constraints unavailable ({exc}); using test doubles")
        tasks, cons, what = build_doubles(model)
    cfg = TypeAdapter(SolverConfig).validate_python({"kind": args.solver})
    solver = build_solver(cfg, model.nv, tasks, cons)
    rows = sum(c.dim for c in cons)
    print(f"{args.solver} + SJS, {what}: tasks {[t.dim for t in tasks]} rows, "
          f"constraints {[c.dim for c in cons]} rows ({rows})")
    states = states_from_run(model, solver, tasks, min(args.cycles, 4000))
    k = len(states)
    tau_ext = np.zeros(model.nv)
    clock = time.perf_counter_ns
    t_upd = np.empty(args.cycles)
    t_sol = np.empty(args.cycles)
    t_tc = np.empty(args.cycles)
    n_act = np.empty(args.cycles, dtype=int)
    for i in range(args.cycles):
        q, dq = states[i % k]
        t0 = clock()
        snap = model.update(q, dq, i * DT)
        t1 = clock()
        res = solver.solve(snap, i * DT, DT, tau_ext)
        t2 = clock()
        for t in tasks:  # the same computes again, timed alone (they only read the snapshot)
            t.compute(snap, i * DT)
        for c in cons:
            c.compute(snap, DT)
        t3 = clock()
        t_upd[i], t_sol[i], t_tc[i] = (t1 - t0) * 1e-3, (t2 - t1) * 1e-3, (t3 - t2) * 1e-3
        n_act[i] = res.diag.iterations if not res.diag.stopped else -1
        if res.diag.stopped:
            solver.release_stop()  # type: ignore[attr-defined]
    total = t_upd + t_sol
    warm = slice(min(1000, args.cycles // 10), None)

    def line(label: str, x: np.ndarray) -> None:
        print(f"  {label:34s} p50 {np.median(x):7.2f} µs   p99 {np.percentile(x, 99):7.2f} µs")

    print(f"{args.cycles} cycles (first {warm.start} dropped)")
    line("RobotModel.update", t_upd[warm])
    line("solver.solve (incl. tasks, constraints)", t_sol[warm])
    line("  of which tasks' + constraints' compute", t_tc[warm])
    line("  of which the solver itself", (t_sol - t_tc)[warm])
    line("total", total[warm])
    acts = n_act[warm]
    for a in sorted(set(acts.tolist())):
        sel = acts == a
        label = "stopped" if a < 0 else f"{a} saturated row(s)"
        line(f"total, {label} ({100 * sel.mean():.0f}%)", total[warm][sel])
        line(f"  solver itself, {label}", (t_sol - t_tc)[warm][sel])
    # numpy calls of one solve (solver modules only; the tasks' and constraints' own calls and
    # in-place operators such as += are not counted).
    for want in (0, 1, 2):
        idx = np.flatnonzero(n_act == want)
        if len(idx) == 0:
            continue
        q, dq = states[idx[0] % k]
        snap = model.update(q, dq)
        calls = count_numpy_calls(lambda snap=snap: solver.solve(snap, 0.0, DT, tau_ext))
        top = ", ".join(f"{n} {c}" for c, n in calls.most_common(5))
        print(f"  numpy calls per solve, {want} saturated: {sum(calls.values())} ({top}, ...)")


if __name__ == "__main__":
    main()
