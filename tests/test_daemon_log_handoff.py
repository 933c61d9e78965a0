"""The daemon hands its flight log over once per tick: a short lockstep flight in process
(the bundled emulator as a child, free ports) with the hand-off frames counted."""

from __future__ import annotations

import asyncio
import gc
import socket
from dataclasses import replace
from pathlib import Path

from antx_offboard.files import load_config, load_experiment, load_model
from antx_offboard.flightlog import writer as flightlog_writer
from antx_offboard.flightlog.reader import open_log
from antx_offboard.paths import default_model_path
from antx_offboard.runtime.daemon import Daemon, FlyOptions


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_flight_hands_its_log_over_once_per_tick(tmp_path: Path, monkeypatch):
    frames: list[int] = []  # messages per frame handed to the writer process
    send = flightlog_writer.FlightLog._send

    def counting(self, frame, count):
        if count:
            frames.append(count)
        return send(self, frame, count)

    monkeypatch.setattr(flightlog_writer.FlightLog, "_send", counting)
    exp = tmp_path / "short_doublet.yaml"  # a 2.5 s experiment keeps the flight short
    exp.write_text("name: short_doublet\ndescription: hand-off test\naxis: longitudinal\n"
                   "channel: u\ninjection: reference\nsignal: {type: doublet, pulse_s: 0.5}\n"
                   "amplitude: 0.3\nsettle_s: 0.5\nrecover_s: 1.0\n")
    cfg = load_config(None)
    opts = FlyOptions(
        config=replace(cfg, controller=replace(cfg.controller, rate_hz=100.0)), model=load_model(default_model_path()),
        model_path=str(default_model_path()), experiment=load_experiment(str(exp)), connect=None,
        takeoff=True, land=False, altitude_m=2.0, lockstep=True, log_dir=tmp_path,
        emulator_args=("--seed", "1", "--gcs-port", str(_free_udp_port())), display=False,
        emulator_model=str(default_model_path()),
    )
    daemon = Daemon(opts)
    summary = asyncio.run(daemon.run())
    assert summary["outcome"] == "completed", summary
    ticks = summary["loop"]["ticks"]
    # the collector ran between ticks in flight (gcpolicy.py) and is back as it was
    assert gc.isenabled() and gc.get_freeze_count() == 0 and not daemon.gc.active
    with open_log(summary["log"]) as r:
        assert r.complete and r.corrupt is None
        written = r.message_count()
        commands = r.message_count("/command")
        rx = r.message_count("/mavlink/rx")
    assert commands > 200 and rx >= commands
    # every logged message went over in a frame (the summary at finish() too)
    assert sum(frames) == written
    # message by message that was one frame each; now at most one per received datagram, which
    # is one per tick while the loop streams (a tick answers a datagram and commits with it)
    assert len(frames) <= rx + 20, (len(frames), rx)
    assert written / len(frames) > 5.0, (written, len(frames), ticks)
