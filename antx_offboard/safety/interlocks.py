"""Interlock evaluation: one pure ``evaluate(inp, limits) -> Verdict`` per control tick.

The shape is PX4's failsafe framework (src/modules/commander/failsafe/framework.h): an
:class:`Action` enum ordered so that a stronger action wins, and one evaluation with time as an
argument. Every check is a plain comparison of one SI quantity against one limit of
:class:`antx_offboard.config.SafetyLimits`; the verdict is the strongest action of all events.

At-limit rule (every check)
---------------------------
A check trips only when its value is *strictly beyond* the limit: ``value > limit`` for upper
limits, ``value < limit`` for lower limits (``altitude_min_m``, battery percentages). A value
exactly equal to the limit does not trip. Degree limits are converted once with
``math.radians`` and compared in SI against the quantity computed by the formula given per kind
below. A NaN value never trips a comparison; it is reported as ``non_finite`` instead. An
infinite value trips (it is beyond any limit) *and* is reported as ``non_finite``.

Kinds, quantity [unit], limit, action
-------------------------------------
==================  ==========================================  =======================  ========
kind                value                                       limit                    action
==================  ==========================================  =======================  ========
tilt_soft           acos(cos(roll) cos(pitch)) [rad]            tilt_soft_deg            HOLD
tilt_hard           same                                        tilt_hard_deg            HANDBACK
rate_soft           sqrt(p^2 + q^2 + r^2) [rad/s]               rate_soft_deg_s          HOLD
rate_hard           same                                        rate_hard_deg_s          HANDBACK
speed_soft          sqrt(vx^2 + vy^2 + vz^2) [m/s] (3-D NED)    speed_soft_m_s           HOLD
speed_hard          same                                        speed_hard_m_s           HANDBACK
geofence            max(|x - engage_x|, |y - engage_y|) [m]     geofence_xy_m            HANDBACK
altitude_low        -(z - ground_z) [m]  (lower limit)          altitude_min_m           HANDBACK
altitude_high       -(z - ground_z) [m]                         altitude_max_m           HANDBACK
battery_warn        battery_pct [%]  (lower limit)              battery_warn_pct         WARN
battery_land        battery_pct [%]  (lower limit)              battery_land_pct         LAND
stale_telemetry     max(attitude_age_s, position_age_s) [s]     telemetry_timeout_s      HANDBACK
non_finite          number of non-finite inputs [-]             0                        HANDBACK
experiment_timeout  experiment_elapsed_s [s]                    total_s + margin_s       HANDBACK
mode_change         vehicle custom_mode                         expected custom_mode     STOP
disarmed            1 if armed else 0                           1 (armed)                STOP
invalid_input       0 (evaluation itself failed, e.g. bad type)  0                       HANDBACK
==================  ==========================================  =======================  ========

Of a soft/hard pair (tilt, rate, speed, battery) only the stronger tripped event is reported.
``altitude_low`` is skipped while ``SafetyInput.climbing`` is true (the vehicle starts on the
ground, below the floor). ``mode_change`` and ``disarmed`` are checked only once
``SafetyInput.engaged`` is true. ``experiment_timeout`` is checked only when both experiment
times are given.

Cost (plain Python, this machine): about 1.5 us for a nominal tick (no allocation: the shared
:data:`NOMINAL` verdict is returned), about 5 us with one event, about 25 us with all eleven
data-driven kinds tripping at once (``tests/test_safety.py`` bounds them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import IntEnum
from types import MappingProxyType
from typing import Mapping

from ..config import SafetyLimits
from ..state import VehicleState
from ..vocab import mode_name

__all__ = [
    "ACTION_OF_KIND",
    "Action",
    "Event",
    "NOMINAL",
    "SafetyInput",
    "Verdict",
    "evaluate",
    "evaluate_in",
]


class Action(IntEnum):
    """What the daemon does; a larger value is a stronger action and wins.

    NONE      nothing.
    WARN      tell the operator (log, STATUSTEXT, terminal); keep flying the experiment.
    HOLD      abort the excitation; hold hover under our controller (still in OFFBOARD).
    HANDBACK  switch PX4 to AUTO.LOITER and stop streaming setpoints for good in this run.
    LAND      hand back, then AUTO.LAND.
    STOP      the operator (or PX4 itself) took over: stop commanding at once, send no mode
              command, never re-engage in this run.
    """

    NONE = 0
    WARN = 1
    HOLD = 2
    HANDBACK = 3
    LAND = 4
    STOP = 5


#: The action each event kind carries (see the module docstring for value and limit).
ACTION_OF_KIND: Mapping[str, Action] = MappingProxyType(
    {
        "tilt_soft": Action.HOLD,
        "tilt_hard": Action.HANDBACK,
        "rate_soft": Action.HOLD,
        "rate_hard": Action.HANDBACK,
        "speed_soft": Action.HOLD,
        "speed_hard": Action.HANDBACK,
        "geofence": Action.HANDBACK,
        "altitude_low": Action.HANDBACK,
        "altitude_high": Action.HANDBACK,
        "battery_warn": Action.WARN,
        "battery_land": Action.LAND,
        "stale_telemetry": Action.HANDBACK,
        "non_finite": Action.HANDBACK,
        "experiment_timeout": Action.HANDBACK,
        "mode_change": Action.STOP,
        "disarmed": Action.STOP,
        "invalid_input": Action.HANDBACK,
    }
)


@dataclass(frozen=True, slots=True)
class Event:
    """One tripped interlock.

    ``value`` and ``limit`` are in the SI unit of the kind (rad, rad/s, m/s, m, %, s; see the
    module docstring); ``message`` is a one-line human text of at most 50 characters (it fits
    one MAVLink STATUSTEXT), with angles in degrees.
    """

    kind: str
    action: Action
    value: float
    limit: float
    message: str


@dataclass(frozen=True, slots=True)
class Verdict:
    """The result of one evaluation: ``action`` is the strongest of ``events`` (NONE if empty)."""

    action: Action
    events: tuple[Event, ...] = ()

    @property
    def kinds(self) -> frozenset[str]:
        return frozenset(e.kind for e in self.events)

    @property
    def reason(self) -> Event | None:
        """The first event carrying the verdict's action (None when nominal)."""
        for e in self.events:
            if e.action == self.action:
                return e
        return None


#: The verdict of a nominal tick (shared instance: evaluate() allocates nothing when all is well).
NOMINAL = Verdict(Action.NONE, ())


# Not frozen, like control.types.ControllerStatus: built once per tick and only read after;
# a frozen dataclass's __init__ stores each field through object.__setattr__ (several times the
# cost of a slot store, bench/bench_control.py). Treat it as immutable.
@dataclass(slots=True)
class SafetyInput:
    """Everything one evaluation looks at. SI units; times in seconds of the daemon's clock.

    Attributes
    ----------
    now_s : float
        The daemon's clock at this tick [s] (monotonic, or vehicle time in lockstep). Only
        checked for finiteness; kept so that a logged input replays exactly.
    state : VehicleState
        The latest vehicle state (NED position/velocity, ZYX Euler angles, FRD body rates).
    attitude_age_s, position_age_s : float
        Time since the last fresh attitude sample / local position+velocity sample [s];
        ``math.inf`` if none has arrived yet (trips ``stale_telemetry``, not ``non_finite``).
    engage_x_m, engage_y_m : float
        NED north/east of the engage point [m]: the centre of the geofence box.
    ground_z_m : float
        NED down of the ground at the engage point [m]; the height used by the altitude band
        is ``-(state.z_m - ground_z_m)``.
    battery_pct : float | None
        Battery remaining [%] (0..100); None when the vehicle does not report it (not checked).
    engaged : bool
        Our OFFBOARD engage is confirmed (vehicle HEARTBEAT shows the mode we set). Enables
        ``mode_change`` and ``disarmed``.
    expected_mode : int | None
        PX4 custom_mode (main_mode << 16 | sub_mode << 24) we last set and saw confirmed;
        None before engage. The daemon updates it on each mode it sets (e.g. AUTO.LOITER at
        hand-back) so that a later operator change is still recognised.
    pending_mode : int | None
        A custom_mode we have requested but not yet seen confirmed; the vehicle being in it is
        not a mode change (covers the hand-back transition). None when nothing is pending.
    vehicle_mode : int | None
        custom_mode of the latest vehicle HEARTBEAT; None if unknown (not checked).
    armed : bool
        MAV_MODE_FLAG_SAFETY_ARMED of the latest vehicle HEARTBEAT.
    climbing : bool
        True while the vehicle is on the ground or climbing to the flight band under our
        controller (``--takeoff``): ``altitude_low`` is not checked. The daemon clears it once
        the height first exceeds ``altitude_min_m``; an in-air engage leaves it False.
    experiment_elapsed_s : float | None
        Time since the experiment started [s]; None when no experiment runs.
    experiment_total_s : float | None
        The experiment's planned duration (settle + excite + recover) [s]; None when no
        experiment runs.
    command_finite : bool
        The controller output of this tick was finite (the daemon passes False after replacing
        a non-finite command).
    """

    now_s: float
    state: VehicleState
    attitude_age_s: float
    position_age_s: float
    engage_x_m: float
    engage_y_m: float
    ground_z_m: float
    battery_pct: float | None = None
    engaged: bool = False
    expected_mode: int | None = None
    pending_mode: int | None = None
    vehicle_mode: int | None = None
    armed: bool = True
    climbing: bool = False
    experiment_elapsed_s: float | None = None
    experiment_total_s: float | None = None
    command_finite: bool = True


# --------------------------------------------------------------------------- helpers

_DEG = 180.0 / math.pi  # rad -> deg, messages only
_RAD = math.pi / 180.0  # deg -> rad; x * _RAD is bit-identical to math.radians(x)
_MSG_LEN = 50  # MAVLink STATUSTEXT text length
_NEG_INF = -math.inf

_STATE_FIELDS = VehicleState.__slots__  # type: ignore[attr-defined]
_FLOAT_INPUTS = ("now_s", "engage_x_m", "engage_y_m", "ground_z_m", "battery_pct",
                 "experiment_elapsed_s", "experiment_total_s")

def _event(kind: str, value: float, limit: float, message: str) -> Event:
    return Event(kind, ACTION_OF_KIND[kind], float(value), float(limit), message[:_MSG_LEN])


def _non_finite_names(inp: SafetyInput) -> list[str]:
    """Names of the non-finite inputs (slow path, only after the fast sum check failed)."""
    names = []
    s = inp.state
    for f in _STATE_FIELDS:
        v = getattr(s, f)
        if not math.isfinite(v):
            names.append(f)
    for f in _FLOAT_INPUTS:
        v = getattr(inp, f)
        if v is not None and not math.isfinite(v):
            names.append(f)
    for f in ("attitude_age_s", "position_age_s"):  # +inf means "never received": stale, not NaN
        v = getattr(inp, f)
        if math.isnan(v) or v == -math.inf:
            names.append(f)
    if not inp.command_finite:
        names.append("command")
    return names


# --------------------------------------------------------------------------- evaluation


def evaluate(inp: SafetyInput, limits: SafetyLimits) -> Verdict:
    """Evaluate every interlock for this tick. Pure; never raises.

    Returns :data:`NOMINAL` when nothing trips. If the evaluation itself fails (an input of the
    wrong type), returns HANDBACK with one ``invalid_input`` event.
    """
    try:
        return _evaluate(inp, limits, inp.climbing, inp.armed, inp.experiment_elapsed_s,
                         inp.experiment_total_s)
    except Exception as exc:  # noqa: BLE001 - the guarantee is "never raises"
        return _invalid(exc)


def evaluate_in(
    inp: SafetyInput, limits: SafetyLimits, climbing: bool, armed: bool,
    experiment_elapsed_s: float | None, experiment_total_s: float | None,
) -> Verdict:
    """:func:`evaluate` of ``inp`` with these four fields in place of its own, without building
    the record (``dataclasses.replace`` costs more than the evaluation): what the supervisor
    knows of the flight (climbing, the takeoff's "disarmed is fine", the experiment's times)
    on the daemon's telemetry input, every tick. Pure; never raises."""
    try:
        return _evaluate(inp, limits, climbing, armed, experiment_elapsed_s, experiment_total_s)
    except Exception as exc:  # noqa: BLE001 - the guarantee is "never raises"
        return _invalid(exc)


def _invalid(exc: Exception) -> Verdict:
    return Verdict(
        Action.HANDBACK,
        (_event("invalid_input", 0.0, 0.0, f"safety check failed: {type(exc).__name__}"),),
    )


#: (limits, tilt_hard, tilt_soft, rate_hard, rate_soft) [rad, rad/s] of the last limits
#: evaluated (a flight evaluates one set of limits per phase)
_PREPARED: tuple = (None, 0.0, 0.0, 0.0, 0.0)


def _prepare(lim: SafetyLimits) -> tuple:
    global _PREPARED
    _PREPARED = (lim, lim.tilt_hard_deg * _RAD, lim.tilt_soft_deg * _RAD,
                 lim.rate_hard_deg_s * _RAD, lim.rate_soft_deg_s * _RAD)
    return _PREPARED


def _evaluate(
    inp: SafetyInput, lim: SafetyLimits, climbing: bool, armed: bool, elapsed: float | None,
    total: float | None,
) -> Verdict:
    s = inp.state
    events: list[Event] = []
    add = events.append

    # -- non-finite numbers: one sum is NaN/inf iff some term is (or on overflow of absurd
    # values, which the slow path then clears). Ages may legitimately be +inf (never received).
    battery = inp.battery_pct
    acc = (s.t_s + s.roll_rad + s.pitch_rad + s.yaw_rad + s.p_rad_s + s.q_rad_s + s.r_rad_s
           + s.x_m + s.y_m + s.z_m + s.vx_m_s + s.vy_m_s + s.vz_m_s
           + inp.now_s + inp.engage_x_m + inp.engage_y_m + inp.ground_z_m)
    if battery is not None:
        acc += battery
    if elapsed is not None:
        acc += elapsed
    if total is not None:
        acc += total
    a_age = inp.attitude_age_s
    p_age = inp.position_age_s
    if (acc - acc != 0.0 or not (_NEG_INF < a_age) or not (_NEG_INF < p_age)
            or not inp.command_finite):  # `not (-inf < age)`: NaN or -inf
        if elapsed is not inp.experiment_elapsed_s or total is not inp.experiment_total_s:
            inp = replace(inp, experiment_elapsed_s=elapsed, experiment_total_s=total)
        names = _non_finite_names(inp)
        if names:
            add(_event("non_finite", float(len(names)), 0.0,
                       "non-finite " + ",".join(names) + ": hand back"))

    # -- tilt (ZYX Euler: body z vs NED down has cos = cos(roll) cos(pitch))
    try:
        tilt = math.acos(math.cos(s.roll_rad) * math.cos(s.pitch_rad))
    except ValueError:  # cos(inf)
        tilt = math.nan
    # the limits in SI, computed once per limits object (they are frozen)
    pre = _PREPARED
    if pre[0] is not lim:
        pre = _prepare(lim)
    _, tilt_hard, tilt_soft, rate_hard, rate_soft = pre
    hard = tilt_hard
    soft = tilt_soft
    if tilt > hard:
        add(_event("tilt_hard", tilt, hard,
                   f"tilt {tilt * _DEG:.1f} > {lim.tilt_hard_deg:.1f} deg: hand back"))
    elif tilt > soft:
        add(_event("tilt_soft", tilt, soft,
                   f"tilt {tilt * _DEG:.1f} > {lim.tilt_soft_deg:.1f} deg: hold"))

    # -- body rate norm
    p, q, r = s.p_rad_s, s.q_rad_s, s.r_rad_s
    rate = math.sqrt(p * p + q * q + r * r)
    hard = rate_hard
    soft = rate_soft
    if rate > hard:
        add(_event("rate_hard", rate, hard,
                   f"rate {rate * _DEG:.0f} > {lim.rate_hard_deg_s:.0f} deg/s: hand back"))
    elif rate > soft:
        add(_event("rate_soft", rate, soft,
                   f"rate {rate * _DEG:.0f} > {lim.rate_soft_deg_s:.0f} deg/s: hold"))

    # -- speed norm (3-D, NED)
    vx, vy, vz = s.vx_m_s, s.vy_m_s, s.vz_m_s
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    if speed > lim.speed_hard_m_s:
        add(_event("speed_hard", speed, lim.speed_hard_m_s,
                   f"speed {speed:.2f} > {lim.speed_hard_m_s:.2f} m/s: hand back"))
    elif speed > lim.speed_soft_m_s:
        add(_event("speed_soft", speed, lim.speed_soft_m_s,
                   f"speed {speed:.2f} > {lim.speed_soft_m_s:.2f} m/s: hold"))

    # -- geofence box around the engage point
    dx = abs(s.x_m - inp.engage_x_m)
    dy = abs(s.y_m - inp.engage_y_m)
    dist = dx if dx >= dy else dy
    if dx != dx or dy != dy:
        dist = math.nan
    if dist > lim.geofence_xy_m:
        add(_event("geofence", dist, lim.geofence_xy_m,
                   f"geofence {dist:.1f} > {lim.geofence_xy_m:.1f} m: hand back"))

    # -- altitude band above the engage-point ground
    height = inp.ground_z_m - s.z_m
    if height > lim.altitude_max_m:
        add(_event("altitude_high", height, lim.altitude_max_m,
                   f"height {height:.2f} > {lim.altitude_max_m:.2f} m: hand back"))
    elif height < lim.altitude_min_m and not climbing:
        add(_event("altitude_low", height, lim.altitude_min_m,
                   f"height {height:.2f} < {lim.altitude_min_m:.2f} m: hand back"))

    # -- battery
    if battery is not None:
        if battery < lim.battery_land_pct:
            add(_event("battery_land", battery, lim.battery_land_pct,
                       f"battery {battery:.0f} < {lim.battery_land_pct:.0f} %: land"))
        elif battery < lim.battery_warn_pct:
            add(_event("battery_warn", battery, lim.battery_warn_pct,
                       f"battery {battery:.0f} < {lim.battery_warn_pct:.0f} %: warn"))

    # -- stale telemetry
    timeout = lim.telemetry_timeout_s
    if a_age > timeout or p_age > timeout:
        if a_age > timeout and p_age > timeout:
            which, age = "att+pos", (a_age if a_age >= p_age else p_age)
        elif a_age > timeout:
            which, age = "attitude", a_age
        else:
            which, age = "position", p_age
        add(_event("stale_telemetry", age, timeout,
                   f"stale {which} {age * 1e3:.0f} > {timeout * 1e3:.0f} ms: hand back"))

    # -- experiment time-out
    if elapsed is not None and total is not None:
        end = total + lim.experiment_timeout_margin_s
        if elapsed > end:
            add(_event("experiment_timeout", elapsed, end,
                       f"experiment {elapsed:.1f} > {end:.1f} s: hand back"))

    # -- operator (or PX4 failsafe) mode change, vehicle disarmed under us
    if inp.engaged:
        mode = inp.vehicle_mode
        expected = inp.expected_mode
        if (mode is not None and expected is not None and mode != expected
                and mode != inp.pending_mode):
            add(_event("mode_change", float(mode), float(expected),
                       f"mode {mode_name(mode)} not ours ({mode_name(expected)}): stop"))
        if not armed:
            add(_event("disarmed", 0.0, 1.0, "vehicle disarmed under us: stop"))

    if not events:
        return NOMINAL
    action = Action.NONE
    for e in events:
        if e.action > action:
            action = e.action
    return Verdict(action, tuple(events))
