"""The flight-log reader against mcap's own reader.

Complete files are opened with mcap's SeekingReader; the hand-written walker (kept for files
cut short, which mcap cannot open, and for the bulk per-chunk paths) must give exactly the
messages mcap gives: same topics, times, sequence numbers and payload bytes, in file order.
"""

from __future__ import annotations

import flightlog_fixtures as fx
import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader

from antx_offboard.flightlog.reader import open_log


@pytest.fixture(scope="module")
def flight():
    return fx.cached_flight()


def _mcap_messages(path) -> list[tuple[str, int, int, int, bytes]]:
    """The reference: mcap's reader, in file order."""
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data))
                for _s, ch, m in make_reader(f).iter_messages(log_time_order=False)]


def _ours(log, **kw) -> list[tuple[str, int, int, int, bytes]]:
    return [(m.topic, m.log_time_ns, m.publish_time_ns, m.sequence, bytes(m.data))
            for m in log.iter_messages(decode=False, **kw)]


def _batches(log) -> dict[str, list[tuple[int, int, int, bytes]]]:
    out: dict[str, list[tuple[int, int, int, bytes]]] = {}
    for b in log.iter_batches():
        out.setdefault(b.topic, []).extend(
            zip(b.log_time_ns, b.publish_time_ns, b.sequence, map(bytes, b.payloads), strict=True))
    return out


def _per_topic(msgs) -> dict[str, list[tuple[int, int, int, bytes]]]:
    out: dict[str, list[tuple[int, int, int, bytes]]] = {}
    for t, *rest in msgs:
        out.setdefault(t, []).append(tuple(rest))
    return out


def test_complete_file_walker_and_mcap_reader_give_identical_messages(flight):
    ref = _mcap_messages(flight.path)
    # the reference holds what the fixture wrote (a non-trivial file)
    assert len(ref) == len(flight.events) > 10_000
    with open_log(flight.path) as by_mcap, open_log(flight.path, use_mcap=False) as walked:
        assert (by_mcap.opened_by, walked.opened_by) == ("mcap", "walker")
        assert by_mcap.complete and walked.complete
        assert _ours(by_mcap) == ref
        assert _ours(walked) == ref
        # the bulk path (tables) and the per-channel counts, on both
        assert _batches(by_mcap) == _batches(walked) == _per_topic(ref)
        assert ({t: c.message_count for t, c in by_mcap.channels.items()}
                == {t: c.message_count for t, c in walked.channels.items()}
                == {t: len(v) for t, v in _per_topic(ref).items()})
        assert by_mcap.metadata == walked.metadata and by_mcap.metadata["experiment"]
        assert by_mcap.topics == walked.topics
        assert (by_mcap.start_time_ns, by_mcap.end_time_ns) == (walked.start_time_ns,
                                                                walked.end_time_ns)
        assert by_mcap.schema_for("/vehicle/attitude") == walked.schema_for("/vehicle/attitude")
        # one topic, decoded
        att = [m for m in ref if m[0] == "/vehicle/attitude"]
        assert [m.data for m in by_mcap.messages("/vehicle/attitude")] == [
            m.data for m in walked.messages("/vehicle/attitude")]
        assert len(att) == len(by_mcap.messages("/vehicle/attitude"))
        assert by_mcap.last_message("/vehicle/attitude") == walked.last_message(
            "/vehicle/attitude")
        # walk_messages (identify's motor outputs): messages() by the walker, on both
        for topic in ("/vehicle/attitude", "/command", "/vehicle/status"):
            expected = by_mcap.messages(topic)
            assert len(expected) == sum(1 for m in ref if m[0] == topic) > 0
            assert by_mcap.walk_messages(topic) == walked.walk_messages(topic) == expected
        assert by_mcap.bad_messages == walked.bad_messages == 0


@pytest.mark.parametrize("fraction", [0.3, 0.55, 0.9])
def test_walker_recovers_a_truncated_file_that_mcap_cannot_open(flight, tmp_path, fraction):
    ref = _mcap_messages(flight.path)
    data = flight.path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    # mcap's own reader cannot read it (no footer: it takes the bytes at the end for one)
    with open(cut, "rb") as f, pytest.raises(McapError):
        list(make_reader(f).iter_messages(log_time_order=False))
    with open_log(cut) as log:
        assert log.opened_by == "walker" and log.truncated
        got = _ours(log)
    # what it recovers is exactly a non-empty prefix of the complete file's messages
    assert 0 < len(got) < len(ref)
    assert got == ref[: len(got)]


def test_a_chunk_mcap_rejects_is_skipped_and_counted_and_the_rest_read(tmp_path):
    # GIVEN a complete file with one byte flipped inside its second chunk's data
    f = fx.write_flight(tmp_path / "c.mcap", seconds=4.0, raw=False)
    with open_log(f.path) as log:
        chunk = log._items[1]
        ref = _ours(log)
    data = bytearray(f.path.read_bytes())
    data[chunk.data_off + chunk.data_len // 2] ^= 0xFF
    f.path.write_bytes(bytes(data))
    # WHEN it is read: mcap's reader rejects the chunk, the walker takes over
    with open_log(f.path) as log:
        assert log.opened_by == "mcap"
        got = _ours(log)
        assert log.corrupt_chunks == 1
    # THEN every message of the other chunks, in order
    assert 0 < len(got) < len(ref) and all(m in ref for m in got)
    assert got == [m for m in ref if m in set(got)]


def test_walk_messages_reads_what_json_reads_and_counts_what_it_cannot(tmp_path):
    # GIVEN a log written by mcap's own writer: valid JSON, a NaN literal (Python's json reads
    # it, orjson refuses it) and a payload that is not JSON at all
    import math

    from mcap.writer import Writer

    path = tmp_path / "odd.mcap"
    payloads = [b'{"x": 1.5, "n": [1, 2]}', b'{"x": NaN}', b"{not json", b'{"x": -0.0}']
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        cid = w.register_channel("/odd", "json", sid)
        for i, p in enumerate(payloads):
            w.add_message(cid, log_time=i, data=p, publish_time=i, sequence=i)
        w.finish()
    with open_log(path) as log:
        # WHEN one topic is read by the walker and by mcap's reader
        walked, ref = log.walk_messages("/odd"), log.messages("/odd")
        # THEN the same three messages (the NaN read as json reads it), the one not JSON counted
        assert [m.sequence for m in walked] == [m.sequence for m in ref] == [0, 1, 3]
        assert walked[0] == ref[0] and walked[0].data == {"x": 1.5, "n": [1, 2]}
        assert math.isnan(walked[1].data["x"]) and math.isnan(ref[1].data["x"])
        assert math.copysign(1.0, walked[2].data["x"]) == -1.0
        assert log.bad_messages == 2          # once by each reading
