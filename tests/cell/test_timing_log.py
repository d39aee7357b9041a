import numpy as np

from service.nodes.stats import TimingLog


def test_ring_summary_and_full_log():
    log = TimingLog(recent=100, keep_all=True)
    x = np.random.default_rng(0).exponential(100.0, size=1234)
    for v in x:
        log.add(float(v))
    np.testing.assert_array_equal(log.all(), x)
    s = log.summary()
    ring = np.sort(log.recent())
    np.testing.assert_array_equal(ring, np.sort(x[-100:]))
    assert s["count"] == 1234 and s["max_all"] == x.max()
    assert s["p50"] == np.percentile(x[-100:], 50) and s["max"] == x[-100:].max()


def test_empty_summary():
    s = TimingLog(recent=10).summary()
    assert s["count"] == 0 and np.isnan(s["p50"])
