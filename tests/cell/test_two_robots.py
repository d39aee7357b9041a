"""Thesis 4.6.3 as a cell: two iiwa, robot 1 avoids robot 2 with critical points from the geometry
process over the bus (lockstep, real processes).

Short forms (default): 1.5 s of robot time (the approach, robot 1 waiting while robot 2 is at the
common target, robot 2 leaving) and a kill/restart of the geometry process. Long forms: the whole
5 s scenario without and with pushes, with the Fig. 4.14-style figure.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from two_robots import (
    BRAKE_AFTER,
    CELL,
    D_S,
    MAX_AGE,
    ROOT,
    V_MAX,
    Distances,
    TwoRun,
    distances,
    per_link_minimum,
    run_two,
    stale_events,
)

from geometry.figure import AvoidanceSeries, avoidance_figure

NEAR = 0.1
"""The approach speed is judged on rows closer than d_s + NEAR [m] (robot 1's rows are active from
d_s + 0.26 m on, where they start braking an approach of up to 1 m/s down to v_max)."""
THESIS_MIN = {"iiwa_link_5": 0.0304, "iiwa_link_6": 0.0321, "iiwa_link_7": 0.0308}
"""Thesis 4.6.3 with pushes: lowest distance of links 5, 6, 7 [m]."""


def approach_speed_per_row(dist: Distances) -> tuple[np.ndarray, np.ndarray]:
    """Largest approach speed of every row while it is closer than ``d_s + NEAR``, and the
    fraction of those samples above ``v_max`` + 5 mm/s."""
    inside = dist.d < D_S + NEAR
    rate = np.where(inside, dist.rate, -np.inf)
    peak = rate.max(axis=0)
    over = (rate > V_MAX + 0.005).sum(axis=0) / np.maximum(inside.sum(axis=0), 1)
    return peak, over


def slows_and_waits(dist: Distances) -> dict[str, float]:
    """Robot 1's TCP speed before, and while, robot 2 is near (shortest distance < d_s + 1 cm)."""
    near = dist.shortest < D_S + 0.01
    first = int(np.argmax(near)) if near.any() else len(dist.t)
    return {
        "free_peak": float(dist.tcp_speed[:first].max(initial=0.0)),
        "near_median": float(np.median(dist.tcp_speed[near])) if near.any() else float("nan"),
        "near_max": float(dist.tcp_speed[near].max(initial=0.0)),
        "near_time": float(near.sum() * 1e-3),
        "slow_time": float((near & (dist.tcp_speed < 0.05)).sum() * 1e-3),
    }


def report(run: TwoRun, dist: Distances, tag: str) -> str:
    peak, over = approach_speed_per_row(dist)
    top = np.argsort(-peak)[:4]
    rows = ", ".join(f"{dist.names[i]} {peak[i]:.3f} m/s ({over[i] * 100:.1f} % > v_max)" for i in top)
    us = run.compute_us[len(run.compute_us) // 10:] if run.compute_us is not None else np.zeros(1)
    w = slows_and_waits(dist)
    links = {k: round(v, 4) for k, v in per_link_minimum(dist).items() if k in THESIS_MIN}
    return (f"[{tag}] min distance {dist.shortest.min():.4f} m; per link {links} (thesis with pushes "
            f"{THESIS_MIN}); peak approach speed per row within d_s + 0.1 m: {rows}; robot 1 TCP: free peak "
            f"{w['free_peak']:.3f} m/s, while robot 2 is near (d < d_s + 1 cm, {w['near_time']:.3f} s): "
            f"median {w['near_median']:.3f} m/s, max {w['near_max']:.3f} m/s, below 5 cm/s for "
            f"{w['slow_time']:.3f} s; "
            f"geometry cycle p50 {np.percentile(us, 50):.0f} us p99 {np.percentile(us, 99):.0f} us")


def test_robot1_keeps_the_safe_distance_saturates_the_approach_speed_and_waits(tmp_path):
    run = run_two(tmp_path, 1500)
    dist = distances(run)
    print(report(run, dist, "no pushes, 1.5 s"))
    shortest = dist.shortest
    # the arms do come close (the avoidance is exercised), and robot 1 never goes below d_s by > 1 mm
    assert shortest.min() < D_S + 0.005
    assert shortest.min() >= D_S - 1e-3
    # the approach speed saturates at v_max: the closest rows reach it and none exceeds it by > 2 cm/s
    peak, over = approach_speed_per_row(dist)
    assert peak.max() > 0.9 * V_MAX
    assert peak.max() < V_MAX + 0.02, dict(zip(dist.names, peak.round(3), strict=True))
    assert over.max() < 0.01
    # robot 1 slows and waits while robot 2 is near
    w = slows_and_waits(dist)
    assert w["free_peak"] > 0.3
    assert w["near_median"] < 0.25 * w["free_peak"]
    assert w["slow_time"] > 0.1
    assert run.r1["replied"].all() and run.r2["replied"].all()
    events = " ".join(run.controller1["events"])
    assert "solver_error" not in events
    assert run.controller1["geometry"]["constraints"]["robot2"]["received"] >= 1490


# While the geometry process is down the drivers run out of step (robot 2 up to seconds ahead).
# The restarted process answers robot 1 without critical points until it has caught up (no rows
# from states of different robot times), so robot 1 stays braked and resumes from both robots'
# states at one robot time; the run ends 700 fresh cycles after that.
def test_killing_the_geometry_process_stops_robot1_and_a_restart_resumes_avoidance(tmp_path):
    kill_at, restart_at = 450, 1000
    run = run_two(tmp_path, 9000, kill_geometry_after=kill_at, restart_geometry_after=restart_at,
                  resume_cycles=700)
    geo_events = run.controller1["geometry"]["events"]
    stale = [float(e.split()[0]) for e in geo_events if " stale " in e]
    fresh = [float(e.split()[0]) for e in geo_events if " fresh " in e]
    assert stale, geo_events
    t_stale = stale[-1] if len(stale) == 1 else next(s for s in stale if s > kill_at * 1e-3 - 0.05)
    t_fresh = next(f for f in fresh if f > t_stale)
    t = run.r1["t"]
    dq = run.r1["truth/dq"]
    joint_speed = np.linalg.norm(dq, axis=1)
    ages = [a for ts, a in stale_events(run.controller1) if abs(ts - t_stale) < 1e-6]
    # robot 1 keeps no approach towards where robot 2 last was (robot 2 frozen at the stale time)
    frozen = distances(run, frozen_r2_at=t_stale)
    live = distances(run)
    paired = distances(run, wall=True)  # after the restart the drivers' clocks differ
    i0 = int(np.searchsorted(t, t_stale))
    i_fresh = int(np.searchsorted(t, t_fresh))
    rate0 = float(frozen.rate[i0].max())
    braking = max(rate0, 0.0) ** 2 / (2 * 0.9 * 4.0)  # approach under way braked with κ |a_min|
    d0 = float(frozen.shortest[i0])
    d_hold = float(frozen.shortest[i0:i_fresh].min())
    stopped = t_stale + BRAKE_AFTER + 0.25
    js = joint_speed[(t > stopped) & (t < t_fresh)]
    after = paired.shortest[i_fresh:]
    speed_after = paired.tcp_speed[i_fresh:]
    lag = run.r2_wall["robot_time"] - run.r1["robot_time"]
    i_min = i_fresh + int(np.argmin(after)) if after.size else i_fresh
    print(f"kill at r1 cycle {kill_at} (t >= {kill_at * 1e-3:.3f} s): stale at {t_stale:.3f} s "
          f"(age at detection "
          f"{[round(a * 1e3, 1) for a in ages]} ms; max_age {MAX_AGE * 1e3:.0f} ms); shortest distance then "
          f"{live.shortest[i0]:.4f} m, approach speed {rate0:.3f} m/s; towards robot 2's last pose: "
          f"{d0:.4f} m -> min {d_hold:.4f} m while stale (braking allowance {braking * 1e3:.1f} mm); "
          f"joint speed "
          f"at the stale event {joint_speed[i0]:.3f} rad/s, max from +{BRAKE_AFTER + 0.25:.2f} s to fresh "
          f"{js.max(initial=0.0):.4f} rad/s; fresh again at {t_fresh:.3f} s; after: min distance "
          f"{after.min():.4f} m, "
          f"robot 1 TCP peak speed {speed_after.max(initial=0.0):.3f} m/s; robot 2's clock ahead by "
          f"{lag.min():.3f} to {lag.max():.3f} s after the outage; after-fresh minimum at "
          f"{t[i_min]:.3f} s (robot 2 ahead by {lag[i_min]:.3f} s)")
    # notices within the configured age: the last data is of a cycle at or after the kill request
    # (robot 1 at kill_at cycles; the lockstep cell runs on while the kill is delivered)
    assert t_stale - kill_at * 1e-3 <= MAX_AGE + 0.02
    if ages:  # the controller's event, when still among its last ten
        assert ages[0] <= MAX_AGE + 1.5e-3
    assert joint_speed[t < t_stale].max() > 0.1  # it was moving
    assert d_hold >= min(d0, D_S) - braking - 2e-3
    # it stops and stays at rest while the data is old
    assert js.size > 50, "geometry process restarted too early to see the stop"
    assert js.max() < 0.02
    # restart: fresh data, the avoidance resumes and robot 1 moves on its task again
    assert after.min() >= D_S - 1e-3
    assert speed_after.max() > 0.1
    assert run.geometry["cycles"] > 500


def _full(tmp_path, tag: str, scenario=None) -> tuple[TwoRun, Distances]:
    run = run_two(tmp_path / tag, 5000, r1_scenario=scenario)
    return run, distances(run)


def _series(label: str, run: TwoRun, dist: Distances) -> AvoidanceSeries:
    d, v = dist.per_link()
    return AvoidanceSeries(label, dist.t, dist.links(), d, v, run.r1["estimated/tau_ext"])


@pytest.mark.long
def test_full_scenario_without_and_with_pushes(tmp_path):
    """Thesis 4.6.3: 5 s without and with a push on robot 1; Fig. 4.14 and the per-link minima."""
    plain, d_plain = _full(tmp_path, "plain")
    print(report(plain, d_plain, "no pushes, 5 s"))
    pushed, d_push = _full(tmp_path, "push", CELL.parent / "two_iiwa/r1_push.yaml")
    print(report(pushed, d_push, "pushes 0.5-4.9 s, 5 s"))
    out = ROOT / "out/two_iiwa"
    series = [_series("without pushes", plain, d_plain), _series("with pushes", pushed, d_push)]
    path = avoidance_figure(series, out / "fig4_14_two_iiwa.png", safe_distance=D_S, approach_speed_max=V_MAX,
                            links=list(THESIS_MIN), title="Thesis 4.6.3: robot 1 avoiding robot 2")
    minima = {"without": per_link_minimum(d_plain), "with": per_link_minimum(d_push),
              "thesis_with": THESIS_MIN}
    (out / "two_iiwa_minima.json").write_text(json.dumps(minima, indent=1), encoding="utf-8")
    print(f"figure {path}")
    assert d_plain.shortest.min() >= D_S - 1e-3
    peak, _ = approach_speed_per_row(d_plain)
    assert peak.max() < V_MAX + 0.02
    # pushed towards robot 2 the rows hold against the push: no collision, close to d_s
    assert d_push.shortest.min() > 0.0
    assert np.abs(pushed.r1["truth/tau_ext"]).max() > 1.0  # the push acted
    assert path.exists()
