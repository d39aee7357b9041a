"""Thesis ch. 5 scenarios on the MuJoCo LBR: short forms by default, full runs marked long."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from service.config.scenario import load_scenario
from service.scenario.runner import run_scenario
from service.scenario.thesis.ch5 import TimcSeries, replay_timc, speed_events, summarize_timc

ROOT = Path(__file__).resolve().parents[2]
SCEN = ROOT / "configs" / "scenarios"


def _run(name: str, tmp: Path, **overrides: object):  # type: ignore[no-untyped-def]
    cfg, robot = load_scenario(SCEN / name, dict(overrides))
    res = run_scenario(cfg, robot, tmp, progress=False, figures=False)
    from service.scenario.recording import Recording

    s = replay_timc(Recording.load(res.series_path), cfg, robot)
    return res.report, s


def test_smooth_scan_short(tmp_path: Path) -> None:
    """Approach at s_int, transition along S(r), then waypoints at s_tr (first 2.5 s of the scan)."""
    report, s = _run("ch5_scan_smooth.yaml", tmp_path, duration=2.5)
    assert report["ok"]
    summ = summarize_timc(s, {})
    free = s.t > 0.2  # after the start from rest
    trans = free & (s.mode == 2)
    follow = np.abs(s.speed[trans] - s.s_max[trans])
    print("short smooth:", {k: summ[k] for k in ("waypoints_reached", "kinetic_max_j", "speed_max",
                                                 "speed_median_trajectory_free",
                                                 "speed_median_interaction_free")},
          f"transition |speed - S(r)| max {follow.max():.4f} m/s")
    assert s.mode[0] == 1 and np.any(s.mode == 2) and np.any(s.mode == 3)
    # saturation at s_int outside r_e and at s_tr inside r_i, S(r) followed in between
    inter = free & (s.mode == 1)
    assert np.all(np.abs(s.speed[inter] - 0.048) < 1e-3)
    assert summ["speed_median_trajectory_free"] == pytest.approx(0.08, abs=2e-3)
    assert np.all(s.speed[free] < 0.08 * 1.03)
    assert follow.max() < 0.01  # measured 7 mm/s: the speed lags S(r) by about 1/D = 25 ms
    assert summ["waypoints_reached"] > 60
    reached = int(s.index.max())
    d = s.waypoint_distances()[:reached]
    assert d.max() < 0.012  # every passed waypoint within r_d
    assert summ["kinetic_max_j"] < 0.15


@pytest.mark.long
def test_smooth_scan_full(tmp_path: Path) -> None:
    report, s = _run("ch5_scan_smooth.yaml", tmp_path)
    summ = summarize_timc(s, {})
    print("full smooth:", summ)
    assert report["ok"] and summ["waypoints_reached"] == 400 and not np.isnan(s.finished_t)
    assert summ["max_waypoint_distance_m"] < 0.012
    # measured 0.103 J with the inertia-weighted joint damper (0.167 J with a joint posture,
    # 0.22 J with a uniform damper: the heavy joints 1 and 3 take the null-space motion)
    assert summ["kinetic_max_j"] < 0.15
    assert summ["speed_max"] < 0.08 * 1.03


@pytest.mark.long
def test_noisy_scan_full(tmp_path: Path) -> None:
    report, s = _run("ch5_scan_noisy.yaml", tmp_path)
    summ = summarize_timc(s, {})
    events = speed_events(s, 0.08)
    print("full noisy:", summ)
    print("noisy speed events:", [(e["waypoint"], round(e["t"], 3), round(e["speed"], 4),
                                   round(e["max_turn_deg_near"]), round(1e3 * e["max_segment_m_near"], 1))
                                  for e in events])
    assert report["ok"] and summ["waypoints_reached"] == summ["waypoints"] and not np.isnan(s.finished_t)
    # the speed leaves s_tr only where the path turns abruptly or jumps over a hole
    assert events and all(e["max_turn_deg_near"] > 30.0 or e["max_segment_m_near"] > 0.005 for e in events)
    assert summ["max_waypoint_distance_m"] < 0.012
    assert summ["kinetic_max_j"] < 0.15 and summ["speed_max"] < 0.1


def _hold(hold: float, release_after: float) -> dict[str, object]:
    """Overrides: the 20 N pull at 3 s, then a holding hand for ``hold`` s from 3.8 s."""
    return {
        "sim.wrenches": [
            {"name": "pull", "body": "flange", "force": [0.0, 20.0, 0.0], "t0": 3.0, "t1": 4.0, "ramp": 0.2},
            {"name": "hold", "body": "flange", "t0": 3.8, "t1": 3.8 + hold, "ramp": 0.1,
             "spring": {"stiffness": 3000.0, "damping": 150.0}},
        ],
        "duration": 3.8 + hold + release_after,
    }


def test_held_duration_does_not_matter_short(tmp_path: Path) -> None:
    """Pulled out and held 0.5 s or 1.5 s: after the release the runs match, shifted by the hold."""
    after = 1.5
    runs = {}
    for hold in (0.5, 1.5):
        report, s = _run("ch5_held_1s.yaml", tmp_path / f"h{hold}", **_hold(hold, after))
        assert report["ok"]
        rel = s.t >= 3.8 + hold
        runs[hold] = (s, rel)
    (a, ra), (b, rb) = runs[0.5], runs[1.5]
    held = (b.t >= 4.2) & (b.t < 5.1)  # hand ramps off from 5.2 s
    print(f"held: max speed {b.speed[held].max():.4f} m/s, mode {set(b.mode[held].astype(int))}; "
          f"index after release {a.index[ra][-1]:.0f} vs {b.index[rb][-1]:.0f}; "
          f"E_T peak {a.e_total.max():.3f} vs {b.e_total.max():.3f} J")
    assert b.speed[held].max() < 0.01 and np.all(b.mode[held] == 1)  # held still, in interaction
    n = min(ra.sum(), rb.sum())
    assert abs(int(a.index[ra][n - 1]) - int(b.index[rb][n - 1])) <= 1
    assert a.r[ra][n - 1] < a.r[ra][0] - 0.05  # it returns towards the path at about s_int
    assert a.e_total.max() == pytest.approx(b.e_total.max(), rel=0.02)
    assert np.max(np.abs(a.x[ra][:n] - b.x[rb][:n])) < 0.003


@pytest.mark.long
def test_held_1s_vs_5s(tmp_path: Path) -> None:
    out = {}
    for hold in (1, 5):
        report, s = _run(f"ch5_held_{hold}s.yaml", tmp_path / f"h{hold}")
        assert report["ok"]
        out[hold] = (summarize_timc(s, {}), s)
    (a, _), (b, _) = out[1], out[5]
    print("held 1 s:", {k: a[k] for k in ("finished_t", "total_max_j", "kinetic_max_j")})
    print("held 5 s:", {k: b[k] for k in ("finished_t", "total_max_j", "kinetic_max_j")})
    assert a["waypoints_reached"] == b["waypoints_reached"] == 400
    assert b["finished_t"] - a["finished_t"] == pytest.approx(4.0, abs=0.05)
    assert b["total_max_j"] == pytest.approx(a["total_max_j"], rel=0.02)


def test_speed_events_locate_excursions() -> None:
    """Synthetic series: a dip at a sharp turn and a spike at a long segment are found and merged."""
    t = np.arange(0.0, 2.0, 1e-3)
    n = len(t)
    path = np.column_stack([np.arange(12) * 1e-3, np.zeros(12), np.zeros(12)])
    path[6:, 1] = (np.arange(6) + 1) * 1e-3  # 45° turn at waypoint 5
    path[9:, 0] += 0.008  # a hole: an 8 mm segment 8 -> 9
    speed = np.full(n, 0.08)
    speed[500:560] -= 0.02 * np.sin(np.linspace(0, np.pi, 60))  # dip, largest at t = 0.53 s
    speed[1200:1230] += 0.01
    index = np.where(t < 1.0, 5, 9).astype(float)
    z = np.zeros(n)
    s = TimcSeries(t=t, x=np.zeros((n, 3)), speed=speed, mode=np.full(n, 3.0), index=index,
                   s_max=np.full(n, 0.08), v=z, r=z, e_kin=z, e_pot=z, tau_ext=z, axis_error=z,
                   path=path, finished_t=float("nan"))
    ev = speed_events(s, 0.08)
    assert len(ev) == 2
    assert ev[0]["t"] == pytest.approx(0.53, abs=2e-3) and ev[0]["waypoint"] == 5
    assert ev[0]["speed"] == pytest.approx(0.06, abs=1e-4)
    assert ev[0]["max_turn_deg_near"] == pytest.approx(45.0)
    assert ev[1]["waypoint"] == 9 and ev[1]["max_segment_m_near"] > 0.008
    s.tau_ext[:] = 10.0  # under a push nothing counts
    assert speed_events(s, 0.08) == []
