"""The host's own floor for a 1 kHz cell: how often a CPU is taken away, and what sleeping costs.

Two measurements, with the host's settings (`service.nodes.host_tuning`) recorded beside them:

1. **CPU gaps.** A thread that only reads the clock (SCHED_FIFO when allowed, busy 0.9 s of each
   second so that real-time throttling never applies) records every gap between two reads longer
   than 20 µs: the time the CPU ran something else (interrupts, the hypervisor, other tasks).
   Once on each CPU while the others idle (``alone``), once on all CPUs together (``all``): a
   virtual machine whose vCPUs are all busy may be descheduled by its host. Reported per CPU:
   the fraction of milliseconds holding a gap longer than 50/100/200/300/500 µs, and the longest.
   A cell cannot answer within 0.5 ms more reliably than its CPUs stay with it. The gaps are
   also folded on the clock (``phase``): for a period of 4 ms (the guest kernel's tick at
   ``CONFIG_HZ=250``), 10 ms and 50 ms, the share of the lost time that falls in the busiest twentieth
   of the period (uniform: 5 %). A large share says the CPU is taken at one instant of each
   tick: on a virtual machine, the exit of the timer interrupt is where the host may run
   something else on the vCPU's core.
2. **Cost of sleeping.** A fixed piece of model and linear-algebra work (`pin.computeAllTerms`
   of the iiwa and a few small numpy products and solves, about the size of a controller's cycle)
   timed back to back (``hot``), after a 0.7 ms busy wait (``spin``) and after a 0.7 ms sleep
   (``sleep``). On a virtual machine a sleeping vCPU halts and may lose its caches to the host.

    .venv/bin/python tools/bench_host.py                   # 10 s per gap run, 3000 work samples
    .venv/bin/python tools/bench_host.py --seconds 60 --out out/bench_host
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from service.nodes.cycle_report import fold, phase_bins
from service.nodes.host_tuning import HostSettings

ROOT = Path(__file__).resolve().parents[1]
THRESHOLDS_US = (50, 100, 200, 300, 500, 1000)
_RT_PRIORITY = 10


def _fifo() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(_RT_PRIORITY))
        return True
    except OSError:
        return False


def gap_child(cpu: int, seconds: float, out: Path) -> None:
    """Read the clock on ``cpu`` for ``seconds`` (busy 0.9 s per second); save the gaps.

    The saved array has rows ``(start [s, perf_counter], length [µs])``.
    """
    os.sched_setaffinity(0, {cpu})
    fifo = _fifo()
    pc = time.perf_counter
    gaps: list[tuple[float, float]] = []
    busy = 0.0
    end = pc() + seconds
    while pc() < end:
        t = pc()
        stop = min(end, t + 0.9)
        start = t
        while t < stop:
            t2 = pc()
            if t2 - t > 20e-6:
                gaps.append((t, t2 - t))
            t = t2
        busy += t - start
        time.sleep(0.1)
    table = np.array(gaps).reshape(-1, 2)
    table[:, 1] *= 1e6
    np.save(out, table)
    out.with_suffix(".json").write_text(json.dumps({"busy_s": busy, "fifo": fifo}))


PHASE_PERIODS_S = (0.004, 0.01, 0.05)
"""Periods the gaps are folded on [s]: the guest's 250 Hz tick, 10 ms, and 50 ms (where this VM's
host takes both vCPUs for milliseconds, docs/host.md)."""
PHASE_BINS = 20


def gap_phase(start_s: np.ndarray, gaps_us: np.ndarray, period: float) -> dict[str, float]:
    """Fold the gaps' start times on ``period`` [s]: the busiest of `PHASE_BINS` bins by lost time.

    Returns the bin's start within the period [µs], its share of the lost time and of the gaps.
    """
    top, time_share = fold(start_s, period, PHASE_BINS, weights=gaps_us)
    k = phase_bins(start_s, period, PHASE_BINS)
    return {"bin_us": top * period / PHASE_BINS * 1e6, "time_share": time_share,
            "count_share": float(np.mean(k == top)) if k.size else 0.0}


def gap_stats(gaps: np.ndarray, busy_s: float) -> dict[str, Any]:
    """Gaps (rows ``(start [s], length [µs])``) per threshold as counts and as a fraction of the
    busy milliseconds, and folded on `PHASE_PERIODS_S`."""
    ms = max(busy_s * 1e3, 1.0)
    start_s, gaps_us = gaps[:, 0], gaps[:, 1]
    out: dict[str, Any] = {"busy_s": busy_s, "max_us": float(gaps_us.max()) if gaps_us.size else 0.0,
                           "lost_ms": float(gaps_us.sum() / 1e3)}
    for th in THRESHOLDS_US:
        n = int(np.sum(gaps_us > th))
        out[f"over_{th}us"] = {"count": n, "fraction_of_ms": n / ms}
    out["phase"] = {f"{p * 1e3:g}ms": gap_phase(start_s, gaps_us, p) for p in PHASE_PERIODS_S}
    return out


def run_gaps(cpus: list[int], seconds: float, tmp: Path) -> dict[str, Any]:
    """One gap child per CPU of ``cpus`` at the same time."""
    me = [sys.executable, str(Path(__file__).resolve())]
    procs = [(cpu, tmp / f"gaps_{cpu}_{len(cpus)}.npy") for cpu in cpus]
    running = [subprocess.Popen([*me, "--child-gap", str(cpu), "--seconds", str(seconds),
                                 "--child-out", str(o)]) for cpu, o in procs]
    for p in running:
        if p.wait(timeout=seconds + 60) != 0:
            raise SystemExit(f"gap child failed with {p.returncode}")
    res: dict[str, Any] = {}
    for cpu, o in procs:
        meta = json.loads(o.with_suffix(".json").read_text())
        res[str(cpu)] = {"fifo": meta["fifo"], **gap_stats(np.load(o), meta["busy_s"])}
    return res


def _work() -> Any:
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(ROOT / "configs" / "robots" / "iiwa14" / "iiwa14.urdf"))
    data = model.createData()
    q = pin.neutral(model) + 0.3
    v = np.full(model.nv, 0.1)
    rng = np.random.default_rng(0)
    a = rng.standard_normal((7, 7))
    spd = a @ a.T + 7 * np.eye(7)
    j = rng.standard_normal((6, 7))
    b = rng.standard_normal(7)

    def work() -> float:
        pin.computeAllTerms(model, data, q, v)
        x = np.linalg.solve(spd, b)
        lam = np.linalg.inv(j @ np.linalg.solve(spd, j.T))
        for _ in range(8):
            x = spd @ x + j.T @ (lam @ (j @ x))
            x /= np.linalg.norm(x)
        return float(x[0])

    return work


def sleep_cost(samples: int, cpu: int) -> dict[str, Any]:
    """The work's time [µs] hot, after a 0.7 ms busy wait, and after a 0.7 ms sleep, on ``cpu``."""
    os.sched_setaffinity(0, {cpu})
    work = _work()
    pc = time.perf_counter
    for _ in range(200):
        work()
    out: dict[str, Any] = {}
    for mode in ("hot", "spin", "sleep"):
        t = np.empty(samples)
        for k in range(samples):
            if mode == "spin":
                e = pc() + 7e-4
                while pc() < e:
                    pass
            elif mode == "sleep":
                time.sleep(7e-4)
            t0 = pc()
            work()
            t[k] = (pc() - t0) * 1e6
        p50, p99 = np.percentile(t, [50, 99])
        out[mode] = {"p50": float(p50), "p99": float(p99)}
    out["sleep_over_hot"] = out["sleep"]["p50"] / out["hot"]["p50"]
    out["spin_over_hot"] = out["spin"]["p50"] / out["hot"]["p50"]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds per gap run")
    ap.add_argument("--samples", type=int, default=3000, help="work samples per sleep-cost mode")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_host")
    ap.add_argument("--child-gap", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--child-out", type=Path, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child_gap is not None:
        gap_child(a.child_gap, a.seconds, a.child_out)
        return 0
    a.out.mkdir(parents=True, exist_ok=True)
    cpus = sorted(os.sched_getaffinity(0))
    host = HostSettings.read()
    results: dict[str, Any] = {"host": host.as_dict(), "load_avg_start": os.getloadavg(), "alone": {}}
    for cpu in cpus:
        results["alone"].update(run_gaps([cpu], a.seconds, a.out))
    results["all"] = run_gaps(cpus, a.seconds, a.out)
    results["sleep_cost"] = sleep_cost(a.samples, cpus[-1])
    results["load_avg_end"] = os.getloadavg()
    print(f"host: haltpoll {host.halt_poll_ns} ns, sched_rt_runtime_us {host.rt_runtime_us}, "
          f"load {results['load_avg_start'][0]:.2f} -> {results['load_avg_end'][0]:.2f}")
    head = "  ".join(f">{th}µs" for th in THRESHOLDS_US)
    print(f"CPU gaps, % of busy ms with a gap longer than:   {head}   max [µs]")
    for kind in ("alone", "all"):
        for cpu, r in results[kind].items():
            row = "  ".join(f"{100 * r[f'over_{th}us']['fraction_of_ms']:6.3f}" for th in THRESHOLDS_US)
            print(f"  CPU {cpu} {kind:5s} {'FIFO' if r['fifo'] else 'OTHER':5s}                        "
                  f"{row}   {r['max_us']:.0f}")
    print("lost time in the busiest twentieth of a period (uniform 5 %):")
    for kind in ("alone", "all"):
        for cpu, r in results[kind].items():
            fold = ", ".join(f"{k}: {100 * v['time_share']:.0f} % at {v['bin_us']:.0f} µs"
                             for k, v in r["phase"].items())
            print(f"  CPU {cpu} {kind:5s} lost {r['lost_ms']:.1f} ms; {fold}")
    sc = results["sleep_cost"]
    print(f"work p50/p99 [µs]: hot {sc['hot']['p50']:.1f}/{sc['hot']['p99']:.1f}, after 0.7 ms busy wait "
          f"{sc['spin']['p50']:.1f}/{sc['spin']['p99']:.1f}, after 0.7 ms sleep {sc['sleep']['p50']:.1f}/"
          f"{sc['sleep']['p99']:.1f} (sleep/hot {sc['sleep_over_hot']:.2f})")
    path = a.out / "results.json"
    path.write_text(json.dumps(results, indent=2))
    print(f"results: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
