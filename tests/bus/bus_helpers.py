"""Helpers of the bus tests: loopback ports, sessions and child processes that always end."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import zenoh

from service.bus.ports import free_port
from service.bus.session import BusConfig, open_session

HERE = Path(__file__).resolve().parent




def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@contextlib.contextmanager
def session(listen: list[str] | None = None, connect: list[str] | None = None) -> Iterator[zenoh.Session]:
    s = open_session(BusConfig(listen=listen or [], connect=connect or [], connect_timeout_ms=500))
    try:
        yield s
    finally:
        s.close()


@contextlib.contextmanager
def child(*args: str, timeout: float = 5.0) -> Iterator[subprocess.Popen[bytes]]:
    """Run ``python <args>`` in its own process group; kill it (and its group) on exit."""
    p = subprocess.Popen([sys.executable, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         start_new_session=True)
    try:
        yield p
    finally:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGCONT)
                os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=timeout)
        if p.stdout is not None:
            p.stdout.close()


def wait_for(pred: Callable[[], bool], timeout: float = 10.0, period: float = 0.01) -> bool:
    """Poll ``pred`` until it is true or ``timeout`` [s] passed; returns its last value."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period)
    return pred()
