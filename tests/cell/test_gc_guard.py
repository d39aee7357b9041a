"""GcGuard: the set-up's objects frozen, later collections counted and timed."""

from __future__ import annotations

import gc

from service.nodes.gc_guard import GcGuard


def test_freeze_moves_setup_objects_out_and_times_later_collections() -> None:
    keep = [[i] for i in range(5000)]  # set-up objects
    guard = GcGuard()
    try:
        frozen = guard.freeze()
        assert frozen >= len(keep) and frozen == gc.get_freeze_count()
        assert guard.collections == [0, 0, 0]
        for _ in range(50):  # cyclic garbage made in the "loop"
            a: list[object] = []
            a.append(a)
        gc.collect(0)
        gc.collect(2)
        assert guard.collections[0] >= 1 and guard.collections[2] >= 1
        assert 0.0 < guard.max_us[2] < 1e6
        summary = guard.summary()
        assert summary["frozen"] == frozen and summary["collections"] == guard.collections
    finally:
        guard.close()
        gc.unfreeze()
    before = list(guard.collections)
    gc.collect(0)
    assert guard.collections == before  # no longer timed after close
    guard.close()  # idempotent
