"""Real-time deadline checks: the wall-clock figures that used to be asserted in the test suite.

The suite only checks that a real-time flight completes and reports consistent loop statistics;
whether the loop meets its deadlines on *this* machine is measured here:

- ``fly --experiment doublet_w --rate HZ`` against the bundled emulator in real time, for
  100 and 250 Hz: achieved rate within 3 % of the target and deadline misses < 1 %;
- the emulator alone in real time: 1 Hz HEARTBEAT and simulated time advancing at wall speed
  (ratio within 30 %).

Run: ``python -m bench.bench_realtime`` (prints one line per check, exit 1 on a MISS), or as
the ``realtime`` row of ``python -m bench``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time

from bench.emulator import BenchEmulator, free_port

#: (target rate Hz) -> verdict bounds, the ones the suite asserted before they moved here
RATES = (100, 250)
RATE_TOL = 0.03
MISS_PCT_MAX = 1.0


def _fly(rate: int, log_dir: str) -> dict:
    cmd = [sys.executable, "-m", "antx_offboard", "fly", "--experiment", "doublet_w", "--rate", str(rate),
           "--no-land", "--json", "--log-dir", log_dir, "--gcs-port", str(free_port())]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)
    try:
        return json.loads(p.stdout)
    except ValueError:
        return {"outcome": "error", "stderr": p.stderr[-500:]}


def _emulator_clock(seconds: float = 3.0) -> dict:
    """Simulated seconds per wall second of a real-time emulator, read off its ATTITUDE time stamps."""
    import socket

    from pymavlink.dialects.v20 import common as mavlink2

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    emu = BenchEmulator(250.0, client_port=sock.getsockname()[1], seed=0).start()
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    first: tuple[float, float] | None = None
    last: tuple[float, float] | None = None
    hb = 0
    try:
        t_end = time.monotonic() + seconds + 5.0
        while time.monotonic() < t_end:
            try:
                data = sock.recv(65536)
            except TimeoutError:
                continue
            wall = time.monotonic()
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "ATTITUDE":
                    last = (wall, m.time_boot_ms / 1000.0)
                    first = first or last
                elif m.get_type() == "HEARTBEAT" and first is not None:
                    hb += 1
            if first and last and last[0] - first[0] >= seconds:
                break
    finally:
        emu.stop()
        sock.close()
    if not (first and last) or last[0] == first[0]:
        return {"sim_per_wall": None, "heartbeats": hb, "verdict": "MISS"}
    ratio = (last[1] - first[1]) / (last[0] - first[0])
    return {"sim_per_wall": ratio, "heartbeats": hb, "wall_s": last[0] - first[0],
            "verdict": "PASS" if abs(ratio - 1.0) <= 0.3 else "MISS"}


def run() -> dict:
    out: dict = {"fly": []}
    with tempfile.TemporaryDirectory() as d:
        for rate in RATES:
            s = _fly(rate, d)
            loop = s.get("loop", {})
            ok = (s.get("outcome") == "completed" and loop.get("rate_hz") is not None
                  and abs(loop["rate_hz"] - rate) <= RATE_TOL * rate
                  and loop.get("deadline_miss_pct") is not None and loop["deadline_miss_pct"] < MISS_PCT_MAX)
            out["fly"].append({"target_hz": rate, "outcome": s.get("outcome"), "rate_hz": loop.get("rate_hz"),
                               "deadline_miss_pct": loop.get("deadline_miss_pct"),
                               "latency_ms_p99": loop.get("latency_ms_p99"), "verdict": "PASS" if ok else "MISS"})
    out["emulator_clock"] = _emulator_clock()
    return out


if __name__ == "__main__":
    res = run()
    bad = 0
    for row in res["fly"]:
        print(f"fly {row['target_hz']:4d} Hz: {row['outcome']}, {row['rate_hz']} Hz, "
              f"misses {row['deadline_miss_pct']} % (< {MISS_PCT_MAX} %), p99 {row['latency_ms_p99']} ms: {row['verdict']}")
        bad += row["verdict"] != "PASS"
    ec = res["emulator_clock"]
    print(f"emulator real time: {ec['sim_per_wall']} simulated s per wall s, {ec['heartbeats']} heartbeats: {ec['verdict']}")
    bad += ec["verdict"] != "PASS"
    sys.exit(1 if bad else 0)
