"""Read flight logs (any MCAP with JSON channels), robust to files cut short by a kill.

A missing, empty or non-MCAP file is a one-line ``LogError``. A *complete* file (footer, closing
magic and a summary with chunk indexes) is opened with mcap's own ``SeekingReader``: header,
schemas, channels, statistics, metadata and the chunk list come from its summary, and
:meth:`FlightLogReader.iter_messages` is mcap's ``iter_messages`` (file order). A file that ends
early (no footer: the writer was killed, or it was cut at an arbitrary byte), or whose summary
mcap cannot read, is opened as *truncated* by the hand-written walker below, which mcap does not
offer: it walks the top-level records once, sequentially, checking that every record fits in the
file, and everything before the cut is readable.

Written by hand on every file, because mcap parses each record into an object: the walk over the
*records inside a chunk* behind the bulk paths (``iter_batches`` for tables, the per-channel
count ``scan``, ``last_message``). On a 60 s synthetic flight (109 327 messages, 6.5 MB) mcap's
``iter_messages`` takes 1.84 s, this walk 0.26 s (``iter_batches``). tests/test_flightlog_reader.py
checks that both give the same messages, on complete and on truncated files.

    with open_log("logs/20261213T121500Z_long_sweep.mcap") as log:
        log.truncated, log.metadata["version"], log.topics
        for m in log.iter_messages(["/vehicle/attitude"]):
            m.topic, m.log_time_ns, m.publish_time_ns, m.data["roll_rad"]

Times are integer nanoseconds as stored (``log_time`` = receive time, ``publish_time`` = vehicle
time).
"""

from __future__ import annotations

import io
import json
import mmap
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, Self

import orjson
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Header, Metadata, Schema, Statistics

from ..errors import LogError

__all__ = ["ChannelInfo", "FlightLogReader", "LogMessage", "MessageBatch", "open_log"]

MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_STATISTICS, _OP_METADATA, _OP_DATA_END = 0x0B, 0x0C, 0x0F
_MSG_HDR = struct.Struct("<QHIQQ")  # record length, channel id, sequence, log time, publish time
_U64 = struct.Struct("<Q")


class LogMessage(NamedTuple):
    """One message: ``data`` is the decoded JSON (a dict) or the raw bytes (``decode=False``)."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: Any


class MessageBatch(NamedTuple):
    """Consecutive messages of one channel from one chunk, undecoded (fast path for tables)."""

    topic: str
    log_time_ns: list[int]
    publish_time_ns: list[int]
    sequence: list[int]
    payloads: list[bytes]


@dataclass(frozen=True)
class ChannelInfo:
    """A channel found in the log, with its message count and log-time range [ns]."""

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema: dict[str, Any] | None
    message_count: int
    first_log_time_ns: int | None
    last_log_time_ns: int | None


@dataclass
class _Chunk:
    offset: int
    start_ns: int
    end_ns: int
    uncompressed_size: int
    crc: int
    compression: str
    data_off: int
    data_len: int


class _ChunkError(Exception):
    pass


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise _ChunkError(f"unsupported chunk compression {compression!r}")


def _parse(cls: Any, buf: Any, start: int, end: int) -> Any:
    return cls.read(ReadDataStream(io.BytesIO(bytes(buf[start:end]))))


class FlightLogReader:
    """An opened flight log. Use ``open_log``; a context manager (closes the file).

    Attributes set at open (cheap: no decompression):

    - ``path``, ``size_bytes``
    - ``complete``: footer and closing magic present (the writer finished);
      ``truncated`` = not complete
    - ``valid_bytes``: bytes of complete records from the start (== size when complete)
    - ``header_library``, ``header_profile``
    - ``metadata``: ``name -> dict[str, str]`` (a later record of the same name wins)
    - ``start_time_ns`` / ``end_time_ns``: log-time range of the readable messages, from the
      chunk headers (None when there are none)
    - ``corrupt``: a description when the walk stopped at a malformed record rather than at the
      end of the file
    - ``opened_by``: ``"mcap"`` (a complete file, mcap's reader) or ``"walker"``
    """

    def __init__(self, path: str | os.PathLike[str], *, use_mcap: bool = True) -> None:
        """``use_mcap=False``: open with the hand-written walker even a complete file (tests)."""
        self.path = Path(path)
        p = self.path
        try:
            self._fh = open(p, "rb")  # noqa: SIM115 - kept open (mmap) until close()
        except FileNotFoundError:
            raise LogError(f"{p}: no such flight log") from None
        except IsADirectoryError:
            raise LogError(f"{p}: is a directory, expected an .mcap flight log") from None
        except OSError as exc:
            raise LogError(f"{p}: cannot read flight log ({exc.strerror})") from None
        try:
            self.size_bytes = os.fstat(self._fh.fileno()).st_size
            if self.size_bytes == 0:
                raise LogError(f"{p}: empty file, not an MCAP flight log")
            self._buf: Any = mmap.mmap(self._fh.fileno(), 0, access=mmap.ACCESS_READ)
        except LogError:
            self._fh.close()
            raise
        except (OSError, ValueError) as exc:
            self._fh.close()
            raise LogError(f"{p}: cannot read flight log ({exc})") from None

        self.complete = False
        self.valid_bytes = 0
        self.corrupt: str | None = None
        self.header_library = ""
        self.header_profile = ""
        self.metadata: dict[str, dict[str, str]] = {}
        self.statistics: Statistics | None = None
        self.data_end = False
        self.start_time_ns: int | None = None
        self.end_time_ns: int | None = None
        self.corrupt_chunks = 0
        self.bad_messages = 0
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._items: list[_Chunk | tuple[int, int]] = []  # chunks and top-level message records
        self._scan: dict[int, list[Any]] | None = None
        self._mcap: SeekingReader | None = None
        self.opened_by = "walker"
        try:
            if use_mcap and self._open_with_mcap():
                self.opened_by = "mcap"
            else:
                self._walk()
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------ opening

    @property
    def truncated(self) -> bool:
        return not self.complete

    @property
    def last_log_time_ns(self) -> int | None:
        """Log time of the last readable message (for a truncated file: up to when it holds
        data)."""
        return self.end_time_ns

    def _open_with_mcap(self) -> bool:
        """A complete file with a chunk index: its structure from mcap's summary. False (the
        walker takes over) for anything else."""
        buf, size = self._buf, self.size_bytes
        if size < 2 * len(MAGIC) or bytes(buf[:8]) != MAGIC or bytes(buf[size - 8:]) != MAGIC:
            return False
        try:
            self._fh.seek(0)
            reader = SeekingReader(self._fh, validate_crcs=True)
            header = reader.get_header()
            summary = reader.get_summary()
            if summary is None or not summary.chunk_indexes:
                return False  # no index to seek by (or unchunked messages): walk the records
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            chunks = []
            for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
                start = ci.chunk_start_offset + 9  # opcode, record length
                (crc,) = struct.unpack_from("<I", buf, start + 24)
                data_off = start + 40 + len(ci.compression.encode())
                if data_off + ci.compressed_size > size:
                    return False
                chunks.append(_Chunk(ci.chunk_start_offset, ci.message_start_time,
                                     ci.message_end_time, ci.uncompressed_size, crc,
                                     ci.compression, data_off, ci.compressed_size))
        except (McapError, OSError, ValueError, KeyError, EOFError, struct.error):
            return False
        self._mcap = reader
        self.header_profile, self.header_library = header.profile, header.library
        self._schemas = dict(summary.schemas)
        self._channels = dict(summary.channels)
        self.statistics = summary.statistics
        self.metadata = metadata
        self._items = list(chunks)
        self.complete = self.data_end = True
        self.valid_bytes = size
        if chunks:
            self.start_time_ns = min(c.start_ns for c in chunks)
            self.end_time_ns = max(c.end_ns for c in chunks)
        return True

    def _walk(self) -> None:
        buf, size, p = self._buf, self.size_bytes, self.path
        head = bytes(buf[:8])
        if head != MAGIC:
            if size < 8 and MAGIC.startswith(head):
                self.valid_bytes = 0
                return  # cut inside the magic: an MCAP with nothing in it yet
            raise LogError(f"{p}: not an MCAP file (bad magic)")
        pos = 8
        self.valid_bytes = 8
        first = True
        while pos + 9 <= size:
            op = buf[pos]
            (length,) = _U64.unpack_from(buf, pos + 1)
            start, end = pos + 9, pos + 9 + length
            if end > size:
                break  # record cut by the end of the file
            if op == 0 or (first and op != _OP_HEADER):
                if first:
                    raise LogError(f"{p}: not an MCAP file (no header record)")
                self.corrupt = f"invalid record opcode 0x{op:02x} at byte {pos}"
                break
            try:
                if self._record(op, start, end, pos):
                    self.complete = bytes(buf[end:end + 8]) == MAGIC
                    self.valid_bytes = end + (8 if self.complete else 0)
                    if not self.complete and end + 8 <= size:
                        self.corrupt = f"bad closing magic at byte {end}"
                    break
            except LogError:
                raise
            except Exception as exc:  # noqa: BLE001 - malformed record: stop, keep what came before
                if first:
                    raise LogError(f"{p}: not an MCAP file ({exc})") from None
                self.corrupt = f"malformed record (opcode 0x{op:02x}) at byte {pos}: {exc}"
                break
            first = False
            pos = end
            self.valid_bytes = end
        starts = [c.start_ns for c in self._items if isinstance(c, _Chunk)]
        ends = [c.end_ns for c in self._items if isinstance(c, _Chunk)]
        for it in self._items:
            if isinstance(it, tuple):
                _, _, _, lt, _ = _MSG_HDR.unpack_from(buf, it[0] + 1)
                starts.append(lt)
                ends.append(lt)
        if starts:
            self.start_time_ns, self.end_time_ns = min(starts), max(ends)

    def _record(self, op: int, start: int, end: int, pos: int) -> bool:
        """Handle one top-level record; True at the footer."""
        buf = self._buf
        if op == _OP_CHUNK:
            t0, t1, usize, crc = struct.unpack_from("<QQQI", buf, start)
            (clen,) = struct.unpack_from("<I", buf, start + 28)
            comp = bytes(buf[start + 32:start + 32 + clen]).decode()
            (rlen,) = _U64.unpack_from(buf, start + 32 + clen)
            doff = start + 40 + clen
            if doff + rlen > end:
                raise ValueError("chunk records overrun the chunk")
            self._items.append(_Chunk(pos, t0, t1, usize, crc, comp, doff, rlen))
        elif op == _OP_MESSAGE:
            if end - start < 22:
                raise ValueError("short message record")
            if not self.data_end:
                self._items.append((pos, end))
        elif op == _OP_SCHEMA:
            s = _parse(Schema, buf, start, end)
            self._schemas.setdefault(s.id, s)
        elif op == _OP_CHANNEL:
            c = _parse(Channel, buf, start, end)
            self._channels.setdefault(c.id, c)
        elif op == _OP_METADATA:
            m = _parse(Metadata, buf, start, end)
            self.metadata[m.name] = dict(m.metadata)
        elif op == _OP_HEADER:
            h = _parse(Header, buf, start, end)
            self.header_profile, self.header_library = h.profile, h.library
        elif op == _OP_STATISTICS:
            self.statistics = _parse(Statistics, buf, start, end)
        elif op == _OP_DATA_END:
            self.data_end = True
        elif op == _OP_FOOTER:
            return True
        return False

    # ------------------------------------------------------------------ chunk walking

    def _chunk_data(self, c: _Chunk) -> bytes:
        raw = bytes(self._buf[c.data_off:c.data_off + c.data_len])
        data = _decompress(c.compression, raw, c.uncompressed_size)
        if len(data) != c.uncompressed_size:
            raise _ChunkError("chunk size mismatch")
        if c.crc and zlib.crc32(data) != c.crc:
            raise _ChunkError("chunk CRC mismatch")
        return data

    def _records(self, want: set[str] | None, reverse: bool = False
                 ) -> Iterator[tuple[str, int, int, int, Any, int, int]]:
        """Yield (topic, log, publish, seq, buffer, payload start, payload end) in file order.

        ``buffer`` is the decompressed chunk (a new object per chunk) or the file map for
        top-level (unchunked) messages."""
        channels = self._channels
        hdr = _MSG_HDR.unpack_from
        items = reversed(self._items) if reverse else self._items
        for it in items:
            if isinstance(it, tuple):  # top-level message (unchunked writer)
                pos, end = it
                _, cid, seq, lt, pt = hdr(self._buf, pos + 1)
                ch = channels.get(cid)
                if ch is None:
                    self.bad_messages += 1
                    continue
                if want is None or ch.topic in want:
                    yield ch.topic, lt, pt, seq, self._buf, pos + 31, end
                continue
            try:
                data = self._chunk_data(it)
            except Exception:  # noqa: BLE001 - corrupt chunk (bad zstd, CRC): count, skip
                self.corrupt_chunks += 1
                continue
            n = len(data)
            i = 0
            ids = None if want is None else {c for c, ch in channels.items() if ch.topic in want}
            while i + 9 <= n:
                op = data[i]
                if op == _OP_MESSAGE:
                    if i + 31 > n:
                        self.corrupt_chunks += 1
                        break
                    length, cid, seq, lt, pt = hdr(data, i + 1)
                    end = i + 9 + length
                    if end > n or length < 22:
                        self.corrupt_chunks += 1
                        break
                    if ids is not None and cid in ids:
                        yield channels[cid].topic, lt, pt, seq, data, i + 31, end
                    elif ids is None or cid not in channels:
                        ch = channels.get(cid)
                        if ch is None:
                            if not reverse:  # walking backwards, its channel may come earlier
                                self.bad_messages += 1
                        elif want is None:
                            yield ch.topic, lt, pt, seq, data, i + 31, end
                    i = end
                    continue
                end = self._inner_record(op, data, i, n, ids, want)
                if end < 0:
                    break
                i = end

    def _inner_record(self, op: int, data: bytes, i: int, n: int, ids: set[int] | None,
                      want: set[str] | None) -> int:
        """A non-message record inside a chunk (schema, channel, unknown): register it; returns
        its end, or -1 (counted corrupt) when malformed."""
        (length,) = _U64.unpack_from(data, i + 1)
        end = i + 9 + length
        if end > n:
            self.corrupt_chunks += 1
            return -1
        try:
            if op == _OP_SCHEMA:
                s = _parse(Schema, data, i + 9, end)
                self._schemas.setdefault(s.id, s)
            elif op == _OP_CHANNEL:
                c = _parse(Channel, data, i + 9, end)
                self._channels.setdefault(c.id, c)
                if ids is not None and want is not None and c.topic in want:
                    ids.add(c.id)
        except Exception:  # noqa: BLE001 - malformed record inside a chunk
            self.corrupt_chunks += 1
            return -1
        return end

    def _want(self, topics: Iterable[str] | str | None) -> set[str] | None:
        if topics is None:
            return None
        return {topics} if isinstance(topics, str) else set(topics)

    def iter_batches(self, topics: Iterable[str] | str | None = None) -> Iterator[MessageBatch]:
        """Undecoded messages grouped per chunk and channel (fast path for tables).

        Batches of one topic come in file order; messages keep their order within a batch.
        """
        want = self._want(topics)
        channels = self._channels
        hdr = _MSG_HDR.unpack_from
        top: list[tuple[int, int]] = []
        for it in self._items:
            if isinstance(it, tuple):  # top-level messages (unchunked writers): generic path
                top.append(it)
                continue
            if top:
                yield from self._toplevel_batches(top, want)
                top = []
            try:
                data = self._chunk_data(it)
            except Exception:  # noqa: BLE001 - corrupt chunk (bad zstd, CRC): count, skip
                self.corrupt_chunks += 1
                continue
            ids = None if want is None else {c for c, ch in channels.items() if ch.topic in want}
            groups: dict[int, list[tuple[int, int, int, int, int]]] = {}
            n = len(data)
            i = 0
            while i + 9 <= n:
                op = data[i]
                if op == _OP_MESSAGE:
                    if i + 31 > n:
                        self.corrupt_chunks += 1
                        break
                    length, cid, seq, lt, pt = hdr(data, i + 1)
                    end = i + 9 + length
                    if end > n or length < 22:
                        self.corrupt_chunks += 1
                        break
                    if ids is None or cid in ids:
                        g = groups.get(cid)
                        if g is None:
                            g = groups[cid] = []
                        g.append((lt, pt, seq, i + 31, end))
                    i = end
                    continue
                end = self._inner_record(op, data, i, n, ids, want)
                if end < 0:
                    break
                i = end
            for cid, g in groups.items():
                ch = channels.get(cid)
                if ch is None:
                    self.bad_messages += len(g)
                    continue
                lts, pts, seqs, starts, ends = zip(*g, strict=True)
                yield MessageBatch(ch.topic, list(lts), list(pts), list(seqs),
                                   [data[a:b] for a, b in zip(starts, ends, strict=True)])
        if top:
            yield from self._toplevel_batches(top, want)

    def _toplevel_batches(self, items: list[tuple[int, int]], want: set[str] | None
                          ) -> Iterator[MessageBatch]:
        groups: dict[str, MessageBatch] = {}
        for pos, end in items:
            _, cid, seq, lt, pt = _MSG_HDR.unpack_from(self._buf, pos + 1)
            ch = self._channels.get(cid)
            if ch is None:
                self.bad_messages += 1
                continue
            if want is not None and ch.topic not in want:
                continue
            g = groups.get(ch.topic)
            if g is None:
                g = groups[ch.topic] = MessageBatch(ch.topic, [], [], [], [])
            g.log_time_ns.append(lt)
            g.publish_time_ns.append(pt)
            g.sequence.append(seq)
            g.payloads.append(bytes(self._buf[pos + 31:end]))
        yield from groups.values()

    def iter_messages(self, topics: Iterable[str] | str | None = None, *,
                      decode: bool = True) -> Iterator[LogMessage]:
        """Messages in file order, optionally only ``topics``; JSON channels decoded to dicts.

        Complete files: read by mcap's ``iter_messages`` (a chunk mcap rejects, e.g. a CRC
        mismatch, hands the rest over to the walker, which counts and skips it); truncated
        files: by the walker, stopping quietly at the truncation point. A message that is not
        valid JSON is skipped and counted in ``bad_messages``.
        """
        enc = {c.topic: c.message_encoding for c in self._channels.values()}
        for topic, lt, pt, seq, payload in self._raw_messages(self._want(topics)):
            if decode:
                e = enc.get(topic)
                if e is None:
                    enc = {c.topic: c.message_encoding for c in self._channels.values()}
                    e = enc.get(topic)
                if e == "json":
                    try:
                        payload = json.loads(payload)
                    except ValueError:
                        self.bad_messages += 1
                        continue
            yield LogMessage(topic, lt, pt, seq, payload)

    def _raw_messages(self, want: set[str] | None
                      ) -> Iterator[tuple[str, int, int, int, bytes]]:
        """(topic, log, publish, sequence, payload) in file order: mcap's reader on complete
        files, the walker on the rest."""
        done = 0
        if self._mcap is not None:
            try:
                for _schema, ch, m in self._mcap.iter_messages(
                        topics=None if want is None else sorted(want), log_time_order=False):
                    yield ch.topic, m.log_time, m.publish_time, m.sequence, m.data
                    done += 1
                return
            except Exception:  # noqa: BLE001 - any chunk error (CRC, zstd, lz4): the walker
                pass  # goes on from the same message, and skips and counts the bad chunk
        for i, (topic, lt, pt, seq, buf, a, b) in enumerate(self._records(want)):
            if i >= done:
                yield topic, lt, pt, seq, bytes(buf[a:b])

    def messages(self, topic: str) -> list[LogMessage]:
        """All messages of one topic, decoded."""
        return list(self.iter_messages([topic]))

    def walk_messages(self, topic: str) -> list[LogMessage]:
        """``messages(topic)`` of a JSON topic read by the walker (``iter_batches``, what
        ``read_tables`` reads) instead of mcap's reader. The same messages in the same order
        (tests/test_flightlog_reader.py), ~3x faster: mcap's reader builds every record of
        every chunk in Python to hand over one channel (1.4 s of a 100 s 250 Hz flight for its
        motor outputs, in ``identify``). A message that is not valid JSON is skipped and
        counted in ``bad_messages``, a corrupt chunk in ``corrupt_chunks``."""
        out: list[LogMessage] = []
        for b in self.iter_batches((topic,)):
            for lt, pt, seq, payload in zip(b.log_time_ns, b.publish_time_ns, b.sequence, b.payloads,
                                            strict=True):
                try:
                    data = orjson.loads(payload)     # ~3x json's; what it refuses, json reads
                except ValueError:
                    try:
                        data = json.loads(payload)
                    except ValueError:
                        self.bad_messages += 1
                        continue
                out.append(LogMessage(topic, lt, pt, seq, data))
        return out

    def last_message(self, topic: str) -> LogMessage | None:
        """The last message of ``topic`` (searching chunks from the end), decoded."""
        found: LogMessage | None = None
        last_item: Any = None
        for t, lt, pt, seq, buf, a, b in self._records({topic}, reverse=True):
            # within one chunk records come forward: keep the last one of the first chunk hit
            if found is not None and (buf is not last_item or buf is self._buf):
                break
            try:
                found = LogMessage(t, lt, pt, seq, json.loads(bytes(buf[a:b])))
            except ValueError:
                continue
            last_item = buf
        return found

    # ------------------------------------------------------------------ channels / counts

    def _ensure_scan(self, decode: set[str] | None = None) -> list[LogMessage]:
        """One pass over every message header: per-channel counts and log-time range (cached);
        messages of the ``decode`` topics met on the way are returned decoded."""
        out: list[LogMessage] = []
        if self._scan is not None:
            return list(self.iter_messages(decode)) if decode else out
        counts: dict[int, list[Any]] = {}
        ids = {c.topic: c.id for c in self._channels.values()}
        for topic, lt, pt, seq, buf, a, b in self._records(None):
            cid = ids.get(topic)
            if cid is None:
                ids = {c.topic: c.id for c in self._channels.values()}
                cid = ids[topic]
            e = counts.get(cid)
            if e is None:
                counts[cid] = [1, lt, lt]
            else:
                e[0] += 1
                e[1] = min(e[1], lt)
                e[2] = max(e[2], lt)
            if decode and topic in decode:
                try:
                    out.append(LogMessage(topic, lt, pt, seq, json.loads(bytes(buf[a:b]))))
                except ValueError:
                    self.bad_messages += 1
        self._scan = counts
        return out

    def scan(self, decode: Iterable[str] = ()) -> list[LogMessage]:
        """Count every channel (see ``channels``) and, in the same pass, return the decoded
        messages of the ``decode`` topics (small ones: events, phases, stats) in file order."""
        return self._ensure_scan(set(decode))

    @property
    def channels(self) -> dict[str, ChannelInfo]:
        """``topic -> ChannelInfo`` of every channel with its message count (one full pass over
        the chunks the first time; message headers only, no JSON)."""
        self._ensure_scan()
        scan = self._scan or {}
        out: dict[str, ChannelInfo] = {}
        for cid, ch in sorted(self._channels.items()):
            s = self._schemas.get(ch.schema_id)
            schema = None
            if s is not None and s.encoding == "jsonschema":
                try:
                    schema = json.loads(s.data)
                except ValueError:
                    schema = None
            n, first, last = scan.get(cid, [0, None, None])
            out[ch.topic] = ChannelInfo(cid, ch.topic, ch.message_encoding,
                                        s.name if s else "", s.encoding if s else "", schema,
                                        n, first, last)
        return out

    def schema_for(self, topic: str) -> dict[str, Any] | None:
        """The JSON schema of ``topic`` as stored in the file (channels seen so far), or None."""
        for ch in self._channels.values():
            if ch.topic == topic:
                s = self._schemas.get(ch.schema_id)
                if s is not None and s.encoding == "jsonschema":
                    try:
                        return json.loads(s.data)
                    except ValueError:
                        return None
        return None

    @property
    def topics(self) -> list[str]:
        """Topics with at least one message, in channel order (complete files: from the
        summary statistics, no decompression)."""
        st = self.statistics
        if self.complete and st is not None and self._scan is None:
            counts = st.channel_message_counts
            return [c.topic for cid, c in sorted(self._channels.items()) if counts.get(cid, 0) > 0]
        return [t for t, c in self.channels.items() if c.message_count > 0]

    def message_count(self, topic: str | None = None) -> int:
        ch = self.channels
        if topic is None:
            return sum(c.message_count for c in ch.values())
        c = ch.get(topic)
        return c.message_count if c else 0

    # ------------------------------------------------------------------ lifecycle

    def close(self) -> None:
        buf = getattr(self, "_buf", None)
        if buf is not None:
            try:
                buf.close()
            except BufferError:  # a memoryview is still alive; the GC will close it
                pass
            self._buf = None
        self._fh.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_log(path: str | os.PathLike[str], *, use_mcap: bool = True) -> FlightLogReader:
    """Open a flight log; missing / empty / non-MCAP file -> ``LogError`` (one line).

    ``use_mcap=False`` opens even a complete file with the hand-written walker (for tests that
    compare it with mcap's reader).
    """
    return FlightLogReader(path, use_mcap=use_mcap)
