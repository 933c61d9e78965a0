"""``antx-offboard emulate`` as a process: ready line, clean exit on signals, one-line errors."""

import json
import signal
import socket
import subprocess
import sys

import pytest

BASE = [sys.executable, "-m", "antx_offboard", "emulate", "--bind-offboard-port", "0", "--bind-gcs-port", "0"]


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _ports():
    return ["--offboard-port", str(_free_udp_port()), "--gcs-port", str(_free_udp_port())]


@pytest.mark.parametrize("args, needle", [
    (["--fault", "bogus:1"], "unknown fault"),
    (["--fault", "loss:150"], "PCT"),
    (["--fault", "drop:1"], "drop:START_S:DURATION_S"),
    (["--fault", "mode_switch:2:FLYING"], "unknown mode"),
    (["--wind", "fast"], "wind"),
    (["--model", "/nonexistent/model.yaml"], "model file not found"),
    (["--rate", "5"], "--rate"),
    (["--home", "1,2"], "LAT,LON,ALT"),
])
def test_bad_input_is_one_line_error(args, needle):
    r = subprocess.run(BASE + _ports() + args, capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert needle.lower() in lines[0].lower()
    assert "Traceback" not in r.stderr


def test_busy_port_is_one_line_error():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    busy = s.getsockname()[1]
    try:
        r = subprocess.run([sys.executable, "-m", "antx_offboard", "emulate", "--bind-offboard-port", str(busy),
                            "--bind-gcs-port", "0", *_ports()], capture_output=True, text=True, timeout=30,
                           stdin=subprocess.DEVNULL)
    finally:
        s.close()
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1 and "cannot bind" in r.stderr


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_ready_line_then_clean_exit_on_signal(sig):
    p = subprocess.Popen(BASE + _ports() + ["--lockstep", "--seed", "4"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
    try:
        ready = json.loads(p.stdout.readline())
        assert ready["event"] == "ready" and ready["lockstep"] is True and ready["pid"] == p.pid
        assert ready["offboard"]["bind"][1] > 0 and ready["gcs"]["bind"][1] > 0
        # it is really listening: a PING is echoed
        from pymavlink.dialects.v20 import common as M
        c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        c.bind(("127.0.0.1", 0))
        c.settimeout(5)
        mav = M.MAVLink(None, 1, 191)
        c.sendto(M.MAVLink_ping_message(5, 77, 0, 0).pack(mav), ("127.0.0.1", ready["offboard"]["bind"][1]))
        parser = M.MAVLink(None)
        got = False
        while not got:
            data, _ = c.recvfrom(65536)
            got = any(m.get_type() == "PING" and m.seq == 77 for m in parser.parse_buffer(data) or [])
        c.close()
        p.send_signal(sig)
        out, err = p.communicate(timeout=15)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    stats = json.loads(out.strip().splitlines()[-1])
    assert stats["event"] == "stats" and stats["links"]["offboard"]["rx_messages"] >= 1


def test_control_channel_on_stdin():
    p = subprocess.Popen(BASE + _ports() + ["--control-stdin"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         stdin=subprocess.PIPE, text=True)
    try:
        assert json.loads(p.stdout.readline())["event"] == "ready"
        p.stdin.write("fault loss:100:gcs\n")
        p.stdin.flush()
        ack = json.loads(p.stdout.readline())
        assert ack == {"event": "ack", "cmd": "fault", "spec": "loss:100:gcs"}
        p.stdin.write("fault nonsense\n")
        p.stdin.flush()
        assert json.loads(p.stdout.readline())["event"] == "error"
        p.stdin.write("stats\n")
        p.stdin.flush()
        st = json.loads(p.stdout.readline())
        assert st["event"] == "stats" and st["faults"] == ["loss:100:gcs"]
        p.stdin.write("stop\n")
        p.stdin.flush()
        p.wait(15)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0
