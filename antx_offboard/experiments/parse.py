"""Experiment files (``configs/experiments/*.yaml``): their shape and its validation.

File shape::

    name: long_sweep                  # optional; must equal the file name
    description: Pitch-channel quadratic sweep for the longitudinal model
    axis: longitudinal                # longitudinal | lateral | directional | vertical
    channel: pitch                    # pitch roll yaw thrust (output) | u v w yaw_angle (reference)
    injection: output                 # output | reference (must match the channel)
    trim: hover_hold                  # optional, the only trim: hold the engage position and yaw
    signal:                           # type + the signal's parameters (excitation.SIGNAL_TYPES)
      type: quadratic_sweep
      f_start_hz: 0.5
      ...
    amplitude: {rates: 0.6, torque: 0.015}   # roll/pitch/yaw: per output stage [rad/s, normalized]
    # amplitude: 0.04                 # thrust [normalized] (or per stage); u/v/w [m/s], signed
    # amplitude_deg: 30               # yaw_angle [deg], signed
    settle_s: 4.0
    recover_s: 4.0
    limits: {tilt_soft_deg: 20}       # optional overrides of SafetyLimits fields

Every problem is one :class:`ConfigError` line: ``<file>: <dotted.field>: <problem>``. Pure: this
module validates a parsed mapping; reading the file (and finding a catalogue name) is
:func:`antx_offboard.files.load_experiment`'s job.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any, Mapping

from ..config import SafetyLimits
from ..errors import ConfigError
from ..excitation import SignalParameterError, make_signal
from .experiment import AXES, CHANNELS, INJECTIONS, OUTPUT_STAGES, TRIMS, Experiment

__all__ = ["experiment_from_dict"]

_KNOWN = ("name", "description", "axis", "channel", "injection", "trim", "signal", "amplitude",
          "amplitude_deg", "settle_s", "recover_s", "limits")

#: Largest accepted |amplitude| per unit: a guard against typos, not a flight limit.
_MAX_AMPLITUDE = {"rad/s": 10.0, "normalized": 1.0, "m/s": 5.0, "rad": math.radians(180.0)}
_MAX_THRUST = 0.5
_MAX_PHASE_S = 600.0
_MAX_EXCITE_S = 3600.0

_LIMIT_FIELDS = {f.name: f for f in fields(SafetyLimits)}
_SOFT_HARD = (
    ("tilt_hard_deg", "tilt_soft_deg"),
    ("rate_hard_deg_s", "rate_soft_deg_s"),
    ("speed_hard_m_s", "speed_soft_m_s"),
    ("altitude_max_m", "altitude_min_m"),
    ("battery_warn_pct", "battery_land_pct"),
)


# --------------------------------------------------------------------------- validation


def _number(raw: Any, file: str, field: str) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise ConfigError.at(file, field, f"expected a number, got {raw!r}")
    val = float(raw)
    if not math.isfinite(val):
        raise ConfigError.at(file, field, f"must be finite, got {raw!r}")
    return val


def _duration(data: Mapping[str, Any], key: str, file: str) -> float:
    if key not in data:
        raise ConfigError.at(file, key, "missing (seconds of hover hold)")
    val = _number(data[key], file, key)
    if not 0.0 <= val <= _MAX_PHASE_S:
        raise ConfigError.at(file, key, f"{val} s is outside 0..{_MAX_PHASE_S:g} s")
    return val


def _choice(data: Mapping[str, Any], key: str, choices: tuple[str, ...], file: str,
            default: str | None = None) -> str:
    if key not in data:
        if default is not None:
            return default
        raise ConfigError.at(file, key, f"missing (one of {', '.join(choices)})")
    val = data[key]
    if not isinstance(val, str) or val not in choices:
        raise ConfigError.at(file, key, f"{val!r} is not one of {', '.join(choices)}")
    return val


def _amplitude(data: Mapping[str, Any], channel: str, file: str) -> dict[str, float]:
    units = CHANNELS[channel][2]
    injection = CHANNELS[channel][1]
    if channel == "yaw_angle":
        if "amplitude" in data:
            raise ConfigError.at(file, "amplitude", "yaw_angle takes amplitude_deg (degrees)")
        if "amplitude_deg" not in data:
            raise ConfigError.at(file, "amplitude_deg", "missing (yaw offset [deg])")
        deg = _number(data["amplitude_deg"], file, "amplitude_deg")
        if deg == 0.0 or abs(deg) > 180.0:
            raise ConfigError.at(file, "amplitude_deg", f"{deg} deg must be non-zero and within +-180 deg")
        rad = math.radians(deg)
        return {s: rad for s in OUTPUT_STAGES}
    if "amplitude_deg" in data:
        raise ConfigError.at(file, "amplitude_deg", f"only for channel yaw_angle (use amplitude for {channel})")
    if "amplitude" not in data:
        raise ConfigError.at(file, "amplitude", "missing")
    raw = data["amplitude"]
    if injection == "reference":
        val = _number(raw, file, "amplitude")
        lim = _MAX_AMPLITUDE["m/s"]
        if val == 0.0 or abs(val) > lim:
            raise ConfigError.at(file, "amplitude", f"{val} m/s must be non-zero and within +-{lim:g} m/s")
        return {s: val for s in OUTPUT_STAGES}
    if channel == "thrust" and not isinstance(raw, Mapping):
        raw = {s: raw for s in OUTPUT_STAGES}
        per_stage = False
    else:
        per_stage = True
    if not isinstance(raw, Mapping):
        raise ConfigError.at(file, "amplitude", f"expected a mapping {{rates: <rad/s>, torque: <normalized>}} for {channel}, got {raw!r}")
    for key in raw:
        if key not in OUTPUT_STAGES:
            raise ConfigError.at(file, f"amplitude.{key}", f"unknown output stage (known: {', '.join(OUTPUT_STAGES)})")
    out = {}
    for stage in OUTPUT_STAGES:
        field = f"amplitude.{stage}" if per_stage else "amplitude"
        if stage not in raw:
            raise ConfigError.at(file, field, f"missing ({units[stage]} for the {stage} output stage)")
        val = _number(raw[stage], file, field)
        lim = _MAX_THRUST if channel == "thrust" else _MAX_AMPLITUDE[units[stage]]
        if not 0.0 < val <= lim:
            raise ConfigError.at(file, field, f"{val} {units[stage]} is outside (0, {lim:g}]")
        out[stage] = val
    return out


def _limits(raw: Any, file: str) -> dict[str, float]:
    if raw is None:
        return {}
    if not isinstance(raw, Mapping):
        raise ConfigError.at(file, "limits", f"expected a mapping of safety limits, got {raw!r}")
    out: dict[str, float] = {}
    for key, value in raw.items():
        path = f"limits.{key}"
        f = _LIMIT_FIELDS.get(key) if isinstance(key, str) else None
        if f is None:
            raise ConfigError.at(file, path, f"unknown safety limit (known: {', '.join(sorted(_LIMIT_FIELDS))})")
        num = _number(value, file, path)
        lo, hi, unit = f.metadata.get("lo"), f.metadata.get("hi"), f.metadata.get("unit", "")
        u = f" {unit}" if unit else ""
        if lo is not None and num < lo:
            raise ConfigError.at(file, path, f"{num}{u} is below the minimum {lo}{u}")
        if hi is not None and num > hi:
            raise ConfigError.at(file, path, f"{num}{u} is above the maximum {hi}{u}")
        out[key] = num
    # the overrides must be coherent with the defaults they replace (the daemon re-checks
    # against the flight's own config when it applies them)
    base = SafetyLimits()
    for big, small in _SOFT_HARD:
        if big in out or small in out:
            b, s = out.get(big, getattr(base, big)), out.get(small, getattr(base, small))
            if b <= s:
                name = small if small in out and big not in out else big
                other = big if name == small else small
                rel = "less" if name == small else "greater"
                raise ConfigError.at(file, f"limits.{name}", f"must be {rel} than {other} ({b} <= {s})")
    return out


def experiment_from_dict(data: Any, file: object = "<experiment>",
                         default_name: str | None = None) -> Experiment:
    """Validate a parsed experiment mapping; errors name ``file`` and the dotted field."""
    f = str(file)
    if not isinstance(data, Mapping):
        raise ConfigError.at(f, "", f"expected a mapping of experiment fields, got {type(data).__name__}")
    for key in data:
        if key not in _KNOWN:
            raise ConfigError.at(f, str(key), f"unknown field (known: {', '.join(_KNOWN)})")

    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise ConfigError.at(f, "name", f"expected a non-empty string, got {name!r}")
    if default_name is not None and name != default_name:
        raise ConfigError.at(f, "name", f"{name!r} does not match the file name {default_name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ConfigError.at(f, "description", f"expected a string, got {description!r}")

    channel = _choice(data, "channel", tuple(CHANNELS), f)
    axis_of, injection_of, _ = CHANNELS[channel]
    axis = _choice(data, "axis", AXES, f)
    if axis != axis_of:
        raise ConfigError.at(f, "axis", f"{axis!r} does not match channel {channel!r} (which excites {axis_of})")
    injection = _choice(data, "injection", INJECTIONS, f)
    if injection != injection_of:
        raise ConfigError.at(f, "injection", f"{injection!r} does not match channel {channel!r} (a {injection_of} channel)")
    trim = _choice(data, "trim", TRIMS, f, default="hover_hold")

    if "signal" not in data:
        raise ConfigError.at(f, "signal", "missing (a mapping with type and parameters)")
    sig_raw = data["signal"]
    if not isinstance(sig_raw, Mapping):
        raise ConfigError.at(f, "signal", f"expected a mapping with type and parameters, got {sig_raw!r}")
    if "type" not in sig_raw:
        raise ConfigError.at(f, "signal.type", "missing")
    params = {k: v for k, v in sig_raw.items() if k != "type"}
    if "amplitude" in params:
        raise ConfigError.at(f, "signal.amplitude", "set the amplitude at the top level (per output stage)")
    try:
        signal = make_signal(sig_raw["type"], params)
    except SignalParameterError as exc:
        raise ConfigError.at(f, f"signal.{exc.field}", exc.problem) from None
    if signal.duration_s > _MAX_EXCITE_S:
        raise ConfigError.at(f, "signal", f"excitation lasts {signal.duration_s:g} s, more than {_MAX_EXCITE_S:g} s")

    amplitude = _amplitude(data, channel, f)
    settle_s = _duration(data, "settle_s", f)
    recover_s = _duration(data, "recover_s", f)
    limits = _limits(data.get("limits"), f)
    return Experiment(
        name=name, description=description, axis=axis, channel=channel, injection=injection,
        signal=signal, amplitude=amplitude, settle_s=settle_s, recover_s=recover_s,
        limits=limits, trim=trim, source=f,
    )
