"""NDI controller in closed loop: linear stability, doublets on the sim Plant, mismatch, windup.

Independent references computed here: open-loop poles of the thesis A matrices (numpy), the
roots of the Table 5 error polynomials (numpy.roots), a continuous-time linear closed loop built
in this file from the thesis matrices and the control law, the first-order filtered doublet
(closed form) and its response through the attitude-filter model (scipy.signal.lsim).
The plant is antx_offboard.sim.Plant in process (RK4, 30 ms actuator lag, PX4-like rate loop).
The rates stage here is ``rates_stage: ideal`` (the pinned numbers are that stage's); the
default inversion stage is tested in tests/test_rates_inversion.py.
"""

import math
import random
from dataclasses import fields, replace

import numpy as np
import pytest
from scipy import signal

from antx_offboard.config import ControllerConfig, ControllerLimits
from antx_offboard.control import Controller, ControllerState, HoldPoint, Injection, Reference
from antx_offboard.files import load_model
from antx_offboard.paths import default_model_path
from antx_offboard.sim import NoiseParams, Plant, PlantParams, measure

G = 9.80665
STAGES = ("torque", "rates")
TAU, WN, ZETA = 0.35, 12.0, 1.0  # configs/default.yaml filters


@pytest.fixture(scope="module")
def model():
    return load_model(default_model_path())


# --------------------------------------------------------------------------- helpers


def fly(
    model,
    stage,
    T,
    ref_of_t,
    excite_of_t,
    *,
    plant_model=None,
    cfg=None,
    noise_seed=None,
    params=None,
    rates_stage="ideal",
):
    """Closed loop on the Plant from trimmed hover at 10 m; returns per-tick arrays."""
    params = params or PlantParams()
    dt = params.dt_s
    pl = Plant(plant_model or model, params)
    pl.set_hover(10.0)
    c = Controller(
        cfg or ControllerConfig(), model, model.hover_thrust, output=stage, rates_stage=rates_stage
    )
    vs = pl.vehicle_state()
    hold = HoldPoint.at(vs)
    st = c.initial_state(vs, hold)
    rng = random.Random(noise_seed) if noise_seed is not None else None
    rec: dict[str, list] = {
        k: []
        for k in (
            "t",
            "u",
            "v",
            "w",
            "yaw",
            "tilt",
            "x",
            "y",
            "z",
            "u_f",
            "v_f",
            "w_f",
            "u_ref",
            "v_ref",
            "i_u",
            "i_w",
            "sat_tilt",
            "sat_thrust",
            "thrust",
        )
    }
    for k in range(round(T / dt)):
        t = k * dt
        truth = pl.vehicle_state()
        meas = measure(truth, rng, NoiseParams()) if rng is not None else truth
        st, out = c.step(st, meas, ref_of_t(t), Injection(), dt, hold, excite_of_t(t))
        assert out.finite, out.fault
        cmd = out.command
        if stage == "torque":
            pl.step_torque(cmd.roll, cmd.pitch, cmd.yaw, cmd.thrust)
        else:
            pl.step_rates(cmd.roll_rate_rad_s, cmd.pitch_rate_rad_s, cmd.yaw_rate_rad_s, cmd.thrust)
        u, v, w = truth.body_velocity
        s = out.status
        for key, val in (
            ("t", t),
            ("u", u),
            ("v", v),
            ("w", w),
            ("yaw", truth.yaw_rad),
            ("tilt", truth.tilt_rad),
            ("x", truth.x_m),
            ("y", truth.y_m),
            ("z", truth.z_m - hold.z_m),
            ("u_f", s.u_f_m_s),
            ("v_f", s.v_f_m_s),
            ("w_f", s.w_f_m_s),
            ("u_ref", s.u_ref_m_s),
            ("v_ref", s.v_ref_m_s),
            ("i_u", st.i_u),
            ("i_w", st.i_w),
            ("sat_tilt", s.sat_tilt_pitch),
            ("sat_thrust", s.sat_thrust),
            ("thrust", cmd.thrust),
        ):
            rec[key].append(val)
    return {k: np.array(v) for k, v in rec.items()}


def doublet(amp, t0, pulse=3.0):
    return lambda t: (
        amp if t0 <= t < t0 + pulse else (-amp if t0 + pulse <= t < t0 + 2 * pulse else 0.0)
    )


def filtered_doublet(t, amp, t0, tau, pulse=3.0):
    """Exact first-order filter response (filter at rest) of the doublet, closed form."""

    def step(t1):
        return np.where(t >= t1, 1.0 - np.exp(-(t - t1) / tau), 0.0)

    return amp * (step(t0) - 2.0 * step(t0 + pulse) + step(t0 + 2 * pulse))


def segment_metrics(t, y, amp, t0, pulse=3.0, tail=4.0):
    """Overshoot [fraction of each step], steady-state error [m/s or rad] (mean of the last 0.5 s
    of each segment minus its level) and 10-90 % rise time of the first step."""
    segs = [
        (t0, t0 + pulse, amp, amp),
        (t0 + pulse, t0 + 2 * pulse, -amp, 2 * amp),
        (t0 + 2 * pulse, t0 + 2 * pulse + tail, 0.0, amp),
    ]
    over, sse = [], []
    for a, b, level, size in segs:
        m = (t >= a) & (t < b)
        rising = level > np.mean(y[(t >= a - 0.5) & (t < a)])
        peak = y[m].max() - level if rising else level - y[m].min()
        over.append(max(0.0, peak) / size)
        sse.append(abs(y[m & (t >= b - 0.5)].mean() - level))
    m = (t >= t0) & (t < t0 + pulse)
    tt, yy = t[m] - t0, y[m]
    rise = tt[np.argmax(yy >= 0.9 * amp)] - tt[np.argmax(yy >= 0.1 * amp)]
    return max(over), max(sse), rise


# --------------------------------------------------------------------------- linear analysis


def thesis_A(mv):
    A_lon = np.array([[mv["X_u"], mv["X_q"], -G], [mv["M_u"], mv["M_q"], 0.0], [0.0, 1.0, 0.0]])
    A_lat = np.array([[mv["Y_v"], mv["Y_p"], G], [mv["L_v"], mv["L_p"], 0.0], [0.0, 1.0, 0.0]])
    return A_lon, A_lat


def test_open_loop_longitudinal_and_lateral_models_are_unstable(model):
    A_lon, A_lat = thesis_A(model.values())
    assert np.linalg.eigvals(A_lon).real.max() > 1.0  # M_u > 0 with -g theta: unstable
    assert np.linalg.eigvals(A_lat).real.max() > 1.0


def design_closed_loop(
    mv,
    kpos=0.4,
    tau=TAU,
    wn=WN,
    zeta=ZETA,
    wy=4.0,
    zy=1.0,
    kpsi=2.5,
    att=(136.0, 200.0, 20.0),
    vel=(1.8, 1.0),
    yr=(45.0, 625.0),
):
    """The ideal (continuous, instant actuators) linear closed loop at hover, written out here
    from the thesis models and the control law of section 4: 31 states (lon 11, lat 11, yaw 5,
    vertical 4). The u/v error is against the attitude-filter model of the filtered command."""
    kp, ki, kd = att
    kv, kiv = vel
    kr, kir = yr
    A_lon, A_lat = thesis_A(mv)
    B_lon = np.array([mv["X_d"], mv["M_d"], 0.0])
    B_lat = np.array([mv["Y_d"], mv["L_d"], 0.0])

    def horizontal(s, A, B, sgn, Xa, Xb, Ma, Mb, Md):
        u, q, th, x, uf, ur, urd, iu, thf, thfd, ith = s
        ufd = (kpos * -x - uf) / tau
        urdd = wn**2 * (uf - ur) - 2 * zeta * wn * urd
        nu = ufd + kv * (ur - u) + kiv * iu
        thc = sgn * (nu - Xa * u - Xb * q) / G  # linearised inversion of -g th / +g phi
        thfdd = wn**2 * (thc - thf) - 2 * zeta * wn * thfd
        nut = thfdd + kd * (thfd - q) + kp * (thf - th) + ki * ith
        d = (nut - Ma * u - Mb * q) / Md
        xd = A @ np.array([u, q, th]) + B * d
        return [*xd, u, ufd, urd, urdd, ur - u, thfd, thfdd, thf - th]

    def f(s):
        lon = horizontal(
            s[0:11], A_lon, B_lon, -1.0, mv["X_u"], mv["X_q"], mv["M_u"], mv["M_q"], mv["M_d"]
        )
        lat = horizontal(
            s[11:22], A_lat, B_lat, 1.0, mv["Y_v"], mv["Y_p"], mv["L_v"], mv["L_p"], mv["L_d"]
        )
        r, psi, pf, pfd, ir = s[22:27]
        pfdd = wy**2 * -pf - 2 * zy * wy * pfd
        rc = pfd + kpsi * (pf - psi)
        nur = pfdd + kpsi * (pfd - r) + kr * (rc - r) + kir * ir
        d = (nur - mv["N_r"] * r) / mv["N_d"]
        yaw = [mv["N_r"] * r + mv["N_d"] * d, r, pfd, pfdd, rc - r]
        w, z, wf, iw = s[27:31]
        wfd = (kpos * -z - wf) / tau
        nuw = wfd + kv * (wf - w) + kiv * iw
        dv = (nuw - mv["Z_w"] * w) / mv["Z_d"]
        vert = [mv["Z_w"] * w + mv["Z_d"] * dv, w, wfd, wf - w]
        return np.array(lon + lat + yaw + vert)

    return np.column_stack([f(e) for e in np.eye(31)])


PLANT_STATES = (
    "x",
    "y",
    "z",
    "u",
    "v",
    "w",
    "p",
    "q",
    "r",
    "a_roll",
    "a_pitch",
    "a_yaw",
    "a_thrust",
)


def closed_loop_jacobian(model, stage, params):
    """Jacobian of one tick (controller step then Plant step) at trimmed hover, by central
    differences over plant states, Euler angles, the PX4 rate-loop memory (rates stage) and the
    controller state. The hold point is the trim point (position hold on)."""
    unused = {"ticks", "last_thrust", "z_yaw"} | (
        {"z_roll", "z_pitch"} if stage == "torque" else {"i_yaw_rate"}
    )
    cs_names = [f.name for f in fields(ControllerState) if f.name not in unused]
    ctrl = Controller(
        ControllerConfig(), model, model.hover_thrust, output=stage, rates_stage="ideal"
    )
    hold = HoldPoint(0.0, 0.0, -10.0, 0.0)
    n_rl = 6 if stage == "rates" else 0

    def F(xv):
        pl = Plant(model, params)
        pl.set_hover(10.0)
        s = pl.state
        for i, k in enumerate(PLANT_STATES):
            setattr(s, k, getattr(s, k) + xv[i])
        pl.set_attitude(xv[13], xv[14], xv[15])
        j = 16
        if n_rl:
            pl.rate_loop.integral = list(xv[16:19])
            pl.rate_loop._prev_rate = tuple(xv[19:22])  # the D term's memory (sim internals)
            j = 22
        cs = ControllerState(
            **{k: xv[j + i] for i, k in enumerate(cs_names)}, last_thrust=model.hover_thrust
        )
        cs2, out = ctrl.step(cs, pl.vehicle_state(), Reference(), Injection(), params.dt_s, hold)
        c = out.command
        if stage == "torque":
            pl.step_torque(c.roll, c.pitch, c.yaw, c.thrust)
        else:
            pl.step_rates(c.roll_rate_rad_s, c.pitch_rate_rad_s, c.yaw_rate_rad_s, c.thrust)
        ps = pl.state
        y = [getattr(ps, k) for k in PLANT_STATES]
        y[2] += 10.0
        y[12] -= model.hover_thrust
        y += list(pl.euler())
        if n_rl:
            y += list(pl.rate_loop.integral) + list(pl.rate_loop._prev_rate)
        return np.array(y + [getattr(cs2, k) for k in cs_names])

    n = 16 + n_rl + len(cs_names)
    eps = 1e-6
    return np.column_stack([(F(e * eps) - F(-e * eps)) / (2 * eps) for e in np.eye(n)])


def s_plane(J, dt):
    z = np.linalg.eigvals(J)
    z = z[np.abs(z) > 1e-9]  # instant actuators / D-term memory: exact zeros (no dynamics)
    return np.log(z.astype(complex)) / dt


@pytest.mark.parametrize("stage", STAGES)
def test_linearised_closed_loop_on_the_plant_is_stable(model, stage):
    # GIVEN the Plant with its 30 ms actuator lag (and the PX4-like rate loop for rates) at 250 Hz
    params = PlantParams()
    J = closed_loop_jacobian(model, stage, params)
    z = np.linalg.eigvals(J)
    s = s_plane(J, params.dt_s)
    print(
        f"\n{stage}: max |z| = {np.abs(z).max():.6f}; s-plane poles:\n"
        f"{np.round(np.sort_complex(s), 2)}"
    )
    # THEN every discrete pole is inside the unit circle: all modes decay (slowest ~ -0.48 1/s)
    assert np.abs(z).max() < 0.999
    assert s.real.max() < -0.3


def test_linearised_closed_loop_matches_the_design_model(model):
    # GIVEN instant actuators and a fast tick, the code's closed loop approaches the ideal one
    dt = 1.0 / 2000.0
    J = closed_loop_jacobian(model, "torque", PlantParams(dt_s=dt, actuator_tau_s=1e-9))
    s_code = s_plane(J, dt)
    s_design = np.linalg.eigvals(design_closed_loop(model.values()))
    assert len(s_code) == len(s_design) == 31
    assert s_design.real.max() < 0
    # the design model holds the Table 5 error polynomials' roots
    designed = np.concatenate(
        [
            np.roots([1, 20, 136, 200]),
            np.roots([1, 20, 136, 200]),
            np.roots([1, 45, 625]),
            np.roots([1, 1.8, 1]),
        ]
    )
    for lam in designed:
        assert np.min(np.abs(s_design - lam)) < 1e-6 * abs(lam)
        assert np.min(np.abs(s_code - lam)) < 0.015 * abs(lam)
    # and every design pole is found in the code's linearisation (the critically damped filter
    # double poles split by O(sqrt(dt)) in any discretisation: 5 %)
    for lam in s_design:
        assert np.min(np.abs(s_code - lam)) < 0.05 * abs(lam)


# --------------------------------------------------------------------------- doublets


SETTLE, EXCITE, RECOVER = 3.0, 10.0, 6.0  # doublet 6 s then 4 s of zero reference inside EXCITE
AXIS_KEY = {"u": "u_m_s", "v": "v_m_s", "w": "w_m_s"}


@pytest.mark.parametrize("stage", STAGES)
@pytest.mark.parametrize("axis", ["u", "v", "w"])
def test_velocity_doublet_tracks_the_filtered_command(model, stage, axis):
    # GIVEN hover hold for 3 s, then a 0.5 m/s doublet (3 s each way) with position feedback
    # off, then 6 s of recovery with the position hold on; telemetry with sensor noise
    d = doublet(0.5, SETTLE)
    T = SETTLE + EXCITE + RECOVER
    rec = fly(
        model,
        stage,
        T,
        lambda t: Reference(**{AXIS_KEY[axis]: d(t)}),
        lambda t: SETTLE <= t < SETTLE + EXCITE,
        noise_seed=7,
    )
    t, y = rec["t"], rec[axis]
    # THEN the controller's filter is the first-order filter of the command (during the
    # excitation; outside it the position hold adds its own small commands)
    u_f = filtered_doublet(t, 0.5, SETTLE, TAU)
    exc = (t >= SETTLE) & (t < SETTLE + EXCITE)
    assert np.abs(rec[f"{axis}_f"] - u_f)[exc].max() < 2e-3
    # AND the velocity follows it (u, v: through the attitude-filter model of the inner loop)
    if axis in ("u", "v"):
        F = signal.lti([WN**2], [1.0, 2 * ZETA * WN, WN**2])
        _, y_ref, _ = signal.lsim(F, u_f, t)
        track = np.abs(y - y_ref).max()
        assert track < 0.05
    else:
        track = np.abs(y - u_f).max()
        assert track < 0.08  # the 30 ms actuator lag on thrust
    over, sse, rise = segment_metrics(t, y, 0.5, SETTLE)
    print(
        f"\n{stage} {axis}: overshoot {over * 100:.1f} %, ss error {sse:.4f} m/s, "
        f"rise {rise:.2f} s, max tracking error {track:.3f} m/s"
    )
    assert over < 0.10
    assert sse < 0.02
    # AND after recovery it is back at the hold point, still
    end = t >= T - 0.5
    assert np.abs(rec["x"][end]).max() < 0.15 and np.abs(rec["y"][end]).max() < 0.15
    assert np.abs(rec["z"][end]).max() < 0.15
    assert np.abs(rec[axis][end]).max() < 0.05


@pytest.mark.parametrize("stage", STAGES)
def test_yaw_doublet_settles(model, stage):
    # GIVEN a 30 deg yaw-angle doublet (3 s each way) on the trim yaw, with sensor noise
    d = doublet(math.radians(30.0), SETTLE)
    T = SETTLE + EXCITE + RECOVER
    rec = fly(
        model,
        stage,
        T,
        lambda t: Reference(yaw_offset_rad=d(t)),
        lambda t: SETTLE <= t < SETTLE + EXCITE,
        noise_seed=11,
    )
    t, yaw = rec["t"], np.degrees(rec["yaw"])
    over, sse, rise = segment_metrics(t, yaw, 30.0, SETTLE)
    print(
        f"\n{stage} yaw: overshoot {over * 100:.1f} %, error at segment ends {sse:.2f} deg, "
        f"rise {rise:.2f} s"
    )
    # THEN it reaches each level within 2 deg by the end of each half, overshoot < 10 %,
    # and after the recover time it is within 2 deg of the trim yaw
    assert sse < 2.0 and over < 0.10
    assert np.abs(yaw[t >= T - 1.0]).max() < 2.0


@pytest.mark.parametrize("stage", STAGES)
@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_model_mismatch_one_sigma_stays_stable_and_tracks(model, stage, seed):
    # GIVEN a plant drawn from the identified parameter sigmas (controller keeps the nominal
    # model), sensor noise, and u, v, w and 30 deg yaw doublets one after another
    plant_model = model.perturbed(np.random.default_rng(seed), 1.0)
    starts = {"u": 3.0, "v": 12.0, "w": 21.0, "yaw": 30.0}
    ds = {k: doublet(math.radians(30.0) if k == "yaw" else 0.5, t0) for k, t0 in starts.items()}
    T = 42.0

    def ref(t):
        return Reference(ds["u"](t), ds["v"](t), ds["w"](t), ds["yaw"](t))

    rec = fly(
        model, stage, T, ref, lambda t: 3.0 <= t < 39.0, plant_model=plant_model, noise_seed=seed
    )
    t = rec["t"]
    # THEN bounded: tilt, velocities, position, thrust never run away
    assert np.degrees(rec["tilt"]).max() < 20.0
    assert np.abs(rec["thrust"] - model.hover_thrust).max() < 0.2
    for k in ("u", "v", "w"):
        window = (t >= starts[k] - 1.0) & (t < starts[k] + 9.0)
        over, sse, _ = segment_metrics(t[window], rec[k][window], 0.5, starts[k], tail=3.0)
        assert over < 0.15 and sse < 0.03, (k, over, sse)
    window = t >= starts["yaw"] - 1.0
    _, sse, _ = segment_metrics(
        t[window], np.degrees(rec["yaw"][window]), 30.0, starts["yaw"], tail=3.0
    )
    assert sse < 3.0
    # AND it ends still, back near the hold point
    end = t >= T - 0.5
    assert np.abs(rec["u"][end]).max() < 0.1 and np.abs(rec["w"][end]).max() < 0.1
    assert np.hypot(rec["x"][-1], rec["y"][-1]) < 1.0 and abs(rec["z"][-1]) < 0.3


# --------------------------------------------------------------------------- anti-windup


@pytest.mark.parametrize("stage", STAGES)
def test_thrust_saturation_freezes_the_w_integrator_and_recovers(model, stage):
    # GIVEN thrust_max 0.43 (hover 0.413): a 1.5 m/s climb command cannot be met
    cfg = replace(ControllerConfig(), limits=replace(ControllerLimits(), thrust_max=0.43))
    rec = fly(
        model,
        stage,
        12.0,
        lambda t: Reference(w_m_s=-1.5 if t < 5.0 else 0.0),
        lambda t: True,
        cfg=cfg,
    )
    t, w, iw = rec["t"], rec["w"], rec["i_w"]
    sat = rec["sat_thrust"] & (t < 5.0)
    # THEN the thrust sits at the limit, the climb rate at Z_d dT / -Z_w, the integrator frozen
    assert sat[(t > 0.05) & (t < 5.0)].all()
    assert rec["thrust"][sat].max() == 0.43
    # w' = Z_w w + Z_d (T_max - T_hover) from rest: w = w_inf (1 - exp(Z_w t))
    w_inf = (-23.748 * (0.43 - model.hover_thrust)) / 0.615141
    win = (t > 1.0) & (t < 5.0)
    assert w[win] == pytest.approx(w_inf * (1.0 - np.exp(-0.615141 * t[win])), rel=0.03)
    assert np.ptp(iw[sat]) == 0.0
    # AND after the command returns to 0 the vehicle stops without overshoot (no wound-up I)
    after = t >= 5.0
    assert w[after].max() < 0.03
    assert abs(w[-1]) < 0.01


@pytest.mark.parametrize("stage", STAGES)
def test_tilt_saturation_freezes_the_u_integrator_and_recovers(model, stage):
    # GIVEN max_tilt 3 deg and a 1.5 m/s forward command: the acceleration is tilt-limited
    cfg = replace(ControllerConfig(), limits=replace(ControllerLimits(), max_tilt_deg=3.0))
    rec = fly(
        model,
        stage,
        16.0,
        lambda t: Reference(u_m_s=1.5 if t < 6.0 else 0.0),
        lambda t: True,
        cfg=cfg,
    )
    t, u, iu = rec["t"], rec["u"], rec["i_u"]
    sat = rec["sat_tilt"]
    # THEN the tilt stays at the limit while saturated and the integrator does not move
    assert np.degrees(rec["tilt"]).max() < 3.2
    assert sat[(t > 0.2) & (t < 2.5)].all()
    assert np.ptp(iu[sat & (t < 6.0)]) == 0.0
    # AND the response recovers: u reaches 1.5, then stops with little overshoot
    assert u[(t > 5.5) & (t < 6.0)].mean() == pytest.approx(1.5, abs=0.03)
    assert u[t >= 6.0].min() > -0.1 * 1.5
    assert abs(u[-1]) < 0.02
