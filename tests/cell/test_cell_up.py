"""``phri up`` runs a whole cell and stops it cleanly; ``phri status`` reads every process."""

import json
import os
import signal
import socket
import subprocess
import sys

import rerun.chunk as rc
from cell_helpers import endpoints, processes, wait_for, write_cell


def _status(cell):
    args = [sys.executable, "-m", "service.cli", "status", str(cell), "--json", "--timeout", "0.5"]
    p = subprocess.run(args, capture_output=True, text=True, timeout=60)
    return p.returncode, (json.loads(p.stdout) if p.stdout.strip() else {}), p.stderr


def _pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_up_starts_the_cell_status_reads_it_and_sigterm_stops_everything(tmp_path):
    cell = write_cell(tmp_path, mode="lockstep", monitor=True)
    with processes() as start:
        up = start("up", ["up", str(cell)], tmp_path)

        def all_answer():
            code, st, _err = _status(cell)
            drv = st.get("cell/iiwa/driver/status", {})
            return st if code == 0 and drv.get("session_state") == "COMMANDING_ACTIVE" else None

        st = wait_for(all_answer, timeout=90)
        assert st, up.log()
        keys = {"cell/iiwa/driver/status", "cell/iiwa/controller/status", "cell/monitor/status", "_alive"}
        assert set(st) >= keys
        assert st["cell/iiwa/controller/status"]["commanding"] is True
        assert sorted(st["_alive"]["tokens"]) == ["cell/iiwa/controller/alive", "cell/iiwa/driver/alive",
                                                  "cell/monitor/alive"]
        pids = [st[k]["pid"] for k in st if k != "_alive"]
        # the human-readable form
        p = subprocess.run([sys.executable, "-m", "service.cli", "status", str(cell)], capture_output=True,
                           text=True, timeout=60)
        assert p.returncode == 0 and "commanding True" in p.stdout and "COMMANDING_ACTIVE" in p.stdout
        up.signal(signal.SIGTERM)
        assert up.wait(timeout=60) == 0, up.log()
        assert wait_for(lambda: not any(_pid_alive(pid) for pid in pids), timeout=10)
        log = up.log()
        assert "cell stopped" in log and "'iiwa.controller': 0" in log and "'monitor': 0" in log
    code, _st, err = _status(cell)
    assert code == 1 and "no answer from" in err
    chunks = list(rc.RrdReader(tmp_path / "cell.rrd").stream())  # complete file after a clean stop
    assert any(c.entity_path == "/iiwa/joints/q" for c in chunks)


def test_up_with_a_duration_ends_by_itself(tmp_path):
    cell = write_cell(tmp_path, mode="lockstep", monitor=False)
    with processes() as start:
        up = start("up", ["up", str(cell), "--duration", "0.3"], tmp_path)
        assert up.wait(timeout=120) == 0, up.log()
        assert "finished its run" in up.log()


def test_up_refuses_a_bad_cell_before_starting_anything(tmp_path):
    cell = write_cell(tmp_path, mode="lockstep", extra={"unknown_key": 1})
    p = subprocess.run([sys.executable, "-m", "service.cli", "up", str(cell)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2
    assert "unknown_key: unknown key" in p.stderr and "started" not in p.stderr


def test_processes_exit_2_with_a_clear_message_on_bad_config(tmp_path):
    cell = write_cell(tmp_path, mode="lockstep")
    phri = [sys.executable, "-m", "service.cli"]
    for role in ("driver", "controller"):
        args = [*phri, role, str(cell), "--robot", "nope"]
        p = subprocess.run(args, capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and "no robot 'nope'" in p.stderr, (role, p.stderr)
    # the driver's port is taken: a clear bus error, not a traceback
    host, port = endpoints(cell)["driver"].removeprefix("tcp/").split(":")
    with socket.socket() as s:
        s.bind((host, int(port)))
        s.listen()
        p = subprocess.run([*phri, "driver", str(cell)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "cannot open the Zenoh session" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
