"""Helpers of the cell tests: cell files on loopback ports and child processes that always end."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from drivers.fri import protocol as fri
from drivers.fri.wire import encode_monitoring
from service.bus.ports import free_port
from service.nodes.process import kill_with_stacks

HERE = Path(__file__).resolve().parent
DATA = HERE / "data"
POSTURE = DATA / "posture.yaml"




def write_cell(folder: Path, *, scenario: Path = POSTURE, mode: str = "lockstep", monitor: bool = False,
               timing: dict[str, Any] | None = None, robot: dict[str, Any] | None = None,
               extra: dict[str, Any] | None = None) -> Path:
    """Write a one-robot cell on fresh loopback ports; returns its path (see `endpoints`)."""
    ports = [free_port() for _ in range(3)]
    cell: dict[str, Any] = {
        "name": "cell",
        "timing": {"mode": mode, **(timing or {})},
        "robots": [{
            "name": "iiwa",
            "scenario": str(scenario),
            "driver": {"listen": [f"tcp/127.0.0.1:{ports[0]}"]},
            "controller": {"listen": [f"tcp/127.0.0.1:{ports[1]}"]},
            **(robot or {}),
        }],
        "monitor": {"enabled": monitor, "process": {"listen": [f"tcp/127.0.0.1:{ports[2]}"]},
                    "output": "rrd", "rrd": str(folder / "cell.rrd")},
        **(extra or {}),
    }
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False), encoding="utf-8")
    return path


class Proc:
    """A ``phri`` child process with its log file."""

    def __init__(self, name: str, args: list[str], log_dir: Path) -> None:
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        self._log = self.log_path.open("ab")
        self.p = subprocess.Popen([sys.executable, "-m", "service.cli", *args], stdout=self._log,
                                  stderr=subprocess.STDOUT, start_new_session=True)

    @property
    def pid(self) -> int:
        return self.p.pid

    def alive(self) -> bool:
        return self.p.poll() is None

    def signal(self, sig: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.p.pid, sig)

    def wait(self, timeout: float) -> int:
        return self.p.wait(timeout=timeout)

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(encoding="utf-8", errors="replace")

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGTERM (after SIGCONT); if it does not end, its threads' stacks into its log
        (SIGUSR1), then SIGKILL of its group."""
        if self.p.poll() is None:
            self.signal(signal.SIGCONT)
            self.signal(signal.SIGTERM)
            try:
                self.p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                kill_with_stacks(self.p)
                self.p.wait(timeout=timeout)
        self._log.close()
        return self.p.returncode


@contextlib.contextmanager
def processes() -> Iterator[Callable[..., Proc]]:
    """Yields ``start(name, args, log_dir)``; every process started is stopped at the end."""
    started: list[Proc] = []

    def start(name: str, args: list[str], log_dir: Path) -> Proc:
        p = Proc(name, args, log_dir)
        started.append(p)
        return p

    try:
        yield start
    finally:
        for p in reversed(started):
            p.stop()


def wait_for(pred: Callable[[], Any], timeout: float = 30.0, period: float = 0.05) -> Any:
    """Poll ``pred`` until it returns something truthy or ``timeout`` [s] passed."""
    end = time.monotonic() + timeout
    while True:
        value = pred()
        if value or time.monotonic() > end:
            return value
        time.sleep(period)


def endpoints(cell: Path) -> dict[str, str]:
    """Listen endpoint of ``driver``, ``controller`` and ``monitor`` of a cell written by `write_cell`."""
    data = yaml.safe_load(cell.read_text(encoding="utf-8"))
    r = data["robots"][0]
    return {"driver": r["driver"]["listen"][0], "controller": r["controller"]["listen"][0],
            "monitor": data["monitor"]["process"]["listen"][0]}


@contextlib.contextmanager
def client(*eps: str) -> Iterator[Any]:
    """A Zenoh session of the test connected to ``eps``."""
    from service.bus.session import BusConfig, close_session, open_session

    s = open_session(BusConfig(connect=list(eps), connect_timeout_ms=500))
    try:
        yield s
    finally:
        close_session(s)


def state_bytes(seq: int, q: Any, robot_id: int = 1) -> bytes:
    """An encoded monitoring message of a commanding robot at ``q`` [rad], robot time ``seq`` ms."""
    z = np.zeros(q.size)
    return encode_monitoring(fri.MonitoringMessage(
        seq=seq, time_sec=seq // 1000, time_nsec=(seq % 1000) * 1_000_000, sample_time=1e-3,
        session_state=fri.SessionState.COMMANDING_ACTIVE, quality=fri.ConnectionQuality.EXCELLENT,
        safety_state=fri.SafetyState.NORMAL, drive_state=fri.DriveState.ACTIVE,
        operation_mode=fri.OperationMode.AUT, control_mode=fri.ControlMode.JOINT_IMPEDANCE,
        command_mode=fri.ClientCommandMode.TORQUE,
        tracking_performance=1.0, measured_position=q, measured_torque=z, commanded_position=q,
        commanded_torque=z, external_torque=z, ipo_position=q), robot_id=robot_id)
