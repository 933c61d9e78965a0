"""The real MAVProxy on the emulator's ground-station port loads the parameters at once.

MAVProxy asks for the parameters over MAVLink FTP first (``@PARAM/param.pck``). PX4 SITL
answers "file not found" at once, and MAVProxy falls back to PARAM_REQUEST_LIST. Before the
emulator answered FTP, the request went unanswered, and a ``param show`` issued 10 s after
connecting still found nothing.
"""

from __future__ import annotations

import os
import queue
import re
import shutil
import subprocess
import threading
import time

import pytest
from e2e import free_udp_port

from antx_offboard.emulator import EmulatorConfig, EmulatorThread

MAVPROXY = shutil.which("mavproxy.py")
pytestmark = pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed (pip install MAVProxy)")


def test_mavproxy_param_show_within_5_s_of_connecting(tmp_path):
    gcs_port, off_port = free_udp_port(), free_udp_port()
    emu = EmulatorThread(EmulatorConfig(lockstep=False, offboard_port=off_port, gcs_port=gcs_port,
                                        bind_offboard_port=0, bind_gcs_port=0, seed=4)).start()
    proc = subprocess.Popen(
        [MAVPROXY, f"--master=udpin:127.0.0.1:{gcs_port}", f"--state-basedir={tmp_path}"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"), cwd=tmp_path)
    lines: queue.Queue[tuple[float, str]] = queue.Queue()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.put((time.monotonic(), line))

    threading.Thread(target=pump, daemon=True).start()
    try:
        assert proc.stdin is not None
        detected = shown = None
        deadline = time.monotonic() + 60.0          # MAVProxy's own start-up on a loaded machine
        next_ask = 0.0
        seen = []
        while shown is None and time.monotonic() < deadline:
            now = time.monotonic()
            if detected is not None and now >= next_ask:
                proc.stdin.write("param show COM_OF_LOSS_T\n")
                proc.stdin.flush()
                next_ask = now + 0.25
            try:
                t, line = lines.get(timeout=0.05)
            except queue.Empty:
                continue
            seen.append(line.rstrip())
            if detected is None and "Detected vehicle 1:1" in line:
                detected = t
            elif re.search(r"COM_OF_LOSS_T\s+1(\.0+)?\b", line):
                shown = t
        assert detected is not None, "MAVProxy never saw the vehicle:\n" + "\n".join(seen[-20:])
        assert shown is not None, "param show never printed COM_OF_LOSS_T:\n" + "\n".join(seen[-20:])
        # PX4 SITL: about a second; unanswered FTP: still nothing after 10 s
        assert shown - detected < 5.0, f"param show after {shown - detected:.1f} s"
        # the whole list arrives after the first values (a loaded machine: seconds later)
        deadline = max(deadline, time.monotonic() + 30.0)
        received = any(re.search(r"Received \d+ parameters", s) for s in seen)
        while not received and time.monotonic() < deadline:
            try:
                _, line = lines.get(timeout=0.05)
            except queue.Empty:
                continue
            seen.append(line.rstrip())
            received = re.search(r"Received \d+ parameters", line) is not None
        assert received, "MAVProxy never received the whole list:\n" + "\n".join(seen[-20:])
    finally:
        try:
            proc.stdin.write("exit\n")      # type: ignore[union-attr]
            proc.stdin.flush()              # type: ignore[union-attr]
            proc.wait(timeout=10)
        except (OSError, subprocess.TimeoutExpired, ValueError):
            proc.kill()
            proc.wait()
        emu.stop()
