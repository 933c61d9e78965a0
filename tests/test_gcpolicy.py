"""The garbage collector run between ticks (gcpolicy.py): the same thresholds as
CPython's automatic collector, cycles still collected, the collector restored afterwards."""

from __future__ import annotations

import gc
import weakref

import pytest

from antx_offboard.gcpolicy import BetweenTicks


class _Node:
    def __init__(self) -> None:
        self.other: _Node | None = None


def _cycles(n: int) -> list[weakref.ref]:
    """``n`` two-object garbage cycles (unreachable once made); weak references to one side."""
    refs = []
    for _ in range(n):
        a, b = _Node(), _Node()
        a.other, b.other = b, a
        refs.append(weakref.ref(a))
    return refs


@pytest.fixture
def policy():
    p = BetweenTicks()
    yield p
    p.stop()
    assert gc.isenabled()


def test_start_freezes_and_turns_the_automatic_collector_off_stop_restores(policy) -> None:
    assert gc.isenabled()
    policy.start()
    assert policy.active and not gc.isenabled() and gc.get_freeze_count() > 0
    policy.start()  # idempotent
    policy.stop()
    assert not policy.active and gc.isenabled() and gc.get_freeze_count() == 0


def test_a_disabled_collector_stays_disabled() -> None:
    gc.disable()
    try:
        p = BetweenTicks()
        p.start()
        p.stop()
        assert not gc.isenabled() and gc.get_freeze_count() == 0
    finally:
        gc.enable()


def test_garbage_cycles_are_collected_by_step_past_the_threshold(policy) -> None:
    policy.start()
    t0 = gc.get_threshold()[0]
    # CPython's own rule: generation 0 runs once its count exceeds threshold 0 (700 here);
    # each cycle adds 2 tracked objects that refcounting never frees
    refs = _cycles(t0 // 2 + 10)
    assert gc.get_count()[0] > t0
    assert all(r() is not None for r in refs)      # the automatic collector is off
    assert policy.step() == 0
    assert all(r() is None for r in refs)
    assert policy.collections == [1, 0, 0]


def test_no_collection_below_the_threshold(policy) -> None:
    policy.start()
    refs = _cycles(5)
    assert gc.get_count()[0] < gc.get_threshold()[0]
    assert policy.step() == -1
    assert all(r() is not None for r in refs)
    assert policy.collections == [0, 0, 0]


def test_the_older_generations_follow_cpythons_counts(policy) -> None:
    policy.start()
    t0, t1, t2 = gc.get_threshold()
    gens = []
    # generation 1 after threshold 1 + 1 collections of generation 0 (its count > threshold),
    # generation 2 after threshold 2 + 1 of generation 1: step (t1 + 2) * (t2 + 1), from 0
    for _ in range((t1 + 2) * (t2 + 1) + 1):
        _cycles(t0 // 2 + 10)
        gens.append(policy.step())
    assert -1 not in gens
    first1 = gens.index(1)
    assert gens[:first1] == [0] * (t1 + 1)
    assert gens.count(1) >= t2 + 1 and 2 in gens
    assert gens.index(2) == (t1 + 2) * (t2 + 1)


def test_step_is_a_no_op_when_not_started() -> None:
    p = BetweenTicks()
    _cycles(1000)
    assert p.step() == -1
    gc.collect()
