"""sd_notify against a real AF_UNIX datagram socket standing in for systemd."""

from __future__ import annotations

import os
import socket

import pytest

from antx_offboard.runtime.sdnotify import Notifier, WatchdogGate


@pytest.fixture
def systemd_socket(tmp_path):
    path = str(tmp_path / "notify.sock")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    s.settimeout(2.0)
    yield path, s
    s.close()


def _recv_all(s: socket.socket) -> list[str]:
    out = []
    s.setblocking(False)
    try:
        while True:
            out.append(s.recv(4096).decode())
    except BlockingIOError:
        pass
    finally:
        s.settimeout(2.0)
    return out


def test_ready_status_stopping_reach_the_socket(systemd_socket):
    path, s = systemd_socket
    n = Notifier({"NOTIFY_SOCKET": path})
    assert n.enabled and n.watchdog_s is None
    assert n.ready("connected to udpin://0.0.0.0:14540")
    assert s.recv(4096).decode() == "READY=1\nSTATUS=connected to udpin://0.0.0.0:14540"
    assert n.status("experiment doublet_u\nrunning")
    assert s.recv(4096).decode() == "STATUS=experiment doublet_u running"
    assert n.stopping()
    assert s.recv(4096).decode() == "STOPPING=1"
    n.close()


def test_abstract_namespace_socket():
    name = f"antx-test-{os.getpid()}"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(b"\0" + name.encode())
    s.settimeout(2.0)
    try:
        n = Notifier({"NOTIFY_SOCKET": "@" + name})
        assert n.ready()
        assert s.recv(4096) == b"READY=1"
    finally:
        s.close()


def test_without_systemd_everything_is_a_no_op():
    n = Notifier({})
    assert not n.enabled
    assert not n.ready() and not n.watchdog()
    gate = WatchdogGate(n, lambda now: True)
    assert gate.period_s is None and not gate.poll(0.0)


def test_watchdog_interval_follows_watchdog_usec_and_pid():
    assert Notifier({"WATCHDOG_USEC": "2000000"}).watchdog_s == 2.0
    assert Notifier({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}).watchdog_s == 2.0
    assert Notifier({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"}).watchdog_s is None
    assert Notifier({"WATCHDOG_USEC": "bogus"}).watchdog_s is None


def test_watchdog_fed_at_half_interval_only_while_healthy(systemd_socket):
    path, s = systemd_socket
    n = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000"})
    last_tick = [0.0]

    def healthy(now: float) -> bool:        # the loop ticked within 0.2 s
        return now - last_tick[0] < 0.2

    gate = WatchdogGate(n, healthy)
    assert gate.period_s == 0.5
    # a loop ticking at 100 Hz for 2 s of (simulated) time: fed at t = 0, 0.5, 1.0, 1.5
    for k in range(200):
        t = k * 0.01
        last_tick[0] = t
        gate.poll(t)
    assert _recv_all(s) == ["WATCHDOG=1"] * 4
    # the loop stalls after its last tick at t = 1.99; once it is 0.2 s stale, polls from
    # elsewhere never feed (the poll at t = 2.0 is still within the health window)
    for k in range(220, 400):
        gate.poll(k * 0.01)
    assert _recv_all(s) == []
    assert gate.fed == 4
