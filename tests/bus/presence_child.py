"""A process with a bus presence (token, heartbeat, status) for the bus tests.

Usage: python presence_child.py <listen endpoint> <scope>
"""

from __future__ import annotations

import sys
import time

from service.bus.keys import ProcessKeys
from service.bus.presence import Presence
from service.bus.session import BusConfig, open_session
from service.nodes.process import StopFlag


def main() -> int:
    stop = StopFlag()
    listen, scope = sys.argv[1], sys.argv[2]
    s = open_session(BusConfig(listen=[listen]))
    ticks = 0
    presence = Presence(s, ProcessKeys(scope), lambda: {"role": "child", "ticks": ticks, "nan": float("nan")},
                        robot_id=7, heartbeat_period=0.01)
    print("ready", flush=True)
    while not stop:
        presence.tick()
        ticks += 1
        time.sleep(0.002)
    presence.close()
    s.close()
    print(f"stopped by {stop.name}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
