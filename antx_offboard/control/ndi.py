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
  ``rates`` (PX4 >= 1.14 offboard), config ``controller.rates_stage``:

  ``inversion`` (default): the inner plant is PX4's closed rate loop, per axis first order plus
  delay p' = (p_sp(t - d) - p)/tau (``Model.rate_loop``), and it is inverted. (``auto``
  inverts it only where it must be: if the ideal stage below keeps PM >= 35 deg and GM >= 6 dB
  on the model's rate loop and its 1-sigma corners (``ideal_margins``; ANT-X: PM 38/36 deg),
  the rate loop is taken as ideal and ``rates_mode`` is "ideal". That was the default while
  lockstep emulator flights of the inversion on the ANT-X went unstable on a loaded machine;
  the cause was the daemon answering a backlog of stale samples, a fixed delay of many frames,
  since fixed: the daemon answers the newest sample.) Eq. 6 applied to it:
  p_sp = p_hat + tau nu, nu the body angular-acceleration pseudo-command of the Table 5 PID
  (Euler accelerations -> body accelerations, exact kinematics, as the torque stage);
  p_hat = (1 - alpha) p_cmd + alpha p: the rate-loop model's
  prediction p_cmd = int(nu) dt (the Table 5 law integrated once, mapped to body rates) blended
  with the measured rate. The delay is handled by a bandwidth limit: per axis, alpha and a scale
  k of the error polynomial's roots are chosen at construction from margins computed on the
  model's FOPDT rate loop and its 1-sigma corners (control/rates_design.py: PM >= 45 deg,
  GM >= 6 dB, high-frequency rate feedback |tau kd - alpha| <= 1). With a matched tau and no
  delay the closed loop holds the Table 5 roots (tests/test_rates_inversion.py). Designs for
  the bundled model files (python-control, Pade): antx roll/pitch alpha 0, k 1, PM 63/62 deg,
  GM 21/20 dB; sih_quadx roll/pitch alpha 0, k 0.5, PM 53 deg, GM 13.6 dB. Sih-like 0.15 s /
  30 ms: alpha 1, k 1, PM 53 deg, GM 11.4 dB, where the ideal stage below has PM -22 deg (the
  limit cycle seen on PX4 SIH).

  Yaw (the justified choice): r_sp = r_cmd + tau_yaw r_cmd', r_cmd the yaw-angle P's psi'
  command: eq. 6 with the predicted rate on the angle loop, no yaw-rate PI. PX4's yaw-rate loop
  is the yaw-rate controller; the 45/625 PI on top asks for a ~45 rad/s yaw-rate loop from a
  first-order fit that is poor on yaw (ANT-X: rms 18 %, a 48 rad/s resonance of PX4's P loop
  with the 30 ms actuator hidden under a 0.093 s fit): flown in the emulator it limit-cycled at
  2.5 Hz. The lead cancels the fitted lag (matched: psi error pole -k_psi exactly; sih_quadx's
  0.43 s yaw loop with the angle P alone overshoots 17 %), capped at tau_yaw k_psi <= 1 (the
  high-frequency bound of rates_design); loop kpsi (tau s + 1)/(s (tau s + 1)) e^(-d s): PM
  about 90 deg.

  Without a ``rate_loop`` block the inversion is impossible: ``rates_mode`` is
  "ideal-conservative", ``notes`` says so (the daemon prints it at start) and the ideal stage
  below flies with the attitude error polynomial (s + 2)^3 (kp 12, ki 8, kd 6, the hand-tuned
  fix that held +-3 deg on real PX4 SIH): its crossover near 5 rad/s leaves PM 34 deg on a
  0.1 s / 20 ms rate loop and 61 deg on the ANT-X's, where Table 5 integrated once is unstable
  on the former.

  ``ideal`` (the old stage, kept to reproduce the limit cycle): the attitude PID integrated once
  to an Euler-rate command phi_cmd' = phi_f' + kd e + int(kp e + ki int e), so the error
  polynomial is the same s^3 + kd s^2 + kp s + ki when the vehicle's rate loop is ideal; mapped
  to body rates by the inverse kinematics. Yaw: the yaw-angle loop's rate command r_cmd is the
  psi' command, no yaw-rate PI (the 45/625 PI integrated once on top of PX4's yaw-rate loop is
  unstable there, PM about -24 deg, while the angle P alone has ~84 deg).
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
rates stage ``ideal``: attitude PID over PX4's roll-rate loop PM 59 deg at 22 rad/s, GM 10 dB.

Discretisation: first-order filters exact (exp), second-order filters by constant-acceleration
steps (sub-stepped when wn*dt > 0.25), integrators forward Euler; the output uses the integrator
values from before this tick's update (PX4 RateControl order).

Code: :meth:`Controller._step` is the pure stage functions of control/stages.py in the order of
the cascade above (each checked against hand-computed numbers in tests/test_control_stages.py);
this class holds the constants they take (model coefficients, gains, limits, the rates-stage
design) and the controller state between ticks. The tick's contract (never raises, flagged
fallback, dt clamp) is control/law.py's, shared with the baseline law.
"""

# Clamps are written as chained conditionals, not max()/min(): a builtin call per clamp costs
# more than the comparison in this per-tick path.
# ruff: noqa: FURB136

from __future__ import annotations

import math
from dataclasses import replace

from ..config import ControllerConfig, Gains
from ..geometry import ned_to_body, wrap_pi
from ..model import Model
from ..state import VehicleState, fast_new
from .law import DT_MAX_S, DT_MIN_S, ControlLaw
from .rates_design import (
    GM_MIN_DB,
    HF_GAIN_MAX,
    IDEAL_PM_MIN_DEG,
    RateAxisDesign,
    design_axis,
    ideal_margins,
    scaled_gains,
)
from .stages import (
    COS_MIN,
    advance_second_order,
    attitude_errors,
    attitude_pseudo_commands,
    body_velocity_of,
    clip_output,
    cos_floor,
    euler_accel_of,
    euler_rate_commands,
    euler_rates_of,
    integrator_holds,
    outer_loop_tilt,
    rate_setpoints,
    second_order_accel,
    torque_stage,
    velocity_commands,
    velocity_pseudo_commands,
    vertical_thrust,
    yaw_rate_command,
)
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

# The records every tick builds, through state.fast_new (a third of the cost of their __init__).
_new_state = fast_new(ControllerState)
_new_output = fast_new(ControlOutput)
_new_rates = fast_new(RatesCommand)
_new_torque = fast_new(TorqueCommand)

_PI = math.pi
_TWO_PI = 2.0 * math.pi  # geometry.wrap_pi's constants: (a + pi) % (2 pi) - pi

#: Without rate-loop data the rates stage's attitude error polynomial is (s + a)^3 with this a
#: [rad/s] on an assumed ideal rate loop (see the module docstring).
CONSERVATIVE_POLE_RAD_S = 2.0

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


class Controller(ControlLaw[ControllerState]):
    """The NDI law, pure: ``step(state, vehicle, ref, inj, dt, hold, excite) -> (state, output)``.

    ``config``: gains (Table 5), filters, limits, the output stage (``config.output``, or
    ``output`` to override) and the rates stage (``config.rates_stage``, or ``rates_stage``).
    ``model``: the identified model used for the inversion (its ``rate_loop`` for the rates
    stage). ``hover_thrust``: normalized hover trim (PX4 MPC_THR_HOVER or
    ``model.hover_thrust``).

    After construction: ``notes`` (list of str): what the operator must be told at start (no
    rate_loop -> conservative gains; a bandwidth-limited axis); ``rates_mode``: "inversion",
    "ideal" or "ideal-conservative"; ``rate_design``: per axis :class:`RateAxisDesign` (inversion).
    """

    def __init__(
        self,
        config: ControllerConfig,
        model: Model,
        hover_thrust: float,
        output: str | None = None,
        rates_stage: str | None = None,
        force_inversion: bool = False,
    ) -> None:
        stage = output if output is not None else config.output
        if stage not in ("rates", "torque"):
            raise ValueError(f"output stage must be 'rates' or 'torque', got {stage!r}")
        rstage = rates_stage if rates_stage is not None else config.rates_stage
        if rstage not in ("inversion", "auto", "ideal"):
            raise ValueError(f"rates stage must be 'inversion', 'auto' or 'ideal', got {rstage!r}")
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
        #: (L_v, L_p, L_d, M_u, M_q, M_d, N_r, N_d): the rotational model the torque stage inverts
        self._rotational = tuple(
            v[k] for k in ("L_v", "L_p", "L_d", "M_u", "M_q", "M_d", "N_r", "N_d")
        )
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
        self.rates_mode = "inversion" if rstage == "auto" else rstage
        #: per axis (roll, pitch, yaw) design of the inversion (None unless rates_mode inversion)
        self.rate_design: dict[str, RateAxisDesign] | None = None
        # inversion: per-axis weight of the measured rate and rate-loop time constant
        self._alpha = (1.0, 1.0, 1.0)
        self._tau_rl = (0.0, 0.0, 0.0)
        self._inversion = False
        #: worst-corner (PM [deg], GM [dB]) of the ideal stage on the model's rate loop, per
        #: roll/pitch axis (None without rate_loop)
        self.ideal_margins: dict[str, tuple[float, float]] | None = None
        if not self._torque:
            self._setup_rates_stage(rstage, force_inversion)
        # dt -> (dt, exp(-dt/tau), attitude filter sub-steps, yaw filter sub-steps)
        self._exp_cache: tuple[float, float, int, int] = (math.nan, 0.0, 1, 1)

    def _setup_rates_stage(self, rstage: str, force_inversion: bool = False) -> None:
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
        im = {}
        for ax, g in (("roll", self._groll), ("pitch", self._gpitch)):
            a = rl.axis(ax)
            im[ax] = ideal_margins((g.kp, g.ki, g.kd), a.tau_s.value, a.delay_s.value,
                                   a.tau_s.sigma_pct, a.delay_s.sigma_pct)
        self.ideal_margins = im
        if rstage == "auto" and not force_inversion and all(
            pm >= IDEAL_PM_MIN_DEG and gm >= GM_MIN_DB for pm, gm in im.values()
        ):
            # the rate loop is fast enough to be taken as ideal: no inversion needed
            self.rates_mode = "ideal"
            return
        designs: dict[str, RateAxisDesign] = {}
        for ax, g in (("roll", self._groll), ("pitch", self._gpitch)):
            a = rl.axis(ax)
            designs[ax] = design_axis(
                "attitude", (g.kp, g.ki, g.kd), a.tau_s.value, a.delay_s.value,
                a.tau_s.sigma_pct, a.delay_s.sigma_pct,
            )
        self.rate_design = designs
        self._inversion = True
        sr = scaled_gains("attitude", (self._groll.kp, self._groll.ki, self._groll.kd),
                          designs["roll"].scale)
        sp = scaled_gains("attitude", (self._gpitch.kp, self._gpitch.ki, self._gpitch.kd),
                          designs["pitch"].scale)
        self._groll = Gains(sr[0], sr[1], sr[2])
        self._gpitch = Gains(sp[0], sp[1], sp[2])
        self._alpha = (designs["roll"].alpha, designs["pitch"].alpha, 0.0)
        # yaw: lead tau on the angle loop's rate command, capped so tau k_psi <= 1
        tau_y = rl.axis("yaw").tau_s.value
        if self._k_yaw > 0.0:
            tau_y = min(tau_y, HF_GAIN_MAX / self._k_yaw)
        self._tau_rl = (designs["roll"].tau_s, designs["pitch"].tau_s, tau_y)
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
        u, v, w = ned_to_body(phi, th, psi, vehicle.vx_m_s, vehicle.vy_m_s, vehicle.vz_m_s)
        sphi, cphi = math.sin(phi), math.cos(phi)
        sth, cth = math.sin(th), math.cos(th)
        phi_d, th_d, psi_d = euler_rates_of(sphi, cphi, sth, cos_floor(cth), p, q, r)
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

        :meth:`initial_state`, the w integrator solved so the first thrust is
        ``command.thrust``, then the attitude states solved so the body-rate setpoints match:
        rates stage ``inversion``: the PID integrators i_roll, i_pitch; ``ideal``: z_roll,
        z_pitch; both: the yaw filter's rate (no yaw integrator in the rates stage). The output
        is affine in them: three probes and a 3x3 solve. Exact unless ``command`` is beyond
        this law's rate limits (then the first output is the clipped value). Torque stage:
        thrust only (a rates command has no torque equivalent).
        """
        st = self.initial_state(vehicle, hold, thrust=command.thrust)
        ref = ref if ref is not None else Reference()
        # thrust: affine in i_w with slope ki / Z_d (the first tick's filter and error terms too)
        _, o0 = self._step(st, vehicle, ref, Injection(), 0.004, hold, excite)
        if o0.finite and self._gw.ki > 0:
            thrust_error = command.thrust - o0.command.thrust
            st = replace(st, i_w=st.i_w + thrust_error * self._Z_d / self._gw.ki)
        if self._torque:
            return st
        names = (
            ("i_roll", "i_pitch", "yaw_f_dot_rad_s") if self._inversion
            else ("z_roll", "z_pitch", "yaw_f_dot_rad_s")
        )
        base = [getattr(st, n) for n in names]

        def out(x: list[float]) -> tuple[float, float, float]:
            s2 = replace(st, **dict(zip(names, x)))
            _, o = self._step(s2, vehicle, ref, Injection(), 0.004, hold, excite)
            c = o.command
            assert isinstance(c, RatesCommand)
            return c.roll_rate_rad_s, c.pitch_rate_rad_s, c.yaw_rate_rad_s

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
        return replace(
            state, i_u=0.0, i_v=0.0, i_w=0.0, i_roll=0.0, i_pitch=0.0, i_yaw_rate=0.0,
            z_roll=0.0, z_pitch=0.0, z_yaw=0.0,
        )

    # ------------------------------------------------------------------ the tick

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
        """The stages of control/stages.py in order (the module docstring's cascade)."""
        phi, th, psi = veh.roll_rad, veh.pitch_rad, veh.yaw_rad
        p, q, r = veh.p_rad_s, veh.q_rad_s, veh.r_rad_s
        # law.inputs_finite, written out (the same sum in the same order)
        total = (
            phi + th + psi
            + p + q + r
            + veh.vx_m_s + veh.vy_m_s + veh.vz_m_s
            + veh.x_m + veh.y_m + veh.z_m
            + ref.u_m_s + ref.v_m_s + ref.w_m_s + ref.yaw_offset_rad
            + inj.roll + inj.pitch + inj.yaw + inj.thrust
            + hold.x_m + hold.y_m + hold.z_m + hold.yaw_rad + dt
        )
        if not (math.isfinite(total) and dt >= 0.0):
            return st, self._bad_input(st, veh, ref, inj, dt, hold)
        # clamp_dt, written out (a call per tick for two comparisons)
        if dt < DT_MIN_S:
            dt, dt_clamped = DT_MIN_S, True
        elif dt > DT_MAX_S:
            dt, dt_clamped = DT_MAX_S, True
        else:
            dt_clamped = False
        cache = self._exp_cache
        if cache[0] != dt:
            cache = (
                dt,
                math.exp(-dt / self._tau),
                1 + int(self._att_wn * dt / 0.25),
                1 + int(self._yaw_wn * dt / 0.25),
            )
            self._exp_cache = cache
        _, velocity_decay, n_att, n_yaw = cache

        # ---- kinematics: body velocity R^T v_ned, Euler rates from body rates
        sphi, cphi = math.sin(phi), math.cos(phi)
        sth, cth = math.sin(th), math.cos(th)
        spsi, cpsi = math.sin(psi), math.cos(psi)
        cth_floored = cth if (cth > COS_MIN or cth < -COS_MIN) else math.copysign(COS_MIN, cth)
        u, v, w = body_velocity_of(sphi, cphi, sth, cth, spsi, cpsi, veh.vx_m_s, veh.vy_m_s, veh.vz_m_s)
        phi_d, th_d, psi_d = euler_rates_of(sphi, cphi, sth, cth_floored, p, q, r)

        # ---- velocity commands, filters, PI -> pseudo-commands nu_u, nu_v, nu_w
        u_cmd, v_cmd, w_cmd, sat_velocity = velocity_commands(
            ref, hold, veh, excite, cpsi, spsi, self._k_pos, self._vxy_max, self._vz_max
        )
        u_f, v_f, w_f = st.u_f_m_s, st.v_f_m_s, st.w_f_m_s
        u_ref, u_ref_dot = st.u_ref_m_s, st.u_ref_dot_m_s2
        v_ref, v_ref_dot = st.v_ref_m_s, st.v_ref_dot_m_s2
        u_f_dot, v_f_dot, w_f_dot, e_u, e_v, e_w, nu_u, nu_v, nu_w = velocity_pseudo_commands(
            u_f, v_f, w_f, u_ref, v_ref, st.i_u, st.i_v, st.i_w, u_cmd, v_cmd, w_cmd, u, v, w,
            self._gu, self._gv, self._gw, self._tau,
        )

        # ---- outer loop u, v: inversion of the translational model -> tilt commands
        roll_cmd, pitch_cmd, roll_raw, pitch_raw = outer_loop_tilt(
            nu_u, nu_v, u, v, p, q, cth_floored, self._X_u, self._X_q, self._Y_v, self._Y_p,
            self.g, self._tilt_max,
        )
        sat_tilt_roll, sat_tilt_pitch = roll_cmd != roll_raw, pitch_cmd != pitch_raw
        hold_u = integrator_holds(pitch_raw, pitch_cmd, -e_u)  # theta decreases with nu_u
        hold_v = integrator_holds(roll_raw, roll_cmd, e_v)

        # ---- vertical: inversion with gravity projection -> thrust (+ injection), clip
        t_ctrl = vertical_thrust(nu_w, w, cphi * cth, self.hover_thrust, self._Z_w, self._Z_d)
        t_raw = t_ctrl + inj.thrust
        t_min, t_max = self._t_min, self._t_max
        thrust = t_max if t_raw > t_max else (t_min if t_raw < t_min else t_raw)
        sat_thrust = thrust != t_raw
        hold_w = integrator_holds(t_raw, thrust, e_w / self._Z_d)

        # ---- attitude filters (2nd order) and errors; yaw filter and angle P -> r_cmd
        wn2_att, c1_att = self._att_wn2, self._att_c1
        roll_f, roll_f_dot = st.roll_f_rad, st.roll_f_dot_rad_s
        pitch_f, pitch_f_dot = st.pitch_f_rad, st.pitch_f_dot_rad_s
        roll_f_ddot = second_order_accel(roll_f, roll_f_dot, roll_cmd, wn2_att, c1_att)
        pitch_f_ddot = second_order_accel(pitch_f, pitch_f_dot, pitch_cmd, wn2_att, c1_att)
        e_roll, e_pitch, e_roll_dot, e_pitch_dot = attitude_errors(
            roll_f, roll_f_dot, pitch_f, pitch_f_dot, phi, th, phi_d, th_d
        )
        yaw_ref = (hold.yaw_rad + ref.yaw_offset_rad + _PI) % _TWO_PI - _PI  # wrap_pi
        yaw_f, yaw_f_dot = st.yaw_f_rad, st.yaw_f_dot_rad_s
        r_max = self._yaw_rate_max
        yaw_step, yaw_f_ddot, r_cmd, r_cmd_dot, sat_r_cmd = yaw_rate_command(
            yaw_ref, yaw_f, yaw_f_dot, psi, psi_d, self._yaw_wn2, self._yaw_c1, self._k_yaw, r_max
        )
        e_r = r_cmd - r

        # ---- output stage
        g_roll, g_pitch = self._groll, self._gpitch
        i_roll, i_pitch, i_yaw_rate = st.i_roll, st.i_pitch, st.i_yaw_rate
        z_roll, z_pitch, z_yaw = st.z_roll, st.z_pitch, st.z_yaw
        if self._torque or self._inversion:
            nu_roll, nu_pitch, nu_yaw = attitude_pseudo_commands(
                roll_f_ddot, pitch_f_ddot, r_cmd_dot, e_roll, e_pitch, e_roll_dot, e_pitch_dot,
                e_r, i_roll, i_pitch, i_yaw_rate,
                g_roll, g_pitch, self._gr,
            )
            p_dot, q_dot, _ = euler_accel_of(
                sphi, cphi, sth, cth, phi_d, th_d, psi_d, nu_roll, nu_pitch, nu_yaw
            )
        else:
            p_dot = q_dot = 0.0
        cmd: RatesCommand | TorqueCommand
        if self._torque:
            # (CB)^-1 (nu - CA x); the integrators' pushes on the torques
            d_roll, d_pitch, d_yaw = torque_stage(
                p_dot, q_dot, nu_yaw, u, v, p, q, r, self._rotational
            )
            raw_roll, raw_pitch, raw_yaw = d_roll + inj.roll, d_pitch + inj.pitch, d_yaw + inj.yaw
            lim_roll = lim_pitch = lim_yaw = self._torque_max
            push_roll = e_roll / self._L_d
            push_pitch = e_pitch * cphi / self._M_d
            push_yaw = e_r / self._N_d
        else:
            roll_rate_cmd, pitch_rate_cmd, slope_roll, slope_pitch = euler_rate_commands(
                roll_f_dot, pitch_f_dot, e_roll, e_pitch, i_roll, i_pitch, z_roll, z_pitch,
                g_roll, g_pitch,
            )
            if not self._inversion:
                nu_roll, nu_pitch, nu_yaw = roll_rate_cmd, pitch_rate_cmd, r_cmd_dot
            # yaw (both rates stages): the yaw-angle P's rate command is the psi' command, PX4's
            # yaw-rate loop is the yaw-rate controller (see the module docstring)
            p_sp, q_sp, r_sp = rate_setpoints(
                sphi, cphi, sth, cth, roll_rate_cmd, pitch_rate_cmd, r_cmd, self._inversion,
                p, q, p_dot, q_dot, r_cmd_dot,
                self._alpha, self._tau_rl,
            )
            raw_roll, raw_pitch, raw_yaw = p_sp + inj.roll, q_sp + inj.pitch, r_sp + inj.yaw
            lim_roll = lim_pitch = self._rate_max
            lim_yaw = r_max
            push_roll, push_pitch, push_yaw = slope_roll, slope_pitch * cphi, 0.0
        out_roll, sat_roll, hold_roll = clip_output(raw_roll, lim_roll, push_roll)
        out_pitch, sat_pitch, hold_pitch = clip_output(raw_pitch, lim_pitch, push_pitch)
        out_yaw, sat_yaw, hold_yaw = clip_output(raw_yaw, lim_yaw, push_yaw)
        if self._torque:
            cmd = _new_torque(out_roll, out_pitch, out_yaw, thrust)
            if not hold_roll:
                i_roll += e_roll * dt
            if not hold_pitch:
                i_pitch += e_pitch * dt
            if not hold_yaw:
                i_yaw_rate += e_r * dt
        else:
            cmd = _new_rates(out_roll, out_pitch, out_yaw, thrust)
            if not hold_roll:
                z_roll += slope_roll * dt
                i_roll += e_roll * dt
            if not hold_pitch:
                z_pitch += slope_pitch * dt
                i_pitch += e_pitch * dt

        if not math.isfinite(
            out_roll + out_pitch + out_yaw + thrust + nu_u + nu_v + nu_w
            + i_roll + i_pitch + i_yaw_rate
            + z_roll + z_pitch + z_yaw
        ):
            return st, self._fault(st, "non-finite controller output")

        # ---- state update: integrators (conditional), filters
        i_u = st.i_u if hold_u else st.i_u + e_u * dt
        i_v = st.i_v if hold_v else st.i_v + e_v * dt
        i_w = st.i_w if hold_w else st.i_w + e_w * dt
        if n_att == 1:
            u_ref_ddot = second_order_accel(u_ref, u_ref_dot, u_f, wn2_att, c1_att)
            v_ref_ddot = second_order_accel(v_ref, v_ref_dot, v_f, wn2_att, c1_att)
        else:
            u_ref_ddot = v_ref_ddot = 0.0  # recomputed per sub-step
        roll_f_next, roll_f_dot_next = advance_second_order(
            roll_f, roll_f_dot, roll_f_ddot, roll_cmd, wn2_att, c1_att, dt, n_att
        )
        pitch_f_next, pitch_f_dot_next = advance_second_order(
            pitch_f, pitch_f_dot, pitch_f_ddot, pitch_cmd, wn2_att, c1_att, dt, n_att
        )
        u_ref_next, u_ref_dot_next = advance_second_order(
            u_ref, u_ref_dot, u_ref_ddot, u_f, wn2_att, c1_att, dt, n_att
        )
        v_ref_next, v_ref_dot_next = advance_second_order(
            v_ref, v_ref_dot, v_ref_ddot, v_f, wn2_att, c1_att, dt, n_att
        )
        yaw_f_next, yaw_f_dot_next = advance_second_order(
            yaw_f, yaw_f_dot, yaw_f_ddot, yaw_f + yaw_step, self._yaw_wn2, self._yaw_c1, dt, n_yaw
        )

        # the records positionally, in field order (the comments name the fields): keyword
        # arguments cost ten times as much for ControllerStatus's 48 fields (bench_control)
        new = _new_state(
            u_cmd + (u_f - u_cmd) * velocity_decay,  # u_f_m_s
            v_cmd + (v_f - v_cmd) * velocity_decay,  # v_f_m_s
            w_cmd + (w_f - w_cmd) * velocity_decay,  # w_f_m_s
            u_ref_next,  # u_ref_m_s
            u_ref_dot_next,  # u_ref_dot_m_s2
            v_ref_next,  # v_ref_m_s
            v_ref_dot_next,  # v_ref_dot_m_s2
            i_u,
            i_v,
            i_w,
            roll_f_next,  # roll_f_rad
            roll_f_dot_next,  # roll_f_dot_rad_s
            pitch_f_next,  # pitch_f_rad
            pitch_f_dot_next,  # pitch_f_dot_rad_s
            (yaw_f_next + _PI) % _TWO_PI - _PI,  # yaw_f_rad (wrap_pi)
            yaw_f_dot_next,  # yaw_f_dot_rad_s
            i_roll,
            i_pitch,
            i_yaw_rate,
            z_roll,
            z_pitch,
            z_yaw,
            thrust,  # last_thrust
            st.ticks + 1,  # ticks
        )
        status = ControllerStatus(
            u_cmd,  # u_cmd_m_s
            v_cmd,  # v_cmd_m_s
            w_cmd,  # w_cmd_m_s
            u_f,  # u_f_m_s
            v_f,  # v_f_m_s
            w_f,  # w_f_m_s
            u_ref,  # u_ref_m_s
            v_ref,  # v_ref_m_s
            u_f_dot,  # u_f_dot_m_s2
            v_f_dot,  # v_f_dot_m_s2
            w_f_dot,  # w_f_dot_m_s2
            u,  # u_m_s
            v,  # v_m_s
            w,  # w_m_s
            nu_u,
            nu_v,
            nu_w,
            roll_cmd,  # roll_cmd_rad
            pitch_cmd,  # pitch_cmd_rad
            roll_f,  # roll_f_rad
            pitch_f,  # pitch_f_rad
            yaw_ref,  # yaw_ref_rad
            yaw_f,  # yaw_f_rad
            r_cmd,  # yaw_rate_cmd_rad_s
            nu_roll,
            nu_pitch,
            nu_yaw,
            t_ctrl,  # thrust_ctrl
            i_u,
            i_v,
            i_w,
            i_roll,
            i_pitch,
            i_yaw_rate,
            z_roll,
            z_pitch,
            sat_velocity,
            sat_tilt_roll,
            sat_tilt_pitch,
            sat_r_cmd,  # sat_yaw_rate_cmd
            sat_roll,
            sat_pitch,
            sat_yaw,
            sat_thrust,
            dt,  # dt_s
            dt_clamped,
            z_yaw,
        )
        return new, _new_output(cmd, status, True, "")
