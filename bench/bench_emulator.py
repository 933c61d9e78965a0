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

``--in-process [SCENARIO]`` flies one of ``SCENARIOS`` in this process, no sockets
(``fly_in_process``: the flights tests/test_emulator_perf_golden.py hashes) and prints the
thread CPU time inside the core per physics step, best of ``--repeat``.
"""

from __future__ import annotations

import argparse
import json
import math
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


# --------------------------------------------------------------------------- in process

#: The in-process lockstep flights (``fly_in_process``): every datagram of each is hashed by
#: tests/test_emulator_perf_golden.py against the digests main gave before the emulator's
#: per-frame work was cut; ``--in-process`` times the core alone on the first.
SCENARIOS: dict[str, dict] = {
    # what ``run_case(250, 250)`` flies: calm, PX4's default streams, ATTITUDE at the physics
    # rate, rate setpoints only
    "bench": {"vehicle": "antx", "seed": 1, "mismatch_sigmas": 0.0, "wind": None, "faults": (),
              "sim_s": 12.0, "streams": "default", "rates_only": True},
    # PX4's default streams, ATTITUDE at the physics rate; mismatch, wind, turbulence, a gust,
    # 3 % loss both ways; rate setpoints, then attitude, position, velocity and torque ones
    "antx_default": {"vehicle": "antx", "seed": 3, "mismatch_sigmas": 1.0, "wind": "2@90,turb=0.3",
                     "faults": ("gust:4.0:3:1.0:180", "loss:3:all", "battery_sag:7.5:40"),
                     "sim_s": 16.0, "streams": "default"},
    # the streams ``fly`` sets (ATTITUDE, LOCAL_POSITION_NED, ACTUATOR_OUTPUT_STATUS at 250 Hz)
    "antx_daemon": {"vehicle": "antx", "seed": 5, "mismatch_sigmas": 0.5, "wind": "1@200",
                    "faults": (), "sim_s": 10.0, "streams": "daemon"},
    # SIH's quad: take-off and land by command (position control), then offboard rates
    "sih_modes": {"vehicle": "sih_quadx", "seed": 7, "mismatch_sigmas": 1.0, "wind": "1.5@30,turb=0.2",
                  "faults": ("mode_switch:9.0:POSCTL",), "sim_s": 14.0, "streams": "default", "modes": True},
    # delay and byte corruption (the delayed and solo frames)
    "antx_delay_corrupt": {"vehicle": "antx", "seed": 9, "mismatch_sigmas": 0.0, "wind": None,
                           "faults": ("delay:12", "corrupt:2:all", "drop:5.0:0.3"), "sim_s": 8.0,
                           "streams": "default"},
    # MAVLink 2 signing on both links (pymavlink packs and signs every message)
    "antx_signed": {"vehicle": "antx", "seed": 4, "mismatch_sigmas": 0.0, "wind": None, "faults": (),
                    "sim_s": 6.0, "streams": "default", "signed": True},
    # physics at 500 Hz, the daemon's streams (SIH caps ATTITUDE at 230 Hz: frames of 2-3 steps)
    "sih_500_daemon": {"vehicle": "sih_quadx", "seed": 2, "mismatch_sigmas": 0.5, "wind": "3@120,turb=0.5",
                       "faults": ("loss:1",), "sim_s": 5.0, "streams": "daemon", "rate_hz": 500.0},
}

_KEY = bytes(range(1, 33))
_EPOCH_US = 1_766_534_400_000_000          # 2025-12-24 00:00 UTC: SYSTEM_TIME, signing stamps
_OFF, _GCS = ("127.0.0.1", 14540), ("127.0.0.1", 14550)
_CLIENT = ("127.0.0.1", 14580)
_SPT = mavlink2.MAVLink_set_position_target_local_ned_message
_SACT = mavlink2.MAVLink_set_actuator_control_target_message


def fly_in_process(name: str, timed: bool = False, replay: list[list[bytes]] | None = None) -> dict:
    """One of ``SCENARIOS`` flown in lockstep in this process, no sockets: the core stepped up
    to each offboard ATTITUDE as the server's lockstep clock steps it (``_ls_step_frame``), its
    packets batched by ``server.datagrams``, and a scripted controller (sysid 1, compid 191)
    answering every ATTITUDE with a setpoint at the physics rate. The wall clock the core is
    given is synthetic (37 us per call), so everything is a function of the scenario.

    Returns ``digest`` (SHA-256 of every datagram: link, address, bytes; then the core's stats
    and the vehicle's snapshot as JSON), ``datagrams``, ``frames``, ``steps`` and, ``timed``,
    ``core_cpu_s``: the thread CPU time inside the core's calls (step, drain + datagrams,
    receive), the controller's own work excluded; ``inputs``: the controller's datagrams, per
    frame. ``replay``: such ``inputs`` are sent instead of the controller's (the same flight
    without the controller's work, for instruction counts of the core alone).
    """
    import hashlib
    import tempfile

    from antx_offboard.emulator.server import EmulatorConfig, build_core, datagrams

    sc = SCENARIOS[name]
    rate_hz = sc.get("rate_hz", 250.0)
    key_path = None
    if sc.get("signed"):
        fd, key_path = tempfile.mkstemp(prefix="antx-golden-", suffix=".key")
        os.write(fd, _KEY.hex().encode() + b"\n")
        os.close(fd)
        os.chmod(key_path, 0o600)
    try:
        cfg = EmulatorConfig(vehicle=sc["vehicle"], rate_hz=rate_hz, seed=sc["seed"],
                             mismatch_sigmas=sc["mismatch_sigmas"], wind=sc["wind"], faults=sc["faults"],
                             signing_key=key_path, require_signed=True)
        core = build_core(cfg, _OFF, _GCS, epoch_us=_EPOCH_US)
    finally:
        if key_path:
            os.unlink(key_path)
    mav = mavlink2.MAVLink(None, 1, 191)
    if sc.get("signed"):
        mav.signing.secret_key = _KEY
        mav.signing.link_id = 7
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = (_EPOCH_US - 1_420_070_400_000_000) // 10 + 1000
    h = hashlib.sha256()
    wall = [0]
    clock_ns = 0
    cpu = 0
    thread_ns = time.thread_time_ns
    n_dgrams = frames = 0
    hover = 0.49 if sc["vehicle"] == "sih_quadx" else 0.41
    z = vz = 0.0
    pending: list[bytes] = []

    def clock() -> int:
        wall[0] += 37_000
        return wall[0]

    def out(msg) -> None:
        pending.append(msg.pack(mav))

    def cmd(c: int, *p: float, target: tuple[int, int] = (1, 1)) -> None:
        out(_CMD(*target, c, 0, *(list(p) + [0.0] * 7)[:7]))

    def flush() -> list[bytes]:
        nonlocal cpu, n_dgrams
        c0 = thread_ns() if timed else 0
        dg = datagrams(core.drain())
        if timed:
            cpu += thread_ns() - c0
        offboard = []
        for link, data, addr in dg:
            h.update(f"{link} {addr[0]}:{addr[1]} {len(data)}\n".encode())
            h.update(data)
            if link == "offboard":
                offboard.append(data)
        n_dgrams += len(dg)
        return offboard

    # the script: (sim time [s], action), each done once, at the first ATTITUDE at or after it
    script = [(0.0, lambda: cmd(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, _ATT, 1e6 / rate_hz))]
    if sc["streams"] == "daemon":
        for sname, on in DAEMON_STREAMS:
            script.append((0.0, lambda sname=sname, on=on: cmd(
                mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, getattr(mavlink2, f"MAVLINK_MSG_ID_{sname}"),
                1e6 / rate_hz if on > 0 else -1.0)))
    script += [
        (0.3, lambda: cmd(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)),          # refused: no estimate
        (0.5, lambda: out(mavlink2.MAVLink_param_request_read_message(1, 1, b"MPC_XY_P", -1))),
        (0.6, lambda: out(mavlink2.MAVLink_ping_message(600000, 3, 0, 0))),
        (0.7, lambda: out(mavlink2.MAVLink_timesync_message(0, 700000))),
        (0.8, lambda: cmd(mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL, _LPN)),
        (0.9, lambda: cmd(mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)),
        (1.0, lambda: cmd(mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_HOME_POSITION)),
    ]
    if sc.get("modes"):
        script += [(1.3, lambda: cmd(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)),
                   (1.4, lambda: cmd(mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, float("nan"))),
                   (5.5, lambda: cmd(mavlink2.MAV_CMD_NAV_LAND)),
                   (8.5, lambda: cmd(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)),
                   (8.6, lambda: cmd(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6)),
                   (11.0, lambda: cmd(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6)),
                   (12.0, lambda: cmd(mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH))]
    else:
        script += [(1.2, lambda: cmd(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6)),
                   (1.3, lambda: cmd(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1))]
    script += [(1.6, lambda: out(mavlink2.MAVLink_param_set_message(1, 1, b"MC_ROLLRATE_P", 0.16,
                                                                     mavlink2.MAV_PARAM_TYPE_REAL32)))]
    script.sort(key=lambda e: e[0])
    step_i = 0
    t_sim = 0.0

    def _answer(offboard: list[bytes]) -> list[bytes]:
        """The controller: its datagrams for the frame's telemetry (none without an ATTITUDE)."""
        nonlocal z, vz, t_sim, step_i
        att = None
        for data in offboard:
            for f in iter_frames(data):
                if not f.ok:
                    continue
                if f.msgid == _ATT:
                    att = _SEVEN.unpack(f.payload.ljust(28, b"\0"))
                elif f.msgid == _LPN:
                    lpn = _SEVEN.unpack(f.payload.ljust(28, b"\0"))
                    z, vz = lpn[3], lpn[6]
        pending.clear()
        if att is None:
            return []
        t_ms = att[0]
        t_sim = t_ms / 1000.0
        while step_i < len(script) and script[step_i][0] <= t_sim:
            script[step_i][1]()
            step_i += 1
        if t_ms // 1000 != (t_ms - 4) // 1000:         # a HEARTBEAT each second: forwarded to the GCS
            out(mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
                                                   mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        thrust = min(0.8, max(0.0, hover + 0.08 * (z + 2.0) + 0.1 * vz))
        phase = t_sim % 16.0
        if phase < 6.0 or sc.get("modes") or sc.get("rates_only"):
            roll_rate = 0.3 if 3.0 < phase < 3.4 else -0.5 * att[4]
            out(_SAT(t_ms, 1, 1, 128 | 64 * (4.5 < phase < 4.6), [1.0, 0.0, 0.0, 0.0], roll_rate,
                     -0.5 * att[5], -0.5 * att[6], thrust))
        elif phase < 8.0:
            q = (math.cos(0.04), math.sin(0.04) if phase < 7.0 else 0.0, 0.0, 0.0)
            out(_SAT(t_ms, 1, 1, 7, list(q), 0.0, 0.0, 0.0, thrust))
        elif phase < 10.0:
            out(_SPT(t_ms, 1, 1, mavlink2.MAV_FRAME_LOCAL_NED, 0b110111111000, 0.5, -0.3, -2.0,
                     0, 0, 0, 0, 0, 0, 0.2, 0))
        elif phase < 12.0:
            out(_SPT(t_ms, 1, 1, mavlink2.MAV_FRAME_BODY_NED, 0b010111000111, 0, 0, 0,
                     0.4, 0.1, -0.1, 0, 0, 0, 0, 0.1))
        elif phase < 13.0:
            out(_SACT(t_ms * 1000, 0, 1, 1, [0.01, -0.01, 0.0, hover + 0.02] + [0.0] * 4))
        else:
            out(_SAT(t_ms, 1, 1, 128, [1.0, 0.0, 0.0, 0.0], -0.5 * att[4], -0.5 * att[5],
                     -0.5 * att[6], thrust))
        return list(pending)

    c0 = thread_ns() if timed else 0
    core.start(clock())
    if timed:
        cpu += thread_ns() - c0
    flush()
    inputs: list[list[bytes]] = []
    while (t_sim < sc["sim_s"]) if replay is None else (frames < len(replay)):
        # the lockstep clock: physics up to and including the next offboard ATTITUDE step
        c0 = thread_ns() if timed else 0
        while True:
            core.step(clock())
            if core.frame_boundary:
                break
        if timed:
            cpu += thread_ns() - c0
        offboard = flush()
        sent = replay[frames] if replay is not None else _answer(offboard)
        frames += 1
        inputs.append(sent)
        for data in sent:
            c0 = thread_ns() if timed else 0
            core.receive("offboard", data, _CLIENT, clock())
            if timed:
                cpu += thread_ns() - c0
    flush()
    st = core.stats(wall_s=1.0)
    h.update(json.dumps(st, sort_keys=True, default=str).encode())
    res = {"scenario": name, "digest": h.hexdigest(), "datagrams": n_dgrams, "frames": frames,
           "steps": core.vehicle.steps, "t_sim_s": core.vehicle.t_s,
           "setpoints": st["links"]["offboard"]["setpoints"], "vehicle": st["vehicle"],
           "modes": list(core.vehicle.mode_log), "inputs": inputs}
    if timed:
        res["core_cpu_s"] = cpu * 1e-9
        res["core_us_per_step"] = cpu * 1e-3 / core.vehicle.steps
    return res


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
    ap.add_argument("--in-process", metavar="SCENARIO", nargs="?", const="bench", default=None,
                    help="time the core alone on an in-process flight (SCENARIOS; default: bench),"
                         " best of --repeat")
    ap.add_argument("--repeat", type=int, default=5, help="--in-process: flights (best of)")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    if args.in_process:
        runs = [fly_in_process(args.in_process, timed=True) for _ in range(max(1, args.repeat))]
        best = min(runs, key=lambda r: r["core_cpu_s"])
        us = sorted(r["core_us_per_step"] for r in runs)
        print(f"{args.in_process}: {best['steps']} steps, {best['frames']} frames, core CPU us/step best"
              f" {us[0]:.1f} median {us[len(us) // 2]:.1f} (of {len(us)}), digest {best['digest'][:16]},"
              f" load {os.getloadavg()[0]:.2f}")
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(runs, fh, indent=2)
        return 0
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
