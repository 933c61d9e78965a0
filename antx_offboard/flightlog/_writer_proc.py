"""The flight-log writer process: ``python -m antx_offboard.flightlog._writer_proc DATA STATUS FILE``.

Started by ``FlightLog`` (``writer.py``), never by hand. It owns the MCAP file: it reads framed
records from the ``DATA`` pipe (the daemon's side only serialises each message, or each
tick's batch of them, with ``pickle`` and hands it over), JSON-encodes them, builds the MCAP
records (``_McapWriter``: ``mcap.writer.Writer``'s bytes, cheaper per message), compresses the
chunks (zstd level ``_ZSTD_LEVEL``) and, at least every ``flush_interval_s``, closes the chunk
and flushes the file. It reports its counters on the ``STATUS`` pipe (after every flush, on a
flush request and at the end). After a busy read it rests (``_BATCH_S``, ``_Proc.rest``) so that
one wake-up takes many ticks; it runs ``_NICE`` steps nicer than the daemon
(``_lower_priority``).

Lifetime: end of file on ``DATA`` (the daemon called ``finish()``, or died, even by ``SIGKILL``)
-> process what was read, write the MCAP summary and footer, close the file, report, exit 0. The
daemon's parent pid changing is taken as the same end (a descendant that inherited the pipe's
write end must not keep us alive). ``SIGINT`` is ignored (the daemon's own SIGINT handling calls
``finish()``); ``SIGTERM`` ends the log like end of file. ``SIGXFSZ`` is ignored so a file-size
limit is an ``OSError`` (reported as the log's error), not a silent death. A fatal error (disk
full, ...) is reported on ``STATUS`` and the process exits 1; the daemon then sees a broken pipe.

Frames (both pipes): ``<u32 length little endian><body>``, ``pickle`` bodies on ``DATA``
(builtin types; numpy scalars and enums are rebuilt here and JSON-encoded as before), ``marshal``
dicts on ``STATUS``. Data bodies:
``(topic_index >= 0, sequence, log_time_ns, publish_time_ns, message)`` for messages, a
``list`` of those for a batch (``FlightLog.commit()``: one control tick), ``(-1, name,
record)`` metadata, ``(-2, token)`` flush request. The first frame is the start record:
``{"chunk_size", "compression", "library", "metadata", "topics", "flush_interval_s"}``.

Encoding: orjson, with the standard library's ``json`` for what orjson refuses; the stored
values are the ones ``json`` gives (shortest round-trip floats, NaN/Inf as null, numpy via
``item``/``tolist``, plain enums by name: ``_Unpickler``). Raw MAVLink bytes become
``schemas.raw_message``'s dict (``_raw_message``, without importing pymavlink here), encoded
directly (``_raw_json``: the same bytes).
"""

from __future__ import annotations

import base64
import binascii
import contextlib
import fcntl
import io
import json
import marshal
import math
import os
import pickle
import select
import signal
import struct
import sys
import time
import zlib
from collections.abc import Mapping
from enum import Enum
from typing import Any, Self

_HDR = struct.Struct("<I")
_READ = 1 << 20
_BATCH_S = 0.1  # after a busy read, let the pipe fill up to this long: <= 10 wake-ups/s. A
# wake-up costs this process a few hundred us of CPU in real time (cold caches): a 250 Hz flight
# cost it ~130 us of CPU per tick at 50 wake-ups/s, ~105 at 20/s, ~85 at 10/s (and at 2 ms, one
# wake-up per tick, ~90 us more than at 50/s)
_FILL = 0.25  # ... but no longer than it takes the daemon to fill this fraction of the pipe
_STATUS_TIMEOUT_S = 5.0
_PULL_EVERY = 256  # frames processed between two reads of the pipe while busy
_BACKLOG_BYTES = 256 << 20  # read-ahead bound in this process

_NICE = 10  # niceness this process adds to the daemon's (_lower_priority)
_ZSTD_LEVEL = 1  # zstd level of the chunks. mcap.writer.Writer's (zstandard.compress) is 3; on
# this flight log's chunks level 1 costs 40 % less CPU (3.0 against 4.9 ns per byte) and makes
# them 4 % smaller (3.31 against 3.18 x): the JSON and base64 of a tick repeat at short range

META = -1
FLUSH = -2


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


def _encode_json(msg: Any) -> bytes:
    """``msg`` as compact JSON with the standard library (non-finite floats as null)."""
    try:
        return _json_encode(msg).encode()
    except ValueError:  # NaN / Inf somewhere
        return _json_encode(_finite(msg)).encode()


try:
    import orjson as _orjson
except ImportError:  # pragma: no cover - declared dependency; the standard library then
    _orjson = None

if _orjson is not None:
    _orjson_dumps = _orjson.dumps
    _ORJSON_OPTS = _orjson.OPT_NON_STR_KEYS

    def _encode(msg: Any) -> bytes:
        """``msg`` as compact JSON: orjson (~10x faster than ``json`` for our flat float dicts;
        the same values: shortest round-trip floats, non-finite floats as null, numpy and sets
        through ``_json_default``), the standard library for what orjson refuses (integers
        beyond 64 bit, lone surrogates, deep nesting), so the same messages encode as before."""
        try:
            return _orjson_dumps(msg, default=_json_default, option=_ORJSON_OPTS)
        except TypeError:  # orjson.JSONEncodeError is a TypeError
            return _encode_json(msg)
else:  # pragma: no cover
    _encode = _encode_json


_b64encode = base64.b64encode


def _msgids(data: bytes) -> list[int]:
    """The message ids of the MAVLink frames in ``data``, read off the frame headers the way
    ``link.framing.iter_frames(data, check=False)`` walks them (garbage skipped up to a magic
    byte, a truncated frame ends the walk). Written by hand: the walker in ``link.framing``
    builds a ``Frame`` per frame, and importing it costs the writer 0.2 s of pymavlink."""
    ids = []
    n = len(data)
    i = 0
    while i < n:
        b = data[i]
        if b == 0xFD:
            if i + 3 > n:
                break
            size = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
            if i + size > n:
                break
            ids.append(data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16)
        elif b == 0xFE:
            if i + 3 > n:
                break
            size = 8 + data[i + 1]
            if i + size > n:
                break
            ids.append(data[i + 5])
        else:
            j = data.find(b"\xfd", i + 1)
            k = data.find(b"\xfe", i + 1)
            i = (min(j, k) if j >= 0 and k >= 0 else max(j, k)) if j >= 0 or k >= 0 else n
            continue
        i += size
    return ids


def _raw_message(data: bytes) -> dict[str, Any]:
    """``schemas.raw_message(data)``, the same dict, without importing ``link`` (and pymavlink)
    here and ~4x cheaper (``_msgids``)."""
    return {"data_b64": _b64encode(data).decode("ascii"), "len": len(data), "msgids": _msgids(data)}


_b2a = binascii.b2a_base64


def _raw_json(data: bytes) -> bytes:
    """``_encode(_raw_message(data))`` without the dict and the encoder: the compact JSON of a
    dict of one base64 string (nothing in it to escape) and integers, built directly (the
    writer's second most frequent message; tests compare it with orjson and json)."""
    ids = _msgids(data)
    return b"".join((b'{"data_b64":"', _b2a(data, newline=False), b'","len":',
                     str(len(data)).encode(), b',"msgids":[',
                     ",".join(map(str, ids)).encode(), b"]}"))


def _enum_name(cls: type) -> Any:
    def name(*args: Any) -> Any:
        return cls(*args).name
    return name


class _Unknown:
    """An object of a class this process cannot import (e.g. one of the daemon's ``__main__``):
    it unpickles as this and fails to encode, so only its message is lost (counted), not the
    rest of the batch it came in."""

    def __new__(cls, *args: Any, **kwargs: Any) -> Self:
        return object.__new__(cls)

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __setstate__(self, state: Any) -> None:
        pass


class _Unpickler(pickle.Unpickler):
    """Plain ``Enum`` members come back as their names: what ``_json_default`` encodes them
    as (orjson would encode their values); ``str`` / ``int`` enums stay (both encoders give the
    value, as ``json`` always did). Classes that cannot be imported here: ``_Unknown``."""

    def find_class(self, module: str, name: str) -> Any:
        try:
            obj = super().find_class(module, name)
        except (ImportError, AttributeError):
            return _Unknown
        if isinstance(obj, type) and issubclass(obj, Enum) and not issubclass(obj, (str, int, float)):
            return _enum_name(obj)
        return obj


def _loads(frame: bytes) -> Any:
    return _Unpickler(io.BytesIO(frame)).load()


_MSG_HDR = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish
_OP_MESSAGE = 0x05
_OP_MESSAGE_INDEX = 0x07
_MAGIC = b"\x89MCAP0\r\n"


class _McapWriter:
    """``mcap.writer.Writer`` (1.6) with its default options (chunked, every index, statistics,
    summary offsets, CRCs of the chunks and the summary), writing the same bytes: the same
    records in the same order, the same chunk boundaries (``count > chunk_size`` after a
    message) and the same compressed chunks (``zstandard.compress`` = a level 3 compressor;
    tests compare the two files byte for byte).

    Hand-written, because the library's per-message path (a ``Message`` dataclass, a
    ``MessageIndex`` entry, a dozen ``struct.pack`` / ``BytesIO`` calls and the statistics,
    per message) was half of this process's CPU: here a message is one ``struct.pack`` and two
    ``bytearray`` appends, its message-index entry two list appends, and the statistics and the
    chunk's time range are taken from the message indexes when the chunk is closed. The rare
    records (header, metadata, schema, channel, chunk, chunk index, statistics, summary,
    footer) are the library's ``mcap.records`` serialised by its ``RecordBuilder``; only the
    message and message-index records are packed here (MCAP spec: opcodes 0x05 and 0x07)."""

    def __init__(self, stream: Any, chunk_size: int, compression: str, level: int = 3) -> None:
        from mcap import records
        from mcap.data_stream import RecordBuilder

        self._r = records
        self._rb = RecordBuilder
        self._stream = stream
        self.chunk_size = chunk_size
        if compression == "ZSTD":
            import zstandard

            self._compress: Any = zstandard.ZstdCompressor(level=level).compress
            self._compression = "zstd"
        elif compression == "LZ4":
            import lz4.frame  # type: ignore[import-not-found]

            self._compress = lz4.frame.compress
            self._compression = "lz4"
        elif compression == "NONE":
            self._compress = None
            self._compression = ""
        else:
            raise ValueError(f"unknown MCAP compression {compression!r}")
        self.chunk = bytearray()  # the open chunk's records (uncompressed)
        self.index: dict[int, list[int]] = {}  # channel id -> [log_time, offset, ...] of this chunk
        self.order: list[int] = []  # channel ids in the order of their first message in this chunk
        self._schemas: list[Any] = []
        self._channels: list[Any] = []
        self._metadata_indexes: list[Any] = []
        self._chunk_indexes: list[Any] = []
        self._counts: dict[int, int] = {}  # channel id -> messages (statistics)
        self._message_count = 0
        self._start = self._end = 0
        self._metadata_count = 0

    def _write(self, record: Any) -> None:
        rb = self._rb()
        record.write(rb)
        self._stream.write(rb.end())

    @staticmethod
    def _bytes(record: Any) -> bytes:
        from mcap.data_stream import RecordBuilder

        rb = RecordBuilder()
        record.write(rb)
        return rb.end()

    def start(self, profile: str, library: str) -> None:
        self._stream.write(_MAGIC)
        self._write(self._r.Header(profile, library))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset = self._stream.tell()
        record = self._bytes(self._r.Metadata(name=name, metadata=data))
        self._metadata_count += 1
        self._metadata_indexes.append(self._r.MetadataIndex(offset=offset, length=len(record),
                                                            name=name))
        self._stream.write(record)

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = self._r.Schema(id=len(self._schemas) + 1, data=data, encoding=encoding,
                                name=name)
        self._schemas.append(schema)
        self.chunk += self._bytes(schema)
        if len(self.chunk) > self.chunk_size:
            self.close_chunk()
        return schema.id

    def topic(self, channel_id: int) -> str:
        return self._channels[channel_id - 1].topic

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        channel = self._r.Channel(id=len(self._channels) + 1, topic=topic,
                                  message_encoding=message_encoding, schema_id=schema_id,
                                  metadata={})
        self._channels.append(channel)
        self.index[channel.id] = []
        self.chunk += self._bytes(channel)
        if len(self.chunk) > self.chunk_size:
            self.close_chunk()
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int) -> None:
        """One message (the loop in ``_run`` does the same inline)."""
        chunk = self.chunk
        ix = self.index[channel_id]
        if not ix:
            self.order.append(channel_id)
        ix.append(log_time)
        ix.append(len(chunk))
        chunk += _MSG_HDR.pack(_OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time,
                               publish_time)
        chunk += data
        if len(chunk) > self.chunk_size:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Compress the open chunk and write it with its message indexes (nothing without a
        message: its schema / channel records stay for the next chunk, as in ``Writer``)."""
        order = self.order
        if not order:
            return
        r = self._r
        index = self.index
        data = bytes(self.chunk)
        start = min(min(index[c][0::2]) for c in order)
        end = max(0, max(max(index[c][0::2]) for c in order))
        compressed = self._compress(data) if self._compress is not None else data
        chunk = r.Chunk(compression=self._compression, data=compressed, message_start_time=start,
                        message_end_time=end, uncompressed_crc=zlib.crc32(data),
                        uncompressed_size=len(data))
        stream = self._stream
        chunk_offset = stream.tell()
        record = self._bytes(chunk)
        stream.write(record)
        index_start = chunk_offset + len(record)
        offsets = {}
        parts = []
        pos = 0
        for c in order:
            entries = index[c]
            m = len(entries)
            offsets[c] = index_start + pos
            part = struct.pack(f"<BQHI{m}Q", _OP_MESSAGE_INDEX, 6 + 8 * m, c, 8 * m, *entries)
            parts.append(part)
            pos += len(part)
        stream.write(b"".join(parts))
        self._chunk_indexes.append(r.ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
            chunk_length=len(record), message_index_offsets=offsets, message_index_length=pos,
            compression=self._compression, compressed_size=len(compressed),
            uncompressed_size=len(data)))
        # the statistics, once the chunk is written (a failed write does not count its
        # messages twice in message_counts())
        n = 0
        counts = self._counts
        for c in order:
            k = len(index[c]) // 2
            counts[c] = counts.get(c, 0) + k
            n += k
        self._start = start if self._message_count == 0 else min(self._start, start)
        self._end = max(self._end, end)
        self._message_count += n
        self.chunk = bytearray()
        for c in order:
            index[c] = []
        order.clear()

    def message_counts(self) -> dict[int, int]:
        """Messages added per channel id, in channel id order (the open chunk's too)."""
        counts, index = self._counts, self.index
        return {c.id: counts.get(c.id, 0) + len(index[c.id]) // 2 for c in self._channels}

    def flush(self) -> None:
        self.close_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """Data end, summary (schemas, channels, statistics, chunk / attachment / metadata
        indexes), summary offsets, footer, magic: ``Writer.finish()``'s records."""
        from mcap.data_stream import RecordBuilder
        from mcap.opcode import Opcode

        r = self._r
        self.close_chunk()
        stream = self._stream
        self._write(r.DataEnd(0))
        summary_start = stream.tell()
        sb = RecordBuilder()
        offsets = []

        def group(opcode: int, items: list[Any]) -> None:
            start = sb.count
            for item in items:
                item.write(sb)
            offsets.append(r.SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                           group_length=sb.count - start))

        stats = r.Statistics(
            attachment_count=0, channel_count=len(self._channels),
            channel_message_counts=dict(self._counts), chunk_count=len(self._chunk_indexes),
            message_count=self._message_count, metadata_count=self._metadata_count,
            message_start_time=self._start, message_end_time=self._end,
            schema_count=len(self._schemas))
        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = summary_start + sb.count
        for item in offsets:
            item.write(sb)
        summary = sb.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20,
                                     0 if not summary else summary_start, offset_start), crc)
        stream.write(summary)
        self._write(r.Footer(summary_start=0 if not summary else summary_start,
                             summary_offset_start=offset_start, summary_crc=crc))
        stream.write(_MAGIC)


class _Proc:
    def __init__(self, data_fd: int, status_fd: int, file_fd: int) -> None:
        self.data_fd = data_fd
        self.status_fd = status_fd
        self.file = os.fdopen(file_fd, "wb")
        self.buf = bytearray()
        self.eof = False
        self.stop = False
        self.encode_errors = 0
        self.writer: _McapWriter | None = None
        self.flushes = 0
        self.bytes = 0
        self.flush_token = 0
        self.error: str | None = None
        self.ppid = os.getppid()
        os.set_blocking(data_fd, False)
        self.got = 0  # bytes of the last read of the pipe
        self.got_over = 1.0  # seconds between that read and the one before
        self.last_read = time.monotonic()
        try:
            self.pipe_size = fcntl.fcntl(data_fd, fcntl.F_GETPIPE_SZ)
        except (OSError, AttributeError):  # pragma: no cover - not Linux
            self.pipe_size = 1 << 16
        # a hang-up on the pipe (the daemon closed it or died) ends a rest(); its data does not
        self.hangup = select.poll()
        self.hangup.register(data_fd, 0)  # POLLHUP is always reported, POLLIN not asked for

    # ------------------------------------------------------------------ pipes

    def read_frames(self, block_s: float) -> list[bytes]:
        """Wait up to ``block_s`` for data, read what is there, return the complete frames."""
        if not self.eof:
            try:
                ready, _, _ = select.select([self.data_fd], [], [], block_s)
            except InterruptedError:  # pragma: no cover - PEP 475 retries
                ready = []
            if ready:
                chunk = os.read(self.data_fd, _READ)
                if chunk:
                    self.buf += chunk
                    now = time.monotonic()
                    self.got, self.got_over, self.last_read = len(chunk), now - self.last_read, now
                else:
                    self.eof = True
        if not self.eof and (self.stop or os.getppid() != self.ppid):
            self.eof = True  # SIGTERM, or the daemon is gone: take what is readable, then end
            self.drain()
        out = []
        buf = self.buf
        pos = 0
        n = len(buf)
        while n - pos >= 4:
            (size,) = _HDR.unpack_from(buf, pos)
            if n - pos - 4 < size:
                break
            out.append(bytes(buf[pos + 4:pos + 4 + size]))
            pos += 4 + size
        if pos:
            del buf[:pos]
        return out

    def rest(self, next_flush: float) -> None:
        """After a busy read, let the pipe fill (one read for many frames): ``_BATCH_S``, less
        when the daemon fills ``_FILL`` of the pipe sooner at the rate of the last read, never
        past the next periodic flush; at once when the daemon closes the pipe or dies."""
        now = time.monotonic()
        pause = min(_BATCH_S, next_flush - now)
        if self.got:
            pause = min(pause, _FILL * self.pipe_size * self.got_over / self.got)
        if pause > 0.0:
            with contextlib.suppress(InterruptedError):  # pragma: no cover - PEP 475 retries
                self.hangup.poll(pause * 1000.0)

    def drain(self) -> None:
        os.set_blocking(self.data_fd, False)
        with contextlib.suppress(BlockingIOError, OSError):
            while chunk := os.read(self.data_fd, _READ):
                self.buf += chunk

    def pull(self) -> None:
        """Move what the pipe holds into this process (non-blocking) while busy, so the daemon
        finds room in the pipe even when a burst outruns the encoder."""
        if self.eof:
            return
        try:
            while len(self.buf) < _BACKLOG_BYTES:
                chunk = os.read(self.data_fd, _READ)
                if not chunk:
                    self.eof = True
                    return
                self.buf += chunk
        except BlockingIOError:
            pass

    def status(self, done: bool = False, wait: bool = False) -> None:
        w = self.writer
        # messages per topic: a channel per topic, registered by its first message
        counts = {} if w is None else {w.topic(c): n for c, n in w.message_counts().items()}
        body = marshal.dumps({
            "written": sum(counts.values()), "encode_errors": self.encode_errors,
            "by_topic": counts, "flushes": self.flushes, "bytes": self.bytes,
            "flush_token": self.flush_token, "error": self.error, "done": done})
        frame = _HDR.pack(len(body)) + body
        deadline = time.monotonic() + _STATUS_TIMEOUT_S
        while frame:
            try:
                n = os.write(self.status_fd, frame)
            except BlockingIOError:
                n = 0
            except OSError:  # the daemon is gone: nobody to tell
                return
            frame = frame[n:]
            if frame:
                left = deadline - time.monotonic()
                if (not wait and n == 0) or left <= 0:
                    return  # a snapshot; the next one says the same and more
                select.select([], [self.status_fd], [], left)


def _run(proc: _Proc) -> int:
    frames: list[bytes] = []
    while not frames:
        frames = proc.read_frames(1.0)
        if proc.eof and not frames:
            return 1  # the daemon went away before starting
    start = pickle.loads(frames.pop(0))
    writer = _McapWriter(proc.file, int(start["chunk_size"]), start["compression"],
                         int(start.get("zstd_level", _ZSTD_LEVEL)))
    proc.writer = writer
    writer.start(profile="", library=start["library"])
    for name, record in start["metadata"].items():
        writer.add_metadata(name, record)
    topics: list[tuple[str, str, bytes]] = start["topics"]
    schema_enc, message_enc = start["schema_encoding"], start["message_encoding"]
    interval = float(start["flush_interval_s"])
    cids = [0] * len(topics)  # topic index -> channel id (0: not registered yet)
    schema_ids: dict[tuple[str, bytes], int] = {}

    def channel(tid: int) -> int:
        topic, name, data = topics[tid]
        sid = schema_ids.get((name, data))
        if sid is None:
            sid = schema_ids[(name, data)] = writer.register_schema(
                name=name, encoding=schema_enc, data=data)
        cid = cids[tid] = writer.register_channel(
            topic=topic, message_encoding=message_enc, schema_id=sid)
        return cid

    def flush() -> None:  # close the chunk (+ its message indexes), flush the stream
        writer.flush()
        proc.bytes = proc.file.tell()
        proc.flushes += 1

    proc.file.flush()
    proc.bytes = proc.file.tell()
    proc.status()  # ready
    next_flush = time.monotonic() + interval
    loads = _loads
    encode = _encode
    raw = _raw_json
    pack = _MSG_HDR.pack
    index, order = writer.index, writer.order
    chunk_size = writer.chunk_size
    close_chunk = writer.close_chunk

    def add_one(tid: int, seq: int, log_time: int, publish_time: int, msg: Any) -> None:
        # the batch loop below, for one message
        try:
            data = raw(msg) if type(msg) is bytes else encode(msg)
        except (TypeError, ValueError, RecursionError):
            proc.encode_errors += 1
            return
        writer.add_message(cids[tid] or channel(tid), log_time, data, publish_time,
                           seq & 0xFFFFFFFF)

    while True:
        for k, frame in enumerate(frames, 1):
            if k % _PULL_EVERY == 0:
                proc.pull()
            try:
                item = loads(frame)
            except Exception:  # noqa: BLE001 - a class this process cannot import
                proc.encode_errors += 1
                continue
            if type(item) is list:  # a batch: (tid, seq, log_time, publish_time, msg) each
                # _McapWriter.add_message inline: this loop is most of the process's CPU
                chunk = writer.chunk
                for tid, seq, log_time, publish_time, msg in item:
                    try:
                        data = raw(msg) if type(msg) is bytes else encode(msg)
                    except (TypeError, ValueError, RecursionError):
                        proc.encode_errors += 1
                        continue
                    cid = cids[tid]
                    if not cid:
                        cid = channel(tid)
                        chunk = writer.chunk
                    hdr = pack(5, 22 + len(data), cid, seq & 0xFFFFFFFF, log_time, publish_time)
                    ix = index[cid]
                    if not ix:
                        order.append(cid)
                    ix.append(log_time)
                    ix.append(len(chunk))
                    chunk += hdr
                    chunk += data
                    if len(chunk) > chunk_size:
                        close_chunk()
                        chunk = writer.chunk
                continue
            tid = item[0]
            if tid < 0:
                if tid == META:
                    writer.add_metadata(item[1], item[2])
                elif tid == FLUSH:
                    flush()
                    proc.flush_token = item[1]
                    proc.status(wait=True)
                    next_flush = time.monotonic() + interval
                continue
            add_one(*item)
        now = time.monotonic()
        if now >= next_flush:
            flush()
            proc.status()
            next_flush = now + interval
        if proc.eof:
            frames = proc.read_frames(0.0)
            if not frames:
                break
            continue
        if frames:
            proc.rest(next_flush)  # we were busy: let the pipe fill, one read for many
        frames = proc.read_frames(max(0.0, min(0.25, next_flush - time.monotonic())))
    writer.finish()
    proc.file.flush()
    proc.bytes = proc.file.tell()
    proc.file.close()
    return 0


def _lower_priority() -> None:
    """Run below the control loop: ``_NICE`` steps nicer than the daemon, and under the normal
    time-sharing policy even when the daemon runs real-time (a child inherits ``SCHED_FIFO`` /
    ``SCHED_RR``, where niceness means nothing and the writer would compete with the loop).

    Why nice and not ``SCHED_IDLE``: an idle-class task runs only when a core has nothing else
    to do, so on a companion computer whose camera or planner keeps the cores busy the writer
    would starve, the pipe fill and the log drop records. At nice 10 it still gets ~10 % of a
    core against each busy nice-0 task (CFS weight 110 against 1024), and a waking control loop
    preempts it at once."""
    with contextlib.suppress(OSError, AttributeError):
        if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    with contextlib.suppress(OSError):
        os.nice(_NICE)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    _lower_priority()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    data_fd, status_fd, file_fd = (int(a) for a in args[:3])
    proc = _Proc(data_fd, status_fd, file_fd)

    def on_term(_sig: int, _frame: Any) -> None:
        proc.stop = True

    signal.signal(signal.SIGTERM, on_term)
    os.set_blocking(status_fd, False)
    try:
        rc = _run(proc)
    except BaseException as exc:  # noqa: BLE001 - disk full, I/O error: report, exit
        proc.error = f"{type(exc).__name__}: {exc}"
        with contextlib.suppress(OSError):
            proc.file.close()
        proc.status(done=True, wait=True)
        return 1
    proc.status(done=True, wait=True)
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
