"""The passive wire tap of the closed-loop rows and the figures computed from what it saw.

A raw packet socket on ``lo`` (AF_PACKET, so nothing is added to the path) records the kernel
receive time of every ATTITUDE sample the emulator's offboard link sends, every setpoint it
receives and the vehicle's HEARTBEAT mode (:class:`Tap` -> :class:`Capture`); :func:`analyse`
turns that into a row (achieved rate, deadline misses, latency, jitter). Frames are split with
``antx_offboard.link.framing``. Needs root or CAP_NET_RAW (:func:`tap_available`).
"""

from __future__ import annotations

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

__all__ = ["Capture", "Tap", "analyse", "pct", "tap_available"]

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
    setpoints: list[int] = field(default_factory=list)
    heartbeats: list[tuple[int, int]] = field(default_factory=list)   # (t_ns, custom_mode)
    datagrams: int = 0

    def offboard_span(self) -> tuple[int, int] | None:
        on = [t for t, m in self.heartbeats if split_custom_mode(m)[0] == MainMode.OFFBOARD]
        return (on[0], on[-1]) if on else None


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

