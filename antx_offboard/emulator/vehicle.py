"""The emulated vehicle: PX4's commander/navigator behaviour around the identified plant.

No sockets, no clock: ``step()`` advances one physics step of simulated time; commands and
setpoints are method calls stamped with the simulated time of arrival. What it implements and
where the behaviour comes from (PX4 v1.14 sources):

- Modes and the HEARTBEAT encoding: ``modes.py``.
- Arming (Commander::arm / HealthAndArmingChecks): refused with TEMPORARILY_REJECTED and a
  STATUSTEXT while the estimator initialises, in a mode that cannot arm (AUTO.LAND, AUTO.RTL,
  AUTO.MISSION without a mission), in OFFBOARD without a setpoint stream, with a critical
  battery. ``param2 = ARM_DISARM_FORCE`` (21196) forces arming and disarming (disarm in the air).
  Normal disarm in the air is refused ("Disarming denied: not landed").
- Auto-disarm (Commander, _auto_disarm_landed): landed for COM_DISARM_PRFLT after arming
  without take-off, for COM_DISARM_LAND after a flight.
- Offboard (offboardCheck.cpp, failsafe.cpp checkModeFallback, framework.cpp): the offboard
  signal is available while the last setpoint is younger than COM_OF_LOSS_T; switching to
  OFFBOARD needs it. Armed in OFFBOARD without it the failsafe selects the COM_OBL_RC_ACT mode
  and ``failsafe`` is set (HEARTBEAT system_status CRITICAL). The user-intended mode stays
  OFFBOARD, so when the stream resumes the vehicle returns to OFFBOARD by itself; an
  operator's mode change replaces the user-intended mode and ends that.
  A virtual RC with centred sticks is assumed present (COM_RC_IN_MODE would otherwise replace
  the Position fallback with the RC-loss action), so manual modes can run: POSCTL and AUTO
  modes hold position, ALTCTL altitude, STABILIZED/MANUAL level attitude with hover thrust,
  ACRO zero rates.
- Vehicles (``KINDS``): ``antx``, the identified ANT-X model (``sim.Plant``), and ``sih_quadx``,
  PX4 SIH's default quadrotor as physics (``sim.QuadXPlant``). They differ in their plant and
  parameters and in what their PX4 does: on sih_quadx (PX4 >= 1.14, measured on SIH SITL)
  ATTITUDE streams at most about 230 Hz and LOCAL_POSITION_NED about 130 Hz whatever is
  requested, SET_ACTUATOR_CONTROL_TARGET is ignored (PX4 1.14 dropped it) and a
  SET_MESSAGE_INTERVAL for ACTUATOR_CONTROL_TARGET fails; the antx vehicle keeps the emulator's
  earlier behaviour (direct torque setpoints accepted, no stream caps).
- AUTO.TAKEOFF climbs to MIS_TAKEOFF_ALT (or the command's altitude) at MPC_TKO_SPEED and
  switches to AUTO.LOITER within NAV_MC_ALT_RAD; AUTO.LAND descends at MPC_LAND_SPEED and
  auto-disarms after landing; AUTO.RTL climbs to RTL_RETURN_ALT, returns, lands.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping
from dataclasses import dataclass, field

from ..geometry import Quat, euler_to_quat, wrap_pi
from ..model import Model
from ..sim import NoiseParams, Plant, PlantParams, RateGains, measure
from ..sim.px4 import CascadeGains, PositionControl, attitude_control
from ..sim.wind import Wind
from ..state import VehicleState
from ..vocab import MavLandedState, MavResult, MavSeverity, Px4Mode
from .params import ParamServer, default_params

__all__ = ["KINDS", "EmulatedVehicleConfig", "Setpoint", "Vehicle", "VehicleKind"]


# The modes as module constants: ``Px4Mode.X`` is a class attribute lookup through the enum
# metaclass (~0.1 us each in CPython 3.11), and the step compares modes several times.
_ACRO = Px4Mode.ACRO
_ALTCTL = Px4Mode.ALTCTL
_AUTO_LAND = Px4Mode.AUTO_LAND
_AUTO_LOITER = Px4Mode.AUTO_LOITER
_AUTO_MISSION = Px4Mode.AUTO_MISSION
_AUTO_RTL = Px4Mode.AUTO_RTL
_AUTO_TAKEOFF = Px4Mode.AUTO_TAKEOFF
_MANUAL = Px4Mode.MANUAL
_OFFBOARD = Px4Mode.OFFBOARD
_POSCTL = Px4Mode.POSCTL
_STABILIZED = Px4Mode.STABILIZED

# COM_OBL_RC_ACT -> fallback mode (failsafe.cpp fromOffboardLossActParam); 6 terminate, 7 disarm
_OBL_ACTIONS = {0: _POSCTL, 1: _ALTCTL, 2: _STABILIZED, 3: _AUTO_RTL,
                4: _AUTO_LAND, 5: _AUTO_LOITER}

#: (warning level, threshold parameter, severity, STATUSTEXT), the most severe first
_BATTERY_LEVELS = ((3, "BAT_EMERGEN_THR", MavSeverity.EMERGENCY, "Emergency battery level, land immediately"),
                   (2, "BAT_CRIT_THR", MavSeverity.CRITICAL, "Critical battery level, land now"),
                   (1, "BAT_LOW_THR", MavSeverity.WARNING, "Low battery level, return advised"))

_POSITION_MODES = (_POSCTL, _AUTO_LOITER, _AUTO_TAKEOFF, _AUTO_LAND, _AUTO_RTL,
                   _AUTO_MISSION)
_PREVENT_ARMING = (_AUTO_LAND, _AUTO_RTL)


@dataclass(frozen=True)
class VehicleKind:
    """What differs between the emulated vehicles beyond their plant."""

    name: str
    #: stream -> the most its PX4 sends [Hz], whatever SET_MESSAGE_INTERVAL asks
    stream_max_hz: Mapping[str, float] = field(default_factory=dict)
    #: SET_ACTUATOR_CONTROL_TARGET honoured as a torque setpoint (PX4 < 1.14)
    actuator_control_target: bool = True
    #: SET_MESSAGE_INTERVAL(ACTUATOR_CONTROL_TARGET) answered FAILED (PX4 >= 1.14 has no stream)
    refuse_actuator_control_target_stream: bool = False


KINDS: dict[str, VehicleKind] = {
    "antx": VehicleKind("antx"),
    "sih_quadx": VehicleKind("sih_quadx", {"ATTITUDE": 230.0, "LOCAL_POSITION_NED": 130.0},
                             actuator_control_target=False, refuse_actuator_control_target_stream=True),
}


@dataclass(frozen=True)
class EmulatedVehicleConfig:
    rate_hz: float = 250.0                  # physics rate [Hz]
    seed: int = 0
    ekf_init_s: float = 1.0                 # estimator start-up: no position, no arming [s]
    noise: NoiseParams = field(default_factory=NoiseParams)
    endurance_s: float = 900.0              # full battery at hover thrust [s]
    cells: int = 4


@dataclass
class Setpoint:
    """The latest offboard setpoint, stamped with its simulated arrival time."""

    kind: str                                # rates | attitude | velocity | position | torque
    t_s: float
    rates: tuple[float, float, float] = (0.0, 0.0, 0.0)
    thrust: float = 0.0
    q: Quat = (1.0, 0.0, 0.0, 0.0)
    torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pos: tuple[float | None, float | None, float | None] = (None, None, None)
    vel: tuple[float | None, float | None, float | None] = (None, None, None)
    yaw: float | None = None
    yaw_rate: float | None = None


class Vehicle:
    """One emulated PX4 quadrotor. Time advances only through ``step()``."""

    def __init__(self, model: Model | None, config: EmulatedVehicleConfig | None = None,
                 wind: Wind | None = None, params: ParamServer | None = None,
                 plant: Plant | None = None) -> None:
        """``model``: the antx vehicle's truth; ``plant``: any other plant (e.g. ``QuadXPlant``,
        then ``model`` is None), stepped at ``config.rate_hz``."""
        self.cfg = config or EmulatedVehicleConfig()
        self.model = model
        self.dt = 1.0 / self.cfg.rate_hz
        if plant is None:
            if model is None:
                raise ValueError("Vehicle needs a model or a plant")
            plant = Plant(model, PlantParams(dt_s=self.dt))
        self.plant = plant
        self.kind = KINDS[plant.kind]
        self.params = params or ParamServer(default_params(plant.hover_thrust))
        self.wind = wind or Wind()
        self.rng = random.Random(self.cfg.seed)
        self._params_version = -1
        self.gains = CascadeGains(hover_thrust=plant.hover_thrust)
        self.posctl = PositionControl(self.gains)
        self._apply_params()
        # commander state
        self.armed = False
        self.user_mode = _AUTO_LOITER       # PX4 boots in Hold
        self.nav = _AUTO_LOITER
        self.failsafe = False
        self.mode_log: list[tuple[float, str]] = []     # (sim time, mode) of every mode change
        self.taken_off = False
        self._landed_time = 0.0
        self.home = (0.0, 0.0, 0.0)            # local NED of home (= EKF origin at boot)
        self.home_set = False
        # navigator state
        self._hold: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._hold_yaw = 0.0
        self._takeoff_z = -2.5
        self._takeoff_alt_override: float | None = None
        self._rtl_phase = 0
        # offboard
        self.sp: Setpoint | None = None
        # outputs observed by the streams
        self.att_sp: Quat = (1.0, 0.0, 0.0, 0.0)
        self.rate_sp = (0.0, 0.0, 0.0)
        self.thrust_sp = 0.0
        self.torque_out = (0.0, 0.0, 0.0)
        # battery
        self.battery_pct = 100.0
        self.current_a = 0.0
        self.consumed_mah = 0.0
        self._bat_warned = 0
        self._bat_levels_version = -1
        self._bat_levels: tuple[tuple[float, int, int, str], ...] = ()
        # messages for the ground (severity, text)
        self.statustexts: list[tuple[int, str]] = []
        self._t_us_steps = -1
        self._t_us = 0
        self.truth = self.plant.vehicle_state()
        self._measured = self.truth
        self._measured_step = -1
        self._prev_vel = (0.0, 0.0, 0.0)
        self.accel_ned = (0.0, 0.0, 0.0)

    # ------------------------------------------------------------------ time

    @property
    def steps(self) -> int:
        return self.plant.state.steps

    @property
    def t_s(self) -> float:
        return self.plant.state.steps * self.dt

    @property
    def t_us(self) -> int:
        steps = self.plant.state.steps
        if steps != self._t_us_steps:        # several streams per step read it
            self._t_us_steps = steps
            self._t_us = int(round(steps * 1e6 / self.cfg.rate_hz))
        return self._t_us

    @property
    def measured(self) -> VehicleState:
        """Telemetry as reported: truth plus seeded noise, drawn once per step on first use.

        Drawn lazily so that the noise sequence depends only on the (simulated-time) stream
        schedule, and steps nobody reports cost no random draws.
        """
        if self._measured_step != self.plant.state.steps:
            self._measured_step = self.plant.state.steps
            self._measured = measure(self.truth, self.rng, self.cfg.noise)
        return self._measured

    @property
    def landed(self) -> bool:
        return self.plant.state.landed

    @property
    def position_valid(self) -> bool:
        return self.t_s >= self.cfg.ekf_init_s

    def offboard_available(self) -> bool:
        sp = self.sp
        return sp is not None and self.t_s < sp.t_s + self.params["COM_OF_LOSS_T"]

    def _log_mode(self) -> None:
        self.mode_log.append((self.t_s, self.nav.label))
        if len(self.mode_log) > 256:
            del self.mode_log[:128]

    def _text(self, severity: int, text: str) -> None:
        self.statustexts.append((severity, text))

    # ------------------------------------------------------------------ parameters

    def _apply_params(self) -> None:
        if self.params.version == self._params_version:
            return
        self._params_version = self.params.version
        p = self.params
        rl = self.plant.rate_loop
        rl.gains = (
            RateGains(p["MC_ROLLRATE_P"], p["MC_ROLLRATE_I"], p["MC_ROLLRATE_D"], p["MC_RR_INT_LIM"]),
            RateGains(p["MC_PITCHRATE_P"], p["MC_PITCHRATE_I"], p["MC_PITCHRATE_D"], p["MC_PR_INT_LIM"]),
            RateGains(p["MC_YAWRATE_P"], p["MC_YAWRATE_I"], p["MC_YAWRATE_D"], p["MC_YR_INT_LIM"]),
        )
        d2r = math.radians
        self.gains = CascadeGains(
            roll_p=p["MC_ROLL_P"], pitch_p=p["MC_PITCH_P"], yaw_p=p["MC_YAW_P"], yaw_weight=p["MC_YAW_WEIGHT"],
            roll_rate_max=d2r(p["MC_ROLLRATE_MAX"]), pitch_rate_max=d2r(p["MC_PITCHRATE_MAX"]),
            yaw_rate_max=d2r(p["MC_YAWRATE_MAX"]), xy_p=p["MPC_XY_P"], z_p=p["MPC_Z_P"],
            xy_vel_p=p["MPC_XY_VEL_P_ACC"], xy_vel_i=p["MPC_XY_VEL_I_ACC"], xy_vel_d=p["MPC_XY_VEL_D_ACC"],
            z_vel_p=p["MPC_Z_VEL_P_ACC"], z_vel_i=p["MPC_Z_VEL_I_ACC"], z_vel_d=p["MPC_Z_VEL_D_ACC"],
            xy_vel_max=p["MPC_XY_VEL_MAX"], z_vel_max_up=p["MPC_Z_VEL_MAX_UP"], z_vel_max_dn=p["MPC_Z_VEL_MAX_DN"],
            tilt_max=d2r(p["MPC_TILTMAX_AIR"]), thr_min=p["MPC_THR_MIN"], thr_max=p["MPC_THR_MAX"],
            hover_thrust=p["MPC_THR_HOVER"], g=self.plant.g)
        self.posctl.gains = self.gains

    # ------------------------------------------------------------------ arming

    def _arm_refusal(self) -> str | None:
        """Why arming is refused now (None = the pre-arm checks pass)."""
        if not self.position_valid:
            return "Arming denied: estimator not ready, no valid position estimate"
        if self.nav in _PREVENT_ARMING:
            return "Arming denied: Mode not suitable for arming"
        if self.nav == _AUTO_MISSION:
            return "Arming denied: No valid mission available"
        if self.nav == _OFFBOARD and not self.offboard_available():
            return "Arming denied: No offboard signal"
        if self.battery_pct <= 100.0 * self.params["BAT_CRIT_THR"]:
            return "Arming denied: battery level critical"
        return None

    def prearm_ok(self) -> bool:
        return self.armed or self._arm_refusal() is None

    def arm(self, forced: bool = False) -> int:
        if self.armed:
            return MavResult.ACCEPTED
        if not forced:
            why = self._arm_refusal()
            if why is not None:
                self._text(MavSeverity.CRITICAL, why)
                return MavResult.TEMPORARILY_REJECTED
        self.armed = True
        self.taken_off = not self.landed
        self._landed_time = 0.0
        self.home = (self.truth.x_m, self.truth.y_m, self.plant.params.ground_z_m if self.landed else self.truth.z_m)
        self.home_set = True
        self.posctl.reset()
        self.plant.rate_loop.reset()
        self._enter(self.nav)
        self._text(MavSeverity.INFO, "Armed by external command")
        return MavResult.ACCEPTED

    def disarm(self, forced: bool = False, reason: str = "external command") -> int:
        if not self.armed:
            return MavResult.ACCEPTED
        if not forced and not self.landed:
            self._text(MavSeverity.CRITICAL, "Disarming denied: not landed")
            return MavResult.TEMPORARILY_REJECTED
        self.armed = False
        self.failsafe = False
        self.plant.rate_loop.reset()
        self._text(MavSeverity.INFO, f"Disarmed by {reason}")
        return MavResult.ACCEPTED

    # ------------------------------------------------------------------ modes

    def _mode_refusal(self, mode: Px4Mode) -> str | None:
        if mode == _OFFBOARD and not self.offboard_available():
            return "No offboard signal"
        if mode in _POSITION_MODES and not self.position_valid:
            return "No valid position estimate"
        if mode == _AUTO_MISSION:
            return "No valid mission available"
        return None

    def set_mode(self, mode: Px4Mode) -> int:
        """An operator's (or client's) mode request: DO_SET_MODE / SET_MODE / mode_switch fault."""
        if mode == self.user_mode and not self.failsafe:
            return MavResult.ACCEPTED
        why = self._mode_refusal(mode)
        if why is not None:
            self._text(MavSeverity.CRITICAL, f"Switching to {_label(mode)} is currently not possible: {why}")
            return MavResult.TEMPORARILY_REJECTED
        self.user_mode = mode
        if mode == _AUTO_TAKEOFF:
            self._takeoff_alt_override = None
        self._update_nav()
        return MavResult.ACCEPTED

    def takeoff(self, altitude_amsl_m: float, home_alt_amsl_m: float) -> int:
        """MAV_CMD_NAV_TAKEOFF (param7 AMSL, NaN = MIS_TAKEOFF_ALT)."""
        if not self.position_valid:
            self._text(MavSeverity.CRITICAL, "Takeoff denied: no valid position estimate")
            return MavResult.TEMPORARILY_REJECTED
        self.user_mode = _AUTO_TAKEOFF
        self._takeoff_alt_override = (altitude_amsl_m - home_alt_amsl_m) if math.isfinite(altitude_amsl_m) else None
        self._update_nav(force_enter=True)
        return MavResult.ACCEPTED

    def land(self) -> int:
        if not self.position_valid:
            self._text(MavSeverity.CRITICAL, "Landing denied! Please land manually")
            return MavResult.TEMPORARILY_REJECTED
        self.user_mode = _AUTO_LAND
        self._update_nav()
        self._text(MavSeverity.INFO, "Landing at current position")
        return MavResult.ACCEPTED

    def rtl(self) -> int:
        if not self.position_valid:
            self._text(MavSeverity.CRITICAL, "Return to launch denied")
            return MavResult.TEMPORARILY_REJECTED
        self.user_mode = _AUTO_RTL
        self._update_nav()
        self._text(MavSeverity.INFO, "Returning to launch")
        return MavResult.ACCEPTED

    def _update_nav(self, force_enter: bool = False) -> None:
        """Failsafe mode fallback (failsafe.cpp checkModeFallback, framework.cpp: armed only)."""
        target = self.user_mode
        failsafe = False
        if self.armed and self.user_mode == _OFFBOARD and not self.offboard_available():
            act = int(self.params["COM_OBL_RC_ACT"])
            failsafe = True
            if act in (6, 7):
                if not self.failsafe:
                    self._text(MavSeverity.CRITICAL, "Failsafe activated")
                self.disarm(forced=True, reason="failsafe")
                return
            target = _OBL_ACTIONS.get(act, _POSCTL)
        if failsafe and not self.failsafe:
            self._text(MavSeverity.CRITICAL, "Failsafe activated")
        elif self.failsafe and not failsafe and self.user_mode == _OFFBOARD:
            self._text(MavSeverity.INFO, "Failsafe deactivated")
        self.failsafe = failsafe
        if target != self.nav or force_enter:
            self.nav = target
            self._log_mode()
            self._enter(target)

    def _enter(self, mode: Px4Mode) -> None:
        """Capture the navigator's setpoints on entering ``mode``."""
        s = self.truth
        self._hold = (s.x_m, s.y_m, s.z_m)
        self._hold_yaw = s.yaw_rad
        if mode == _AUTO_TAKEOFF:
            alt = self._takeoff_alt_override if self._takeoff_alt_override is not None else self.params["MIS_TAKEOFF_ALT"]
            self._takeoff_z = min(self.home[2] - alt, s.z_m)
        elif mode == _AUTO_RTL:
            self._rtl_phase = 0

    # ------------------------------------------------------------------ setpoints

    def set_setpoint(self, sp: Setpoint) -> None:
        self.sp = sp
        if self.user_mode == _OFFBOARD and self.nav != _OFFBOARD and self.armed:
            self._update_nav()        # stream resumed after a failover: back to OFFBOARD at once

    @property
    def offboard_attitude_controlled(self) -> bool:
        return self.sp is not None and self.sp.kind in ("attitude", "velocity", "position")

    # ------------------------------------------------------------------ physics step

    def step(self) -> None:
        """Advance one physics step of 1/rate_hz simulated seconds."""
        if self.params.version != self._params_version:
            self._apply_params()
        self._update_nav()
        calm = self.wind.calm
        wind = self.wind.at(self.t_s) if not calm else (0.0, 0.0, 0.0)
        self._control(wind)
        if not calm:            # calm: no turbulence, Wind.step would return at once
            self.wind.step(self.dt)
        truth = self.plant.vehicle_state()
        pv = self._prev_vel
        dt = self.dt
        self.accel_ned = ((truth.vx_m_s - pv[0]) / dt, (truth.vy_m_s - pv[1]) / dt, (truth.vz_m_s - pv[2]) / dt)
        self._prev_vel = (truth.vx_m_s, truth.vy_m_s, truth.vz_m_s)
        self.truth = truth
        if self.armed and not self.plant.state.landed:      # _commander's in-flight case
            self.taken_off = True
            self._landed_time = 0.0
        else:
            self._commander(dt)
        self._battery(dt)

    def _commander(self, dt: float) -> None:
        if not self.armed:
            self._landed_time = 0.0
            return
        if not self.landed:
            self.taken_off = True
            self._landed_time = 0.0
            return
        self._landed_time += dt
        if self.taken_off:
            limit, reason = self.params["COM_DISARM_LAND"], "landing"
        else:
            limit, reason = self.params["COM_DISARM_PRFLT"], "auto preflight disarming"
        if limit > 0 and self._landed_time >= limit:
            self.disarm(forced=True, reason=reason)

    def _battery(self, dt: float) -> None:
        thrust = self.plant.state.a_thrust if self.armed else 0.0
        hover = self.plant.hover_thrust
        frac = (thrust / hover) ** 1.5 if thrust > 0 else 0.0
        drain = 100.0 * frac * dt / self.cfg.endurance_s
        self.battery_pct = max(0.0, self.battery_pct - drain)
        self.current_a = 0.5 + 18.0 * frac if self.armed else 0.3
        self.consumed_mah += self.current_a * dt / 3.6
        self._battery_warnings()

    def battery_sag(self, pct: float) -> None:
        self.battery_pct = max(0.0, self.battery_pct - pct)
        self._battery_warnings()

    def _battery_warnings(self) -> None:
        p = self.params
        if self._bat_levels_version != p.version:      # the thresholds, read once per change
            self._bat_levels_version = p.version
            self._bat_levels = tuple((100.0 * p[name], lvl, sev, text) for lvl, name, sev, text in _BATTERY_LEVELS)
        pct = self.battery_pct
        for thr, lvl, sev, text in self._bat_levels:
            if pct <= thr:
                if self._bat_warned < lvl:
                    self._bat_warned = lvl
                    self._text(sev, text)
                return

    @property
    def battery_warning(self) -> int:
        return self._bat_warned

    @property
    def cell_voltage(self) -> float:
        sag = 0.08 * (self.plant.state.a_thrust if self.armed else 0.0)
        return 3.5 + 0.7 * self.battery_pct / 100.0 - sag

    # ------------------------------------------------------------------ control

    def _control(self, wind: tuple[float, float, float]) -> None:
        pl = self.plant
        if not self.armed:
            self.att_sp = euler_to_quat(0.0, 0.0, self.truth.yaw_rad)
            self.rate_sp = (0.0, 0.0, 0.0)
            self.thrust_sp = 0.0
            self.torque_out = (0.0, 0.0, 0.0)
            pl.step_torque(0.0, 0.0, 0.0, 0.0, wind)
            return
        nav = self.nav
        sp = self.sp
        if nav == _OFFBOARD and sp is not None:
            if sp.kind == "rates":          # _offboard's first case, without the call
                self._rates(sp.rates, sp.thrust, wind)
            else:
                self._offboard(sp, wind)
            return
        if self.landed and nav != _AUTO_TAKEOFF:
            self.posctl.reset()
            self.rate_sp = (0.0, 0.0, 0.0)
            self.thrust_sp = 0.0
            self.torque_out = pl.step_rates(0.0, 0.0, 0.0, 0.0, wind)
            return
        s = self.truth
        if nav in (_MANUAL, _STABILIZED):
            self._attitude(euler_to_quat(0.0, 0.0, self._hold_yaw), self.gains.hover_thrust, wind)
            return
        if nav == _ACRO:
            self._rates((0.0, 0.0, 0.0), self.gains.hover_thrust, wind)
            return
        hx, hy, hz = self._hold
        up = dn = None
        pos_sp: tuple[float | None, float | None, float | None] = (hx, hy, hz)
        vel_sp: tuple[float | None, float | None, float | None] = (None, None, None)
        if nav == _ALTCTL:
            pos_sp, vel_sp = (None, None, hz), (0.0, 0.0, None)
        elif nav == _AUTO_TAKEOFF:
            pos_sp = (hx, hy, self._takeoff_z)
            up = self.params["MPC_TKO_SPEED"]
            if abs(s.z_m - self._takeoff_z) < self.params["NAV_MC_ALT_RAD"] and not self.landed:
                # navigator: takeoff complete -> AUTO.LOITER at the takeoff point
                if self.user_mode == _AUTO_TAKEOFF:
                    self.user_mode = _AUTO_LOITER
                self.nav = _AUTO_LOITER
                self._log_mode()
                self._hold = (hx, hy, self._takeoff_z)
                pos_sp = self._hold
        elif nav == _AUTO_LAND:
            pos_sp, vel_sp = (hx, hy, None), (None, None, self.params["MPC_LAND_SPEED"])
        elif nav == _AUTO_RTL:
            pos_sp, vel_sp = self._rtl_setpoint(s)
        q_sp, thrust, _ = self.posctl.update((s.x_m, s.y_m, s.z_m), (s.vx_m_s, s.vy_m_s, s.vz_m_s), self.dt,
                                             pos_sp, vel_sp, self._hold_yaw, up, dn)
        self._attitude(q_sp, thrust, wind)

    def _rtl_setpoint(self, s: VehicleState):
        ret_z = self.home[2] - self.params["RTL_RETURN_ALT"]
        hx, hy, _ = self.home
        if self._rtl_phase == 0:                       # climb
            z = min(ret_z, self._hold[2])
            if abs(s.z_m - z) < 0.5:
                self._rtl_phase = 1
            return (self._hold[0], self._hold[1], z), (None, None, None)
        if self._rtl_phase == 1:                       # return
            z = min(ret_z, self._hold[2])
            if math.hypot(s.x_m - hx, s.y_m - hy) < 1.0:
                self._rtl_phase = 2
            return (hx, hy, z), (None, None, None)
        return (hx, hy, None), (None, None, self.params["MPC_LAND_SPEED"])

    def _attitude(self, q_sp: Quat, thrust: float, wind: tuple[float, float, float],
                  yaw_rate_ff: float = 0.0) -> None:
        s = self.plant.state
        rates = attitude_control((s.qw, s.qx, s.qy, s.qz), q_sp, self.gains, yaw_rate_ff)
        self.att_sp = q_sp
        self._rates(rates, thrust, wind)

    def _rates(self, rates: tuple[float, float, float], thrust: float, wind: tuple[float, float, float]) -> None:
        self.rate_sp = rates
        self.thrust_sp = thrust
        self.torque_out = self.plant.step_rates(rates[0], rates[1], rates[2], thrust, wind)

    def _offboard(self, sp: Setpoint, wind: tuple[float, float, float]) -> None:
        if sp.kind == "rates":
            self._rates(sp.rates, sp.thrust, wind)
        elif sp.kind == "torque":
            self.rate_sp = (0.0, 0.0, 0.0)
            self.thrust_sp = sp.thrust
            self.torque_out = sp.torque
            self.plant.step_torque(sp.torque[0], sp.torque[1], sp.torque[2], sp.thrust, wind)
        elif sp.kind == "attitude":
            self._attitude(sp.q, sp.thrust, wind, sp.rates[2])
        else:
            s = self.truth
            yaw = sp.yaw if sp.yaw is not None else self._hold_yaw
            if sp.yaw_rate is not None and sp.yaw is None:
                self._hold_yaw = wrap_pi(self._hold_yaw + sp.yaw_rate * self.dt)
                yaw = self._hold_yaw
            q_sp, thrust, _ = self.posctl.update((s.x_m, s.y_m, s.z_m), (s.vx_m_s, s.vy_m_s, s.vz_m_s), self.dt,
                                                 sp.pos, sp.vel, yaw)
            self._attitude(q_sp, thrust, wind, sp.yaw_rate or 0.0)

    # ------------------------------------------------------------------ reporting

    @property
    def landed_state(self) -> int:
        if self.landed:
            return MavLandedState.ON_GROUND
        if self.nav == _AUTO_TAKEOFF:
            return MavLandedState.TAKEOFF
        if self.nav == _AUTO_LAND or (self.nav == _AUTO_RTL and self._rtl_phase == 2):
            return MavLandedState.LANDING
        return MavLandedState.IN_AIR

    def snapshot(self) -> dict[str, object]:
        s = self.truth
        return {
            "t_s": self.t_s, "armed": self.armed, "mode": self.nav.label, "user_mode": self.user_mode.label,
            "failsafe": self.failsafe, "landed": self.landed, "x_m": s.x_m, "y_m": s.y_m, "z_m": s.z_m,
            "vz_m_s": s.vz_m_s, "roll_rad": s.roll_rad, "pitch_rad": s.pitch_rad, "yaw_rad": s.yaw_rad,
            "battery_pct": self.battery_pct, "offboard_available": self.offboard_available(),
        }


def _label(mode: Px4Mode) -> str:
    return {_OFFBOARD: "Offboard", _POSCTL: "Position", _ALTCTL: "Altitude",
            _AUTO_LOITER: "Hold", _AUTO_LAND: "Land", _AUTO_TAKEOFF: "Takeoff",
            _AUTO_RTL: "Return", _AUTO_MISSION: "Mission", _STABILIZED: "Stabilized",
            _MANUAL: "Manual", _ACRO: "Acro"}[mode]

