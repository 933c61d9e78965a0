"""MCAP flight-log writer: the lifecycle wrapper around the writer process (STYLE.md).

``FlightLog`` owns one MCAP file per flight. The encoding, the MCAP records, the compression and
the file writes happen in a separate *process* (``_writer_proc``), not in a thread of the
daemon: a writer thread competed with the control loop for the GIL (after every ``sendto`` the
loop waited up to milliseconds to get it back). The control loop's ``write()`` / ``write_raw()``
only serialise the message with ``pickle`` (a few microseconds; JSON encoding is ~4x that) and
hand the frame to a non-blocking pipe (``os.write``, enlarged to 1 MiB where the kernel allows):
no thread of ours runs in the daemon's process. Each message goes into the pipe at once (one
``os.write``, atomic below ``PIPE_BUF``): nothing waits in the daemon for a later call, so the
writer process has everything ``write()`` accepted even when the loop goes quiet or is killed.
When the pipe is full (the writer is behind) frames wait in a bounded in-process queue of
``queue_size`` messages, sent (several per ``os.write``) by the next calls; when that is full
too the message is dropped and counted; the loop is never blocked.

Per-tick hand-off (``batch()`` / ``commit()``, what the daemon uses): the records of one
control tick (telemetry, reference, controller, command, raw MAVLink of both directions)
collect in a list and ``commit()`` hands them over as one frame: one ``pickle`` and one
``os.write`` per tick instead of one each per message (~10 per tick), decoded by the writer
process into the same channels, schemas and messages. A batch is serialised at ``commit()``.
Crash semantics then hold per commit: a SIGKILL loses only the records not yet committed (the
daemon commits at the end of every tick and of every event-loop callback that logged).

The writer process registers the schema and channel of a topic on its first message, adds the
messages to the current MCAP chunk and, at least every ``flush_interval_s``, closes the chunk and
flushes the file (finalize the chunk + message indexes, then ``file.flush()``; no ``fsync``).
It reports its counters back on a second pipe (``stats()``). It runs 10 nicer than the daemon
(``_writer_proc._lower_priority``): the control loop always goes first.

Crash semantics: when the daemon dies, even by ``SIGKILL``, the writer process sees end of file
on the pipe, writes what it received, the MCAP summary and the footer: the file is complete.
It ignores ``SIGINT`` and runs in its own session (the daemon's SIGINT handling calls
``finish()``). If the writer process dies, ``write()`` returns False, ``error`` says so and the
messages it had not written are counted as dropped; nothing blocks or raises in the daemon. A
file left by a killed *writer* is readable up to its last flush (``flightlog.reader`` says it is
truncated).

All times are integer nanoseconds: ``log_time_ns`` = receive/wall time of the sample on the
daemon's clock, ``publish_time_ns`` = vehicle time (DESIGN.md "Units, frames, time").
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import marshal
import operator
import os
import pickle
import re
import select
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from enum import Enum
from pathlib import Path
from typing import Any, Self

from .. import __version__
from ..config import LogConfig
from ..errors import LogError
from . import _writer_proc as _proc
from ._writer_proc import _encode, _finite, _json_default  # noqa: F401 - re-exported helpers
from .schemas import (
    MAVLINK_RX,
    MAVLINK_TX,
    MESSAGE_ENCODING,
    SCHEMA_ENCODING,
    SCHEMAS,
    TopicSchema,
)

__all__ = ["METADATA_FORMAT", "Compression", "FlightLog", "FlightLogStats", "flight_log_path"]

#: Value of ``metadata["flightlog"]["format"]``: identifies our files.
METADATA_FORMAT = "antx-offboard flight log"
#: Bumped when a schema changes incompatibly.
SCHEMA_VERSION = "1"

_RAW_TOPICS = {"rx": MAVLINK_RX, "tx": MAVLINK_TX}
_PIPE_SIZE = 1 << 20  # bytes; /proc/sys/fs/pipe-max-size is 1 MiB by default
_START_TIMEOUT_S = 30.0
_JOIN_BYTES = 1 << 16  # queued frames joined into one os.write up to this size
_BATCH_MAX = 4096  # records: a batch this long is committed by the write() that fills it
_HDR = struct.Struct("<I")
_pack_len = _HDR.pack
_PROTOCOL = pickle.HIGHEST_PROTOCOL


def _dumps(obj: Any, _pickle: Any = pickle.dumps, _protocol: int = _PROTOCOL) -> bytes:
    return _pickle(obj, _protocol)


class Compression(Enum):
    """Chunk compression."""

    ZSTD = "zstd"
    LZ4 = "lz4"
    NONE = ""


_MCAP_COMPRESSION = {Compression.ZSTD: "ZSTD", Compression.LZ4: "LZ4", Compression.NONE: "NONE"}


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


def _metadata_record(value: Any) -> dict[str, str]:
    """dict -> str->str record (non-str values JSON-encoded); str -> {"text": value}."""
    if isinstance(value, Mapping):
        return {str(k): v if isinstance(v, str) else json.dumps(v, default=_json_default)
                for k, v in value.items()}
    if isinstance(value, str):
        return {"text": value}
    raise LogError(f"flight log metadata must be a dict of str or a str, got {type(value).__name__}")



def _plain(obj: Any, depth: int = 0) -> Any:
    """``obj`` as builtin types, JSON-encoded as the writer process would encode the original
    (str/int/float subclasses by value, enums by name, numpy scalars/arrays by ``item``/
    ``tolist``). Only for the rare message ``pickle`` refuses (an object of a local class)."""
    if depth > 200:
        raise RecursionError("message nested too deeply")
    if obj is None or obj is True or obj is False:
        return obj
    if isinstance(obj, str):
        return str.__str__(obj)
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return float(obj)
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return bytes(obj)
    if isinstance(obj, Mapping):
        return {_plain(k, depth + 1): _plain(v, depth + 1) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v, depth + 1) for v in obj]
    return _plain(_json_default(obj), depth + 1)


def _child_argv() -> list[str]:
    """The writer process's command line (tests wrap it)."""
    return [sys.executable, "-m", _proc.__name__]


def _describe_exit(rc: int | None) -> str:
    if rc is None:
        return "ended"
    if rc < 0:
        import signal

        try:
            return f"was killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"was killed by signal {-rc}"
    return f"exited with status {rc}"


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
        ``LogConfig``: ``chunk_size`` [B], ``flush_interval_s`` [s], ``queue_size`` [messages:
        the in-process queue used while the pipe to the writer process is full],
        ``raw_mavlink`` (``write_raw`` is a no-op when false). Default ``LogConfig()``.
    compression
        Chunk compression (``Compression.ZSTD`` default).
    schemas
        ``topic -> TopicSchema``; default every topic of ``flightlog.schemas``.
    start_time
        UTC start of the flight for the ``flightlog`` record (default now).

    The constructor returns once the writer process has written the header and the metadata
    (~0.1-0.3 s: it starts a Python interpreter); a failure to start is a ``LogError``.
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
        # topic -> [index on the pipe, last sequence number]
        self._topics: dict[str, list[int]] = {t: [i, 0] for i, t in enumerate(self._schemas)}
        self._maxlen = int(cfg.queue_size)
        self._interval = float(cfg.flush_interval_s)
        self._raw = bool(cfg.raw_mavlink)
        self._pending: deque[list[Any]] = deque()  # [frame bytes, messages in it]
        self._batching = False  # batch(): records collect in _batch until commit()
        self._collect = False  # batching and neither closing nor failed (write()'s fast path)
        self._batch: list[tuple[int, int, int, int, Any]] = []
        self._on_first: Callable[[], None] | None = None
        self._batch_max = max(1, min(_BATCH_MAX, self._maxlen))
        self._new_pickler()
        self._pending_msgs = 0
        self._accepted = 0  # messages handed over (pipe or pending)
        self._dropped = 0  # refused here (full, closed, failed, unencodable)
        self._encode_errors = 0
        self._high_water = 0
        self._child: dict[str, Any] = {"written": 0, "encode_errors": 0, "by_topic": {},
                                       "flushes": 0, "bytes": 0, "flush_token": 0,
                                       "error": None, "done": False}
        self._status_buf = bytearray()
        self._reports = 0
        self._poll_lock = threading.Lock()
        self._flush_token = 0
        self._error: str | None = None
        self._failed = False
        self._closing = False
        self._stats: FlightLogStats | None = None
        self._lock = threading.Lock()  # the pipe and the queue (write_raw may come from a thread)
        self._finish_lock = threading.Lock()
        self._wfd = self._sfd = -1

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
            file = open(self.path, "xb")  # noqa: SIM115 - handed to the writer process
        except FileExistsError:
            raise LogError(f"{self.path}: flight log exists already, not overwriting") from None
        except OSError as exc:
            raise LogError(f"{self.path}: cannot create flight log ({exc.strerror})") from None
        start = {
            "chunk_size": int(cfg.chunk_size), "compression": _MCAP_COMPRESSION[compression],
            "library": f"antx-offboard/{__version__}", "metadata": md,
            "topics": [(t, s.name, bytes(s.data)) for t, s in self._schemas.items()],
            "schema_encoding": SCHEMA_ENCODING, "message_encoding": MESSAGE_ENCODING,
            "flush_interval_s": self._interval,
        }
        try:
            self._start(file, start)
        except Exception as exc:  # noqa: BLE001 - any failure here is a one-line LogError
            self._abort_start()
            raise LogError(f"{self.path}: cannot start flight log ({exc})") from None
        finally:
            file.close()

    def _start(self, file: Any, start: dict[str, Any]) -> None:
        data_r, self._wfd = os.pipe()
        status_r, status_w = os.pipe()
        self._sfd = status_r
        try:
            with contextlib.suppress(OSError, AttributeError):
                fcntl.fcntl(self._wfd, fcntl.F_SETPIPE_SZ, _PIPE_SIZE)
            fd = file.fileno()
            self._proc = subprocess.Popen(
                [*_child_argv(), str(data_r), str(status_w), str(fd)],
                pass_fds=(data_r, status_w, fd), stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL, start_new_session=True)
        finally:
            os.close(data_r)
            os.close(status_w)
        os.set_blocking(self._wfd, False)
        os.set_blocking(self._sfd, False)
        deadline = time.monotonic() + _START_TIMEOUT_S
        body = _dumps(start)
        self._enqueue(_pack_len(len(body)) + body, 0)
        self._push(deadline)
        if self._pending:
            raise LogError("the writer process does not read")
        # the first report: header and metadata are written (re-checked after every read:
        # waiting again after it was read cost each flight one flush interval, 0.5 s)
        while not (self._poll() or self._failed or self._reports):
            left = deadline - time.monotonic()
            if left <= 0:
                raise LogError(f"the writer process did not start within {_START_TIMEOUT_S} s")
            select.select([self._sfd], [], [], left)
        if self._failed:
            raise LogError(self._error or "the writer process failed")
        if self._child["done"]:
            raise LogError(self._child["error"] or "the writer process ended")

    def _abort_start(self) -> None:
        proc = getattr(self, "_proc", None)
        for fd in (self._wfd, self._sfd):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._wfd = self._sfd = -1
        if proc is not None:
            with contextlib.suppress(OSError):
                proc.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(5)

    # ------------------------------------------------------------------ producer side

    def write(self, topic: str, msg: Mapping[str, Any], log_time_ns: int,
              publish_time_ns: int | None = None) -> bool:
        """Hand one message to the writer process; never blocks. Returns False when it was
        dropped (and counted).

        ``msg`` is serialised at the call (it may be mutated afterwards); builtin types,
        numpy scalars/arrays, enums (by name) and non-finite floats (stored as null) are fine.
        A message that cannot be encoded is dropped, counted in ``encode_errors`` too. The
        MCAP ``sequence`` of a message counts every call on its topic, so a gap in a channel's
        sequence is a dropped message. Unknown topic -> ``LogError`` naming the known ones; a
        negative or non-integer time -> ``ValueError`` / ``TypeError`` (programming errors,
        raised at the call).
        """
        try:
            t = self._topics[topic]
        except (KeyError, TypeError):
            raise LogError(
                f"flight log: unknown topic {topic!r} (known: {', '.join(self._schemas)})"
            ) from None
        seq = t[1] = t[1] + 1
        if self._collect and self._batched(t[0], seq, log_time_ns, publish_time_ns, msg):
            return True
        return self._put(t[0], msg, log_time_ns, publish_time_ns, seq)

    def write_raw(self, direction: str, data: bytes | bytearray | memoryview, log_time_ns: int,
                  publish_time_ns: int | None = None) -> bool:
        """Queue raw MAVLink bytes (``direction`` "rx" or "tx"); a no-op returning False when
        ``LogConfig.raw_mavlink`` is off. Never blocks."""
        if not self._raw:
            return False
        topic = _RAW_TOPICS.get(direction)
        if topic is None:
            raise ValueError(f"raw MAVLink direction must be 'rx' or 'tx', got {direction!r}")
        t = self._topics.get(topic)
        if t is None:
            raise LogError(f"flight log: no schema for {topic} in this log's schemas")
        seq = t[1] = t[1] + 1
        raw = bytes(data)
        if self._collect and self._batched(t[0], seq, log_time_ns, publish_time_ns, raw):
            return True
        return self._put(t[0], raw, log_time_ns, publish_time_ns, seq)

    def _batched(self, tid: int, seq: int, log_time_ns: Any, publish_time_ns: Any, msg: Any) -> bool:
        """_put's batch case, the daemon's every message (called when ``_collect``: batching,
        neither closing nor failed): plain int times. False when it does not apply (``_put``
        then checks and converts)."""
        if not (type(log_time_ns) is int and type(publish_time_ns) is int
                and log_time_ns >= 0 and publish_time_ns >= 0):
            return False
        with self._lock:
            batch = self._batch
            batch.append((tid, seq, log_time_ns, publish_time_ns, msg))
            self._accepted += 1
            n = len(batch)
        if n == 1 and self._on_first is not None:
            self._on_first()
        elif n >= self._batch_max:
            self.commit()
        return True

    def _put(self, tid: int, msg: Any, log_time_ns: int, publish_time_ns: int | None,
             seq: int) -> bool:
        log_time_ns = operator.index(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else operator.index(publish_time_ns)
        if log_time_ns < 0 or publish_time_ns < 0:
            raise ValueError(f"flight log times must be >= 0 ns, got {log_time_ns}, {publish_time_ns}")
        if self._closing or self._failed:
            self._dropped += 1
            return False
        if self._batching:   # the times are checked ints now: _batched takes the record
            return self._batched(tid, seq, log_time_ns, publish_time_ns, msg)
        try:
            body = _dumps((tid, seq, log_time_ns, publish_time_ns, msg))
        except Exception:  # noqa: BLE001 - unpicklable (local class, lambda...): plain types
            try:
                body = _dumps((tid, seq, log_time_ns, publish_time_ns, _plain(msg)))
            except Exception:  # noqa: BLE001 - not encodable at all
                self._encode_errors += 1
                self._dropped += 1
                return False
        frame = _pack_len(len(body)) + body
        with self._lock:
            if self._pending:
                if not self._send(frame, 1):
                    return False
            else:  # _send's common case inline: one os.write, no other call
                try:
                    n = os.write(self._wfd, frame)
                except BlockingIOError:
                    n = 0
                except OSError:  # EPIPE: the writer process is gone
                    self._dropped += 1
                    self._writer_gone()
                    return False
                if n < len(frame):
                    self._enqueue(frame[n:], 1)
            self._accepted += 1
        return not self._failed

    def _send(self, frame: bytes, count: int) -> bool:
        """One frame of ``count`` messages into the pipe at once, or behind the queued ones;
        False (counted as dropped) when the queue is full or the writer is gone. Lock held."""
        if self._pending:
            if self._pending_msgs + count > self._maxlen and count:
                self._dropped += count
                return False
            self._enqueue(frame, count)
            self._drain()
            return True
        try:
            n = os.write(self._wfd, frame)
        except BlockingIOError:
            n = 0
        except OSError:  # EPIPE: the writer process is gone
            self._dropped += count
            self._writer_gone()
            return False
        if n < len(frame):
            self._enqueue(frame[n:], count)
        return True

    # ------------------------------------------------------------------ batches

    def batch(self, on_first: Callable[[], None] | None = None) -> None:
        """From now on ``write()`` / ``write_raw()`` collect their records in this process and
        ``commit()`` hands them to the writer process together: one ``pickle`` and one
        ``os.write`` per batch (the daemon commits once per control tick) instead of one per
        message.

        ``on_first()`` is called by the ``write()`` that starts a new batch (the daemon
        schedules a commit with it, so that records written outside a tick go out too). A
        batch of 4096 records (or ``queue_size``) is committed by the write that fills it.
        In batch mode a message is serialised at ``commit()``, not at ``write()``: do not
        mutate it in between. Records not yet committed are lost if the process is killed;
        ``flush()``, ``add_metadata()`` and ``finish()`` commit first.
        """
        self._on_first = on_first
        self._batching = True
        self._collect = not (self._closing or self._failed)

    def commit(self) -> bool:
        """Hand the records written since the last commit to the writer process as one frame
        (never blocks). Returns False when they were dropped (and counted): pipe and queue
        full, or the writer gone. Nothing to commit: True."""
        with self._lock:
            batch = self._batch
            if not batch:
                return True
            self._batch = []
            if self._failed:
                self._accepted -= len(batch)
                self._dropped += len(batch)
                return False
            try:
                frame = self._frame(batch)
            except Exception:  # noqa: BLE001 - a record pickle refuses: clean them one by one
                self._new_pickler()
                batch = self._picklable(batch)
                if not batch:
                    return True
                body = _dumps(batch)
                frame = _pack_len(len(body)) + body
            if not self._send(frame, len(batch)):
                self._accepted -= len(batch)
                return False
        return not self._failed

    def _new_pickler(self) -> None:
        self._frame_buf = io.BytesIO()
        self._pickler = pickle.Pickler(self._frame_buf, _PROTOCOL)
        # no memo: a batch is a tree of builtins (floats, str keys, dicts of one message each),
        # nothing in it worth a back-reference; ~25 % cheaper. A cycle is a ValueError ("can't
        # pickle cyclic objects"): commit() then pickles the batch as before (pickle.dumps).
        # ``fast`` is documented as deprecated (since Python 2, with no warning): without it
        # the frame is the same pickle with memo opcodes
        with contextlib.suppress(AttributeError):
            self._pickler.fast = True

    def _frame(self, batch: list[Any]) -> bytes:
        """``batch`` as one frame (length header + pickle) from the one reused ``Pickler``
        (cheaper than ``pickle.dumps`` + a concatenation: ~6.8 against 8.9 us for a tick).
        Lock held."""
        buf = self._frame_buf
        buf.seek(0)
        buf.truncate()
        buf.write(b"\0\0\0\0")
        self._pickler.dump(batch)
        with buf.getbuffer() as view:
            _HDR.pack_into(view, 0, len(view) - 4)
        return buf.getvalue()

    def _picklable(self, batch: list[Any]) -> list[Any]:
        """``batch`` with unpicklable messages as plain types (dropped, counted, if even that
        fails)."""
        out = []
        for rec in batch:
            try:
                _dumps(rec)
            except Exception:  # noqa: BLE001
                try:
                    rec = (*rec[:4], _plain(rec[4]))
                    _dumps(rec)
                except Exception:  # noqa: BLE001 - not encodable at all
                    self._encode_errors += 1
                    self._dropped += 1
                    self._accepted -= 1
                    continue
            out.append(rec)
        return out

    def _enqueue(self, frame: bytes, count: int) -> None:
        self._pending.append([frame, count])
        if count:
            self._pending_msgs += count
            self._high_water = max(self._high_water, self._pending_msgs)

    def _drain(self) -> None:
        """Send queued frames, several per ``os.write``, until the pipe is full (lock held)."""
        q = self._pending
        while q:
            if len(q) > 1 and len(q[0][0]) < _JOIN_BYTES:
                parts, size, k = [], 0, 0
                for item in q:
                    if size + len(item[0]) > _JOIN_BYTES and parts:
                        break
                    parts.append(item[0])
                    size += len(item[0])
                    k += 1
                data = b"".join(parts)
            else:
                data, k = q[0][0], 1
            try:
                n = os.write(self._wfd, data)
            except BlockingIOError:
                return
            except OSError:
                self._writer_gone()
                return
            while k and n:
                item = q[0]
                m = len(item[0])
                if n >= m:
                    q.popleft()
                    self._pending_msgs -= item[1]
                    n -= m
                    k -= 1
                else:
                    item[0] = item[0][n:]
                    return

    def _push(self, deadline: float) -> bool:
        """Send every queued frame, waiting for the pipe (not for the control loop)."""
        while True:
            with self._lock:
                if self._failed or self._wfd < 0:
                    return False
                self._drain()
                if not self._pending:
                    return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            select.select([], [self._wfd], [], min(left, 0.1))
            self._poll()

    def add_metadata(self, name: str, data: Mapping[str, Any] | str) -> None:
        """Queue one more metadata record (e.g. the trim captured at engage). Never blocks."""
        record = _metadata_record(data)
        if self._closing or self._failed:
            raise LogError(f"{self.path}: flight log is closed")
        self.commit()
        body = _dumps((_proc.META, str(name), record))
        with self._lock:
            self._enqueue(_pack_len(len(body)) + body, 0)
            self._drain()

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Block until everything queued so far is in a closed chunk and flushed to the file.

        Not for the control loop (it waits for the disk); the periodic flush needs no call.
        Returns False on time-out or when the writer has failed.
        """
        if self._closing or self._failed:
            return False
        self.commit()
        deadline = time.monotonic() + timeout_s
        with self._lock:
            self._flush_token += 1
            token = self._flush_token
            body = _dumps((_proc.FLUSH, token))
            self._enqueue(_pack_len(len(body)) + body, 0)
            self._drain()
        if not self._push(deadline):
            return False
        return self._wait_status(lambda: self._child["flush_token"] >= token, deadline)

    def _wait_status(self, cond: Any, deadline: float) -> bool:
        while True:
            eof = self._poll()
            if cond():
                return not self._failed
            if eof or self._failed or self._sfd < 0:
                return False
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            select.select([self._sfd], [], [], left)

    # ------------------------------------------------------------------ writer process

    def _poll(self) -> bool:
        """Read the writer's status reports (non-blocking). True at end of file."""
        if not self._poll_lock.acquire(blocking=False):
            return self._sfd < 0  # another thread is reading them right now
        try:
            return self._poll_locked()
        finally:
            self._poll_lock.release()

    def _poll_locked(self) -> bool:
        fd = self._sfd
        if fd < 0:
            return True
        buf = self._status_buf
        eof = False
        try:
            while chunk := os.read(fd, 65536):
                buf += chunk
            eof = True
        except BlockingIOError:
            pass
        except OSError:
            eof = True
        pos, n = 0, len(buf)
        last = None
        while n - pos >= 4:
            (size,) = _HDR.unpack_from(buf, pos)
            if n - pos - 4 < size:
                break
            last = buf[pos + 4:pos + 4 + size]
            pos += 4 + size
        if pos:
            del buf[:pos]
        if last is not None:
            self._child = marshal.loads(last)
            self._reports += 1
            if self._child["error"] and not self._failed:
                self._fail(f"flight-log writer failed: {self._child['error']}")
            elif self._child["done"] and not self._closing and not self._failed:
                self._fail("flight-log writer process ended before finish()")
        if eof:
            os.close(fd)
            self._sfd = -1
            if not self._child["done"] and not self._failed:
                self._fail(f"flight-log writer process (pid {self._proc.pid}) "
                           f"{_describe_exit(self._proc.poll())}")
        return eof

    def _fail(self, error: str) -> None:
        self._error = self._error or error
        self._failed = True
        self._collect = False
        self._pending.clear()
        self._pending_msgs = 0

    def _writer_gone(self) -> None:
        """``os.write`` said EPIPE: take the writer's last report, record the failure."""
        self._poll()
        if not self._failed:
            self._fail(f"flight-log writer process (pid {self._proc.pid}) "
                       f"{_describe_exit(self._proc.poll())}")

    # ------------------------------------------------------------------ lifecycle

    def finish(self, timeout_s: float = 30.0) -> FlightLogStats:
        """Send what is queued, let the writer process write the MCAP summary and footer and
        close the file; wait for it to exit. Idempotent.

        Returns the final stats. Does not raise for a writer failure: check ``stats.error``
        (the daemon reports it). A drain that takes longer than ``timeout_s`` sets ``error``;
        the writer process, which has seen the end of its input, completes the file on its own.
        """
        with self._finish_lock:
            if self._stats is not None:
                return self._stats
            self.commit()
            self._closing = True
            self._collect = False
            deadline = time.monotonic() + timeout_s
            if not self._failed:
                self._push(deadline)
            with self._lock:
                if self._wfd >= 0:
                    os.close(self._wfd)  # end of file: the writer finishes the file and exits
                    self._wfd = -1
            if not self._failed:
                self._wait_status(lambda: self._child["done"], deadline)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._proc.wait(max(0.0, deadline - time.monotonic()) if not self._failed else 1.0)
            self._poll()
            if not self._child["done"] and not self._failed:
                self._fail(f"writer did not finish within {timeout_s} s")
            if self._sfd >= 0 and self._proc.returncode is not None:
                os.close(self._sfd)
                self._sfd = -1
            self._stats = self.stats()
            return self._stats

    close = finish

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish()

    def __del__(self) -> None:
        # a FlightLog dropped without finish(): the writer sees end of file and completes it
        for fd in (getattr(self, "_wfd", -1), getattr(self, "_sfd", -1)):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)

    @property
    def finished(self) -> bool:
        return self._stats is not None

    @property
    def error(self) -> str | None:
        """Fatal writer error (the log stopped being written), or None."""
        if self._error is None and self._stats is None:
            self._poll()
        return self._error

    def stats(self) -> FlightLogStats:
        """Current counters (cheap: one non-blocking read of the writer's reports; safe to call
        from the control loop)."""
        if self._stats is None:
            if self._pending:
                with self._lock:
                    self._drain()
            self._poll()
        c = self._child
        written, child_bad = c["written"], c["encode_errors"]
        in_flight = max(0, self._accepted - written - child_bad)
        lost = in_flight if self._failed else 0
        return FlightLogStats(
            messages_written=written,
            messages_dropped=self._dropped + child_bad + lost,
            messages_queued=0 if self._failed else in_flight,
            queue_high_water=self._high_water,
            bytes_written=c["bytes"],
            flushes=c["flushes"],
            encode_errors=self._encode_errors + child_bad,
            written_by_topic=dict(c["by_topic"]),
            error=self._error,
        )


def _mcap_version() -> str:
    try:
        from importlib.metadata import version

        return version("mcap")
    except Exception:  # noqa: BLE001  # pragma: no cover
        return ""
