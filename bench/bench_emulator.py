"""Benchmark: the emulator's real-time factor in lockstep with a rate-setpoint client attached.

The emulator runs as a child process (``python -m antx_offboard emulate --lockstep``) on free
ports; this process is the controller: for every ATTITUDE sample on the offboard link it answers
with one SET_ATTITUDE_TARGET (body rates damping the measured rates, thrust holding 2 m from
LOCAL_POSITION_NED; time_boot_ms = the sample's), i.e. the lockstep frame rate is the ATTITUDE
rate. After the estimator's start-up it arms and switches to OFFBOARD, so the timed part is a
flying vehicle (full physics, rate loop, all default streams on both links). Cases: physics 250 Hz with the controller at PX4's
default ATTITUDE rate (100 Hz) and at the physics rate, physics 1000 Hz likewise.
RTF = simulated seconds per wall second. Prints a table; ``run() -> dict``.

The controller is lean on purpose (struct decoding of the two payloads it reads, its setpoint
framed by ``link.framing.pack_v2``), so the figures are the emulator's. ``streams="daemon"``
sets the streams the way ``fly`` does (ATTITUDE, LOCAL_POSITION_NED and ACTUATOR_OUTPUT_STATUS
at the control rate, ATTITUDE_QUATERNION, HIGHRES_IMU, GLOBAL_POSITION_INT, ODOMETRY off);
``cpu`` pins both processes to that CPU (lockstep alternates them: on this VM a wake-up on the
other CPU costs tens of microseconds). CPU figures come from /proc/PID/schedstat (ns).

    python -m bench.bench_emulator [--sim-s 20] [--streams default|daemon] [--cpu N] [--json out.json]

``--stream-timing`` measures the real-time clock instead (``stream_timing``): the emulator in
real time at 500 and 250 Hz physics, ATTITUDE at the physics rate, each sample answered with a
SET_ATTITUDE_TARGET; the kernel receive times (SO_TIMESTAMPNS; on loopback the emulator's send
times) of the ATTITUDE datagrams give the interval error (p50/p99/max of |interval - period|),
the intervals >= 1.5 periods (a missed period), those < 0.25 period (two samples together) and
the emulator's CPU % of one core.

    python -m bench.bench_emulator --stream-timing [--sim-s 10]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import struct
import sys
import time

from pymavlink.dialects.v20 import common as mavlink2

from antx_offboard.link.framing import iter_frames, pack_v2
from bench.emulator import BenchEmulator

CASES = ((250.0, 100.0), (250.0, 250.0), (1000.0, 100.0), (1000.0, 1000.0))


_ATT, _LPN = mavlink2.MAVLINK_MSG_ID_ATTITUDE, mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
_SEVEN = struct.Struct("<Iffffff")           # ATTITUDE and LOCAL_POSITION_NED payloads
_SAT = mavlink2.MAVLink_set_attitude_target_message
_CMD = mavlink2.MAVLink_command_long_message
#: the streams ``fly`` sets (runtime/daemon.py _vehicle_setup): at the control rate, or off (-1)
DAEMON_STREAMS = (("ATTITUDE", 1), ("LOCAL_POSITION_NED", 1), ("ACTUATOR_OUTPUT_STATUS", 1),
                  ("ATTITUDE_QUATERNION", -1), ("HIGHRES_IMU", -1), ("GLOBAL_POSITION_INT", -1),
                  ("ODOMETRY", -1))


def _cpu_ns(pid: int) -> int:
    """CPU time [ns] a process has run (/proc/PID/schedstat; 0 if unreadable)."""
    try:
        with open(f"/proc/{pid}/schedstat") as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 0


def run_case(rate_hz: float, ctrl_hz: float, sim_s: float = 20.0, timeout_s: float = 120.0,
             streams: str = "default", cpu: int | None = None) -> dict:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.settimeout(2.0 if timeout_s <= 120.0 else 60.0)
    port = sock.getsockname()[1]
    result: dict = {}
    emulator = BenchEmulator(rate_hz, lockstep=True, client_port=port)
    affinity = os.sched_getaffinity(0)
    try:
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})       # the child inherits it
        emulator.start()
        emu = ("127.0.0.1", emulator.port)
        seq = 0

        def send(payload: bytes, msgid: int, extra: int) -> None:
            nonlocal seq
            sock.sendto(pack_v2(msgid, extra, payload, seq, 1, 191), emu)
            seq = (seq + 1) % 256

        def command(cmd: int, *p: float) -> None:
            args = (list(p) + [0.0] * 7)[:7]
            send(_CMD.unpacker.pack(*args, cmd, 1, 1, 0), _CMD.id, _CMD.crc_extra)

        # hover thrust of the vehicle (antx: the model's 0.41; PX4 SIH quad-X: m g / (4 T_MAX))
        hover = 0.49 if emulator.ready.get("vehicle") == "sih_quadx" else 0.41
        # controller setup: ATTITUDE at the control rate (frame clock), then answer every frame
        interval_us = 1e6 / ctrl_hz
        wanted = DAEMON_STREAMS if streams == "daemon" else (("ATTITUDE", 1),)
        for name, on in wanted:
            command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, getattr(mavlink2, f"MAVLINK_MSG_ID_{name}"),
                    interval_us if on > 0 else -1.0)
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
            att = None
            for f in iter_frames(data, check=False):
                if f.msgid == _ATT:
                    att = _SEVEN.unpack(f.payload.ljust(28, b"\0"))
                elif f.msgid == _LPN:
                    lpn = _SEVEN.unpack(f.payload.ljust(28, b"\0"))
                    z, vz = lpn[3], lpn[6]
            if att is None:
                continue
            t_ms = att[0]
            t_sim = t_ms / 1000.0
            if not engaged and t_sim >= 1.5:
                engaged = True
                command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6)
            if t_start is None and t_sim >= 2.0:       # skip start-up and take-off
                t_start, t_sim0 = time.monotonic(), t_sim
                cpu0, my0 = _cpu_ns(emulator.pid), time.process_time()
            thrust = min(0.8, max(0.0, hover + 0.08 * (z + 2.0) + 0.1 * vz))
            send(_SAT.unpacker.pack(t_ms, 1.0, 0.0, 0.0, 0.0, -0.5 * att[4], -0.5 * att[5], -0.5 * att[6],
                                    thrust, 1, 1, 128), _SAT.id, _SAT.crc_extra)
            frames += 1
            if t_start is not None and t_sim - t_sim0 >= sim_s:
                break
        wall = time.monotonic() - t_start
        emu_cpu = (_cpu_ns(emulator.pid) - cpu0) * 1e-9
        client_cpu = time.process_time() - my0
        if abs(z + 2.0) > 1.0:
            raise RuntimeError(f"benchmark vehicle not hovering at 2 m (z = {z:.2f})")
        flown = t_sim - t_sim0
        result.update({"rate_hz": rate_hz, "ctrl_hz": ctrl_hz, "streams": streams, "cpu": cpu,
                       "sim_s": flown, "wall_s": wall,
                       "rtf": flown / wall, "frames_per_wall_s": frames / (time.monotonic() - wall0),
                       "emulator_cpu_s": emu_cpu, "client_cpu_s": client_cpu,
                       "rtf_emulator_cpu": flown / emu_cpu if emu_cpu > 0 else float("nan"),
                       "emulator_cpu_us_per_step": emu_cpu / (flown * rate_hz) * 1e6,
                       "load_avg_1min": os.getloadavg()[0]})
        return result
    finally:
        emulator.stop()
        sock.close()
        os.sched_setaffinity(0, affinity)
        for st in emulator.lines():
            if st.get("event") == "stats":
                result["lockstep_timeouts"] = st["lockstep"]["timeouts"]


SO_TIMESTAMPNS = 35                  # linux/socket.h: kernel receive time stamps (ns)


def stream_timing(rate_hz: float, wall_s: float = 10.0) -> dict:
    """The real-time emulator's ATTITUDE stream timing at ``rate_hz`` over ``wall_s`` (module doc)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.settimeout(5.0)
    emulator = BenchEmulator(rate_hz, client_port=sock.getsockname()[1])
    times: list[int] = []
    seq = 0
    try:
        emulator.start()
        emu = ("127.0.0.1", emulator.port)

        def send(payload: bytes, msgid: int, extra: int) -> None:
            nonlocal seq
            sock.sendto(pack_v2(msgid, extra, payload, seq, 1, 191), emu)
            seq = (seq + 1) % 256

        send(_CMD.unpacker.pack(_ATT, 1e6 / rate_hz, 0, 0, 0, 0, 0, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 1, 1, 0),
             _CMD.id, _CMD.crc_extra)
        t_end = cpu0 = wall0 = None
        while True:
            data, anc, _, _ = sock.recvmsg(65536, 64)
            n_att, t_ms = 0, 0
            for f in iter_frames(data, check=False):
                if f.msgid == _ATT:
                    n_att += 1
                    t_ms = _SEVEN.unpack(f.payload.ljust(28, b"\0"))[0]
            if not n_att:
                continue
            now = time.monotonic()
            if t_end is None:
                if t_ms < 1500:                    # the interval is set, the start-up is over
                    continue
                cpu0, wall0, t_end = _cpu_ns(emulator.pid), now, now + wall_s
            ts = next(struct.unpack("qq", d[:16]) for _, typ, d in anc if typ == SO_TIMESTAMPNS)
            times.extend([ts[0] * 1_000_000_000 + ts[1]] * n_att)
            send(_SAT.unpacker.pack(t_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1, 1, 128), _SAT.id, _SAT.crc_extra)
            if now >= t_end:
                cpu_s = (_cpu_ns(emulator.pid) - cpu0) * 1e-9
                wall = now - wall0
                break
    finally:
        emulator.stop()
        sock.close()
    period = 1.0 / rate_hz
    iv = [(b - a) * 1e-9 for a, b in zip(times, times[1:])]
    err = sorted(abs(x - period) for x in iv)
    n = len(iv)
    return {"rate_hz": rate_hz, "intervals": n,
            "err_p50_ms": err[n // 2] * 1e3, "err_p99_ms": err[min(n - 1, int(0.99 * n))] * 1e3,
            "err_max_ms": err[-1] * 1e3,
            "missed_pct": 100.0 * sum(x >= 1.5 * period for x in iv) / n,
            "together_pct": 100.0 * sum(x < 0.25 * period for x in iv) / n,
            "emulator_cpu_pct": 100.0 * cpu_s / wall, "load_avg_1min": os.getloadavg()[0]}


def run(sim_s: float = 20.0, cases: tuple[tuple[float, float], ...] = CASES, streams: str = "default",
        cpu: int | None = None) -> dict:
    """Run every case; returns {"cases": [...], "target_rtf_250hz": 40}."""
    results = [run_case(r, c, sim_s, streams=streams, cpu=cpu) for r, c in cases]
    return {"cases": results, "target_rtf_250hz": 40.0, "cpu_count": os.cpu_count()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=20.0, help="simulated seconds per case")
    ap.add_argument("--streams", choices=("default", "daemon"), default="default",
                    help="ATTITUDE only at the control rate (default), or the streams fly sets")
    ap.add_argument("--cpu", type=int, default=None, help="pin the client and the emulator to this CPU")
    ap.add_argument("--case", action="append", default=None, metavar="PHYS_HZ,CTRL_HZ",
                    help="only this case (repeatable), e.g. 250,250")
    ap.add_argument("--stream-timing", action="store_true",
                    help="the real-time stream timing at 500 and 250 Hz instead (--sim-s = wall s each)")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    if args.stream_timing:
        rows = [stream_timing(r, args.sim_s) for r in (500.0, 250.0)]
        print(f"{'physics Hz':>10} {'intervals':>9} {'err p50 ms':>10} {'p99 ms':>7} {'max ms':>7}"
              f" {'>=1.5 T %':>9} {'<0.25 T %':>9} {'emu CPU %':>9} {'load':>5}")
        for r in rows:
            print(f"{r['rate_hz']:>10.0f} {r['intervals']:>9d} {r['err_p50_ms']:>10.3f} {r['err_p99_ms']:>7.3f}"
                  f" {r['err_max_ms']:>7.3f} {r['missed_pct']:>9.2f} {r['together_pct']:>9.2f}"
                  f" {r['emulator_cpu_pct']:>9.1f} {r['load_avg_1min']:>5.1f}")
        print("err = |interval - period| of the ATTITUDE datagrams (kernel receive times); T = period;"
              " emu CPU % of one core; load = 1-min load average (2 CPUs)")
        if args.json:
            with open(args.json, "w") as fh:
                json.dump({"stream_timing": rows}, fh, indent=2)
        return 0
    cases = CASES if not args.case else tuple(tuple(float(x) for x in c.split(",")) for c in args.case)
    res = run(args.sim_s, cases, args.streams, args.cpu)  # type: ignore[arg-type]
    print(f"{'physics Hz':>10} {'ctrl Hz':>8} {'sim s':>7} {'wall s':>7} {'RTF':>7} {'sim s/emu CPU s':>16}"
          f" {'emu us/step':>12} {'load':>5}")
    for c in res["cases"]:
        print(f"{c['rate_hz']:>10.0f} {c['ctrl_hz']:>8.0f} {c['sim_s']:>7.1f} {c['wall_s']:>7.2f} {c['rtf']:>7.1f}"
              f" {c['rtf_emulator_cpu']:>16.1f} {c['emulator_cpu_us_per_step']:>12.1f} {c['load_avg_1min']:>5.1f}")
    print("RTF = simulated s per wall s, controller attached (lockstep: the two processes alternate);"
          " sim s/emu CPU s = the emulator's own cost; load = 1-min load average (2 CPUs)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
