"""Bit-exact regression of the control tick for the per-tick performance work (issue 15).

tests/data/tick_bits.npz was recorded by ``python -m tests.test_tick_perf_bits --write`` from
main's code before any of the issue-15 work on control/, safety/, supervisor/, experiments/ (at
1a3a929), with one change of behaviour: the guard's band-pass coefficients from
``safety.guard.bandpass_design`` (closed form, within 1-2 ulp of the scipy.signal design that
1a3a929 used, tests/test_guard.py), so that the tick's other changes are pinned bit for bit. It holds frozen inputs and, per tick, a SHA-256 of every output bit (floats through
``struct.pack('<d')``, everything else through ``repr``). It is the code's own output on
purpose: the performance work must not change one bit of what the tick computes, so this test
pins behaviour across it, it does not say the numbers are right (the other control, safety and
supervisor tests do that against independent references). Regenerate only for an intended
change of behaviour, and say so in the commit.

Two parts:

* ``step``: ``Controller.step`` (and ``BaselineController.step``) on the inputs of
  tests/data/control_golden.npz (its cases: limits clipped, dt jittered and clamped, yaw across
  +-pi, a non-finite tick), plus the closed-loop u/yaw doublet flight of bench/bench_control.py
  for both output stages: per tick the new state, the command, the status, ``finite`` and
  ``fault``; per case also the bumpless transfer of test_control_golden.
* ``chain``: the daemon's pure tick (runtime/daemon.py ``Daemon._tick`` without its I/O):
  ``SafetyInput``, ``Supervisor.step`` (interlocks, latch, sequencer), the law the decision
  names (takeover bumpless as the daemon does it), ``guard_sample``, ``Supervisor.observe``
  (with the hold law after a trip), on vehicle states recorded flying shortened experiments
  closed loop on the sim Plant: an output sweep in both stages, a reference doublet, a soft
  abort with a second soft event in HOLD, and a loss-of-control trip. Per tick every field
  of the decision (events included), of the law's output and state, of the guard sample and
  of the observe decision, and the guard's peaks.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import math
import random
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from antx_offboard.config import Config, ControllerConfig
from antx_offboard.control import (
    BaselineController,
    Controller,
    HoldPoint,
    Injection,
    RatesCommand,
    Reference,
)
from antx_offboard.experiments import Sequencer
from antx_offboard.files import load_experiment, load_model
from antx_offboard.paths import default_model_path
from antx_offboard.safety import SafetyInput, apply_overrides
from antx_offboard.sim import NoiseParams, Plant, measure
from antx_offboard.state import VehicleState
from antx_offboard.supervisor import Inputs, Law, PolicyConfig, Supervisor, guard_sample
from antx_offboard.vocab import Px4Mode

DATA = Path(__file__).parent / "data" / "tick_bits.npz"
_VEHICLE_FIELDS = tuple(f.name for f in dataclasses.fields(VehicleState))
BENCH_TICKS = 2000


# --------------------------------------------------------------------------- bits


def _bits(obj, out: list[bytes]) -> None:
    """Every bit of ``obj``: floats as IEEE doubles, records field by field, the rest by repr."""
    if obj is None or isinstance(obj, (bool, str, enum.Enum)):
        out.append(f"{type(obj).__name__}:{obj!r};".encode())
    elif isinstance(obj, float):
        out.append(b"f" + struct.pack("<d", obj))
    elif isinstance(obj, int):
        out.append(f"i:{obj!r};".encode())
    elif isinstance(obj, (tuple, list)):
        out.append(f"{type(obj).__name__}[{len(obj)}".encode())
        for x in obj:
            _bits(x, out)
        out.append(b"]")
    elif isinstance(obj, dict):
        out.append(f"dict[{len(obj)}".encode())
        for k, v in obj.items():    # insertion order is part of the record
            _bits(k, out)
            _bits(v, out)
        out.append(b"]")
    elif dataclasses.is_dataclass(obj):
        out.append(f"{type(obj).__name__}(".encode())
        for f in dataclasses.fields(obj):
            out.append(f.name.encode() + b"=")
            _bits(getattr(obj, f.name), out)
        out.append(b")")
    else:
        raise TypeError(f"no bits for {type(obj).__name__}")


def digest(*objs) -> bytes:
    parts: list[bytes] = []
    for o in objs:
        _bits(o, parts)
    return hashlib.sha256(b"".join(parts)).digest()[:16]


def _vehicle(row) -> VehicleState:
    return VehicleState(*(float(x) for x in row))


def _vrow(vs: VehicleState) -> list[float]:
    return [getattr(vs, n) for n in _VEHICLE_FIELDS]


# --------------------------------------------------------------------------- step


def _golden_module():
    from tests import test_control_golden as g
    return g


def step_case_digests(case: str, rec: dict[str, np.ndarray]) -> np.ndarray:
    """Per tick digest of the law of test_control_golden's ``case`` fed its recorded inputs."""
    g = _golden_module()
    law = g._law(case)
    h = rec[f"{case}/hold"]
    hold, dt = HoldPoint(*(float(x) for x in h[:4])), float(h[4])
    st = law.initial_state(_vehicle(rec[f"{case}/initial_vehicle"]), hold)
    rows = [digest(st)]
    for k, row in enumerate(rec[f"{case}/vehicle"]):
        st, out = g._replay_tick(law, st, _vehicle(row), k, dt, hold)
        rows.append(digest(st, out.command, out.status, out.finite, out.fault))
    if isinstance(law, Controller):
        vs = _vehicle(rec[f"{case}/transfer_vehicle"])
        base = BaselineController(ControllerConfig(), law.hover_thrust)
        thold = HoldPoint(vs.x_m + 0.3, vs.y_m - 0.2, vs.z_m + 0.1, vs.yaw_rad - 0.1)
        bst = base.initial_state(vs, thold)
        for _ in range(5):
            bst, bout = base.step(bst, vs, g._ref(100), Injection(), 0.004, thold, False)
        for ex in (False, True):
            t_st = law.initial_state_from(vs, thold, bout.command, g._ref(100), excite=ex)
            rows.append(digest(t_st, law.reset_integrators(t_st)))
    return np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(-1, 16)


def _bench_ref(k: int, dt: float) -> tuple[Reference, bool]:
    """bench/bench_control.py ``_record``'s reference and excite flag at tick ``k``."""
    t = k * dt
    a = 0.5 if 1.0 <= t < 4.0 else (-0.5 if 4.0 <= t < 7.0 else 0.0)
    return Reference(u_m_s=a, yaw_offset_rad=math.radians(30.0) * a * 2.0), 1.0 <= t < 7.0


def bench_flight(stage: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """bench_control's closed-loop doublet flight: (hold + initial vehicle, vehicles, dt)."""
    model = load_model(default_model_path())
    pl = Plant(model)
    pl.set_hover(10.0)
    c = Controller(ControllerConfig(), model, model.hover_thrust, output=stage)
    vs = pl.vehicle_state()
    hold = HoldPoint.at(vs)
    st = c.initial_state(vs, hold)
    rng = random.Random(1)
    dt = pl.params.dt_s
    rows = []
    for k in range(BENCH_TICKS):
        ref, excite = _bench_ref(k, dt)
        vs = measure(pl.vehicle_state(), rng, NoiseParams())
        rows.append(_vrow(vs))
        st, out = c.step(st, vs, ref, Injection(), dt, hold, excite)
        cmd = out.command
        if stage == "torque":
            pl.step_torque(cmd.roll, cmd.pitch, cmd.yaw, cmd.thrust)
        else:
            pl.step_rates(cmd.roll_rate_rad_s, cmd.pitch_rate_rad_s, cmd.yaw_rate_rad_s, cmd.thrust)
    head = [hold.x_m, hold.y_m, hold.z_m, hold.yaw_rad, dt]
    return np.array(head), np.array(rows), np.array(rows[0])


def bench_digests(stage: str, head: np.ndarray, vehicles: np.ndarray) -> np.ndarray:
    model = load_model(default_model_path())
    c = Controller(ControllerConfig(), model, model.hover_thrust, output=stage)
    hold, dt = HoldPoint(*(float(x) for x in head[:4])), float(head[4])
    vss = [_vehicle(r) for r in vehicles]
    st = c.initial_state(vss[0], hold)
    rows = [digest(st)]
    for k, vs in enumerate(vss):
        ref, excite = _bench_ref(k, dt)
        st, out = c.step(st, vs, ref, Injection(), dt, hold, excite)
        rows.append(digest(st, out.command, out.status, out.finite, out.fault))
    return np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(-1, 16)


# --------------------------------------------------------------------------- chain


def _experiment(name: str):
    exp = load_experiment(name)
    if name == "long_sweep":   # 1 s settle, a 4 s sweep 0.5-15 Hz, 1 s recover
        sig = dataclasses.replace(exp.signal, duration_s=4.0, fade_in_s=1.0, fade_out_s=0.5)
        return dataclasses.replace(exp, signal=sig, settle_s=1.0, recover_s=1.0)
    if name == "doublet_u":    # 0.5 s settle, 1 s each way, 1 s recover
        sig = dataclasses.replace(exp.signal, pulse_s=1.0)
        return dataclasses.replace(exp, signal=sig, settle_s=0.5, recover_s=1.0)
    raise ValueError(name)


#: case -> (experiment, output stage, ticks, settle override [s] or None)
CHAIN_CASES = {
    "sweep-rates": ("long_sweep", "rates", 1560, None),
    "sweep-torque": ("long_sweep", "torque", 1560, None),
    "doublet-rates": ("doublet_u", "rates", 960, None),
    "soft-abort-rates": ("long_sweep", "rates", 1150, None),
    "guard-trip-rates": ("long_sweep", "rates", 560, 3.0),
}


def _perturb(case: str, k: int, vs: VehicleState, dt: float) -> VehicleState:
    """What the chain sees of the measured state (the recorded inputs are after this)."""
    if case == "soft-abort-rates" and 500 <= k < 505:
        return dataclasses.replace(vs, roll_rad=vs.roll_rad + 0.42)   # tilt > 20 deg: soft
    if case == "soft-abort-rates" and 1000 <= k < 1004:
        return dataclasses.replace(vs, vx_m_s=vs.vx_m_s + 2.5)        # speed > 2 m/s: soft
    if case == "guard-trip-rates" and 300 <= k < 450:
        w = 2.0 * math.pi * 3.0
        t = (k - 300) * dt
        return dataclasses.replace(vs, roll_rad=vs.roll_rad + 0.15 * math.sin(w * t),
                                   p_rad_s=vs.p_rad_s + 0.15 * w * math.cos(w * t))
    return vs


class Chain:
    """The daemon's tick without I/O (runtime/daemon.py ``Daemon._tick``, ``_takeover``)."""

    def __init__(self, case: str) -> None:
        name, stage, _, settle = CHAIN_CASES[case]
        cfg = Config()
        model = load_model(default_model_path())
        exp = _experiment(name)
        if settle is not None:
            exp = dataclasses.replace(exp, settle_s=settle)
        self.laws = {
            Law.NDI: Controller(cfg.controller, model, model.hover_thrust, output=stage),
            Law.BASELINE: BaselineController(cfg.controller, model.hover_thrust),
        }
        self.dt = 1.0 / cfg.controller.rate_hz
        self.sup = Supervisor(
            PolicyConfig(law="ndi", hold_s=max(exp.recover_s, 3.0),
                         reference_experiment=exp.injection == "reference"),
            Sequencer(exp, stage), apply_overrides(cfg.safety, exp.limits), cfg.guard,
            cfg.controller.rate_hz, base_limits=cfg.safety)
        self.sup.set_hold(HoldPoint(0.0, 0.0, -10.0, 0.0))
        self.limits = cfg.controller.limits
        self.state = None
        self.last_cmd = None
        self.finite = True
        self.offboard = int(Px4Mode.OFFBOARD)

    def _takeover(self, law, vs, hold):
        ctl = self.laws[law]
        last = self.last_cmd
        if law == Law.NDI and isinstance(last, RatesCommand):
            return ctl.initial_state_from(vs, hold, last)
        return ctl.initial_state(vs, hold, thrust=last.thrust if last is not None else None)

    def tick(self, i: int, vs: VehicleState) -> tuple[object, bytes]:
        """The command sent (None: nothing) and the digest of everything the tick computed."""
        now = 10.0 + i * self.dt
        o = self.offboard
        rec: list = []
        d = self.sup.step(now, Inputs(
            SafetyInput(now, vs, 0.0, 0.0, 0.0, 0.0, 0.0, None, True, o, None, o, True), self.finite))
        rec.append(d)
        cmd = None
        if d.law is not None and d.law is not Law.IDLE:
            law = self.laws[d.law]
            if d.takeover:
                self.state = self._takeover(d.law, vs, d.hold)
            self.state, out = law.step(self.state, vs, d.ref, d.inj, self.dt, d.hold, d.excite)
            rec += [self.state, out]
            if not out.finite:
                self.finite = False
                rec.append(self.sup.step(now, Inputs(
                    SafetyInput(now, vs, 0.0, 0.0, 0.0, 0.0, 0.0, None, True, o, None, o, True),
                    finite=False)))
            else:
                sample = guard_sample(now, vs, out, self.limits)
                trip = self.sup.observe(now, sample)
                rec += [sample, trip]
                if trip is not None and trip.law is not None:
                    law = self.laws[trip.law]
                    self.state = self._takeover(trip.law, vs, trip.hold)
                    self.state, out = law.step(self.state, vs, trip.ref, trip.inj, self.dt,
                                               trip.hold, False)
                    rec += [self.state, out]
                if trip is None or trip.law is not None:
                    cmd = out.command
                    self.last_cmd = cmd
        if d.handback or d.stop:
            self.sup.released()
        rec += [self.sup.guard.peaks, self.sup.phase, self.sup.law, self.sup.outcome]
        return cmd, digest(*rec)


def chain_flight(case: str) -> tuple[np.ndarray, list[str]]:
    """Fly ``case`` closed loop on the sim Plant: the vehicle states the chain saw, and the
    kinds of the supervisor's events."""
    _, stage, n, _ = CHAIN_CASES[case]
    ch = Chain(case)
    pl = Plant(load_model(default_model_path()))
    pl.set_hover(10.0)
    rng = random.Random(3)
    rows = []
    sent = None     # nothing sent: the vehicle flies on with the last setpoint (a test plant)
    for i in range(n):
        vs = _perturb(case, i, measure(pl.vehicle_state(), rng, NoiseParams()), ch.dt)
        rows.append(_vrow(vs))
        cmd, _ = ch.tick(i, vs)
        sent = cmd if cmd is not None else sent
        if sent is None:
            raise RuntimeError(f"{case}: nothing sent at tick {i}")
        if isinstance(sent, RatesCommand):
            pl.step_rates(sent.roll_rate_rad_s, sent.pitch_rate_rad_s, sent.yaw_rate_rad_s, sent.thrust)
        else:
            pl.step_torque(sent.roll, sent.pitch, sent.yaw, sent.thrust)
    return np.array(rows), [e.kind for e in ch.sup.events]


def chain_digests(case: str, vehicles: np.ndarray) -> np.ndarray:
    ch = Chain(case)
    rows = [ch.tick(i, _vehicle(r))[1] for i, r in enumerate(vehicles)]
    return np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(-1, 16)


# --------------------------------------------------------------------------- tests


@pytest.fixture(scope="module")
def bits():
    with np.load(DATA) as z:
        return {k: z[k] for k in z.files}


def _first_difference(now: np.ndarray, rec: np.ndarray) -> str:
    if now.shape != rec.shape:
        return f"shape {now.shape} vs recorded {rec.shape}"
    bad = np.nonzero(np.any(now != rec, axis=1))[0]
    return f"{len(bad)} rows differ, first at row {bad[0]}" if len(bad) else ""


@pytest.mark.parametrize("case", _golden_module().CASES)
def test_step_bits_on_the_control_golden_inputs(bits, case):
    g = _golden_module()
    with np.load(g.DATA) as z:
        rec = {k: z[k] for k in z.files if k.startswith(case + "/")}
    diff = _first_difference(step_case_digests(case, rec), bits[f"step/{case}"])
    assert not diff, f"{case}: {diff}"


@pytest.mark.parametrize("stage", ["rates", "torque"])
def test_step_bits_on_the_bench_doublet_flight(bits, stage):
    now = bench_digests(stage, bits[f"bench/{stage}/head"], bits[f"bench/{stage}/vehicle"])
    diff = _first_difference(now, bits[f"bench/{stage}/digest"])
    assert not diff, f"bench {stage}: {diff}"


@pytest.mark.parametrize("case", list(CHAIN_CASES))
def test_tick_chain_bits(bits, case):
    now = chain_digests(case, bits[f"chain/{case}/vehicle"])
    diff = _first_difference(now, bits[f"chain/{case}/digest"])
    assert not diff, f"chain {case}: {diff}"


def test_the_chain_flights_exercise_the_policy(bits):
    """The recording is worth something only if the branches were taken."""
    kinds = {case: set(str(bits[f"chain/{case}/events"]).split(",")) for case in CHAIN_CASES}
    assert {"takeover", "flight_over"} <= kinds["sweep-rates"]
    assert {"takeover", "flight_over"} <= kinds["sweep-torque"]
    assert {"takeover", "flight_over"} <= kinds["doublet-rates"]
    assert {"tilt_soft", "hold", "speed_soft", "escalate"} <= kinds["soft-abort-rates"]
    assert "loss_of_control" in kinds["guard-trip-rates"]


def test_digest_sees_one_bit() -> None:
    a = Reference(0.1, 0.0, 0.0, 0.0)
    b = Reference(math.nextafter(0.1, 1.0), 0.0, 0.0, 0.0)
    assert digest(a) != digest(b)
    assert digest(0.0) != digest(-0.0)
    assert digest(1.0) != digest(1)


# --------------------------------------------------------------------------- reference tick
# Controller._step writes the stages of control/stages.py out in place; this is the tick as it
# was before (main at 1a3a929), composed of the stage calls, with the records built by their
# constructors. Controller.step must equal it bit for bit, whatever stages.py holds.

from antx_offboard.control.law import clamp_dt, inputs_finite  # noqa: E402
from antx_offboard.control.stages import (  # noqa: E402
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
from antx_offboard.control.types import (  # noqa: E402
    ControllerState,
    ControllerStatus,
    ControlOutput,
    TorqueCommand,
)
from antx_offboard.geometry import wrap_pi  # noqa: E402


def reference_step(
    self: Controller,
    st: ControllerState,
    veh: VehicleState,
    ref: Reference,
    inj: Injection,
    dt: float,
    hold: HoldPoint,
    excite: bool,
) -> tuple[ControllerState, ControlOutput]:
    """main's ``Controller._step`` at 1a3a929: the stage functions of control/stages.py called in
    order (kept here as the reference the written-out tick must equal, bit for bit)."""
    phi, th, psi = veh.roll_rad, veh.pitch_rad, veh.yaw_rad
    p, q, r = veh.p_rad_s, veh.q_rad_s, veh.r_rad_s
    if not inputs_finite(veh, ref, inj, hold, dt):
        return st, self._bad_input(st, veh, ref, inj, dt, hold)
    dt, dt_clamped = clamp_dt(dt)
    velocity_decay = math.exp(-dt / self._tau)
    n_att = 1 + int(self._att_wn * dt / 0.25)
    n_yaw = 1 + int(self._yaw_wn * dt / 0.25)

    # ---- kinematics: body velocity R^T v_ned, Euler rates from body rates
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(th), math.cos(th)
    spsi, cpsi = math.sin(psi), math.cos(psi)
    cth_floored = cos_floor(cth)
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
    yaw_ref = wrap_pi(hold.yaw_rad + ref.yaw_offset_rad)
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
        cmd = TorqueCommand(out_roll, out_pitch, out_yaw, thrust)
        if not hold_roll:
            i_roll += e_roll * dt
        if not hold_pitch:
            i_pitch += e_pitch * dt
        if not hold_yaw:
            i_yaw_rate += e_r * dt
    else:
        cmd = RatesCommand(out_roll, out_pitch, out_yaw, thrust)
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
    new = ControllerState(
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
        wrap_pi(yaw_f_next),  # yaw_f_rad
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
    return new, ControlOutput(cmd, status)


def _reference_law_step(law, st, veh, ref, inj, dt, hold, excite):
    try:
        return reference_step(law, st, veh, ref, inj, dt, hold, excite)
    except Exception as exc:  # noqa: BLE001 - ControlLaw.step's contract
        return st, law._fault(st, f"controller exception: {type(exc).__name__}: {exc}")


@pytest.mark.parametrize("case", [c for c in _golden_module().CASES if c != "antx-baseline"])
def test_step_equals_the_tick_composed_of_the_stage_functions(case):
    """On test_control_golden's inputs (every branch: clips, dt clamp and sub-steps, a non-finite
    tick), state fed back from the reference so that each tick is compared from the same state."""
    g = _golden_module()
    with np.load(g.DATA) as z:
        rec = {k: z[k] for k in z.files if k.startswith(case + "/")}
    law = g._law(case)
    h = rec[f"{case}/hold"]
    hold, dt = HoldPoint(*(float(x) for x in h[:4])), float(h[4])
    st = law.initial_state(_vehicle(rec[f"{case}/initial_vehicle"]), hold)
    for k, row in enumerate(rec[f"{case}/vehicle"]):
        vs = _vehicle(row)
        args = (vs, g._ref(k), g._inj(k), g._dt(k, dt), hold, 100 <= k < 250)
        st_now, out_now = law.step(st, *args)
        st_ref, out_ref = _reference_law_step(law, st, *args)
        assert digest(st_now, out_now) == digest(st_ref, out_ref), f"{case}: tick {k} differs"
        st = st_ref


def _write() -> None:
    g = _golden_module()
    out: dict[str, np.ndarray] = {}
    with np.load(g.DATA) as z:
        rec = {k: z[k] for k in z.files}
    for case in g.CASES:
        out[f"step/{case}"] = step_case_digests(case, rec)
    for stage in ("rates", "torque"):
        head, vehicles, _ = bench_flight(stage)
        out[f"bench/{stage}/head"] = head
        out[f"bench/{stage}/vehicle"] = vehicles
        out[f"bench/{stage}/digest"] = bench_digests(stage, head, vehicles)
    for case in CHAIN_CASES:
        vehicles, kinds = chain_flight(case)
        out[f"chain/{case}/vehicle"] = vehicles
        out[f"chain/{case}/digest"] = chain_digests(case, vehicles)
        out[f"chain/{case}/events"] = np.array(",".join(kinds))
        print(case, kinds)
    DATA.parent.mkdir(exist_ok=True)
    np.savez_compressed(DATA, **out)
    print(f"wrote {DATA} ({DATA.stat().st_size} bytes)")


if __name__ == "__main__":
    if "--write" in sys.argv:
        _write()
