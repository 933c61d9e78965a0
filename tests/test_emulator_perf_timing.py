"""The emulator's real-time clock keeps PX4's stream timing to a fraction of a millisecond.

asyncio's default selector on Linux (epoll) rounds each timeout up to a whole millisecond, so a
2 ms physics step at 500 Hz woke up to 1 ms late and two steps sometimes went out together
(issue #15: 500 Hz deadline misses). ``server.new_event_loop``'s selector waits with select(),
which takes microseconds, on the epoll descriptor. The tests check what the waits are asked for
and lower bounds only (a wait cannot end before its time), so a loaded machine cannot fail them. The stream's timing itself depends on the machine's load: it is the
bench's (``python -m bench.bench_emulator --stream-timing``; deadline misses: ``bench.run``).
"""

from __future__ import annotations

import asyncio
import selectors
import socket
import sys
import time

import pytest

from antx_offboard.emulator import EmulatorConfig, EmulatorThread
from antx_offboard.emulator import server
from antx_offboard.emulator.server import fine_timer_slack, new_event_loop


async def _measure(want_s: float, n: int) -> float:
    """The fifth-shortest of ``n`` sleeps of ``want_s`` [s]: a few may end early (a wake-up for
    something else, e.g. the first one after ``run_coroutine_threadsafe``), a few late (load)."""
    took = []
    for _ in range(n):
        t0 = time.perf_counter()
        await asyncio.sleep(want_s)
        took.append(time.perf_counter() - t0)
    return sorted(took)[4]


def _min_sleep_s(loop: asyncio.AbstractEventLoop, want_s: float, n: int) -> float:
    return loop.run_until_complete(_measure(want_s, n))


def test_the_loop_waits_with_a_sub_millisecond_timeout(monkeypatch):
    # what the wait is asked for, not how long it took (a loaded machine decides that): a 0.2 ms
    # sleep is a select() with a timeout under 0.2 ms, where epoll's would be a whole 1 ms
    asked: list[float] = []
    real = server._select.select

    def recording(r, w, x, timeout=None):
        asked.append(timeout)
        return real(r, w, x, timeout)

    monkeypatch.setattr(server._select, "select", recording)
    loop = new_event_loop()
    try:
        best = _min_sleep_s(loop, 0.0002, 10)
    finally:
        loop.close()
    waits = [t for t in asked if t is not None and t > 0]
    assert waits and max(waits) <= 0.0002 and min(waits) > 0.0
    assert best >= 0.0002                  # and no wait ends before its time


@pytest.mark.skipif(not hasattr(selectors, "EpollSelector"), reason="no epoll here")
def test_the_default_loop_rounds_up_to_a_millisecond():
    # the premise of the test above (why the emulator has a loop of its own), on this machine
    loop = asyncio.SelectorEventLoop(selectors.EpollSelector())
    try:
        best = _min_sleep_s(loop, 0.0002, 20)
    finally:
        loop.close()
    assert best >= 0.00095


def test_timer_slack_is_set_where_the_platform_has_it():
    assert fine_timer_slack() is sys.platform.startswith("linux")


def test_the_emulator_in_real_time_runs_on_that_loop():
    # at 50 Hz physics, the streams sent to bound sockets that never read them (no ICMP errors
    # to wake the loop): the sleeps are rarely disturbed by a physics step
    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    for s in sinks:
        s.bind(("127.0.0.1", 0))
    cfg = EmulatorConfig(lockstep=False, rate_hz=50.0, offboard_port=sinks[0].getsockname()[1],
                         gcs_port=sinks[1].getsockname()[1], bind_offboard_port=0, bind_gcs_port=0,
                         print_lines=False)
    try:
        with EmulatorThread(cfg) as emu:
            assert emu.emulator is not None and emu.emulator.loop is not None
            selector = emu.emulator.loop._selector      # asyncio's SelectorEventLoop attribute
            best = asyncio.run_coroutine_threadsafe(_measure(0.0002, 20), emu.emulator.loop).result(10.0)
    finally:
        for s in sinks:
            s.close()
    assert isinstance(selector, server.FineEpollSelector)
    assert best >= 0.0002


def test_a_descriptor_select_cannot_take_falls_back_to_epolls_wait(monkeypatch):
    # select() refuses descriptors >= FD_SETSIZE (ValueError): the wait is then epoll's own,
    # rounded up to the millisecond, and the loop still runs
    def refuse(*_args):
        raise ValueError("filedescriptor out of range in select()")

    loop = new_event_loop()
    monkeypatch.setattr(server._select, "select", refuse)
    try:
        best = _min_sleep_s(loop, 0.0002, 10)
    finally:
        loop.close()
    assert best >= 0.00095


def test_lockstep_keeps_the_default_loop():
    # lockstep frames are paced by datagrams: asyncio's own loop, epoll's millisecond waits
    loop = new_event_loop(realtime=False)
    try:
        best = _min_sleep_s(loop, 0.0002, 10)
    finally:
        loop.close()
    assert best >= 0.00095
