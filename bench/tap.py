"""The passive wire tap of the closed-loop rows and the figures computed from what it saw.

A raw packet socket on ``lo`` (AF_PACKET, so nothing is added to the path) records the kernel
receive time of every ATTITUDE sample the emulator's offboard link sends, every setpoint it
receives and the vehicle's HEARTBEAT mode (:class:`Tap` -> :class:`Capture`); :func:`analyse`
turns that into a row (achieved rate, deadline misses, latency, jitter). Frames are split with
``antx_offboard.link.framing``. Needs root or CAP_NET_RAW (:func:`tap_available`).
"""

from __future__ import annotations

import bisect
import itertools
import math
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from antx_offboard.link.framing import iter_frames
from antx_offboard.vocab import MainMode, split_custom_mode

__all__ = ["Capture", "Tap", "analyse", "analyse_lockstep", "pct", "tap_available", "window_done"]

ETH_P_IP = 0x0800
SOL_PACKET = 263
PACKET_IGNORE_OUTGOING = 23
SO_TIMESTAMPNS = 35
SO_RCVBUFFORCE = 33
MSG_HEARTBEAT = 0
MSG_ATTITUDE = 30
MSG_SET_ATTITUDE_TARGET = 82
MSG_SET_ACTUATOR_CONTROL_TARGET = 140


def tap_available() -> str | None:
    """None when a raw packet socket can be opened here, else the reason."""
    try:
        socket.socket(socket.AF_PACKET, socket.SOCK_DGRAM, socket.htons(ETH_P_IP)).close()
        return None
    except (OSError, AttributeError) as e:
        return f"raw packet socket unavailable ({e}): run as root or with CAP_NET_RAW"


@dataclass
class Capture:
    """Kernel timestamps [ns, CLOCK_REALTIME] of what crossed the emulator's offboard port."""

    attitude: list[int] = field(default_factory=list)
    attitude_boot_ms: list[int] = field(default_factory=list)   # each sample's time_boot_ms
    setpoints: list[int] = field(default_factory=list)
    heartbeats: list[tuple[int, int]] = field(default_factory=list)   # (t_ns, custom_mode)
    datagrams: int = 0

    def offboard_span(self) -> tuple[int, int] | None:
        on = [t for t, m in self.heartbeats if split_custom_mode(m)[0] == MainMode.OFFBOARD]
        return (on[0], on[-1]) if on else None

    def offboard_start(self) -> int | None:
        """Wire time [ns] of the first OFFBOARD heartbeat (None before it)."""
        for t, m in self.heartbeats:
            if split_custom_mode(m)[0] == MainMode.OFFBOARD:
                return t
        return None

    def boot_ms_after(self, t_ns: int) -> int | None:
        """time_boot_ms of the first ATTITUDE sample sent at or after wire time ``t_ns``."""
        i = bisect.bisect_left(self.attitude, t_ns)
        return self.attitude_boot_ms[i] if i < len(self.attitude_boot_ms) else None


class Tap:
    """Passive recorder of one UDP port's MAVLink traffic on loopback (AF_PACKET, no hop added).

    Datagrams *from* ``port`` are the vehicle's (ATTITUDE, HEARTBEAT), datagrams *to* it are the
    client's (SET_ATTITUDE_TARGET / SET_ACTUATOR_CONTROL_TARGET). Needs root or CAP_NET_RAW.
    """

    def __init__(self, port: int) -> None:
        self.port = port
        self.cap = Capture()
        self.cpu_s = 0.0
        self._stop = threading.Event()
        s = socket.socket(socket.AF_PACKET, socket.SOCK_DGRAM, socket.htons(ETH_P_IP))
        s.bind(("lo", 0))
        try:
            s.setsockopt(SOL_PACKET, PACKET_IGNORE_OUTGOING, 1)   # each lo packet once
            self._dedupe = False
        except OSError:
            self._dedupe = True
        try:
            s.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, 16 << 20)
        except OSError:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 16 << 20)
        s.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        s.settimeout(0.2)
        self._sock = s
        self._thread = threading.Thread(target=self._run, name="wire-tap", daemon=True)

    def start(self) -> Tap:
        self._thread.start()
        return self

    def stop(self) -> Capture:
        self._stop.set()
        self._thread.join(5.0)
        self._sock.close()
        return self.cap

    def _run(self) -> None:
        t_cpu = time.thread_time()
        port, cap = self.port, self.cap
        att, sp, hb = cap.attitude.append, cap.setpoints.append, cap.heartbeats.append
        boot = cap.attitude_boot_ms.append
        recvmsg = self._sock.recvmsg
        unpack_ts = struct.Struct("@qq").unpack_from
        while not self._stop.is_set():
            try:
                data, anc, _flags, addr = recvmsg(65535, 64)
            except TimeoutError:
                continue
            except OSError:
                break
            if self._dedupe and addr[2] == socket.PACKET_OUTGOING:
                continue
            if len(data) < 28 or data[9] != 17:
                continue
            ihl = (data[0] & 0x0F) * 4
            sport = (data[ihl] << 8) | data[ihl + 1]
            dport = (data[ihl + 2] << 8) | data[ihl + 3]
            if sport != port and dport != port:
                continue
            t_ns = 0
            for level, typ, cdata in anc:
                if level == socket.SOL_SOCKET and typ == SO_TIMESTAMPNS:
                    sec, nsec = unpack_ts(cdata)
                    t_ns = sec * 1_000_000_000 + nsec
            t_ns = t_ns or time.time_ns()
            cap.datagrams += 1
            payload = data[ihl + 8:]
            if sport == port:
                for f in iter_frames(payload, check=False):
                    if f.msgid == MSG_ATTITUDE:
                        boot(int.from_bytes(f.payload[:4], "little"))
                        att(t_ns)
                    elif f.msgid == MSG_HEARTBEAT and f.compid == 1:
                        pl = f.payload + bytes(4)        # MAVLink 2 trims trailing zeros
                        hb((t_ns, struct.unpack_from("<I", pl)[0]))
            else:
                for f in iter_frames(payload, check=False):
                    if f.msgid in (MSG_SET_ATTITUDE_TARGET, MSG_SET_ACTUATOR_CONTROL_TARGET):
                        sp(t_ns)
        self.cpu_s = time.thread_time() - t_cpu


def pct(sorted_vals: list[float], p: float) -> float:
    """The ``p`` th percentile of sorted values (nearest rank); nan if there are none."""
    if not sorted_vals:
        return math.nan
    k = min(len(sorted_vals) - 1, max(0, math.ceil(len(sorted_vals) * p / 100.0) - 1))
    return sorted_vals[k]


def analyse(cap: Capture, target_hz: float, t0_ns: int, t1_ns: int) -> dict:
    """Row figures over the wire-time window [t0, t1], all measured at the emulator's port.

    - achieved_hz: setpoints received per second.
    - deadline_miss_pct: missed control periods / expected periods (window x target); a gap g
      between consecutive setpoints (window edges included) misses round(g/T) - 1 periods, so a
      loop at half the target misses 50 % and jitter under half a period misses nothing.
    - latency_ms_p50/p99: for each ATTITUDE sample, the time to the first setpoint after it,
      when that setpoint arrives before the next sample (the answer to it); samples with no
      setpoint before the next one are counted in unanswered_pct. Exact for a loop answering each
      sample within one telemetry period; a later answer shows up as "unanswered".
    - period_jitter_ms_p99: p99 of |setpoint interval - T|.
    - telemetry_hz: ATTITUDE samples per second the emulator sent (the sample rate on offer).
    """
    T = 1.0 / target_hz
    span_s = (t1_ns - t0_ns) * 1e-9
    sp = [t for t in cap.setpoints if t0_ns <= t <= t1_ns]
    att = [t for t in cap.attitude if t0_ns <= t <= t1_ns]
    out: dict[str, Any] = {"window_s": round(span_s, 3), "setpoints": len(sp),
                           "telemetry_hz": len(att) / span_s if span_s > 0 else math.nan}
    if len(sp) < 2 or span_s <= 0:
        out.update(achieved_hz=len(sp) / span_s if span_s > 0 else 0.0, deadline_miss_pct=100.0,
                   latency_ms_p50=math.nan, latency_ms_p99=math.nan, period_jitter_ms_p99=math.nan,
                   unanswered_pct=100.0)
        return out
    missed = 0
    edges = [t0_ns] + sp + [t1_ns]
    for a, b in itertools.pairwise(edges):
        missed += max(0, round((b - a) * 1e-9 / T) - 1)
    jit = sorted(abs((b - a) * 1e-9 - T) for a, b in itertools.pairwise(sp))
    lat: list[float] = []
    unanswered = 0
    j = 0
    allsp = cap.setpoints
    for i, ta in enumerate(att):
        nxt = att[i + 1] if i + 1 < len(att) else t1_ns
        while j < len(allsp) and allsp[j] <= ta:
            j += 1
        if j < len(allsp) and allsp[j] <= nxt:
            lat.append((allsp[j] - ta) * 1e-6)
        else:
            unanswered += 1
    lat.sort()
    out.update(
        achieved_hz=len(sp) / span_s,
        deadline_miss_pct=min(100.0, 100.0 * missed / (span_s * target_hz)),
        latency_ms_p50=pct(lat, 50), latency_ms_p99=pct(lat, 99),
        period_jitter_ms_p99=1e3 * pct(jit, 99),
        unanswered_pct=100.0 * unanswered / len(att) if att else 100.0,
    )
    return out



def window_done(cap: Capture, now_ns: int, duration_s: float, skip_s: float = 3.0,
                lockstep: bool = False, margin_s: float = 1.5) -> bool:
    """True once the measured window (OFFBOARD start + ``skip_s``, ``duration_s`` long) is over
    by ``margin_s``: in wire time, or in lockstep in vehicle time (ATTITUDE time_boot_ms).

    The harness then stops a client that would fly on (our daemon's hover experiment outlasts
    the window by its take-off); a client that ends on its own within the margin is left alone.
    """
    t_on = cap.offboard_start()
    if t_on is None:
        return False
    if not lockstep:
        return now_ns >= t_on + int((skip_s + duration_s + margin_s) * 1e9)
    b0 = cap.boot_ms_after(t_on)
    if b0 is None or not cap.attitude_boot_ms:
        return False
    return cap.attitude_boot_ms[-1] >= b0 + (skip_s + duration_s + margin_s) * 1e3


def analyse_lockstep(cap: Capture, target_hz: float, duration_s: float, skip_s: float = 3.0) -> dict:
    """Row figures of a lockstep run, in vehicle time (the emulator's ATTITUDE time_boot_ms).

    Window: the ATTITUDE samples from the first one after OFFBOARD + ``skip_s`` vehicle seconds,
    ``duration_s`` vehicle seconds long (or to the end of OFFBOARD).

    - achieved_hz: setpoints received per vehicle second (the emulator waits for each answer,
      so a loop that keeps up answers every frame: achieved = target);
    - keep_up: achieved_hz / target_hz;
    - unanswered_pct: samples with no setpoint before the next sample;
    - realtime_factor: vehicle seconds per wall second over the window;
    - telemetry_hz: ATTITUDE samples per vehicle second.
    """
    span = cap.offboard_span()
    out: dict[str, Any] = {"target_hz": target_hz}
    if span is None or not cap.attitude:
        return out | {"achieved_hz": 0.0, "keep_up": 0.0, "error": "never reached OFFBOARD"}
    i0 = bisect.bisect_left(cap.attitude, span[0])
    i_end = bisect.bisect_right(cap.attitude, span[1])
    if i0 >= i_end:
        return out | {"achieved_hz": 0.0, "keep_up": 0.0, "error": "no ATTITUDE in OFFBOARD"}
    b_start = cap.attitude_boot_ms[i0] + skip_s * 1e3
    b_stop = b_start + duration_s * 1e3
    idx = [i for i in range(i0, i_end) if b_start <= cap.attitude_boot_ms[i] <= b_stop]
    if len(idx) < 2:
        return out | {"achieved_hz": 0.0, "keep_up": 0.0, "error": "OFFBOARD window too short"}
    a, b = idx[0], idx[-1]
    w0, w1 = cap.attitude[a], cap.attitude[b]
    sim_s = (cap.attitude_boot_ms[b] - cap.attitude_boot_ms[a]) * 1e-3
    wall_s = (w1 - w0) * 1e-9
    j0 = bisect.bisect_right(cap.setpoints, w0)     # answers to samples a .. b-1
    j1 = bisect.bisect_right(cap.setpoints, w1)
    answered = 0
    for i in range(a, b):
        k = bisect.bisect_right(cap.setpoints, cap.attitude[i])
        if k < len(cap.setpoints) and cap.setpoints[k] <= cap.attitude[i + 1]:
            answered += 1
    achieved = (j1 - j0) / sim_s if sim_s > 0 else 0.0
    return out | {
        "sim_s": sim_s, "wall_s": wall_s, "setpoints": j1 - j0,
        "achieved_hz": achieved, "keep_up": achieved / target_hz,
        "telemetry_hz": (b - a) / sim_s if sim_s > 0 else math.nan,
        "unanswered_pct": 100.0 * (1.0 - answered / (b - a)),
        "realtime_factor": sim_s / wall_s if wall_s > 0 else math.nan,
    }
