"""Soak a realtime cell: driver, controller, geometry (when the cell has it) and monitor for a long run.

    .venv/bin/python tools/soak.py --duration 600 --out out/soak              # the default cell
    .venv/bin/python tools/soak.py configs/cells/two_iiwa.yaml --duration 60 --out out/soak2

The cell is copied into ``--out`` with fresh loopback ports (so it runs beside another cell) and
each robot's scenario is rewritten so that its wrench schedule (the scripted pushes) repeats
every ``--push-period`` seconds for the whole run (default: the scenario's duration, stretched so
that at most `MAX_REPEATS` copies exist: every copy is evaluated each physics step). The cell runs
secure, as ``phri up`` does (credentials created in ``--out``). Every process is started with its
public command (``phri driver|controller|geometry|monitor``); the drivers stop by themselves after
``--duration`` seconds of commanding, then the others are stopped in ``phri up``'s order.

Measured (``soak.json`` and ``soak.txt`` in ``--out``):

- late replies: per driver the fraction of cycles graded late or missed, and the controller's late
  cycles (reply slower than ``timing.late_reply`` of the period);
- session drops: times a commanding session ended (``robot_counters.session_ended``), and
  re-connections and safety-stop recoveries;
- RSS per process (``/proc/<pid>/status``) sampled every second: the value once the run is
  warm (``min(60 s, duration / 5)`` after the first commanding cycle; "first minute") against the
  last sample, as growth in percent;
- recording size (the monitor's ``.rrd``);
- with ``--floor SECONDS``, after the cell: the host's floor on the first robot's CPUs and
  priority, the driver's loop over raw UDP against a pong that works ``--floor-work`` µs per
  answer, every cycle graded as the robot grades a controller (`tools/bench_cell.py`'s
  ``udp_fri_work``): the late and missed fractions and session drops of a cell whose software
  adds nothing.

The must-show bounds of issue 8 (10 min: no session drop, <= 0.1 % late replies, RSS growth <= 5 %)
are checked and printed; the exit code is 0 when they hold, 1 otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_cell import run_floor

from service.bus.ports import free_port
from service.nodes.cycle_report import attribute_logs
from service.nodes.host_steal import StealSampler
from service.nodes.host_tuning import HostSettings

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CELL = ROOT / "configs" / "cells" / "default.yaml"
MAX_REPEATS = 20
"""Most copies of a scenario's wrench schedule (each is evaluated every physics step)."""
BOUNDS = {"session_drops": 0, "late_fraction": 1e-3, "rss_growth_pct": 5.0}
"""Issue 8's soak bounds: session drops, late-or-missed fraction of the cycles, RSS growth [%]."""
STOP_ORDER = ("controller", "geometry", "driver", "monitor")




def _loopback(endpoints: list[str]) -> list[str]:
    return [f"tcp/127.0.0.1:{free_port()}" for _ in endpoints]


def repeat_wrenches(wrenches: list[dict[str, Any]], period: float, duration: float) -> list[dict[str, Any]]:
    """The wrench schedule repeated every ``period`` [s] until ``duration`` [s] (simulator time).

    Args:
        wrenches: The scenario's ``sim.wrenches`` (YAML mappings with ``t0``, ``t1``).
        period: Repeat period [s]; must exceed the last finite ``t1``.
        duration: Run length to cover [s].

    Returns:
        Copies with ``t0``/``t1`` shifted by ``k·period`` and names suffixed ``_<k>``.

    Raises:
        ValueError: A wrench never ends (``t1`` null) or ends after ``period``.
    """
    out: list[dict[str, Any]] = []
    for w in wrenches:
        if w.get("t1") is None:
            raise ValueError(f"wrench {w.get('name')!r} never ends (t1: null): it cannot be repeated")
        if float(w["t1"]) > period:
            raise ValueError(f"wrench {w.get('name')!r} ends at {w['t1']} s, after the period {period} s")
    reps = max(1, math.ceil(duration / period))
    for k in range(reps):
        for i, w in enumerate(wrenches):
            c = dict(w)
            c["name"] = f"{w.get('name') or f'wrench{i}'}_{k}"
            c["t0"] = float(w.get("t0", 0.0)) + k * period
            c["t1"] = float(w["t1"]) + k * period
            out.append(c)
    return out


def prepare(cell_path: Path, out: Path, duration: float, push_period: float | None,
            rt_priority: int | None = None) -> tuple[Path, dict[str, Any]]:
    """Copy the cell and its scenarios into ``out`` with loopback ports and repeated pushes.

    Returns:
        The new cell file and a description of what was changed.
    """
    cell = yaml.safe_load(cell_path.read_text(encoding="utf-8"))
    base = cell_path.resolve().parent
    out.mkdir(parents=True, exist_ok=True)
    info: dict[str, Any] = {"cell": str(cell_path), "robots": {}}
    for r in cell["robots"]:
        scen_path = (base / r["scenario"]).resolve()
        scen = yaml.safe_load(scen_path.read_text(encoding="utf-8"))
        scen["robot"] = str((scen_path.parent / scen["robot"]).resolve())
        for key in ("scene",):
            if key in scen.get("controller", {}):
                scen["controller"][key] = str((scen_path.parent / scen["controller"][key]).resolve())
        for con in scen.get("controller", {}).get("constraints", []):
            if isinstance(con, dict) and "scene" in con:
                con["scene"] = str((scen_path.parent / con["scene"]).resolve())
        wrenches = scen.get("sim", {}).get("wrenches", [])
        period = push_period if push_period is not None else max(float(scen.get("duration", 10.0)),
                                                                 duration / MAX_REPEATS)
        if wrenches:
            scen["sim"]["wrenches"] = repeat_wrenches(wrenches, period, duration + 5.0)
        scen["duration"] = max(float(scen.get("duration", 1.0)), duration)
        new_scen = out / f"{r['name']}_scenario.yaml"
        new_scen.write_text(yaml.safe_dump(scen, sort_keys=False), encoding="utf-8")
        r["scenario"] = new_scen.name
        for role in ("driver", "controller"):
            proc = r.setdefault(role, {})
            proc["listen"] = _loopback(proc.get("listen") or ["x"])
            proc.pop("connect", None)
            if rt_priority is not None:
                cpus = sorted(os.sched_getaffinity(0))
                proc["rt_priority"] = rt_priority
                proc["cpu"] = [cpus[(0 if role == "driver" else 1) % len(cpus)]]
        info["robots"][r["name"]] = {"scenario": str(scen_path),
                                     "pushes": len(scen["sim"].get("wrenches", [])),
                                     "push_period_s": period if wrenches else None}
    if cell.get("geometry") is not None:
        geo = cell["geometry"]
        geo["scene"] = str((base / geo["scene"]).resolve())
        proc = geo.setdefault("process", {})
        proc["listen"] = _loopback(proc.get("listen") or ["x"])
        proc.pop("connect", None)
    mon = cell.setdefault("monitor", {})
    mon["enabled"] = True
    mon["output"] = "rrd"
    mon["rrd"] = str(out / "cell.rrd")
    mproc = mon.setdefault("process", {})
    mproc["listen"] = _loopback(mproc.get("listen") or ["x"])
    mproc.pop("connect", None)
    cell["timing"] = {**cell.get("timing", {}), "mode": "realtime"}
    cell["security"] = {"mode": "on", "credentials": "credentials"}
    cell.pop("duration", None)
    cell.pop("log_dir", None)
    new_cell = out / "cell.yaml"
    new_cell.write_text(yaml.safe_dump(cell, sort_keys=False), encoding="utf-8")
    return new_cell, info


@dataclass
class Proc:
    """One process of the soaked cell with its RSS samples ``(t [s], rss [kB])``."""

    name: str
    role: str
    argv: list[str]
    log: IO[bytes]
    popen: subprocess.Popen[bytes] | None = None
    rss: list[tuple[float, int]] = field(default_factory=list)

    def start(self) -> None:
        self.popen = subprocess.Popen(self.argv, stdout=self.log, stderr=subprocess.STDOUT,
                                      start_new_session=True, cwd=ROOT)

    def sample(self, t: float) -> None:
        if self.popen is None or self.popen.poll() is not None:
            return
        with contextlib.suppress(OSError, ValueError):
            for line in Path(f"/proc/{self.popen.pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    self.rss.append((t, int(line.split()[1])))
                    return

    def stop(self, timeout: float = 10.0) -> int | None:
        p = self.popen
        if p is None:
            return None
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=timeout)
        self.log.close()
        return p.returncode


def rss_growth(samples: list[tuple[float, int]], t_warm: float, t_end: float = math.inf) -> dict[str, Any]:
    """RSS at the first sample at or after ``t_warm`` [s] against the last one at or before
    ``t_end`` [s] (the end of commanding: not the processes' wind-down, where they write their
    logs), in kB and %; the peak over the samples up to ``t_end``."""
    samples = [s for s in samples if s[0] <= t_end] or samples[:1]
    if not samples:
        return {"warm_kb": None, "end_kb": None, "growth_pct": None, "peak_kb": None}
    warm = next((kb for t, kb in samples if t >= t_warm), samples[-1][1])
    end = samples[-1][1]
    return {"warm_kb": warm, "end_kb": end, "growth_pct": 100.0 * (end - warm) / warm if warm else None,
            "peak_kb": max(kb for _, kb in samples)}


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
        return data
    except (OSError, ValueError):
        return {}


def run(cell_src: Path, out: Path, duration: float, push_period: float | None, *, sample_s: float = 1.0,
        start_timeout: float = 120.0, rt_priority: int | None = None,
        cycle_logs: bool = False, floor_s: float = 0.0, floor_work_us: float = 150.0) -> dict[str, Any]:
    """Run the soak and return its report (also written to ``out/soak.json`` and ``soak.txt``).

    Args:
        cell_src: The cell YAML to soak.
        out: Output folder.
        duration: Seconds of commanding.
        push_period: Repeat period of the pushes [s] (None: see the module docstring).
        sample_s: RSS sampling period [s].
        start_timeout: Longest wait for the first commanding session [s].
        rt_priority: Run drivers and controllers under SCHED_FIFO at this priority, the driver on
            the first CPU and the controller on the second (None: as the cell says).
        cycle_logs: Log every cycle in each driver and controller, sample the host's steal
            time, and attribute every bad cycle (``attribution`` per robot in the report;
            `service.nodes.cycle_report`).
        floor_s: Seconds of the host's floor after the cell (0: none).
        floor_work_us: The floor pong's work per answer [µs].
    """
    cell, info = prepare(cell_src, out, duration, push_period, rt_priority)
    info["rt_priority"] = rt_priority
    py = [sys.executable, "-m", "service.cli"]
    subprocess.run([*py, "credentials", str(cell), "--force"], check=True, cwd=ROOT, capture_output=True)
    data = yaml.safe_load(cell.read_text(encoding="utf-8"))
    robots = [r["name"] for r in data["robots"]]
    procs: list[Proc] = []

    def add(name: str, role: str, args: list[str]) -> Proc:
        p = Proc(name, role, [*py, *args, "--secure"], (out / f"{name}.log").open("wb"))
        procs.append(p)
        return p

    add("monitor", "monitor", ["monitor", str(cell), "--rrd", str(out / "cell.rrd")])
    def clog(name: str) -> list[str]:
        return ["--cycle-log", str(out / f"{name}.cycles.npy")] if cycle_logs else []

    for r in robots:
        add(f"{r}.driver", "driver", ["driver", str(cell), "--robot", r, "--duration", repr(duration),
                                      "--summary", str(out / f"{r}.driver.json"), *clog(f"{r}.driver")])
    if data.get("geometry") is not None:
        add("geometry", "geometry", ["geometry", str(cell), "--summary", str(out / "geometry.json")])
    for r in robots:
        add(f"{r}.controller", "controller", ["controller", str(cell), "--robot", r,
                                              "--summary", str(out / f"{r}.controller.json"),
                                              *clog(f"{r}.controller")])
    cpus = sorted(os.sched_getaffinity(0))
    sampler = StealSampler(cpus).start() if cycle_logs else None
    t_start = time.monotonic()
    for p in procs:
        p.start()
    drivers = [p for p in procs if p.role == "driver"]
    t_active: float | None = None
    deadline = t_start + start_timeout + duration + 60.0
    try:
        while time.monotonic() < deadline:
            now = time.monotonic()
            if t_active is None and all(b"FRI session bound" in (out / f"{d.name}.log").read_bytes()
                                        for d in drivers):
                t_active = now
            for p in procs:
                p.sample(now - (t_active if t_active is not None else now))
            if all(d.popen is not None and d.popen.poll() is not None for d in drivers):
                break
            if t_active is None and now - t_start > start_timeout:
                raise RuntimeError(f"no commanding session within {start_timeout} s (logs in {out})")
            time.sleep(sample_s)
    finally:
        codes = {}
        for role in STOP_ORDER:
            for p in procs:
                if p.role == role:
                    codes[p.name] = p.stop()
    steal = None if sampler is None else sampler.stop()
    t_warm = min(60.0, duration / 5.0)
    report: dict[str, Any] = {"duration_s": duration, "cell": info, "exit_codes": codes, "warm_s": t_warm,
                              "bounds": BOUNDS, "drivers": {}, "controllers": {}, "rss": {},
                              "host": HostSettings.read().as_dict()}
    drops = 0
    late_total = cycles_total = 0
    for r in robots:
        entry = driver_entry(_read_json(out / f"{r}.driver.json"))
        drops += int(entry["session_drops"] or 0)
        late_total += int(entry["late"] or 0) + int(entry["missed"] or 0)
        cycles_total += entry["cycles"]
        report["drivers"][r] = entry
        c = _read_json(out / f"{r}.controller.json")
        report["controllers"][r] = {k: c.get(k) for k in ("cycles", "late", "commanding", "state", "errors")}
        if steal is not None:
            report["drivers"][r]["attribution"] = _attribute(out, r, data, cpus, steal)
    for p in procs:
        report["rss"][p.name] = rss_growth(p.rss, t_warm, duration)
    if floor_s > 0:
        report["floor"] = _floor(data, floor_s, floor_work_us, out)
    rrd = out / "cell.rrd"
    report["recording_bytes"] = rrd.stat().st_size if rrd.exists() else 0
    growths = [g["growth_pct"] for g in report["rss"].values() if g["growth_pct"] is not None]
    report["summary"] = {
        "session_drops": drops,
        "late_fraction": late_total / cycles_total if cycles_total else None,
        "rss_growth_pct_max": max(growths) if growths else None,
        "recording_mb": report["recording_bytes"] / 2**20,
    }
    s = report["summary"]
    report["ok"] = bool(s["session_drops"] <= BOUNDS["session_drops"]
                        and s["late_fraction"] is not None and s["late_fraction"] <= BOUNDS["late_fraction"]
                        and s["rss_growth_pct_max"] is not None
                        and s["rss_growth_pct_max"] <= BOUNDS["rss_growth_pct"])
    (out / "soak.json").write_text(json.dumps(report, indent=2, default=str), encoding="utf-8")
    text = format_report(report)
    (out / "soak.txt").write_text(text, encoding="utf-8")
    return report


def driver_entry(d: dict[str, Any]) -> dict[str, Any]:
    """A driver's part of the soak report, from its exit status (``<robot>.driver.json``).

    ``commanding_cycles`` is the driver's count of cycles since its first COMMANDING_ACTIVE one,
    whatever the session did after; ``commanding_active_fraction`` is the share of all cycles
    spent COMMANDING_ACTIVE (the driver's ``session_cycles``), which session drops lower.
    """
    rc = d.get("robot_counters", {})
    cycles = int(d.get("cycles", 0))
    late_or_missed = int(rc.get("late", 0)) + int(rc.get("missed", 0))
    active = int((d.get("session_cycles") or {}).get("COMMANDING_ACTIVE", 0))
    return {
        "cycles": cycles, "commanding_cycles": d.get("commanding_cycles"),
        "commanding_active_fraction": active / cycles if cycles else None,
        "late": rc.get("late"), "missed": rc.get("missed"),
        "late_or_missed_fraction": late_or_missed / cycles if cycles else None,
        "session_drops": rc.get("session_ended"), "connects": d.get("connects"),
        "recoveries": d.get("recoveries"), "overruns": d.get("overruns"), "resyncs": d.get("resyncs"),
        "latency_us": d.get("latency_us"), "quality_cycles": d.get("quality_cycles"),
        "session_state_end": d.get("session_state"), "foreign_commands": d.get("foreign_commands"),
        "gc": d.get("gc"),
    }


def _floor(cell: dict[str, Any], seconds: float, work_us: float, out: Path) -> dict[str, Any]:
    """The ``udp_fri_work`` floor on the first robot's driver and controller CPUs and priority."""
    entry = cell["robots"][0]

    def placed(role: str) -> tuple[int | None, int | None]:
        proc = entry.get(role) or {}
        cpu = proc.get("cpu") or [None]
        return cpu[0], proc.get("rt_priority")

    (drv_cpu, rt), (ctl_cpu, _) = placed("driver"), placed("controller")
    res = run_floor("udp_fri_work", drv_cpu, ctl_cpu, 0.0, rt, seconds, out, work_us=work_us)
    return {"seconds": seconds, "work_us": work_us, "driver_cpu": drv_cpu, "controller_cpu": ctl_cpu,
            "rt_priority": rt, **res}


def _attribute(out: Path, robot: str, cell: dict[str, Any], cpus: list[int],
               steal: Any) -> dict[str, Any] | None:
    """The bad cycles of one robot by cause, beside the steal on its driver's and controller's CPUs."""
    d_path, c_path = out / f"{robot}.driver.cycles.npy", out / f"{robot}.controller.cycles.npy"
    if not (d_path.is_file() and c_path.is_file()):
        return None
    entry = next(r for r in cell["robots"] if r["name"] == robot)

    def cpu_of(role: str, default: int) -> int:
        pinned = (entry.get(role) or {}).get("cpu") or []
        return pinned[0] if pinned and pinned[0] in cpus else default

    return attribute_logs(d_path, c_path, steal, cpus, cpu_of("driver", cpus[0]),
                          cpu_of("controller", cpus[-1]))


def format_report(report: dict[str, Any]) -> str:
    """The text form of a soak report."""
    s = report["summary"]
    rt = report["cell"].get("rt_priority")
    lines = [f"soak {report['duration_s']:.0f} s of a realtime cell ({report['cell']['cell']}"
             f"{'' if rt is None else f'; driver and controller SCHED_FIFO {rt}, pinned'})"]
    host = report.get("host")
    if host:
        lines.append(f"  host: haltpoll {host['halt_poll_ns']} ns, "
                     f"sched_rt_runtime_us {host['rt_runtime_us']}")
    for r, d in report["drivers"].items():
        lat = d.get("latency_us") or {}
        frac, act = d["late_or_missed_fraction"], d.get("commanding_active_fraction")
        lines.append(f"  {r}: {d['cycles']} cycles, late {d['late']}, missed {d['missed']} "
                     f"({'-' if frac is None else f'{100 * frac:.4f} %'}), "
                     f"COMMANDING_ACTIVE {'-' if act is None else f'{100 * act:.1f} %'} of the cycles, "
                     f"session drops {d['session_drops']}, "
                     f"connects {d['connects']}, overruns {d['overruns']}, reply p50/p99 "
                     f"{lat.get('p50', float('nan')):.0f}/{lat.get('p99', float('nan')):.0f} µs")
        a = d.get("attribution")
        if a:
            st = a.get("steal", {})
            lines.append(f"    bad cycles by cause {a['by_cause']}, outages (>= 3 states late in a row) "
                         f"{a['outages']['count']} of {a['outages']['cycles']} cycles "
                         f"({a['outages']['phase']['share'] * 100:.0f} % starting in one 2.5 ms "
                         f"twentieth of 50 ms); steal "
                         f"{st.get('driver_cpu_ms', 0):.0f} / {st.get('controller_cpu_ms', 0):.0f} ms on the "
                         f"driver's / controller's CPU; compute-late answers {a['compute_late_split']}")
    for r, c in report["controllers"].items():
        lines.append(f"  {r} controller: {c['cycles']} cycles, late {c['late']}")
    lines.append(f"  RSS (at {report['warm_s']:.0f} s -> end):")
    for name, g in report["rss"].items():
        if g["warm_kb"] is None:
            lines.append(f"    {name}: no samples")
        else:
            lines.append(f"    {name}: {g['warm_kb'] / 1024:.1f} -> {g['end_kb'] / 1024:.1f} MiB "
                         f"({g['growth_pct']:+.2f} %), peak {g['peak_kb'] / 1024:.1f} MiB")
    lines.append(f"  recording: {s['recording_mb']:.1f} MiB")
    fl = report.get("floor")
    if fl:
        g = fl["fri"]
        p50, p99 = fl.get("p50", math.nan), fl.get("p99", math.nan)
        lines.append(f"  host floor ({fl['seconds']:.0f} s, raw UDP, {fl['work_us']:.0f} µs of work per "
                     f"answer, graded as the robot): late {100 * g['late_fraction']:.4f} %, missed "
                     f"{100 * g['missed_fraction']:.4f} %, session drops {g['session_drops']}, "
                     f"round trip p50/p99 {p50:.0f}/{p99:.0f} µs")
    late = s["late_fraction"]
    late_s = "-" if late is None else f"{100 * late:.4f}"
    lines.append(f"  bounds: session drops {s['session_drops']} (<= 0), late {late_s}"
                 f" % (<= 0.1 %), RSS growth max {s['rss_growth_pct_max']} % (<= 5 %): "
                 f"{'met' if report['ok'] else 'NOT met'}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("cell", type=Path, nargs="?", default=DEFAULT_CELL,
                    help="cell YAML (default: the default cell)")
    ap.add_argument("--duration", type=float, default=600.0, help="seconds of commanding (default 600)")
    ap.add_argument("--push-period", type=float, help="repeat the scenario's pushes every this many seconds")
    ap.add_argument("--out", type=Path, default=Path("out/soak"), help="output folder")
    ap.add_argument("--rt", type=int, metavar="PRIORITY",
                    help="drivers and controllers under SCHED_FIFO at PRIORITY, each on a CPU of its own "
                         "(needs the privilege; for a machine shared with other work)")
    ap.add_argument("--cycle-logs", action="store_true",
                    help="log every cycle, sample the host's steal time and attribute each bad cycle")
    ap.add_argument("--floor", type=float, default=0.0, metavar="SECONDS",
                    help="after the cell, this many seconds of the host's floor graded as the robot "
                         "(raw UDP on the first robot's CPUs)")
    ap.add_argument("--floor-work", type=float, default=150.0,
                    help="the floor pong's work per answer [µs]")
    args = ap.parse_args(argv)
    report = run(args.cell, args.out.resolve(), args.duration, args.push_period, rt_priority=args.rt,
                 cycle_logs=args.cycle_logs, floor_s=args.floor, floor_work_us=args.floor_work)
    print(format_report(report), end="")
    print(f"report: {args.out / 'soak.json'}")
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
