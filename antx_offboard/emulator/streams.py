"""Telemetry messages built from the vehicle, and PX4's default stream rates per link mode.

Rates: PX4 src/modules/mavlink/mavlink_main.cpp, Mavlink::configure_streams_to_default():
the offboard link (14580, ``-m onboard``) uses MAVLINK_MODE_ONBOARD, the ground-station link
(18570) MAVLINK_MODE_NORMAL. "unlimited" GPS_RAW_INT is sent at the emulated GPS rate (10 Hz).
SYS_STATUS health bits are filled the way MAVSDK reads them (telemetry_impl.cpp
process_sys_status: gyro/accel/mag health, GPS present+healthy = global and local position ok,
MAV_SYS_STATUS_PREARM_CHECK = armable).
"""

from __future__ import annotations

import math
from operator import itemgetter
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink2

from ..geometry import euler_to_quat, quat_rotate_inv
from .modes import base_mode_flags
from .vehicle import Vehicle

__all__ = ["BUILDERS", "DEFAULT_RATES", "MSG_IDS", "PAYLOADS", "GeoRef", "autopilot_version", "statustext"]

M = mavlink2
EARTH_RADIUS_M = 6371000.0
MAG_NED = (0.21, 0.01, 0.42)     # Earth field [gauss], roughly central Europe

# MAV_SYS_STATUS_SENSOR bits
GYRO, ACCEL, MAG, BARO, GPS = 1, 2, 4, 8, 32
RATE_CTRL, ATT_STAB, YAW_POS, Z_CTRL, XY_CTRL, MOTORS, RC = 1024, 2048, 4096, 8192, 16384, 32768, 65536
AHRS, LOGGING, BATTERY, PREARM = 0x200000, 0x1000000, 0x2000000, 0x10000000
SENSORS_PRESENT = (GYRO | ACCEL | MAG | BARO | GPS | RATE_CTRL | ATT_STAB | YAW_POS | Z_CTRL | XY_CTRL
                   | MOTORS | RC | AHRS | LOGGING | BATTERY | PREARM)

# PX4 capability bits (mavlink_main.cpp send_autopilot_capabilities), FTP included: the
# emulator answers MAVLink FTP as PX4 SITL does (emulator/ftp.py).
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | M.MAV_PROTOCOL_CAPABILITY_FTP
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | 1024 | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2   # 1024: SET_ACTUATOR_TARGET (now RESERVED3)
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
PX4_VERSION = (1 << 24) | (14 << 16) | (0 << 8) | 255     # v1.14.0, FIRMWARE_VERSION_TYPE_OFFICIAL

DEFAULT_RATES: dict[str, dict[str, float]] = {
    "onboard": {
        "HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0, "ATTITUDE": 100.0,
        "ATTITUDE_QUATERNION": 50.0, "HIGHRES_IMU": 50.0, "GLOBAL_POSITION_INT": 50.0,
        "LOCAL_POSITION_NED": 30.0, "ODOMETRY": 30.0, "ALTITUDE": 10.0, "ATTITUDE_TARGET": 10.0,
        "BATTERY_STATUS": 0.5, "HOME_POSITION": 0.5, "GPS_RAW_INT": 10.0, "SERVO_OUTPUT_RAW": 10.0,
        "VFR_HUD": 10.0, "SYSTEM_TIME": 1.0,
    },
    "normal": {
        "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "ATTITUDE": 15.0,
        "GLOBAL_POSITION_INT": 5.0, "LOCAL_POSITION_NED": 1.0, "ALTITUDE": 1.0, "ATTITUDE_TARGET": 2.0,
        "BATTERY_STATUS": 0.5, "HOME_POSITION": 0.5, "GPS_RAW_INT": 1.0, "SERVO_OUTPUT_RAW": 1.0,
        "VFR_HUD": 4.0,
    },
}


class GeoRef:
    """Flat-earth projection around the EKF origin (--home LAT,LON,ALT)."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float, epoch_us: int = 0) -> None:
        self.lat0, self.lon0, self.alt0 = lat_deg, lon_deg, alt_m
        self._coslat = math.cos(math.radians(lat_deg))
        self.epoch_us = epoch_us

    def latlon_e7(self, x: float, y: float) -> tuple[int, int]:
        lat = self.lat0 + math.degrees(x / EARTH_RADIUS_M)
        lon = self.lon0 + math.degrees(y / (EARTH_RADIUS_M * self._coslat))
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    def amsl(self, z: float) -> float:
        return self.alt0 - z


def _ms(v: Vehicle) -> int:
    return int(v.t_us // 1000)


def _quat(v: Vehicle) -> tuple[float, float, float, float]:
    s = v.measured
    return euler_to_quat(s.roll_rad, s.pitch_rad, s.yaw_rad)


def heartbeat(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    if not v.armed:
        status = M.MAV_STATE_STANDBY
    else:
        status = M.MAV_STATE_CRITICAL if v.failsafe else M.MAV_STATE_ACTIVE
    return M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
        base_mode_flags(v.nav, v.armed, v.offboard_attitude_controlled), int(v.nav), status, 3)


def _sys_status_fields(v: Vehicle, geo: GeoRef) -> tuple:
    health = SENSORS_PRESENT
    if not v.position_valid:
        health &= ~(GPS | XY_CTRL)
    if not v.prearm_ok():
        health &= ~PREARM
    if v.battery_warning >= 2:
        health &= ~BATTERY
    volt = int(v.cell_voltage * v.cfg.cells * 1000)
    return (SENSORS_PRESENT, SENSORS_PRESENT, health, 250, volt, int(v.current_a * 100),
            int(round(v.battery_pct)), 0, 0, 0, 0, 0, 0, 0, 0, 0)


def sys_status(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    return M.MAVLink_sys_status_message(*_sys_status_fields(v, geo))


def _extended_sys_state_fields(v: Vehicle, geo: GeoRef) -> tuple:
    return (M.MAV_VTOL_STATE_UNDEFINED, v.landed_state)


def extended_sys_state(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    return M.MAVLink_extended_sys_state_message(*_extended_sys_state_fields(v, geo))


def attitude(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    s = v.measured
    return M.MAVLink_attitude_message(_ms(v), s.roll_rad, s.pitch_rad, s.yaw_rad, s.p_rad_s, s.q_rad_s, s.r_rad_s)


def _attitude_quaternion_fields(v: Vehicle, geo: GeoRef) -> tuple:
    s = v.measured
    q = _quat(v)
    return (_ms(v), q[0], q[1], q[2], q[3], s.p_rad_s, s.q_rad_s, s.r_rad_s, [0.0, 0.0, 0.0, 0.0])


def attitude_quaternion(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    return M.MAVLink_attitude_quaternion_message(*_attitude_quaternion_fields(v, geo))


def _ned_to_body(v: Vehicle, n: float, e: float, d: float) -> tuple[float, float, float]:
    """A NED vector in the true body frame (the plant's attitude)."""
    ps = v.plant.state
    return quat_rotate_inv((ps.qw, ps.qx, ps.qy, ps.qz), (n, e, d))


def _highres_imu_fields(v: Vehicle, geo: GeoRef) -> tuple:
    s = v.measured
    a = v.accel_ned
    g = v.plant.g
    fx, fy, fz = _ned_to_body(v, a[0], a[1], a[2] - g)
    mx, my, mz = _ned_to_body(v, *MAG_NED)
    alt = geo.amsl(v.truth.z_m)
    press = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
    return (v.t_us, fx, fy, fz, s.p_rad_s, s.q_rad_s, s.r_rad_s, mx, my, mz, press, 0.0, alt, 25.0, 0x1FFF, 0)


def highres_imu(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    return M.MAVLink_highres_imu_message(*_highres_imu_fields(v, geo))


def _global_position_int_fields(v: Vehicle, geo: GeoRef) -> tuple:
    s = v.measured
    lat, lon = geo.latlon_e7(s.x_m, s.y_m)
    hdg = int(round(math.degrees(s.yaw_rad) * 100)) % 36000
    return (_ms(v), lat, lon, int(round(geo.amsl(s.z_m) * 1000)), int(round((v.home[2] - s.z_m) * 1000)),
            int(round(s.vx_m_s * 100)), int(round(s.vy_m_s * 100)), int(round(s.vz_m_s * 100)), hdg)


def global_position_int(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    return M.MAVLink_global_position_int_message(*_global_position_int_fields(v, geo))


def local_position_ned(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    s = v.measured
    return M.MAVLink_local_position_ned_message(_ms(v), s.x_m, s.y_m, s.z_m, s.vx_m_s, s.vy_m_s, s.vz_m_s)


def _odometry_fields(v: Vehicle, geo: GeoRef) -> tuple:
    s = v.measured
    q = _quat(v)
    u, w_, ww = _ned_to_body(v, s.vx_m_s, s.vy_m_s, s.vz_m_s)
    nan = float("nan")
    cov = [nan] + [0.0] * 20
    return (v.t_us, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, s.x_m, s.y_m, s.z_m,
            list(q), u, w_, ww, s.p_rad_s, s.q_rad_s, s.r_rad_s, cov, cov, 0,
            M.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)


def odometry(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    return M.MAVLink_odometry_message(*_odometry_fields(v, geo))


def _altitude_fields(v: Vehicle, geo: GeoRef) -> tuple:
    z = v.measured.z_m
    amsl = geo.amsl(z)
    return (v.t_us, amsl, amsl, -z, v.home[2] - z, float("nan"), v.plant.params.ground_z_m - z)


def altitude(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    return M.MAVLink_altitude_message(*_altitude_fields(v, geo))


def _attitude_target_fields(v: Vehicle, geo: GeoRef) -> tuple:
    q = v.att_sp
    r = v.rate_sp
    return (_ms(v), 0, list(q), r[0], r[1], r[2], v.thrust_sp)


def attitude_target(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    return M.MAVLink_attitude_target_message(*_attitude_target_fields(v, geo))


def battery_status(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    cell = int(v.cell_voltage * 1000)
    volts = [cell] * v.cfg.cells + [65535] * (10 - v.cfg.cells)
    charge = {0: M.MAV_BATTERY_CHARGE_STATE_OK, 1: M.MAV_BATTERY_CHARGE_STATE_LOW,
              2: M.MAV_BATTERY_CHARGE_STATE_CRITICAL, 3: M.MAV_BATTERY_CHARGE_STATE_EMERGENCY}[v.battery_warning]
    return M.MAVLink_battery_status_message(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, volts,
                                            int(v.current_a * 100), int(v.consumed_mah), -1,
                                            int(round(v.battery_pct)), 0, charge, [0, 0, 0, 0], 0, 0)


def home_position(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message | None:
    if not v.position_valid:
        return None
    hx, hy, hz = v.home
    lat, lon = geo.latlon_e7(hx, hy)
    return M.MAVLink_home_position_message(lat, lon, int(round(geo.amsl(hz) * 1000)), hx, hy, hz,
                                           [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, v.t_us)


def _gps_raw_int_fields(v: Vehicle, geo: GeoRef) -> tuple:
    s = v.measured
    lat, lon = geo.latlon_e7(s.x_m, s.y_m)
    vel = math.hypot(s.vx_m_s, s.vy_m_s)
    cog = int(round(math.degrees(math.atan2(s.vy_m_s, s.vx_m_s)) * 100)) % 36000 if vel > 0.1 else 65535
    alt_mm = int(round(geo.amsl(s.z_m) * 1000))
    return (v.t_us, M.GPS_FIX_TYPE_3D_FIX, lat, lon, alt_mm, 70, 100, int(round(vel * 100)), cog, 12,
            alt_mm, 500, 800, 200, 0, 0)


def gps_raw_int(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    return M.MAVLink_gps_raw_int_message(*_gps_raw_int_fields(v, geo))


def servo_output_raw(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    """The motor commands of ACTUATOR_OUTPUT_STATUS as PWM: 1000 + 1000 u [us], 900 disarmed."""
    return M.MAVLink_servo_output_raw_message(*_servo_output_raw_fields(v, geo))


def _servo_output_raw_fields(v: Vehicle, geo: GeoRef) -> tuple:
    if v.armed:
        out = [int(1000 + 1000 * u) for u in v.plant.motor_outputs()]
    else:
        out = [900] * 4
    out = (out + [0] * 4)[:4]
    t32 = v.t_us & 0xFFFFFFFF
    return (t32, 0, out[0], out[1], out[2], out[3], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)


def actuator_output_status(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    """PX4's ACTUATOR_OUTPUT_STATUS (streams/ACTUATOR_OUTPUT_STATUS.hpp): the actuator_outputs
    topic, ``active`` = its number of outputs (a count, as PX4 fills it), ``actuator[i]`` the
    outputs. Here: the 4 motor commands u in [0, 1] (dimensionless, 0 = stopped, 1 = full
    thrust) as allocated, before the motor lag, the values SIH reads as motor inputs;
    0 while disarmed."""
    u = list(v.plant.motor_outputs()) if v.armed else [0.0] * 4
    n = len(u)
    return M.MAVLink_actuator_output_status_message(v.t_us, n, u + [0.0] * (32 - n))


def _vfr_hud_fields(v: Vehicle, geo: GeoRef) -> tuple:
    s = v.measured
    gs = math.hypot(s.vx_m_s, s.vy_m_s)
    air = math.sqrt(s.vx_m_s ** 2 + s.vy_m_s ** 2 + s.vz_m_s ** 2)
    hdg = int(round(math.degrees(s.yaw_rad))) % 360
    thr = int(round(100 * v.plant.state.a_thrust)) if v.armed else 0
    return (air, gs, hdg, thr, geo.amsl(s.z_m), -s.vz_m_s)


def vfr_hud(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    return M.MAVLink_vfr_hud_message(*_vfr_hud_fields(v, geo))


def system_time(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    return M.MAVLink_system_time_message(geo.epoch_us + v.t_us, _ms(v))


def autopilot_version(v: Vehicle, geo: GeoRef) -> mavlink2.MAVLink_message:
    return M.MAVLink_autopilot_version_message(CAPABILITIES, PX4_VERSION, PX4_VERSION, 0, 0,
                                               [0] * 8, [0] * 8, [0] * 8, 0, 0, 1, [0] * 18)


def statustext(severity: int, text: str) -> mavlink2.MAVLink_message:
    return M.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0)


Builder = Callable[[Vehicle, GeoRef], "mavlink2.MAVLink_message | None"]

BUILDERS: dict[str, Builder] = {
    "HEARTBEAT": heartbeat, "SYS_STATUS": sys_status, "EXTENDED_SYS_STATE": extended_sys_state,
    "ATTITUDE": attitude, "ATTITUDE_QUATERNION": attitude_quaternion, "HIGHRES_IMU": highres_imu,
    "GLOBAL_POSITION_INT": global_position_int, "LOCAL_POSITION_NED": local_position_ned,
    "ODOMETRY": odometry, "ALTITUDE": altitude, "ATTITUDE_TARGET": attitude_target,
    "BATTERY_STATUS": battery_status, "HOME_POSITION": home_position, "GPS_RAW_INT": gps_raw_int,
    "SERVO_OUTPUT_RAW": servo_output_raw, "ACTUATOR_OUTPUT_STATUS": actuator_output_status,
    "VFR_HUD": vfr_hud, "SYSTEM_TIME": system_time,
    "AUTOPILOT_VERSION": autopilot_version,
}

MSG_IDS: dict[int, str] = {getattr(M, f"MAVLINK_MSG_ID_{name}"): name for name in BUILDERS}


# --------------------------------------------------------------------------- fast payloads
#
# The streams a controller asks for at the physics rate, as wire payloads straight from the
# vehicle: the same ``struct`` the generated class packs with (its ``unpacker``), the same
# values as the builder above, no message object (tests/test_emulator_streams_fast.py pins the
# frames against the builders'). The core frames them with ``link.framing.pack_v2``.

_ATTITUDE = M.MAVLink_attitude_message
_LOCAL_POSITION_NED = M.MAVLink_local_position_ned_message
_ACTUATOR_OUTPUT_STATUS = M.MAVLink_actuator_output_status_message
_AOS_ZEROS = (0.0,) * 32


_ATTITUDE_PACK = _ATTITUDE.unpacker.pack
_LOCAL_POSITION_NED_PACK = _LOCAL_POSITION_NED.unpacker.pack


def attitude_payload(v: Vehicle, geo: GeoRef) -> bytes:
    s = v.measured
    return _ATTITUDE_PACK(int(v.t_us // 1000), s.roll_rad, s.pitch_rad, s.yaw_rad, s.p_rad_s, s.q_rad_s,
                          s.r_rad_s)                              # int(...): _ms(v)


def local_position_ned_payload(v: Vehicle, geo: GeoRef) -> bytes:
    s = v.measured
    return _LOCAL_POSITION_NED_PACK(int(v.t_us // 1000), s.x_m, s.y_m, s.z_m, s.vx_m_s, s.vy_m_s, s.vz_m_s)


def actuator_output_status_payload(v: Vehicle, geo: GeoRef) -> bytes:
    if not v.armed:
        return _ACTUATOR_OUTPUT_STATUS.unpacker.pack(v.t_us, 4, *_AOS_ZEROS)
    u = tuple(v.plant.motor_outputs())
    return _ACTUATOR_OUTPUT_STATUS.unpacker.pack(v.t_us, len(u), *u, *_AOS_ZEROS[len(u):])


Payload = Callable[[Vehicle, GeoRef], bytes]


def _wire_payload(cls: type, fields: Callable[[Vehicle, GeoRef], tuple]) -> Payload:
    """The payload of ``cls(*fields(v, geo))`` as its ``pack`` lays it out: the constructor's
    arguments (``fieldnames`` order) in wire order (``ordered_fieldnames``), arrays element by
    element (``array_lengths``, in wire order), into the class's ``unpacker``."""
    names = list(cls.fieldnames)                              # type: ignore[attr-defined]
    order = [names.index(n) for n in cls.ordered_fieldnames]  # type: ignore[attr-defined]
    arrays = list(cls.array_lengths)                          # type: ignore[attr-defined]
    pack = cls.unpacker.pack                                  # type: ignore[attr-defined]
    if not any(arrays):
        get = itemgetter(*order)
        return lambda v, geo: pack(*get(fields(v, geo)))
    plan = list(zip(order, arrays))

    def payload(v: Vehicle, geo: GeoRef) -> bytes:
        f = fields(v, geo)
        flat: list = []
        for i, n in plan:
            if n:
                flat.extend(f[i])
            else:
                flat.append(f[i])
        return pack(*flat)

    return payload

#: stream -> (message id, CRC extra, payload builder): ``BUILDERS[name]``'s message packed,
#: for the streams the core sends this way (unsigned links).
PAYLOADS: dict[str, tuple[int, int, Payload]] = {
    "ATTITUDE": (_ATTITUDE.id, _ATTITUDE.crc_extra, attitude_payload),
    "LOCAL_POSITION_NED": (_LOCAL_POSITION_NED.id, _LOCAL_POSITION_NED.crc_extra, local_position_ned_payload),
    "ACTUATOR_OUTPUT_STATUS": (_ACTUATOR_OUTPUT_STATUS.id, _ACTUATOR_OUTPUT_STATUS.crc_extra,
                               actuator_output_status_payload),
}
# PX4's default 30-50 Hz streams of the offboard link, from the builders' own fields
for _name, _cls, _fields in (
        ("ATTITUDE_QUATERNION", M.MAVLink_attitude_quaternion_message, _attitude_quaternion_fields),
        ("HIGHRES_IMU", M.MAVLink_highres_imu_message, _highres_imu_fields),
        ("GLOBAL_POSITION_INT", M.MAVLink_global_position_int_message, _global_position_int_fields),
        ("ODOMETRY", M.MAVLink_odometry_message, _odometry_fields),
        # and the 5-10 Hz ones (ALTITUDE ... VFR_HUD: every 25th step at 250 Hz, both links)
        ("SYS_STATUS", M.MAVLink_sys_status_message, _sys_status_fields),
        ("EXTENDED_SYS_STATE", M.MAVLink_extended_sys_state_message, _extended_sys_state_fields),
        ("ALTITUDE", M.MAVLink_altitude_message, _altitude_fields),
        ("ATTITUDE_TARGET", M.MAVLink_attitude_target_message, _attitude_target_fields),
        ("GPS_RAW_INT", M.MAVLink_gps_raw_int_message, _gps_raw_int_fields),
        ("SERVO_OUTPUT_RAW", M.MAVLink_servo_output_raw_message, _servo_output_raw_fields),
        ("VFR_HUD", M.MAVLink_vfr_hud_message, _vfr_hud_fields)):
    PAYLOADS[_name] = (_cls.id, _cls.crc_extra, _wire_payload(_cls, _fields))
