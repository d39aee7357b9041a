"""Benchmark of the cell on the bus: realtime latency and quality, lockstep throughput, floors.

For every CPU placement (``--placements``) and solver (``--solvers``) it runs a realtime cell
(driver + controller processes on loopback) for ``--duration`` seconds of commanding and reports
the latency from the state's publication to the command's arrival at the driver (p50/p99/max),
the late-reply and missed fractions, the time spent per connection quality and the session
drops. In the same run it measures the floors with the same placement, each a ping-pong between
two Python processes paced at 1 kHz with a 450-byte message (``--floors``): ``udp`` (raw UDP),
``udp_work`` (raw UDP, the pong working ``--floor-work`` µs before it answers, a fixed count of
interpreter loop turns calibrated hot: a cell whose controller computes that long and whose
software adds nothing else; a CPU taken away during the work delays the answer as it would a
controller's step, so its ``over_500us`` is the late-reply fraction the host alone allows),
``udp_fri`` / ``udp_fri_work`` (the driver's realtime loop over raw UDP, without and with that
work: states sent on the wall clock whether or not the last was answered, each reply awaited
until the reply window, every cycle graded as the robot grades a controller
(`drivers.mujoco_fri.link_session`), so its ``fri`` block holds the late and missed fractions and
the session drops the host alone causes),
``bare`` (bare Zenoh: the pong blocks in a FIFO channel's ``recv``), ``bare_cb`` (bare Zenoh:
the pong answers in the subscriber callback) and ``zenoh`` (the project's bus layer: sessions
from `BusConfig`, the pong answering in the callback as the controller does, the ping waiting
in an `Inbox` with an armed deadline as the driver does; with ``--lowlatency`` on Zenoh's
low-latency transport, as the cells). Then it runs each solver in lockstep
for ``--lockstep-cycles`` and reports the throughput against real time. Every solver gets the
same stack (``--stack two``, the default): the scenario's tasks up to its first joint-space task,
which becomes an OSC posture (DCTS takes one, last, OSC joint task); for the demo scenario that is
the tcp circle + a joint posture. ``--stack scenario`` keeps the scenario's own stack for the
projector solvers (the demo: + IWIS posture + joint damping) and cuts it for DCTS only.

    .venv/bin/python tools/bench_cell.py                       # short: 20 s per realtime run
    .venv/bin/python tools/bench_cell.py --duration 600 --placements split-lead-rt --lead 0.0003 \
        --lowlatency --cycle-logs                               # 10-minute runs, as the default cell

The controller's compute time per cycle is in each run's summary (``compute_us``). With
``--cycle-logs`` both processes log every cycle, the host's steal time is sampled beside them, and
each run's ``attribution`` says why its bad cycles went bad (`service.nodes.cycle_report`: the
robot side, the state late at the controller, the controller's compute), how many came in
outages of three or more in a row, and how many lay near a tick of steal. Placements:
``none`` (not pinned), ``split`` (driver on the first CPU, controller on the second), ``same``
(both on the first CPU), ``split-spin`` / ``same-spin`` (and both poll before blocking); a
``-rt`` suffix runs both processes (and the floors) under SCHED_FIFO (realtime runs only: the
nodes ignore ``rt_priority`` in lockstep). Measured on the 2-vCPU VM: ``split-lead-rt`` (with
``--lead 0.0003 --lowlatency``, on a tuned host) is the best realtime placement, ``split-spin``
the best lockstep one (see configs/cells/README.md).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import select
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from drivers.mujoco_fri.config import QualityConfig
from drivers.mujoco_fri.link_session import LinkSession
from drivers.mujoco_fri_node import RESYNC_PERIODS
from service.bus.ports import free_port
from service.config.cell import TimingConfig
from service.nodes.cycle_report import Thresholds, attribute_logs
from service.nodes.host_steal import StealSampler
from service.nodes.host_tuning import HostSettings

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIO = ROOT / "configs" / "scenarios" / "demo_posture_push.yaml"
PAYLOAD = 450  # bytes, about a 7-joint monitoring message
RT_PRIORITY = 10
SPIN = 0.001
LEAD = 0.00015  # timing.spin_lead of the ``split-lead`` placements [s]


def pin(cpu: int | None, rt: int | None = None) -> None:
    """Pin to ``cpu`` and switch to SCHED_FIFO ``rt`` (before any session: Zenoh's threads inherit it)."""
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    if rt is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt))
        except OSError as exc:
            print(f"  no SCHED_FIFO ({exc}): normal scheduling", flush=True)


def placement_cpus(name: str) -> tuple[int | None, int | None, float, int | None]:
    """(driver CPU, controller CPU, spin [s], SCHED_FIFO priority) of a placement.

    ``<base>``, ``<base>-rt`` (both processes under SCHED_FIFO priority `RT_PRIORITY`) or
    ``<base>-drt`` (only the driver; the floors' both ends);
    bases: ``none``, ``split``, ``same``, ``split-spin``, ``same-spin``, ``split-lead`` (the
    driver polls through its reply window, the controller from `LEAD` before each state is due:
    ``timing.spin_lead``). The controller's lead of a placement is `placement_lead`. An ``-x``
    after the base (``split-lead-x-rt``) puts each process's bus threads (``bus_cpu``) on the
    other process's CPU, so that each hop's receiving thread wakes on the sender's CPU.
    """
    rt = RT_PRIORITY if name.endswith(("-rt", "-drt")) else None
    base = name.removesuffix("-rt").removesuffix("-drt").removesuffix("-x")
    cpus = sorted(os.sched_getaffinity(0))
    a, b = cpus[0], cpus[1 % len(cpus)]
    table = {"none": (None, None, 0.0), "split": (a, b, 0.0), "same": (a, a, 0.0),
             "split-spin": (a, b, SPIN), "same-spin": (a, a, SPIN), "split-lead": (a, b, SPIN)}
    if base not in table:
        raise SystemExit(f"unknown placement {name!r}: expected one of {sorted(table)}, optionally with -rt")
    drv, ctl, spin = table[base]
    return drv, ctl, spin, rt


def placement_lead(name: str, lead: float = LEAD) -> float:
    """``timing.spin_lead`` of a placement [s] (``lead`` for ``split-lead``, else 0)."""
    return lead if name.removesuffix("-rt").removesuffix("-drt").removesuffix("-x") == "split-lead" else 0.0


def placement_cross_bus(name: str) -> bool:
    """Whether a placement (``<base>-x[-rt]``) puts each process's bus threads on the other's CPU."""
    return name.removesuffix("-rt").removesuffix("-drt").endswith("-x")


def stats_us(x: np.ndarray) -> dict[str, float]:
    if x.size == 0:
        return {"n": 0}
    p50, p99, p999 = np.percentile(x, [50, 99, 99.9])
    return {"n": int(x.size), "p50": float(p50), "p99": float(p99), "p999": float(p999),
            "max": float(x.max()), "over_500us": float((x > 500).mean())}


# ---------------------------------------------------------------------- floors (child processes)


def _pace(tick: float) -> None:
    """Sleep until ``tick`` (perf_counter [s]), spinning the last 100 µs."""
    remaining = tick - time.perf_counter()
    if remaining > 1e-4:
        time.sleep(remaining - 1e-4)
    while time.perf_counter() < tick:
        pass


def _turns_for(work_us: float) -> int:
    """Interpreter loop turns that take ``work_us`` [µs] on this CPU, hot (best of 20 timings)."""
    n = 20_000
    best = math.inf
    for _ in range(20):
        t0 = time.perf_counter()
        for _ in range(n):
            pass
        best = min(best, time.perf_counter() - t0)
    return max(0, round(work_us * 1e-6 / (best / n)))


def _udp_pong(port: int, cpu: int | None, rt: int | None, work_us: float = 0.0) -> None:
    pin(cpu, rt)
    turns = _turns_for(work_us) if work_us > 0.0 else 0
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    while True:
        data, addr = s.recvfrom(2048)
        if data == b"quit":
            return
        for _ in range(turns):  # the work: a CPU taken away meanwhile delays the answer
            pass
        s.sendto(data, addr)


def _udp_ping(port: int, cpu: int | None, rt: int | None, seconds: float, out: str) -> None:
    pin(cpu, rt)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(0.5)
    payload = bytes(PAYLOAD)
    lat = []
    for _ in range(200):  # wait for the pong
        try:
            s.sendto(payload, ("127.0.0.1", port))
            s.recvfrom(2048)
            break
        except TimeoutError:
            time.sleep(0.05)
    tick = time.perf_counter()
    end = tick + seconds
    while tick < end:
        tick += 0.001
        _pace(tick)
        t0 = time.perf_counter()
        s.sendto(payload, ("127.0.0.1", port))
        try:
            s.recvfrom(2048)
        except TimeoutError:
            pass  # counted with the 0.5 s it waited (never a reply in time)
        lat.append((time.perf_counter() - t0) * 1e6)
    s.sendto(b"quit", ("127.0.0.1", port))
    np.save(out, np.array(lat[100:]))


def _fri_ping(port: int, cpu: int | None, rt: int | None, seconds: float, out: str) -> None:
    """The ``udp_fri`` floor's robot: the driver's realtime loop over raw UDP, graded as the robot.

    Cycle k is sent at ``t0 + k·dt`` (wall clock, re-synchronised after an overrun of more than
    `RESYNC_PERIODS` periods, as the driver); its reply is awaited until ``reply_window·dt`` after the
    send; replies to earlier states are stale. `LinkSession` grades every cycle with the driver's
    `QualityConfig`. Saves the latencies (NaN: no reply in time) and ``<out>.json``, the grading.
    """
    pin(cpu, rt)
    dt = 1e-3
    window = TimingConfig().reply_window * dt
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.connect(("127.0.0.1", port))
    s.settimeout(0.05)
    payload = bytearray(PAYLOAD)
    for _ in range(200):  # wait for the pong
        try:
            s.send(payload)
            s.recv(2048)
            break
        except (TimeoutError, ConnectionRefusedError):
            time.sleep(0.05)
    s.setblocking(False)
    link = LinkSession(QualityConfig(), dt)
    n = round(seconds / dt)
    lat = np.full(n, np.nan)
    resyncs = 0
    tick = time.perf_counter()
    for k in range(n):
        seq = k + 1
        payload[:8] = seq.to_bytes(8, "little")
        t_pub = time.perf_counter()
        s.send(payload)
        deadline = t_pub + window
        got: float | None = None
        stale = 0
        while got is None:
            remaining = deadline - time.perf_counter()
            if remaining <= 0 or not select.select([s], [], [], remaining)[0]:
                break
            while True:
                try:
                    data = s.recv(2048)
                except BlockingIOError:
                    break
                if int.from_bytes(data[:8], "little") == seq:
                    got = time.perf_counter() - t_pub
                    lat[k] = got * 1e6
                else:
                    stale += 1
        link.cycle(got, stale)
        tick += dt
        now = time.perf_counter()
        if now > tick + RESYNC_PERIODS * dt:
            resyncs += 1
            tick = now
        _pace(tick)
    s.send(b"quit")
    np.save(out, lat)
    Path(out + ".json").write_text(json.dumps({**link.summary(), "resyncs": resyncs}))


def _bare_config(listen: str | None, connect: str | None) -> Any:
    import zenoh

    c = zenoh.Config()
    for key, value in [("mode", "peer"), ("listen/endpoints", [listen] if listen else []),
                       ("connect/endpoints", [connect] if connect else []),
                       ("scouting/multicast/enabled", False), ("scouting/gossip/enabled", False)]:
        c.insert_json5(key, json.dumps(value))
    return c


def _bare_pong(port: int, cpu: int | None, rt: int | None, callback: bool) -> None:
    """Bare Zenoh pong: answers from the subscriber callback, or from a thread blocked in recv."""
    pin(cpu, rt)
    import zenoh

    s = zenoh.open(_bare_config(f"tcp/127.0.0.1:{port}", None))
    pub = s.declare_publisher("bench/pong", express=True)
    if callback:
        import threading

        done = threading.Event()

        def answer(sample: Any) -> None:
            data = sample.payload.to_bytes()
            pub.put(data)
            if data == b"quit":
                done.set()

        cb_sub = s.declare_subscriber("bench/ping", answer)
        done.wait()
        time.sleep(0.1)
        cb_sub.undeclare()  # type: ignore[no-untyped-call]
    else:
        sub = s.declare_subscriber("bench/ping", zenoh.handlers.FifoChannel(64))
        while True:
            data = sub.recv().payload.to_bytes()
            pub.put(data)
            if data == b"quit":
                break
        time.sleep(0.1)
        sub.undeclare()  # type: ignore[no-untyped-call]
    s.close()  # type: ignore[no-untyped-call]


def _bare_ping(port: int, cpu: int | None, rt: int | None, seconds: float, out: str) -> None:
    """Bare Zenoh ping: put, then block in the FIFO channel's recv for the answer."""
    pin(cpu, rt)
    import zenoh

    s = zenoh.open(_bare_config(None, f"tcp/127.0.0.1:{port}"))
    pub = s.declare_publisher("bench/ping", express=True)
    sub = s.declare_subscriber("bench/pong", zenoh.handlers.FifoChannel(64))
    for _ in range(400):
        pub.put(b"probe")
        time.sleep(0.02)
        if sub.try_recv() is not None:
            break
    time.sleep(0.2)
    while sub.try_recv() is not None:
        pass
    lat = []
    tick = time.perf_counter()
    end = tick + seconds
    k = 0
    while tick < end:
        tick += 0.001
        _pace(tick)
        k += 1
        key = k.to_bytes(8, "little")
        payload = key + bytes(PAYLOAD - 8)
        t0 = time.perf_counter()
        pub.put(payload)
        while sub.recv().payload.to_bytes()[:8] != key:
            pass
        lat.append((time.perf_counter() - t0) * 1e6)
    pub.put(b"quit")
    sub.recv()
    s.close()  # type: ignore[no-untyped-call]
    np.save(out, np.array(lat[100:]))


def _zenoh_pong(port: int, cpu: int | None, rt: int | None, spin: float, lowlatency: bool = False) -> None:
    """Project-layer pong: the controller's path (session from `BusConfig`, answering in the callback)."""
    pin(cpu, rt)
    import threading

    from service.bus.session import BusConfig, open_session
    from service.nodes.process import set_timer_slack

    set_timer_slack()
    s = open_session(BusConfig(listen=[f"tcp/127.0.0.1:{port}"], lowlatency=lowlatency))
    pub = s.declare_publisher("bench/pong", express=True)
    done = threading.Event()
    lock = threading.Lock()

    def answer(sample: Any) -> None:
        with lock:
            data = sample.payload.to_bytes()
            pub.put(data)
            if data == b"quit":
                done.set()

    sub = s.declare_subscriber("bench/ping", answer)
    while not done.wait(0.005):  # the controller's main loop keeps house every 5 ms
        with lock:
            pass
    time.sleep(0.1)
    sub.undeclare()  # type: ignore[no-untyped-call]
    s.close()  # type: ignore[no-untyped-call]


def _zenoh_ping(port: int, cpu: int | None, rt: int | None, spin: float, seconds: float, out: str,
                lowlatency: bool = False) -> None:
    """Project-layer ping: the driver's path (`Inbox` with a deadline, optional spin)."""
    pin(cpu, rt)
    from service.bus.inbox import Inbox
    from service.bus.session import BusConfig, open_session
    from service.nodes.process import set_timer_slack, sleep_until

    set_timer_slack()
    s = open_session(BusConfig(connect=[f"tcp/127.0.0.1:{port}"], lowlatency=lowlatency))
    pub = s.declare_publisher("bench/ping", express=True)
    inbox = Inbox(s, "bench/pong", keep_newest=False)
    for _ in range(200):
        pub.put(b"probe")
        if inbox.recv(time.perf_counter() + 0.05) is not None:
            break
    time.sleep(0.2)
    while inbox.poll() is not None:
        pass
    lat = []
    tick = time.perf_counter()
    end = tick + seconds
    k = 0
    while tick < end:
        tick += 0.001
        inbox.arm(tick + 0.0009)  # announced while idle, as the driver does
        sleep_until(tick)
        k += 1
        payload = k.to_bytes(8, "little") + bytes(PAYLOAD - 8)
        t0 = time.perf_counter()
        pub.put(payload)
        while True:
            smp = inbox.recv(t0 + 0.0009, spin=spin)
            if smp is None or smp.payload.to_bytes()[:8] == payload[:8]:
                break
        if smp is not None:
            lat.append((time.perf_counter() - t0) * 1e6)
    pub.put(b"quit")
    np.save(out, np.array(lat[100:]))


FLOORS = ("udp", "udp_work", "udp_fri", "udp_fri_work", "bare", "bare_cb", "zenoh")
"""Floors: raw UDP; raw UDP with work before each answer; the driver's loop over raw UDP graded as
the robot grades a controller, without and with the work; bare Zenoh (pong blocked in recv); bare
Zenoh answering in the callback; the project's bus layer."""


def run_floor(kind: str, drv_cpu: int | None, ctl_cpu: int | None, spin: float, rt: int | None,
              seconds: float, tmp: Path, lowlatency: bool = False, work_us: float = 0.0) -> dict[str, Any]:
    port = free_port()
    out = tmp / f"floor_{kind}.npy"
    me = [sys.executable, str(Path(__file__).resolve()), "_child"]

    def child(name: str, **kw: Any) -> list[str]:
        return [*me, name, json.dumps(kw)]

    if kind in ("udp", "udp_work"):
        srv = subprocess.Popen(child("udp_pong", port=port, cpu=ctl_cpu, rt=rt,
                                     work_us=work_us if kind == "udp_work" else 0.0))
        cli = child("udp_ping", port=port, cpu=drv_cpu, rt=rt, seconds=seconds, out=str(out))
    elif kind in ("udp_fri", "udp_fri_work"):
        srv = subprocess.Popen(child("udp_pong", port=port, cpu=ctl_cpu, rt=rt,
                                     work_us=work_us if kind == "udp_fri_work" else 0.0))
        cli = child("fri_ping", port=port, cpu=drv_cpu, rt=rt, seconds=seconds, out=str(out))
    elif kind in ("bare", "bare_cb"):
        srv = subprocess.Popen(child("bare_pong", port=port, cpu=ctl_cpu, rt=rt, callback=kind == "bare_cb"))
        cli = child("bare_ping", port=port, cpu=drv_cpu, rt=rt, seconds=seconds, out=str(out))
    else:
        srv = subprocess.Popen(child("zenoh_pong", port=port, cpu=ctl_cpu, rt=rt, spin=spin,
                                     lowlatency=lowlatency))
        cli = child("zenoh_ping", port=port, cpu=drv_cpu, rt=rt, spin=spin, seconds=seconds, out=str(out),
                    lowlatency=lowlatency)
    try:
        subprocess.run(cli, check=True, timeout=seconds + 60)
        with contextlib.suppress(subprocess.TimeoutExpired):
            srv.wait(timeout=10)  # a pong behind a backlog may never see "quit": killed below
    finally:
        if srv.poll() is None:
            srv.kill()
            srv.wait()
    lat = np.load(out)
    res: dict[str, Any] = stats_us(lat[np.isfinite(lat)])
    graded = Path(str(out) + ".json")
    if graded.is_file():  # udp_fri: the robot's grading of every cycle
        res["fri"] = json.loads(graded.read_text())
    return res


# ---------------------------------------------------------------------- the cell


def write_cell(tmp: Path, scenario: Path, solver: dict[str, Any], mode: str, drv_cpu: int | None,
               ctl_cpu: int | None, spin: float, tag: str, rt: int | None = None, lead: float = 0.0,
               controller_rt: bool = True, stack: str = "two", lowlatency: bool = False,
               cross_bus: bool = False, every: dict[str, int] | None = None) -> Path:
    sc = yaml.safe_load(scenario.read_text(encoding="utf-8"))
    sc["robot"] = str((scenario.parent / sc["robot"]).resolve())
    sc["controller"]["solver"] = solver
    if solver["kind"] == "dcts" or stack == "two":
        # DCTS takes one joint-space task, the last one, and OSC only: keep the stack up to the
        # first joint-space task, made an OSC posture
        tasks = sc["controller"]["tasks"]
        joint = ("joint_posture", "joint_damping")
        first = next((i for i, t in enumerate(tasks) if t["kind"] in joint), None)
        if first is not None:
            last = {"kind": "joint_posture", "name": tasks[first].get("name", "posture"), "stiffness": 20.0,
                    "damping_ratio": 1.0}
            sc["controller"]["tasks"] = [*tasks[:first], last]
    sc["name"] = f"{sc['name']}_{solver['kind']}"
    sc_path = tmp / f"scenario_{tag}.yaml"
    sc_path.write_text(yaml.safe_dump(sc, sort_keys=False), encoding="utf-8")
    drv: dict[str, Any] = {"listen": [f"tcp/127.0.0.1:{free_port()}"]}
    ctl: dict[str, Any] = {"listen": [f"tcp/127.0.0.1:{free_port()}"]}
    if drv_cpu is not None:
        drv["cpu"] = [drv_cpu]
    if ctl_cpu is not None:
        ctl["cpu"] = [ctl_cpu]
    if cross_bus and drv_cpu is not None and ctl_cpu is not None:
        drv["bus_cpu"], ctl["bus_cpu"] = [ctl_cpu], [drv_cpu]
    if rt is not None:
        drv["rt_priority"] = rt
        if controller_rt:
            ctl["rt_priority"] = rt
    cell = {"name": "bench", "timing": {"mode": mode, "spin": spin, "spin_lead": lead},
            "robots": [{"name": "iiwa", "scenario": str(sc_path), "driver": drv, "controller": ctl,
                        **(every or {})}],
            "monitor": {"enabled": False}}
    if lowlatency:
        cell["bus"] = {"lowlatency": True}
    path = tmp / f"cell_{tag}.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False), encoding="utf-8")
    return path


def check_scenario(cell: Path) -> str:
    """"" if the cell's scenario loads, else the error."""
    scenario = yaml.safe_load(cell.read_text())["robots"][0]["scenario"]
    p = subprocess.run([sys.executable, "-m", "service.cli", "scenario", "check", scenario],
                       capture_output=True, text=True)
    return "" if p.returncode == 0 else (p.stderr.strip() or p.stdout.strip())


def run_cell(cell: Path, tmp: Path, tag: str, driver_args: list[str], timeout: float,
             cycle_cpus: tuple[int, int] | None = None) -> dict[str, Any]:
    """Run a driver and a controller process on ``cell``; their summaries, latencies and, with
    ``cycle_cpus`` (the driver's and the controller's CPU), the attribution of every bad cycle
    from their cycle logs and the steal on those CPUs (`service.nodes.cycle_report`)."""
    phri = [sys.executable, "-m", "service.cli"]
    summary = tmp / f"summary_{tag}.json"
    lat = tmp / f"latency_{tag}.npy"
    log = (tmp / f"{tag}.log").open("ab")
    ctl_summary = tmp / f"controller_{tag}.json"
    drv_cycles, ctl_cycles = tmp / f"cycles_driver_{tag}.npy", tmp / f"cycles_controller_{tag}.npy"
    ctl_extra = [] if cycle_cpus is None else ["--cycle-log", str(ctl_cycles)]
    drv_extra = [] if cycle_cpus is None else ["--cycle-log", str(drv_cycles)]
    sampler = None if cycle_cpus is None else StealSampler(sorted(set(cycle_cpus))).start()
    ctl = subprocess.Popen([*phri, "controller", str(cell), "--summary", str(ctl_summary), *ctl_extra],
                           stdout=log, stderr=log)
    drv = subprocess.Popen([*phri, "driver", str(cell), *driver_args, "--summary", str(summary),
                            "--latency-log", str(lat), *drv_extra], stdout=log, stderr=log)
    try:
        try:
            drv.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            print(f"  {tag}: no end after {timeout:.0f} s (the session never ran long enough)", flush=True)
    finally:
        for p in (drv, ctl):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        log.close()
    steal = None if sampler is None else sampler.stop()
    st: dict[str, Any] = json.loads(summary.read_text())
    if cycle_cpus is not None and steal is not None and drv_cycles.is_file() and ctl_cycles.is_file():
        cpus = sorted(set(cycle_cpus))
        dt = 1e-3  # the scenarios' period; grading and window are the configs' defaults
        th = Thresholds(late=QualityConfig().late_fraction * dt, window=TimingConfig().reply_window * dt)
        st["attribution"] = attribute_logs(drv_cycles, ctl_cycles, steal, cpus, *cycle_cpus, thresholds=th)
        steal_path = tmp / f"steal_{tag}.npy"  # rows: t, driver CPU, controller CPU (cycle_report.py)
        cols = [0, 1 + cpus.index(cycle_cpus[0]), 1 + cpus.index(cycle_cpus[1])]
        np.save(steal_path, steal[:, cols])
        st["cycle_logs"] = {"driver": str(drv_cycles), "controller": str(ctl_cycles),
                            "steal": str(steal_path)}
    st["latency_all_us"] = stats_us(np.load(lat))
    if ctl_summary.is_file():
        c = json.loads(ctl_summary.read_text())
        keys = ("dispatch", "compute_us", "reply_us", "late", "backlog_skips", "lead_polls", "skipped",
                "cycles", "gc")
        st["controller_summary"] = {k: c.get(k) for k in keys}
    return st


def realtime_result(st: dict[str, Any]) -> dict[str, Any]:
    rc = st["robot_counters"]
    cycles = max(1, st["cycles"])
    qc = st["quality_cycles"]
    total_q = max(1, sum(qc.values()))
    return {
        "latency_us": st["latency_all_us"],
        "late_fraction": rc["late"] / cycles,
        "missed_fraction": rc["missed"] / cycles,
        "session_drops": rc["session_ended"],
        "quality_fraction": {k: v / total_q for k, v in qc.items()},
        "commanding_fraction": st["session_cycles"]["COMMANDING_ACTIVE"] / cycles,
        "overruns": st["overruns"],
        "resyncs": st["resyncs"],
        "cycles": st["cycles"],
        "driver_gc": st.get("gc"),
        "controller": st.get("controller_summary"),
        "attribution": st.get("attribution"),
        "cycle_logs": st.get("cycle_logs"),
    }


def main() -> int:
    if len(sys.argv) == 4 and sys.argv[1] == "_child":
        children: dict[str, Callable[..., None]] = {
                    "udp_pong": _udp_pong, "udp_ping": _udp_ping, "fri_ping": _fri_ping,
                    "zenoh_pong": _zenoh_pong, "zenoh_ping": _zenoh_ping, "bare_pong": _bare_pong,
                    "bare_ping": _bare_ping}
        children[sys.argv[2]](**json.loads(sys.argv[3]))
        return 0
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of commanding per realtime run")
    ap.add_argument("--floor-seconds", type=float, default=10.0, help="seconds per ping-pong floor")
    ap.add_argument("--floors", default=",".join(FLOORS), help=f"comma-separated floors of {FLOORS}")
    ap.add_argument("--floor-work", type=float, default=150.0,
                    help="udp_work floor: the pong's work before each answer [µs] (about the cell's "
                         "controller compute)")
    ap.add_argument("--solvers", default="augmented,dcts", help="comma-separated solver kinds")
    ap.add_argument("--stack", choices=("two", "scenario"), default="two",
                    help="two: every solver runs the scenario's tasks up to an OSC posture; "
                         "scenario: its own stack")
    ap.add_argument("--placements", default="none,split,same",
                    help="comma-separated: none, split, same, split-spin, same-spin, split-lead "
                         "(each with an optional -rt or -drt)")
    ap.add_argument("--lead", type=float, default=LEAD, help="timing.spin_lead of split-lead placements [s]")
    ap.add_argument("--lowlatency", action="store_true", help="the cells use Zenoh's low-latency transport")
    ap.add_argument("--diag-every", type=int, default=None,
                    help="the controller's diagnostics every N-th cycle (default: the cell's default)")
    ap.add_argument("--truth-every", type=int, default=None,
                    help="the driver's ground truth every N-th cycle, 0: never (default: the cell's default)")
    ap.add_argument("--lockstep-cycles", type=int, default=5000,
                    help="cycles per lockstep run (0: no lockstep runs)")
    ap.add_argument("--lockstep-placements", default="split,same", help="placements of the lockstep runs")
    ap.add_argument("--cycle-logs", action="store_true",
                    help="realtime runs: log every cycle in both processes, sample the host's steal "
                         "time, and attribute every bad cycle (robot side, state late, compute late)")
    ap.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_cell")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="bench_cell_"))
    results: dict[str, Any] = {"duration_s": a.duration, "cpus": sorted(os.sched_getaffinity(0)),
                               "load_avg_start": os.getloadavg(), "realtime": {}, "floors": {},
                               "lockstep": {}, "host": HostSettings.read().as_dict()}
    solvers = [s for s in a.solvers.split(",") if s]
    every = {k: v for k, v in (("diag_every", a.diag_every), ("truth_every", a.truth_every)) if v is not None}
    results["every"] = every
    results["floor_work_us"] = a.floor_work
    for placement in [p for p in a.placements.split(",") if p]:
        drv_cpu, ctl_cpu, spin, rt = placement_cpus(placement)
        floors = {}
        for kind in [f for f in a.floors.split(",") if f]:
            floors[f"{kind}_rtt_us"] = run_floor(kind, drv_cpu, ctl_cpu, spin, rt, a.floor_seconds, tmp,
                                                 lowlatency=a.lowlatency and kind == "zenoh",
                                                 work_us=a.floor_work)
            print(f"[{placement}] floor {kind}: {json.dumps(floors[f'{kind}_rtt_us'])}", flush=True)
        results["floors"][placement] = floors
        for solver in solvers:
            tag = f"rt_{placement}_{solver}"
            cell = write_cell(tmp, a.scenario, {"kind": solver}, "realtime", drv_cpu, ctl_cpu, spin, tag, rt,
                              placement_lead(placement, a.lead), controller_rt=not placement.endswith("-drt"),
                              stack=a.stack, lowlatency=a.lowlatency,
                              cross_bus=placement_cross_bus(placement), every=every)
            err = check_scenario(cell)
            if err:
                results["realtime"][f"{placement}/{solver}"] = {"skipped": err[-300:]}
                print(f"[{placement}] {solver}: skipped: {err[-300:]}", flush=True)
                continue
            own = sorted(os.sched_getaffinity(0))  # unpinned processes: steal of the first two CPUs
            cpus = (own[0] if drv_cpu is None else drv_cpu, own[1 % len(own)] if ctl_cpu is None else ctl_cpu)
            st = run_cell(cell, tmp, tag, ["--duration", str(a.duration)], timeout=a.duration * 2 + 30,
                          cycle_cpus=cpus if a.cycle_logs else None)
            res = realtime_result(st)
            results["realtime"][f"{placement}/{solver}"] = res
            print(f"[{placement}] {solver}: {json.dumps(res)}", flush=True)
    for placement in [p for p in a.lockstep_placements.split(",") if p and a.lockstep_cycles > 0]:
        drv_cpu, ctl_cpu, spin, rt = placement_cpus(placement)
        for solver in solvers:
            tag = f"ls_{placement}_{solver}"
            cell = write_cell(tmp, a.scenario, {"kind": solver}, "lockstep", drv_cpu, ctl_cpu, spin, tag, rt,
                              stack=a.stack, lowlatency=a.lowlatency, every=every)
            if check_scenario(cell):
                results["lockstep"][f"{placement}/{solver}"] = {"skipped": True}
                continue
            st = run_cell(cell, tmp, tag, ["--cycles", str(a.lockstep_cycles)],
                          timeout=a.lockstep_cycles * 0.05 + 120)
            wall = st["wall_end"] - st["wall_first_active"]
            res = {"cycles": st["commanding_cycles"], "wall_s": wall,
                   "real_time_factor": st["commanding_cycles"] * 1e-3 / wall if wall > 0 else 0.0,
                   "missed": st["missed"], "resent": st["resent"]}
            results["lockstep"][f"{placement}/{solver}"] = res
            print(f"[lockstep {placement}] {solver}: {json.dumps(res)}", flush=True)
    results["load_avg_end"] = os.getloadavg()
    path = a.out / "results.json"
    path.write_text(json.dumps(results, indent=2))
    print(f"results: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
