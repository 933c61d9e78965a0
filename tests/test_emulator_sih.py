"""The emulator's second vehicle, sih_quadx (PX4 SIH quadrotor), next to the antx vehicle.

In process (EmulatorCore, no sockets) for parameters, commands and stream rates, counted by the
vehicle's own time stamps; one lockstep flight over UDP with a pymavlink controller.
Expected numbers: PX4 defaults and airframe 10040 (MPC_THR_HOVER 0.5, CA_ROTOR*), SIH physics
by hand (hover command m g / (4 T_MAX)), the stream caps measured on SIH SITL.
"""

import math

import pytest
from mav_client import emulator_rig
from pymavlink.dialects.v20 import common as M

from antx_offboard.cli import main
from antx_offboard.emulator import EmulatorConfig, build_core
from antx_offboard.errors import UsageError
from antx_offboard.link import messages as LM
from antx_offboard.link.codec import Codec
from antx_offboard.vocab import Px4Mode

G = 9.80665
SIH_HOVER = 1.0 * G / (4 * 5.0)              # 0.4903
ACCEPTED, DENIED, FAILED = 0, 2, 4
OFFBOARD = 6 << 16
ADDR = ("127.0.0.1", 45454)


def _send(core, msg, link="offboard"):
    mav = M.MAVLink(None, 255, 190)
    core.receive(link, msg.pack(mav), ADDR)


def _parse(core):
    p = M.MAVLink(None, 0, 0)
    p.robust_parsing = True
    out = []
    for link, data, _addr, _solo in core.drain():
        for m in p.parse_buffer(data) or []:
            out.append((link, m))
    return out


def _command(core, cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    _send(core, M.MAVLink_command_long_message(1, 1, cmd, 0, *p))
    acks = [m for _, m in _parse(core) if m.get_type() == "COMMAND_ACK" and m.command == cmd]
    assert len(acks) == 1
    return acks[0].result


def _interval(core, msg_id, hz):
    return _command(core, M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)


# --------------------------------------------------------------------------- parameters

def test_sih_parameters_are_pxs_and_airframe_10040s():
    ps = build_core(EmulatorConfig(vehicle="sih_quadx")).vehicle.params
    assert ps["MPC_THR_HOVER"] == 0.5 and ps["SYS_AUTOSTART"] == 10040
    assert (ps["MC_ROLLRATE_P"], ps["MC_ROLLRATE_I"], ps["MC_ROLLRATE_D"], ps["MC_ROLLRATE_K"]) == (0.15, 0.2, 0.003, 1.0)
    assert (ps["MC_YAWRATE_P"], ps["MC_YAWRATE_I"]) == (0.2, 0.1)
    sih = {k: ps[k] for k in ("SIH_MASS", "SIH_IXX", "SIH_IYY", "SIH_IZZ", "SIH_T_MAX", "SIH_Q_MAX",
                              "SIH_L_ROLL", "SIH_L_PITCH", "SIH_T_TAU", "SIH_KDV", "SIH_KDW")}
    assert sih == {"SIH_MASS": 1.0, "SIH_IXX": 0.025, "SIH_IYY": 0.025, "SIH_IZZ": 0.03, "SIH_T_MAX": 5.0,
                   "SIH_Q_MAX": 0.1, "SIH_L_ROLL": 0.2, "SIH_L_PITCH": 0.2, "SIH_T_TAU": 0.05,
                   "SIH_KDV": 1.0, "SIH_KDW": 0.025}


@pytest.mark.parametrize("vehicle", ["antx", "sih_quadx"])
def test_both_vehicles_serve_the_quad_x_rotor_geometry(vehicle):
    ps = build_core(EmulatorConfig(vehicle=vehicle)).vehicle.params
    assert ps["CA_ROTOR_COUNT"] == 4 and ps.get("CA_ROTOR_COUNT").type == 6      # INT32
    geo = [(ps[f"CA_ROTOR{i}_PX"], ps[f"CA_ROTOR{i}_PY"], ps[f"CA_ROTOR{i}_KM"]) for i in range(4)]
    assert geo == [(1, 1, 0.05), (-1, -1, 0.05), (1, -1, -0.05), (-1, 1, -0.05)]


def test_hover_thrust_physics_and_mpc_thr_hover_agree():
    v = build_core(EmulatorConfig(vehicle="sih_quadx")).vehicle
    assert v.plant.hover_thrust == pytest.approx(SIH_HOVER)
    assert abs(v.params["MPC_THR_HOVER"] - v.plant.hover_thrust) < 0.01


def test_model_with_sih_is_a_one_line_error(capsys):
    with pytest.raises(UsageError, match="--model sets the antx vehicle's truth; sih_quadx is physics"):
        build_core(EmulatorConfig(vehicle="sih_quadx", model_path="configs/models/antx.yaml"))
    assert main(["emulate", "--vehicle", "sih_quadx", "--model", "configs/models/antx.yaml"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["antx-offboard: error: --model sets the antx vehicle's truth; sih_quadx is physics"]


def test_mismatch_on_sih_is_seeded_and_hidden_from_the_parameters():
    a = build_core(EmulatorConfig(vehicle="sih_quadx", mismatch_sigmas=2.0, seed=5)).vehicle
    b = build_core(EmulatorConfig(vehicle="sih_quadx", mismatch_sigmas=2.0, seed=5)).vehicle
    nominal = build_core(EmulatorConfig(vehicle="sih_quadx")).vehicle
    assert a.plant.qparams == b.plant.qparams != nominal.plant.qparams
    assert a.params["SIH_MASS"] == 1.0


# --------------------------------------------------------------------------- commands, setpoints

def test_actuator_control_target_interval_refused_on_sih_unchanged_on_antx():
    assert _interval(build_core(EmulatorConfig(vehicle="sih_quadx")), 140, 100) == FAILED
    assert _interval(build_core(EmulatorConfig()), 140, 100) == DENIED        # as before


def _actuator_target(t_us=1000):
    return M.MAVLink_set_actuator_control_target_message(t_us, 0, 1, 1, [0.0, 0.0, 0.0, 0.5, 0, 0, 0, 0])


def test_set_actuator_control_target_ignored_on_sih_accepted_on_antx():
    sih = build_core(EmulatorConfig(vehicle="sih_quadx"))
    sih.step()
    _send(sih, _actuator_target())
    st = sih.links["offboard"].stats
    assert (st.setpoints, st.setpoints_rejected, sih.vehicle.sp) == (0, 1, None)
    antx = build_core(EmulatorConfig())
    antx.step()
    _send(antx, _actuator_target())
    assert antx.links["offboard"].stats.setpoints == 1 and antx.vehicle.sp.kind == "torque"


# --------------------------------------------------------------------------- streams

def _rates(core, wanted, seconds=2.0):
    """Rate [Hz] of each stream on the offboard link from the vehicle's time stamps."""
    stamps: dict[str, list[float]] = {n: [] for n in wanted}
    for _ in range(int(seconds * 250)):
        core.step()
        for link, m in _parse(core):
            name = m.get_type()
            if link == "offboard" and name in stamps:
                t = m.time_boot_ms * 1e-3 if hasattr(m, "time_boot_ms") else m.time_usec * 1e-6
                stamps[name].append(t)
    return {n: (len(ts) - 1) / (ts[-1] - ts[0]) for n, ts in stamps.items()}


def test_sih_stream_rates_when_250_hz_is_requested():
    core = build_core(EmulatorConfig(vehicle="sih_quadx"))
    for mid in (30, 32, 375, 36):        # ATTITUDE, LOCAL_POSITION_NED, ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW
        assert _interval(core, mid, 250) == ACCEPTED
    r = _rates(core, ("ATTITUDE", "LOCAL_POSITION_NED", "ACTUATOR_OUTPUT_STATUS", "SERVO_OUTPUT_RAW"))
    assert r["ATTITUDE"] == pytest.approx(230, abs=2)
    assert r["LOCAL_POSITION_NED"] == pytest.approx(130, abs=2)
    assert r["ACTUATOR_OUTPUT_STATUS"] == pytest.approx(250, abs=1)
    assert r["SERVO_OUTPUT_RAW"] == pytest.approx(250, abs=1)


def test_antx_streams_uncapped_and_with_actuator_outputs():
    core = build_core(EmulatorConfig())
    for mid in (30, 32, 375):
        assert _interval(core, mid, 250) == ACCEPTED
    r = _rates(core, ("ATTITUDE", "LOCAL_POSITION_NED", "ACTUATOR_OUTPUT_STATUS"), 1.0)
    assert r == pytest.approx({"ATTITUDE": 250, "LOCAL_POSITION_NED": 250, "ACTUATOR_OUTPUT_STATUS": 250}, abs=1)


def _actuator_outputs(codec, core):
    data = b"".join(d for link, d, _, _ in core.drain() if link == "offboard")
    return [m for m in codec.decode(data, 0) if isinstance(m, LM.ActuatorOutputs)]


@pytest.mark.parametrize("vehicle, hover", [("antx", G / 23.748), ("sih_quadx", SIH_HOVER)])
def test_actuator_output_status_carries_the_motor_commands(vehicle, hover):
    """Armed and hovering (forced state): four motor commands at the hover command, decoded by
    the link's own codec; 0 while disarmed."""
    core = build_core(EmulatorConfig(vehicle=vehicle, ekf_init_s=0.0))
    codec = Codec()
    _interval(core, 375, 50)
    core.step()
    out = _actuator_outputs(codec, core)
    assert out and out[-1].active == 4 and out[-1].outputs == (0.0, 0.0, 0.0, 0.0)
    v = core.vehicle
    v.plant.set_hover(5.0)
    v.truth = v.plant.vehicle_state()
    v.arm(forced=True)
    _send(core, M.MAVLink_set_attitude_target_message(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, hover))
    assert v.set_mode(Px4Mode.OFFBOARD) == ACCEPTED
    for _ in range(25):
        core.step()
    out = _actuator_outputs(codec, core)
    assert 0 <= v.t_us - out[-1].time_usec < 20000          # the vehicle's time of the 50 Hz sample
    assert out[-1].outputs == pytest.approx((hover,) * 4, abs=0.01)


# --------------------------------------------------------------------------- lockstep flight over UDP

def test_sih_lockstep_takeoff_and_hover_through_offboard_rates():
    # lockstep time-out 2 s: on a loaded machine a 0.3 s wait for the controller's answer can run
    # out, the emulator free-runs, the offboard stream goes stale and arming is refused
    with emulator_rig(vehicle="sih_quadx", wind="2@270", faults=("gust:2.5:3:0.5",),
                      lockstep_timeout_s=2.0) as (ctl, gcs, emu):
        off = ctl.client
        ctl.wait_sim(1.2)
        assert off.set_mode(6).result == ACCEPTED
        assert off.arm().result == ACCEPTED

        def climb(c):
            # P on height and vz around the physical hover command; level through zero body rates
            c.thrust = min(0.8, max(0.0, SIH_HOVER + 0.1 * (c.z + 2.0) + 0.15 * c.vz))
            c.rates = (-2.0 * c.p, -2.0 * c.q, 0.0)
            return c.setpoint()

        ctl.policy = climb
        ctl.wait_until(lambda c: c.z < -1.95 and abs(c.vz) < 0.05 and c.mode == OFFBOARD, 40, "climb")
        # hover 1 s of vehicle time: altitude held at the physical hover command (0.49)
        t0 = ctl.t
        since = off.mark()
        ctl.wait_sim(t0 + 1.0, timeout=30)
        att = off.messages("ATTITUDE", since)
        lpos = off.messages("LOCAL_POSITION_NED", since)
        assert max(abs(m.z + 2.0) for m in lpos) < 0.15
        assert max(max(abs(m.roll), abs(m.pitch)) for m in att) < math.radians(5)
        assert emu.vehicle()["mode"] == "OFFBOARD"
        # stream rates by the vehicle's time stamps while lockstepped (ATTITUDE default 100 Hz)
        assert off.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 4000).result == ACCEPTED
        assert off.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 375, 4000).result == ACCEPTED
        t1 = ctl.t + 0.1
        ctl.wait_sim(t1 + 1.0, timeout=30)
        att = [m.time_boot_ms for m in off.messages("ATTITUDE") if t1 <= m.time_boot_ms * 1e-3 <= t1 + 1.0]
        act = [m for m in off.messages("ACTUATOR_OUTPUT_STATUS") if t1 <= m.time_usec * 1e-6 <= t1 + 1.0]
        assert len(att) == pytest.approx(230, abs=3)        
        assert len(act) == pytest.approx(250, abs=2)
        assert all(abs(u - SIH_HOVER) < 0.1 for m in act for u in m.actuator[:4])


# --------------------------------------------------------------------------- determinism, faults

def _bytes_of_run(cfg, steps=400):
    core = build_core(cfg)
    _interval(core, 375, 250)
    v = core.vehicle
    v.plant.set_hover(5.0)
    v.truth = v.plant.vehicle_state()
    v.arm(forced=True)
    out = []
    for k in range(steps):
        _send(core, M.MAVLink_set_attitude_target_message(k, 1, 1, 128, [1, 0, 0, 0], 0.1, 0, 0, 0.5))
        if k == 1:
            v.set_mode(Px4Mode.OFFBOARD)
        core.step()
        out.extend(d for _, d, _, _ in core.drain())
    return b"".join(out), core


def test_sih_run_is_a_function_of_the_seed_with_turbulence_and_faults():
    cfg = EmulatorConfig(vehicle="sih_quadx", seed=4, wind="3@90,turb=0.5", mismatch_sigmas=1.0,
                         faults=("loss:10:all", "corrupt:5"), ekf_init_s=0.0)
    a, ca = _bytes_of_run(cfg)
    b, _ = _bytes_of_run(cfg)
    assert a == b
    st = ca.links["offboard"].stats
    assert st.rx_fault_dropped > 0 and st.tx_fault_dropped > 0       # the faults did act
    assert ca.vehicle.nav == Px4Mode.OFFBOARD and not ca.vehicle.landed
    c, _ = _bytes_of_run(EmulatorConfig(vehicle="sih_quadx", seed=5, wind="3@90,turb=0.5",
                                        mismatch_sigmas=1.0, faults=("loss:10:all", "corrupt:5"),
                                        ekf_init_s=0.0))
    assert c != a
