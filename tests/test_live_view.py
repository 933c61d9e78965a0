"""Live view: a real WebSocket client speaking the Foxglove WebSocket protocol to ``LiveView``.

The client is written here from the protocol spec (foxglove/ws-protocol ``docs/spec.md``; the
``foxglove.sdk.v1`` subprotocol foxglove-sdk serves is that protocol under a new name): JSON text
frames ``serverInfo`` / ``advertise`` from the server and ``subscribe`` from the client, binary
``messageData`` frames ``u8 opcode 0x01 | u32 subscription id | u64 log time [ns] | payload``,
little-endian. No maintained Python client of the protocol exists, hence by hand.
"""

from __future__ import annotations

import asyncio
import json
import math
import re
import socket
import struct
import threading
from dataclasses import replace
from pathlib import Path
from typing import Any, ClassVar

import flightlog_fixtures as fx
import pytest
from websockets.sync.client import connect

from antx_offboard.errors import UsageError
from antx_offboard.flightlog.live import DEFAULT_HOST, LiveView, TeeLog
from antx_offboard.flightlog.schemas import (
    ATTITUDE,
    LOCAL_POSITION,
    PHASE,
    SCHEMAS,
)

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "configs" / "foxglove" / "antx-offboard.json"
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01
_HDR = struct.Struct("<BIQ")


class FoxgloveClient:
    """The client side of the Foxglove WebSocket protocol, as much as a viewer needs."""

    def __init__(self, url: str, timeout_s: float = 10.0) -> None:
        self.ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout_s,
                          max_size=None).__enter__()  # left by close()
        self.timeout_s = timeout_s
        self.server_info: dict[str, Any] = {}
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> advertised channel
        self._next_sub = 1
        self._subs: dict[int, str] = {}  # subscription id -> topic

    def handshake(self, topics: set[str]) -> None:
        """Read serverInfo and the advertisements until every topic in ``topics`` is known."""
        while not self.server_info or not topics <= set(self.channels):
            self._handle(self.ws.recv(timeout=self.timeout_s))

    def _handle(self, frame: str | bytes) -> tuple[str, int, dict[str, Any]] | None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "serverInfo":
                self.server_info = msg
            elif msg["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in msg["channels"]})
            return None
        op, sub, log_time = _HDR.unpack_from(frame)
        if op != MESSAGE_DATA:
            return None
        return self._subs[sub], log_time, json.loads(frame[_HDR.size:])

    def subscribe(self, topic: str) -> int:
        sub, self._next_sub = self._next_sub, self._next_sub + 1
        self._subs[sub] = topic
        self.ws.send(json.dumps({"op": "subscribe",
                                 "subscriptions": [{"id": sub,
                                                    "channelId": self.channels[topic]["id"]}]}))
        return sub

    def message(self, timeout_s: float | None = None) -> tuple[str, int, dict[str, Any]]:
        """The next messageData: (topic, log time [ns], decoded payload)."""
        while True:
            got = self._handle(self.ws.recv(timeout=timeout_s or self.timeout_s))
            if got is not None:
                return got

    def close(self) -> None:
        self.ws.close()


def _attitude(t_s: float, roll: float = 0.1) -> dict[str, Any]:
    return {"t_s": t_s, "roll_rad": roll, "pitch_rad": -0.05, "yaw_rad": 1.5,
            "p_rad_s": 0.01, "q_rad_s": -0.02, "r_rad_s": 0.0}


@pytest.fixture
def live():
    lv = LiveView()
    lv.start(port=0)
    yield lv
    lv.stop()


@pytest.fixture
def client(live):
    c = FoxgloveClient(live.url)
    c.handshake(set(SCHEMAS))
    yield c
    c.close()


# --------------------------------------------------------------------------- channels and layout


def test_channels_are_the_flight_logs_topics_encodings_and_schemas(live, client):
    assert client.ws.subprotocol == SUBPROTOCOL
    assert client.server_info["name"] == "antx-offboard"
    assert set(client.channels) == set(SCHEMAS)
    for topic, s in SCHEMAS.items():
        ch = client.channels[topic]
        assert ch["encoding"] == "json"
        assert ch["schemaEncoding"] == "jsonschema"
        assert ch["schemaName"] == s.name
        assert ch["schema"].encode() == s.data  # the bytes of the MCAP Schema record


def test_the_bundled_layouts_paths_are_advertised_channels_and_fields(client):
    # Foxglove message paths: "/topic.field" (or the bare topic, for Raw Messages / tables)
    text = LAYOUT.read_text()
    paths = set(re.findall(r'"(/[A-Za-z0-9_/]+(?:\.[A-Za-z0-9_]+)?)"', text))
    assert paths, "no message paths found in the layout"
    topics = {p.split(".", 1)[0] for p in paths}
    assert {ATTITUDE, LOCAL_POSITION} <= topics
    for p in sorted(paths):
        topic, _, fld = p.partition(".")
        assert topic in client.channels, p
        if fld:
            schema = json.loads(client.channels[topic]["schema"])
            assert fld in schema["properties"], p


# --------------------------------------------------------------------------- publishing


def test_a_subscriber_receives_attitude_as_published(live, client):
    # GIVEN a client subscribed to the attitude channel only
    client.subscribe(ATTITUDE)
    assert live.wait_subscribed(ATTITUDE, 10.0)
    # WHEN the local position (not subscribed) and five attitude samples are published
    assert live.publish(LOCAL_POSITION, {"t_s": 0.0}, 1_000) is False
    t0 = 1_765_000_000_000_000_000
    sent = [_attitude(0.004 * k, roll=0.1 * k) for k in range(5)]
    sent[3]["roll_rad"] = math.nan  # JSON has no NaN: null, as in the MCAP log
    for k, m in enumerate(sent):
        assert live.publish(ATTITUDE, m, t0 + 4_000_000 * k) is True
    # THEN the client gets exactly those five, in order, with their log times
    got = [client.message() for _ in sent]
    assert [g[0] for g in got] == [ATTITUDE] * 5
    assert [g[1] for g in got] == [t0 + 4_000_000 * k for k in range(5)]
    assert [g[2]["roll_rad"] for g in got] == [0.0, 0.1, 0.2, None, 0.4]
    assert got[4][2] == sent[4]
    assert all(fx.schema_problems(ATTITUDE, g[2]) == [] for g in got)
    s = live.stats()
    assert (s.published, s.unsubscribed, s.dropped) == (5, 1, 0)


def test_nobody_subscribed_means_nothing_is_encoded(live):
    class Boom(dict):
        def items(self):  # would be called by the JSON encoder
            raise AssertionError("encoded without a subscriber")

    assert live.publish(ATTITUDE, Boom(t_s=0.0), 1) is False
    assert live.stats().unsubscribed == 1 and live.stats().dropped == 0


def test_max_rate_decimates_periodic_topics_but_never_events():
    lv = LiveView(max_rate_hz=50.0)  # at most one per 20 ms of log time
    lv.start(port=0)
    try:
        c = FoxgloveClient(lv.url)
        c.handshake({ATTITUDE, PHASE})
        c.subscribe(ATTITUDE)
        c.subscribe(PHASE)
        assert lv.wait_subscribed(ATTITUDE, 10.0) and lv.wait_subscribed(PHASE, 10.0)
        # 250 Hz for 100 ms: 25 samples, log times 0, 4, ..., 96 ms -> kept 0, 20, 40, 60, 80 ms
        kept = [lv.publish(ATTITUDE, _attitude(k * 0.004), k * 4_000_000) for k in range(25)]
        assert [k for k, ok in enumerate(kept) if ok] == [0, 5, 10, 15, 20]
        phase = {"t_s": 0.0, "experiment": "x", "phase": "settle", "elapsed_s": 0.0}
        assert lv.publish(PHASE, phase, 96_000_001) and lv.publish(PHASE, phase, 96_000_002)
        got = [c.message() for _ in range(7)]
        assert [g[1] for g in got] == [0, 20_000_000, 40_000_000, 60_000_000, 80_000_000,
                                       96_000_001, 96_000_002]
        assert lv.stats().decimated == 20
        c.close()
    finally:
        lv.stop()


# --------------------------------------------------------------------------- binding


def _listening(port: int) -> set[str]:
    """Local addresses listening on TCP ``port`` per /proc/net/tcp{,6} (hex, kernel order)."""
    out = set()
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(name).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.split(":")
            if int(p, 16) == port and state == "0A":  # TCP_LISTEN
                out.add(addr)
    return out


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc/net/tcp")
def test_binds_localhost_by_default_and_another_host_only_when_given():
    assert DEFAULT_HOST == "127.0.0.1"
    with LiveView() as lv:
        port = lv.start(port=0)
        assert lv.host == "127.0.0.1" and lv.url == f"ws://127.0.0.1:{port}"
        # 127.0.0.1 in /proc/net/tcp's little-endian hex; nothing on 0.0.0.0 or :: for it
        assert _listening(port) == {"0100007F"}
    with LiveView() as lv:
        port = lv.start(host="0.0.0.0", port=0)
        assert _listening(port) == {"00000000"}


def test_a_port_in_use_is_a_one_line_usage_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(UsageError, match=rf"^live view: cannot serve on 127.0.0.1:{port} \("):
            LiveView().start(port=port)
    for bad in (-1, 70000, "8765", True):
        with pytest.raises(UsageError, match="port must be 0..65535"):
            LiveView().start(port=bad)


# --------------------------------------------------------------------------- never raises


def test_publish_with_the_server_gone_does_not_raise(live, client):
    client.subscribe(ATTITUDE)
    assert live.wait_subscribed(ATTITUDE, 10.0)
    assert live.publish(ATTITUDE, _attitude(0.0), 1)
    client.message()
    # the client vanishes without closing: the publishes still return
    client.ws.socket.shutdown(socket.SHUT_RDWR)
    for k in range(50):
        live.publish(ATTITUDE, _attitude(k * 0.004), 2 + k)
    # the server is stopped underneath the view (not through it)
    live._server.stop()
    for k in range(10):
        live.publish(ATTITUDE, _attitude(k * 0.004), 100 + k)
    # unencodable and unknown-topic messages: dropped and counted, never raised
    before = live.stats().dropped
    live.stop()
    assert live.publish(ATTITUDE, _attitude(1.0), 200) is False
    assert live.publish_raw("rx", b"\xfd\x00", 201) is False
    s = live.stats()
    assert s.dropped == before + 2 and s.last_error == "live view not running"
    live.stop()  # idempotent


def test_unencodable_or_unknown_messages_are_dropped_and_counted(live, client):
    client.subscribe(ATTITUDE)
    assert live.wait_subscribed(ATTITUDE, 10.0)
    assert live.publish(ATTITUDE, {"t_s": object()}, 1) is False
    assert live.publish("/no/such/topic", {"t_s": 0.0}, 2) is False
    assert live.publish(ATTITUDE, _attitude(0.0), -5) is False  # u64 log time
    s = live.stats()
    assert s.dropped == 3 and s.published == 0
    assert live.publish(ATTITUDE, _attitude(0.5), 3) is True
    assert client.message()[1] == 3


# --------------------------------------------------------------------------- tee into the MCAP log


def test_teelog_sends_the_logs_bytes_and_times_live(tmp_path: Path, live, client):
    from mcap.reader import make_reader

    from antx_offboard.flightlog.writer import FlightLog

    client.subscribe(ATTITUDE)
    assert live.wait_subscribed(ATTITUDE, 10.0)
    path = tmp_path / "tee.mcap"
    sent = [_attitude(0.01 * k, roll=-0.3 + 0.1 * k) for k in range(4)]
    with TeeLog(FlightLog(path), live) as log:
        assert log.path == path  # everything but write* is the log's
        for k, m in enumerate(sent):
            assert log.write(ATTITUDE, m, 1_000 + k, 7_000 + k)
        log.write(LOCAL_POSITION, {"t_s": 0.0, **{f: 0.0 for f in SCHEMAS[LOCAL_POSITION].fields
                                                  if f != "t_s"}}, 2_000)
        with pytest.raises(Exception, match="unknown topic"):
            log.write("/no/such/topic", {}, 3_000)  # the log's programming error, as before
    live_msgs = [client.message() for _ in sent]
    with open(path, "rb") as f:
        reader = make_reader(f)
        logged = [(ch.topic, m.log_time, json.loads(m.data), sch)
                  for sch, ch, m in reader.iter_messages(topics=[ATTITUDE])]
    assert [(t, lt, p) for t, lt, p, _ in logged] == live_msgs
    sch = logged[0][3]
    adv = client.channels[ATTITUDE]
    assert (sch.name, sch.encoding, sch.data.decode()) == (adv["schemaName"],
                                                           adv["schemaEncoding"], adv["schema"])


# --------------------------------------------------------------------------- a lockstep flight


class _Collector(threading.Thread):
    """The client, in a thread: subscribes, then collects messageData until the ``SENTINEL``
    phase (messages on one connection arrive in order: everything before it has arrived)."""

    SENTINEL: ClassVar[dict[str, Any]] = {"t_s": 0.0, "experiment": "test", "phase": "sentinel", "elapsed_s": 0.0}

    def __init__(self, url: str, topics: tuple[str, ...]) -> None:
        super().__init__(daemon=True)
        self.client = FoxgloveClient(url)
        self.client.handshake(set(topics))
        for t in topics:
            self.client.subscribe(t)
        self.got: list[tuple[str, int, dict[str, Any]]] = []
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            while True:
                got = self.client.message(timeout_s=120.0)
                if got[2] == self.SENTINEL:
                    break
                self.got.append(got)
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            self.error = exc
        finally:
            self.client.close()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_lockstep_flight_streams_attitude_to_a_subscribed_client(tmp_path: Path):
    # The daemon flies a short doublet against the bundled emulator in lockstep; its FlightLog is
    # wrapped by TeeLog right after it is opened (the wiring proposed for fly/serve --live).
    from mcap.reader import make_reader

    from antx_offboard.files import load_config, load_experiment, load_model
    from antx_offboard.paths import default_model_path
    from antx_offboard.runtime.daemon import Daemon, FlyOptions

    exp = tmp_path / "short_doublet.yaml"  # a 2.5 s experiment keeps the flight short
    exp.write_text("name: short_doublet\ndescription: live-view test\naxis: longitudinal\n"
                   "channel: u\ninjection: reference\nsignal: {type: doublet, pulse_s: 0.5}\n"
                   "amplitude: 0.3\nsettle_s: 0.5\nrecover_s: 1.0\n")
    cfg = load_config(None)
    cfg = replace(cfg, controller=replace(cfg.controller, rate_hz=100.0))
    opts = FlyOptions(
        config=cfg, model=load_model(default_model_path()), model_path=str(default_model_path()),
        experiment=load_experiment(str(exp)), connect=None, takeoff=True, land=False,
        altitude_m=2.0, lockstep=True, log_dir=tmp_path,
        emulator_args=("--seed", "1", "--gcs-port", str(_free_udp_port())), display=False,
        emulator_model=str(default_model_path()),
    )
    with LiveView() as live:
        live.start(port=0)
        collector = _Collector(live.url, (ATTITUDE, PHASE))
        assert live.wait_subscribed(ATTITUDE, 10.0) and live.wait_subscribed(PHASE, 10.0)
        collector.start()

        class LiveDaemon(Daemon):
            async def startup(self) -> None:
                await super().startup()
                self.log = TeeLog(self.log, live)

        summary = asyncio.run(LiveDaemon(opts).run())
        stats = live.stats()
        assert live.publish(PHASE, _Collector.SENTINEL, 1)
        collector.join(60.0)
    assert not collector.is_alive() and collector.error is None, collector.error
    assert summary["outcome"] == "completed", summary

    with open(summary["log"], "rb") as f:
        logged = [(ch.topic, m.log_time, json.loads(m.data))
                  for _s, ch, m in make_reader(f).iter_messages(topics=[ATTITUDE, PHASE])]
    live_att = [g for g in collector.got if g[0] == ATTITUDE]
    log_att = [g for g in logged if g[0] == ATTITUDE]
    # the tee starts after startup() (which already receives telemetry) and the live view
    # outlives the log: every logged sample from the first live one on went out live, in order,
    # with the log's bytes and log time; what came after the log closed is later than its end
    first = live_att[0][1]
    tail = [g for g in log_att if g[1] >= first]
    # take-off, climb and a 2.5 s experiment at 100 Hz: hundreds of attitude samples
    assert len(tail) > 300 and len(log_att) - len(tail) < 200, (len(tail), len(log_att))
    assert live_att[:len(tail)] == tail
    assert all(g[1] > log_att[-1][1] for g in live_att[len(tail):])
    phases = [g[2]["phase"] for g in collector.got if g[0] == PHASE]
    assert {"settle", "excite", "recover", "done"} <= set(phases)
    assert stats.dropped == 0 and stats.published == len(collector.got)
