"""Network faults between driver and controller hosts: delay above the period, 5 % loss, partition.

The driver runs in one network namespace and the controller in another, joined through a router
namespace whose link is impaired (`netns_helpers`: tc netem where the kernel has it, else the
same per-packet delay / loss / partition in userspace behind a TUN device). Realtime mode (the
driver is the clock, as the robot). Each test commands the robot on a clean link, injects the
fault, clears it and checks from the driver's recording (ground truth, FRI session and quality
per cycle) that:

- the robot grades the link as FRI would: a session never stays COMMANDING_ACTIVE with the
  quality below GOOD; the quality distribution of each phase is printed;
- a fault that drops the quality below GOOD ends the session in STOP1 and the robot comes to rest;
- no joint crosses its position limits (configured and hardware) nor its hardware velocity limit;
- after the link is clean again a new session is commanded (COMMANDING_ACTIVE to the end).

The partition runs by default; delay and loss are long tests.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from cell_helpers import wait_for
from netns_helpers import (
    CONTROLLER_IP,
    DRIVER_IP,
    NsProc,
    impaired_link,
    netem_available,
    tun_available,
    unavailable,
)

from drivers.fri.protocol import ConnectionQuality, SafetyState, SessionState
from service.config.robot import load_robot_config
from service.scenario.recording import Recording

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs" / "scenarios" / "demo_posture_push.yaml"
ROBOT = load_robot_config(ROOT / "configs" / "robots" / "iiwa14" / "robot.yaml")
Q_MIN = np.array(ROBOT.limits.position_min)
Q_MAX = np.array(ROBOT.limits.position_max)
V_MAX = np.array(ROBOT.limits.velocity_max)
LIM_MIN = np.radians([-165, -115, -165, -115, -165, -115, -170])
LIM_MAX = np.radians([165, 115, 165, 115, 165, 115, 170])
ACTIVE = float(SessionState.COMMANDING_ACTIVE)
STOP1 = float(SafetyState.STOP1)
PERIOD = 0.002
"""FRI send period of the test cell [s]."""
REST = 1e-3
"""Joint speed below which the robot counts as at rest [rad/s]."""


def _skip_reason() -> str | None:
    reason = unavailable()
    if reason is None and not netem_available() and not tun_available():
        reason = "neither the netem qdisc nor /dev/net/tun is available for the link impairment"
    return reason


def _placement(i: int) -> dict[str, Any]:
    """Driver (0) and controller (1) each on a CPU of their own under SCHED_FIFO (root), so the
    link is what degrades the exchange, not the other work of the machine."""
    cpus = sorted(os.sched_getaffinity(0))
    return {"cpu": [cpus[i % len(cpus)]], "rt_priority": 50} if len(cpus) >= 2 else {"rt_priority": 50}


def _write_cell(folder: Path) -> Path:
    """The demo scenario (TCP circle, moving all the time) plus joint limits, and a two-host cell."""
    scen = yaml.safe_load(SCENARIO.read_text(encoding="utf-8"))
    scen["robot"] = str(ROOT / "configs" / "robots" / "iiwa14" / "robot.yaml")
    scen["duration"] = 30.0
    scen["sim"]["wrenches"] = []
    # FRI's send period may be 1-10 ms: 2 ms leaves the routed link (and a shared 2-CPU machine)
    # room, and 2 ms one-way delay still puts every reply beyond its cycle
    scen["sim"]["control_period"] = PERIOD
    # 5 bad cycles of 100 end a session (bad fraction 0.05 > 0.04); a reply is on time within 0.9
    # ms and a late one weighs a tenth of a miss (steady on a loaded 2-CPU machine)
    scen["sim"]["quality"] = {"good_max": 0.04, "late_fraction": 0.9, "late_weight": 0.1}
    scen["controller"]["constraints"] = [{
        "kind": "joint_limits", "name": "joint_limits",
        "position_min": {"deg": np.degrees(LIM_MIN).round(6).tolist()},
        "position_max": {"deg": np.degrees(LIM_MAX).round(6).tolist()},
        "velocity_max": {"deg": [60] * 7}, "acceleration_max": {"deg": [300] * 7},
    }]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "scenario.yaml").write_text(yaml.safe_dump(scen, sort_keys=False), encoding="utf-8")
    cell = {
        "name": "cell",
        "timing": {"mode": "realtime"},
        "bus": {"connect_timeout_ms": 500},
        "security": {"mode": "off"},
        "robots": [{
            "name": "iiwa",
            "scenario": "scenario.yaml",
            "driver": {"listen": [f"tcp/{DRIVER_IP}:7447"], **_placement(0)},
            "controller": {"listen": [f"tcp/{CONTROLLER_IP}:7448"], **_placement(1)},
        }],
        "monitor": {"enabled": False},
    }
    path = folder / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False), encoding="utf-8")
    return path


def _distribution(quality: np.ndarray) -> dict[str, float]:
    n = max(len(quality), 1)
    return {q.name: round(float(np.count_nonzero(quality == q)) / n, 4) for q in ConnectionQuality}


def _run_fault(tmp_path: Path, fault: dict[str, Any], *, baseline: float = 1.0, fault_s: float = 1.5,
               after: float = 4.0, attempts: int = 3) -> dict[str, Any]:
    """`_run_fault_once`, again (up to ``attempts`` runs) when the fault did not meet an active session.

    The precondition of every fault test is a session that is commanding when the link degrades;
    a clean link may end a session now and then (``active_before`` tells how often), and a fault
    injected in such a gap tests nothing.
    """
    out: dict[str, Any] = {}
    for k in range(attempts):
        out = _run_fault_once(tmp_path / f"run{k}", fault, baseline=baseline, fault_s=fault_s, after=after)
        if out["active_at_fault"]:
            return out
    raise AssertionError(f"the fault met no active session in {attempts} runs: {out}")


def _run_fault_once(tmp_path: Path, fault: dict[str, Any], *, baseline: float, fault_s: float,
                    after: float) -> dict[str, Any]:
    """Command the robot, inject ``fault`` for ``fault_s`` seconds, clear it; returns the analysis."""
    reason = _skip_reason()
    if reason is not None:
        pytest.skip(reason)
    cell = _write_cell(tmp_path)
    duration = baseline + fault_s + after + 0.5
    rec_path, drv_sum = tmp_path / "series.npz", tmp_path / "driver.json"
    ctl_sum = tmp_path / "controller.json"
    env_cpu = sorted(os.sched_getaffinity(0))
    with impaired_link() as nf:
        drv = NsProc("driver", nf.ns.exec_prefix(nf.ns.drv),
                     ["driver", str(cell), "--insecure", "--duration", repr(duration),
                      "--record", str(rec_path), "--summary", str(drv_sum)], tmp_path)
        ctl = NsProc("controller", nf.ns.exec_prefix(nf.ns.ctl),
                     ["controller", str(cell), "--insecure", "--summary", str(ctl_sum)], tmp_path)
        try:
            bound = wait_for(lambda: "FRI session bound" in drv.log() or not drv.alive(), timeout=90.0)
            assert bound and drv.alive(), f"no session:\n{drv.log()[-3000:]}\n{ctl.log()[-3000:]}"
            wait_for(lambda: False, timeout=baseline)
            t_fault = nf.set(**fault)
            wait_for(lambda: not drv.alive(), timeout=fault_s)
            t_clear = nf.clear()
            drv.wait(timeout=duration + 30.0)
        finally:
            drv.stop()
            ctl.stop()
        backend = nf.backend
    assert drv.p.returncode == 0, drv.log()[-3000:]
    rec = Recording.load(rec_path)
    summary = json.loads(drv_sum.read_text(encoding="utf-8"))
    wall = rec["wall_time"]
    ses, qual, saf = rec["session_state"], rec["quality"], rec["safety_state"]
    q, dq = rec["truth/q"], rec["truth/dq"]
    before = (wall >= t_fault - 0.8 * baseline) & (wall < t_fault)
    just_before = (wall >= t_fault - 0.05) & (wall < t_fault)
    during = (wall >= t_fault) & (wall < t_clear)
    post = wall >= t_clear
    ended = np.flatnonzero(during & (ses != ACTIVE))
    stop1 = np.flatnonzero(during & (saf == STOP1))
    active_after = np.flatnonzero(post & (ses == ACTIVE))
    end_fault = during & (wall >= t_clear - 0.2)
    out = {
        "backend": backend,
        "fault": fault,
        "cycles": len(wall),
        "quality_before": _distribution(qual[before]),
        "quality_during": _distribution(qual[during]),
        "quality_after": _distribution(qual[post]),
        "active_before": float(np.mean(ses[before] == ACTIVE)) if before.any() else 0.0,
        "active_at_fault": bool(just_before.any() and (ses[just_before] == ACTIVE).all()),
        "active_during": float(np.mean(ses[during] == ACTIVE)) if during.any() else 0.0,
        "session_end_ms": None if not len(ended) else 1e3 * (wall[ended[0]] - t_fault),
        "stop1_ms": None if not len(stop1) else 1e3 * (wall[stop1[0]] - t_fault),
        "rest_speed_end_of_fault": float(np.abs(dq[end_fault]).max()) if end_fault.any() else None,
        "recommanded_ms": None if not len(active_after) else 1e3 * (wall[active_after[0]] - t_clear),
        "active_last_s": float(np.mean(ses[wall >= wall[-1] - 1.0] == ACTIVE)),
        "active_with_quality_below_good": int(np.count_nonzero((ses == ACTIVE)
                                                               & (qual < ConnectionQuality.GOOD))),
        "q_margin_min_rad": float(min((q - LIM_MIN).min(), (LIM_MAX - q).min())),
        "dq_over_hw_limit": float((np.abs(dq) / V_MAX).max()),
        "connects": summary["connects"],
        "recoveries": summary["recoveries"],
        "missed": summary["missed"],
        "cpus": len(env_cpu),
    }
    print(f"\nnetem {fault}: " + json.dumps(out, indent=1))
    # always: FRI's rule held, no limit crossed; the fault met an active session (else `_run_fault`
    # runs it again)
    assert out["active_with_quality_below_good"] == 0, out
    assert out["q_margin_min_rad"] > 0.0 and (q >= Q_MIN).all() and (q <= Q_MAX).all(), out
    assert out["dq_over_hw_limit"] < 1.0, out
    if not out["active_at_fault"]:
        return out
    # clean again: a new session is commanded and stays so
    assert out["recommanded_ms"] is not None and out["active_last_s"] > 0.9, out
    out["_arrays"] = (wall, ses, saf, dq, t_fault, t_clear)
    return out


def _assert_safe_stop(out: dict[str, Any]) -> None:
    """The session ended, the robot stopped in STOP1 and was at rest before the link came back."""
    assert out["session_end_ms"] is not None and out["session_end_ms"] < 200.0, out
    assert out["stop1_ms"] is not None and out["stop1_ms"] < 200.0, out
    assert out["rest_speed_end_of_fault"] is not None and out["rest_speed_end_of_fault"] < REST, out
    assert out["recoveries"] >= 1 and out["connects"] >= 1, out


def test_partition_stops_in_stop1_and_recovers(tmp_path: Path) -> None:
    """A cut link (100 % loss both ways): STOP1 at once, at rest, then a new session."""
    out = _run_fault(tmp_path, {"partition": True}, fault_s=1.0)
    _assert_safe_stop(out)
    assert out["quality_during"]["POOR"] > 0.5, out
    assert out["active_during"] < 0.1, out


@pytest.mark.long
def test_delay_above_period_stops_in_stop1_and_recovers(tmp_path: Path) -> None:
    """2 ms one-way delay (the period is 1 ms): every reply misses its cycle: STOP1, at rest, recovery."""
    out = _run_fault(tmp_path, {"delay_ms": 2.0})
    _assert_safe_stop(out)
    assert out["quality_during"]["GOOD"] + out["quality_during"]["EXCELLENT"] < 0.05, out
    assert out["active_during"] < 0.1, out


@pytest.mark.long
def test_loss_5pct_graded_as_fri_would(tmp_path: Path) -> None:
    """5 % packet loss both ways: about 10 % of the cycles lose their state or reply (TCP then retransmits).

    FRI grades that POOR/FAIR (above the 4 % bad fraction GOOD allows), so the session must end
    in STOP1 and not come back while the loss lasts; it recovers on a clean link.
    """
    out = _run_fault(tmp_path, {"loss": 0.05}, fault_s=3.0)
    during = out["quality_during"]
    assert during["POOR"] + during["FAIR"] > 0.5, out
    _assert_safe_stop(out)
