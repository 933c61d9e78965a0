"""Data types of the NDI controller: its inputs, its explicit state, its outputs.

Everything is a frozen dataclass with ``slots=True``, except the per-tick log record
:class:`ControllerStatus` (see there). The controller holds no state of its own: a tick is
``(ControllerState, inputs) -> (ControllerState, ControlOutput)`` and can be replayed from the
log.

``Reference`` and ``Injection`` are shared with ``antx_offboard.experiments`` (the sequencer
produces them); they are defined here, in the core the sequencer feeds.

Units: SI (m, s, rad, rad/s), NED world frame, FRD body frame, ZYX Euler angles.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from ..state import VehicleState, fast_init, fast_new

__all__ = [
    "ControlOutput",
    "ControllerState",
    "ControllerStatus",
    "HoldPoint",
    "Injection",
    "RatesCommand",
    "Reference",
    "TorqueCommand",
    "new_injection",
    "new_reference",
]


# --------------------------------------------------------------------------- inputs


@fast_init
@dataclass(frozen=True, slots=True)
class Reference:
    """Reference offsets from the hover trim.

    ``u_m_s, v_m_s, w_m_s`` [m/s]: body-frame (FRD, w down) velocity commands; ``yaw_offset_rad``
    [rad]: yaw-angle offset from the trim yaw of the hold point.
    """

    u_m_s: float = 0.0
    v_m_s: float = 0.0
    w_m_s: float = 0.0
    yaw_offset_rad: float = 0.0


@fast_init
@dataclass(frozen=True, slots=True)
class Injection:
    """Excitation added at the output stage, after the control law.

    ``rates`` stage: ``roll, pitch, yaw`` in rad/s on the body-rate setpoints; ``torque`` stage:
    normalized torques. ``thrust``: normalized thrust in both stages.
    """

    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    thrust: float = 0.0


@fast_init
@dataclass(frozen=True, slots=True)
class HoldPoint:
    """The hover trim captured at engage: NED hold position [m] and trim yaw [rad].

    Outside the excitation phase a position P loop steers toward ``(x_m, y_m, z_m)``; during
    excitation (``excite=True`` in ``Controller.step``) the position feedback is off. The yaw
    reference is always ``yaw_rad + Reference.yaw_offset_rad``.
    """

    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    yaw_rad: float = 0.0

    @classmethod
    def at(cls, vehicle: VehicleState) -> HoldPoint:
        """Hold where the vehicle is now, at its current heading."""
        return cls(vehicle.x_m, vehicle.y_m, vehicle.z_m, vehicle.yaw_rad)


#: Positional constructors (state.fast_new) for the sequencer's per-tick records.
new_reference = fast_new(Reference)
new_injection = fast_new(Injection)


# --------------------------------------------------------------------------- commands


@fast_init
@dataclass(frozen=True, slots=True)
class RatesCommand:
    """``rates`` output stage: FRD body-rate setpoints [rad/s] and normalized thrust [0, 1]
    (SET_ATTITUDE_TARGET, attitude ignored)."""

    roll_rate_rad_s: float
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float
    thrust: float


@fast_init
@dataclass(frozen=True, slots=True)
class TorqueCommand:
    """``torque`` output stage: normalized torques [-1, 1] and thrust [0, 1]
    (SET_ACTUATOR_CONTROL_TARGET group 0, controls[0..3])."""

    roll: float
    pitch: float
    yaw: float
    thrust: float


# --------------------------------------------------------------------------- state


@fast_init
@dataclass(frozen=True, slots=True)
class ControllerState:
    """Everything the controller remembers between ticks.

    Command filters (thesis section 4, "filter blocks"):
      ``u_f_m_s, v_f_m_s, w_f_m_s``: first-order filtered velocity commands [m/s];
      ``u_ref_m_s, v_ref_m_s`` (+ ``_dot_m_s2``): u_f, v_f through the attitude-filter model
      (the response the inner loop allows; what the u, v errors are measured against);
      ``roll_f_rad, roll_f_dot_rad_s, pitch_f_rad, pitch_f_dot_rad_s``: second-order filtered
      attitude commands and their rates; ``yaw_f_rad, yaw_f_dot_rad_s``: filtered yaw reference.
    Integrators (conditional integration, frozen under saturation):
      ``i_u, i_v`` = int(u_ref - u) dt, ``i_w`` = int(w_f - w) dt [m];
      ``i_roll, i_pitch`` = int(phi_f - phi) dt [rad s];
      ``i_yaw_rate`` = int(r_cmd - r) dt [rad] (torque stage; stays 0 in the rates stage);
      ``z_roll, z_pitch`` [rad/s]: rates stage only, int(kp e + ki int e) dt, the integral part
      of the Euler-rate command (the Table 5 PID integrated once); ``z_yaw`` [rad/s]: rates
      stage (inversion) only, int(kp e_r + ki int e_r) dt, the yaw-rate PI integrated once.
    ``last_thrust``: last good thrust (used by the non-finite fallback); ``ticks``: steps taken.
    """

    u_f_m_s: float = 0.0
    v_f_m_s: float = 0.0
    w_f_m_s: float = 0.0
    u_ref_m_s: float = 0.0
    u_ref_dot_m_s2: float = 0.0
    v_ref_m_s: float = 0.0
    v_ref_dot_m_s2: float = 0.0
    i_u: float = 0.0
    i_v: float = 0.0
    i_w: float = 0.0
    roll_f_rad: float = 0.0
    roll_f_dot_rad_s: float = 0.0
    pitch_f_rad: float = 0.0
    pitch_f_dot_rad_s: float = 0.0
    yaw_f_rad: float = 0.0
    yaw_f_dot_rad_s: float = 0.0
    i_roll: float = 0.0
    i_pitch: float = 0.0
    i_yaw_rate: float = 0.0
    z_roll: float = 0.0
    z_pitch: float = 0.0
    z_yaw: float = 0.0
    last_thrust: float = 0.0
    ticks: int = 0

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# --------------------------------------------------------------------------- status


# Not frozen, unlike the rest: built once per tick and only read after (by the flight log), and
# a frozen dataclass's __init__ sets each of these 46 fields through object.__setattr__, which
# costs about a third of Controller.step (bench/bench_control.py).
@dataclass(slots=True)
class ControllerStatus:
    """One tick's internals for the flight log (``/reference`` and ``/controller`` topics).

    Velocity channel c in (u, v, w): ``c_cmd_m_s`` command into the filter (reference plus
    position hold, saturated), ``c_f_m_s``/``c_f_dot_m_s2`` filtered command and derivative,
    ``c_m_s`` measured body velocity, ``nu_c`` pseudo-command [m/s^2]; ``u_ref_m_s``,
    ``v_ref_m_s``: the filtered command through the attitude-filter model (tracked by u, v).
    Attitude: ``roll_cmd_rad``/``pitch_cmd_rad`` outer-loop output after tilt saturation,
    ``*_f_rad`` filtered, ``nu_roll``/``nu_pitch``: Euler-angle acceleration pseudo-command
    [rad/s^2] (torque stage) or the Euler-rate command [rad/s] (rates stage). Yaw: ``yaw_ref_rad``
    (trim + offset), ``yaw_f_rad``, ``yaw_rate_cmd_rad_s``, ``nu_yaw`` body yaw-acceleration
    pseudo-command [rad/s^2] (rates stage ``ideal``: the feedforward r_cmd_dot only; rates stage
    ``inversion``: nu_roll/nu_pitch/nu_yaw are the angular-acceleration pseudo-commands, as in
    the torque stage). ``law``: "ndi" or "baseline" (the baseline law fills the same fields with
    its analogues, 0.0 where it has none).
    ``thrust_ctrl``: thrust before the injection. Saturation flags ``sat_*`` are True when that
    limit clipped this tick. ``dt_s``: the step actually used (clamped to [dt_min, dt_max]).
    """

    u_cmd_m_s: float
    v_cmd_m_s: float
    w_cmd_m_s: float
    u_f_m_s: float
    v_f_m_s: float
    w_f_m_s: float
    u_ref_m_s: float
    v_ref_m_s: float
    u_f_dot_m_s2: float
    v_f_dot_m_s2: float
    w_f_dot_m_s2: float
    u_m_s: float
    v_m_s: float
    w_m_s: float
    nu_u: float
    nu_v: float
    nu_w: float
    roll_cmd_rad: float
    pitch_cmd_rad: float
    roll_f_rad: float
    pitch_f_rad: float
    yaw_ref_rad: float
    yaw_f_rad: float
    yaw_rate_cmd_rad_s: float
    nu_roll: float
    nu_pitch: float
    nu_yaw: float
    thrust_ctrl: float
    i_u: float
    i_v: float
    i_w: float
    i_roll: float
    i_pitch: float
    i_yaw_rate: float
    z_roll: float
    z_pitch: float
    sat_velocity: bool
    sat_tilt_roll: bool
    sat_tilt_pitch: bool
    sat_yaw_rate_cmd: bool
    sat_roll: bool
    sat_pitch: bool
    sat_yaw: bool
    sat_thrust: bool
    dt_s: float
    dt_clamped: bool
    z_yaw: float = 0.0
    law: str = "ndi"

    @property
    def reference(self) -> dict[str, float]:
        """The ``/reference`` log record (flightlog/schemas.py): raw and filtered commands."""
        return {
            "u_m_s": self.u_cmd_m_s,
            "v_m_s": self.v_cmd_m_s,
            "w_m_s": self.w_cmd_m_s,
            "yaw_rad": self.yaw_ref_rad,
            "roll_rad": self.roll_cmd_rad,
            "pitch_rad": self.pitch_cmd_rad,
            "u_f_m_s": self.u_f_m_s,
            "v_f_m_s": self.v_f_m_s,
            "w_f_m_s": self.w_f_m_s,
            "roll_f_rad": self.roll_f_rad,
            "pitch_f_rad": self.pitch_f_rad,
            "yaw_f_rad": self.yaw_f_rad,
            "u_ref_m_s": self.u_ref_m_s,
            "v_ref_m_s": self.v_ref_m_s,
            "law": self.law,
        }

    @property
    def internals(self) -> dict[str, Any]:
        """The ``/controller`` log record (flightlog/schemas.py), plus the outer-loop terms."""
        return {
            "nu_roll": self.nu_roll,
            "nu_pitch": self.nu_pitch,
            "nu_yaw": self.nu_yaw,
            "nu_w": self.nu_w,
            "nu_u": self.nu_u,
            "nu_v": self.nu_v,
            "integrators": {
                "roll": self.i_roll,
                "pitch": self.i_pitch,
                "yaw": self.i_yaw_rate,
                "w": self.i_w,
                "u": self.i_u,
                "v": self.i_v,
                "roll_rate": self.z_roll,
                "pitch_rate": self.z_pitch,
                "yaw_rate": self.z_yaw,
            },
            "saturated": {
                "roll": self.sat_roll,
                "pitch": self.sat_pitch,
                "yaw": self.sat_yaw,
                "thrust": self.sat_thrust,
                "tilt": self.sat_tilt_roll or self.sat_tilt_pitch,
                "rates": self.sat_yaw_rate_cmd,
                "velocity": self.sat_velocity,
                "tilt_roll": self.sat_tilt_roll,
                "tilt_pitch": self.sat_tilt_pitch,
                "dt": self.dt_clamped,
            },
            "roll_cmd_rad": self.roll_cmd_rad,
            "pitch_cmd_rad": self.pitch_cmd_rad,
            "yaw_rate_cmd_rad_s": self.yaw_rate_cmd_rad_s,
            "u_f_dot_m_s2": self.u_f_dot_m_s2,
            "v_f_dot_m_s2": self.v_f_dot_m_s2,
            "w_f_dot_m_s2": self.w_f_dot_m_s2,
            "u_m_s": self.u_m_s,
            "v_m_s": self.v_m_s,
            "w_m_s": self.w_m_s,
            "thrust_ctrl": self.thrust_ctrl,
            "dt_s": self.dt_s,
            "law": self.law,
        }

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@fast_init
@dataclass(frozen=True, slots=True)
class ControlOutput:
    """What one ``Controller.step`` returns besides the new state.

    ``finite`` False means an input or the computed command was not finite (or dt was invalid):
    ``command`` is then a safe finite fallback (zero rates/torques, the last good thrust), the
    state was not advanced, ``fault`` says why, and the caller must treat it as a safety event.
    """

    command: RatesCommand | TorqueCommand
    status: ControllerStatus | None
    finite: bool = True
    fault: str = ""
