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
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert lines == ["antx-offboard: error: --live-host/--live-port need --live"]
