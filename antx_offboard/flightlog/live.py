"""Live view: the flight-log channels published to Foxglove over its WebSocket protocol.

``LiveView`` runs a ``foxglove-sdk`` WebSocket server (the SDK's Rust server runs on its own
threads) with one channel per flight-log topic: the same topic names, message encoding ``json``,
schema encoding ``jsonschema`` and the same schema name and bytes as the MCAP writer
(``flightlog.schemas``), so the bundled layout ``configs/foxglove/antx-offboard.json`` shows a
flight live exactly as it shows its log. Foxglove: "Open connection" -> "Foxglove WebSocket" ->
``ws://HOST:PORT``, then import the layout.

``TeeLog`` wraps a ``FlightLog`` and a ``LiveView``: ``write()`` / ``write_raw()`` go to both,
everything else (``finish``, ``stats``, ``path``...) to the log. The live view outlives the logs
(``serve`` opens one log per flight; the live view keeps serving between them).

The control loop never waits on the live view and never sees its errors: ``publish`` encodes a
message only when a client is subscribed to its channel (``Channel.has_sinks``), hands the bytes
to the SDK (which queues them per client and drops the oldest when a slow client's backlog is
full), and counts anything that fails. Binds ``127.0.0.1`` unless another host is given.

All times are integer nanoseconds (``log_time_ns``: the daemon's wall clock, as in the MCAP log).
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Self

from ..errors import UsageError
from ._writer_proc import _encode  # the MCAP writer's JSON encoding (NaN/Inf -> null, numpy)
from .schemas import (
    MAVLINK_RX,
    MAVLINK_TX,
    MESSAGE_ENCODING,
    SCHEMA_ENCODING,
    SCHEMAS,
    TopicKind,
    TopicSchema,
    raw_message,
)

if TYPE_CHECKING:  # pragma: no cover
    from .writer import FlightLog

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "LiveStats", "LiveView", "TeeLog"]

#: Localhost only: the vehicle's data is not served to the network unless asked for.
DEFAULT_HOST = "127.0.0.1"
#: Foxglove's default WebSocket port.
DEFAULT_PORT = 8765

_RAW_TOPICS = {"rx": MAVLINK_RX, "tx": MAVLINK_TX}


@dataclass(frozen=True)
class LiveStats:
    """Counters of a ``LiveView`` (messages, since ``start``)."""

    published: int  #: handed to the server for at least one subscribed client
    unsubscribed: int  #: not encoded: no client subscribed to the channel
    decimated: int  #: skipped by ``max_rate_hz``
    dropped: int  #: failed: unknown topic, unencodable, not started / stopped, SDK error
    last_error: str | None = None  #: the latest failure, for the operator


class LiveView:
    """A Foxglove WebSocket server publishing the flight-log channels.

    Parameters
    ----------
    schemas
        ``topic -> TopicSchema``; default every topic of ``flightlog.schemas`` (the MCAP
        writer's).
    name
        Server name shown by Foxglove.
    max_rate_hz
        Per periodic topic, publish at most this often [Hz] (by ``log_time_ns``); event and
        summary topics are never decimated. None (default): every message, as in the log.
    backlog
        Messages the SDK buffers per client before it drops the oldest (SDK default 1024).
    """

    def __init__(self, schemas: Mapping[str, TopicSchema] | None = None, *,
                 name: str = "antx-offboard", max_rate_hz: float | None = None,
                 backlog: int | None = None) -> None:
        self._schemas = dict(SCHEMAS if schemas is None else schemas)
        self.name = name
        if max_rate_hz is not None and not max_rate_hz > 0:
            raise UsageError(f"live view: max_rate_hz must be > 0, got {max_rate_hz}")
        self._min_dt_ns = None if max_rate_hz is None else int(1e9 / max_rate_hz)
        self._decimate = frozenset(t for t, s in self._schemas.items()
                                   if s.kind is TopicKind.PERIODIC)
        self._last_ns: dict[str, int] = {}
        self._backlog = backlog
        self._channels: dict[str, Any] = {}  # topic -> foxglove.Channel
        self._server: Any = None
        self._ctx: Any = None
        self._host: str | None = None
        self._port: int | None = None
        self._cond = threading.Condition()
        self._subs: dict[str, int] = {}  # topic -> subscriptions (all clients)
        self._published = self._unsubscribed = self._decimated = self._dropped = 0
        self._last_error: str | None = None

    # ------------------------------------------------------------------ lifecycle

    def start(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT) -> int:
        """Start serving on ``host:port`` (``port`` 0: a free one); returns the port bound.

        A port in use, a host that does not resolve or a missing ``foxglove-sdk`` -> one-line
        ``UsageError``. Starting twice -> ``RuntimeError``.
        """
        if self._server is not None:
            raise RuntimeError("live view: already started")
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise UsageError(f"live view: port must be 0..65535, got {port!r}")
        if not isinstance(host, str) or not host:
            raise UsageError(f"live view: host must be a host name or address, got {host!r}")
        try:
            import foxglove
            from foxglove.websocket import ServerListener
        except ImportError:
            raise UsageError("live view: needs the foxglove-sdk package "
                             "(pip install foxglove-sdk)") from None

        view = self

        class _Listener(ServerListener):  # SDK threads call these
            def on_subscribe(self, client: Any, channel: Any) -> None:
                view._subscribed(channel.topic, +1)

            def on_unsubscribe(self, client: Any, channel: Any) -> None:
                view._subscribed(channel.topic, -1)

        ctx = foxglove.Context()  # our own: no clash with other users of the global context
        channels = {
            t: foxglove.Channel(
                t, context=ctx, message_encoding=MESSAGE_ENCODING,
                schema=foxglove.Schema(name=s.name, encoding=SCHEMA_ENCODING, data=bytes(s.data)))
            for t, s in self._schemas.items()
        }
        try:
            server = foxglove.start_server(name=self.name, host=host, port=port, context=ctx,
                                           server_listener=_Listener(),
                                           message_backlog_size=self._backlog)
        except Exception as exc:  # noqa: BLE001 - FoxgloveError is a RuntimeError; one line
            for ch in channels.values():
                ch.close()
            reason = str(exc).removeprefix("FoxgloveError: ")
            raise UsageError(f"live view: cannot serve on {host}:{port} ({reason})") from None
        # keep the context: the server and the channels stop advertising when it is collected
        self._ctx, self._channels, self._server = ctx, channels, server
        self._host, self._port = host, int(server.port)
        self._published = self._unsubscribed = self._decimated = self._dropped = 0
        self._last_error = None
        return self._port

    def stop(self) -> None:
        """Stop serving and unadvertise the channels; idempotent, never raises."""
        channels, server = self._channels, self._server
        self._channels, self._server, self._ctx = {}, None, None
        for ch in channels.values():
            try:
                ch.close()
            except Exception as exc:  # noqa: BLE001 - stopping must not fail
                self._last_error = f"close: {exc}"
        if server is not None:
            try:
                server.stop()
            except Exception as exc:  # noqa: BLE001
                self._last_error = f"stop: {exc}"
        with self._cond:
            self._subs.clear()
            self._cond.notify_all()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ state

    @property
    def running(self) -> bool:
        return self._server is not None

    @property
    def host(self) -> str | None:
        """The host the server was asked to bind (``127.0.0.1`` by default)."""
        return self._host

    @property
    def port(self) -> int | None:
        """The port bound (None before ``start``)."""
        return self._port

    @property
    def url(self) -> str | None:
        """``ws://host:port`` for Foxglove's "Open connection", None before ``start``."""
        if self._host is None:
            return None
        host = f"[{self._host}]" if ":" in self._host else self._host
        return f"ws://{host}:{self._port}"

    @property
    def topics(self) -> tuple[str, ...]:
        return tuple(self._schemas)

    def stats(self) -> LiveStats:
        return LiveStats(self._published, self._unsubscribed, self._decimated, self._dropped,
                         self._last_error)

    def subscribed(self, topic: str) -> bool:
        """True while at least one client is subscribed to ``topic``."""
        with self._cond:
            return self._subs.get(topic, 0) > 0

    def wait_subscribed(self, topic: str, timeout_s: float) -> bool:
        """Block until a client subscribes to ``topic`` or ``timeout_s`` [s] passes (for tests
        and start-up; never from the control loop). Returns ``subscribed(topic)``."""
        with self._cond:
            return self._cond.wait_for(lambda: self._subs.get(topic, 0) > 0, timeout_s)

    def _subscribed(self, topic: str, delta: int) -> None:
        with self._cond:
            self._subs[topic] = max(0, self._subs.get(topic, 0) + delta)
            self._cond.notify_all()

    # ------------------------------------------------------------------ producer side

    def publish(self, topic: str, msg: Mapping[str, Any], log_time_ns: int) -> bool:
        """Publish one message; never blocks, never raises. True when it went to the server
        for a subscribed client; False when nobody is subscribed, it was decimated, or it
        failed (counted in ``stats().dropped``, reason in ``last_error``).

        ``msg`` is encoded as the MCAP writer encodes it (compact JSON, non-finite -> null,
        numpy scalars/arrays and enums as values), only when a client is subscribed.
        """
        try:
            ch = self._channels.get(topic)
            if ch is None:
                self._dropped += 1
                self._last_error = (f"unknown topic {topic!r}" if self._server is not None
                                    else "live view not running")
                return False
            if not ch.has_sinks():
                self._unsubscribed += 1
                return False
            t = int(log_time_ns)
            if self._min_dt_ns is not None and topic in self._decimate:
                last = self._last_ns.get(topic)
                if last is not None and 0 <= t - last < self._min_dt_ns:
                    self._decimated += 1
                    return False
                self._last_ns[topic] = t
            ch.log(_encode(msg), log_time=t)
            self._published += 1
            return True
        except Exception as exc:  # noqa: BLE001 - the control loop must never see it
            self._dropped += 1
            self._last_error = f"{topic}: {type(exc).__name__}: {exc}"
            return False

    def publish_raw(self, direction: str, data: bytes | bytearray | memoryview,
                    log_time_ns: int) -> bool:
        """Publish raw MAVLink bytes on ``/mavlink/rx`` or ``/mavlink/tx`` (``direction`` "rx" or
        "tx") as the log stores them; base64 only when a client is subscribed. Never raises."""
        topic = _RAW_TOPICS.get(direction)
        ch = self._channels.get(topic) if topic is not None else None
        try:
            if ch is not None and not ch.has_sinks():
                self._unsubscribed += 1
                return False
            return self.publish(topic or f"/mavlink/{direction}", raw_message(bytes(data)),
                                log_time_ns)
        except Exception as exc:  # noqa: BLE001
            self._dropped += 1
            self._last_error = f"raw {direction}: {type(exc).__name__}: {exc}"
            return False


class TeeLog:
    """A ``FlightLog`` that also publishes every message to a ``LiveView``.

    ``write`` / ``write_raw`` go to the log first (its errors for a programming mistake, e.g. an
    unknown topic, are raised as before), then to the live view (which never raises); their
    return value is the log's. Everything else, ``with`` included, is the log's. The live view
    is not stopped with the log.
    """

    def __init__(self, log: FlightLog | Any, live: LiveView) -> None:
        self.log = log
        self.live = live

    def write(self, topic: str, msg: Mapping[str, Any], log_time_ns: int,
              publish_time_ns: int | None = None) -> bool:
        ok = self.log.write(topic, msg, log_time_ns, publish_time_ns)
        self.live.publish(topic, msg, log_time_ns)
        return ok

    def write_raw(self, direction: str, data: bytes | bytearray | memoryview, log_time_ns: int,
                  publish_time_ns: int | None = None) -> bool:
        ok = self.log.write_raw(direction, data, log_time_ns, publish_time_ns)
        # the raw channels only when the log records them (LogConfig.raw_mavlink)
        if getattr(getattr(self.log, "config", None), "raw_mavlink", True):
            self.live.publish_raw(direction, data, log_time_ns)
        return ok

    def __enter__(self) -> Self:
        self.log.__enter__()
        return self

    def __exit__(self, *exc: object) -> Any:
        return self.log.__exit__(*exc)

    def __getattr__(self, name: str) -> Any:  # finish, stats, path, config, error...
        if name in ("log", "live"):  # not set yet (copy, unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.log, name)
