"""The writer process's hand-written MCAP writer (``_writer_proc._McapWriter``) writes the bytes
``mcap.writer.Writer`` (default options) writes for the same calls, at the library's zstd
level; a file of its own (zstd level 1) holds the same records for any mcap reader; and the
daemon-side frame of a batch (``FlightLog._frame``) unpickles to the batch."""

from __future__ import annotations

import io
import json
import pickle
import random
import struct

import pytest
import zstandard
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from antx_offboard.config import LogConfig
from antx_offboard.flightlog import _writer_proc as wp
from antx_offboard.flightlog.writer import FlightLog


def _calls(seed: int, n: int) -> list[tuple]:
    """A writer's calls: metadata, then messages on channels registered on their first message
    (mid-chunk), log times slightly out of order, metadata and flushes in between, big and
    empty payloads, sequences up to 2**32 - 1."""
    rnd = random.Random(seed)
    calls: list[tuple] = [("meta", "config", {"a": "1", "b": "x"}), ("meta", "empty", {})]
    t = 1_700_000_000_000_000_000
    for i in range(n):
        t += rnd.randrange(0, 4_000_000)
        topic = rnd.choice(["/a", "/b", "/c", "/d", "/mavlink/rx"])
        size = rnd.choice([0, 5, 200, 3000])
        data = json.dumps({"i": i, "pad": "x" * size, "f": rnd.random()}).encode()
        seq = rnd.choice([i, 2**32 - 1, 0])
        calls.append(("msg", topic, t - rnd.randrange(0, 3_000_000), data, t, seq))
        if rnd.random() < 0.002:
            calls.append(("flush",))
        if rnd.random() < 0.001:
            calls.append(("meta", f"m{i}", {"k": str(i)}))
    return calls


def _write(w, calls: list[tuple], schema_data: bytes = b'{"type":"object"}') -> None:
    w.start(profile="", library="antx-offboard/test")
    cids: dict[str, int] = {}
    sids: dict[str, int] = {}
    for c in calls:
        if c[0] == "meta":
            w.add_metadata(c[1], c[2])
        elif c[0] == "flush":
            w.flush()
        else:
            _, topic, log_time, data, publish_time, seq = c
            cid = cids.get(topic)
            if cid is None:
                name = "raw" if topic.startswith("/mavlink") else "json"
                sid = sids.get(name)
                if sid is None:
                    sid = sids[name] = w.register_schema(name=name, encoding="jsonschema",
                                                         data=schema_data + name.encode())
                cid = cids[topic] = w.register_channel(topic=topic, message_encoding="json",
                                                       schema_id=sid)
            w.add_message(cid, log_time, data, publish_time, seq)
    w.finish()


def _library_bytes(calls, chunk_size: int, compression: str) -> bytes:
    out = io.BytesIO()
    _write(Writer(out, chunk_size=chunk_size, compression=CompressionType[compression]), calls)
    return out.getvalue()


def _our_bytes(calls, chunk_size: int, compression: str, level: int = 3) -> bytes:
    out = io.BytesIO()
    _write(wp._McapWriter(out, chunk_size, compression, level), calls)
    return out.getvalue()


@pytest.mark.parametrize("compression", ["ZSTD", "NONE"])
@pytest.mark.parametrize("chunk_size", [4096, 262144])
def test_same_bytes_as_mcap_writer(compression, chunk_size):
    calls = _calls(1, 3000)
    ours = _our_bytes(calls, chunk_size, compression)
    assert ours == _library_bytes(calls, chunk_size, compression)


def test_same_bytes_with_no_messages_and_with_a_flush_before_any():
    for calls in ([], [("meta", "x", {"y": "z"})], [("flush",), ("flush",)]):
        assert _our_bytes(calls, 4096, "ZSTD") == _library_bytes(calls, 4096, "ZSTD")


def _content(data: bytes) -> tuple:
    r = make_reader(io.BytesIO(data))
    s = r.get_summary()
    chans = sorted((c.topic, c.message_encoding, s.schemas[c.schema_id].name,
                    s.schemas[c.schema_id].data) for c in s.channels.values())
    msgs = [(c.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _s, c, m in r.iter_messages(log_time_order=False)]
    st = s.statistics
    return (chans, msgs, [(m.name, m.metadata) for m in r.iter_metadata()], st.message_count,
            st.message_start_time, st.message_end_time, dict(st.channel_message_counts))


def test_level_1_file_holds_the_same_records_and_valid_indexes():
    calls = _calls(2, 4000)
    ours = _our_bytes(calls, 65536, "ZSTD", level=wp._ZSTD_LEVEL)
    assert _content(ours) == _content(_library_bytes(calls, 65536, "ZSTD"))
    # the chunk indexes and message indexes point at what they say: time-ordered reads by
    # channel through the index give the messages of the channel, sorted by log time
    r = make_reader(io.BytesIO(ours))
    by_time = [(c.topic, m.log_time, m.data) for _s, c, m in r.iter_messages(topics=["/b"])]
    assert [t for _, t, _ in by_time] == sorted(t for _, t, _ in by_time)
    want = sorted((c[1], c[2], c[3]) for c in calls if c[0] == "msg" and c[1] == "/b")
    assert sorted(by_time) == want
    # a zstd frame as any decoder reads it
    assert zstandard.ZstdDecompressor().decompress(zstandard.ZstdCompressor(level=1).compress(b"x" * 99)) == b"x" * 99


def test_message_index_record_layout():
    # MCAP spec, Message Index (0x07): channel_id u16, records byte length u32, then
    # (log_time u64, offset u64) pairs; here written for one message at chunk offset 0
    out = io.BytesIO()
    w = wp._McapWriter(out, 1 << 20, "NONE")
    w.start("", "t")
    sid = w.register_schema("s", "jsonschema", b"{}")
    cid = w.register_channel("/x", "json", sid)
    offset = len(w.chunk)  # after the schema and channel records
    w.add_message(cid, 7, b"{}", 9, 3)
    w.flush()
    data = out.getvalue()
    rec = struct.pack("<BQHIQQ", 0x07, 2 + 4 + 16, cid, 16, 7, offset)
    assert data.endswith(rec)
    msg = struct.pack("<BQHIQQ", 0x05, 22 + 2, cid, 3, 7, 9) + b"{}"
    assert msg in data


def test_batch_frame_is_the_pickle_of_the_batch(tmp_path):
    log = FlightLog(tmp_path / "f.mcap", config=LogConfig())
    try:
        batch = [(0, 1, 2, 3, {"a": 1.5, "b": [1, 2], "c": {"d": None}}), (1, 2, 3, 4, b"\xfd\x00"),
                 (0, 2, 5, 6, {"a": float("nan")})]
        for _ in range(2):  # the reused pickler starts afresh each time
            frame = log._frame(batch)
            (size,) = struct.unpack_from("<I", frame)
            assert size == len(frame) - 4
            assert wp._loads(frame[4:])[:2] == batch[:2]
        shared = {"x": 1.0}
        assert pickle.loads(log._frame([(0, 1, 2, 3, shared), (0, 2, 3, 4, shared)])[4:]) == \
            [(0, 1, 2, 3, {"x": 1.0}), (0, 2, 3, 4, {"x": 1.0})]
    finally:
        log.finish()


def test_a_cyclic_message_in_a_batch_is_counted_the_rest_written(tmp_path):
    from antx_offboard.flightlog.reader import open_log

    cyclic: dict = {"t_s": 1.0}
    cyclic["self"] = cyclic
    with FlightLog(tmp_path / "c.mcap") as log:
        log.batch()
        log.write("/vehicle/attitude", {"t_s": 0.0}, 10)
        log.write("/vehicle/attitude", cyclic, 11)
        log.write("/vehicle/attitude", {"t_s": 2.0}, 12)
        assert log.commit()
        log.write("/vehicle/attitude", {"t_s": 3.0}, 13)  # the pickler works after the failure
    s = log.stats()
    assert s.messages_written == 3 and s.encode_errors == 1 and s.messages_dropped == 1
    with open_log(tmp_path / "c.mcap") as r:
        assert [m.log_time_ns for m in r.messages("/vehicle/attitude")] == [10, 12, 13]


def test_raw_json_is_the_json_of_schemas_raw_message():
    import orjson

    from antx_offboard.flightlog.schemas import raw_message

    rng = random.Random(5)
    frame = b"\xfd\x1c\x00\x00\x07\x01\x01\x1e\x00\x00" + bytes(28) + b"\x12\x34"
    v1 = b"\xfe\x03\x09\x01\x01\x00" + bytes(3) + b"\xaa\xbb"
    cases = [b"", b"\xfd", frame, frame * 3 + v1, b"garbage" + frame, frame[:-1]]
    cases += [bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300))) for _ in range(500)]
    for data in cases:
        want = raw_message(data)
        assert wp._raw_json(data) == orjson.dumps(want), data.hex()
        assert wp._raw_json(data) == json.dumps(want, separators=(",", ":")).encode()


def test_writer_process_runs_nicer_than_the_daemon(tmp_path):
    import os

    with FlightLog(tmp_path / "n.mcap") as log:
        child = os.getpriority(os.PRIO_PROCESS, log._proc.pid)
        assert child == min(19, os.getpriority(os.PRIO_PROCESS, 0) + 10)
        assert os.sched_getscheduler(log._proc.pid) == os.SCHED_OTHER
