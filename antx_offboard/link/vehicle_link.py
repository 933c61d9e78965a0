"""The vehicle connection: :class:`VehicleLink` (asyncio shell over transport + codec).

One object per vehicle link. It owns a :class:`~.transport.Transport` and a :class:`~.codec.Codec`,
stamps every received datagram with the monotonic clock, decodes it, and then, per message:

1. caches it as the *latest* of its type when it comes from the target (vehicle) ids,
2. pushes it to the matching :class:`MessageStream` queues (``async for msg in link.messages()``),
3. calls the matching ``on_message`` callbacks (synchronously: keep them cheap).

Sending is non-blocking (``send_*``), each frame also goes to the optional ``tx_hook(frame,
tx_time_ns)``; every received datagram goes to ``rx_hook(data, rx_time_ns)`` (the flight log's raw
channel) before decoding. Request/response helpers (``command_long``, ``get_param``,
``wait_heartbeat``...) are coroutines with time-outs that raise :class:`LinkTimeout`.

COMMAND_LONG follows the MAVLink command protocol: the ACK is matched by command id, sender
(target sysid/compid) and addressee (our ids, or 0 for senders that leave the extension fields
out); on time-out the command is resent with ``confirmation`` incremented; an ``IN_PROGRESS``
ack stops the resending and extends the wait for the final result.

The receive path does no allocation beyond the decoded messages and no awaits; at 1 kHz of
telemetry it costs a few tens of microseconds per message (pymavlink's decode dominates).
"""

from __future__ import annotations

import asyncio
import collections
import logging
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Generic, Self, TypeVar

from ..errors import LinkError
from ..vocab import (
    ARM_DISARM_FORCE,
    MavCmd,
    MavFrame,
    MavResult,
    MavSeverity,
    MavState,
    do_set_mode_params,
    parse_mode,
)
from . import messages as M
from .codec import Codec, command_name, message_id
from .connection import Endpoint, parse_endpoint
from .signing import SigningConfig, load_signing, timestamp_now
from .transport import Transport, open_transport

__all__ = [
    "STAGE_FIELDS",
    "CommandRejected",
    "LinkStats",
    "LinkTimeout",
    "MessageStream",
    "Subscription",
    "VehicleLink",
    "open_link",
    "setpoint_values",
    "signing_from_config",
]

log = logging.getLogger(__name__)

T = TypeVar("T", bound=M.Message)
Hook = Callable[[bytes, int], None]
Predicate = Callable[[Any], bool]


#: Output stage -> the fields of its command, in (roll, pitch, yaw, thrust) order.
STAGE_FIELDS: dict[str, tuple[str, str, str, str]] = {
    "rates": ("roll_rate_rad_s", "pitch_rate_rad_s", "yaw_rate_rad_s", "thrust"),
    "torque": ("roll", "pitch", "yaw", "thrust"),
}
_STAGE_OF_TYPE: dict[type, str] = {}


def setpoint_values(cmd: Any) -> tuple[str, tuple[float, float, float, float]]:
    """(output stage, (roll, pitch, yaw, thrust)) of a control-stage command.

    ``"rates"`` for anything with ``roll_rate_rad_s, pitch_rate_rad_s, yaw_rate_rad_s, thrust``
    (RatesCommand, [rad/s] and [0, 1]), ``"torque"`` for ``roll, pitch, yaw, thrust``
    (TorqueCommand, [-1, 1] and [0, 1]); TypeError for anything else. The stage is looked up
    once per command type.
    """
    stage = _STAGE_OF_TYPE.get(type(cmd))
    if stage is None:
        for name, fields in STAGE_FIELDS.items():
            if all(hasattr(cmd, f) for f in fields):
                stage = _STAGE_OF_TYPE[type(cmd)] = name
                break
        else:
            raise TypeError(f"not a rates or torque command: {cmd!r}")
    a, b, c, d = STAGE_FIELDS[stage]
    return stage, (getattr(cmd, a), getattr(cmd, b), getattr(cmd, c), getattr(cmd, d))


class LinkTimeout(LinkError):
    """A request (COMMAND_ACK, PARAM_VALUE, HEARTBEAT, ...) got no answer in time."""


class CommandRejected(LinkError):
    """``command_long(..., check=True)`` got a final COMMAND_ACK other than ACCEPTED."""

    def __init__(self, message: str, ack: M.CommandAck) -> None:
        super().__init__(message)
        self.ack = ack


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Counters of one link, monotonic since it was opened."""

    received: int = 0
    """MAVLink frames that framed and checked out (``accepted`` + every reason below)."""
    accepted: int = 0
    """Of those, passed on as messages."""
    sent: int = 0
    """MAVLink frames encoded and handed to the transport."""
    bad_crc: int = 0
    bad_data: int = 0
    dropped: int = 0
    """Frames missing from the senders' sequence numbers (per sysid/compid)."""
    out_of_order: int = 0
    """Frames behind the sender's newest (late or replayed), not passed on."""
    duplicate: int = 0
    """Frames repeating the sender's last sequence number, not passed on."""
    unknown_id: int = 0
    """Frames of a message id the dialect does not define, not passed on."""
    other_sysid: int = 0
    """Frames from another system id, not addressed to us, not passed on."""
    bad_value: int = 0
    """State messages with a NaN, infinite or out-of-bound field, not passed on."""
    time_backwards: int = 0
    """State messages whose time_boot_ms went back without a restart, not passed on."""
    bytes_rx: int = 0
    bytes_tx: int = 0
    socket_errors: int = 0
    tx_no_peer: int = 0
    tx_dropped: int = 0
    callback_errors: int = 0
    """Exceptions raised by on_message callbacks, hooks or the decoder (logged, counted, not
    propagated: they must not stop telemetry)."""
    decode_errors: int = 0
    """Of those, exceptions raised while decoding received bytes (a bug; the bytes are lost)."""
    queue_overflows: int = 0
    """Messages a full MessageStream had to discard (oldest first)."""
    # MAVLink 2 signing (``signing_key``): received frames refused, by reason
    unsigned: int = 0
    """Unsigned frames refused (signing required)."""
    bad_signature: int = 0
    """Signed frames whose signature does not verify with our key."""
    replayed: int = 0
    """Authentic signed frames with an old time stamp: a replay, or a new stream more than one
    minute behind ours."""
    last_error: str = ""


class Subscription:
    """Handle returned by :meth:`VehicleLink.on_message`; ``cancel()`` stops the callbacks."""

    __slots__ = ("_active", "_callback", "_key", "_link")

    def __init__(self, link: VehicleLink, key: type | None, callback: Callable[[Any], None]) -> None:
        self._link = link
        self._key = key
        self._callback = callback
        self._active = True

    def cancel(self) -> None:
        if self._active:
            self._active = False
            self._link._remove(self._link._callbacks, self._key, self._callback)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.cancel()


class MessageStream(Generic[T]):
    """A bounded queue of received messages: ``async for msg in stream`` or ``await stream.get()``.

    When full, the oldest message is discarded (telemetry: the newest matters) and counted in
    ``overflows``. Iteration ends when the stream or the link is closed; ``get()`` then raises
    :class:`LinkError`.
    """

    __slots__ = (
        "_buf",
        "_closed",
        "_keys",
        "_link",
        "_maxsize",
        "_predicate",
        "_waiter",
        "overflows",
    )

    def __init__(self, link: VehicleLink, keys: tuple[type | None, ...], predicate: Predicate | None,
                 maxsize: int) -> None:
        if maxsize < 1:
            raise ValueError("maxsize must be >= 1")
        self._link = link
        self._keys = keys
        self._predicate = predicate
        self._buf: collections.deque[T] = collections.deque()
        self._maxsize = maxsize
        self._waiter: asyncio.Future[None] | None = None
        self._closed = False
        self.overflows = 0

    def _push(self, msg: Any) -> None:
        if self._predicate is not None and not self._predicate(msg):
            return
        buf = self._buf
        if len(buf) >= self._maxsize:
            buf.popleft()
            self.overflows += 1
            self._link._queue_overflows += 1
        buf.append(msg)
        w = self._waiter
        if w is not None and not w.done():
            w.set_result(None)

    def _wake(self) -> None:
        w = self._waiter
        if w is not None and not w.done():
            w.set_result(None)

    def __len__(self) -> int:
        return len(self._buf)

    @property
    def closed(self) -> bool:
        return self._closed

    def get_nowait(self) -> T | None:
        """The oldest queued message, or None."""
        return self._buf.popleft() if self._buf else None

    async def get(self, timeout_s: float | None = None) -> T:
        """Next message. Raises :class:`LinkTimeout` after ``timeout_s``, :class:`LinkError` when
        the stream or the link is closed and nothing is queued."""
        while not self._buf:
            if self._closed:
                raise self._link._closed_error()
            loop = asyncio.get_running_loop()
            self._waiter = loop.create_future()
            try:
                if timeout_s is None:
                    await self._waiter
                else:
                    await asyncio.wait_for(self._waiter, max(0.0, timeout_s))
            except TimeoutError:
                raise LinkTimeout(f"{self._link.endpoint}: no message within {timeout_s:g} s") \
                    from None
            finally:
                self._waiter = None
        return self._buf.popleft()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for key in self._keys:
            self._link._remove(self._link._streams, key, self)
        self._wake()

    def __aiter__(self) -> MessageStream[T]:
        return self

    async def __anext__(self) -> T:
        try:
            return await self.get()
        except LinkTimeout:  # pragma: no cover - get() without timeout never times out
            raise
        except LinkError:
            raise StopAsyncIteration from None

    def __enter__(self) -> MessageStream[T]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class VehicleLink:
    """A MAVLink connection to one vehicle. Create it with :meth:`open` (or :func:`open_link`).

    Usable as an async context manager: ``async with await VehicleLink.open(...) as link:``.
    """

    def __init__(self, transport: Transport, codec: Codec, *, rx_hook: Hook | None = None,
                 tx_hook: Hook | None = None,
                 clock_ns: Callable[[], int] = time.monotonic_ns,
                 command_timeout_s: float = 1.0, command_retries: int = 3) -> None:
        self._transport = transport
        #: Defaults of :meth:`command_long` / :meth:`get_param` (``link.command_timeout_s`` etc.).
        self.command_timeout_s = float(command_timeout_s)
        self.command_retries = int(command_retries)
        self._codec = codec
        self._datagram = transport.is_datagram
        self.rx_hook = rx_hook
        self.tx_hook = tx_hook
        self._clock_ns = clock_ns
        self._t0_ns = clock_ns()
        self._latest: dict[type, M.Message] = {}
        self._latest_raw: dict[int, M.RawMessage] = {}
        # copy-on-write lists so a callback may cancel subscriptions while being dispatched
        self._callbacks: dict[type | None, list[Any]] = {}
        self._streams: dict[type | None, list[Any]] = {}
        self._cmd_locks: dict[int, asyncio.Lock] = {}
        self._callback_errors = 0
        self._decode_errors = 0
        self._queue_overflows = 0
        self._last_error = ""
        self._closed = False
        self._close_exc: BaseException | None = None
        self._closed_event = asyncio.Event()
        self._logged_callback_errors: set[str] = set()

    # --- construction / lifecycle ----------------------------------------------------------------

    @classmethod
    async def open(cls, endpoint: Endpoint | str, sysid: int = 1, compid: int = 191,
                   target_sysid: int = 1, target_compid: int = 1, *,
                   rx_hook: Hook | None = None, tx_hook: Hook | None = None,
                   clock_ns: Callable[[], int] = time.monotonic_ns, param_bytewise: bool = True,
                   connect_timeout_s: float = 5.0, command_timeout_s: float = 1.0,
                   command_retries: int = 3,
                   signing: SigningConfig | None = None) -> VehicleLink:
        """Open the transport for ``endpoint`` (a connection string or :class:`Endpoint`).

        ``sysid``/``compid`` are ours (default 1/191, onboard computer); ``target_sysid``/
        ``target_compid`` the vehicle's (``target_compid = 0``: any component of that system).
        ``command_timeout_s``/``command_retries`` are the defaults of :meth:`command_long`.
        ``signing``: sign everything we send with MAVLink 2 signing (time stamps from the
        wall clock) and verify what we receive (see :mod:`.signing`; refusals are counted in
        ``stats.unsigned``/``bad_signature``/``replayed``).
        Raises :class:`LinkError` if the string is bad or the transport cannot be opened.
        """
        ep = parse_endpoint(endpoint)
        codec = Codec(sysid, compid, target_sysid, target_compid, param_bytewise=param_bytewise,
                      signing=signing, signing_clock=timestamp_now if signing else None)
        holder: list[VehicleLink] = []
        early: list[tuple[bytes, int]] = []  # e.g. TCP bytes sent on accept, before we exist
        early_lost: list[BaseException | None] = []

        def on_bytes(data: bytes, t_ns: int) -> None:
            if holder:
                holder[0]._on_bytes(data, t_ns)
            else:
                early.append((data, t_ns))

        def on_error(exc: BaseException) -> None:
            if holder:
                holder[0]._last_error = str(exc)

        def on_lost(exc: BaseException | None) -> None:
            if holder:
                holder[0]._on_lost(exc)
            else:
                early_lost.append(exc)

        transport = await open_transport(ep, on_bytes, on_error=on_error, on_lost=on_lost,
                                         clock_ns=clock_ns, connect_timeout_s=connect_timeout_s)
        link = cls(transport, codec, rx_hook=rx_hook, tx_hook=tx_hook, clock_ns=clock_ns,
                   command_timeout_s=command_timeout_s, command_retries=command_retries)
        holder.append(link)
        for data, t_ns in early:
            link._on_bytes(data, t_ns)
        if early_lost:
            link._on_lost(early_lost[0])
        return link

    @classmethod
    async def from_config(cls, cfg: Any, endpoint: Endpoint | str | None = None,
                          **kw: Any) -> VehicleLink:
        """Open from a :class:`antx_offboard.config.LinkConfig` (``connect``, ids, command
        time-out/retries); ``endpoint`` overrides ``cfg.connect`` (e.g. the bundled emulator's
        free port). An empty connection string is a :class:`LinkError`."""
        target = endpoint if endpoint is not None else cfg.connect
        if isinstance(target, str) and not target.strip():
            raise LinkError("no connection string: link.connect is empty and none was given")
        kw.setdefault("signing", signing_from_config(cfg))
        return await cls.open(target, cfg.sysid, cfg.compid, cfg.target_sysid,
                              cfg.target_compid, command_timeout_s=cfg.command_timeout_s,
                              command_retries=cfg.command_retries, **kw)

    def close(self) -> None:
        """Close the transport and end every stream and pending request (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._transport.close()
        self._end_streams()
        self._closed_event.set()

    async def aclose(self) -> None:
        self.close()

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    async def wait_closed(self) -> BaseException | None:
        """Wait until the link is closed (by us, or lost: TCP reset, tty unplugged); returns the
        error that ended it, if any."""
        await self._closed_event.wait()
        return self._close_exc

    @property
    def closed(self) -> bool:
        return self._closed

    def _on_lost(self, exc: BaseException | None) -> None:
        if self._closed:
            return
        self._close_exc = exc
        self._last_error = f"link lost: {exc}" if exc else "link lost"
        log.error("%s: %s", self.endpoint, self._last_error)
        self._closed = True
        self._end_streams()
        self._closed_event.set()

    def _closed_error(self) -> LinkError:
        if self._close_exc is not None:
            return LinkError(f"{self.endpoint}: link lost: {self._close_exc}")
        return LinkError(f"{self.endpoint}: link closed")

    def _end_streams(self) -> None:
        streams = [s for lst in self._streams.values() for s in lst]
        for s in streams:
            s.close()
        self._callbacks.clear()

    # --- identity --------------------------------------------------------------------------------

    @property
    def endpoint(self) -> Endpoint:
        return self._transport.endpoint

    @property
    def transport(self) -> Transport:
        return self._transport

    @property
    def local_address(self) -> Any:
        """Bound address (e.g. ``('0.0.0.0', 14540)``; useful after binding port 0)."""
        return self._transport.local_address

    @property
    def sysid(self) -> int:
        return self._codec.sysid

    @property
    def compid(self) -> int:
        return self._codec.compid

    @property
    def target_sysid(self) -> int:
        return self._codec.target_sysid

    @property
    def target_compid(self) -> int:
        return self._codec.target_compid

    def time_boot_ms(self) -> int:
        """Our clock [ms] since the link was opened (for ``time_boot_ms`` fields)."""
        return (self._clock_ns() - self._t0_ns) // 1_000_000

    # --- statistics ------------------------------------------------------------------------------

    @property
    def stats(self) -> LinkStats:
        c = self._codec.stats
        t = self._transport.stats
        return LinkStats(
            received=c.received, accepted=c.accepted, sent=c.sent, bad_crc=c.bad_crc,
            bad_data=c.bad_data, dropped=c.dropped, out_of_order=c.out_of_order,
            duplicate=c.duplicate, unknown_id=c.unknown_id, other_sysid=c.other_sysid,
            bad_value=c.bad_value, time_backwards=c.time_backwards, bytes_rx=t.bytes_rx, bytes_tx=t.bytes_tx, socket_errors=t.errors,
            tx_no_peer=t.tx_no_peer, tx_dropped=t.tx_dropped,
            callback_errors=self._callback_errors, decode_errors=self._decode_errors,
            queue_overflows=self._queue_overflows,
            unsigned=c.unsigned, bad_signature=c.bad_signature, replayed=c.replayed,
            last_error=self._last_error or t.last_error)

    # --- receive path ----------------------------------------------------------------------------

    def _is_target(self, msg: M.Message) -> bool:
        tc = self._codec.target_compid
        return msg.sysid == self._codec.target_sysid and (tc == 0 or msg.compid == tc)

    def _on_bytes(self, data: bytes, t_ns: int) -> None:
        hook = self.rx_hook
        if hook is not None:
            try:
                hook(data, t_ns)
            except Exception as exc:  # noqa: BLE001 - a logger bug must not stop telemetry
                self._callback_failed("rx_hook", exc)
        try:
            msgs = self._codec.decode(data, t_ns, datagram=self._datagram)
        except Exception as exc:  # noqa: BLE001 - a decoder bug must not kill the transport
            self._decode_errors += 1
            self._callback_failed("decode", exc)
            return
        if msgs and self._datagram:
            # udpin answers the vehicle, not whoever sent last: only a datagram that carried a
            # valid frame from the target may set the reply address (garbage cannot steal it)
            is_target = self._is_target
            for msg in msgs:
                if is_target(msg):
                    self._transport.confirm_peer()
                    break
        for msg in msgs:
            self._dispatch(msg)

    def _dispatch(self, msg: M.Message) -> None:
        cls = type(msg)
        if self._is_target(msg):
            if cls is M.RawMessage:
                self._latest_raw[msg.id] = msg  # type: ignore[attr-defined]
            else:
                self._latest[cls] = msg
        streams = self._streams
        if streams:
            for s in streams.get(cls, ()):
                s._push(msg)
            for s in streams.get(None, ()):
                s._push(msg)
        callbacks = self._callbacks
        if callbacks:
            for cb in callbacks.get(cls, ()):
                self._call(cb, msg)
            for cb in callbacks.get(None, ()):
                self._call(cb, msg)

    def _call(self, cb: Callable[[Any], None], msg: M.Message) -> None:
        try:
            cb(msg)
        except Exception as exc:  # noqa: BLE001 - counted, logged, surfaced in stats
            self._callback_failed(getattr(cb, "__qualname__", repr(cb)), exc)

    def _callback_failed(self, where: str, exc: Exception) -> None:
        self._callback_errors += 1
        self._last_error = f"{where}: {type(exc).__name__}: {exc}"
        if where not in self._logged_callback_errors:
            self._logged_callback_errors.add(where)
            log.error("%s: %s raised (counted in stats.callback_errors; logged once)",
                      self.endpoint, where, exc_info=exc)

    @staticmethod
    def _add(table: dict[type | None, list[Any]], key: type | None, item: Any) -> None:
        table[key] = [*table.get(key, ()), item]

    @staticmethod
    def _remove(table: dict[type | None, list[Any]], key: type | None, item: Any) -> None:
        lst = table.get(key)
        if lst is None:
            return
        new = [x for x in lst if x is not item]
        if new:
            table[key] = new
        else:
            del table[key]

    def on_drained(self, callback: Callable[[], None] | None) -> None:
        """Call ``callback()`` once the received bytes at hand are all dispatched: after each
        wake-up's drain of a UDP socket, after each TCP or serial read (``None``: no callback).

        The daemon ticks there, on the newest sample of the wake-up, with no event-loop turn
        between receipt and setpoint. Runs in the receive path like :meth:`on_message`
        callbacks; an exception is counted in ``stats.callback_errors`` and logged.
        """
        if callback is None:
            self._transport.on_drained = None
            return

        def drained() -> None:
            try:
                callback()
            except Exception as exc:  # noqa: BLE001 - counted, logged, surfaced in stats
                self._callback_failed(getattr(callback, "__qualname__", repr(callback)), exc)

        self._transport.on_drained = drained

    def on_message(self, callback: Callable[[Any], None], *types: type[M.Message]) -> Subscription:
        """Call ``callback(msg)`` for every received message of ``types`` (all if none given).

        Runs synchronously in the receive path: must not block. Exceptions are counted in
        ``stats.callback_errors`` and logged, and do not stop other subscribers.
        Returns a :class:`Subscription` (one per type; cancelling it removes all of them).
        """
        if self._closed:
            raise self._closed_error()
        keys: tuple[type | None, ...] = types or (None,)
        subs = [Subscription(self, k, callback) for k in keys]
        for k in keys:
            self._add(self._callbacks, k, callback)
        if len(subs) == 1:
            return subs[0]
        return _MultiSubscription(self, subs)  # type: ignore[return-value]

    def messages(self, *types: type[T], predicate: Predicate | None = None,
                 maxsize: int = 1024) -> MessageStream[T]:
        """A queue of received messages of ``types`` (all if none given) that pass ``predicate``.

        Only messages received after this call are queued. Close it (or use ``with``) when done.
        """
        if self._closed:
            raise self._closed_error()
        keys: tuple[type | None, ...] = types or (None,)
        stream: MessageStream[T] = MessageStream(self, keys, predicate, maxsize)
        for k in keys:
            self._add(self._streams, k, stream)
        return stream

    def latest(self, cls: type[T]) -> T | None:
        """The most recent message of ``cls`` from the vehicle (target ids), or None."""
        return self._latest.get(cls)  # type: ignore[return-value]

    def latest_raw(self, msg: int | str) -> M.RawMessage | None:
        """The most recent untyped message with this id/name from the vehicle, or None."""
        return self._latest_raw.get(message_id(msg))

    async def wait_message(self, *types: type[T], predicate: Predicate | None = None,
                           timeout_s: float, what: str = "") -> T:
        """Wait for the next message of ``types`` passing ``predicate``; :class:`LinkTimeout`."""
        with self.messages(*types, predicate=predicate, maxsize=8) as stream:
            try:
                return await stream.get(timeout_s)
            except LinkTimeout:
                names = what or "/".join(t.__name__ for t in types) or "message"
                raise LinkTimeout(f"{self.endpoint}: no {names} within {timeout_s:g} s") from None

    async def wait_heartbeat(self, timeout_s: float = 10.0) -> M.Heartbeat:
        """Wait for the next HEARTBEAT from the vehicle (target ids); :class:`LinkTimeout`."""
        tc = self.target_compid
        try:
            return await self.wait_message(
                M.Heartbeat, predicate=self._is_target, timeout_s=timeout_s,
                what=f"HEARTBEAT from sysid {self.target_sysid}"
                     + (f" compid {tc}" if tc else ""))
        except LinkTimeout as exc:
            refused = {k: v for k, v in self._codec.signing_counts.items() if v}
            if not refused:
                raise
            # the vehicle may be there with another key (or none): say so
            detail = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in refused.items())
            raise LinkTimeout(f"{exc}; signing refused frames meanwhile ({detail}): "
                              "is the vehicle's key the same?") from None

    # --- send path -------------------------------------------------------------------------------

    def send_raw(self, frame: bytes) -> None:
        """Send an already encoded frame (also handed to ``tx_hook``)."""
        self._transport.send(frame)
        hook = self.tx_hook
        if hook is not None:
            try:
                hook(frame, self._clock_ns())
            except Exception as exc:  # noqa: BLE001
                self._callback_failed("tx_hook", exc)

    def _tb(self, time_boot_ms: int | None) -> int:
        return self.time_boot_ms() if time_boot_ms is None else int(time_boot_ms)

    def send_heartbeat(self, *, system_status: int = MavState.ACTIVE) -> None:
        """Our HEARTBEAT: type ONBOARD_CONTROLLER (18), autopilot INVALID (8)."""
        self.send_raw(self._codec.encode_heartbeat(system_status=system_status))

    async def heartbeat_loop(self, period_s: float = 1.0) -> None:
        """Send our HEARTBEAT every ``period_s`` until cancelled or the link closes (run it in
        the runtime's TaskGroup)."""
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while not self._closed:
            self.send_heartbeat()
            next_t += period_s
            await asyncio.sleep(max(0.0, next_t - loop.time()))

    def send_rates(self, roll_rate_rad_s: float, pitch_rate_rad_s: float, yaw_rate_rad_s: float,
                   thrust: float, *, time_boot_ms: int | None = None) -> None:
        """SET_ATTITUDE_TARGET body rates [rad/s] + thrust [0, 1] (type_mask 128)."""
        self.send_raw(self._codec.encode_rates_target(
            self._tb(time_boot_ms), roll_rate_rad_s, pitch_rate_rad_s, yaw_rate_rad_s, thrust))

    def send_attitude(self, roll_rad: float, pitch_rad: float, yaw_rad: float, thrust: float, *,
                      time_boot_ms: int | None = None) -> None:
        """SET_ATTITUDE_TARGET attitude (ZYX Euler [rad]) + thrust [0, 1] (type_mask 7)."""
        self.send_raw(self._codec.encode_attitude_target(
            self._tb(time_boot_ms), roll_rad, pitch_rad, yaw_rad, thrust))

    def send_torque(self, roll: float, pitch: float, yaw: float, thrust: float, *,
                    time_usec: int | None = None) -> None:
        """SET_ACTUATOR_CONTROL_TARGET group 0: normalized torques [-1, 1] + thrust [0, 1]."""
        t = (self._clock_ns() - self._t0_ns) // 1000 if time_usec is None else int(time_usec)
        self.send_raw(self._codec.encode_actuator_control_target(t, roll, pitch, yaw, thrust))

    def send_stage(self, stage: str, roll: float, pitch: float, yaw: float, thrust: float, *,
                   time_boot_ms: int | None = None) -> None:
        """Send one setpoint of an output stage (the one place the stage picks the message):
        ``"rates"``: body rates [rad/s] + thrust [0, 1] as SET_ATTITUDE_TARGET; ``"torque"``:
        normalized torques [-1, 1] + thrust [0, 1] as SET_ACTUATOR_CONTROL_TARGET."""
        if stage == "rates":
            self.send_rates(roll, pitch, yaw, thrust, time_boot_ms=time_boot_ms)
        elif stage == "torque":
            self.send_torque(roll, pitch, yaw, thrust,
                             time_usec=None if time_boot_ms is None else time_boot_ms * 1000)
        else:
            raise ValueError(f"unknown output stage {stage!r} (known: {', '.join(STAGE_FIELDS)})")

    def send_setpoint(self, cmd: Any, *, time_boot_ms: int | None = None) -> None:
        """Send a control-stage command (RatesCommand, TorqueCommand: see
        :func:`setpoint_values`) as a setpoint of its stage."""
        stage, (roll, pitch, yaw, thrust) = setpoint_values(cmd)
        self.send_stage(stage, roll, pitch, yaw, thrust, time_boot_ms=time_boot_ms)

    def send_velocity(self, vx_m_s: float, vy_m_s: float, vz_m_s: float, *,
                      yaw_rad: float | None = None, yaw_rate_rad_s: float | None = None,
                      frame: int = MavFrame.LOCAL_NED, time_boot_ms: int | None = None) -> None:
        """SET_POSITION_TARGET_LOCAL_NED velocity [m/s] (frame 1 LOCAL_NED, 8 BODY_NED)."""
        self.send_raw(self._codec.encode_velocity_target(
            self._tb(time_boot_ms), vx_m_s, vy_m_s, vz_m_s, yaw_rad=yaw_rad,
            yaw_rate_rad_s=yaw_rate_rad_s, frame=frame))

    def send_statustext(self, text: str, severity: int = MavSeverity.INFO) -> None:
        """STATUSTEXT (chunked when longer than 50 bytes)."""
        for f in self._codec.encode_statustext(text, severity):
            self.send_raw(f)

    def send_command_long(self, command: int, params: Iterable[float] = (), *,
                          confirmation: int = 0) -> None:
        """Fire-and-forget COMMAND_LONG (see :meth:`command_long` for the acknowledged one)."""
        self.send_raw(self._codec.encode_command_long(command, params, confirmation=confirmation))

    def send_param_value(self, name: str, wire_value: float, param_type: int, count: int,
                         index: int) -> None:
        """PARAM_VALUE from our own component (its parameter server answers a ground station)."""
        self.send_raw(self._codec.encode_param_value(name, wire_value, param_type, count, index))

    def send_param_request_read(self, name: str) -> None:
        self.send_raw(self._codec.encode_param_request_read(name))

    def send_timesync(self, tc1_ns: int, ts1_ns: int) -> None:
        self.send_raw(self._codec.encode_timesync(tc1_ns, ts1_ns))

    # --- request / response ----------------------------------------------------------------------

    def _ack_matcher(self, command: int) -> Predicate:
        sysid, compid = self.sysid, self.compid
        is_target = self._is_target

        def match(ack: M.CommandAck) -> bool:
            return (ack.command == command and is_target(ack)
                    and ack.target_system in (0, sysid) and ack.target_component in (0, compid))

        return match

    async def command_long(self, command: int, params: Iterable[float] = (), *,
                           timeout_s: float | None = None, retries: int | None = None,
                           check: bool = False,
                           in_progress_timeout_s: float = 5.0,
                           on_progress: Callable[[M.CommandAck], None] | None = None,
                           ) -> M.CommandAck:
        """Send COMMAND_LONG and wait for its COMMAND_ACK.

        Tries ``1 + retries`` times, ``timeout_s`` each, with ``confirmation`` 0, 1, 2, ...
        (defaults: ``self.command_timeout_s``, ``self.command_retries``).
        An IN_PROGRESS ack stops the resending; each one (passed to ``on_progress``) restarts a
        ``in_progress_timeout_s`` wait for the final ack. Returns the final ack whatever its
        result unless ``check`` (then anything but ACCEPTED raises :class:`CommandRejected`).
        Raises :class:`LinkTimeout` when no (final) ack arrives. One call per command id at a
        time (further calls with the same id wait), since ACKs carry no request id.
        """
        p = list(params)
        timeout_s = self.command_timeout_s if timeout_s is None else float(timeout_s)
        retries = self.command_retries if retries is None else int(retries)
        name = f"{command_name(command)} ({command})"
        lock = self._cmd_locks.setdefault(command, asyncio.Lock())
        async with lock:
            loop = asyncio.get_running_loop()
            with self.messages(M.CommandAck, predicate=self._ack_matcher(command),
                               maxsize=32) as acks:
                confirmation = 0
                self.send_command_long(command, p, confirmation=confirmation)
                deadline = loop.time() + timeout_s
                in_progress = False
                while True:
                    try:
                        ack = await acks.get(deadline - loop.time())
                    except LinkTimeout:
                        if in_progress:
                            raise LinkTimeout(
                                f"{self.endpoint}: COMMAND_LONG {name}: IN_PROGRESS, then no "
                                f"final COMMAND_ACK within {in_progress_timeout_s:g} s") from None
                        if confirmation >= retries:
                            raise LinkTimeout(
                                f"{self.endpoint}: COMMAND_LONG {name} to {self.target_sysid}/"
                                f"{self.target_compid}: no COMMAND_ACK after {confirmation + 1} "
                                f"tries ({timeout_s:g} s each)") from None
                        confirmation += 1
                        log.info("%s: %s: no ACK, resending (confirmation %d)", self.endpoint,
                                 name, confirmation)
                        self.send_command_long(command, p, confirmation=confirmation)
                        deadline = loop.time() + timeout_s
                        continue
                    if ack.result == MavResult.IN_PROGRESS:
                        in_progress = True
                        deadline = loop.time() + in_progress_timeout_s
                        if on_progress is not None:
                            on_progress(ack)
                        continue
                    if check and not ack.accepted:
                        raise CommandRejected(
                            f"{self.endpoint}: COMMAND_LONG {name} rejected: {ack.result_name}",
                            ack)
                    return ack

    async def set_mode(self, mode: int | str, **kw: Any) -> M.CommandAck:
        """DO_SET_MODE to a PX4 mode (``custom_mode`` number or name like ``"AUTO.LOITER"``):
        param1 = base_mode 1 (CUSTOM_MODE_ENABLED), param2 = main mode, param3 = sub mode."""
        custom = parse_mode(mode) if isinstance(mode, str) else int(mode)
        return await self.command_long(MavCmd.DO_SET_MODE, do_set_mode_params(custom),
                                       **kw)

    async def arm(self, *, force: bool = False, **kw: Any) -> M.CommandAck:
        return await self.command_long(MavCmd.COMPONENT_ARM_DISARM,
                                       (1.0, float(ARM_DISARM_FORCE) if force else 0.0), **kw)

    async def disarm(self, *, force: bool = False, **kw: Any) -> M.CommandAck:
        return await self.command_long(MavCmd.COMPONENT_ARM_DISARM,
                                       (0.0, float(ARM_DISARM_FORCE) if force else 0.0), **kw)

    async def takeoff(self, altitude_amsl_m: float = math.nan, *, yaw_rad: float = math.nan,
                      **kw: Any) -> M.CommandAck:
        """NAV_TAKEOFF at the current position. NaN altitude/yaw: the vehicle's defaults
        (PX4: MIS_TAKEOFF_ALT above home, current heading); param7 is altitude AMSL [m]."""
        yaw_deg = math.degrees(yaw_rad) if math.isfinite(yaw_rad) else math.nan
        return await self.command_long(
            MavCmd.NAV_TAKEOFF, (0.0, 0.0, 0.0, yaw_deg, math.nan, math.nan, altitude_amsl_m),
            **kw)

    async def land(self, **kw: Any) -> M.CommandAck:
        """NAV_LAND at the current position (lat/lon/alt/yaw NaN = current)."""
        return await self.command_long(
            MavCmd.NAV_LAND, (0.0, 0.0, 0.0, math.nan, math.nan, math.nan, math.nan), **kw)

    async def set_message_interval(self, msg: int | str, hz: float | None, **kw: Any
                                   ) -> M.CommandAck:
        """SET_MESSAGE_INTERVAL: stream ``msg`` (id or name) at ``hz``; 0 stops it; None restores
        the vehicle's default rate."""
        if hz is None:
            interval_us = 0.0
        elif hz == 0:
            interval_us = -1.0
        elif hz > 0 and math.isfinite(hz):
            interval_us = 1e6 / hz
        else:
            raise ValueError(f"message rate must be >= 0 Hz or None, got {hz!r}")
        return await self.command_long(MavCmd.SET_MESSAGE_INTERVAL,
                                       (float(message_id(msg)), interval_us), **kw)

    async def request_message(self, msg: int | str, *params: float, **kw: Any) -> M.CommandAck:
        """REQUEST_MESSAGE: ask for one ``msg`` (id or name); ``params`` are param2..param6."""
        return await self.command_long(MavCmd.REQUEST_MESSAGE,
                                       (float(message_id(msg)), *params), **kw)

    async def get_param(self, name: str, timeout_s: float | None = None,
                        retries: int | None = None) -> M.ParamValue:
        """PARAM_REQUEST_READ ``name``, wait for its PARAM_VALUE (retried); :class:`LinkTimeout`."""
        timeout_s = self.command_timeout_s if timeout_s is None else float(timeout_s)
        retries = self.command_retries if retries is None else int(retries)
        is_target = self._is_target

        def match(p: M.ParamValue) -> bool:
            return p.name == name and is_target(p)

        with self.messages(M.ParamValue, predicate=match, maxsize=4) as values:
            for _ in range(retries + 1):
                self.send_param_request_read(name)
                try:
                    return await values.get(timeout_s)
                except LinkTimeout:
                    continue
        raise LinkTimeout(f"{self.endpoint}: parameter {name}: no PARAM_VALUE after "
                          f"{retries + 1} requests ({timeout_s:g} s each)")


class _MultiSubscription(Subscription):
    __slots__ = ("_subs",)

    def __init__(self, link: VehicleLink, subs: list[Subscription]) -> None:
        super().__init__(link, None, subs[0]._callback)
        self._subs = subs

    def cancel(self) -> None:
        if self._active:
            self._active = False
            for s in self._subs:
                s.cancel()


def signing_from_config(cfg: Any) -> SigningConfig | None:
    """The :class:`~.signing.SigningConfig` of a :class:`antx_offboard.config.LinkConfig`
    (``signing_key`` file, ``signing_link_id``, ``require_signed``), None without a key file.
    A bad key file is a one-line ConfigError naming it."""
    path = getattr(cfg, "signing_key", "") or ""
    if not path:
        return None
    return load_signing(path, link_id=getattr(cfg, "signing_link_id", 0),
                        require_signed=getattr(cfg, "require_signed", True))


async def open_link(endpoint: Endpoint | str, sysid: int = 1, compid: int = 191,
                    target_sysid: int = 1, target_compid: int = 1, **kw: Any) -> VehicleLink:
    """Same as :meth:`VehicleLink.open`."""
    return await VehicleLink.open(endpoint, sysid, compid, target_sysid, target_compid, **kw)
