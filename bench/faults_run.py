"""One run of the fault campaign: the real emulator and the real daemon over UDP, a ground station.

The harness starts ``antx-offboard emulate`` (bench/emulator.py's BenchEmulator, with its
control stdin) on free ports, binds a ground station on the emulator's GCS link (it records
every vehicle HEARTBEAT, STATUSTEXT and ATTITUDE time stamp; HEARTBEAT at 20 Hz and ATTITUDE at
50 Hz on that link only, so mode changes are timed to 50 ms), and runs
``python -m antx_offboard fly --connect ... --takeoff --no-land --json --log-dir DIR``.
Faults active the whole flight are ``emulate --fault`` arguments; a timed fault is sent on the
emulator's control stdin, and a signal to the ``fly`` process, ``lead_s`` of vehicle time after
the excitation starts (the daemon's STATUSTEXT "antx: <experiment> excite", forwarded to the
ground station). What it saw becomes a :class:`bench.faults_check.RunRecord`.
"""

from __future__ import annotations

import base64
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2  # a third-party GCS, not our link

from antx_offboard.runtime.embedded import EmbeddedEmulator
from antx_offboard.vocab import mode_name

from .emulator import ROOT, BenchEmulator, free_port
from .faults_cases import Case
from .faults_check import GcsRecord, LogDigest, RunRecord
from .procstats import _tree, json_objects

__all__ = ["SIH_MODEL", "read_log_digest", "run_case"]

SIH_MODEL = ROOT / "configs" / "models" / "sih_quadx.yaml"
M = mavlink2
_SETPOINT_IDS = (M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
                 M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED)


class _Emulator(BenchEmulator):
    """BenchEmulator with its control stdin open (``fault SPEC`` lines)."""

    def __init__(self, *a: Any, **kw: Any) -> None:
        super().__init__(*a, **kw)
        self._emu = EmbeddedEmulator(self._emu.args, ready_timeout_s=self._emu.ready_timeout_s, stdin=True)

    def send_line(self, line: str) -> None:
        self._call(self._emu.send_line(line))


class GroundStation:
    """A ground station on the emulator's GCS link (its own thread, blocking socket)."""

    def __init__(self, port: int, experiment: str) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.rec = GcsRecord()
        self.needle = f"{experiment} excite"
        self.excite_sim: float | None = None
        self.excited = threading.Event()
        self.failsafe = threading.Event()
        self._stop = threading.Event()
        self._peer: tuple[str, int] | None = None
        self._thread = threading.Thread(target=self._run, name="faults-gcs", daemon=True)

    def start(self, emulator_gcs_port: int) -> None:
        self._peer = ("127.0.0.1", emulator_gcs_port)
        self._thread.start()

    def sim_now(self) -> float | None:
        s = self.rec.samples
        return s[-1][1] if s else None

    def _send(self, msg: Any) -> None:
        if self._peer is not None:
            try:
                self.sock.sendto(msg.pack(self.mav), self._peer)
            except OSError:
                pass

    def _hello(self) -> None:
        self._send(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        for msgid, hz in ((M.MAVLINK_MSG_ID_HEARTBEAT, 20.0), (M.MAVLINK_MSG_ID_ATTITUDE, 50.0)):
            self._send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                      msgid, 1e6 / hz, 0, 0, 0, 0, 0))

    def _run(self) -> None:
        last = 0.0
        while not self._stop.is_set():
            if time.monotonic() - last > 1.0:
                last = time.monotonic()
                self._hello()
            try:
                data = self.sock.recv(65536)
            except (TimeoutError, OSError):
                continue
            now = time.time_ns()
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001, S112 - a GCS never dies of a bad frame
                continue
            for m in msgs:
                self._on(m, now)

    def _on(self, m: Any, now: int) -> None:
        t = m.get_type()
        if t == "ATTITUDE" and m.get_srcComponent() == 1:
            self.rec.samples.append((now, m.time_boot_ms / 1000.0))
        elif t == "HEARTBEAT" and m.get_srcComponent() == 1:
            armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            self.rec.heartbeats.append((now, mode_name(m.custom_mode), armed, m.system_status))
        elif t == "STATUSTEXT":
            text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            self.rec.texts.append((now, m.get_srcComponent(), text))
            if m.get_srcComponent() == 191 and self.needle in text and not self.excited.is_set():
                self.excite_sim = self.sim_now()
                self.excited.set()
            if m.get_srcComponent() == 1 and "Failsafe activated" in text:
                self.failsafe.set()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def read_log_digest(path: Path | None) -> LogDigest:
    """The checks' view of one flight log (antx_offboard.flightlog.reader, robust to a kill)."""
    from antx_offboard.errors import AntxError
    from antx_offboard.flightlog.reader import open_log

    if path is None or not path.exists():
        return LogDigest(False, error="no log file")
    try:
        with open_log(path) as lg:
            d = LogDigest(True, truncated=lg.truncated, topics=frozenset(lg.topics), last_ns=lg.last_log_time_ns)
            parser = M.MAVLink(None, 0, 0)
            parser.robust_parsing = True
            rx: dict[str, list[int]] = {"/vehicle/attitude": [], "/vehicle/local_position": []}
            for m in lg.iter_messages(["/safety/event", "/flight/summary", "/stats/link", "/mavlink/tx", *rx]):
                if m.topic in rx:
                    rx[m.topic].append(m.log_time_ns)
                elif m.topic == "/mavlink/tx":
                    raw = base64.b64decode(m.data["data_b64"])
                    for msg in parser.parse_buffer(raw) or []:
                        mid = msg.get_msgId()
                        if mid in _SETPOINT_IDS:
                            d.setpoints += 1
                            d.last_setpoint_ns = m.log_time_ns
                        elif mid == M.MAVLINK_MSG_ID_COMMAND_LONG and msg.command == M.MAV_CMD_DO_SET_MODE:
                            custom = (int(msg.param2) << 16) | (int(msg.param3) << 24)
                            d.mode_cmds.append((m.log_time_ns, mode_name(custom)))
                elif m.topic == "/safety/event":
                    d.events.append((m.log_time_ns, m.data.get("kind", ""), m.data.get("action", "")))
                elif m.topic == "/stats/link":
                    d.link_messages += 1
                    for k, val in m.data.items():
                        if k != "t_s" and isinstance(val, (int, float)):
                            d.link[k] = max(d.link.get(k, 0), val)
                else:
                    d.has_summary = True
            stale = [t for t, k, _a in d.events if k == "stale_telemetry"]
            if stale:
                # the silence the daemon saw: from the last sample before the event to the event
                ages = [stale[0] - max((t for t in ts if t <= stale[0]), default=stale[0]) for ts in rx.values()]
                d.stale_gap_s = max(ages) / 1e9
            return d
    except (AntxError, OSError, ValueError, KeyError) as exc:
        return LogDigest(False, error=f"{type(exc).__name__}: {exc}")


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def fly_command(case: Case, vehicle: str, experiment: str, port: int, log_dir: Path) -> list[str]:
    cmd = [sys.executable, "-m", "antx_offboard", "fly", "--experiment", experiment,
           "--connect", f"udpin://127.0.0.1:{port}", "--takeoff", "--no-land", "--json",
           "--log-dir", str(log_dir)]
    if case.clock == "lockstep":
        cmd.append("--lockstep")
    if vehicle == "sih_quadx":
        cmd += ["--model", str(SIH_MODEL)]     # the model that fits it (README, not the ANT-X)
    return cmd


def run_case(case: Case, vehicle: str, workdir: Path, experiment: str = "doublet_u",
             timeout_s: float = 120.0, seed: int = 1) -> RunRecord:
    """Fly ``experiment`` on ``vehicle`` with ``case``'s fault; everything the checks need."""
    workdir.mkdir(parents=True, exist_ok=True)
    log_dir = workdir / "logs"
    client_port, gcs_port = free_port(), free_port()
    extra = ["--gcs-port", str(gcs_port), "--control-stdin", "--vehicle", vehicle]
    for f in case.faults:
        extra += ["--fault", f]
    rec = RunRecord(case, vehicle, exit_code=None)
    gcs = GroundStation(gcs_port, Path(experiment).stem)
    emu = _Emulator(250.0, lockstep=case.clock == "lockstep", client_port=client_port, extra=tuple(extra),
                    seed=seed)
    t0 = time.monotonic()
    proc: subprocess.Popen | None = None
    seen: set[int] = set()
    try:
        emu.start()
        gcs.start(int(emu.ready["gcs"]["bind"][1]))
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        path = env.get("PYTHONPATH", "")
        if str(ROOT) not in path.split(os.pathsep):
            env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), path) if p)
        with open(workdir / "fly.out", "wb") as out, open(workdir / "fly.err", "wb") as err:
            proc = subprocess.Popen(fly_command(case, vehicle, experiment, client_port, log_dir),
                                    stdout=out, stderr=err, stdin=subprocess.DEVNULL, env=env)
            deadline = t0 + timeout_s
            if case.triggered:
                _inject(case, rec, gcs, emu, proc, seen, deadline)
            while proc.poll() is None and time.monotonic() < deadline:
                seen.update(_tree(proc.pid)[1:])
                try:
                    proc.wait(0.25)
                except subprocess.TimeoutExpired:
                    pass
            if proc.poll() is None:
                rec.hung = True
                seen.update(_tree(proc.pid)[1:])
                proc.kill()
                proc.wait(5.0)
            rec.exit_code = proc.returncode
        # the vehicle after the daemon: PX4's failsafe after a kill, else the mode it was left in
        if case.signal == "SIGKILL":
            gcs.failsafe.wait(8.0)
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            time.sleep(0.05)
        rec.leftover_pids = sorted(p for p in seen if _alive(p))
        for p in rec.leftover_pids:       # our own children only, by pid
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
    except Exception as exc:  # noqa: BLE001 - a harness failure is recorded, the campaign goes on
        rec.harness_error = f"{type(exc).__name__}: {exc}"
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(5.0)
    finally:
        try:
            emu.stop()
        except Exception as exc:  # noqa: BLE001
            rec.harness_error = rec.harness_error or f"emulator stop: {exc}"
        gcs.stop()
    rec.wall_s = time.monotonic() - t0
    rec.gcs = gcs.rec
    stats = [ln for ln in emu.lines() if ln.get("event") == "stats"]
    if stats:
        rec.emulator_final = stats[-1].get("vehicle")
    rec.stderr = (workdir / "fly.err").read_text(errors="replace") if (workdir / "fly.err").exists() else ""
    objs = json_objects((workdir / "fly.out").read_text(errors="replace")) if (workdir / "fly.out").exists() else []
    rec.summary = objs[-1] if objs else None
    log_path = Path(rec.summary["log"]) if rec.summary and rec.summary.get("log") else None
    if log_path is None:
        logs = sorted(log_dir.glob("*.mcap")) if log_dir.exists() else []
        log_path = logs[-1] if logs else None
    rec.log = read_log_digest(log_path)
    return rec


def _inject(case: Case, rec: RunRecord, gcs: GroundStation, emu: _Emulator, proc: subprocess.Popen,
            seen: set[int], deadline: float) -> None:
    """Wait for the excitation, then inject the timed fault or send the signal."""
    while not gcs.excited.wait(0.25):
        seen.update(_tree(proc.pid)[1:])
        if proc.poll() is not None or time.monotonic() > deadline:
            rec.harness_error = "the excitation never started (no 'excite' STATUSTEXT)"
            return
    t_ex = gcs.excite_sim if gcs.excite_sim is not None else (gcs.sim_now() or 0.0)
    if case.timed is not None:
        t = t_ex + case.lead_s
        spec = case.timed.format(t=f"{t:.3f}")
        rec.onset_sim_s = round(t, 3)
        rec.onset_ns = time.time_ns()
        emu.send_line(f"fault {spec}")
        return
    while (gcs.sim_now() or 0.0) < t_ex + case.lead_s:
        if proc.poll() is not None or time.monotonic() > deadline:
            rec.harness_error = "fly ended before the signal was due"
            return
        time.sleep(0.002)
    seen.update(_tree(proc.pid)[1:])
    rec.onset_ns = time.time_ns()
    proc.send_signal(signal.SIGTERM if case.signal == "SIGTERM" else signal.SIGKILL)
