"""End-to-end: a flood of garbage at both ends of the offboard link while the daemon engages.

The real `fly` daemon against the real emulator over UDP in lockstep; a thread blasts random
bytes and corrupt MAVLink frames (bit flips, cut frames, broken CRCs, other system ids, an
unknown message id) at the daemon's port and at the emulator's offboard port from the start
until OFFBOARD is engaged. Before the fix the daemon's udpin socket answered whoever sent last,
so the garbage sender took DO_SET_MODE and the setpoints away from the vehicle (one run in
three gave up after 4 tries under load).
"""

from __future__ import annotations

import json
import random
import socket
import subprocess
import threading
from pathlib import Path

from e2e import ENV, EmulatorProcess, LineReader, fly_cmd, free_udp_port
from pymavlink.dialects.v20 import common as mavlink


def _frames(rng: random.Random) -> tuple[list[bytes], list[bytes]]:
    """(corrupt frames, valid frames from another system): what a faulty or hostile sender puts
    on the wire; none is a valid frame from the vehicle."""
    mav = mavlink.MAVLink(None, 1, 1)
    gcs = mavlink.MAVLink(None, 42, 190)
    bad, other = [], []
    for k in range(64):
        mav.seq = gcs.seq = k
        att = bytearray(mavlink.MAVLink_attitude_message(k, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav))
        flipped = bytearray(att)
        flipped[rng.randrange(10, len(att) - 2)] ^= 1 << rng.randrange(8)   # CRC-16: caught
        bad += [bytes(att[:-1]) + bytes([att[-1] ^ 0x5A]), bytes(flipped),
                bytes(att[:rng.randrange(1, len(att) - 1)]),
                bytes([0xFD, 2, 0, 0, k, 1, 1, 0xEF, 0xBE, 0x00, 0xAA, 0xBB, 0x12, 0x34])]
        # another system's telemetry, and its mode command to the vehicle: not the daemon's
        other += [mavlink.MAVLink_attitude_message(k, 0.0, 0.0, 0.0, 0, 0, 0).pack(gcs),
                  mavlink.MAVLink_command_long_message(1, 1, 176, 0, 1, 4, 3, 0, 0, 0, 0).pack(gcs)]
    return bad, other


class Blaster:
    """A thread sending garbage datagrams until stopped (bursts of 20 per port paced by 2 ms
    waits on the stop event, up to ~10000 datagrams per second per port; at this rate the
    old udpin, which answered whoever sent last, lost DO_SET_MODE): random bytes and corrupt frames to every port,
    plus valid frames from another system to ``daemon_port`` (at the vehicle they would be
    commands from a ground station, which only signing keeps out)."""

    def __init__(self, daemon_port: int, emulator_port: int) -> None:
        self.ports = (daemon_port, emulator_port)
        self.sent = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _garbage(self, rng: random.Random, frames: list[bytes]) -> bytes:
        if rng.random() < 0.4:
            return rng.randbytes(rng.randint(1, 300))
        data = b"".join(rng.choice(frames) for _ in range(rng.randint(1, 4)))
        return rng.randbytes(rng.randint(1, 40)) + data if rng.random() < 0.3 else data

    def _run(self) -> None:
        rng = random.Random(14)
        bad, other = _frames(rng)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            while not self.stop.is_set():
                for _ in range(20):
                    for port, frames in ((self.ports[0], bad + other), (self.ports[1], bad)):
                        try:
                            s.sendto(self._garbage(rng, frames), ("127.0.0.1", port))
                            self.sent += 1
                        except OSError:
                            pass
                self.stop.wait(0.002)

    def __enter__(self) -> Blaster:  # noqa: PYI034
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5)


def test_a_garbage_flood_during_engage_does_not_stop_the_flight(tmp_path: Path):
    ours, gcs_port = free_udp_port(), free_udp_port()
    emu = EmulatorProcess(ours, gcs_port, ("--lockstep", "--seed", "3", "--control-stdin"),
                          stdin=True).start()
    proc = None
    try:
        with Blaster(ours, emu.bound_port("offboard")) as blaster:
            proc = subprocess.Popen(
                fly_cmd("--experiment", "doublet_u", "--connect", f"udpin://127.0.0.1:{ours}",
                        "--takeoff", "--lockstep", "--no-land", "--log-dir", str(tmp_path), "--json"),
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, env=ENV)
            LineReader(proc.stderr).wait_for("OFFBOARD engaged", 180.0)
        out, err = proc.communicate(timeout=300)
        emu.send_line("stop")           # the emulator prints its counters as it exits
        _rc, emu_out, _err = emu.wait(60)
        stats = [json.loads(ln) for ln in emu_out.splitlines() if ln.startswith("{")][-1]
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
        emu.stop()
        emu.close()
    summary = json.loads(out)
    assert blaster.sent > 1000
    assert proc.returncode == 0 and summary["outcome"] == "completed", (summary, err[-2000:])
    link = summary["link"]
    # the garbage is counted, each kind under its own name, and none of it was passed on
    assert link["bad_data"] > 0 and link["bad_crc"] > 0, link
    assert link["other_sysid"] > 0 and link["unknown_id"] > 0, link
    assert link["received"] == sum(link[k] for k in (
        "accepted", "unknown_id", "other_sysid", "duplicate", "out_of_order", "bad_value",
        "time_backwards")), link
    off = stats["links"]["offboard"]
    assert off["rx_bad_crc"] > 0 and off["rx_bad_data"] > 0 and off["rx_unknown_id"] > 0, off
    assert off["setpoints"] > 1000, off
