"""Fault specifications (``--fault``) and the wind specification (``--wind``).

Grammar (times in simulated seconds, LINK = offboard | gcs | all, default offboard)::

    loss:PCT[:LINK]                 drop PCT % of packets, both directions
    delay:MS[:LINK]                 add MS milliseconds of latency, both directions
    drop:START_S:DURATION_S[:LINK]  link silent (nothing in, nothing out) in the window
    corrupt:PCT[:LINK]              flip one byte in PCT % of packets, both directions
    battery_sag:T_S:PCT             at T_S the battery loses PCT percentage points
    gust:T_S:SPEED_M_S:DURATION_S[:FROM_DEG]   1-cosine gust (sim.wind.Gust)
    mode_switch:T_S:MODE            a ground-station mode switch at T_S (POSCTL, LOITER, LAND, ...)

Wind: ``SPEED_M_S[@FROM_DEG][,turb=SIGMA_M_S]``, e.g. ``3@270`` (3 m/s from the west).
A malformed spec raises ``ValueError`` with a one-line message (the CLI makes it a UsageError).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..sim.wind import Gust, WindParams, from_direction
from ..vocab import Px4Mode
from .modes import parse_mode

__all__ = ["Fault", "LinkFaults", "parse_fault", "parse_wind", "LINKS"]

LINKS = ("offboard", "gcs")
_KINDS = ("loss", "delay", "drop", "corrupt", "battery_sag", "gust", "mode_switch")


@dataclass(frozen=True)
class Fault:
    kind: str
    link: str = "offboard"            # "offboard" | "gcs" | "all" (link faults only)
    value: float = 0.0                # loss/corrupt %, delay ms, sag %, gust speed
    t_s: float = 0.0                  # start time (drop, battery_sag, gust, mode_switch)
    duration_s: float = 0.0           # drop, gust
    from_deg: float = 0.0             # gust direction
    mode: Px4Mode | None = None       # mode_switch
    spec: str = ""

    def applies_to(self, link: str) -> bool:
        return self.link in ("all", link)


def _num(text: str, what: str, spec: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"fault {spec!r}: {what} must be a number, got {text!r}") from None
    if not math.isfinite(v) or v < lo or v > hi:
        raise ValueError(f"fault {spec!r}: {what} must be in [{lo:g}, {hi:g}], got {text}")
    return v


def _link(parts: list[str], n: int, spec: str) -> str:
    if len(parts) == n:
        return "offboard"
    if len(parts) == n + 1:
        link = parts[n].strip().lower()
        if link in ("offboard", "gcs", "all"):
            return link
        raise ValueError(f"fault {spec!r}: unknown link {parts[n]!r} (offboard, gcs, all)")
    raise ValueError(f"fault {spec!r}: wrong number of fields")


def parse_fault(spec: str) -> Fault:
    """Parse one ``--fault`` spec; ValueError naming the problem."""
    parts = spec.strip().split(":")
    kind = parts[0].strip().lower()
    if kind not in _KINDS:
        raise ValueError(f"unknown fault {spec!r} (known: {', '.join(_KINDS)})")
    if kind in ("loss", "corrupt"):
        if len(parts) < 2:
            raise ValueError(f"fault {spec!r}: expected {kind}:PCT[:LINK]")
        return Fault(kind, _link(parts, 2, spec), _num(parts[1], "PCT", spec, 0, 100), spec=spec)
    if kind == "delay":
        if len(parts) < 2:
            raise ValueError(f"fault {spec!r}: expected delay:MS[:LINK]")
        return Fault(kind, _link(parts, 2, spec), _num(parts[1], "MS", spec, 0, 60000), spec=spec)
    if kind == "drop":
        if len(parts) < 3:
            raise ValueError(f"fault {spec!r}: expected drop:START_S:DURATION_S[:LINK]")
        return Fault(kind, _link(parts, 3, spec), t_s=_num(parts[1], "START_S", spec, 0),
                     duration_s=_num(parts[2], "DURATION_S", spec, 0), spec=spec)
    if kind == "battery_sag":
        if len(parts) != 3:
            raise ValueError(f"fault {spec!r}: expected battery_sag:T_S:PCT")
        return Fault(kind, "all", _num(parts[2], "PCT", spec, 0, 100), t_s=_num(parts[1], "T_S", spec, 0),
                     spec=spec)
    if kind == "gust":
        if len(parts) not in (4, 5):
            raise ValueError(f"fault {spec!r}: expected gust:T_S:SPEED_M_S:DURATION_S[:FROM_DEG]")
        return Fault(kind, "all", _num(parts[2], "SPEED_M_S", spec, 0, 50), t_s=_num(parts[1], "T_S", spec, 0),
                     duration_s=_num(parts[3], "DURATION_S", spec, 0.01, 600),
                     from_deg=_num(parts[4], "FROM_DEG", spec) if len(parts) == 5 else 0.0, spec=spec)
    # mode_switch
    if len(parts) != 3:
        raise ValueError(f"fault {spec!r}: expected mode_switch:T_S:MODE")
    try:
        mode = parse_mode(parts[2])
    except ValueError as exc:
        raise ValueError(f"fault {spec!r}: {exc}") from None
    return Fault(kind, "gcs", t_s=_num(parts[1], "T_S", spec, 0), mode=mode, spec=spec)


def gust_of(f: Fault) -> Gust:
    return Gust(f.t_s, f.value, f.duration_s, f.from_deg)


def parse_wind(spec: str) -> WindParams:
    """``SPEED[@FROM_DEG][,turb=SIGMA]`` -> WindParams; ValueError if malformed."""
    text = spec.strip()
    if not text:
        raise ValueError("wind spec is empty")
    fields = text.split(",")
    head = fields[0]
    speed_s, _, dir_s = head.partition("@")
    try:
        speed = float(speed_s)
        from_deg = float(dir_s) if dir_s else 0.0
    except ValueError:
        raise ValueError(f"wind {spec!r}: expected SPEED_M_S[@FROM_DEG][,turb=SIGMA_M_S]") from None
    if not (math.isfinite(speed) and 0.0 <= speed <= 50.0 and math.isfinite(from_deg)):
        raise ValueError(f"wind {spec!r}: speed must be in [0, 50] m/s")
    turb = 0.0
    for extra in fields[1:]:
        key, _, val = extra.partition("=")
        if key.strip() != "turb":
            raise ValueError(f"wind {spec!r}: unknown option {key.strip()!r} (turb=SIGMA_M_S)")
        try:
            turb = float(val)
        except ValueError:
            raise ValueError(f"wind {spec!r}: turb must be a number") from None
        if not (math.isfinite(turb) and 0.0 <= turb <= 20.0):
            raise ValueError(f"wind {spec!r}: turb must be in [0, 20] m/s")
    return WindParams(steady_ned=from_direction(speed, from_deg), turbulence_sigma_m_s=turb)


class LinkFaults:
    """The link faults active on one link (several of a kind combine: losses add, delays add)."""

    def __init__(self) -> None:
        self.loss_pct = 0.0
        self.delay_s = 0.0
        self.corrupt_pct = 0.0
        self.drops: list[tuple[float, float]] = []

    def add(self, f: Fault) -> None:
        if f.kind == "loss":
            self.loss_pct = min(100.0, self.loss_pct + f.value)
        elif f.kind == "delay":
            self.delay_s += f.value / 1000.0
        elif f.kind == "corrupt":
            self.corrupt_pct = min(100.0, self.corrupt_pct + f.value)
        elif f.kind == "drop":
            self.drops.append((f.t_s, f.t_s + f.duration_s))

    def silent(self, t_s: float) -> bool:
        return any(a <= t_s < b for a, b in self.drops)

    @property
    def active(self) -> bool:
        return bool(self.loss_pct or self.delay_s or self.corrupt_pct or self.drops)
