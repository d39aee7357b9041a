"""The monitor's memory stays bounded over a long run, whatever the speed the messages come at.

The feed (`service.monitor.feed`) gives the monitor a cell's states (1 kHz) and diagnostics
(100 Hz) straight into `MonitorNode.handle`, as fast as it takes them; the RSS runs are in a
fresh interpreter so that the resident set is the monitor's alone. The monitor's inboxes hold
copies of what Zenoh delivers, so a lagging monitor does not pin Zenoh's receive buffers.
"""

import json
import socket
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pyarrow as pa
import pytest
import rerun.chunk as rc
import zenoh

from service.bus.session import close_session, undeclare
from service.config.cell import load_cell
from service.errors import PhriError
from service.monitor.feed import DEFAULT_CELL, FeedResult, rss_kib, run
from service.monitor.monitor import SCENE_HZ, Inbox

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


def test_inbox_keeps_the_newest_copies_and_counts_the_dropped() -> None:
    inbox = Inbox(3)
    for i in range(5):
        inbox.put(SimpleNamespace(key_expr=f"cell/r/fri/state/{i}",
                                  payload=SimpleNamespace(to_bytes=lambda i=i: bytes([i]))))
    assert len(inbox) == 3 and inbox.dropped == 2
    expected = [(f"cell/r/fri/state/{i}", bytes([i])) for i in (2, 3, 4)]
    assert [inbox.get() for _ in range(4)] == [*expected, None]
    with pytest.raises(PhriError, match="capacity must be > 0"):
        Inbox(0)


def _peer(**endpoints: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    for k, v in endpoints.items():
        conf.insert_json5(f"{k}/endpoints", json.dumps([v]))
    return zenoh.open(conf)


def test_inbox_does_not_pin_receive_buffers_of_a_lagging_monitor() -> None:
    # a monitor starved of CPU for 2 s: 2000 state-sized messages wait in its inbox. Held as
    # Zenoh samples they pinned their receive buffers (~30 KiB each: +60 MiB); copies cost 1.2 MB
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sub_session = _peer(listen=f"tcp/127.0.0.1:{port}")
    pub_session = _peer(connect=f"tcp/127.0.0.1:{port}")
    try:
        inbox = Inbox(8192)
        sub = sub_session.declare_subscriber("memtest/r/fri/state", inbox.put)
        pub = pub_session.declare_publisher("memtest/r/fri/state")
        for _ in range(200):  # routes up and warm
            pub.put(bytes(600))
            time.sleep(0.001)
        time.sleep(0.2)
        while inbox.get() is not None:
            pass
        before = rss_kib()
        sent = [bytes([i % 251]) * 600 for i in range(2000)]
        for payload in sent:
            pub.put(payload)
            time.sleep(0.001)
        end = time.monotonic() + 5.0
        while len(inbox) < len(sent) and time.monotonic() < end:
            time.sleep(0.01)
        grown_mib = (rss_kib() - before) / 1024
        got = [inbox.get() for _ in range(len(sent))]
        assert [m[1] for m in got if m is not None] == sent
        assert inbox.dropped == 0
        print(f"RSS grew {grown_mib:.1f} MiB holding {len(sent)} messages")
        assert grown_mib < 8.0, f"RSS grew {grown_mib:.1f} MiB holding {len(sent)} messages"
        undeclare(sub, pub)
    finally:
        close_session(pub_session)
        close_session(sub_session)
