"""Benchmark: the emulator's real-time factor in lockstep with a rate-setpoint client attached.

The emulator runs as a child process (``python -m antx_offboard emulate --lockstep``) on free
ports; this process is the controller: for every ATTITUDE sample on the offboard link it answers
with one SET_ATTITUDE_TARGET (body rates damping the measured rates, thrust holding 2 m from
LOCAL_POSITION_NED; time_boot_ms = the sample's), i.e. the lockstep frame rate is the ATTITUDE
rate. After the estimator's start-up it arms and switches to OFFBOARD, so the timed part is a
flying vehicle (full physics, rate loop, all default streams on both links). Cases: physics 250 Hz with the controller at PX4's
default ATTITUDE rate (100 Hz) and at the physics rate, physics 1000 Hz likewise.
RTF = simulated seconds per wall second. Prints a table; ``run() -> dict``.

    python -m bench.bench_emulator [--sim-s 20] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time

from pymavlink.dialects.v20 import common as mavlink2

from antx_offboard.link.framing import iter_frames
from bench.emulator import BenchEmulator
from bench.procstats import cpu_s

CASES = ((250.0, 100.0), (250.0, 250.0), (1000.0, 100.0), (1000.0, 1000.0))


_WANTED = (mavlink2.MAVLINK_MSG_ID_ATTITUDE, mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED)


def _wanted(mav: mavlink2.MAVLink, data: bytes) -> list:
    """Decode only ATTITUDE and LOCAL_POSITION_NED of a datagram: a lean controller, so the
    benchmark measures the emulator."""
    out = []
    for f in iter_frames(data, check=False):
        if f.msgid in _WANTED:
            out.extend(mav.parse_buffer(data[f.offset:f.offset + f.length]) or [])
    return out


def run_case(rate_hz: float, ctrl_hz: float, sim_s: float = 20.0, timeout_s: float = 120.0) -> dict:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.settimeout(2.0)
    port = sock.getsockname()[1]
    result: dict = {}
    emulator = BenchEmulator(rate_hz, lockstep=True, client_port=port)
    try:
        emulator.start()
        emu = ("127.0.0.1", emulator.port)
        mav = mavlink2.MAVLink(None, 1, 191)
        mav.robust_parsing = True
        hover = 0.41
        # controller setup: ATTITUDE at the control rate (frame clock), then answer every frame
        interval_us = 1e6 / ctrl_hz
        msg = mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                    mavlink2.MAVLINK_MSG_ID_ATTITUDE, interval_us, 0, 0, 0, 0, 0)
        sock.sendto(msg.pack(mav), emu)
        frames = 0
        z = vz = 0.0
        engaged = False
        t_start = None
        t_sim0 = None
        t_sim = 0.0
        wall0 = time.monotonic()
        while True:
            if time.monotonic() - wall0 > timeout_s:
                raise TimeoutError("benchmark case timed out")
            data, _ = sock.recvfrom(65536)
            for m in _wanted(mav, data):
                mid = m.get_msgId()
                if mid == mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                    z, vz = m.z, m.vz
                if mid != mavlink2.MAVLINK_MSG_ID_ATTITUDE:
                    continue
                t_sim = m.time_boot_ms / 1000.0
                if not engaged and t_sim >= 1.5:
                    engaged = True
                    for c in (mavlink2.MAVLink_command_long_message(
                                  1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
                              mavlink2.MAVLink_command_long_message(
                                  1, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)):
                        sock.sendto(c.pack(mav), emu)
                        mav.seq = (mav.seq + 1) % 256
                if t_start is None and t_sim >= 2.0:       # skip start-up and take-off
                    t_start, t_sim0 = time.monotonic(), t_sim
                    cpu0, my0 = cpu_s(emulator.pid, tree=False), time.process_time()
                thrust = min(0.8, max(0.0, hover + 0.08 * (z + 2.0) + 0.1 * vz))
                sp = mavlink2.MAVLink_set_attitude_target_message(
                    m.time_boot_ms, 1, 1, 128, [1, 0, 0, 0], -0.5 * m.rollspeed, -0.5 * m.pitchspeed,
                    -0.5 * m.yawspeed, thrust)
                sock.sendto(sp.pack(mav), emu)
                mav.seq = (mav.seq + 1) % 256
                frames += 1
            if t_start is not None and t_sim - t_sim0 >= sim_s:
                break
        wall = time.monotonic() - t_start
        emu_cpu = cpu_s(emulator.pid, tree=False) - cpu0
        client_cpu = time.process_time() - my0
        if abs(z + 2.0) > 1.0:
            raise RuntimeError(f"benchmark vehicle not hovering at 2 m (z = {z:.2f})")
        result.update({"rate_hz": rate_hz, "ctrl_hz": ctrl_hz, "sim_s": t_sim - t_sim0, "wall_s": wall,
                "rtf": (t_sim - t_sim0) / wall, "frames_per_wall_s": frames / (time.monotonic() - wall0),
                       "emulator_cpu_s": emu_cpu, "client_cpu_s": client_cpu,
                       "rtf_emulator_cpu": (t_sim - t_sim0) / emu_cpu if emu_cpu > 0 else float("nan"),
                       "load_avg_1min": os.getloadavg()[0]})
        return result
    finally:
        emulator.stop()
        sock.close()
        for st in emulator.lines():
            if st.get("event") == "stats":
                result["lockstep_timeouts"] = st["lockstep"]["timeouts"]


def run(sim_s: float = 20.0, cases: tuple[tuple[float, float], ...] = CASES) -> dict:
    """Run every case; returns {"cases": [...], "target_rtf_250hz": 20}."""
    results = [run_case(r, c, sim_s) for r, c in cases]
    return {"cases": results, "target_rtf_250hz": 20.0, "cpu_count": os.cpu_count()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=20.0, help="simulated seconds per case")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    res = run(args.sim_s)
    print(f"{'physics Hz':>10} {'ctrl Hz':>8} {'sim s':>7} {'wall s':>7} {'RTF':>7} {'sim s/emu CPU s':>16}"
          f" {'load':>5}")
    for c in res["cases"]:
        print(f"{c['rate_hz']:>10.0f} {c['ctrl_hz']:>8.0f} {c['sim_s']:>7.1f} {c['wall_s']:>7.2f} {c['rtf']:>7.1f}"
              f" {c['rtf_emulator_cpu']:>16.1f} {c['load_avg_1min']:>5.1f}")
    print("RTF = simulated s per wall s, controller attached (lockstep: the two processes alternate);"
          " sim s/emu CPU s = the emulator's own cost; load = 1-min load average (2 CPUs)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
