"""Identified ANT-X model wrapped in nonlinear rigid-body kinematics.

Thesis section 3 models (per axis, around hover, body axes FRD, w positive down) with their
linearised gravity terms -g*theta, +g*phi replaced by the exact projection of gravity into the
body frame, and the Coriolis terms of body-axis translational dynamics added::

    u' = X_u u_a + X_q q + X_d d_pitch - g*2(qx qz - qw qy)        + r v - q w
    v' = Y_v v_a + Y_p p + Y_d d_roll  + g*2(qy qz + qw qx)        + p w - r u
    w' = Z_w w_a + Z_d T               + g*(qw^2 - qx^2 - qy^2 + qz^2) + q u - p v
    p' = L_v v_a + L_p p + L_d d_roll
    q' = M_u u_a + M_q q + M_d d_pitch
    r' = N_r r + N_d d_yaw

(u_a, v_a, w_a: air-relative body velocity; T: absolute normalized thrust, so Z_d*T_hover = -g.)
Gyroscopic coupling is not modelled: the thesis models are decoupled and give no inertias.
Attitude is a unit quaternion (Hamilton, body-to-NED), position NED. Actuators are first-order
lags (exact discretisation); the rigid body (``rigid_body``: gravity, Coriolis, R(q) [u v w],
quaternion kinematics) is integrated with classic RK4 over one fixed step with the actuator
outputs held (``rigid_body.rk4_step``, the plant supplying its body accelerations as a closure
over the held inputs). Written in plain float arithmetic, not numpy: at this size (13 states)
numpy's per-call overhead would dominate (the emulator runs it at >= 250 Hz).

A PX4-like body-rate loop (src/lib/rate_control: P, I with anti-windup, D on the measured
angular acceleration, output clipped to [-1, 1]) closes the loop for body-rate setpoints.
Ground contact: the vehicle rests on z = ground_z_m while thrust does not exceed its weight.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field, replace

from ..geometry import euler_to_quat, quat_rotate, quat_rotate_inv, quat_to_euler, wrap_pi
from ..model import Model
from ..model.allocation import QUADX_10040, allocation_matrix, mix
from ..state import VehicleState
from .rigid_body import Accel, rk4_step

__all__ = ["NoiseParams", "Plant", "PlantParams", "PlantState", "RateGains", "RateLoop", "measure"]


@dataclass(frozen=True)
class RateGains:
    """PX4 MC_*RATE_{P,I,D} (and K = 1); defaults are PX4's multicopter defaults."""

    p: float
    i: float
    d: float
    int_lim: float = 0.3


@dataclass(frozen=True)
class PlantParams:
    dt_s: float = 1.0 / 250.0                 # physics step [s]
    actuator_tau_s: float = 0.03              # torque/thrust first-order lag [s]
    roll_rate: RateGains = field(default_factory=lambda: RateGains(0.15, 0.2, 0.003))
    pitch_rate: RateGains = field(default_factory=lambda: RateGains(0.15, 0.2, 0.003))
    yaw_rate: RateGains = field(default_factory=lambda: RateGains(0.2, 0.1, 0.0))
    ground_z_m: float = 0.0                   # NED z of the ground [m]


@dataclass(frozen=True)
class NoiseParams:
    """1-sigma noise on reported telemetry (white, seeded by the caller's RNG)."""

    attitude_rad: float = 0.002
    rate_rad_s: float = 0.005
    position_m: float = 0.01
    velocity_m_s: float = 0.01


@dataclass
class PlantState:
    steps: int = 0                  # fixed steps taken; t_s = steps * dt (no float drift)
    t_s: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    u: float = 0.0
    v: float = 0.0
    w: float = 0.0
    p: float = 0.0
    q: float = 0.0
    r: float = 0.0
    qw: float = 1.0
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    # actuator outputs (lagged): normalized torques and absolute thrust
    a_roll: float = 0.0
    a_pitch: float = 0.0
    a_yaw: float = 0.0
    a_thrust: float = 0.0
    landed: bool = True

    def copy(self) -> "PlantState":
        return replace(self)


class RateLoop:
    """PX4-like body-rate controller (src/lib/rate_control/rate_control.cpp, K = 1)."""

    def __init__(self, gains: tuple[RateGains, RateGains, RateGains]) -> None:
        self.gains = gains
        self.integral = [0.0, 0.0, 0.0]
        self._prev_rate: tuple[float, float, float] | None = None

    @property
    def gains(self) -> tuple[RateGains, RateGains, RateGains]:
        return self._gains

    @gains.setter
    def gains(self, gains: tuple[RateGains, RateGains, RateGains]) -> None:
        self._gains = gains
        self._k = tuple((g.p, g.i, g.d, g.int_lim) for g in gains)   # read per step

    def reset(self) -> None:
        self.integral = [0.0, 0.0, 0.0]
        self._prev_rate = None

    def update(self, rate: tuple[float, float, float], sp: tuple[float, float, float],
               dt: float, landed: bool) -> tuple[float, float, float]:
        prev = self._prev_rate or rate
        self._prev_rate = rate
        integ = self.integral
        kr, kp, ky = self._k
        o0, integ[0] = _rate_axis(kr, sp[0] - rate[0], (rate[0] - prev[0]) / dt, integ[0], dt, landed)
        o1, integ[1] = _rate_axis(kp, sp[1] - rate[1], (rate[1] - prev[1]) / dt, integ[1], dt, landed)
        o2, integ[2] = _rate_axis(ky, sp[2] - rate[2], (rate[2] - prev[2]) / dt, integ[2], dt, landed)
        return o0, o1, o2


_I_ERR_SCALE = math.radians(400.0)      # PX4's i_factor: integral attenuated for large errors


def _rate_axis(k: tuple[float, float, float, float], err: float, accel: float, integral: float,
               dt: float, landed: bool) -> tuple[float, float]:
    """One axis of ``RateLoop.update``: (output in [-1, 1], new integral). ``k`` = (P, I, D,
    integral limit), ``err`` = setpoint - rate, ``accel`` the measured angular acceleration."""
    gp, gi, gd, lim = k
    u = gp * err + integral - gd * accel
    out = max(-1.0, min(1.0, u))
    # PX4: integrate (in the air) only while not saturated in the direction of the error
    if not landed and not ((u >= 1.0 and err > 0) or (u <= -1.0 and err < 0)):
        # PX4 attenuates the I gain for large errors (i_factor); kept as PX4 does
        i_factor = max(0.0, 1.0 - (err / _I_ERR_SCALE) ** 2)
        integral = max(-lim, min(lim, integral + i_factor * gi * err * dt))
    return out, integral


#: Nominal quad-X allocation for the ANT-X's motor outputs (the thesis gives no geometry: PX4's
#: square X of airframe 10040, which only fixes signs and PX4's normalization).
_ANTX_MIX = tuple(tuple(float(x) for x in row) for row in allocation_matrix(QUADX_10040))


class Plant:
    """The identified vehicle. ``step_*`` advance one fixed step of ``params.dt_s``."""

    kind = "antx"

    def __init__(self, model: Model, params: PlantParams | None = None,
                 state: PlantState | None = None) -> None:
        self.model = model
        self.params = params or PlantParams()
        self.state = state.copy() if state is not None else PlantState(z=self.params.ground_z_m)
        self.rate_loop = RateLoop((self.params.roll_rate, self.params.pitch_rate, self.params.yaw_rate))
        v = model.values()
        self._c = (v["X_u"], v["X_q"], v["X_d"], v["M_u"], v["M_q"], v["M_d"],
                   v["Y_v"], v["Y_p"], v["Y_d"], v["L_v"], v["L_p"], v["L_d"],
                   v["N_r"], v["N_d"], v["Z_w"], v["Z_d"], model.g)
        self._lag = 1.0 - math.exp(-self.params.dt_s / self.params.actuator_tau_s)
        self.hover_thrust = model.hover_thrust
        self.g = model.g
        self.command = (0.0, 0.0, 0.0, 0.0)   # last (roll, pitch, yaw, thrust), clipped
        self._mixed_cmd: tuple[float, float, float, float] | None = None
        self._mixed: tuple[float, ...] = ()

    def motor_outputs(self) -> tuple[float, ...]:
        """Motor commands in [0, 1]: the last commanded torques/thrust (before the actuator lag)
        through PX4's allocation of a nominal quad-X (``allocation.QUADX_10040``)."""
        cmd = self.command
        if cmd is not self._mixed_cmd:      # mixed once per command (each step sets a new one)
            self._mixed_cmd = cmd
            self._mixed = mix(_ANTX_MIX, *cmd)
        return self._mixed

    # ------------------------------------------------------------------ inputs

    def step_torque(self, roll: float, pitch: float, yaw: float, thrust: float,
                    wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Normalized torques in [-1, 1] and thrust in [0, 1] (PX4 actuator controls)."""
        self._step(_clip1(roll), _clip1(pitch), _clip1(yaw), min(1.0, max(0.0, thrust)), wind_ned)

    def step_rates(self, p_sp: float, q_sp: float, r_sp: float, thrust: float,
                   wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[float, float, float]:
        """Body-rate setpoints [rad/s] through the PX4-like rate loop; returns its torques."""
        s = self.state
        tr, tp, ty = self.rate_loop.update((s.p, s.q, s.r), (p_sp, q_sp, r_sp), self.params.dt_s, s.landed)
        self.step_torque(tr, tp, ty, thrust, wind_ned)
        return tr, tp, ty

    # ------------------------------------------------------------------ dynamics

    #: SIH-style clamp of the body rates after each step [rad/s] (None: no clamp).
    _rate_limit: float | None = None

    def _actuate(self, roll: float, pitch: float, yaw: float,
                 thrust: float) -> tuple[float, float, float, float]:
        """Advance the actuators one step; returns what ``_accel`` holds over the step: the
        lagged normalized torques and absolute thrust."""
        s, k = self.state, self._lag
        s.a_roll += (roll - s.a_roll) * k
        s.a_pitch += (pitch - s.a_pitch) * k
        s.a_yaw += (yaw - s.a_yaw) * k
        s.a_thrust += (thrust - s.a_thrust) * k
        return (s.a_roll, s.a_pitch, s.a_yaw, s.a_thrust)

    def _grounded(self, act: tuple[float, float, float, float]) -> bool:
        """Whether the thrust in ``act`` does not lift the weight."""
        return self._c[15] * act[3] + self._c[16] >= 0.0

    def _accel(self, act: tuple[float, float, float, float],
               wb: tuple[float, float, float]) -> Accel:
        """The body accelerations over one step (``rigid_body.Accel``): the identified model's
        terms with the actuator outputs ``act`` and the body-frame wind ``wb`` held."""
        (Xu, Xq, Xd, Mu, Mq, Md, Yv, Yp, Yd, Lv, Lp, Ld, Nr, Nd, Zw, Zd, _) = self._c
        dr, dp, dy, T = act
        xd, yd, zd, ld, md, nd = Xd * dp, Yd * dr, Zd * T, Ld * dr, Md * dp, Nd * dy
        wu, wv, ww = wb

        def acc(u: float, v: float, w: float, p: float, q: float,
                r: float) -> tuple[float, float, float, float, float, float]:
            ua, va, wa = u - wu, v - wv, w - ww
            return (Xu * ua + Xq * q + xd, Yv * va + Yp * p + yd, Zw * wa + zd,
                    Lv * va + Lp * p + ld, Mu * ua + Mq * q + md, Nr * r + nd)

        return acc

    def _step(self, roll: float, pitch: float, yaw: float, thrust: float,
              wind_ned: tuple[float, float, float]) -> None:
        s, dt = self.state, self.params.dt_s
        self.command = (roll, pitch, yaw, thrust)
        act = self._actuate(roll, pitch, yaw, thrust)
        ground = self.params.ground_z_m
        if s.landed:
            if self._grounded(act):  # thrust does not lift the weight: stays put
                s.u = s.v = s.w = s.p = s.q = s.r = 0.0
                s.z = ground
                s.steps += 1
                s.t_s = s.steps * dt
                return
            s.landed = False
        wb = self._wind_body(wind_ned)
        (s.x, s.y, s.z, s.u, s.v, s.w, p, q, r, qw, qx, qy, qz) = rk4_step(
            (s.x, s.y, s.z, s.u, s.v, s.w, s.p, s.q, s.r, s.qw, s.qx, s.qy, s.qz),
            self._accel(act, wb), dt, self.g)
        n = math.sqrt(qw ** 2 + qx ** 2 + qy ** 2 + qz ** 2)
        lim = self._rate_limit
        if lim is None:
            s.p, s.q, s.r = p, q, r
        else:
            s.p = max(-lim, min(lim, p))
            s.q = max(-lim, min(lim, q))
            s.r = max(-lim, min(lim, r))
        s.qw, s.qx, s.qy, s.qz = qw / n, qx / n, qy / n, qz / n
        s.steps += 1
        s.t_s = s.steps * dt
        if s.z >= ground:
            # touchdown: stop on the ground, level, keep heading
            s.z = ground
            _, _, yaw_now = self.euler()
            s.qw, s.qx, s.qy, s.qz = math.cos(yaw_now / 2), 0.0, 0.0, math.sin(yaw_now / 2)
            s.u = s.v = s.w = s.p = s.q = s.r = 0.0
            if self._grounded(act):
                s.landed = True
                self.rate_loop.reset()

    def _wind_body(self, wind_ned: tuple[float, float, float]) -> tuple[float, float, float]:
        if wind_ned == (0.0, 0.0, 0.0):
            return (0.0, 0.0, 0.0)
        s = self.state
        return quat_rotate_inv((s.qw, s.qx, s.qy, s.qz), wind_ned)

    # ------------------------------------------------------------------ outputs

    def euler(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) [rad], ZYX."""
        s = self.state
        return quat_to_euler(s.qw, s.qx, s.qy, s.qz)

    def ned_velocity(self) -> tuple[float, float, float]:
        s = self.state
        return quat_rotate((s.qw, s.qx, s.qy, s.qz), (s.u, s.v, s.w))

    def set_attitude(self, roll: float, pitch: float, yaw: float) -> None:
        s = self.state
        s.qw, s.qx, s.qy, s.qz = euler_to_quat(roll, pitch, yaw)

    def set_hover(self, altitude_m: float, yaw: float = 0.0) -> None:
        """Put the vehicle in trimmed hover ``altitude_m`` above the ground (for tests)."""
        s = self.state
        s.z = self.params.ground_z_m - altitude_m
        s.u = s.v = s.w = s.p = s.q = s.r = 0.0
        s.a_roll = s.a_pitch = s.a_yaw = 0.0
        s.a_thrust = self.hover_thrust
        self.command = (0.0, 0.0, 0.0, self.hover_thrust)
        s.landed = False
        self.set_attitude(0.0, 0.0, yaw)
        self.rate_loop.reset()

    def vehicle_state(self) -> VehicleState:
        s = self.state
        roll, pitch, yaw = self.euler()
        vn, ve, vd = self.ned_velocity()
        return VehicleState(s.t_s, roll, pitch, yaw, s.p, s.q, s.r, s.x, s.y, s.z, vn, ve, vd)


def measure(truth: VehicleState, rng: random.Random, noise: NoiseParams) -> VehicleState:
    """Telemetry as a sensor/estimator would report it: truth plus seeded white noise.

    Twelve ``rng.gauss(0, sigma)`` draws, in this order: yaw, roll, pitch, p, q, r, x, y, z,
    vx, vy, vz (``_normals`` draws them as ``gauss`` would, in one call).
    """
    ga, gr, gp, gv = noise.attitude_rad, noise.rate_rad_s, noise.position_m, noise.velocity_m_s
    (n_yaw, n_roll, n_pitch, n_p, n_q, n_r, n_x, n_y, n_z, n_vx, n_vy, n_vz) = _normals(rng, 12)
    # 0.0 + z * sigma: gauss's own mu + z * sigma
    yaw = wrap_pi(truth.yaw_rad + (0.0 + n_yaw * ga))
    return VehicleState(
        truth.t_s,
        truth.roll_rad + (0.0 + n_roll * ga), truth.pitch_rad + (0.0 + n_pitch * ga), yaw,
        truth.p_rad_s + (0.0 + n_p * gr), truth.q_rad_s + (0.0 + n_q * gr), truth.r_rad_s + (0.0 + n_r * gr),
        truth.x_m + (0.0 + n_x * gp), truth.y_m + (0.0 + n_y * gp), truth.z_m + (0.0 + n_z * gp),
        truth.vx_m_s + (0.0 + n_vx * gv), truth.vy_m_s + (0.0 + n_vy * gv), truth.vz_m_s + (0.0 + n_vz * gv),
    )


_TWOPI = 2.0 * math.pi


def _normals(rng: random.Random, n: int) -> list[float]:
    """``n`` standard normal variates exactly as ``n`` successive ``rng.gauss()`` calls draw
    them, leaving ``rng`` as they would (its cached ``gauss_next`` included).

    Written out because ``gauss`` is Python-level code, one call per variate; this is the same
    Box-Muller pairs of CPython's ``random.Random.gauss`` (the sine half of each pair is the
    next variate), in one call.
    """
    out: list[float] = []
    z = rng.gauss_next
    rng.gauss_next = None
    if z is not None:
        out.append(z)
    rnd = rng.random
    cos, sin, log, sqrt = math.cos, math.sin, math.log, math.sqrt
    while len(out) < n:
        x2pi = rnd() * _TWOPI
        g2rad = sqrt(-2.0 * log(1.0 - rnd()))
        out.append(cos(x2pi) * g2rad)
        out.append(sin(x2pi) * g2rad)
    if len(out) > n:
        rng.gauss_next = out.pop()
    return out


def _clip1(x: float) -> float:
    return -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)
