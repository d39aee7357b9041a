"""SIGUSR1 makes a cell process write every thread's Python stack and run on."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

CHILD = """
import sys, threading, time
from service.nodes.process import StopFlag
stop = StopFlag()
def parked_worker():
    time.sleep(60)
threading.Thread(target=parked_worker, daemon=True).start()
print("ready", flush=True)
while not stop:
    time.sleep(0.01)
print("stopped", stop.name, flush=True)
"""


def test_sigusr1_dumps_all_threads_and_the_process_runs_on_until_sigterm():
    p = subprocess.Popen([sys.executable, "-c", CHILD], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert p.stdout is not None and p.stdout.readline().strip() == b"ready"
        p.send_signal(signal.SIGUSR1)
        time.sleep(0.3)
        assert p.poll() is None  # still running
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0 and b"stopped SIGTERM" in out
    text = err.decode()
    assert "parked_worker" in text and "Current thread 0x" in text, text


IGNORES_SIGTERM = """
import signal, time
from service.nodes.process import StopFlag
stop = StopFlag()
signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a process stuck where SIGTERM does not reach it
print("ready", flush=True)
while True:
    time.sleep(0.01)
"""


def test_the_launcher_kills_a_child_that_does_not_stop_after_it_wrote_its_stacks(tmp_path):
    from service.launcher import Child, Launcher

    log_path = tmp_path / "stuck.log"
    with log_path.open("wb") as out:
        p = subprocess.Popen([sys.executable, "-u", "-c", IGNORES_SIGTERM], stdout=out, stderr=out,
                             start_new_session=True)
    try:
        deadline = time.monotonic() + 10
        while b"ready" not in log_path.read_bytes() and time.monotonic() < deadline:
            time.sleep(0.05)
        launcher = Launcher.__new__(Launcher)
        launcher.stop_timeout = 0.5
        child = Child("stuck", "geometry", [], popen=p)
        p.send_signal(signal.SIGTERM)
        assert launcher._reap(child) == -signal.SIGKILL
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert "Current thread 0x" in log_path.read_text()
