"""Helpers for end-to-end tests: the real `antx-offboard fly` and `emulate` as processes over UDP.

No sleeps as synchronisation: every wait reads a pipe or a socket with a time-out.
"""

from __future__ import annotations

import asyncio
import json
import os
import selectors
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2  # a third-party GCS client, not our link

from antx_offboard.runtime.embedded import EmbeddedEmulator

ENV = dict(os.environ, PYTHONUNBUFFERED="1")


#: PX4 SITL's offboard and ground-station ports: no test sends there (tests/conftest.py guards)
PX4_PORTS = (14540, 14550)


def free_udp_port() -> int:
    """A localhost UDP port nobody is bound to right now (the kernel's pick), never 14540 / 14550."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in PX4_PORTS:
            return port


def short_doublet(directory: Path) -> str:
    """A 3 s velocity doublet experiment file in ``directory`` (the shortest NDI flight)."""
    path = directory / "short_doublet.yaml"
    path.write_text("name: short_doublet\naxis: longitudinal\nchannel: u\ninjection: reference\n"
                    "trim: hover_hold\nsignal:\n  type: doublet\n  pulse_s: 0.5\namplitude: 0.3\n"
                    "settle_s: 0.5\nrecover_s: 1.0\n")
    return str(path)


def fly_cmd(*args: str) -> list[str]:
    if "--connect" not in args and "--gcs-port" not in args:
        # the bundled emulator's ground-station link: a free port, never a developer's 14550
        args = (*args, "--gcs-port", str(free_udp_port()))
    return [sys.executable, "-m", "antx_offboard", "fly", *args]


@dataclass
class FlyResult:
    returncode: int
    summary: dict[str, Any]
    stderr: str


def run_fly(*args: str, timeout_s: float = 300.0, log_dir: Path) -> FlyResult:
    p = subprocess.run(fly_cmd(*args, "--json", "--log-dir", str(log_dir)), capture_output=True, text=True,
                       timeout=timeout_s, env=ENV, stdin=subprocess.DEVNULL)
    try:
        summary = json.loads(p.stdout) if p.stdout.strip() else {}
    except ValueError:
        summary = {"_stdout": p.stdout}
    return FlyResult(p.returncode, summary, p.stderr)


class LineReader:
    """Read a child's pipe line by line with a time-out (selectors, no threads)."""

    def __init__(self, stream: Any) -> None:
        self.stream = stream
        self.sel = selectors.DefaultSelector()
        self.sel.register(stream, selectors.EVENT_READ)
        self.buf = b""
        self.lines: list[str] = []

    def wait_for(self, needle: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        for line in self.lines:
            if needle in line:
                return line
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"{needle!r} not seen in {timeout_s} s; got: {self.lines[-5:]}")
            if not self.sel.select(left):
                continue
            chunk = os.read(self.stream.fileno(), 65536)
            if not chunk:
                raise EOFError(f"stream closed before {needle!r}; got: {self.lines[-5:]}")
            self.buf += chunk
            *done, self.buf = self.buf.split(b"\n")
            for raw in done:
                line = raw.decode(errors="replace")
                self.lines.append(line)
                if needle in line:
                    return line


class EmulatorProcess:
    """`antx-offboard emulate` as a separate process, started by the one launcher
    (antx_offboard.runtime.embedded.EmbeddedEmulator) on a private event loop: a blocking
    wrapper for tests. Its offboard link sends to ``offboard_port``, its GCS link to
    ``gcs_port`` (both required: free ports, never a developer's 14540 / 14550); both links
    listen on free ports (``bound_port``)."""

    def __init__(self, offboard_port: int, gcs_port: int, args: tuple[str, ...] = (), *,
                 stdin: bool = False, ready_timeout_s: float = 30.0, bind_offboard_port: int = 0,
                 bind_gcs_port: int = 0) -> None:
        # bind ports 0: free ports; fixed ones for a vehicle that restarts on the same address
        self.emb = EmbeddedEmulator(tuple(args), ready_timeout_s=ready_timeout_s,
                                    offboard_port=offboard_port, gcs_port=gcs_port,
                                    bind_offboard_port=bind_offboard_port,
                                    bind_gcs_port=bind_gcs_port, stdin=stdin)
        self._loop = asyncio.new_event_loop()

    def _run(self, coro: Any) -> Any:
        return self._loop.run_until_complete(coro)

    def start(self) -> EmulatorProcess:
        self._run(self.emb.start())
        return self

    @property
    def ready(self) -> dict[str, Any]:
        return self.emb.ready or {}

    @property
    def pid(self) -> int:
        return int(self.emb.pid or 0)

    def bound_port(self, link: str) -> int:
        return self.emb.bound_port(link)

    @property
    def gcs_bind_port(self) -> int:
        return self.emb.bound_port("gcs")

    def send_line(self, line: str) -> None:
        self._run(self.emb.send_line(line))

    def read_json(self, timeout_s: float = 10.0) -> Any:
        return self._run(self.emb.read_json(timeout_s))

    def wait(self, timeout_s: float = 15.0) -> tuple[int, str, str]:
        """Wait for it to exit by itself: (return code, rest of stdout, stderr)."""
        return self._run(self.emb.wait(timeout_s))

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 10.0) -> int | None:
        """Signal it and wait (SIGKILL after ``timeout_s``); its return code."""
        return self._run(self.emb.stop(timeout_s, sig))

    def close(self) -> None:
        """Stop it if it still runs, and close the private event loop."""
        if not self._loop.is_closed():
            self.stop(signal.SIGKILL)
            self._loop.close()

    def __del__(self) -> None:
        if not self._loop.is_closed() and (self.emb.proc is None or self.emb.proc.returncode is not None):
            self._loop.close()

    def __enter__(self) -> EmulatorProcess:  # noqa: PYI034
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
        self.close()


class Gcs:
    """A ground station on the emulator's GCS link, written with pymavlink's generated codec."""

    def __init__(self, port: int, emulator_gcs_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.peer = ("127.0.0.1", emulator_gcs_port)
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.statustexts: list[str] = []
        self.heartbeats: list[Any] = []

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def heartbeat(self) -> None:
        self.send(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))  # GCS, INVALID autopilot

    def set_mode(self, main: int, sub: int = 0) -> None:
        self.send(mavlink2.MAVLink_command_long_message(1, 1, 176, 0, 1, main, sub, 0, 0, 0, 0))

    def poll(self, timeout_s: float) -> list[Any]:
        self.sock.settimeout(timeout_s)
        try:
            data = self.sock.recv(65536)
        except TimeoutError:
            return []
        msgs = self.mav.parse_buffer(data) or []
        for m in msgs:
            if m.get_type() == "STATUSTEXT":
                self.statustexts.append(m.text)
            elif m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.heartbeats.append(m)
        return msgs

    def wait_statustext(self, needle: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        last_hb = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() - last_hb > 1.0:
                self.heartbeat()
                last_hb = time.monotonic()
            self.poll(0.1)
            for t in self.statustexts:
                if needle in t:
                    return t
        raise TimeoutError(f"STATUSTEXT {needle!r} not seen; got {self.statustexts[-5:]}")

    def close(self) -> None:
        self.sock.close()


def read_log(path: str | Path, topics: tuple[str, ...] | None = None) -> dict[str, list[Any]]:
    """Every message of a flight log by topic (only ``topics`` if given; every channel of the
    log is a key either way), decoded with the mcap library's own reader."""
    from mcap.reader import make_reader

    out: dict[str, list[Any]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is not None:
            for ch in summary.channels.values():
                out.setdefault(ch.topic, [])
        for _schema, channel, message in reader.iter_messages(topics=list(topics) if topics else None):
            data = message.data
            try:
                decoded = json.loads(data)
            except ValueError:
                decoded = data
            out.setdefault(channel.topic, []).append((message.log_time, message.publish_time, decoded))
    return out


#: Channels DESIGN.md's flight log lists (telemetry, reference, controller internals, commands,
#: excitation, phase, safety events (only when one happened), statistics, raw MAVLink).
CHANNELS = {"/vehicle/attitude", "/vehicle/local_position", "/vehicle/status", "/reference", "/controller",
            "/command", "/excitation", "/experiment/phase", "/stats/loop", "/stats/link", "/mavlink/rx",
            "/mavlink/tx", "/flight/summary"}

#: The stage each catalogue experiment is flown in end to end over UDP (once); the other stage
#: is flown in process (tests/test_fly_e2e.py). The sweeps and PRBS are the identification
#: flights of tests/test_ident_flights.py (torque, lockstep, external emulator).
UDP_STAGE = {"doublet_u": "rates", "doublet_v": "torque", "doublet_w": "rates", "yaw_doublet": "torque",
             "long_sweep": "torque", "lat_sweep": "torque", "dir_prbs": "torque", "vert_prbs": "torque"}


def check_catalogue_flight(s: dict[str, Any], experiment: str, output: str, *, landed: bool = False,
                           log: dict[str, list[Any]] | None = None) -> dict[str, list[Any]]:
    """What a completed catalogue flight of the real daemon shows in its summary ``s`` and log
    (read with the mcap library); returns the log."""
    assert s["outcome"] == "completed" and s["experiment"] == experiment and s["output"] == output, s
    assert s["safety_events"] == []
    if log is None:
        log = read_log(s["log"], ("/experiment/phase", "/command", "/vehicle/status"))
    assert CHANNELS <= set(log), CHANNELS - set(log)
    phases = [m[2]["phase"] for m in log["/experiment/phase"]]
    assert phases[-1] == "done" and {"settle", "excite", "recover"} <= set(phases)
    cmds = log["/command"]
    # take-off and climb under the baseline (rates), then the NDI in the stage asked for
    laws = [m[2]["law"] for m in cmds]
    assert laws[0] == "baseline" and "ndi" in laws and laws[laws.index("ndi"):].count("baseline") == 0
    assert all(m[2]["output"] == output for m in cmds if m[2]["law"] == "ndi")
    assert all(m[2]["output"] == "rates" for m in cmds if m[2]["law"] == "baseline")
    # the vehicle was flown in OFFBOARD, handed back to hold (and landed: disarmed)
    status = log["/vehicle/status"]
    modes = [m[2]["mode"] for m in status]
    assert "OFFBOARD" in modes and "AUTO.LOITER" in modes[modes.index("OFFBOARD"):]
    if landed:
        assert status[-1][2]["armed"] is False and status[-1][2]["mode"] == "AUTO.LAND"
    if s["tracking"]:
        (axis, m), = s["tracking"].items()
        # over the wire, with sensor noise and the emulator's rate loop: overshoot < 10 %
        assert m["overshoot_pct"] < 10.0, (axis, m)
        assert m["rise_time_s"] is not None and m["rise_time_s"] < 2.0, (axis, m)
    return log
