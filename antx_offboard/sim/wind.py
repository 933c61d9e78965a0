"""Wind for the plant: steady wind, discrete gusts and optional seeded turbulence. Pure.

Wind is the NED velocity of the air mass [m/s] (the plant subtracts it from the body velocity).
Directions follow the meteorological convention: ``from_deg`` is where the wind comes *from*
(0 = from north, blowing south; 270 = from west, blowing east).

Gusts use the "1 - cosine" discrete gust shape of MIL-F-8785C / MIL-HDBK-1797::

    v(t) = V/2 * (1 - cos(2 pi (t - t0) / D))   for t0 <= t <= t0 + D

so the gust rises smoothly to its peak V at the middle of its duration D and decays back to zero.
Turbulence (optional) is a first-order Gauss-Markov process per axis (the low-order core of the
Dryden model) with standard deviation ``sigma`` and correlation time ``tau``, driven by the
caller's seeded ``random.Random``: the same seed gives the same wind.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

__all__ = ["Gust", "Wind", "WindParams", "from_direction"]


def from_direction(speed_m_s: float, from_deg: float) -> tuple[float, float, float]:
    """NED air velocity of a horizontal wind of ``speed_m_s`` coming from ``from_deg``."""
    a = math.radians(from_deg)
    return (-speed_m_s * math.cos(a), -speed_m_s * math.sin(a), 0.0)


@dataclass(frozen=True)
class Gust:
    """A 1-cosine gust: peak ``speed_m_s`` [m/s] from ``from_deg``, starting at ``t_s`` [s]."""

    t_s: float
    speed_m_s: float
    duration_s: float
    from_deg: float = 0.0

    def at(self, t_s: float) -> tuple[float, float, float]:
        tau = t_s - self.t_s
        if tau < 0.0 or tau > self.duration_s or self.duration_s <= 0.0:
            return (0.0, 0.0, 0.0)
        mag = 0.5 * self.speed_m_s * (1.0 - math.cos(2.0 * math.pi * tau / self.duration_s))
        return from_direction(mag, self.from_deg)


@dataclass(frozen=True)
class WindParams:
    """steady_ned [m/s]; turbulence sigma [m/s] and correlation time tau [s] (0 = off)."""

    steady_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gusts: tuple[Gust, ...] = ()
    turbulence_sigma_m_s: float = 0.0
    turbulence_tau_s: float = 2.0


@dataclass
class Wind:
    """Stateful only through the turbulence filter: call ``step(dt)`` once per physics step."""

    params: WindParams = field(default_factory=WindParams)
    rng: random.Random = field(default_factory=lambda: random.Random(0))
    gusts: list[Gust] = field(default_factory=list)
    _turb: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    def __post_init__(self) -> None:
        self.gusts = list(self.params.gusts) + list(self.gusts)

    def add_gust(self, gust: Gust) -> None:
        self.gusts.append(gust)

    def step(self, dt_s: float) -> None:
        """Advance the turbulence filter (exact discretisation of dx = -x/tau dt + noise)."""
        sigma, tau = self.params.turbulence_sigma_m_s, self.params.turbulence_tau_s
        if sigma <= 0.0 or tau <= 0.0:
            return
        a = math.exp(-dt_s / tau)
        b = sigma * math.sqrt(1.0 - a * a)
        g = self.rng.gauss
        t = self._turb
        t[0] = a * t[0] + b * g(0.0, 1.0)
        t[1] = a * t[1] + b * g(0.0, 1.0)
        t[2] = a * t[2] + 0.5 * b * g(0.0, 1.0)   # vertical turbulence weaker near the ground

    def at(self, t_s: float) -> tuple[float, float, float]:
        """Air velocity NED at time ``t_s`` [m/s]."""
        n, e, d = self.params.steady_ned
        for g in self.gusts:
            gn, ge, gd = g.at(t_s)
            n, e, d = n + gn, e + ge, d + gd
        t = self._turb
        return (n + t[0], e + t[1], d + t[2])

    @property
    def calm(self) -> bool:
        return (self.params.steady_ned == (0.0, 0.0, 0.0) and not self.gusts
                and self.params.turbulence_sigma_m_s <= 0.0)
