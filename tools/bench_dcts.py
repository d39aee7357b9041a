"""Per-cycle compute time of DCTS and the other QP solvers on the iiwa 14 (not a test).

Each cycle is timed from the model update to the solver's torque (``RobotModel.update`` +
``Solver.solve``, tasks and constraints included). The robot follows its own predicted
acceleration (semi-implicit Euler at 1 kHz), so the problem changes every cycle like in a run:

- tasks: a tcp position task tracking a circle (0.15 m, 2 rad/s) and a tcp orientation hold;
- constraints: the joint limits (7 rows: position, velocity, acceleration shaped boxes; velocity
  limits of Table 6.1 scaled down so that they bind) and two Cartesian walls on the tcp;
- torque limits ±100 Nm (Table 6.1).

The real task and constraint classes of the project are used when they import, else simple
stand-ins (the output says which).

The machine may be shared: every run also times the model update inside the same cycles
(``model p50``) and reports each solver's p50 and p99 as a ratio to it (``p50 / model``), which
moves much less with the load than the absolute times; the output starts with the load average.
``cpu p50 / cpu p99`` are the same cycles in the thread's CPU time (``time.thread_time``), which
leaves out the time the process waits for a CPU: on a loaded machine the wall-clock p99 is the
scheduler's time slice (milliseconds), the CPU-time p99 what the computation itself needs.
``--rounds 2`` runs the whole table twice, interleaved, to show the spread. ``--gc-freeze``
moves the objects that exist after set-up out of the collector's reach (``gc.freeze``), as a
real-time process would after start-up; without it, collections land in some cycles. Usage::

    .venv/bin/python tools/bench_dcts.py [--cycles 3000] [--cpu 1] [--solvers dcts,qp_strict]
        [--rounds 1] [--gc-freeze]
"""

from __future__ import annotations

import argparse
import gc
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from service.config.robot import load_robot_config
from service.constraints.base import Constraint
from service.errors import SolverError
from service.model.robot_model import RobotModel
from service.solvers.base import Solver
from service.tasks.base import Task

ROBOT = Path(__file__).resolve().parents[1] / "configs" / "robots" / "iiwa14" / "robot.yaml"
Q0 = np.array([0.2, 0.7, -0.1, -1.3, 0.2, 0.9, 0.0])
DT = 1e-3
TORQUE = 100.0
VEL_DEG = [40, 40, 45, 50, 60, 70, 70]  # Table 6.1 scaled down, so that they bind


def real_stack(
    model: RobotModel,
    p0: np.ndarray,
    radius: float = 0.15,
    omega: float = 2.0,
    wall: float = 0.12,
    vel_scale: float = 1.0,
    wall_acc: float = 5.0,
) -> tuple[list[Task], list[Constraint], str]:
    """Tasks and constraints built from configuration with the project's classes."""
    from pydantic import TypeAdapter

    from service.constraints.factory import ConstraintConfig, build_constraint
    from service.tasks.factory import TaskConfig, build_task

    task_cfgs = [
        {
            "kind": "cartesian_position",
            "name": "position",
            "frame": "tcp",
            "stiffness": 400.0,
            "reference": {"kind": "circle", "radius": radius, "plane": "yz", "angular_speed": omega},
        },
        {"kind": "orientation", "name": "orientation", "frame": "tcp", "stiffness": 400.0},
    ]
    cons_cfgs = [
        {
            "kind": "joint_limits",
            "name": "joints",
            "position_margin": 0.1,
            "velocity_max": {"deg": [vel_scale * v for v in VEL_DEG]},
        },
        {
            "kind": "cartesian_wall",
            "name": "floor",
            "frame": "tcp",
            "axis": "z",
            "min": float(p0[2] - wall),
            "velocity_max": 0.5,
            "acceleration_max": wall_acc,
        },
        {
            "kind": "cartesian_wall",
            "name": "side",
            "frame": "tcp",
            "axis": "y",
            "max": float(p0[1] + wall),
            "velocity_max": 0.5,
            "acceleration_max": wall_acc,
        },
    ]
    ta: TypeAdapter[Any] = TypeAdapter(TaskConfig)
    ca: TypeAdapter[Any] = TypeAdapter(ConstraintConfig)
    tasks = [build_task(ta.validate_python(c), model) for c in task_cfgs]
    cons = [build_constraint(ca.validate_python(c), model) for c in cons_cfgs]
    return (
        tasks,
        cons,
        "project tasks (cartesian_position + circle, orientation) and constraints "
        "(joint_limits, 2 cartesian_wall)",
    )


def standin_stack(model: RobotModel, p0: np.ndarray) -> tuple[list[Task], list[Constraint], str]:
    """Minimal stand-ins with the same row counts (used when the project classes are missing)."""
    from service.constraints.base import ConstraintRows
    from service.model.snapshot import ModelSnapshot
    from service.tasks.base import TaskTerms

    class Pose(Task):
        def __init__(self, rows: list[int], name: str) -> None:
            super().__init__(name, len(rows), model.nv)
            self.rows = rows
            self.x0: np.ndarray | None = None

        def compute(self, snap: ModelSnapshot, t: float) -> TaskTerms:
            fs = snap.frame("tcp")
            self._J[:] = fs.J[self.rows]
            self._dJdq[:] = fs.dJdq[self.rows]
            if self.rows[0] == 0:
                if self.x0 is None:
                    self.x0 = fs.p.copy()
                xd = self.x0 + 0.15 * np.array([0.0, np.cos(2 * t) - 1.0, np.sin(2 * t)])
                self._ddx[:] = 400.0 * (xd - fs.p) - 40.0 * fs.v[:3]
            else:
                self._ddx[:] = -40.0 * fs.v[3:]
            return self._terms

    class Box(Constraint):
        def __init__(
            self, J_rows: Callable[[ModelSnapshot], tuple[np.ndarray, np.ndarray]], dim: int
        ) -> None:
            super().__init__("box", dim, model.nv)
            self.rows_of = J_rows

        def compute(self, snap: ModelSnapshot, dt: float) -> ConstraintRows:
            J, d = self.rows_of(snap)
            self._J[:] = J
            self._dJdq[:] = d
            self._lo[:] = -10.0
            self._hi[:] = 10.0
            return self._rows

    tasks: list[Task] = [Pose([0, 1, 2], "position"), Pose([3, 4, 5], "orientation")]
    eye = np.eye(model.nv)
    cons: list[Constraint] = [
        Box(lambda s: (eye, np.zeros(model.nv)), model.nv),
        Box(lambda s: (s.frame("tcp").J[[1, 2]], s.frame("tcp").dJdq[[1, 2]]), 2),
    ]
    return tasks, cons, "stand-ins (frame tasks, constant boxes)"


def make_solvers(nv: int, tasks: list[Task], cons: list[Constraint]) -> dict[str, Callable[[], Solver]]:
    from service.solvers.dcts import DCTSConfig, DCTSSolver
    from service.solvers.ghc import GHCConfig, GHCSolver
    from service.solvers.qp_strict import StrictQPConfig, StrictQPSolver
    from service.solvers.qp_weighted import WeightedQPConfig, WeightedQPSolver

    out: dict[str, Callable[[], Solver]] = {
        "dcts": lambda: DCTSSolver(nv, tasks, cons, config=DCTSConfig(torque_max=TORQUE)),
        # The same without folding the wall rows into the box of s and without rechecking
        # ProxSuite's infeasibility verdicts (docs/dcts.md §11): the state before that fix.
        "dcts (no fold, no recheck)": lambda: DCTSSolver(
            nv,
            tasks,
            cons,
            config=DCTSConfig.model_validate(
                {
                    "torque_max": TORQUE,
                    "fold_dependent_rows": False,
                    "qp": {"eps_abs": 1e-10, "max_iter": 40, "recheck_infeasible": False},
                }
            ),
        ),
        "ghc (QP-MD)": lambda: GHCSolver(nv, tasks, cons, config=GHCConfig(torque_max=TORQUE)),
    }

    def weighted(reg: dict[str, Any]) -> Callable[[], Solver]:
        return lambda: WeightedQPSolver(nv, tasks, cons, config=WeightedQPConfig.model_validate(reg))

    def strict(reg: dict[str, Any]) -> Callable[[], Solver]:
        return lambda: StrictQPSolver(nv, tasks, cons, config=StrictQPConfig.model_validate(reg))

    for kind in ("md", "mt", "ma"):
        reg = {"torque_max": TORQUE, "regularization": {"kind": kind}}
        out[f"qp_weighted (QP-{kind.upper()})"] = weighted(reg)
        out[f"qp_strict (QP-{kind.upper()})"] = strict(reg)
    try:
        from service.solvers.augmented import AugmentedProjectorSolver

        out["augmented + SJS (projector, no torque limits)"] = lambda: AugmentedProjectorSolver(
            nv, tasks, cons
        )
    except ImportError:
        pass
    return out


def run(
    name: str, factory: Callable[[], Solver], model: RobotModel, tasks: list[Task], cycles: int
) -> dict[str, Any]:
    solver = factory()
    q, dq = Q0.copy(), np.zeros(model.nv)
    snap = model.update(q, dq, 0.0)
    for task in tasks:
        task.reset(snap, 0.0)
    tau_ext = np.zeros(model.nv)
    warm = 300
    times = np.zeros(cycles)
    model_us = np.zeros(cycles)
    cpu_us = np.zeros(cycles)
    qp_us = np.zeros(cycles)
    iters = np.zeros(cycles)
    scaled = active = failures = relaxed = 0
    tau_max_seen = 0.0
    for k in range(warm + cycles):
        t = k * DT
        cpu0 = time.thread_time()
        start = time.perf_counter()
        snap = model.update(q, dq, t)
        mid = time.perf_counter()
        try:
            res = solver.solve(snap, t, DT, tau_ext)
        except SolverError:  # as the controller: count it and brake (gravity plus damping)
            failures += 1
            ddq = model.forward_dynamics(q, dq, np.asarray(snap.g) - np.asarray(snap.M) @ (10.0 * dq))
            dq = dq + DT * ddq
            q = q + DT * dq
            continue
        stop = time.perf_counter()
        cpu1 = time.thread_time()
        ddq = res.ddq
        dq = dq + DT * ddq
        q = q + DT * dq
        if k >= warm:
            i = k - warm
            times[i] = (stop - start) * 1e6
            model_us[i] = (mid - start) * 1e6
            cpu_us[i] = (cpu1 - cpu0) * 1e6
            qp_us[i] = getattr(solver, "qp_us", np.nan)
            iters[i] = res.diag.iterations
            scaled += int((res.diag.scaling < 1.0 - 1e-6).any())
            relaxed += int(bool(getattr(solver, "relaxed_active", False)))
            active += int(res.diag.active.any())
            tau_max_seen = max(tau_max_seen, float(np.abs(res.tau).max()))
    model_p50 = float(np.percentile(model_us, 50))
    return {
        "solver": name,
        "p50": float(np.percentile(times, 50)),
        "p99": float(np.percentile(times, 99)),
        "model_p50": model_p50,
        "cpu_p50": float(np.percentile(cpu_us, 50)),
        "cpu_p99": float(np.percentile(cpu_us, 99)),
        "p50_ratio": float(np.percentile(times, 50)) / model_p50,
        "p99_ratio": float(np.percentile(times, 99)) / model_p50,
        "max": float(times.max()),
        "qp_p50": float(np.nanpercentile(qp_us, 50)) if np.isfinite(qp_us).any() else float("nan"),
        "iters": float(iters.mean()),
        "active": active / cycles,
        "scaled": scaled / cycles,
        "tau": tau_max_seen,
        "failures": failures,
        "relaxed": relaxed / cycles,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=3000)
    parser.add_argument("--cpu", type=int, default=None, help="pin the process to this CPU")
    parser.add_argument("--solvers", default="", help="comma-separated name prefixes (default: all)")
    parser.add_argument("--rounds", type=int, default=1, help="run the whole table this many times")
    parser.add_argument("--gc-freeze", action="store_true", help="gc.freeze() after set-up")
    args = parser.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    model = RobotModel(load_robot_config(ROBOT))
    p0 = model.update(Q0, np.zeros(model.nv)).frame("tcp").p.copy()
    try:
        tasks, cons, kind = real_stack(model, p0)
    except ImportError:
        tasks, cons, kind = standin_stack(model, p0)
    load = os.getloadavg()
    print(f"iiwa14, {args.cycles} cycles at 1 kHz after 300 warm-up cycles; {kind}")
    rows = (sum(t.dim for t in tasks), sum(c.dim for c in cons), model.nv)
    print("rows: {} task rows, {} constraint rows, {} torque rows".format(*rows))
    print(
        f"load average at start: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs; "
        f"cpu pinned: {args.cpu}; gc frozen: {args.gc_freeze}"
    )
    print()
    print(
        "| solver | p50 [µs] | p99 [µs] | max [µs] | cpu p50 [µs] | cpu p99 [µs] | model p50 [µs] "
        "| p50 / model | p99 / model "
        "| QP p50 [µs] | QP iterations (mean) | cycles with active rows | cycles with s < 1 "
        "| DCTS relaxed cycles | max abs τ [Nm] | failed cycles |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    wanted = [s for s in args.solvers.split(",") if s]
    if args.gc_freeze:
        gc.collect()
        gc.freeze()
    for _ in range(args.rounds):
        for name, factory in make_solvers(model.nv, tasks, cons).items():
            if wanted and not any(name.startswith(w) for w in wanted):
                continue
            r = run(name, factory, model, tasks, args.cycles)
            cells = [
                r["solver"],
                f"{r['p50']:.0f}",
                f"{r['p99']:.0f}",
                f"{r['max']:.0f}",
                f"{r['cpu_p50']:.0f}",
                f"{r['cpu_p99']:.0f}",
                f"{r['model_p50']:.1f}",
                f"{r['p50_ratio']:.1f}",
                f"{r['p99_ratio']:.1f}",
                f"{r['qp_p50']:.0f}",
                f"{r['iters']:.1f}",
                f"{100 * r['active']:.0f} %",
                f"{100 * r['scaled']:.0f} %",
                f"{100 * r['relaxed']:.2f} %",
                f"{r['tau']:.1f}",
                str(r["failures"]),
            ]
            print("| " + " | ".join(cells) + " |", flush=True)
    load = os.getloadavg()
    print(f"\nload average at end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
