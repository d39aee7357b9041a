"""Per-cycle compute of the projector solvers with SJS (issue 3's benchmark; not a test).

Usage:
    .venv/bin/python tools/bench_projector.py [--cycles 6000] [--cpu 1] [--solver augmented]
        [--doubles] [--json out.json]

Case (issue 3): iiwa 14, two tasks (tcp position, OSC, 3 rows; joint damping, 7 rows), 7 joint
rows (position/velocity/acceleration limits) and 2 Cartesian rows (walls on the tcp), built from
their configs (``--doubles``: the test doubles of ``tests/solvers/solver_doubles.py``). Printed,
each as p50 / p99 / max [µs] and as p50 in units of the bare-numpy baseline measured in the same
run (so the ratios survive machine noise):

- ``baseline``: one ``np.dot`` of two 7×7 matrices into a buffer (also timed before every
  closed-loop cycle: ``baseline (interleaved)``);
- ``RobotModel.update`` alone, the tasks' ``compute`` alone, the constraints alone (the SJS
  path, `ConstraintStack.compute`, and each constraint's own ``compute``);
- ``solver.solve`` on states with 0, 1, 2 and 4 saturated rows (and the solver's own share:
  minus the tasks' and constraints' compute of the same state);
- the whole cycle (model update + solve) in three closed loops integrated with pinocchio's ABA
  at 1 kHz (the integration is not timed), with the distribution of saturated rows:
  ``circle``: the tcp draws a circle (r = 0.12 m, 1 rad/s, K = 400) whose bottom is cut by a
  floor, a side wall close by, joint limits with their acceleration rows always active (the
  realistic case); ``circle+push``: the same with a person pushing for 0.3 s every second
  (random joint torques of 4, 4, 2, 2, 0.3, 0.1, 0.03 Nm); ``slide``: the tcp is pulled through
  both walls and slides along them with 15 rad/s² joint accelerations (a stress case);
- numpy calls of one cycle, counted in the solver and constraint modules (in-place operators and
  array methods not counted): a measure that does not depend on the machine's load.

The baseline matters: on this 2-vCPU machine, shared with other jobs, the same code measured
1.5-3 times slower from one minute to the next. Compare ratios, and p50 rather than p99 (the p99
of a loaded machine is scheduling, milliseconds).

Where the time went, and where it goes now (iiwa 14, augmented + SJS, p50; µs at a quiet
moment, baseline 0.5 µs; "before" = the solvers and constraints as first written, run with this
tool on that tree):

===============================================  ===================  ===================
part                                             before               after
===============================================  ===================  ===================
model update (not changed here)                  8 µs                 8 µs
tcp task + joint damping compute (not here)      15-17 µs             15-17 µs
constraints: 7 joint rows + 2 walls              73-79 µs (155×)      14-15 µs (31-47×)
  of which shaping of the boxes                  3 × ~35 numpy calls  22 calls, all rows
solver, 0 saturated rows (own share)             25-45 µs             ~25 µs
each saturated row                               +40-50 µs            +19-25 µs
numpy calls per cycle, 0 / 2 saturated rows      105 / 167            42 / 71
whole cycle, 0 saturated rows (circle)           165 µs (186×)        54-70 µs (86×)
whole cycle, circle, p50                         221× (21 % stopped)  110× (none stopped)
whole cycle, circle+push, p50                    338× (20 % stopped)  155×
whole cycle, slide, p50                          337×                 170×
===============================================  ===================  ===================

Before, each constraint ran the whole shaping for itself (about 35 numpy calls on 2-14 entries,
0.5-1 µs each whatever the size), the SJS loop concatenated the rows every cycle, a wall computed
its row with several small numpy calls and cross products on numpy scalars, and every saturated
row cost the inverse of ``J_sat M⁻¹ J_satᵀ`` and a full pass of the hierarchy (its last joint
task through a 7×7 eigen-decomposition whenever task 1 had lost a direction to a wall). Now:

- the constraints write their rows straight into a `ConstraintStack` (their buffers are views of
  it) and the shaping runs once for all rows, in a velocity form with 22 numpy calls; a wall's
  row is one ``np.dot`` plus float arithmetic on ``tolist()`` values;
- the saturation task is kept in an M⁻¹-orthonormal basis, built one row at a time (no inverse);
  unit joint rows need no product with M⁻¹;
- one OSC task above a last joint task is solved as the least-distance problem it is equivalent
  to (`AugmentedProjectorSolver._fast_begin`): a saturated row changes task 1's projected inverse
  inertia by a rank-one term and the problem by one row, so no hierarchy pass is needed; the
  torque is formed once, ``τ = M q̈ + ν + g``;
- the stops the old loop took on redundant rows (21 % of the circle's cycles) are gone
  (`service.solvers.sjs`), which costs an exchange pass where the old code stopped.

The per-row cost is now the rank test, the classification of task 1's inertia and a small solve
(about 22 numpy calls); cycles with 5-7 saturated rows (the tcp pressed on the floor with joint
accelerations at their limits, or pushes) reach 150-300 µs, so the p99 of the loops with many
such cycles stays above the 150 µs target (see the printed distribution). Equality with the
first implementation: ``tests/solvers/test_solver_sjs.py`` (closed form against Algorithm 1 and
the eigen path), ``tests/constraints/test_shaping.py`` (shaping against the first version);
over 3000 closed-loop states per case the torques agreed to 3e-10 Nm wherever the old code did
not stop.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from service.config.robot import load_robot_config  # noqa: E402
from service.model.robot_model import RobotModel  # noqa: E402
from service.solvers.factory import build_solver  # noqa: E402
from service.solvers.projector import ProjectorSolver  # noqa: E402

DT = 1e-3
Q0 = [0.3, 0.6, -0.2, -1.3, 0.2, 0.9, 0.1]
GOAL = [0.5, 0.35, 0.3]  # slide: behind both walls, the tcp slides along them
FLOOR = 0.4  # slide: z >= FLOOR
SIDE = 0.25  # slide: y <= SIDE
PUSH = np.array([4.0, 4.0, 2.0, 2.0, 0.3, 0.1, 0.03])  # scale of a person's push [Nm]
clock = time.perf_counter_ns


def _tcp0(model: RobotModel) -> np.ndarray:
    return np.array(model.update(np.array(Q0), np.zeros(model.nv)).frame("tcp").p)


def build_real(model: RobotModel, case: str) -> tuple[list[Any], list[Any]]:
    """Tasks and constraints of a case (``slide`` or ``circle``) from their configs."""
    from pydantic import TypeAdapter

    from service.constraints.factory import ConstraintConfig, build_constraint
    from service.tasks.factory import TaskConfig, build_task

    if case == "slide":
        ref: dict[str, Any] = {"kind": "goal", "position": GOAL, "max_speed": 0.25}
        joints: dict[str, Any] = {"acceleration_max": [15.0] * 7}
        floor, side, stiffness, wall_acc = FLOOR, SIDE, 100.0, 5.0
    else:
        p0 = _tcp0(model)
        ref = {"kind": "circle", "radius": 0.12, "plane": "xz", "angular_speed": 1.0, "ramp_time": 0.3}
        joints = {}
        # Walls brake with at most 2 m/s², which the joints' 300°/s² can deliver here (a wall
        # asking for more than the arm can do meets the joint boxes in a genuine conflict).
        floor, side, stiffness, wall_acc = float(p0[2]) - 0.08, float(p0[1]) + 0.04, 400.0, 2.0
    tasks_cfg = TypeAdapter(list[TaskConfig]).validate_python([
        {"kind": "cartesian_position", "name": "tcp", "frame": "tcp", "stiffness": stiffness,
         "reference": ref},
        {"kind": "joint_damping", "damping": 10.0},
    ])
    cons_cfg = TypeAdapter(list[ConstraintConfig]).validate_python([
        {"kind": "joint_limits", "position_margin": {"deg": 5}, **joints},
        {"kind": "cartesian_wall", "name": "floor", "frame": "tcp", "axis": "z", "min": floor,
         "acceleration_max": wall_acc, "velocity_max": 1.0},
        {"kind": "cartesian_wall", "name": "side", "frame": "tcp", "axis": "y", "max": side,
         "acceleration_max": wall_acc, "velocity_max": 1.0},
    ])
    return [build_task(c, model) for c in tasks_cfg], [build_constraint(c, model) for c in cons_cfg]


def build_doubles(model: RobotModel, case: str) -> tuple[list[Any], list[Any]]:
    """The same case with the solver tests' doubles (a goal task without speed limit)."""
    sys.path.insert(0, str(ROOT / "tests" / "solvers"))
    from solver_doubles import FrameTask, FrameWall, JointDamping, JointLimitBox

    goal = np.array(GOAL) if case == "slide" else _tcp0(model) + np.array([0.0, 0.1, -0.15])

    class GoalTask(FrameTask):  # type: ignore[misc,unused-ignore]
        def compute(self, snap: Any, t: float) -> Any:
            fs = snap.frame(self.frame_name)
            self.ddx = 100.0 * np.clip(goal - fs.p, -0.05, 0.05) - 20.0 * fs.v[:3]
            return super().compute(snap, t)

    n = model.nv
    p0 = _tcp0(model)
    floor, side = (FLOOR, SIDE) if case == "slide" else (float(p0[2]) - 0.08, float(p0[1]) + 0.04)
    margin = np.radians(5.0)
    cons = [
        JointLimitBox(model.q_min + margin, model.q_max - margin, model.dq_max, np.full(n, 15.0)),
        FrameWall("walls", "tcp", [2, 1], n, c_min=[floor, -np.inf], c_max=[np.inf, side], v_max=1.0,
                  a_max=5.0),
    ]
    return [GoalTask("tcp", "tcp", [0, 1, 2], n), JointDamping(n, 10.0)], cons


def stats(x: np.ndarray) -> dict[str, float]:
    return {"p50": float(np.median(x)), "p99": float(np.percentile(x, 99)), "max": float(x.max())}


class Report:
    """Collects lines (and JSON) of timings relative to a baseline."""

    def __init__(self) -> None:
        self.base = 1.0
        self.data: dict[str, Any] = {}

    def line(self, label: str, x: np.ndarray, base: float | None = None) -> None:
        s = stats(x)
        b = self.base if base is None else base
        s["x_baseline"] = s["p50"] / b
        self.data[label] = s
        print(f"  {label:46s} p50 {s['p50']:7.2f}  p99 {s['p99']:7.2f}  max {s['max']:8.1f} µs"
              f"   {s['x_baseline']:6.1f}× baseline")


def time_calls(fn: Callable[[int], Any], n: int) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        t0 = clock()
        fn(i)
        out[i] = (clock() - t0) * 1e-3
    return out


def baseline_sample(A: np.ndarray, B: np.ndarray) -> float:
    t0 = clock()
    np.dot(A, A, out=B)
    return (clock() - t0) * 1e-3


def closed_loop(model: RobotModel, solver: ProjectorSolver, tasks: list[Any], cycles: int, seed: int = 0,
                record: bool = False, push: bool = True) -> dict[str, np.ndarray]:
    """Run the loop closed through ABA; time model update + solve (and a baseline) per cycle.

    With ``record``, ``out["states"][i]`` holds ``(q, q̇, τ_ext)`` of cycle ``i``.
    """
    n = model.nv
    q, dq = np.array(Q0), np.zeros(n)
    snap = model.update(q, dq)
    for t in tasks:
        t.reset(snap, 0.0)
    rng = np.random.default_rng(seed)
    tau_ext = np.zeros(n)
    A, B = np.random.default_rng(1).random((7, 7)), np.zeros((7, 7))
    out: dict[str, np.ndarray] = {k: np.empty(cycles) for k in ("base", "update", "solve", "total")}
    sat = np.empty(cycles, dtype=int)
    states = np.empty((cycles, 3, n)) if record else np.empty((0, 3, n))
    for i in range(cycles):
        if push and i % 1000 == 0:  # a person pushes for 0.3 s every second
            tau_ext = rng.normal(0.0, 1.0, n) * PUSH
        if i % 1000 == 300:
            tau_ext = np.zeros(n)
        if record:
            states[i, 0], states[i, 1], states[i, 2] = q, dq, tau_ext
        out["base"][i] = baseline_sample(A, B)
        t0 = clock()
        snap = model.update(q, dq, i * DT)
        t1 = clock()
        res = solver.solve(snap, i * DT, DT, tau_ext)
        t2 = clock()
        out["update"][i], out["solve"][i] = (t1 - t0) * 1e-3, (t2 - t1) * 1e-3
        out["total"][i] = (t2 - t0) * 1e-3
        sat[i] = -1 if res.diag.stopped or solver.sjs is None else solver.sjs.m_sat
        if res.diag.stopped:
            solver.release_stop()
        ddq = model.forward_dynamics(q, dq, res.tau + tau_ext)
        q = q + DT * dq + 0.5 * DT**2 * ddq
        dq = dq + DT * ddq
    out["sat"] = sat
    out["states"] = states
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


MODULES = [
    "service.solvers." + n for n in ("projector", "augmented", "successive", "sjs", "singular", "_lapack")
] + ["service.constraints." + n for n in ("stack", "shaping", "shaped", "joint_limits", "cartesian_wall",
                                          "frame_rows", "base")]


def count_numpy_calls(fn: Callable[[], Any]) -> Counter[str]:
    """numpy calls made by the solver and constraint modules during ``fn()`` (in-place operators
    such as ``+=`` and array methods such as ``.any()`` are not counted)."""
    counts: Counter[str] = Counter()
    mods = []
    for name in MODULES:
        try:
            mods.append(importlib.import_module(name))
        except ImportError:  # an older tree without that module
            continue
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
    ap.add_argument("--cycles", type=int, default=6000)
    ap.add_argument("--cpu", type=int, default=None, help="pin the process to this CPU")
    ap.add_argument("--solver", default="augmented", choices=["augmented", "successive"])
    ap.add_argument("--doubles", action="store_true", help="use the test doubles")
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers as JSON")
    args = ap.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    from pydantic import TypeAdapter

    from service.solvers.factory import SolverConfig

    cfg = TypeAdapter(SolverConfig).validate_python({"kind": args.solver})
    rep = Report()
    N = args.cycles
    A, B = np.random.default_rng(1).random((7, 7)), np.zeros((7, 7))
    base = time_calls(lambda i: np.dot(A, A, out=B), 20000)
    rep.base = float(np.median(base))
    what = "test doubles" if args.doubles else "real tasks/constraints"
    print(f"{args.solver} + SJS, {what}; {N} cycles per loop; times in µs")
    rep.line("baseline: np.dot 7x7 @ 7x7 into a buffer", base)
    rep.data["config"] = {"solver": args.solver, "doubles": args.doubles, "cycles": N}
    for case in ("circle", "circle+push", "slide"):
        model = RobotModel(load_robot_config(ROOT / "configs/robots/iiwa14/robot.yaml"))
        kind = case.split("+")[0]
        tasks, cons = (build_doubles if args.doubles else build_real)(model, kind)
        built = build_solver(cfg, model.nv, tasks, cons)
        if not isinstance(built, ProjectorSolver) or built.sjs is None:
            raise SystemExit(f"{args.solver}: not a projector solver with SJS")
        solver = built
        sjs = built.sjs
        rows = sum(c.dim for c in cons)
        print(f"\n[{case}] tasks {[t.dim for t in tasks]} rows, "
              f"constraints {[c.dim for c in cons]} rows ({rows})")
        loop = closed_loop(model, solver, tasks, N, record=True, push=case != "circle")
        warm = slice(min(500, N // 10), None)
        sat = loop["sat"][warm]
        dist = Counter(sat.tolist())
        share = ", ".join(
            f"{'stop' if k < 0 else k}: {100 * v / len(sat):.0f}%" for k, v in sorted(dist.items())
        )
        print(f"  saturated rows per cycle: {share}")
        rep.data[f"{case}/saturated_rows"] = {str(k): v / len(sat) for k, v in sorted(dist.items())}
        b_int = float(np.median(loop["base"][warm]))
        rep.line(f"{case}: baseline (interleaved)", loop["base"][warm], b_int)
        rep.line(f"{case}: whole cycle (update + solve)", loop["total"][warm], b_int)
        rep.line(f"{case}:   RobotModel.update", loop["update"][warm], b_int)
        rep.line(f"{case}:   solver.solve", loop["solve"][warm], b_int)
        for k in (0, 1, 2, 3, 4, 5):
            sel = sat == k
            if sel.mean() >= 0.01:
                rep.line(f"{case}:   whole cycle, {k} saturated", loop["total"][warm][sel], b_int)
        # Parts alone on the recorded states.
        states = loop["states"]
        snaps: list[Any] = [None]

        def upd(i: int, states: np.ndarray = states, model: RobotModel = model,
                snaps: list[Any] = snaps) -> None:
            snaps[0] = model.update(states[i % len(states), 0], states[i % len(states), 1], i * DT)

        rep.line(f"{case}: RobotModel.update alone", time_calls(upd, N))
        t_tasks = np.empty(N)
        t_stack = np.empty(N)
        t_each = {c.name: np.empty(N) for c in cons}
        stack = getattr(sjs, "stack", None)  # None: an older tree (each constraint computes alone)
        for i in range(N):
            upd(i)
            snap = snaps[0]
            t0 = clock()
            for t in tasks:
                t.compute(snap, i * DT)
            t1 = clock()
            if stack is not None:
                stack.compute(snap, DT)
            else:
                for c in cons:
                    c.compute(snap, DT)
            t2 = clock()
            t_tasks[i], t_stack[i] = (t1 - t0) * 1e-3, (t2 - t1) * 1e-3
            for c in cons:
                t0 = clock()
                c.compute(snap, DT)
                t_each[c.name][i] = (clock() - t0) * 1e-3
        rep.line(f"{case}: tasks' compute", t_tasks)
        rep.line(f"{case}: constraints, stacked (SJS path)", t_stack)
        for name, x in t_each.items():
            rep.line(f"{case}:   {name}.compute alone", x)
        share_tc = float(np.median(t_tasks + t_stack))
        for k in (0, 1, 2, 4):
            idx = np.flatnonzero(loop["sat"] == k)
            if len(idx) < 50:
                continue
            t_solve = np.empty(min(N, 4 * len(idx)))
            for j in range(len(t_solve)):
                q, dq, ext = states[idx[j % len(idx)]]
                snap = model.update(q, dq, idx[j % len(idx)] * DT)
                t0 = clock()
                solver.solve(snap, idx[j % len(idx)] * DT, DT, ext)
                t_solve[j] = (clock() - t0) * 1e-3
                if solver.stop_latched:
                    solver.release_stop()
            rep.line(f"{case}: solver.solve, {k} saturated", t_solve)
            rep.line(f"{case}:   own share (minus tasks+constraints)", t_solve - share_tc)
        for k in (0, 2):
            idx = np.flatnonzero(loop["sat"] == k)
            if len(idx) == 0:
                continue
            q, dq, ext = states[idx[0]]
            snap = model.update(q, dq, idx[0] * DT)

            def one(snap: Any = snap, ext: np.ndarray = ext, solver: ProjectorSolver = solver,
                    t: float = float(idx[0] * DT)) -> None:
                solver.solve(snap, t, DT, ext)

            calls = count_numpy_calls(one)
            top = ", ".join(f"{n} {c}" for c, n in calls.most_common(4))
            print(f"  numpy calls per solve, {k} saturated (solver + constraint modules): "
                  f"{sum(calls.values())} ({top}, ...)")
            rep.data[f"{case}/numpy_calls_{k}_saturated"] = sum(calls.values())
    if args.json is not None:
        args.json.write_text(json.dumps(rep.data, indent=2))
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
