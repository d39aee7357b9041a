"""A robot on its own motion (``motion: own``, the second robot as obstacle): its driver runs its
controller, no controller process; real processes on the bus."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
import zenoh
from cell_helpers import POSTURE, client, processes, wait_for, write_cell
from two_robots import write_two_cell

from drivers.fri.protocol import CommandMessage
from drivers.fri.wire import encode_command
from service.config.cell import load_cell, load_robot_setup
from service.config.scenario import load_scenario
from service.errors import ConfigError, PhriError
from service.launcher import Launcher, expected_processes
from service.scenario.runner import run_scenario

CHANNELS = ("t", "truth/q", "truth/dq", "truth/ddq", "truth/tau_motor", "measured/q", "estimated/tau_ext",
            "command/tau")
FOREIGN = 200


def _own(path: Path, *robots: str) -> None:
    """Put ``robots`` of the cell file at ``path`` on their own motion."""
    cell = yaml.safe_load(path.read_text(encoding="utf-8"))
    for r in cell["robots"]:
        if r["name"] in robots:
            r["motion"] = "own"
    path.write_text(yaml.safe_dump(cell, sort_keys=False), encoding="utf-8")


def test_own_motion_has_no_controller_process_and_refuses_one_and_an_avoiding_stack(tmp_path):
    path = write_two_cell(tmp_path)
    _own(path, "r2")
    cell = load_cell(path)
    names = [who for who, _ in cell.processes()]
    assert "robots.r2.controller" not in names and "robots.r1.controller" in names
    children = [c.name for c in Launcher(path, cell).children]
    assert children == ["r1.driver", "r2.driver", "geometry", "r1.controller"]
    assert not any("r2/controller" in k for k in expected_processes(cell))
    # its driver connects to robot 1's, whose states pace it in lockstep
    assert cell.driver_bus(cell.robot("r2")).connect == cell.robot("r1").driver.listen
    from drivers.mujoco_fri_node import DriverNode
    from service.nodes.controller_node import ControllerNode

    with pytest.raises(ConfigError, match=r"r2.*own motion"):
        ControllerNode(cell, load_robot_setup(cell, "r2"))
    assert DriverNode(cell, load_robot_setup(cell, "r2")).own is not None
    # robot 1 avoids with critical points from the bus: its driver cannot run its stack
    _own(path, "r1")
    cell = load_cell(path)
    with pytest.raises(PhriError, match=r"r1: motion 'own'.*critical points"):
        DriverNode(cell, load_robot_setup(cell, "r1"))


def test_own_motion_in_realtime_reproduces_the_inprocess_run_and_ignores_commands(tmp_path):
    cfg, robot = load_scenario(POSTURE)
    inproc = run_scenario(cfg, robot, tmp_path / "inprocess", progress=False, figures=False)
    ref = np.load(inproc.series_path)
    steps = inproc.report["steps"]
    cell = write_cell(tmp_path / "bus", mode="realtime", robot={"motion": "own"})
    series, summary = tmp_path / "series.npz", tmp_path / "driver.json"
    drv_ep = yaml.safe_load(cell.read_text())["robots"][0]["driver"]["listen"][0]
    with processes() as start, client(drv_ep) as s:
        drv = start("driver", ["driver", str(cell), "--cycles", str(steps), "--record", str(series),
                               "--summary", str(summary)], tmp_path)
        pub = s.declare_publisher("cell/iiwa/fri/command")
        states = s.declare_subscriber("cell/iiwa/fri/state", zenoh.handlers.RingChannel(4))
        assert wait_for(lambda: pub.matching_status.matching, timeout=60), drv.log()
        # send once the driver's loop runs (it reads its command key every cycle): commands sent
        # while it still loads would wait in its channel, and the overflow be dropped on the way
        assert wait_for(lambda: states.try_recv() is not None, timeout=60), drv.log()
        # a controller that thinks it commands the robot: valid commands, 200 of them
        z = np.zeros(7)
        for k in range(FOREIGN):
            pub.put(encode_command(CommandMessage(seq=k, joint_position=z, torque=np.full(7, 5.0)), 1),
                    attachment=b"rogue")
            time.sleep(0.0005)
        assert drv.wait(timeout=120) == 0, drv.log()
        pub.undeclare()
        states.undeclare()
    st = json.loads(summary.read_text())
    assert st["controller"] == "OWN" and st["foreign_commands"] == FOREIGN
    assert st["mode"] == "realtime" and st["commanding_cycles"] == steps
    assert st["robot_counters"].get("late", 0) == 0 and st["missed"] == 0
    got = np.load(series)
    assert got["truth/q"].shape == ref["truth/q"].shape == (steps, 7)
    for ch in CHANNELS:  # none of the 200 commands reached the robot
        np.testing.assert_array_equal(got[ch], ref[ch], err_msg=ch)
    assert np.all(got["session_state"] == 4.0)
    assert np.abs(got["truth/q"][-1] - got["truth/q"][0]).max() > 0.05


Series = dict[str, np.ndarray]


def _run_two(folder: Path, cycles: int, *, own: bool, spin: float = 0.0) -> tuple[Series, Series, dict]:
    cell = write_two_cell(folder)
    if own:
        _own(cell, "r2")
    if spin:
        data = yaml.safe_load(cell.read_text(encoding="utf-8"))
        data["geometry"]["spin"] = spin
        cell.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    rec1, rec2, s2 = folder / "r1.npz", folder / "r2.npz", folder / "r2.json"
    with processes() as start:
        d1 = start("r1.driver", ["driver", str(cell), "--robot", "r1", "--cycles", str(cycles),
                                 "--record", str(rec1)], folder)
        start("r2.driver", ["driver", str(cell), "--robot", "r2", "--cycles", str(cycles + 300),
                            "--record", str(rec2), "--summary", str(s2)], folder)
        start("geometry", ["geometry", str(cell)], folder)
        start("r1.controller", ["controller", str(cell), "--robot", "r1"], folder)
        if not own:
            start("r2.controller", ["controller", str(cell), "--robot", "r2"], folder)
        assert d1.wait(timeout=240) == 0, d1.log()
    wait_for(rec2.exists, timeout=30)
    return dict(np.load(rec1)), dict(np.load(rec2)), json.loads(s2.read_text())


def test_two_robot_lockstep_with_robot2_on_its_own_motion_equals_the_five_process_cell(tmp_path):
    cycles = 600
    bus1, bus2, _ = _run_two(tmp_path / "bus", cycles, own=False)
    own1, own2, st = _run_two(tmp_path / "own", cycles, own=True)
    assert st["controller"] == "OWN" and st["follow_lost"] == 0
    spun1, spun2, _ = _run_two(tmp_path / "spin", cycles, own=True, spin=0.002)
    # robot 2 steps with robot 1: the same robot times, the same motion, and so robot 1 sees
    # the same critical points and moves the same; a geometry process that polls for the states
    # instead of blocking changes nothing but its timing
    pairs = ((bus1, own1, "r1"), (bus2, own2, "r2"), (own1, spun1, "r1 spin"), (own2, spun2, "r2 spin"))
    for a, b, tag in pairs:
        n = min(len(a["t"]), len(b["t"]), cycles)
        np.testing.assert_array_equal(a["robot_time"][:n], b["robot_time"][:n], err_msg=tag)
        np.testing.assert_array_equal(a["truth/q"][:n], b["truth/q"][:n], err_msg=tag)
    assert np.abs(own2["truth/q"][cycles - 1] - own2["truth/q"][0]).max() > 0.05  # robot 2 moved
