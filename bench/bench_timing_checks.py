"""Wall-clock checks that used to be asserted in the test suite (tests/test_fly_e2e.py,
tests/test_emulator_link.py): on a loaded machine they are benchmarks, not tests.

- link loss: the daemon's stale-telemetry event comes within the configured 0.3 s (+ one
  watchdog period, 0.05 s) of wall time after the last ATTITUDE before a 3 s drop (real time,
  ``fly --fault drop:14:3``);
- kill -9: the killed daemon's flight-log writer flushed data up to within 1.5 s of the kill
  (it flushes every second);
- the emulator in real time: two 1 Hz HEARTBEATs are at least 0.7 s of wall time apart.

Every run uses free ports for both emulator links (never 14540 / 14550).
Run: ``python -m bench.bench_timing_checks`` (one line per check, exit 1 on a MISS); ``run()``
returns the figures as a dict.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

STALE_MAX_S = 0.3 + 0.05
FLUSH_MAX_S = 1.5
HEARTBEAT_MIN_S = 0.7


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _fly_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "antx_offboard", "fly", *args, "--gcs-port", str(_free_port())]


def _messages(path: Path) -> dict[str, list[tuple[int, int, Any]]]:
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, int, Any]]] = {}
    with open(path, "rb") as f:
        for _s, ch, m in make_reader(f).iter_messages():
            try:
                data = json.loads(m.data)
            except ValueError:
                data = m.data
            out.setdefault(ch.topic, []).append((m.log_time, m.publish_time, data))
    return out


def stale_detection_s() -> float | None:
    """Wall seconds from the last ATTITUDE before the drop to the stale-telemetry event."""
    with tempfile.TemporaryDirectory() as d:
        p = subprocess.run(_fly_cmd("--experiment", "doublet_u", "--fault", "drop:14:3", "--no-land",
                                    "--json", "--log-dir", d),
                           check=False, capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)
        try:
            log = _messages(Path(json.loads(p.stdout)["log"]))
        except (ValueError, KeyError):
            return None
        ev = log.get("/safety/event")
        if not ev:
            return None
        last = max(lt for lt, _p, _m in log["/vehicle/attitude"] if lt < ev[0][0])
        return (ev[0][0] - last) / 1e9


def kill_flush_s() -> float | None:
    """Wall seconds between a kill -9 of the daemon mid-flight and the last message in its log."""
    with tempfile.TemporaryDirectory() as d:
        proc = subprocess.Popen(_fly_cmd("--experiment", "long_sweep", "--lockstep", "--log-dir", d),
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                text=True)
        emu_pid = None
        assert proc.stderr is not None
        for line in proc.stderr:
            if "started bundled emulator (pid" in line:
                emu_pid = int(line.split("(pid ")[1].split(",")[0])
            if "long_sweep: excite" in line:
                break
        t_kill = time.time_ns()
        proc.kill()
        proc.wait(10)
        if emu_pid is not None:
            try:
                os.kill(emu_pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        from antx_offboard.flightlog.reader import open_log

        paths = list(Path(d).glob("*.mcap"))
        if not paths:
            return None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with open_log(paths[0]) as r:
                if r.complete:
                    break
            time.sleep(0.05)  # polling the writer process, which completes the file
        last = max(lt for msgs in _messages(paths[0]).values() for lt, _p, _m in msgs)
        return (t_kill - last) / 1e9


def heartbeat_spacing_s() -> float:
    """Wall seconds between two consecutive HEARTBEATs of a real-time emulator."""
    from pymavlink.dialects.v20 import common as mavlink2

    from antx_offboard.emulator import EmulatorConfig, EmulatorThread

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(3.0)
    cfg = EmulatorConfig(offboard_port=sock.getsockname()[1], gcs_port=_free_port(), bind_offboard_port=0,
                         bind_gcs_port=0)
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    times: list[float] = []
    with EmulatorThread(cfg):
        while len(times) < 3:
            data = sock.recv(65536)
            now = time.monotonic()
            if any(m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 for m in mav.parse_buffer(data) or []):
                times.append(now)
    sock.close()
    return times[2] - times[1]


def run() -> dict[str, Any]:
    stale, flush, hb = stale_detection_s(), kill_flush_s(), heartbeat_spacing_s()
    return {
        "stale_detection_s": stale, "stale_ok": stale is not None and stale < STALE_MAX_S,
        "kill_flush_s": flush, "kill_flush_ok": flush is not None and 0 <= flush < FLUSH_MAX_S,
        "heartbeat_spacing_s": hb, "heartbeat_ok": hb > HEARTBEAT_MIN_S,
    }


def main() -> int:
    r = run()
    rows = [("stale telemetry detected after the last sample", r["stale_detection_s"], f"< {STALE_MAX_S:g} s",
             r["stale_ok"]),
            ("kill -9: log data up to before the kill", r["kill_flush_s"], f"< {FLUSH_MAX_S:g} s", r["kill_flush_ok"]),
            ("emulator HEARTBEAT spacing (real time)", r["heartbeat_spacing_s"], f"> {HEARTBEAT_MIN_S:g} s",
             r["heartbeat_ok"])]
    for name, value, bound, ok in rows:
        shown = "n/a" if value is None else f"{value:.3f} s"
        print(f"{'ok  ' if ok else 'MISS'} {name}: {shown} ({bound})")
    return 0 if all(ok for *_x, ok in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
