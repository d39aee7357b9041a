"""Thesis 4.6.3 as a cell: two iiwa, robot 1 avoids robot 2 with critical points from the geometry
process over the bus (lockstep, real processes)."""

from __future__ import annotations

import numpy as np
import pytest
from two_robots import distances, per_link_minimum, run_two

# Four processes in lockstep for 2-2.5 s of robot time: the last cycle's reply can race the
# shutdown of the other robot's processes, so these run with the long tests until that is fixed.
pytestmark = pytest.mark.long

D_S = 0.04


def test_robot1_keeps_the_safe_distance_from_robot2(tmp_path):
    run = run_two(tmp_path, 2500)
    t, names, d = distances(run)
    shortest = d.min(axis=1)
    per_link = per_link_minimum(names, d)
    rate = -np.gradient(shortest, t)  # approach speed of the closest pair [m/s]
    us = run.compute_us[len(run.compute_us) // 10:]
    print(f"min distance {shortest.min():.4f} m; per link {({k: round(v, 4) for k, v in per_link.items()})}; "
          f"max approach speed (d < 0.15 m) {rate[shortest < 0.15].max(initial=0.0):.3f} m/s; geometry cycle "
          f"p50 {np.percentile(us, 50):.0f} us p99 {np.percentile(us, 99):.0f} us")
    # the arms do come close (the avoidance is exercised) ...
    assert shortest.min() < D_S + 0.01
    # ... and robot 1 never goes below d_s by more than 1 mm
    assert shortest.min() >= D_S - 1e-3
    assert run.r1["replied"].all() and run.r2["replied"].all()
    events = " ".join(run.controller1["events"])
    assert "geometry_stale" not in events and "solver_error" not in events
    assert run.controller1["geometry"]["constraints"]["robot2"]["received"] > 2000


def test_killing_the_geometry_process_stops_robot1(tmp_path):
    run = run_two(tmp_path, 2000, kill_geometry_after=700)
    events = run.controller1["geometry"]["events"]
    stale = [e for e in events if "stale" in e]
    assert stale, events
    t_stale = float(stale[0].split()[0])
    t = run.r1["t"]
    dq = run.r1["truth/dq"]
    after = t > t_stale + 0.4
    assert after.any(), f"run too short after the stale event at {t_stale} s"
    # robot 1 brakes (damping fallback once the data stays old) and keeps slowing down
    speed = np.linalg.norm(dq, axis=1)
    late = speed[after]
    print(f"stale at {t_stale:.3f} s; joint speed before {speed[t < t_stale].max():.3f} rad/s, "
          f"at +0.4 s {late[0]:.3f} rad/s, at the end {late[-1]:.3f} rad/s")
    assert speed[t < t_stale].max() > 0.1  # it was moving
    assert late[-1] < 0.6 * late[0]
    assert any("braking" in e for e in run.controller1["events"])
