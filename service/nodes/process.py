"""What every cell process shares: stop signals, stack dumps, CPU pinning, timer slack, logging."""

from __future__ import annotations

import contextlib
import ctypes
import faulthandler
import logging
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from types import FrameType

from service.errors import ConfigError

log = logging.getLogger(__name__)

_STDERR_FD = 2
"""Where SIGUSR1's stack dump goes: the process's standard error (the log of a cell process)."""


class StopFlag:
    """Becomes true on SIGTERM or SIGINT (the main loop checks it and stops cleanly).

    Installs the handlers on construction (main thread only). A second signal while stopping
    raises `KeyboardInterrupt` so a stuck shutdown can still be broken. SIGUSR1 writes every
    thread's Python stack to stderr (the process's log) and the process runs on: a process that
    no longer answers can be looked into (``kill -USR1 <pid>``).
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._handle)
        faulthandler.register(signal.SIGUSR1, file=_STDERR_FD, all_threads=True)  # fd: also in-process

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    def __bool__(self) -> bool:
        return self.signum is not None

    @property
    def name(self) -> str:
        """Name of the signal received ("" if none)."""
        return "" if self.signum is None else signal.Signals(self.signum).name


def pin_cpus(cpus: list[int] | None, *, all_threads: bool = True) -> list[int]:
    """Restrict this process to ``cpus`` (``None`` or empty: leave it); returns the CPUs now used.

    Args:
        cpus: The CPUs.
        all_threads: Every thread the process has (threads started at import, e.g. a BLAS pool,
            included), and through inheritance every later one; False: the calling thread only
            (and the threads it starts later).

    Raises:
        ConfigError: A CPU does not exist or may not be used.
    """
    if cpus:
        try:
            os.sched_setaffinity(0, set(cpus))
            if all_threads:
                for tid in _threads():
                    with contextlib.suppress(ProcessLookupError):  # a thread that just ended
                        os.sched_setaffinity(tid, set(cpus))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cpu: cannot pin to CPUs {cpus}: {exc}") from exc
        log.info("pinned %s to CPUs %s", "the process" if all_threads else "the main thread", sorted(cpus))
    return sorted(os.sched_getaffinity(0))


@contextlib.contextmanager
def bus_threads_pinned(cpu: list[int] | None, bus_cpu: list[int] | None, *,
                       threads_only: bool) -> Iterator[None]:
    """Open the bus session inside this block: its threads start where they should stay.

    Args:
        cpu: The process's CPUs (the main thread's afterwards).
        bus_cpu: CPUs for the session's threads, apart from the main thread (None: with it).
        threads_only: The process is not pinned yet (its bus threads may use any CPU); pin the
            main thread to ``cpu`` after the block.
    """
    apart = bus_cpu is not None and not threads_only
    main_cpus = sorted(os.sched_getaffinity(0))
    if apart:
        pin_cpus(bus_cpu, all_threads=False)
    yield
    if threads_only:
        pin_cpus(cpu, all_threads=False)
    elif apart:
        pin_cpus(main_cpus, all_threads=False)  # the main thread (and threads it starts later) back


def _threads() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:  # not Linux: the calling thread only
        return []


def setup_logging(verbose: bool = False) -> None:
    """Log lines with time, level and process name to stderr."""
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s[%(process)d]: %(message)s")


def set_timer_slack(ns: int = 1000) -> bool:
    """Make sleeps of this thread (and threads it creates later) wake within ``ns`` [ns] (Linux).

    The default slack of 50 µs shows up in every ``time.sleep`` of a 1 ms loop. Returns False
    where the call is not available.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(29, int(ns), 0, 0, 0)) == 0  # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        return False


def sleep_until(deadline: float, *, spin: float = 1e-4) -> None:
    """Sleep until ``time.perf_counter() >= deadline``: sleep, then spin the last ``spin`` [s]."""
    remaining = deadline - time.perf_counter()
    if remaining > spin:
        time.sleep(remaining - spin)
    while time.perf_counter() < deadline:
        pass


def kill_with_stacks(p: subprocess.Popen[bytes], *, dump_wait: float = 0.5) -> None:
    """SIGKILL a child cell process (and its process group) after asking for its stacks.

    SIGUSR1 first (`StopFlag`: every thread's Python stack into the child's log), then
    ``dump_wait`` [s] for it to write them. A child already gone is left alone.
    """
    with contextlib.suppress(ProcessLookupError):
        p.send_signal(signal.SIGUSR1)
        time.sleep(dump_wait)
        os.killpg(p.pid, signal.SIGKILL)


def set_rt_priority(priority: int | None) -> bool:
    """Switch this thread (and threads it creates later) to SCHED_FIFO at ``priority``.

    Returns:
        True if applied; False (and a warning) without the privilege, or when ``priority`` is None.
    """
    if priority is None:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        log.warning("cannot use SCHED_FIFO priority %d: %s; running with normal scheduling", priority, exc)
        return False
    log.info("running under SCHED_FIFO priority %d", priority)
    return True
