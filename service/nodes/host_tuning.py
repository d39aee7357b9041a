"""The host's real-time settings: read them, apply a cell's tuning, put the old values back.

What decides a 1 kHz cell's latency on a Linux host, besides the processes themselves, and
where Linux keeps it:

- **Idle states** (``/sys/devices/system/cpu/cpu<N>/cpuidle``): a CPU with nothing to run halts.
  On a virtual machine a halted vCPU goes back to the hypervisor, which may run other work on the
  core: the wake-up costs tens of µs and the caches are gone (the controller's step measured
  66 µs hot against 94-134 µs after a 0.7 ms sleep on the 2-vCPU VM). A guest with the
  ``haltpoll`` idle driver polls ``guest_halt_poll_ns`` before it halts
  (``/sys/module/haltpoll/parameters``); on bare metal the same is done per CPU by disabling the
  deeper idle states (``stateK/disable``) or holding ``/dev/cpu_dma_latency`` at 0.
- **Real-time throttling** (``/proc/sys/kernel/sched_rt_runtime_us``, default 950000 of every
  1000000 µs): SCHED_FIFO threads that keep a CPU busy more than 95 % of a second are stopped
  for the rest of it (a 50 ms gap).
- Kernel command line (``isolcpus``, ``nohz_full``, ``idle=``): fixed at boot, reported only.

`HostSettings.read` reports all of it, `apply` writes a tuning (root only) and returns what it
replaced, `restore` writes that back. ``phri host`` is the command line to it.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from service.errors import ConfigError, PhriError

RT_RUNTIME = Path("/proc/sys/kernel/sched_rt_runtime_us")
HALT_POLL = Path("/sys/module/haltpoll/parameters/guest_halt_poll_ns")
CPU_ROOT = Path("/sys/devices/system/cpu")
CMDLINE = Path("/proc/cmdline")
_BOOT_KEYS = ("isolcpus", "nohz_full", "rcu_nocbs", "idle", "intel_idle.max_cstate", "processor.max_cstate")


class HostTuningError(PhriError):
    """A host setting could not be read or written (missing file, no privilege)."""


def _read(path: Path) -> str | None:
    try:
        return path.read_text(encoding="ascii").strip()
    except OSError:
        return None


def _write(path: Path, value: str) -> None:
    try:
        path.write_text(value, encoding="ascii")
    except OSError as exc:
        raise HostTuningError(f"cannot write {value!r} to {path}: {exc.strerror or exc}"
                              f"{' (needs root)' if os.geteuid() != 0 else ''}") from exc


@dataclass
class IdleState:
    """One idle state of one CPU (``cpuidle/state<index>``)."""

    index: int
    name: str
    latency_us: int
    disabled: bool


@dataclass
class HostSettings:
    """The real-time settings of this host (None: not available here).

    Attributes:
        cpus: CPUs this process may use.
        rt_runtime_us: ``sched_rt_runtime_us`` (-1: no real-time throttling).
        halt_poll_ns: The haltpoll guest's poll time before halting [ns].
        idle_driver: The cpuidle driver (``haltpoll`` in a KVM guest, ``intel_idle``, ...).
        idle_states: Idle states per CPU.
        boot: Real-time options of the kernel command line.
        can_fifo: Whether this process may use SCHED_FIFO.
    """

    cpus: list[int]
    rt_runtime_us: int | None
    halt_poll_ns: int | None
    idle_driver: str | None
    idle_states: dict[int, list[IdleState]] = field(default_factory=dict)
    boot: dict[str, str] = field(default_factory=dict)
    can_fifo: bool = False

    @classmethod
    def read(cls) -> HostSettings:
        """Read the settings of this host."""
        cpus = sorted(os.sched_getaffinity(0))
        rt = _read(RT_RUNTIME)
        hp = _read(HALT_POLL)
        states: dict[int, list[IdleState]] = {}
        for cpu in cpus:
            base = CPU_ROOT / f"cpu{cpu}" / "cpuidle"
            rows = []
            for d in sorted(base.glob("state*"), key=lambda p: int(p.name[5:])):
                name, lat, dis = _read(d / "name"), _read(d / "latency"), _read(d / "disable")
                if name is not None and lat is not None and dis is not None:
                    rows.append(IdleState(int(d.name[5:]), name, int(lat), dis == "1"))
            states[cpu] = rows
        boot = {}
        for tok in (_read(CMDLINE) or "").split():
            key, _, val = tok.partition("=")
            if key in _BOOT_KEYS:
                boot[key] = val
        return cls(cpus=cpus, rt_runtime_us=None if rt is None else int(rt),
                   halt_poll_ns=None if hp is None else int(hp),
                   idle_driver=_read(CPU_ROOT / "cpuidle" / "current_driver"), idle_states=states,
                   boot=boot, can_fifo=_can_fifo())

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (benchmark results record it beside their numbers)."""
        return asdict(self)

    def advice(self) -> list[str]:
        """What keeps this host's CPUs from answering within a 1 kHz cycle, one line each."""
        out = []
        if not self.can_fifo:
            out.append("SCHED_FIFO is not allowed: the cell's processes run with normal scheduling "
                       "(any other work preempts them); run as root or raise RLIMIT_RTPRIO")
        if self.halt_poll_ns == 0:
            out.append("haltpoll guest_halt_poll_ns is 0: an idle vCPU halts at once and loses its caches "
                       "(controller compute 1.4-2x); `phri host --tune` polls 1 ms first")
        deep = [c for c, rows in self.idle_states.items()
                if any(s.latency_us > 10 and not s.disabled for s in rows)]
        if deep:
            out.append(f"CPUs {deep} may enter idle states with exit latencies above 10 µs "
                       "(disable them, or hold /dev/cpu_dma_latency at 0)")
        if self.rt_runtime_us is not None and self.rt_runtime_us >= 0:
            out.append(f"real-time throttling is on (sched_rt_runtime_us {self.rt_runtime_us}): a SCHED_FIFO "
                       "process that polls nearly all the time stalls for 50 ms every second")
        if "isolcpus" not in self.boot and "nohz_full" not in self.boot:
            out.append("no isolcpus/nohz_full on the kernel command line: other tasks and the tick may "
                       "run on the cell's CPUs (a boot option)")
        return out


def log_advice(logger: logging.Logger) -> None:
    """Log, once at a realtime process's start, what of this host works against a 1 kHz cycle."""
    try:
        lines = HostSettings.read().advice()
    except (OSError, ValueError) as exc:  # an unusual /sys: not worth stopping for
        logger.info("host settings not readable: %s", exc)
        return
    for line in lines:
        logger.info("host: %s", line)


def _can_fifo() -> bool:
    if os.geteuid() == 0:
        return True
    try:
        import resource

        return resource.getrlimit(resource.RLIMIT_RTPRIO)[0] > 0
    except (ImportError, OSError):
        return False


@dataclass(frozen=True)
class Tuning:
    """A tuning to apply (None: leave that setting).

    Attributes:
        halt_poll_us: haltpoll guest poll time before halting [µs].
        rt_throttle: False: no real-time throttling (``sched_rt_runtime_us`` -1); True: 950000.
        poll_idle_cpus: CPUs whose idle states other than polling are disabled.
    """

    halt_poll_us: float | None = None
    rt_throttle: bool | None = None
    poll_idle_cpus: tuple[int, ...] = ()


def apply(tuning: Tuning) -> dict[str, str]:
    """Write ``tuning``; returns every replaced value by path (what `restore` takes).

    Raises:
        ConfigError: A value out of range, or a CPU without idle states.
        HostTuningError: The setting does not exist here or cannot be written (needs root).
    """
    writes: dict[Path, str] = {}
    if tuning.halt_poll_us is not None:
        if not 0.0 <= tuning.halt_poll_us <= 10_000.0:
            raise ConfigError(f"halt poll: expected 0-10000 µs, got {tuning.halt_poll_us}")
        if _read(HALT_POLL) is None:
            raise HostTuningError(f"{HALT_POLL} does not exist: not a haltpoll guest "
                                  "(on bare metal disable the deep idle states instead)")
        writes[HALT_POLL] = str(round(tuning.halt_poll_us * 1000.0))
    if tuning.rt_throttle is not None:
        writes[RT_RUNTIME] = "950000" if tuning.rt_throttle else "-1"
    for cpu in tuning.poll_idle_cpus:
        base = CPU_ROOT / f"cpu{cpu}" / "cpuidle"
        states = [d for d in base.glob("state*") if _read(d / "name") not in (None, "POLL")]
        if not states:
            raise ConfigError(f"poll idle: CPU {cpu} has no idle states to disable ({base})")
        for d in states:
            writes[d / "disable"] = "1"
    old: dict[str, str] = {}
    try:
        for path, value in writes.items():
            before = _read(path)
            if before is None:
                raise HostTuningError(f"cannot read {path}")
            _write(path, value)
            old[str(path)] = before
    except HostTuningError:
        restore(old)
        raise
    return old


def restore(saved: dict[str, str]) -> None:
    """Write back the values `apply` replaced.

    Raises:
        HostTuningError: A value cannot be written.
    """
    for path, value in saved.items():
        _write(Path(path), value)


def save(saved: dict[str, str], path: Path) -> None:
    """Keep the replaced values in a JSON file (for ``phri host --restore``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(saved, indent=1), encoding="utf-8")


def load_saved(path: Path) -> dict[str, str]:
    """Read a file `save` wrote.

    Raises:
        ConfigError: Missing, not JSON, or not a mapping of setting paths to values.
    """
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: cannot read saved host settings: {exc}") from exc
    ok_roots = (str(RT_RUNTIME), str(HALT_POLL.parent), str(CPU_ROOT))
    if not isinstance(data, dict) or not all(
        isinstance(k, str) and isinstance(v, str) and k.startswith(ok_roots) for k, v in data.items()
    ):
        raise ConfigError(f"{path}: expected a mapping of host setting paths to values")
    return data
