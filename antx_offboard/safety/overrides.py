"""Per-experiment overrides of :class:`antx_offboard.config.SafetyLimits` (pure, validated)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import fields, replace

from ..config import SafetyLimits
from ..errors import ConfigError

__all__ = ["SOFT_HARD_PAIRS", "apply_overrides"]

#: (larger, smaller) field pairs that must satisfy larger > smaller, as config.py checks them.
SOFT_HARD_PAIRS: tuple[tuple[str, str], ...] = (
    ("tilt_hard_deg", "tilt_soft_deg"),
    ("rate_hard_deg_s", "rate_soft_deg_s"),
    ("speed_hard_m_s", "speed_soft_m_s"),
    ("altitude_max_m", "altitude_min_m"),
    ("battery_warn_pct", "battery_land_pct"),
)

_FIELDS = {f.name: f for f in fields(SafetyLimits)}


def apply_overrides(limits: SafetyLimits, overrides: Mapping[str, float] | None,
                    source: object = "", prefix: str = "limits") -> SafetyLimits:
    """Return ``limits`` with ``overrides`` (SafetyLimits field name -> value) applied.

    Each value must be a finite number within the field's declared range; the result must keep
    every hard limit above its soft limit (:data:`SOFT_HARD_PAIRS`). Errors are one-line
    :class:`ConfigError` s of the form ``<source>: <prefix>.<field>: <problem>``. Empty or None
    overrides return ``limits`` itself.
    """
    if not overrides:
        return limits
    if not isinstance(overrides, Mapping):
        raise ConfigError.at(source, prefix, f"expected a mapping of safety limits, got {overrides!r}")
    changes: dict[str, float] = {}
    for name, value in overrides.items():
        path = f"{prefix}.{name}" if prefix else str(name)
        f = _FIELDS.get(name) if isinstance(name, str) else None
        if f is None:
            raise ConfigError.at(source, path,
                                 f"unknown safety limit (known: {', '.join(sorted(_FIELDS))})")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError.at(source, path, f"expected a number, got {value!r}")
        num = float(value)
        if not math.isfinite(num):
            raise ConfigError.at(source, path, f"must be finite, got {value!r}")
        lo, hi, unit = f.metadata.get("lo"), f.metadata.get("hi"), f.metadata.get("unit", "")
        u = f" {unit}" if unit else ""
        if lo is not None and num < lo:
            raise ConfigError.at(source, path, f"{num}{u} is below the minimum {lo}{u}")
        if hi is not None and num > hi:
            raise ConfigError.at(source, path, f"{num}{u} is above the maximum {hi}{u}")
        changes[name] = num
    result = replace(limits, **changes)
    for big, small in SOFT_HARD_PAIRS:
        b, s = getattr(result, big), getattr(result, small)
        if b <= s:
            # name the field the experiment set (the larger one if it set both or neither)
            name = small if small in changes and big not in changes else big
            other = big if name == small else small
            rel = "less" if name == small else "greater"
            raise ConfigError.at(source, f"{prefix}.{name}" if prefix else name,
                                 f"must be {rel} than {other} ({b} <= {s})")
    return result
