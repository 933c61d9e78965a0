"""Typed MAVLink messages: frozen dataclasses with SI units in the field names.

Every message carries the envelope fields of :class:`Message`:

- ``sysid``, ``compid``, ``seq``: the sender and its MAVLink sequence number;
- ``rx_time_ns``: monotonic receive time [ns], stamped by the shell when the bytes arrived
  (the codec never reads a clock: the caller passes it in);
- ``raw``: the exact MAVLink frame as received (for the flight log's raw channel). Not part of
  ``repr`` or equality.

Fields are keyword-only. Values the sender marks as unknown (``-1``, ``UINT16_MAX``, ``INT16_MAX``
in the MAVLink definitions) are ``None``, never a sentinel number, so a check like
``battery_pct < limit`` cannot be fooled by ``-1``.

Vehicle times: ``time_boot_s`` [s] from ``time_boot_ms``, ``time_usec`` kept as an integer [us]
where the message has it (ODOMETRY, HOME_POSITION, ...), both as sent by the vehicle.

Physical bounds (:func:`out_of_bounds`): the link rejects a state message with a field that is
NaN, infinite or beyond what a multicopter can report (counted as ``bad_value``), so no such value
reaches the controller as state. The bounds, SI units:

- angles (ATTITUDE roll/pitch/yaw) within +-2 pi [rad]: any wrap convention ([-pi, pi] as
  MAVLink specifies, or [0, 2 pi)) fits; anything beyond is not an angle;
- body rates within +-4000 deg/s = 69.8 [rad/s]: the largest full-scale range of the MEMS gyros
  flown on PX4 boards (+-2000 deg/s for the ICM-42688/BMI088, +-4000 deg/s for the newest); a
  rate beyond it cannot have been measured;
- local position within +-100 km [m]: far beyond a multicopter's range from its local origin,
  and where PX4's float32 position still resolves about 1 cm (above it the frame is useless);
- velocity within +-200 [m/s]: about twice the fastest racing quadrotors;
- quaternions of norm 1 +- 0.1 (PX4 sends unit quaternions; float32 rounding is ~1e-7);
- actuator outputs within +-1e5 (PWM in microseconds or normalized commands are far below);
- latitude within +-90 deg, longitude within +-180 deg (HOME_POSITION).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from ..geometry import quat_to_euler
from ..state import fast_init
from ..vocab import (
    MainMode,
    MavLandedState,
    MavModeFlag,
    MavResult,
    MavSeverity,
    MavType,
    enum_name,
    mode_name,
    split_custom_mode,
)

__all__ = [
    "ANGLE_MAX_RAD",
    "OUTPUT_MAX",
    "POSITION_MAX_M",
    "QUAT_NORM_TOL",
    "RATE_MAX_RAD_S",
    "VELOCITY_MAX_M_S",
    "ActuatorOutputs",
    "Attitude",
    "AttitudeQuaternion",
    "AttitudeTarget",
    "AutopilotVersion",
    "BatteryStatus",
    "CommandAck",
    "ExtendedSysState",
    "Heartbeat",
    "HomePosition",
    "LocalPosition",
    "Message",
    "Odometry",
    "ParamValue",
    "Ping",
    "RawMessage",
    "StatusText",
    "SysStatus",
    "Timesync",
    "out_of_bounds",
]

#: |roll|, |pitch|, |yaw| bound [rad] (see the module docstring for the reasons of each bound).
ANGLE_MAX_RAD = 2.0 * math.pi
#: |p|, |q|, |r| bound [rad/s]: +-4000 deg/s, the largest gyro full-scale range on PX4 boards.
RATE_MAX_RAD_S = math.radians(4000.0)
#: |x|, |y|, |z| bound of a local NED position [m].
POSITION_MAX_M = 1.0e5
#: |vx|, |vy|, |vz| bound [m/s].
VELOCITY_MAX_M_S = 200.0
#: Allowed deviation of a quaternion's norm from 1.
QUAT_NORM_TOL = 0.1
#: |output| bound of ACTUATOR_OUTPUT_STATUS values (PWM [us] or normalized).
OUTPUT_MAX = 1.0e5


@dataclass(frozen=True, slots=True, kw_only=True)
class Message:
    """Envelope shared by every received message."""

    msg_id: ClassVar[int] = -1
    sysid: int = 0
    compid: int = 0
    seq: int = 0
    rx_time_ns: int = 0
    raw: bytes = field(default=b"", repr=False, compare=False)


@dataclass(frozen=True, slots=True, kw_only=True)
class RawMessage(Message):
    """A message without a typed decoder here (or unknown to the dialect): id, name and bytes.

    ``known`` is False for ids the ``common`` dialect does not define (its CRC could not be
    checked). ``antx_offboard.link.codec.fields_of`` decodes a known one to a dict on demand.
    """

    id: int = -1
    name: str = ""
    known: bool = True


@dataclass(frozen=True, slots=True, kw_only=True)
class Heartbeat(Message):
    """HEARTBEAT (0). ``custom_mode`` is PX4's ``main << 16 | sub << 24``."""

    msg_id: ClassVar[int] = 0
    type: int = 0
    autopilot: int = 0
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    mavlink_version: int = 3

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MavModeFlag.SAFETY_ARMED)

    @property
    def custom_mode_enabled(self) -> bool:
        return bool(self.base_mode & MavModeFlag.CUSTOM_MODE_ENABLED)

    @property
    def main_mode(self) -> int:
        return split_custom_mode(self.custom_mode)[0]

    @property
    def sub_mode(self) -> int:
        return split_custom_mode(self.custom_mode)[1]

    @property
    def mode_name(self) -> str:
        """``"OFFBOARD"``, ``"AUTO.LOITER"``, ... (PX4 naming)."""
        return mode_name(self.custom_mode)

    @property
    def is_offboard(self) -> bool:
        return self.main_mode == MainMode.OFFBOARD

    @property
    def is_gcs(self) -> bool:
        return self.type == MavType.GCS


@fast_init    # built for every sample on the receive path (codec fast path)
@dataclass(frozen=True, slots=True, kw_only=True)
class Attitude(Message):
    """ATTITUDE (30): ZYX Euler angles [rad] and FRD body rates [rad/s]."""

    msg_id: ClassVar[int] = 30
    time_boot_s: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    p_rad_s: float = 0.0
    q_rad_s: float = 0.0
    r_rad_s: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class AttitudeQuaternion(Message):
    """ATTITUDE_QUATERNION (31): body->NED quaternion (w, x, y, z) and body rates [rad/s]."""

    msg_id: ClassVar[int] = 31
    time_boot_s: float = 0.0
    qw: float = 1.0
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    p_rad_s: float = 0.0
    q_rad_s: float = 0.0
    r_rad_s: float = 0.0

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) [rad], ZYX."""
        return quat_to_euler(self.qw, self.qx, self.qy, self.qz)


@fast_init    # built for every sample on the receive path (codec fast path)
@dataclass(frozen=True, slots=True, kw_only=True)
class LocalPosition(Message):
    """LOCAL_POSITION_NED (32): NED position [m] and velocity [m/s]."""

    msg_id: ClassVar[int] = 32
    time_boot_s: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    vz_m_s: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class Odometry(Message):
    """ODOMETRY (331). Position in ``frame_id``, velocity in ``child_frame_id`` (MAV_FRAME)."""

    msg_id: ClassVar[int] = 331
    time_usec: int = 0
    frame_id: int = 0
    child_frame_id: int = 0
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    qw: float = 1.0
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    vz_m_s: float = 0.0
    p_rad_s: float = 0.0
    q_rad_s: float = 0.0
    r_rad_s: float = 0.0
    reset_counter: int = 0
    estimator_type: int = 0
    quality_pct: int = 0

    @property
    def time_s(self) -> float:
        return self.time_usec * 1e-6

    @property
    def euler_rad(self) -> tuple[float, float, float]:
        return quat_to_euler(self.qw, self.qx, self.qy, self.qz)


@dataclass(frozen=True, slots=True, kw_only=True)
class AttitudeTarget(Message):
    """ATTITUDE_TARGET (83): the setpoint the vehicle is tracking (its echo of ours)."""

    msg_id: ClassVar[int] = 83
    time_boot_s: float = 0.0
    type_mask: int = 0
    qw: float = 1.0
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    roll_rate_rad_s: float = 0.0
    pitch_rate_rad_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    thrust: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class SysStatus(Message):
    """SYS_STATUS (1). ``None`` where the autopilot reports "not sent"."""

    msg_id: ClassVar[int] = 1
    battery_pct: float | None = None
    voltage_v: float | None = None
    current_a: float | None = None
    sensors_present: int = 0
    sensors_enabled: int = 0
    sensors_health: int = 0
    load_pct: float = 0.0
    drop_rate_comm_pct: float = 0.0
    errors_comm: int = 0

    def sensor_healthy(self, bit: int) -> bool | None:
        """Health of ``MAV_SYS_STATUS_SENSOR`` bit(s): None if not present or not enabled."""
        if not (self.sensors_present & bit) or not (self.sensors_enabled & bit):
            return None
        return (self.sensors_health & bit) == bit

    @property
    def unhealthy_sensors(self) -> int:
        """Bits that are present and enabled but not healthy."""
        return self.sensors_present & self.sensors_enabled & ~self.sensors_health


@dataclass(frozen=True, slots=True, kw_only=True)
class BatteryStatus(Message):
    """BATTERY_STATUS (147). ``None`` where the autopilot reports "unknown"."""

    msg_id: ClassVar[int] = 147
    battery_id: int = 0
    battery_function: int = 0
    battery_type: int = 0
    temperature_c: float | None = None
    cell_voltages_v: tuple[float, ...] = ()
    voltage_v: float | None = None
    current_a: float | None = None
    consumed_mah: float | None = None
    energy_consumed_j: float | None = None
    remaining_pct: float | None = None
    time_remaining_s: float | None = None
    charge_state: int = 0
    fault_bitmask: int = 0


@dataclass(frozen=True, slots=True, kw_only=True)
class ExtendedSysState(Message):
    """EXTENDED_SYS_STATE (245)."""

    msg_id: ClassVar[int] = 245
    vtol_state: int = 0
    landed_state: int = 0

    @property
    def landed_state_name(self) -> str:
        return enum_name(MavLandedState, self.landed_state)

    @property
    def on_ground(self) -> bool:
        return self.landed_state == MavLandedState.ON_GROUND

    @property
    def in_air(self) -> bool:
        return self.landed_state in (MavLandedState.IN_AIR, MavLandedState.TAKEOFF, MavLandedState.LANDING)


@dataclass(frozen=True, slots=True, kw_only=True)
class CommandAck(Message):
    """COMMAND_ACK (77). ``target_*`` are 0 when the sender leaves the extension fields out."""

    msg_id: ClassVar[int] = 77
    command: int = 0
    result: int = 0
    progress: int = 0
    result_param2: int = 0
    target_system: int = 0
    target_component: int = 0

    @property
    def accepted(self) -> bool:
        return self.result == MavResult.ACCEPTED

    @property
    def in_progress(self) -> bool:
        return self.result == MavResult.IN_PROGRESS

    @property
    def result_name(self) -> str:
        return enum_name(MavResult, self.result)


@dataclass(frozen=True, slots=True, kw_only=True)
class StatusText(Message):
    """STATUSTEXT (253). Long texts come in 50-character chunks sharing a non-zero ``id``.

    The link reassembles them: chunks are delivered with ``complete=False`` and their own text,
    and the last chunk is delivered with ``complete=True`` and the whole reassembled ``text``.
    A single-chunk message (``id == 0``) is ``complete`` at once.
    """

    msg_id: ClassVar[int] = 253
    severity: int = MavSeverity.INFO
    text: str = ""
    id: int = 0
    chunk_seq: int = 0
    complete: bool = True

    @property
    def severity_name(self) -> str:
        return enum_name(MavSeverity, self.severity)


@dataclass(frozen=True, slots=True, kw_only=True)
class ParamValue(Message):
    """PARAM_VALUE (22). ``value`` is decoded per ``param_type``.

    PX4 packs integer parameters *bytewise* into the float field (MAVLink parameter protocol,
    MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), so an INT32 value is the float's bit pattern;
    ``value`` is then that ``int``. ``wire_value`` is the float exactly as sent.
    """

    msg_id: ClassVar[int] = 22
    name: str = ""
    value: float | int = 0.0
    wire_value: float = 0.0
    param_type: int = 0
    count: int = 0
    index: int = 0


@dataclass(frozen=True, slots=True, kw_only=True)
class HomePosition(Message):
    """HOME_POSITION (242): geodetic home and its position in the local NED frame."""

    msg_id: ClassVar[int] = 242
    latitude_deg: float = 0.0
    longitude_deg: float = 0.0
    altitude_m: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    time_usec: int = 0


@dataclass(frozen=True, slots=True, kw_only=True)
class AutopilotVersion(Message):
    """AUTOPILOT_VERSION (148)."""

    msg_id: ClassVar[int] = 148
    capabilities: int = 0
    flight_sw_version: int = 0
    middleware_sw_version: int = 0
    os_sw_version: int = 0
    board_version: int = 0
    vendor_id: int = 0
    product_id: int = 0
    uid: int = 0
    flight_custom_version: bytes = b""

    @property
    def flight_sw_version_str(self) -> str:
        """``"1.14.3"`` (+ ``"-dev"``-style type suffix if not a release)."""
        v = self.flight_sw_version
        major, minor, patch, kind = (v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF
        suffix = {255: "", 0: "-dev", 64: "-alpha", 128: "-beta", 192: "-rc"}.get(kind, f"-{kind}")
        return f"{major}.{minor}.{patch}{suffix}"


@dataclass(frozen=True, slots=True, kw_only=True)
class Timesync(Message):
    """TIMESYNC (111). ``tc1 == 0``: a request; otherwise the reply to our ``ts1`` [ns]."""

    msg_id: ClassVar[int] = 111
    tc1_ns: int = 0
    ts1_ns: int = 0
    target_system: int = 0
    target_component: int = 0


@dataclass(frozen=True, slots=True, kw_only=True)
class Ping(Message):
    """PING (4). ``target_system == 0``: a request; otherwise a reply."""

    msg_id: ClassVar[int] = 4
    time_usec: int = 0
    ping_seq: int = 0
    target_system: int = 0
    target_component: int = 0


@fast_init    # built for every sample on the receive path (codec fast path)
@dataclass(frozen=True, slots=True, kw_only=True)
class ActuatorOutputs(Message):
    """ACTUATOR_OUTPUT_STATUS (375): PX4's ``actuator_outputs`` topic.

    ``active``: the number of outputs, as PX4 fills it (streams/ACTUATOR_OUTPUT_STATUS.hpp sets
    ``active = actuator_outputs.noutputs``, a count, though the field is named like a mask);
    ``outputs``: the first ``active`` values (at most 32), in the output driver's units. On SIH
    and the bundled emulator these are the motor commands u in [0, 1] (0 stopped, 1 full
    thrust) as allocated, before the motor dynamics; a PWM driver would carry microseconds.
    ``time_usec`` [us] is the vehicle's time stamp of the sample.
    """

    msg_id: ClassVar[int] = 375
    time_usec: int = 0
    active: int = 0
    outputs: tuple[float, ...] = ()


# --- physical bounds --------------------------------------------------------------------------
# Comparisons are written so that NaN fails them (every comparison with NaN is False).

def _within(bound: float, *values: float) -> bool:
    for v in values:
        if not -bound <= v <= bound:
            return False
    return True


def _unit(qw: float, qx: float, qy: float, qz: float) -> bool:
    n = qw * qw + qx * qx + qy * qy + qz * qz
    return (1.0 - QUAT_NORM_TOL) ** 2 <= n <= (1.0 + QUAT_NORM_TOL) ** 2


def _attitude_bad(m: Attitude) -> str | None:
    if not _within(ANGLE_MAX_RAD, m.roll_rad, m.pitch_rad, m.yaw_rad):
        return "angle"
    if not _within(RATE_MAX_RAD_S, m.p_rad_s, m.q_rad_s, m.r_rad_s):
        return "rate"
    return None


def _attitude_quaternion_bad(m: AttitudeQuaternion) -> str | None:
    if not _unit(m.qw, m.qx, m.qy, m.qz):
        return "quaternion"
    if not _within(RATE_MAX_RAD_S, m.p_rad_s, m.q_rad_s, m.r_rad_s):
        return "rate"
    return None


def _local_position_bad(m: LocalPosition) -> str | None:
    if not _within(POSITION_MAX_M, m.x_m, m.y_m, m.z_m):
        return "position"
    if not _within(VELOCITY_MAX_M_S, m.vx_m_s, m.vy_m_s, m.vz_m_s):
        return "velocity"
    return None


def _odometry_bad(m: Odometry) -> str | None:
    if not _within(POSITION_MAX_M, m.x_m, m.y_m, m.z_m):
        return "position"
    if not _within(VELOCITY_MAX_M_S, m.vx_m_s, m.vy_m_s, m.vz_m_s):
        return "velocity"
    if not _unit(m.qw, m.qx, m.qy, m.qz):
        return "quaternion"
    if not _within(RATE_MAX_RAD_S, m.p_rad_s, m.q_rad_s, m.r_rad_s):
        return "rate"
    return None


def _attitude_target_bad(m: AttitudeTarget) -> str | None:
    if not _unit(m.qw, m.qx, m.qy, m.qz):
        return "quaternion"
    if not _within(RATE_MAX_RAD_S, m.roll_rate_rad_s, m.pitch_rate_rad_s, m.yaw_rate_rad_s):
        return "rate"
    if not -1.0 <= m.thrust <= 1.0:      # normalized (reversible motors: down to -1)
        return "thrust"
    return None


def _home_position_bad(m: HomePosition) -> str | None:
    if not (-90.0 <= m.latitude_deg <= 90.0 and -180.0 <= m.longitude_deg <= 180.0):
        return "latitude/longitude"
    if not _within(POSITION_MAX_M, m.x_m, m.y_m, m.z_m, m.altitude_m):
        return "position"
    return None


def _actuator_outputs_bad(m: ActuatorOutputs) -> str | None:
    return None if _within(OUTPUT_MAX, *m.outputs) else "output"


_BOUNDS = {
    Attitude: _attitude_bad,
    AttitudeQuaternion: _attitude_quaternion_bad,
    LocalPosition: _local_position_bad,
    Odometry: _odometry_bad,
    AttitudeTarget: _attitude_target_bad,
    HomePosition: _home_position_bad,
    ActuatorOutputs: _actuator_outputs_bad,
}


def out_of_bounds(msg: Message) -> str | None:
    """The kind of field of ``msg`` that is NaN, infinite or beyond its physical bound
    (``"angle"``, ``"rate"``, ``"position"``, ...), or None if it is fine or has no bounds.

    Pure. Covers the messages that carry vehicle state (ATTITUDE, ATTITUDE_QUATERNION,
    LOCAL_POSITION_NED, ODOMETRY, ATTITUDE_TARGET, HOME_POSITION, ACTUATOR_OUTPUT_STATUS);
    the others are integers on the wire (scaled by the decoder), finite by construction.
    """
    check = _BOUNDS.get(type(msg))
    return None if check is None else check(msg)
