"""The benchmark harness: ``python -m bench`` (or ``python bench/run.py``). Not part of the tests.

Runs every row of issue 6 on this machine in a few minutes, writes ``bench/results.json`` and
prints a Markdown table. Rows:

1. control core: one controller step with safety and sequencer (``bench/bench_control.py``)
   and one safety evaluation (``bench/bench_safety.py``);
2. closed loop over UDP against the emulator in real time at 100/250/500/1000 Hz: our daemon as
   users run it (``antx-offboard fly --connect udpin://0.0.0.0:PORT --takeoff --json``);
3. the same attitude-rate + thrust stream from MAVSDK-Python: the native binding (``mavsdk`` >= 4,
   ``bench/mavsdk_client.py``) and the classic gRPC API (``mavsdk-grpc`` + ``mavsdk_server``,
   ``bench/mavsdk_grpc_client.py``, in ``bench/.venv-grpc``, created on first use);
4. emulator real-time factor in lockstep (``bench/bench_emulator.py``) and a full ``long_sweep``
   flown in lockstep (wall time);
5. flight log writer (``bench/bench_flightlog.py``);
6. post-flight ``identify`` / ``analyze`` times when those commands exist;
7. loop CPU vs control rate, and memory of the daemon over a long real-time flight.

How rows 2-3 are measured (the same way for every client): one fresh emulator per run, in real
time at physics rate max(250, target) Hz, streaming to the client's UDP port like PX4 SITL; a
passive raw-socket tap on loopback (class ``Tap`` below) records the kernel receive time of every
ATTITUDE sample the emulator's offboard link sends and every setpoint it receives, and the
vehicle's HEARTBEAT mode. The window is the OFFBOARD span (from the heartbeats) minus the first
3 s (climb) and capped at ``--duration``. See :func:`analyse` for the figure definitions. CPU %
of one core: utime+stime deltas from /proc of the client's process tree (the gRPC client
includes its mavsdk_server child) over the same window.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

RATES = (100.0, 250.0, 500.0, 1000.0)
CLK_TCK = os.sysconf("SC_CLK_TCK")
ROW_KEYS = ("target_hz", "achieved_hz", "deadline_miss_pct", "latency_ms_p50", "latency_ms_p99", "cpu_pct")

# ---------------------------------------------------------------------------------------------
# wire tap (rows 2-3)

ETH_P_IP = 0x0800
SOL_PACKET = 263
PACKET_IGNORE_OUTGOING = 23
SO_TIMESTAMPNS = 35
SO_RCVBUFFORCE = 33
MSG_HEARTBEAT = 0
MSG_ATTITUDE = 30
MSG_SET_ATTITUDE_TARGET = 82
MSG_SET_ACTUATOR_CONTROL_TARGET = 140
OFFBOARD = 6 << 16


def tap_available() -> str | None:
    """None when a raw packet socket can be opened here, else the reason."""
    try:
        socket.socket(socket.AF_PACKET, socket.SOCK_DGRAM, socket.htons(ETH_P_IP)).close()
        return None
    except (OSError, AttributeError) as e:
        return f"raw packet socket unavailable ({e}): run as root or with CAP_NET_RAW"


def _frames(payload: bytes):
    """(compid, msgid, payload) of each MAVLink 1/2 frame in a datagram."""
    i, n = 0, len(payload)
    while i < n:
        b = payload[i]
        if b == 0xFD and i + 10 <= n:
            ln, incompat = payload[i + 1], payload[i + 2]
            msgid = payload[i + 7] | (payload[i + 8] << 8) | (payload[i + 9] << 16)
            yield payload[i + 6], msgid, payload[i + 10:i + 10 + ln]
            i += 12 + ln + (13 if incompat & 1 else 0)
        elif b == 0xFE and i + 6 <= n:
            ln = payload[i + 1]
            yield payload[i + 4], payload[i + 5], payload[i + 6:i + 6 + ln]
            i += 8 + ln
        else:
            i += 1


@dataclass
class Capture:
    """Kernel timestamps [ns, CLOCK_REALTIME] of what crossed the emulator's offboard port."""

    attitude: list[int] = field(default_factory=list)
    setpoints: list[int] = field(default_factory=list)
    heartbeats: list[tuple[int, int]] = field(default_factory=list)   # (t_ns, custom_mode)
    datagrams: int = 0

    def offboard_span(self) -> tuple[int, int] | None:
        on = [t for t, m in self.heartbeats if (m & 0xFF0000) == OFFBOARD]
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

    def start(self) -> "Tap":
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
            except socket.timeout:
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
                for compid, msgid, pl in _frames(payload):
                    if msgid == MSG_ATTITUDE:
                        att(t_ns)
                    elif msgid == MSG_HEARTBEAT and compid == 1:
                        pl = pl + bytes(4 - len(pl)) if len(pl) < 4 else pl
                        hb((t_ns, struct.unpack_from("<I", pl)[0]))
            else:
                for _compid, msgid, _pl in _frames(payload):
                    if msgid in (MSG_SET_ATTITUDE_TARGET, MSG_SET_ACTUATOR_CONTROL_TARGET):
                        sp(t_ns)
        self.cpu_s = time.thread_time() - t_cpu


def _pct(sorted_vals: list[float], p: float) -> float:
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
    for a, b in zip(edges, edges[1:]):
        missed += max(0, round((b - a) * 1e-9 / T) - 1)
    jit = sorted(abs((b - a) * 1e-9 - T) for a, b in zip(sp, sp[1:]))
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
        latency_ms_p50=_pct(lat, 50), latency_ms_p99=_pct(lat, 99),
        period_jitter_ms_p99=1e3 * _pct(jit, 99),
        unanswered_pct=100.0 * unanswered / len(att) if att else 100.0,
    )
    return out


# ---------------------------------------------------------------------------------------------
# processes: CPU and memory from /proc


def _tree(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            for tid in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{tid}/children") as f:
                    todo.extend(int(c) for c in f.read().split())
        except OSError:
            pass
    return out


def cpu_s(pid: int, tree: bool = True) -> float:
    """utime + stime [s] of a process (and its descendants)."""
    total = 0
    for p in (_tree(pid) if tree else [pid]):
        try:
            with open(f"/proc/{p}/stat") as f:
                fields_ = f.read().rsplit(")", 1)[1].split()
            total += int(fields_[11]) + int(fields_[12])
        except (OSError, IndexError, ValueError):
            pass
    return total / CLK_TCK


def rss_mb(pid: int, tree: bool = True) -> float:
    total = 0
    for p in (_tree(pid) if tree else [pid]):
        try:
            with open(f"/proc/{p}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1])
        except OSError:
            pass
    return total / 1024.0


def system_busy_s() -> float:
    """Busy CPU time of the whole machine [s] (all cores; /proc/stat, idle and iowait excluded)."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return (sum(v[:8]) - v[3] - v[4]) / CLK_TCK


def wait_quiet(max_wait_s: float, threshold_pct: float = 25.0) -> float:
    """Wait (up to ``max_wait_s``) until the rest of the machine uses < threshold % of one core
    over 1 s; returns the last measured background load [%]. A shared machine's other jobs only
    ever add latency, so the closed-loop runs start in a quiet second when there is one."""
    t_end = time.monotonic() + max_wait_s
    me = os.getpid()
    while True:
        b0, c0, t0 = system_busy_s(), cpu_s(me), time.monotonic()
        time.sleep(1.0)
        load = 100.0 * ((system_busy_s() - b0) - (cpu_s(me) - c0)) / (time.monotonic() - t0)
        if load < threshold_pct or time.monotonic() >= t_end:
            return load
        log(f"  waiting for a quiet machine (other load {load:.0f} % of a core)")


class Sampler:
    """Polls (wall ns, cpu s of the tree, rss MB, machine busy s, cpu s of ``others``) every ``every_s``.

    ``others``: our own processes besides the measured one (the emulator, this harness), so that
    the CPU used by anything else on the machine during a run can be reported (background load).
    """

    def __init__(self, pid: int, every_s: float = 0.25, others: tuple[int, ...] = ()) -> None:
        self.pid, self.every_s, self.others = pid, every_s, others
        self.samples: list[tuple[int, float, float, float, float]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            own = sum(cpu_s(p) for p in self.others)
            self.samples.append((time.time_ns(), cpu_s(self.pid), rss_mb(self.pid), system_busy_s(), own))
            self._stop.wait(self.every_s)

    def stop(self) -> None:
        self._stop.set()
        self._t.join(2.0)

    def _span(self, t0_ns: int, t1_ns: int):
        s = [x for x in self.samples if t0_ns <= x[0] <= t1_ns]
        if len(s) < 2 or s[-1][0] == s[0][0]:
            return None
        return s[0], s[-1], (s[-1][0] - s[0][0]) * 1e-9

    def cpu_pct(self, t0_ns: int, t1_ns: int) -> float:
        sp = self._span(t0_ns, t1_ns)
        return math.nan if sp is None else 100.0 * (sp[1][1] - sp[0][1]) / sp[2]

    def background_pct(self, t0_ns: int, t1_ns: int) -> float:
        """CPU % (of one core) used by processes other than the measured ones in the window."""
        sp = self._span(t0_ns, t1_ns)
        if sp is None:
            return math.nan
        a, b, dt = sp
        return max(0.0, 100.0 * ((b[3] - a[3]) - (b[1] - a[1]) - (b[4] - a[4])) / dt)


# ---------------------------------------------------------------------------------------------
# helpers


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _clean(obj: Any) -> Any:
    """JSON-safe: NaN/inf -> None, rounded floats."""
    if isinstance(obj, float):
        return None if not math.isfinite(obj) else round(obj, 4)
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def json_objects(text: str) -> list[dict]:
    """Every JSON object printed on ``text``: one per line, or one pretty-printed document."""
    try:
        obj = json.loads(text)
        return [obj] if isinstance(obj, dict) else []
    except ValueError:
        pass
    out: list[dict] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("{"):
            for j in range(i, len(lines)):
                if lines[j].startswith("}") or (j == i and lines[i].rstrip().endswith("}")):
                    try:
                        out.append(json.loads("\n".join(lines[i:j + 1])))
                        i = j
                    except ValueError:
                        pass
                    break
        i += 1
    return out


def log(msg: str) -> None:
    sys.stderr.write(f"[bench {time.strftime('%H:%M:%S')}] {msg}\n")
    sys.stderr.flush()


def _stop_proc(p: subprocess.Popen, timeout_s: float = 5.0) -> None:
    if p.poll() is not None:
        return
    try:
        p.send_signal(signal.SIGINT)
        p.wait(timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait(5.0)
    except ProcessLookupError:
        pass


def machine() -> dict:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem_gb = math.nan
    try:
        with open("/proc/meminfo") as f:
            mem_gb = int(f.readline().split()[1]) / 1024 / 1024
    except (OSError, ValueError, IndexError):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gb": round(mem_gb, 1),
            "os": f"{platform.system()} {platform.release()}", "python": platform.python_version(),
            "hostname": platform.node(), "loadavg_at_start": [round(x, 2) for x in os.getloadavg()]}


# ---------------------------------------------------------------------------------------------
# the emulator and the clients


class Emulator:
    """``python -m antx_offboard emulate`` on fresh ports, ready when it prints its ready line."""

    def __init__(self, rate_hz: float, lockstep: bool = False, extra: tuple[str, ...] = ()) -> None:
        self.client_port = free_port()
        self.gcs_port = free_port()
        cmd = [sys.executable, "-m", "antx_offboard", "emulate", "--rate", f"{rate_hz:g}", "--seed", "1",
               "--offboard-port", str(self.client_port), "--bind-offboard-port", "0",
               "--gcs-port", str(self.gcs_port), "--bind-gcs-port", "0", *extra]
        if lockstep:
            cmd.append("--lockstep")
        self.cmd = cmd
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                     cwd=ROOT, text=True, start_new_session=True)
        self.ready = self._wait_ready(30.0)
        off = self.ready.get("offboard")
        self.port = int(off["bind"][1] if isinstance(off, dict) else self.ready.get("offboard_bind_port") or 0)

    def _wait_ready(self, timeout_s: float) -> dict:
        box: dict = {}

        def reader() -> None:
            assert self.proc.stdout is not None
            for line in self.proc.stdout:
                try:
                    msg = json.loads(line)
                except ValueError:
                    continue
                if isinstance(msg, dict) and msg.get("event") == "ready" and "ready" not in box:
                    box["ready"] = msg
                box.setdefault("lines", []).append(msg)
            box["eof"] = True

        threading.Thread(target=reader, daemon=True).start()
        self._box = box
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if "ready" in box:
                return box["ready"]
            if self.proc.poll() is not None:
                err = (self.proc.stderr.read() if self.proc.stderr else "").strip().splitlines()
                raise RuntimeError(f"emulator exited ({self.proc.returncode}): {err[-1] if err else 'no output'}")
            time.sleep(0.02)
        self.stop()
        raise RuntimeError(f"emulator not ready within {timeout_s:g} s")

    def lines(self) -> list:
        return list(self._box.get("lines", []))

    def stop(self) -> None:
        _stop_proc(self.proc)
        t_end = time.monotonic() + 3.0
        while "eof" not in self._box and time.monotonic() < t_end:
            time.sleep(0.02)


@dataclass
class Run:
    """One real-time closed-loop run of one client against a fresh emulator."""

    client: str                # "antx" | "mavsdk" | "mavsdk_grpc"
    target_hz: float
    duration_s: float
    row: dict = field(default_factory=dict)


def client_command(client: str, target_hz: float, duration_s: float, url: str, workdir: Path,
                   grpc_python: str | None) -> list[str]:
    climb = 3.0
    if client == "antx":
        exp = hover_experiment(workdir, settle_s=climb + duration_s + 1.0)
        return [sys.executable, "-m", "antx_offboard", "fly", "--connect", url, "--takeoff", "--no-land",
                "--rate", f"{target_hz:g}", "--experiment", str(exp), "--json", "--log-dir", str(workdir / "logs")]
    common = ["--connect", url, "--rate", f"{target_hz:g}", "--duration", f"{duration_s + 1.0:g}",
              "--climb", f"{climb:g}"]
    if client == "mavsdk":
        return [sys.executable, str(BENCH / "mavsdk_client.py"), *common]
    if client == "mavsdk_grpc":
        assert grpc_python is not None
        return [grpc_python, str(BENCH / "mavsdk_grpc_client.py"), *common]
    raise ValueError(client)


def hover_experiment(workdir: Path, settle_s: float) -> Path:
    """A hover-hold experiment of the wanted length (a tiny w doublet at the end)."""
    path = workdir / "bench_hover.yaml"
    path.write_text(
        "name: bench_hover\n"
        "description: benchmark hover hold (tiny w doublet at the end)\n"
        "axis: vertical\nchannel: w\ninjection: reference\ntrim: hover_hold\n"
        "signal:\n  type: doublet\n  pulse_s: 0.5\n"
        "amplitude: -0.05\n"
        f"settle_s: {settle_s:.1f}\nrecover_s: 1.0\n")
    return path


def closed_loop_run(client: str, target_hz: float, duration_s: float, grpc_python: str | None,
                    quiet_wait_s: float = 0.0) -> dict:
    """Fly one client at one target rate; the row at the emulator's port (module doc)."""
    phys = max(250.0, target_hz)
    if quiet_wait_s > 0:
        wait_quiet(quiet_wait_s)
    with tempfile.TemporaryDirectory(prefix="antx-bench-") as td:
        work = Path(td)
        emu = Emulator(phys)
        tap = Tap(emu.port).start() if emu.port else None
        url = f"udpin://0.0.0.0:{emu.client_port}"
        cmd = client_command(client, target_hz, duration_s, url, work, grpc_python)
        t_start = time.time_ns()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                cwd=ROOT, text=True, start_new_session=True)
        sampler = Sampler(proc.pid, others=(emu.proc.pid, os.getpid()))
        try:
            out, err = proc.communicate(timeout=duration_s + 90.0)
        except subprocess.TimeoutExpired:
            _stop_proc(proc)
            out, err = proc.communicate()
        sampler.stop()
        t_end = time.time_ns()
        cap = tap.stop() if tap else Capture()
        emu.stop()
        emu_lines = emu.lines()
    row: dict[str, Any] = {"target_hz": target_hz, "physics_hz": phys, "exit_code": proc.returncode}
    client_json = json_objects(out)
    if client == "antx":
        summary = client_json[-1] if client_json else {}
        row["daemon"] = {"outcome": summary.get("outcome"), "loop": summary.get("loop")}
    else:
        res = [m for m in client_json if m.get("event") in ("result", "error")]
        row["client"] = res[-1] if res else None
    emu_stats = [m for m in emu_lines if isinstance(m, dict) and m.get("event") == "stats"]
    if emu_stats:
        st = emu_stats[-1]
        off = (st.get("links") or {}).get("offboard") or {}
        row["emulator"] = {"overruns": st.get("overruns"), "rtf": st.get("rtf"), "setpoints": off.get("setpoints"),
                           "setpoints_rejected": off.get("setpoints_rejected"),
                           "cpu_pct": 100.0 * st["cpu_s"] / st["wall_s"] if st.get("cpu_s") and st.get("wall_s") else None,
                           }
    span = cap.offboard_span()
    if span is None:
        row.update(achieved_hz=0.0, deadline_miss_pct=100.0, latency_ms_p50=None, latency_ms_p99=None,
                   cpu_pct=None, error="never reached OFFBOARD: " + (err.strip().splitlines()[-1] if err.strip() else
                                                                    f"exit {proc.returncode}"))
        return row
    t0 = span[0] + int(3.0e9)
    t1 = min(span[1], t0 + int(duration_s * 1e9))
    row.update(analyse(cap, target_hz, t0, t1))
    row["cpu_pct"] = sampler.cpu_pct(t0, t1)
    row["background_cpu_pct"] = sampler.background_pct(t0, t1)
    row["rss_mb"] = max((s[2] for s in sampler.samples), default=math.nan)
    row["tap_cpu_pct"] = 100.0 * tap.cpu_s / ((t_end - t_start) * 1e-9) if tap else math.nan
    if row["window_s"] < 0.8 * duration_s:
        row["note"] = f"OFFBOARD window only {row['window_s']:.1f} s"
    return row


def grpc_python(log_failure: list) -> str | None:
    """bench/.venv-grpc/bin/python with mavsdk-grpc installed (created on first use), or None."""
    venv = BENCH / ".venv-grpc"
    py = venv / "bin" / "python"
    check = [str(py), "-c", "import mavsdk_grpc, mavsdk_grpc.bin, os; "
             "d=os.path.dirname(mavsdk_grpc.bin.__file__); assert os.path.exists(os.path.join(d,'mavsdk_server'))"]
    if py.exists() and subprocess.run(check, capture_output=True).returncode == 0:
        return str(py)
    log("creating bench/.venv-grpc (python -m venv + pip install mavsdk-grpc) ...")
    try:
        base = getattr(sys, "_base_executable", sys.executable)
        subprocess.run([base, "-m", "venv", str(venv)], check=True, capture_output=True, text=True, timeout=300)
        (venv / ".gitignore").write_text("*\n")
        r = subprocess.run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", "mavsdk-grpc"],
                           capture_output=True, text=True, timeout=900)
        if r.returncode != 0:
            raise RuntimeError("pip install mavsdk-grpc failed: " + (r.stderr.strip().splitlines() or ["?"])[-1])
        if subprocess.run(check, capture_output=True).returncode != 0:
            raise RuntimeError("mavsdk-grpc installed but mavsdk_grpc / its mavsdk_server is missing")
    except Exception as e:  # recorded in the JSON and the table, never a crash
        log_failure.append(f"{type(e).__name__}: {e}")
        return None
    return str(py)


# ---------------------------------------------------------------------------------------------
# other rows


def _bench_module(name: str):
    try:
        return importlib.import_module(f"bench.{name}")
    except ModuleNotFoundError as e:
        if e.name in (f"bench.{name}",):
            return None
        raise


def _chain_stats(samples_ns: list[int]) -> dict:
    us = sorted(x / 1e3 for x in samples_ns)
    return {"p50": _pct(us, 50), "p99": _pct(us, 99), "max": us[-1]}


def _time_chain(stage: str, n: int, repeats: int) -> dict:
    """One control tick's pure chain as the daemon runs it: SafetyInput + evaluate + latch update,
    Sequencer.step (long_sweep: settle then the sweep), Controller.step. Inputs: the noisy
    closed-loop doublet flight recorded by bench/bench_control.py. Best repeat by p99."""
    import gc

    import bench.bench_control as bc
    from antx_offboard.config import SafetyLimits
    from antx_offboard.experiments import Sequencer
    from antx_offboard.files import load_experiment, load_model
    from antx_offboard.paths import default_model_path
    from antx_offboard.safety import Latch, SafetyInput, apply_overrides, evaluate

    model = load_model(default_model_path())
    c, st0, hold, ticks, dt = bc._record(model, stage)
    exp = load_experiment("long_sweep")
    limits = apply_overrides(SafetyLimits(), exp.limits)
    seq = Sequencer(exp, stage)
    step, m = c.step, len(ticks)
    runs, cpu_runs = [], []
    for rep in range(repeats + 2):            # the first is a warm-up, the last on the CPU clock
        clock = time.thread_time_ns if rep == repeats + 1 else time.perf_counter_ns
        st, sst, latch = st0, seq.start(0.0), Latch()
        samples = [0] * n
        gc.collect()
        for i in range(n):
            vs, _ref, _ex = ticks[i % m]
            now = i * dt
            t0 = clock()
            inp = SafetyInput(now_s=now, state=vs, attitude_age_s=0.002, position_age_s=0.002, engage_x_m=0.0,
                              engage_y_m=0.0, ground_z_m=0.0, battery_pct=90.0, engaged=True,
                              expected_mode=6 << 16, pending_mode=None, vehicle_mode=6 << 16, armed=True,
                              climbing=False, experiment_elapsed_s=now, experiment_total_s=exp.total_s)
            latch = latch.update(evaluate(inp, limits))
            tick = seq.step(sst, now)
            sst = tick.state
            st, out = step(st, vs, tick.reference, tick.injection, dt, hold, tick.phase.name == "EXCITE")
            samples[i] = clock() - t0
        if rep == repeats + 1:
            cpu_runs.append(_chain_stats(samples))
        elif rep:
            runs.append(_chain_stats(samples))
    best = min(runs, key=lambda r: r["p99"])
    best["cpu_p50"], best["cpu_p99"] = cpu_runs[0]["p50"], cpu_runs[0]["p99"]
    return best


def controller_step(n: int = 10000, repeats: int = 3) -> dict:
    """controller_step_us: {p50, p99} of the full pure tick chain (rates stage, the default) and
    per_stage {rates, torque}: that chain plus bench/bench_control.py's Controller.step alone."""
    mod = _bench_module("bench_control")
    if mod is None:
        return {"p50": None, "p99": None, "note": "bench/bench_control.py not present yet"}
    alone = mod.run()
    out: dict[str, Any] = {"per_stage": {}, "load_avg_1min": alone.get("load_avg_1min")}
    for stage in ("rates", "torque"):
        row: dict[str, Any] = {}
        try:
            row.update(_time_chain(stage, n, repeats))
        except Exception as e:  # chain timing needs bench_control internals; keep controller-only
            row["chain_error"] = f"{type(e).__name__}: {e}"
        best = (alone.get(stage) or {}).get("best") or {}
        row["controller_only_p50"] = best.get("median_us")
        row["controller_only_p99"] = best.get("p99_us")
        if "p99" not in row:
            row["p50"], row["p99"] = row["controller_only_p50"], row["controller_only_p99"]
        out["per_stage"][stage] = row
    out["p50"] = out["per_stage"]["rates"]["p50"]
    out["p99"] = out["per_stage"]["rates"]["p99"]
    out["what"] = "safety evaluate + latch + sequencer step + controller step (one tick's pure chain)"
    return out


def lockstep_long_sweep() -> dict:
    with tempfile.TemporaryDirectory(prefix="antx-bench-") as td:
        t0 = time.monotonic()
        cmd = [sys.executable, "-m", "antx_offboard", "fly", "--experiment", "long_sweep", "--lockstep", "--json",
               "--log-dir", td]
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        sampler = Sampler(p.pid)
        out, err = p.communicate(timeout=900)
        sampler.stop()
        wall = time.monotonic() - t0
        objs = json_objects(out)
        summary: dict = objs[-1] if objs else {}
        logs = sorted(Path(td).glob("*.mcap"))
        size = logs[-1].stat().st_size if logs else 0
        sim_s = _log_vehicle_span_s(logs[-1]) if logs else math.nan
        res = {"wall_s": wall, "exit_code": p.returncode, "outcome": summary.get("outcome"),
               "flight_s": sim_s, "daemon_duration_s": summary.get("duration_s"), "log_mb": size / 1e6,
               "cpu_s_fly_and_emulator": (sampler.samples[-1][1] if sampler.samples else math.nan)}
        if math.isfinite(sim_s):
            res["realtime_factor"] = sim_s / wall
            res["log_mb_per_sim_min"] = size / 1e6 / (sim_s / 60.0)
        if p.returncode != 0 and not summary:
            res["error"] = (err.strip().splitlines() or [f"exit {p.returncode}"])[-1]
        if logs:
            res["_log"] = str(logs[-1])
            res.update(export_times(logs[-1]))
        return res


def _log_vehicle_span_s(path: Path) -> float:
    """Simulated seconds covered by a flight log (publish_time = vehicle time of /vehicle/attitude)."""
    from mcap.reader import make_reader

    lo = hi = None
    with open(path, "rb") as f:
        for _schema, _channel, msg in make_reader(f).iter_messages(topics=["/vehicle/attitude"]):
            t = msg.publish_time
            lo = t if lo is None else min(lo, t)
            hi = t if hi is None else max(hi, t)
    return (hi - lo) * 1e-9 if lo is not None else math.nan


def export_times(log_path: Path) -> dict:
    out = {}
    for fmt in ("csv", "mat"):
        with tempfile.TemporaryDirectory(prefix="antx-bench-export-") as td:
            t0 = time.monotonic()
            r = subprocess.run([sys.executable, "-m", "antx_offboard", "log", "export", str(log_path),
                                "--format", fmt, "--out", td], capture_output=True, text=True, cwd=ROOT)
            if r.returncode == 0:
                out[f"export_{fmt}_s"] = time.monotonic() - t0
            else:
                out[f"export_{fmt}_error"] = (r.stderr.strip().splitlines() or [f"exit {r.returncode}"])[-1]
    return out


def long_flight(duration_s: float, rate_hz: float = 250.0, quiet_wait_s: float = 0.0) -> dict:
    """Our daemon in real time for ``duration_s`` of hover: RSS over the flight (no growth)."""
    if quiet_wait_s > 0:
        wait_quiet(quiet_wait_s)
    with tempfile.TemporaryDirectory(prefix="antx-bench-") as td:
        work = Path(td)
        emu = Emulator(max(250.0, rate_hz))
        url = f"udpin://0.0.0.0:{emu.client_port}"
        exp = hover_experiment(work, settle_s=max(1.0, duration_s - 2.0))
        cmd = [sys.executable, "-m", "antx_offboard", "fly", "--connect", url, "--takeoff", "--no-land",
               "--rate", f"{rate_hz:g}", "--experiment", str(exp), "--json", "--log-dir", str(work / "logs")]
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        sampler = Sampler(p.pid, every_s=1.0)
        try:
            out, err = p.communicate(timeout=duration_s + 120)
        except subprocess.TimeoutExpired:
            _stop_proc(p)
            out, err = p.communicate()
        sampler.stop()
        emu.stop()
        logs = sorted((work / "logs").glob("*.mcap"))
        size = logs[-1].stat().st_size if logs else 0
    s = sampler.samples
    objs = json_objects(out)
    summary = objs[-1] if objs else {}
    res: dict[str, Any] = {"duration_s": duration_s, "rate_hz": rate_hz, "exit_code": p.returncode,
                           "outcome": summary.get("outcome"), "loop": summary.get("loop"),
                           "log_mb": size / 1e6}
    if len(s) >= 4:
        rss = [x[2] for x in s]
        k = max(1, len(rss) // 10)
        res["rss_mb_start"] = sum(rss[k:2 * k]) / k          # after start-up, ~10 % into the run
        res["rss_mb_end"] = sum(rss[-k - 1:-1]) / k if len(rss) > k + 1 else rss[-1]
        res["rss_mb_max"] = max(rss)
        res["rss_growth_mb"] = res["rss_mb_end"] - res["rss_mb_start"]
        cpu = s[-2][1] - s[k][1]
        res["cpu_pct"] = 100.0 * cpu / ((s[-2][0] - s[k][0]) * 1e-9) if len(s) > k + 2 else math.nan
        if size and summary.get("duration_s"):
            res["log_mb_per_min"] = size / 1e6 / (summary["duration_s"] / 60.0)
    if p.returncode not in (0,) and not summary:
        res["error"] = (err.strip().splitlines() or [f"exit {p.returncode}"])[-1]
    return res


def post_flight(log_path: str | None) -> dict:
    cmds = ROOT / "antx_offboard" / "commands"
    out: dict[str, Any] = {}
    if not (cmds / "identify.py").exists():
        out["identify"] = {"note": "skipped: `antx-offboard identify` not present yet"}
    elif log_path:
        with tempfile.TemporaryDirectory() as td:
            t0 = time.monotonic()
            r = subprocess.run([sys.executable, "-m", "antx_offboard", "identify", log_path, "--out",
                                str(Path(td) / "m.yaml")], capture_output=True, text=True, cwd=ROOT)
            out["identify"] = {"wall_s": time.monotonic() - t0, "exit_code": r.returncode, "log": Path(log_path).name}
            if r.returncode:
                out["identify"]["error"] = (r.stderr.strip().splitlines() or ["?"])[-1]
    if not (cmds / "analyze.py").exists():
        out["analyze"] = {"note": "skipped: `antx-offboard analyze` not present yet"}
    else:
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "antx_offboard", "analyze"], capture_output=True, text=True, cwd=ROOT)
        out["analyze"] = {"wall_s": time.monotonic() - t0, "exit_code": r.returncode}
        if r.returncode:
            out["analyze"]["error"] = (r.stderr.strip().splitlines() or ["?"])[-1]
    return out


def _flightlog_row(minutes: float) -> dict:
    mod = _bench_module("bench_flightlog")
    if mod is None:
        return {"note": "bench/bench_flightlog.py not present yet"}
    return mod.run(minutes=minutes)


def _module_row(name: str) -> dict:
    mod = _bench_module(name)
    if mod is None:
        return {"note": f"bench/{name}.py not present yet"}
    return mod.run()


# ---------------------------------------------------------------------------------------------
# ratios and the table


def sustained(rows: list[dict]) -> float:
    """Highest target rate met: achieved >= 99 % of the target with < 1 % deadline misses."""
    best = 0.0
    for r in rows:
        a, m = r.get("achieved_hz"), r.get("deadline_miss_pct")
        if a is not None and m is not None and a >= 0.99 * r["target_hz"] and m < 1.0:
            best = max(best, r["target_hz"])
    return best


def ratios(ours: list[dict], other: list[dict]) -> dict:
    per_rate = []
    by = {r["target_hz"]: r for r in other}
    for r in ours:
        o = by.get(r["target_hz"])
        if o is None:
            continue
        a1, a2 = r.get("achieved_hz"), o.get("achieved_hz")
        l1, l2 = r.get("latency_ms_p99"), o.get("latency_ms_p99")
        per_rate.append({"target_hz": r["target_hz"],
                         "achieved_hz": a1 / a2 if a1 and a2 else None,
                         "latency_p99": l1 / l2 if l1 and l2 else None})
    s1, s2 = sustained(ours), sustained(other)
    return {"per_rate": per_rate, "sustained_hz": {"ours": s1, "theirs": s2},
            "sustained_rate": (s1 / s2) if s2 else None}


def _f(v: Any, nd: int = 1, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}{unit}"
    return f"{v}{unit}"


def verdicts(res: dict) -> list[tuple[str, str, str]]:
    """(target, measured, PASS/MISS) for issue 6's targets."""
    out = []
    cl = {r["target_hz"]: r for r in res.get("closed_loop", [])}
    r250 = cl.get(250.0)
    if r250:
        p99 = r250.get("latency_ms_p99")
        out.append(("p99 latency < 2 ms at 250 Hz", f"{_f(p99, 3)} ms",
                    "PASS" if p99 is not None and p99 < 2.0 else "MISS"))
    s = sustained(res.get("closed_loop", []))
    if res.get("closed_loop"):
        out.append((">= 500 Hz sustained with < 1 % misses", f"{s:g} Hz", "PASS" if s >= 500 else "MISS"))
    for key, label in (("mavsdk", "MAVSDK native"), ("mavsdk_grpc", "MAVSDK gRPC")):
        rt = res.get("ratios", {}).get(key)
        if not rt or not res.get(key):
            continue
        s_us, s_them = rt["sustained_hz"]["ours"], rt["sustained_hz"]["theirs"]
        ratio = rt.get("sustained_rate")
        txt = f"sustained {s_us:g} vs {s_them:g} Hz" + (f" ({ratio:.1f}x)" if ratio else "")
        lat = [x.get("latency_p99") for x in rt["per_rate"] if x["target_hz"] <= s_them]
        lat_ok = bool(lat) and all(v is not None and v < 1.0 for v in lat)
        if s_them:
            txt += f"; p99 latency ours/theirs {max(v or math.inf for v in lat):.2f} at rates {label} keeps up with"
        else:
            allr = [x.get("latency_p99") for x in rt["per_rate"] if x.get("latency_p99") is not None]
            if allr:
                txt += f"; neither sustains a rate here; p99 latency ours/theirs {min(allr):.2f}..{max(allr):.2f}"
        ok = (ratio is not None and ratio >= 5.0) or lat_ok
        out.append((f">= 5x {label} sustained rate, or lower p99 latency where it keeps up", txt, "PASS" if ok else "MISS"))
    cs = res.get("controller_step_us", {})
    p99s = [v.get("p99") for v in (cs.get("per_stage") or {}).values()] if cs.get("per_stage") else [cs.get("p99")]
    p99s = [x for x in p99s if x is not None]
    if p99s:
        out.append(("control tick (controller + safety + sequencer) p99 < 100 us, worst stage", f"{max(p99s):.1f} us", "PASS" if max(p99s) < 100 else "MISS"))
    return out


def table(res: dict) -> str:
    m = res["machine"]
    L = [f"Machine: {m['cpu']}, {m['cores']} cores, {m['memory_gb']} GB, {m['os']}, Python {m['python']}. "
         f"Date: {res['date']}. Command: `{res['command']}`.", ""]
    L += ["| target | measured | verdict |", "|---|---|---|"]
    for t, v, ok in verdicts(res):
        L.append(f"| {t} | {v} | **{ok}** |")
    L += ["", "Closed loop, real time over UDP, measured at the emulator's port (same for every client):", "",
          "| client | target Hz | achieved Hz | misses % | latency p50 ms | latency p99 ms | unanswered % "
          "| jitter p99 ms | telemetry Hz | CPU % | other load % |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, name in (("closed_loop", "antx (ours)"), ("mavsdk", "MAVSDK native 4.x"), ("mavsdk_grpc", "MAVSDK gRPC")):
        rows = res.get(key)
        if isinstance(rows, dict) and rows.get("error"):
            L.append(f"| {name} | - | {rows['error']} | | | | | | | |")
            continue
        for r in rows or []:
            if r.get("error"):
                L.append(f"| {name} | {r['target_hz']:g} | failed: {r['error'][:80]} | | | | | | | |")
                continue
            L.append(f"| {name} | {r['target_hz']:g} | {_f(r.get('achieved_hz'))} | {_f(r.get('deadline_miss_pct'), 2)} "
                     f"| {_f(r.get('latency_ms_p50'), 3)} | {_f(r.get('latency_ms_p99'), 3)} | {_f(r.get('unanswered_pct'), 1)} "
                     f"| {_f(r.get('period_jitter_ms_p99'), 3)} | {_f(r.get('telemetry_hz'))} | {_f(r.get('cpu_pct'))} | {_f(r.get('background_cpu_pct'))} |")
    rt = res.get("ratios", {})
    if rt:
        L += ["", "| ratio ours / MAVSDK | " + " | ".join(f"{x['target_hz']:g} Hz" for x in
                                                          (rt.get('mavsdk') or rt.get('mavsdk_grpc') or {}).get('per_rate', [])) + " | sustained |"]
        n = len((rt.get('mavsdk') or rt.get('mavsdk_grpc') or {}).get('per_rate', []))
        L.append("|---" * (n + 2) + "|")
        for key, name in (("mavsdk", "native"), ("mavsdk_grpc", "gRPC")):
            r = rt.get(key)
            if not r:
                continue
            L.append(f"| achieved rate vs {name} | " + " | ".join(_f(x['achieved_hz'], 2) for x in r['per_rate'])
                     + f" | {r['sustained_hz']['ours']:g} / {r['sustained_hz']['theirs']:g} Hz |")
            L.append(f"| p99 latency vs {name} | " + " | ".join(_f(x['latency_p99'], 2) for x in r['per_rate']) + " | |")
    L += ["", "| other rows | value |", "|---|---|"]
    cs = res.get("controller_step_us", {})
    if isinstance(cs.get("per_stage"), dict):
        for st, v in cs["per_stage"].items():
            L.append(f"| control tick (safety + sequencer + controller), {st} stage | p50 {_f(v.get('p50'))} us, "
                     f"p99 {_f(v.get('p99'))} us wall, p99 {_f(v.get('cpu_p99'))} us on the thread CPU clock "
                     f"(controller step alone: p50 {_f(v.get('controller_only_p50'))}, "
                     f"p99 {_f(v.get('controller_only_p99'))} us) |")
    elif cs.get("p50") is not None:
        L.append(f"| controller step | p50 {_f(cs.get('p50'))} us, p99 {_f(cs.get('p99'))} us |")
    else:
        L.append(f"| controller step | {cs.get('note') or cs.get('error', '-')} |")
    for k, v in (res.get("safety") or {}).items():
        if isinstance(v, float):
            L.append(f"| safety {k} | {v:.2f} |")
    for key in ("bench_ident", "bench_analyze", "bench_campaign"):
        row = res.get(key)
        if isinstance(row, dict) and row:
            L.append(f"| {key[6:]} | " + json.dumps(_clean(row), separators=(", ", ": "))[:600] + " |")
    rt = res.get("realtime") or {}
    for row in rt.get("fly") or []:
        L.append(f"| real-time deadlines, fly doublet_w at {row['target_hz']} Hz (< 1 % misses, rate within 3 %) | "
                 f"{_f(row.get('rate_hz'))} Hz, {_f(row.get('deadline_miss_pct'), 2)} % misses: **{row['verdict']}** |")
    if isinstance(rt.get("emulator_clock"), dict):
        ec = rt["emulator_clock"]
        L.append(f"| emulator in real time: simulated s per wall s (1 +- 0.3) | {_f(ec.get('sim_per_wall'), 3)}: "
                 f"**{ec.get('verdict')}** |")
    em = res.get("emulator") or {}
    for c in em.get("cases") or []:
        if isinstance(c, dict) and c.get("rtf") is not None:
            L.append(f"| emulator real-time factor in lockstep, physics {c.get('rate_hz', 0):g} Hz, controller "
                     f"{c.get('ctrl_hz', 0):g} Hz | x{_f(c['rtf'])} ({_f(c.get('sim_s'))} s simulated in {_f(c.get('wall_s'), 2)} s) |")
    for k, v in em.items():
        if isinstance(v, (int, float)):
            L.append(f"| emulator {k} | {_f(float(v), 2)} |")
        elif k in ("note", "error"):
            L.append(f"| emulator | {v} |")
    ls = res.get("long_sweep_lockstep") or {}
    if ls:
        if ls.get("note"):
            L.append(f"| long_sweep in lockstep | {ls['note']} |")
        elif ls.get("error"):
            L.append(f"| long_sweep in lockstep | failed: {ls['error']} |")
        else:
            L.append(f"| long_sweep in lockstep: wall time | {_f(ls.get('wall_s'))} s for {_f(ls.get('flight_s'))} s "
                     f"flown (x{_f(ls.get('realtime_factor'))}), outcome {ls.get('outcome')}, log {_f(ls.get('log_mb'), 2)} MB |")
            for fmt in ("csv", "mat"):
                if ls.get(f"export_{fmt}_s") is not None:
                    L.append(f"| `log export --format {fmt}` of that log | {_f(ls[f'export_{fmt}_s'], 2)} s |")
                elif ls.get(f"export_{fmt}_error"):
                    L.append(f"| `log export --format {fmt}` | failed: {ls[f'export_{fmt}_error']} |")
    for k, v in (res.get("flightlog") or {}).items():
        if isinstance(v, (int, float)):
            L.append(f"| flight log {k} | {_f(float(v), 2)} |")
        elif k in ("note", "error"):
            L.append(f"| flight log | {v} |")
    for k, v in (res.get("post_flight") or {}).items():
        if not isinstance(v, dict):
            L.append(f"| post-flight | {v} |")
            continue
        L.append(f"| {k} | " + (f"{_f(v.get('wall_s'), 2)} s" if v.get("wall_s") is not None else v.get("note", v.get("error", "-"))) + " |")
    sc = res.get("scaling") or {}
    if sc.get("loop_cpu"):
        L.append("| loop CPU vs rate (ours, % of one core; us per tick) | " + ", ".join(
            f"{x['target_hz']:g} Hz: {_f(x['cpu_pct'])} % ({_f(x['cpu_us_per_tick'], 0)} us)" for x in sc["loop_cpu"]) + " |")
    lf = sc.get("long_flight") or {}
    if lf:
        if lf.get("note"):
            L.append(f"| memory over a long real-time flight | {lf['note']} |")
        elif lf.get("error"):
            L.append(f"| memory, {lf['duration_s']:g} s real-time flight | failed: {lf['error']} |")
        else:
            L.append(f"| memory, {lf['duration_s']:g} s real-time flight at {lf['rate_hz']:g} Hz | RSS {_f(lf.get('rss_mb_start'))} MB"
                     f" -> {_f(lf.get('rss_mb_end'))} MB (growth {_f(lf.get('rss_growth_mb'), 1)} MB), CPU {_f(lf.get('cpu_pct'))} %,"
                     f" log {_f(lf.get('log_mb_per_min'), 2)} MB/min, outcome {lf.get('outcome')} |")
    for note in res.get("notes", []):
        L.append(f"\n{note}")
    return "\n".join(L)


# ---------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench", description="antx-offboard benchmark harness (issue 6)")
    p.add_argument("--rates", default=",".join(f"{r:g}" for r in RATES), help="closed-loop target rates [Hz]")
    p.add_argument("--duration", type=float, default=8.0, help="measured seconds per closed-loop run (default 8)")
    p.add_argument("--long-flight", type=float, default=60.0, metavar="S",
                   help="real-time flight for the memory row [s] (default 60; --full: 600)")
    p.add_argument("--full", action="store_true", help="the issue's full runs: 10-minute memory flight")
    p.add_argument("--skip", default="", help="comma list of sections to skip: control,closed_loop,mavsdk,"
                                              "mavsdk_grpc,emulator,realtime,ident,analyze,campaign,long_sweep,flightlog,post_flight,long_flight")
    p.add_argument("--quiet-wait", type=float, default=30.0, metavar="S",
                   help="before each real-time run, wait up to S s for the rest of the machine to be idle "
                        "(< 25 %% of a core; default 30, 0 = don't wait)")
    p.add_argument("--out", type=Path, default=BENCH / "results.json")
    args = p.parse_args(argv)
    if args.full:
        args.long_flight = 600.0
    rates = [float(x) for x in args.rates.split(",") if x]
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    t_all = time.monotonic()
    res: dict[str, Any] = {
        "machine": machine(), "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "command": "python -m bench " + " ".join(argv if argv is not None else sys.argv[1:]),
        "controller_step_us": {}, "closed_loop": [], "mavsdk": [], "mavsdk_grpc": [], "ratios": {},
        "notes": [],
    }

    def section(name: str, fn, *a):
        if name in skip:
            return {"note": "skipped (--skip)"}
        log(f"{name} ...")
        t0 = time.monotonic()
        try:
            return fn(*a)
        except Exception as e:  # one failing row never loses the others
            log(f"{name} failed: {type(e).__name__}: {e}")
            return {"error": f"{type(e).__name__}: {e}"}
        finally:
            log(f"{name} done in {time.monotonic() - t0:.1f} s")

    res["controller_step_us"] = section("control", controller_step)
    res["safety"] = section("control", lambda: _module_row("bench_safety"))
    why_no_tap = tap_available()
    if why_no_tap:
        res["notes"].append(f"Closed-loop rows skipped: {why_no_tap}.")
    else:
        gp_fail: list[str] = []
        gpy = None
        if "mavsdk_grpc" not in skip:
            gpy = grpc_python(gp_fail)
        for client, key in (("antx", "closed_loop"), ("mavsdk", "mavsdk"), ("mavsdk_grpc", "mavsdk_grpc")):
            if key in skip:
                continue
            if client == "mavsdk_grpc" and gpy is None:
                res[key] = {"error": "mavsdk-grpc unavailable: " + "; ".join(gp_fail)}
                continue
            rows = []
            for hz in rates:
                row = section(f"{key} {hz:g} Hz", closed_loop_run, client, hz, args.duration, gpy, args.quiet_wait)
                row.setdefault("target_hz", hz)
                rows.append(row)
                log(f"  -> achieved {_f(row.get('achieved_hz'))} Hz, misses {_f(row.get('deadline_miss_pct'), 2)} %, "
                    f"p99 {_f(row.get('latency_ms_p99'), 3)} ms, cpu {_f(row.get('cpu_pct'))} % {row.get('error', '')}")
            res[key] = rows
        for key in ("mavsdk", "mavsdk_grpc"):
            if isinstance(res.get(key), list) and res[key] and res["closed_loop"]:
                res["ratios"][key] = ratios(res["closed_loop"], res[key])
    res["emulator"] = section("emulator", lambda: _module_row("bench_emulator"))
    # the real-time deadline checks that used to be tests (bench/bench_realtime.py)
    res["realtime"] = section("realtime", lambda: _module_row("bench_realtime"))
    # identification time vs log length, analysis time vs samples, closed-loop campaigns
    for key in ("ident", "analyze", "campaign"):
        if (BENCH / f"bench_{key}.py").exists():
            res[f"bench_{key}"] = section(key, lambda key=key: _module_row(f"bench_{key}"))
    ls = section("long_sweep", lockstep_long_sweep)
    res["long_sweep_lockstep"] = {k: v for k, v in ls.items() if not k.startswith("_")}
    res["flightlog"] = section("flightlog", lambda: _flightlog_row(10.0 if args.full else 2.0))
    res["post_flight"] = section("post_flight", post_flight, ls.get("_log"))
    res["scaling"] = {
        "loop_cpu": [{"target_hz": r["target_hz"], "cpu_pct": r.get("cpu_pct"),
                      "cpu_us_per_tick": (r["cpu_pct"] / 100.0 / r["achieved_hz"] * 1e6)
                      if r.get("cpu_pct") and r.get("achieved_hz") else None}
                     for r in res["closed_loop"] if isinstance(r, dict)] if isinstance(res["closed_loop"], list) else [],
        "long_flight": section("long_flight", long_flight, args.long_flight, 250.0, args.quiet_wait),
    }
    res["total_s"] = time.monotonic() - t_all
    clean = _clean(res)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(clean, indent=2) + "\n")
    print(table(clean))
    log(f"wrote {args.out} in {res['total_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
