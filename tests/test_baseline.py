"""Baseline law (control/baseline.py): PX4's cascade with PX4's defaults.

Independent references: hand calculations of PX4's PositionControl / AttitudeControl formulas
(acceleration -> tilt, hover-thrust scaling, quaternion attitude error 2 sin(angle/2), yaw weight),
a hand linearisation of the vertical channel (scipy.signal), and closed loops in process on the
ANT-X sim.Plant and the SIH quad (sim.quadx) with noise and 1-sigma mismatch.
"""

import math
import random
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from antx_offboard.config import BaselineGains, ControllerConfig, ControllerLimits
from antx_offboard.control import (
    BaselineController,
    Controller,
    HoldPoint,
    Injection,
    RatesCommand,
    Reference,
)
from antx_offboard.errors import ConfigError
from antx_offboard.files import load_config, load_model
from antx_offboard.paths import default_model_path
from antx_offboard.sim import NoiseParams, Plant, PlantParams, measure
from antx_offboard.sim.quadx import QuadXParams, QuadXPlant
from antx_offboard.state import VehicleState

G = 9.80665
H = 0.45
DT = 0.004
HOLD = HoldPoint(0.0, 0.0, -10.0, 0.0)


def hover(**kw):
    return VehicleState(**{"t_s": 0.0, "z_m": -10.0, **kw})


def first(ctrl, vs, ref=None, inj=None, excite=True, hold=HOLD):
    st = ctrl.initial_state(vs, hold)
    ref, inj = ref or Reference(), inj or Injection()
    return ctrl.step(st, vs, ref, inj, DT, hold, excite)[1]


@pytest.fixture(scope="module")
def base():
    return BaselineController(ControllerConfig(), H)


def test_defaults_are_px4s():
    g = load_config().controller.baseline
    assert (g.xy_vel_p, g.xy_vel_i, g.xy_vel_d) == (1.8, 0.4, 0.2)
    assert (g.z_vel_p, g.z_vel_i, g.z_vel_d) == (4.0, 2.0, 0.0)
    assert (g.xy_p, g.z_p) == (0.95, 1.0)
    assert (g.roll_p, g.pitch_p, g.yaw_p, g.yaw_weight) == (6.5, 6.5, 2.8, 0.4)
    assert (g.roll_rate_max_deg_s, g.pitch_rate_max_deg_s, g.yaw_rate_max_deg_s) == (220, 220, 200)


def test_zero_case_trim_hover(base):
    st = base.initial_state(hover(), HOLD)
    for _ in range(50):
        st, out = base.step(st, hover(), Reference(), Injection(), DT, HOLD)
        c = out.command
        assert out.finite and isinstance(c, RatesCommand)
        assert (c.roll_rate_rad_s, c.pitch_rate_rad_s, c.yaw_rate_rad_s) == (0.0, 0.0, 0.0)
        assert c.thrust == pytest.approx(H, abs=1e-15)
    assert st.ticks == 50


def test_velocity_error_gives_px4_tilt_thrust_and_pitch_rate(base):
    # GIVEN level hover, u reference 1 m/s (position feedback off): acc_sp north = 1.8 m/s^2
    out = first(base, hover(), Reference(u_m_s=1.0))
    theta_sp = -math.atan(1.8 / G)  # body z = normalize(-1.8, 0, g): nose down
    c = out.command
    # THEN the attitude error is a pure pitch rotation: rate = MC_PITCH_P * 2 sin(theta/2)
    assert c.pitch_rate_rad_s == pytest.approx(6.5 * 2 * math.sin(theta_sp / 2), rel=1e-9)
    assert abs(c.roll_rate_rad_s) < 1e-12 and abs(c.yaw_rate_rad_s) < 1e-12
    # AND the thrust is the hover thrust projected on the tilted body z axis
    assert c.thrust == pytest.approx(H / math.cos(theta_sp), rel=1e-9)
    assert out.status.pitch_cmd_rad == pytest.approx(theta_sp, rel=1e-9)
    assert out.status.nu_u == pytest.approx(1.8, rel=1e-12)


def test_lateral_error_rolls_right(base):
    c = first(base, hover(), Reference(v_m_s=1.0)).command
    phi_sp = math.atan(1.8 / G)
    assert c.roll_rate_rad_s == pytest.approx(6.5 * 2 * math.sin(phi_sp / 2), rel=1e-9)


def test_vertical_error_scales_the_hover_thrust(base):
    # w reference 0.5 m/s down: acc_d = 4 * 0.5 = 2 m/s^2 -> T = T_h (g - 2) / g
    c = first(base, hover(), Reference(w_m_s=0.5)).command
    assert c.thrust == pytest.approx(H * (G - 2.0) / G, rel=1e-12)


def test_yaw_error_uses_yaw_p_with_the_yaw_weight_compensated(base):
    # yaw 0.1 rad: the de-prioritised error 2 sin(0.4 * 0.1 / 2) times MC_YAW_P / MC_YAW_WEIGHT
    c = first(base, hover(), Reference(yaw_offset_rad=0.1)).command
    assert c.yaw_rate_rad_s == pytest.approx(2.8 / 0.4 * 2 * math.sin(0.4 * 0.1 / 2), rel=1e-9)
    assert abs(c.roll_rate_rad_s) < 1e-12 and abs(c.pitch_rate_rad_s) < 1e-12


def test_tilt_is_limited_to_the_smaller_of_px4s_and_ours(base):
    # vehicle flying south 3 m/s, u reference 2: error 5 m/s, acc 9 m/s^2 (42.6 deg) > 25 deg
    out = first(base, hover(vx_m_s=-3.0), Reference(u_m_s=2.0))
    assert out.status.sat_tilt_pitch
    th = -math.radians(25.0)
    assert out.status.pitch_cmd_rad == pytest.approx(th, rel=1e-9)
    assert out.command.pitch_rate_rad_s == pytest.approx(6.5 * 2 * math.sin(th / 2), rel=1e-9)
    assert out.command.thrust == pytest.approx(H / math.cos(th), rel=1e-9)


def test_rate_limits_and_position_hold(base):
    # 1 m north of the hold point, position feedback on: vel_sp = -0.95 m/s
    out = first(base, hover(x_m=1.0), excite=False)
    assert out.status.u_cmd_m_s == pytest.approx(-0.95, rel=1e-12)
    # a large yaw error is clipped at min(MC_YAWRATE_MAX 200, limits 120) deg/s
    c = first(base, hover(), Reference(yaw_offset_rad=3.0)).command
    assert c.yaw_rate_rad_s == pytest.approx(math.radians(120.0), rel=1e-12)


def test_gains_from_vehicle_parameters(base):
    g = BaselineGains.from_params(BaselineGains(), {"MC_PITCH_P": 4.0, "MPC_XY_VEL_P_ACC": 3.0,
                                                    "SOMETHING_ELSE": 1.0, "MC_ROLL_P": math.nan})
    assert (g.pitch_p, g.xy_vel_p, g.roll_p) == (4.0, 3.0, 6.5)
    c = BaselineController(ControllerConfig(), H, gains=g)
    out = first(c, hover(), Reference(u_m_s=1.0))
    th = -math.atan(3.0 / G)
    assert out.command.pitch_rate_rad_s == pytest.approx(4.0 * 2 * math.sin(th / 2), rel=1e-9)
    with pytest.raises(ConfigError, match="MC_YAW_P"):
        BaselineGains.from_params(BaselineGains(), {"MC_YAW_P": 50.0})


def test_injection_is_added_to_rates_and_thrust(base):
    a = first(base, hover(), Reference(u_m_s=0.3)).command
    b = first(base, hover(), Reference(u_m_s=0.3), Injection(0.1, -0.2, 0.05, 0.03)).command
    assert b.roll_rate_rad_s - a.roll_rate_rad_s == pytest.approx(0.1, abs=1e-12)
    assert b.pitch_rate_rad_s - a.pitch_rate_rad_s == pytest.approx(-0.2, abs=1e-12)
    assert b.yaw_rate_rad_s - a.yaw_rate_rad_s == pytest.approx(0.05, abs=1e-12)
    assert b.thrust - a.thrust == pytest.approx(0.03, abs=1e-12)


@pytest.mark.parametrize("where", ["vehicle", "ref", "dt"])
def test_non_finite_input_is_flagged_not_raised(base, where):
    st = base.initial_state(hover(), HOLD)
    vs = hover(roll_rad=math.nan) if where == "vehicle" else hover()
    ref = Reference(u_m_s=math.inf) if where == "ref" else Reference()
    dt = math.nan if where == "dt" else DT
    st2, out = base.step(st, vs, ref, Injection(), dt, HOLD)
    assert not out.finite and out.status is None and st2 is st
    assert out.command == RatesCommand(0.0, 0.0, 0.0, H)
    assert "non-finite" in out.fault
    _, out = base.step(st, "not a state", Reference(), Injection(), DT, HOLD)  # type: ignore[arg-type]
    assert not out.finite and "exception" in out.fault


def test_status_has_the_same_records_as_the_ndi(base):
    model = load_model(default_model_path())
    ndi = Controller(ControllerConfig(), model, H)
    vs = hover()
    a = first(base, vs).status
    b = ndi.step(ndi.initial_state(vs, HOLD), vs, Reference(), Injection(), DT, HOLD)[1].status
    assert set(a.reference) == set(b.reference) and set(a.internals) == set(b.internals)
    for k in ("integrators", "saturated"):
        assert set(a.internals[k]) == set(b.internals[k])
    assert a.reference["law"] == a.internals["law"] == "baseline"
    assert b.internals["law"] == "ndi"


# --------------------------------------------------------------------------- closed loop


def test_vertical_channel_matches_the_hand_linearisation():
    # GIVEN the ANT-X Plant (30 ms actuator lag), a 0.5 m/s descent command, no position hold.
    # Hand linearisation: Z_d (T - T_h) = acc_d (T = T_h (g - acc_d)/g, Z_d T_h = -g), so
    # w' = Z_w w + lag(acc_d), acc_d = 4 e + 2 int(e):
    # W/W_sp = (4 s + 2) / (s (s - Z_w)(0.03 s + 1) + 4 s + 2)
    model = load_model(default_model_path())
    pl = Plant(model, PlantParams())
    pl.set_hover(10.0)
    c = BaselineController(ControllerConfig(), model.hover_thrust)
    vs = pl.vehicle_state()
    hold = HoldPoint.at(vs)
    st = c.initial_state(vs, hold)
    T, dt = 6.0, pl.params.dt_s
    w = []
    for _ in range(round(T / dt)):
        st, out = c.step(st, pl.vehicle_state(), Reference(w_m_s=0.5), Injection(), dt, hold, True)
        k = out.command
        pl.step_rates(k.roll_rate_rad_s, k.pitch_rate_rad_s, k.yaw_rate_rad_s, k.thrust)
        w.append(pl.vehicle_state().body_velocity[2])
    t = (np.arange(len(w)) + 1) * dt
    zw = model.value("Z_w")
    sys = signal.lti([4.0, 2.0], np.polyadd(np.polymul([1, -zw, 0], [0.03, 1]), [0, 0, 4, 2]))
    _, y, _ = signal.lsim(sys, np.full_like(t, 0.5), t)
    assert np.abs(np.array(w) - y).max() < 0.01


def make(vehicle, seed=None):
    if vehicle == "antx":
        m = load_model(default_model_path())
        if seed is not None:
            m = m.perturbed(np.random.default_rng(seed), 1.0)
        pl, h = Plant(m), load_model(default_model_path()).hover_thrust
    else:
        qp = QuadXParams() if seed is None else QuadXParams().perturbed(np.random.default_rng(seed), 1.0)
        pl, h = QuadXPlant(qp), QuadXParams().hover_thrust
    pl.set_hover(10.0)
    return pl, h


def fly(pl, ctrl, T, ref_of_t, excite_of_t, seed=1, wind=(0.0, 0.0, 0.0)):
    dt = pl.params.dt_s
    vs = pl.vehicle_state()
    hold = HoldPoint.at(vs)
    st = ctrl.initial_state(vs, hold)
    rng = random.Random(seed)
    rec = {k: [] for k in ("t", "u", "v", "w", "yaw", "tilt", "x", "y", "z")}
    for k in range(round(T / dt)):
        t = k * dt
        truth = pl.vehicle_state()
        st, out = ctrl.step(st, measure(truth, rng, NoiseParams()), ref_of_t(t), Injection(), dt,
                            hold, excite_of_t(t))
        assert out.finite, out.fault
        c = out.command
        pl.step_rates(c.roll_rate_rad_s, c.pitch_rate_rad_s, c.yaw_rate_rad_s, c.thrust, wind)
        u, v, w = truth.body_velocity
        for key, val in (("t", t), ("u", u), ("v", v), ("w", w), ("yaw", truth.yaw_rad),
                         ("tilt", truth.tilt_rad), ("x", truth.x_m - hold.x_m),
                         ("y", truth.y_m - hold.y_m), ("z", truth.z_m - hold.z_m)):
            rec[key].append(val)
    return {k: np.array(v) for k, v in rec.items()}


@pytest.mark.parametrize("vehicle", ["antx", "sih"])
@pytest.mark.parametrize("seed", [None, 1, 2])
def test_hover_holds(vehicle, seed):
    # GIVEN hover with noisy telemetry (and 1-sigma mismatch for seeds), 1.5 m/s wind
    pl, h = make(vehicle, seed)
    c = BaselineController(ControllerConfig(), h)
    rec = fly(pl, c, 15.0, lambda t: Reference(), lambda t: False, seed=seed or 0,
              wind=(1.5, 0.0, 0.0))
    late = rec["t"] > 10.0
    # THEN it stays near the hold point (the integrator carries the wind), level
    assert np.abs(rec["x"]).max() < 0.8 and np.abs(rec["z"]).max() < 0.2
    # (PX4's MPC_XY_VEL_I_ACC 0.4 on the SIH quad's 1/s drag: a 6.7 s mode, s^2 + 2.8 s + 0.4)
    assert np.abs(rec["x"][late]).max() < 0.2 and np.abs(rec["y"][late]).max() < 0.05
    assert np.degrees(rec["tilt"]).max() < 10.0


@pytest.mark.parametrize("vehicle", ["antx", "sih"])
@pytest.mark.parametrize("axis", ["u", "v", "w", "yaw"])
@pytest.mark.parametrize("seed", [None, 1])
def test_doublets_settle(vehicle, axis, seed):
    # GIVEN a doublet with 8 s halves (PX4's velocity loop has no feedforward: the integrator
    # closes the last part on a draggy vehicle), position feedback off during it
    pl, h = make(vehicle, seed)
    c = BaselineController(ControllerConfig(), h)
    amp = math.radians(30.0) if axis == "yaw" else 0.5
    key = {"u": "u_m_s", "v": "v_m_s", "w": "w_m_s", "yaw": "yaw_offset_rad"}[axis]

    def d(t):
        return amp if 2.0 <= t < 10.0 else (-amp if 10.0 <= t < 18.0 else 0.0)

    rec = fly(pl, c, 26.0, lambda t: Reference(**{key: d(t)}), lambda t: 2.0 <= t < 22.0,
              seed=seed or 0)
    t, y = rec["t"], rec[axis]
    # THEN each level is reached within 12 % of the step by the end of its half, overshoot < 35 % (yaw on the
    # SIH quad's slow yaw-rate loop overshoots as PX4's own MC_YAW_P does), level at the end
    for a, level, size in ((9.5, amp, amp), (17.5, -amp, 2 * amp), (25.5, 0.0, amp)):
        m = (t >= a) & (t < a + 0.5)
        assert np.abs(y[m].mean() - level) < 0.12 * size, (a, y[m].mean())
    assert y.max() < 1.35 * amp and y.min() > -1.35 * amp
    assert np.degrees(rec["tilt"][t > 24.0]).max() < 2.0


def test_limits_shared_with_the_ndi_apply():
    cfg = replace(ControllerConfig(), limits=replace(ControllerLimits(), max_tilt_deg=10.0,
                                                      max_rate_deg_s=50.0))
    c = BaselineController(cfg, H)
    out = first(c, hover(vx_m_s=-3.0), Reference(u_m_s=2.0))
    assert out.status.pitch_cmd_rad == pytest.approx(-math.radians(10.0), rel=1e-9)
    out = first(c, hover(pitch_rad=0.5), Reference())
    assert abs(out.command.pitch_rate_rad_s) == pytest.approx(math.radians(50.0), rel=1e-12)
