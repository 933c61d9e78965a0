"""Flight-log schemas and writer: round trip, third-party readability, kill -9, drops, failures."""

from __future__ import annotations

import json
import math
import os
import selectors
import signal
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
from antx_offboard.flightlog.schemas import SCHEMAS, raw_message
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
        "/stats/loop", "/stats/link", "/flight/summary", "/mavlink/rx", "/mavlink/tx",
        "/vehicle/params", "/vehicle/actuator_outputs"}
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
                                "rx_out_of_order", "rx_rate_hz", "rx_accepted", "rx_bad_data",
                                "rx_duplicate", "rx_unknown_id", "rx_other_sysid",
                                "rx_bad_value", "rx_time_backwards")
    # the rejection counters are optional: logs from before them stay valid
    assert SCHEMAS["/stats/link"].schema["required"] == list(f["/stats/link"][:7])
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
    """Validated with jsonschema (Draft 2020-12, the schemas' $schema), null read as NaN."""
    for topic, s in SCHEMAS.items():
        assert s.schema["$schema"] == "https://json-schema.org/draft/2020-12/schema", topic
    for kind, name, msg, _, _ in fx.flight_events(2.0):
        topic = f"/mavlink/{name}" if kind == "raw" else name
        body = raw_message(msg) if kind == "raw" else msg
        assert fx.schema_problems(topic, body) == [], (topic, body)
    bad = dict(ATT, roll_rad="0.1")
    del bad["yaw_rad"]
    problems = fx.schema_problems("/vehicle/attitude", bad)
    assert "$.roll_rad: '0.1' is not of type 'number'" in problems
    assert "$: 'yaw_rad' is a required property" in problems and len(problems) == 2
    assert fx.schema_problems("/command", {**_command(), "output": "servo"})
    assert fx.schema_problems("/controller", {**_controller(), "saturated": {"roll": 1}})
    assert fx.schema_problems("/nope", {}) == ["unknown topic '/nope'"]
    assert fx.schema_problems("/vehicle/attitude", dict(ATT, p_rad_s=None)) == []  # NaN -> null
    assert fx.schema_problems("/vehicle/attitude", dict(ATT, p_rad_s=True))  # a bool: no number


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


def test_full_queue_drops_and_counts_without_blocking(tmp_path):
    """GIVEN a writer process that does not read (stopped) WHEN the loop keeps writing THEN
    write() returns at once: the pipe fills, then the in-process queue holds queue_size
    messages and the rest are counted as dropped; once the writer runs again all it accepted
    reaches the file."""
    log = FlightLog(tmp_path / "x.mcap", config=LogConfig(queue_size=100))
    os.kill(log._proc.pid, signal.SIGSTOP)
    try:
        accepted = 0
        for i in range(200_000):  # ~1 MiB of pipe, then the queue: far fewer than this
            if not log.write("/vehicle/attitude", ATT, 1 + i):
                break
            accepted += 1
        assert 100 < accepted < 200_000
        # these calls return although the writer does not read
        assert sum(log.write("/vehicle/attitude", ATT, 10**6 + i) for i in range(1000)) == 0
        s = log.stats()
        assert s.messages_dropped == 1001 and s.queue_high_water == 100
        assert s.messages_queued == accepted and s.messages_written == 0
    finally:
        os.kill(log._proc.pid, signal.SIGCONT)
    s = log.finish()
    assert s.messages_written == accepted and s.messages_dropped == 1001 and s.error is None
    with open_log(tmp_path / "x.mcap") as r:
        seqs = [m.sequence for m in r.messages("/vehicle/attitude")]
    assert seqs == list(range(1, accepted + 1))  # the drops are the gap after the last one


# the writer process with its MCAP writer's add_message failing like a full disk
_DISK_FULL = """
from antx_offboard.flightlog import _writer_proc as wp
def disk_full(self, *a, **k):
    raise OSError(28, "No space left on device")
wp._McapWriter.add_message = disk_full
raise SystemExit(wp.main())
"""


def test_writer_failure_is_reported_not_raised(tmp_path, monkeypatch):
    from antx_offboard.flightlog import writer

    monkeypatch.setattr(writer, "_child_argv", lambda: [sys.executable, "-c", _DISK_FULL])
    log = FlightLog(tmp_path / "x.mcap")
    log.write("/vehicle/attitude", ATT, 1)
    deadline = time.monotonic() + 10
    while log.error is None and time.monotonic() < deadline:
        time.sleep(0.01)  # polling the condition (reported by the writer process)
    assert "No space left" in (log.error or "")
    assert not log.write("/vehicle/attitude", ATT, 2)
    s = log.finish()
    assert s.error and s.messages_dropped >= 1 and s.messages_written == 0


def test_writer_process_killed_is_noticed_writes_fail_nothing_blocks(tmp_path):
    """GIVEN the writer process dies WHEN the loop keeps writing THEN write() returns False
    (counted), ``error`` says so, finish() returns at once; the file reads up to its last
    flush."""
    p = tmp_path / "x.mcap"
    log = FlightLog(p)
    for i in range(50):
        assert log.write("/vehicle/attitude", dict(ATT, t_s=i * 0.004), 1000 + i)
    assert log.flush(10.0)
    log._proc.kill()
    log._proc.wait(10)
    results = [log.write("/vehicle/attitude", ATT, 2000 + i) for i in range(100)]
    assert results[-1] is False and results.count(True) <= 1  # EPIPE at the first os.write
    assert "killed by SIGKILL" in (log.error or "")
    s = log.finish(timeout_s=10)
    assert "killed by SIGKILL" in s.error and s.messages_written == 50
    assert s.messages_dropped == 100 and s.messages_queued == 0
    assert log.finish() is s
    with open_log(p) as r:
        assert r.truncated and r.message_count("/vehicle/attitude") == 50


def test_writer_process_ignores_sigint_and_ends_the_file_at_end_of_input(tmp_path):
    """Ctrl-C goes to the daemon (which calls finish()), not to the writer; the writer ends
    when its input ends (what a dead daemon leaves): complete file, exit status 0."""
    p = tmp_path / "x.mcap"
    log = FlightLog(p)
    proc = log._proc
    assert os.getsid(proc.pid) != os.getsid(0)  # its own session: no terminal signals
    os.kill(proc.pid, signal.SIGINT)  # ignored
    for i in range(20):
        log.write("/vehicle/attitude", dict(ATT, t_s=i * 0.004), 1000 + i)
    assert log.flush(10.0) and proc.poll() is None
    os.close(log._wfd)  # as when the daemon dies: end of file on the pipe
    log._wfd = -1
    assert proc.wait(20) == 0
    with open_log(p) as r:
        assert r.complete and r.message_count("/vehicle/attitude") == 20


def test_write_does_no_encoding_or_file_work_in_the_callers_process(tmp_path, monkeypatch):
    """The caller's cost: no thread of ours, no JSON, no MCAP, no compression in this process,
    and a bounded number of function calls per write() (counted, not timed: timings are in
    bench/bench_flightlog.py)."""
    import mcap.writer

    p = tmp_path / "x.mcap"
    threads = threading.active_count()
    log = FlightLog(p, {"config": "a: 1"})
    assert threading.active_count() == threads

    def forbidden(*a, **k):
        raise AssertionError("encoding/MCAP work in the caller's process")

    for cls, name in [(mcap.writer.Writer, "add_message"), (mcap.writer.Writer, "flush"),
                      (json.JSONEncoder, "encode"), (json.JSONEncoder, "iterencode")]:
        monkeypatch.setattr(cls, name, forbidden)
    calls = 0

    def count(frame, event, arg):
        nonlocal calls
        calls += event in ("call", "c_call")

    msgs = [dict(ATT, t_s=i * 0.004) for i in range(200)]
    sys.setprofile(count)
    try:
        for i, m in enumerate(msgs):
            log.write("/vehicle/attitude", m, 1000 + i)
            log.write_raw("tx", b"\xfd\x09" + bytes(20), 1000 + i)
    finally:
        sys.setprofile(None)
    # write -> _put -> index x2, pickle.dumps, pack, os.write, lock enter/exit (+ bytes() raw)
    assert calls / 400 <= 12, calls / 400
    s = log.finish()
    monkeypatch.undo()
    assert s.messages_written == 400 and s.error is None
    with open_log(p) as r:
        assert [m.data for m in r.messages("/vehicle/attitude")] == msgs
        assert r.message_count("/mavlink/tx") == 200


def test_unencodable_messages_are_dropped_and_counted(tmp_path):
    class Opaque:
        pass

    p = tmp_path / "x.mcap"
    with FlightLog(p) as log:
        assert not log.write("/vehicle/attitude", dict(ATT, roll_rad=Opaque()), 1)  # here
        assert log.write("/vehicle/attitude", dict(ATT, roll_rad=b"\x00"), 2)  # in the writer
        assert log.write("/vehicle/attitude", ATT, 3)
    s = log.stats()
    assert (s.messages_written, s.messages_dropped, s.encode_errors) == (1, 2, 2)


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


def _wait_count(p: Path, n: int, timeout: float) -> None:
    """The daemon still lives: wait until the file holds all ``n`` messages (periodic flush)."""
    deadline = time.monotonic() + timeout
    count = -1
    while count != n:  # wait on the condition
        assert time.monotonic() < deadline, f"only {count} of {n} messages reached the file"
        try:
            with open_log(p) as r:
                count = r.message_count()
        except LogError:   # the file is being written
            count = -1
        if count != n:
            time.sleep(0.02)  # polling the condition (another process writes the file)


def _wait_complete(p: Path, timeout: float) -> None:
    """The daemon is dead; its writer process reads the rest of the pipe and ends the file."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            with open_log(p) as r:
                if r.complete:
                    return
        except LogError:
            pass
        assert time.monotonic() < deadline, f"{p} not completed within {timeout} s"
        time.sleep(0.02)  # polling the condition (another process writes the file)


def test_kill_9_after_periodic_flush_leaves_every_message_readable(tmp_path):
    """The child writes 8 s of flight and idles; only the timer flush puts it on disk. After
    SIGKILL of the child (the daemon) its writer process completes the file: our reader and the
    mcap library's indexed and sequential readers read every message, with a summary."""
    from mcap.reader import make_reader
    from mcap.records import Footer, Message
    from mcap.stream_reader import StreamReader

    p = tmp_path / "killed.mcap"
    proc = _start_child(p, "timer")
    try:
        n = int(_readline(proc, 30).split()[1])
        _wait_count(p, n, 20)
        with open_log(p) as r:
            assert r.truncated  # while the daemon lives: flushed chunks, no summary yet
    finally:
        _kill(proc)
    _wait_complete(p, 20)
    events = list(fx.flight_events(12.0))[:n]
    with open_log(p) as r:
        assert r.complete and not r.truncated and r.corrupt is None
        got = list(r.iter_messages())
        assert r.metadata["experiment"]["name"] == "long_sweep"
    assert len(got) == n
    _assert_prefix(got, events)
    with open(p, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == n
        assert sum(1 for _ in reader.iter_messages()) == n
    with open(p, "rb") as fh:  # the library's sequential reader: every record, to the footer
        recs = list(StreamReader(fh).records)
    assert sum(isinstance(rec, Message) for rec in recs) == n and isinstance(recs[-1], Footer)


def test_kill_9_mid_write_keeps_everything_handed_over_and_never_more_than_was_written(tmp_path):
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
    _wait_complete(p, 20)
    events = list(fx.flight_events(12.0))
    with open_log(p) as r:
        assert r.complete and r.corrupt is None
        got = list(r.iter_messages())
    assert len(got) >= flushed
    _assert_prefix(got, events)


def test_the_log_is_ready_at_the_writers_first_report(tmp_path):
    # GIVEN a writer that reports once at start (header and metadata written) and then once per
    # flush interval (1 s here)
    from antx_offboard.flightlog.writer import FlightLog

    log = FlightLog(tmp_path / "ready.mcap", metadata={"m": {"k": "v"}},
                    config=LogConfig(flush_interval_s=1.0))
    try:
        # THEN the constructor returned on the first report: nothing else is waiting on the
        # status pipe. Before, it read the first, waited again, and returned when the second
        # (the flush tick's) had arrived unread: one flush interval of every flight's start-up
        import select

        readable, _, _ = select.select([log._sfd], [], [], 0)
        assert readable == [] and log._reports == 1
    finally:
        log.close()
