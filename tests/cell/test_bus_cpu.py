"""``bus_cpu``: the bus session's threads on CPUs apart from the process's main thread."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from cell_helpers import POSTURE, free_port, processes, wait_for, write_cell

from service.config.cell import ProcessConfig


def _affinities(pid: int) -> dict[int, str]:
    """Thread id -> allowed CPUs (``Cpus_allowed_list``) of every thread of ``pid``."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            for line in (task / "status").read_text().splitlines():
                if line.startswith("Cpus_allowed_list:"):
                    out[int(task.name)] = line.split()[1]
        except OSError:
            continue  # a thread that just ended
    return out


def test_bus_cpu_is_validated() -> None:
    assert ProcessConfig(cpu=[0], bus_cpu=[1]).bus_cpu == [1]
    for bad in ([], [-1]):
        with pytest.raises(ValueError, match="CPU numbers"):
            ProcessConfig(bus_cpu=bad)


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_each_process_keeps_its_main_thread_and_puts_the_bus_threads_apart(tmp_path: Path) -> None:
    a, b = sorted(os.sched_getaffinity(0))[:2]
    cell = write_cell(tmp_path, scenario=POSTURE, mode="realtime", robot={
        "driver": {"listen": [f"tcp/127.0.0.1:{free_port()}"], "cpu": [a], "bus_cpu": [b]},
        "controller": {"listen": [f"tcp/127.0.0.1:{free_port()}"], "cpu": [b], "bus_cpu": [a]},
    })
    with processes() as start:
        drv = start("driver", ["driver", str(cell)], tmp_path)
        ctl = start("controller", ["controller", str(cell)], tmp_path)
        assert wait_for(lambda: "up:" in ctl.log() and "up:" in drv.log(), timeout=60), ctl.log() + drv.log()
        assert wait_for(lambda: "FRI session bound" in drv.log(), timeout=30), drv.log()
        for proc, main, bus in ((drv, a, b), (ctl, b, a)):
            aff = _affinities(proc.pid)
            assert aff[proc.pid] == str(main), (proc.name, aff)
            on_bus = [t for t, cpus in aff.items() if cpus == str(bus)]
            assert len(on_bus) >= 2, (proc.name, aff)  # Zenoh's runtime threads
            assert all(cpus in (str(main), str(bus)) for cpus in aff.values()), (proc.name, aff)
        assert drv.alive() and ctl.alive()


def test_the_monitor_runs_on_its_configured_cpu(tmp_path: Path) -> None:
    """``monitor.process.cpu`` pins every thread of the monitor (the recording's and the bus's)."""
    import yaml

    cpu = sorted(os.sched_getaffinity(0))[-1]
    cell = write_cell(tmp_path, scenario=POSTURE, monitor=True)
    data = yaml.safe_load(cell.read_text(encoding="utf-8"))
    data["monitor"]["process"]["cpu"] = [cpu]
    data["monitor"]["output"] = "rrd"
    data["monitor"]["rrd"] = str(tmp_path / "m.rrd")
    cell.write_text(yaml.safe_dump(data), encoding="utf-8")
    with processes() as start:
        mon = start("monitor", ["monitor", str(cell)], tmp_path)
        up = lambda: "pinned the process" in mon.log() and "monitor up" in mon.log()  # noqa: E731
        assert wait_for(up, timeout=60), mon.log()
        aff = _affinities(mon.pid)
        assert len(aff) >= 3 and all(cpus == str(cpu) for cpus in aff.values()), aff
        assert mon.alive()
