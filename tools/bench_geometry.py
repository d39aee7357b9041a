"""Benchmark of the geometry cycle: two iiwa 14 (bases 0.7 m apart along y), all link pairs.

One cycle is what the geometry process computes per cycle (`geometry.node.GeometryNode._cycle`):
both robots' kinematics (``joints``: one forward-kinematics call per robot,
`CollisionScene.set_joint_state`; ``snapshot``: the controller's full `RobotModel.update`, the
path of in-process sources), the distances (`CollisionScene.compute`: placement, broad phase,
narrow phase), both robots' rows written into their message buffers (`CollisionScene.write_rows`)
and the messages encoded. Robot 1's rows: all 64 pairs of its links with robot 2's (``--table``: plus
5 with a table, capsule-box pairs). Both arms move from the thesis's start pose
q0 = [0, π/9, 0, -π/2, 0, π/2, 0] towards each other (joint 1 turned towards the other base, the
elbow stretched) and back, so the cycles mix far and close poses (down to penetration). Every
combination of narrow phase (python-fcl per pair, or the batch solution) and broad phase (on/off)
is timed on the joint-state path, and FCL with broad phase on the snapshot path; the results of
the variants are compared (largest distance difference).

    .venv/bin/python tools/bench_geometry.py [--cycles 4000] [--cutoff 0.3] [--table] [--cpu 1] [--rt 50]
    .venv/bin/python tools/bench_geometry.py --cell-log geometry_us.npy  # a cell run's compute log

``--cell-log`` summarises the per-cycle compute times a geometry process wrote with
``phri geometry ... --compute-log`` (e.g. tests/cell/test_two_robots.py's runs), the same cycle
measured inside a running cell. ``--cell MODE`` runs the two-iiwa cell (configs/cells/two_iiwa.yaml,
fresh loopback ports, no security) in ``lockstep`` or ``realtime`` for ``--cell-cycles`` of robot
1 and reports its geometry process's cycle (and the drivers' missed replies);
``--geometry-rt PRIO`` runs that process under SCHED_FIFO, ``--cell-rt PRIO`` the drivers and
controllers (on a shared machine this takes the CPUs from everything else while the cell runs).

    .venv/bin/python tools/bench_geometry.py --cell lockstep [--cell-cycles 3000] [--geometry-rt 50]
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from geometry.distance import SceneConfig
from geometry.messages import CriticalPointsEncoder
from service.bus.ports import free_port
from service.config.robot import load_robot_config
from service.model.robot_model import RobotModel
from service.nodes.process import kill_with_stacks

ROOT = Path(__file__).resolve().parents[1]


def _summary(us: np.ndarray) -> str:
    return (f"p50={np.percentile(us, 50):.0f} us  p99={np.percentile(us, 99):.0f} us  "
            f"max={us.max():.0f} us  (n={us.size})")


def run_cell(mode: str, cycles: int, geometry_rt: int | None, cell_rt: int | None = None,
             crossed: bool = False, lowlatency: bool = False, geometry_cpu: int | None = None,
             robots_cpu: int | None = None, own: bool = False,
             pins: list[str] | None = None, timing: list[str] | None = None,
             scenarios: list[str] | None = None, geometry_spin: float = 0.0) -> None:
    """Run the two-iiwa cell's processes and summarise its geometry process's compute times.

    Args:
        mode: ``lockstep`` or ``realtime``.
        cycles: Commanding cycles of robot 1.
        geometry_rt: SCHED_FIFO priority of the geometry process (None: normal scheduling).
        cell_rt: SCHED_FIFO priority of the drivers and controllers (None: normal scheduling).
        crossed: Pin robot 1's driver and robot 2's controller to the first CPU, the other two
            to the second (each robot's exchange crosses the CPUs, each CPU holds one driver and
            one controller); the geometry process stays unpinned.
        lowlatency: Zenoh's low-latency transport for every process.
        geometry_cpu: Pin the geometry process to this CPU.
        robots_cpu: Pin every driver and controller to this CPU.
        own: Robot 2 on its own motion (its driver runs its controller: four processes).
        pins: ``PROCESS=CPU[:PRIO]`` (``r1.driver``, ``r2.controller``, ``geometry``, ...): that
            process on that CPU, under SCHED_FIFO at ``PRIO`` (0: normal scheduling), over all
            of the above.
        timing: ``KEY=SECONDS`` entries of the cell's ``timing`` (``spin``, ``spin_lead``, ...).
        scenarios: ``ROBOT=PATH`` entries: that robot runs that scenario file instead of the
            cell's (a path relative to the working directory).
        geometry_spin: The geometry process's ``spin`` [s] (`GeometryConfig.spin`).
    """
    src = ROOT / "configs/cells/two_iiwa.yaml"
    with tempfile.TemporaryDirectory(prefix="bench_geometry_") as tmp:
        folder = Path(tmp)
        cell = yaml.safe_load(src.read_text(encoding="utf-8"))
        cell["timing"]["mode"] = mode
        for item in timing or []:
            key, _, value = item.partition("=")
            try:
                cell["timing"][key] = float(value)
            except ValueError:
                raise SystemExit(f"--timing {item!r}: expected KEY=SECONDS") from None
        cell["security"] = {"mode": "off"}
        if lowlatency:
            cell["bus"]["lowlatency"] = True
        cpus = sorted(os.sched_getaffinity(0))
        chosen: dict[str, str] = {}
        for item in scenarios or []:
            robot, _, file = item.partition("=")
            if robot not in {r["name"] for r in cell["robots"]} or not Path(file).is_file():
                raise SystemExit(f"--scenario {item!r}: expected ROBOT=PATH with ROBOT one of "
                                 f"{[r['name'] for r in cell['robots']]} and PATH an existing file")
            chosen[robot] = str(Path(file).resolve())
        for i, r in enumerate(cell["robots"]):
            r["scenario"] = chosen.get(r["name"], str(src.parent / r["scenario"]))
            r["driver"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"], "rt_priority": cell_rt}
            r["controller"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"], "rt_priority": cell_rt}
            if crossed and len(cpus) > 1:
                r["driver"]["cpu"] = [cpus[i % 2]]
                r["controller"]["cpu"] = [cpus[(i + 1) % 2]]
            if robots_cpu is not None:
                r["driver"]["cpu"] = r["controller"]["cpu"] = [robots_cpu]
            if own and r["name"] == "r2":
                r["motion"] = "own"
        cell["geometry"]["scene"] = str(src.parent / cell["geometry"]["scene"])
        cell["geometry"]["spin"] = geometry_spin
        cell["geometry"]["process"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"], "rt_priority": geometry_rt}
        if geometry_cpu is not None:
            cell["geometry"]["process"]["cpu"] = [geometry_cpu]
        cell["monitor"]["process"] = {"listen": [f"tcp/127.0.0.1:{free_port()}"]}
        procs_by_name = {f"{r['name']}.{role}": r[role] for r in cell["robots"]
                         for role in ("driver", "controller")}
        procs_by_name["geometry"] = cell["geometry"]["process"]
        for pin in pins or []:
            name, _, where = pin.partition("=")
            cpu, _, prio = where.partition(":")
            if name not in procs_by_name or not cpu.isdigit() or (prio and not prio.isdigit()):
                raise SystemExit(f"--pin {pin!r}: expected PROCESS=CPU[:PRIO] with PROCESS one of "
                                 f"{sorted(procs_by_name)}")
            procs_by_name[name]["cpu"] = [int(cpu)]
            if prio:
                procs_by_name[name]["rt_priority"] = int(prio) or None
        path = folder / "cell.yaml"
        path.write_text(yaml.safe_dump(cell, sort_keys=False), encoding="utf-8")
        procs: list[subprocess.Popen[bytes]] = []

        def start(name: str, *args: str) -> subprocess.Popen[bytes]:
            log = (folder / f"{name}.log").open("wb")
            p = subprocess.Popen([sys.executable, "-m", "service.cli", *args], stdout=log,
                                 stderr=subprocess.STDOUT, start_new_session=True)
            procs.append(p)
            return p

        def _stop(signum: int, _frame: object) -> None:
            raise KeyboardInterrupt(f"signal {signum}")

        signal.signal(signal.SIGTERM, _stop)  # the children are stopped on any exit
        try:
            d1 = start("r1.driver", "driver", str(path), "--robot", "r1", "--cycles", str(cycles),
                       "--summary", str(folder / "r1.driver.json"))
            start("r2.driver", "driver", str(path), "--robot", "r2", "--cycles", str(cycles + 2000))
            geo = start("geometry", "geometry", str(path), "--compute-log", str(folder / "geo_us.npy"),
                        "--summary", str(folder / "geometry.json"))
            for r in ("r1",) if own else ("r1", "r2"):
                start(f"{r}.controller", "controller", str(path), "--robot", r,
                      "--summary", str(folder / f"{r}.controller.json"))
            d1.wait(timeout=60 + 0.02 * cycles)
        finally:
            for p in reversed(procs):
                if p.poll() is None:
                    p.terminate()
            for p in procs:
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    kill_with_stacks(p)  # its threads' stacks into its log, then kill it
                    p.wait()
        if not (folder / "geo_us.npy").exists():
            logs = [folder / f"{name}.log" for name in ("geometry", "r1.driver", "r1.controller")]
            tails = {f.stem: f.read_text(errors="replace")[-4000 if f.stem == "geometry" else -1500:]
                     for f in logs if f.exists()}
            raise SystemExit(f"cell {mode}: the geometry process wrote no compute log (exit codes "
                             f"{[p.returncode for p in procs]}); log tails: {json.dumps(tails, indent=1)}")
        us = np.load(folder / "geo_us.npy")
        us = us[us.size // 10:]
        drv = json.loads((folder / "r1.driver.json").read_text())
        status = json.loads((folder / "geometry.json").read_text())
        active = (drv.get("session_cycles") or {}).get("COMMANDING_ACTIVE", 0)
        print(f"cell {mode} (rt_priority geometry {geometry_rt}, drivers/controllers {cell_rt}"
              f"{', crossed placement' if crossed else ''}"
              f"{'' if geometry_cpu is None else f', geometry on CPU {geometry_cpu}'}"
              f"{'' if not geometry_spin else f', geometry polling {geometry_spin * 1e3:g} ms'}"
              f"{'' if robots_cpu is None else f', drivers and controllers on CPU {robots_cpu}'}"
              f"{', robot 2 on its own motion' if own else ''}"
              f"{'' if not pins else f', pinned {pins}'}"
              f"{'' if not timing else f', timing {timing}'}"
              f"{', low-latency transport' if lowlatency else ''}): "
              f"geometry cycle {_summary(us)}; "
              f"geometry cycles {status['cycles']}, robot 1: {drv.get('cycles')} cycles "
              f"({drv.get('commanding_cycles')} since its first commanding one), "
              f"{100.0 * active / max(1, drv.get('cycles') or 0):.1f} % of them COMMANDING_ACTIVE, "
              f"{drv.get('missed')} missed replies, "
              f"{drv.get('robot_counters', {}).get('late')} late, "
              f"{drv.get('robot_counters', {}).get('session_ended')} session drops; "
              f"geometry process exit code {geo.returncode}")
        c1_path = folder / "r1.controller.json"
        c1 = json.loads(c1_path.read_text()) if c1_path.exists() else {}
        cu, ru = c1.get("compute_us") or {}, c1.get("reply_us") or {}
        lat = drv.get("latency_us") or {}
        print(f"  robot 1: controller step p50/p99 {cu.get('p50', math.nan):.0f}/"
              f"{cu.get('p99', math.nan):.0f} us, "
              f"state to reply p50/p99 {ru.get('p50', math.nan):.0f}/{ru.get('p99', math.nan):.0f} us, "
              f"late {c1.get('late')}; driver's reply latency p50/p99 {lat.get('p50', math.nan):.0f}/"
              f"{lat.get('p99', math.nan):.0f} us")
        stages = {k: (round(v["p50"]), round(v["p99"])) for k, v in status["stages_us"].items()}
        print(f"  stages (p50, p99) [us]: {stages}")


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--cycles", type=int, default=4000)
    ap.add_argument("--cutoff", type=float, default=0.3)
    ap.add_argument("--table", action="store_true", help="add a table (5 capsule-box rows)")
    ap.add_argument("--cpu", type=int, default=None, help="pin the benchmark to this CPU")
    ap.add_argument("--rt", type=int, default=None, help="run under SCHED_FIFO at this priority (1-99)")
    ap.add_argument("--quick", action="store_true", help="only joints/fcl/broad and snapshot/fcl/broad")
    ap.add_argument("--cell-log", type=Path, default=None, help="summarise a geometry compute log (.npy)")
    ap.add_argument("--cell", choices=("lockstep", "realtime"), default=None, help="run the two-iiwa cell")
    ap.add_argument("--cell-cycles", type=int, default=3000)
    ap.add_argument("--geometry-rt", type=int, default=None,
                    help="SCHED_FIFO priority of the geometry process")
    ap.add_argument("--cell-rt", type=int, default=None,
                    help="SCHED_FIFO priority of the cell's drivers and controllers")
    ap.add_argument("--cell-crossed", action="store_true",
                    help="pin robot 1's driver and robot 2's controller to one CPU, the others to the other")
    ap.add_argument("--cell-lowlatency", action="store_true", help="Zenoh's low-latency transport")
    ap.add_argument("--geometry-cpu", type=int, default=None, help="pin the geometry process to this CPU")
    ap.add_argument("--robots-cpu", type=int, default=None,
                    help="pin every driver and controller to this CPU")
    ap.add_argument("--cell-own", action="store_true",
                    help="robot 2 on its own motion (its driver runs its controller: four processes)")
    ap.add_argument("--pin", action="append", default=[], metavar="PROCESS=CPU[:PRIO]",
                    help="one process on one CPU, SCHED_FIFO at PRIO (0: normal); repeatable, over the above")
    ap.add_argument("--timing", action="append", default=[], metavar="KEY=SECONDS",
                    help="a timing entry of the cell (spin, spin_lead, ...); repeatable")
    ap.add_argument("--scenario", action="append", default=[], metavar="ROBOT=PATH",
                    help="that robot runs that scenario file instead of the cell's; repeatable")
    ap.add_argument("--geometry-spin", type=float, default=0.0, metavar="SECONDS",
                    help="the geometry process polls this long for the next state before blocking")
    args = ap.parse_args()
    if args.cell is not None:
        run_cell(args.cell, args.cell_cycles, args.geometry_rt, args.cell_rt, crossed=args.cell_crossed,
                 lowlatency=args.cell_lowlatency, geometry_cpu=args.geometry_cpu, robots_cpu=args.robots_cpu,
                 own=args.cell_own, pins=args.pin, timing=args.timing, scenarios=args.scenario,
                 geometry_spin=args.geometry_spin)
        return
    if args.cell_log is not None:
        us = np.load(args.cell_log)
        us = us[us.size // 10:]
        print(f"cell geometry cycle ({args.cell_log}): {_summary(us)}")
        return
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    if args.rt is not None:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt))
    urdf = str(ROOT / "configs/robots/iiwa14/iiwa14.urdf")
    rc = load_robot_config(ROOT / "configs/robots/iiwa14/robot.yaml")
    q0 = np.array([0.0, math.pi / 9, 0.0, -math.pi / 2, 0.0, math.pi / 2, 0.0])
    n = args.cycles
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, 2.0 * np.pi, n))  # 0 -> 1 -> 0
    reach = np.array([0.45, 0.45, 0.0, 0.9, 0.0, -0.6, 0.0])
    mirror = np.array([1, -1, 1, -1, 1, -1, 1])
    qs = [(q0 + s[k] * reach, q0 - s[k] * reach * mirror) for k in range(n)]
    dq = np.zeros(7)
    reference: np.ndarray | None = None
    variants = [("joints", "fcl", True), ("joints", "fcl", False), ("joints", "batch", True),
                ("joints", "batch", False), ("snapshot", "fcl", True)]
    if args.quick:
        variants = variants[:1] + variants[-1:]
    for path, narrow, broad in variants:
        if True:
            # links 0-2 cannot reach the table top (link 2's capsule stays 0.11 m above it)
            low = [["iiwa_link_0", "table"], ["iiwa_link_1", "table"], ["iiwa_link_2", "table"]]
            table = [{"kind": "box", "name": "table", "center": [0.3, 0.35, -0.03], "size": [1.6, 1.6, 0.06]}]
            cfg = SceneConfig.model_validate({
                "robots": [
                    {"name": "r1", "urdf": urdf, "exclude": low if args.table else []},
                    {"name": "r2", "urdf": urdf, "base_position": [0.0, 0.7, 0.0], "avoid": []},
                ],
                "obstacles": table if args.table else [],
                "cutoff": args.cutoff, "broad_phase": broad, "narrow_phase": narrow,
            })
            scene = cfg.build()
            models = {"r1": RobotModel(rc, frames=scene.frames("r1")),
                      "r2": RobotModel(rc, frames=scene.frames("r2"))}
            joints = path == "joints"
            for name, model in models.items():
                scene.attach_model(name, model.model)
            enc = {name: CriticalPointsEncoder(1, len(scene.pair_names(name))) for name in models}
            times = np.zeros(n)
            near = np.zeros(n)
            dist = np.full((n, enc["r1"].m), np.inf)
            gc.disable()
            for k in range(n):
                t0 = time.perf_counter()
                if joints:
                    scene.set_joint_state("r1", qs[k][0], dq, k * 1e-3)
                    scene.set_joint_state("r2", qs[k][1], dq, k * 1e-3)
                    scene.compute()
                else:
                    scene.update({"r1": models["r1"].update(qs[k][0], dq, k * 1e-3),
                                  "r2": models["r2"].update(qs[k][1], dq, k * 1e-3)})
                for name, e in enc.items():
                    scene.write_rows(name, e.rows)
                    e.finish(seq=k, stamp_ns=0, cycle=k, t_state=k * 1e-3, time_shift=0.0, compute_us=0.0,
                             near=0, rejected=0)
                times[k] = time.perf_counter() - t0
                near[k] = scene.near_count
                rows = enc["r1"].rows
                dist[k] = np.where(rows[:, 0] == 1.0, rows[:, 1], np.inf)
            gc.enable()
            us = times[n // 10:] * 1e6
            if reference is None:
                reference = dist
            ok = np.isfinite(reference) & np.isfinite(dist)
            diff = float(np.abs(reference[ok] - dist[ok]).max(initial=0.0))
            same = bool(np.array_equal(np.isfinite(reference), np.isfinite(dist)))
            k_min = np.unravel_index(np.argmin(dist), dist.shape)
            print(f"{path:8} narrow={narrow:5} broad={broad!s:5} pairs={scene.pair_count} "
                  f"rows(r1)={enc['r1'].m} "
                  f"near mean={near.mean():.1f} max={near.max():.0f}  {_summary(us)}  "
                  f"min distance={dist[k_min]:.4f} m ({scene.pair_names('r1')[k_min[1]]}); "
                  f"vs first: max |Δd|={diff:.1e} m, same rows in range: {same}")


if __name__ == "__main__":
    main()
