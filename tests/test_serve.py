"""``antx-offboard serve``: the service cycle against the emulator, its MAVLink component
(compid 191: HEARTBEAT, parameters, STATUSTEXT), its Unix socket, sd_notify and the unit files;
and ``--live`` argument checks shared with ``fly``."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize("argv", [["--live-port", "9000"], ["--live-host", "0.0.0.0"]])
def test_live_host_or_port_without_live_is_a_one_line_error(argv):
    r = subprocess.run([sys.executable, "-m", "antx_offboard", "fly", "-e", "doublet_u", *argv],
                       check=False, capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert lines == ["antx-offboard: error: --live-host/--live-port need --live"]


# --------------------------------------------------------------------------- helpers

import asyncio
import socket
import struct
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

from pymavlink.dialects.v20 import common as M

from antx_offboard.files import experiment_names, load_config, load_model
from antx_offboard.paths import default_model_path
from antx_offboard.runtime.service import (
    ServeOptions,
    Service,
)

OFFBOARD = 6 << 16
LOITER = (4 << 16) | (3 << 24)
POSCTL = 3 << 16
TAKEOFF = (4 << 16) | (2 << 24)


def _free_udp_ports(n: int) -> list[int]:
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


class Emulator:
    """``antx-offboard emulate --lockstep`` as a child process on fixed ports."""

    def __init__(self, ports: dict[str, int]) -> None:
        self.ports = ports
        self.proc: subprocess.Popen | None = None

    def start(self) -> Emulator:
        p = self.ports
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "antx_offboard", "emulate", "--lockstep", "--lockstep-timeout", "0.2",
             "--offboard-port", str(p["offboard"]), "--bind-offboard-port", str(p["bind_offboard"]),
             "--gcs-port", str(p["gcs"]), "--bind-gcs-port", str(p["bind_gcs"]), "--seed", "1"],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, text=True)
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if '"ready"' in line:
                return self
        raise AssertionError("emulator exited before it was ready")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(2)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None


class Gcs:
    """A ground station on the emulator's GCS port (pymavlink, reader thread, 1 Hz HEARTBEAT)."""

    def __init__(self, port: int, remote: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.1)
        self.remote = ("127.0.0.1", remote)
        self.mav = M.MAVLink(None, 255, 190)
        self.parser = M.MAVLink(None, 0, 0)
        self.parser.robust_parsing = True
        self.msgs: list = []
        self.cond = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        last_hb = 0.0
        while not self._stop:
            if time.monotonic() - last_hb >= 1.0:
                last_hb = time.monotonic()
                self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
            try:
                data = self.sock.recv(65536)
            except (TimeoutError, OSError):
                continue
            got = [m for m in (self.parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
            if got:
                with self.cond:
                    self.msgs.extend(got)
                    self.cond.notify_all()

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.remote)

    def mark(self) -> int:
        with self.cond:
            return len(self.msgs)

    def wait(self, pred, timeout: float, since: int = 0, what: str = "message"):
        end = time.monotonic() + timeout
        i = since
        with self.cond:
            while True:
                while i < len(self.msgs):
                    m = self.msgs[i]
                    i += 1
                    if pred(m):
                        return m
                left = end - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
                self.cond.wait(left)

    def since(self, since: int, pred) -> list:
        with self.cond:
            return [m for m in self.msgs[since:] if pred(m)]

    def command(self, cmd: int, *params: float, timeout: float = 5.0):
        k = self.mark()
        p = list(params) + [0.0] * (7 - len(params))
        self.send(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))
        return self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout, k,
                         f"COMMAND_ACK {cmd}")

    def set_mode(self, custom_mode: int):
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return self.command(M.MAV_CMD_DO_SET_MODE, 1, main, sub)

    def vehicle_hb(self, pred, timeout: float, since: int = 0, what: str = "vehicle HEARTBEAT"):
        return self.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and pred(m),
                         timeout, since, what)

    def text(self, pred, timeout: float, since: int = 0, what: str = "STATUSTEXT"):
        return self.wait(lambda m: m.get_type() == "STATUSTEXT" and m.get_srcComponent() == 191
                         and pred(m.text), timeout, since, what)

    def param(self, pred, timeout: float, since: int, what: str):
        return self.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.get_srcComponent() == 191 and pred(m),
                         timeout, since, what)

    def close(self) -> None:
        self._stop = True
        self._thread.join(2)
        self.sock.close()


class Running:
    """The service in a thread with its own event loop."""

    def __init__(self, svc: Service) -> None:
        self.svc = svc
        self.loop: asyncio.AbstractEventLoop | None = None
        self.error: BaseException | None = None
        self.started = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        assert self.started.wait(10)

    def _run(self) -> None:
        async def main() -> None:
            self.loop = asyncio.get_running_loop()
            self.started.set()
            await self.svc.run_service()

        try:
            asyncio.run(main())
        except BaseException as exc:  # noqa: BLE001 - surfaced by stop()
            self.error = exc
            self.started.set()

    def call(self, fn):
        assert self.loop is not None
        fut = asyncio.run_coroutine_threadsafe(_call(fn), self.loop)
        return fut.result(5)

    def stop(self) -> None:
        if self.loop is not None and self.thread.is_alive():
            self.loop.call_soon_threadsafe(self.svc.stop_event.set)
        self.thread.join(20)
        assert not self.thread.is_alive()
        if self.error is not None:
            raise self.error


async def _call(fn):
    return fn()


def _wait_for(pred, timeout: float, what: str) -> None:
    """Poll a condition of the service's state (read-only) with a time-out."""
    end = time.monotonic() + timeout
    ev = threading.Event()
    while not pred():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        ev.wait(0.02)


def _options(tmp: Path, ports: dict[str, int], **kw) -> ServeOptions:
    cfg = load_config(None)
    cfg = replace(cfg, log=replace(cfg.log, dir=str(tmp / "logs")))
    return ServeOptions(config=cfg, model=load_model(default_model_path()),
                        model_path=str(default_model_path()),
                        connect=f"udpin://127.0.0.1:{ports['offboard']}", log_dir=tmp / "logs",
                        socket_path=tmp / "s.sock", lockstep=True, display=True, link_loss_s=2.0,
                        backoff_s=0.1, backoff_cap_s=1.0, **kw)


@pytest.fixture
def short_tmp():
    # AF_UNIX paths are limited to 108 bytes: pytest's tmp_path can be longer
    with tempfile.TemporaryDirectory(prefix="antx") as d:
        yield Path(d)


@pytest.fixture
def ports():
    p = _free_udp_ports(4)
    return dict(zip(("offboard", "bind_offboard", "gcs", "bind_gcs"), p, strict=True))


def _bytewise(i: int) -> float:
    return struct.unpack("<f", struct.pack("<i", i))[0]


def _unbytewise(f: float) -> int:
    return struct.unpack("<i", struct.pack("<f", f))[0]


def _take_off(gcs: Gcs) -> None:
    k = gcs.mark()
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert gcs.set_mode(TAKEOFF).result == 0
    gcs.vehicle_hb(lambda m: m.custom_mode == LOITER and m.base_mode & 128, 30, k, "AUTO.LOITER after take-off")


def _run_experiment(gcs: Gcs, svc: Service, name: str, start_mode: int) -> None:
    """GCS: PARAM_SET ANTX_EXP on compid 191, OFFBOARD; the experiment runs; back in start_mode."""
    names = experiment_names()
    _wait_for(lambda: svc.state == "holding", 20, "holding")
    n = svc.hold_setpoints
    _wait_for(lambda: svc.hold_setpoints > n + 10, 10, "hold setpoints streaming")
    k = gcs.mark()
    gcs.send(M.MAVLink_param_set_message(1, 191, b"ANTX_EXP", _bytewise(names.index(name)), M.MAV_PARAM_TYPE_INT32))
    pv = gcs.param(lambda m: m.param_id == "ANTX_EXP", 5, k, "PARAM_VALUE ANTX_EXP")
    assert _unbytewise(pv.param_value) == names.index(name) and pv.param_type == M.MAV_PARAM_TYPE_INT32
    gcs.text(lambda t: t == f"antx: ready {name}", 5, k, f"ready {name}")
    k = gcs.mark()
    assert gcs.set_mode(OFFBOARD).result == 0
    gcs.text(lambda t: t.startswith(f"antx: running {name}"), 10, k, f"running {name}")
    gcs.text(lambda t: t == f"antx: {name} excite", 30, k, "excitation phase")
    gcs.text(lambda t: t.startswith(f"antx: done {name}"), 60, k, f"done {name}")
    gcs.vehicle_hb(lambda m: m.custom_mode == start_mode, 5, gcs.mark(), "the previous mode again")
    assert svc.experiments_run[-1]["experiment"] == name
    assert svc.experiments_run[-1]["outcome"] == "completed"


# --------------------------------------------------------------------------- the cycle


def test_serve_cycle_two_experiments_reconnect_and_params(short_tmp, ports):
    emu = Emulator(ports).start()
    gcs = Gcs(ports["gcs"], ports["bind_gcs"])
    svc = Service(_options(short_tmp, ports))
    run = Running(svc)
    try:
        # idle: connected, our component's HEARTBEAT (onboard controller) reaches the GCS
        hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191, 20, 0, "our HEARTBEAT")
        assert (hb.type, hb.autopilot) == (M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID)
        _wait_for(lambda: svc.state == "idle", 20, "idle")
        assert not svc.streaming
        # the parameter protocol: LIST, READ by name and by index, SET
        k = gcs.mark()
        gcs.send(M.MAVLink_param_request_list_message(1, 191))
        seen: set[str] = set()
        gcs.param(lambda m: seen.add(m.param_id) or len(seen) == 4, 5, k, "4 PARAM_VALUEs")
        pvs = {m.param_id: m for m in gcs.since(k, lambda m: m.get_type() == "PARAM_VALUE" and m.get_srcComponent() == 191)}
        assert sorted(pvs) == ["ANTX_AMP", "ANTX_EXP", "ANTX_LAW", "ANTX_OUT"]
        assert {m.param_count for m in pvs.values()} == {4}
        assert sorted(m.param_index for m in pvs.values()) == [0, 1, 2, 3]
        assert _unbytewise(pvs["ANTX_EXP"].param_value) == experiment_names().index("doublet_u")
        assert pvs["ANTX_AMP"].param_value == pytest.approx(1.0) and pvs["ANTX_AMP"].param_type == M.MAV_PARAM_TYPE_REAL32
        assert _unbytewise(pvs["ANTX_LAW"].param_value) == 0 and _unbytewise(pvs["ANTX_OUT"].param_value) == 0
        k = gcs.mark()
        gcs.send(M.MAVLink_param_request_read_message(1, 191, b"ANTX_AMP", -1))
        assert gcs.param(lambda m: True, 5, k, "READ by name").param_id == "ANTX_AMP"
        k = gcs.mark()
        gcs.send(M.MAVLink_param_request_read_message(1, 191, b"", 3))
        m = gcs.param(lambda m: True, 5, k, "READ by index")
        assert (m.param_id, m.param_index) == ("ANTX_OUT", 3)
        k = gcs.mark()
        gcs.send(M.MAVLink_param_set_message(1, 191, b"ANTX_AMP", 5.0, M.MAV_PARAM_TYPE_REAL32))
        assert gcs.param(lambda m: m.param_id == "ANTX_AMP", 5, k, "SET").param_value == pytest.approx(2.0)  # bounded
        k = gcs.mark()
        gcs.send(M.MAVLink_param_set_message(1, 191, b"ANTX_AMP", 1.0, M.MAV_PARAM_TYPE_REAL32))
        assert gcs.param(lambda m: m.param_id == "ANTX_AMP", 5, k, "SET").param_value == pytest.approx(1.0)
        # another component's address is not ours
        k = gcs.mark()
        gcs.send(M.MAVLink_param_request_read_message(1, 1, b"ANTX_AMP", -1))
        gcs.send(M.MAVLink_param_request_read_message(1, 191, b"ANTX_LAW", -1))
        assert gcs.param(lambda m: True, 5, k, "READ").param_id == "ANTX_LAW"
        # the pilot takes off; hold setpoints stream once airborne; two experiments
        _take_off(gcs)
        _run_experiment(gcs, svc, "doublet_w", LOITER)
        assert gcs.set_mode(POSCTL).result == 0
        gcs.vehicle_hb(lambda m: m.custom_mode == POSCTL, 5, gcs.mark(), "POSCTL")
        _wait_for(lambda: svc.state == "holding", 10, "holding again")
        _run_experiment(gcs, svc, "doublet_u", POSCTL)
        assert svc.connections == 1 and svc.flights == 1
        # the emulator restarts (a new vehicle on the same ports): the service reconnects
        emu.stop()
        _wait_for(lambda: svc.state == "connecting", 10, "vehicle lost")
        assert not svc.streaming and svc.log is None
        emu = Emulator(ports).start()
        _wait_for(lambda: svc.state == "idle" and svc.connections == 2, 30, "reconnected")
        k = gcs.mark()
        gcs.send(M.MAVLink_param_request_read_message(1, 191, b"ANTX_EXP", -1))
        assert _unbytewise(gcs.param(lambda m: True, 5, k, "READ").param_value) == experiment_names().index("doublet_u")
        logs = sorted((short_tmp / "logs").glob("*.mcap"))
        assert len(logs) == 1   # one flight (arm -> disarm by the link loss)
    finally:
        run.stop()
        gcs.close()
        emu.stop()
