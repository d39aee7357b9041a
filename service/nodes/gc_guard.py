"""Keep Python's cyclic garbage collector out of a 1 kHz loop, and count what it still costs.

A cell process holds some 70,000 tracked objects after its imports and set-up (pinocchio,
MuJoCo, Zenoh, numpy). A full collection walks all of them: 13-14 ms measured on the 2-vCPU VM,
a middle one 1-5 ms, each a run of missed replies. `GcGuard.freeze` collects once and moves
every object that exists after set-up into the permanent generation (`gc.freeze`), which no
later collection walks; collections in the loop then only visit the objects made since, and
the guard times each one (`gc.callbacks`), so a process reports its pauses in its status.
"""

from __future__ import annotations

import gc
import time
from typing import Any

_SLOW_US = 500.0


class GcGuard:
    """Freezes the set-up's objects and times every later collection.

    Attributes:
        collections: Collections since `freeze`, per generation (shape (3,)).
        max_us: Longest pause since `freeze` [µs], per generation.
        slow: Pauses longer than 0.5 ms since `freeze`.
        frozen: Objects moved to the permanent generation by `freeze`.
    """

    def __init__(self) -> None:
        self.collections = [0, 0, 0]
        self.max_us = [0.0, 0.0, 0.0]
        self.slow = 0
        self.frozen = 0
        self._started = 0.0
        self._timing = False

    def freeze(self) -> int:
        """Collect, freeze what is left, and start timing collections; returns the frozen count.

        Call it once set-up is done, right before the loop (calling it again freezes what was
        made since).
        """
        gc.collect()
        gc.freeze()
        self.frozen = gc.get_freeze_count()
        if not self._timing:
            gc.callbacks.append(self._on_gc)
            self._timing = True
        return self.frozen

    def close(self) -> None:
        """Stop timing collections (idempotent)."""
        if self._timing:
            gc.callbacks.remove(self._on_gc)
            self._timing = False

    def _on_gc(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._started = time.perf_counter()
            return
        gen = min(int(info["generation"]), 2)
        pause = (time.perf_counter() - self._started) * 1e6
        self.collections[gen] += 1
        if pause > self.max_us[gen]:
            self.max_us[gen] = pause
        if pause > _SLOW_US:
            self.slow += 1

    def summary(self) -> dict[str, Any]:
        """What the status reports: frozen objects, collections and longest pause per generation."""
        return {"frozen": self.frozen, "collections": list(self.collections),
                "max_us": [round(m, 1) for m in self.max_us], "slow": self.slow}
