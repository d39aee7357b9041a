"""Network namespaces joined by an impaired link, for the network-fault tests of the cell.

Three namespaces made (and deleted) by the test itself, with addresses of a private test range
that exists only inside them (no default route anywhere, so nothing leaves them)::

    drv ns                      router ns                         ctl ns
    10.199.0.1/30 --veth-- 10.199.0.2/30 | 10.199.0.5/30 --veth-- 10.199.0.6/30
                                      impairment

The router forwards every packet between the two links through an impairment:

- ``tc netem`` on both router interfaces when the kernel has the netem qdisc;
- otherwise a TUN device in the router namespace: policy routing hands every packet that arrives
  on either link to it, and a small process (``python netns_helpers.py impair``, the same delay /
  loss / partition semantics as netem, per packet) writes it back, whereupon the kernel forwards it
  on to its destination. Real IP packets, so TCP's own retransmission and the Zenoh transport
  react as they would to netem.

``NetFaults.set(delay_ms=..., loss=..., partition=...)`` changes the impairment of both
directions at once; ``clear()`` restores a clean link.

Run as a script (inside the router namespace): ``impair --tun NAME --max-seconds S`` reads
commands from standard input, one per line (``delay <ms>``, ``loss <fraction>``, ``partition``,
``clear``, ``stats``, ``quit``), and ends by itself after ``S`` seconds or at end of input.
"""

from __future__ import annotations

import contextlib
import fcntl
import heapq
import json
import os
import random
import select
import shutil
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

DRIVER_IP = "10.199.0.1"
ROUTER_DRV_IP = "10.199.0.2"
ROUTER_CTL_IP = "10.199.0.5"
CONTROLLER_IP = "10.199.0.6"

_TUNSETIFF = 0x400454CA
_IFF_TUN = 0x0001
_IFF_NO_PI = 0x1000


def _run(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(args), capture_output=True, text=True, check=check, timeout=10)


def unavailable() -> str | None:
    """Why namespaces with veth links cannot be made here (None: they can)."""
    if sys.platform != "linux":
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces with veth links need root (CAP_NET_ADMIN in the initial namespace)"
    if shutil.which("ip") is None:
        return "the 'ip' command (iproute2) is not installed"
    name = f"phri_probe{os.getpid()}"
    r = _run("ip", "netns", "add", name, check=False)
    if r.returncode != 0:
        return f"'ip netns add' is not permitted here: {r.stderr.strip()}"
    _run("ip", "netns", "del", name, check=False)
    return None


def netem_available() -> bool:
    """The kernel has the netem qdisc (tried on the loopback of a scratch namespace)."""
    if shutil.which("tc") is None:
        return False
    name = f"phri_qd{os.getpid()}"
    if _run("ip", "netns", "add", name, check=False).returncode != 0:
        return False
    try:
        r = _run("ip", "netns", "exec", name, "tc", "qdisc", "add", "dev", "lo", "root", "netem",
                 "delay", "1ms", check=False)
        return r.returncode == 0
    finally:
        _run("ip", "netns", "del", name, check=False)


def tun_available() -> bool:
    """``/dev/net/tun`` exists (the userspace impairment needs it)."""
    return os.path.exists("/dev/net/tun")


@dataclass(frozen=True)
class Namespaces:
    """Names of the three namespaces and the router's devices."""

    drv: str
    router: str
    ctl: str
    r_drv: str
    r_ctl: str
    tun: str

    def exec_prefix(self, ns: str) -> list[str]:
        """The argv prefix that runs a command inside namespace ``ns``."""
        return ["ip", "netns", "exec", ns]


class NetFaults:
    """The impaired link between the driver and the controller namespaces.

    Args:
        backend: ``netem`` or ``tun`` (see the module docstring).
        max_seconds: Longest life of the userspace impairment process [s].
    """

    def __init__(self, backend: str, *, max_seconds: float = 300.0) -> None:
        if backend not in ("netem", "tun"):
            raise ValueError(f"backend: expected 'netem' or 'tun', got {backend!r}")
        self.backend = backend
        self.max_seconds = max_seconds
        tag = f"{os.getpid() % 100000}"
        self.ns = Namespaces(drv=f"phri{tag}d", router=f"phri{tag}r", ctl=f"phri{tag}c", r_drv=f"pr{tag}d",
                             r_ctl=f"pr{tag}c", tun=f"pt{tag}")
        self._impair: subprocess.Popen[str] | None = None
        self.history: list[tuple[float, str]] = []

    # ------------------------------------------------------------------ set up / tear down

    def up(self) -> None:
        """Make the namespaces, links, addresses, routes and the impairment."""
        ns = self.ns
        for name in (ns.drv, ns.router, ns.ctl):
            _run("ip", "netns", "add", name)
        _run("ip", "link", "add", "phri_vd", "netns", ns.drv, "type", "veth", "peer", "name", ns.r_drv,
             "netns", ns.router)
        _run("ip", "link", "add", "phri_vc", "netns", ns.ctl, "type", "veth", "peer", "name", ns.r_ctl,
             "netns", ns.router)
        ipn = ("ip", "-n")
        _run(*ipn, ns.drv, "addr", "add", f"{DRIVER_IP}/30", "dev", "phri_vd")
        _run(*ipn, ns.ctl, "addr", "add", f"{CONTROLLER_IP}/30", "dev", "phri_vc")
        _run(*ipn, ns.router, "addr", "add", f"{ROUTER_DRV_IP}/30", "dev", ns.r_drv)
        _run(*ipn, ns.router, "addr", "add", f"{ROUTER_CTL_IP}/30", "dev", ns.r_ctl)
        links = ((ns.drv, "phri_vd"), (ns.ctl, "phri_vc"), (ns.router, ns.r_drv), (ns.router, ns.r_ctl))
        for name, dev in links:
            _run(*ipn, name, "link", "set", dev, "up")
            _run(*ipn, name, "link", "set", "lo", "up")
        # only the two /30 links: no default route, nothing leaves the namespaces
        _run(*ipn, ns.drv, "route", "add", "10.199.0.4/30", "via", ROUTER_DRV_IP)
        _run(*ipn, ns.ctl, "route", "add", "10.199.0.0/30", "via", ROUTER_CTL_IP)
        self._sysctl(ns.router, "net.ipv4.ip_forward", "1")
        for conf in ("all", "default", ns.r_drv, ns.r_ctl):
            self._sysctl(ns.router, f"net.ipv4.conf.{conf}.rp_filter", "0")
        if self.backend == "tun":
            self._start_tun()

    def _sysctl(self, ns: str, key: str, value: str) -> None:
        _run("ip", "netns", "exec", ns, "sysctl", "-q", "-w", f"{key}={value}")

    def _start_tun(self) -> None:
        ns = self.ns
        self._impair = subprocess.Popen(
            [*ns.exec_prefix(ns.router), sys.executable, str(Path(__file__).resolve()), "impair",
             "--tun", ns.tun, "--max-seconds", repr(self.max_seconds)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            start_new_session=True)
        if self._impair.stdout is None:
            raise RuntimeError("impairment process without a pipe")
        ready = self._impair.stdout.readline().strip()
        if ready != "ready":
            raise RuntimeError(f"impairment process did not start: {ready!r}")
        ipn = ("ip", "-n", ns.router)
        _run(*ipn, "link", "set", ns.tun, "up")
        self._sysctl(ns.router, f"net.ipv4.conf.{ns.tun}.rp_filter", "0")
        _run(*ipn, "route", "add", "default", "dev", ns.tun, "table", "100")
        _run(*ipn, "rule", "add", "iif", ns.r_drv, "lookup", "100")
        _run(*ipn, "rule", "add", "iif", ns.r_ctl, "lookup", "100")

    def down(self) -> dict[str, int]:
        """Stop the impairment and delete the namespaces (their links go with them).

        Returns:
            The impairment process's packet counters (empty for netem).
        """
        stats: dict[str, int] = {}
        p = self._impair
        if p is not None and p.poll() is None:
            with contextlib.suppress(OSError, ValueError, RuntimeError):
                stats = self._command("stats", reply=True)
            with contextlib.suppress(OSError, ValueError, RuntimeError):
                self._command("quit")
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)
        for name in (self.ns.drv, self.ns.router, self.ns.ctl):
            _run("ip", "netns", "del", name, check=False)
        return stats

    # ------------------------------------------------------------------ faults

    def _command(self, line: str, *, reply: bool = False) -> dict[str, int]:
        p = self._impair
        if p is None or p.stdin is None or p.stdout is None:
            raise RuntimeError("no impairment process")
        p.stdin.write(line + "\n")
        p.stdin.flush()
        if not reply:
            return {}
        out: dict[str, int] = json.loads(p.stdout.readline())
        return out

    def set(self, *, delay_ms: float = 0.0, loss: float = 0.0, partition: bool = False) -> float:
        """Impair both directions; returns the time it took effect (``time.perf_counter()``).

        Args:
            delay_ms: One-way delay added to every packet [ms].
            loss: Fraction of packets dropped at random, in [0, 1].
            partition: Drop every packet (a cut link).
        """
        if self.backend == "netem":
            if partition:
                args = ["loss", "100%"]
            else:
                args = [*(["delay", f"{delay_ms}ms"] if delay_ms else []),
                        *(["loss", f"{100 * loss}%"] if loss else [])] or ["delay", "0ms"]
            for dev in (self.ns.r_drv, self.ns.r_ctl):
                _run("ip", "netns", "exec", self.ns.router, "tc", "qdisc", "replace", "dev", dev, "root",
                     "netem", *args)
        else:
            self._command("clear")
            if partition:
                self._command("partition")
            if delay_ms:
                self._command(f"delay {delay_ms}")
            if loss:
                self._command(f"loss {loss}")
        t = time.perf_counter()
        self.history.append((t, f"delay={delay_ms}ms loss={loss} partition={partition}"))
        return t

    def clear(self) -> float:
        """A clean link again; returns the time it took effect."""
        if self.backend == "netem":
            for dev in (self.ns.r_drv, self.ns.r_ctl):
                _run("ip", "netns", "exec", self.ns.router, "tc", "qdisc", "del", "dev", dev, "root",
                     check=False)
        else:
            self._command("clear")
        t = time.perf_counter()
        self.history.append((t, "clear"))
        return t


@contextlib.contextmanager
def impaired_link(backend: str | None = None) -> Iterator[NetFaults]:
    """Namespaces joined by an impaired link (netem when available, else TUN); always removed."""
    if backend is None:
        backend = "netem" if netem_available() else "tun"
    nf = NetFaults(backend)
    try:
        nf.up()
        yield nf
    finally:
        nf.down()


class NsProc:
    """A ``phri`` process inside a namespace, with its log file (ends on `stop`)."""

    def __init__(self, name: str, ns_prefix: list[str], args: list[str], log_dir: Path) -> None:
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        self._log: IO[bytes] = self.log_path.open("ab")
        self.p = subprocess.Popen([*ns_prefix, sys.executable, "-m", "service.cli", *args], stdout=self._log,
                                  stderr=subprocess.STDOUT, start_new_session=True)

    def alive(self) -> bool:
        return self.p.poll() is None

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text(encoding="utf-8", errors="replace")

    def wait(self, timeout: float) -> int:
        return self.p.wait(timeout=timeout)

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGTERM, then SIGKILL of its process group if it does not end."""
        if self.p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.p.pid, signal.SIGTERM)
            try:
                self.p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.p.pid, signal.SIGKILL)
                self.p.wait(timeout=timeout)
        self._log.close()
        return self.p.returncode


# ---------------------------------------------------------------------- the userspace impairment


class _Impairment:
    """Per-packet delay, random loss and partition between a TUN device's read and write."""

    def __init__(self, fd: int, seed: int = 0) -> None:
        self.fd = fd
        self.delay = 0.0
        self.loss = 0.0
        self.partition = False
        self.rng = random.Random(seed)
        self.queue: list[tuple[float, int, bytes]] = []
        self.seq = 0
        self.counts = {"packets": 0, "forwarded": 0, "dropped_loss": 0, "dropped_partition": 0,
                       "delayed": 0}

    def command(self, line: str) -> str | None:
        """Apply one control line; returns a reply line or None."""
        parts = line.split()
        if not parts:
            return None
        if parts[0] == "delay":
            self.delay = float(parts[1]) * 1e-3
        elif parts[0] == "loss":
            self.loss = float(parts[1])
        elif parts[0] == "partition":
            self.partition = True
        elif parts[0] == "clear":
            self.delay, self.loss, self.partition = 0.0, 0.0, False
            self.flush(time.perf_counter(), force=True)
        elif parts[0] == "stats":
            return json.dumps(self.counts)
        return None

    def packet(self, data: bytes, now: float) -> None:
        self.counts["packets"] += 1
        if self.partition:
            self.counts["dropped_partition"] += 1
            return
        if self.loss and self.rng.random() < self.loss:
            self.counts["dropped_loss"] += 1
            return
        if self.delay > 0.0:
            self.counts["delayed"] += 1
            heapq.heappush(self.queue, (now + self.delay, self.seq, data))
            self.seq += 1
            return
        self._write(data)

    def _write(self, data: bytes) -> None:
        with contextlib.suppress(OSError):
            os.write(self.fd, data)
            self.counts["forwarded"] += 1

    def flush(self, now: float, *, force: bool = False) -> None:
        while self.queue and (force or self.queue[0][0] <= now):
            self._write(heapq.heappop(self.queue)[2])

    def timeout(self, now: float) -> float:
        return max(0.0, self.queue[0][0] - now) if self.queue else 0.05


def _impair_main(tun: str, max_seconds: float) -> int:
    fd = os.open("/dev/net/tun", os.O_RDWR)
    fcntl.ioctl(fd, _TUNSETIFF, struct.pack("16sH", tun.encode(), _IFF_TUN | _IFF_NO_PI))
    os.set_blocking(fd, False)
    with contextlib.suppress(OSError, AttributeError):  # ahead of the cell's SCHED_FIFO processes
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(60))
    stdin = sys.stdin.fileno()
    imp = _Impairment(fd)
    print("ready", flush=True)
    end = time.monotonic() + max_seconds
    pending = b""
    while time.monotonic() < end:
        now = time.perf_counter()
        readable, _, _ = select.select([fd, stdin], [], [], imp.timeout(now))
        now = time.perf_counter()
        if fd in readable:
            for _ in range(64):
                try:
                    data = os.read(fd, 65536)
                except BlockingIOError:
                    break
                imp.packet(data, now)
        if stdin in readable:
            chunk = os.read(stdin, 4096)
            if not chunk:
                break
            pending += chunk
            while b"\n" in pending:
                line, pending = pending.split(b"\n", 1)
                text = line.decode().strip()
                if text == "quit":
                    return 0
                reply = imp.command(text)
                if reply is not None:
                    print(reply, flush=True)
        imp.flush(time.perf_counter())
    return 0


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="userspace netem between a TUN device's read and write")
    sub = ap.add_subparsers(dest="cmd", required=True)
    im = sub.add_parser("impair")
    im.add_argument("--tun", required=True)
    im.add_argument("--max-seconds", type=float, default=300.0)
    a = ap.parse_args()
    sys.exit(_impair_main(a.tun, a.max_seconds))
