"""Lockstep is deterministic: two runs with the same seed give byte-identical telemetry.

With model mismatch, steady wind, turbulence, a gust and 3 % packet loss both ways: every random
draw is seeded and taken in simulated-time order. (Byte corruption is left out: a garbled length
byte can make the client's stream parser swallow the next datagram, which the emulator cannot
know, so such a run may wait for its lockstep time-out.)"""

from e2e import free_udp_port
from mav_client import LockstepClient, MavClient, command_long
from pymavlink.dialects.v20 import common as M

from antx_offboard.emulator import EmulatorConfig, EmulatorThread

HOVER = 9.80665 / 23.748


def _fly(seed: int) -> list[bytes]:
    """A scripted flight clocked by vehicle time; returns every autopilot message received."""
    cl = MavClient(name=f"seed{seed}")
    cfg = EmulatorConfig(lockstep=True, offboard_port=cl.port, gcs_port=free_udp_port(), bind_offboard_port=0, bind_gcs_port=0,
                         seed=seed, mismatch_sigmas=1.0, wind="2@90,turb=0.3",
                         faults=("gust:4.0:3:1.0:180", "loss:3"))
    # the controller is ready before the emulator sends its t = 0 frame; the client learns the
    # emulator's address from that first datagram
    ctl = LockstepClient(cl)
    ctl.at(0.0, command_long(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 4000))
    ctl.at(1.2, command_long(M.MAV_CMD_DO_SET_MODE, 1, 6, 0))
    ctl.at(1.3, command_long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))

    def policy(c):
        c.thrust = min(0.7, max(0.0, HOVER + 0.1 * (c.z + 2.0) + 0.15 * c.vz)) if c.t > 1.3 else 0.0
        c.rates = (0.2 if 3.0 < c.t < 3.5 else 0.0, 0.0, 0.0)
        return c.setpoint()

    ctl.policy = policy
    emu = EmulatorThread(cfg).start()
    try:
        ctl.wait_sim(6.0, timeout=60)
        ctl.streaming = False
        stats = emu.stats()
    finally:
        emu.stop()
        cl.close()
    assert stats["lockstep"]["timeouts"] == 0, "the controller fell behind: not a lockstep run"
    return [bytes(m.get_msgbuf()) for m in cl.messages()
            if m.get_srcComponent() == 1 and m.get_type() != "SYSTEM_TIME" and _sim_ms(m) <= 6000]


def _sim_ms(m) -> int:
    t = getattr(m, "time_boot_ms", None)
    return t if t is not None else getattr(m, "time_usec", 0) // 1000


def test_same_seed_same_telemetry_different_seed_differs():
    a = _fly(11)
    b = _fly(11)
    assert len(a) > 3000
    # compare up to the shorter run's end (both stop at ~6 s sim; the tail may differ by a frame)
    n = min(len(a), len(b)) - 50
    assert a[:n] == b[:n]
    c = _fly(12)
    assert a[:n] != c[:n]
