"""MAVLink 2 codec: bytes <-> typed messages, over pymavlink's generated ``common`` dialect.

Pure: no sockets, no clock. The shell feeds received bytes with the monotonic time they arrived
(:meth:`Codec.decode`) and sends the bytes the ``encode_*`` methods return. This is the only
module of the project (with the emulator's own server) that touches pymavlink, and it uses only
the generated codec ``pymavlink.dialects.v20.common``: ``MAVLink(None, sysid, compid)`` with
``robust_parsing = True`` (bad bytes come back as BAD_DATA instead of raising).

Counters kept here (see :class:`CodecStats`): frames received and accepted, bad CRC, other bad
data, sequence gaps ("dropped") per (sysid, compid), frames sent, and every reason a received
frame is not passed on, each under its own name (``received == accepted + unknown_id +
other_sysid + duplicate + out_of_order + bad_value + time_backwards``):

- ``unknown_id``: a message id the dialect does not define (its CRC cannot be checked);
- ``other_sysid``: from a system other than the vehicle's and not addressed to us (e.g. a
  ground station's traffic forwarded by PX4; its PARAM_REQUEST_* to us still pass);
- ``duplicate`` / ``out_of_order``: the sender's sequence number repeats the last one / is
  behind it (a late or replayed frame: it would overwrite newer state);
- ``bad_value``: a state field that is NaN, infinite or beyond its physical bound
  (:func:`~.messages.out_of_bounds`);
- ``time_backwards``: ``time_boot_ms`` of ATTITUDE, ATTITUDE_QUATERNION or LOCAL_POSITION_NED
  older than the last accepted one from that sender. After ``RESTART_SILENCE_S`` of silence a
  sender starts over (sequence and clock): a reboot (PX4 needs seconds) then passes, and the
  service's restart check (runtime/service.py) sees its time_boot jump back.

UDP datagrams are framed by :meth:`Codec.decode` itself (``datagram=True``): a candidate frame
that fails (bad CRC, unknown id, cut off, bad flags) does not swallow the bytes after its start:
the walk resumes at the next byte, so valid frames inside garbage are still found. Each run of
bytes skipped between accepted frames counts once: ``bad_crc`` if it starts with a whole frame
of a known id whose CRC fails, ``unknown_id`` if it is exactly one frame of an unknown id,
``bad_data`` otherwise (garbage, a cut frame). Streams (TCP, serial) use pymavlink's parser.

With MAVLink 2 signing (``signing=``, :mod:`.signing`) the frames refused as ``unsigned``,
``bad_signature`` or ``replayed`` are counted by the gate (pymavlink's parser verifies every
frame then: no fast path).

PX4 behaviour the encoders follow (PX4 ``src/modules/mavlink/mavlink_receiver.cpp``,
``handle_message_set_attitude_target`` and ``fill_thrust``):

- SET_ATTITUDE_TARGET is taken as *body rates* when neither the roll- nor the pitch-rate ignore
  bit is set, and as *attitude* when ATTITUDE_IGNORE (128) is clear; a set YAW_RATE_IGNORE bit
  makes the yaw rate NaN. Rates + thrust therefore use ``type_mask = 128``; attitude + thrust
  uses ``type_mask = 7`` (all three rates ignored, attitude and throttle used).
- ``thrust`` is normalized: a multicopter gets ``thrust_body[2] = -thrust``.
- target_system/target_component 0 are accepted as broadcast, but we always address the vehicle.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as _mav

from ..geometry import euler_to_quat
from ..vocab import MavAutopilot, MavSeverity, MavState, MavType
from . import messages as M
from .framing import CRC_EXTRA, MAGIC_V1, MAGIC_V2, crc16, pack_v2
from .signing import SignatureGate, SigningConfig

__all__ = [
    "ATTITUDE_TYPE_MASK",
    "RATES_TYPE_MASK",
    "RESTART_SILENCE_S",
    "STATUSTEXT_CHUNK",
    "VELOCITY_TYPE_MASK",
    "Codec",
    "CodecStats",
    "fields_of",
    "frame_datagram",
    "message_id",
]

#: SET_ATTITUDE_TARGET: body rates + thrust, attitude ignored.
RATES_TYPE_MASK = _mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # 128
#: SET_ATTITUDE_TARGET: attitude + thrust, body rates ignored.
ATTITUDE_TYPE_MASK = (
    _mav.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | _mav.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | _mav.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)  # 7
#: SET_POSITION_TARGET_LOCAL_NED: velocity only (position and acceleration ignored); yaw and yaw
#: rate bits are added per call.
VELOCITY_TYPE_MASK = (
    _mav.POSITION_TARGET_TYPEMASK_X_IGNORE
    | _mav.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | _mav.POSITION_TARGET_TYPEMASK_Z_IGNORE
    | _mav.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | _mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | _mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE
)  # 455
#: Bytes of text per STATUSTEXT chunk.
STATUSTEXT_CHUNK = 50
_STATUSTEXT_MAX_CHUNKS = 256


_MSG_IDS: dict[str, int] = {cls.msgname: mid for mid, cls in _mav.mavlink_map.items()}
_CMD_NAMES: dict[int, str] = {
    v: k[len("MAV_CMD_"):] for k, v in vars(_mav).items()
    if k.startswith("MAV_CMD_") and isinstance(v, int) and not k.endswith("_ENUM_END")
}


def message_id(name_or_id: str | int) -> int:
    """``"ATTITUDE"`` -> 30 (ids pass through). Raises ValueError for an unknown name."""
    if isinstance(name_or_id, int):
        return name_or_id
    key = name_or_id.strip().upper()
    key = key.removeprefix("MAVLINK_MSG_ID_")
    try:
        return _MSG_IDS[key]
    except KeyError:
        raise ValueError(f"unknown MAVLink message name {name_or_id!r}") from None


def command_name(command: int) -> str:
    """``176`` -> ``"DO_SET_MODE"`` (or the number as text)."""
    return _CMD_NAMES.get(command, str(command))


def fields_of(raw: bytes) -> dict[str, Any]:
    """Decode one raw frame (e.g. a :class:`~.messages.RawMessage`'s ``raw``) to a field dict.

    Slow path for logs and debugging; raises ValueError if the frame does not decode.
    """
    parser = _mav.MAVLink(None, 0, 0)
    parser.robust_parsing = True
    msgs = parser.parse_buffer(bytes(raw)) or []
    for m in msgs:
        if m.get_msgId() >= 0:
            d = m.to_dict()
            d.pop("mavpackettype", None)
            return d
    raise ValueError("not a decodable MAVLink frame")


@dataclass(frozen=True, slots=True)
class CodecStats:
    """Codec counters (monotonic over the codec's life).

    ``received == accepted + unknown_id + other_sysid + duplicate + out_of_order + bad_value +
    time_backwards``; ``bad_crc`` and ``bad_data`` count byte runs that were not frames.
    """

    received: int = 0
    """Frames that framed and checked out (CRC valid, or a whole frame of an unknown id)."""
    accepted: int = 0
    """Of those, frames passed on as messages."""
    bad_crc: int = 0
    bad_data: int = 0
    """Bytes that are not MAVLink frames: bad prefix/garbage, bad length, truncated datagram."""
    dropped: int = 0
    """Frames missing according to the senders' sequence numbers."""
    out_of_order: int = 0
    duplicate: int = 0
    unknown_id: int = 0
    """Frames whose id the common dialect does not define (not passed on)."""
    other_sysid: int = 0
    """Frames from another system id, not addressed to us (not passed on)."""
    bad_value: int = 0
    """State messages with a NaN, infinite or out-of-bound field (not passed on)."""
    time_backwards: int = 0
    """State messages whose time_boot_ms went back without a restart (not passed on)."""
    sent: int = 0
    statustext_incomplete: int = 0
    """STATUSTEXT chunk sequences dropped before their last chunk arrived."""
    # MAVLink 2 signing (a key given; see .signing): frames refused, not counted as received
    unsigned: int = 0
    """Frames without a signature, refused because signing is required."""
    bad_signature: int = 0
    """Signed frames whose signature does not verify with our key."""
    replayed: int = 0
    """Authentic signed frames whose time stamp is not newer than their stream's last one (a
    replay), or that open a new stream more than one minute behind our time stamp."""


#: A sender silent this long [s] starts over: its sequence numbers and clock are forgotten. A PX4
#: reboot (bootloader, NuttX, sensors, estimator) takes several seconds, so a restarted vehicle
#: always passes; a late or replayed frame within a second of the last one never does.
RESTART_SILENCE_S = 1.0
_RESTART_SILENCE_NS = int(RESTART_SILENCE_S * 1e9)

#: The messages whose time_boot_ms must not go back (per sender and message id).
_TIMED_IDS = frozenset({30, 31, 32})     # ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED
_BOUNDS = M._BOUNDS                      # message type -> its bound check (messages.out_of_bounds)


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def _in_range(name: str, value: float, low: float, high: float) -> float:
    v = _finite(name, value)
    if not low <= v <= high:
        raise ValueError(f"{name} must be in [{low:g}, {high:g}], got {v!r}")
    return v


_INT_PARAM_FORMATS = {
    _mav.MAV_PARAM_TYPE_UINT8: "<B3x",
    _mav.MAV_PARAM_TYPE_INT8: "<b3x",
    _mav.MAV_PARAM_TYPE_UINT16: "<H2x",
    _mav.MAV_PARAM_TYPE_INT16: "<h2x",
    _mav.MAV_PARAM_TYPE_UINT32: "<I",
    _mav.MAV_PARAM_TYPE_INT32: "<i",
}


def _bytewise_param(value: float, param_type: int) -> float | int:
    fmt = _INT_PARAM_FORMATS.get(param_type)
    if fmt is None:
        return float(value)
    return int(struct.unpack(fmt, struct.pack("<f", value))[0])


def _opt(value: float, unknown: float, scale: float) -> float | None:
    return None if value == unknown else value * scale


# --- decoders: pymavlink message -> our dataclass (envelope passed as keyword dict) -------------

def _heartbeat(m: Any, env: dict[str, Any]) -> M.Message:
    return M.Heartbeat(type=m.type, autopilot=m.autopilot, base_mode=m.base_mode,
                       custom_mode=m.custom_mode, system_status=m.system_status,
                       mavlink_version=m.mavlink_version, **env)


def _attitude(m: Any, env: dict[str, Any]) -> M.Message:
    return M.Attitude(time_boot_s=m.time_boot_ms * 1e-3, roll_rad=m.roll, pitch_rad=m.pitch,
                      yaw_rad=m.yaw, p_rad_s=m.rollspeed, q_rad_s=m.pitchspeed,
                      r_rad_s=m.yawspeed, **env)


def _attitude_quaternion(m: Any, env: dict[str, Any]) -> M.Message:
    return M.AttitudeQuaternion(time_boot_s=m.time_boot_ms * 1e-3, qw=m.q1, qx=m.q2, qy=m.q3,
                                qz=m.q4, p_rad_s=m.rollspeed, q_rad_s=m.pitchspeed,
                                r_rad_s=m.yawspeed, **env)


def _local_position(m: Any, env: dict[str, Any]) -> M.Message:
    return M.LocalPosition(time_boot_s=m.time_boot_ms * 1e-3, x_m=m.x, y_m=m.y, z_m=m.z,
                           vx_m_s=m.vx, vy_m_s=m.vy, vz_m_s=m.vz, **env)


def _odometry(m: Any, env: dict[str, Any]) -> M.Message:
    q = m.q
    return M.Odometry(time_usec=m.time_usec, frame_id=m.frame_id, child_frame_id=m.child_frame_id,
                      x_m=m.x, y_m=m.y, z_m=m.z, qw=q[0], qx=q[1], qy=q[2], qz=q[3],
                      vx_m_s=m.vx, vy_m_s=m.vy, vz_m_s=m.vz, p_rad_s=m.rollspeed,
                      q_rad_s=m.pitchspeed, r_rad_s=m.yawspeed, reset_counter=m.reset_counter,
                      estimator_type=m.estimator_type, quality_pct=m.quality, **env)


def _attitude_target(m: Any, env: dict[str, Any]) -> M.Message:
    q = m.q
    return M.AttitudeTarget(time_boot_s=m.time_boot_ms * 1e-3, type_mask=m.type_mask, qw=q[0],
                            qx=q[1], qy=q[2], qz=q[3], roll_rate_rad_s=m.body_roll_rate,
                            pitch_rate_rad_s=m.body_pitch_rate, yaw_rate_rad_s=m.body_yaw_rate,
                            thrust=m.thrust, **env)


def _sys_status(m: Any, env: dict[str, Any]) -> M.Message:
    return M.SysStatus(
        battery_pct=None if m.battery_remaining < 0 else float(m.battery_remaining),
        voltage_v=_opt(m.voltage_battery, 0xFFFF, 1e-3),
        current_a=_opt(m.current_battery, -1, 1e-2),
        sensors_present=m.onboard_control_sensors_present,
        sensors_enabled=m.onboard_control_sensors_enabled,
        sensors_health=m.onboard_control_sensors_health,
        load_pct=m.load * 0.1, drop_rate_comm_pct=m.drop_rate_comm * 0.01,
        errors_comm=m.errors_comm, **env)


def _battery_status(m: Any, env: dict[str, Any]) -> M.Message:
    cells_mv = [v for v in m.voltages if v != 0xFFFF]
    ext = [v for v in getattr(m, "voltages_ext", ()) if v not in (0, 0xFFFF)]
    cells = tuple(v * 1e-3 for v in cells_mv + ext)
    return M.BatteryStatus(
        battery_id=m.id, battery_function=m.battery_function, battery_type=m.type,
        temperature_c=_opt(m.temperature, 0x7FFF, 1e-2),
        cell_voltages_v=cells, voltage_v=sum(cells) if cells else None,
        current_a=_opt(m.current_battery, -1, 1e-2),
        consumed_mah=_opt(m.current_consumed, -1, 1.0),
        energy_consumed_j=_opt(m.energy_consumed, -1, 100.0),
        remaining_pct=None if m.battery_remaining < 0 else float(m.battery_remaining),
        time_remaining_s=None if m.time_remaining == 0 else float(m.time_remaining),
        charge_state=m.charge_state, fault_bitmask=m.fault_bitmask, **env)


def _extended_sys_state(m: Any, env: dict[str, Any]) -> M.Message:
    return M.ExtendedSysState(vtol_state=m.vtol_state, landed_state=m.landed_state, **env)


def _command_ack(m: Any, env: dict[str, Any]) -> M.Message:
    return M.CommandAck(command=m.command, result=m.result, progress=m.progress,
                        result_param2=m.result_param2, target_system=m.target_system,
                        target_component=m.target_component, **env)


def _home_position(m: Any, env: dict[str, Any]) -> M.Message:
    return M.HomePosition(latitude_deg=m.latitude * 1e-7, longitude_deg=m.longitude * 1e-7,
                          altitude_m=m.altitude * 1e-3, x_m=m.x, y_m=m.y, z_m=m.z,
                          time_usec=m.time_usec, **env)


def _autopilot_version(m: Any, env: dict[str, Any]) -> M.Message:
    return M.AutopilotVersion(capabilities=m.capabilities, flight_sw_version=m.flight_sw_version,
                              middleware_sw_version=m.middleware_sw_version,
                              os_sw_version=m.os_sw_version, board_version=m.board_version,
                              vendor_id=m.vendor_id, product_id=m.product_id, uid=m.uid,
                              flight_custom_version=bytes(m.flight_custom_version), **env)


def _timesync(m: Any, env: dict[str, Any]) -> M.Message:
    # target_system/target_component are newer extension fields; absent in some dialect builds
    return M.Timesync(tc1_ns=m.tc1, ts1_ns=m.ts1, target_system=getattr(m, "target_system", 0),
                      target_component=getattr(m, "target_component", 0), **env)


def _ping(m: Any, env: dict[str, Any]) -> M.Message:
    return M.Ping(time_usec=m.time_usec, ping_seq=m.seq, target_system=m.target_system,
                  target_component=m.target_component, **env)


def _actuator_output_status(m: Any, env: dict[str, Any]) -> M.Message:
    n = max(0, min(int(m.active), len(m.actuator)))       # PX4: active = number of outputs
    return M.ActuatorOutputs(time_usec=m.time_usec, active=m.active,
                             outputs=tuple(float(x) for x in m.actuator[:n]), **env)


_Decoder = Callable[[Any, dict[str, Any]], M.Message]
_DECODERS: dict[int, _Decoder] = {
    M.Heartbeat.msg_id: _heartbeat,
    M.Attitude.msg_id: _attitude,
    M.AttitudeQuaternion.msg_id: _attitude_quaternion,
    M.LocalPosition.msg_id: _local_position,
    M.Odometry.msg_id: _odometry,
    M.AttitudeTarget.msg_id: _attitude_target,
    M.SysStatus.msg_id: _sys_status,
    M.BatteryStatus.msg_id: _battery_status,
    M.ExtendedSysState.msg_id: _extended_sys_state,
    M.CommandAck.msg_id: _command_ack,
    M.HomePosition.msg_id: _home_position,
    M.AutopilotVersion.msg_id: _autopilot_version,
    M.Timesync.msg_id: _timesync,
    M.Ping.msg_id: _ping,
    M.ActuatorOutputs.msg_id: _actuator_output_status,
    # PARAM_VALUE and STATUSTEXT need codec state: handled in Codec._typed.
}


# The fast path of the receive loop: the high-rate messages straight from their payload bytes
# (struct, the generated class's own layout), without pymavlink's per-byte parser and message
# objects, for the CRC-valid unsigned frames of a datagram (Codec._decode_datagram).
_ATT = struct.Struct(_mav.MAVLink_attitude_message.unpacker.format)
_LPOS = struct.Struct(_mav.MAVLink_local_position_ned_message.unpacker.format)
_AOS = struct.Struct(_mav.MAVLink_actuator_output_status_message.unpacker.format)


def _padded(payload: bytes, size: int) -> bytes:
    # MAVLink 2 trims trailing zero bytes of the payload
    return payload if len(payload) >= size else payload + bytes(size - len(payload))


def _fast_attitude(payload: bytes, env: dict[str, Any]) -> M.Message:
    t, r, p, y, pr, qr, rr = _ATT.unpack_from(_padded(payload, _ATT.size))
    return M.Attitude(time_boot_s=t * 1e-3, roll_rad=r, pitch_rad=p, yaw_rad=y, p_rad_s=pr,
                      q_rad_s=qr, r_rad_s=rr, **env)


def _fast_local_position(payload: bytes, env: dict[str, Any]) -> M.Message:
    t, x, y, z, vx, vy, vz = _LPOS.unpack_from(_padded(payload, _LPOS.size))
    return M.LocalPosition(time_boot_s=t * 1e-3, x_m=x, y_m=y, z_m=z, vx_m_s=vx, vy_m_s=vy,
                           vz_m_s=vz, **env)


def _fast_actuator_output_status(payload: bytes, env: dict[str, Any]) -> M.Message:
    v = _AOS.unpack_from(_padded(payload, _AOS.size))
    n = max(0, min(int(v[1]), 32))                       # as _actuator_output_status
    return M.ActuatorOutputs(time_usec=v[0], active=v[1], outputs=v[2:2 + n], **env)


# The fast path of the send side: the rate setpoint (one per control tick) framed by
# framing.pack_v2 from the generated class's own struct, byte for byte what pymavlink packs
# (tests/test_link_codec.py compares them), ~3x cheaper; signed links go through pymavlink.
_SAT = struct.Struct(_mav.MAVLink_set_attitude_target_message.unpacker.format)
_SAT_ID = _mav.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
_SAT_EXTRA = CRC_EXTRA[_SAT_ID]

_EXTRA_BYTE: dict[int, bytes] = {mid: bytes((x,)) for mid, x in CRC_EXTRA.items()}
_MAGIC_V1_BYTE = bytes((MAGIC_V1,))
_MAGIC_V2_BYTE = bytes((MAGIC_V2,))

_FAST: dict[int, Callable[[bytes, dict[str, Any]], M.Message]] = {
    M.Attitude.msg_id: _fast_attitude,
    M.LocalPosition.msg_id: _fast_local_position,
    M.ActuatorOutputs.msg_id: _fast_actuator_output_status,
}


def frame_datagram(data: bytes) -> tuple[list[tuple[int, int]], int, int, int]:
    """Split one datagram into its valid MAVLink 1/2 frames: ``(spans, bad_crc, bad_data,
    unknown_id)`` with ``spans`` the ``(offset, length)`` of every frame whose CRC (and MAVLink 2
    flags) check out, in order.

    Pure; never raises. Unlike a stream parser, a candidate frame that fails (bad CRC, unknown
    id, cut off by the end of the datagram, bad flags) does not swallow the bytes after its
    start: the walk resumes at its next byte, so valid frames inside garbage are still found.
    Each run of bytes skipped between valid frames counts once: as ``bad_crc`` if it starts
    with a whole frame of a known id whose CRC fails, as ``unknown_id`` if it is exactly one
    whole frame of an id the dialect does not define, as ``bad_data`` otherwise. Written by
    hand: pymavlink's robust parser trusts the length byte of a bad frame (and is ~20x slower
    on garbage).
    """
    spans: list[tuple[int, int]] = []
    bad_crc = bad_data = unknown_id = 0
    n = len(data)
    i = 0
    run = -1              # start of the run of skipped bytes, -1: none
    reason = 0            # what the run starts with: 0 bad data, 1 bad CRC, 2 unknown id
    unknown_end = -1      # the end of the unknown-id frame the run starts with
    size = 0
    while i < n:
        b = data[i]
        if b != MAGIC_V2 and b != MAGIC_V1:
            if run < 0:
                run, reason = i, 0
            j2 = data.find(_MAGIC_V2_BYTE, i + 1)
            j1 = data.find(_MAGIC_V1_BYTE, i + 1)
            if j1 < 0:
                i = n if j2 < 0 else j2
            else:
                i = j1 if j2 < 0 or j1 < j2 else j2
            continue
        status = 3        # 0 ok, 1 bad CRC, 2 unknown id, 3 cut off / bad flags
        if i + 3 <= n:
            plen = data[i + 1]
            if b == MAGIC_V2:
                flags = data[i + 2]
                size = 12 + plen + (13 if flags & 1 else 0)
                if i + size <= n and not flags & ~1:
                    status = 0
                    msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
                    end = i + 10 + plen
            else:
                size = 8 + plen
                if i + size <= n:
                    status = 0
                    msgid = data[i + 5]
                    end = i + 6 + plen
            if status == 0:
                extra = _EXTRA_BYTE.get(msgid)
                if extra is None:
                    status = 2
                elif data[end] | data[end + 1] << 8 != crc16(data[i + 1:end] + extra):
                    status = 1
        if status:
            if run < 0:
                run = i
                reason = status if status < 3 else 0
                unknown_end = i + size if status == 2 else -1
            i += 1
            continue
        if run >= 0:
            if reason == 1:
                bad_crc += 1
            elif reason == 2 and unknown_end == i:
                unknown_id += 1
            else:
                bad_data += 1
            run = -1
        spans.append((i, size))
        i += size
    if run >= 0:
        if reason == 1:
            bad_crc += 1
        elif reason == 2 and unknown_end == n:
            unknown_id += 1
        else:
            bad_data += 1
    return spans, bad_crc, bad_data, unknown_id


class Codec:
    """One MAVLink endpoint's parser, encoder and counters.

    Parameters
    ----------
    sysid, compid
        Our own ids (stamped in every frame we encode). Default 1/191: onboard computer.
    target_sysid, target_compid
        The vehicle we address in SET_* and COMMAND_* messages.
    param_bytewise
        Decode integer PARAM_VALUEs bytewise (PX4). False: C-cast floats (ArduPilot).
    signing, signing_clock
        MAVLink 2 signing: every frame we encode is signed, and received frames are verified
        (unsigned ones refused when ``signing.require_signed``). ``signing_clock()`` returns
        the signing time stamp of now (:func:`.signing.timestamp_now`; injected: the codec
        reads no clock) and keeps ours with the clock; None: it only counts up per frame.
    """

    def __init__(self, sysid: int = 1, compid: int = 191, target_sysid: int = 1,
                 target_compid: int = 1, *, param_bytewise: bool = True,
                 signing: SigningConfig | None = None,
                 signing_clock: Callable[[], int] | None = None) -> None:
        for name, v in (("sysid", sysid), ("compid", compid), ("target_sysid", target_sysid),
                        ("target_compid", target_compid)):
            if not 0 <= int(v) <= 255:
                raise ValueError(f"{name} must be 0..255, got {v!r}")
        self.sysid = int(sysid)
        self.compid = int(compid)
        self.target_sysid = int(target_sysid)
        self.target_compid = int(target_compid)
        self.param_bytewise = param_bytewise
        self._mav = _mav.MAVLink(None, self.sysid, self.compid)
        self._mav.robust_parsing = True
        self._gate = SignatureGate.install(self._mav, signing) if signing is not None else None
        self._signing_clock = signing_clock if signing is not None else None
        self._last_seq: dict[tuple[int, int], int] = {}
        self._chunks: dict[tuple[int, int, int], dict[int, bytes]] = {}
        self._statustext_id = 0
        # counters
        self._received = 0
        self._accepted = 0
        self._bad_crc = 0
        self._bad_data = 0
        self._dropped = 0
        self._out_of_order = 0
        self._duplicate = 0
        self._unknown_id = 0
        self._other_sysid = 0
        self._bad_value = 0
        self._time_backwards = 0
        self._sent = 0
        self._statustext_incomplete = 0
        # screening state: last receive time per sender, last time_boot per (sender, msg id)
        self._last_rx: dict[tuple[int, int], int] = {}
        self._last_time: dict[tuple[int, int, int], float] = {}

    # --- counters ------------------------------------------------------------------------------

    @property
    def stats(self) -> CodecStats:
        return CodecStats(
            received=self._received, accepted=self._accepted, bad_crc=self._bad_crc,
            bad_data=self._bad_data, dropped=self._dropped, out_of_order=self._out_of_order,
            duplicate=self._duplicate, unknown_id=self._unknown_id,
            other_sysid=self._other_sysid, bad_value=self._bad_value,
            time_backwards=self._time_backwards, sent=self._sent,
            statustext_incomplete=self._statustext_incomplete, **self.signing_counts)

    @property
    def signing_counts(self) -> dict[str, int]:
        """``unsigned``, ``bad_signature``, ``replayed`` (all 0 without signing)."""
        g = self._gate
        return g.counts if g is not None else {"unsigned": 0, "bad_signature": 0, "replayed": 0}

    @property
    def signing(self) -> SignatureGate | None:
        """The signing gate (key, time stamp, counters), None without signing."""
        return self._gate

    @property
    def seq(self) -> int:
        """Sequence number the next encoded frame will carry."""
        return self._mav.seq

    def _track_seq(self, sysid: int, compid: int, seq: int) -> bool:
        """Count gaps; False for a duplicate or a frame behind the newest one seen (counted)."""
        key = (sysid, compid)
        last = self._last_seq.get(key)
        if last is None:
            self._last_seq[key] = seq
            return True
        gap = (seq - last - 1) & 0xFF
        if gap == 0:
            self._last_seq[key] = seq
            return True
        if seq == last:
            self._duplicate += 1
            return False
        if gap < 128:
            # frames last+1 .. seq-1 never arrived (yet)
            self._dropped += gap
            self._last_seq[key] = seq
            return True
        # behind the newest seen: a late (or replayed) frame, already counted as dropped
        self._out_of_order += 1
        if self._dropped > 0:
            self._dropped -= 1
        return False

    def _admit(self, sysid: int, compid: int, seq: int, rx_time_ns: int,
               addressed: bool = False) -> bool:
        """A received, framed message: count it, then the sender and sequence checks."""
        self._received += 1
        ts = self.target_sysid
        if sysid != ts and ts != 0 and not addressed:
            self._other_sysid += 1
            return False
        key = (sysid, compid)
        last_rx = self._last_rx.get(key)
        self._last_rx[key] = rx_time_ns
        if last_rx is not None and rx_time_ns - last_rx >= _RESTART_SILENCE_NS:
            self._forget(key)              # silent long enough to have restarted: start over
        return self._track_seq(sysid, compid, seq)

    def _forget(self, key: tuple[int, int]) -> None:
        self._last_seq.pop(key, None)
        for k in [k for k in self._last_time if k[0] == key[0] and k[1] == key[1]]:
            del self._last_time[k]

    def _pass(self, msg: M.Message) -> bool:
        """Value and clock checks of an admitted message; True if it may be passed on."""
        check = _BOUNDS.get(type(msg))
        if check is not None and check(msg) is not None:
            self._bad_value += 1
            return False
        if msg.msg_id in _TIMED_IDS:
            key = (msg.sysid, msg.compid, msg.msg_id)
            t = msg.time_boot_s                         # type: ignore[attr-defined]
            last = self._last_time.get(key)
            if last is not None and t < last:
                self._time_backwards += 1
                return False
            self._last_time[key] = t
        self._accepted += 1
        return True

    # --- decoding ------------------------------------------------------------------------------

    def decode(self, data: bytes, rx_time_ns: int, *, datagram: bool = False) -> list[M.Message]:
        """Parse received bytes into typed messages (untyped known ones as RawMessage).

        ``rx_time_ns`` is the monotonic receive time the caller took. With ``datagram=True``
        (UDP) the datagram is framed here: a frame cut off at its end is counted as bad data
        and discarded, so it cannot swallow the start of the next datagram, and a bad frame
        never hides the valid ones after it; for streams (TCP, serial) partial frames wait for
        more bytes (pymavlink's parser). Never raises on any input; only screened messages
        come back (see the module docstring for the counters of the others).
        """
        if datagram and self._mav.buf_len() == 0:
            if not isinstance(data, (bytes, bytearray)):
                data = bytes(data)
            return self._decode_datagram(data, rx_time_ns)
        out: list[M.Message] = []
        mav = self._mav
        try:
            msgs = mav.parse_buffer(data)
        except Exception:  # noqa: BLE001 - robust_parsing returns BAD_DATA; belt and braces
            self._bad_data += 1
            self._reset_parser()
            msgs = None
        if msgs:
            for m in msgs:
                msg = self._convert(m, rx_time_ns)
                if msg is not None:
                    out.append(msg)
        if datagram and mav.buf_len() > 0:
            self._bad_data += 1
            self._reset_parser()
        return out

    def _decode_datagram(self, data: bytes, rx_time_ns: int) -> list[M.Message]:
        """One datagram (:func:`frame_datagram`): the high-rate messages (ATTITUDE,
        LOCAL_POSITION_NED, ACTUATOR_OUTPUT_STATUS) straight from their payload bytes, the other
        valid frames one by one through pymavlink."""
        spans, bad_crc, bad_data, unknown_id = frame_datagram(data)
        if bad_crc or bad_data or unknown_id:
            self._bad_crc += bad_crc
            self._bad_data += bad_data
            self._received += unknown_id
            self._unknown_id += unknown_id
        out: list[M.Message] = []
        slow = self._gate is not None    # signing: pymavlink verifies every frame
        fast = _FAST
        for i, size in spans:
            raw = data[i:i + size]
            if raw[0] == MAGIC_V2:
                dec = None if slow or raw[2] else fast.get(raw[7] | raw[8] << 8 | raw[9] << 16)
            else:
                dec = None
            if dec is None:
                try:
                    msgs = self._mav.parse_buffer(raw) or ()
                except Exception:  # noqa: BLE001 - a pymavlink decode failure is bad data
                    self._reset_parser()
                    self._bad_data += 1
                    continue
                for m in msgs:
                    msg = self._convert(m, rx_time_ns)
                    if msg is not None:
                        out.append(msg)
                if self._mav.buf_len():
                    self._reset_parser()
                continue
            seq, sysid, compid = raw[4], raw[5], raw[6]
            if not self._admit(sysid, compid, seq, rx_time_ns):
                continue
            msg = dec(raw[10:size - 2], {"sysid": sysid, "compid": compid, "seq": seq,
                                         "rx_time_ns": rx_time_ns, "raw": raw})
            if self._pass(msg):
                out.append(msg)
        return out

    def _reset_parser(self) -> None:
        # Drop a partial frame: the generated parser has no public reset, this mirrors its own
        # initial state (see MAVLink.__init__ in the generated dialect).
        mav = self._mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = _mav.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False

    def _convert(self, m: Any, rx_time_ns: int) -> M.Message | None:
        mid = m.get_msgId()
        if mid == _mav.MAVLINK_MSG_ID_BAD_DATA:
            if self._gate is not None and self._gate.refused(m):
                return None          # refused by signing: counted by the gate
            if "CRC" in getattr(m, "reason", ""):
                self._bad_crc += 1
            else:
                self._bad_data += 1
            return None
        if mid == _mav.MAVLINK_MSG_ID_UNKNOWN:
            self._received += 1
            self._unknown_id += 1
            return None
        h = m.get_header()
        addressed = (getattr(m, "target_system", -1) == self.sysid
                     and getattr(m, "target_component", 0) in (0, self.compid))
        if not self._admit(h.srcSystem, h.srcComponent, h.seq, rx_time_ns, addressed):
            return None
        env = {"sysid": h.srcSystem, "compid": h.srcComponent, "seq": h.seq,
               "rx_time_ns": rx_time_ns, "raw": bytes(m.get_msgbuf())}
        try:
            msg = self._typed(m, mid, env)
        except Exception:  # noqa: BLE001 - a field the decoder cannot take is a bad value
            self._bad_value += 1
            return None
        return msg if self._pass(msg) else None

    def _typed(self, m: Any, mid: int, env: dict[str, Any]) -> M.Message:
        dec = _DECODERS.get(mid)
        if dec is not None:
            return dec(m, env)
        if mid == M.ParamValue.msg_id:
            value = (_bytewise_param(m.param_value, m.param_type) if self.param_bytewise
                     else float(m.param_value))
            return M.ParamValue(name=m.param_id, value=value, wire_value=m.param_value,
                                param_type=m.param_type, count=m.param_count,
                                index=m.param_index, **env)
        if mid == M.StatusText.msg_id:
            return self._statustext(m, env)
        return M.RawMessage(id=mid, name=m.get_type(), known=True, **env)

    def _statustext(self, m: Any, env: dict[str, Any]) -> M.StatusText:
        raw_text = getattr(m, "_text_raw", None)
        if isinstance(raw_text, (bytes, bytearray)):
            data = bytes(raw_text).split(b"\x00", 1)[0]
        else:  # pragma: no cover - other pymavlink versions only keep the ASCII-decoded text
            data = str(m.text).encode("utf-8", errors="replace")
        text = data.decode("utf-8", errors="replace")
        if m.id == 0:
            return M.StatusText(severity=m.severity, text=text, id=0, chunk_seq=m.chunk_seq,
                                complete=True, **env)
        key = (env["sysid"], env["compid"], m.id)
        parts = self._chunks.get(key)
        if parts is None:
            if len(self._chunks) >= 16:  # bound memory: forget the oldest unfinished sequence
                self._chunks.pop(next(iter(self._chunks)))
                self._statustext_incomplete += 1
            parts = self._chunks[key] = {}
        parts[m.chunk_seq] = data
        if len(data) == STATUSTEXT_CHUNK:  # no NUL: more chunks follow
            return M.StatusText(severity=m.severity, text=text, id=m.id, chunk_seq=m.chunk_seq,
                                complete=False, **env)
        del self._chunks[key]
        full = b"".join(parts.get(i, b"...") for i in range(max(parts) + 1))
        return M.StatusText(severity=m.severity, text=full.decode("utf-8", errors="replace"),
                            id=m.id, chunk_seq=m.chunk_seq, complete=True, **env)

    # --- encoding ------------------------------------------------------------------------------

    def _pack(self, msg: Any) -> bytes:
        mav = self._mav
        if self._signing_clock is not None:
            self._gate.advance(self._signing_clock())  # type: ignore[union-attr]
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        self._sent += 1
        return buf

    def encode_heartbeat(self, *, type: int = MavType.ONBOARD_CONTROLLER,
                         autopilot: int = MavAutopilot.INVALID, base_mode: int = 0,
                         custom_mode: int = 0, system_status: int = MavState.ACTIVE) -> bytes:
        """Our HEARTBEAT: by default an onboard controller (18) with no autopilot (8)."""
        return self._pack(self._mav.heartbeat_encode(int(type), int(autopilot), int(base_mode),
                                                     int(custom_mode), int(system_status)))

    def encode_rates_target(self, time_boot_ms: int, roll_rate_rad_s: float,
                            pitch_rate_rad_s: float, yaw_rate_rad_s: float,
                            thrust: float) -> bytes:
        """SET_ATTITUDE_TARGET, body rates [rad/s] + normalized thrust [0, 1], type_mask 128."""
        p = _finite("roll_rate_rad_s", roll_rate_rad_s)
        q = _finite("pitch_rate_rad_s", pitch_rate_rad_s)
        r = _finite("yaw_rate_rad_s", yaw_rate_rad_s)
        thrust = _in_range("thrust", thrust, 0.0, 1.0)
        mav = self._mav
        if self._gate is None and not mav.signing.sign_outgoing:
            seq = mav.seq
            mav.seq = (seq + 1) & 0xFF
            self._sent += 1
            return pack_v2(_SAT_ID, _SAT_EXTRA,
                           _SAT.pack(int(time_boot_ms) & 0xFFFFFFFF, 1.0, 0.0, 0.0, 0.0, p, q, r, thrust,
                                     self.target_sysid, self.target_compid, RATES_TYPE_MASK),
                           seq, mav.srcSystem, mav.srcComponent)
        return self._pack(mav.set_attitude_target_encode(
            int(time_boot_ms) & 0xFFFFFFFF, self.target_sysid, self.target_compid,
            RATES_TYPE_MASK, [1.0, 0.0, 0.0, 0.0], p, q, r, thrust))

    def encode_attitude_target(self, time_boot_ms: int, roll_rad: float, pitch_rad: float,
                               yaw_rad: float, thrust: float) -> bytes:
        """SET_ATTITUDE_TARGET, attitude (ZYX Euler [rad] -> quaternion) + thrust, type_mask 7."""
        q = euler_to_quat(_finite("roll_rad", roll_rad), _finite("pitch_rad", pitch_rad),
                          _finite("yaw_rad", yaw_rad))
        return self.encode_attitude_target_q(time_boot_ms, q, thrust)

    def encode_attitude_target_q(self, time_boot_ms: int, q: Sequence[float],
                                 thrust: float) -> bytes:
        """SET_ATTITUDE_TARGET, quaternion (w, x, y, z; body->NED) + thrust, type_mask 7."""
        if len(q) != 4:
            raise ValueError(f"q must have 4 elements (w, x, y, z), got {len(q)}")
        qq = [_finite("q", v) for v in q]
        norm = math.sqrt(sum(v * v for v in qq))
        if not 0.99 <= norm <= 1.01:
            raise ValueError(f"q must be a unit quaternion, |q| = {norm:.4f}")
        return self._pack(self._mav.set_attitude_target_encode(
            int(time_boot_ms) & 0xFFFFFFFF, self.target_sysid, self.target_compid,
            ATTITUDE_TYPE_MASK, qq, 0.0, 0.0, 0.0, _in_range("thrust", thrust, 0.0, 1.0)))

    def encode_actuator_control_target(self, time_usec: int, roll: float, pitch: float,
                                       yaw: float, thrust: float, *, group: int = 0) -> bytes:
        """SET_ACTUATOR_CONTROL_TARGET, group 0: controls = [roll, pitch, yaw, thrust, 0, 0, 0, 0].

        Torques normalized to [-1, 1], thrust to [0, 1]. The unused controls are 0, not NaN:
        PX4 (<= 1.13) rejects the message unless all eight are finite.
        """
        controls = [_in_range("roll", roll, -1.0, 1.0), _in_range("pitch", pitch, -1.0, 1.0),
                    _in_range("yaw", yaw, -1.0, 1.0), _in_range("thrust", thrust, 0.0, 1.0),
                    0.0, 0.0, 0.0, 0.0]
        return self._pack(self._mav.set_actuator_control_target_encode(
            int(time_usec) & 0xFFFFFFFFFFFFFFFF, int(group), self.target_sysid,
            self.target_compid, controls))

    def encode_velocity_target(self, time_boot_ms: int, vx_m_s: float, vy_m_s: float,
                               vz_m_s: float, *, yaw_rad: float | None = None,
                               yaw_rate_rad_s: float | None = None,
                               frame: int = _mav.MAV_FRAME_LOCAL_NED) -> bytes:
        """SET_POSITION_TARGET_LOCAL_NED with velocity [m/s] (and optional yaw or yaw rate).

        ``frame`` 1 = LOCAL_NED; 8 = BODY_NED (PX4: velocity rotated by the current yaw).
        """
        mask = VELOCITY_TYPE_MASK
        if yaw_rad is None:
            mask |= _mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
        if yaw_rate_rad_s is None:
            mask |= _mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        return self._pack(self._mav.set_position_target_local_ned_encode(
            int(time_boot_ms) & 0xFFFFFFFF, self.target_sysid, self.target_compid, int(frame),
            mask, 0.0, 0.0, 0.0, _finite("vx_m_s", vx_m_s), _finite("vy_m_s", vy_m_s),
            _finite("vz_m_s", vz_m_s), 0.0, 0.0, 0.0,
            0.0 if yaw_rad is None else _finite("yaw_rad", yaw_rad),
            0.0 if yaw_rate_rad_s is None else _finite("yaw_rate_rad_s", yaw_rate_rad_s)))

    def encode_command_long(self, command: int, params: Iterable[float] = (), *,
                            confirmation: int = 0) -> bytes:
        """COMMAND_LONG to the target; up to 7 params (missing ones are 0; NaN is allowed:
        PX4 reads NaN as "use the current value/default" for e.g. NAV_TAKEOFF's position)."""
        p = [float(v) for v in params]
        if len(p) > 7:
            raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(p)}")
        p += [0.0] * (7 - len(p))
        return self._pack(self._mav.command_long_encode(
            self.target_sysid, self.target_compid, int(command), int(confirmation) & 0xFF, *p))

    def encode_param_request_read(self, name: str) -> bytes:
        """PARAM_REQUEST_READ by name (index -1)."""
        raw = name.encode("ascii")
        if not 0 < len(raw) <= 16:
            raise ValueError(f"parameter name must be 1..16 ASCII characters, got {name!r}")
        return self._pack(self._mav.param_request_read_encode(
            self.target_sysid, self.target_compid, raw, -1))

    def encode_param_value(self, name: str, wire_value: float, param_type: int, count: int,
                           index: int) -> bytes:
        """PARAM_VALUE of one of our own parameters (``wire_value`` already encoded, e.g.
        INT32 bytewise: ``params_table.Param.wire_value``)."""
        raw = name.encode("ascii")
        if not 0 < len(raw) <= 16:
            raise ValueError(f"parameter name must be 1..16 ASCII characters, got {name!r}")
        return self._pack(self._mav.param_value_encode(raw, float(wire_value), int(param_type),
                                                       int(count), int(index)))

    def encode_statustext(self, text: str, severity: int = MavSeverity.INFO) -> list[bytes]:
        """STATUSTEXT frames. Texts over 50 bytes are split into chunks with one shared non-zero
        ``id`` and ``chunk_seq`` 0, 1, ... (MAVLink 2); a text that fills its last chunk exactly
        gets an empty final chunk, because receivers take a NUL as the end of the sequence."""
        data = text.encode("utf-8")
        if len(data) <= STATUSTEXT_CHUNK:
            return [self._pack(self._mav.statustext_encode(int(severity), data, 0, 0))]
        # Every chunk but the last is exactly 50 bytes (a shorter one reads as the end); a UTF-8
        # character may straddle two chunks: receivers join the bytes before decoding.
        chunks = [data[i:i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)]
        if len(chunks[-1]) == STATUSTEXT_CHUNK:
            chunks.append(b"")
        if len(chunks) > _STATUSTEXT_MAX_CHUNKS:
            raise ValueError(f"STATUSTEXT too long ({len(data)} bytes, max "
                             f"{STATUSTEXT_CHUNK * (_STATUSTEXT_MAX_CHUNKS - 1)})")
        self._statustext_id = self._statustext_id % 0xFFFF + 1
        return [self._pack(self._mav.statustext_encode(int(severity), c, self._statustext_id, i))
                for i, c in enumerate(chunks)]

    def encode_timesync(self, tc1_ns: int, ts1_ns: int) -> bytes:
        """TIMESYNC (request: tc1 = 0, ts1 = our time [ns]; reply: tc1 = our time, ts1 echoed)."""
        return self._pack(self._mav.timesync_encode(int(tc1_ns), int(ts1_ns)))
