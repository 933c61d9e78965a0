"""Python's cyclic garbage collector between control ticks, not inside them.

CPython runs a collection from inside whatever allocation crosses its threshold: in a flight,
mostly between a telemetry sample's receipt and its setpoint. Measured in a 250 Hz real-time
hover on the 2-core machine (gc.callbacks, last 8 s): generation 0 ran 19 times a second
(median 85 us, max 0.5 ms), generation 1 1.8 times a second (median 1.1 ms, max 3 ms) and
generation 2 every ~10 s (16 ms, the 85k objects of the imports traversed each time): a
millisecond-scale stall in ~1 % of the ticks, the latency p99.

:class:`BetweenTicks` takes the collector's schedule over for a flight: ``start()`` collects once,
freezes what exists then (``gc.freeze``: the start-up objects are never traversed again) and
turns the automatic collector off; ``step()``, called once a tick's setpoint has gone out (and
each second from the heartbeat, for the phases without ticks), runs the generation CPython would
have run by now: the same thresholds and counts (``gc.get_threshold`` / ``gc.get_count``), so
garbage cycles are collected as often as before, only at a moment where they delay nothing.
``stop()`` puts the collector back as it was (enabled or not, unfrozen).

The only hand-written part is the choice of generation, CPython's ``gc_collect_generations``
rule (the oldest generation whose count exceeds its threshold) without its extra condition for
a full collection (long-lived objects grown by 25 %), which with the start-up frozen is cheap.
"""

from __future__ import annotations

import gc


class BetweenTicks:
    """The collector run at chosen moments (module doc). Not thread-safe; one per process."""

    def __init__(self) -> None:
        self.active = False
        self.collections = [0, 0, 0]
        """Collections run by ``step()``, per generation."""
        self._was_enabled = True
        self._thresholds = (700, 10, 10)

    def start(self) -> None:
        """Collect, freeze the survivors, and turn the automatic collector off (idempotent)."""
        if self.active:
            return
        self._was_enabled = gc.isenabled()
        self._thresholds = gc.get_threshold()
        gc.collect()
        gc.freeze()
        gc.disable()
        self.active = True

    def step(self) -> int:
        """Run the generation the counts call for, if any; returns it (-1: none)."""
        if not self.active:
            return -1
        c0, c1, c2 = gc.get_count()
        t0, t1, t2 = self._thresholds
        if t0 <= 0 or c0 <= t0:
            return -1
        gen = 2 if c2 > t2 else 1 if c1 > t1 else 0
        gc.collect(gen)
        self.collections[gen] += 1
        return gen

    def stop(self) -> None:
        """The collector as before ``start()``: unfrozen, enabled if it was (idempotent)."""
        if not self.active:
            return
        self.active = False
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
