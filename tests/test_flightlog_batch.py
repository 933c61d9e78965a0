"""The per-tick hand-off to the flight-log writer (``FlightLog.batch`` / ``commit``) and the
writer process's encoders: a log written a tick at a time holds exactly what the
message-by-message hand-off writes, and both hold what the standard library's JSON encoder and
``link.framing`` say the messages are."""

from __future__ import annotations

import enum
import json
import math
import random
from pathlib import Path

import flightlog_fixtures as fx
import numpy as np
import pytest

from antx_offboard.config import LogConfig
from antx_offboard.flightlog import _writer_proc as wp
from antx_offboard.flightlog.reader import open_log
from antx_offboard.flightlog.schemas import raw_message
from antx_offboard.flightlog.writer import FlightLog
from antx_offboard.link.framing import iter_frames


def _records(path: Path) -> tuple[list, list]:
    """(channels, messages) of an MCAP file as the mcap library reads it, in file order:
    channels as (topic, encoding, schema name, schema encoding, schema bytes), messages as
    (topic, sequence, log_time, publish_time, decoded JSON)."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        chans = sorted((c.topic, c.message_encoding, summary.schemas[c.schema_id].name,
                        summary.schemas[c.schema_id].encoding, summary.schemas[c.schema_id].data)
                       for c in summary.channels.values())
        msgs = [(ch.topic, m.sequence, m.log_time, m.publish_time, json.loads(m.data))
                for _s, ch, m in reader.iter_messages(log_time_order=False)]
    return chans, msgs


def _stdlib_value(kind: str, msg) -> object:
    """What the message-by-message writer stored (the standard library's json, non-finite
    floats as null, numpy via item/tolist; raw bytes through schemas.raw_message)."""
    if kind == "raw":
        return raw_message(msg)

    def finite(o):
        if isinstance(o, float):
            return o if math.isfinite(o) else None
        if isinstance(o, dict):
            return {k: finite(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [finite(v) for v in o]
        if hasattr(o, "tolist"):
            return finite(o.tolist())
        return o

    return json.loads(json.dumps(finite(msg), allow_nan=False))


def _write_per_tick(path: Path, events: list) -> FlightLog:
    log = FlightLog(path, fx.METADATA, LogConfig(queue_size=len(events) + 10), start_time=fx.START)
    started: list[int] = []
    log.batch(lambda: started.append(1))
    for i, (kind, name, msg, lt, pt) in enumerate(events):
        if kind == "raw" and name == "rx" and i:  # each tick of the synthetic flight starts so
            assert log.commit()
        if kind == "raw":
            log.write_raw(name, msg, lt, pt)
        else:
            log.write(name, msg, lt, pt)
    log.finish()
    ticks = sum(1 for e in events if e[0] == "raw" and e[1] == "rx")
    assert len(started) == ticks  # on_first: once per batch
    return log


def test_a_flight_committed_per_tick_logs_exactly_what_message_by_message_logs(tmp_path):
    events = list(fx.flight_events(6.0))
    old = fx.write_flight(tmp_path / "old.mcap", 6.0)
    new = _write_per_tick(tmp_path / "new.mcap", events)
    s_old, s_new = old.stats, new.stats()
    assert s_new.messages_written == s_old.messages_written == len(events)
    assert s_new.messages_dropped == s_new.encode_errors == 0 and s_new.error is None
    assert s_new.written_by_topic == s_old.written_by_topic
    chans_old, msgs_old = _records(old.path)
    chans_new, msgs_new = _records(tmp_path / "new.mcap")
    assert chans_new == chans_old
    assert msgs_new == msgs_old
    # and both are the messages as written, encoded as the standard library encodes them
    assert len(msgs_new) == len(events)
    for (topic, _seq, lt, pt, data), (kind, name, msg, elt, ept) in zip(msgs_new, events):
        assert topic == (f"/mavlink/{name}" if kind == "raw" else name)
        assert (lt, pt) == (elt, ept)
        assert data == _stdlib_value(kind, msg)
    with open_log(tmp_path / "new.mcap") as r:
        assert r.complete and r.metadata["experiment"]["name"] == "long_sweep"


def test_commit_hands_a_batch_over_in_one_write_and_counts_it(tmp_path, monkeypatch):
    import os

    from antx_offboard.flightlog import writer

    writes: list[int] = []
    real = os.write

    def counting(fd, data):
        writes.append(len(data))
        return real(fd, data)

    log = FlightLog(tmp_path / "x.mcap")
    log.batch()
    monkeypatch.setattr(writer.os, "write", counting)
    for i in range(8):
        assert log.write("/vehicle/attitude", dict(fx_att(), t_s=i * 0.004), 100 + i)
    assert log.write_raw("tx", b"\xfd\x01" + bytes(11), 200)
    assert writes == [] and log.stats().messages_queued == 9
    assert log.commit() and len(writes) == 1
    assert log.commit() and len(writes) == 1  # nothing to hand over
    monkeypatch.undo()
    s = log.finish()
    assert s.messages_written == 9 and s.messages_queued == 0
    with open_log(tmp_path / "x.mcap") as r:
        assert [m.sequence for m in r.messages("/vehicle/attitude")] == list(range(1, 9))
        assert r.message_count("/mavlink/tx") == 1


def fx_att() -> dict:
    return {"t_s": 0.0, "roll_rad": 0.1, "pitch_rad": -0.2, "yaw_rad": 3.0, "p_rad_s": 0.01,
            "q_rad_s": -0.02, "r_rad_s": 0.03}


class _Mode(enum.Enum):
    HOLD = 2


def test_unpicklable_and_unencodable_records_cost_only_themselves(tmp_path):
    class Local:  # pickle refuses a local class: it goes as plain types or is dropped
        pass

    class Mode(enum.Enum):  # local too: sent by name, as plain types
        HOLD = 2

    p = tmp_path / "x.mcap"
    with FlightLog(p) as log:
        log.batch()
        log.write("/vehicle/attitude", dict(fx_att(), roll_rad=Local()), 1)      # dropped here
        log.write("/vehicle/attitude", dict(fx_att(), roll_rad=b"\x00"), 2)      # in the writer
        log.write("/safety/event", {"t_s": 1.0, "kind": "k", "action": Mode.HOLD, "value": 1.0,
                                    "limit": 2.0, "message": "m"}, 3)
        log.write("/vehicle/attitude", fx_att(), 4)
        log.commit()
    s = log.stats()
    assert (s.messages_written, s.messages_dropped, s.encode_errors) == (2, 2, 2)
    with open_log(p) as r:
        assert r.messages("/safety/event")[0].data["action"] == "HOLD"
        assert [m.log_time_ns for m in r.messages("/vehicle/attitude")] == [4]


def test_a_full_pipe_queues_whole_batches_and_drops_what_does_not_fit(tmp_path):
    log = FlightLog(tmp_path / "x.mcap", config=LogConfig(queue_size=30))
    log.batch()
    os_stop = __import__("os").kill
    import signal

    os_stop(log._proc.pid, signal.SIGSTOP)  # the writer stops reading: the pipe fills
    try:
        big = {"t_s": 0.0, "params": {f"P{i}": float(i) for i in range(2000)}}
        ok = []
        for k in range(400):
            for i in range(10):
                log.write("/vehicle/params", big, k * 10 + i + 1)
            ok.append(log.commit())
    finally:
        os_stop(log._proc.pid, signal.SIGCONT)
    assert ok[0] and not ok[-1]
    s = log.finish()
    assert s.error is None
    assert s.messages_written + s.messages_dropped == 4000 and s.messages_dropped % 10 == 0
    assert s.queue_high_water <= 30


# ----------------------------------------------------------------------------- encoders


def test_raw_message_of_the_writer_process_is_schemas_raw_message():
    # the writer's own frame walker against link.framing's (valid frames, garbage, cuts)
    rng = random.Random(3)
    frames = [bytes(f) for f in (
        b"\xfd\x1c\x00\x00\x07\x01\x01\x1e\x00\x00" + bytes(28) + b"\x12\x34",
        b"\xfd\x05\x01\x00\x07\x01\x01\x4a\x01\x00" + bytes(5) + b"\x00\x00" + bytes(13),  # signed
        b"\xfe\x03\x09\x01\x01\x00" + bytes(3) + b"\xaa\xbb",
        b"\xfd\x02\x00\x00\x00\xff\xbe\x39\x30\x01\x01\x02\x00\x00",
    )]
    cases = [b"", b"\xfd", b"\xfe\x09", b"garbage", b"\x00\xfd\x01"]
    for _ in range(3000):
        parts = []
        for _ in range(rng.randrange(0, 5)):
            r = rng.random()
            if r < 0.6:
                parts.append(rng.choice(frames))
            elif r < 0.8:
                parts.append(bytes(rng.randrange(256) for _ in range(rng.randrange(0, 8))))
            else:
                f = rng.choice(frames)
                parts.append(f[:rng.randrange(len(f))])
        cases.append(b"".join(parts))
    for data in cases:
        expected = raw_message(data)
        assert expected["msgids"] == [f.msgid for f in iter_frames(data, check=False)]
        assert wp._raw_message(data) == expected, data.hex()


@pytest.mark.parametrize("value", [
    {"a": 1e-05, "b": 1e16, "c": -0.0, "d": 1.5e300, "e": 0.1 + 0.2, "f": 5e-324},
    {"nan": math.nan, "inf": [math.inf, -math.inf, 1.0], "nested": {"x": (1, math.nan)}},
    {"np": [np.float64(0.25), np.float32(0.1), np.int64(-3), np.array([1.0, np.nan])]},
    {"big": 2**70, "neg": -(2**65)},
    {"keys": {1: "a", 2.5: "b", None: "d"}, "bool_key": {True: "c"}},
    {"text": "é ü \u2603", "ctrl": "a\nb\"c\\", "surrogate": "\ud800"},
    {"set": {3}, "frozen": frozenset({4}), "tuple": ()},
    {"str_enum": enum.StrEnum("S", {"X": "x"}).X, "int_enum": enum.IntEnum("I", {"Y": 7}).Y},
    {"deep": [[[[[[[[[[[[1]]]]]]]]]]]] * 3},
    [1, "two", None, False],
])
def test_the_writer_encodes_the_values_the_standard_library_encodes(value):
    assert json.loads(wp._encode(value)) == json.loads(wp._encode_json(value))


def test_messages_the_standard_library_refuses_are_refused():
    for bad in ({"b": b"\x00"}, {(1, 2): 3}, {"o": object()}):
        with pytest.raises((TypeError, ValueError)):
            wp._encode(bad)


def test_plain_enums_are_stored_by_name_classes_unknown_to_the_writer_fail_alone():
    import pickle

    batch = [(0, 1, 2, 3, {"action": _Mode.HOLD})]
    assert wp._loads(pickle.dumps(batch)) == [(0, 1, 2, 3, {"action": "HOLD"})]
    # a class only the daemon's process has (pickled by reference to a module we lack)
    body = pickle.dumps([(0, 1, 2, 3, {"x": 1.0}), (0, 2, 2, 3, {"x": _Mode.HOLD})])
    body = body.replace(b"test_flightlog_batch", b"no_such_module_here_")
    got = wp._loads(body)
    assert got[0] == (0, 1, 2, 3, {"x": 1.0})
    with pytest.raises(TypeError):
        wp._encode(got[1][4])


# ----------------------------------------------------------------------------- kill -9


def test_kill_9_keeps_every_committed_tick_and_nothing_uncommitted(tmp_path):
    """The daemon's hand-off under SIGKILL: the child commits tick by tick, writes one more
    tick without committing it and is killed; its writer process completes the file with every
    committed message (each a prefix of the stream, values as written) and none of the rest."""
    from test_flightlog_writer import (
        _assert_prefix,
        _kill,
        _readline,
        _start_child,
        _wait_complete,
        _wait_count,
    )

    p = tmp_path / "killed.mcap"
    proc = _start_child(p, "batch")
    try:
        n = int(_readline(proc, 30).split()[1])
        _wait_count(p, n, 20)     # all n committed messages on disk
    finally:
        _kill(proc)
    _wait_complete(p, 20)
    with open_log(p) as r:
        assert r.complete and r.corrupt is None
        got = list(r.iter_messages())
    assert len(got) == n
    _assert_prefix(got, list(fx.flight_events(12.0)))
