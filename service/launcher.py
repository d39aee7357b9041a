"""The cell's command-line processes and the launcher.

``phri driver|controller|geometry|monitor <cell.yaml>`` run one process of a cell; ``phri up
<cell.yaml>`` starts every process of the cell as a child (the geometry process when the cell
has a ``geometry`` section), watches them (a child that dies is restarted a few times), and on
SIGINT/SIGTERM stops them in a safe order: controllers first (the robots' sessions end and they
brake), then the geometry process, then drivers, then the monitor (so it records the end).
``phri status <cell.yaml>`` asks every process's status queryable.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from service.config.cell import CellConfig, load_cell, load_robot_setup
from service.errors import ConfigError
from service.nodes.process import StopFlag, kill_with_stacks

log = logging.getLogger(__name__)

STOP_ORDER = ("controller", "geometry", "driver", "monitor")
"""Roles in the order ``phri up`` stops them."""


def _cell(args: argparse.Namespace) -> CellConfig:
    """The cell of ``args.cell`` with ``--secure`` / ``--insecure`` applied."""
    cell = load_cell(args.cell)
    if getattr(args, "insecure", False):
        log.warning("INSECURE: bus authentication and access control are off (--insecure); development only")
        return cell.with_security("off")
    if getattr(args, "secure", False):
        return cell.with_security("on")
    return cell


# ---------------------------------------------------------------------- single processes


def _cmd_driver(args: argparse.Namespace) -> int:
    stop = StopFlag()
    from drivers.mujoco_fri_node import DriverNode

    cell = _cell(args)
    setup = load_robot_setup(cell, args.robot)
    cycles = args.cycles
    if cycles is None and args.duration is not None:
        cycles = math.ceil(args.duration / setup.dt - 1e-9)
    node = DriverNode(cell, setup, mode=args.mode, cycles=cycles, record=args.record,
                      latency_log=args.latency_log, summary=args.summary, cycle_log=args.cycle_log)
    return node.run(stop)


def _cmd_controller(args: argparse.Namespace) -> int:
    stop = StopFlag()
    from service.nodes.controller_node import ControllerNode

    cell = _cell(args)
    setup = load_robot_setup(cell, args.robot)
    node = ControllerNode(cell, setup, mode=args.mode, summary=args.summary, compute_log=args.compute_log,
                          cycle_log=args.cycle_log)
    return node.run(stop)


def _cmd_geometry(args: argparse.Namespace) -> int:
    stop = StopFlag()
    from geometry.node import GeometryNode

    cell = _cell(args)
    node = GeometryNode(cell, mode=args.mode, summary=args.summary, compute_log=args.compute_log)
    return node.run(stop)


def _cmd_monitor(args: argparse.Namespace) -> int:
    stop = StopFlag()
    from service.monitor.monitor import MonitorNode

    cell = _cell(args)
    output = cell.monitor.output
    if args.rrd is not None:
        output = "rrd"
    elif args.spawn:
        output = "spawn"
    elif args.connect is not None:
        output = "connect"
    node = MonitorNode(cell, output=output, rrd=args.rrd, url=args.connect)
    return node.run(stop)


# ---------------------------------------------------------------------- phri up


@dataclass
class Child:
    """One child process of the launcher."""

    name: str
    role: str
    argv: list[str]
    popen: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    started_at: float = 0.0
    log_file: IO[bytes] | None = None
    exits: list[int] = field(default_factory=list)


class Launcher:
    """Starts, watches and stops the processes of one cell.

    Args:
        cell_path: The cell YAML (passed on to the children).
        cell: The loaded cell.
        mode: Timing mode for every process (default: the cell's).
        duration: Run length [s] after the first commanding cycle (default: the cell's).
        monitor: Start the monitor (default: the cell's ``monitor.enabled``).
        max_restarts: Restarts allowed per child before the launcher gives up.
        stop_timeout: Seconds a child gets to stop after SIGTERM before SIGKILL (SIGUSR1 first:
            its threads' stacks go to its log).
        security: ``on`` / ``off``: pass ``--secure`` / ``--insecure`` to every child (None: the
            children follow the cell's ``security.mode``).
    """

    def __init__(self, cell_path: Path, cell: CellConfig, *, mode: str | None = None,
                 duration: float | None = None, monitor: bool | None = None, max_restarts: int = 3,
                 stop_timeout: float = 5.0, security: str | None = None) -> None:
        self.cell = cell
        self.max_restarts = max_restarts
        self.stop_timeout = stop_timeout
        self.duration = duration if duration is not None else cell.duration
        base = [sys.executable, "-m", "service.cli"]
        common = [] if mode is None else ["--mode", mode]
        sec = {"on": ["--secure"], "off": ["--insecure"], None: []}[security]
        common += sec
        self.children: list[Child] = []
        for r in cell.robots:
            drv = [*base, "driver", str(cell_path), "--robot", r.name, *common]
            if self.duration is not None:
                drv += ["--duration", repr(self.duration)]
            self.children.append(Child(f"{r.name}.driver", "driver", drv))
        if cell.geometry is not None:
            self.children.append(Child("geometry", "geometry", [*base, "geometry", str(cell_path), *common]))
        for r in (r for r in cell.robots if r.motion == "bus"):
            self.children.append(Child(f"{r.name}.controller", "controller",
                                       [*base, "controller", str(cell_path), "--robot", r.name, *common]))
        if cell.monitor.enabled if monitor is None else monitor:
            self.children.append(Child("monitor", "monitor", [*base, "monitor", str(cell_path), *sec]))

    def _spawn(self, child: Child) -> None:
        out: IO[bytes] | None = None
        if self.cell.log_dir is not None:
            self.cell.log_dir.mkdir(parents=True, exist_ok=True)
            if child.log_file is None:
                child.log_file = (self.cell.log_dir / f"{child.name}.log").open("ab")
            out = child.log_file
        child.popen = subprocess.Popen(child.argv, stdout=out, stderr=out, start_new_session=True)
        child.started_at = time.monotonic()
        log.info("started %s (pid %d)", child.name, child.popen.pid)

    def start(self) -> None:
        """Start every child (drivers first)."""
        for child in self.children:
            self._spawn(child)

    def watch(self, stop: StopFlag, period: float = 0.1) -> int:
        """Watch the children until stopped, a bounded run ends, or a child fails for good.

        Returns:
            0 on a clean stop or a finished run; the failing child's exit code otherwise.
        """
        while not stop:
            for child in self.children:
                p = child.popen
                if p is None or p.poll() is None:
                    continue
                code = p.returncode
                child.exits.append(code)
                if child.role == "driver" and code == 0 and self.duration is not None:
                    log.info("%s finished its run", child.name)
                    return 0
                if code == 2:
                    log.error("%s exited with a configuration error (code 2): not restarting", child.name)
                    return 2
                if child.restarts >= self.max_restarts:
                    log.error("%s exited with code %d and was restarted %d times: giving up", child.name,
                              code, child.restarts)
                    return code or 1
                child.restarts += 1
                log.warning("%s exited with code %d: restarting (%d/%d)", child.name, code, child.restarts,
                            self.max_restarts)
                self._spawn(child)
            time.sleep(period)
        log.info("launcher stopping (%s)", stop.name)
        return 0

    def stop(self) -> dict[str, int | None]:
        """Stop every child in `STOP_ORDER` (SIGTERM, then SIGKILL after ``stop_timeout``).

        A second Ctrl-C/SIGTERM while stopping kills what is left at once.
        """
        codes: dict[str, int | None] = {}
        try:
            for role in STOP_ORDER:
                group = [c for c in self.children if c.role == role and c.popen is not None]
                for c in group:
                    if c.popen is not None and c.popen.poll() is None:
                        with contextlib.suppress(ProcessLookupError):
                            c.popen.send_signal(signal.SIGTERM)
                for c in group:
                    codes[c.name] = self._reap(c)
        except KeyboardInterrupt:
            log.error("interrupted while stopping: killing every child")
            for c in self.children:
                if c.popen is not None and c.popen.poll() is None:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(c.popen.pid, signal.SIGKILL)
                    codes[c.name] = c.popen.wait()
        for c in self.children:
            if c.log_file is not None:
                c.log_file.close()
                c.log_file = None
        log.info("cell stopped: %s", codes)
        return codes

    def _reap(self, c: Child) -> int | None:
        p = c.popen
        if p is None:
            return None
        try:
            return p.wait(timeout=self.stop_timeout)
        except subprocess.TimeoutExpired:
            log.error("%s did not stop within %.1f s: killed (its threads' Python stacks are at the "
                      "end of its log)", c.name, self.stop_timeout)
            kill_with_stacks(p)
            return p.wait(timeout=self.stop_timeout)


def _cmd_up(args: argparse.Namespace) -> int:
    stop = StopFlag()
    cell = load_cell(args.cell)
    for r in cell.robots:
        load_robot_setup(cell, r.name)  # every scenario valid before anything starts
    security = _up_security(cell, insecure=args.insecure)
    launcher = Launcher(args.cell, cell, mode=args.mode, duration=args.duration,
                        monitor=False if args.no_monitor else None, security=security)
    launcher.start()
    try:
        code = launcher.watch(stop)
    finally:
        codes = launcher.stop()
    bad = {k: v for k, v in codes.items() if v not in (0, None)}
    if bad and code == 0:
        log.warning("children exited with %s", bad)
    return code


def _up_security(cell: CellConfig, *, insecure: bool) -> str:
    """``phri up``'s security: ``on`` (credentials, and certificates of a TLS cell, created when absent).

    ``off`` with ``--insecure``.
    """
    from service.bus.security import write_certs, write_credentials

    if insecure:
        msg = ("INSECURE: phri up --insecure: no bus authentication, no access control; any process "
               "that reaches the endpoints can command the robots. Development only.")
        print(f"phri: warning: {msg}", file=sys.stderr)
        log.warning(msg)
        return "off"
    if cell.security.mode == "off":
        raise ConfigError(f"cell {cell.name!r}: security.mode is 'off': phri up runs secure; "
                          "pass --insecure to run without security")
    path = cell.security.credentials
    if write_credentials(path, cell.identities()):
        log.info("created the cell's credentials %s (mode 0600)", path)
    if cell.security.transport == "tls":
        written = write_certs(cell.security.cert_dir, cell.listen_hosts(), cell=cell.name)
        if written:
            log.info("created certificates of %s in %s (keys mode 0600)", ", ".join(written),
                     cell.security.cert_dir)
    return "on"


def _cmd_credentials(args: argparse.Namespace) -> int:
    from service.bus.security import read_credentials, write_credentials

    cell = load_cell(args.cell)
    path = cell.security.credentials
    if write_credentials(path, cell.identities(), force=args.force):
        print(f"wrote {path} (users: {', '.join(cell.identities())})")
        return 0
    missing = sorted(set(cell.identities()) - set(read_credentials(path)))
    if missing:
        print(f"{path} exists but lacks {missing}: run with --force to replace it", file=sys.stderr)
        return 1
    print(f"{path} exists (use --force to replace it)")
    return 0


# ---------------------------------------------------------------------- phri status


def cell_status(cell: CellConfig, *, timeout: float = 1.0) -> dict[str, dict[str, Any]]:
    """Ask every process of ``cell`` for its status.

    Returns:
        Status key -> status of every process that answered, plus ``"alive"``: the liveliness
        tokens present, under the key ``"_alive"``.
    """
    from service.bus.keys import all_alive, all_status
    from service.bus.presence import query_alive, query_status
    from service.bus.session import close_session, open_session

    session = open_session(cell.client_bus())
    try:
        out = query_status(session, all_status(cell.name), timeout=timeout)
        out["_alive"] = {"tokens": query_alive(session, all_alive(cell.name), timeout=timeout)}
    finally:
        close_session(session)
    return out


def expected_processes(cell: CellConfig, *, monitor: bool | None = None) -> list[str]:
    """Status keys of the processes ``phri up`` would start."""
    from service.bus.keys import cell_process

    keys = []
    for r in cell.robots:
        rk = cell.keys(r)
        keys.append(rk.process("driver").status)
        if r.motion == "bus":
            keys.append(rk.process("controller").status)
    if cell.geometry is not None:
        keys.append(cell_process(cell.name, "geometry").status)
    if cell.monitor.enabled if monitor is None else monitor:
        keys.append(cell_process(cell.name, "monitor").status)
    return keys


def _fmt(status: dict[str, Any]) -> str:
    role = status.get("role", "?")
    if role == "driver":
        lat = status.get("latency_us", {})
        return (f"session {status['session_state']}, quality {status['quality']}, "
                f"safety {status['safety_state']}, "
                f"cycles {status['cycles']}, missed {status['missed']}, late {status['late_fraction']:.4%}, "
                f"latency p50/p99 {lat.get('p50')}/{lat.get('p99')} µs, controller {status['controller']}")
    if role == "controller":
        return (f"commanding {status['commanding']}, state {status['state']}, cycles {status['cycles']}, "
                f"late {status['late']}, active {status['active_constraints']}, driver {status['driver']}, "
                f"errors {len(status['errors'])}")
    if role == "geometry":
        cu = status.get("compute_us", {})
        return (f"cycles {status['cycles']}, pairs {status['pairs']}, near {status['near_pairs']}, "
                f"compute p50/p99 {cu.get('p50')}/{cu.get('p99')} µs")
    if role == "monitor":
        return f"output {status.get('output')}, rows {status.get('rows')}, robots {status.get('robots')}"
    return json.dumps(status)[:200]


def _cmd_status(args: argparse.Namespace) -> int:
    cell = _cell(args)
    st = cell_status(cell, timeout=args.timeout)
    if args.json:
        print(json.dumps(st, indent=2, default=str))
    else:
        alive = st.pop("_alive", {}).get("tokens", [])
        for key in sorted(st):
            print(f"{key}: {_fmt(st[key])}")
        print(f"alive: {', '.join(alive) if alive else '(none)'}")
    missing = [k for k in expected_processes(cell) if k not in st]
    if missing:
        print(f"no answer from: {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0


# ---------------------------------------------------------------------- registration


def add_cell_commands(sub: Any) -> None:
    """Register ``driver``, ``controller``, ``monitor``, ``up`` and ``status`` on ``sub``."""
    modes = ("realtime", "lockstep")

    def security_flags(parser: Any) -> None:
        grp = parser.add_mutually_exclusive_group()
        grp.add_argument("--secure", action="store_true",
                         help="authenticate and enforce access control (needs the credentials file)")
        grp.add_argument("--insecure", action="store_true", help="no bus security (development only)")

    d = sub.add_parser("driver", help="run a robot's driver process (MuJoCo FRI robot on the bus)")
    d.add_argument("cell", type=Path)
    d.add_argument("--robot", help="robot name (default: the only robot)")
    d.add_argument("--mode", choices=modes, help="timing mode (default: the cell's)")
    d.add_argument("--cycles", type=int, help="stop after this many commanding cycles")
    d.add_argument("--duration", type=float, help="stop after this many seconds of commanding")
    d.add_argument("--record", type=Path, help="write series.npz of the run here (needs a bound)")
    d.add_argument("--latency-log", type=Path, help="write every reply latency [µs] (.npy) here")
    d.add_argument("--summary", type=Path, help="write the final status (JSON) here")
    d.add_argument("--cycle-log", type=Path,
                   help="write one row per cycle (.npy: publish, reply arrival and send instants) here")
    security_flags(d)
    d.set_defaults(func=_cmd_driver)
    c = sub.add_parser("controller", help="run a robot's controller process")
    c.add_argument("cell", type=Path)
    c.add_argument("--robot", help="robot name (default: the only robot)")
    c.add_argument("--mode", choices=modes, help="timing mode (default: the cell's)")
    c.add_argument("--summary", type=Path, help="write the final status (JSON) here")
    c.add_argument("--compute-log", type=Path, help="write every cycle's compute time [µs] (.npy) here")
    c.add_argument("--cycle-log", type=Path,
                   help="write one row per cycle (.npy: wait, take and reply instants, compute) here")
    security_flags(c)
    c.set_defaults(func=_cmd_controller)
    g = sub.add_parser("geometry", help="run the cell's geometry (FCL critical points) process")
    g.add_argument("cell", type=Path)
    g.add_argument("--mode", choices=modes, help="timing mode (default: the cell's)")
    g.add_argument("--summary", type=Path, help="write the final status (JSON) here")
    g.add_argument("--compute-log", type=Path, help="write every cycle's compute time [µs] (.npy) here")
    security_flags(g)
    g.set_defaults(func=_cmd_geometry)
    m = sub.add_parser("monitor", help="run the Rerun monitor of a cell")
    m.add_argument("cell", type=Path)
    out = m.add_mutually_exclusive_group()
    out.add_argument("--rrd", type=Path, help="write a recording file")
    out.add_argument("--spawn", action="store_true", help="spawn a viewer")
    out.add_argument("--connect", metavar="URL", help="stream to a running viewer")
    security_flags(m)
    m.set_defaults(func=_cmd_monitor)
    u = sub.add_parser("up", help="start a whole cell; Ctrl-C stops it cleanly")
    u.add_argument("cell", type=Path)
    u.add_argument("--mode", choices=modes, help="timing mode (default: the cell's)")
    u.add_argument("--duration", type=float, help="stop after this many seconds of commanding")
    u.add_argument("--no-monitor", action="store_true", help="do not start the monitor")
    u.add_argument("--insecure", action="store_true",
                   help="development only: no bus authentication or access control (prints a warning)")
    u.set_defaults(func=_cmd_up)
    s = sub.add_parser("status", help="ask every process of a cell for its status")
    s.add_argument("cell", type=Path)
    s.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for answers")
    s.add_argument("--json", action="store_true", help="print JSON")
    security_flags(s)
    s.set_defaults(func=_cmd_status)
    k = sub.add_parser("credentials", help="create the cell's bus credentials file (user:password lines)")
    k.add_argument("cell", type=Path)
    k.add_argument("--force", action="store_true", help="replace an existing file (new passwords)")
    k.set_defaults(func=_cmd_credentials)
