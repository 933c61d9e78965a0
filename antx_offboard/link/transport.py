"""asyncio byte transports for MAVLink: UDP in, UDP out, TCP client, serial tty.

Every transport has the same small surface (:class:`Transport`): ``send(bytes)`` (non-blocking),
an ``on_bytes(data, rx_time_ns)`` callback fed from the event loop with the monotonic time the
bytes arrived, ``close()``, and :class:`TransportStats`. Socket errors are never swallowed: each
one is counted, kept as ``last_error``, handed to the optional ``on_error`` callback and logged
(first occurrence of each kind at WARNING). A TCP or serial link that dies calls ``on_lost``.

- **udpin** binds ``host:port`` and replies to the address that last sent it a valid frame from
  the vehicle (the link calls ``confirm_peer``; before that, to the first sender), like
  mavutil's ``udpin`` but not taken over by other senders (PX4 SITL sends its offboard stream to
  14540 from its own port). Before anyone has
  sent, ``send`` has no peer: the frame is dropped and counted in ``tx_no_peer``.
- **udpout** sends to a fixed ``host:port`` from an ephemeral local port and accepts replies.
- Both UDP kinds use a socket of their own, read with ``loop.add_reader``: one wake-up drains
  every queued datagram (``recvfrom`` until it would block, at most 64), and ``send`` calls
  ``sendto`` directly (asyncio's datagram transport delivered one datagram per loop iteration
  and cost ~2.5 us more per round trip).
- **tcp** is a client; a connection failure raises :class:`LinkError`; no reconnect.
- **serial** opens the tty with ``os.open`` in termios raw mode (8N1, no flow control) and reads
  it with ``loop.add_reader``; no extra dependency. Writes that would block are queued (bounded)
  and flushed with ``loop.add_writer``.
"""

from __future__ import annotations

import asyncio
import collections
import errno
import logging
import os
import socket
import termios
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..errors import LinkError
from .connection import Endpoint, EndpointKind, parse_endpoint

__all__ = [
    "OnBytes",
    "OnError",
    "OnLost",
    "Transport",
    "TransportStats",
    "open_transport",
]

log = logging.getLogger(__name__)

OnBytes = Callable[[bytes, int], None]
"""``on_bytes(data, rx_time_ns)``: called in the event loop for every datagram / read."""
OnError = Callable[[BaseException], None]
OnLost = Callable[["BaseException | None"], None]

_SERIAL_TX_LIMIT = 1 << 16  # bytes queued for a slow tty before frames are dropped


@dataclass(frozen=True, slots=True)
class TransportStats:
    """Byte-level counters of one transport."""

    bytes_rx: int = 0
    bytes_tx: int = 0
    reads: int = 0
    """Datagrams (UDP) or read() calls (TCP, serial) that delivered bytes."""
    writes: int = 0
    errors: int = 0
    """Socket/tty errors (send or receive side) reported by the OS."""
    tx_no_peer: int = 0
    """udpin: frames dropped because nobody has sent to us yet."""
    tx_dropped: int = 0
    """Frames dropped because the transport was closed or its write queue was full."""
    last_error: str = ""


class Transport:
    """Base class: counters, callbacks, lifecycle. Use :func:`open_transport` to make one."""

    is_datagram: bool = False

    def __init__(self, endpoint: Endpoint, on_bytes: OnBytes, *, on_error: OnError | None,
                 on_lost: OnLost | None, clock_ns: Callable[[], int]) -> None:
        self.endpoint = endpoint
        self._on_bytes = on_bytes
        self._on_error = on_error
        self._on_lost = on_lost
        self._clock_ns = clock_ns
        self._closed = False
        self._closed_event = asyncio.Event()
        self._lost_exc: BaseException | None = None
        self._seen_errors: set[tuple[str, int | None]] = set()
        self.bytes_rx = 0
        self.bytes_tx = 0
        self.reads = 0
        self.writes = 0
        self.errors = 0
        self.tx_no_peer = 0
        self.tx_dropped = 0
        self.last_error = ""
        self.on_drained: Callable[[], None] | None = None
        """Called once the bytes at hand have all been delivered: after each wake-up's drain of
        the UDP socket, after each TCP or serial read. The daemon ticks there (once per wake-up,
        on the newest sample), with no extra event-loop turn between receipt and setpoint."""

    # --- public surface ------------------------------------------------------------------------

    def pending(self, peek: bool = True) -> bool:
        """True if received data is already waiting to be delivered (datagram transports;
        ``peek=False``: only what is known without a system call)."""
        return False

    def confirm_peer(self) -> None:
        """The bytes being delivered now came from the vehicle (udpin: reply to their sender
        from now on). Called by the link from ``on_bytes``; a no-op for other transports."""

    def send(self, data: bytes) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:
        """Close the transport (idempotent). ``on_lost`` is not called for a requested close."""
        if self._closed:
            return
        self._closed = True
        self._on_lost = None
        self._do_close()
        self._closed_event.set()

    async def wait_closed(self) -> BaseException | None:
        """Wait until closed (by us or by the peer); returns the error that ended it, if any."""
        await self._closed_event.wait()
        return self._lost_exc

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def local_address(self) -> Any:  # pragma: no cover - overridden
        return None

    @property
    def peer(self) -> Any:
        return None

    @property
    def stats(self) -> TransportStats:
        return TransportStats(bytes_rx=self.bytes_rx, bytes_tx=self.bytes_tx, reads=self.reads,
                              writes=self.writes, errors=self.errors, tx_no_peer=self.tx_no_peer,
                              tx_dropped=self.tx_dropped, last_error=self.last_error)

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<{type(self).__name__} {self.endpoint} local={self.local_address} {state}>"

    # --- for subclasses ------------------------------------------------------------------------

    def _do_close(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _deliver(self, data: bytes) -> None:
        t = self._clock_ns()
        self.bytes_rx += len(data)
        self.reads += 1
        self._on_bytes(data, t)

    def _drained(self) -> None:
        cb = self.on_drained
        if cb is not None and not self._closed:
            cb()

    def _error(self, exc: BaseException, where: str) -> None:
        self.errors += 1
        self.last_error = f"{where}: {exc}"
        key = (type(exc).__name__, getattr(exc, "errno", None))
        if key not in self._seen_errors:
            self._seen_errors.add(key)
            log.warning("%s: %s error: %s (counted; further ones of this kind are not logged)",
                        self.endpoint, where, exc)
        if self._on_error is not None:
            self._on_error(exc)

    def _lost(self, exc: BaseException | None) -> None:
        """The peer or the OS ended the link."""
        if self._closed:
            return
        if exc is not None:
            self._error(exc, "link")
        self._lost_exc = (exc if exc is not None
                          else LinkError(f"{self.endpoint}: link closed by peer"))
        cb = self._on_lost
        self._closed = True
        self._on_lost = None
        self._do_close()
        self._closed_event.set()
        if cb is not None:
            cb(self._lost_exc)


# --- UDP ----------------------------------------------------------------------------------------

_DGRAM_MAX = 65535          # bytes: the largest UDP payload
_DRAIN_MAX = 64             # datagrams read per wake-up before the loop runs other callbacks
_UDP_TX_LIMIT = 256         # frames queued while the socket's send buffer is full


class _UdpTransport(Transport):
    """UDP on a socket of our own, read with ``loop.add_reader``: each wake-up drains the
    socket (``recvfrom`` until it would block, at most ``_DRAIN_MAX`` datagrams), where
    asyncio's datagram transport reads one datagram per event-loop iteration; a tick scheduled
    by a sample then runs after every datagram that was already queued has been dispatched,
    so it answers the newest sample. Sends go straight to ``sendto`` (queued, bounded, and
    flushed with ``add_writer`` only when the send buffer is full)."""

    is_datagram = True

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._sock: socket.socket | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._peer: Any = None
        self._rx_addr: Any = None
        self._fixed_peer = False
        self._backlog = False           # the last drain stopped at _DRAIN_MAX
        self._txq: collections.deque[tuple[bytes, Any]] = collections.deque()

    async def _open(self) -> None:
        ep = self.endpoint
        loop = asyncio.get_running_loop()
        sock = None
        try:
            if ep.kind is EndpointKind.UDPIN:
                family = socket.AF_INET6 if ":" in ep.host else socket.AF_INET
                infos = await loop.getaddrinfo(ep.host, ep.port, family=family,
                                               type=socket.SOCK_DGRAM)
                if not infos:
                    raise OSError(f"cannot resolve {ep.host!r}")
                local = infos[0][4]
            else:
                infos = await loop.getaddrinfo(ep.host, ep.port, type=socket.SOCK_DGRAM)
                if not infos:
                    raise OSError(f"cannot resolve {ep.host!r}")
                family, _, _, _, addr = infos[0]
                local = ("::", 0) if family == socket.AF_INET6 else ("0.0.0.0", 0)
                self._peer = addr
                self._fixed_peer = True
            sock = socket.socket(family, socket.SOCK_DGRAM)
            sock.setblocking(False)
            sock.bind(local)
        except OSError as exc:
            if sock is not None:
                sock.close()
            what = "cannot bind" if ep.kind is EndpointKind.UDPIN else "cannot open"
            raise LinkError(f"{ep}: {what}: {exc}") from exc
        self._sock = sock
        self._loop = loop
        loop.add_reader(sock.fileno(), self._readable)

    def _readable(self) -> None:
        sock = self._sock
        if sock is None:
            return
        recvfrom = sock.recvfrom
        deliver = self._deliver
        for _ in range(_DRAIN_MAX):
            try:
                data, addr = recvfrom(_DGRAM_MAX)
            except (BlockingIOError, InterruptedError):
                self._backlog = False
                break
            except OSError as exc:  # e.g. an ICMP error reported on the socket
                self._error(exc, "socket")
                self._backlog = False
                break
            self._rx_addr = addr
            if self._peer is None and not self._fixed_peer:
                self._peer = addr  # the first sender, until the link confirms the vehicle's address
            deliver(data)
            if self._closed:
                return
        else:
            self._backlog = True
        self._drained()

    def confirm_peer(self) -> None:
        # udpin replies to the address of the last datagram that carried a valid frame from the
        # vehicle (mavutil replies to whoever sent last: a flood of garbage would take our
        # commands and setpoints away from the vehicle)
        if not self._fixed_peer and self._rx_addr is not None:
            self._peer = self._rx_addr

    def send(self, data: bytes) -> None:
        sock = self._sock
        if self._closed or sock is None:
            self.tx_dropped += 1
            return
        peer = self._peer
        if peer is None:
            self.tx_no_peer += 1
            return
        if self._txq:
            self._queue(data, peer)
            return
        try:
            sock.sendto(data, peer)
        except (BlockingIOError, InterruptedError):
            self._queue(data, peer)
            assert self._loop is not None
            self._loop.add_writer(sock.fileno(), self._writable)
            return
        except OSError as exc:
            self._error(exc, "socket")
            return
        self.bytes_tx += len(data)
        self.writes += 1

    def _queue(self, data: bytes, peer: Any) -> None:
        if len(self._txq) >= _UDP_TX_LIMIT:
            self.tx_dropped += 1
            return
        self._txq.append((data, peer))

    def _writable(self) -> None:
        sock, q = self._sock, self._txq
        while q and sock is not None:
            data, peer = q[0]
            try:
                sock.sendto(data, peer)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self._error(exc, "socket")
            else:
                self.bytes_tx += len(data)
                self.writes += 1
            q.popleft()
        if sock is not None and self._loop is not None:
            self._loop.remove_writer(sock.fileno())

    def _do_close(self) -> None:
        sock, self._sock = self._sock, None
        self._txq.clear()
        if sock is None:
            return
        if self._loop is not None and not self._loop.is_closed():
            self._loop.remove_reader(sock.fileno())
            self._loop.remove_writer(sock.fileno())
        sock.close()

    def pending(self, peek: bool = True) -> bool:
        """True if another datagram is already waiting in the socket.

        asyncio's datagram transport delivered one datagram per event-loop turn: after a
        stall, a burst of queued samples would each be answered in turn, and in lockstep every
        stale answer steps the simulator, so the loop would run that many frames behind for
        good. The daemon asks this before it answers a sample, and answers the newest one
        instead. Each wake-up drains the socket now, so a tick that runs after it has seen
        every datagram that was queued; ``peek=False`` answers from that drain alone (no system
        call: True only when it stopped at its limit with more to read), ``peek=True`` also
        looks into the socket's receive queue (``MSG_PEEK``, consumes nothing)."""
        if self._backlog:
            return True
        sock = self._sock
        if not peek or sock is None or self._closed:
            return False
        try:
            sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT)
        except OSError:  # BlockingIOError: nothing queued
            return False
        return True

    @property
    def local_address(self) -> Any:
        return None if self._sock is None else self._sock.getsockname()

    @property
    def peer(self) -> Any:
        return self._peer


# --- TCP ----------------------------------------------------------------------------------------

class _StreamProtocol(asyncio.Protocol):
    def __init__(self, owner: _TcpTransport) -> None:
        self.owner = owner

    def data_received(self, data: bytes) -> None:
        self.owner._deliver(data)
        self.owner._drained()

    def eof_received(self) -> bool | None:
        return False  # close; connection_lost follows

    def connection_lost(self, exc: Exception | None) -> None:
        self.owner._lost(exc)


class _TcpTransport(Transport):
    is_datagram = False

    def __init__(self, *args: Any, connect_timeout_s: float = 5.0, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._tr: asyncio.Transport | None = None
        self._connect_timeout_s = connect_timeout_s

    async def _open(self) -> None:
        ep = self.endpoint
        loop = asyncio.get_running_loop()
        try:
            tr, _ = await asyncio.wait_for(
                loop.create_connection(lambda: _StreamProtocol(self), ep.host, ep.port),
                self._connect_timeout_s)
        except TimeoutError as exc:
            raise LinkError(f"{ep}: cannot connect: no answer within "
                            f"{self._connect_timeout_s:g} s") from exc
        except OSError as exc:
            raise LinkError(f"{ep}: cannot connect: {exc}") from exc
        sock = tr.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._tr = tr

    def send(self, data: bytes) -> None:
        if self._closed or self._tr is None or self._tr.is_closing():
            self.tx_dropped += 1
            return
        self._tr.write(data)
        self.bytes_tx += len(data)
        self.writes += 1

    def _do_close(self) -> None:
        if self._tr is not None:
            self._tr.close()

    @property
    def local_address(self) -> Any:
        return None if self._tr is None else self._tr.get_extra_info("sockname")

    @property
    def peer(self) -> Any:
        return None if self._tr is None else self._tr.get_extra_info("peername")


# --- serial -------------------------------------------------------------------------------------

def _set_raw(fd: int, baud: int, device: str) -> None:
    """termios raw mode, 8N1, no flow control, non-blocking reads (VMIN = VTIME = 0)."""
    speed = getattr(termios, f"B{baud}", None)
    if speed is None:
        raise LinkError(f"serial://{device}:{baud}: baud rate {baud} not supported by termios")
    iflag, oflag, cflag, lflag, _ispeed, _ospeed, cc = termios.tcgetattr(fd)
    iflag &= ~(termios.IGNBRK | termios.BRKINT | termios.PARMRK | termios.ISTRIP | termios.INLCR
               | termios.IGNCR | termios.ICRNL | termios.IXON | termios.IXOFF | termios.IXANY)
    oflag &= ~termios.OPOST
    lflag &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
    cflag &= ~(termios.CSIZE | termios.PARENB | termios.CSTOPB | getattr(termios, "CRTSCTS", 0))
    cflag |= termios.CS8 | termios.CREAD | termios.CLOCAL
    cc = list(cc)
    cc[termios.VMIN] = 0
    cc[termios.VTIME] = 0
    termios.tcsetattr(fd, termios.TCSANOW, [iflag, oflag, cflag, lflag, speed, speed, cc])


class _SerialTransport(Transport):
    is_datagram = False

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._fd: int | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._pending = bytearray()

    async def _open(self) -> None:
        ep = self.endpoint
        try:
            fd = os.open(ep.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise LinkError(f"{ep}: cannot open: {exc.strerror or exc}") from exc
        try:
            _set_raw(fd, ep.baud, ep.device)
            termios.tcflush(fd, termios.TCIFLUSH)  # stale bytes from before we opened
        except termios.error as exc:
            os.close(fd)
            raise LinkError(f"{ep}: not a tty or cannot configure it: {exc}") from exc
        except LinkError:
            os.close(fd)
            raise
        self._fd = fd
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(fd, self._readable)

    def _readable(self) -> None:
        fd = self._fd
        if fd is None:
            return
        while True:
            try:
                data = os.read(fd, 4096)
            except BlockingIOError:
                break
            except InterruptedError:
                continue
            except OSError as exc:
                # EIO: the other side of a pty (or the USB device) went away
                self._lost(exc)
                return
            if not data:
                self._lost(None)
                return
            self._deliver(data)
            if len(data) < 4096:
                break
        self._drained()

    def send(self, data: bytes) -> None:
        fd = self._fd
        if self._closed or fd is None:
            self.tx_dropped += 1
            return
        if self._pending:
            if len(self._pending) + len(data) > _SERIAL_TX_LIMIT:
                self.tx_dropped += 1
                return
            self._pending += data
            return
        try:
            n = os.write(fd, data)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            self._error(exc, "write")
            if exc.errno in (errno.EIO, errno.ENXIO, errno.EBADF):
                self._lost(exc)
            return
        self.bytes_tx += n
        self.writes += 1
        if n < len(data):
            self._pending += data[n:]
            assert self._loop is not None
            self._loop.add_writer(fd, self._writable)

    def _writable(self) -> None:
        fd = self._fd
        if fd is None or not self._pending:
            return
        try:
            n = os.write(fd, self._pending)
        except BlockingIOError:
            return
        except OSError as exc:
            self._error(exc, "write")
            self._lost(exc)
            return
        self.bytes_tx += n
        del self._pending[:n]
        if not self._pending and self._loop is not None:
            self._loop.remove_writer(fd)

    def _do_close(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        if self._loop is not None:
            self._loop.remove_reader(fd)
            self._loop.remove_writer(fd)
        self._pending.clear()
        try:
            os.close(fd)
        except OSError as exc:  # pragma: no cover - closing a dead tty
            self._error(exc, "close")

    @property
    def local_address(self) -> Any:
        return self.endpoint.device


# --- factory ------------------------------------------------------------------------------------

async def open_transport(endpoint: Endpoint | str, on_bytes: OnBytes, *,
                         on_error: OnError | None = None, on_lost: OnLost | None = None,
                         clock_ns: Callable[[], int] = time.monotonic_ns,
                         connect_timeout_s: float = 5.0) -> Transport:
    """Open the transport for ``endpoint`` (or a connection string). Raises :class:`LinkError`.

    ``on_bytes(data, rx_time_ns)`` runs in the event loop for every datagram/read; keep it cheap.
    ``clock_ns`` stamps the receive time (monotonic by default).
    """
    ep = parse_endpoint(endpoint)
    kw: dict[str, Any] = {"on_error": on_error, "on_lost": on_lost, "clock_ns": clock_ns}
    tr: _UdpTransport | _TcpTransport | _SerialTransport
    if ep.kind in (EndpointKind.UDPIN, EndpointKind.UDPOUT):
        tr = _UdpTransport(ep, on_bytes, **kw)
    elif ep.kind is EndpointKind.TCP:
        tr = _TcpTransport(ep, on_bytes, connect_timeout_s=connect_timeout_s, **kw)
    else:
        tr = _SerialTransport(ep, on_bytes, **kw)
    await tr._open()
    return tr
