"""The monitor's memory stays bounded over a long run, whatever the speed the messages come at.

The feed (`service.monitor.feed`) gives the monitor a cell's states (1 kHz) and diagnostics
(100 Hz) straight into `MonitorNode.handle`, as fast as it takes them; the RSS runs are in a
fresh interpreter so that the resident set is the monitor's alone.
"""

import json
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pytest
import rerun.chunk as rc

from service.config.cell import load_cell
from service.monitor.feed import DEFAULT_CELL, FeedResult, run
from service.monitor.monitor import SCENE_HZ

ROOT = Path(__file__).resolve().parents[2]


def _feed_in_subprocess(seconds: float, sample_s: float, timeout: float) -> FeedResult:
    p = subprocess.run([sys.executable, "-m", "service.monitor.feed", "--seconds", str(seconds),
                        "--sample", str(sample_s), "--json"], cwd=ROOT, capture_output=True, text=True,
                       timeout=timeout, check=False)
    assert p.returncode == 0, p.stderr[-2000:]
    d = json.loads(p.stdout.strip().splitlines()[-1])
    return FeedResult(samples=[(t, r) for t, r in d["samples"]], seconds=d["seconds"], messages=d["messages"],
                      wall_s=d["wall_s"], rrd_bytes=d["rrd_bytes"], flushes=d["flushes"])


def _report(res: FeedResult, warm: float) -> str:
    rss = {round(t): round(r / 1024, 1) for t, r in res.samples if round(t) % 30 == 0}
    return (f"fed {res.seconds:.0f} s in {res.wall_s:.1f} s, recording {res.rrd_bytes / 2**20:.1f} MiB; "
            f"RSS [MiB] at robot time [s]: {rss}; growth {warm:.0f} s -> end {res.growth_pct(warm):+.2f} %, "
            f"slope {res.slope_mib_per_min(warm):+.3f} MiB/min")


def test_chunks_hold_one_batch_of_robot_time_and_nothing_is_dropped(tmp_path: Path) -> None:
    # fed 20x faster than real time: the recording is chunked by robot time all the same
    cell = load_cell(DEFAULT_CELL)
    rrd = tmp_path / "feed.rrd"
    seconds = 6.0
    res = run(cell, seconds, sample_s=seconds, rrd=rrd)
    batch = cell.monitor.batch_s
    assert res.flushes == pytest.approx(seconds / batch, abs=1)
    rows: dict[str, int] = {}
    spans = []
    for chunk in rc.RrdReader(rrd).stream():
        rb = chunk.to_record_batch()
        if "robot_time" not in rb.schema.names:
            continue
        t = rb.column("robot_time").cast(pa.int64()).to_numpy() * 1e-9
        spans.append((chunk.entity_path, float(t.max() - t.min())))
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + rb.num_rows
    assert spans
    longest = max(spans, key=lambda s: s[1])
    assert longest[1] <= batch + 1e-9, longest
    # every row of every series and every scene frame is in the file
    n_rows = round(seconds * cell.monitor.rate_hz)
    for series in ("joints/q", "joints/tau_ext", "fri/quality", "joints/dq", "joints/tau", "joints/tau_total",
                   "energy/kinetic", "energy/acceleration", "tasks/error", "timing/reply_us"):
        assert rows[f"/iiwa/{series}"] == n_rows, series
    n_scene = round(seconds * SCENE_HZ)
    for entity in ("skeleton", "capsules", "tcp_trail", "references/tcp_circle/target",
                   "references/tcp_circle/trail"):
        assert rows[f"/world/iiwa/{entity}"] == n_scene, entity
    # the limit lines span every batch: first and last time of each
    assert rows["/iiwa/joints/q_max/0"] == 2 * res.flushes


def test_rss_flat_after_warm_up_short() -> None:
    res = _feed_in_subprocess(120.0, 2.0, timeout=120.0)
    warm = 30.0
    print(_report(res, warm))
    assert res.messages == 120_000 + 12_000
    # with the .rrd footer's manifest and the batcher's wall-clock tick the same feed grew by
    # 4-5 MiB/min (+2.3 % from 30 s to 120 s); bounded, it is within 0.5 MiB/min and 0.5 %
    assert abs(res.slope_mib_per_min(warm)) < 1.5, _report(res, warm)
    assert res.growth_pct(warm) < 1.2, _report(res, warm)


@pytest.mark.long
def test_rss_growth_below_5_percent_over_10_minutes_of_robot_time() -> None:
    res = _feed_in_subprocess(600.0, 10.0, timeout=1800.0)
    print(_report(res, 60.0))
    assert res.growth_pct(60.0) <= 5.0, _report(res, 60.0)
    assert abs(res.slope_mib_per_min(60.0)) < 0.3, _report(res, 60.0)
    # never above the warm value by more than the bound either (not only at the end)
    warm_rss = next(r for t, r in res.samples if t >= 60.0)
    assert max(r for t, r in res.samples if t >= 60.0) <= 1.05 * warm_rss, _report(res, 60.0)
