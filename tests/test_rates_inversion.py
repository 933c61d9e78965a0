"""The NDI rates stage as an inversion of PX4's closed rate loop (control/rates_design.py, ndi.py).

Independent references: the Table 5 polynomial roots (numpy.roots), the (s + 2)^3 coefficients
(numpy.poly), loop margins recomputed with python-control on the FOPDT rate loop with a 3rd-order
Pade delay, and closed loops on the two plants in process: sim.Plant (ANT-X derivatives, PX4-like
rate loop, 30 ms actuator lag) and sim.quadx.QuadXPlant (PX4 SIH physics, PX4 allocation and rate
loop, 50 ms motors), with telemetry noise and 1-sigma mismatch.
"""

import math
import random
from dataclasses import fields, replace

import control as ct
import numpy as np
import pytest

from antx_offboard.config import ControllerConfig, config_from_dict
from antx_offboard.control import (
    BaselineController,
    Controller,
    ControllerState,
    HoldPoint,
    Injection,
    RatesCommand,
    Reference,
)
from antx_offboard.files import load_model
from antx_offboard.geometry import body_to_ned
from antx_offboard.model.params import Parameter, RateLoopAxis, RateLoopModel
from antx_offboard.paths import default_model_path
from antx_offboard.sim import NoiseParams, Plant, measure
from antx_offboard.sim.quadx import QuadXParams, QuadXPlant
from antx_offboard.state import VehicleState

G = 9.80665
SIH_MODEL = default_model_path().parent / "sih_quadx.yaml"
TABLE5 = (136.0, 200.0, 20.0)  # kp, ki, kd


@pytest.fixture(scope="module")
def antx():
    m = load_model(default_model_path())
    assert m.rate_loop is not None
    return m


@pytest.fixture(scope="module")
def sih():
    return load_model(SIH_MODEL)


def with_rate_loop(model, tau, delay, tau_yaw=None, delay_yaw=None, sigma=0.0):
    ax = RateLoopAxis(Parameter(tau, "s", sigma), Parameter(delay, "s", sigma))
    yaw = RateLoopAxis(
        Parameter(tau if tau_yaw is None else tau_yaw, "s", sigma),
        Parameter(delay if delay_yaw is None else delay_yaw, "s", sigma),
    )
    return replace(model, rate_loop=RateLoopModel(ax, ax, yaw))


# --------------------------------------------------------------------------- margins


def ct_loop(kind, gains, alpha, tau, delay, k_psi=2.5):
    """python-control: the loop broken at the rate setpoint, FOPDT rate loop (Pade 3)."""
    s = ct.tf("s")
    if kind == "attitude":
        kp, ki, kd = gains
        n = (kd * s**2 + kp * s + ki) / s**2
    else:
        kp, ki = gains
        n = k_psi + (kp + ki / s) * (s + k_psi) / s
    k = ((1 - alpha) / s + tau) * n - alpha
    num, den = ct.pade(delay, 3) if delay > 0 else ([1.0], [1.0])
    return ct.minreal(k * ct.tf(num, den) / (tau * s + 1), verbose=False)


def ct_margins(L):
    gm, pm, _, _, _, _ = ct.stability_margins(L, returnall=True)
    pm_min = float(np.min(pm))
    up = [g for g in np.atleast_1d(gm) if g > 1.0]  # classic (upward) gain margin
    gm_db = 20 * math.log10(min(up)) if up else math.inf
    stable = bool(np.all(np.real(ct.poles(ct.feedback(L, 1))) < 0))
    return pm_min, gm_db, stable


RATE_LOOPS = {
    "antx model file": None,  # configs/models/antx.yaml
    "sih_quadx model file": "sih",
    "sih-like 0.11 s / 30 ms": (0.11, 0.03),
    "sih-like 0.15 s / 30 ms": (0.15, 0.03),
    "sih-like 0.20 s / 40 ms": (0.20, 0.04),
}


@pytest.mark.parametrize("case", list(RATE_LOOPS))
def test_rates_stage_margins_recomputed_with_python_control(antx, sih, case):
    # GIVEN the rate loop of a model file or a sih-like FOPDT
    spec = RATE_LOOPS[case]
    model = antx if spec is None else sih if spec == "sih" else with_rate_loop(antx, *spec)
    c = Controller(ControllerConfig(), model, 0.45, force_inversion=True)
    assert c.rates_mode == "inversion"
    rl = model.rate_loop
    assert set(c.rate_design) == {"roll", "pitch"}  # yaw: angle P on PX4's yaw-rate loop
    for ax in ("roll", "pitch"):
        d = c.rate_design[ax]
        tau, delay = rl.axis(ax).tau_s.value, rl.axis(ax).delay_s.value
        g = c._groll if ax == "roll" else c._gpitch
        gains = (g.kp, g.ki, g.kd)
        kind = "attitude"
        # the gains flown are Table 5 with the roots scaled by the design's k
        k = d.scale
        assert gains == pytest.approx((136 * k * k, 200 * k**3, 20 * k), rel=1e-12)
        # WHEN the loop is rebuilt in python-control at the nominal rate loop
        pm, gm_db, stable = ct_margins(ct_loop(kind, gains, d.alpha, tau, delay))
        print(f"\n{case} {ax}: alpha {d.alpha:g} k {d.scale:g}: PM {pm:.1f} deg, GM {gm_db:.1f} dB")
        # THEN stable with PM > 30 deg and GM > 6 dB, and the design's own figures agree
        assert stable
        assert pm > 30.0 and gm_db > 6.0
        assert d.met
        if rl.axis(ax).tau_s.sigma_pct == 0.0 and rl.axis(ax).delay_s.sigma_pct == 0.0:
            assert d.pm_deg == pytest.approx(pm, abs=3.0)  # exact delay vs Pade
        else:
            assert d.pm_deg <= pm + 3.0  # the design's figure is the worst 1-sigma corner


def test_ideal_stage_is_unstable_on_a_slow_rate_loop_and_the_inversion_is_not():
    # GIVEN a sih-like rate loop 0.15 s + 30 ms: Table 5 integrated once (old stage) vs eq. 6
    s = ct.tf("s")
    num, den = ct.pade(0.03, 3)
    plant = ct.tf(num, den) / (0.15 * s + 1)
    kp, ki, kd = TABLE5
    ideal = (kd * s**2 + kp * s + ki) / s**3 * plant
    _, _, stable = ct_margins(ideal)
    assert not stable
    pm, gm_db, stable = ct_margins(ct_loop("attitude", TABLE5, 1.0, 0.15, 0.03))
    assert stable and pm > 45.0 and gm_db > 6.0


# --------------------------------------------------------------------------- poles


class LinearRateLoopPlant:
    """Hover linearisation: FOPDT-free first-order rate loops p' = (p_sp - p)/tau (exact
    step), Euler rates = body rates, u' = X_u u - g theta, v' = Y_v v + g phi,
    w' = Z_w w + Z_d (T - T_hover), positions from the body velocities."""

    names = ("p", "q", "r", "phi", "th", "psi", "u", "v", "w", "x", "y", "z")

    def __init__(self, mv, tau, dt):
        self.mv, self.dt = mv, dt
        self.e = math.exp(-dt / tau)

    def step(self, x, cmd):
        p, q, r, phi, th, psi, u, v, w, px, py, pz = x
        mv, dt, e = self.mv, self.dt, self.e
        sp = (cmd.roll_rate_rad_s, cmd.pitch_rate_rad_s, cmd.yaw_rate_rad_s)
        pn = [s + (a - s) * e for a, s in zip((p, q, r), sp)]
        hover = G / abs(mv["Z_d"])
        return np.array([
            *pn,
            phi + dt * 0.5 * (p + pn[0]),
            th + dt * 0.5 * (q + pn[1]),
            psi + dt * 0.5 * (r + pn[2]),
            u + dt * (mv["X_u"] * u - G * th),
            v + dt * (mv["Y_v"] * v + G * phi),
            w + dt * (mv["Z_w"] * w + mv["Z_d"] * (cmd.thrust - hover)),
            px + dt * u,
            py + dt * v,
            pz + dt * w,
        ])

    @staticmethod
    def vehicle(x):
        p, q, r, phi, th, psi, u, v, w, px, py, pz = x
        vn, ve, vd = body_to_ned(phi, th, psi, u, v, w)
        return VehicleState(0.0, phi, th, psi, p, q, r, px, py, pz - 10.0, vn, ve, vd)


def test_inversion_closed_loop_poles_are_table5_roots_when_tau_matches(antx):
    # GIVEN a first-order rate loop tau = 20 ms without delay, the model's tau the same
    tau, dt = 0.02, 1.0 / 4000.0
    model = with_rate_loop(antx, tau, 0.0)
    c = Controller(ControllerConfig(), model, model.hover_thrust, force_inversion=True)
    assert all(d.scale == 1.0 for d in c.rate_design.values())
    plant = LinearRateLoopPlant(model.values(), tau, dt)
    cs_names = [f.name for f in fields(ControllerState) if f.name not in ("ticks", "last_thrust")]
    hold = HoldPoint(0.0, 0.0, -10.0, 0.0)
    n_p = len(plant.names)

    def F(xv):
        cs = ControllerState(
            **{k: xv[n_p + i] for i, k in enumerate(cs_names)}, last_thrust=model.hover_thrust
        )
        x = xv[:n_p]
        cs2, out = c.step(cs, plant.vehicle(x), Reference(), Injection(), dt, hold)
        assert out.finite
        return np.concatenate([plant.step(x, out.command), [getattr(cs2, k) for k in cs_names]])

    n = n_p + len(cs_names)
    eps = 1e-6
    J = np.column_stack([(F(e * eps) - F(-e * eps)) / (2 * eps) for e in np.eye(n)])
    z = np.linalg.eigvals(J)
    # an exact z = 1: the integrated rate command of an axis with alpha = 1 (not used by eq. 6),
    # and the rates stage's unused yaw-rate PI states (i_yaw_rate, z_yaw)
    n_unused = sum(d.alpha == 1.0 for d in c.rate_design.values()) + 2
    assert np.sum(np.abs(z - 1.0) < 1e-12) == n_unused
    z = z[np.abs(z - 1.0) >= 1e-12]
    s = np.log(z.astype(complex)) / dt
    # THEN every mode decays, and the Table 5 error polynomial's roots are there (roll, pitch:
    # (s + 2)(s^2 + 18 s + 100)), within 3 %; yaw: the angle P pole -k_psi = -2.5 (the lead
    # tau r_cmd' cancels the rate loop's lag, whose pole -1/tau stays)
    assert s.real.max() < 0.0
    t5 = np.roots([1, 20, 136, 200])
    assert np.allclose(np.sort_complex(t5), np.sort_complex([-2, -9 - 4.3589j, -9 + 4.3589j]),
                       atol=1e-3)
    for lam in [*t5, -2.5, -1.0 / tau]:
        close = np.abs(s - lam) < 0.03 * abs(lam)
        assert close.any(), (lam, np.sort_complex(s))
    # AND with alpha < 1 the rate estimator adds its pole -(1 - alpha)/tau
    for ax in ("roll", "pitch"):
        a = c.rate_design[ax].alpha
        if a < 1.0:
            lam = -(1 - a) / tau
            assert (np.abs(s - lam) < 0.03 * abs(lam)).any()


# --------------------------------------------------------------------------- no rate loop


def test_without_rate_loop_the_stage_says_so_and_uses_s_plus_2_cubed(antx):
    model = replace(antx, rate_loop=None)
    c = Controller(ControllerConfig(), model, model.hover_thrust)
    assert c.rates_mode == "ideal-conservative" and c.rate_design is None
    assert len(c.notes) == 1 and "rate_loop" in c.notes[0]
    coeffs = np.poly([-2.0, -2.0, -2.0])  # s^3 + 6 s^2 + 12 s + 8
    assert (c._groll.kd, c._groll.kp, c._groll.ki) == pytest.approx(tuple(coeffs[1:]))
    assert (c._gpitch.kd, c._gpitch.kp, c._gpitch.ki) == pytest.approx(tuple(coeffs[1:]))
    # the ideal stage and the torque stage say nothing
    assert Controller(ControllerConfig(), model, 0.4, rates_stage="ideal").notes == []
    assert Controller(ControllerConfig(), model, 0.4, output="torque").notes == []
    # why these gains: Table 5 integrated once is unstable on a 0.1 s / 20 ms rate loop, the
    # conservative ones keep PM > 30 deg there (python-control)
    s = ct.tf("s")
    num, den = ct.pade(0.02, 3)
    plant = ct.tf(num, den) / (0.1 * s + 1)
    kd, kp, ki = coeffs[1:]
    pm, gm_db, stable = ct_margins((kd * s**2 + kp * s + ki) / s**3 * plant)
    assert stable and pm > 30.0 and gm_db > 6.0
    kp, ki, kd = TABLE5
    assert not ct_margins((kd * s**2 + kp * s + ki) / s**3 * plant)[2]


def test_config_choices_and_tripled_attitude_gains_load():
    cfg = config_from_dict({"controller": {"rates_stage": "ideal", "law": "baseline"}})
    assert cfg.controller.rates_stage == "ideal" and cfg.controller.law == "baseline"
    trip = config_from_dict({"controller": {"gains": {
        "roll": {"kp": 408, "ki": 600, "kd": 60}, "pitch": {"kp": 408, "ki": 600, "kd": 60}}}})
    assert trip.controller.gains.roll.kd == 60
    with pytest.raises(ValueError):
        Controller(ControllerConfig(), load_model(default_model_path()), 0.4, rates_stage="fast")


# --------------------------------------------------------------------------- closed loops


def make_plant(kind, mismatch_seed=None, antx_model=None):
    if kind == "antx":
        m = antx_model
        if mismatch_seed is not None:
            m = m.perturbed(np.random.default_rng(mismatch_seed), 1.0)
        pl = Plant(m)
        hover = m.hover_thrust
    else:
        qp = QuadXParams()
        if mismatch_seed is not None:
            qp = qp.perturbed(np.random.default_rng(mismatch_seed), 1.0)
        pl = QuadXPlant(qp)
        hover = QuadXParams().hover_thrust
    pl.set_hover(10.0)
    return pl, hover


def fly(pl, ctrl, T, ref_of_t, excite_of_t, seed=1):
    dt = pl.params.dt_s
    vs = pl.vehicle_state()
    hold = HoldPoint.at(vs)
    st = ctrl.initial_state(vs, hold)
    rng = random.Random(seed)
    rec = {k: [] for k in ("t", "u", "v", "w", "yaw", "tilt", "x", "y", "z", "rate_sat")}
    for k in range(round(T / dt)):
        t = k * dt
        truth = pl.vehicle_state()
        st, out = ctrl.step(st, measure(truth, rng, NoiseParams()), ref_of_t(t), Injection(), dt,
                            hold, excite_of_t(t))
        assert out.finite, out.fault
        c = out.command
        pl.step_rates(c.roll_rate_rad_s, c.pitch_rate_rad_s, c.yaw_rate_rad_s, c.thrust)
        u, v, w = truth.body_velocity
        for key, val in (("t", t), ("u", u), ("v", v), ("w", w), ("yaw", truth.yaw_rad),
                         ("tilt", truth.tilt_rad), ("x", truth.x_m - hold.x_m),
                         ("y", truth.y_m - hold.y_m), ("z", truth.z_m - hold.z_m),
                         ("rate_sat", out.status.sat_roll or out.status.sat_pitch)):
            rec[key].append(val)
    return {k: np.array(v) for k, v in rec.items()}


def doublet(amp, t0=3.0, pulse=3.0):
    return lambda t: amp if t0 <= t < t0 + pulse else (-amp if t0 + pulse <= t < t0 + 2 * pulse else 0.0)


def overshoot(t, y, amp, t0=3.0, pulse=3.0):
    over = []
    for a, b, level in ((t0, t0 + pulse, amp), (t0 + pulse, t0 + 2 * pulse, -amp),
                        (t0 + 2 * pulse, t0 + 2 * pulse + 4.0, 0.0)):
        m = (t >= a) & (t < b)
        prev = np.mean(y[(t >= a - 0.3) & (t < a)])
        peak = y[m].max() - level if level > prev else level - y[m].min()
        over.append(max(0.0, peak) / abs(level - prev))
    return max(over)


AXES = {"u": "u_m_s", "v": "v_m_s", "w": "w_m_s", "yaw": "yaw_offset_rad"}


@pytest.mark.parametrize("vehicle", ["antx", "sih"])
@pytest.mark.parametrize("axis", ["u", "v", "w", "yaw"])
def test_inversion_doublets_track_on_both_vehicles(antx, sih, vehicle, axis):
    # GIVEN each vehicle with its own model file (rate_loop included), noisy telemetry
    pl, hover = make_plant(vehicle, antx_model=antx)
    c = Controller(ControllerConfig(), antx if vehicle == "antx" else sih, hover,
                   force_inversion=True)
    assert c.rates_mode == "inversion"
    amp = math.radians(30.0) if axis == "yaw" else 0.5
    d = doublet(amp)
    rec = fly(pl, c, 17.0, lambda t: Reference(**{AXES[axis]: d(t)}), lambda t: 3.0 <= t < 13.0)
    t, y = rec["t"], rec[axis]
    over = overshoot(t, y, amp)
    late = lambda a, b: np.abs(y[(t >= a) & (t < b)] - np.sign(d(a)) * amp).mean()
    print(f"\n{vehicle} {axis}: overshoot {over * 100:.1f} %, tilt max "
          f"{np.degrees(rec['tilt'].max()):.1f} deg")
    # THEN overshoot < 10 %, each level reached (mean error of the last 0.5 s < 5 %), no limit
    # cycle (tilt small at the end), back at the hold point
    assert over < 0.10
    assert late(5.5, 6.0) < 0.05 * amp and late(8.5, 9.0) < 0.05 * amp
    assert np.degrees(rec["tilt"][t > 15.0]).max() < 2.0
    assert np.hypot(rec["x"][-1], rec["y"][-1]) < 0.3 and abs(rec["z"][-1]) < 0.1


@pytest.mark.parametrize("vehicle", ["antx", "sih"])
@pytest.mark.parametrize("seed", [1, 2])
def test_inversion_with_one_sigma_mismatch_stays_stable(antx, sih, vehicle, seed):
    pl, hover = make_plant(vehicle, mismatch_seed=seed, antx_model=antx)
    c = Controller(ControllerConfig(), antx if vehicle == "antx" else sih, hover,
                   force_inversion=True)
    du, dyaw = doublet(0.5, 3.0), doublet(math.radians(30.0), 12.0)
    rec = fly(pl, c, 22.0, lambda t: Reference(u_m_s=du(t), yaw_offset_rad=dyaw(t)),
              lambda t: 3.0 <= t < 20.0, seed=seed)
    t = rec["t"]
    w = (t >= 2.0) & (t < 12.0)
    assert overshoot(t[w], rec["u"][w], 0.5) < 0.15
    assert np.degrees(rec["tilt"]).max() < 15.0
    assert np.degrees(rec["tilt"][t > 20.0]).max() < 2.0


def test_ideal_stage_limit_cycles_on_sih_and_the_inversion_does_not(antx):
    # GIVEN the ANT-X model file (Table 5) on the SIH quad, hover hold, no guard
    for stage, expect_cycle in (("ideal", True), ("inversion", False)):
        pl, hover = make_plant("sih")
        c = Controller(ControllerConfig(), antx, hover, rates_stage=stage, force_inversion=True)
        rec = fly(pl, c, 8.0, lambda t: Reference(), lambda t: False)
        late_tilt = np.degrees(rec["tilt"][rec["t"] > 4.0]).max()
        print(f"\n{stage}: late tilt max {late_tilt:.1f} deg")
        if expect_cycle:
            # THEN the old stage swings (the limit cycle seen on real PX4 SIH: +-15-21 deg)
            assert late_tilt > 10.0
        else:
            # AND the inversion of the ANT-X's (wrong) rate loop still holds it
            assert late_tilt < 3.0


def test_tripled_attitude_gains_do_not_limit_cycle_under_the_inversion(sih):
    cfg = config_from_dict({"controller": {"gains": {
        "roll": {"kp": 408, "ki": 600, "kd": 60}, "pitch": {"kp": 408, "ki": 600, "kd": 60}}}})
    pl, hover = make_plant("sih")
    c = Controller(cfg.controller, sih, hover)
    # the design backs the tripled gains off to meet the margins on the rate loop
    assert all(d.met for d in c.rate_design.values())
    d = doublet(0.5)
    rec = fly(pl, c, 14.0, lambda t: Reference(u_m_s=d(t)), lambda t: 3.0 <= t < 13.0)
    assert overshoot(rec["t"], rec["u"], 0.5) < 0.10
    assert np.degrees(rec["tilt"][rec["t"] > 12.0]).max() < 2.0


# --------------------------------------------------------------------------- bumpless transfer


@pytest.mark.parametrize("vehicle", ["antx", "sih"])
@pytest.mark.parametrize("stage", ["inversion", "ideal", "conservative"])
def test_bumpless_transfer_from_the_baseline(antx, sih, vehicle, stage):
    # GIVEN the baseline flying a forward step for 2 s (tilted, moving, integrators loaded)
    pl, hover = make_plant(vehicle, antx_model=antx)
    model = antx if vehicle == "antx" else sih
    if stage == "conservative":
        model, stage = replace(model, rate_loop=None), "inversion"
    base = BaselineController(ControllerConfig(), hover)
    dt = pl.params.dt_s
    vs = pl.vehicle_state()
    hold = HoldPoint.at(vs)
    bst = base.initial_state(vs, hold)
    ref = Reference(u_m_s=0.8, yaw_offset_rad=0.2)
    for _ in range(round(2.0 / dt)):
        bst, out = base.step(bst, pl.vehicle_state(), ref, Injection(), dt, hold, True)
        c = out.command
        pl.step_rates(c.roll_rate_rad_s, c.pitch_rate_rad_s, c.yaw_rate_rad_s, c.thrust)
    vs = pl.vehicle_state()
    _, last = base.step(bst, vs, ref, Injection(), dt, hold, True)
    cmd = last.command
    assert isinstance(cmd, RatesCommand) and abs(cmd.pitch_rate_rad_s) + abs(cmd.yaw_rate_rad_s) > 0.01
    # WHEN the NDI starts from the baseline's last command at the same vehicle state
    ndi = Controller(ControllerConfig(), model, hover, rates_stage=stage, force_inversion=True)
    st = ndi.initial_state_from(vs, hold, cmd, ref=ref, excite=True)
    st, out = ndi.step(st, vs, ref, Injection(), dt, hold, True)
    # THEN its first output is the baseline's command
    o = out.command
    for a, b in ((o.roll_rate_rad_s, cmd.roll_rate_rad_s), (o.pitch_rate_rad_s, cmd.pitch_rate_rad_s),
                 (o.yaw_rate_rad_s, cmd.yaw_rate_rad_s), (o.thrust, cmd.thrust)):
        assert a == pytest.approx(b, abs=1e-6)
    # AND it flies on without a jump (rate setpoints change smoothly); not checked for the
    # ideal stage on the SIH quad, which is unstable there (see the limit-cycle test)
    if stage == "ideal" and vehicle == "sih":
        return
    prev = o
    pl.step_rates(o.roll_rate_rad_s, o.pitch_rate_rad_s, o.yaw_rate_rad_s, o.thrust)
    for _ in range(round(1.0 / dt)):
        st, out = ndi.step(st, pl.vehicle_state(), ref, Injection(), dt, hold, True)
        o = out.command
        assert abs(o.pitch_rate_rad_s - prev.pitch_rate_rad_s) < 0.1
        assert abs(o.thrust - prev.thrust) < 0.02
        prev = o
        pl.step_rates(o.roll_rate_rad_s, o.pitch_rate_rad_s, o.yaw_rate_rad_s, o.thrust)
    assert pl.vehicle_state().tilt_rad < math.radians(20.0)


@pytest.mark.parametrize("which", ["antx", "sih"])
def test_yaw_rates_stage_margins(antx, sih, which):
    # yaw: r_sp = r_cmd + tau_lead r_cmd', r_cmd = k_psi psi error, on the model's yaw rate loop
    model = antx if which == "antx" else sih
    c = Controller(ControllerConfig(), model, 0.45, force_inversion=True)
    yaw = model.rate_loop.yaw
    tau, delay, lead = yaw.tau_s.value, yaw.delay_s.value, c._tau_rl[2]
    assert lead == pytest.approx(min(tau, 1.0 / 2.5))
    s = ct.tf("s")
    num, den = ct.pade(delay, 3) if delay > 0 else ([1.0], [1.0])
    L = 2.5 * (lead * s + 1) / s * ct.tf(num, den) / (tau * s + 1)
    pm, gm_db, stable = ct_margins(L)
    print(f"\n{which} yaw: lead {lead:.3f} s: PM {pm:.1f} deg, GM {gm_db:.1f} dB")
    assert stable and pm > 60.0 and gm_db > 6.0


def test_auto_uses_the_inversion_where_the_rate_loop_needs_it(antx, sih):
    # ANT-X (20 ms rate loop): Table 5 integrated once keeps PM > 35 deg on it -> ideal stage;
    # SIH quad (51 ms + 31 ms): the ideal stage is unstable there -> inversion (python-control)
    s = ct.tf("s")
    kp, ki, kd = TABLE5
    for model, expect in ((antx, "ideal"), (sih, "inversion")):
        c = Controller(ControllerConfig(), model, 0.45, rates_stage="auto")
        assert Controller(ControllerConfig(), model, 0.45).rates_mode == "inversion"   # the default
        assert c.rates_mode == expect
        a = model.rate_loop.roll
        num, den = ct.pade(a.delay_s.value, 3)
        L = (kd * s**2 + kp * s + ki) / s**3 * ct.tf(num, den) / (a.tau_s.value * s + 1)
        pm, gm_db, stable = ct_margins(L)
        print(f"\n{model.name}: ideal stage PM {pm:.1f} deg, GM {gm_db:.1f} dB -> {expect}")
        assert (stable and pm > 35.0) == (expect == "ideal")
