"""Typed, validated configuration (``configs/default.yaml``).

Every field is declared once with its default, range and unit (PX4's params.yaml idea):
``spec(default, lo, hi, unit, doc)``. :func:`config_from_dict` merges a parsed file over the
defaults and reports the first bad field as ``<file>: <section.field>: <problem>``. Degrees only at
this edge (``*_deg``); the dataclasses expose radians through properties where the core needs
them. Pure: the file is read by :func:`antx_offboard.files.load_config`.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any, Mapping

from .errors import ConfigError

__all__ = [
    "BaselineGains",
    "Config",
    "ControllerConfig",
    "Gains",
    "GuardConfig",
    "LinkConfig",
    "LogConfig",
    "RuntimeConfig",
    "SafetyLimits",
    "VehicleConfig",
    "config_from_dict",
    "spec",
]


def spec(default: Any, lo: float | None = None, hi: float | None = None, unit: str = "",
         doc: str = "", choices: tuple[str, ...] | None = None) -> Any:
    """Declare a config field with its range [lo, hi], unit and description."""
    meta = {"lo": lo, "hi": hi, "unit": unit, "doc": doc, "choices": choices}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: default, metadata=meta)
    if is_dataclass(default):
        return field(default_factory=lambda: default, metadata=meta)
    return field(default=default, metadata=meta)


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class Gains:
    """PI/PID gains of one channel (thesis Table 5)."""

    kp: float = spec(0.0, 0.0, 1e4)
    ki: float = spec(0.0, 0.0, 1e5)
    kd: float = spec(0.0, 0.0, 1e3)


@dataclass(frozen=True)
class ControllerGains:
    """Table 5 of the thesis, plus the two outer P gains the thesis does not tabulate."""

    roll: Gains = spec(Gains(136.0, 200.0, 20.0), doc="roll angle PID, angular-acceleration pseudo-command")
    pitch: Gains = spec(Gains(136.0, 200.0, 20.0), doc="pitch angle PID")
    u: Gains = spec(Gains(1.8, 1.0), doc="longitudinal velocity PI")
    v: Gains = spec(Gains(1.8, 1.0), doc="lateral velocity PI")
    w: Gains = spec(Gains(1.8, 1.0), doc="vertical velocity PI")
    yaw_rate: Gains = spec(Gains(45.0, 625.0), doc="yaw rate PI")
    yaw: Gains = spec(Gains(2.5), doc="yaw angle P -> yaw-rate command (not in Table 5)")
    position: Gains = spec(Gains(0.4), doc="position hold P -> velocity command in settle/recover/hold (not in Table 5)")


@dataclass(frozen=True)
class ControllerFilters:
    velocity_tau_s: float = spec(0.35, 0.01, 10.0, "s", "first-order command filter on u, v, w commands")
    attitude_wn_rad_s: float = spec(12.0, 1.0, 100.0, "rad/s", "second-order attitude command filter natural frequency")
    attitude_zeta: float = spec(1.0, 0.3, 2.0, "", "second-order attitude command filter damping")
    yaw_wn_rad_s: float = spec(4.0, 0.5, 50.0, "rad/s", "second-order yaw-angle command filter natural frequency")
    yaw_zeta: float = spec(1.0, 0.3, 2.0, "", "yaw command filter damping")


@dataclass(frozen=True)
class ControllerLimits:
    max_tilt_deg: float = spec(25.0, 1.0, 60.0, "deg", "roll/pitch command saturation")
    max_rate_deg_s: float = spec(220.0, 10.0, 1000.0, "deg/s", "roll/pitch rate setpoint saturation")
    max_yaw_rate_deg_s: float = spec(120.0, 10.0, 1000.0, "deg/s", "yaw rate setpoint saturation")
    thrust_min: float = spec(0.08, 0.0, 1.0, "", "normalized thrust floor in flight")
    thrust_max: float = spec(0.90, 0.0, 1.0, "", "normalized thrust ceiling")
    max_velocity_m_s: float = spec(2.0, 0.1, 20.0, "m/s", "horizontal velocity command saturation")
    max_vertical_velocity_m_s: float = spec(1.5, 0.1, 10.0, "m/s", "vertical velocity command saturation")
    max_torque: float = spec(1.0, 0.01, 1.0, "", "normalized torque saturation (torque output)")

    @property
    def max_tilt_rad(self) -> float:
        return math.radians(self.max_tilt_deg)

    @property
    def max_rate_rad_s(self) -> float:
        return math.radians(self.max_rate_deg_s)

    @property
    def max_yaw_rate_rad_s(self) -> float:
        return math.radians(self.max_yaw_rate_deg_s)


@dataclass(frozen=True)
class BaselineGains:
    """The baseline law's gains: PX4's multicopter defaults (mc_pos_control, mc_att_control;
    PX4 v1.14-v1.16 param files), ranges as PX4 declares them. ``from_params`` overrides them
    with the vehicle's own parameters (MAVLink PARAM_VALUE) where it has them."""

    xy_p: float = spec(0.95, 0.0, 2.0, "1/s", "MPC_XY_P: horizontal position error -> velocity")
    z_p: float = spec(1.0, 0.1, 1.5, "1/s", "MPC_Z_P: vertical position error -> velocity")
    xy_vel_p: float = spec(1.8, 1.2, 5.0, "1/s", "MPC_XY_VEL_P_ACC: horizontal velocity error -> acceleration")
    xy_vel_i: float = spec(0.4, 0.0, 60.0, "1/s^2", "MPC_XY_VEL_I_ACC")
    xy_vel_d: float = spec(0.2, 0.0, 2.0, "", "MPC_XY_VEL_D_ACC (on the filtered measured acceleration)")
    z_vel_p: float = spec(4.0, 2.0, 15.0, "1/s", "MPC_Z_VEL_P_ACC")
    z_vel_i: float = spec(2.0, 0.2, 3.0, "1/s^2", "MPC_Z_VEL_I_ACC")
    z_vel_d: float = spec(0.0, 0.0, 2.0, "", "MPC_Z_VEL_D_ACC")
    vel_deriv_lp_hz: float = spec(5.0, 0.5, 100.0, "Hz", "MPC_VELD_LP: velocity-derivative low-pass cutoff")
    tilt_max_deg: float = spec(45.0, 1.0, 89.0, "deg", "MPC_TILTMAX_AIR (the smaller of it and controller.limits.max_tilt_deg applies)")
    roll_p: float = spec(6.5, 0.0, 12.0, "1/s", "MC_ROLL_P: roll error -> rate")
    pitch_p: float = spec(6.5, 0.0, 12.0, "1/s", "MC_PITCH_P")
    yaw_p: float = spec(2.8, 0.0, 5.0, "1/s", "MC_YAW_P")
    yaw_weight: float = spec(0.4, 0.0, 1.0, "", "MC_YAW_WEIGHT: yaw de-prioritisation in the attitude error")
    roll_rate_max_deg_s: float = spec(220.0, 1.0, 1800.0, "deg/s", "MC_ROLLRATE_MAX (the smaller of it and controller.limits applies)")
    pitch_rate_max_deg_s: float = spec(220.0, 1.0, 1800.0, "deg/s", "MC_PITCHRATE_MAX")
    yaw_rate_max_deg_s: float = spec(200.0, 1.0, 1800.0, "deg/s", "MC_YAWRATE_MAX")

    #: field -> PX4 parameter name
    PX4_NAMES: typing.ClassVar[dict[str, str]] = {
        "xy_p": "MPC_XY_P", "z_p": "MPC_Z_P", "xy_vel_p": "MPC_XY_VEL_P_ACC",
        "xy_vel_i": "MPC_XY_VEL_I_ACC", "xy_vel_d": "MPC_XY_VEL_D_ACC",
        "z_vel_p": "MPC_Z_VEL_P_ACC", "z_vel_i": "MPC_Z_VEL_I_ACC", "z_vel_d": "MPC_Z_VEL_D_ACC",
        "vel_deriv_lp_hz": "MPC_VELD_LP", "tilt_max_deg": "MPC_TILTMAX_AIR",
        "roll_p": "MC_ROLL_P", "pitch_p": "MC_PITCH_P", "yaw_p": "MC_YAW_P",
        "yaw_weight": "MC_YAW_WEIGHT", "roll_rate_max_deg_s": "MC_ROLLRATE_MAX",
        "pitch_rate_max_deg_s": "MC_PITCHRATE_MAX", "yaw_rate_max_deg_s": "MC_YAWRATE_MAX",
    }

    @classmethod
    def from_params(cls, base: BaselineGains, params: Mapping[str, float]) -> BaselineGains:
        """``base`` with every field the vehicle has a finite parameter for replaced by the
        vehicle's value (``params``: PX4 name -> value, e.g. from PARAM_VALUE). A value outside
        the field's declared range raises ConfigError naming the parameter."""
        kw: dict[str, Any] = {}
        for f in fields(cls):
            name = cls.PX4_NAMES.get(f.name)
            if name is None or name not in params:
                continue
            raw = params[name]
            if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
                continue
            kw[f.name] = _convert(float(raw), float, f.metadata, "vehicle parameters", name)
        return dataclasses.replace(base, **kw)


@dataclass(frozen=True)
class ControllerConfig:
    law: str = spec("ndi", choices=("ndi", "baseline"), doc="ndi: the thesis's inversion; baseline: PX4-like cascade, no model (take-off, holds, identification)")
    output: str = spec("rates", choices=("rates", "torque"), doc="rates: SET_ATTITUDE_TARGET body rates + thrust; torque: SET_ACTUATOR_CONTROL_TARGET")
    rates_stage: str = spec("inversion", choices=("inversion", "auto", "ideal"), doc="NDI rates stage: inversion of the model's rate_loop (PX4's closed rate loop); auto: inversion only where the ideal stage lacks margin on the model's rate loop; ideal: Table 5 integrated once, rate loop assumed ideal (limit-cycles on slow rate loops)")
    rate_hz: float = spec(250.0, 10.0, 2000.0, "Hz", "control loop rate")
    baseline: BaselineGains = spec(BaselineGains())
    gains: ControllerGains = spec(ControllerGains())
    filters: ControllerFilters = spec(ControllerFilters())
    limits: ControllerLimits = spec(ControllerLimits())


@dataclass(frozen=True)
class VehicleConfig:
    hover_thrust: str | float = spec("auto", 0.05, 0.95, "", "vertical trim: 'auto' reads MPC_THR_HOVER, 'model' uses g/|Z_d|, or a number")
    takeoff_altitude_m: float = spec(2.5, 0.5, 50.0, "m", "climb height above the engage point with --takeoff")


@dataclass(frozen=True)
class SafetyLimits:
    """Interlock limits. soft: abort the experiment and hold under the controller;
    hard: hand the vehicle back to PX4 hold at once."""

    tilt_soft_deg: float = spec(30.0, 1.0, 90.0, "deg")
    tilt_hard_deg: float = spec(45.0, 1.0, 90.0, "deg")
    rate_soft_deg_s: float = spec(250.0, 10.0, 2000.0, "deg/s", "body rate norm")
    rate_hard_deg_s: float = spec(400.0, 10.0, 2000.0, "deg/s")
    speed_soft_m_s: float = spec(3.0, 0.1, 50.0, "m/s", "ground speed norm")
    speed_hard_m_s: float = spec(5.0, 0.1, 50.0, "m/s")
    geofence_xy_m: float = spec(15.0, 0.5, 1000.0, "m", "half-width of the box around the engage point (hard)")
    altitude_min_m: float = spec(0.7, -100.0, 1000.0, "m", "lowest height above the engage-point ground (hard)")
    altitude_max_m: float = spec(20.0, 0.5, 1000.0, "m", "highest height above the engage-point ground (hard)")
    battery_warn_pct: float = spec(30.0, 0.0, 100.0, "%", "remaining below: warn")
    battery_land_pct: float = spec(15.0, 0.0, 100.0, "%", "remaining below: hand back and land")
    telemetry_timeout_s: float = spec(0.3, 0.01, 10.0, "s", "attitude/velocity older than this: hand back")
    experiment_timeout_margin_s: float = spec(10.0, 0.0, 600.0, "s", "past the experiment's planned duration: hand back")

    @property
    def tilt_soft_rad(self) -> float:
        return math.radians(self.tilt_soft_deg)

    @property
    def tilt_hard_rad(self) -> float:
        return math.radians(self.tilt_hard_deg)

    @property
    def rate_soft_rad_s(self) -> float:
        return math.radians(self.rate_soft_deg_s)

    @property
    def rate_hard_rad_s(self) -> float:
        return math.radians(self.rate_hard_deg_s)


@dataclass(frozen=True)
class LinkConfig:
    connect: str = spec("", doc="connection string; empty = start the bundled emulator")
    sysid: int = spec(1, 1, 255, "", "our MAVLink system id")
    compid: int = spec(191, 1, 255, "", "our component id (191 = onboard computer)")
    target_sysid: int = spec(1, 1, 255)
    target_compid: int = spec(1, 0, 255)
    command_timeout_s: float = spec(1.0, 0.05, 30.0, "s", "COMMAND_ACK wait per try")
    command_retries: int = spec(3, 0, 20)
    heartbeat_timeout_s: float = spec(10.0, 0.5, 300.0, "s", "wait for the vehicle's first heartbeat")
    signing_key: str = spec("", doc="MAVLink 2 signing key file (64 hex characters, mode 0600); empty: no signing")
    signing_link_id: int = spec(0, 0, 255, "", "our link id in the signatures we send")
    require_signed: bool = spec(True, doc="with a signing key: refuse unsigned vehicle messages (counted as link.unsigned)")


@dataclass(frozen=True)
class RuntimeConfig:
    engage_stream_s: float = spec(0.6, 0.5, 5.0, "s", "setpoint streaming before DO_SET_MODE OFFBOARD (PX4 needs >= 0.5 s)")
    mode_confirm_timeout_s: float = spec(3.0, 0.1, 30.0, "s", "wait for HEARTBEAT custom_mode to show OFFBOARD")
    landed_timeout_s: float = spec(60.0, 1.0, 600.0, "s", "wait for disarm after LAND")
    lockstep_timeout_s: float = spec(5.0, 0.1, 60.0, "s", "lockstep: vehicle silence that counts as link loss (wall time)")
    lockstep_free_run_speed: float = spec(10.0, 0.1, 1000.0, "x",
                                          "lockstep, bundled emulator: its clock speed (x real time) while PX4 flies "
                                          "(on the ground before OFFBOARD, landing after the hand-back); 1 = real time")


@dataclass(frozen=True)
class LogConfig:
    dir: str = spec("logs", doc="flight log directory")
    flush_interval_s: float = spec(0.5, 0.05, 1.0, "s", "MCAP chunk flush period")
    chunk_size: int = spec(262144, 4096, 1 << 26, "B")
    raw_mavlink: bool = spec(True, doc="log raw MAVLink bytes in both directions")
    queue_size: int = spec(100000, 100, 10_000_000, "", "writer queue bound (messages)")
    keep_max_mb: float = spec(2048.0, 0.0, 1e7, "MB", "serve: oldest flight logs deleted beyond this total (0: no limit)")
    keep_days: float = spec(30.0, 0.0, 3650.0, "d", "serve: flight logs older than this deleted (0: kept)")


@dataclass(frozen=True)
class GuardConfig:
    """Loss-of-control guard (``safety/guard.py``): hands back to PX4 when the law that flies is
    visibly failing. Each detector looks at a sliding window of ``window_s``; any one trips."""

    enabled: bool = spec(True, doc="the guard watches every law that flies (turn off only to reproduce a limit cycle)")
    window_s: float = spec(0.4, 0.1, 2.0, "s", "sliding window of every detector")
    saturation_fraction: float = spec(0.1, 0.01, 1.0, "", "rate (or torque) setpoint saturated this fraction of the window")
    band_hz: list = spec([1.0, 8.0], unit="Hz", doc="oscillation band [low, high] of the band-pass")
    attitude_oscillation_deg: float = spec(4.0, 0.5, 90.0, "deg", "RMS of the band-passed roll/pitch error")
    rate_oscillation_deg_s: float = spec(60.0, 5.0, 2000.0, "deg/s", "RMS of the band-passed roll/pitch rate")
    rate_error_oscillation_deg_s: float = spec(100.0, 5.0, 2000.0, "deg/s",
                                               "RMS of the band-passed roll/pitch rate setpoint minus rate")
    tracking_error_deg: float = spec(15.0, 1.0, 90.0, "deg", "roll/pitch error beyond this for the whole window")
    arm_delay_s: float = spec(0.2, 0.0, 5.0, "s", "after a law takes over, detectors wait this long (filter start-up)")
    min_swings: int = spec(3, 1, 20, "", "half-cycles above half the limit amplitude an oscillation needs")
    swing_window_s: float = spec(0.8, 0.1, 5.0, "s", "the half-cycles are counted over this window")
    excitation_factor: float = spec(2.5, 1.0, 10.0, "", "oscillation limits x this during an output-stage excitation")


@dataclass(frozen=True)
class Config:
    controller: ControllerConfig = spec(ControllerConfig())
    vehicle: VehicleConfig = spec(VehicleConfig())
    safety: SafetyLimits = spec(SafetyLimits())
    guard: GuardConfig = spec(GuardConfig())
    link: LinkConfig = spec(LinkConfig())
    runtime: RuntimeConfig = spec(RuntimeConfig())
    log: LogConfig = spec(LogConfig())


# --------------------------------------------------------------------------- loading


def _convert(value: Any, ftype: Any, meta: Mapping[str, Any], file: object, path: str) -> Any:
    if isinstance(ftype, str):  # postponed annotations
        ftype = eval(ftype, vars(typing) | globals())  # noqa: S307 - our own annotation strings
    origin = typing.get_origin(ftype)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(ftype)
        if str in options and isinstance(value, str):
            return _convert(value, str, meta, file, path)
        for opt in options:
            if opt is not str:
                return _convert(value, opt, meta, file, path)
    if is_dataclass(ftype):
        return _build(ftype, value, file, path)
    if ftype is bool:
        if not isinstance(value, bool):
            raise ConfigError.at(file, path, f"expected true/false, got {value!r}")
        return value
    if ftype in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError.at(file, path, f"expected a number, got {value!r}")
        if ftype is int and float(value) != int(value):
            raise ConfigError.at(file, path, f"expected an integer, got {value!r}")
        num = ftype(value)
        if not math.isfinite(num):
            raise ConfigError.at(file, path, f"must be finite, got {value!r}")
        lo, hi, unit = meta.get("lo"), meta.get("hi"), meta.get("unit", "")
        u = f" {unit}" if unit else ""
        if lo is not None and num < lo:
            raise ConfigError.at(file, path, f"{num}{u} is below the minimum {lo}{u}")
        if hi is not None and num > hi:
            raise ConfigError.at(file, path, f"{num}{u} is above the maximum {hi}{u}")
        return num
    if ftype is str:
        if not isinstance(value, str):
            raise ConfigError.at(file, path, f"expected a string, got {value!r}")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError.at(file, path, f"{value!r} is not one of {', '.join(choices)}")
        return value
    return value


def _build(cls: type, data: Any, file: object, prefix: str, base: Any = None) -> Any:
    """Build ``cls`` from ``data`` merged over ``base`` (the field's default instance)."""
    if base is None:
        base = cls()
    if data is None:
        return base
    if not isinstance(data, Mapping):
        raise ConfigError.at(file, prefix, f"expected a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in fields(cls)}
    for key in data:
        if key not in known:
            path = f"{prefix}.{key}" if prefix else str(key)
            raise ConfigError.at(file, path, f"unknown field (known: {', '.join(sorted(known))})")
    kwargs = {}
    for f in fields(cls):
        path = f"{prefix}.{f.name}" if prefix else f.name
        current = getattr(base, f.name)
        if f.name not in data:
            kwargs[f.name] = current
        elif is_dataclass(hints[f.name]):
            kwargs[f.name] = _build(hints[f.name], data[f.name], file, path, current)
        else:
            kwargs[f.name] = _convert(data[f.name], hints[f.name], f.metadata, file, path)
    return cls(**kwargs)


def _check(cfg: Config, file: object) -> None:
    s, lim = cfg.safety, cfg.controller.limits
    pairs = [
        ("safety.tilt_hard_deg", s.tilt_hard_deg, s.tilt_soft_deg, "safety.tilt_soft_deg"),
        ("safety.rate_hard_deg_s", s.rate_hard_deg_s, s.rate_soft_deg_s, "safety.rate_soft_deg_s"),
        ("safety.speed_hard_m_s", s.speed_hard_m_s, s.speed_soft_m_s, "safety.speed_soft_m_s"),
        ("safety.altitude_max_m", s.altitude_max_m, s.altitude_min_m, "safety.altitude_min_m"),
        ("controller.limits.thrust_max", lim.thrust_max, lim.thrust_min, "controller.limits.thrust_min"),
        ("safety.battery_warn_pct", s.battery_warn_pct, s.battery_land_pct, "safety.battery_land_pct"),
    ]
    for name, big, small, other in pairs:
        if big <= small:
            raise ConfigError.at(file, name, f"must be greater than {other} ({big} <= {small})")
    band = cfg.guard.band_hz
    if (len(band) != 2 or not all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in band)
            or not 0.1 <= band[0] < band[1] <= 40.0):
        raise ConfigError.at(file, "guard.band_hz", f"expected [low, high] in Hz with 0.1 <= low < high <= 40, got {band!r}")
    ht = cfg.vehicle.hover_thrust
    if isinstance(ht, str) and ht not in ("auto", "model"):
        raise ConfigError.at(file, "vehicle.hover_thrust", f"{ht!r} is not 'auto', 'model' or a number")


def config_from_dict(data: Any, file: object = "<config>") -> Config:
    cfg = _build(Config, data, file, "")
    _check(cfg, file)
    return cfg
