"""PX4 SIH's default quadrotor (airframe 10040_sihsim_quadx) as a physical plant. Pure, fixed-step.

Truth is physics, not identified derivatives. From PX4 src/modules/simulation/simulator_sih
(sih.cpp: read_motors, generate_force_and_torques, equations_of_motion), quadcopter case:

- Motors: u_i in [0, 1] from PX4's control allocation (``model.allocation``: pseudo-inverse of the
  CA_ROTOR* effectiveness, PX4's normalization, clipped), each through SIH's first-order lag
  ``u += dt/SIH_T_TAU * (u_sp - u)`` (SIH's own forward-Euler form, exact at its 250 Hz).
- Rotor thrust T_i = SIH_T_MAX * u_i along -z body; moments::

      L = SIH_L_ROLL  * SIH_T_MAX * (-u0 + u1 + u2 - u3)
      M = SIH_L_PITCH * SIH_T_MAX * (+u0 - u1 + u2 - u3)
      N = SIH_Q_MAX               * (+u0 + u1 - u2 - u3)

- Drag: force -SIH_KDV * v_air (linear, isotropic), moment -SIH_KDW * omega.
- Rigid body: m v' = F + m g, I omega' = M - omega x (I omega) (diagonal inertia), angular rate
  limited to +-6 pi rad/s as SIH does.

Integrated like ``plant.Plant`` (classic RK4 over one step, motors held; same rigid-body
kinematics (``rigid_body``), wind, ground contact and outputs: the class reuses Plant's step and
supplies its actuators, body accelerations and ground test). Differences from SIH
kept on purpose: standard gravity instead of WGS-84 gravity at the home latitude, flat earth
(no Earth rotation), RK4 instead of forward Euler.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..model.allocation import QUADX_10040, Rotor, allocation_matrix, mix
from ..model.params import G
from .plant import Plant, PlantState, RateGains, RateLoop
from .rigid_body import Accel, rk4_step

__all__ = ["MISMATCH_SIGMA_PCT", "QuadXParams", "QuadXPlant", "QuadXState"]

#: 1-sigma of the --mismatch perturbation of mass, inertia, T_MAX and T_TAU [% of the value].
MISMATCH_SIGMA_PCT = 5.0

_W_MAX = 6.0 * math.pi           # SIH's angular rate limit [rad/s]


@dataclass(frozen=True)
class QuadXParams:
    """SIH_* physics (PX4 defaults of airframe 10040), PX4 rate-loop defaults, the step."""

    mass_kg: float = 1.0                 # SIH_MASS
    ixx: float = 0.025                   # SIH_IXX [kg m^2]
    iyy: float = 0.025                   # SIH_IYY
    izz: float = 0.030                   # SIH_IZZ
    t_max_n: float = 5.0                 # SIH_T_MAX, thrust of one rotor at u = 1 [N]
    q_max_nm: float = 0.1                # SIH_Q_MAX, yaw moment of one rotor at u = 1 [N m]
    l_roll_m: float = 0.2                # SIH_L_ROLL
    l_pitch_m: float = 0.2               # SIH_L_PITCH
    t_tau_s: float = 0.05                # SIH_T_TAU, motor time constant [s]
    kdv: float = 1.0                     # SIH_KDV [N/(m/s)]
    kdw: float = 0.025                   # SIH_KDW [N m/(rad/s)]
    g: float = G
    rotors: tuple[Rotor, ...] = QUADX_10040
    dt_s: float = 1.0 / 250.0            # physics step [s]
    ground_z_m: float = 0.0
    roll_rate: RateGains = field(default_factory=lambda: RateGains(0.15, 0.2, 0.003))
    pitch_rate: RateGains = field(default_factory=lambda: RateGains(0.15, 0.2, 0.003))
    yaw_rate: RateGains = field(default_factory=lambda: RateGains(0.2, 0.1, 0.0))

    @property
    def hover_thrust(self) -> float:
        """Motor command that carries the weight: m g / (4 T_MAX) (0.4903 by default)."""
        return self.mass_kg * self.g / (len(self.rotors) * self.t_max_n)

    def sih_params(self) -> dict[str, float]:
        """The SIH_* parameters (name -> value) as PX4 serves them."""
        return {"SIH_MASS": self.mass_kg, "SIH_IXX": self.ixx, "SIH_IYY": self.iyy, "SIH_IZZ": self.izz,
                "SIH_T_MAX": self.t_max_n, "SIH_Q_MAX": self.q_max_nm, "SIH_L_ROLL": self.l_roll_m,
                "SIH_L_PITCH": self.l_pitch_m, "SIH_T_TAU": self.t_tau_s, "SIH_KDV": self.kdv,
                "SIH_KDW": self.kdw}

    def perturbed(self, rng: np.random.Generator, sigmas: float) -> QuadXParams:
        """Mass, Ixx, Iyy, Izz, T_MAX, T_TAU each times (1 + sigmas * 5 % * N(0, 1)), in that order."""
        k = sigmas * MISMATCH_SIGMA_PCT / 100.0
        f = [1.0 + k * float(rng.standard_normal()) for _ in range(6)]
        return replace(self, mass_kg=self.mass_kg * f[0], ixx=self.ixx * f[1], iyy=self.iyy * f[2],
                       izz=self.izz * f[3], t_max_n=self.t_max_n * f[4], t_tau_s=self.t_tau_s * f[5])


@dataclass
class QuadXState(PlantState):
    """PlantState plus the four lagged motor commands. ``a_thrust`` is their mean (the
    collective as a normalized thrust), ``a_roll/a_pitch/a_yaw`` the commanded torques."""

    motors: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])

    def copy(self) -> QuadXState:
        return replace(self, motors=list(self.motors))


class QuadXPlant(Plant):
    """SIH quad-X. Same interface as ``Plant`` (step_torque, step_rates, vehicle_state, set_hover,
    ...) plus ``motor_commands`` (allocated, before the motor lag: what PX4's actuator_outputs
    and ACTUATOR_OUTPUT_STATUS carry) and ``state.motors`` (after the lag: what makes thrust)."""

    kind = "sih_quadx"

    def __init__(self, params: QuadXParams | None = None, state: QuadXState | None = None) -> None:
        self.qparams = params or QuadXParams()
        p = self.qparams
        self.params = p                 # Plant's users read params.dt_s and params.ground_z_m
        self.model = None
        self.state = state.copy() if state is not None else QuadXState(z=p.ground_z_m)
        self.rate_loop = RateLoop((p.roll_rate, p.pitch_rate, p.yaw_rate))
        self.g = p.g
        self.hover_thrust = p.hover_thrust
        self._mix = tuple(tuple(float(x) for x in row) for row in allocation_matrix(p.rotors))
        self._k = p.dt_s / p.t_tau_s
        self.command = (0.0, 0.0, 0.0, 0.0)
        self.motor_commands: tuple[float, ...] = (0.0,) * len(p.rotors)

    # ------------------------------------------------------------------ outputs

    def motor_outputs(self) -> tuple[float, ...]:
        """Motor commands u in [0, 1] as allocated (before the lag), one per rotor."""
        return self.motor_commands

    # ------------------------------------------------------------------ dynamics

    def _forces(self, m: list[float]) -> tuple[float, float, float, float]:
        p = self.qparams
        tm = p.t_max_n
        thrust = tm * (m[0] + m[1] + m[2] + m[3])
        mx = p.l_roll_m * tm * (-m[0] + m[1] + m[2] - m[3])
        my = p.l_pitch_m * tm * (m[0] - m[1] + m[2] - m[3])
        mz = p.q_max_nm * (m[0] + m[1] - m[2] - m[3])
        return thrust, mx, my, mz

    _rate_limit = _W_MAX

    def _actuate(self, roll: float, pitch: float, yaw: float,
                 thrust: float) -> tuple[float, float, float, float]:
        """Allocate, lag the motors one step; returns (total thrust [N], L, M, N [N m])."""
        s = self.state
        assert isinstance(s, QuadXState)
        k = self._k
        s.a_roll, s.a_pitch, s.a_yaw = roll, pitch, yaw
        cmd = mix(self._mix, roll, pitch, yaw, thrust)
        self.motor_commands = cmd
        mot = s.motors
        for i in range(4):
            mot[i] += k * (cmd[i] - mot[i])
        s.a_thrust = 0.25 * (mot[0] + mot[1] + mot[2] + mot[3])
        return self._forces(mot)

    def _grounded(self, act: tuple[float, float, float, float]) -> bool:
        return act[0] <= self.qparams.mass_kg * self.qparams.g

    def _accel(self, act: tuple[float, float, float, float],
               wb: tuple[float, float, float]) -> Accel:
        """SIH's forces and moments ``act`` = (thrust, L, M, N) and the body-frame wind ``wb``
        held: linear drag, I w' = M - w x (I w) with diagonal I (``rigid_body.Accel``)."""
        p = self.qparams
        thrust, mx, my, mz = act
        m, nkdv, kdw = p.mass_kg, -p.kdv, p.kdw
        ixx, iyy, izz = p.ixx, p.iyy, p.izz
        jx, jy, jz = izz - iyy, ixx - izz, iyy - ixx
        nt, kdv = -thrust, p.kdv
        wu, wv, ww = wb

        def acc(u: float, v: float, w: float, pr: float, q: float,
                r: float) -> tuple[float, float, float, float, float, float]:
            return (nkdv * (u - wu) / m, nkdv * (v - wv) / m, (nt - kdv * (w - ww)) / m,
                    (mx - kdw * pr - jx * q * r) / ixx,
                    (my - kdw * q - jy * r * pr) / iyy,
                    (mz - kdw * r - jz * pr * q) / izz)

        return acc

    def _integrate(self, act: tuple[float, float, float, float], wb: tuple[float, float, float],
                   dt: float) -> tuple[float, ...]:
        s = self.state
        return rk4_step((s.x, s.y, s.z, s.u, s.v, s.w, s.p, s.q, s.r, s.qw, s.qx, s.qy, s.qz),
                        self._accel(act, wb), dt, self.g)

    def set_hover(self, altitude_m: float, yaw: float = 0.0) -> None:
        """Trimmed hover ``altitude_m`` above the ground, motors at the hover command."""
        super().set_hover(altitude_m, yaw)
        s = self.state
        assert isinstance(s, QuadXState)
        h = self.hover_thrust
        s.motors = [h, h, h, h]
        self.command = (0.0, 0.0, 0.0, h)
        self.motor_commands = (h, h, h, h)
