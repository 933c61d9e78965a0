"""``antx-offboard serve``: the service cycle against the emulator, its MAVLink component
(compid 191: HEARTBEAT, parameters, STATUSTEXT), its Unix socket, sd_notify and the unit files;
and ``--live`` argument checks shared with ``fly``."""

from __future__ import annotations

import asyncio
import itertools
import os
import shutil
import socket
import stat
import struct
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest
from e2e import EmulatorProcess
from mav_client import MavClient
from pymavlink.dialects.v20 import common as M
from test_live_view import FoxgloveClient  # the Foxglove WebSocket client of the live view tests

from antx_offboard.cli import main
from antx_offboard.files import experiment_names, load_config, load_model
from antx_offboard.flightlog.schemas import ATTITUDE
from antx_offboard.link.messages import Attitude
from antx_offboard.paths import default_model_path
from antx_offboard.runtime.service import ServeOptions, Service, cleanup_logs, request


@pytest.mark.parametrize("argv", [["--live-port", "9000"], ["--live-host", "0.0.0.0"]])
@pytest.mark.parametrize("command", ["fly", "serve"])
def test_live_host_or_port_without_live_is_a_one_line_error(argv, command, capsys):
    assert main([command, "-e", "doublet_u", *argv]) != 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == ["antx-offboard: error: --live-host/--live-port need --live"]


# --------------------------------------------------------------------------- helpers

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


def _emulator(ports: dict[str, int]) -> EmulatorProcess:
    """The lockstep emulator (the one launcher) on fixed ports: a restart is the same vehicle
    at the same address."""
    return EmulatorProcess(ports["offboard"], ports["gcs"], ("--lockstep", "--lockstep-timeout", "0.2",
                                                            "--seed", "1"),
                           bind_offboard_port=ports["bind_offboard"], bind_gcs_port=ports["bind_gcs"])


class Gcs(MavClient):
    """A ground station on the emulator's GCS link (tests/mav_client.py), with its 1 Hz HEARTBEAT."""

    def __init__(self, port: int, remote: int) -> None:
        super().__init__(sysid=255, compid=190, name="gcs", port=port)
        self.connect(remote)
        self._beat = threading.Event()
        self._hb_thread = threading.Thread(target=self._heartbeats, daemon=True)
        self._hb_thread.start()

    def _heartbeats(self) -> None:
        while True:
            self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
            if self._beat.wait(1.0):
                return

    def wait(self, pred, timeout: float, since: int = 0, what: str = "message"):  # type: ignore[override]
        return super().wait(pred, timeout, since, what)

    def since(self, since: int, pred) -> list:
        return [m for m in self.messages(since=since) if pred(m)]

    def set_mode(self, custom_mode: int):  # type: ignore[override]
        return super().set_mode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)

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
        self._beat.set()
        self._hb_thread.join(2)
        super().close()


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
    emu = _emulator(ports).start()
    gcs = Gcs(ports["gcs"], ports["bind_gcs"])
    svc = Service(_options(short_tmp, ports, live=("127.0.0.1", 0)))   # serve --live, a free port
    run = Running(svc)
    fox = None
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
        # the live view: a Foxglove client receives the log's attitude channel in flight
        fox = FoxgloveClient(svc.live.url)
        fox.handshake({ATTITUDE})
        fox.subscribe(ATTITUDE)
        topic, _t, att = fox.message(10)
        assert topic == ATTITUDE and att["t_s"] > 0 and {"roll_rad", "pitch_rad", "p_rad_s"} <= set(att)
        fox.close()
        fox = None
        _run_experiment(gcs, svc, "doublet_w", LOITER)
        assert gcs.set_mode(POSCTL).result == 0
        gcs.vehicle_hb(lambda m: m.custom_mode == POSCTL, 5, gcs.mark(), "POSCTL")
        _wait_for(lambda: svc.state == "holding", 10, "holding again")
        _run_experiment(gcs, svc, "doublet_u", POSCTL)
        # an operator mode change wins: stopped at once, no mode command after it
        _wait_for(lambda: svc.state == "holding", 10, "holding again")
        n = svc.hold_setpoints
        _wait_for(lambda: svc.hold_setpoints > n + 10, 10, "hold setpoints streaming")
        k = gcs.mark()
        assert gcs.set_mode(OFFBOARD).result == 0
        gcs.text(lambda t: t == "antx: doublet_u settle", 10, k, "settle")
        assert gcs.set_mode(POSCTL).result == 0
        gcs.text(lambda t: t.startswith("antx: done doublet_u override"), 10, k, "done ... override")
        k = gcs.mark()
        assert gcs.vehicle_hb(lambda m: True, 5, k, "the next HEARTBEAT").custom_mode == POSCTL
        assert [e["outcome"] for e in svc.experiments_run] == ["completed", "completed", "override"]
        assert svc.connections == 1 and svc.flights == 1
        # the emulator restarts (a new vehicle on the same ports): the service reconnects
        emu.stop()
        _wait_for(lambda: svc.state == "connecting", 10, "vehicle lost")
        assert not svc.streaming and svc.log is None
        emu = _emulator(ports).start()
        _wait_for(lambda: svc.state == "idle" and svc.connections == 2, 30, "reconnected")
        k = gcs.mark()
        gcs.send(M.MAVLink_param_request_read_message(1, 191, b"ANTX_EXP", -1))
        assert _unbytewise(gcs.param(lambda m: True, 5, k, "READ").param_value) == experiment_names().index("doublet_u")
        logs = sorted((short_tmp / "logs").glob("*.mcap"))
        assert len(logs) == 1   # one flight (arm -> disarm by the link loss)
    finally:
        if fox is not None:
            fox.close()
        run.stop()
        gcs.close()
        emu.stop()


# --------------------------------------------------------------------------- notify and socket


class NotifySocket:
    """A real AF_UNIX datagram socket standing in for systemd's NOTIFY_SOCKET (reader thread)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.1)
        self.msgs: list[tuple[float, dict[str, str]]] = []
        self.cond = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop:
            try:
                data = self.sock.recv(4096)
            except (TimeoutError, OSError):
                continue
            m = dict(line.split("=", 1) for line in data.decode().splitlines())
            with self.cond:
                self.msgs.append((time.monotonic(), m))
                self.cond.notify_all()

    def mark(self) -> int:
        with self.cond:
            return len(self.msgs)

    def until(self, pred, timeout: float, what: str, since: int = 0) -> tuple[float, dict[str, str]]:
        end = time.monotonic() + timeout
        i = since
        with self.cond:
            while True:
                while i < len(self.msgs):
                    i += 1
                    if pred(self.msgs[i - 1][1]):
                        return self.msgs[i - 1]
                left = end - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
                self.cond.wait(left)

    def collect(self, window_s: float) -> list[tuple[float, dict[str, str]]]:
        """The messages that arrive in the next ``window_s`` [s] (a window, not a sync)."""
        k = self.mark()
        end = time.monotonic() + window_s
        with self.cond:
            while (left := end - time.monotonic()) > 0:
                self.cond.wait(left)
            return self.msgs[k:]

    def close(self) -> None:
        self._stop = True
        self._thread.join(2)
        self.sock.close()


def test_notify_ready_watchdog_gated_by_the_loop_and_the_unix_socket(short_tmp, ports, capsys):
    ns = NotifySocket(short_tmp / "notify")
    emu = _emulator(ports).start()
    svc = Service(_options(short_tmp, ports, notify_env={"NOTIFY_SOCKET": str(ns.path),
                                                         "WATCHDOG_USEC": "200000"}))
    assert svc.gate.period_s == pytest.approx(0.1)   # half of WatchdogSec, as systemd recommends
    run = Running(svc)
    try:
        _t, ready = ns.until(lambda m: "READY" in m, 30, "READY=1")
        assert ready["READY"] == "1" and ready["STATUS"].startswith("idle: doublet_u")
        # fed at the configured interval while the loop ticks and the link is alive
        fed = [t for t, m in ns.collect(0.8) if m.get("WATCHDOG") == "1"]
        assert len(fed) >= 4
        gaps = sorted(b - a for a, b in itertools.pairwise(fed))
        assert 0.05 <= gaps[len(gaps) // 2] <= 0.5
        # the control loop stalls: the feeding stops (systemd would restart us)
        run.call(lambda: setattr(svc, "stall", True))
        ns.collect(0.7)                  # the last feeds of before the stall
        assert [m for _t, m in ns.collect(1.0) if "WATCHDOG" in m] == []
        run.call(lambda: setattr(svc, "stall", False))
        ns.until(lambda m: m.get("WATCHDOG") == "1", 5, "WATCHDOG=1 after the loop runs again")

        # the Unix socket: 0600, status, select
        sock = short_tmp / "s.sock"
        assert stat.S_ISSOCK(os.stat(sock).st_mode)
        assert stat.S_IMODE(os.stat(sock).st_mode) == 0o600
        st = request(sock, {"cmd": "status"})
        assert st["ok"] and st["state"] == "idle" and st["experiment"] == "doublet_u" and st["connected"]
        k = ns.mark()
        st = request(sock, {"cmd": "select", "name": "doublet_w"})
        assert st["ok"] and st["experiment"] == "doublet_w"
        assert st["params"]["ANTX_EXP"] == experiment_names().index("doublet_w")
        ns.until(lambda m: m.get("STATUS", "").startswith("idle: doublet_w"), 5, "STATUS after select", k)
        bad = request(sock, {"cmd": "select", "name": "nope"})
        assert not bad["ok"] and bad["error"].startswith("unknown experiment 'nope' (known: ")
        capsys.readouterr()
        assert main(["select", "doublet_u", "--socket", str(sock)]) == 0
        assert capsys.readouterr().out.strip() == "selected doublet_u (idle)"
        assert main(["status", "--socket", str(sock)]) == 0
        assert capsys.readouterr().out.startswith("idle: doublet_u selected; vehicle AUTO.LOITER")
        k = ns.mark()
        run.stop()
        ns.until(lambda m: m.get("STOPPING") == "1", 5, "STOPPING=1", k)
        assert not sock.exists()
    finally:
        run.stop()
        emu.stop()
        ns.close()


def test_status_without_a_service_is_a_one_line_error(short_tmp, capsys):
    assert main(["status", "--socket", str(short_tmp / "x.sock")]) != 0
    want = f"antx-offboard: error: no service on {short_tmp / 'x.sock'} (No such file or directory)"
    assert capsys.readouterr().err.strip().splitlines() == [want]


def test_log_cleanup_by_age_then_size(short_tmp):
    now = 1_000_000_000.0
    day = 86400.0
    specs = {"a": (40 * day, 1_000_000), "b": (3 * day, 3_000_000), "c": (2 * day, 2_000_000),
             "d": (1 * day, 1_500_000), "e": (0.0, 500_000)}
    for name, (age, size) in specs.items():
        p = short_tmp / f"{name}.mcap"
        p.write_bytes(b"\0" * size)
        os.utime(p, (now - age, now - age))
    (short_tmp / "keep.txt").write_text("not a log")
    # age: a (40 d > 30 d) goes; size: 3+2+1.5+0.5 = 7 MB > 4 MB -> b (oldest), then 4 MB: stop
    deleted = cleanup_logs(short_tmp, keep_max_mb=4.0, keep_days=30.0, now_s=now)
    assert [p.name for p in deleted] == ["a.mcap", "b.mcap"]
    assert sorted(p.name for p in short_tmp.iterdir()) == ["c.mcap", "d.mcap", "e.mcap", "keep.txt"]
    assert cleanup_logs(short_tmp, 0.0, 0.0, now) == []   # both limits off


# --------------------------------------------------------------------------- unit files

SYSTEMD = Path(__file__).resolve().parent.parent / "systemd"


def _unit(text: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        if "=" in line and not line.lstrip().startswith(("#", "[")):
            k, v = line.split("=", 1)
            out.setdefault(k.strip(), []).append(v.strip())
    return out


def test_service_unit_asks_for_notify_watchdog_sandbox_and_journal():
    u = _unit((SYSTEMD / "antx-offboard.service").read_text())
    assert u["Type"] == ["notify"] and u["Restart"] == ["on-failure"]
    assert float(u["WatchdogSec"][0]) > 0
    assert " serve " in u["ExecStart"][0]
    for key, want in (("NoNewPrivileges", "yes"), ("ProtectSystem", "strict"), ("ProtectHome", "yes"),
                      ("PrivateTmp", "yes"), ("ReadWritePaths", "/var/lib/antx-offboard"),
                      ("StateDirectory", "antx-offboard"), ("User", "antx"),
                      ("SupplementaryGroups", "dialout"), ("StandardOutput", "journal")):
        assert u[key] == [want], key
    assert "--log-dir /var/lib/antx-offboard/logs" in u["ExecStart"][0]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_systemd_analyze_verify_accepts_the_units(short_tmp):
    # verify needs ExecStart's binary to exist: point the copies at this venv's entry point
    exe = Path(sys.executable).parent / "antx-offboard"
    if not exe.exists():
        pytest.skip(f"no {exe} (the package is not installed in this environment)")
    units = []
    for name in ("antx-offboard.service", "antx-emulator.service"):
        text = (SYSTEMD / name).read_text()
        text = text.replace("/opt/antx-offboard/.venv/bin/antx-offboard", str(exe))
        text = text.replace("WorkingDirectory=/opt/antx-offboard", f"WorkingDirectory={short_tmp}")
        (short_tmp / name).write_text(text)
        units.append(str(short_tmp / name))
    r = subprocess.run(["systemd-analyze", "verify", *units], check=False, capture_output=True,
                       text=True, timeout=60)
    # verify exits 0 on unknown keys and bad values too: its warnings must be absent
    assert r.returncode == 0, r.stderr
    assert [ln for ln in r.stderr.splitlines() if "antx-" in ln] == []


def test_time_boot_going_backwards_is_a_vehicle_restart(short_tmp, ports):
    # GIVEN a service that has seen the vehicle's clock at 12.0 s (no loop needed: no position
    # yet, so no tick is scheduled)
    svc = Service(_options(short_tmp, ports))
    svc._on_message(Attitude(sysid=1, compid=1, time_boot_s=11.0))
    svc._on_message(Attitude(sysid=1, compid=1, time_boot_s=12.0))
    assert svc._lost is None
    # WHEN an older sample arrives (reordering of up to 1 s is not a restart), then one from
    # 0.5 s after boot
    svc._on_message(Attitude(sysid=1, compid=1, time_boot_s=11.5))
    assert svc._lost is None
    svc._on_message(Attitude(sysid=1, compid=1, time_boot_s=0.5))
    # THEN the link is dropped and opened again (connection_loop sees _lost)
    assert svc._lost is not None and svc._lost == "vehicle restarted (time_boot 11.5 -> 0.5 s)"
