"""MAVLink 2 signing (issue 14 part 1): key files, the daemon's codec, the emulator's gate, a
signed flight end to end.

Signatures are checked against the spec's formula computed here with hashlib
(https://mavlink.io/en/guide/message_signing.html: the first 6 bytes of
SHA-256(secret_key + header + payload + CRC + link_id + timestamp)), never against the code's
own output; time stamps against the spec's epoch (2015-01-01 00:00:00 UTC) by hand.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from e2e import ENV, EmulatorProcess, free_udp_port, read_log, run_fly
from mav_client import MavClient
from pymavlink.dialects.v20 import common as M  # a third-party peer, not our link

from antx_offboard.cli import main
from antx_offboard.errors import ConfigError
from antx_offboard.link.codec import Codec
from antx_offboard.link.framing import iter_frames
from antx_offboard.link.signing import SigningConfig, load_key, load_signing, signing_timestamp

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))


def _key_file(tmp_path: Path, key: bytes = KEY, mode: int = 0o600, name: str = "key") -> Path:
    p = tmp_path / name
    p.write_text(key.hex() + "\n")
    os.chmod(p, mode)
    return p


def _spec_signature(key: bytes, frame: bytes) -> bytes:
    """The spec's signature of a whole signed frame: over everything up to (not including) the
    6 signature bytes, i.e. header + payload + CRC + link id + 6-byte time stamp."""
    return hashlib.sha256(key + frame[:-6]).digest()[:6]


def _signed_fields(frame: bytes) -> tuple[int, int]:
    """(link id, time stamp) of a signed MAVLink 2 frame."""
    link_id = frame[-13]
    ts = int.from_bytes(frame[-12:-6], "little")
    return link_id, ts


def _peer(key: bytes | None, sysid: int = 255, compid: int = 190, link_id: int = 7,
          ts: int | None = None) -> M.MAVLink:
    """A pymavlink endpoint (a ground station or an attacker), signing with ``key`` if given."""
    mav = M.MAVLink(None, sysid, compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.timestamp = signing_timestamp(time.time_ns()) if ts is None else ts
        mav.signing.sign_outgoing = True
    return mav


def _pack(mav: M.MAVLink, msg) -> bytes:
    buf = msg.pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return buf


# --------------------------------------------------------------------------- key files and time stamps


def test_signing_timestamp_is_10us_units_since_2015_utc():
    # 2015-01-01 00:00:00 UTC = 1420070400 s after the Unix epoch (45 years incl. 11 leap days)
    assert (45 * 365 + 11) * 86400 == 1_420_070_400
    assert signing_timestamp(1_420_070_400 * 10**9) == 0
    assert signing_timestamp(1_420_070_401 * 10**9) == 100_000          # 1 s = 100000 x 10 us
    assert signing_timestamp(1_420_070_400 * 10**9 + 25_000) == 2       # 25 us -> 2 (floor)
    assert signing_timestamp(0) == 0                                     # before 2015: clipped
    # now: within a few seconds of the wall clock, and it fits in 48 bits
    now = (time.time() - 1_420_070_400) * 1e5
    assert abs(load_signing_now() - now) < 5e5 and load_signing_now() < 1 << 48


def load_signing_now() -> int:
    from antx_offboard.link.signing import timestamp_now

    return timestamp_now()


def test_key_file_0600_is_read(tmp_path: Path):
    assert load_key(_key_file(tmp_path)) == KEY
    p = tmp_path / "upper"
    p.write_text(KEY.hex().upper())                  # no newline, upper case: fine
    os.chmod(p, 0o600)
    assert load_key(p) == KEY
    cfg = load_signing(_key_file(tmp_path), link_id=4)
    assert cfg.key == KEY and cfg.link_id == 4 and cfg.require_signed
    assert KEY.hex() not in repr(cfg)


@pytest.mark.parametrize(("mode", "content", "needle"), [
    (0o644, KEY.hex(), "mode 0644"),
    (0o640, KEY.hex(), "mode 0640"),
    (0o604, KEY.hex(), "mode 0604"),
    (0o620, KEY.hex(), "mode 0620"),
    (0o600, KEY.hex()[:-2], "got 62"),
    (0o600, KEY.hex() + "00", "got 66"),
    (0o600, "zz" + KEY.hex()[2:], "not hexadecimal"),
    (0o600, KEY.hex() + "\n" + KEY.hex(), "got 2 lines"),
    (0o600, "", "got 0 lines"),
])
def test_bad_key_file_is_refused_naming_file_and_reason(tmp_path: Path, mode, content, needle):
    p = tmp_path / "k"
    p.write_text(content)
    os.chmod(p, mode)
    with pytest.raises(ConfigError) as e:
        load_key(p)
    msg = str(e.value)
    assert str(p) in msg and needle in msg and "\n" not in msg, msg
    with pytest.raises(ConfigError, match="No such file"):
        load_key(tmp_path / "missing")


@pytest.mark.parametrize("mode", [0o644, 0o640])
@pytest.mark.parametrize("command", [
    ["fly", "--experiment", "doublet_u", "--lockstep"],
    ["emulate", "--lockstep"],
    ["serve"],
])
def test_fly_emulate_serve_refuse_a_group_or_world_readable_key(tmp_path: Path, capsys, command, mode):
    key = _key_file(tmp_path, mode=mode)
    rc = main([*command, "--signing-key", str(key), *(["--log-dir", str(tmp_path)] if command[0] != "emulate" else [])])
    err = capsys.readouterr().err
    assert rc != 0
    assert err.count("\n") == 1 and str(key) in err and f"mode {mode:04o}" in err, err
    assert "Traceback" not in err
    assert not list(tmp_path.glob("*.mcap")), "nothing flown"


def test_emulate_process_refuses_world_readable_key_in_one_line(tmp_path: Path):
    key = _key_file(tmp_path, mode=0o644)
    p = subprocess.run([sys.executable, "-m", "antx_offboard", "emulate", "--signing-key", str(key),
                        "--bind-offboard-port", "0", "--bind-gcs-port", "0",
                        "--offboard-port", str(free_udp_port()), "--gcs-port", str(free_udp_port())],
                       capture_output=True, text=True, timeout=60, env=ENV, stdin=subprocess.DEVNULL,
                       check=False)
    assert p.returncode != 0 and p.stdout == ""               # no "ready": nothing was bound
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and str(key) in lines[0] and "0644" in lines[0], p.stderr


def test_fly_passes_the_key_to_the_bundled_emulator(tmp_path: Path, monkeypatch):
    from antx_offboard.runtime import daemon

    seen = {}
    monkeypatch.setattr(daemon, "fly", lambda opts: seen.setdefault("opts", opts) and 0)
    key = _key_file(tmp_path)
    assert main(["fly", "--experiment", "doublet_u", "--signing-key", str(key), "--no-require-signed",
                 "--log-dir", str(tmp_path)]) == 0
    opts = seen["opts"]
    assert opts.config.link.signing_key == str(key) and opts.config.link.require_signed is False
    i = opts.emulator_args.index("--signing-key")
    assert Path(opts.emulator_args[i + 1]) == key.resolve()


# --------------------------------------------------------------------------- the daemon's codec (pure bytes)


def _codecs(require_signed: bool = True) -> tuple[Codec, Codec]:
    ts = signing_timestamp(time.time_ns())
    daemon = Codec(1, 191, 1, 1, signing=SigningConfig(KEY, 2, require_signed, ts))
    vehicle = Codec(1, 1, 1, 191, signing=SigningConfig(KEY, 0, True, ts))
    return daemon, vehicle


def test_codec_signs_every_frame_as_the_spec_says():
    ts0 = signing_timestamp(time.time_ns())
    c = Codec(1, 191, 1, 1, signing=SigningConfig(KEY, 9, True, ts0))
    frames = [c.encode_heartbeat(), c.encode_rates_target(1234, 0.1, -0.2, 0.3, 0.5),
              c.encode_command_long(176, (1, 4, 3)), *c.encode_statustext("x" * 120)]
    stamps = []
    for f in frames:
        # MAVLink 2, incompat_flags bit 0x01, 13 signature bytes after header + payload + CRC
        assert f[0] == 0xFD and f[2] == 0x01
        assert len(f) == 10 + f[1] + 2 + 13
        assert f[-6:] == _spec_signature(KEY, f)
        link_id, ts = _signed_fields(f)
        assert link_id == 9
        stamps.append(ts)
    # monotonic: strictly increasing, starting at (or just after, by the clock) the initial stamp
    assert all(b > a for a, b in itertools.pairwise(stamps))
    assert ts0 <= stamps[0] < ts0 + 100_000 * 5
    # CRC: the X.25 over header (without magic) + payload + CRC extra, as unsigned frames have
    f = frames[1]
    n = 10 + f[1]
    crc = struct.unpack("<H", f[n:n + 2])[0]
    assert crc == _x25(f[1:n] + bytes((M.MAVLink_set_attitude_target_message.crc_extra,)))


def _x25(data: bytes) -> int:
    """MCRF4XX CRC-16 (the MAVLink checksum), written out from the spec."""
    crc = 0xFFFF
    for b in data:
        tmp = b ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def test_codec_takes_signed_frames_and_refuses_unsigned_wrong_key_and_replay():
    daemon, vehicle = _codecs()
    att = vehicle._pack(vehicle._mav.attitude_encode(100, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
    out = daemon.decode(att, 1, datagram=True)
    assert [type(m).__name__ for m in out] == ["Attitude"] and out[0].roll_rad == pytest.approx(0.1)
    # the same bytes again: a replay (its time stamp is not newer than its stream's last)
    assert daemon.decode(att, 2, datagram=True) == []
    # unsigned, from the vehicle's ids (what the fast path would have decoded)
    plain = Codec(1, 1, 1, 191)
    unsigned = plain._pack(plain._mav.attitude_encode(101, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert daemon.decode(unsigned, 3, datagram=True) == []
    # signed with another key, with a far-future time stamp
    forger = Codec(1, 1, 1, 191, signing=SigningConfig(OTHER_KEY, 0, True, (1 << 48) - 100))
    forged = forger._pack(forger._mav.attitude_encode(102, 0.7, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert daemon.decode(forged, 4, datagram=True) == []
    s = daemon.stats
    assert (s.received, s.unsigned, s.bad_signature, s.replayed) == (1, 1, 1, 1)
    assert s.bad_data == 0 and s.bad_crc == 0 and s.duplicate == 0
    # the forged frame did not move the stream's time stamp (pymavlink alone would store it
    # before comparing signatures and lock the genuine vehicle out): the next genuine one passes
    att2 = vehicle._pack(vehicle._mav.attitude_encode(110, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert [m.roll_rad for m in daemon.decode(att2, 5, datagram=True)] == [pytest.approx(0.2)]
    # and its counters show up in the link statistics by name
    from antx_offboard.link.vehicle_link import LinkStats

    assert {"unsigned", "bad_signature", "replayed"} <= set(LinkStats.__dataclass_fields__)


def test_codec_replay_inside_a_datagram_and_across_a_stream_of_bytes():
    daemon, vehicle = _codecs()
    a = vehicle._pack(vehicle._mav.heartbeat_encode(2, 12, 0, 0, 4))
    b = vehicle._pack(vehicle._mav.heartbeat_encode(2, 12, 0, 0, 4))
    # b then a: a's time stamp is older than b's on the same (link, sysid, compid) stream
    out = daemon.decode(b + a, 1, datagram=True)
    assert len(out) == 1 and daemon.stats.replayed == 1
    # a stream transport (TCP) cut anywhere still refuses the replay
    out = daemon.decode(b[:7], 2) + daemon.decode(b[7:], 3)
    assert out == [] and daemon.stats.replayed == 2


def test_codec_not_required_takes_unsigned_but_never_a_wrong_signature():
    daemon, _vehicle = _codecs(require_signed=False)
    plain = Codec(1, 1, 1, 191)
    assert len(daemon.decode(plain.encode_heartbeat(), 1, datagram=True)) == 1
    forger = Codec(1, 1, 1, 191, signing=SigningConfig(OTHER_KEY, 0, True, 1000))
    assert daemon.decode(forger.encode_heartbeat(), 2, datagram=True) == []
    assert (daemon.stats.unsigned, daemon.stats.bad_signature) == (0, 1)
    # what we send is signed all the same
    f = daemon.encode_heartbeat()
    assert f[2] & 0x01 and f[-6:] == _spec_signature(KEY, f)


def test_codec_time_stamp_follows_the_clock_and_never_goes_back():
    clock = [5_000_000]
    c = Codec(1, 191, signing=SigningConfig(KEY, 0, True, 1_000), signing_clock=lambda: clock[0])
    ts = [_signed_fields(c.encode_heartbeat())[1]]
    ts.append(_signed_fields(c.encode_heartbeat())[1])      # same clock: +1 per frame
    clock[0] = 9_000_000                                       # the clock moves on
    ts.append(_signed_fields(c.encode_heartbeat())[1])
    clock[0] = 100                                             # and jumps back (NTP, a bad RTC)
    ts.append(_signed_fields(c.encode_heartbeat())[1])
    assert ts == [5_000_000, 5_000_001, 9_000_000, 9_000_001]


def test_codec_without_a_key_is_unchanged():
    c = Codec(1, 191)
    f = c.encode_heartbeat()
    assert f[2] == 0 and len(f) == 10 + f[1] + 2
    assert c.signing is None and c.stats.unsigned == 0


# --------------------------------------------------------------------------- the emulator's gate (UDP)


@pytest.fixture
def signed_emulator(tmp_path: Path):
    """A real-time emulator thread with the key, and a client on its offboard link."""
    from antx_offboard.emulator import EmulatorConfig, EmulatorThread

    client = MavClient(sysid=255, compid=190, name="gcs-like")
    cfg = EmulatorConfig(lockstep=False, rate_hz=100.0, seed=2, signing_key=str(_key_file(tmp_path)),
                         offboard_port=client.port, gcs_port=free_udp_port(),
                         bind_offboard_port=0, bind_gcs_port=0)
    emu = EmulatorThread(cfg).start()
    client.connect(emu.ports["offboard"])
    try:
        yield emu, client
    finally:
        emu.stop()
        client.close()


def _arm_cmd():
    return M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0)


def _acks(client: MavClient, since: int) -> list:
    return [m for m in client.messages("COMMAND_ACK", since) if m.command == M.MAV_CMD_COMPONENT_ARM_DISARM]


def _probe(client: MavClient, good: M.MAVLink) -> None:
    """A signed PING answered by the emulator: every datagram sent before it was processed."""
    since = client.mark()
    client.send_raw(_pack(good, M.MAVLink_ping_message(12345, 7, 0, 0)))
    client.wait_type("PING", lambda m: m.time_usec == 12345, timeout=10, since=since)


def _link_stats(emu) -> dict:
    return emu.stats()["links"]["offboard"]


def test_emulator_signs_what_it_sends(signed_emulator):
    emu, client = signed_emulator
    raw = []
    client.parser.set_callback(lambda m: raw.append(bytes(m.get_msgbuf())))
    client.wait_type("ATTITUDE", timeout=10)
    client.wait_type("HEARTBEAT", timeout=10)
    frames = list(raw)
    assert len(frames) > 5
    for f in frames:
        assert f[0] == 0xFD and f[2] & 0x01, f[:10].hex()
        assert f[-6:] == _spec_signature(KEY, f)
        assert _signed_fields(f)[0] == 0                     # the offboard link's link id
    stamps = [_signed_fields(f)[1] for f in frames]
    assert all(b > a for a, b in itertools.pairwise(stamps))
    now = signing_timestamp(time.time_ns())
    assert now - 60 * 100_000 < stamps[-1] < now + 60 * 100_000   # with the clock, +-1 min
    assert emu.stats()["signing"] is True


def test_emulator_ignores_and_counts_unsigned_and_wrongly_signed_commands(signed_emulator):
    emu, client = signed_emulator
    good = _peer(KEY, link_id=3)
    unsigned = _peer(None, sysid=254)
    wrong = _peer(OTHER_KEY, sysid=253)
    client.wait_type("HEARTBEAT", timeout=10)
    since = client.mark()
    base = _link_stats(emu)
    # WHEN an unsigned sender and one with the wrong key arm and command the vehicle
    for mav in (unsigned, wrong):
        client.send_raw(_pack(mav, _arm_cmd()))
        client.send_raw(_pack(mav, M.MAVLink_set_attitude_target_message(
            10, 1, 1, 128, [1, 0, 0, 0], 0.5, 0.0, 0.0, 0.9)))
        client.send_raw(_pack(mav, M.MAVLink_set_mode_message(1, 1, 3 << 16)))
        client.send_raw(_pack(mav, M.MAVLink_param_set_message(1, 1, b"MPC_THR_HOVER", 0.9, 9)))
        client.send_raw(_pack(mav, M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)))
    _probe(client, good)
    s = _link_stats(emu)
    # THEN nothing happened: no ACK, not armed, no setpoint, mode and parameter unchanged
    assert _acks(client, since) == []
    v = emu.vehicle()
    assert v["armed"] is False
    assert s["setpoints"] == base["setpoints"] and s["commands"] == base["commands"]
    assert emu.call(lambda e: e.core.vehicle.params.get("MPC_THR_HOVER").value) != pytest.approx(0.9)
    # and it was counted by kind: 4 unsigned (its HEARTBEAT passes), 5 wrongly signed (a wrong
    # signature is refused whatever the message)
    assert s["unsigned"] - base["unsigned"] == 4
    assert s["bad_signature"] - base["bad_signature"] == 5
    assert s["rx_bad"] == base["rx_bad"]
    hb = s["rx_by_type"].get("HEARTBEAT", 0) - base["rx_by_type"].get("HEARTBEAT", 0)
    assert hb == 1   # the unsigned one (PX4 takes HEARTBEAT unsigned); the wrongly signed one not
    # WHEN the holder of the key sends the same command: the vehicle reacts (the test can fail)
    since = client.mark()
    client.send_raw(_pack(good, _arm_cmd()))
    ack = client.wait_type("COMMAND_ACK", lambda a: a.command == M.MAV_CMD_COMPONENT_ARM_DISARM,
                           timeout=10, since=since)
    assert ack.result == M.MAV_RESULT_ACCEPTED and emu.vehicle()["armed"] is True


def test_emulator_refuses_a_replayed_signed_frame(signed_emulator):
    emu, client = signed_emulator
    good = _peer(KEY, link_id=3)
    client.wait_type("HEARTBEAT", timeout=10)
    frame = _pack(good, _arm_cmd())
    since = client.mark()
    client.send_raw(frame)
    client.wait_type("COMMAND_ACK", timeout=10, since=since)
    assert emu.vehicle()["armed"] is True
    disarm = _pack(good, M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                        0, 21196, 0, 0, 0, 0, 0))
    since = client.mark()
    client.send_raw(disarm)
    client.wait_type("COMMAND_ACK", timeout=10, since=since)
    assert emu.vehicle()["armed"] is False
    base = _link_stats(emu)
    # WHEN the captured ARM frame is sent again verbatim
    since = client.mark()
    client.send_raw(frame)
    _probe(client, good)
    # THEN it is refused and counted, and the vehicle stays disarmed
    assert _acks(client, since) == []
    assert emu.vehicle()["armed"] is False
    s = _link_stats(emu)
    assert s["replayed"] - base["replayed"] == 1 and s["bad_signature"] == base["bad_signature"]
    # on the other link too: one replay table for both links (as PX4)
    gcs_port = emu.ports["gcs"]
    client.sock.sendto(frame, ("127.0.0.1", gcs_port))
    _probe(client, good)
    assert emu.stats()["links"]["gcs"]["replayed"] == 1


def test_setup_signing_sets_the_key_and_time_stamp(tmp_path: Path):
    from antx_offboard.emulator import EmulatorConfig, EmulatorThread

    # an emulator without a key takes everything, and SETUP_SIGNING (signing off: first setup)
    client = MavClient(sysid=255, compid=190, name="gcs-like")
    cfg = EmulatorConfig(lockstep=False, rate_hz=100.0, seed=2, offboard_port=client.port,
                         gcs_port=free_udp_port(), bind_offboard_port=0, bind_gcs_port=0)
    with EmulatorThread(cfg) as emu:
        client.connect(emu.ports["offboard"])
        try:
            client.wait_type("HEARTBEAT", timeout=10)
            assert emu.stats()["signing"] is False
            ts = signing_timestamp(time.time_ns()) + 3_600 * 100_000      # an hour ahead
            client.send(M.MAVLink_setup_signing_message(1, 1, list(KEY), ts))
            raw = []
            client.parser.set_callback(lambda m: raw.append(bytes(m.get_msgbuf())))
            good = _peer(KEY, link_id=3, ts=ts)
            _probe(client, good)                   # a signed PING is answered: the key is set
            assert emu.stats()["signing"] is True
            signed = [f for f in raw if f[2] & 0x01]
            assert signed and all(f[-6:] == _spec_signature(KEY, f) for f in signed)
            assert min(_signed_fields(f)[1] for f in signed) >= ts     # the stamp set, not now
            # now an unsigned SETUP_SIGNING (another key) is refused: the key stays
            client.send(M.MAVLink_setup_signing_message(1, 1, list(OTHER_KEY), ts + 10**6))
            # and an unsigned command too
            since = client.mark()
            client.send(_arm_cmd())
            _probe(client, good)
            assert _acks(client, since) == [] and emu.vehicle()["armed"] is False
            assert _link_stats(emu)["unsigned"] == 2
            # a signed blank key turns signing off again
            client.send_raw(_pack(good, M.MAVLink_setup_signing_message(1, 1, [0] * 32, 0)))
            since = client.mark()
            client.send(_arm_cmd())
            assert client.wait_type("COMMAND_ACK", timeout=10, since=since).result == M.MAV_RESULT_ACCEPTED
            assert emu.stats()["signing"] is False
        finally:
            client.close()


# --------------------------------------------------------------------------- end to end


def test_signed_daemon_and_emulator_fly_in_lockstep_and_the_wire_is_signed(tmp_path: Path):
    key = _key_file(tmp_path)
    ours, gcs_port = free_udp_port(), free_udp_port()
    emu = EmulatorProcess(ours, gcs_port, ("--lockstep", "--seed", "3", "--signing-key", str(key), "--control-stdin"),
                          stdin=True).start()
    try:
        assert emu.ready["signing"] is True
        r = run_fly("--experiment", "doublet_u", "--connect", f"udpin://127.0.0.1:{ours}", "--takeoff",
                    "--lockstep", "--no-land", "--signing-key", str(key), log_dir=tmp_path, timeout_s=240)
        emu.send_line("stats")
        stats = emu.read_json(30)
        while stats.get("event") != "stats":
            stats = emu.read_json(30)
    finally:
        emu.stop()
        emu.close()
    s = r.summary
    assert r.returncode == 0 and s["outcome"] == "completed", (s, r.stderr[-2000:])
    # the daemon refused nothing: every vehicle frame verified
    assert (s["link"]["unsigned"], s["link"]["bad_signature"], s["link"]["replayed"]) == (0, 0, 0)
    off = stats["links"]["offboard"]
    assert off["setpoints"] > 1000 and off["unsigned"] == 0 and off["bad_signature"] == 0
    assert off["replayed"] == 0
    # the wire, as the flight log recorded it: every frame both ways signed, right signatures
    log = read_log(s["log"], ("/mavlink/rx", "/mavlink/tx"))
    import base64

    counts = {}
    for topic in ("/mavlink/rx", "/mavlink/tx"):
        n = 0
        for _lt, _pub, rec in log[topic]:
            data = base64.b64decode(rec["data_b64"])
            for f in iter_frames(data):
                frame = bytes(data[f.offset:f.offset + f.length])
                assert f.version == 2 and f.signed and frame[2] == 0x01, topic
                assert frame[-6:] == _spec_signature(KEY, frame), topic
                n += 1
        counts[topic] = n
    assert counts["/mavlink/rx"] > 1000 and counts["/mavlink/tx"] > 1000, counts


def test_a_vehicle_with_another_key_is_named_in_the_heartbeat_time_out():
    import asyncio

    from antx_offboard.link.vehicle_link import LinkTimeout, VehicleLink

    async def scenario() -> str:
        cfg = SigningConfig(KEY, 0, True, signing_timestamp(time.time_ns()))
        link = await VehicleLink.open("udpin://127.0.0.1:0", signing=cfg)
        try:
            port = link.local_address[1]
            vehicle = _peer(OTHER_KEY, sysid=1, compid=1)
            loop = asyncio.get_running_loop()
            transport, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol,
                                                               remote_addr=("127.0.0.1", port))
            transport.sendto(_pack(vehicle, M.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)))
            try:
                await link.wait_heartbeat(timeout_s=0.5)
            except LinkTimeout as exc:
                return str(exc)
            finally:
                transport.close()
            return "heartbeat taken"
        finally:
            link.close()

    msg = asyncio.run(scenario())
    assert "no HEARTBEAT" in msg and "1 bad signature" in msg and "key" in msg, msg
