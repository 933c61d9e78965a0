"""The emulator's MAVLink core: links, parsing, routing, streams, faults, counters. No sockets.

``EmulatorCore`` is transport-agnostic and stepped explicitly: the server feeds it datagrams
(``receive``) and advances it (``step``), then sends what ``drain()`` returns. Everything it does
is a function of the bytes it was given and the simulated time (plus the wall-clock time stamps
the server passes in, used only for latency statistics), so a lockstep run is reproducible.

Per link (PX4 SITL: "offboard" = the onboard-mode instance bound to 14580 sending to 14540,
"gcs" = the normal-mode instance bound to 18570 sending to 14550):

- MAVLink 2 out, sysid 1 compid 1, its own sequence numbers (framed by ``link.framing.encode``,
  byte-identical to pymavlink's pack and about 3x cheaper; the streams of ``streams.PAYLOADS``
  by ``pack_v2`` (``link.framing.pack_v2`` written out) straight from their payloads, no message
  object; a signed link packs everything with pymavlink); its own parser in.
- The peer is learned from the last valid packet (PX4 udp: answer whoever talks to it); until
  then packets go to the link's default remote address.
- Streams at PX4's default rates for the link's mode; SET_MESSAGE_INTERVAL per link, up to the
  physics rate and the vehicle's per-stream cap (``VehicleKind.stream_max_hz``); REQUEST_MESSAGE
  one-shots. On vehicles without it (sih_quadx, PX4 >= 1.14) SET_MESSAGE_INTERVAL for
  ACTUATOR_CONTROL_TARGET is answered MAV_RESULT_FAILED and SET_ACTUATOR_CONTROL_TARGET is
  ignored (counted as rejected).
- Forwarding like PX4 with ``-f`` (Mavlink::forward_message): a message received on one link is
  re-sent verbatim on the other unless it is addressed to this autopilot exactly.
- Faults: loss, delay (simulated time), drop window, byte corruption, both directions.
- MAVLink 2 signing (``signing``, or SETUP_SIGNING): both links sign what they send (pymavlink's
  pack; link ids 0 offboard, 1 gcs; one replay table for both links, as PX4) and refuse unsigned
  frames except HEARTBEAT and RADIO_STATUS (PX4 ``mavlink_sign_control.cpp``'s list), frames
  whose signature does not verify and replays, counted per link (``unsigned``,
  ``bad_signature``, ``replayed``). The peer address is learned from signed frames only.
  SETUP_SIGNING (256) to this vehicle sets the key and the initial time stamp of both links
  (the stamp never goes back). There is no USB link to trust here: it is taken while signing
  is off (a first setup, as on PX4's USB port), and once a key is set only signed with it (an
  unsigned one is refused like any other command); a blank key (all zero, time stamp 0) turns
  signing off, again only signed. SETUP_SIGNING is never forwarded.
"""

from __future__ import annotations

import math
import random
import struct
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from ..link.codec import frame_datagram
from ..link.framing import CRC_EXTRA, MAGIC_V2, crc16, encode, first_frame
from ..link.signing import SignatureGate, SigningConfig
from ..vocab import (
    ARM_DISARM_FORCE,
    MavModeFlag,
    MavResult,
    MavSeverity,
    Px4Mode,
    split_custom_mode,
)
from .faults import Fault, LinkFaults, gust_of
from .ftp import FtpServer
from .modes import mode_from_custom
from .streams import BUILDERS, DEFAULT_RATES, MSG_IDS, PAYLOADS, GeoRef, statustext
from .vehicle import Setpoint, Vehicle

__all__ = ["EmulatorCore", "EmulatorLinkStats", "Link"]

M = mavlink2
SYSID, COMPID = 1, 1
_STATE_STREAMS = frozenset({"ATTITUDE", "ATTITUDE_QUATERNION", "HIGHRES_IMU", "LOCAL_POSITION_NED",
                            "ODOMETRY", "GLOBAL_POSITION_INT"})
_SETPOINT_IDS = (M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
                 M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET)
_LAT_KEEP = 20000
_NO_PAYLOADS: dict[str, Any] = {}        # signed links: every stream through pymavlink's pack
#: Messages taken unsigned while signing is required (PX4 mavlink_sign_control.cpp: HEARTBEAT for
#: link discovery, RADIO_STATUS from radios that cannot sign).
UNSIGNED_ACCEPTED = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_RADIO_STATUS})
class _RxMessage:
    """A received message as ``_FastRx`` decodes it: its fields as attributes and the getters of
    pymavlink's ``MAVLink_message`` the core reads."""

    def __init__(self, mid: int, name: str, src_system: int, src_component: int, seq: int,
                 msgbuf: bytes, fields: dict[str, Any]) -> None:
        self.__dict__.update(fields)
        self._mid = mid
        self._name = name
        self._src = (src_system, src_component)
        self._seq = seq
        self._msgbuf = msgbuf

    def get_msgId(self) -> int:           # noqa: N802 - pymavlink's names
        return self._mid

    def get_type(self) -> str:
        return self._name

    def get_srcSystem(self) -> int:       # noqa: N802
        return self._src[0]

    def get_srcComponent(self) -> int:    # noqa: N802
        return self._src[1]

    def get_seq(self) -> int:
        return self._seq

    def get_signed(self) -> bool:
        return False

    def get_msgbuf(self) -> bytes:
        return self._msgbuf


class _FastRx:
    """pymavlink's ``MAVLink.decode`` of one message type, for whole unsigned MAVLink 2 frames
    whose CRC ``frame_datagram`` has checked: the payload zero-padded (or cut) to the type's
    size, unpacked with the generated class's own ``unpacker``, the fields in ``fieldnames``
    order, arrays as lists (the same values: tests/test_emulator_perf_rx.py). Hand-written
    because pymavlink's parser costs ~10x this per setpoint (a byte-stream state machine,
    the CRC again, header and message objects), and a lockstep frame is one setpoint."""

    def __init__(self, cls: Any) -> None:
        self.mid = cls.id
        self.name = cls.msgname
        self.unpack = cls.unpacker.unpack
        self.size = cls.unpacker.size
        lengths = list(cls.lengths)
        if any(t == "char" for t in cls.fieldtypes):
            raise ValueError(f"{self.name}: char fields are not decoded here")
        # field i (fieldnames order) is wire field orders[i]: its values start at the sum of the
        # lengths before it; arrays (length > 1) become lists
        self.plan = [(name, sum(lengths[:o]), lengths[o]) for name, o in zip(cls.fieldnames, cls.orders)]
        self.scalars = all(n == 1 for _, _, n in self.plan)

    def decode(self, data: bytes, off: int, size: int) -> _RxMessage:
        plen = data[off + 1]
        payload = data[off + 10:off + 10 + plen]
        if plen < self.size:
            payload += bytes(self.size - plen)
        elif plen > self.size:
            payload = payload[:self.size]
        t = self.unpack(payload)
        if self.scalars:
            fields = {name: t[i] for name, i, _ in self.plan}
        else:
            fields = {name: t[i] if n == 1 else list(t[i:i + n]) for name, i, n in self.plan}
        return _RxMessage(self.mid, self.name, data[off + 5], data[off + 6], data[off + 4],
                          data[off:off + size], fields)


#: The setpoints, decoded without pymavlink on unsigned links (lockstep: one per frame).
_FAST_RX: dict[int, _FastRx] = {cls.id: _FastRx(cls) for cls in (
    M.MAVLink_set_attitude_target_message, M.MAVLink_set_position_target_local_ned_message,
    M.MAVLink_set_actuator_control_target_message)}
_HDR_V2 = struct.Struct("<BBBBBBHB").pack       # link.framing's MAVLink 2 header after the magic
_CRC = struct.Struct("<H").pack
_MAGIC_V2_BYTE = bytes((MAGIC_V2,))
_EXTRA_BYTES = tuple(bytes((i,)) for i in range(256))
#: ``(data, 0xFFFF) -> link.framing.crc16(data)``: pymavlink's C CRC (fastcrc) called directly
_crc16 = getattr(mavlink2, "mcrf4xx", None) or (lambda data, _seed: crc16(data))


_RX_EXTRA: dict[int, bytes] = {mid: bytes((x,)) for mid, x in CRC_EXTRA.items()}   # as link.codec
_SAT_ID = M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
_SAT_UNPACK = M.MAVLink_set_attitude_target_message.unpacker.unpack
_SAT_SIZE = M.MAVLink_set_attitude_target_message.unpacker.size


@dataclass
class EmulatorLinkStats:
    """Counters of one emulator link (the vehicle's side; ``link.LinkStats`` is the daemon's)."""

    rx_datagrams: int = 0
    rx_bytes: int = 0
    rx_messages: int = 0
    rx_bad: int = 0                  # CRC failures, garbage, truncated packets (the sum of:)
    rx_bad_crc: int = 0              # byte runs starting with a whole frame whose CRC fails
    rx_bad_data: int = 0             # other byte runs that are not frames (garbage, cut frames)
    rx_unknown_id: int = 0           # whole frames of an id the dialect does not define
    rx_duplicate: int = 0            # the sender's last sequence number again (still handled,
    rx_out_of_order: int = 0         # ... like PX4) / behind it: late or replayed
    rx_bad_value: int = 0            # messages whose fields the vehicle could not take
    rx_fault_dropped: int = 0
    tx_messages: int = 0
    tx_bytes: int = 0
    tx_fault_dropped: int = 0
    tx_errors: int = 0
    forwarded: int = 0
    commands: int = 0
    setpoints: int = 0               # setpoints received and accepted (target matches)
    setpoints_rejected: int = 0      # wrong target, invalid values, unsupported type
    unsigned: int = 0                # signing: unsigned frames refused (not on UNSIGNED_ACCEPTED)
    bad_signature: int = 0           # signing: signature does not verify with the key
    replayed: int = 0                # signing: authentic frame with an old time stamp
    setpoint_kinds: Counter = field(default_factory=Counter)
    rx_by_type: Counter = field(default_factory=Counter)
    lat_sim_s: deque = field(default_factory=lambda: deque(maxlen=_LAT_KEEP))
    lat_wall_s: deque = field(default_factory=lambda: deque(maxlen=_LAT_KEEP))

    def as_dict(self, wall_s: float, sim_s: float) -> dict[str, Any]:
        d: dict[str, Any] = {k: getattr(self, k) for k in (
            "rx_datagrams", "rx_bytes", "rx_messages", "rx_bad", "rx_bad_crc", "rx_bad_data",
            "rx_unknown_id", "rx_duplicate", "rx_out_of_order", "rx_bad_value",
            "rx_fault_dropped", "tx_messages", "tx_bytes",
            "tx_fault_dropped", "tx_errors", "forwarded", "commands", "setpoints", "setpoints_rejected",
            "unsigned", "bad_signature", "replayed")}
        d["setpoint_kinds"] = dict(self.setpoint_kinds)
        d["rx_by_type"] = dict(self.rx_by_type.most_common(20))
        d["setpoints_per_wall_s"] = self.setpoints / wall_s if wall_s > 0 else 0.0
        d["setpoints_per_sim_s"] = self.setpoints / sim_s if sim_s > 0 else 0.0
        d["latency_sim_s"] = _summary(self.lat_sim_s)
        d["latency_wall_s"] = _summary(self.lat_wall_s)
        return d


def _summary(values: deque) -> dict[str, float] | None:
    if not values:
        return None
    v = sorted(values)
    n = len(v)
    return {"n": n, "mean": sum(v) / n, "p50": v[n // 2], "p99": v[min(n - 1, int(0.99 * n))], "max": v[-1]}


class Link:
    """One MAVLink instance (a UDP port pair in the server)."""

    def __init__(self, name: str, mode: str, default_remote: tuple[str, int], dt: float,
                 max_hz: dict[str, float] | None = None) -> None:
        self.name = name
        self.max_hz = dict(max_hz or {})     # stream -> cap [Hz] (the vehicle's PX4)
        self.mode = mode
        self.default_remote = default_remote
        self.peer: tuple[str, int] | None = None
        self.dt = dt
        self.tx = M.MAVLink(None, SYSID, COMPID)
        self.rx = M.MAVLink(None, 0, 0)
        self.rx.robust_parsing = True
        self.rx_seq: dict[tuple[int, int], int] = {}     # last sequence number per sender
        self.gate: SignatureGate | None = None     # MAVLink 2 signing, once enabled
        self.faults = LinkFaults()
        self.stats = EmulatorLinkStats()
        self.streams: dict[str, list[float]] = {}
        self.sent_wall: dict[int, int] = {}
        self._sent_keys: deque = deque()
        self.out_delayed: list[tuple[float, bytes, int]] = []   # (release t, packet, frame flag)
        self.in_delayed: list[tuple[float, bytes, tuple[str, int], int]] = []
        self.reset_streams()

    def reset_streams(self) -> None:
        self.streams = {name: [1.0 / hz, 0.0] for name, hz in DEFAULT_RATES[self.mode].items()}
        self.next_due = 0.0           # earliest due time of any stream (skip idle steps fast)
        self.streams_changed()

    def streams_changed(self) -> None:
        """Forget the partition of ``streams`` the scheduler keeps (call after any change)."""
        #: (name, entry) of the streams due (about) every step, in ``streams`` order; the
        #: earliest due time of all the others (-inf: unknown)
        self.every_step: list[tuple[str, list[float]]] | None = None
        self.next_due_rest = -math.inf

    @property
    def remote(self) -> tuple[str, int]:
        return self.peer or self.default_remote

    def default_interval(self, name: str) -> float:
        hz = DEFAULT_RATES[self.mode].get(name)
        return 1.0 / hz if hz else -1.0

    def set_interval(self, name: str, interval_s: float, t_s: float) -> None:
        self.streams_changed()
        if interval_s < 0:
            self.streams.pop(name, None)
            return
        interval_s = max(self.dt, interval_s)
        cap = self.max_hz.get(name)
        if cap:
            interval_s = max(interval_s, 1.0 / cap)
        entry = self.streams.get(name)
        if entry is None:
            self.streams[name] = entry = [interval_s, t_s]
        else:
            entry[0] = interval_s
            entry[1] = min(entry[1], t_s + interval_s)
        self.next_due = min(self.next_due, entry[1])

    def record_sample(self, time_ms: int, wall_ns: int) -> None:
        if time_ms in self.sent_wall:
            return
        self.sent_wall[time_ms] = wall_ns
        self._sent_keys.append(time_ms)
        if len(self._sent_keys) > 4096:
            self.sent_wall.pop(self._sent_keys.popleft(), None)


class EmulatorCore:
    """Vehicle + links. Call ``start()`` once, then ``receive``/``step``/``drain``."""

    def __init__(self, vehicle: Vehicle, geo: GeoRef, offboard_remote: tuple[str, int],
                 gcs_remote: tuple[str, int], seed: int = 0, forwarding: bool = True,
                 signing: SigningConfig | None = None) -> None:
        self.vehicle = vehicle
        self.geo = geo
        dt = vehicle.dt
        caps = dict(vehicle.kind.stream_max_hz)
        self.links = {"offboard": Link("offboard", "onboard", offboard_remote, dt, caps),
                      "gcs": Link("gcs", "normal", gcs_remote, dt, caps)}
        self.forwarding = forwarding
        self.fault_rng = random.Random(seed * 7919 + 17)
        self.ftp = FtpServer()
        self.outbox: list[tuple[str, bytes, tuple[str, int], bool]] = []
        self._solo = False
        self._frame_msg = False
        self.events: list[tuple[float, int, Fault]] = []
        self._event_seq = 0
        self.faults: list[Fault] = []
        self.offboard_setpoints = 0          # lockstep: valid setpoints from the offboard link
        self.frame_boundary = False          # lockstep: offboard ATTITUDE went out this step
        self.frame_answerable = True         # ... and was not eaten or garbled by a fault
        self.wall_ns = 0
        self.started = False
        self._sign_streams: dict[tuple[int, int, int], int] = {}
        self._sign_wall0: int | None = None          # wall_ns when the signing stamp was set
        self._sign_ts0 = 0
        self._require_signed = True
        if signing is not None:
            self._require_signed = signing.require_signed
            self.set_signing(signing.key, signing.initial_timestamp)

    # ------------------------------------------------------------------ signing

    @property
    def signing(self) -> bool:
        """Whether MAVLink 2 signing is on."""
        return any(lk.gate is not None and lk.gate.mav.signing.secret_key for lk in self.links.values())

    def set_signing(self, key: bytes, timestamp: int) -> None:
        """Sign and verify on both links with ``key`` from ``timestamp`` [10 us since 2015 UTC]
        on (SETUP_SIGNING, ``--signing-key``); the time stamp never goes back."""
        accept = None if self._require_signed else (lambda _mid: True)
        for i, link in enumerate(self.links.values()):
            if link.gate is None:
                link.rx.signing = link.tx.signing     # one signing state per link: one stamp
                link.gate = SignatureGate(link.rx, key, link_id=i, timestamp=timestamp,
                                          accept_unsigned=accept or UNSIGNED_ACCEPTED.__contains__,
                                          streams=self._sign_streams)
            else:
                link.gate.set_key(key, timestamp)
        self._sign_ts0 = max(lk.gate.timestamp for lk in self.links.values() if lk.gate is not None)
        self._sign_wall0 = self.wall_ns if self.wall_ns else None

    def clear_signing(self) -> None:
        """Signing off on both links (a blank SETUP_SIGNING); the counters stay."""
        for link in self.links.values():
            if link.gate is not None:
                link.gate.uninstall()

    def _setup_signing(self, msg: Any) -> None:
        key = bytes(msg.secret_key)       # uint8_t[32]: a list of 32 ints
        ts = int(msg.initial_timestamp)
        if ts == 0 and not any(key):
            self.clear_signing()
        else:
            self.set_signing(key, ts)

    # ------------------------------------------------------------------ lifecycle

    def start(self, wall_ns: int = 0) -> None:
        """Emit the t = 0 telemetry (boot HEARTBEAT etc.)."""
        self.wall_ns = wall_ns
        self.started = True
        if self._sign_wall0 is None and wall_ns:
            self._sign_wall0 = wall_ns        # the signing stamp follows the wall clock from here
        self._emit_streams()

    def step(self, wall_ns: int = 0) -> None:
        """One physics step, then scheduled events, delayed packets and due streams."""
        self.wall_ns = wall_ns
        self.frame_boundary = False
        self.frame_answerable = True
        v = self.vehicle
        v.step()
        t = v.t_s
        while self.events and self.events[0][0] <= t + 1e-9:
            _, _, f = self.events.pop(0)
            self._fire(f)
        for link in self.links.values():
            if link.in_delayed:
                due = [p for p in link.in_delayed if p[0] <= t + 1e-9]
                if due:
                    link.in_delayed = [p for p in link.in_delayed if p[0] > t + 1e-9]
                    for _, data, addr, wns in due:
                        self._process(link, data, addr, wns)
            if link.out_delayed:
                due_out = [p for p in link.out_delayed if p[0] <= t + 1e-9]
                if due_out:
                    link.out_delayed = [p for p in link.out_delayed if p[0] > t + 1e-9]
                    for _, data, frame in due_out:
                        self.outbox.append((link.name, data, link.remote, bool(frame)))
                        if frame:       # a delayed frame ATTITUDE reaches the wire only now
                            self.frame_boundary = True
                            self.frame_answerable = frame == 1
        if v.statustexts:
            self._flush_texts()
        self._emit_streams()

    def drain(self) -> list[tuple[str, bytes, tuple[str, int], bool]]:
        """(link, packet, address, solo): solo packets must go in a datagram of their own."""
        out, self.outbox = self.outbox, []
        return out

    # ------------------------------------------------------------------ faults

    def add_fault(self, fault: Fault) -> None:
        """Activate a fault now (link faults) or schedule it (timed ones)."""
        self.faults.append(fault)
        if fault.kind in ("loss", "delay", "corrupt", "drop"):
            for name, link in self.links.items():
                if fault.applies_to(name):
                    link.faults.add(fault)
        elif fault.kind == "gust":
            self.vehicle.wind.add_gust(gust_of(fault))
        else:  # battery_sag, mode_switch: at their time
            self._event_seq += 1
            self.events.append((fault.t_s, self._event_seq, fault))
            self.events.sort(key=lambda e: (e[0], e[1]))

    def clear_faults(self) -> None:
        """Remove every link fault, pending timed fault and gust (wind spec stays)."""
        for link in self.links.values():
            link.faults = LinkFaults()
        self.events.clear()
        self.vehicle.wind.gusts = list(self.vehicle.wind.params.gusts)
        self.faults = []

    def _fire(self, f: Fault) -> None:
        v = self.vehicle
        if f.kind == "battery_sag":
            v.battery_sag(f.value)
        elif f.kind == "mode_switch" and f.mode is not None:
            v.set_mode(f.mode)

    # ------------------------------------------------------------------ receive

    def receive(self, link_name: str, data: bytes, addr: tuple[str, int], wall_ns: int = 0) -> None:
        """A datagram arrived on ``link_name`` from ``addr``."""
        link = self.links[link_name]
        st = link.stats
        st.rx_datagrams += 1
        st.rx_bytes += len(data)
        lf = link.faults
        if lf.active:
            t = self.vehicle.t_s
            # an injected fault that eats or garbles a setpoint still counts as the controller's
            # answer for the lockstep clock: the controller did answer, the "link" lost it
            if lf.silent(t) or (lf.loss_pct and self.fault_rng.random() * 100.0 < lf.loss_pct):
                st.rx_fault_dropped += 1
                if link_name == "offboard":
                    self._count_lockstep(data)
                return
            if lf.corrupt_pct and self.fault_rng.random() * 100.0 < lf.corrupt_pct:
                if link_name == "offboard":
                    self._count_lockstep(data)
                data = self._corrupt(data)
                if link_name == "offboard" and not lf.delay_s:
                    self._process(link, data, addr, wall_ns)
                    return
            if lf.delay_s > 0:
                link.in_delayed.append((t + lf.delay_s, data, addr, wall_ns))
                if link_name == "offboard":
                    self._count_lockstep(data)
                return
        self._process(link, data, addr, wall_ns)

    def _count_lockstep(self, data: bytes) -> None:
        # a delayed setpoint still answers the frame (its effect comes later); one the vehicle
        # ignores (SET_ACTUATOR_CONTROL_TARGET on sih_quadx) does not
        f = first_frame(data, check=False)
        if f is not None:
            mid = f.msgid
            if mid in _SETPOINT_IDS and (self.vehicle.kind.actuator_control_target
                                         or mid != M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET):
                self.offboard_setpoints += 1

    def _process(self, link: Link, data: bytes, addr: tuple[str, int], wall_ns: int) -> None:
        """Parse one datagram: framed by ``link.codec.frame_datagram`` (a bad frame never hides
        the valid ones after it), each valid frame decoded by pymavlink; nothing raises."""
        st = link.stats
        if _one_valid_frame(data):       # a lockstep setpoint: frame_datagram's answer, no walk
            if (link.gate is None and data[7] == _SAT_ID and not data[8] and not data[9]
                    and _SAT_ID in _FAST_RX):
                # ... and a SET_ATTITUDE_TARGET: the loop below for its one span, written out
                self._rx_attitude_target(link, data, 0, len(data), addr, wall_ns)
                if self.vehicle.statustexts:
                    self._flush_texts()
                return
            spans, bad_crc, bad_data, unknown_id = [(0, len(data))], 0, 0, 0
        else:
            spans, bad_crc, bad_data, unknown_id = frame_datagram(data)
        if bad_crc or bad_data or unknown_id:
            st.rx_bad_crc += bad_crc
            st.rx_bad_data += bad_data
            st.rx_bad += bad_crc + bad_data
            st.rx_unknown_id += unknown_id
        rx = link.rx
        fast = _FAST_RX if link.gate is None else None
        for off, size in spans:
            if fast is not None and data[off] == MAGIC_V2 and not data[off + 2]:
                # an unsigned MAVLink 2 setpoint: decoded here, as pymavlink would (_FastRx)
                mid = data[off + 7] | data[off + 8] << 8 | data[off + 9] << 16
                dec = fast.get(mid)
                if dec is not None:
                    if mid == _SAT_ID:        # the frame's setpoint: no message object at all
                        self._rx_attitude_target(link, data, off, size, addr, wall_ns)
                    else:
                        self._handle(link, dec.decode(data, off, size), addr, wall_ns)
                    continue
            try:
                msgs = rx.parse_buffer(data[off:off + size]) or []
            except Exception:      # noqa: BLE001 - garbage must never crash the vehicle
                msgs = []
                st.rx_bad += 1
                st.rx_bad_data += 1
            if rx.buf_len() > 0:   # cannot happen for a whole frame; never keep a partial one
                rx.buf = bytearray()
                rx.buf_index = 0
                rx.expected_length = M.HEADER_LEN_V1 + 2
                rx.have_prefix_error = False
            for msg in msgs:
                self._handle(link, msg, addr, wall_ns)
        gate = link.gate
        if gate is not None:
            st.unsigned, st.bad_signature, st.replayed = gate.unsigned, gate.bad_signature, gate.replayed
        self._flush_texts()

    def _handle(self, link: Link, msg: Any, addr: tuple[str, int], wall_ns: int) -> None:
        st = link.stats
        mid = msg.get_msgId()
        if mid == M.MAVLINK_MSG_ID_BAD_DATA:      # e.g. a bad signature on a signed link
            gate = link.gate
            if gate is not None and gate.refused(msg):
                return           # refused by signing: counted by the gate
            st.rx_bad += 1
            if "CRC" in getattr(msg, "reason", ""):
                st.rx_bad_crc += 1
            else:
                st.rx_bad_data += 1
            return
        if mid == M.MAVLINK_MSG_ID_UNKNOWN:
            st.rx_unknown_id += 1
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (SYSID, COMPID):
            return       # our own packets echoed back
        # PX4 counts lost frames but handles every frame it gets: count, then handle
        _count_seq(link, src, msg.get_seq())
        st.rx_by_type[msg.get_type()] += 1
        gate = link.gate
        if gate is None or msg.get_signed() or not gate.mav.signing.secret_key:
            link.peer = addr       # with signing: only an authenticated sender moves the peer
        try:
            self._dispatch(link, msg, wall_ns)
        except Exception:   # noqa: BLE001 - a malformed field must not crash the vehicle
            st.rx_bad_value += 1
        if self.forwarding and mid != M.MAVLINK_MSG_ID_SETUP_SIGNING:
            self._forward(link, msg)

    def _rx_attitude_target(self, link: Link, data: bytes, off: int, size: int, addr: tuple[str, int],
                            wall_ns: int) -> None:
        """``_handle`` of ``_FAST_RX``'s SET_ATTITUDE_TARGET (the lockstep frame's setpoint) at
        ``data[off:off + size]``, an unsigned MAVLink 2 frame on a link without signing, from its
        payload: the same steps and counters as ``_handle`` -> ``_dispatch`` -> ``_setpoint`` ->
        ``_attitude_setpoint``, then ``_forward``, without the message object (hand-written for
        the one message of every frame; tests/test_emulator_perf_golden.py)."""
        src_system, src_component = data[off + 5], data[off + 6]
        if src_system == SYSID and src_component == COMPID:
            return       # our own packets echoed back
        st = link.stats
        src = (src_system, src_component)
        _count_seq(link, src, data[off + 4])
        st.rx_by_type["SET_ATTITUDE_TARGET"] += 1
        link.peer = addr                       # no signing on this link
        plen = data[off + 1]
        payload = data[off + 10:off + 10 + plen]
        if plen < _SAT_SIZE:
            payload += bytes(_SAT_SIZE - plen)
        elif plen > _SAT_SIZE:
            payload = payload[:_SAT_SIZE]
        (time_boot_ms, q0, q1, q2, q3, roll_rate, pitch_rate, yaw_rate, thrust, target_system,
         target_component, type_mask) = _SAT_UNPACK(payload)
        try:
            if target_system in (0, SYSID) and target_component in (0, COMPID):      # _for_us
                v = self.vehicle
                sp = _attitude_target(type_mask, thrust, roll_rate, pitch_rate, yaw_rate, (q0, q1, q2, q3),
                                      v.t_s, v.sp)
                if sp is None:
                    st.setpoints_rejected += 1
                else:
                    self._take_setpoint(link, sp, time_boot_ms, wall_ns)
            else:
                st.setpoints_rejected += 1
        except Exception:   # noqa: BLE001 - as _handle: a malformed field must not crash the vehicle
            st.rx_bad_value += 1
        if self.forwarding and not (target_system == SYSID and target_component == COMPID):
            raw = data[off:off + size]
            for lk in self.links.values():
                if lk is not link:
                    lk.stats.forwarded += 1
                    self._send_raw(lk, raw)

    def _forward(self, src: Link, msg: Any) -> None:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts == SYSID and tc == COMPID:
            return              # addressed to this autopilot only
        raw = bytes(msg.get_msgbuf())
        for link in self.links.values():
            if link is not src:
                link.stats.forwarded += 1
                self._send_raw(link, raw)

    # ------------------------------------------------------------------ dispatch

    def _dispatch(self, link: Link, msg: Any, wall_ns: int) -> None:
        mid = msg.get_msgId()
        if mid in _SETPOINT_IDS:
            self._setpoint(link, msg, wall_ns)
        elif mid == M.MAVLINK_MSG_ID_COMMAND_LONG or mid == M.MAVLINK_MSG_ID_COMMAND_INT:
            if not _for_us(msg):
                return
            link.stats.commands += 1
            if mid == M.MAVLINK_MSG_ID_COMMAND_LONG:
                params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            else:
                params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z)
            result = self._command(link, msg.command, params)
            self._send(link, M.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(),
                                                           msg.get_srcComponent()))
        elif mid == M.MAVLINK_MSG_ID_SET_MODE:
            if msg.target_system == SYSID and msg.base_mode & MavModeFlag.CUSTOM_MODE_ENABLED:
                mode = mode_from_custom(*split_custom_mode(msg.custom_mode))
                if mode is not None:
                    self.vehicle.set_mode(mode)
        elif mid == M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            if _for_us(msg):
                for i, p in self.vehicle.params.items():
                    self._send(link, self._param_value(i, p))
        elif mid == M.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            if _for_us(msg):
                ps = self.vehicle.params
                p = ps.by_index(msg.param_index) if msg.param_index >= 0 else ps.get(_str(msg.param_id))
                if p is not None:
                    self._send(link, self._param_value(ps.index_of(p.name), p))
        elif mid == M.MAVLINK_MSG_ID_PARAM_SET:
            if _for_us(msg):
                ps = self.vehicle.params
                p = ps.set_from_wire(_str(msg.param_id), msg.param_value, msg.param_type)
                if p is not None:
                    pv = self._param_value(ps.index_of(p.name), p)
                    for lk in self.links.values():       # PX4 broadcasts the new value
                        self._send(lk, pv)
        elif mid == M.MAVLINK_MSG_ID_PING:
            if msg.target_system == 0 and msg.target_component == 0:
                self._send(link, M.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                        msg.get_srcComponent()))
        elif mid == M.MAVLINK_MSG_ID_TIMESYNC:
            if msg.tc1 == 0:
                self._send(link, M.MAVLink_timesync_message(self.vehicle.t_us * 1000, msg.ts1))
        elif (mid == M.MAVLINK_MSG_ID_SETUP_SIGNING and msg.target_system == SYSID
              and msg.target_component in (0, COMPID)):
            # the gate let it through: signing is off, or it is signed with the current key
            self._setup_signing(msg)
        elif mid == M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL:
            # PX4's MAVLink FTP (emulator/ftp.py): the reply goes to the requester, from us
            if _for_us(msg):
                for out in self.ftp.handle(msg.payload, self.vehicle.t_s):
                    self._send(link, M.MAVLink_file_transfer_protocol_message(
                        0, msg.get_srcSystem(), msg.get_srcComponent(), list(out)))

    def _param_value(self, index: int, p: Any) -> Any:
        return M.MAVLink_param_value_message(p.name.encode(), p.wire_value(), p.type, len(self.vehicle.params), index)

    # ------------------------------------------------------------------ commands

    def _command(self, link: Link, cmd: int, p: tuple[float, ...]) -> int:
        v = self.vehicle
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]) or round(p[0]) not in (0, 1):
                v._text(MavSeverity.CRITICAL, f"Unsupported ARM_DISARM param: {p[0]:.3f}")
                return MavResult.UNSUPPORTED
            forced = math.isfinite(p[1]) and round(p[1]) == ARM_DISARM_FORCE
            return v.arm(forced) if round(p[0]) == 1 else v.disarm(forced)
        if cmd == M.MAV_CMD_DO_SET_MODE:
            base = int(p[0]) if math.isfinite(p[0]) else 0
            if base & MavModeFlag.CUSTOM_MODE_ENABLED:
                mode = mode_from_custom(int(p[1]) if math.isfinite(p[1]) else 0, int(p[2]) if math.isfinite(p[2]) else 0)
                if mode is None:
                    v._text(MavSeverity.CRITICAL, "Unsupported auto mode")
                    return MavResult.TEMPORARILY_REJECTED
            elif base & MavModeFlag.AUTO_ENABLED:
                mode = Px4Mode.AUTO_MISSION
            elif base & MavModeFlag.MANUAL_INPUT_ENABLED:
                if base & MavModeFlag.GUIDED_ENABLED:
                    mode = Px4Mode.POSCTL
                elif base & MavModeFlag.STABILIZE_ENABLED:
                    mode = Px4Mode.STABILIZED
                else:
                    mode = Px4Mode.MANUAL
            else:
                return MavResult.ACCEPTED
            return v.set_mode(mode)
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            return v.takeoff(p[6], self.geo.alt0 - v.home[2])
        if cmd == M.MAV_CMD_NAV_LAND:
            return v.land()
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return v.rtl()
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            if (v.kind.refuse_actuator_control_target_stream and math.isfinite(p[0])
                    and int(p[0]) == M.MAVLINK_MSG_ID_ACTUATOR_CONTROL_TARGET):
                return MavResult.FAILED
            name = MSG_IDS.get(int(p[0])) if math.isfinite(p[0]) else None
            if name is None or name == "AUTOPILOT_VERSION":
                return MavResult.DENIED
            us = p[1]
            if not math.isfinite(us):
                return MavResult.DENIED
            interval = link.default_interval(name) if us == 0 else (-1.0 if us < 0 else us * 1e-6)
            link.set_interval(name, interval, v.t_s)
            return MavResult.ACCEPTED
        if cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            name = MSG_IDS.get(int(p[0])) if math.isfinite(p[0]) else None
            if name is None:
                return MavResult.DENIED
            entry = link.streams.get(name)
            us = int(round(entry[0] * 1e6)) if entry else -1
            self._send(link, M.MAVLink_message_interval_message(int(p[0]), us))
            return MavResult.ACCEPTED
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            name = MSG_IDS.get(int(p[0])) if math.isfinite(p[0]) else None
            if name is None:
                return MavResult.DENIED
            msg = BUILDERS[name](v, self.geo)
            if msg is not None:
                self._send(link, msg)
            return MavResult.ACCEPTED
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send(link, BUILDERS["AUTOPILOT_VERSION"](v, self.geo))
            return MavResult.ACCEPTED
        return MavResult.UNSUPPORTED

    # ------------------------------------------------------------------ setpoints

    def _setpoint(self, link: Link, msg: Any, wall_ns: int) -> None:
        st = link.stats
        if not _for_us(msg):
            st.setpoints_rejected += 1
            return
        v = self.vehicle
        t = v.t_s
        mid = msg.get_msgId()
        sp: Setpoint | None
        if mid == M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            sp = _attitude_setpoint(msg, t, v.sp)
            sample_ms = msg.time_boot_ms
        elif mid == M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            sp = _position_setpoint(msg, t, v)
            sample_ms = msg.time_boot_ms
        else:
            sp = None
            if not v.kind.actuator_control_target:
                st.setpoints_rejected += 1          # PX4 >= 1.14: no handler, ignored
                return
            if msg.group_mlx == 0:
                c = msg.controls
                vals = (c[0], c[1], c[2], c[3])
                if all(math.isfinite(x) for x in vals):
                    sp = Setpoint("torque", t, torque=(vals[0], vals[1], vals[2]), thrust=min(1.0, max(0.0, vals[3])))
            sample_ms = msg.time_usec // 1000
        if sp is None:
            st.setpoints_rejected += 1
            return
        self._take_setpoint(link, sp, sample_ms, wall_ns)

    def _take_setpoint(self, link: Link, sp: Setpoint, sample_ms: int, wall_ns: int) -> None:
        """A valid setpoint for this vehicle: counted, its latency recorded, given to the vehicle."""
        st = link.stats
        v = self.vehicle
        st.setpoints += 1
        st.setpoint_kinds[sp.kind] += 1
        if link.name == "offboard" and not link.faults.delay_s:
            self.offboard_setpoints += 1
        # latency from the telemetry sample it answers (time_boot_ms of that sample)
        now_ms = v.t_us // 1000
        if 0 < sample_ms <= now_ms:
            st.lat_sim_s.append((now_ms - sample_ms) / 1000.0)
            sent = link.sent_wall.get(sample_ms)
            if sent is not None and wall_ns >= sent:
                st.lat_wall_s.append((wall_ns - sent) / 1e9)
        v.set_setpoint(sp)

    # ------------------------------------------------------------------ send

    def _emit_streams(self) -> None:
        v = self.vehicle
        t = v.t_s
        te = t + 1e-9
        geo = self.geo
        t_ms = -1                        # the state streams' sample time [ms], read once
        for link in self.links.values():
            if te < link.next_due:
                continue
            # unsigned links frame the high-rate streams from their payloads (same bytes);
            # signed ones pack every message through pymavlink (``_send``)
            payloads = PAYLOADS if not link.tx.signing.sign_outgoing else _NO_PAYLOADS
            offboard = link.name == "offboard"
            next_due = math.inf
            # the streams due about every step (the frame's ATTITUDE) apart: while none of the
            # others is due, only those are walked (the same entries, in the same order, as
            # the walk of all would handle; the others would all be skipped)
            every = link.every_step
            full = every is None or te >= link.next_due_rest
            if full:
                slow = 1.5 * link.dt            # intervals from here on count as the others
                if every is None:
                    link.every_step = [(n, e) for n, e in link.streams.items() if e[0] < slow]
                items: Any = link.streams.items()
                rest = math.inf
            else:
                slow = math.inf
                items = every
                rest = link.next_due_rest
            for name, entry in items:
                interval, due = entry
                if te < due:
                    if due < next_due:
                        next_due = due
                    if interval >= slow and due < rest:
                        rest = due
                    continue
                nxt = due + interval
                entry[1] = nxt = nxt if nxt > t else t + interval
                if nxt < next_due:
                    next_due = nxt
                if interval >= slow and nxt < rest:
                    rest = nxt
                pay = payloads.get(name)
                msg = None
                if pay is None:
                    msg = BUILDERS[name](v, geo)
                    if msg is None:
                        continue
                if name in _STATE_STREAMS:
                    if t_ms < 0:
                        t_ms = v.t_us // 1000
                    link.record_sample(t_ms, self.wall_ns)
                if offboard and name == "ATTITUDE":
                    # under byte corruption the frame's ATTITUDE gets a datagram of its own, so
                    # a corrupted neighbour in the same datagram cannot take it along
                    self._solo = link.faults.corrupt_pct > 0
                    self._frame_msg = True
                    intact = self._send(link, msg) if pay is None else self._send_payload(link, pay, v, geo)
                    self._solo = self._frame_msg = False
                    if not link.faults.delay_s:
                        self.frame_boundary = True
                        self.frame_answerable = intact
                    # with a delay the frame ends when the ATTITUDE is released (step())
                elif pay is None:
                    self._send(link, msg)
                else:
                    self._send_payload(link, pay, v, geo)
            link.next_due = next_due if full else min(next_due, rest)
            link.next_due_rest = rest
        if "ATTITUDE" not in self.links["offboard"].streams:
            self.frame_boundary = True

    def _flush_texts(self) -> None:
        v = self.vehicle
        if not v.statustexts:
            return
        texts, v.statustexts = v.statustexts, []
        for sev, text in texts:
            msg = statustext(sev, text)
            for link in self.links.values():
                self._send(link, msg)

    def _send(self, link: Link, msg: Any) -> bool:
        """Pack and queue ``msg``; False if a fault dropped or corrupted it."""
        tx = link.tx
        try:
            if tx.signing.sign_outgoing:
                if self._sign_wall0 is not None and self.wall_ns > self._sign_wall0:
                    # the signing time stamp follows the wall clock (and +1 per frame)
                    link.gate.advance(self._sign_ts0 + (self.wall_ns - self._sign_wall0) // 10_000)  # type: ignore[union-attr]
                buf = msg.pack(tx)      # pymavlink packs and signs
            else:
                buf = encode(msg, tx.seq, tx.srcSystem, tx.srcComponent)
        except Exception:     # noqa: BLE001 - a builder bug must not stop the vehicle
            link.stats.tx_errors += 1
            return False
        tx.seq = (tx.seq + 1) % 256
        return self._send_raw(link, buf)

    def _send_payload(self, link: Link, pay: tuple[int, int, Any], v: Vehicle, geo: GeoRef) -> bool:
        """``_send`` of a ``streams.PAYLOADS`` stream on an unsigned link: framed from its payload."""
        msgid, extra, payload = pay
        tx = link.tx
        try:
            buf = pack_v2(msgid, extra, payload(v, geo), tx.seq, tx.srcSystem, tx.srcComponent)
        except Exception:     # noqa: BLE001 - a builder bug must not stop the vehicle
            link.stats.tx_errors += 1
            return False
        tx.seq = (tx.seq + 1) % 256
        lf = link.faults
        if lf.loss_pct or lf.delay_s or lf.corrupt_pct or lf.drops:     # lf.active
            return self._send_raw(link, buf)
        st = link.stats                 # _send_raw without faults
        st.tx_messages += 1
        st.tx_bytes += len(buf)
        self.outbox.append((link.name, buf, link.peer or link.default_remote, self._solo))
        return True

    def _send_raw(self, link: Link, buf: bytes) -> bool:
        lf = link.faults
        st = link.stats
        intact = True
        if lf.active:
            t = self.vehicle.t_s
            if lf.silent(t) or (lf.loss_pct and self.fault_rng.random() * 100.0 < lf.loss_pct):
                st.tx_fault_dropped += 1
                return False
            if lf.corrupt_pct and self.fault_rng.random() * 100.0 < lf.corrupt_pct:
                buf = self._corrupt(buf)
                intact = False
            if lf.delay_s > 0:
                frame = (1 if intact else 2) if self._frame_msg else 0
                link.out_delayed.append((t + lf.delay_s, buf, frame))
                st.tx_messages += 1
                st.tx_bytes += len(buf)
                return intact
        st.tx_messages += 1
        st.tx_bytes += len(buf)
        self.outbox.append((link.name, buf, link.remote, self._solo))
        return intact

    def _corrupt(self, data: bytes) -> bytes:
        if not data:
            return data
        # exactly two draws whatever the length (MAVLink 2 trims payloads, so lengths depend on
        # content such as SYSTEM_TIME's wall-clock time; the draw count must not)
        b = bytearray(data)
        i = min(len(b) - 1, int(self.fault_rng.random() * len(b)))
        b[i] ^= 1 << min(7, int(self.fault_rng.random() * 8))
        return bytes(b)

    # ------------------------------------------------------------------ stats

    def stats(self, wall_s: float) -> dict[str, Any]:
        v = self.vehicle
        return {
            "t_sim_s": v.t_s, "steps": v.steps, "wall_s": wall_s,
            "rtf": v.t_s / wall_s if wall_s > 0 else 0.0,
            "vehicle": v.snapshot(),
            "links": {n: {"peer": list(lk.peer) if lk.peer else None, **lk.stats.as_dict(wall_s, v.t_s)}
                      for n, lk in self.links.items()},
            "faults": [f.spec for f in self.faults],
            "signing": self.signing,
        }


def pack_v2(msgid: int, crc_extra: int, payload: bytes, seq: int, sysid: int, compid: int) -> bytes:
    """``link.framing.pack_v2`` written out: trailing zeros trimmed, the header, the CRC with the
    extra byte, in one call instead of its three (for every stream message; the same bytes:
    tests/test_link_framing.py, tests/test_emulator_perf_golden.py)."""
    body = payload.rstrip(b"\x00") or payload[:1]
    data = _HDR_V2(len(body), 0, 0, seq & 0xFF, sysid, compid, msgid & 0xFFFF, msgid >> 16) + body
    return _MAGIC_V2_BYTE + data + _CRC(_crc16(data + _EXTRA_BYTES[crc_extra], 0xFFFF))


def _one_valid_frame(data: bytes) -> bool:
    """Whether ``data`` is exactly one unsigned MAVLink 2 frame of a known id whose CRC checks
    out: then ``frame_datagram(data)`` is ``([(0, len(data))], 0, 0, 0)``
    (tests/test_emulator_perf_rx.py)."""
    n = len(data)
    if n < 12 or data[0] != MAGIC_V2 or data[2] or n != 12 + data[1]:
        return False
    extra = _RX_EXTRA.get(data[7] | data[8] << 8 | data[9] << 16)
    return extra is not None and data[n - 2] | data[n - 1] << 8 == _crc16(data[1:n - 2] + extra, 0xFFFF)


def _count_seq(link: Link, src: tuple[int, int], seq: int) -> None:
    """One received message of ``src`` with sequence number ``seq`` on ``link``: duplicates and
    out-of-order frames counted as PX4 counts them, the sequence followed forward only."""
    st = link.stats
    last = link.rx_seq.get(src)
    if last is not None and seq != (last + 1) & 0xFF:
        if seq == last:
            st.rx_duplicate += 1
        elif (seq - last - 1) & 0xFF >= 128:
            st.rx_out_of_order += 1
    if last is None or (seq - last - 1) & 0xFF < 128:
        link.rx_seq[src] = seq
    st.rx_messages += 1


def _for_us(msg: Any) -> bool:
    ts = getattr(msg, "target_system", 0)
    tc = getattr(msg, "target_component", 0)
    return ts in (0, SYSID) and tc in (0, COMPID)


def _str(v: Any) -> str:
    if isinstance(v, (bytes, bytearray)):
        v = v.decode(errors="replace")
    return str(v).rstrip("\x00")


_ROLL_RATE_IGNORE = M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
_PITCH_RATE_IGNORE = M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
_YAW_RATE_IGNORE = M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE


def _attitude_setpoint(msg: Any, t: float, prev: Setpoint | None) -> Setpoint | None:
    """SET_ATTITUDE_TARGET as PX4 mavlink_receiver reads it (multicopter: thrust_body z = -thrust)."""
    return _attitude_target(msg.type_mask, msg.thrust, msg.body_roll_rate, msg.body_pitch_rate,
                            msg.body_yaw_rate, msg.q, t, prev)


def _attitude_target(tm: int, thrust: float, roll_rate: float, pitch_rate: float, yaw_rate: float,
                     q_msg: Any, t: float, prev: Setpoint | None) -> Setpoint | None:
    """``_attitude_setpoint`` of a message with these fields."""
    if tm & 64:                      # THROTTLE_IGNORE: keep the last thrust
        thrust = prev.thrust if prev is not None else 0.0
    if not math.isfinite(thrust):
        return None
    thrust = min(1.0, max(0.0, thrust))
    rp = 0.0 if tm & _ROLL_RATE_IGNORE else float(roll_rate)
    rq = 0.0 if tm & _PITCH_RATE_IGNORE else float(pitch_rate)
    rr = 0.0 if tm & _YAW_RATE_IGNORE else float(yaw_rate)
    isfinite = math.isfinite
    if not (isfinite(rp) and isfinite(rq) and isfinite(rr)):
        return None
    rates = (rp, rq, rr)
    if not tm & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:     # attitude setpoint
        q = tuple(float(x) for x in q_msg)
        n = math.sqrt(sum(x * x for x in q))
        if not math.isfinite(n) or n < 1e-6:
            return None
        return Setpoint("attitude", t, rates=rates, thrust=thrust, q=(q[0] / n, q[1] / n, q[2] / n, q[3] / n))
    if (tm & 7) == 7:
        return None                  # neither attitude nor rates: nothing to fly
    return Setpoint("rates", t, rates, thrust)           # kind, t_s, rates, thrust


def _position_setpoint(msg: Any, t: float, v: Vehicle) -> Setpoint | None:
    """SET_POSITION_TARGET_LOCAL_NED: LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED."""
    frame = msg.coordinate_frame
    if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                     M.MAV_FRAME_BODY_OFFSET_NED):
        return None
    tm = msg.type_mask
    pos = [None if tm & b else float(x) for b, x in ((1, msg.x), (2, msg.y), (4, msg.z))]
    vel = [None if tm & b else float(x) for b, x in ((8, msg.vx), (16, msg.vy), (32, msg.vz))]
    if all(p is None for p in pos) and all(x is None for x in vel):
        return None                  # acceleration-only setpoints are not emulated
    if any(x is not None and not math.isfinite(x) for x in pos + vel):
        return None
    s = v.truth
    if frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
        c, sn = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
        if vel[0] is not None or vel[1] is not None:
            vx, vy = vel[0] or 0.0, vel[1] or 0.0
            vel[0], vel[1] = c * vx - sn * vy, sn * vx + c * vy
        if pos[0] is not None or pos[1] is not None:
            px, py = pos[0] or 0.0, pos[1] or 0.0
            pos[0], pos[1] = c * px - sn * py, sn * px + c * py
    if frame != M.MAV_FRAME_LOCAL_NED:
        cur = (s.x_m, s.y_m, s.z_m)
        pos = [None if p is None else p + cur[i] for i, p in enumerate(pos)]
    yaw = None if tm & 1024 or not math.isfinite(msg.yaw) else float(msg.yaw)
    yaw_rate = None if tm & 2048 or not math.isfinite(msg.yaw_rate) else float(msg.yaw_rate)
    kind = "position" if any(p is not None for p in pos) else "velocity"
    return Setpoint(kind, t, pos=(pos[0], pos[1], pos[2]), vel=(vel[0], vel[1], vel[2]), yaw=yaw, yaw_rate=yaw_rate)
