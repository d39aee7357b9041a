"""Why cycles went bad: the driver's and the controller's cycle logs joined on the counter.

A cycle is bad when the robot got no reply within its reply window or a late one (over the late
threshold). Its latency has three parts, from the instants both processes logged
(`service.nodes.cycle_log`; one host, so one clock): the state's way to the controller's main
thread (publication to take), the controller's own part (take to the command's send stamp) and
the reply's way into the driver (stamp to arrival). Each bad cycle gets the first cause that fits:

- ``state_late``: the state reached the controller late (its process was not running, or the
  state's way to it was held up); for a state the controller never answered, the instant it took
  the batch that held it;
- ``robot_side``: the reply's way into the driver took long (the driver process, or the reply's
  way to it, was held up), or a reply sent with time to spare never arrived within the window;
- ``compute_late``: neither way was slow: the controller's own part (its step, encoding,
  sending) made the reply late;
- ``unknown``: the controller logged nothing to compare with (e.g. it was not running).

A ``compute_late`` cycle is further told apart by the answering thread's CPU time: ``preempted``
when the take-to-send wall time exceeds that CPU time by more than ``preempted`` (the thread was
off its CPU: another process, an interrupt, the host), else ``on_cpu`` (the work itself was slow).

The compute-late cycles are also folded on the counter (``phase``): for a period of 4, 10 and
20 cycles, the share at the most common residue against the uniform ``1 / period``. A cause that
repeats on the clock (a kernel tick of the guest at 250 Hz, something on the host every 10 ms)
shows as a share well above uniform at one period; the project's own periodic work has its own
period (diagnostics every ``diag_every`` cycles, ground truth every ``truth_every``), so running
with other values of those tells them apart.

The outages (three or more states in a row taken late) are folded the same way on time, over a
50 ms period: on the 2-vCPU VM of docs/host.md they start in one 2.5 ms twentieth of it, at a
phase that drifts a few ppm against the guest's clock (a periodic event of the host).

With the host's steal counters sampled beside the run (`service.nodes.host_steal`), it also
says how many bad cycles of each cause lie within ``steal_window`` of a tick of steal on the
driver's or the controller's CPU, beside the share of all cycles that do (the base rate).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from service.errors import PhriError
from service.nodes.cycle_log import CONTROLLER_FIELDS, DRIVER_FIELDS, load

CAUSES = ("robot_side", "state_late", "compute_late", "unknown")


@dataclass(frozen=True, slots=True)
class Thresholds:
    """What counts as bad.

    Attributes:
        late: A reply later than this after the state's publication is late [s].
        window: No reply within this is a miss [s].
        state_late: A state taken by the controller more than this after its publication
            reached it late [s].
        reply_late: A reply arriving more than this after its send stamp was held up on its
            way [s].
        steal_window: Half-width of the window around a steal tick [s].
        preempted: A compute-late answer whose wall time exceeds its CPU time by more than this
            was preempted [s].
    """

    late: float = 0.5e-3
    window: float = 0.8e-3
    state_late: float = 0.25e-3
    reply_late: float = 0.25e-3
    steal_window: float = 0.025
    preempted: float = 0.1e-3


def _pct(x: np.ndarray) -> dict[str, float]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0}
    p50, p99, p999 = np.percentile(x, [50, 99, 99.9])
    return {"n": int(x.size), "p50": float(p50), "p99": float(p99), "p999": float(p999),
            "max": float(x.max())}


def _near_ticks(t: np.ndarray, steal: np.ndarray, col: int, half: float) -> np.ndarray:
    """For each instant of ``t``: whether the steal counter of column ``col`` moved within ``half``.

    A move between samples k and k + 1 happened somewhere in ``[ts[k], ts[k + 1]]``; an instant
    is near it when that interval meets ``[t - half, t + half]``.
    """
    ts = steal[:, 0]
    moved = np.flatnonzero(np.diff(steal[:, col]) > 0)
    if moved.size == 0:
        return np.zeros(t.size, dtype=bool)
    start, end = ts[moved], ts[moved + 1]
    i = np.searchsorted(end, t - half)
    hit = i < end.size
    hit[hit] = start[i[hit]] <= t[hit] + half
    return hit


PHASE_PERIODS = (4, 10, 20)
"""Periods [cycles] the compute-late cycles are folded on (`attribute`'s ``phase``)."""
OUTAGE_PERIOD = 0.05
"""Period the outages' start instants are folded on [s] (`attribute`'s ``outages.phase``)."""
OUTAGE_BINS = 20


def phase_bins(t: np.ndarray, period: float, bins: int) -> np.ndarray:
    """The bin of each value of ``t`` when ``period`` is cut into ``bins`` equal bins."""
    k: np.ndarray = np.minimum((np.mod(t, period) / period * bins).astype(np.int64), bins - 1)
    return k


def fold(t: np.ndarray, period: float, bins: int, weights: np.ndarray | None = None) -> tuple[int, float]:
    """Fold values ``t`` on ``period`` into ``bins`` equal bins: the busiest bin and its share.

    Args:
        t: Instants [s], or counters (with ``bins == period``, a bin is a residue).
        period: Fold period, in the unit of ``t``.
        bins: Bins per period.
        weights: Weight of each value (default 1 each); the share is of the total weight.

    Returns:
        The busiest bin's index and its share (0.0 with nothing to fold).
    """
    if not t.size:
        return 0, 0.0
    counts = np.bincount(phase_bins(t, period, bins), weights=weights, minlength=bins)
    top = int(counts.argmax())
    total = float(counts.sum())
    return top, float(counts[top]) / total if total > 0.0 else 0.0


def _phase(seq: np.ndarray) -> dict[str, Any]:
    """The most common residue of ``seq`` (cycle counters) for each of `PHASE_PERIODS`."""
    s = seq[np.isfinite(seq)]
    out: dict[str, Any] = {}
    for p in PHASE_PERIODS:
        top, share = fold(s, p, p)
        out[str(p)] = {"residue": top, "share": share, "uniform": 1.0 / p}
    return out


def _time_phase(t: np.ndarray, period: float = OUTAGE_PERIOD, bins: int = OUTAGE_BINS) -> dict[str, float]:
    """Fold instants ``t`` [s] on ``period``: the busiest of ``bins`` bins, its start [ms] and share."""
    top, share = fold(t, period, bins)
    return {"period_ms": period * 1e3, "bin_ms": top * period / bins * 1e3, "share": share,
            "uniform": 1.0 / bins}


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First index and length of each run of consecutive True in ``mask``."""
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    starts = np.flatnonzero(d == 1)
    return starts, np.flatnonzero(d == -1) - starts


def attribute(driver: np.ndarray, controller: np.ndarray, *, thresholds: Thresholds | None = None,
              steal: np.ndarray | None = None, steal_cols: tuple[int, int] = (1, 2)) -> dict[str, Any]:
    """Classify every bad cycle of a run.

    Args:
        driver: The driver's cycle log (`DRIVER_FIELDS`), one row per cycle.
        controller: The controller's cycle log (`CONTROLLER_FIELDS`).
        thresholds: What counts as bad (default `Thresholds()`).
        steal: Steal samples (`StealSampler.stop`): rows ``(t, steal of CPU a, ...)`` [s].
        steal_cols: Columns of ``steal`` for the driver's and the controller's CPU.

    Returns:
        ``cycles``, ``bad``, ``bad_fraction``, ``by_cause`` (counts), ``latency_split_us`` (the
        latency's controller part, publication to the reply's send stamp, and its robot part,
        send stamp to arrival), ``compute_late_split`` (``preempted`` / ``on_cpu`` counts),
        ``answer_us`` (the controller's take-to-send wall and CPU time, of all answers and of the
        compute-late ones), ``phase`` (the compute-late cycles folded on the counter, see the
        module docstring: per period in cycles, the top residue, its share and ``1 / period``),
        ``outages`` (runs of three or more consecutive ``state_late`` cycles: count, cycles,
        longest, and ``phase``: their first states' publication instants folded on 50 ms, the
        busiest 2.5 ms bin's start and share) and, with ``steal``, ``steal`` (stolen ms on each
        CPU, the share of bad cycles of each cause near a tick, and the base rate).

    Raises:
        PhriError: Empty logs.
    """
    th = thresholds or Thresholds()
    if driver.size == 0:
        raise PhriError("cycle report: the driver's cycle log is empty")
    seq = driver["seq"]
    t_pub = driver["t_pub"]
    lat = driver["t_reply"] - t_pub
    bad = ~(lat <= th.late)  # NaN (no reply in the window) is bad
    answered = controller[np.isfinite(controller["seq"])]
    take = np.full(seq.size, np.nan)
    sent = np.full(seq.size, np.nan)
    own = np.full(seq.size, np.nan)  # the controller's take-to-send wall time of the exact answer
    cpu = np.full(seq.size, np.nan)
    if answered.size:
        order = np.argsort(answered["seq"], kind="stable")
        a_seq, a_take, a_sent = answered["seq"][order], answered["t_take"][order], answered["t_sent"][order]
        a_cpu = answered["cpu_answer"][order]
        # the controller's row of each counter, else the row that answered the next newer one
        # (its batch held the unanswered state)
        j = np.searchsorted(a_seq, seq)
        inside = j < a_seq.size
        jj = np.minimum(j, a_seq.size - 1)
        take[inside] = a_take[jj[inside]]
        exact = inside & (a_seq[jj] == seq)
        sent[exact] = a_sent[jj[exact]]
        own[exact] = a_sent[jj[exact]] - a_take[jj[exact]]
        cpu[exact] = a_cpu[jj[exact]]
    sent = np.where(np.isfinite(driver["t_sent"]), driver["t_sent"], sent)
    ctl_part = sent - t_pub
    reply_part = driver["t_reply"] - sent
    cause = np.full(seq.size, len(CAUSES) - 1, dtype=np.int8)
    state = bad & (take - t_pub > th.state_late)
    lost = np.isnan(driver["t_reply"]) & (ctl_part <= th.window - th.reply_late)
    robot = bad & ~state & ((reply_part > th.reply_late) | lost)
    compute = bad & ~state & ~robot & np.isfinite(take)
    cause[robot], cause[state], cause[compute] = 0, 1, 2
    n_bad = int(bad.sum())
    preempted = compute & (own - cpu > th.preempted)
    out: dict[str, Any] = {
        "cycles": int(seq.size),
        "bad": n_bad,
        "bad_fraction": n_bad / seq.size,
        "by_cause": {c: int(((cause == i) & bad).sum()) for i, c in enumerate(CAUSES)},
        "latency_split_us": {"controller_part": _pct(ctl_part * 1e6),
                             "robot_part": _pct(reply_part * 1e6)},
        "compute_late_split": {"preempted": int(preempted.sum()),
                               "on_cpu": int((compute & ~preempted).sum())},
        "answer_us": {"wall": _pct(own * 1e6), "cpu": _pct(cpu * 1e6),
                      "compute_late_wall": _pct(own[compute] * 1e6),
                      "compute_late_cpu": _pct(cpu[compute] * 1e6)},
        "phase": _phase(seq[compute]),
    }
    starts, runs = _runs(state)
    outage = runs >= 3
    out["outages"] = {"count": int(outage.sum()), "cycles": int(runs[outage].sum()),
                      "longest": int(runs.max()) if runs.size else 0,
                      "phase": _time_phase(t_pub[starts[outage]])}
    if steal is not None and steal.shape[0] >= 2:
        d_col, c_col = steal_cols
        near_d = _near_ticks(t_pub, steal, d_col, th.steal_window)
        near_c = _near_ticks(t_pub, steal, c_col, th.steal_window)
        near = near_d | near_c
        span = float(steal[-1, 0] - steal[0, 0])
        out["steal"] = {
            "seconds": span,
            "driver_cpu_ms": float(steal[-1, d_col] - steal[0, d_col]) * 1e3,
            "controller_cpu_ms": float(steal[-1, c_col] - steal[0, c_col]) * 1e3,
            "base_near_tick": float(near.mean()),
            "bad_near_tick": float(near[bad].mean()) if n_bad else 0.0,
            "near_tick_by_cause": {c: float(near[(cause == i) & bad].mean()) if ((cause == i) & bad).any()
                                   else 0.0 for i, c in enumerate(CAUSES)},
            "outages_near_controller_tick": float(near_c[starts[outage]].mean()) if outage.any() else 0.0,
        }
    return out


def attribute_logs(driver_log: Path, controller_log: Path, steal: np.ndarray | None, steal_cpus: list[int],
                   driver_cpu: int, controller_cpu: int, *,
                   thresholds: Thresholds | None = None) -> dict[str, Any]:
    """`attribute` of two ``--cycle-log`` files, with steal sampled on ``steal_cpus``.

    Args:
        driver_log: The driver's cycle log.
        controller_log: The controller's cycle log.
        steal: `StealSampler.stop` rows for ``steal_cpus`` (None: no steal figures).
        steal_cpus: The sampler's CPUs, in its column order.
        driver_cpu: The driver's CPU (one of ``steal_cpus``).
        controller_cpu: The controller's CPU (one of ``steal_cpus``).
        thresholds: What counts as bad (default `Thresholds()`).

    Raises:
        PhriError: A log that cannot be read or has other columns, or a CPU not sampled.
    """
    if driver_cpu not in steal_cpus or controller_cpu not in steal_cpus:
        raise PhriError(f"cycle report: CPUs {driver_cpu} / {controller_cpu} not among the sampled "
                        f"{steal_cpus}")
    cols = (1 + steal_cpus.index(driver_cpu), 1 + steal_cpus.index(controller_cpu))
    return attribute(load(driver_log, DRIVER_FIELDS), load(controller_log, CONTROLLER_FIELDS),
                     thresholds=thresholds, steal=steal, steal_cols=cols)
