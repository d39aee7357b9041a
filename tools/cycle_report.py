"""Why cycles went bad in a cell run: the driver's and the controller's cycle logs joined.

Run the two processes with ``--cycle-log`` (both on one host: the logs share its clock), then::

    .venv/bin/python tools/cycle_report.py driver_cycles.npy controller_cycles.npy [--steal steal.npy]

It prints the bad cycles by cause (`service.nodes.cycle_report`) as JSON. ``--steal`` takes the
rows of a `service.nodes.host_steal.StealSampler` saved with ``numpy.save`` (time, then the
steal of the driver's CPU and of the controller's CPU [s]); ``tools/bench_cell.py --cycle-logs``
does all of this itself.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from service.errors import PhriError
from service.nodes.cycle_log import CONTROLLER_FIELDS, DRIVER_FIELDS, load
from service.nodes.cycle_report import Thresholds, attribute


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("driver", type=Path, help="the driver's --cycle-log file")
    ap.add_argument("controller", type=Path, help="the controller's --cycle-log file")
    ap.add_argument("--steal", type=Path, help="steal samples (.npy, rows: t, driver CPU, controller CPU)")
    ap.add_argument("--period", type=float, default=1e-3, help="the cell's period [s]")
    ap.add_argument("--late", type=float, default=0.5, help="late threshold [fraction of the period]")
    ap.add_argument("--window", type=float, default=0.8, help="reply window [fraction of the period]")
    a = ap.parse_args(argv)
    try:
        steal = None
        if a.steal is not None:
            steal = np.load(a.steal, allow_pickle=False)
            if steal.ndim != 2 or steal.shape[1] < 3:
                raise PhriError(f"{a.steal}: expected rows (t, driver CPU, controller CPU), "
                                f"got shape {steal.shape}")
        th = Thresholds(late=a.late * a.period, window=a.window * a.period)
        report = attribute(load(a.driver, DRIVER_FIELDS), load(a.controller, CONTROLLER_FIELDS),
                           thresholds=th, steal=steal)
    except (PhriError, OSError, ValueError) as exc:
        print(f"cycle_report: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
