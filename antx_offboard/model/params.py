"""Model parameters and the shape of the model YAML file (read by :mod:`antx_offboard.files`).

File shape (``configs/models/antx.yaml``)::

    longitudinal:
      X_u: {value: -0.1015, unit: 1/s, sigma_pct: 21.448}
      ...
    lateral: {...}; directional: {...}; vertical: {...}
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError

__all__ = [
    "AXES",
    "AXIS_PARAMS",
    "G",
    "AxisModel",
    "Model",
    "Parameter",
    "RATE_AXES",
    "RateLoopAxis",
    "RateLoopModel",
    "model_from_dict",
    "model_to_dict",
]

#: Standard gravity [m/s^2] (the thesis's g in the A matrices).
G = 9.80665

AXES = ("longitudinal", "lateral", "directional", "vertical")

#: Parameter names per axis, thesis naming (``_d`` = delta, the control derivative).
AXIS_PARAMS: dict[str, tuple[str, ...]] = {
    "longitudinal": ("X_u", "X_q", "X_d", "M_u", "M_q", "M_d"),
    "lateral": ("Y_v", "Y_p", "Y_d", "L_v", "L_p", "L_d"),
    "directional": ("N_r", "N_d"),
    "vertical": ("Z_w", "Z_d"),
}

DEFAULT_UNITS = {
    "X_u": "1/s", "X_q": "m/(s rad)", "X_d": "m/s^2", "M_u": "rad/(s m)", "M_q": "1/s",
    "M_d": "rad/s^2", "Y_v": "1/s", "Y_p": "m/(s rad)", "Y_d": "m/s^2", "L_v": "rad/(s m)",
    "L_p": "1/s", "L_d": "rad/s^2", "N_r": "1/s", "N_d": "rad/s^2", "Z_w": "1/s",
    "Z_d": "m/s^2",
}


@dataclass(frozen=True)
class Parameter:
    """One identified parameter: ``value`` in SI ``unit``, 1-sigma as percent of the value."""

    value: float
    unit: str = ""
    sigma_pct: float = 0.0

    @property
    def sigma(self) -> float:
        """Absolute standard deviation (same unit as ``value``)."""
        return abs(self.value) * self.sigma_pct / 100.0


@dataclass(frozen=True)
class AxisModel:
    name: str
    params: Mapping[str, Parameter]

    def __getitem__(self, key: str) -> float:
        return self.params[key].value


#: Axes of the optional ``rate_loop`` block (PX4's closed body-rate loop, per axis).
RATE_AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class RateLoopAxis:
    """PX4's closed rate loop on one axis as first order plus delay: rate(s)/rate_sp(s) =
    exp(-delay_s s) / (tau_s s + 1). Both are identified parameters (value, unit s, sigma %)."""

    tau_s: Parameter
    delay_s: Parameter


@dataclass(frozen=True)
class RateLoopModel:
    """The ``rate_loop`` block: what the rates output stage actually drives (thesis eq. 6 applied
    to p' = (p_sp - p)/tau). ``gains``: the vehicle's rate-loop parameters it was identified
    with (e.g. ``{"MC_ROLLRATE_P": 0.15}``), to tell when the vehicle has been retuned since."""

    roll: RateLoopAxis
    pitch: RateLoopAxis
    yaw: RateLoopAxis
    gains: Mapping[str, float] = field(default_factory=dict)

    def axis(self, name: str) -> RateLoopAxis:
        return getattr(self, name)


@dataclass(frozen=True)
class Model:
    """The complete identified model (four decoupled axes around hover)."""

    longitudinal: AxisModel
    lateral: AxisModel
    directional: AxisModel
    vertical: AxisModel
    name: str = "antx"
    source: str = ""
    g: float = G
    meta: Mapping[str, Any] = field(default_factory=dict)
    #: PX4's closed rate loop (optional: a model identified without it has None)
    rate_loop: RateLoopModel | None = None

    def axis(self, name: str) -> AxisModel:
        return getattr(self, name)

    def value(self, name: str) -> float:
        """Value of a parameter by thesis name, e.g. ``model.value("M_d")``."""
        for axis in AXES:
            params = self.axis(axis).params
            if name in params:
                return params[name].value
        raise KeyError(name)

    def values(self) -> dict[str, float]:
        return {k: p.value for axis in AXES for k, p in self.axis(axis).params.items()}

    @property
    def hover_thrust(self) -> float:
        """Normalized hover thrust g/|Z_d| (about 0.41 for the ANT-X)."""
        return self.g / abs(self.vertical["Z_d"])

    def with_values(self, values: Mapping[str, float]) -> "Model":
        """A copy with some parameter values replaced (sigmas and units kept)."""
        axes = {}
        for axis in AXES:
            am = self.axis(axis)
            new = {
                k: replace(p, value=float(values[k])) if k in values else p
                for k, p in am.params.items()
            }
            axes[axis] = AxisModel(axis, new)
        unknown = set(values) - set(self.values())
        if unknown:
            raise KeyError(f"unknown parameters {sorted(unknown)}")
        return replace(self, **axes)

    def perturbed(self, rng: np.random.Generator, scale: float = 1.0) -> "Model":
        """Draw one model with each parameter ~ N(value, (scale*sigma)^2), independently.

        ``rng`` is the caller's seeded generator (``numpy.random.default_rng(seed)``).
        """
        vals = {}
        for axis in AXES:
            for k, p in self.axis(axis).params.items():
                vals[k] = p.value + scale * p.sigma * float(rng.standard_normal())
        return self.with_values(vals)

    def shifted(self, sigmas: Mapping[str, float]) -> "Model":
        """A copy with each named parameter moved by the given number of sigmas."""
        vals = {}
        for k, n in sigmas.items():
            p = self._param(k)
            vals[k] = p.value + n * p.sigma
        return self.with_values(vals)

    def _param(self, name: str) -> Parameter:
        for axis in AXES:
            if name in self.axis(axis).params:
                return self.axis(axis).params[name]
        raise KeyError(name)


def _number(raw: Any, file: object, path: str) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise ConfigError.at(file, path, f"expected a number, got {raw!r}")
    val = float(raw)
    if not math.isfinite(val):
        raise ConfigError.at(file, path, f"must be finite, got {raw!r}")
    return val


def model_from_dict(data: Any, file: object = "<model>") -> Model:
    """Validate a parsed model YAML mapping. Errors name ``file`` and the dotted field."""
    if not isinstance(data, Mapping):
        raise ConfigError.at(file, "", "expected a mapping with longitudinal/lateral/directional/vertical")
    axes = {}
    for axis in AXES:
        if axis not in data:
            raise ConfigError.at(file, axis, "missing section")
        section = data[axis]
        if not isinstance(section, Mapping):
            raise ConfigError.at(file, axis, "expected a mapping of parameters")
        params = {}
        for name in AXIS_PARAMS[axis]:
            path = f"{axis}.{name}"
            if name not in section:
                raise ConfigError.at(file, path, "missing parameter")
            entry = section[name]
            if isinstance(entry, Mapping):
                if "value" not in entry:
                    raise ConfigError.at(file, f"{path}.value", "missing")
                value = _number(entry["value"], file, f"{path}.value")
                sigma = _number(entry.get("sigma_pct", 0.0), file, f"{path}.sigma_pct")
                if sigma < 0:
                    raise ConfigError.at(file, f"{path}.sigma_pct", f"must be >= 0, got {sigma}")
                unit = str(entry.get("unit", DEFAULT_UNITS[name]))
            else:
                value, sigma, unit = _number(entry, file, path), 0.0, DEFAULT_UNITS[name]
            params[name] = Parameter(value, unit, sigma)
        extra = set(section) - set(AXIS_PARAMS[axis])
        if extra:
            raise ConfigError.at(file, f"{axis}.{sorted(extra)[0]}", "unknown parameter")
        axes[axis] = AxisModel(axis, params)
    for name in ("M_d", "L_d", "N_d", "Z_d"):
        if axes[_axis_of(name)].params[name].value == 0.0:
            raise ConfigError.at(file, f"{_axis_of(name)}.{name}.value", "control derivative must be non-zero (the inversion divides by it)")
    meta = {k: v for k, v in data.items() if k not in AXES and k not in ("name", "source", "rate_loop")}
    rate_loop = _rate_loop_from(data["rate_loop"], file) if data.get("rate_loop") is not None else None
    return Model(
        name=str(data.get("name", _stem(file))),
        source=str(data.get("source", "")),
        meta=meta,
        rate_loop=rate_loop,
        **axes,
    )


def _stem(file: object) -> str:
    """``configs/models/antx.yaml`` -> ``antx`` (string work only: no file-system access)."""
    base = str(file).replace("\\", "/").rsplit("/", 1)[-1]
    return base.rsplit(".", 1)[0] if "." in base.lstrip(".") else base


def _param_entry(entry: Any, file: object, path: str, unit: str) -> Parameter:
    if isinstance(entry, Mapping):
        if "value" not in entry:
            raise ConfigError.at(file, f"{path}.value", "missing")
        value = _number(entry["value"], file, f"{path}.value")
        sigma = _number(entry.get("sigma_pct", 0.0), file, f"{path}.sigma_pct")
        if sigma < 0:
            raise ConfigError.at(file, f"{path}.sigma_pct", f"must be >= 0, got {sigma}")
        return Parameter(value, str(entry.get("unit", unit)), sigma)
    return Parameter(_number(entry, file, path), unit, 0.0)


def _rate_loop_from(data: Any, file: object) -> RateLoopModel:
    if not isinstance(data, Mapping):
        raise ConfigError.at(file, "rate_loop", "expected a mapping with roll/pitch/yaw")
    extra = set(data) - set(RATE_AXES) - {"gains"}
    if extra:
        raise ConfigError.at(file, f"rate_loop.{sorted(extra)[0]}", "unknown field (roll, pitch, yaw, gains)")
    axes = {}
    for ax in RATE_AXES:
        sec = data.get(ax)
        if not isinstance(sec, Mapping):
            raise ConfigError.at(file, f"rate_loop.{ax}", "missing section (tau_s, delay_s)")
        bad = set(sec) - {"tau_s", "delay_s"}
        if bad:
            raise ConfigError.at(file, f"rate_loop.{ax}.{sorted(bad)[0]}", "unknown field (tau_s, delay_s)")
        for k in ("tau_s", "delay_s"):
            if k not in sec:
                raise ConfigError.at(file, f"rate_loop.{ax}.{k}", "missing parameter")
        tau = _param_entry(sec["tau_s"], file, f"rate_loop.{ax}.tau_s", "s")
        delay = _param_entry(sec["delay_s"], file, f"rate_loop.{ax}.delay_s", "s")
        if not tau.value > 0.0:
            raise ConfigError.at(file, f"rate_loop.{ax}.tau_s.value", f"must be > 0 s, got {tau.value}")
        if delay.value < 0.0:
            raise ConfigError.at(file, f"rate_loop.{ax}.delay_s.value", f"must be >= 0 s, got {delay.value}")
        axes[ax] = RateLoopAxis(tau, delay)
    gains_raw = data.get("gains") or {}
    if not isinstance(gains_raw, Mapping):
        raise ConfigError.at(file, "rate_loop.gains", "expected a mapping of PX4 parameter -> value")
    gains = {str(k): _number(v, file, f"rate_loop.gains.{k}") for k, v in gains_raw.items()}
    return RateLoopModel(gains=gains, **axes)


def _axis_of(name: str) -> str:
    for axis, names in AXIS_PARAMS.items():
        if name in names:
            return axis
    raise KeyError(name)


def model_to_dict(model: Model) -> dict[str, Any]:
    out: dict[str, Any] = {"name": model.name}
    if model.source:
        out["source"] = model.source
    out.update(dict(model.meta))
    for axis in AXES:
        out[axis] = {
            k: {"value": float(p.value), "unit": p.unit, "sigma_pct": float(p.sigma_pct)}
            for k, p in model.axis(axis).params.items()
        }
    if model.rate_loop is not None:
        rl: dict[str, Any] = {}
        for ax in RATE_AXES:
            a = model.rate_loop.axis(ax)
            rl[ax] = {k: {"value": float(getattr(a, k).value), "unit": getattr(a, k).unit,
                          "sigma_pct": float(getattr(a, k).sigma_pct)} for k in ("tau_s", "delay_s")}
        if model.rate_loop.gains:
            rl["gains"] = {k: float(v) for k, v in model.rate_loop.gains.items()}
        out["rate_loop"] = rl
    return out
