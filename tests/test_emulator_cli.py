"""``antx-offboard emulate`` as a process: ready line, clean exit on signals, one-line errors."""

import signal
import socket
import subprocess

import pytest
from e2e import EmulatorProcess, free_udp_port

from antx_offboard.cli import main
from antx_offboard.errors import LinkError
from antx_offboard.runtime.embedded import emulate_command


def _cmd(*args: str, bind_offboard_port: int = 0) -> list[str]:
    """The launcher's command line on free ports for both links (bound: free ports too)."""
    return emulate_command(*args, offboard_port=free_udp_port(), gcs_port=free_udp_port(),
                           bind_offboard_port=bind_offboard_port, bind_gcs_port=0)


@pytest.mark.parametrize("args, needle", [
    (["--fault", "bogus:1"], "unknown fault"),
    (["--fault", "loss:150"], "PCT"),
    (["--fault", "drop:1"], "drop:START_S:DURATION_S"),
    (["--fault", "mode_switch:2:FLYING"], "unknown mode"),
    (["--wind", "fast"], "wind"),
    (["--model", "/nonexistent/model.yaml"], "model file not found"),
    (["--rate", "5"], "--rate"),
    (["--home", "1,2"], "LAT,LON,ALT"),
    (["--lockstep", "--free-run-speed", "0"], "--free-run-speed"),
    (["--lockstep", "--free-run-speed", "nan"], "--free-run-speed"),
    (["--lockstep", "--start-hold", "-1"], "--start-hold"),
])
def test_bad_input_is_one_line_error(capsys, args, needle):
    # in process (the CLI's main, as the console script calls it); as a process: the next test
    try:
        code = main(_cmd(*args)[3:])
    except SystemExit as e:  # argparse's own errors exit as the console script would
        code = e.code
    assert code not in (0, None)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert needle.lower() in lines[0].lower()
    assert "Traceback" not in err


def test_busy_port_is_one_line_error():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    busy = s.getsockname()[1]
    try:
        r = subprocess.run(_cmd(bind_offboard_port=busy), capture_output=True, text=True, timeout=30,
                           stdin=subprocess.DEVNULL)
    finally:
        s.close()
    assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1 and "cannot bind" in r.stderr


def test_launcher_reports_the_child_exiting_before_ready_in_one_line():
    with pytest.raises(LinkError, match="exited before it was ready: .*unknown fault"):
        EmulatorProcess(free_udp_port(), free_udp_port(), ("--fault", "bogus:1")).start()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_ready_line_then_clean_exit_on_signal(sig):
    emu = EmulatorProcess(free_udp_port(), free_udp_port(), ("--lockstep", "--seed", "4")).start()
    try:
        ready = emu.ready
        assert ready["event"] == "ready" and ready["lockstep"] is True and ready["pid"] == emu.pid
        assert ready["offboard"]["bind"][1] > 0 and ready["gcs"]["bind"][1] > 0
        # it is really listening: a PING is echoed
        from pymavlink.dialects.v20 import common as M
        c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        c.bind(("127.0.0.1", 0))
        c.settimeout(5)
        mav = M.MAVLink(None, 1, 191)
        c.sendto(M.MAVLink_ping_message(5, 77, 0, 0).pack(mav), ("127.0.0.1", emu.bound_port("offboard")))
        parser = M.MAVLink(None)
        got = False
        while not got:
            data, _ = c.recvfrom(65536)
            got = any(m.get_type() == "PING" and m.seq == 77 for m in parser.parse_buffer(data) or [])
        c.close()
        code = emu.stop(sig, timeout_s=15)
        stats = emu.read_json()
    finally:
        emu.close()
    assert code == 0
    assert stats["event"] == "stats" and stats["links"]["offboard"]["rx_messages"] >= 1


def test_control_channel_on_stdin():
    emu = EmulatorProcess(free_udp_port(), free_udp_port(), ("--control-stdin",), stdin=True).start()
    try:
        emu.send_line("fault loss:100:gcs")
        ack = emu.read_json()
        assert ack == {"event": "ack", "cmd": "fault", "spec": "loss:100:gcs"}
        emu.send_line("fault nonsense")
        assert emu.read_json()["event"] == "error"
        emu.send_line("stats")
        st = emu.read_json()
        assert st["event"] == "stats" and st["faults"] == ["loss:100:gcs"]
        emu.send_line("stop")
        code, _out, err = emu.wait(15)
    finally:
        emu.close()
    assert code == 0, err
