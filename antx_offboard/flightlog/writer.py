"""MCAP flight-log writer: the lifecycle wrapper around ``mcap.writer.Writer`` (STYLE.md).

``FlightLog`` owns one MCAP file per flight. The control loop calls ``write()`` /
``write_raw()``, which only append to a bounded in-memory queue (a ``collections.deque``:
an append is a few hundred nanoseconds and never touches the disk). A writer thread drains the
queue, JSON-encodes, registers the schema and channel of a topic on its first message, adds the
messages to the current MCAP chunk and, at least every ``flush_interval_s``, closes the chunk and
flushes the file (``Writer.flush()``: finalize the chunk + message indexes, then
``file.flush()``; no ``fsync``). Everything up to the last flush is a sequence of complete MCAP
records on disk, so a ``kill -9`` leaves a file that a sequential MCAP reader reads up to that
point (``flightlog.reader`` does it and says the file is truncated). When the queue is full the
message is dropped and counted; the loop is never blocked.

All times are integer nanoseconds: ``log_time_ns`` = receive/wall time of the sample on the
daemon's clock, ``publish_time_ns`` = vehicle time (DESIGN.md "Units, frames, time").

The writer thread yields the GIL (``time.sleep(0)``) every ``_BATCH`` messages so a busy writer
delays the control loop by at most one batch (~0.5 ms), not by the interpreter's 5 ms switch
interval.
"""

from __future__ import annotations

import contextlib
import json
import math
import operator
import os
import re
import threading
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from enum import Enum
from pathlib import Path
from typing import Any, Self

from mcap.writer import CompressionType, Writer

from .. import __version__
from ..config import LogConfig
from ..errors import LogError
from .schemas import (
    MAVLINK_RX,
    MAVLINK_TX,
    MESSAGE_ENCODING,
    SCHEMA_ENCODING,
    SCHEMAS,
    TopicSchema,
    raw_message,
)

__all__ = ["METADATA_FORMAT", "Compression", "FlightLog", "FlightLogStats", "flight_log_path"]

#: Value of ``metadata["flightlog"]["format"]``: identifies our files.
METADATA_FORMAT = "antx-offboard flight log"
#: Bumped when a schema changes incompatibly.
SCHEMA_VERSION = "1"

_BATCH = 64  # messages per GIL yield in the writer thread
_RAW_TOPICS = {"rx": MAVLINK_RX, "tx": MAVLINK_TX}


class Compression(Enum):
    """Chunk compression."""

    ZSTD = "zstd"
    LZ4 = "lz4"
    NONE = ""


_MCAP_COMPRESSION = {
    Compression.ZSTD: CompressionType.ZSTD,
    Compression.LZ4: CompressionType.LZ4,
    Compression.NONE: CompressionType.NONE,
}


@dataclass(frozen=True)
class FlightLogStats:
    """Snapshot of the writer's counters."""

    messages_written: int  #: messages handed to the MCAP writer
    messages_dropped: int  #: queue full, after finish(), after a writer failure, or unencodable
    messages_queued: int  #: waiting in the queue now
    queue_high_water: int  #: deepest the queue has been
    bytes_written: int  #: file size at the last flush
    flushes: int  #: chunk flushes done
    encode_errors: int  #: messages that could not be JSON-encoded (counted in dropped too)
    written_by_topic: dict[str, int] = field(default_factory=dict)
    error: str | None = None  #: the writer thread's fatal error (disk full, ...), if any


def _sanitize_name(experiment: str | None) -> str:
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", (experiment or "").strip()).strip("._")
    return name or "flight"


def flight_log_path(log_dir: str | os.PathLike[str], experiment: str | None,
                    utc_datetime: datetime | None = None) -> Path:
    """``<log_dir>/<UTC time>_<experiment>.mcap``, e.g. ``logs/20261213T121500Z_long_sweep.mcap``.

    ``utc_datetime``: aware datetimes are converted to UTC, naive ones are taken as UTC; default
    now. The experiment name is made file-name safe (empty -> ``flight``). If the file exists
    already (two flights in one second), ``-2``, ``-3``... is appended.
    """
    dt = utc_datetime or datetime.now(UTC)
    if dt.tzinfo is not None:
        dt = dt.astimezone(UTC)
    stem = f"{dt.strftime('%Y%m%dT%H%M%SZ')}_{_sanitize_name(experiment)}"
    d = Path(log_dir)
    p = d / f"{stem}.mcap"
    k = 2
    while p.exists():
        p = d / f"{stem}-{k}.mcap"
        k += 1
    return p


def _json_default(obj: Any) -> Any:
    # numpy scalars/arrays and enums without importing numpy here
    if isinstance(obj, Enum):
        return obj.name
    item = getattr(obj, "item", None)
    if callable(item) and getattr(obj, "shape", None) == ():
        return item()
    tolist = getattr(obj, "tolist", None)
    if callable(tolist):
        return tolist()
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    raise TypeError(f"cannot JSON-encode {type(obj).__name__}")


def _finite(obj: Any) -> Any:
    """Replace non-finite floats by None (JSON has no NaN/Inf) recursively."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if hasattr(obj, "tolist") or hasattr(obj, "item"):
        return _finite(_json_default(obj))
    return obj


_json_encode = json.JSONEncoder(separators=(",", ":"), allow_nan=False,
                                default=_json_default).encode


def _encode(msg: Any) -> bytes:
    try:
        return _json_encode(msg).encode()
    except ValueError:  # NaN / Inf somewhere
        return _json_encode(_finite(msg)).encode()


def _metadata_record(value: Any) -> dict[str, str]:
    """dict -> str->str record (non-str values JSON-encoded); str -> {"text": value}."""
    if isinstance(value, Mapping):
        return {str(k): v if isinstance(v, str) else json.dumps(v, default=_json_default)
                for k, v in value.items()}
    if isinstance(value, str):
        return {"text": value}
    raise LogError(f"flight log metadata must be a dict of str or a str, got {type(value).__name__}")


class _Flush:
    __slots__ = ("done",)

    def __init__(self) -> None:
        self.done = threading.Event()


class FlightLog:
    """One MCAP flight log. Context manager; ``finish()`` is idempotent.

    Parameters
    ----------
    path
        File to create (parents are created; an existing file is never overwritten ->
        ``LogError``). See ``flight_log_path``.
    metadata
        Metadata records written at once: ``name -> dict[str, str]`` (non-str values are
        JSON-encoded) or ``name -> str`` (stored as ``{"text": value}``). Conventional names:
        ``config``, ``model``, ``version``, ``command_line``, ``experiment``, ``vehicle``. A
        ``flightlog`` record (format, schema version, start time, writer options) is always added.
    config
        ``LogConfig``: ``chunk_size`` [B], ``flush_interval_s`` [s], ``queue_size`` [messages],
        ``raw_mavlink`` (``write_raw`` is a no-op when false). Default ``LogConfig()``.
    compression
        Chunk compression (``Compression.ZSTD`` default).
    schemas
        ``topic -> TopicSchema``; default every topic of ``flightlog.schemas``.
    start_time
        UTC start of the flight for the ``flightlog`` record (default now).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        metadata: Mapping[str, Mapping[str, Any] | str] | None = None,
        config: LogConfig | None = None,
        *,
        compression: Compression = Compression.ZSTD,
        schemas: Mapping[str, TopicSchema] | None = None,
        start_time: datetime | None = None,
    ) -> None:
        cfg = config or LogConfig()
        self.path = Path(path)
        self.config = cfg
        self._schemas: dict[str, TopicSchema] = dict(SCHEMAS if schemas is None else schemas)
        self._seq: dict[str, int] = {t: 0 for t in self._schemas}
        self._maxlen = int(cfg.queue_size)
        self._queue: deque[tuple[Any, ...]] = deque()
        self._interval = float(cfg.flush_interval_s)
        self._raw = bool(cfg.raw_mavlink)
        self._dropped = 0
        self._encode_errors = 0
        self._high_water = 0
        self._written = 0
        self._written_by_topic: dict[str, int] = {}
        self._flushes = 0
        self._bytes = 0
        self._error: str | None = None
        self._failed = False
        self._closing = False
        self._stats: FlightLogStats | None = None
        self._wake = threading.Event()
        self._lock = threading.Lock()
        self._channels: dict[str, int] = {}
        self._schema_ids: dict[tuple[str, bytes], int] = {}

        md = {k: _metadata_record(v) for k, v in (metadata or {}).items()}
        started = start_time or datetime.now(UTC)
        if started.tzinfo is not None:
            started = started.astimezone(UTC).replace(tzinfo=None)
        import mcap

        md["flightlog"] = {
            "format": METADATA_FORMAT,
            "schema_version": SCHEMA_VERSION,
            "start_time_utc": started.strftime("%Y-%m-%dT%H:%M:%S.%fZ"),
            "antx_offboard_version": __version__,
            "mcap_version": getattr(mcap, "__version__", "") or _mcap_version(),
            "chunk_size": str(cfg.chunk_size),
            "flush_interval_s": str(cfg.flush_interval_s),
            "compression": compression.value or "none",
        } | md.get("flightlog", {})

        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "xb")  # noqa: SIM115 - owned by the writer thread
        except FileExistsError:
            raise LogError(f"{self.path}: flight log exists already, not overwriting") from None
        except OSError as exc:
            raise LogError(f"{self.path}: cannot create flight log ({exc.strerror})") from None
        try:
            self._writer = Writer(self._file, chunk_size=int(cfg.chunk_size),
                                  compression=_MCAP_COMPRESSION[compression])
            self._writer.start(profile="", library=f"antx-offboard/{__version__}")
            for name, record in md.items():
                self._writer.add_metadata(name, record)
            self._file.flush()
            self._bytes = self._file.tell()
        except Exception as exc:  # noqa: BLE001 - any failure here is a one-line LogError
            self._file.close()
            raise LogError(f"{self.path}: cannot start flight log ({exc})") from None
        self._thread = threading.Thread(target=self._run, name=f"flightlog:{self.path.name}",
                                        daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ producer side

    def write(self, topic: str, msg: Mapping[str, Any], log_time_ns: int,
              publish_time_ns: int | None = None) -> bool:
        """Queue one message; never blocks. Returns False when it was dropped (and counted).

        ``msg`` must not be mutated afterwards (it is encoded later, on the writer thread).
        The MCAP ``sequence`` of a message counts every call on its topic, so a gap in a
        channel's sequence is a dropped message. Unknown topic -> ``LogError`` naming the known ones; a negative or non-integer time ->
        ``ValueError`` / ``TypeError`` (programming errors, raised at the call).
        """
        try:
            seq = self._seq[topic] + 1
        except (KeyError, TypeError):
            raise LogError(
                f"flight log: unknown topic {topic!r} (known: {', '.join(self._schemas)})"
            ) from None
        self._seq[topic] = seq
        return self._put(topic, msg, log_time_ns, publish_time_ns, seq)

    def write_raw(self, direction: str, data: bytes | bytearray | memoryview, log_time_ns: int,
                  publish_time_ns: int | None = None) -> bool:
        """Queue raw MAVLink bytes (``direction`` "rx" or "tx"); a no-op returning False when
        ``LogConfig.raw_mavlink`` is off. Never blocks."""
        if not self._raw:
            return False
        topic = _RAW_TOPICS.get(direction)
        if topic is None:
            raise ValueError(f"raw MAVLink direction must be 'rx' or 'tx', got {direction!r}")
        if topic not in self._seq:
            raise LogError(f"flight log: no schema for {topic} in this log's schemas")
        seq = self._seq[topic] + 1
        self._seq[topic] = seq
        return self._put(topic, bytes(data), log_time_ns, publish_time_ns, seq)

    def _put(self, topic: str, msg: Any, log_time_ns: int, publish_time_ns: int | None,
             seq: int) -> bool:
        log_time_ns = operator.index(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else operator.index(publish_time_ns)
        if log_time_ns < 0 or publish_time_ns < 0:
            raise ValueError(f"flight log times must be >= 0 ns, got {log_time_ns}, {publish_time_ns}")
        q = self._queue
        n = len(q)
        if n >= self._maxlen or self._closing or self._failed:
            self._dropped += 1
            return False
        q.append((topic, msg, log_time_ns, publish_time_ns, seq))
        if n >= self._high_water:
            self._high_water = n + 1
        return True

    def add_metadata(self, name: str, data: Mapping[str, Any] | str) -> None:
        """Queue one more metadata record (e.g. the trim captured at engage). Never blocks."""
        record = _metadata_record(data)
        if self._closing or self._failed:
            raise LogError(f"{self.path}: flight log is closed")
        self._queue.append((None, "metadata", name, record))
        self._wake.set()

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Block until everything queued so far is in a closed chunk and flushed to the file.

        Not for the control loop (it waits for the disk); the periodic flush needs no call.
        Returns False on time-out or when the writer has failed.
        """
        if self._closing or self._failed:
            return False
        marker = _Flush()
        self._queue.append((None, "flush", marker))
        self._wake.set()
        return marker.done.wait(timeout_s) and not self._failed

    # ------------------------------------------------------------------ lifecycle

    def finish(self, timeout_s: float = 30.0) -> FlightLogStats:
        """Drain the queue, write the MCAP summary and footer, close the file. Idempotent.

        Returns the final stats. Does not raise for a writer-thread failure: check
        ``stats.error`` (the daemon reports it). A drain that takes longer than ``timeout_s``
        leaves the file as after a kill (readable up to the last flush) and sets ``error``.
        """
        with self._lock:
            if self._stats is not None:
                return self._stats
            self._closing = True
            self._wake.set()
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                self._error = self._error or f"writer did not finish within {timeout_s} s"
                self._failed = True
            self._stats = self.stats()
            return self._stats

    close = finish

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish()

    @property
    def finished(self) -> bool:
        return self._stats is not None

    @property
    def error(self) -> str | None:
        """Fatal writer-thread error (the log stopped being written), or None."""
        return self._error

    def stats(self) -> FlightLogStats:
        """Current counters (cheap; safe to call from the control loop)."""
        return FlightLogStats(
            messages_written=self._written,
            messages_dropped=self._dropped,
            messages_queued=len(self._queue),
            queue_high_water=self._high_water,
            bytes_written=self._bytes,
            flushes=self._flushes,
            encode_errors=self._encode_errors,
            written_by_topic=dict(self._written_by_topic),
            error=self._error,
        )

    # ------------------------------------------------------------------ writer thread

    def _channel(self, topic: str) -> int:
        s = self._schemas[topic]
        key = (s.name, s.data)
        sid = self._schema_ids.get(key)
        if sid is None:
            sid = self._writer.register_schema(name=s.name, encoding=SCHEMA_ENCODING, data=s.data)
            self._schema_ids[key] = sid
        cid = self._writer.register_channel(topic=topic, message_encoding=MESSAGE_ENCODING,
                                            schema_id=sid)
        self._channels[topic] = cid
        return cid

    def _flush_file(self) -> None:
        flush = getattr(self._writer, "flush", None)
        if flush is not None:  # Writer.flush(): finalize the chunk + its indexes, flush the stream
            flush()
        else:  # an mcap without Writer.flush(): the same through the private method
            self._writer._Writer__finalize_chunk()  # type: ignore[attr-defined]
            self._file.flush()
        self._bytes = self._file.tell()
        self._flushes += 1

    def _handle_control(self, item: tuple[Any, ...]) -> None:
        kind = item[1]
        if kind == "flush":
            self._flush_file()
            item[2].done.set()
        elif kind == "metadata":
            self._writer.add_metadata(item[2], item[3])

    def _run(self) -> None:
        q = self._queue
        popleft = q.popleft
        channels = self._channels
        add = self._writer.add_message
        by_topic = self._written_by_topic
        interval = self._interval
        next_flush = time.monotonic() + interval
        try:
            while True:
                if not q:
                    if self._closing:
                        break
                    self._wake.wait(max(0.0, min(0.02, next_flush - time.monotonic())))
                    self._wake.clear()
                n = 0
                while q:
                    item = popleft()
                    topic = item[0]
                    if topic is None:
                        self._handle_control(item)
                        continue
                    msg = item[1]
                    try:
                        data = _encode(raw_message(msg) if type(msg) is bytes else msg)
                    except (TypeError, ValueError, RecursionError):
                        self._encode_errors += 1
                        self._dropped += 1
                        continue
                    cid = channels.get(topic)
                    if cid is None:
                        cid = self._channel(topic)
                    add(cid, item[2], data, item[3], item[4] & 0xFFFFFFFF)
                    self._written += 1
                    by_topic[topic] = by_topic.get(topic, 0) + 1
                    n += 1
                    if n % _BATCH == 0:
                        time.sleep(0)  # let the control loop have the GIL
                        if time.monotonic() >= next_flush:
                            break
                now = time.monotonic()
                if now >= next_flush:
                    self._flush_file()
                    next_flush = now + interval
            self._writer.finish()
            self._file.flush()
            self._bytes = self._file.tell()
            self._file.close()
        except BaseException as exc:  # noqa: BLE001 - disk full, I/O error: stop logging, keep flying
            self._error = f"{type(exc).__name__}: {exc}"
            self._failed = True
            self._dropped += len(q)
            for item in list(q):
                if item[0] is None and item[1] == "flush":
                    item[2].done.set()
            q.clear()
            with contextlib.suppress(OSError):
                self._file.close()


def _mcap_version() -> str:
    try:
        from importlib.metadata import version

        return version("mcap")
    except Exception:  # noqa: BLE001  # pragma: no cover
        return ""
