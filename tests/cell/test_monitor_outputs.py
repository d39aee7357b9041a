"""The monitor's live outputs: ``--connect`` to a running Rerun server, ``spawn`` of a viewer.

No display here: the "viewer" is the rerun CLI's own headless gRPC server (``rerun --save FILE
--bind 127.0.0.1 --port P``), which accepts the monitor's stream like a viewer and writes what it
received to a file; the tests read that file back.
"""

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cell_helpers import client, endpoints, free_port, processes, state_bytes, wait_for, write_cell
from test_cell_monitor import read_rrd
from test_monitor_scene import Q0, _cell, _scenario

from service.bus.presence import query_status
from service.monitor.monitor import MonitorNode

RERUN = Path(sys.executable).with_name("rerun")
pytestmark = [pytest.mark.skipif(not RERUN.is_file(), reason="no rerun CLI beside the interpreter"),
              # the server's file ends without a footer when it is stopped: read it by streaming
              pytest.mark.filterwarnings("ignore:RRD file has no footer")]


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


@contextlib.contextmanager
def recording_server(save: Path, log: Path):
    """A headless rerun gRPC server on loopback that saves what it receives; yields its URL."""
    port = free_port()
    with log.open("ab") as out:
        p = subprocess.Popen([str(RERUN), "--save", str(save), "--bind", "127.0.0.1", "--port", str(port)],
                             stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        assert wait_for(lambda: _listening(port) or p.poll() is not None, timeout=20), log.read_text()
        assert p.poll() is None, log.read_text()
        yield f"rerun+http://127.0.0.1:{port}/proxy"
    finally:
        _stop(p)


def _stop(p: subprocess.Popen) -> None:
    """End a server we started: SIGINT (its clean stop), then SIGKILL (of its group if it leads one)."""
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                if os.getpgid(p.pid) == p.pid:
                    os.killpg(p.pid, signal.SIGKILL)
                p.kill()
            p.wait(timeout=10)


def _wait_for_file(path: Path, minimum: int) -> None:
    """Wait until the server has written at least ``minimum`` bytes and stopped growing."""
    last = -1
    end = time.monotonic() + 20
    while time.monotonic() < end:
        size = path.stat().st_size if path.is_file() else 0
        if size >= minimum and size == last:
            return
        last = size
        time.sleep(0.3)


def test_connect_streams_a_cell_run_to_a_running_server(tmp_path):
    """``phri monitor --connect URL`` across processes: the server receives the driver's measurements."""
    cell = write_cell(tmp_path / "cell", mode="lockstep", monitor=True)
    eps = endpoints(cell)
    received = tmp_path / "received.rrd"
    record = tmp_path / "driver.npz"
    cycles = 1500  # a lockstep run long beyond the controller's link to the monitor coming up
    with recording_server(received, tmp_path / "server.log") as url, processes() as start:
        mon = start("monitor", ["monitor", str(cell), "--connect", url], tmp_path)
        args = ["driver", str(cell), "--cycles", str(cycles), "--record", str(record)]
        drv = start("driver", args, tmp_path)
        with client(eps["monitor"]) as s:
            def status():
                return query_status(s, "cell/monitor/status", timeout=0.5).get("cell/monitor/status")

            assert wait_for(lambda: (st := status()) is not None and st["peers"] >= 2, timeout=60), mon.log()
            st = status()
            assert st["output"] == "connect" and st["url"] == url and st["rrd"] is None
        ctl = start("controller", ["controller", str(cell)], tmp_path)
        assert drv.wait(timeout=120) == 0, drv.log()
        ctl.stop()
        mon.signal(signal.SIGTERM)
        assert mon.wait(timeout=30) == 0, mon.log()
        _wait_for_file(received, 10_000)
    assert not (tmp_path / "cell" / "cell.rrd").exists()  # nothing went to the cell's file
    series, entities = read_rrd(received)
    rec = np.load(record)
    by_time = {round(t, 6): k for k, t in enumerate(rec["robot_time"])}
    t_log, q_log = series["/iiwa/joints/q"]
    hits = 0
    for t, q in zip(t_log, q_log, strict=True):
        k = by_time.get(round(t, 6))
        if k is not None:
            np.testing.assert_array_equal(q, rec["measured/q"][k])
            hits += 1
    print(f"connect: {received.stat().st_size} bytes received, {hits} rows of q matched")
    assert hits >= 0.8 * cycles / 10
    assert "/iiwa/joints/dq" in series and "/world/iiwa/capsules" in entities


def test_spawn_starts_a_viewer_on_loopback_and_streams_to_it(tmp_path, monkeypatch):
    """``spawn`` runs the ``rerun`` on PATH bound to 127.0.0.1 on a free port and streams to it."""
    received = tmp_path / "spawned.rrd"
    args_file = tmp_path / "args.txt"
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    fake = bin_dir / "rerun"
    # the viewer stand-in: records its arguments, then serves headless and saves what it receives
    fake.write_text(f'#!/bin/sh\necho "$@" > {args_file}\nexec {RERUN} --save {received} "$@"\n')
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    node = MonitorNode(_cell(tmp_path, _scenario(tmp_path)), output="spawn")
    try:
        node._open_output()
        assert node._viewer is not None
        for seq in range(0, 100):
            node.handle("state", "cell/iiwa/fri/state", state_bytes(seq, Q0 + 1e-3 * seq))
        node.send_batches()
        node.stream.flush()
        node.stream.disconnect()
        _wait_for_file(received, 5_000)
    finally:
        if node._viewer is not None:
            _stop(node._viewer)
    argv = args_file.read_text().split()
    assert argv[:2] == ["--bind", "127.0.0.1"] and argv[2] == "--port"
    assert node.url == f"rerun+http://127.0.0.1:{argv[3]}/proxy"
    series, entities = read_rrd(received)
    t, q = series["/iiwa/joints/q"]
    assert len(t) == 10  # 100 states at 1 kHz, decimated to the cell's 100 Hz
    for ti, qi in zip(t, q, strict=True):
        np.testing.assert_allclose(qi, Q0 + 1e-3 * round(ti * 1000), atol=0)
    assert "/world/iiwa/walls/table_min" in entities


def test_spawn_without_a_viewer_executable_says_so(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    node = MonitorNode(_cell(tmp_path, _scenario(tmp_path)), output="spawn")
    with pytest.raises(Exception, match="no 'rerun' viewer executable on PATH"):
        node._open_output()
