"""Cycle logs, steal sampling and the attribution of bad cycles, against hand-built runs."""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np
import pytest

from service.errors import PhriError
from service.nodes.cycle_log import CONTROLLER_FIELDS, DRIVER_FIELDS, CycleLog, load
from service.nodes.cycle_report import Thresholds, attribute
from service.nodes.host_steal import TICK, StealSampler, StealWatch, read_steal

DT = 1e-3


def test_cycle_log_round_trip_capacity_and_last_row(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    clog = CycleLog(("a", "b", "c"), capacity=3)
    clog.add(1.0, 2.0, 3.0)
    clog.add(4.0, math.nan, math.nan)
    clog.set_last(1, 5.0, 6.0)
    clog.add(7.0, 8.0, 9.0)
    with caplog.at_level(logging.WARNING):
        clog.add(10.0, 11.0, 12.0)
        clog.add(13.0, 14.0, 15.0)
    assert clog.rows == 3 and clog.dropped == 2
    assert sum("cycle log full" in r.message for r in caplog.records) == 1  # logged once, counted always
    clog.set_last(0, -1.0)  # the table is full: the last kept row is not the last cycle's
    path = tmp_path / "c.npy"
    clog.save(path)
    t = load(path, ("a", "b", "c"))
    np.testing.assert_array_equal(t, clog.table())  # written from the table itself, as the copy
    assert t.dtype.names == ("a", "b", "c")
    np.testing.assert_array_equal(t["a"], [1.0, 4.0, 7.0])
    np.testing.assert_array_equal(t["b"], [2.0, 5.0, 8.0])
    np.testing.assert_array_equal(t["c"], [3.0, 6.0, 9.0])
    with pytest.raises(PhriError, match="columns"):
        load(path, ("a", "b"))
    with pytest.raises(PhriError, match="cannot read"):
        load(tmp_path / "missing.npy", ("a",))
    with pytest.raises(PhriError, match="capacity"):
        CycleLog(("a",), 0)


def _fake_stat(path: Path, steal: list[int]) -> None:
    lines = [f"cpu  1 2 3 4 5 6 7 {sum(steal)} 0 0"]
    lines += [f"cpu{i} 1 2 3 4 5 6 7 {s} 0 0" for i, s in enumerate(steal)]
    tmp = path.with_suffix(".tmp")
    tmp.write_text("\n".join([*lines, "intr 1 2 3", "ctxt 5"]) + "\n", encoding="ascii")
    tmp.replace(path)  # whole, as the kernel's file reads


def test_read_steal_and_sampler_on_a_fake_proc_stat(tmp_path: Path) -> None:
    stat = tmp_path / "stat"
    _fake_stat(stat, [3, 40])
    assert read_steal(stat) == {0: 3 * TICK, 1: 40 * TICK}
    sampler = StealSampler([1, 0], period=0.002, path=stat).start()
    _fake_stat(stat, [5, 47])
    time.sleep(0.05)
    rows = sampler.stop()
    assert rows.shape[1] == 3 and rows.shape[0] >= 3
    assert np.all(np.diff(rows[:, 0]) > 0)
    assert rows[0, 1] == pytest.approx(40 * TICK) and rows[-1, 1] == pytest.approx(47 * TICK)
    assert rows[0, 2] == pytest.approx(3 * TICK) and rows[-1, 2] == pytest.approx(5 * TICK)
    with pytest.raises(PhriError, match=r"CPUs \[7\]"):
        StealSampler([7], path=stat)
    stat.write_text("cpu0 1 2 x 4\n", encoding="ascii")
    with pytest.raises(PhriError, match="malformed"):
        read_steal(stat)
    with pytest.raises(PhriError, match="cannot read"):
        read_steal(tmp_path / "none")
    good = tmp_path / "stat2"
    _fake_stat(good, [1])
    sampler = StealSampler([0], period=0.002, path=good).start()
    good.write_text("cpu0 1 2 3\n", encoding="ascii")  # a read fails while sampling
    time.sleep(0.03)
    with pytest.raises(PhriError, match="malformed"):
        sampler.stop()


def test_read_steal_of_this_host_lists_every_cpu() -> None:
    steal = read_steal()
    assert set(steal) >= {0} and all(v >= 0.0 for v in steal.values())


def _build(n: int, *, robot: set[int], state: set[int], compute: set[int], skipped: set[int],
           silent: set[int], edge: frozenset[int] = frozenset()) -> tuple[np.ndarray, np.ndarray]:
    """Driver and controller logs of a run whose bad cycles have known causes.

    A clean cycle: state published at 10 s + k ms, taken 40 µs later, reply sent 150 µs after
    that, arriving 40 µs later (230 µs). ``state``: taken 2.2 ms late (reply outside the
    window). ``compute``: reply sent 600 µs after the take (late, inside the window).
    ``robot``: sent in time, arriving 1 ms later (outside the window). ``skipped``: never
    answered; the next state is taken 1.5 ms after the skipped one's publication (late).
    ``silent``: nothing logged by the controller. ``edge``: sent 0.48 ms after publication and
    arriving after the usual 40 µs (late by the controller's part, not by the reply's way).
    """
    t_pub = 10.0 + np.arange(n) * DT
    take = t_pub + 40e-6
    for k in state:
        take[k] = t_pub[k] + 2.2e-3
    for k in skipped:
        take[k + 1] = t_pub[k] + 1.5e-3
    sent = take + 150e-6
    for k in compute:
        sent[k] = take[k] + 600e-6
    for k in edge:
        sent[k] = t_pub[k] + 480e-6
    reply = sent + 40e-6
    for k in robot:
        reply[k] = sent[k] + 1.0e-3
    answered = np.ones(n, dtype=bool)
    answered[list(skipped | silent)] = False
    reply[~answered] = math.nan
    # the answering thread's CPU time: the usual 140 µs, all of a slow answer (even ``compute``
    # counters) or 150 µs of a preempted one (odd ones, and the ``edge`` ones)
    def cpu_answer(k: int) -> float:
        if k not in compute:
            return 140e-6
        return sent[k] - take[k] - 10e-6 if k % 2 == 0 else 150e-6

    d = CycleLog(DRIVER_FIELDS, n)
    c = CycleLog(CONTROLLER_FIELDS, n)
    for k in range(n):
        in_window = reply[k] - t_pub[k] <= 0.8e-3
        d.add(k, t_pub[k] - 20e-6, t_pub[k], reply[k] if in_window else math.nan,
              sent[k] if in_window else math.nan, 4, 3)
        if answered[k]:
            c.add(take[k] - 0.3e-3, take[k], 1, 0.28e-3, k, sent[k], 120.0, cpu_answer(k))
    return d.table(), c.table()


def test_attribution_against_a_run_with_known_causes() -> None:
    n = 400
    robot, state, compute = {20, 21, 300}, set(range(100, 106)), {50, 51, 52, 250}
    skipped, silent = {200}, {n - 1}
    drv, ctl = _build(n, robot=robot, state=state, compute=compute, skipped=skipped, silent=silent,
                      edge=frozenset({70, 71}))
    r = attribute(drv, ctl)
    # a skipped state and the one answered after it were both taken late; the last cycle has
    # nothing from the controller after it to compare with
    assert r["by_cause"] == {"robot_side": 3, "state_late": 6 + 2, "compute_late": 4 + 2, "unknown": 1}
    assert r["bad"] == 18 and r["cycles"] == n and r["bad_fraction"] == pytest.approx(18 / n)
    ph = r["outages"].pop("phase")
    assert r["outages"] == {"count": 1, "cycles": 6, "longest": 6}
    assert ph["share"] == 1.0 and ph["period_ms"] == 50.0 and ph["uniform"] == 0.05
    # 50, 52 and 250 worked 590 µs; 51 and the edge ones 70, 71 were off their CPU for 290-450 µs
    assert r["compute_late_split"] == {"preempted": 3, "on_cpu": 3}
    split = r["latency_split_us"]
    assert split["controller_part"]["p50"] == pytest.approx(190.0, abs=1.0)
    assert split["robot_part"]["p50"] == pytest.approx(40.0, abs=1.0)
    # a silent controller in between: the state counts as taken with the next answered one
    drv, ctl = _build(n, robot=set(), state=set(), compute=set(), skipped=set(), silent={10})
    expect = {"robot_side": 0, "state_late": 1, "compute_late": 0, "unknown": 0}
    assert attribute(drv, ctl)["by_cause"] == expect


def test_attribution_folds_compute_late_cycles_on_the_counter() -> None:
    """Compute-late cycles at counters 3, 13, 23, ... and three others: the 10- and 20-cycle
    folds find residue 3 (and 3 or 13), the 4-cycle fold splits them over two residues."""
    n = 2000
    periodic = set(range(3, n, 10))
    others = {500, 1001, 1502}
    drv, ctl = _build(n, robot=set(), state=set(), compute=periodic | others, skipped=set(), silent=set())
    r = attribute(drv, ctl)
    late = np.array(sorted(periodic | others))
    assert r["by_cause"]["compute_late"] == late.size
    ph = r["phase"]
    assert ph["10"] == {"residue": 3, "share": pytest.approx(len(periodic) / late.size), "uniform": 0.1}
    assert ph["20"]["residue"] in (3, 13) and ph["20"]["uniform"] == 0.05
    # brute force: the largest residue count of each fold
    for p in (4, 10, 20):
        counts = [int((late % p == k).sum()) for k in range(p)]
        assert ph[str(p)]["share"] == pytest.approx(max(counts) / late.size)
        assert ph[str(p)]["residue"] == counts.index(max(counts))
    assert ph["4"]["share"] < 0.6 * ph["10"]["share"]  # every other residue of 4 (10 = 2 mod 4)


def test_attribution_folds_outages_on_50_ms() -> None:
    """Outages starting at 12, 62 and 112 ms past a multiple of 50 ms (phase 12 ms: the bin from
    10 ms) and one at phase 30 ms: the busiest bin is 10-12.5 ms with three of four."""
    n = 1000
    state = {k + j for k in (112, 162, 212, 330) for j in range(3)}  # states published at 10 s + k ms
    drv, ctl = _build(n, robot=set(), state=state, compute=set(), skipped=set(), silent=set())
    r = attribute(drv, ctl)
    assert r["outages"]["count"] == 4
    assert r["outages"]["phase"] == {"period_ms": 50.0, "bin_ms": pytest.approx(10.0), "share": 0.75,
                                     "uniform": 0.05}


def test_attribution_with_steal_ticks_against_a_brute_force_count() -> None:
    n = 3000
    state = set(range(1000, 1006)) | set(range(2500, 2505))
    drv, ctl = _build(n, robot={500}, state=state, compute={1500}, skipped=set(), silent=set())
    t0 = 10.0
    ts = t0 - 0.05 + np.arange(0, 3.2, 0.01)
    cpu_d = np.zeros(ts.size)
    cpu_c = np.zeros(ts.size)
    cpu_c[ts > t0 + 1.003] += TICK  # a tick on the controller's CPU during the first outage
    cpu_d[ts > t0 + 0.2] += TICK  # one on the driver's CPU, far from any bad cycle
    steal = np.column_stack([ts, cpu_d, cpu_c])
    th = Thresholds(steal_window=0.025)
    r = attribute(drv, ctl, steal=steal, thresholds=th)
    s = r["steal"]
    assert s["driver_cpu_ms"] == pytest.approx(TICK * 1e3)
    assert s["controller_cpu_ms"] == pytest.approx(TICK * 1e3)
    # brute force: a cycle is near a tick if the sample interval holding the tick meets t ± window
    t_pub = drv["t_pub"]
    near = np.zeros(n, dtype=bool)
    for col in (1, 2):
        for k in np.flatnonzero(np.diff(steal[:, col]) > 0):
            near |= (ts[k] <= t_pub + th.steal_window) & (ts[k + 1] >= t_pub - th.steal_window)
    assert s["base_near_tick"] == pytest.approx(near.mean())
    lat = drv["t_reply"] - t_pub
    bad = ~(lat <= th.late)
    assert s["bad_near_tick"] == pytest.approx(near[bad].mean())
    assert s["near_tick_by_cause"]["state_late"] == pytest.approx(6 / 11)
    assert s["near_tick_by_cause"]["robot_side"] == 0.0
    assert s["outages_near_controller_tick"] == pytest.approx(0.5)


def test_attribution_rejects_an_empty_driver_log() -> None:
    empty = np.zeros(0, dtype=[(f, "<f8") for f in DRIVER_FIELDS])
    ctl = np.zeros(0, dtype=[(f, "<f8") for f in CONTROLLER_FIELDS])
    with pytest.raises(PhriError, match="empty"):
        attribute(empty, ctl)


def test_steal_watch_totals_and_rate_limited_warnings(tmp_path: Path,
                                                     caplog: pytest.LogCaptureFixture) -> None:
    stat = tmp_path / "stat"
    _fake_stat(stat, [100, 200])
    watch = StealWatch([1], every=1.0, warn_every=10.0, path=stat)
    with caplog.at_level(logging.WARNING):
        watch.update(0.0)  # first read: nothing stolen yet
        _fake_stat(stat, [100, 203])
        watch.update(0.5)  # before `every`: not read
        assert watch.total == 0.0
        watch.update(1.0)
        assert watch.total == pytest.approx(3 * TICK) and watch.warnings == 1
        _fake_stat(stat, [150, 204])  # CPU 0 is not watched
        watch.update(2.0)
        assert watch.total == pytest.approx(4 * TICK) and watch.warnings == 1  # within warn_every
        _fake_stat(stat, [150, 210])
        watch.update(11.0)
    assert watch.warnings == 2
    assert sum("the host took" in r.message for r in caplog.records) == 2
    assert watch.summary() == {"cpus": [1], "total_ms": pytest.approx(10 * TICK * 1e3),
                               "worst_interval_ms": pytest.approx(6 * TICK * 1e3)}
    every = StealWatch(None, path=stat)
    assert every.cpus == [0, 1]
    missing = StealWatch([0], path=tmp_path / "none")  # no /proc/stat: nothing to watch, no error
    missing.update(5.0)
    assert missing.cpus == [] and missing.total == 0.0
