"""Flight-log schemas and writer: round trip, third-party readability, kill -9, drops, failures."""

from __future__ import annotations

import json
import math
import os
import selectors
import subprocess
import sys
import threading
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path

import flightlog_fixtures as fx
import numpy as np
import pytest

from antx_offboard.config import LogConfig
from antx_offboard.errors import LogError
from antx_offboard.flightlog import schemas
from antx_offboard.flightlog.reader import open_log
from antx_offboard.flightlog.schemas import SCHEMAS, raw_message, validate_message
from antx_offboard.flightlog.writer import FlightLog, flight_log_path

FIXTURES = Path(__file__).with_name("flightlog_fixtures.py")
ATT = {"t_s": 0.0, "roll_rad": 0.1, "pitch_rad": -0.2, "yaw_rad": 3.0, "p_rad_s": 0.01,
       "q_rad_s": -0.02, "r_rad_s": 0.03}

# ----------------------------------------------------------------------------- schemas

_FOXGLOVE_TYPES = {"object", "number", "integer", "string", "boolean", "array"}


def _check_node(node: dict, path: str) -> None:
    """The JSON-schema subset Foxglove's parser accepts (one type string; objects with
    properties; arrays with typed items; base64 only on strings)."""
    t = node.get("type")
    assert isinstance(t, str) and t in _FOXGLOVE_TYPES, f"{path}: type {t!r}"
    if "contentEncoding" in node:
        assert t == "string" and node["contentEncoding"] == "base64", path
    if t == "object":
        props = node.get("properties")
        assert isinstance(props, dict), f"{path}: object without properties"
        req = node.get("required", [])
        assert isinstance(req, list) and set(req) <= set(props), f"{path}: required {req}"
        ap = node.get("additionalProperties", True)
        assert isinstance(ap, (bool, dict)), path
        if isinstance(ap, dict):
            _check_node(ap, f"{path}.*")
        for k, sub in props.items():
            assert isinstance(k, str) and k, path
            _check_node(sub, f"{path}.{k}")
    if t == "array":
        _check_node(node["items"], f"{path}[]")


def test_every_topic_has_a_foxglove_readable_json_schema():
    expected = {
        "/vehicle/attitude", "/vehicle/local_position", "/vehicle/status", "/reference",
        "/controller", "/command", "/excitation", "/experiment/phase", "/safety/event",
        "/stats/loop", "/stats/link", "/flight/summary", "/mavlink/rx", "/mavlink/tx"}
    assert set(SCHEMAS) == expected
    for topic, s in SCHEMAS.items():
        doc = json.loads(s.data)  # stored bytes are the schema, valid JSON
        assert doc == s.schema
        assert doc["$schema"] == "https://json-schema.org/draft/2020-12/schema"
        assert doc["type"] == "object" and doc["title"]
        _check_node(doc, topic)
    assert schemas.MESSAGE_ENCODING == "json" and schemas.SCHEMA_ENCODING == "jsonschema"


def test_schema_fields_are_the_listed_ones_with_units():
    f = {t: SCHEMAS[t].fields for t in SCHEMAS}
    assert f["/vehicle/attitude"] == ("t_s", "roll_rad", "pitch_rad", "yaw_rad", "p_rad_s",
                                      "q_rad_s", "r_rad_s")
    assert f["/stats/link"] == ("t_s", "rx_msgs", "tx_msgs", "rx_bad_crc", "rx_dropped",
                                "rx_out_of_order", "rx_rate_hz")
    props = SCHEMAS["/vehicle/status"].schema["properties"]
    assert (props["armed"]["type"], props["custom_mode"]["type"], props["mode"]["type"]) == (
        "boolean", "integer", "string")
    ctrl = SCHEMAS["/controller"].schema["properties"]
    assert ctrl["integrators"]["additionalProperties"] == {"type": "number"}
    assert ctrl["saturated"]["additionalProperties"] == {"type": "boolean"}
    assert SCHEMAS["/command"].schema["properties"]["output"]["enum"] == ["rates", "torque"]
    assert SCHEMAS["/flight/summary"].schema["additionalProperties"] is True
    raw = SCHEMAS["/mavlink/rx"].schema["properties"]
    assert raw["data_b64"]["contentEncoding"] == "base64" and raw["len"]["type"] == "integer"


def test_synthetic_flight_messages_validate_and_validator_catches_errors():
    for kind, name, msg, _, _ in fx.flight_events(2.0):
        topic = f"/mavlink/{name}" if kind == "raw" else name
        body = raw_message(msg) if kind == "raw" else msg
        assert validate_message(topic, body) == [], (topic, body)
    bad = dict(ATT, roll_rad="0.1")
    del bad["yaw_rad"]
    problems = validate_message("/vehicle/attitude", bad)
    assert "roll_rad: expected number, got str" in problems and "yaw_rad: missing" in problems
    assert validate_message("/command", {**_command(), "output": "servo"})
    assert validate_message("/controller", {**_controller(), "saturated": {"roll": 1}})
    assert validate_message("/nope", {}) == ["unknown topic '/nope'"]
    assert validate_message("/vehicle/attitude", dict(ATT, p_rad_s=None)) == []  # NaN -> null


def _command():
    return {"t_s": 0.0, "output": "rates", "roll": 0.0, "pitch": 0.1, "yaw": 0.0, "thrust": 0.41,
            "injection_roll": 0.0, "injection_pitch": 0.1, "injection_yaw": 0.0,
            "injection_thrust": 0.0}


def _controller():
    return {"t_s": 0.0, "nu_roll": 0.0, "nu_pitch": 0.0, "nu_yaw": 0.0, "nu_w": 0.0,
            "integrators": {"roll": 0.0}, "saturated": {"roll": False}, "roll_cmd_rad": 0.0,
            "pitch_cmd_rad": 0.0, "yaw_rate_cmd_rad_s": 0.0}


def test_raw_message_lists_mavlink_v1_and_v2_msgids():
    v2 = fx._frame(3, 82, bytes(39))
    signed = bytes([0xFD, 2, 0x01, 0, 0, 1, 1, 0x2C, 0x01, 0]) + bytes(2) + bytes(2) + bytes(13)
    v1 = bytes([0xFE, 1, 0, 1, 1, 30, 7, 0, 0])
    m = raw_message(v2 + signed + v1 + b"\x00junk")
    assert m["msgids"] == [82, 300, 30] and m["len"] == len(v2 + signed + v1) + 5
    import base64

    assert base64.b64decode(m["data_b64"]) == v2 + signed + v1 + b"\x00junk"


# ----------------------------------------------------------------------------- file names


def test_flight_log_path_is_utc_time_and_experiment(tmp_path):
    dt = datetime(2026, 12, 13, 13, 15, 0, tzinfo=timezone(timedelta(hours=1)))
    p = flight_log_path(tmp_path, "long_sweep", dt)
    assert p == tmp_path / "20261213T121500Z_long_sweep.mcap"
    assert flight_log_path(tmp_path, "a b/c", datetime(2026, 1, 2, 3, 4, 5)).name == \
        "20260102T030405Z_a_b_c.mcap"
    assert flight_log_path(tmp_path, "", dt).name == "20261213T121500Z_flight.mcap"
    p.write_bytes(b"")
    assert flight_log_path(tmp_path, "long_sweep", dt).name == "20261213T121500Z_long_sweep-2.mcap"


# ----------------------------------------------------------------------------- writer


def test_round_trip_values_metadata_and_stats():
    f = fx.cached_flight()
    assert f.stats.messages_dropped == 0 and f.stats.error is None
    assert f.stats.messages_written == len(f.events) and f.stats.bytes_written == f.path.stat().st_size
    with open_log(f.path) as log:
        assert log.complete and not log.truncated and log.corrupt is None
        md = log.metadata
        assert md["config"] == {"text": fx.METADATA["config"]}
        assert md["command_line"] == {"text": fx.METADATA["command_line"]}
        assert md["version"]["antx_offboard"] == "0.1.0"
        assert md["experiment"]["axis"] == "longitudinal"
        assert md["flightlog"]["format"] == "antx-offboard flight log"
        assert md["flightlog"]["start_time_utc"] == "2025-12-13T11:56:40.000000Z"
        got = list(log.iter_messages())
    assert len(got) == len(f.events)
    for m, (kind, name, msg, lt, pt) in zip(got, f.events):
        topic = f"/mavlink/{name}" if kind == "raw" else name
        assert (m.topic, m.log_time_ns, m.publish_time_ns) == (topic, lt, pt)
        assert m.data == (raw_message(msg) if kind == "raw" else msg)
    seqs = [m.sequence for m in got if m.topic == "/vehicle/attitude"]
    assert seqs == list(range(1, len(seqs) + 1))


def test_mcap_library_reads_the_file(tmp_path):
    """Third-party readability: the mcap package's own indexed reader, summary and metadata."""
    from mcap.reader import make_reader

    f = fx.cached_flight()
    with open(f.path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == len(f.events)
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == set(SCHEMAS)
        for c in topics.values():
            s = summary.schemas[c.schema_id]
            assert c.message_encoding == "json" and s.encoding == "jsonschema"
            assert json.loads(s.data)["type"] == "object"
        names = {m.name for m in reader.iter_metadata()}
        assert {"config", "model", "version", "command_line", "flightlog"} <= names
        att = [(m.log_time, json.loads(m.data)) for _, _, m in
               reader.iter_messages(topics=["/vehicle/attitude"])]
    assert att == [(lt, msg) for lt, _, msg in f.expected("/vehicle/attitude")]


def test_nan_numpy_and_enum_values_are_encoded(tmp_path):
    from enum import Enum

    class Action(Enum):
        HOLD = 2

    p = tmp_path / "x.mcap"
    with FlightLog(p) as log:
        log.write("/vehicle/attitude", dict(ATT, roll_rad=float("nan"), pitch_rad=np.float32(0.5),
                                            yaw_rad=np.float64(-math.inf)), 10)
        log.write("/safety/event", {"t_s": np.float64(1.0), "kind": "tilt_hard",
                                    "action": Action.HOLD, "value": np.int64(3), "limit": 2.0,
                                    "message": "x"}, 11)
    with open_log(p) as r:
        a, e = r.messages("/vehicle/attitude")[0].data, r.messages("/safety/event")[0].data
    assert a["roll_rad"] is None and a["pitch_rad"] == 0.5 and a["yaw_rad"] is None
    assert e["action"] == "HOLD" and e["value"] == 3


def test_unknown_topic_bad_times_and_bad_direction_raise_at_the_call(tmp_path):
    with FlightLog(tmp_path / "x.mcap") as log:
        with pytest.raises(LogError, match="unknown topic '/vehicle/atitude'.*known: /vehicle/attitude"):
            log.write("/vehicle/atitude", ATT, 1)
        with pytest.raises(ValueError):
            log.write("/vehicle/attitude", ATT, -1)
        with pytest.raises(TypeError):
            log.write("/vehicle/attitude", ATT, 1.5)
        with pytest.raises(ValueError, match="'rx' or 'tx'"):
            log.write_raw("up", b"\xfd", 1)
        assert log.write("/vehicle/attitude", ATT, np.int64(5))


def test_finish_is_idempotent_and_later_writes_are_dropped(tmp_path):
    log = FlightLog(tmp_path / "x.mcap")
    assert log.write("/vehicle/attitude", ATT, 1, 2)
    s1 = log.finish()
    assert log.finish() is s1 and log.finished
    assert not log.write("/vehicle/attitude", ATT, 3)
    assert log.stats().messages_dropped == 1 and s1.messages_written == 1
    with pytest.raises(LogError, match="closed"):
        log.add_metadata("late", {"a": "b"})
    with open_log(tmp_path / "x.mcap") as r:
        assert r.complete and r.message_count() == 1


def test_existing_file_and_unwritable_dir_are_one_line_errors(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"old flight")
    with pytest.raises(LogError, match="exists already"):
        FlightLog(p)
    assert p.read_bytes() == b"old flight"
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(LogError, match="cannot create flight log"):
        FlightLog(blocker / "sub" / "x.mcap")


def test_raw_mavlink_off_is_a_no_op(tmp_path):
    with FlightLog(tmp_path / "x.mcap", config=LogConfig(raw_mavlink=False)) as log:
        assert not log.write_raw("rx", b"\xfd\x00", 1)
    with open_log(tmp_path / "x.mcap") as r:
        assert r.message_count() == 0


def test_add_metadata_and_flush_make_data_readable_while_open(tmp_path):
    p = tmp_path / "x.mcap"
    with FlightLog(p, {"config": "a: 1"}, LogConfig(flush_interval_s=1.0)) as log:
        for i in range(100):
            log.write("/vehicle/attitude", dict(ATT, t_s=i * 0.004), 1000 + i)
        log.add_metadata("engage", {"hover_thrust": 0.5, "z0_m": "-0.1"})
        assert log.flush(5.0)
        with open_log(p) as r:  # the writer is still open: no footer yet
            assert r.truncated and r.message_count("/vehicle/attitude") == 100
            assert r.metadata["engage"] == {"hover_thrust": "0.5", "z0_m": "-0.1"}
            assert r.valid_bytes == p.stat().st_size  # ends on a record boundary
        assert log.stats().flushes >= 1


def test_full_queue_drops_and_counts_without_blocking(tmp_path, monkeypatch):
    """GIVEN a writer thread stuck on disk WHEN the loop keeps writing THEN write() returns at
    once, the queue holds queue_size messages and the rest are counted as dropped."""
    from mcap.writer import Writer

    entered, release = threading.Event(), threading.Event()
    original = Writer.add_message

    def slow_add(self, *a, **k):
        entered.set()
        release.wait(10)
        return original(self, *a, **k)

    monkeypatch.setattr(Writer, "add_message", slow_add)
    log = FlightLog(tmp_path / "x.mcap", config=LogConfig(queue_size=100))
    log.write("/vehicle/attitude", ATT, 1)
    assert entered.wait(5)  # the writer thread holds message 1 and is blocked on "disk"
    # these calls return although the writer is stuck (release is not set yet)
    accepted = sum(log.write("/vehicle/attitude", ATT, 2 + i) for i in range(1000))
    assert accepted == 100 and log.stats().messages_dropped == 900
    assert log.stats().queue_high_water == 100 and log.stats().messages_queued == 100
    release.set()
    s = log.finish()
    assert s.messages_written == 101 and s.messages_dropped == 900 and s.error is None


def test_writer_failure_is_reported_not_raised(tmp_path, monkeypatch):
    from mcap.writer import Writer

    def disk_full(self, *a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Writer, "add_message", disk_full)
    log = FlightLog(tmp_path / "x.mcap")
    log.write("/vehicle/attitude", ATT, 1)
    deadline = time.monotonic() + 5
    while log.error is None and time.monotonic() < deadline:
        log._wake.set()
        time.sleep(0.01)  # polling the condition (error set by the writer thread)
    assert "No space left" in (log.error or "")
    assert not log.write("/vehicle/attitude", ATT, 2)
    s = log.finish()
    assert s.error and s.messages_dropped >= 1


# ----------------------------------------------------------------------------- kill -9


def _start_child(path: Path, mode: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(FIXTURES), "child", str(path), mode],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)


def _readline(proc: subprocess.Popen, timeout: float) -> str:
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    buf = b""
    deadline = time.monotonic() + timeout
    while not buf.endswith(b"\n"):
        left = deadline - time.monotonic()
        if left <= 0 or not sel.select(left):
            raise AssertionError(f"child said nothing within {timeout} s (got {buf!r})")
        ch = os.read(proc.stdout.fileno(), 1)
        if not ch:
            raise AssertionError(f"child exited ({proc.wait()}) after {buf!r}")
        buf += ch
    return buf.decode().strip()


def _kill(proc: subprocess.Popen) -> None:
    proc.kill()  # SIGKILL
    proc.wait(10)
    assert proc.returncode == -9


def _assert_prefix(got, events) -> None:
    assert len(got) <= len(events)
    for m, (kind, name, msg, lt, pt) in zip(got, events):
        topic = f"/mavlink/{name}" if kind == "raw" else name
        assert (m.topic, m.log_time_ns, m.publish_time_ns) == (topic, lt, pt)
        assert m.data == (raw_message(msg) if kind == "raw" else msg)


def test_kill_9_after_periodic_flush_leaves_every_message_readable(tmp_path):
    """The child writes 8 s of flight and idles; only the timer flush puts it on disk. After
    SIGKILL our reader and the mcap library's sequential reader read every message."""
    from mcap.exceptions import EndOfFile
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    p = tmp_path / "killed.mcap"
    proc = _start_child(p, "timer")
    try:
        n = int(_readline(proc, 30).split()[1])
        deadline = time.monotonic() + 20
        count = -1
        while count != n:  # wait on the condition: the file holds all n messages
            assert time.monotonic() < deadline, f"only {count} of {n} messages reached the file"
            try:
                with open_log(p) as r:
                    count = r.message_count()
            except LogError:
                count = -1
            if count != n:
                time.sleep(0.02)
    finally:
        _kill(proc)
    events = list(fx.flight_events(12.0))[:n]
    with open_log(p) as r:
        assert r.truncated and r.corrupt is None
        got = list(r.iter_messages())
        assert r.metadata["experiment"]["name"] == "long_sweep"
    assert len(got) == n
    _assert_prefix(got, events)
    seen = 0
    # the library stops exactly at the end of the data
    with open(p, "rb") as fh, pytest.raises(EndOfFile):
        for rec in StreamReader(fh).records:
            seen += isinstance(rec, Message)
    assert seen == n


def test_kill_9_mid_write_reads_up_to_the_last_flush_and_never_more_than_was_written(tmp_path):
    p = tmp_path / "killed.mcap"
    proc = _start_child(p, "flushes")
    try:
        flushed = 0
        while flushed < 6000:
            line = _readline(proc, 30)
            assert line.startswith("flushed ")
            flushed = int(line.split()[1])
    finally:
        _kill(proc)  # while it writes the next block
    events = list(fx.flight_events(12.0))
    with open_log(p) as r:
        assert r.truncated
        got = list(r.iter_messages())
    assert len(got) >= flushed
    _assert_prefix(got, events)
