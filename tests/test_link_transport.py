"""Transports over real sockets on free ports (bind port 0), a local TCP server and a pty pair.

No sleeps for synchronisation: every wait is ``asyncio.wait_for`` on a condition.
"""

from __future__ import annotations

import asyncio
import functools
import os
import socket
import time
from collections.abc import Awaitable, Callable
from typing import Any

import pytest

from antx_offboard.errors import LinkError
from antx_offboard.link.connection import Endpoint, EndpointKind
from antx_offboard.link.transport import open_transport


def arun(fn: Callable[..., Awaitable[Any]]) -> Callable[..., Any]:
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        return asyncio.run(asyncio.wait_for(fn(*args, **kwargs), 10.0))
    return wrapper


class Inbox:
    """Collects (data, rx_time_ns) from a transport; ``await inbox.wait(n)`` for n items."""

    def __init__(self) -> None:
        self.items: list[tuple[bytes, int]] = []
        self.event = asyncio.Event()
        self.lost: list[BaseException | None] = []
        self.errors: list[BaseException] = []

    def __call__(self, data: bytes, t_ns: int) -> None:
        self.items.append((data, t_ns))
        self.event.set()

    def on_lost(self, exc: BaseException | None) -> None:
        self.lost.append(exc)
        self.event.set()

    async def until(self, cond: Callable[[], bool], timeout: float = 2.0) -> None:
        async def loop() -> None:
            while not cond():
                self.event.clear()
                await self.event.wait()
        await asyncio.wait_for(loop(), timeout)

    async def wait(self, n: int, timeout: float = 2.0) -> None:
        await self.until(lambda: len(self.items) >= n, timeout)

    @property
    def data(self) -> bytes:
        return b"".join(d for d, _ in self.items)


class Peer(asyncio.DatagramProtocol):
    """A plain UDP socket on 127.0.0.1:<free port> (the other end)."""

    def __init__(self) -> None:
        self.inbox = Inbox()
        self.tr: asyncio.DatagramTransport | None = None

    @classmethod
    async def start(cls) -> Peer:
        loop = asyncio.get_running_loop()
        p = cls()
        p.tr, _ = await loop.create_datagram_endpoint(lambda: p, local_addr=("127.0.0.1", 0))
        return p

    @property
    def port(self) -> int:
        assert self.tr is not None
        return int(self.tr.get_extra_info("sockname")[1])

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.inbox(data, time.monotonic_ns())

    def sendto(self, data: bytes, port: int) -> None:
        assert self.tr is not None
        self.tr.sendto(data, ("127.0.0.1", port))

    def close(self) -> None:
        assert self.tr is not None
        self.tr.close()


# --- UDP in -------------------------------------------------------------------------------------

@arun
async def test_udp_pending_sees_a_queued_datagram_before_it_is_delivered() -> None:
    # the daemon asks this before it answers a sample: a newer one may already be queued
    import socket as _socket

    inbox = Inbox()
    tr = await open_transport("udpin://127.0.0.1:0", inbox)
    raw = _socket.socket(_socket.AF_INET, _socket.SOCK_DGRAM)
    try:
        assert tr.pending() is False
        port = tr.local_address[1]
        raw.sendto(b"one", ("127.0.0.1", port))
        raw.sendto(b"two", ("127.0.0.1", port))
        # both are in the kernel's queue before the event loop has run: visible, not consumed
        deadline = time.monotonic() + 2.0
        while not tr.pending():
            assert time.monotonic() < deadline, "datagram never queued"
        assert tr.pending() is True
        await inbox.wait(2)
        assert [d for d, _t in inbox.items] == [b"one", b"two"]   # the peek consumed nothing
        assert tr.pending() is False
    finally:
        raw.close()
        tr.close()
    assert tr.pending() is False



@arun
async def test_udp_drains_every_queued_datagram_in_one_wake_up() -> None:
    # a callback scheduled (call_soon) by the first datagram runs after every datagram that
    # was already queued: the daemon's tick answers the newest sample, never a stale one
    import socket as _socket

    from antx_offboard.link import transport as T

    loop = asyncio.get_running_loop()
    order: list[str] = []

    def on_bytes(data: bytes, _t: int) -> None:
        order.append(data.decode())
        if data == b"0":
            loop.call_soon(order.append, "tick")

    tr = await open_transport("udpin://127.0.0.1:0", on_bytes)
    raw = _socket.socket(_socket.AF_INET, _socket.SOCK_DGRAM)
    try:
        port = tr.local_address[1]
        n = T._DRAIN_MAX + 3
        for i in range(n):
            raw.sendto(str(i).encode(), ("127.0.0.1", port))
        deadline = time.monotonic() + 2.0
        while not tr.pending():  # queued in the kernel before the loop runs
            assert time.monotonic() < deadline, "datagram never queued"
        while len(order) < n + 1:
            await asyncio.sleep(0)
        # one wake-up: _DRAIN_MAX datagrams, then the tick; the rest on the next wake-up
        assert order[:T._DRAIN_MAX + 1] == [*(str(i) for i in range(T._DRAIN_MAX)), "tick"]
        assert order[T._DRAIN_MAX + 1:] == [str(i) for i in range(T._DRAIN_MAX, n)]
        assert tr.pending(peek=False) is False and tr.stats.reads == n
        assert tr.peer[1] == raw.getsockname()[1]
    finally:
        raw.close()
        tr.close()


@arun
async def test_udpin_binds_free_port_and_replies_to_the_confirmed_sender() -> None:
    inbox = Inbox()
    tr = await open_transport("udpin://127.0.0.1:0", inbox)
    try:
        assert tr.is_datagram
        port = tr.local_address[1]
        assert port > 0  # the OS picked a free port; read it back
        tr.send(b"nobody yet")
        assert tr.stats.tx_no_peer == 1 and tr.stats.bytes_tx == 0

        a, b = await Peer.start(), await Peer.start()
        t_before = time.monotonic_ns()
        a.sendto(b"from a", port)
        await inbox.wait(1)
        t_after = time.monotonic_ns()
        data, t_rx = inbox.items[0]
        assert data == b"from a"
        assert t_before <= t_rx <= t_after  # stamped with the monotonic clock at receipt
        tr.send(b"reply 1")
        await a.inbox.wait(1)
        assert a.inbox.data == b"reply 1"

        b.sendto(b"from b", port)
        await inbox.wait(2)
        tr.send(b"reply 2")  # another sender does not take the link over by itself
        await a.inbox.wait(2)
        assert a.inbox.items[1][0] == b"reply 2"
        tr.confirm_peer()    # the link found a valid vehicle frame in b's datagram
        tr.send(b"reply 3")
        await b.inbox.wait(1)
        assert b.inbox.data == b"reply 3" and a.inbox.data == b"reply 1reply 2"
        s = tr.stats
        assert (s.bytes_rx, s.reads, s.bytes_tx, s.writes, s.errors) == (12, 2, 21, 3, 0)
        a.close(), b.close()
    finally:
        tr.close()
    assert tr.closed
    tr.send(b"after close")
    assert tr.stats.tx_dropped == 1


@arun
async def test_udpin_port_in_use_is_a_link_error() -> None:
    first = await open_transport("udpin://127.0.0.1:0", Inbox())
    port = first.local_address[1]
    try:
        with pytest.raises(LinkError, match=rf"udpin://127.0.0.1:{port}: cannot bind"):
            await open_transport(f"udpin:127.0.0.1:{port}", Inbox())
    finally:
        first.close()


# --- UDP out ------------------------------------------------------------------------------------

@arun
async def test_udpout_sends_to_fixed_peer_and_accepts_replies() -> None:
    vehicle = await Peer.start()
    inbox = Inbox()
    tr = await open_transport(f"udpout://127.0.0.1:{vehicle.port}", inbox)
    try:
        tr.send(b"hello vehicle")
        await vehicle.inbox.wait(1)
        assert vehicle.inbox.data == b"hello vehicle"
        vehicle.sendto(b"hello back", tr.local_address[1])
        await inbox.wait(1)
        assert inbox.data == b"hello back"
        assert tr.peer == ("127.0.0.1", vehicle.port)
    finally:
        tr.close()
        vehicle.close()


@arun
async def test_socket_errors_are_counted_and_reported() -> None:
    errors: list[BaseException] = []
    # Broadcast without SO_BROADCAST: the kernel refuses every sendto (EACCES).
    tr = await open_transport("udpout://255.255.255.255:14550", Inbox(), on_error=errors.append)
    try:
        tr.send(b"x")
        tr.send(b"y")
        assert tr.stats.errors == 2
        assert len(errors) == 2 and all(isinstance(e, OSError) for e in errors)
        assert "socket" in tr.stats.last_error
    finally:
        tr.close()


# --- TCP ----------------------------------------------------------------------------------------

@arun
async def test_tcp_client_exchanges_bytes_and_reports_loss() -> None:
    server_rx = Inbox()
    writers: list[asyncio.StreamWriter] = []

    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        writers.append(writer)
        writer.write(b"welcome")
        while data := await reader.read(100):
            server_rx(data, 0)

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    inbox = Inbox()
    tr = await open_transport(f"tcp://127.0.0.1:{port}", inbox, on_lost=inbox.on_lost)
    assert not tr.is_datagram
    await inbox.wait(1)
    assert inbox.data == b"welcome"
    tr.send(b"ping")
    await server_rx.until(lambda: server_rx.data == b"ping")
    writers[0].close()  # the vehicle side hangs up
    await inbox.until(lambda: bool(inbox.lost))
    exc = await asyncio.wait_for(tr.wait_closed(), 2)
    assert isinstance(exc, LinkError) and "closed by peer" in str(exc)
    assert tr.closed
    tr.send(b"lost")
    assert tr.stats.tx_dropped == 1
    server.close()
    await server.wait_closed()


@arun
async def test_tcp_connect_refused_is_a_link_error() -> None:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    with pytest.raises(LinkError, match=rf"tcp://127.0.0.1:{port}: cannot connect"):
        await open_transport(f"tcp:127.0.0.1:{port}", Inbox())


# --- serial (pty pair) --------------------------------------------------------------------------

@arun
async def test_serial_over_pty() -> None:
    master, slave = os.openpty()
    path = os.ttyname(slave)
    inbox = Inbox()
    tr = await open_transport(f"serial://{path}:921600", inbox, on_lost=inbox.on_lost)
    try:
        assert tr.endpoint == Endpoint(EndpointKind.SERIAL, device=path, baud=921600)
        os.write(master, b"\xfd\x00raw bytes\x0a\x0d")  # raw mode: no CR/LF translation
        await inbox.until(lambda: len(inbox.data) >= 13)
        assert inbox.data == b"\xfd\x00raw bytes\x0a\x0d"
        tr.send(b"to the vehicle\n")
        loop = asyncio.get_running_loop()
        got = bytearray()
        readable = asyncio.Event()
        loop.add_reader(master, readable.set)
        try:
            while len(got) < 15:
                readable.clear()
                await asyncio.wait_for(readable.wait(), 2)
                got += os.read(master, 100)
        finally:
            loop.remove_reader(master)
        assert bytes(got) == b"to the vehicle\n"
        os.close(slave)
        os.close(master)  # the "USB cable" is pulled: reads hit EOF or EIO
        await inbox.until(lambda: bool(inbox.lost))
        assert tr.closed
        assert isinstance(await tr.wait_closed(), (OSError, LinkError))
    finally:
        tr.close()


@arun
async def test_serial_errors() -> None:
    with pytest.raises(LinkError, match="cannot open"):
        await open_transport("serial:///dev/does-not-exist:57600", Inbox())
    with pytest.raises(LinkError, match="not a tty"):
        await open_transport("/dev/null,57600", Inbox())
    master, slave = os.openpty()
    try:
        with pytest.raises(LinkError, match="baud rate 12345 not supported"):
            await open_transport(f"{os.ttyname(slave)},12345", Inbox())
    finally:
        os.close(master)
        os.close(slave)

