"""Nonlinear dynamic inversion (NDI) controller of the ANT-X thesis, section 4 (eqs. 3-8).

Per channel: command filter -> error e = y_cmd_f - y (eq. 8) -> compensator (Table 5) ->
pseudo-command nu = y_cmd_f' + K e (eq. 7) -> inversion u = (CB)^-1 (nu - CA x) (eq. 6) of the
identified model (Tables 1-4). Cascade::

    hold point --P--> velocity cmd --1st-order filter--> PI (1.8/1) --inv. translational--> tilt cmd
    tilt cmd --2nd-order filter--> PID (136/200/20) on phi, theta --inv. rotational--> output
    trim yaw + offset --2nd-order filter--> P -> yaw-rate cmd --PI (45/625)--> output
    w cmd --1st-order filter--> PI (1.8/1) --inv. vertical + gravity--> thrust

Outer loop (u, v; body frame, exact gravity projection of the sim). The tilt command reaches
the vehicle through the attitude command filter F(s) = wn^2 / (s^2 + 2 zeta wn s + wn^2), so with
perfect inversion u' = F[nu_u]: the error is measured against u_ref = F[u_f] (the same filter
applied to the filtered command), e = u_ref - u, while the feedforward stays u_f'. Then
e' = -F[kp e + ki int e]: the reference no longer drives the error (no integrator wind-up from
the inner-loop lag; the thesis's e = u_f - u gave 6-7 % overshoot and a slow tail), and the
PI acts on disturbances and model mismatch only::

    u' = X_u u + X_q q - g sin(theta)          -> sin(theta_cmd) = -(nu_u - X_u u - X_q q) / g
    v' = Y_v v + Y_p p + g sin(phi) cos(theta) -> sin(phi_cmd) = (nu_v - Y_v v - Y_p p)/(g cos th)

Vertical (body w, down positive): w' = Z_w w + Z_d T + g cos(phi) cos(theta), Z_d T_hover = -g::

    T = T_hover cos(phi) cos(theta) + (nu_w - Z_w w) / Z_d

(exact for the body-frame w that the thesis model and the Reference use; T_hover / (cos phi
cos theta) is the inversion for the NED vertical velocity and, on body w, would leave a
-g tilt^2 disturbance for the integrator to carry, about -0.2 m/s^2 at 8 deg of tilt.)

Attitude (relative degree 2): nu_phi = phi_f'' + kd (phi_f' - phi') + kp e + ki int(e), error
polynomial s^3 + kd s^2 + kp s + ki = (s + 2)(s^2 + 18 s + 100) with Table 5. Yaw: r_cmd =
psi_f' + k_psi wrap(psi_f - psi); nu_r = r_cmd' + kp (r_cmd - r) + ki int(r_cmd - r)
(s^2 + 45 s + 625); the torque stage takes r_cmd (a psi' command) as the body yaw-rate command,
exact at level attitude.

Output stages:
  ``torque`` (thesis-exact): Euler accelerations -> body accelerations (exact kinematics), then
  d = (CB)^-1 (nu - CA x) of p' = L_v v + L_p p + L_d d_roll, q' = M_u u + M_q q + M_d d_pitch,
  r' = N_r r + N_d d_yaw; saturated at ``max_torque``.
  ``rates`` (PX4 >= 1.14 offboard): the attitude PID integrated once to an Euler-rate command
  phi_cmd' = phi_f' + kd e + int(kp e + ki int e), so the error polynomial is the same
  s^3 + kd s^2 + kp s + ki when the vehicle's rate loop is fast; mapped to body rates by the
  inverse kinematics (p, q, r from phi', theta', psi'). Yaw: the yaw-angle loop's rate command
  r_cmd is the psi' command, no yaw-rate PI: the vehicle's rate loop is the yaw-rate controller
  there, and the 45/625 PI integrated once on top of PX4's yaw-rate loop (P 0.2, I 0.1, 30 ms
  actuator lag) is unstable (phase margin about -24 deg), while the angle P alone has ~84 deg.
  Saturated at ``max_rate_deg_s`` / ``max_yaw_rate_deg_s``.

Anti-windup: conditional integration. An integrator holds while the limit downstream of it
(tilt for u/v, thrust for w, torque or rate for the attitude channels) clips in the direction
the integrator would push. The injection (identification excitation) is added after the law and
before the final clip, so a clip caused by it also stops the integrators.

Position hold: outside the excitation (``excite=False``) u, v, w commands get
``kp_pos * (hold - position)`` (horizontal error rotated into the heading frame); during
excitation the position feedback is off and the velocity references come from the experiment
alone. The hold point is the caller's (the engage point): after the excitation the vehicle
returns to it; to hold where the excitation ended instead, pass ``HoldPoint.at(vehicle)`` (with the
trim yaw) from then on.

Margins (linear, 30 ms actuator lag + 6 ms delay; python-control): torque stage attitude PID
PM 34 deg at 18 rad/s, GM 17 dB; torque stage yaw-rate PI 45/625 only PM 10 deg, GM 6 dB (the
yaw sensitivity the thesis found in SITL: keep actuator lag and link delay small in that stage);
rates stage attitude PID over PX4's roll-rate loop PM 59 deg at 22 rad/s, GM 10 dB.

Discretisation: first-order filters exact (exp), second-order filters by constant-acceleration
steps (sub-stepped when wn*dt > 0.25), integrators forward Euler; the output uses the integrator
values from before this tick's update (PX4 RateControl order).
"""

# Clamps are written as chained conditionals, not max()/min(): a builtin call per clamp costs
# more than the comparison in this per-tick path.
# ruff: noqa: FURB136

from __future__ import annotations

import math
from dataclasses import fields, replace

from ..config import ControllerConfig, Gains
from ..model import Model
from ..state import VehicleState, wrap_pi
from .kinematics import COS_MIN
from .rates_design import RateAxisDesign, design_axis, scaled_gains
from .types import (
    ControllerState,
    ControllerStatus,
    ControlOutput,
    HoldPoint,
    Injection,
    RatesCommand,
    Reference,
    TorqueCommand,
)

__all__ = ["CONSERVATIVE_POLE_RAD_S", "DT_MAX_S", "DT_MIN_S", "Controller"]

#: Without rate-loop data the rates stage's attitude error polynomial is (s + a)^3 with this a
#: [rad/s] on an assumed ideal rate loop (see the module docstring).
CONSERVATIVE_POLE_RAD_S = 2.0

#: dt clamp [s] (PX4 mc_rate_control clamps to [0.2 ms, 20 ms]; we allow a slower loop).
DT_MIN_S = 2e-4
DT_MAX_S = 0.05

_TWO_PI = 2.0 * math.pi
_PI = math.pi


def _solve3(a: list[list[float]], b: list[float]) -> list[float] | None:
    """x with a x = b (3x3, Cramer's rule); None if singular."""

    def det(m: list[list[float]]) -> float:
        return (
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        )

    d = det(a)
    if not math.isfinite(d) or abs(d) < 1e-12:
        return None
    x = []
    for j in range(3):
        m = [row[:] for row in a]
        for i in range(3):
            m[i][j] = b[i]
        x.append(det(m) / d)
    return x


def _filter2(
    x: float, xd: float, cmd: float, wn2: float, c1: float, dt: float, n: int
) -> tuple[float, float]:
    """Advance x'' = wn^2 (cmd - x) - 2 zeta wn x' by dt in n constant-acceleration steps."""
    h = dt / n
    for _ in range(n):
        xdd = wn2 * (cmd - x) - c1 * xd
        x += h * xd + 0.5 * h * h * xdd
        xd += h * xdd
    return x, xd


class Controller:
    """The NDI law, pure: ``step(state, vehicle, ref, inj, dt, hold, excite) -> (state, output)``.

    ``config``: gains (Table 5), filters, limits and the output stage (``config.output``, or
    ``output`` to override). ``model``: the identified model used for the inversion.
    ``hover_thrust``: normalized hover trim (PX4 MPC_THR_HOVER or ``model.hover_thrust``).
    """

    def __init__(
        self,
        config: ControllerConfig,
        model: Model,
        hover_thrust: float,
        output: str | None = None,
        rates_stage: str | None = None,
    ) -> None:
        stage = output if output is not None else config.output
        if stage not in ("rates", "torque"):
            raise ValueError(f"output stage must be 'rates' or 'torque', got {stage!r}")
        rstage = rates_stage if rates_stage is not None else config.rates_stage
        if rstage not in ("inversion", "ideal"):
            raise ValueError(f"rates stage must be 'inversion' or 'ideal', got {rstage!r}")
        if not (math.isfinite(hover_thrust) and 0.0 < hover_thrust < 1.0):
            raise ValueError(f"hover_thrust must be in (0, 1), got {hover_thrust!r}")
        self.config = config
        self.model = model
        self.hover_thrust = float(hover_thrust)
        self.output = stage
        self._torque = stage == "torque"
        v = model.values()
        self.g = model.g
        self._X_u, self._X_q = v["X_u"], v["X_q"]
        self._Y_v, self._Y_p = v["Y_v"], v["Y_p"]
        self._L_v, self._L_p, self._L_d = v["L_v"], v["L_p"], v["L_d"]
        self._M_u, self._M_q, self._M_d = v["M_u"], v["M_q"], v["M_d"]
        self._N_r, self._N_d = v["N_r"], v["N_d"]
        self._Z_w, self._Z_d = v["Z_w"], v["Z_d"]
        gn, fl, lim = config.gains, config.filters, config.limits
        self._gu, self._gv, self._gw = gn.u, gn.v, gn.w
        self._groll, self._gpitch, self._gr = gn.roll, gn.pitch, gn.yaw_rate
        self._k_yaw = gn.yaw.kp
        self._k_pos = gn.position.kp
        self._tau = fl.velocity_tau_s
        self._att_wn2 = fl.attitude_wn_rad_s**2
        self._att_c1 = 2.0 * fl.attitude_zeta * fl.attitude_wn_rad_s
        self._att_wn = fl.attitude_wn_rad_s
        self._yaw_wn2 = fl.yaw_wn_rad_s**2
        self._yaw_c1 = 2.0 * fl.yaw_zeta * fl.yaw_wn_rad_s
        self._yaw_wn = fl.yaw_wn_rad_s
        self._tilt_max = lim.max_tilt_rad
        self._rate_max = lim.max_rate_rad_s
        self._yaw_rate_max = lim.max_yaw_rate_rad_s
        self._t_min, self._t_max = lim.thrust_min, lim.thrust_max
        self._vxy_max = lim.max_velocity_m_s
        self._vz_max = lim.max_vertical_velocity_m_s
        self._torque_max = lim.max_torque
        #: what the operator must be told at start (printed by the daemon, logged)
        self.notes: list[str] = []
        #: rates stage actually flown: "inversion", "ideal" or "ideal-conservative"
        self.rates_mode = rstage
        #: per axis (roll, pitch, yaw) design of the inversion (None unless rates_mode inversion)
        self.rate_design: dict[str, RateAxisDesign] | None = None
        # inversion: per-axis weight of the measured rate and rate-loop time constant
        self._alpha = (1.0, 1.0, 1.0)
        self._tau_rl = (0.0, 0.0, 0.0)
        self._inversion = False
        if not self._torque:
            self._setup_rates_stage(rstage)
        # dt -> (dt, exp(-dt/tau), attitude filter sub-steps, yaw filter sub-steps)
        self._exp_cache: tuple[float, float, int, int] = (math.nan, 0.0, 1, 1)

    def _setup_rates_stage(self, rstage: str) -> None:
        rl = self.model.rate_loop
        if rstage == "ideal":
            return
        if rl is None:
            a = CONSERVATIVE_POLE_RAD_S
            g = Gains(3.0 * a * a, a**3, 3.0 * a)  # (s + a)^3
            self._groll = self._gpitch = g
            self.rates_mode = "ideal-conservative"
            self.notes.append(
                f"model '{self.model.name}' has no rate_loop block: the rates stage cannot invert "
                f"PX4's rate loop and flies the attitude loop with conservative gains "
                f"(error polynomial (s+{a:g})^3: kp {g.kp:g}, ki {g.ki:g}, kd {g.kd:g}) on an "
                "assumed ideal rate loop; identify the rate loop for the Table 5 response"
            )
            return
        k_psi = self._k_yaw
        designs: dict[str, RateAxisDesign] = {}
        for ax, g in (("roll", self._groll), ("pitch", self._gpitch)):
            a = rl.axis(ax)
            designs[ax] = design_axis(
                "attitude", (g.kp, g.ki, g.kd), a.tau_s.value, a.delay_s.value,
                a.tau_s.sigma_pct, a.delay_s.sigma_pct,
            )
        a = rl.axis("yaw")
        gy = self._gr
        designs["yaw"] = design_axis(
            "yaw", (gy.kp, gy.ki), a.tau_s.value, a.delay_s.value,
            a.tau_s.sigma_pct, a.delay_s.sigma_pct, k_psi,
        )
        self.rate_design = designs
        self._inversion = True
        sr = scaled_gains("attitude", (self._groll.kp, self._groll.ki, self._groll.kd),
                          designs["roll"].scale)
        sp = scaled_gains("attitude", (self._gpitch.kp, self._gpitch.ki, self._gpitch.kd),
                          designs["pitch"].scale)
        sy = scaled_gains("yaw", (gy.kp, gy.ki), designs["yaw"].scale)
        self._groll = Gains(sr[0], sr[1], sr[2])
        self._gpitch = Gains(sp[0], sp[1], sp[2])
        self._gr = Gains(sy[0], sy[1])
        self._alpha = (designs["roll"].alpha, designs["pitch"].alpha, designs["yaw"].alpha)
        self._tau_rl = (designs["roll"].tau_s, designs["pitch"].tau_s, designs["yaw"].tau_s)
        for ax, d in designs.items():
            if d.scale < 1.0:
                self.notes.append(
                    f"rates stage {ax}: bandwidth limited to {d.scale:g} x Table 5 for the rate "
                    f"loop's {d.delay_s * 1e3:.0f} ms delay (PM {d.pm_deg:.0f} deg, "
                    f"GM {d.gm_db:.1f} dB)"
                )
            if not d.met:
                self.notes.append(
                    f"rates stage {ax}: margins below target on the model's rate loop "
                    f"(tau {d.tau_s:g} s, delay {d.delay_s:g} s): PM {d.pm_deg:.0f} deg, "
                    f"GM {d.gm_db:.1f} dB"
                )

    # ------------------------------------------------------------------ lifecycle

    def initial_state(
        self, vehicle: VehicleState, hold: HoldPoint | None = None, thrust: float | None = None
    ) -> ControllerState:
        """A state that starts bumpless from ``vehicle``.

        Velocity filters at the current body velocity; the u/v integrators set so that the first
        tilt command equals the current attitude (absorbing a trim tilt, e.g. wind); attitude and
        yaw filters at the current angles and Euler rates (the rates stage's first rate command
        is then the current rate); the w integrator set so that the first thrust equals
        ``thrust`` if given, else zero vertical pseudo-command (the thrust trim is then the hover
        thrust at the current tilt). ``hold`` is accepted for symmetry with ``step``; the yaw
        filter starts at the current heading whatever the hold yaw.
        """
        phi, th, psi = vehicle.roll_rad, vehicle.pitch_rad, vehicle.yaw_rad
        p, q, r = vehicle.p_rad_s, vehicle.q_rad_s, vehicle.r_rad_s
        u, v, w = vehicle.body_velocity
        sphi, cphi = math.sin(phi), math.cos(phi)
        sth, cth = math.sin(th), math.cos(th)
        cth_s = cth if abs(cth) > COS_MIN else math.copysign(COS_MIN, cth)
        a = sphi * q + cphi * r
        phi_d = p + a * sth / cth_s
        th_d = cphi * q - sphi * r
        psi_d = a / cth_s
        g = self.g
        i_u = (self._X_u * u + self._X_q * q - g * sth) / self._gu.ki if self._gu.ki > 0 else 0.0
        i_v = (
            (self._Y_v * v + self._Y_p * p + g * sphi * cth) / self._gv.ki
            if self._gv.ki > 0
            else 0.0
        )
        i_w = 0.0
        if thrust is not None and self._gw.ki > 0:
            nu_w = (thrust - self.hover_thrust * cphi * cth) * self._Z_d + self._Z_w * w
            i_w = nu_w / self._gw.ki
        return ControllerState(
            u_f_m_s=u,
            v_f_m_s=v,
            w_f_m_s=w,
            u_ref_m_s=u,
            v_ref_m_s=v,
            i_u=i_u,
            i_v=i_v,
            i_w=i_w,
            roll_f_rad=phi,
            roll_f_dot_rad_s=phi_d,
            pitch_f_rad=th,
            pitch_f_dot_rad_s=th_d,
            yaw_f_rad=wrap_pi(psi),
            yaw_f_dot_rad_s=psi_d,
            last_thrust=thrust if thrust is not None else self.hover_thrust,
        )

    #: The lead's name: same as :meth:`initial_state`.
    reset = initial_state

    def initial_state_from(
        self,
        vehicle: VehicleState,
        hold: HoldPoint,
        command: RatesCommand,
        ref: Reference | None = None,
        excite: bool = False,
    ) -> ControllerState:
        """Bumpless transfer from another law (the baseline): a state whose first output, for
        this ``vehicle``, ``hold``, ``ref`` (default zero) and ``excite``, equals ``command``
        (the other law's last command, without its injection).

        :meth:`initial_state` with ``thrust=command.thrust`` (the w integrator carries the
        thrust), then the attitude integrators solved so the body-rate setpoints match: rates
        stage ``inversion``: the PID integrators i_roll, i_pitch and the yaw-rate PI integrator
        i_yaw_rate; ``ideal``: z_roll, z_pitch and the yaw filter's rate (the ideal stage has no
        yaw integrator). The output is affine in them: three probes and a 3x3 solve. Exact
        unless ``command`` is beyond this law's rate limits (then the first output is the
        clipped value). Torque stage: thrust only (a rates command has no torque equivalent).
        """
        st = self.initial_state(vehicle, hold, thrust=command.thrust)
        if self._torque:
            return st
        ref = ref if ref is not None else Reference()
        names = (
            ("i_roll", "i_pitch", "i_yaw_rate") if self._inversion
            else ("z_roll", "z_pitch", "yaw_f_dot_rad_s")
        )
        base = [getattr(st, n) for n in names]

        def out(x: list[float]) -> tuple[float, float, float]:
            s2 = replace(st, **dict(zip(names, x)))
            _, o = self._step(s2, vehicle, ref, Injection(), 0.004, hold, excite)
            c = o.command
            return c.roll_rate_rad_s, c.pitch_rate_rad_s, c.yaw_rate_rad_s  # type: ignore[union-attr]

        y0 = out(base)
        h = 1e-4
        cols = []
        for j in range(3):
            x = list(base)
            x[j] += h
            yj = out(x)
            cols.append([(yj[i] - y0[i]) / h for i in range(3)])
        a = [[cols[j][i] for j in range(3)] for i in range(3)]  # a[i][j] = d y_i / d x_j
        b = [
            command.roll_rate_rad_s - y0[0],
            command.pitch_rate_rad_s - y0[1],
            command.yaw_rate_rad_s - y0[2],
        ]
        dx = _solve3(a, b)
        if dx is None:
            return st
        return replace(st, **{n: base[j] + dx[j] for j, n in enumerate(names)})

    @staticmethod
    def reset_integrators(state: ControllerState) -> ControllerState:
        """All integrators to zero, filters kept (PX4 ``resetIntegral``)."""
        return ControllerState(
            state.u_f_m_s,
            state.v_f_m_s,
            state.w_f_m_s,
            state.u_ref_m_s,
            state.u_ref_dot_m_s2,
            state.v_ref_m_s,
            state.v_ref_dot_m_s2,
            0.0,
            0.0,
            0.0,
            state.roll_f_rad,
            state.roll_f_dot_rad_s,
            state.pitch_f_rad,
            state.pitch_f_dot_rad_s,
            state.yaw_f_rad,
            state.yaw_f_dot_rad_s,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            state.last_thrust,
            state.ticks,
        )

    # ------------------------------------------------------------------ the tick

    def step(
        self,
        state: ControllerState,
        vehicle: VehicleState,
        ref: Reference,
        inj: Injection,
        dt: float,
        hold: HoldPoint,
        excite: bool = False,
    ) -> tuple[ControllerState, ControlOutput]:
        """One control tick of ``dt`` seconds. Never raises.

        ``excite``: True during the experiment's excitation phase (position feedback off).
        A non-finite input or output, or a negative dt, returns ``state`` unchanged and a
        ``ControlOutput`` with ``finite=False`` (see :class:`ControlOutput`).
        """
        try:
            return self._step(state, vehicle, ref, inj, dt, hold, excite)
        except Exception as exc:  # noqa: BLE001 - a bug must not kill the loop: flagged output
            return state, self._fault(state, f"controller exception: {type(exc).__name__}: {exc}")

    def _fault(self, state: ControllerState, why: str) -> ControlOutput:
        t = state.last_thrust
        if not (math.isfinite(t) and self._t_min <= t <= self._t_max):
            t = self.hover_thrust
        cmd: RatesCommand | TorqueCommand
        cmd = TorqueCommand(0.0, 0.0, 0.0, t) if self._torque else RatesCommand(0.0, 0.0, 0.0, t)
        return ControlOutput(cmd, None, False, why)

    def _bad_input(
        self,
        state: ControllerState,
        vehicle: VehicleState,
        ref: Reference,
        inj: Injection,
        dt: float,
        hold: HoldPoint,
    ) -> ControlOutput:
        bad = []
        for name, obj in (("vehicle", vehicle), ("ref", ref), ("inj", inj), ("hold", hold)):
            bad += [
                f"{name}.{f.name}" for f in fields(obj) if not math.isfinite(getattr(obj, f.name))
            ]
        if not math.isfinite(dt) or dt < 0.0:
            bad.append(f"dt={dt!r}")
        return self._fault(state, "non-finite input: " + ", ".join(bad or ["overflow"]))

    def _step(
        self,
        st: ControllerState,
        veh: VehicleState,
        ref: Reference,
        inj: Injection,
        dt: float,
        hold: HoldPoint,
        excite: bool,
    ) -> tuple[ControllerState, ControlOutput]:
        phi, th, psi = veh.roll_rad, veh.pitch_rad, veh.yaw_rad
        p, q, r = veh.p_rad_s, veh.q_rad_s, veh.r_rad_s
        vn, ve, vd = veh.vx_m_s, veh.vy_m_s, veh.vz_m_s
        chk = (
            phi
            + th
            + psi
            + p
            + q
            + r
            + vn
            + ve
            + vd
            + veh.x_m
            + veh.y_m
            + veh.z_m
            + ref.u_m_s
            + ref.v_m_s
            + ref.w_m_s
            + ref.yaw_offset_rad
            + inj.roll
            + inj.pitch
            + inj.yaw
            + inj.thrust
            + hold.x_m
            + hold.y_m
            + hold.z_m
            + hold.yaw_rad
            + dt
        )
        if not math.isfinite(chk) or dt < 0.0:
            return st, self._bad_input(st, veh, ref, inj, dt, hold)
        dt_clamped = False
        if dt < DT_MIN_S:
            dt, dt_clamped = DT_MIN_S, True
        elif dt > DT_MAX_S:
            dt, dt_clamped = DT_MAX_S, True
        cache = self._exp_cache
        if cache[0] != dt:
            cache = (
                dt,
                math.exp(-dt / self._tau),
                1 + int(self._att_wn * dt / 0.25),
                1 + int(self._yaw_wn * dt / 0.25),
            )
            self._exp_cache = cache
        _, ev, n_att, n_yaw = cache
        g = self.g

        # ---- kinematics: trig, body velocity R^T v_ned, Euler rates from body rates
        sphi, cphi = math.sin(phi), math.cos(phi)
        sth, cth = math.sin(th), math.cos(th)
        spsi, cpsi = math.sin(psi), math.cos(psi)
        cth_s = cth if (cth > COS_MIN or cth < -COS_MIN) else math.copysign(COS_MIN, cth)
        h_fwd = cpsi * vn + spsi * ve  # heading-frame horizontal velocity
        h_rgt = -spsi * vn + cpsi * ve
        u = cth * h_fwd - sth * vd
        v_ = sphi * sth * h_fwd + cphi * h_rgt + sphi * cth * vd
        w = cphi * sth * h_fwd - sphi * h_rgt + cphi * cth * vd
        a = sphi * q + cphi * r
        phi_d = p + a * sth / cth_s
        th_d = cphi * q - sphi * r
        psi_d = a / cth_s

        # ---- velocity commands: experiment reference + position hold (off during excitation)
        u_c, v_c, w_c = ref.u_m_s, ref.v_m_s, ref.w_m_s
        if not excite:
            kpos = self._k_pos
            ex, ey = hold.x_m - veh.x_m, hold.y_m - veh.y_m
            u_c += kpos * (cpsi * ex + spsi * ey)
            v_c += kpos * (-spsi * ex + cpsi * ey)
            w_c += kpos * (hold.z_m - veh.z_m)
        sat_vel = False
        hn2 = u_c * u_c + v_c * v_c
        vmax = self._vxy_max
        if hn2 > vmax * vmax:
            k = vmax / math.sqrt(hn2)
            u_c *= k
            v_c *= k
            sat_vel = True
        vzmax = self._vz_max
        if w_c > vzmax:
            w_c, sat_vel = vzmax, True
        elif w_c < -vzmax:
            w_c, sat_vel = -vzmax, True

        # ---- outer loop u, v: filter, PI, inversion of the translational model -> tilt
        tau = self._tau
        gu, gv, gw = self._gu, self._gv, self._gw
        u_f, v_f, w_f = st.u_f_m_s, st.v_f_m_s, st.w_f_m_s
        u_fd = (u_c - u_f) / tau
        v_fd = (v_c - v_f) / tau
        w_fd = (w_c - w_f) / tau
        u_rf, u_rfd = st.u_ref_m_s, st.u_ref_dot_m_s2
        v_rf, v_rfd = st.v_ref_m_s, st.v_ref_dot_m_s2
        e_u, e_v, e_w = u_rf - u, v_rf - v_, w_f - w
        nu_u = u_fd + gu.kp * e_u + gu.ki * st.i_u
        nu_v = v_fd + gv.kp * e_v + gv.ki * st.i_v
        nu_w = w_fd + gw.kp * e_w + gw.ki * st.i_w

        s_th = -(nu_u - self._X_u * u - self._X_q * q) / g
        th_raw = math.asin(1.0 if s_th > 1.0 else (-1.0 if s_th < -1.0 else s_th))
        s_ph = (nu_v - self._Y_v * v_ - self._Y_p * p) / (g * cth_s)
        ph_raw = math.asin(1.0 if s_ph > 1.0 else (-1.0 if s_ph < -1.0 else s_ph))
        tmax = self._tilt_max
        th_c = tmax if th_raw > tmax else (-tmax if th_raw < -tmax else th_raw)
        ph_c = tmax if ph_raw > tmax else (-tmax if ph_raw < -tmax else ph_raw)
        n2 = th_c * th_c + ph_c * ph_c
        if n2 > tmax * tmax:  # total tilt limit (small-angle norm)
            k = tmax / math.sqrt(n2)
            th_c *= k
            ph_c *= k
        sat_tilt_p = th_c != th_raw
        sat_tilt_r = ph_c != ph_raw
        # theta decreases with nu_u: clipped from below <=> nu_u too high
        hold_u = sat_tilt_p and ((th_raw < th_c and e_u > 0.0) or (th_raw > th_c and e_u < 0.0))
        hold_v = sat_tilt_r and ((ph_raw > ph_c and e_v > 0.0) or (ph_raw < ph_c and e_v < 0.0))

        # ---- vertical: inversion with gravity projection -> thrust (+ injection), clip
        Z_d = self._Z_d
        t_ctrl = self.hover_thrust * cphi * cth + (nu_w - self._Z_w * w) / Z_d
        t_raw = t_ctrl + inj.thrust
        thrust = (
            self._t_max if t_raw > self._t_max else (self._t_min if t_raw < self._t_min else t_raw)
        )
        sat_thr = thrust != t_raw
        push_w = e_w / Z_d  # sign of the thrust change the w integrator asks
        hold_w = sat_thr and (
            (t_raw > thrust and push_w > 0.0) or (t_raw < thrust and push_w < 0.0)
        )

        # ---- attitude filters (2nd order) and errors
        wn2, c1 = self._att_wn2, self._att_c1
        phf, phfd = st.roll_f_rad, st.roll_f_dot_rad_s
        thf, thfd = st.pitch_f_rad, st.pitch_f_dot_rad_s
        phfdd = wn2 * (ph_c - phf) - c1 * phfd
        thfdd = wn2 * (th_c - thf) - c1 * thfd
        e_ph, e_th = phf - phi, thf - th
        ed_ph, ed_th = phfd - phi_d, thfd - th_d

        # ---- yaw: filter the trim + offset, P on the angle -> yaw-rate command
        yaw_ref = hold.yaw_rad + ref.yaw_offset_rad
        yaw_ref = (yaw_ref + _PI) % _TWO_PI - _PI
        psf, psfd = st.yaw_f_rad, st.yaw_f_dot_rad_s
        d_ref = (yaw_ref - psf + _PI) % _TWO_PI - _PI
        psfdd = self._yaw_wn2 * d_ref - self._yaw_c1 * psfd
        e_ps = (psf - psi + _PI) % _TWO_PI - _PI
        k_yaw = self._k_yaw
        r_raw = psfd + k_yaw * e_ps
        rmax = self._yaw_rate_max
        if r_raw > rmax:
            r_c, r_cd, sat_rc = rmax, 0.0, True
        elif r_raw < -rmax:
            r_c, r_cd, sat_rc = -rmax, 0.0, True
        else:
            r_c, r_cd, sat_rc = r_raw, psfdd + k_yaw * (psfd - psi_d), False
        e_r = r_c - r

        groll, gpitch, gr = self._groll, self._gpitch, self._gr
        i_roll, i_pitch, i_r = st.i_roll, st.i_pitch, st.i_yaw_rate
        z_roll, z_pitch, z_yaw = st.z_roll, st.z_pitch, st.z_yaw
        cmd: RatesCommand | TorqueCommand
        if self._torque or self._inversion:
            # ---- Euler-acceleration pseudo-commands -> body accelerations (exact kinematics)
            nu_ph = phfdd + groll.kd * ed_ph + groll.kp * e_ph + groll.ki * i_roll
            nu_th = thfdd + gpitch.kd * ed_th + gpitch.kp * e_th + gpitch.ki * i_pitch
            nu_r = r_cd + gr.kp * e_r + gr.ki * i_r
            cc = cphi * cth
            cc = cc if (cc > COS_MIN or cc < -COS_MIN) else math.copysign(COS_MIN, cc)
            psi_dd = (
                nu_r
                + cphi * phi_d * th_d
                + sphi * nu_th
                + sphi * cth * phi_d * psi_d
                + cphi * sth * th_d * psi_d
            ) / cc
            pd = nu_ph - cth * th_d * psi_d - sth * psi_dd
            qd = (
                -sphi * phi_d * th_d
                + cphi * nu_th
                + cphi * cth * phi_d * psi_d
                - sphi * sth * th_d * psi_d
                + sphi * cth * psi_dd
            )
        if self._torque:
            # ---- torque stage: (CB)^-1 (nu - CA x)
            L_d, M_d, N_d = self._L_d, self._M_d, self._N_d
            o1 = (pd - self._L_v * v_ - self._L_p * p) / L_d + inj.roll
            o2 = (qd - self._M_u * u - self._M_q * q) / M_d + inj.pitch
            o3 = (nu_r - self._N_r * r) / N_d + inj.yaw
            lim1 = lim2 = lim3 = self._torque_max
            s1, s2, s3 = e_ph / L_d, e_th * cphi / M_d, e_r / N_d
        else:
            # ---- rates stage: the Table 5 law integrated once -> Euler-rate commands
            slope_r = groll.kp * e_ph + groll.ki * i_roll
            slope_p = gpitch.kp * e_th + gpitch.ki * i_pitch
            rate_ph = phfd + groll.kd * e_ph + z_roll
            rate_th = thfd + gpitch.kd * e_th + z_pitch
            if self._inversion:
                slope_y = gr.kp * e_r + gr.ki * i_r
                rate_ps = r_c + z_yaw
            else:
                slope_y = 0.0
                rate_ps = r_c
                nu_ph, nu_th, nu_r = rate_ph, rate_th, r_cd
            # exact inverse kinematics of the Euler-rate commands -> body-rate commands
            pc = rate_ph - sth * rate_ps
            qc = cphi * rate_th + sphi * cth * rate_ps
            rc = -sphi * rate_th + cphi * cth * rate_ps
            if self._inversion:
                # eq. 6 on PX4's rate loop p' = (p_sp - p)/tau: p_sp = p_hat + tau nu, with
                # p_hat = (1 - alpha) p_cmd + alpha p_meas (rates_design)
                a1, a2, a3 = self._alpha
                t1, t2, t3 = self._tau_rl
                pc = pc + a1 * (p - pc) + t1 * pd
                qc = qc + a2 * (q - qc) + t2 * qd
                rc = rc + a3 * (r - rc) + t3 * nu_r
            o1 = pc + inj.roll
            o2 = qc + inj.pitch
            o3 = rc + inj.yaw
            lim1 = lim2 = self._rate_max
            lim3 = rmax
            s1, s2, s3 = slope_r, slope_p * cphi, slope_y
        y1 = lim1 if o1 > lim1 else (-lim1 if o1 < -lim1 else o1)
        y2 = lim2 if o2 > lim2 else (-lim2 if o2 < -lim2 else o2)
        y3 = lim3 if o3 > lim3 else (-lim3 if o3 < -lim3 else o3)
        sat1, sat2, sat3 = y1 != o1, y2 != o2, y3 != o3
        hold1 = sat1 and ((o1 > y1 and s1 > 0.0) or (o1 < y1 and s1 < 0.0))
        hold2 = sat2 and ((o2 > y2 and s2 > 0.0) or (o2 < y2 and s2 < 0.0))
        hold3 = sat3 and ((o3 > y3 and s3 > 0.0) or (o3 < y3 and s3 < 0.0))
        if self._torque:
            cmd = TorqueCommand(y1, y2, y3, thrust)
            if not hold1:
                i_roll += e_ph * dt
            if not hold2:
                i_pitch += e_th * dt
            if not hold3:
                i_r += e_r * dt
        else:
            cmd = RatesCommand(y1, y2, y3, thrust)
            if not hold1:
                z_roll += slope_r * dt
                i_roll += e_ph * dt
            if not hold2:
                z_pitch += slope_p * dt
                i_pitch += e_th * dt
            if self._inversion and not hold3:
                z_yaw += slope_y * dt
                i_r += e_r * dt

        if not math.isfinite(
            y1 + y2 + y3 + thrust + nu_u + nu_v + nu_w + i_roll + i_pitch + i_r + z_roll + z_pitch
            + z_yaw
        ):
            return st, self._fault(st, "non-finite controller output")

        # ---- state update: integrators (conditional), filters
        i_u = st.i_u if hold_u else st.i_u + e_u * dt
        i_v = st.i_v if hold_v else st.i_v + e_v * dt
        i_w = st.i_w if hold_w else st.i_w + e_w * dt
        if n_att == 1:
            h2 = 0.5 * dt * dt
            phf_n, phfd_n = phf + dt * phfd + h2 * phfdd, phfd + dt * phfdd
            thf_n, thfd_n = thf + dt * thfd + h2 * thfdd, thfd + dt * thfdd
            a_u = wn2 * (u_f - u_rf) - c1 * u_rfd
            a_v = wn2 * (v_f - v_rf) - c1 * v_rfd
            u_rf_n, u_rfd_n = u_rf + dt * u_rfd + h2 * a_u, u_rfd + dt * a_u
            v_rf_n, v_rfd_n = v_rf + dt * v_rfd + h2 * a_v, v_rfd + dt * a_v
        else:
            phf_n, phfd_n = _filter2(phf, phfd, ph_c, wn2, c1, dt, n_att)
            thf_n, thfd_n = _filter2(thf, thfd, th_c, wn2, c1, dt, n_att)
            u_rf_n, u_rfd_n = _filter2(u_rf, u_rfd, u_f, wn2, c1, dt, n_att)
            v_rf_n, v_rfd_n = _filter2(v_rf, v_rfd, v_f, wn2, c1, dt, n_att)
        if n_yaw == 1:
            psf_n = psf + dt * psfd + 0.5 * dt * dt * psfdd
            psfd_n = psfd + dt * psfdd
        else:
            psf_n, psfd_n = _filter2(psf, psfd, psf + d_ref, self._yaw_wn2, self._yaw_c1, dt, n_yaw)
        psf_n = (psf_n + _PI) % _TWO_PI - _PI

        new = ControllerState(
            u_c + (u_f - u_c) * ev,
            v_c + (v_f - v_c) * ev,
            w_c + (w_f - w_c) * ev,
            u_rf_n,
            u_rfd_n,
            v_rf_n,
            v_rfd_n,
            i_u,
            i_v,
            i_w,
            phf_n,
            phfd_n,
            thf_n,
            thfd_n,
            psf_n,
            psfd_n,
            i_roll,
            i_pitch,
            i_r,
            z_roll,
            z_pitch,
            z_yaw,
            thrust,
            st.ticks + 1,
        )
        status = ControllerStatus(
            u_c,
            v_c,
            w_c,
            u_f,
            v_f,
            w_f,
            u_rf,
            v_rf,
            u_fd,
            v_fd,
            w_fd,
            u,
            v_,
            w,
            nu_u,
            nu_v,
            nu_w,
            ph_c,
            th_c,
            phf,
            thf,
            yaw_ref,
            psf,
            r_c,
            nu_ph,
            nu_th,
            nu_r,
            t_ctrl,
            i_u,
            i_v,
            i_w,
            i_roll,
            i_pitch,
            i_r,
            z_roll,
            z_pitch,
            sat_vel,
            sat_tilt_r,
            sat_tilt_p,
            sat_rc,
            sat1,
            sat2,
            sat3,
            sat_thr,
            dt,
            dt_clamped,
            z_yaw,
        )
        return new, ControlOutput(cmd, status)
